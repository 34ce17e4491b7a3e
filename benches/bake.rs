//! `cargo bench --bench bake`: what the path-traced bake's noise costs, on
//! the clouds users light: the built-in cloudscape and
//! `examples/single_cloud.toml`, each simulated first as `cumulus simulate`
//! does (its density only) and lit with its own scene's `[lighting]`.
//!
//! Per cloud, in the same run: the fast mode (the baseline: median of 3
//! calls, and its sweep's voxel-directions per second per core), then the
//! path-traced bake to each noise target (seconds, what stopped it, the
//! noise each component reached, photons, and scattering events and cloud
//! voxel crossings per second per core). Nothing is asserted.
//!
//! Environment:
//! - `CUMULUS_BENCH_BAKE_NOISE` the targets (default `0.04,0.02,0.01`);
//! - `CUMULUS_BENCH_BAKE_BUDGET` seconds each bake may take at most
//!   (default 600);
//! - `CUMULUS_BENCH_BAKE_SCENES` `default`, `single_cloud` or both (default both).

use std::path::Path;
use std::time::Instant;

mod common;

use common::{load_average, machine, median};
use cumulus::light::{self, LightReport};
use cumulus::scene::{LightMode, OutputGrid, Scene, VdbOutput};
use cumulus::vdb::{self, Region};

fn env_list(name: &str, default: &str) -> Vec<String> {
    std::env::var(name)
        .unwrap_or_else(|_| default.to_string())
        .split(',')
        .map(|s| s.trim().to_string())
        .collect()
}

/// The scene's simulated density, as `cumulus simulate` writes it.
fn simulated(scene: &Scene, dir: &Path) -> cumulus::grid::ScalarGrid {
    let mut scene = scene.clone();
    let path = dir.join("density.vdb");
    scene.output.vdb = vec![VdbOutput::new(path.clone(), vec![OutputGrid::Density])];
    scene.output.preview.clear();
    scene.output.gltf = None;
    scene.output.report = None;
    let plan = cumulus::plan::make_plan(&scene).expect("a plan for the density");
    cumulus::pipeline::run(&scene, plan).expect("the simulation runs");
    vdb::read_scalar(&path, "density", Region::Active).expect("the density reads back")
}

fn main() {
    let targets: Vec<f64> = env_list("CUMULUS_BENCH_BAKE_NOISE", "0.04,0.02,0.01")
        .iter()
        .map(|s| s.parse().unwrap_or_else(|_| panic!("CUMULUS_BENCH_BAKE_NOISE: {s:?} is not a number")))
        .collect();
    let budget: f64 =
        std::env::var("CUMULUS_BENCH_BAKE_BUDGET").ok().and_then(|s| s.parse().ok()).unwrap_or(600.0);
    let scenes = env_list("CUMULUS_BENCH_BAKE_SCENES", "default,single_cloud");
    let (nproc, cpu) = machine();
    let cores: f64 = nproc.parse().unwrap_or(1.0);
    println!(
        "bake: {cpu}, {nproc} cores, load {}; noise targets {targets:?}, budget {budget} s",
        load_average()
    );
    let dir = tempfile::tempdir().expect("a temporary folder");
    for name in scenes {
        let scene = match name.as_str() {
            "default" => Scene::default_scene(),
            "single_cloud" => {
                let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/single_cloud.toml");
                let text = std::fs::read_to_string(&path).expect("examples/single_cloud.toml");
                Scene::from_toml(&text, dir.path().to_path_buf()).expect("the example is valid")
            }
            other => panic!("CUMULUS_BENCH_BAKE_SCENES: {other:?} is neither default nor single_cloud"),
        };
        let t = Instant::now();
        let density = simulated(&scene, dir.path());
        let [x, y, z] = density.dims();
        println!("\n{name}: density {x}x{y}x{z} simulated in {:.1} s", t.elapsed().as_secs_f64());
        let base = light::Settings::from_scene(&scene);
        let fast = light::Settings { mode: LightMode::Fast, ..base.clone() };
        let mut seconds = Vec::new();
        let mut report: Option<LightReport> = None;
        for _ in 0..3 {
            let t = Instant::now();
            let lit = light::light(&density, &fast).expect("the fast mode runs");
            seconds.push(t.elapsed().as_secs_f64());
            report = Some(lit.report);
        }
        let report = report.expect("three runs");
        // The sweep marches every voxel of the density's box per direction
        // (every component at once).
        let voxel_directions = (x * y * z * report.directions) as f64;
        println!(
            "  fast: {:.2} s (median of 3), {} active voxels, sweep {:.2} s, {:.2e} voxel-directions/s/core",
            median(&seconds),
            report.active_voxels,
            report.sweep_seconds,
            voxel_directions / report.sweep_seconds / cores
        );
        for &noise in &targets {
            let s = light::Settings {
                mode: LightMode::PathTraced,
                bake: light::path_traced::BakeSettings { noise, time_budget: budget, ..base.bake },
                ..base.clone()
            };
            let t = Instant::now();
            let lit = light::light(&density, &s).expect("the bake runs");
            let wall = t.elapsed().as_secs_f64();
            let mut line = format!(
                "  path_traced to {:.1}%: {wall:.1} s ({:.2}x fast)",
                100.0 * noise,
                wall / median(&seconds)
            );
            if let Some(b) = lit.report.components.iter().find_map(|c| c.bake.as_ref()) {
                line += &format!(", {} {:.2}%", b.noise_of.name(), 100.0 * b.light_noise);
            }
            let mut seen = std::collections::BTreeSet::new();
            for c in &lit.report.components {
                let Some(b) = &c.bake else { continue };
                line += &format!(", {} {:.2}%", c.component, 100.0 * b.noise);
                // Components baked together share their photons: count each bake once.
                if seen.insert((b.photons, b.events)) {
                    line += &format!(
                        " [{} by {}, {:.2e} photons, {:.2e} events/s/core, {:.2e} crossings/s/core]",
                        format_args!("{:.1} s", b.seconds),
                        b.stopped_by,
                        b.photons as f64,
                        b.events as f64 / b.seconds / cores,
                        b.crossings as f64 / b.seconds / cores
                    );
                }
            }
            println!("{line}");
        }
    }
}
