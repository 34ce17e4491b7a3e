//! `cargo bench --bench vdb_io`: writing and reading an N³ cloud density grid
//! through cumulus (`vdb::write`, `vdb::read_scalar`) against the same work
//! through Debian's pyopenvdb (`/usr/bin/python3`, python3-openvdb), which sits
//! on the same libopenvdb. Target: cumulus within 1.1× of pyopenvdb. cumulus
//! reads in a worker process (`src/vdb/sandbox.rs`); the same read in-process
//! is timed too, for what the isolation costs (target: under 1.1×).
//!
//! Environment:
//! - `CUMULUS_BENCH_N` lattice size per axis (default 256; 64 for a smoke run);
//! - `CUMULUS_BENCH_REPS` timed repetitions per side (default 5; medians are reported);
//! - `CUMULUS_BENCH_WARMUP` untimed repetitions per side first (default 1);
//! - `CUMULUS_BENCH_COMPRESSION` cumulus's compression: blosc (default; what
//!   pyopenvdb's `vdb.write` uses, checked below), zip or none;
//! - `CUMULUS_BENCH_PYTHON` the interpreter (default /usr/bin/python3);
//! - `CUMULUS_BENCH_KEEP=1` keeps the temporary folder (raw field, both files).
//!
//! Both sides get bit-identical data: the field is generated here, written as
//! raw x-fastest f32 to a temporary folder and loaded by the Python side with
//! numpy. The Python process stays up and runs one operation per request, so
//! its start-up is never timed, and it times itself with `time.perf_counter`
//! around the OpenVDB calls only; the two sides alternate operation by
//! operation (and which goes first alternates by repetition) so machine noise
//! hits both. Afterwards each side reads the other's file and the two files
//! are compared (active voxels, bounding box, statistics, compression, every
//! voxel value); any difference aborts the benchmark.

use std::io::{BufRead, BufReader, Write};
use std::path::Path;
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};
use std::time::{Duration, Instant};

mod common;

use common::{machine, median};
use cumulus::grid::{Meta, Metadata, NamedGrid, ScalarGrid};
use cumulus::rng::SplitMix64;
use cumulus::vdb::{self, Compression, Region, WriteOptions};
use rayon::prelude::*;
use serde_json::Value;

fn env_usize(name: &str, default: usize) -> usize {
    match std::env::var(name) {
        Ok(s) => s.trim().parse().unwrap_or_else(|_| panic!("{name}={s:?} is not a whole number")),
        Err(_) => default,
    }
}

/// Blob placement only: a uniform draw in [lo, hi).
fn range(rng: &mut SplitMix64, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * rng.next_f64()
}

struct Blob {
    centre: [f64; 3],
    radius: f64,
    density: f64,
}

/// A cumulus-like density on an n³ lattice (unit cube, z up): a handful of
/// smooth overlapping puffs with compact support, a flat cloud base, and a
/// gentle internal modulation. Exactly 0 outside the puffs, so the VDB grid is
/// sparse (about an eighth of the voxels active) with many partly filled leaves.
fn cloud_density(n: usize) -> Vec<f32> {
    let mut rng = SplitMix64::new(0x00C0_FFEE_2024);
    let mut blobs = Vec::new();
    // One broad body and smaller turrets on top of it.
    blobs.push(Blob { centre: [0.5, 0.5, 0.42], radius: 0.30, density: 0.8 });
    for _ in 0..7 {
        let radius = range(&mut rng, 0.10, 0.20);
        let centre = [range(&mut rng, 0.25, 0.75), range(&mut rng, 0.25, 0.75), range(&mut rng, 0.45, 0.68)];
        blobs.push(Blob { centre, radius, density: range(&mut rng, 0.5, 1.0) });
    }
    let base = 0.22; // flat cloud base: nothing below
    let mut data = vec![0f32; n * n * n];
    let inv = 1.0 / n as f64;
    data.par_chunks_mut(n * n).enumerate().for_each(|(k, slab)| {
        let z = (k as f64 + 0.5) * inv;
        if z < base {
            return;
        }
        let base_fade = ((z - base) / 0.04).min(1.0);
        for j in 0..n {
            let y = (j as f64 + 0.5) * inv;
            for i in 0..n {
                let x = (i as f64 + 0.5) * inv;
                let mut d = 0.0;
                for b in &blobs {
                    let r2 =
                        ((x - b.centre[0]).powi(2) + (y - b.centre[1]).powi(2) + (z - b.centre[2]).powi(2))
                            / (b.radius * b.radius);
                    if r2 < 1.0 {
                        d += b.density * (1.0 - r2) * (1.0 - r2);
                    }
                }
                if d > 0.0 {
                    let wisp =
                        0.8 + 0.2 * (23.0 * x + 1.3).sin() * (19.0 * y + 0.7).sin() * (29.0 * z + 2.1).sin();
                    slab[i + n * j] = (d * base_fade * wisp).min(1.0) as f32;
                }
            }
        }
    });
    data
}

/// The long-running Python side (benches/vdb_io_pyopenvdb.py).
struct PySide {
    child: Child,
    stdin: ChildStdin,
    stdout: BufReader<ChildStdout>,
}

impl PySide {
    fn start(python: &str, raw: &Path, n: usize, voxel_size: f64, out: &Path) -> (PySide, Value) {
        let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("benches/vdb_io_pyopenvdb.py");
        let mut child = Command::new(python)
            .arg(&script)
            .arg(raw)
            .arg(n.to_string())
            .arg(format!("{voxel_size:?}"))
            .arg(out)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .unwrap_or_else(|e| panic!("cannot run {python} {}: {e}", script.display()));
        let stdin = child.stdin.take().unwrap();
        let stdout = BufReader::new(child.stdout.take().unwrap());
        let mut side = PySide { child, stdin, stdout };
        let hello = side.receive();
        (side, hello)
    }

    fn receive(&mut self) -> Value {
        let mut line = String::new();
        let got = self.stdout.read_line(&mut line).expect("reading from the Python side");
        if got == 0 {
            let status = self.child.wait().ok();
            panic!("the Python side exited ({status:?}); is python3-openvdb installed for /usr/bin/python3?");
        }
        let v: Value = serde_json::from_str(&line).unwrap_or_else(|e| panic!("bad reply {line:?}: {e}"));
        if let Some(err) = v.get("error") {
            panic!("Python side: {err}");
        }
        v
    }

    fn request(&mut self, cmd: &str) -> Value {
        writeln!(self.stdin, "{cmd}").and_then(|()| self.stdin.flush()).expect("writing to the Python side");
        self.receive()
    }

    fn timed(&mut self, op: &str) -> f64 {
        self.request(op)["ms"].as_f64().expect("reply without ms")
    }

    fn quit(mut self) {
        let _ = writeln!(self.stdin, "quit");
        drop(self.stdin);
        let _ = self.child.wait();
    }
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

/// The libopenvdb this binary links, from the shared library's file name.
fn cumulus_openvdb_version() -> String {
    std::fs::read_to_string("/proc/self/maps")
        .ok()
        .and_then(|maps| {
            maps.lines()
                .filter_map(|l| l.split_whitespace().nth(5))
                .find(|p| p.contains("libopenvdb.so"))
                .map(|p| p.rsplit('/').next().unwrap_or(p).trim_start_matches("libopenvdb.so.").to_string())
        })
        .unwrap_or_else(|| "?".into())
}

fn meta_str(info: &vdb::GridInfo, key: &str) -> String {
    match info.metadata.get(key) {
        Some(Meta::String(s)) => s.clone(),
        Some(other) => format!("{other:?}"),
        None => "(not recorded)".into(),
    }
}

fn main() {
    // `cargo bench` passes `--bench`; a filter argument has nothing to select here.
    let n = env_usize("CUMULUS_BENCH_N", 256);
    let reps = env_usize("CUMULUS_BENCH_REPS", 5).max(1);
    let warmup = env_usize("CUMULUS_BENCH_WARMUP", 1);
    let python = std::env::var("CUMULUS_BENCH_PYTHON").unwrap_or_else(|_| "/usr/bin/python3".into());
    let compression = match std::env::var("CUMULUS_BENCH_COMPRESSION").as_deref() {
        Err(_) | Ok("blosc") => Compression::Blosc,
        Ok("zip") => Compression::Zip,
        Ok("none") => Compression::None,
        Ok(other) => panic!("CUMULUS_BENCH_COMPRESSION={other:?}: use blosc, zip or none"),
    };
    assert!(n >= 8, "CUMULUS_BENCH_N must be at least 8");

    let (nproc, cpu) = machine();
    println!("vdb_io: {n}^3 float density, {reps} timed repetitions per side (+{warmup} warm-up), medians");
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    let load: Vec<&str> = load.split_whitespace().take(3).collect();
    println!("machine: nproc {nproc}, CPU {cpu}, load average {}", load.join(" "));

    // ---- the shared data -------------------------------------------------
    let dir = tempfile::tempdir().expect("temporary folder");
    let raw_path = dir.path().join("density.f32");
    let c_path = dir.path().join("cumulus.vdb");
    let p_path = dir.path().join("pyopenvdb.vdb");
    let voxel_size = 4000.0 / n as f64; // a 4 km cube of sky
    let data = cloud_density(n);
    let active_expected = data.iter().filter(|&&v| v != 0.0).count() as u64;
    let sum_expected: f64 = data.iter().map(|&v| v as f64).sum();
    {
        let bytes: Vec<u8> = data.iter().flat_map(|v| v.to_le_bytes()).collect();
        std::fs::write(&raw_path, bytes).expect("writing the raw field");
    }
    let grid = ScalarGrid::from_vec([n; 3], voxel_size, [0.0; 3], data).expect("grid");
    println!(
        "grid: {} active voxels of {} ({:.1}%), voxel size {voxel_size} m, sum {sum_expected:.1}",
        active_expected,
        n * n * n,
        100.0 * active_expected as f64 / (n * n * n) as f64
    );

    let (mut py, hello) = PySide::start(&python, &raw_path, n, voxel_size, &p_path);
    assert_eq!(
        hello["active_in_array"].as_u64(),
        Some(active_expected),
        "the Python side loaded different data"
    );
    println!(
        "pyopenvdb: {} (python {}, numpy {}, OpenVDB {}); cumulus links libopenvdb {}",
        hello["executable"].as_str().unwrap_or("?"),
        hello["python"].as_str().unwrap_or("?"),
        hello["numpy"].as_str().unwrap_or("?"),
        hello["pyopenvdb_library_version"]
            .as_array()
            .map(|v| v.iter().map(|x| x.to_string()).collect::<Vec<_>>().join("."))
            .unwrap_or_else(|| "?".into()),
        cumulus_openvdb_version()
    );

    let options = WriteOptions { compression, ..WriteOptions::default() };
    let no_meta = Metadata::new();
    let settle = Duration::from_millis(30); // let the other process's TBB workers go idle

    let cumulus_write = |g: &ScalarGrid| -> f64 {
        let _ = std::fs::remove_file(&c_path); // both sides write a fresh file (untimed)
        let grids = [NamedGrid::fog("density", g.clone())];
        let t = Instant::now();
        vdb::write(&c_path, &grids, &no_meta, &options).expect("cumulus write");
        let elapsed = ms(t.elapsed());
        drop(grids);
        elapsed
    };
    let cumulus_read = || -> f64 {
        let t = Instant::now();
        let back = vdb::read_scalar(&c_path, "density", Region::Active).expect("cumulus read");
        let elapsed = ms(t.elapsed());
        drop(back);
        elapsed
    };
    // The same read without a worker process (how cumulus read before it
    // isolated OpenVDB's reader): the baseline of what isolation costs.
    let in_process_read = || -> f64 {
        let t = Instant::now();
        let back = vdb::read_scalar_in_process_unprotected(&c_path, "density").expect("in-process read");
        let elapsed = ms(t.elapsed());
        drop(back);
        elapsed
    };

    let mut cw = Vec::new();
    let mut cr = Vec::new();
    let mut pw = Vec::new();
    let mut pr = Vec::new();
    let mut ir = Vec::new();
    for rep in 0..warmup + reps {
        let timed = rep >= warmup;
        // Alternate which side goes first.
        let (w1, w2, r1, r2);
        if rep % 2 == 0 {
            w1 = cumulus_write(&grid);
            std::thread::sleep(settle);
            w2 = py.timed("write");
            std::thread::sleep(settle);
            r1 = cumulus_read();
            std::thread::sleep(settle);
            r2 = py.timed("read");
        } else {
            w2 = py.timed("write");
            std::thread::sleep(settle);
            w1 = cumulus_write(&grid);
            std::thread::sleep(settle);
            r2 = py.timed("read");
            std::thread::sleep(settle);
            r1 = cumulus_read();
        }
        std::thread::sleep(settle);
        let r3 = in_process_read();
        std::thread::sleep(settle);
        eprintln!(
            "  {} {}: cumulus write {w1:8.2} read {r1:8.2} (in-process {r3:8.2}) | pyopenvdb write {w2:8.2} read {r2:8.2} ms",
            if timed { "rep" } else { "warm-up" },
            if timed { rep - warmup + 1 } else { rep + 1 }
        );
        if timed {
            cw.push(w1);
            cr.push(r1);
            pw.push(w2);
            pr.push(r2);
            ir.push(r3);
        }
    }

    // ---- both files must hold the same grid ------------------------------
    let mut problems = Vec::new();
    let ic = vdb::inspect(&c_path, true).expect("inspecting cumulus's file");
    let ip = vdb::inspect(&p_path, true).expect("inspecting pyopenvdb's file");
    let (gc, gp) = (&ic.grids[0], &ip.grids[0]);
    if ic.grids.len() != 1 || ip.grids.len() != 1 {
        problems.push(format!("grid counts differ: {} vs {}", ic.grids.len(), ip.grids.len()));
    }
    let compression_c = meta_str(gc, "file_compression");
    let compression_p = meta_str(gp, "file_compression");
    for (what, a, b) in [
        ("name", gc.name.clone(), gp.name.clone()),
        ("value type", gc.value_type.clone(), gp.value_type.clone()),
        ("class", format!("{:?}", gc.class), format!("{:?}", gp.class)),
        ("compression", compression_c.clone(), compression_p.clone()),
        ("half float", gc.half_float.to_string(), gp.half_float.to_string()),
        ("active voxels", gc.active_voxels.to_string(), gp.active_voxels.to_string()),
        ("bbox", format!("{:?}", gc.bbox), format!("{:?}", gp.bbox)),
        ("index to world", format!("{:?}", gc.index_to_world), format!("{:?}", gp.index_to_world)),
        ("background", gc.background.to_string(), gp.background.to_string()),
        ("stats", format!("{:?}", gc.stats), format!("{:?}", gp.stats)),
    ] {
        if a != b {
            problems.push(format!("{what}: cumulus {a}, pyopenvdb {b}"));
        }
    }
    if gc.active_voxels != active_expected {
        problems.push(format!(
            "cumulus's file has {} active voxels, the field {active_expected}",
            gc.active_voxels
        ));
    }
    // Every voxel of pyopenvdb's file against the field, through cumulus...
    let hi = [n as i32 - 1; 3];
    let from_py =
        vdb::read_scalar(&p_path, "density", Region::Bounds([0; 3], hi)).expect("reading pyopenvdb's file");
    let mismatches =
        from_py.data().iter().zip(grid.data()).filter(|(a, b)| a.to_bits() != b.to_bits()).count();
    if mismatches != 0 {
        problems
            .push(format!("pyopenvdb's file differs from the field at {mismatches} voxels (axis order?)"));
    }
    drop(from_py);
    // ...and every voxel of cumulus's file against the field, through pyopenvdb.
    let v = py.request(&format!("verify {}", c_path.display()));
    if v["equal"].as_bool() != Some(true) {
        problems.push(format!("pyopenvdb reads cumulus's file differently at {} voxels", v["mismatches"]));
    }
    // The timed reads loaded the same region on both sides.
    let last_py_read = py.request("read");
    let c_back = vdb::read_scalar(&c_path, "density", Region::Active).expect("cumulus read");
    let py_shape: Vec<usize> = last_py_read["shape"]
        .as_array()
        .map(|a| a.iter().filter_map(|x| x.as_u64()).map(|x| x as usize).collect())
        .unwrap_or_default();
    if py_shape != c_back.dims().to_vec() {
        problems.push(format!("read regions differ: cumulus {:?}, pyopenvdb {:?}", c_back.dims(), py_shape));
    }
    drop(c_back);
    py.quit();

    let size_c = std::fs::metadata(&c_path).map(|m| m.len()).unwrap_or(0);
    let size_p = std::fs::metadata(&p_path).map(|m| m.len()).unwrap_or(0);

    // ---- report ----------------------------------------------------------
    let total = |w: &[f64], r: &[f64]| -> Vec<f64> { w.iter().zip(r).map(|(a, b)| a + b).collect() };
    let rows = [
        ("write", median(&cw), median(&pw)),
        ("read", median(&cr), median(&pr)),
        ("write+read", median(&total(&cw, &cr)), median(&total(&pw, &pr))),
    ];
    println!();
    println!(
        "active voxels: {} (cumulus file) / {} (pyopenvdb file); bbox {:?}",
        gc.active_voxels, gp.active_voxels, gc.bbox
    );
    println!("file size:     cumulus {size_c} B, pyopenvdb {size_p} B");
    println!("compression:   cumulus {compression_c:?} (asked for {compression:?}), pyopenvdb {compression_p:?} (vdb.write default)");
    println!(
        "voxel check:   {}",
        if problems.is_empty() { "both files hold identical grids (every voxel compared)" } else { "FAILED" }
    );
    println!();
    println!("| operation  | cumulus ms | pyopenvdb ms | ratio (cumulus/pyopenvdb) |");
    println!("|------------|-----------:|-------------:|--------------------------:|");
    for (op, c, p) in rows {
        println!("| {op:<10} | {c:>10.2} | {p:>12.2} | {:>25.3} |", c / p);
    }
    let ratio = rows[2].1 / rows[2].2;
    let isolated: Vec<f64> = cr.iter().zip(&ir).map(|(c, i)| c / i).collect();
    println!();
    println!(
        "read by a worker process {:.2} ms vs in-process (unprotected) {:.2} ms: isolation costs {:.3}x (per repetition {:.3}..{:.3}; target under 1.1x)",
        median(&cr),
        median(&ir),
        median(&cr) / median(&ir),
        isolated.iter().cloned().fold(f64::INFINITY, f64::min),
        isolated.iter().cloned().fold(0.0, f64::max),
    );
    // Spread of the per-repetition ratios (cumulus and pyopenvdb ran back to back).
    let mut per_rep: Vec<f64> = total(&cw, &cr).iter().zip(total(&pw, &pr)).map(|(c, p)| c / p).collect();
    per_rep.sort_by(|a, b| a.partial_cmp(b).unwrap());
    println!(
        "per-repetition write+read ratios: min {:.3}, median {:.3}, max {:.3}",
        per_rep[0],
        median(&per_rep),
        per_rep[per_rep.len() - 1]
    );
    println!();
    println!("total ratio {ratio:.3}: {} the 1.1x target", if ratio <= 1.1 { "within" } else { "OUTSIDE" });

    if !problems.is_empty() {
        eprintln!("\nthe two sides did not do the same work:");
        for p in &problems {
            eprintln!("  - {p}");
        }
        drop(dir);
        std::process::exit(1);
    }
    if std::env::var_os("CUMULUS_BENCH_KEEP").is_some() {
        println!("kept {}", dir.keep().display());
    }
}
