//! `cargo bench --bench simulate`: one CML step of the paper's scene (its six
//! effects, examples/single_cloud.toml) on n³ lattices, against the
//! memory-bandwidth floor of the same state measured in the same run (target:
//! a 128³ step within 3× of the floor); then the step with every effect
//! beyond the paper's as the built-in cloudscape sets them (wind, MacCormack,
//! vorticity confinement, pressure projection), each effect's time beside the
//! CML step and the memory it adds; the whole incompressible step beside
//! Blender's Mantaflow smoke solver baking a gas domain of the same
//! resolution (seconds per frame, from the difference of two bakes, so
//! Blender's start-up cancels; and per solver step, from bakes with 1 and 3
//! fixed steps per frame); and the Poisson solver's residual against
//! its iterations.
//!
//! The floor is one copy of every state array (velocity 3 f32, vapour, cloud
//! water, potential temperature: 6 f32 = 24 bytes per cell) from one buffer
//! to another (24 B read + 24 B written per cell), slab by slab with rayon on
//! the same thread pool the operators use: the least work any step that reads
//! the whole state and writes a new one could do.
//!
//! The scene is examples/single_cloud.toml with `lattice.size = [n, n, n]` and
//! `lattice.voxel_size = 50 m · 128 / n`, so the physical domain (6.4 km
//! across) stays the same at every size; the lattice stays centred on x = y = 0
//! with the ground at z = 0. Sources are in world units and scale with it.
//!
//! Environment:
//! - `CUMULUS_BENCH_SIZES` lattice sizes per axis (default `64,128,256`);
//! - `CUMULUS_BENCH_STEPS` timed steps per size (default 20 up to 64³, 10 up
//!   to 128³, 3 beyond);
//! - `CUMULUS_BENCH_WARMUP` untimed steps first (default 50 up to 64³, 3
//!   beyond: larger lattices are timed on a young cloud);
//! - `CUMULUS_BENCH_REPS` floor copies per size at least (default 11), spread
//!   over the timed steps (the same number before each step), so the step and
//!   its floor are measured under the same machine load;
//! - `CUMULUS_BENCH_PARTS` which parts run beside the CML step, which always
//!   runs as their baseline (default `new,mantaflow,poisson`);
//! - `CUMULUS_BENCH_MANTAFLOW` Mantaflow's resolution (default 128) and
//!   `CUMULUS_BENCH_MANTAFLOW_FRAMES` its two bakes' frame counts (default `2,6`).
//!
//! Times per step are medians over the timed steps (each `advance()` timed on
//! its own); the per-effect split comes from the `SimReport` timers, as the
//! difference between the reports after the warm-up and after the timed
//! steps, divided by the timed steps (so it is a mean, not a median).
//!
//! Memory: the state's raw size (24 B/cell), what `Simulation` allocates
//! (`simulate::BYTES_PER_CELL`: the state and its scratch fields) and the
//! process's peak RSS (VmHWM, reset per size through /proc/self/clear_refs),
//! read after the warm-up steps and before the floor's buffers exist; and
//! the heap allocations the timed steps make (a counting global allocator).

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering::Relaxed};
use std::time::Instant;

mod common;

/// Counts the heap allocations the timed steps make (every thread's), so
/// the report can show that a step allocates nothing once warm.
struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);
static ALLOCATED_BYTES: AtomicUsize = AtomicUsize::new(0);

// SAFETY: forwards every call to the system allocator unchanged.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Relaxed);
        ALLOCATED_BYTES.fetch_add(layout.size(), Relaxed);
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Relaxed);
        ALLOCATED_BYTES.fetch_add(layout.size(), Relaxed);
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Relaxed);
        ALLOCATED_BYTES.fetch_add(new_size, Relaxed);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

use common::{load_average, machine, median, mib, reset_peak_rss, vm_bytes};
use cumulus::scene::Scene;
use cumulus::simulate::{self, SimReport, Simulation};
use rayon::prelude::*;

fn env_usize(name: &str) -> Option<usize> {
    std::env::var(name)
        .ok()
        .map(|s| s.trim().parse().unwrap_or_else(|_| panic!("{name}={s:?} is not a whole number")))
}

fn sizes() -> Vec<usize> {
    match std::env::var("CUMULUS_BENCH_SIZES") {
        Ok(s) => s
            .split(',')
            .filter(|p| !p.trim().is_empty())
            .map(|p| {
                p.trim().parse().unwrap_or_else(|_| panic!("CUMULUS_BENCH_SIZES={s:?}: not a list of sizes"))
            })
            .collect(),
        Err(_) => vec![64, 128, 256],
    }
}

fn min_max(v: &[f64]) -> (f64, f64) {
    v.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), x| (l.min(*x), h.max(*x)))
}

/// The state's arrays, laid out as `simulate::State` lays them out.
struct Arrays {
    velocity: Vec<[f32; 3]>,
    vapor: Vec<f32>,
    water: Vec<f32>,
    theta: Vec<f32>,
}

impl Arrays {
    fn new(cells: usize, fill: f32) -> Arrays {
        // Written, not just allocated: every page is mapped before timing.
        Arrays {
            velocity: vec![[fill, -fill, 0.5 * fill]; cells],
            vapor: vec![fill; cells],
            water: vec![0.1 * fill; cells],
            theta: vec![fill + 10.0; cells],
        }
    }
}

/// One copy of the whole state, slab by slab in parallel (the floor).
fn copy_state(src: &Arrays, dst: &mut Arrays, slab: usize) {
    dst.velocity
        .par_chunks_mut(slab)
        .zip(dst.vapor.par_chunks_mut(slab))
        .zip(dst.water.par_chunks_mut(slab))
        .zip(dst.theta.par_chunks_mut(slab))
        .zip(src.velocity.par_chunks(slab))
        .zip(src.vapor.par_chunks(slab))
        .zip(src.water.par_chunks(slab))
        .zip(src.theta.par_chunks(slab))
        .for_each(|(((((((v, a), b), c), sv), sa), sb), sc)| {
            v.copy_from_slice(sv);
            a.copy_from_slice(sa);
            b.copy_from_slice(sb);
            c.copy_from_slice(sc);
        });
}

/// Buffers for the floor copy of an n³ state, every page written.
struct Floor {
    src: Arrays,
    dst: Arrays,
    slab: usize,
    ms: Vec<f64>,
}

impl Floor {
    fn new(n: usize) -> Floor {
        let cells = n * n * n;
        let mut f =
            Floor { src: Arrays::new(cells, 1.5), dst: Arrays::new(cells, 0.0), slab: n * n, ms: vec![] };
        copy_state(&f.src, &mut f.dst, f.slab); // untimed
        assert_eq!(f.dst.theta[cells - 1], f.src.theta[cells - 1], "the copy copied");
        f
    }
    fn time(&mut self, times: usize) {
        for _ in 0..times {
            let start = Instant::now();
            copy_state(&self.src, &mut self.dst, self.slab);
            self.ms.push(start.elapsed().as_secs_f64() * 1e3);
            std::hint::black_box(&self.dst.theta[self.dst.theta.len() / 2]);
        }
    }
}

/// The paper's one-cloud scene (its six CML effects).
const PAPER_SCENE: &str = include_str!("../examples/single_cloud.toml");

fn parts() -> Vec<String> {
    std::env::var("CUMULUS_BENCH_PARTS")
        .unwrap_or_else(|_| "new,mantaflow,poisson".into())
        .split(',')
        .map(|s| s.trim().to_string())
        .collect()
}

fn scene_for(n: usize) -> Scene {
    let mut scene = Scene::parse(PAPER_SCENE, ".".into()).expect("the paper's scene is valid");
    let vs = 50.0 * 128.0 / n as f64;
    scene.lattice.size = [n, n, n];
    scene.lattice.voxel_size = vs;
    // Centred on x = y = 0 like the default scene; cell centres from vs/2 up.
    let half = -0.5 * (n as f64 - 1.0) * vs;
    scene.lattice.origin = [half, half, 0.5 * vs];
    scene
}

struct Measured {
    n: usize,
    warmup: usize,
    steps: usize,
    step_ms: f64,
    step_mean: f64,
    step_lo: f64,
    step_hi: f64,
    /// Per effect (name, ms per timed step), in `SimEffect::ALL` order.
    effects: Vec<(&'static str, f64)>,
    sources_ms: f64,
    floor_ms: f64,
    floor_lo: f64,
    floor_hi: f64,
    floor_reps: usize,
    rss_after_new: Option<u64>,
    peak_rss: Option<u64>,
    peak_is_own: bool,
    max_cloud_water: f32,
    simulated_steps: usize,
    /// Heap allocations per timed step, and their bytes.
    allocations: f64,
    allocated_bytes: f64,
}

impl Measured {
    fn effects_sum(&self) -> f64 {
        self.effects.iter().map(|e| e.1).sum()
    }
    /// Step time outside the effects and sources: the per-step check
    /// (`first_bad`) and the loop itself (from the mean step, as the effect
    /// timers are means).
    fn other_ms(&self) -> f64 {
        (self.step_mean - self.effects_sum() - self.sources_ms).max(0.0)
    }
    fn top(&self) -> (&'static str, f64) {
        self.effects.iter().cloned().fold(("-", f64::NEG_INFINITY), |a, e| if e.1 > a.1 { e } else { a })
    }
}

fn effect_seconds(r: &SimReport) -> Vec<(&'static str, f64)> {
    r.effects.iter().map(|e| (e.effect, e.seconds)).collect()
}

/// `scene_for(n)` with the built-in cloudscape's simulation settings: every
/// effect beyond the paper's, as it sets them.
fn new_effects_scene(n: usize) -> Scene {
    let mut scene = scene_for(n);
    let cloudscape = Scene::default_scene();
    scene.simulation = cloudscape.simulation.clone();
    scene.atmosphere.wind = cloudscape.atmosphere.wind.clone();
    scene
}

fn measure(n: usize, reps: usize) -> Measured {
    measure_scene(n, reps, &scene_for(n))
}

fn measure_scene(n: usize, reps: usize, scene: &Scene) -> Measured {
    let warmup = env_usize("CUMULUS_BENCH_WARMUP").unwrap_or(if n <= 64 { 50 } else { 3 });
    let steps = env_usize("CUMULUS_BENCH_STEPS").unwrap_or(if n <= 64 {
        20
    } else if n <= 128 {
        10
    } else {
        3
    });
    let steps = steps.max(1);
    let peak_is_own = reset_peak_rss();
    let mut sim = Simulation::new(scene, &scene.simulation.effects).expect("the simulation fits in memory");
    let rss_after_new = vm_bytes("VmRSS:");

    let t = Instant::now();
    let before = sim.run(warmup, |_| Ok(())).expect("warm-up steps");
    eprintln!("  {n}^3: {warmup} warm-up steps in {:.2} s", t.elapsed().as_secs_f64());
    // The simulation's own peak: read before the floor's buffers exist.
    let peak_rss = vm_bytes("VmHWM:");

    // Floor copies interleaved with the timed steps, so both see the same
    // machine (other load, frequency): `per_step` copies before each step.
    let mut floor = Floor::new(n);
    let per_step = reps.div_ceil(steps);
    let mut step_times = Vec::with_capacity(steps);
    let (mut allocations, mut allocated_bytes) = (0, 0);
    for i in 0..steps {
        floor.time(per_step);
        let (a0, b0) = (ALLOCATIONS.load(Relaxed), ALLOCATED_BYTES.load(Relaxed));
        let t = Instant::now();
        sim.advance().expect("timed step");
        let ms = t.elapsed().as_secs_f64() * 1e3;
        allocations += ALLOCATIONS.load(Relaxed) - a0;
        allocated_bytes += ALLOCATED_BYTES.load(Relaxed) - b0;
        eprintln!("  {n}^3: step {} (timed {}/{steps}): {ms:.1} ms", sim.step, i + 1);
        step_times.push(ms);
    }
    // No further steps: only the report of the accumulated timers.
    let after = sim.run(0, |_| Ok(())).expect("report");
    let effects = effect_seconds(&after)
        .into_iter()
        .zip(effect_seconds(&before))
        .map(|((name, s1), (_, s0))| (name, (s1 - s0) * 1e3 / steps as f64))
        .collect();
    let sources_ms = (after.sources_seconds - before.sources_seconds) * 1e3 / steps as f64;
    let (max_cloud_water, simulated_steps) = (after.max_cloud_water, sim.step);
    drop(sim);

    let floor_med = median(&floor.ms);
    let (floor_lo, floor_hi) = min_max(&floor.ms);
    let floor_reps = floor.ms.len();
    let (step_lo, step_hi) = min_max(&step_times);
    Measured {
        n,
        warmup,
        steps,
        step_ms: median(&step_times),
        step_mean: step_times.iter().sum::<f64>() / step_times.len() as f64,
        step_lo,
        step_hi,
        effects,
        sources_ms,
        floor_ms: floor_med,
        floor_lo,
        floor_hi,
        floor_reps,
        rss_after_new,
        peak_rss,
        peak_is_own,
        max_cloud_water,
        simulated_steps,
        allocations: allocations as f64 / steps as f64,
        allocated_bytes: allocated_bytes as f64 / steps as f64,
    }
}

fn main() {
    // `cargo bench` passes `--bench`; a filter argument has nothing to select here.
    let sizes = sizes();
    assert!(!sizes.is_empty() && sizes.iter().all(|&n| n >= 4), "CUMULUS_BENCH_SIZES: sizes of at least 4");
    let reps = env_usize("CUMULUS_BENCH_REPS").unwrap_or(11).max(1);
    let (nproc, cpu) = machine();
    println!(
        "simulate: default scene, all six effects, n^3 lattices {:?} (voxel 50 m x 128/n); \
         floor = median of >= {reps} parallel copies of the 24 B/cell state, interleaved with the timed steps",
        sizes
    );
    println!(
        "machine: nproc {nproc}, CPU {cpu}, rayon threads {}, load average {}",
        rayon::current_num_threads(),
        load_average()
    );

    let t0 = Instant::now();
    let results: Vec<Measured> = sizes.iter().map(|&n| measure(n, reps)).collect();

    // ---- step vs floor ----------------------------------------------------
    println!();
    println!("| lattice | ms/step | floor ms (copy of the state) | ratio | top effect |");
    println!("|---------|--------:|-----------------------------:|------:|------------|");
    for m in &results {
        let (top, top_ms) = m.top();
        println!(
            "| {:>3}³ | {:>8.2} | {:>8.3} | {:>6.1}× | {top} ({:.0}%) |",
            m.n,
            m.step_ms,
            m.floor_ms,
            m.step_ms / m.floor_ms,
            100.0 * top_ms / m.step_ms
        );
    }
    println!();
    for m in &results {
        let cells = (m.n * m.n * m.n) as f64;
        println!(
            "{:>3}³: {} timed steps after {} warm-up (step range {:.2}..{:.2} ms, {:.1} ns/cell); \
             {} floor copies, range {:.3}..{:.3} ms, median = {:.1} GB/s read+write; \
             state at step {}, max cloud water {:.3} g/kg{}",
            m.n,
            m.steps,
            m.warmup,
            m.step_lo,
            m.step_hi,
            m.step_ms * 1e6 / cells,
            m.floor_reps,
            m.floor_lo,
            m.floor_hi,
            48.0 * cells / (m.floor_ms * 1e-3) / 1e9,
            m.simulated_steps,
            m.max_cloud_water,
            if m.simulated_steps < 50 { " (a young cloud: few steps since the ambient start)" } else { "" }
        );
    }

    // ---- per effect --------------------------------------------------------
    println!();
    print!("| effect (ms/step) |");
    for m in &results {
        print!(" {:>3}³ |", m.n);
    }
    println!();
    print!("|------------------|");
    for _ in &results {
        print!("-----:|");
    }
    println!();
    let names: Vec<&str> = results[0].effects.iter().map(|e| e.0).collect();
    for (i, name) in names.iter().enumerate() {
        print!("| {name:<16} |");
        for m in &results {
            let ms = m.effects[i].1;
            print!(" {ms:.2} ({:.0}%) |", 100.0 * ms / m.step_ms);
        }
        println!();
    }
    for (label, f) in [
        ("sources", &(|m: &Measured| m.sources_ms) as &dyn Fn(&Measured) -> f64),
        ("other (checks)", &|m: &Measured| m.other_ms()),
        ("step (median)", &|m: &Measured| m.step_ms),
        ("step (mean)", &|m: &Measured| m.step_mean),
        ("floor", &|m: &Measured| m.floor_ms),
    ] {
        print!("| {label:<16} |");
        for m in &results {
            let ms = f(m);
            if label.starts_with("step") || label == "floor" {
                print!(" {ms:.2} |");
            } else {
                print!(" {ms:.2} ({:.0}%) |", 100.0 * ms / m.step_ms);
            }
        }
        println!();
    }
    println!(
        "(effects and sources: mean over the timed steps from the SimReport timers; zero_normal_velocity \
         and advection's total_water/restore_water passes are inside their effects; \"other\" = mean step \
         − effects − sources, mostly the per-step first_bad scan)"
    );

    // ---- memory ------------------------------------------------------------
    println!();
    println!(
        "| lattice | state (24 B/cell) MiB | Simulation ({} B/cell) MiB | RSS after new MiB | peak RSS (VmHWM) MiB |",
        simulate::BYTES_PER_CELL
    );
    println!("|---------|------:|------:|------:|------:|");
    let fmt = |b: Option<u64>| b.map(|b| format!("{:.1}", mib(b as f64))).unwrap_or_else(|| "?".into());
    for m in &results {
        let cells = (m.n * m.n * m.n) as f64;
        println!(
            "| {:>3}³ | {:.1} | {:.1} | {} | {}{} |",
            m.n,
            mib(24.0 * cells),
            mib(simulate::BYTES_PER_CELL as f64 * cells),
            fmt(m.rss_after_new),
            fmt(m.peak_rss),
            if m.peak_is_own { "" } else { " (process peak so far)" }
        );
    }
    println!(
        "(peak RSS read after each size's warm-up steps, before its floor buffers are allocated; {})",
        if results.iter().all(|m| m.peak_is_own) {
            "VmHWM reset per size through /proc/self/clear_refs"
        } else {
            "could not reset VmHWM, so it is the process's peak so far"
        }
    );

    // ---- verdict -------------------------------------------------------------
    println!();
    if let Some(m) = results.iter().find(|m| m.n == 128) {
        let r = m.step_ms / m.floor_ms;
        println!(
            "128³ step / floor = {r:.1}×: {} the 3× target (a step within 3× would be {:.2} ms)",
            if r <= 3.0 { "within" } else { "OUTSIDE" },
            3.0 * m.floor_ms
        );
    } else {
        println!("(128 not among the sizes: no verdict on the 3× target)");
    }
    let parts = parts();
    if parts.iter().any(|p| p == "new") {
        new_effects(&sizes, reps, &results);
    }
    if parts.iter().any(|p| p == "mantaflow") {
        mantaflow(reps, &results);
    }
    if parts.iter().any(|p| p == "poisson") {
        poisson();
    }
    println!("total {:.1} s; load average now {}", t0.elapsed().as_secs_f64(), load_average());
}

/// The step with every new effect on, per effect beside the paper's CML step
/// of the same size (measured above, same run), and its memory.
fn new_effects(sizes: &[usize], reps: usize, cml: &[Measured]) {
    println!();
    println!(
        "new effects: the cloudscape's settings ({}; advection {}, vorticity {}, sides {}, projection tolerance {} x, <= {} iterations)",
        Scene::default_scene().simulation.effects.iter().map(|e| e.name()).collect::<Vec<_>>().join(", "),
        Scene::default_scene().simulation.effect.advection.advection_scheme.name(),
        Scene::default_scene().simulation.effect.vorticity_confinement.vorticity,
        Scene::default_scene().simulation.boundaries.name(),
        Scene::default_scene().simulation.effect.pressure_projection.projection_tolerance,
        Scene::default_scene().simulation.effect.pressure_projection.projection_iterations,
    );
    println!("| lattice | effect | ms/step | ÷ CML step | ÷ floor |");
    println!("|---|---|---:|---:|---:|");
    for &n in sizes.iter().filter(|&&n| n <= 128) {
        let base = cml.iter().find(|m| m.n == n).expect("measured above");
        let scene = new_effects_scene(n);
        let m = measure_scene(n, reps, &scene);
        for (name, ms) in &m.effects {
            let new = !Scene::parse(PAPER_SCENE, ".".into())
                .unwrap()
                .simulation
                .effects
                .iter()
                .any(|e| e.name() == *name)
                || *name == "advection";
            if *ms > 0.0 && new {
                let label = if *name == "advection" {
                    format!("advection ({})", scene.simulation.effect.advection.advection_scheme.name())
                } else {
                    name.to_string()
                };
                println!(
                    "| {n}³ | {label} | {ms:.2} | {:.2}× | {:.1}× |",
                    ms / base.step_ms,
                    ms / m.floor_ms
                );
            }
        }
        println!(
            "| {n}³ | CML step (paper's six) | {:.2} | 1× | {:.1}× |",
            base.step_ms,
            base.step_ms / base.floor_ms
        );
        println!(
            "| {n}³ | whole step, every effect | {:.2} | {:.2}× | {:.1}× (floor {:.2} ms) |",
            m.step_ms,
            m.step_ms / base.step_ms,
            m.step_ms / m.floor_ms,
            m.floor_ms
        );
        let cells = (n * n * n) as f64;
        let bytes = simulate::bytes_per_cell(&scene.simulation, &scene.simulation.effects);
        println!(
            "  {n}³ memory: {bytes} B/cell allocated ({:.1} MiB; the paper's CML {} B/cell, {:.1} MiB; the state alone 24 B/cell); peak RSS {}; per timed step {:.1} heap allocations, {:.1} KiB",
            mib(bytes as f64 * cells),
            simulate::BYTES_PER_CELL,
            mib(simulate::BYTES_PER_CELL as f64 * cells),
            m.peak_rss.map(|b| format!("{:.1} MiB", mib(b as f64))).unwrap_or_else(|| "?".into()),
            m.allocations,
            m.allocated_bytes / 1024.0
        );
    }
}

/// Blender's Mantaflow gas solver: seconds per frame at `resolution`, from
/// two bakes of different lengths, and per solver step, beside cumulus's
/// incompressible step.
fn mantaflow(reps: usize, cml: &[Measured]) {
    let res = env_usize("CUMULUS_BENCH_MANTAFLOW").unwrap_or(128);
    let frames: Vec<usize> = std::env::var("CUMULUS_BENCH_MANTAFLOW_FRAMES")
        .unwrap_or_else(|_| "2,6".into())
        .split(',')
        .map(|s| s.trim().parse().expect("CUMULUS_BENCH_MANTAFLOW_FRAMES: two frame counts"))
        .collect();
    assert!(
        frames.len() == 2 && frames[1] > frames[0],
        "CUMULUS_BENCH_MANTAFLOW_FRAMES: two increasing counts"
    );
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/blender/bake_mantaflow.py");
    // `steps`: solver steps per frame, fixed; None leaves Blender's adaptive choice.
    let bake = |count: usize, steps: Option<usize>| -> Option<f64> {
        let dir = tempfile::tempdir().ok()?;
        let t = Instant::now();
        let o = std::process::Command::new("blender")
            .args(["-b", "--factory-startup", "--python-exit-code", "1", "--python", script, "--"])
            .arg(dir.path())
            .args([res.to_string(), count.to_string()])
            .args(steps.map(|s| s.to_string()))
            .output()
            .ok()?;
        let s = t.elapsed().as_secs_f64();
        if !o.status.success() {
            eprintln!("mantaflow bake failed: {}", String::from_utf8_lossy(&o.stderr));
            return None;
        }
        Some(s)
    };
    println!();
    let per_frame_of = |steps: Option<usize>| -> Option<(f64, f64, f64)> {
        let (a, b) = (bake(frames[0], steps)?, bake(frames[1], steps)?);
        Some((a, b, (b - a) / (frames[1] - frames[0]) as f64))
    };
    let Some((a, b, per_frame)) = per_frame_of(None) else {
        println!("Mantaflow: blender could not bake (is it installed?)");
        return;
    };
    // One solver step: the growth of a frame's cost from 1 to 3 fixed steps
    // per frame, halved (the frame's own overhead – cache, emitter – cancels).
    let per_step = match (per_frame_of(Some(1)), per_frame_of(Some(3))) {
        (Some((_, _, one)), Some((_, _, three))) => Some(((three - one) / 2.0, one, three)),
        _ => None,
    };
    let ours = if cml.iter().any(|m| m.n == res) {
        Some(measure_scene(res, reps, &new_effects_scene(res)).step_ms)
    } else {
        None
    };
    println!(
        "Mantaflow gas domain, resolution {res}: bakes of {} and {} frames took {a:.1} and {b:.1} s: {:.2} s per frame",
        frames[0], frames[1], per_frame
    );
    if let Some((step, one, three)) = per_step {
        println!(
            "Mantaflow with 1 and 3 fixed solver steps per frame: {one:.2} and {three:.2} s per frame: {step:.2} s per solver step"
        );
    }
    match ours {
        Some(ms) => {
            println!(
                "cumulus incompressible step at {res}³ (every new effect): {:.3} s; Mantaflow frame ÷ cumulus step = {:.1}×",
                ms / 1e3,
                per_frame / (ms / 1e3)
            );
            if let Some((step, _, _)) = per_step {
                println!("Mantaflow solver step ÷ cumulus step = {:.1}×", step / (ms / 1e3));
            }
        }
        None => println!("({res} is not among CUMULUS_BENCH_SIZES: no cumulus step to set beside it)"),
    }
}

/// The projection's Poisson solve: the relative residual (max |∇·v| after ÷
/// before) against conjugate-gradient iterations, from a cold start on a
/// random velocity (64³, walls and periodic sides).
fn poisson() {
    use cumulus::scene::Boundaries;
    use cumulus::simulate::projection::Projection;
    use cumulus::simulate::state::Edge;
    let n = 64;
    let cells = n * n * n;
    let mut rng = cumulus::rng::SplitMix64::new(11);
    let v0: Vec<[f32; 3]> = (0..cells).map(|_| [0; 3].map(|_| (rng.next_f64() * 2.0 - 1.0) as f32)).collect();
    println!();
    println!(
        "Poisson solve (projection of a random velocity, {n}³, cold start): relative residual by iterations"
    );
    println!("| iterations | walls | periodic | ms (walls) |");
    println!("|---:|---:|---:|---:|");
    for k in [1, 2, 3, 4, 6, 8, 12, 16] {
        let mut row = Vec::new();
        let mut ms = 0.0;
        for sides in [Boundaries::Walls, Boundaries::Periodic] {
            let edges = Edge::of([n; 3], sides);
            let mut v = v0.clone();
            simulate::state::zero_normal_velocity(&mut v, edges);
            let mut p = Projection::new(edges);
            let mut scratch = vec![0.0; cells];
            let t = Instant::now();
            let s = p.project(&mut v, &mut scratch, 1e-9, k);
            if sides == Boundaries::Walls {
                ms = t.elapsed().as_secs_f64() * 1e3;
            }
            row.push(s.residual);
        }
        println!("| {k} | {:.2e} | {:.2e} | {ms:.1} |", row[0], row[1]);
    }
}
