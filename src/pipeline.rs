//! `cumulus run`: the stages of the plan, in order, each timed.

use crate::grid::names;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use serde::Serialize;

use crate::grid::{Meta, Metadata, NamedGrid, ScalarGrid, VectorGrid};
use crate::plan::{Plan, Stage};
use crate::render::{self, cloud::Cloud};
use crate::scene::{LightEffect, OutputGrid, Scene, SimEffect};
use crate::simulate::terrain::Terrain;
use crate::simulate::{SimReport, Simulation};
use crate::vdb;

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
    /// One report per simulated cloud.
    pub simulation: Vec<SimReport>,
    /// One report per lit cloud.
    pub lighting: Vec<crate::light::LightReport>,
    /// The previews, when the scene asks for any.
    pub render: Option<render::preview::RenderReport>,
}

/// What the stages have produced so far.
#[derive(Default)]
struct Products {
    density: Option<ScalarGrid>,
    vapor: Option<ScalarGrid>,
    temperature: Option<ScalarGrid>,
    velocity: Option<VectorGrid>,
    /// The light stage's result as it is written, for the renderer and export.
    lighting: Option<crate::light::lit_grid::LitGrids>,
    /// Metadata describing how the grids were made.
    metadata: Metadata,
    /// The terrain the simulation ran on, kept for the glTF scene.
    terrain: Option<Terrain>,
}

impl crate::export::CloudProducts for Products {
    fn grids(&self, g: OutputGrid) -> Result<Option<Vec<NamedGrid>>> {
        let one = |g: Option<NamedGrid>| g.map(|g| vec![g]);
        Ok(match g {
            OutputGrid::Density => one(self.density.clone().map(|d| NamedGrid::fog(names::DENSITY, d))),
            OutputGrid::Vapor => one(self.vapor.clone().map(|d| NamedGrid::fog(names::VAPOR, d))),
            OutputGrid::Temperature => {
                one(self.temperature.clone().map(|d| NamedGrid::fog(names::TEMPERATURE, d)))
            }
            OutputGrid::Velocity => one(self.velocity.clone().map(|v| NamedGrid::vector(names::VELOCITY, v))),
            OutputGrid::Sh => self.lighting.as_ref().map(|l| l.grids()),
        })
    }
    fn metadata(&self) -> &Metadata {
        &self.metadata
    }
    fn density(&self) -> Option<&ScalarGrid> {
        self.density.as_ref()
    }
    fn terrain(&self) -> Option<&Terrain> {
        self.terrain.as_ref()
    }
}

/// Runs the plan; its output files appear together when it has succeeded
/// (an [`OutputSet`](crate::output::OutputSet)), none of them on an error.
pub fn run(scene: &Scene, plan: Plan) -> Result<RunReport> {
    let files = crate::output::OutputSet::begin();
    // One entry per cloud: its name (for file names) and what it produced.
    let mut clouds: Vec<(Option<String>, Products)> = Vec::new();
    let mut times = Vec::new();
    let mut outputs = Vec::new();
    let mut simulation = Vec::new();
    let mut lighting = Vec::new();
    let mut render_report = None;
    for stage in Stage::ALL {
        if !plan.runs(stage) || stage == Stage::Report {
            continue;
        }
        let start = Instant::now();
        match stage {
            Stage::Load => {
                let input = scene.input.as_ref().expect("the plan loads only with an [input]");
                let path = scene.resolve(&input.vdb);
                // Stood upright in metres from the file's frame.
                let header = vdb::inspect(&path, false)?;
                let frame = input.frame().resolve(&header.metadata).context("input")?;
                let density = crate::lit_file::read_density(&path, &header, &input.grid, &frame)?;
                clouds.push((None, Products { density: Some(density), ..Products::default() }));
            }
            Stage::Simulate => {
                for (name, cloud_scene) in scene.per_cloud() {
                    let (report, products, frames) = simulate(&cloud_scene, name.as_deref(), &plan)?;
                    simulation.push(report);
                    outputs.extend(frames);
                    clouds.push((name, products));
                }
            }
            Stage::Detail => {
                let d = scene.detail.as_ref().expect("the plan runs detail only with [detail]");
                for (_, products) in &mut clouds {
                    let density = products.density.as_ref().expect("the plan refines only a density");
                    products.density =
                        Some(crate::detail::refine(density, d, scene.lattice.seed, scene.sun.direction)?);
                    products.metadata.extend(crate::detail::metadata(d));
                }
            }
            Stage::Light => {
                let settings = crate::light::Settings::from_scene_running(scene, |e: LightEffect| {
                    plan.runs_light_effect(e)
                });
                for (name, products) in &mut clouds {
                    let density = products.density.as_ref().expect("the plan lights only a density");
                    let lit = crate::light::light(density, &settings).with_context(|| match name {
                        Some(n) => format!("lighting cloud '{n}'"),
                        None => "lighting".to_string(),
                    })?;
                    products.metadata.extend(crate::light::lit_grid::metadata(&lit));
                    products.lighting = Some(crate::light::lit_grid::LitGrids::from_lighting(density, &lit)?);
                    lighting.push(lit.report);
                }
            }
            Stage::Render => {
                let lit: Vec<Cloud> = clouds
                    .iter()
                    .map(|(name, p)| {
                        let name = name.clone().unwrap_or_else(|| scene.name.clone());
                        let (Some(d), Some(l)) = (&p.density, &p.lighting) else {
                            bail!("cloud '{name}': the preview needs its density and light");
                        };
                        Ok(Cloud::from_lit(&name, d.clone(), l.clone()))
                    })
                    .collect::<Result<_>>()?;
                let (prepared, spectra_seconds) =
                    render::preview::prepare_all(&lit, &render::preview::settings(scene))?;
                let r = render::preview::write_previews(
                    scene,
                    &lit,
                    &prepared,
                    spectra_seconds,
                    &scene.output.preview,
                    false,
                )?;
                outputs.extend(r.outputs.iter().cloned());
                render_report = Some(r);
            }
            Stage::Export => outputs.extend(crate::export::write(scene, &clouds)?),
            Stage::Report => unreachable!(),
        }
        times.push(StageTime { stage, seconds: start.elapsed().as_secs_f64() });
    }
    let mut report = RunReport { plan, times, outputs, simulation, lighting, render: render_report };
    if let Some(r) = &scene.output.report {
        let path = scene.resolve(&r.path);
        report.outputs.push(path.clone());
        let json = serde_json::to_string_pretty(&report)?;
        crate::output::write_text(&path, &json)?;
    }
    files.commit()?;
    Ok(report)
}

/// Simulates one cloud, writing its animation frames on the way.
fn simulate(scene: &Scene, cloud: Option<&str>, plan: &Plan) -> Result<(SimReport, Products, Vec<PathBuf>)> {
    let effects: Vec<SimEffect> = SimEffect::ALL.into_iter().filter(|e| plan.runs_sim_effect(*e)).collect();
    let mut sim = Simulation::new(scene, &effects)?;
    let every = scene.simulation.write_every;
    let mut frames = Vec::new();
    let report = sim.run(scene.simulation.steps, |sim| {
        if every > 0 && sim.step % every == 0 {
            let p = products_of(scene, &effects, sim);
            frames.extend(crate::export::vdb::write(scene, cloud, &p, Some(sim.step / every))?);
        }
        Ok(())
    })?;
    let mut products = products_of(scene, &effects, &sim);
    products.terrain = sim.terrain.take();
    Ok((report, products, frames))
}

fn products_of(scene: &Scene, effects: &[SimEffect], sim: &Simulation) -> Products {
    let mut m = Metadata::new();
    let s = &scene.simulation;
    m.insert("step".into(), Meta::Int(sim.step as i64));
    m.insert("seed".into(), Meta::Int(scene.lattice.seed as i64));
    // Grids are sparse; the lattice's own box lets a reader place them in it.
    m.insert("lattice_size".into(), Meta::Vec3(scene.lattice.size.map(|n| n as f64)));
    m.insert("effects".into(), Meta::String(effects.iter().map(|e| e.name()).collect::<Vec<_>>().join(",")));
    for c in crate::simulate::effects::coefficients() {
        m.insert(c.metadata.into(), Meta::Float((c.value)(s)));
    }
    // A reader measuring ∇·v must know whether the sides wrap.
    m.insert(crate::shape::file::BOUNDARIES_KEY.into(), Meta::String(s.boundaries.name().into()));
    m.insert("cml_advection_scheme".into(), Meta::String(s.effect.advection.advection_scheme.name().into()));
    m.insert("cml_advection_trace".into(), Meta::String(s.effect.advection.advection_trace.name().into()));
    // `velocity` is in world units per second; with the step's length a reader
    // gets back the lattice's cells per step (`cumulus shape`'s divergence).
    m.insert(crate::shape::file::STEP_KEY.into(), Meta::Float(s.step_seconds));
    m.insert(
        "density_units".into(),
        Meta::String(format!("extinction in 1/world-unit = {} x cloud water in g/kg", s.extinction)),
    );
    Products {
        density: Some(sim.density()),
        vapor: Some(sim.vapor()),
        temperature: Some(sim.temperature()),
        velocity: Some(sim.velocity()),
        lighting: None,
        metadata: m,
        terrain: None,
    }
}
