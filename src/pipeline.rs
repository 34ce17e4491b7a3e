//! `cumulus run`: the stages of the plan, in order, each timed.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use serde::Serialize;

use crate::grid::{ScalarGrid, VectorGrid};
use crate::plan::{Plan, Stage};
use crate::scene::{OutputGrid, Scene, SimEffect};
use crate::simulate::{SimReport, Simulation};
use crate::vdb::{self, Meta, Metadata, NamedGrid, Region, WriteOptions};

#[derive(Clone, Debug, Serialize)]
pub struct StageTime {
    pub stage: Stage,
    pub seconds: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct RunReport {
    pub plan: Plan,
    pub times: Vec<StageTime>,
    pub outputs: Vec<PathBuf>,
    pub simulation: Option<SimReport>,
}

/// What the stages have produced so far.
#[derive(Default)]
struct Products {
    density: Option<ScalarGrid>,
    vapor: Option<ScalarGrid>,
    temperature: Option<ScalarGrid>,
    velocity: Option<VectorGrid>,
    simulation: Option<SimReport>,
    /// Metadata describing how the grids were made.
    metadata: Metadata,
}

pub fn run(scene: &Scene, plan: Plan) -> Result<RunReport> {
    let mut products = Products::default();
    let mut times = Vec::new();
    let mut outputs = Vec::new();
    for stage in Stage::ALL {
        if !plan.runs(stage) || stage == Stage::Report {
            continue;
        }
        let start = Instant::now();
        match stage {
            Stage::Load => {
                let input = scene.input.as_ref().expect("the plan loads only with an [input]");
                let path = scene.resolve(&input.vdb);
                let density = vdb::read_scalar(&path, &input.grid, Region::Active)?;
                if let Some([i, j, k]) = vdb::GridData::Scalar(density.clone()).first_nonfinite() {
                    bail!("{}: grid '{}' is not finite at voxel ({i}, {j}, {k})", path.display(), input.grid);
                }
                products.density = Some(density);
            }
            Stage::Simulate => simulate(scene, &plan, &mut products)?,
            Stage::Light | Stage::Render => {
                bail!("the {} stage is not available in this build of cumulus", stage.name())
            }
            Stage::Export => outputs.extend(export(scene, &products)?),
            Stage::Report => unreachable!(),
        }
        times.push(StageTime { stage, seconds: start.elapsed().as_secs_f64() });
    }
    let mut report = RunReport { plan, times, outputs, simulation: products.simulation.take() };
    if let Some(r) = &scene.output.report {
        let path = scene.resolve(&r.path);
        report.outputs.push(path.clone());
        let json = serde_json::to_string_pretty(&report)?;
        vdb::write_atomically(&path, |tmp| std::fs::write(tmp, &json).context("writing report"))
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(report)
}

fn export(scene: &Scene, products: &Products) -> Result<Vec<PathBuf>> {
    let mut written = Vec::new();
    for out in &scene.output.vdb {
        let mut grids = Vec::new();
        for g in &out.grids {
            let grid = match g {
                OutputGrid::Density => products.density.clone().map(|d| NamedGrid::fog("density", d)),
                OutputGrid::Vapor => products.vapor.clone().map(|d| NamedGrid::fog("vapor", d)),
                OutputGrid::Temperature => {
                    products.temperature.clone().map(|d| NamedGrid::fog("temperature", d))
                }
                OutputGrid::Velocity => products.velocity.clone().map(|v| NamedGrid::vector("velocity", v)),
                OutputGrid::Sh => None,
            };
            match grid {
                Some(grid) => grids.push(grid),
                None => {
                    bail!("output {}: no stage of this run produced grid '{}'", out.path.display(), g.name())
                }
            }
        }
        let mut meta = products.metadata.clone();
        meta.insert("scene".into(), Meta::String(scene.name.clone()));
        meta.insert("creator".into(), Meta::String(format!("cumulus {}", env!("CARGO_PKG_VERSION"))));
        let path = scene.resolve(&out.path);
        vdb::write(&path, &grids, &meta, &WriteOptions { half: out.half, ..Default::default() })?;
        written.push(path);
    }
    Ok(written)
}

fn simulate(scene: &Scene, plan: &Plan, products: &mut Products) -> Result<()> {
    let effects: Vec<SimEffect> = SimEffect::ALL.into_iter().filter(|e| plan.runs_sim_effect(*e)).collect();
    let mut sim = Simulation::new(scene, &effects)?;
    let report = sim.run(scene.simulation.steps, |_| Ok(()))?;
    products.density = Some(sim.density());
    products.vapor = Some(sim.vapor());
    products.temperature = Some(sim.temperature());
    products.velocity = Some(sim.velocity());
    let m = &mut products.metadata;
    let s = &scene.simulation;
    m.insert("step".into(), Meta::Int(sim.step as i64));
    m.insert("seed".into(), Meta::Int(scene.lattice.seed as i64));
    m.insert("effects".into(), Meta::String(effects.iter().map(|e| e.name()).collect::<Vec<_>>().join(",")));
    for (k, v) in [
        ("viscosity", s.viscosity),
        ("pressure", s.pressure),
        ("vapor_diffusion", s.vapor_diffusion),
        ("thermal_diffusion", s.thermal_diffusion),
        ("buoyancy", s.buoyancy),
        ("water_weight", s.water_weight),
        ("phase_rate", s.phase_rate),
        ("latent_heat", s.latent_heat),
        ("extinction", s.extinction),
    ] {
        m.insert(format!("cml_{k}"), Meta::Float(v));
    }
    m.insert(
        "density_units".into(),
        Meta::String(format!("extinction 1/world-unit = {} x cloud water g/kg", s.extinction)),
    );
    products.simulation = Some(report);
    Ok(())
}
