//! `cargo bench --bench light`: the light stage (`light::light`) on an
//! optically thick test cloud at n³ for 1–4 SH bands, fast and converged
//! modes, against a streaming floor measured in the same run. Targets (the
//! first issue): peak memory under 2 GB; for today's, see below.
//!
//! The cloud is `light::accuracy::sphere(n, 20)`: a sphere of radius 0.4·n
//! with a smooth edge and optical diameter τ = 20 through its centre, voxel
//! size 1. The settings are every effect (`Effects::all()`: direct sun,
//! forward and backward scattering, sky, ground — so three components are
//! solved: sun, sky zenith, sky horizon), albedo 0.99999 and g 0.8 (the
//! default scene's cloud), δ-M as `CUMULUS_BENCH_DELTA_M` says, 64 directions,
//! tolerance 1e-3, threshold 0, sun along normalize(0.4, −0.3, 0.87), white
//! sun, sky zenith (0.1, 0.16, 0.32), horizon (0.3, 0.36, 0.45), ground
//! albedo 0.3; only `bands` and `mode` vary.
//!
//! The floor is one streaming pass over the output's size: allocating and
//! filling, in parallel with rayon, a `Vec<f32>` of bands² × 3 components ×
//! n³ values (the SH coefficients every component writes), so it counts the
//! page faults of fresh memory as the light stage's own output does. It is
//! the least work any method producing that output could do; each
//! configuration's time is printed as a multiple of it ("×floor"), the floor
//! of the same n and band count, measured just before the configuration (so
//! under the same machine load).
//!
//! Targets (issue 30): the fast mode at 128³ with 3 bands ≤ 0.5 s; the
//! converged mode at 128³ with 3 bands ≤ 60 s, an accelerated sweep at most
//! 2× a plain one (the progress line gives each component's transport and
//! diffusion seconds per sweep); the default scene's fast light ≤ 0.15 s
//! with a peak memory ≤ 1.5× its SH grids. The default scene (a sparse
//! grid) is run first: `cumulus run` of the built-in scene in a temporary
//! folder (about 40 s), then its density lit `CUMULUS_BENCH_REPS` times,
//! against a floor of reading the density and writing the light it holds
//! (`CUMULUS_BENCH_DEFAULT_SCENE=0` leaves it out). Throughput is printed
//! as voxel-directions per second per core (lattice voxels × 64
//! directions / (seconds × threads)) for the sphere and the default scene.
//!
//! Times: the fast mode is the median of `CUMULUS_BENCH_REPS` calls (wall
//! time around `light::light`, which includes its input check, the active
//! voxel list and the negative-lobe scan); per component the median of the
//! `LightReport` timers over the same calls, and "other" is the median over
//! the calls of the wall time minus the components' sum (the input check,
//! cropping the grid to the cloud's box and the output back, the active
//! voxel list, the negative-lobe scan). The converged mode (which starts from the fast
//! mode's result, per component) runs once, and reports per component the
//! iterations and the estimated remaining error
//! (`report.components[i].convergence`); a progress line goes to stderr as
//! each configuration finishes.
//!
//! Memory: the process's peak RSS (VmHWM) per configuration, reset through
//! /proc/self/clear_refs just before it (after its floor's buffer is freed),
//! so it is the configuration's own peak plus what the process already held
//! (the density grid, n³ × 4 B). The SH output's raw size (bands² × 3 × n³ ×
//! 4 B; `Lit` also holds one optical depth per voxel and component) is
//! printed beside it. Nothing is asserted.
//!
//! Environment:
//! - `CUMULUS_BENCH_SIZES` lattice sizes per axis (default `64,128`);
//! - `CUMULUS_BENCH_BANDS` SH band counts (default `1,2,3,4`);
//! - `CUMULUS_BENCH_MODES` `fast`, `converged` or both (default `fast,converged`);
//! - `CUMULUS_BENCH_REPS` fast-mode calls per configuration (default 3);
//! - `CUMULUS_BENCH_FLOOR_REPS` floor passes per configuration (default 5);
//! - `CUMULUS_BENCH_DELTA_M` `on` (default) or `off`: δ-M truncation;
//! - `CUMULUS_BENCH_MC_PATHS` Monte Carlo paths per voxel of the accuracy
//!   table at the end (`cumulus light-accuracy` at the same albedo and g,
//!   both modes with and without δ-M; default 512, 0 leaves it out);
//! - `CUMULUS_BENCH_MAX_ITERATIONS` the converged mode's `max_iterations`
//!   (default 200, the scene default); a converged run stopped by it is
//!   marked "NOT converged".
//!
//! All fast configurations run first, then the converged ones (the slow part).
//! On the 2-core development machine the default run took 7 min 46 s (load
//! average 3–4 from other work): the fast configurations 35 s, the converged
//! ones at 64³ 7–13 s each and at 128³ 56 s (1 band) to 155 s (4 bands) each.
//! `CUMULUS_BENCH_MODES=fast` is the quick run; `CUMULUS_BENCH_MAX_ITERATIONS`
//! shortens the converged one (about 15 iterations per component reach the
//! tolerance here, so a lower cap leaves them not converged).

use std::time::Instant;

mod common;

use common::{load_average, machine, median, mib, reset_peak_rss, vm_bytes};
use cumulus::grid::ScalarGrid;
use cumulus::light::{self, accuracy, Effects, Settings};
use cumulus::scene::LightMode;
use glam::Vec3;
use rayon::prelude::*;

/// Light components `Effects::all()` solves (sun, sky zenith, sky horizon).
const COMPONENTS: usize = 3;
/// The targets.
const TARGET_SECONDS: f64 = 0.5;
const CONVERGED_TARGET_SECONDS: f64 = 60.0;
const DEFAULT_TARGET_SECONDS: f64 = 0.15;
const TARGET_BYTES: f64 = 2e9;

fn env_usize(name: &str, default: usize) -> usize {
    match std::env::var(name) {
        Ok(s) => s.trim().parse().unwrap_or_else(|_| panic!("{name}={s:?} is not a whole number")),
        Err(_) => default,
    }
}

fn env_list(name: &str, default: &str) -> Vec<String> {
    let s = std::env::var(name).unwrap_or_else(|_| default.to_string());
    s.split(',').map(|p| p.trim().to_string()).filter(|p| !p.is_empty()).collect()
}

fn env_numbers(name: &str, default: &str) -> Vec<usize> {
    env_list(name, default)
        .iter()
        .map(|p| p.parse().unwrap_or_else(|_| panic!("{name}: {p:?} is not a whole number")))
        .collect()
}

fn modes() -> Vec<LightMode> {
    env_list("CUMULUS_BENCH_MODES", "fast,converged")
        .iter()
        .map(|m| match m.as_str() {
            "fast" => LightMode::Fast,
            "converged" => LightMode::Converged,
            other => panic!("CUMULUS_BENCH_MODES: {other:?} is neither fast nor converged"),
        })
        .collect()
}

/// The default scene's cloud.
const ALBEDO: f32 = 0.99999;
const G: f32 = 0.8;

fn delta_m() -> bool {
    match std::env::var("CUMULUS_BENCH_DELTA_M").as_deref() {
        Err(_) | Ok("on") => true,
        Ok("off") => false,
        Ok(other) => panic!("CUMULUS_BENCH_DELTA_M: on or off, not {other}"),
    }
}

fn settings(bands: usize, mode: LightMode, max_iterations: usize) -> Settings {
    Settings {
        effects: Effects::all(),
        bands,
        albedo: ALBEDO,
        g: G,
        mode,
        directions: 64,
        tolerance: 1e-3,
        max_iterations,
        // It times the iterations; an unconverged run is still a measurement.
        allow_unconverged: true,
        delta_m: delta_m(),
        threshold: 0.0,
        sun: Vec3::new(0.4, -0.3, 0.87).normalize(),
        sun_color: [1.0; 3],
        sky_zenith: [0.1, 0.16, 0.32],
        sky_horizon: [0.3, 0.36, 0.45],
        ground_albedo: 0.3,
        bake: Default::default(),
    }
}

/// Values of the SH output: bands² coefficients × components × voxels.
fn output_values(n: usize, bands: usize) -> usize {
    bands * bands * COMPONENTS * n * n * n
}

/// One streaming pass: allocate and fill `len` floats in parallel; seconds.
fn floor_pass(len: usize) -> f64 {
    let start = Instant::now();
    let mut v: Vec<f32> = Vec::with_capacity(len);
    (0..len).into_par_iter().map(|i| (i & 1023) as f32).collect_into_vec(&mut v);
    std::hint::black_box(&v[len / 2]);
    let s = start.elapsed().as_secs_f64();
    drop(v);
    s
}

struct ComponentResult {
    name: &'static str,
    seconds: f64,
    iterations: Option<usize>,
    estimated_error: Option<f64>,
    converged: Option<bool>,
    /// The converged iteration's last change and estimated spectral radius.
    residual_rho: Option<(f64, f64)>,
    /// Its seconds in the transport sweeps and in the diffusion solves,
    /// and the solves' conjugate-gradient iterations.
    solve: Option<(f64, f64, usize)>,
}

struct Measured {
    n: usize,
    bands: usize,
    mode: LightMode,
    runs: usize,
    seconds: f64,
    seconds_lo: f64,
    seconds_hi: f64,
    /// The fast sweep of every component at once (the converged mode's start).
    sweep: f64,
    components: Vec<ComponentResult>,
    /// Wall time outside the component timers, median over the calls.
    other: f64,
    floor: f64,
    floor_lo: f64,
    floor_hi: f64,
    peak_rss: Option<u64>,
    peak_is_own: bool,
    active_voxels: usize,
}

impl Measured {
    fn ratio(&self) -> f64 {
        self.seconds / self.floor
    }
    fn joined<T>(&self, f: impl Fn(&ComponentResult) -> Option<T>, show: impl Fn(T) -> String) -> String {
        let parts: Vec<String> = self.components.iter().filter_map(|c| f(c).map(&show)).collect();
        if parts.is_empty() {
            "–".into()
        } else {
            parts.join(" / ")
        }
    }
    fn iterations(&self) -> String {
        self.joined(
            |c| c.iterations.map(|i| (i, c.converged.unwrap_or(true))),
            |(i, ok)| {
                if ok {
                    i.to_string()
                } else {
                    format!("{i}!")
                }
            },
        )
    }
    fn errors(&self) -> String {
        self.joined(|c| c.estimated_error, |e| format!("{e:.1e}"))
    }
}

fn measure(
    density: &ScalarGrid,
    n: usize,
    bands: usize,
    mode: LightMode,
    reps: usize,
    floor_reps: usize,
    max_iterations: usize,
) -> Measured {
    // The floor first, under the same load, and freed before the peak reset.
    let floors: Vec<f64> = (0..floor_reps).map(|_| floor_pass(output_values(n, bands))).collect();
    let (floor_lo, floor_hi) = min_max(&floors);

    let s = settings(bands, mode, max_iterations);
    let runs = if mode == LightMode::Fast { reps } else { 1 };
    let peak_is_own = reset_peak_rss();
    let mut walls = Vec::with_capacity(runs);
    let mut per_component: Vec<Vec<f64>> = Vec::new();
    let mut others = Vec::with_capacity(runs);
    let mut sweeps = Vec::with_capacity(runs);
    let mut last = None;
    for _ in 0..runs {
        let start = Instant::now();
        let lit = light::light(density, &s).expect("the light stage runs");
        let wall = start.elapsed().as_secs_f64();
        walls.push(wall);
        sweeps.push(lit.report.sweep_seconds);
        others.push(
            wall - lit.report.sweep_seconds - lit.report.components.iter().map(|c| c.seconds).sum::<f64>(),
        );
        per_component.resize(lit.report.components.len(), Vec::new());
        for (v, c) in per_component.iter_mut().zip(&lit.report.components) {
            v.push(c.seconds);
        }
        std::hint::black_box(&lit.components[0].1.diffuse[lit.components[0].1.diffuse.len() / 2]);
        last = Some(lit.report);
        // `lit` (the SH output) is dropped here, before the next call.
    }
    let peak_rss = vm_bytes("VmHWM:");
    let report = last.expect("at least one run");
    let components = report
        .components
        .iter()
        .zip(&per_component)
        .map(|(c, secs)| ComponentResult {
            name: c.component,
            seconds: median(secs),
            iterations: c.convergence.as_ref().map(|v| v.iterations),
            estimated_error: c.convergence.as_ref().map(|v| v.estimated_error),
            converged: c.convergence.as_ref().map(|v| v.converged),
            residual_rho: c.convergence.as_ref().map(|v| (v.residual, v.rho)),
            solve: c
                .convergence
                .as_ref()
                .map(|v| (v.sweep_seconds, v.diffusion_seconds, v.diffusion_iterations)),
        })
        .collect();
    let (seconds_lo, seconds_hi) = min_max(&walls);
    Measured {
        n,
        bands,
        mode,
        runs,
        seconds: median(&walls),
        seconds_lo,
        seconds_hi,
        components,
        sweep: median(&sweeps),
        other: median(&others),
        floor: median(&floors),
        floor_lo,
        floor_hi,
        peak_rss,
        peak_is_own,
        active_voxels: report.active_voxels,
    }
}

fn min_max(v: &[f64]) -> (f64, f64) {
    v.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), x| (l.min(*x), h.max(*x)))
}

fn main() {
    // `cargo bench` passes `--bench`; a filter argument has nothing to select here.
    let sizes = env_numbers("CUMULUS_BENCH_SIZES", "64,128");
    let bands = env_numbers("CUMULUS_BENCH_BANDS", "1,2,3,4");
    let modes = modes();
    let reps = env_usize("CUMULUS_BENCH_REPS", 3).max(1);
    let floor_reps = env_usize("CUMULUS_BENCH_FLOOR_REPS", 5).max(1);
    let max_iterations = env_usize("CUMULUS_BENCH_MAX_ITERATIONS", 200).max(1);
    assert!(!sizes.is_empty() && sizes.iter().all(|&n| n >= 4), "CUMULUS_BENCH_SIZES: sizes of at least 4");
    assert!(
        !bands.is_empty() && bands.iter().all(|b| (1..=light::sh::MAX_BANDS).contains(b)),
        "CUMULUS_BENCH_BANDS: band counts 1..={}",
        light::sh::MAX_BANDS
    );
    assert!(!modes.is_empty(), "CUMULUS_BENCH_MODES: at least one mode");
    // The default scene first, so that its peak memory is over a process
    // that holds only its density.
    let default = (env_usize("CUMULUS_BENCH_DEFAULT_SCENE", 1) > 0).then(|| default_scene(reps, floor_reps));
    let (nproc, cpu) = machine();
    println!(
        "light: sphere(n, tau = 20), all effects (3 components), albedo {ALBEDO}, g {G}, delta-M {}, 64 directions, \
         tolerance 1e-3, max_iterations {max_iterations}; n^3 lattices {sizes:?}, bands {bands:?}, \
         modes {:?}; fast = median of {reps} calls, converged = 1 call; floor = median of {floor_reps} \
         parallel allocate+fill passes over bands^2 x 3 x n^3 f32",
        if delta_m() { "on" } else { "off" },
        modes.iter().map(|m| m.name()).collect::<Vec<_>>()
    );

    let t0 = Instant::now();
    let densities: Vec<(usize, ScalarGrid)> = sizes.iter().map(|&n| (n, accuracy::sphere(n, 20.0))).collect();
    let mut results: Vec<Measured> = Vec::new();
    // Fast first (quick), then converged (slow).
    let mut ordered_modes = modes.clone();
    ordered_modes.sort_by_key(|m| (*m == LightMode::Converged) as u8);
    for &mode in &ordered_modes {
        for (n, density) in &densities {
            for &b in &bands {
                let t = Instant::now();
                let m = measure(density, *n, b, mode, reps, floor_reps, max_iterations);
                let mut line = format!(
                    "  {n}^3, {b} bands, {}: {:.3} s ({:.1}x floor; sweep {:.3} s, {}",
                    mode.name(),
                    m.seconds,
                    m.ratio(),
                    m.sweep,
                    m.components
                        .iter()
                        .map(|c| format!("{} {:.3} s", c.name, c.seconds))
                        .collect::<Vec<_>>()
                        .join(", ")
                );
                if mode == LightMode::Converged {
                    line += &format!("; iterations {}, est. error {}", m.iterations(), m.errors());
                    line += &format!(
                        "; per accelerated sweep: transport {}, diffusion solve {} (CG iterations {})",
                        m.joined(
                            |c| c.solve.zip(c.iterations),
                            |((s, _, _), i)| format!("{:.3} s", s / i as f64)
                        ),
                        m.joined(
                            |c| c.solve.zip(c.iterations),
                            |((_, d, _), i)| format!("{:.3} s", d / i as f64)
                        ),
                        m.joined(|c| c.solve, |(_, _, n)| n.to_string()),
                    );
                }
                eprintln!(
                    "{line}); configuration took {:.1} s, {:.0} s so far",
                    t.elapsed().as_secs_f64(),
                    t0.elapsed().as_secs_f64()
                );
                results.push(m);
            }
        }
    }

    // ---- machine -----------------------------------------------------------
    println!();
    println!(
        "machine: nproc {nproc}, CPU {cpu}, rayon threads {}, load average {}",
        rayon::current_num_threads(),
        load_average()
    );

    // ---- main table --------------------------------------------------------
    let fmt_rss = |m: &Measured| {
        m.peak_rss
            .map(|b| format!("{:.0}{}", mib(b as f64), if m.peak_is_own { "" } else { " (process peak)" }))
            .unwrap_or_else(|| "?".into())
    };
    println!();
    println!("| lattice | bands | mode | seconds | ×floor | iterations | est. error | peak RSS MiB |");
    println!("|---------|------:|------|--------:|-------:|-----------:|-----------:|-------------:|");
    for m in &results {
        println!(
            "| {}³ | {} | {} | {:.3} | {:.1}× | {} | {} | {} |",
            m.n,
            m.bands,
            m.mode.name(),
            m.seconds,
            m.ratio(),
            m.iterations(),
            m.errors(),
            fmt_rss(m)
        );
    }
    println!(
        "(iterations and est. error per component: sun / sky_zenith / sky_horizon; \"!\" = stopped by \
         max_iterations {max_iterations} before the tolerance; peak RSS target {:.0} MiB = 2 GB)",
        mib(TARGET_BYTES)
    );

    // ---- per component -----------------------------------------------------
    println!();
    println!(
        "| lattice | bands | mode | sweep s | sun s | sky_zenith s | sky_horizon s | other s | floor s | \
         SH output MiB | active voxels |"
    );
    println!("|---------|------:|------|------:|------:|-------------:|--------------:|--------:|--------:|------:|------:|");
    for m in &results {
        let comp = |name: &str| {
            m.components
                .iter()
                .find(|c| c.name == name)
                .map(|c| format!("{:.3} ({:.0}%)", c.seconds, 100.0 * c.seconds / m.seconds))
                .unwrap_or_else(|| "–".into())
        };
        println!(
            "| {}³ | {} | {} | {:.3} ({:.0}%) | {} | {} | {} | {:.3} ({:.0}%) | {:.4} | {:.1} | {} |",
            m.n,
            m.bands,
            m.mode.name(),
            m.sweep,
            100.0 * m.sweep / m.seconds,
            comp("sun"),
            comp("sky_zenith"),
            comp("sky_horizon"),
            m.other,
            100.0 * m.other / m.seconds,
            m.floor,
            mib(4.0 * output_values(m.n, m.bands) as f64),
            m.active_voxels
        );
    }
    println!(
        "(sweep: the fast sweep of all three components at once; component seconds: their converged \
         iterations; both from the LightReport timers, median over the calls; \"other\" = wall − sweep − components \
         per call, median: input check, crop to the cloud's box and back, active-voxel list, negative-lobe scan; SH output = bands² × 3 components × n³ × 4 B)"
    );
    println!();
    for m in &results {
        let cells = (m.n * m.n * m.n) as f64;
        println!(
            "{}³ {} bands {}: {} call(s), range {:.3}..{:.3} s, {:.1} ns/voxel/component; floor range \
             {:.4}..{:.4} s ({:.1} GB/s written)",
            m.n,
            m.bands,
            m.mode.name(),
            m.runs,
            m.seconds_lo,
            m.seconds_hi,
            m.seconds * 1e9 / (cells * COMPONENTS as f64),
            m.floor_lo,
            m.floor_hi,
            4.0 * output_values(m.n, m.bands) as f64 / m.floor / 1e9
        );
        if m.mode == LightMode::Converged {
            let parts: Vec<String> = m
                .components
                .iter()
                .filter_map(|c| {
                    c.residual_rho.map(|(r, rho)| format!("{} last change {r:.2e}, rho {rho:.3}", c.name))
                })
                .collect();
            println!("    {}", parts.join("; "));
        }
    }

    // ---- verdicts ----------------------------------------------------------
    println!();
    match results.iter().find(|m| m.n == 128 && m.bands == 3 && m.mode == LightMode::Fast) {
        Some(m) => println!(
            "fast 128³ 3 bands: {:.3} s — {} the < {TARGET_SECONDS} s target ({:.1}× floor)",
            m.seconds,
            if m.seconds < TARGET_SECONDS { "MEETS" } else { "MISSES" },
            m.ratio()
        ),
        None => {
            println!("(fast 128³ with 3 bands not among the configurations: no verdict on the {TARGET_SECONDS} s target)")
        }
    }
    if let Some(worst) = results.iter().filter(|m| m.peak_rss.is_some()).max_by_key(|m| m.peak_rss) {
        let b = worst.peak_rss.unwrap() as f64;
        let over: Vec<String> = results
            .iter()
            .filter(|m| m.peak_rss.is_some_and(|p| p as f64 >= TARGET_BYTES))
            .map(|m| format!("{}³ {} bands {}", m.n, m.bands, m.mode.name()))
            .collect();
        println!(
            "largest peak RSS: {:.0} MiB ({}³ {} bands {}) — {} the 2 GB target{}",
            mib(b),
            worst.n,
            worst.bands,
            worst.mode.name(),
            if b < TARGET_BYTES { "within" } else { "OVER" },
            if over.is_empty() { String::new() } else { format!(" (over: {})", over.join(", ")) }
        );
    }
    if let Some(m) = results.iter().find(|m| m.n == 128 && m.bands == 3 && m.mode == LightMode::Converged) {
        println!(
            "converged 128³ 3 bands: {:.1} s — {} the ≤ {CONVERGED_TARGET_SECONDS} s target",
            m.seconds,
            if m.seconds <= CONVERGED_TARGET_SECONDS { "MEETS" } else { "MISSES" }
        );
    }
    if let Some(m) = results.iter().find(|m| m.n == 128 && m.bands == 3 && m.mode == LightMode::Fast) {
        println!(
            "dense grid (the sphere, 128³, 3 bands): {:.1} M voxel-directions per second per core \
             (n³ × 64 directions / (fast seconds × {} cores))",
            (m.n * m.n * m.n * 64) as f64 / (m.seconds * rayon::current_num_threads() as f64) / 1e6,
            rayon::current_num_threads()
        );
    }
    for line in default.iter().flatten() {
        println!("{line}");
    }
    accuracy_table(env_usize("CUMULUS_BENCH_MC_PATHS", 512));
    println!("total {:.1} s; load average now {}", t0.elapsed().as_secs_f64(), load_average());
}

/// The default scene's fast light (a sparse grid): its density from
/// `cumulus run` of the built-in scene, in a temporary folder, lit with
/// the scene's own settings; against a floor of one pass that reads the
/// density and writes the light held (bands² × 3 components per voxel with
/// medium); the peak memory of the calls against the SH grids as written
/// (bands² × 3 components × the lattice, 4 B each).
fn default_scene(reps: usize, floor_reps: usize) -> Vec<String> {
    use cumulus::grid::frame::FrameChoice;
    let mut lines = vec![String::new()];
    let dir = tempfile::tempdir().expect("a temporary folder");
    let t = Instant::now();
    let status = std::process::Command::new(env!("CARGO_BIN_EXE_cumulus"))
        .arg("run")
        .current_dir(dir.path())
        .stdout(std::process::Stdio::null())
        .status()
        .expect("cumulus runs");
    assert!(status.success(), "cumulus run of the default scene failed");
    eprintln!("  default scene simulated in {:.1} s", t.elapsed().as_secs_f64());
    let path = dir.path().join("cumulus_default.vdb");
    let info = cumulus::vdb::inspect(&path, false).expect("the default scene's file");
    let frame = FrameChoice::default().resolve(&info.metadata).expect("its frame");
    let density = cumulus::lit_file::read_density(&path, &info, "density", &frame).expect("its density");
    let scene = cumulus::scene::Scene::default_scene();
    let s = Settings::from_scene(&scene);
    let k = s.bands * s.bands;
    let (mut walls, mut sweeps, mut held) = (Vec::new(), Vec::new(), 0);
    let before = vm_bytes("VmRSS:").unwrap_or(0);
    let own_peak = reset_peak_rss();
    let mut report = None;
    for _ in 0..reps {
        let t = Instant::now();
        let lit = light::light(&density, &s).expect("the light stage runs");
        walls.push(t.elapsed().as_secs_f64());
        sweeps.push(lit.report.sweep_seconds);
        held = lit.components[0].1.voxels.as_ref().map_or(density.data().len(), Vec::len);
        report = Some(lit.report);
    }
    let peak = vm_bytes("VmHWM:");
    let report = report.expect("a call");
    let floors: Vec<f64> = (0..floor_reps)
        .map(|_| {
            let t = Instant::now();
            let sum: f64 = density.data().par_iter().map(|v| *v as f64).sum();
            std::hint::black_box(sum);
            floor_pass(k * COMPONENTS * held);
            t.elapsed().as_secs_f64()
        })
        .collect();
    let (wall, floor) = (median(&walls), median(&floors));
    let (lo, hi) = min_max(&walls);
    let [x, y, z] = report.dims;
    let written = 4.0 * (k * COMPONENTS * x * y * z) as f64;
    lines.push(format!(
        "default scene, fast light: {x}x{y}x{z} lattice, {} voxels with medium, {} active, {} bands: {wall:.3} s \
         (median of {reps}, range {lo:.3}..{hi:.3}; sweep {:.3} s; {:.1}× its floor {floor:.4} s) — {} the ≤ {DEFAULT_TARGET_SECONDS} s target",
        held,
        report.active_voxels,
        s.bands,
        median(&sweeps),
        wall / floor,
        if wall <= DEFAULT_TARGET_SECONDS { "MEETS" } else { "MISSES" }
    ));
    lines.push(format!(
        "sparse grid (the default scene): {:.1} M voxel-directions per second per core (lattice voxels × {} directions / (seconds × {} cores))",
        (x * y * z * s.directions) as f64 / (wall * rayon::current_num_threads() as f64) / 1e6,
        s.directions,
        rayon::current_num_threads()
    ));
    if let Some(peak) = peak {
        let own = peak.saturating_sub(before) as f64;
        lines.push(format!(
            "default scene, fast light: peak RSS {:.0} MiB{}, {:.0} MiB over what the process held before ({:.2}× the SH grids as written, {:.0} MiB) — {} the ≤ 1.5× target",
            mib(peak as f64),
            if own_peak { "" } else { " (not reset: the process's whole peak)" },
            mib(own),
            own / written,
            mib(written),
            if own <= 1.5 * written { "MEETS" } else { "MISSES" }
        ));
    }
    lines
}

/// Each mode's time and error against the Monte Carlo reference, with and
/// without δ-M (`cumulus light-accuracy --albedo ALBEDO --g G [--no-delta-m]`).
fn accuracy_table(paths: usize) {
    if paths == 0 {
        return;
    }
    println!();
    println!(
        "accuracy against Monte Carlo ({paths} paths/voxel; 16³ spheres, sun only, albedo {ALBEDO}, g {G}, 3 bands; \
         relative RMS error over cloud voxels):"
    );
    println!("| cloud | τ across | δ-M | mode | seconds | fluence | J(-sun) | J(across) | J(+sun) |");
    println!("|---|---:|---|---|---:|---:|---:|---:|---:|");
    for delta_m in [true, false] {
        let s = accuracy::AccuracySettings { paths, albedo: ALBEDO, g: G, delta_m, ..Default::default() };
        let results = accuracy::run(&s).expect("the accuracy run");
        for c in &results {
            for m in &c.methods {
                println!(
                    "| {} | {} | {} | {} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} |",
                    c.cloud,
                    c.optical_diameter,
                    if delta_m { "on" } else { "off" },
                    m.mode.name(),
                    m.seconds,
                    m.fluence,
                    m.in_scattered[0],
                    m.in_scattered[1],
                    m.in_scattered[2]
                );
            }
        }
        if delta_m {
            let noise: Vec<String> =
                results.iter().map(|c| format!("{} {:.3}", c.cloud, c.reference_noise[0])).collect();
            println!("(the reference's own relative noise in fluence: {})", noise.join(", "));
        }
    }
}
