//! Issue 12: a run killed at any moment never leaves a broken file under a
//! target name, and the next run removes the temporaries the killed one left.
//!
//! `cumulus run` (the default scene made small, writing a frame every few
//! steps, so several files are written in turn) and `cumulus convert` (a
//! 64³ pyopenvdb file resampled to 249³, so the write takes a moment) are killed with SIGKILL
//! at seeded random moments spread over the command's measured duration
//! (the conversion resamples to 249³, a 32 MB output, about a second).
//! After each kill every target file present must be whole: `.vdb` files
//! open in python3-openvdb (every grid's metadata and tree), `.json` parses,
//! `.png` decodes. All tries share one folder, so a later try also overwrites
//! what an earlier one wrote. At the end the command runs once more to
//! completion in that folder, and no hidden file (`.cumulus-tmp-*`, or the
//! older `.NAME.PID.tmp`) may remain.
//!
//! `CUMULUS_KILL_TRIES` (default 12) and `CUMULUS_FUZZ_SEED` change the tries.

use crate::common;
use crate::{harness, mutate};

use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::{Duration, Instant};

use harness::*;
use mutate::SplitMix64;

fn tries() -> usize {
    std::env::var("CUMULUS_KILL_TRIES").ok().and_then(|s| s.parse().ok()).unwrap_or(12)
}

fn seed() -> u64 {
    std::env::var("CUMULUS_FUZZ_SEED").ok().and_then(|s| s.parse().ok()).unwrap_or(12)
}

fn limits() -> Limits {
    Limits::from_env(120)
}

/// Runs the command to completion; its wall time.
fn complete(args: &[String], dir: &Path) -> f64 {
    let a: Vec<&str> = args.iter().map(String::as_str).collect();
    let f = run_with_timeout(cumulus_command(&a, &limits()), limits().kill_after, dir, "complete");
    assert!(
        f.status.map(|s| s.success()) == Some(true),
        "cumulus {args:?} failed: {:?}\n{}",
        f.status,
        f.stderr
    );
    f.seconds
}

/// Starts the command, SIGKILLs its process group after `after`; whether
/// the kill came before the command finished on its own.
fn kill_after(args: &[String], after: Duration) -> bool {
    let a: Vec<&str> = args.iter().map(String::as_str).collect();
    let mut cmd = cumulus_command(&a, &limits());
    use std::os::unix::process::CommandExt;
    cmd.stdin(Stdio::null()).stdout(Stdio::null()).stderr(Stdio::null()).process_group(0);
    let mut child = cmd.spawn().unwrap();
    let start = Instant::now();
    while start.elapsed() < after {
        if child.try_wait().unwrap().is_some() {
            return false;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let killed = child.try_wait().unwrap().is_none();
    kill_group(child.id());
    let _ = child.wait();
    killed
}

/// Copies every non-hidden target file of `dir` into `snapshots/N/`, to be
/// checked after all tries (one Python for all of them).
fn snapshot(dir: &Path, snapshots: &Path, n: usize) -> Vec<PathBuf> {
    let to = snapshots.join(format!("try-{n:02}"));
    std::fs::create_dir_all(&to).unwrap();
    let mut copied = Vec::new();
    for name in list_dir(dir) {
        let p = dir.join(&name);
        if name.starts_with('.') || !p.is_file() || name == "scene.toml" {
            continue;
        }
        std::fs::copy(&p, to.join(&name)).unwrap();
        copied.push(to.join(&name));
    }
    copied
}

fn hidden(dir: &Path) -> Vec<String> {
    list_dir(dir).into_iter().filter(|n| n.starts_with('.')).collect()
}

/// Whether a copied target file is whole; `.vdb` files are left to Python.
fn check_other(p: &Path) -> Result<(), String> {
    let bytes = std::fs::read(p).map_err(|e| e.to_string())?;
    match p.extension().and_then(|e| e.to_str()) {
        Some("json") => {
            serde_json::from_slice::<serde_json::Value>(&bytes).map(|_| ()).map_err(|e| e.to_string())
        }
        Some("png") => image::load_from_memory(&bytes).map(|_| ()).map_err(|e| e.to_string()),
        Some("glb") => gltf::Gltf::from_slice(&bytes).map(|_| ()).map_err(|e| e.to_string()),
        _ => Ok(()),
    }
}

/// One campaign at a time: the kill moments are drawn from a duration
/// measured alone, and the two campaigns would slow each other down.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Runs the command to completion in `dir`, watching the folder: its wall
/// time and when the first hidden (temporary) file appeared, i.e. when the
/// first write began.
fn measure(args: &[String], dir: &Path) -> (f64, Option<f64>) {
    let a: Vec<&str> = args.iter().map(String::as_str).collect();
    let mut cmd = cumulus_command(&a, &limits());
    cmd.stdin(Stdio::null()).stdout(Stdio::null()).stderr(Stdio::null());
    let start = Instant::now();
    let mut child = cmd.spawn().unwrap();
    let mut first_write = None;
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if first_write.is_none() && !hidden(dir).is_empty() {
            first_write = Some(start.elapsed().as_secs_f64());
        }
        std::thread::sleep(Duration::from_millis(1));
    };
    assert!(status.success(), "cumulus {args:?} failed: {status:?}");
    (start.elapsed().as_secs_f64(), first_write)
}

/// The kill campaign for one command: `args` run in `dir`.
fn kill_campaign(name: &str, args: Vec<String>, dir: &Path, seed: u64) {
    let _alone = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let snapshots = dir.parent().unwrap().join(format!("{name}-snapshots"));
    // The measured duration, in a folder of its own (the kills' folder
    // starts empty, so the first kills find nothing there yet).
    let measure_dir = dir.parent().unwrap().join(format!("{name}-measure"));
    std::fs::create_dir_all(&measure_dir).unwrap();
    let measured_args: Vec<String> =
        args.iter().map(|a| a.replace(dir.to_str().unwrap(), measure_dir.to_str().unwrap())).collect();
    // The faster of two runs (the first one in a cold folder is slower),
    // and when the first write began in it.
    let (d1, w1) = measure(&measured_args, &measure_dir);
    let (d2, w2) = measure(&measured_args, &measure_dir);
    let (duration, first_write) = if d1 < d2 { (d1, w1.or(w2)) } else { (d2, w2.or(w1)) };
    let mut rng = SplitMix64::new(seed);
    let mut kills = 0;
    let mut files = Vec::new();
    let mut temporaries_seen = Vec::new();
    println!("{name}: complete run {duration:.2} s, first write at {first_write:.2?} s; {} tries", tries());
    for n in 0..tries() {
        // Up to 0.9 of the measured time (later runs in a warm folder are
        // a little faster, and a kill after the end tests nothing); every
        // other try from the moment the first write began, so that kills
        // also land inside writes, not only in the computing before them.
        let from = match first_write {
            Some(w) if n % 2 == 1 => (w / duration).min(0.85),
            _ => 0.02,
        };
        let at = rng.uniform(from, 0.9) * duration;
        let killed = kill_after(&args, Duration::from_secs_f64(at));
        kills += killed as usize;
        let copied = snapshot(dir, &snapshots, n);
        let tmp = hidden(dir);
        println!(
            "  try {n:2}: kill at {at:.2} s{}; {} target file(s), hidden now {tmp:?}",
            if killed { "" } else { " (it had finished)" },
            copied.len()
        );
        temporaries_seen.extend(tmp);
        files.extend(copied.into_iter().map(|p| (n, at, p)));
    }
    // The run to completion in the same folder: it must clean up after the
    // killed ones, and its own files are checked with the others.
    complete(&args, dir);
    let left = hidden(dir);
    files.extend(snapshot(dir, &snapshots, tries()).into_iter().map(|p| (tries(), duration, p)));
    let mut broken = Vec::new();
    let vdbs: Vec<PathBuf> = files
        .iter()
        .filter(|(_, _, p)| p.extension().map(|e| e == "vdb") == Some(true))
        .map(|(_, _, p)| p.clone())
        .collect();
    let mut vdb_results = check_with_python(&vdbs, false).into_iter();
    for (n, at, p) in &files {
        let r = if p.extension().map(|e| e == "vdb") == Some(true) {
            vdb_results.next().unwrap()
        } else {
            check_other(p)
        };
        if let Err(e) = r {
            let when = if *n == tries() {
                "the complete run".to_string()
            } else {
                format!("try {n} (kill at {at:.2} s)")
            };
            broken.push(format!("{when}: {} is broken: {e}", p.file_name().unwrap().to_string_lossy()));
        }
    }
    println!(
        "{name}: {} tries, {kills} killed mid-run, {} target files checked, {} broken; hidden files seen after kills: {}; after a complete run: {left:?}",
        tries(),
        files.len(),
        broken.len(),
        temporaries_seen.len()
    );
    for b in &broken {
        println!("BROKEN {b}");
    }
    assert!(kills > 0, "{name}: no try killed the command mid-run (measured {duration:.2} s)");
    assert!(broken.is_empty(), "{name}: {} broken file(s) under target names (listed above)", broken.len());
    assert!(left.is_empty(), "{name}: temporaries left after a complete run in the same folder: {left:?}");
}

#[test]
fn killed_runs_leave_whole_files_and_the_next_run_cleans_up() {
    let root = tempfile::tempdir().unwrap();
    let dir = root.path().join("run");
    std::fs::create_dir_all(&dir).unwrap();
    // A 48×48×24 lattice, 60 steps, a frame every 10: frames are written only
    // for outputs whose grids exist during the simulation, so a second
    // output with the density alone gets six frames; the final step writes
    // both `.vdb` outputs, the preview, the report and the glTF.
    let scene = common::small_default_scene([48, 48, 24], 50.0 * 128.0 / 48.0, 60, 2, [128, 64])
        .replacen("steps = 60", "steps = 60\nwrite_every = 10", 1)
        .replacen(
            "[[output.preview]]",
            "[[output.vdb]]\npath = \"frames.vdb\"\ngrids = [\"density\"]\n\n[[output.preview]]",
            1,
        );
    let scene_path = dir.join("scene.toml");
    std::fs::write(&scene_path, &scene).unwrap();
    let measure = root.path().join("run-measure");
    std::fs::create_dir_all(&measure).unwrap();
    std::fs::write(measure.join("scene.toml"), &scene).unwrap();
    kill_campaign("run", vec!["run".into(), scene_path.to_str().unwrap().into()], &dir, seed());
}

#[test]
fn killed_conversions_leave_whole_files_and_the_next_one_cleans_up() {
    let root = tempfile::tempdir().unwrap();
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/scripts/fuzz_bases.py");
    let o = std::process::Command::new(PYTHON)
        .arg(script)
        .arg(root.path())
        .args(["--medium", "64"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let dir = root.path().join("convert");
    std::fs::create_dir_all(&dir).unwrap();
    let input = root.path().join("medium.vdb").to_str().unwrap().to_string();
    let out = dir.join("out.vdb").to_str().unwrap().to_string();
    // Resampling to voxel size 0.125 makes a 249³ output (32 MB): the write
    // takes long enough for kills to land inside it.
    let args = vec!["convert".into(), input, out, "--voxel-size".into(), "0.125".into()];
    kill_campaign("convert", args, &dir, seed() + 1);
}
