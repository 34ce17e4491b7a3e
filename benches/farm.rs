//! `cargo bench --bench farm`: a cloud library's throughput through Slurm
//! against `cumulus run` of the same units in one process, same run.
//!
//! The library is `examples/library.toml` with `CUMULUS_BENCH_UNITS`
//! variants (default 8) on a `CUMULUS_BENCH_LATTICE` lattice (default the
//! example's 64,64,48; cells scaled to keep the domain). With
//! `CUMULUS_BENCH_KEEP=DIR` the farmed library's contact sheet and manifest
//! are copied there. One
//! process runs the units one after another, each using every core
//! (rayon); Slurm (the private single-node cluster of tests/slurm, as
//! root) runs one unit per core with one thread each. Printed: units per
//! hour each way, their ratio (the scheduler's overhead and the
//! parallelism's gain together), and the estimate for N such nodes –
//! units are independent, so throughput scales with nodes until the
//! shared filesystem or the controller is the limit.

#[path = "../tests/slurm/mod.rs"]
mod slurm;

use std::process::Command;
use std::time::{Duration, Instant};

fn main() {
    let units: usize = std::env::var("CUMULUS_BENCH_UNITS").ok().and_then(|s| s.parse().ok()).unwrap_or(8);
    let lattice: Vec<usize> = std::env::var("CUMULUS_BENCH_LATTICE")
        .unwrap_or_else(|_| "64,64,48".into())
        .split(',')
        .map(|s| s.trim().parse().expect("CUMULUS_BENCH_LATTICE is x,y,z"))
        .collect();
    let example =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/examples/library.toml")).unwrap();
    let scale = 64.0 / lattice[0] as f64;
    assert!(lattice.len() == 3, "CUMULUS_BENCH_LATTICE is x,y,z");
    let scene = example
        .replace("size = [64, 64, 48]", &format!("size = [{}, {}, {}]", lattice[0], lattice[1], lattice[2]))
        .replace("voxel_size = 60.0", &format!("voxel_size = {:?}", 60.0 * scale))
        .replace("origin = [-1890.0, -1890.0, 30.0]", &{
            let h = 60.0 * scale;
            let o = -(lattice[0] as f64 / 2.0 - 0.5) * h;
            format!("origin = [{o:?}, {o:?}, {:?}]", h / 2.0)
        })
        .replace("count = 24", &format!("count = {units}"));
    let root = tempfile::tempdir().unwrap();
    let (one, farmed) = (root.path().join("one"), root.path().join("farmed"));
    for d in [&one, &farmed] {
        std::fs::create_dir_all(d).unwrap();
        std::fs::write(d.join("library.toml"), &scene).unwrap();
    }
    let exe = env!("CARGO_BIN_EXE_cumulus");
    let start = Instant::now();
    let o = Command::new(exe).current_dir(&one).args(["run", "library.toml"]).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let one_seconds = start.elapsed().as_secs_f64();

    let slurm = slurm::Slurm::start(&root.path().join("slurm"));
    let scene_path = farmed.join("library.toml");
    let start = Instant::now();
    let o = slurm.command(exe).args(["farm", "slurm", "--submit"]).arg(&scene_path).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    slurm.wait_idle(Duration::from_secs(24 * 3600));
    let o = slurm.command(exe).args(["farm", "gather"]).arg(&scene_path).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let farm_seconds = start.elapsed().as_secs_f64();

    if let Ok(keep) = std::env::var("CUMULUS_BENCH_KEEP") {
        for f in ["library_contact.png", "library.manifest.json"] {
            std::fs::copy(farmed.join(f), std::path::Path::new(&keep).join(f)).unwrap();
        }
    }
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let per_hour = |s: f64| units as f64 * 3600.0 / s;
    println!(
        "library of {units} units at {}x{}x{} on one node of {cores} cores:",
        lattice[0], lattice[1], lattice[2]
    );
    println!("  one process (cumulus run): {one_seconds:.1} s, {:.0} units/hour", per_hour(one_seconds));
    println!(
        "  Slurm (farm slurm --submit .. gather): {farm_seconds:.1} s, {:.0} units/hour ({:.2}x the one process)",
        per_hour(farm_seconds),
        one_seconds / farm_seconds
    );
    for n in [10, 100] {
        println!("  estimate for {n} such nodes: {:.0} units/hour", n as f64 * per_hour(farm_seconds));
    }
}
