//! `cargo bench --bench render`: the Fourier preview renderer (section 6 of
//! the paper) in four parts, each printed as markdown tables. Select parts
//! with `CUMULUS_BENCH_PARTS=fig11,frame,error,memory` (default: all four, in
//! that order). Nothing is asserted; targets are printed as MEETS / MISSES.
//!
//! Every cloud is a test sphere, `light::accuracy::sphere(n, tau)` (radius
//! 0.4·n, a smooth (1 − r²/R²) edge, optical diameter τ through its centre,
//! voxel size 1), lit once by the light stage with the default scene's
//! settings (`light::Settings::from_scene(&Scene::default_scene())`: fast
//! mode, 3 SH bands, components sun + sky zenith + sky horizon, the sun's
//! unscattered share kept apart — so a cloud has 1 + 3·9 + 1 = 29 volumes:
//! σt, 27 SH volumes and the direct sun) and turned into a
//! `render::cloud::Cloud` by `Cloud::from_lighting`. The Fourier settings are
//! everywhere `threshold 1e-4` (the crop and ψ's mean chord) and, unless a
//! table says otherwise, `padding 1, premultiply false, depth Psi`. Camera
//! backgrounds are black (radiance 0), so errors are the cloud's own.
//! A "frame" is one `fourier::render(&prepared, &camera, &plans)` call with
//! one `Plans` reused across the frames of a configuration: the slice of
//! every cloud's spectra (rayon, parallel over rows), two inverse 2D FFTs
//! per cloud, the patches resampled into the frame and composited.
//!
//! **fig11 — the paper's experiment (its Fig. 11).** Lattices n³ for n in
//! `CUMULUS_BENCH_SIZES` (default 8, 16, 32), each a lit `sphere(n, 8)`; the
//! cloud is lit once per size and cloned with shifted origins onto a 5 × 2
//! grid in the x–y plane, spacing 1.6·n·√3 voxels (clouds 0–4 the first row,
//! 5–9 the second); a scene of k clouds (k in `CUMULUS_BENCH_COUNTS`,
//! default 1, 2, 4, 6, 8, 10) takes the first k. Interpolation trilinear
//! and tricubic (the "high order" of the paper). Every scene is seen
//! through the same fixed fly-through, `camera::fly_through(&start, target,
//! drift, i, frames)` for i in 0..frames (frames = `CUMULUS_BENCH_FRAMES`,
//! default 2000): the view direction circles the target twice while rising
//! from −10° to 50° elevation and back. `start` is `Camera::framing` of all
//! ten clouds' bounds with a 512 × 512 image and a view width of 2.5 × the
//! radius of their bounding sphere (so every view of the path holds all
//! ten, drift included, and the pixel size is the same for every count);
//! `target` is the centre of the ten clouds' bounds; drift = 10% of the
//! view width. Before a configuration's clock starts, one frame (frame 0) is
//! rendered as a warm-up (FFT plans, page faults). Average fps = frames
//! rendered / their wall time (each frame's camera computation included).
//! **Shortened cells (a guard):** every cell except those the paper
//! reports and the target (trilinear × 10 clouds at every lattice, 32³
//! tricubic × 4 clouds — always all frames) first times 8 uncounted probe
//! frames spread over the path and, when the whole path would take longer
//! than `CUMULUS_BENCH_CONFIG_SECONDS` (default 25 s; 0 = never shorten),
//! renders only every s-th frame of the same path (s chosen to fit that
//! time), so its views still span the whole path. Such cells are marked †
//! in the table and their frame counts printed below it. With the renderer
//! of commit e7c2694 no cell needs it here (the slowest, 32³ tricubic × 10,
//! took ~20 s); an earlier renderer ran the tricubic cells with many clouds
//! at 25–50 fps, which would have made 2000 frames of every cell ~12 min.
//! The spectra build time per cloud is the median over the ten clouds of
//! `fourier::prepare` (crop, ψ, 29 volumes → 15 complex 3D FFTs).
//! Everything above is the paper's method (one volume per cloud, "K = 1").
//! The same path and clouds are then rendered, 1 and 10 clouds, at the
//! default scene's preview settings (`preview::settings(&Scene::
//! default_scene())`: per cloud, 8 slabs across the axis nearest the path's
//! first view, half-precision spectra), in a table of their own; those cells
//! are shortened like any other.
//!
//! **frame — frame time at 64³, 128³, 256³ with 512² images**
//! (`CUMULUS_BENCH_FRAME_SIZES`, default 64, 128, 256). One lit `sphere(n,
//! 8)`, seen by `Camera::framing(Vec3::new(0.3, 1.0, −0.2), Vec3::Z, &[cloud
//! bounds], 512, 512, 0, 0.05)`; per interpolation (trilinear, tricubic):
//! (a) the spectra's build time (one `fourier::prepare`), `spectra.bytes()`
//! and the process's peak RSS (VmHWM, reset via /proc/self/clear_refs just
//! before `prepare`, read after the frames, so it is the configuration's
//! peak plus what the process already held: the cloud's 29 grids); (b) the
//! Fourier frame time: median over the 10 frames of `camera::orbit(&start,
//! i, 10)` (`CUMULUS_BENCH_ORBIT_FRAMES`), after one warm-up frame; (c) the
//! floor: the two inverse 2D FFTs a frame cannot avoid, `spectrum::
//! inverse_2d` on a w × h buffer twice, the patch `Prepared::patch_size`
//! gives (the projected box of the prepared, cropped lattice at ps =
//! max(pixel, voxel size), smooth sizes), with rustfft inverse plans made
//! beforehand; each sample refills the buffer (untimed) and times both
//! transforms; median of 20 (`CUMULUS_BENCH_FLOOR_REPS`). These run on one
//! thread, as the renderer runs its FFTs. Per size, once: (d) the
//! ray-marched reference `ray_march::render(&[cloud], &camera,
//! &ray_march::Settings::default())` (4 steps per voxel, exact
//! transmittance), one frame; (e) `vdb_render` (Debian's libopenvdb-tools):
//! the cloud's σt written as a `density` fog volume (`vdb::write`, default
//! options) to a temp `.vdb`, then the wall time of the whole process
//! `vdb_render in.vdb out.exr -res 512x512 -camera ortho -frame <view width>
//! -lookat <camera centre> -translate <camera centre − (radius + 16)·
//! direction> -up 0,0,1 -cpus 0 -v` (radius: half the lattice's diagonal;
//! the same view as ours, checked by eye with `CUMULUS_BENCH_KEEP`; its own
//! lighting model and defaults: primary step 1 voxel, shadow step 3 voxels),
//! median of `CUMULUS_BENCH_VDB_RUNS` (default 2) runs; the exit status is
//! checked and the command printed. So the vdb_render time includes
//! starting the process, reading the file and writing the EXR; `-v` (which
//! costs nothing measurable) makes it print its own read / ray-trace /
//! write times, shown beside it. Ratios: vdb_render / Fourier (target
//! ≥ 30× at 256³), reference / Fourier, Fourier / FFT floor. The issue's
//! memory target: spectra for a 256³ cloud with 3 bands under 2 GB (2·10⁹
//! bytes).
//!
//! **error — what accuracy costs in time.** One lit `sphere(48, 6)`
//! (`CUMULUS_BENCH_ERROR_SIZE`), an oblique 256 × 256 view
//! (`Camera::framing` along (0.3, 1, −0.2), margin 0.05). For interpolation
//! ∈ {nearest, trilinear, tricubic} × padding ∈ {1, 2} × premultiply ∈
//! {false, true}, depth Psi: the relative RMSE over the RGB of all pixels
//! (`picture::difference(&fourier, &reference).relative_rmse`) against (i)
//! the reference with `Occlusion::Psi { chords: vec![cloud.mean_chord(1e-4)]
//! }` — the same ψ weights and no occlusion, so the difference is the
//! frequency-space error alone (interpolation, padding, replicas, patch
//! resampling) — and (ii) the reference with `Occlusion::Exact` — the whole
//! error including the missing occlusion; both references with 8 steps per
//! voxel. Beside them the median frame time of 10 renders of that view
//! after one warm-up, the spectra's build time and bytes. Two more rows,
//! tricubic, padding 2, no premultiplication, against Exact only:
//! `Depth::Linear { strength: 0.5 }` and `Depth::None`.
//!
//! **memory — peak memory of `cumulus render`** on three lit files: the
//! default cloudscape (`cumulus run` in a temp dir, or the file named by
//! `CUMULUS_BENCH_DEFAULT_VDB`), four puffs (`sphere(17, 6)`) far apart in a
//! `CUMULUS_BENCH_MEMORY_SPARSE`³ lattice (default 256) and one
//! `sphere(CUMULUS_BENCH_MEMORY_SINGLE, 8)` (default 256); the last two
//! written as a density `.vdb` and lit by `cumulus light`. Each is rendered
//! by the `cumulus` binary (`render FILE -o out.png --json`) at the default
//! scene's settings and as the paper's one volume in f32 (`--no-per-cloud
//! --slabs 1 --spectra full`); the peak is the report's `peak_memory` (the
//! process's VmHWM at its end). Target: ≤ 4 × the dense f32 size of the
//! clouds' boxes (the pieces' voxels × every grid the render reads) +
//! 150 MB. About 3 min given `CUMULUS_BENCH_DEFAULT_VDB` (lighting the 256³
//! files and their one-volume renders), plus the default run without it.
//!
//! Environment (besides those named above): `CUMULUS_BENCH_COUNTS` the
//! fig11 cloud counts (1..=10); `CUMULUS_BENCH_FRAMES` the fly-through's
//! length (e.g. 200 for a quick run); `CUMULUS_BENCH_KEEP=dir` writes the
//! frame part's images there (Fourier and reference PNGs, vdb_render's EXR
//! and a PNG of it) to compare the views. A progress line per
//! configuration goes to stderr. The default run on the 2-core development
//! machine: see "total" at the end of its output.

use std::process::Command;
use std::time::Instant;

mod common;

use common::{load_average, machine, median, mib, reset_peak_rss, vm_bytes};
use cumulus::grid::{Metadata, NamedGrid, ScalarGrid};
use cumulus::light::{self, accuracy};
use cumulus::render::camera::{self, Camera};
use cumulus::render::cloud::Cloud;
use cumulus::render::fourier::{self, Depth, Prepared, Settings};
use cumulus::render::picture::{self, Frame};
use cumulus::render::ray_march::{self, Occlusion};
use cumulus::render::spectrum::{inverse_2d, Plans};
use cumulus::render::{pieces, preview};
use cumulus::scene::{Interpolation, Scene};
use cumulus::vdb::{self, WriteOptions};
use glam::Vec3;
use rustfft::num_complex::Complex32;
use rustfft::FftPlanner;

/// The targets.
const TARGET_FIG11_FPS: f64 = 300.0;
const TARGET_VDB_RATIO: f64 = 30.0;
const TARGET_SPECTRA_BYTES: f64 = 2e9;
/// The paper's own figures (Fig. 11; 2009: NVIDIA 9800GT, Pentium 2.6 GHz):
/// (lattice, interpolation, clouds, fps).
const PAPER: [(usize, &str, usize, f64); 4] = [
    (8, "trilinear", 10, 50.0),
    (16, "trilinear", 10, 45.0),
    (32, "trilinear", 10, 20.0),
    (32, "high order", 4, 20.0),
];
const THRESHOLD: f32 = 1e-4;
const IMAGE: usize = 512;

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

fn settings(interpolation: Interpolation, padding: usize, premultiply: bool, depth: Depth) -> Settings {
    Settings { interpolation, padding, premultiply, depth, threshold: THRESHOLD, ..Settings::default() }
}

/// A lit `sphere(n, tau)` as the renderers see it; also the light stage's seconds.
fn lit_sphere(n: usize, tau: f32, name: &str) -> (Cloud, f64) {
    let density = accuracy::sphere(n, tau);
    let s = light::Settings::from_scene(&Scene::default_scene());
    let t = Instant::now();
    let lighting = light::light(&density, &s).expect("the light stage runs");
    let seconds = t.elapsed().as_secs_f64();
    let cloud = Cloud::from_lighting(name, &density, &lighting).expect("a lit cloud");
    (cloud, seconds)
}

fn moved(g: &ScalarGrid, by: Vec3) -> ScalarGrid {
    let o = g.origin();
    let origin = [o[0] + by.x as f64, o[1] + by.y as f64, o[2] + by.z as f64];
    ScalarGrid::from_vec(g.dims(), g.voxel_size(), origin, g.data().to_vec()).expect("same grid, moved")
}

/// The cloud with every grid's origin moved by `by`.
fn shifted(cloud: &Cloud, by: Vec3, name: String) -> Cloud {
    let mut c = cloud.clone();
    c.name = name;
    c.sigma_t = moved(&cloud.sigma_t, by);
    if let Some(sun) = c.sun.as_mut() {
        sun.transmittance = moved(&sun.transmittance, by);
    }
    for l in &mut c.lights {
        for g in &mut l.coefficients {
            *g = moved(g, by);
        }
    }
    c
}

fn union(boxes: &[(Vec3, Vec3)]) -> (Vec3, Vec3) {
    boxes.iter().fold((Vec3::splat(f32::MAX), Vec3::splat(f32::MIN)), |(a, b), (l, h)| (a.min(*l), b.max(*h)))
}

fn min_max(v: &[f64]) -> (f64, f64) {
    v.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), x| (l.min(*x), h.max(*x)))
}

fn date() -> String {
    Command::new("date")
        .arg("-u")
        .arg("+%Y-%m-%d %H:%M:%S UTC")
        .output()
        .ok()
        .and_then(|o| String::from_utf8(o.stdout).ok())
        .map(|s| s.trim().to_string())
        .unwrap_or_else(|| "?".into())
}

/// The commit the renderer was built from, and whether src/render differs from it.
fn source_state() -> String {
    let git = |args: &[&str]| {
        Command::new("git")
            .args(args)
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .output()
            .ok()
            .filter(|o| o.status.success())
            .and_then(|o| String::from_utf8(o.stdout).ok())
            .map(|s| s.trim().to_string())
    };
    match git(&["rev-parse", "--short", "HEAD"]) {
        Some(commit) => {
            let dirty = git(&["status", "--porcelain", "--", "src/render"]).is_some_and(|s| !s.is_empty());
            format!("{commit}{}", if dirty { " + uncommitted changes in src/render" } else { "" })
        }
        None => "unknown (no git)".into(),
    }
}

fn sink(frame: &Frame) {
    std::hint::black_box(&frame.rgb[frame.rgb.len() / 2]);
}

/// Seconds of one Fourier frame.
fn timed_frame(prepared: &[Prepared], cam: &Camera, plans: &Plans) -> f64 {
    let t = Instant::now();
    let f = fourier::render(prepared, cam, plans);
    let s = t.elapsed().as_secs_f64();
    sink(&f);
    s
}

/// Median seconds of two inverse 2D FFTs of `w × h`, over `reps` samples.
fn fft_floor([w, h]: [usize; 2], reps: usize) -> f64 {
    let mut planner = FftPlanner::<f32>::new();
    let (fw, fh) = (planner.plan_fft_inverse(w), planner.plan_fft_inverse(h));
    let source: Vec<Complex32> = (0..w * h)
        .map(|i| Complex32::new(((i * 7919) % 13) as f32 * 0.1, ((i * 31) % 7) as f32 * 0.1))
        .collect();
    let (mut a, mut b) = (source.clone(), source.clone());
    let mut samples = Vec::with_capacity(reps);
    for _ in 0..reps {
        a.copy_from_slice(&source);
        b.copy_from_slice(&source);
        let t = Instant::now();
        inverse_2d(&mut a, w, h, &*fw, &*fh);
        inverse_2d(&mut b, w, h, &*fw, &*fh);
        samples.push(t.elapsed().as_secs_f64());
        std::hint::black_box((&a[w], &b[w]));
    }
    median(&samples)
}

/// Seconds as milliseconds with three or more significant digits.
fn ms(s: f64) -> String {
    let m = s * 1e3;
    if m >= 100.0 {
        format!("{m:.0}")
    } else if m >= 10.0 {
        format!("{m:.1}")
    } else {
        format!("{m:.2}")
    }
}

/// Whether a fig11 cell is one the paper reports or the target: those
/// always run the whole path.
fn always_full(n: usize, interp: Interpolation, k: usize) -> bool {
    (interp == Interpolation::Trilinear && k == 10)
        || (n == 32 && interp == Interpolation::Tricubic && k == 4)
}

// ---- fig11 -------------------------------------------------------------------

struct Fig11 {
    n: usize,
    /// [`PAPER_METHOD`] or [`DEFAULT_METHOD`].
    method: &'static str,
    interpolation: Interpolation,
    count: usize,
    /// Frames rendered: every `stride`-th of the path.
    frames: usize,
    stride: usize,
    seconds: f64,
    /// frames / seconds.
    fps: f64,
}

struct Fig11Size {
    n: usize,
    light_seconds: f64,
    /// Median `prepare` seconds per cloud, per interpolation.
    prepare: Vec<(Interpolation, f64)>,
    spectra_bytes: usize,
    pixel: f32,
    patch: [usize; 2],
    spectra_n: [usize; 3],
}

/// The fig11 experiment's two methods: the paper's (one volume per cloud,
/// as the issue's ≥ 300 fps target is stated) and the default scene's
/// preview settings (8 slabs per cloud, half-precision spectra).
const PAPER_METHOD: &str = "K = 1";
const DEFAULT_METHOD: &str = "default, K = 8";
const METHODS: [&str; 2] = [PAPER_METHOD, DEFAULT_METHOD];

fn fig11(sizes: &[usize], counts: &[usize], frames: usize, budget: f64, t0: Instant) {
    let interps = [Interpolation::Trilinear, Interpolation::Tricubic];
    // (lattice, interpolation, pieces per cloud, median build seconds per cloud)
    let mut default_pieces: Vec<(usize, Interpolation, usize, f64)> = Vec::new();
    let mut results: Vec<Fig11> = Vec::new();
    let mut per_size: Vec<Fig11Size> = Vec::new();
    for &n in sizes {
        let (cloud, light_seconds) = lit_sphere(n, 8.0, "sphere");
        let spacing = 1.6 * n as f32 * 3f32.sqrt();
        let clouds: Vec<Cloud> = (0..10)
            .map(|c| {
                shifted(
                    &cloud,
                    Vec3::new((c % 5) as f32 * spacing, (c / 5) as f32 * spacing, 0.0),
                    format!("c{c}"),
                )
            })
            .collect();
        drop(cloud);
        let boxes: Vec<(Vec3, Vec3)> = clouds.iter().map(Cloud::bounds).collect();
        let (lo, hi) = union(&boxes);
        let target = (lo + hi) * 0.5;
        let view_width = 2.5 * (hi - lo).length() / 2.0;
        let start =
            Camera::framing(Vec3::new(0.3, 1.0, -0.2), Vec3::Z, &boxes, None, IMAGE, IMAGE, view_width, 0.0);
        let drift = 0.1 * view_width;
        let mut size = Fig11Size {
            n,
            light_seconds,
            prepare: Vec::new(),
            spectra_bytes: 0,
            pixel: start.pixel,
            patch: [0; 2],
            spectra_n: [0; 3],
        };
        for (&interp, method) in interps.iter().flat_map(|i| METHODS.iter().map(move |m| (i, *m))) {
            let s = match method {
                PAPER_METHOD => settings(interp, 1, false, Depth::Psi),
                _ => Settings {
                    interpolation: interp,
                    slab_axis: pieces::axis_nearest(start.direction),
                    ..preview::settings(&Scene::default_scene())
                },
            };
            let mut times = Vec::new();
            let prepared: Vec<Prepared> = clouds
                .iter()
                .flat_map(|c| {
                    let t = Instant::now();
                    let p = fourier::prepare(c, &s).expect("spectra");
                    times.push(t.elapsed().as_secs_f64());
                    p
                })
                .collect();
            if method != PAPER_METHOD {
                default_pieces.push((n, interp, prepared.len() / clouds.len(), median(&times)));
            } else {
                size.prepare.push((interp, median(&times)));
                size.spectra_bytes = prepared[0].spectra.bytes();
                size.patch = prepared[0].patch_size(&start);
                size.spectra_n = prepared[0].spectra.n;
            }
            // Each cloud's pieces are together, in cloud order.
            let per = prepared.len() / clouds.len();
            for &k in counts {
                if method != PAPER_METHOD && k != 1 && k != 10 {
                    continue;
                }
                let scene = &prepared[..k * per];
                let plans = Plans::default();
                let path = |i: usize| camera::fly_through(&start, target, drift, i, frames);
                // Warm-up, then (for cells that may be shortened) a probe of
                // 8 frames spread over the path, neither counted.
                sink(&fourier::render(scene, &path(0), &plans));
                let stride = if budget > 0.0 && (method != PAPER_METHOD || !always_full(n, interp, k)) {
                    let probe: Vec<f64> =
                        (0..8).map(|j| timed_frame(scene, &path(j * frames / 8), &plans)).collect();
                    ((median(&probe) * frames as f64 / budget).ceil() as usize).max(1)
                } else {
                    1
                };
                let t = Instant::now();
                let mut rendered = 0;
                for i in (0..frames).step_by(stride) {
                    sink(&fourier::render(scene, &path(i), &plans));
                    rendered += 1;
                }
                let seconds = t.elapsed().as_secs_f64();
                let fps = rendered as f64 / seconds;
                let which = if stride == 1 { "all".to_string() } else { format!("every {stride}th") };
                eprintln!(
                    "  fig11 {n}^3 {} ({method}) {k} clouds: {rendered} frames ({which} of {frames}) in {seconds:.2} s = \
                     {fps:.0} fps; {:.0} s so far",
                    interp.name(),
                    t0.elapsed().as_secs_f64()
                );
                results.push(Fig11 {
                    n,
                    method,
                    interpolation: interp,
                    count: k,
                    frames: rendered,
                    stride,
                    seconds,
                    fps,
                });
            }
        }
        per_size.push(size);
    }

    println!();
    println!("### fig11 — the paper's experiment: average fps over a {frames}-frame fly-through, 512×512");
    println!();
    print!("| lattice | interpolation |");
    for k in counts {
        print!(" {k} cloud{} |", if *k == 1 { "" } else { "s" });
    }
    println!();
    print!("|---------|---------------|");
    for _ in counts {
        print!("------:|");
    }
    println!();
    for &n in sizes {
        for interp in interps {
            print!("| {n}³ | {} |", interp.name());
            for &k in counts {
                match results.iter().find(|r| {
                    r.method == PAPER_METHOD && r.n == n && r.interpolation == interp && r.count == k
                }) {
                    Some(r) => print!(" {:.0}{} |", r.fps, if r.stride > 1 { "†" } else { "" }),
                    None => print!(" – |"),
                }
            }
            println!();
        }
    }
    println!(
        "(fps = frames / wall time of all frames; one `fourier::render` per frame, Plans reused, one warm-up frame \
         before the clock; Fourier settings padding 1, premultiply false, depth Psi, threshold 1e-4)"
    );
    let short: Vec<String> = results
        .iter()
        .filter(|r| r.stride > 1 && r.method == PAPER_METHOD)
        .map(|r| format!("{}³ {} {}: {} frames", r.n, r.interpolation.name(), r.count, r.frames))
        .collect();
    if short.is_empty() {
        println!("(every cell ran all {frames} frames of the path)");
    } else {
        println!(
            "†: to keep the run short, this cell rendered only every s-th frame of the same {frames}-frame path (s \
             chosen so that it takes about {budget} s, CUMULUS_BENCH_CONFIG_SECONDS; 0 = all frames everywhere): {}. \
             The cells the paper reports (trilinear × 10 clouds, 32³ tricubic × 4) always ran all {frames}.",
            short.join(", ")
        );
    }
    println!();
    println!("The paper's own figures (Fig. 11; 2009 GPU: NVIDIA 9800GT, Pentium 2.6 GHz) beside ours:");
    println!();
    println!("| lattice | interpolation | clouds | paper fps | ours fps | ours / paper |");
    println!("|---------|---------------|-------:|----------:|---------:|-------------:|");
    for (n, name, k, fps) in PAPER {
        let interp = if name == "trilinear" { Interpolation::Trilinear } else { Interpolation::Tricubic };
        let ours = results
            .iter()
            .find(|r| r.method == PAPER_METHOD && r.n == n && r.interpolation == interp && r.count == k);
        let label = if name == "trilinear" { name.to_string() } else { format!("{name} (ours: tricubic)") };
        match ours {
            Some(r) => println!("| {n}³ | {label} | {k} | {fps:.0} | {:.0} | {:.1}× |", r.fps, r.fps / fps),
            None => println!("| {n}³ | {label} | {k} | {fps:.0} | – | – |"),
        }
    }
    println!();
    println!(
        "At the default scene's preview settings ({DEFAULT_METHOD}: per cloud, 8 slabs across the axis nearest the \
         path's first view, padding 2 along it and 1.5 across, half-precision spectra), same path and clouds:"
    );
    println!();
    println!("| lattice | interpolation | pieces per cloud | build per cloud ms | 1 cloud fps | 10 clouds fps | 10 clouds vs K = 1 |");
    println!("|---------|---------------|-----:|-----:|-----:|-----:|-----:|");
    for &(n, interp, per, build) in &default_pieces {
        let fps = |m: &str, k: usize| {
            results
                .iter()
                .find(|r| r.method == m && r.n == n && r.interpolation == interp && r.count == k)
                .map(|r| r.fps)
        };
        let cell = |v: Option<f64>| v.map_or("–".to_string(), |f| format!("{f:.0}"));
        let ratio = match (fps(DEFAULT_METHOD, 10), fps(PAPER_METHOD, 10)) {
            (Some(a), Some(b)) => format!("{:.2}×", a / b),
            _ => "–".into(),
        };
        println!(
            "| {n}³ | {} | {per} | {} | {} | {} | {ratio} |",
            interp.name(),
            ms(build),
            cell(fps(DEFAULT_METHOD, 1)),
            cell(fps(DEFAULT_METHOD, 10))
        );
    }
    println!(
        "(these cells render every s-th frame of the path when the whole path would take over the budget, as † above)"
    );
    println!();
    println!("| lattice | light stage s | spectra box | spectra per cloud | build per cloud trilinear / tricubic ms | pixel | patch side |");
    println!("|---------|-------------:|-------------|------------------:|------:|------:|------:|");
    for s in &per_size {
        let build: Vec<String> = s.prepare.iter().map(|(_, t)| ms(*t)).collect();
        println!(
            "| {}³ | {:.2} | {}×{}×{} (half: {}) | {:.2} MiB | {} | {:.3} | {}×{} |",
            s.n,
            s.light_seconds,
            s.spectra_n[0],
            s.spectra_n[1],
            s.spectra_n[2],
            s.spectra_n[0] / 2 + 1,
            mib(s.spectra_bytes as f64),
            build.join(" / "),
            s.pixel,
            s.patch[0],
            s.patch[1]
        );
    }
    println!(
        "(build = median over the 10 clouds of `fourier::prepare`: crop at σt > 1e-4 plus one voxel, 29 volumes, \
         15 complex 3D FFTs; spectra box = the cropped lattice padded to smooth sizes; pixel = world units per pixel of \
         the fly-through (voxel size 1); patch side = the inverse FFTs' size per cloud)"
    );
    println!();
    match results.iter().find(|r| r.method == PAPER_METHOD && r.n == 32 && r.interpolation == Interpolation::Trilinear && r.count == 10) {
        Some(r) => println!(
            "fig11 target: 32³ × 10 clouds trilinear at {:.0} fps ({:.2} ms/frame) — {} the ≥ {TARGET_FIG11_FPS:.0} fps \
             target ({:.1}× the paper's 20 fps)",
            r.fps,
            1e3 * r.seconds / r.frames as f64,
            if r.fps >= TARGET_FIG11_FPS { "MEETS" } else { "MISSES" },
            r.fps / 20.0
        ),
        None => println!("(32³ × 10 clouds trilinear not among the configurations: no verdict on the 300 fps target)"),
    }
}

// ---- memory ------------------------------------------------------------------

/// One `cumulus render --json` run: what its report says.
struct RenderRun {
    pieces: usize,
    /// Voxels of all pieces' boxes (they partition the clouds' boxes).
    voxels: usize,
    volumes: usize,
    spectra_bytes: u64,
    peak: u64,
    spectra_seconds: f64,
    frame_seconds: f64,
}

fn render_run(file: &std::path::Path, out: &std::path::Path, extra: &[&str]) -> Result<RenderRun, String> {
    let output = Command::new(env!("CARGO_BIN_EXE_cumulus"))
        .arg("render")
        .arg(file)
        .arg("-o")
        .arg(out)
        .args(extra)
        .arg("--json")
        .output()
        .map_err(|e| format!("cannot run cumulus: {e}"))?;
    if !output.status.success() {
        return Err(format!("cumulus render {extra:?} failed: {}", String::from_utf8_lossy(&output.stderr)));
    }
    let v: serde_json::Value =
        serde_json::from_slice(&output.stdout).map_err(|e| format!("cumulus render --json: {e}"))?;
    let spectra = v["spectra"].as_array().ok_or("no spectra in the report")?;
    let number = |x: &serde_json::Value| x.as_f64().unwrap_or(f64::NAN);
    Ok(RenderRun {
        pieces: spectra.len(),
        voxels: spectra
            .iter()
            .map(|p| {
                p["dims"]
                    .as_array()
                    .map_or(0, |d| d.iter().map(|x| x.as_u64().unwrap_or(0) as usize).product())
            })
            .sum(),
        volumes: spectra.first().and_then(|p| p["volumes"].as_u64()).unwrap_or(0) as usize,
        spectra_bytes: spectra.iter().map(|p| p["bytes"].as_u64().unwrap_or(0)).sum(),
        peak: v["peak_memory"].as_u64().ok_or("no peak_memory in the report")?,
        spectra_seconds: number(&v["spectra_seconds"]),
        frame_seconds: number(&v["median_frame_seconds"]),
    })
}

/// Runs `cumulus` with `args` in `dir`, panicking with its error output.
fn cumulus_in(dir: &std::path::Path, args: &[&str]) {
    let out = Command::new(env!("CARGO_BIN_EXE_cumulus"))
        .current_dir(dir)
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("cannot run cumulus: {e}"));
    assert!(out.status.success(), "cumulus {args:?} failed: {}", String::from_utf8_lossy(&out.stderr));
}

/// A density `.vdb` of `grid` lit by `cumulus light` (the default scene's
/// lighting): the lit file's path.
fn lit_file(dir: &std::path::Path, name: &str, grid: ScalarGrid) -> std::path::PathBuf {
    let density = dir.join(format!("{name}.vdb"));
    vdb::write(&density, &[NamedGrid::fog("density", grid)], &Metadata::new(), &WriteOptions::default())
        .expect("the density writes");
    let lit = dir.join(format!("{name}_lit.vdb"));
    cumulus_in(dir, &["light", &density.display().to_string(), &lit.display().to_string()]);
    lit
}

/// Puffs of `sphere(17, 6)` at four far corners of an `n`³ lattice.
fn puffs(n: usize) -> ScalarGrid {
    let puff = accuracy::sphere(17, 6.0);
    let mut data = vec![0.0f32; n * n * n];
    let at = [[0.08, 0.08, 0.08], [0.9, 0.12, 0.16], [0.16, 0.86, 0.78], [0.86, 0.9, 0.9]];
    for c in at {
        let o = c.map(|f: f64| ((f * n as f64) as usize).clamp(0, n - 17));
        for k in 0..17 {
            for j in 0..17 {
                for i in 0..17 {
                    data[(o[0] + i) + n * ((o[1] + j) + n * (o[2] + k))] = puff.data()[puff.index(i, j, k)];
                }
            }
        }
    }
    ScalarGrid::from_vec([n; 3], 1.0, [0.0; 3], data).expect("a cube")
}

fn memory_part(single: usize, sparse: usize, t0: Instant) {
    let dir = tempfile::tempdir().expect("a temp dir");
    let d = dir.path();
    let mut files: Vec<(String, std::path::PathBuf)> = Vec::new();
    let default = match std::env::var_os("CUMULUS_BENCH_DEFAULT_VDB") {
        Some(p) => std::path::PathBuf::from(p),
        None => {
            eprintln!("  memory: running the default scene ({:.0} s so far)", t0.elapsed().as_secs_f64());
            cumulus_in(d, &["run"]);
            d.join("cumulus_default.vdb")
        }
    };
    files.push(("the default cloudscape (`cumulus run`)".into(), default));
    eprintln!("  memory: lighting the puffs ({:.0} s so far)", t0.elapsed().as_secs_f64());
    files.push((
        format!("4 puffs of 17³ far apart in a {sparse}³ lattice"),
        lit_file(d, "puffs", puffs(sparse)),
    ));
    eprintln!("  memory: lighting the single cloud ({:.0} s so far)", t0.elapsed().as_secs_f64());
    files.push((
        format!("one cloud, sphere({single}, 8)"),
        lit_file(d, "single", accuracy::sphere(single, 8.0)),
    ));
    println!();
    println!(
        "### memory — peak of `cumulus render FILE -o out.png --json` (the process's VmHWM, its own report)"
    );
    println!();
    println!(
        "| file | size | clouds' boxes | dense f32 of the boxes | target | default: pieces, spectra, peak | \
         spectra s / frame ms | meets | one volume, f32: spectra, peak | spectra s / frame ms |"
    );
    println!("|---|---:|---:|---:|---:|---|---:|:-:|---|---:|");
    for (what, file) in &files {
        let size = std::fs::metadata(file).map(|m| m.len()).unwrap_or(0);
        let now = render_run(file, &d.join("now.png"), &[]);
        let paper =
            render_run(file, &d.join("paper.png"), &["--no-per-cloud", "--slabs", "1", "--spectra", "full"]);
        eprintln!("  memory: {what} rendered ({:.0} s so far)", t0.elapsed().as_secs_f64());
        let (Ok(now), Ok(paper)) = (&now, &paper) else {
            println!("| {what} | – | {:?} | {:?} |", now.as_ref().err(), paper.as_ref().err());
            continue;
        };
        // Every grid the render reads, densely over the clouds' boxes.
        let dense = (now.voxels * now.volumes * 4) as f64;
        let target = 4.0 * dense + 150e6;
        println!(
            "| {what} | {:.1} MB | {} voxels | {:.1} MB ({} grids) | {:.0} MB | {} pieces, {:.1} MiB, **{:.1} MiB** | {:.2} / {} | {} | {:.1} MiB, {:.1} MiB | {:.2} / {} |",
            size as f64 / 1e6,
            now.voxels,
            dense / 1e6,
            now.volumes,
            target / 1e6,
            now.pieces,
            mib(now.spectra_bytes as f64),
            mib(now.peak as f64),
            now.spectra_seconds,
            ms(now.frame_seconds),
            if (now.peak as f64) <= target { "MEETS" } else { "MISSES" },
            mib(paper.spectra_bytes as f64),
            mib(paper.peak as f64),
            paper.spectra_seconds,
            ms(paper.frame_seconds),
        );
    }
    println!(
        "(target: the issue's 4 × the dense f32 size of the clouds' boxes + 150 MB, the boxes' voxels times every grid \
         the render reads (density, the SH grids, the sun's transmittance); default = the default scene's [render]: \
         per cloud, 8 slabs, padding 2 along the slab axis and 1.5 across, half-precision spectra; one volume = \
         `--no-per-cloud --slabs 1 --spectra full`, the paper's method; both read by the same cumulus, lit by \
         `cumulus light` with the default scene's lighting; one 512×256 frame)"
    );
}

// ---- frame -------------------------------------------------------------------

struct FrameInterp {
    interpolation: Interpolation,
    prepare_seconds: f64,
    bytes: usize,
    peak_rss: Option<u64>,
    peak_is_own: bool,
    rss_before: Option<u64>,
    frame: f64,
    frame_lo: f64,
    frame_hi: f64,
    side: [usize; 2],
    floor: f64,
    spectra_n: [usize; 3],
}

struct FrameSize {
    n: usize,
    light_seconds: f64,
    pixel: f32,
    interps: Vec<FrameInterp>,
    reference: f64,
    /// Median wall seconds and the last run's `-v` output.
    vdb: Option<(f64, String)>,
    vdb_command: String,
    vdb_error: Option<String>,
}

/// Runs vdb_render `runs` times; (median wall seconds, its own render timing
/// from `-v` if found) or an error text.
fn vdb_render(
    cloud: &Cloud,
    cam: &Camera,
    runs: usize,
    radius: f32,
    keep: Option<(&std::path::Path, usize)>,
) -> (Result<(f64, String), String>, String) {
    let dir = match tempfile::tempdir() {
        Ok(d) => d,
        Err(e) => return (Err(format!("no temp dir: {e}")), String::new()),
    };
    let input = dir.path().join("in.vdb");
    let output = dir.path().join("out.exr");
    if let Err(e) = vdb::write(
        &input,
        &[NamedGrid::fog("density", cloud.sigma_t.clone())],
        &Metadata::new(),
        &WriteOptions::default(),
    ) {
        return (Err(format!("writing the .vdb: {e:#}")), String::new());
    }
    let f3 = |v: Vec3| format!("{},{},{}", v.x, v.y, v.z);
    let eye = cam.centre - cam.direction * (radius + 16.0);
    let args: Vec<String> = vec![
        input.display().to_string(),
        output.display().to_string(),
        "-res".into(),
        format!("{}x{}", cam.width, cam.height),
        "-camera".into(),
        "ortho".into(),
        "-frame".into(),
        format!("{}", cam.pixel * cam.width as f32),
        "-lookat".into(),
        f3(cam.centre),
        "-translate".into(),
        f3(eye),
        "-up".into(),
        "0,0,1".into(),
        "-cpus".into(),
        "0".into(),
        "-v".into(),
    ];
    let shown = format!(
        "vdb_render {}",
        args.iter()
            .map(|a| a.replace(&dir.path().display().to_string(), "$TMP"))
            .collect::<Vec<_>>()
            .join(" ")
    );
    let mut walls = Vec::new();
    let mut verbose = String::new();
    for _ in 0..runs.max(1) {
        let t = Instant::now();
        let out = Command::new("vdb_render").args(&args).output();
        let wall = t.elapsed().as_secs_f64();
        match out {
            Ok(o) if o.status.success() => {
                if !output.exists() {
                    return (Err("vdb_render exited 0 but wrote no image".into()), shown);
                }
                walls.push(wall);
                verbose =
                    format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
            }
            Ok(o) => {
                return (
                    Err(format!(
                        "vdb_render failed ({}): {}",
                        o.status,
                        String::from_utf8_lossy(&o.stderr).trim()
                    )),
                    shown,
                )
            }
            Err(e) => return (Err(format!("cannot run vdb_render: {e}")), shown),
        }
    }
    if let Some((k, n)) = keep {
        if let Ok(f) = picture::read_exr(&output) {
            let _ = picture::write_png(&k.join(format!("vdb_render_{n}.png")), &f, 1.0);
        }
        let _ = std::fs::copy(&output, k.join(format!("vdb_render_{n}.exr")));
    }
    (Ok((median(&walls), verbose)), shown)
}

/// vdb_render -v prints "vdb_render: reading X..." / "ray-tracing density..." /
/// "writing X...", each followed by "...completed in S sec": those phases'
/// seconds as "read … / ray-trace … / write … ms".
fn vdb_render_phases(text: &str) -> Option<String> {
    let mut phases = Vec::new();
    let mut last = "";
    for line in text.lines() {
        let l = line.trim_start_matches("vdb_render:").trim();
        if let Some(rest) = l.strip_prefix("...completed in") {
            let secs: f64 = rest.trim().trim_end_matches("sec").trim().parse().ok()?;
            let name = if last.starts_with("reading") {
                "read"
            } else if last.starts_with("ray-tracing") {
                "ray-trace"
            } else if last.starts_with("writing") {
                "write"
            } else {
                "?"
            };
            phases.push(format!("{name} {} ms", ms(secs)));
        } else if !l.is_empty() {
            last = l;
        }
    }
    (!phases.is_empty()).then(|| phases.join(" / "))
}

fn frame_part(sizes: &[usize], orbit_frames: usize, floor_reps: usize, vdb_runs: usize, t0: Instant) {
    let keep = std::env::var_os("CUMULUS_BENCH_KEEP").map(std::path::PathBuf::from);
    if let Some(k) = &keep {
        std::fs::create_dir_all(k).expect("CUMULUS_BENCH_KEEP: cannot create the directory");
    }
    let mut results: Vec<FrameSize> = Vec::new();
    for &n in sizes {
        let (cloud, light_seconds) = lit_sphere(n, 8.0, "sphere");
        eprintln!("  frame {n}^3: lit in {light_seconds:.1} s; {:.0} s so far", t0.elapsed().as_secs_f64());
        let cam = Camera::framing(
            Vec3::new(0.3, 1.0, -0.2),
            Vec3::Z,
            &[cloud.bounds()],
            None,
            IMAGE,
            IMAGE,
            0.0,
            0.05,
        );
        let mut interps = Vec::new();
        let (lo, hi) = cloud.bounds();
        let radius = (hi - lo).length() / 2.0;
        for interp in [Interpolation::Trilinear, Interpolation::Tricubic] {
            let s = settings(interp, 1, false, Depth::Psi);
            let rss_before = vm_bytes("VmRSS:");
            let peak_is_own = reset_peak_rss();
            let t = Instant::now();
            let prepared = fourier::prepare(&cloud, &s).expect("spectra");
            let prepare_seconds = t.elapsed().as_secs_f64();
            let plans = Plans::default();
            let one = &prepared[..];
            timed_frame(one, &camera::orbit(&cam, 0, orbit_frames), &plans);
            let times: Vec<f64> = (0..orbit_frames)
                .map(|i| timed_frame(one, &camera::orbit(&cam, i, orbit_frames), &plans))
                .collect();
            let peak_rss = vm_bytes("VmHWM:");
            if let Some(k) = &keep {
                let f = fourier::render(one, &cam, &plans);
                picture::write_png(&k.join(format!("fourier_{n}_{}.png", interp.name())), &f, 1.0)
                    .expect("png");
            }
            let (frame_lo, frame_hi) = min_max(&times);
            let side = prepared[0].patch_size(&cam);
            let floor = fft_floor(side, floor_reps);
            eprintln!(
                "  frame {n}^3 {}: spectra {:.2} s, {:.0} MiB; frame {} ms (floor {} ms, patch {side:?}); {:.0} s so far",
                interp.name(),
                prepare_seconds,
                mib(prepared.iter().map(|p| p.spectra.bytes()).sum::<usize>() as f64),
                ms(median(&times)),
                ms(floor),
                t0.elapsed().as_secs_f64()
            );
            interps.push(FrameInterp {
                interpolation: interp,
                prepare_seconds,
                bytes: prepared.iter().map(|p| p.spectra.bytes()).sum(),
                peak_rss,
                peak_is_own,
                rss_before,
                frame: median(&times),
                frame_lo,
                frame_hi,
                side,
                floor,
                spectra_n: prepared[0].spectra.n,
            });
        }
        let t = Instant::now();
        let f = ray_march::render(std::slice::from_ref(&cloud), &cam, &ray_march::Settings::default());
        let reference = t.elapsed().as_secs_f64();
        sink(&f);
        if let Some(k) = &keep {
            picture::write_png(&k.join(format!("reference_{n}.png")), &f, 1.0).expect("png");
        }
        eprintln!("  frame {n}^3 reference: {reference:.2} s; {:.0} s so far", t0.elapsed().as_secs_f64());
        let (vdb, vdb_command) = vdb_render(&cloud, &cam, vdb_runs, radius, keep.as_deref().map(|k| (k, n)));
        match &vdb {
            Ok((s, _)) => {
                eprintln!("  frame {n}^3 vdb_render: {s:.2} s; {:.0} s so far", t0.elapsed().as_secs_f64())
            }
            Err(e) => eprintln!("  frame {n}^3 vdb_render: {e}"),
        }
        let (vdb, vdb_error) = match vdb {
            Ok(v) => (Some(v), None),
            Err(e) => (None, Some(e)),
        };
        results.push(FrameSize {
            n,
            light_seconds,
            pixel: cam.pixel,
            interps,
            reference,
            vdb,
            vdb_command,
            vdb_error,
        });
    }

    println!();
    println!("### frame — one cloud, 512×512, oblique view: Fourier frame vs its FFT floor, the reference, vdb_render");
    println!();
    println!(
        "| lattice | interpolation | spectra s | spectra MiB | peak RSS MiB | frame ms | FFT floor ms (side) | \
         frame / floor | reference ms | reference / frame | vdb_render ms | vdb_render / frame |"
    );
    println!("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
    for r in &results {
        for i in &r.interps {
            let rss = i
                .peak_rss
                .map(|b| format!("{:.0}{}", mib(b as f64), if i.peak_is_own { "" } else { " (process)" }))
                .unwrap_or_else(|| "?".into());
            let (vdb, vdb_ratio) = match &r.vdb {
                Some((s, _)) => (ms(*s), format!("{:.1}×", s / i.frame)),
                None => ("failed".into(), "–".into()),
            };
            println!(
                "| {}³ | {} | {:.2} | {:.0} | {} | {} | {} ({}×{}) | {:.1}× | {} | {:.0}× | {} | {} |",
                r.n,
                i.interpolation.name(),
                i.prepare_seconds,
                mib(i.bytes as f64),
                rss,
                ms(i.frame),
                ms(i.floor),
                i.side[0],
                i.side[1],
                i.frame / i.floor,
                ms(r.reference),
                r.reference / i.frame,
                vdb,
                vdb_ratio
            );
        }
    }
    println!(
        "(frame = median of {orbit_frames} orbit frames after a warm-up; floor = median of {floor_reps} pairs of \
         single-threaded inverse 2D FFTs of the patch size; reference = 1 frame, 4 steps/voxel, exact transmittance; \
         vdb_render = whole-process wall time, median of {vdb_runs}; peak RSS includes the cloud's 29 grids the process holds)"
    );
    println!();
    for r in &results {
        let spread: Vec<String> = r
            .interps
            .iter()
            .map(|i| {
                format!(
                    "{} frames {}..{} ms, spectra box {}×{}×{}, RSS before prepare {} MiB",
                    i.interpolation.name(),
                    ms(i.frame_lo),
                    ms(i.frame_hi),
                    i.spectra_n[0],
                    i.spectra_n[1],
                    i.spectra_n[2],
                    i.rss_before.map(|b| format!("{:.0}", mib(b as f64))).unwrap_or_else(|| "?".into())
                )
            })
            .collect();
        println!(
            "{}³: light stage {:.1} s; pixel {:.3}; {}; vdb_render's own -v timing (last run): {}",
            r.n,
            r.light_seconds,
            r.pixel,
            spread.join("; "),
            r.vdb.as_ref().and_then(|v| vdb_render_phases(&v.1)).unwrap_or_else(|| "not reported".into())
        );
        println!("    command: {}", r.vdb_command);
        if let Some(e) = &r.vdb_error {
            println!("    vdb_render FAILED: {e}");
        }
    }
    println!();
    if let Some(r) = results.iter().find(|r| r.n == 256) {
        for i in &r.interps {
            if let Some((s, _)) = &r.vdb {
                let ratio = *s / i.frame;
                println!(
                    "256³ {}: vdb_render / Fourier = {ratio:.1}× — {} the ≥ {TARGET_VDB_RATIO:.0}× target",
                    i.interpolation.name(),
                    if ratio >= TARGET_VDB_RATIO { "MEETS" } else { "MISSES" }
                );
            }
            println!(
                "256³ {}: spectra {:.0} MiB = {:.2} GB (29 volumes, 3 bands) — {} the < 2 GB target",
                i.interpolation.name(),
                mib(i.bytes as f64),
                i.bytes as f64 / 1e9,
                if (i.bytes as f64) < TARGET_SPECTRA_BYTES { "MEETS" } else { "MISSES" }
            );
        }
    } else {
        println!("(256³ not among the sizes: no verdict on the 30× vdb_render and 2 GB spectra targets)");
    }
}

// ---- error -------------------------------------------------------------------

struct ErrorRow {
    interpolation: Interpolation,
    padding: usize,
    premultiply: bool,
    depth: Depth,
    vs_psi: Option<f64>,
    vs_exact: f64,
    frame: f64,
    prepare: f64,
    bytes: usize,
}

fn error_part(n: usize, t0: Instant) {
    let (cloud, light_seconds) = lit_sphere(n, 6.0, "sphere");
    let cam =
        Camera::framing(Vec3::new(0.3, 1.0, -0.2), Vec3::Z, &[cloud.bounds()], None, 256, 256, 0.0, 0.05);
    let chord = cloud.mean_chord(THRESHOLD);
    let t = Instant::now();
    let ref_psi = ray_march::render(
        std::slice::from_ref(&cloud),
        &cam,
        &ray_march::Settings { steps_per_voxel: 8, occlusion: Occlusion::Psi { chords: vec![chord] } },
    );
    let psi_seconds = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let ref_exact = ray_march::render(
        std::slice::from_ref(&cloud),
        &cam,
        &ray_march::Settings { steps_per_voxel: 8, occlusion: Occlusion::Exact },
    );
    let exact_seconds = t.elapsed().as_secs_f64();
    let psi_vs_exact = picture::difference(&ref_psi, &ref_exact).expect("same size").relative_rmse;
    eprintln!(
        "  error {n}^3: lit in {light_seconds:.2} s, references {psi_seconds:.2} s (psi) + {exact_seconds:.2} s (exact); \
         {:.0} s so far",
        t0.elapsed().as_secs_f64()
    );
    let mut configs = Vec::new();
    for interp in Interpolation::ALL {
        for padding in [1, 2] {
            for premultiply in [false, true] {
                configs.push(settings(interp, padding, premultiply, Depth::Psi));
            }
        }
    }
    configs.push(settings(Interpolation::Tricubic, 2, false, Depth::Linear { strength: 0.5 }));
    configs.push(settings(Interpolation::Tricubic, 2, false, Depth::None));
    let mut rows = Vec::new();
    let mut chord_used = None;
    for s in configs {
        let t = Instant::now();
        let prepared = fourier::prepare(&cloud, &s).expect("spectra");
        let prepare = t.elapsed().as_secs_f64();
        if s.depth == Depth::Psi {
            chord_used = Some(prepared[0].chord);
        }
        let plans = Plans::default();
        let one = &prepared[..];
        let image = fourier::render(one, &cam, &plans);
        let times: Vec<f64> = (0..10).map(|_| timed_frame(one, &cam, &plans)).collect();
        let vs_psi = (s.depth == Depth::Psi)
            .then(|| picture::difference(&image, &ref_psi).expect("same size").relative_rmse);
        let vs_exact = picture::difference(&image, &ref_exact).expect("same size").relative_rmse;
        eprintln!(
            "  error {} pad {} premultiply {} {:?}: {} vs psi, {vs_exact:.4} vs exact, {} ms/frame",
            s.interpolation.name(),
            s.padding,
            s.premultiply,
            s.depth,
            vs_psi.map(|v| format!("{v:.4}")).unwrap_or_else(|| "–".into()),
            ms(median(&times))
        );
        rows.push(ErrorRow {
            interpolation: s.interpolation,
            padding: s.padding,
            premultiply: s.premultiply,
            depth: s.depth,
            vs_psi,
            vs_exact,
            frame: median(&times),
            prepare,
            bytes: prepared.iter().map(|p| p.spectra.bytes()).sum(),
        });
    }

    println!();
    println!(
        "### error — what accuracy costs in time: lit sphere({n}, 6), 256×256 oblique view (pixel {:.3}, voxel 1)",
        cam.pixel
    );
    println!();
    println!(
        "| interpolation | padding | premultiply | depth | rel. RMSE vs ψ reference (interpolation) | rel. RMSE vs exact \
         reference (total) | frame ms | spectra ms | spectra KiB |"
    );
    println!("|---|---:|---|---|---:|---:|---:|---:|---:|");
    for r in &rows {
        let depth = match r.depth {
            Depth::Psi => "ψ".to_string(),
            Depth::Linear { strength } => format!("linear {strength}"),
            Depth::None => "none".to_string(),
        };
        println!(
            "| {} | {} | {} | {depth} | {} | {:.4} | {} | {} | {:.0} |",
            r.interpolation.name(),
            r.padding,
            if r.premultiply { "yes" } else { "no" },
            r.vs_psi.map(|v| format!("{v:.4}")).unwrap_or_else(|| "–".into()),
            r.vs_exact,
            ms(r.frame),
            ms(r.prepare),
            r.bytes as f64 / 1024.0
        );
    }
    println!(
        "(relative RMSE over RGB of all pixels, black background; references: 8 steps per voxel, ψ one with the mean \
         chord {chord:.3} (the Fourier spectra used {}), computed in {psi_seconds:.2} s and {exact_seconds:.2} s; the ψ \
         reference itself is {psi_vs_exact:.4} from the exact one — what ψ standing in for occlusion costs; frame = \
         median of 10 renders of this view after a warm-up)",
        chord_used.map(|c| format!("{c:.3}")).unwrap_or_else(|| "?".into())
    );
}

fn main() {
    // `cargo bench` passes `--bench`; a filter argument has nothing to select here.
    let parts = env_list("CUMULUS_BENCH_PARTS", "fig11,frame,error,memory");
    for p in &parts {
        assert!(
            ["fig11", "frame", "error", "memory"].contains(&p.as_str()),
            "CUMULUS_BENCH_PARTS: {p:?} is not fig11, frame, error or memory"
        );
    }
    let sizes = env_numbers("CUMULUS_BENCH_SIZES", "8,16,32");
    let counts = env_numbers("CUMULUS_BENCH_COUNTS", "1,2,4,6,8,10");
    let frames = env_usize("CUMULUS_BENCH_FRAMES", 2000).max(1);
    let budget: f64 = std::env::var("CUMULUS_BENCH_CONFIG_SECONDS")
        .map(|s| {
            s.trim().parse().unwrap_or_else(|_| panic!("CUMULUS_BENCH_CONFIG_SECONDS={s:?} is not a number"))
        })
        .unwrap_or(25.0);
    let frame_sizes = env_numbers("CUMULUS_BENCH_FRAME_SIZES", "64,128,256");
    let orbit_frames = env_usize("CUMULUS_BENCH_ORBIT_FRAMES", 10).max(1);
    let floor_reps = env_usize("CUMULUS_BENCH_FLOOR_REPS", 20).max(1);
    let vdb_runs = env_usize("CUMULUS_BENCH_VDB_RUNS", 2).max(1);
    let error_size = env_usize("CUMULUS_BENCH_ERROR_SIZE", 48);
    assert!(counts.iter().all(|k| (1..=10).contains(k)), "CUMULUS_BENCH_COUNTS: counts 1..=10");
    assert!(sizes.iter().chain(&frame_sizes).all(|&n| n >= 4), "sizes of at least 4");

    let (nproc, cpu) = machine();
    println!("## render benchmark — {}; source {}", date(), source_state());
    println!();
    println!(
        "machine: nproc {nproc}, CPU {cpu}, rayon threads {}, load average {}",
        rayon::current_num_threads(),
        load_average()
    );
    println!(
        "parts {parts:?}; fig11 lattices {sizes:?}, clouds {counts:?}, {frames} frames (other cells ≤ ~{budget} s); frame lattices {frame_sizes:?}, \
         {orbit_frames} orbit frames, FFT floor median of {floor_reps}, vdb_render median of {vdb_runs}; error lattice \
         {error_size}³"
    );
    let t0 = Instant::now();
    for p in &parts {
        let t = Instant::now();
        match p.as_str() {
            "fig11" => fig11(&sizes, &counts, frames, budget, t0),
            "frame" => frame_part(&frame_sizes, orbit_frames, floor_reps, vdb_runs, t0),
            "error" => error_part(error_size, t0),
            "memory" => memory_part(
                env_usize("CUMULUS_BENCH_MEMORY_SINGLE", 256),
                env_usize("CUMULUS_BENCH_MEMORY_SPARSE", 256),
                t0,
            ),
            _ => unreachable!(),
        }
        println!();
        println!("({p}: {:.1} s; load average now {})", t.elapsed().as_secs_f64(), load_average());
    }
    println!();
    println!("total {:.1} s; load average now {}", t0.elapsed().as_secs_f64(), load_average());
}
