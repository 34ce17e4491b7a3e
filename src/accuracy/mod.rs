//! `cumulus accuracy`: what accuracy costs in time.
//!
//! A sweep over every knob that trades accuracy for time – lighting mode,
//! SH bands, δ-M, sample directions, lattice resolution, the Fourier
//! slice's interpolation and padding, the depth term, Fourier against ray
//! marching – on four clouds ([`clouds`]). Each setting changes one knob of
//! the baseline (the default scene's own settings) and is timed per stage
//! (lighting, spectra, frame; the median of repeated runs) and measured
//! against the reference (converged lighting to 1e-4 with 5 bands and 128
//! directions, ray-marched) and, when Blender is there, against Cycles
//! path-traced. [`page`] writes the result as `docs/accuracy.md` with its
//! Pareto front; [`plot`] draws error against time.

pub mod clouds;
pub mod page;
pub mod plot;

use std::collections::HashMap;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};

use crate::compare::{self, Cycles};
use crate::light;
use crate::render::camera::Camera;
use crate::render::cloud::Cloud;
use crate::render::fourier::{self, Depth};
use crate::render::picture::{self, Frame};
use crate::render::ray_march;
use crate::render::spectrum::Plans;
use crate::scene::{Interpolation, LightMode, Precision};
use clouds::TestCloud;

/// What a run measures and how hard.
#[derive(Clone, Debug)]
pub struct Options {
    pub quick: bool,
    /// Runs per stage (the median is reported); a stage stops repeating
    /// once it has taken [`REPEAT_BUDGET`] seconds.
    pub repeats: usize,
    /// Cycles' samples and bounces; `None`: no Cycles renders.
    pub cycles: Option<Cycles>,
    /// Path-trace every cloud (not only the default one).
    pub cycles_everywhere: bool,
    pub blender: PathBuf,
    /// A foreign `.vdb` with a `density` grid instead of baking Mantaflow's.
    pub foreign: Option<PathBuf>,
    /// Working folder (intermediate files; emptied first).
    pub work: PathBuf,
}

/// Seconds a stage may repeat for before its median is taken.
pub const REPEAT_BUDGET: f64 = 30.0;

/// The reference's lighting: converged to this estimated relative error...
pub const REFERENCE_TOLERANCE: f64 = 1e-4;
/// ...with this many SH bands and sample directions, ray-marched at
/// [`REFERENCE_STEPS`] steps per voxel.
pub const REFERENCE_BANDS: usize = 5;
pub const REFERENCE_DIRECTIONS: usize = 128;
pub const REFERENCE_STEPS: usize = 8;

/// Median seconds per stage of one setting.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct Times {
    pub lighting: f64,
    pub spectra: f64,
    pub frame: f64,
    /// What a change of light costs: the three together.
    pub total: f64,
    /// (slowest − fastest) / median of the repeated runs of the slowest
    /// stage: the run's timing noise.
    pub spread: f64,
}

/// How far one image is from another.
#[derive(Clone, Copy, Debug, Serialize, Deserialize)]
pub struct Error {
    /// Relative RMSE over the whole image (all pixels, channels).
    pub relative_rmse: f64,
    /// (mean radiance on the cloud − the other's) / the other's: bias.
    pub mean_on_cloud: f64,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Row {
    pub setting: String,
    /// The knob this setting turns (or "baseline", "reference", "Cycles").
    pub knob: String,
    pub seconds: Times,
    pub vs_reference: Error,
    pub vs_cycles: Option<Error>,
    /// Converged lighting that stopped at its iteration limit.
    pub unconverged: bool,
    /// On the Pareto front of total time against relative RMSE to the reference.
    pub front: bool,
    /// Cycles' rows are measured, not chosen: they are kept off the front.
    pub external: bool,
}

/// Cycles' figures for a cloud.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct CyclesFigures {
    pub samples: usize,
    pub bounces: usize,
    /// The two path-traced renders (two seeds) against each other.
    pub noise: Error,
    pub seconds_per_render: f64,
    /// The preview `cumulus compare` wrote against this sweep's baseline
    /// frame: the two see the same camera and light.
    pub preview_check: f64,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct CloudReport {
    pub name: String,
    pub description: String,
    pub dims: [usize; 3],
    pub image: [usize; 2],
    pub rows: Vec<Row>,
    pub cycles: Option<CyclesFigures>,
    /// The settings [`Use`]s pick.
    pub uses: Vec<Use>,
}

/// What a use of the tool should pick and what it costs.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Use {
    pub name: String,
    /// The budget it is picked under.
    pub rule: String,
    pub setting: Option<String>,
    pub seconds: f64,
    pub relative_rmse: f64,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Report {
    pub machine: String,
    pub command: String,
    pub quick: bool,
    pub repeats: usize,
    pub clouds: Vec<CloudReport>,
    pub seconds: f64,
}

/// How a setting looks at the cloud.
#[derive(Clone, Debug)]
enum View {
    Fourier(fourier::Settings),
    RayMarched(usize),
}

#[derive(Clone, Debug)]
struct Setting {
    name: String,
    knob: &'static str,
    light: light::Settings,
    half: bool,
    view: View,
}

/// The settings of the sweep: the baseline, then one knob turned at a time,
/// then the reference.
fn settings(cloud: &TestCloud, quick: bool) -> Vec<Setting> {
    let base_light = light::Settings::from_scene(&cloud.scene);
    let base_view = crate::render::preview::settings(&cloud.scene);
    let light = |f: &dyn Fn(&mut light::Settings)| {
        let mut s = base_light.clone();
        f(&mut s);
        s
    };
    let view = |f: &dyn Fn(&mut fourier::Settings)| {
        let mut s = base_view.clone();
        f(&mut s);
        View::Fourier(s)
    };
    let lit = |name: String, knob, l| Setting {
        name,
        knob,
        light: l,
        half: false,
        view: View::Fourier(base_view.clone()),
    };
    let seen = |name: &str, knob, v| Setting {
        name: name.into(),
        knob,
        light: base_light.clone(),
        half: false,
        view: v,
    };
    let converged = |s: &mut light::Settings| s.mode = LightMode::Converged;
    let mut out = vec![lit("baseline".into(), "baseline", base_light.clone())];
    out.push(lit("converged".into(), "lighting mode", light(&converged)));
    for bands in 1..=5 {
        if bands != base_light.bands {
            out.push(lit(
                format!("{bands} band{}", if bands == 1 { "" } else { "s" }),
                "SH bands",
                light(&|s| s.bands = bands),
            ));
        }
    }
    out.push(lit("δ-M off".into(), "δ-M", light(&|s| s.delta_m = false)));
    for directions in if quick { vec![16] } else { vec![16, 256] } {
        out.push(lit(
            format!("{directions} directions"),
            "sample directions",
            light(&|s| s.directions = directions),
        ));
    }
    out.push(Setting { half: true, ..lit("lattice ½".into(), "lattice resolution", base_light.clone()) });
    for i in [Interpolation::Nearest, Interpolation::Trilinear] {
        out.push(seen(i.name(), "interpolation", view(&|s| s.interpolation = i)));
    }
    out.push(seen("padding 1", "padding", view(&|s| s.padding = 1)));
    let other = match base_view.precision {
        Precision::Half => Precision::Full,
        Precision::Full => Precision::Half,
    };
    out.push(seen(
        &format!("{} precision", if other == Precision::Full { "full" } else { "half" }),
        "spectra storage",
        view(&|s| s.precision = other),
    ));
    out.push(seen("depth none", "depth term", view(&|s| s.depth = Depth::None)));
    out.push(seen("depth linear", "depth term", view(&|s| s.depth = Depth::Linear { strength: 0.5 })));
    // Depth by compositing: one volume (the paper's method), then K slabs
    // per connected cloud.
    out.push(seen(
        "one volume",
        "depth compositing",
        view(&|s| {
            s.per_cloud = false;
            s.slabs = 1;
        }),
    ));
    for k in if quick { vec![] } else { vec![1, 2, 4, 8, 16] } {
        if k != base_view.slabs || !base_view.per_cloud {
            out.push(seen(
                &format!("{k} slab{} per cloud", if k == 1 { "" } else { "s" }),
                "depth compositing",
                view(&|s| {
                    s.per_cloud = true;
                    s.slabs = k;
                }),
            ));
        }
    }
    out.push(seen(
        "ray-marched",
        "renderer",
        View::RayMarched(ray_march::Settings::default().steps_per_voxel),
    ));
    out.push(Setting {
        view: View::RayMarched(ray_march::Settings::default().steps_per_voxel),
        ..lit("converged, ray-marched".into(), "renderer", light(&converged))
    });
    // The path-traced bake at noise targets, ray-marched like the converged
    // row, so the light's own error shows beside its cost.
    for noise in if quick { vec![0.04] } else { vec![0.04, 0.02] } {
        let bake = |s: &mut light::Settings| {
            s.mode = LightMode::PathTraced;
            s.bake.noise = noise;
            s.bake.time_budget = PATH_TRACED_BUDGET;
        };
        out.push(Setting {
            view: View::RayMarched(ray_march::Settings::default().steps_per_voxel),
            ..lit(format!("path-traced {:.0}%, ray-marched", 100.0 * noise), "renderer", light(&bake))
        });
    }
    out.push(Setting {
        view: View::RayMarched(REFERENCE_STEPS),
        ..lit("reference".into(), "reference", reference_light(&base_light))
    });
    out
}

/// Seconds a path-traced row may bake at most (it stops at its noise
/// target first on every cloud of the page).
const PATH_TRACED_BUDGET: f64 = 300.0;

fn reference_light(base: &light::Settings) -> light::Settings {
    light::Settings {
        mode: LightMode::Converged,
        tolerance: REFERENCE_TOLERANCE,
        bands: REFERENCE_BANDS,
        directions: REFERENCE_DIRECTIONS,
        ..base.clone()
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(0.0)
}

/// Runs `f` up to `repeats` times (fewer once it has used
/// [`REPEAT_BUDGET`]): its last result and every run's seconds.
fn timed<T>(repeats: usize, mut f: impl FnMut() -> Result<T>) -> Result<(T, Vec<f64>)> {
    let (mut times, mut last) = (Vec::new(), None);
    while times.len() < repeats.max(1) && (times.iter().sum::<f64>() < REPEAT_BUDGET || times.is_empty()) {
        let t = Instant::now();
        last = Some(f()?);
        times.push(t.elapsed().as_secs_f64());
    }
    Ok((last.expect("ran once"), times))
}

fn spread(t: &[f64]) -> f64 {
    let (lo, hi) = t.iter().fold((f64::MAX, 0.0f64), |(a, b), x| (a.min(*x), b.max(*x)));
    if t.len() < 2 {
        0.0
    } else {
        (hi - lo) / median(t.to_vec()).max(1e-12)
    }
}

/// The error of `frame` against `reference` on `cloud`'s pixels.
fn error(frame: &Frame, reference: &Frame, cloud: &[bool]) -> Result<Error> {
    let d = picture::difference(frame, reference)?;
    let r = compare::mean_on(reference, cloud);
    Ok(Error {
        relative_rmse: d.relative_rmse,
        mean_on_cloud: (compare::mean_on(frame, cloud) - r) / r.max(1e-12),
    })
}

/// One measured setting before it is compared: its times and frame.
struct Measured {
    setting: Setting,
    times: Times,
    frame: Frame,
    unconverged: bool,
}

/// Lights, prepares and renders every setting of `cloud`.
fn measure(cloud: &TestCloud, options: &Options, bar: &indicatif::ProgressBar) -> Result<Vec<Measured>> {
    let camera: Camera = cloud.camera();
    let plans = Plans::default();
    // Settings that light alike share the lighting (and its times).
    let mut lit: HashMap<String, (Cloud, Vec<f64>, bool)> = HashMap::new();
    let mut out = Vec::new();
    for s in settings(cloud, options.quick) {
        bar.set_message(format!("{}: {}", cloud.name, s.name));
        let key = format!("{}{:?}", s.half, serde_json::to_string(&s.light)?);
        if !lit.contains_key(&key) {
            let density = if s.half { &cloud.half } else { &cloud.density };
            let mut settings = s.light.clone();
            // The sweep reports what did not converge rather than stopping.
            settings.allow_unconverged = true;
            let (lighting, times) = timed(options.repeats, || light::light(density, &settings))
                .with_context(|| format!("cloud '{}', setting '{}': lighting", cloud.name, s.name))?;
            let unconverged = lighting.report.light_converged == Some(false);
            let c = Cloud::from_lighting(cloud.name, density, &lighting)?;
            lit.insert(key.clone(), (c, times, unconverged));
        }
        let (c, light_times, unconverged) = &lit[&key];
        let (frame, spectra, frames) = match &s.view {
            View::Fourier(f) => {
                fourier::check(f)?;
                let (prepared, spectra) = timed(options.repeats, || fourier::prepare(c, f))?;
                let (frame, frames) =
                    timed(options.repeats.max(3), || Ok(fourier::render(&prepared, &camera, &plans)))?;
                (frame, spectra, frames)
            }
            View::RayMarched(steps) => {
                let rm = ray_march::Settings { steps_per_voxel: *steps, ..Default::default() };
                let (frame, frames) =
                    timed(options.repeats, || Ok(ray_march::render(std::slice::from_ref(c), &camera, &rm)))?;
                (frame, Vec::new(), frames)
            }
        };
        let (l, sp, fr) = (median(light_times.clone()), median(spectra.clone()), median(frames.clone()));
        let worst = [light_times, &spectra, &frames]
            .into_iter()
            .max_by(|a, b| median(a.to_vec()).total_cmp(&median(b.to_vec())))
            .expect("three");
        let times = Times { lighting: l, spectra: sp, frame: fr, total: l + sp + fr, spread: spread(worst) };
        out.push(Measured { setting: s, times, frame, unconverged: *unconverged });
        bar.inc(1);
    }
    Ok(out)
}

/// Marks the rows no other (non-external) row beats in both total time and
/// relative RMSE to the reference.
fn mark_front(rows: &mut [Row]) {
    let points: Vec<(f64, f64)> = rows
        .iter()
        .filter(|r| !r.external)
        .map(|r| (r.seconds.total, r.vs_reference.relative_rmse))
        .collect();
    for r in rows.iter_mut().filter(|r| !r.external) {
        let (t, e) = (r.seconds.total, r.vs_reference.relative_rmse);
        r.front = !points.iter().any(|&(t2, e2)| t2 <= t && e2 <= e && (t2 < t || e2 < e));
    }
}

/// The budgets the three uses pick under.
pub const ORBIT_FRAME: f64 = 1.0 / 30.0;
pub const LOOK_DEVELOPMENT: f64 = 10.0;
pub const FINAL_EXPORT: f64 = 600.0;

/// For each use, the most accurate setting within its budget.
fn uses(rows: &[Row]) -> Vec<Use> {
    let pick = |name: &str, rule: String, fits: &dyn Fn(&Row) -> bool, cost: &dyn Fn(&Row) -> f64| {
        let best = rows
            .iter()
            .filter(|r| !r.external && fits(r))
            .min_by(|a, b| a.vs_reference.relative_rmse.total_cmp(&b.vs_reference.relative_rmse));
        Use {
            name: name.into(),
            rule,
            setting: best.map(|r| r.setting.clone()),
            seconds: best.map_or(0.0, cost),
            relative_rmse: best.map_or(f64::NAN, |r| r.vs_reference.relative_rmse),
        }
    };
    vec![
        pick(
            "interactive orbit",
            format!("a new view every frame: frame ≤ {:.0} ms, the light computed once", ORBIT_FRAME * 1e3),
            &|r| r.seconds.spectra > 0.0 && r.seconds.frame <= ORBIT_FRAME,
            &|r| r.seconds.frame,
        ),
        pick(
            "look-development",
            format!(
                "a change of light or cloud seen again: lighting + spectra + frame ≤ {LOOK_DEVELOPMENT:.0} s"
            ),
            &|r| r.seconds.total <= LOOK_DEVELOPMENT,
            &|r| r.seconds.total,
        ),
        pick(
            "final export",
            format!("the light written to the .vdb: ≤ {:.0} min", FINAL_EXPORT / 60.0),
            &|r| r.seconds.total <= FINAL_EXPORT,
            &|r| r.seconds.total,
        ),
    ]
}

/// Cycles on `cloud` with the baseline light: the path-traced frame, the
/// baked one, and the figures.
fn cycles(
    cloud: &TestCloud,
    options: &Options,
    c: Cycles,
    baseline: &Frame,
) -> Result<(Frame, Frame, CyclesFigures, f64)> {
    let dir = options.work.join(format!("cycles_{}", cloud.name));
    let r = compare::compare(&cloud.scene, &dir, &options.blender, &compare::default_script(), c)
        .with_context(|| format!("cloud '{}': Cycles", cloud.name))?;
    let read = |f: &str| picture::read_exr(&dir.join(f));
    let (traced, baked, preview) =
        (read("cycles_physical.exr")?, read("cycles_baked.exr")?, read("preview.exr")?);
    let check = picture::difference(&preview, baseline)?.relative_rmse;
    if check > 1e-3 {
        bail!(
            "cloud '{}': cumulus compare's preview differs from the sweep's baseline (relative RMSE {check:.2e}): they do not see the same view",
            cloud.name
        );
    }
    let figures = CyclesFigures {
        samples: c.samples,
        bounces: c.bounces,
        noise: Error {
            relative_rmse: r.path_traced_noise.relative_rmse,
            mean_on_cloud: r.mean_on_cloud.path_traced_second / r.mean_on_cloud.path_traced.max(1e-12) - 1.0,
        },
        seconds_per_render: 0.5 * (r.seconds.cycles_path_traced[0] + r.seconds.cycles_path_traced[1]),
        preview_check: check,
    };
    Ok((traced, baked, figures, r.seconds.cycles_baked))
}

/// Measures one cloud: every setting, then Cycles when asked.
fn sweep_cloud(
    cloud: &TestCloud,
    options: &Options,
    with_cycles: bool,
    bar: &indicatif::ProgressBar,
    images: &mut Vec<(String, String, Frame)>,
) -> Result<CloudReport> {
    let measured = measure(cloud, options, bar)?;
    let reference = &measured.last().expect("the reference is the last setting").frame;
    let background = cloud.camera().background;
    let mask = compare::cloud_pixels(&[reference], background);
    let path_traced = match (options.cycles, with_cycles) {
        (Some(c), true) => Some(cycles(cloud, options, c, &measured[0].frame)?),
        _ => None,
    };
    let mut rows = Vec::new();
    for m in &measured {
        rows.push(Row {
            setting: m.setting.name.clone(),
            knob: m.setting.knob.into(),
            seconds: m.times.clone(),
            vs_reference: error(&m.frame, reference, &mask)?,
            vs_cycles: path_traced.as_ref().map(|(t, ..)| error(&m.frame, t, &mask)).transpose()?,
            unconverged: m.unconverged,
            front: false,
            external: false,
        });
    }
    let mut figures = None;
    if let Some((traced, baked, f, baked_seconds)) = path_traced {
        let seconds = |total| Times { frame: total, total, ..Default::default() };
        rows.push(Row {
            setting: "Cycles, baked light".into(),
            knob: "Cycles".into(),
            seconds: seconds(measured[0].times.lighting + baked_seconds),
            vs_reference: error(&baked, reference, &mask)?,
            vs_cycles: Some(error(&baked, &traced, &mask)?),
            unconverged: false,
            front: false,
            external: true,
        });
        rows.push(Row {
            setting: format!("Cycles path-traced, {} samples", f.samples),
            knob: "Cycles".into(),
            seconds: seconds(f.seconds_per_render),
            vs_reference: error(&traced, reference, &mask)?,
            vs_cycles: Some(f.noise),
            unconverged: false,
            front: false,
            external: true,
        });
        if cloud.name == "default" {
            images.push((
                cloud.name.to_string(),
                format!("Cycles path-traced, {} samples", f.samples),
                traced,
            ));
        }
        figures = Some(f);
    }
    mark_front(&mut rows);
    let uses = uses(&rows);
    if cloud.name == "default" {
        // Three points of the front: the fastest, look-development's pick, the reference.
        let pick = uses.iter().find(|u| u.name == "look-development").and_then(|u| u.setting.clone());
        let fastest =
            rows.iter().filter(|r| r.front).min_by(|a, b| a.seconds.total.total_cmp(&b.seconds.total));
        let mut shown: Vec<String> = fastest.map(|r| r.setting.clone()).into_iter().chain(pick).collect();
        shown.push("reference".into());
        shown.dedup();
        for (i, name) in shown.iter().enumerate() {
            if let Some(m) = measured.iter().find(|m| &m.setting.name == name) {
                images.insert(i, (cloud.name.to_string(), name.clone(), m.frame.clone()));
            }
        }
    }
    Ok(CloudReport {
        name: cloud.name.into(),
        description: cloud.description.clone(),
        dims: cloud.density.dims(),
        image: cloud.scene.camera.image,
        rows,
        cycles: figures,
        uses,
    })
}

/// The machine, as the page states it.
pub fn machine() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .map(|l| l.split(':').nth(1).unwrap_or("").trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let memory = crate::grid::available_memory_bytes() as f64 / (1u64 << 30) as f64;
    format!("{cores} cores of {cpu}, {memory:.0} GiB available")
}

/// The sweep; `images` receives the pictures the page shows (cloud,
/// setting, frame).
pub fn run(options: &Options, command: &str, images: &mut Vec<(String, String, Frame)>) -> Result<Report> {
    let start = Instant::now();
    if options.work.exists() {
        std::fs::remove_dir_all(&options.work)
            .with_context(|| format!("emptying {}", options.work.display()))?;
    }
    std::fs::create_dir_all(&options.work).with_context(|| format!("creating {}", options.work.display()))?;
    let sizes = if options.quick { clouds::Sizes::quick() } else { clouds::Sizes::full() };
    let mut list = vec![
        clouds::default_field(sizes, &options.work)?,
        clouds::thin(sizes),
        clouds::thick(sizes),
        clouds::mantaflow(sizes, options.foreign.as_deref(), &options.blender, &options.work)?,
    ];
    let per_cloud = settings(&list[0], options.quick).len() as u64;
    let bar = crate::progress::bar(per_cloud * list.len() as u64, "accuracy");
    let mut reports = Vec::new();
    for (i, cloud) in list.iter_mut().enumerate() {
        cloud.write_input(&options.work)?;
        reports.push(sweep_cloud(cloud, options, i == 0 || options.cycles_everywhere, &bar, images)?);
    }
    bar.finish_and_clear();
    Ok(Report {
        machine: machine(),
        command: command.into(),
        quick: options.quick,
        repeats: options.repeats,
        clouds: reports,
        seconds: start.elapsed().as_secs_f64(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(setting: &str, total: f64, e: f64, external: bool) -> Row {
        Row {
            setting: setting.into(),
            knob: String::new(),
            seconds: Times { total, frame: total, spectra: 1.0, ..Default::default() },
            vs_reference: Error { relative_rmse: e, mean_on_cloud: 0.0 },
            vs_cycles: None,
            unconverged: false,
            front: false,
            external,
        }
    }

    #[test]
    fn the_front_holds_the_rows_nothing_beats_in_both_time_and_error() {
        let mut rows = vec![
            row("a", 1.0, 0.5, false),
            row("b", 2.0, 0.6, false), // beaten by a
            row("c", 3.0, 0.2, false),
            row("d", 3.0, 0.2, false), // a tie: neither beats the other
            row("e", 0.5, 0.1, true),  // external: beats all but is not chosen
            row("f", 9.0, 0.0, false),
        ];
        mark_front(&mut rows);
        let front: Vec<&str> = rows.iter().filter(|r| r.front).map(|r| r.setting.as_str()).collect();
        assert_eq!(front, ["a", "c", "d", "f"]);
    }

    #[test]
    fn each_use_picks_the_most_accurate_setting_within_its_budget() {
        let rows =
            vec![row("fast", 0.01, 0.4, false), row("slow", 20.0, 0.05, false), row("mid", 5.0, 0.2, false)];
        let u = uses(&rows);
        assert_eq!(u[0].setting.as_deref(), Some("fast"));
        assert_eq!(u[1].setting.as_deref(), Some("mid"));
        assert_eq!(u[2].setting.as_deref(), Some("slow"));
    }

    #[test]
    fn the_timer_repeats_up_to_its_count() {
        let mut n = 0;
        let (_, t) = timed(4, || {
            n += 1;
            Ok(())
        })
        .unwrap();
        assert_eq!((n, t.len()), (4, 4));
    }
}
