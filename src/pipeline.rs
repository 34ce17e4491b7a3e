//! `cumulus run`: the stages of the plan, in order, each timed.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use serde::Serialize;

use crate::grid::ScalarGrid;
use crate::plan::{Plan, Stage};
use crate::scene::{OutputGrid, Scene};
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
}

/// What the stages have produced so far.
#[derive(Default)]
struct Products {
    density: Option<ScalarGrid>,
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
            Stage::Simulate | Stage::Light | Stage::Render => {
                bail!("the {} stage is not available in this build of cumulus", stage.name())
            }
            Stage::Export => outputs.extend(export(scene, &products)?),
            Stage::Report => unreachable!(),
        }
        times.push(StageTime { stage, seconds: start.elapsed().as_secs_f64() });
    }
    let mut report = RunReport { plan, times, outputs };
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
            match (g, &products.density) {
                (OutputGrid::Density, Some(d)) => grids.push(NamedGrid::fog("density", d.clone())),
                _ => {
                    bail!("output {}: no stage of this run produced grid '{}'", out.path.display(), g.name())
                }
            }
        }
        let mut meta = Metadata::new();
        meta.insert("scene".into(), Meta::String(scene.name.clone()));
        meta.insert("creator".into(), Meta::String(format!("cumulus {}", env!("CARGO_PKG_VERSION"))));
        let path = scene.resolve(&out.path);
        vdb::write(&path, &grids, &meta, &WriteOptions { half: out.half, ..Default::default() })?;
        written.push(path);
    }
    Ok(written)
}
