//! The path-traced bake: each voxel's incident light as SH coefficients,
//! estimated by Monte Carlo light tracing through the cloud itself (its σt,
//! albedo and the whole Henyey–Greenstein lobe of g, piecewise constant per
//! voxel as in [`super::model`]) – the transport a path tracer such as
//! Cycles solves – and handed over in the δ-M split the renderers draw
//! ([`super::delta_m`]): the coefficients are the voxel's whole light less
//! the scaled medium's beam e^{−τ'}·Y(sun), which the renderers add back.
//!
//! Why the cloud and not the scaled medium the sweeps solve: δ-M keeps only
//! the lobe's mean cosine, and the scaled medium's own answer is 5–17% off
//! the exact reflection of a slab of optical depth 1 (the slab test, where
//! the sweeps and a bake of the scaled medium agree with each other). Traced
//! through the cloud, the light is exact up to noise, and the split only
//! decides which part the renderers scatter by the exact lobe.
//!
//! Why: the sweeps carry light from slice to slice by interpolation, which
//! spreads beams sideways through cells of ~1.5 optical depths ("false
//! scattering"), so even the converged mode stays ~10% off a path tracer
//! however long it iterates (`docs/accuracy.md`). A Monte Carlo estimate has
//! no such bias, only noise, which falls as photons are added.
//!
//! **Photons, aimed at the medium.** Each component's light enters the lit
//! window from outside, and only lines that meet medium matter. Along a
//! direction of travel d, a photon picks one of the N cells with medium
//! uniformly and a uniform point of its shadow (a face it enters by, chosen
//! by projected area, and a uniform point on it; the shadow's area is
//! A(d) = |dx| + |dy| + |dz|). The line's density is then n / (N·A), n the
//! cells with medium it crosses (its first flight counts them), so its
//! weight N·A / n keeps the estimate unbiased where shadows overlap
//! (one-sample balance heuristic). Photon i of a batch takes
//! frac(shift + i·φ) for its source and cell ([`GOLDEN`]), so each batch
//! spreads its photons evenly over them:
//! - the sun (its component only, with the `direct_sun` effect): d = −sun,
//!   unit irradiance;
//! - the background ([`Environment::background`]: sky above, and below it
//!   the ground the sun or sky lights): a hemisphere chosen by its power and
//!   a uniform direction ω in it, d = −ω, radiance L(ω) over the
//!   direction's density (the sun's background is its ground light only, so
//!   none of its photons look at the black sky). The sky's components see
//!   the same directions with different radiances, so [`bake`] carries
//!   several components on the same paths.
//!
//! A photon starts where its line enters the window, flies exactly through
//! the voxels (free-flight optical depth −ln u; [`super::tracking`] crosses
//! clear bricks a cube at a time and clear cells of occupied ones without
//! reading them), scatters with probability albedo into an HG(g) direction,
//! and ends by leaving the window or by Russian roulette: no bounce cap
//! (albedo 0.99999 needs hundreds of bounces). A path that scatters
//! [`MAX_EVENTS`] times is cut and counted in the report (only an opaque
//! voxel of σt·h ≫ 1 with albedo 1 gets there).
//!
//! **Track-length estimator.** Every segment adds length × weight × Y_k(d)
//! to the voxel it crosses, so each voxel a photon passes gets information,
//! not only those where it scatters: the volume average over the voxel of
//! ∫ L(x, ω) Y_k(ω) dω is (Φ / N) Σ ℓ·w·Y_k / V, and with ℓ in voxels and Φ
//! in voxel² the voxel size cancels. A photon's first flight, from where it
//! enters, is tallied by its expectation instead (each cell of the line gets
//! e^{−τ_in}·(1 − e^{−σℓ})/σ), which is exact for the unscattered light
//! along that line and adds no noise of its own; the point it scatters at
//! is drawn on the same line. (Tallying later flights by their expectation
//! too, to optical depth 1, 3 or 40, was measured: the noise at equal
//! photons fell 0–3% and the time rose 7–80%; the noise is in where paths
//! go, not in how far each flight reaches.)
//!
//! **Batches, noise, reproducibility.** Photons come in batches
//! ([`batch_photons`]), batch b drawing from its own stream
//! `SplitMix64::for_stream(seed, b)`. A batch sums its segments in f32 in
//! its own order, then adds them as integers (fixed point, 2^-24) to its
//! thread's tallies; integer sums are exact and the same in any order, so
//! the result is bit-identical on any number of threads. Tallies are kept
//! for voxels with medium only: 12·k + 64 bytes per such voxel, component
//! and thread (k coefficients), the SH grids' 4·k. Batch b also adds
//! its band-0 tally to bucket b mod [`BUCKETS`]; after every [`BUCKETS`] batches the
//! spread of the buckets gives each voxel's standard error, and the bake
//! stops when the RMS relative error of band 0 over the voxels more than one
//! optical depth from the sun is at most `noise`, or at `max_photons`, or
//! when `time_budget` seconds have passed, whichever comes first.
//!
//! **Two passes, one target.** The sun's beam and the sky's components
//! light the cloud on different paths, so they are baked in two passes
//! with streams of their own, a round of [`BUCKETS`] batches at a time.
//! The target is judged on the light as the scene colours it (Σ colour ×
//! component, the worst RGB channel: what a render shows) unless
//! `noise_of = components`; the passes' variances add, and each round goes
//! to the pass with the most squared error per second spent, which is
//! where a second removes the most (docs/conventions.md, "Path-traced
//! bake"). On the default cloudscape, whose sun is 76–87% of the light,
//! this took 1% from 68.9 s (every component at 1%) to 30.8 s (the sun at
//! 1.1%, the sky at 2.6%), and two seeds' coloured light differed by
//! 1.39% RMS, √2 × the 0.98% each reported.
//!
//! **Where the time and the noise are** (the default cloudscape, 3 bands,
//! counted on one thread for the sun's bake): a photon costs ~3 µs on a
//! core – half of it the first flight (the whole line walked to count n: 52
//! cell steps and 3 leaps, 16 cells with medium), half the scattered path
//! (7 events, 37 cell steps, 18 tallied crossings) – and the noise is about
//! a quarter the line's (the first flight's tallies and which line a path
//! starts on) and three quarters the scattered paths'. The noise is even
//! across the judged voxels (median 2.6%, 90th percentile 4.1% at an RMS of
//! 2.9%), so no voxel is starved: what a percent costs is paths × the cost
//! of one. Measured and not kept, because noise² × seconds did not fall
//! (or fell too little to pay for its code):
//! - M scattering points drawn on each first line (M = 2, 3, 4: the line's
//!   share of the noise stays);
//! - a weight window from the first round's light (split where a path is
//!   heavier than its voxel's light calls for, roulette where lighter:
//!   equal tracks per voxel);
//! - the cell, the face point and the sky direction from one 3-D Kronecker
//!   sequence instead of the cell alone;
//! - lines uniform over the medium's shadow instead of ∝ n (a face through
//!   which light enters the medium, chosen by projected area, kept only if
//!   nothing lies upstream of it; the walk then stops at the scattering
//!   point): 1.7× the variance per line, as lines through much medium start
//!   the long paths that light the cloud's inside – so n, and the whole
//!   line, stay;
//! - lines ∝ Σ q over their cells instead of n, q = σt, 1 + τ_sun or
//!   √(1 + τ_sun): the noise per photon 0.99–1.6× and each photon dearer;
//! - the sun's beam as a randomly shifted lattice of lines with M ≈ κ·n
//!   paths each (each line walked once, its first events stratified in
//!   depth): 1.14× on the sun's bake (the ground's photons, a third of it,
//!   and the scattered paths unchanged);
//! - the sun's and the sky's components in one bake (the ground's photons
//!   shared): no gain, as the tally rows triple;
//! - the share of the sun's beam in the sun's bake other than its power
//!   (0.5, 0.85 against 0.67), and the cell walk without branches (slower);
//! - a batch in lock step, its photons sorted by their cells' Morton order
//!   before each event (1.08× slower, paired), and on top of it Array-RQMC
//!   (L'Ecuyer et al.; Keller & Wächter's sorted Markov chains): each
//!   event's three uniforms from a randomly shifted R3 lattice in that
//!   order – the noise at equal photons 3.26% against 3.27%, as a
//!   photon's state is 5-D and the tallies are 160,000 integrals, not one.
//!
//! By scattering order (the sun's bake, 2²¹ photons, the judged voxels):
//! the unscattered light is 13.5% of their light, one event 9.8%, two and
//! three 16.3%, four and more 60.4% – and the last carries ~95% of the
//! variance: the noise is the diffusive random walk inside the clouds.
//! That light is not smooth at the voxel: averaged over 2³ blocks (8× the
//! paths per tally), blockwise or trilinear between the blocks, it read
//! 2.7% and 4.3% low in the clouds' inner voxels, whose σt·h is several
//! optical depths. With the tallies' adds removed the bake took as long
//! (1.03×, paired): the time is in the walk and the events, and the
//! profile of the photon loop is flat. Also measured and not kept (paired,
//! 2²¹ photons of the sun, where two runs of one build differ by up to
//! ±10% and their median by ~4%): flights that end in their first cell
//! (37% of them) done without the walk's set-up (1.05–1.08× slower: the
//! other 63% pay the look), the first flight's visitor reduced to a push
//! so that it is compiled into the walk (1.00×), the azimuth from a point
//! of the unit disk instead of sin_cos (1.00×), e^{−x} as an inline
//! polynomial instead of libm's (1.07× slower: its chain of dependent
//! multiply-adds is longer than the call). The noise does not depend on
//! the depth (1.00%, 0.99%, 0.95%, 0.98% and 1.11% RMS for τ' in 0.25–0.5,
//! 1–2, 2–4, 4–8 and over 8, two seeds at 1%), so which voxels are judged
//! does not change the cost.

use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use glam::Vec3;
use serde::Serialize;

use super::delta_m::Truncation;
use super::model::{Component, Environment, Medium};
use super::monte_carlo::{sample_hg, sample_sphere, RR_START, RR_THRESHOLD};
use super::tracking::{Flight, Tracker};
use super::{sh, sweep, Effects, Lit};
use crate::rng::SplitMix64;
pub use crate::scene::NoiseOf;

/// Photons per batch: a batch is the unit of work of a thread and of the
/// noise estimate's streams. At its end it turns its f32 sums into integers,
/// one per coefficient of each voxel, so on a large cloud a
/// small batch spends more time there than on its photons (measured: 17% at
/// 4096 photons on the default cloudscape's 18,000 voxels); a batch is
/// therefore about 4 photons per voxel with medium, within these bounds.
pub const BATCH_PHOTONS: [u64; 2] = [4096, 1 << 16];

/// The batch size for a cloud of `voxels` voxels with medium.
pub fn batch_photons(voxels: usize) -> u64 {
    (4 * voxels as u64).next_power_of_two().clamp(BATCH_PHOTONS[0], BATCH_PHOTONS[1])
}
/// The golden ratio's fractional part: photon n of a batch takes
/// frac(shift + n·φ) for its source and cell, which spreads every prefix of
/// a batch evenly over them (and is uniform for a uniform shift).
const GOLDEN: f64 = 0.618_033_988_749_894_9;
/// Independent buckets of batches the noise is estimated from.
pub const BUCKETS: usize = 8;
/// A path that scatters this often is cut (counted in the report).
pub const MAX_EVENTS: u32 = 100_000;
/// Fixed-point scale of the tallies.
const SCALE: f64 = (1u64 << 24) as f64;

/// When the bake stops.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct BakeSettings {
    /// Target RMS relative standard error of band 0 (e.g. 0.01).
    pub noise: f64,
    /// Seconds for this bake at most.
    pub time_budget: f64,
    pub max_photons: u64,
    pub seed: u64,
    /// What `noise` is judged on.
    pub of: NoiseOf,
}

impl Default for BakeSettings {
    /// The scene's defaults: 1% noise, 60 s, seed 0.
    fn default() -> Self {
        BakeSettings { noise: 0.01, time_budget: 60.0, max_photons: 1 << 32, seed: 0, of: NoiseOf::Light }
    }
}

/// What one component's bake did.
#[derive(Clone, Debug, Serialize)]
pub struct BakeReport {
    pub photons: u64,
    pub batches: u64,
    /// Photons per batch ([`batch_photons`]).
    pub batch_photons: u64,
    /// Scattering events and voxel crossings (tallied segments, in cloud voxels).
    pub events: u64,
    pub crossings: u64,
    pub seconds: f64,
    /// This component's estimated RMS relative standard error of band 0,
    /// over the judged voxels.
    pub noise: f64,
    /// The noise the target was judged on (the light's or the worst
    /// component's, as `noise_of` says), and the voxels it is taken over.
    pub light_noise: f64,
    pub noise_of: NoiseOf,
    pub noise_voxels: usize,
    /// The median and the 90th percentile of those voxels' relative errors
    /// (of what `light_noise` is the RMS of): how even the noise is.
    pub noise_median: f64,
    pub noise_p90: f64,
    /// "noise", "photons" or "time".
    pub stopped_by: &'static str,
    /// Paths cut at [`MAX_EVENTS`].
    pub cut_paths: u64,
    /// Per cell of the lit window, the standard error of this component's
    /// band-0 coefficient (0 without medium), from the buckets' spread.
    #[serde(skip)]
    pub standard_error: Vec<f32>,
}

/// Passes a bake runs at most: the sun's and the sky's.
const MAX_PASSES: usize = 2;
/// The most components one bake carries (sun, sky zenith, sky horizon).
const MAX_COMPONENTS: usize = 3;

/// Where photons come from, and the total power they stand for.
struct Sources {
    /// The cells with medium.
    cells: Vec<[i64; 3]>,
    components: Vec<Component>,
    /// The sun's beam, when the bake holds the sun and its direct light.
    sun_power: f64,
    background_power: f64,
    /// The share of the background's photons that come from the sky above
    /// (the rest from the ground below).
    p_sky: f64,
    dims: [f64; 3],
}

/// A photon: start point, its cell, direction, weight per component.
type Photon = ([f64; 3], [i64; 3], Vec3, [f64; MAX_COMPONENTS]);

/// The area of a cell's shadow on a plane perpendicular to `d`.
fn shadow_area(d: Vec3) -> f64 {
    (d.x.abs() + d.y.abs() + d.z.abs()) as f64
}

impl Sources {
    fn new(
        env: &Environment,
        components: &[Component],
        effects: &Effects,
        dims: [usize; 3],
        cells: Vec<[i64; 3]>,
    ) -> Self {
        let m = cells.len() as f64;
        let with_sun = components.contains(&Component::Sun) && effects.direct_sun;
        let sun_power = if with_sun { m * shadow_area(env.sun) } else { 0.0 };
        // The background's power, ∫ ΣL_c(ω)·N·A(ω) dω, over the sky above
        // and the ground below, from a fixed set of directions: it only
        // shares photons between the sources and the two hemispheres.
        let dirs = sh::Quadrature::fibonacci(256);
        let mut hemisphere_power = [0.0f64; 2];
        for w in &dirs.directions {
            let radiance: f64 = components.iter().map(|c| env.background(*c, *w) as f64).sum();
            hemisphere_power[usize::from(w.z <= 0.0)] +=
                4.0 * std::f64::consts::PI * radiance * m * shadow_area(*w) / dirs.directions.len() as f64;
        }
        let background_power = hemisphere_power[0] + hemisphere_power[1];
        let p_sky = if background_power > 0.0 { hemisphere_power[0] / background_power } else { 0.5 };
        Sources {
            cells,
            components: components.to_vec(),
            sun_power,
            background_power,
            p_sky,
            dims: dims.map(|d| d as f64),
        }
    }

    fn power(&self) -> f64 {
        self.sun_power + self.background_power
    }

    /// A photon whose weights are relative to [`Sources::power`] / N, or
    /// `None` for one that brings no light (it still counts in N).
    #[inline(always)]
    fn emit(&self, env: &Environment, x: f64, rng: &mut SplitMix64) -> Option<Photon> {
        let p_sun = self.sun_power / self.power();
        let mut weights = [0.0f64; MAX_COMPONENTS];
        let sun_photon = x < p_sun;
        // x picks the source and the cell: uniform in its range either way.
        let x = if sun_photon { x / p_sun } else { (x - p_sun) / (1.0 - p_sun) };
        let d = if sun_photon {
            let sun =
                self.components.iter().position(|c| *c == Component::Sun).expect("the beam is the sun's");
            weights[sun] = 1.0 / p_sun;
            -env.sun
        } else {
            // A hemisphere by its power, a uniform direction in it.
            let w = sample_sphere(rng);
            let from_sky = rng.next_f64() < self.p_sky;
            let w = if (w.z > 0.0) == from_sky { w } else { Vec3::new(w.x, w.y, -w.z) };
            let pdf = if from_sky { self.p_sky } else { 1.0 - self.p_sky } / (2.0 * std::f64::consts::PI);
            let mut any = false;
            for (c, weight) in self.components.iter().zip(weights.iter_mut()) {
                let radiance = env.background(*c, w) as f64;
                *weight = radiance / pdf / (1.0 - p_sun);
                any |= radiance > 0.0;
            }
            if !any {
                return None;
            }
            -w
        };
        // A uniform point of a uniform cell's shadow: a face the ray enters
        // by, chosen by its projected area, and a uniform point on it. The
        // line's density is then n / (N·A), n the cells with medium it
        // crosses (counted on its first flight, which divides by n).
        let cell = self.cells[(x * self.cells.len() as f64) as usize % self.cells.len()];
        let along = d.abs();
        let pick = rng.next_f64() * (along.x + along.y + along.z) as f64;
        let axis = if pick < along.x as f64 {
            0
        } else if pick < (along.x + along.y) as f64 {
            1
        } else {
            2
        };
        let mut x: [f64; 3] = std::array::from_fn(|a| cell[a] as f64 + rng.next_f64());
        x[axis] = cell[axis] as f64 + if d[axis] > 0.0 { 0.0 } else { 1.0 };
        let area_weight = self.cells.len() as f64 * shadow_area(d) / self.power();
        let (p, c) = self.enter(x, d)?;
        Some((p, c, d, weights.map(|w| w * area_weight)))
    }

    /// Where the line through `x` along `d` enters the window, if it does.
    #[inline(always)]
    fn enter(&self, x: [f64; 3], d: Vec3) -> Option<([f64; 3], [i64; 3])> {
        let (mut t0, mut t1) = (f64::NEG_INFINITY, f64::INFINITY);
        for a in 0..3 {
            let da = d[a] as f64;
            if da == 0.0 {
                if x[a] < 0.0 || x[a] > self.dims[a] {
                    return None;
                }
                continue;
            }
            let (ta, tb) = ((0.0 - x[a]) / da, (self.dims[a] - x[a]) / da);
            t0 = t0.max(ta.min(tb));
            t1 = t1.min(ta.max(tb));
        }
        if t0 >= t1 {
            return None;
        }
        let p: [f64; 3] = std::array::from_fn(|a| x[a] + t0 * d[a] as f64);
        let cell = std::array::from_fn(|a| (p[a].floor() as i64).clamp(0, self.dims[a] as i64 - 1));
        Some((p, cell))
    }
}

/// One thread's tallies: totals and noise buckets as integers, and the
/// running batch in f32. A voxel's row holds
/// `k` coefficients per component; the buckets hold band 0 per component.
struct Tally {
    row: usize,
    components: usize,
    total: Vec<i64>,
    buckets: Vec<i64>,
    batch: Vec<f32>,
    voxels: usize,
}

impl Tally {
    fn new(voxels: usize, k: usize, components: usize) -> Tally {
        Tally {
            row: k * components,
            components,
            total: vec![0; voxels * k * components],
            buckets: vec![0; voxels * BUCKETS * components],
            batch: vec![0.0f32; voxels * k * components],
            voxels,
        }
    }

    /// Adds `amount` × `row` to voxel `a`'s row of the running batch.
    #[inline(always)]
    fn add(&mut self, a: usize, amount: f64, row: &[f32]) {
        let amount = amount as f32;
        for (t, w) in self.batch[a * row.len()..][..row.len()].iter_mut().zip(row) {
            *t += amount * w;
        }
    }

    /// Adds the batch to the totals and to `bucket`, and clears it. Every
    /// voxel is visited: a batch holds about 4 photons per voxel, so most
    /// are touched, and keeping a list of them cost more per crossing.
    fn close_batch(&mut self, bucket: usize) {
        let (voxels, row, k) = (self.voxels, self.row, self.row / self.components);
        for a in 0..voxels {
            for j in 0..row {
                let q = (self.batch[a * row + j] as f64 * SCALE).round() as i64;
                self.batch[a * row + j] = 0.0;
                self.total[a * row + j] += q;
                if j % k == 0 {
                    self.buckets[((j / k) * BUCKETS + bucket) * voxels + a] += q;
                }
            }
        }
    }
}

/// The judged noise and what each pass adds to it.
struct Judgement {
    /// The RMS relative standard error the target is judged on.
    noise: f64,
    /// Per judged voxel, the relative standard error that RMS is taken of.
    errors: Vec<f64>,
    /// Per pass, how much another second of it lowers the noise (the pass
    /// with the most gets the next round).
    priority: Vec<f64>,
}

/// Bakes the light of `components` over `medium` (the lit window), each
/// with its colour (linear RGB: the sun's colour × intensity, the sky's
/// colours), which weights the components where the noise is judged on the
/// light as the scene colours it ([`NoiseOf::Light`]).
///
/// Two passes: the sun's (its beam), and the sky's components together
/// (one set of paths, each carrying both radiances). They run a round at a
/// time, each round going to the pass that lowers the judged noise most per
/// second, until the target, the photons or the time is reached. Returns,
/// per component, the [`Lit`] the other modes return (diffuse SH per voxel,
/// the sun's optical depth) and what its pass did.
#[allow(clippy::too_many_arguments)]
pub fn bake(
    medium: &Medium,
    truncation: &Truncation,
    env: &Environment,
    components: &[Component],
    colors: &[[f32; 3]],
    effects: &Effects,
    bands: usize,
    settings: &BakeSettings,
) -> Vec<(Lit, BakeReport)> {
    assert_eq!(components.len(), colors.len(), "path-traced bake: a colour per component");
    let start = Instant::now();
    let deadline = start + Duration::from_secs_f64(settings.time_budget.clamp(0.0, 1e9));
    // The beam the renderers draw is the scaled medium's, e^{−τ'}; σt' is
    // σt times one factor, so τ' is τ times it.
    let scale = truncation.extinction_scale();
    let tau_sun: Vec<f32> =
        sweep::sun_optical_depth(medium, env.sun).into_iter().map(|t| t * scale).collect();
    let tracker = Tracker::new(medium);
    // Tallies only where there is medium: every renderer weights the light
    // by σs, and the SH grids are written where σt > 0 only.
    let voxels = tracker.tallied.len();
    // The noise is judged where light has been scattered: voxels more than
    // one optical depth from the sun (all lit voxels in a thin cloud).
    let mut judged: Vec<usize> = (0..voxels).filter(|&a| tau_sun[tracker.tallied[a]] >= 1.0).collect();
    if judged.is_empty() {
        judged = (0..voxels).collect();
    }
    let groups: Vec<Vec<usize>> = [
        (0..components.len()).filter(|&i| components[i] == Component::Sun).collect::<Vec<_>>(),
        (0..components.len()).filter(|&i| components[i] != Component::Sun).collect(),
    ]
    .into_iter()
    .filter(|g| !g.is_empty())
    .collect();
    let cells: Vec<[i64; 3]> = (0..voxels as u32).map(|t| tracker.cell_of(t)).collect();
    let k = sh::coefficient_count(bands);
    let mut passes: Vec<Pass> = groups
        .iter()
        .enumerate()
        .map(|(n, group)| {
            let members: Vec<Component> = group.iter().map(|&i| components[i]).collect();
            let sources = Sources::new(env, &members, effects, medium.dims, cells.clone());
            let colors = group.iter().map(|&i| colors[i]).collect();
            Pass::new(n, sources, colors, voxels, k)
        })
        .collect();
    let names: Vec<&str> = components.iter().map(|c| c.name()).collect();
    let label = format!("bake {}", names.join("+"));
    let budget = settings.time_budget.max(0.0);
    let bar = crate::progress::bar((budget * 10.0).ceil() as u64, &label);
    let batch_size = batch_photons(voxels);
    let job = Job {
        tracker: &tracker,
        env,
        medium,
        bands,
        batch_photons: batch_size,
        seed: settings.seed,
        deadline,
    };
    let nothing = voxels == 0 || passes.iter().all(|p| p.sources.power() <= 0.0);
    let mut judgement = Judgement { noise: 0.0, errors: vec![0.0; judged.len()], priority: Vec::new() };
    let mut stopped_by = "noise";
    if !nothing {
        for pass in passes.iter_mut().filter(|p| p.sources.power() > 0.0) {
            pass.round(&job);
        }
        loop {
            for pass in &mut passes {
                pass.judge(voxels, &judged);
            }
            judgement = match settings.of {
                NoiseOf::Light => judge_light(&passes, voxels, &judged),
                NoiseOf::Components => judge_components(&passes, voxels, &judged),
            };
            let elapsed = start.elapsed().as_secs_f64();
            bar.set_position(((elapsed * 10.0) as u64).min(bar.length().unwrap_or(0)));
            bar.set_message(format!("{label} {:.2}%", 100.0 * judgement.noise));
            if judgement.noise <= settings.noise {
                break;
            }
            if elapsed >= budget {
                stopped_by = "time";
                break;
            }
            let next = (0..passes.len())
                .filter(|&p| passes[p].sources.power() > 0.0 && passes[p].photons < settings.max_photons)
                .max_by(|&a, &b| judgement.priority[a].total_cmp(&judgement.priority[b]));
            let Some(next) = next else {
                stopped_by = "photons";
                break;
            };
            passes[next].round(&job);
        }
    }
    bar.finish_and_clear();
    let mut errors = judgement.errors.clone();
    errors.sort_by(f64::total_cmp);
    let at = |q: f64| {
        if errors.is_empty() {
            0.0
        } else {
            errors[((errors.len() - 1) as f64 * q).round() as usize]
        }
    };
    let summary = BakeReport {
        photons: 0,
        batches: 0,
        batch_photons: batch_size,
        events: 0,
        crossings: 0,
        seconds: 0.0,
        noise: 0.0,
        light_noise: judgement.noise,
        noise_of: settings.of,
        noise_voxels: judged.len(),
        noise_median: at(0.5),
        noise_p90: at(0.9),
        stopped_by,
        cut_paths: 0,
        standard_error: Vec::new(),
    };
    let mut out: Vec<Option<(Lit, BakeReport)>> = components.iter().map(|_| None).collect();
    for (pass, group) in passes.iter().zip(&groups) {
        for (ci, &i) in group.iter().enumerate() {
            out[i] = Some(pass.result(
                ci,
                &tracker,
                &tau_sun,
                env,
                effects,
                bands,
                medium.sigma_t.len(),
                &summary,
            ));
        }
    }
    out.into_iter().map(|r| r.expect("every component is in a pass")).collect()
}

/// What every batch of a bake shares.
struct Job<'a> {
    tracker: &'a Tracker,
    env: &'a Environment,
    medium: &'a Medium<'a>,
    bands: usize,
    batch_photons: u64,
    seed: u64,
    deadline: Instant,
}

/// The components that share photon paths, and what their photons have
/// tallied so far.
struct Pass {
    /// Which pass of the bake: its batches draw from their own streams.
    index: usize,
    sources: Sources,
    colors: Vec<[f32; 3]>,
    /// One per thread.
    tallies: Vec<Tally>,
    /// The threads' buckets summed: per component, bucket and voxel, band 0.
    buckets: Vec<i64>,
    photons: u64,
    batches: u64,
    events: u64,
    crossings: u64,
    cut: u64,
    seconds: f64,
    /// Each component's own RMS relative error over the judged voxels.
    noises: Vec<f64>,
}

impl Pass {
    fn new(index: usize, sources: Sources, colors: Vec<[f32; 3]>, voxels: usize, k: usize) -> Pass {
        let nc = colors.len();
        let threads = rayon::current_num_threads().max(1);
        Pass {
            index,
            sources,
            colors,
            tallies: (0..threads).map(|_| Tally::new(voxels, k, nc)).collect(),
            buckets: vec![0; voxels * BUCKETS * nc],
            photons: 0,
            batches: 0,
            events: 0,
            crossings: 0,
            cut: 0,
            seconds: 0.0,
            noises: vec![0.0; nc],
        }
    }

    /// Each tally unit's light: the power per photon, in fixed point.
    fn per_unit(&self) -> f64 {
        if self.photons == 0 {
            0.0
        } else {
            self.sources.power() / self.photons as f64 / SCALE
        }
    }

    /// One round: [`BUCKETS`] batches, shared out to the threads; every
    /// batch adds integers, so who runs which does not matter.
    fn round(&mut self, job: &Job) {
        let begun = Instant::now();
        let first = self.batches;
        let next = AtomicUsize::new(0);
        let (events, crossings, cut, emitted) =
            (AtomicU64::new(0), AtomicU64::new(0), AtomicU64::new(0), AtomicU64::new(0));
        let k = sh::coefficient_count(job.bands);
        let (sources, stream) = (&self.sources, (self.index as u64) << 48);
        std::thread::scope(|s| {
            for tally in self.tallies.iter_mut() {
                let (next, events, crossings, cut, emitted) = (&next, &events, &crossings, &cut, &emitted);
                s.spawn(move || {
                    let mut walk = Walk {
                        tracker: job.tracker,
                        k,
                        bands: job.bands,
                        tally,
                        events: 0,
                        crossings: 0,
                        cut: 0,
                        line: Vec::new(),
                    };
                    loop {
                        let i = next.fetch_add(1, Ordering::Relaxed);
                        if i >= BUCKETS {
                            break;
                        }
                        let batch = first + i as u64;
                        let mut rng = SplitMix64::for_stream(job.seed, stream + batch);
                        let shift = rng.next_f64();
                        let work = Batch {
                            sources,
                            env: job.env,
                            medium: job.medium,
                            shift,
                            photons: job.batch_photons,
                            deadline: job.deadline,
                        };
                        let n = walk.photons(&work, &mut rng);
                        walk.tally.close_batch(batch as usize % BUCKETS);
                        emitted.fetch_add(n, Ordering::Relaxed);
                    }
                    events.fetch_add(walk.events, Ordering::Relaxed);
                    crossings.fetch_add(walk.crossings, Ordering::Relaxed);
                    cut.fetch_add(walk.cut, Ordering::Relaxed);
                });
            }
        });
        self.batches += BUCKETS as u64;
        self.photons += emitted.into_inner();
        self.events += events.into_inner();
        self.crossings += crossings.into_inner();
        self.cut += cut.into_inner();
        let tallies = &self.tallies;
        self.buckets
            .iter_mut()
            .enumerate()
            .for_each(|(n, s)| *s = tallies.iter().map(|t| t.buckets[n]).sum());
        self.seconds += begun.elapsed().as_secs_f64();
    }

    /// Component `c`'s buckets: per bucket and voxel.
    fn component_buckets(&self, c: usize, voxels: usize) -> &[i64] {
        &self.buckets[c * BUCKETS * voxels..][..BUCKETS * voxels]
    }

    /// Each component's own noise over `judged`.
    fn judge(&mut self, voxels: usize, judged: &[usize]) {
        for c in 0..self.colors.len() {
            self.noises[c] = if self.sources.power() > 0.0 {
                rms_noise(self.component_buckets(c, voxels), voxels, judged)
            } else {
                0.0
            };
        }
    }

    /// Component `ci`'s light and report.
    #[allow(clippy::too_many_arguments)]
    fn result(
        &self,
        ci: usize,
        tracker: &Tracker,
        tau_sun: &[f32],
        env: &Environment,
        effects: &Effects,
        bands: usize,
        cells: usize,
        summary: &BakeReport,
    ) -> (Lit, BakeReport) {
        let component = self.sources.components[ci];
        let (k, nc, voxels) = (sh::coefficient_count(bands), self.colors.len(), tracker.tallied.len());
        let per_unit = self.per_unit();
        let with_sun = component == Component::Sun && effects.direct_sun;
        // The tallies hold the whole light, the sun's unscattered beam
        // included; the δ-M beam e^{−τ'}·Y(sun) is taken out, since the
        // renderers add it back (and scatter it by the exact lobe).
        let mut y_sun = [0.0f32; 64];
        if with_sun {
            sh::eval(bands, env.sun, &mut y_sun[..k]);
        }
        let mut diffuse = vec![0.0f32; cells * k];
        for (a, &c) in tracker.tallied.iter().enumerate() {
            let beam = if with_sun { (-tau_sun[c] as f64).exp() } else { 0.0 };
            for j in 0..k {
                let n = a * k * nc + ci * k + j;
                let sum: i128 = self.tallies.iter().map(|t| t.total[n] as i128).sum();
                diffuse[c * k + j] = (sum as f64 * per_unit - beam * y_sun[j] as f64) as f32;
            }
        }
        let tau = if with_sun { tau_sun.to_vec() } else { vec![0.0; cells] };
        // Var(total) = BUCKETS × the buckets' sample variance.
        let buckets = self.component_buckets(ci, voxels);
        let mut standard_error = vec![0.0f32; cells];
        for (a, &c) in tracker.tallied.iter().enumerate() {
            let x: [f64; BUCKETS] = std::array::from_fn(|b| buckets[b * voxels + a] as f64);
            standard_error[c] = ((BUCKETS as f64 * sample_variance(&x)).sqrt() * per_unit) as f32;
        }
        let report = BakeReport {
            photons: self.photons,
            batches: self.batches,
            events: self.events,
            crossings: self.crossings,
            seconds: self.seconds,
            noise: self.noises[ci],
            cut_paths: self.cut,
            standard_error,
            ..summary.clone()
        };
        (Lit::new(diffuse, tau, bands, with_sun.then_some(env.sun)), report)
    }
}

/// The buckets' sample variance.
fn sample_variance(x: &[f64; BUCKETS]) -> f64 {
    let mean = x.iter().sum::<f64>() / BUCKETS as f64;
    x.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / (BUCKETS - 1) as f64
}

/// [`NoiseOf::Components`]: the worst component's noise; the next round
/// goes to the pass whose worst component is the noisiest.
fn judge_components(passes: &[Pass], voxels: usize, judged: &[usize]) -> Judgement {
    let worst = |p: &Pass| p.noises.iter().copied().fold(0.0, f64::max);
    let priority: Vec<f64> = passes.iter().map(worst).collect();
    let p = (0..passes.len()).max_by(|&a, &b| priority[a].total_cmp(&priority[b])).unwrap_or(0);
    let c = (0..passes[p].noises.len()).max_by(|&a, &b| passes[p].noises[a].total_cmp(&passes[p].noises[b]));
    let errors = voxel_noise(passes[p].component_buckets(c.unwrap_or(0), voxels), voxels, judged);
    Judgement { noise: priority[p], errors, priority }
}

/// [`NoiseOf::Light`]: per voxel and colour channel, the relative error of
/// the light the scene colours, Σ colour × component (the passes'
/// estimates are independent, so their variances add; the components of
/// one pass share its paths, so its variance is that of their coloured
/// sum); the RMS over the voxels of the worst channel. A pass's priority is
/// its share of that channel's squared error per second it has run, the
/// rate at which another second of it lowers the error (its variance falls
/// as 1/time): giving each round to the highest spends the time where it
/// buys the most.
fn judge_light(passes: &[Pass], voxels: usize, judged: &[usize]) -> Judgement {
    assert!(passes.len() <= MAX_PASSES, "the bake has the sun's pass and the sky's");
    let mut worst = Judgement { noise: -1.0, errors: Vec::new(), priority: vec![0.0; passes.len()] };
    for ch in 0..3 {
        if passes.iter().all(|p| p.colors.iter().all(|c| c[ch] == 0.0)) {
            continue;
        }
        let mut share = vec![0.0f64; passes.len()];
        let errors: Vec<f64> = judged
            .iter()
            .map(|&a| {
                let (mut mean, mut var) = (0.0f64, [0.0f64; MAX_PASSES]);
                for (n, p) in passes.iter().enumerate() {
                    let u = p.per_unit();
                    let x: [f64; BUCKETS] = std::array::from_fn(|b| {
                        (0..p.colors.len())
                            .map(|c| {
                                p.colors[c][ch] as f64 * p.component_buckets(c, voxels)[b * voxels + a] as f64
                            })
                            .sum()
                    });
                    mean += u * x.iter().sum::<f64>();
                    var[n] = u * u * BUCKETS as f64 * sample_variance(&x);
                }
                if mean <= 0.0 {
                    // No light yet: every pass may still bring some.
                    share.iter_mut().for_each(|s| *s += 1.0);
                    return 1.0;
                }
                for (s, v) in share.iter_mut().zip(&var) {
                    *s += v / (mean * mean);
                }
                (var.iter().sum::<f64>()).sqrt() / mean
            })
            .collect();
        let noise = (errors.iter().map(|e| e * e).sum::<f64>() / errors.len().max(1) as f64).sqrt();
        if noise > worst.noise {
            let priority = share.iter().zip(passes).map(|(s, p)| s / p.seconds.max(1e-9)).collect();
            worst = Judgement { noise, errors, priority };
        }
    }
    worst.noise = worst.noise.max(0.0);
    worst
}

/// RMS relative standard error of band 0 over `judged`, from the buckets'
/// spread (a voxel no photon reached counts as 100%).
fn rms_noise(buckets: &[i64], voxels: usize, judged: &[usize]) -> f64 {
    let errors = voxel_noise(buckets, voxels, judged);
    (errors.iter().map(|e| e * e).sum::<f64>() / judged.len() as f64).sqrt()
}

/// Each judged voxel's relative standard error of band 0.
fn voxel_noise(buckets: &[i64], voxels: usize, judged: &[usize]) -> Vec<f64> {
    let m = BUCKETS as f64;
    judged
        .iter()
        .map(|&a| {
            let x: [f64; BUCKETS] = std::array::from_fn(|b| buckets[b * voxels + a] as f64);
            let mean = x.iter().sum::<f64>() / m;
            if mean <= 0.0 {
                return 1.0;
            }
            let var = x.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / (m - 1.0);
            (var / m).sqrt() / mean
        })
        .collect()
}

/// Set by a test to run the baseline build of [`Walk::photons`] where the
/// processor could take the other (both must give the same bits).
static BASELINE_ONLY: AtomicBool = AtomicBool::new(false);

/// One batch's work: photon i takes frac(shift + i·φ) for its source and cell.
struct Batch<'a> {
    sources: &'a Sources,
    env: &'a Environment,
    medium: &'a Medium<'a>,
    shift: f64,
    photons: u64,
    deadline: Instant,
}

/// One thread's photons.
struct Walk<'a> {
    tracker: &'a Tracker,
    k: usize,
    bands: usize,
    tally: &'a mut Tally,
    events: u64,
    crossings: u64,
    cut: u64,
    /// The first flight's cells with medium: tally, expected length.
    line: Vec<(u32, f64)>,
}

impl Walk<'_> {
    /// A photon's first flight, from where its line enters the window:
    /// every cell with medium on the line gets the expected length of the
    /// unscattered flight in it, e^{−τ_in}·(1 − e^{−σℓ})/σ (the track-length
    /// estimator's expectation over the flight's length, so it adds no
    /// noise of its own). Divides `weights` by n, the cells with medium the
    /// line crosses ([`Sources::emit`]), and returns where the flight
    /// scatters, drawn along the same line.
    #[inline(always)]
    fn first_flight(
        &mut self,
        p: [f64; 3],
        c: [i64; 3],
        d: Vec3,
        weights: &mut [f64],
        rng: &mut SplitMix64,
    ) -> Option<([f64; 3], [i64; 3])> {
        // One pass: each cell's expected length and where the flight
        // scatters (drawn now); the weights wait for n.
        let goal = -rng.next_open_f64().ln();
        let mut line = std::mem::take(&mut self.line);
        line.clear();
        let mut event = None;
        let (mut tau, mut transmittance) = (0.0f64, 1.0f64);
        let tracker = self.tracker;
        tracker.fly(p, c, d, f64::MAX, |a, length, sigma, entry| {
            let x = sigma * length;
            let through = (-x).exp();
            let expected =
                transmittance * if x > 1e-6 { (1.0 - through) / sigma } else { length * (1.0 - x / 2.0) };
            if event.is_none() && goal <= tau + x {
                let t = entry + ((goal - tau) / sigma).min(length);
                event = Some((std::array::from_fn(|i| p[i] + d[i] as f64 * t), tracker.cell_of(a)));
            }
            tau += x;
            transmittance *= through;
            line.push((a, expected));
        });
        self.crossings += line.len() as u64;
        let n = line.len().max(1) as f64;
        weights.iter_mut().for_each(|w| *w /= n);
        let mut yw = [0.0f32; 64 * MAX_COMPONENTS];
        let yw = self.weighted_basis(d, weights, 1.0, &mut yw);
        for &(a, expected) in &line {
            self.tally.add(a as usize, expected, yw);
        }
        self.line = line;
        event
    }

    /// A scattered flight from `p` (in cell `c`) along `d`, its track
    /// tallied with `yw`; where it scatters next, if it does.
    #[inline(always)]
    fn flight(
        &mut self,
        p: [f64; 3],
        c: [i64; 3],
        d: Vec3,
        yw: &[f32],
        rng: &mut SplitMix64,
    ) -> Option<([f64; 3], [i64; 3])> {
        let goal = -rng.next_open_f64().ln();
        let tally = &mut *self.tally;
        let mut crossed = 0u64;
        let flight = self.tracker.fly(p, c, d, goal, |a, length, _, _| {
            crossed += 1;
            tally.add(a as usize, length, yw);
        });
        self.crossings += crossed;
        match flight {
            Flight::Event { p, cell } => Some((p, cell)),
            Flight::Escaped => None,
        }
    }

    /// `scale` × each component's weight × Y_k(−d), component by component:
    /// what a unit length of flight along `d` adds to a voxel's row. SH of
    /// the incident light are over the direction light comes from (the
    /// sky's zenith light has a positive z coefficient).
    #[inline(always)]
    fn weighted_basis<'b>(&self, d: Vec3, weights: &[f64], scale: f64, out: &'b mut [f32]) -> &'b [f32] {
        let k = self.k;
        let mut y = [0.0f32; 64];
        sh::eval(self.bands, -d, &mut y[..k]);
        for (c, w) in weights.iter().enumerate() {
            let w = (scale * w) as f32;
            for j in 0..k {
                out[c * k + j] = w * y[j];
            }
        }
        &out[..k * weights.len()]
    }

    /// A batch's photons (fewer if the deadline passes), how many ran: the
    /// loop the bake spends its time in, compiled a second time for
    /// processors with AVX2, FMA, BMI and POPCNT and taken where this one
    /// has them (1.09–1.18× on the bakes, paired; the same bits, since Rust
    /// fuses no multiply-adds of its own).
    fn photons(&mut self, batch: &Batch, rng: &mut SplitMix64) -> u64 {
        #[cfg(target_arch = "x86_64")]
        if !BASELINE_ONLY.load(Ordering::Relaxed)
            && std::arch::is_x86_feature_detected!("avx2")
            && std::arch::is_x86_feature_detected!("fma")
            && std::arch::is_x86_feature_detected!("bmi1")
            && std::arch::is_x86_feature_detected!("bmi2")
            && std::arch::is_x86_feature_detected!("lzcnt")
            && std::arch::is_x86_feature_detected!("popcnt")
        {
            // SAFETY: the processor has every feature `photons_v3` is compiled for.
            return unsafe { self.photons_v3(batch, rng) };
        }
        self.photons_in(batch, rng)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
    unsafe fn photons_v3(&mut self, batch: &Batch, rng: &mut SplitMix64) -> u64 {
        self.photons_in(batch, rng)
    }

    #[inline(always)]
    fn photons_in(&mut self, batch: &Batch, rng: &mut SplitMix64) -> u64 {
        for i in 0..batch.photons {
            if i % 64 == 0 && Instant::now() > batch.deadline {
                return i;
            }
            let x = (batch.shift + i as f64 * GOLDEN).fract();
            self.photon(batch.sources, batch.env, batch.medium, x, rng);
        }
        batch.photons
    }

    #[inline(always)]
    fn photon(
        &mut self,
        sources: &Sources,
        env: &Environment,
        medium: &Medium,
        x: f64,
        rng: &mut SplitMix64,
    ) {
        let Some((p, c, mut d, mut weights)) = sources.emit(env, x, rng) else {
            return;
        };
        let weights = &mut weights[..sources.components.len()];
        let Some((mut p, mut c)) = self.first_flight(p, c, d, weights, rng) else { return };
        let (albedo, g) = (medium.albedo as f64, medium.g);
        let mut throughput = 1.0f64;
        let mut events = 0u32;
        let mut yw = [0.0f32; 64 * MAX_COMPONENTS];
        loop {
            events += 1;
            self.events += 1;
            if events >= MAX_EVENTS {
                self.cut += 1;
                return;
            }
            throughput *= albedo;
            if events as usize >= RR_START && throughput < RR_THRESHOLD {
                if rng.next_open_f64() * RR_THRESHOLD >= throughput {
                    return;
                }
                throughput = RR_THRESHOLD;
            }
            d = sample_hg(d, g, rng);
            let yw = self.weighted_basis(d, weights, throughput, &mut yw);
            let Some((q, cell)) = self.flight(p, c, d, yw, rng) else { return };
            (p, c) = (q, cell);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The photon loop's two builds (baseline x86-64, and AVX2/FMA/BMI
    /// where the processor has them) give the same bits: Rust fuses no
    /// multiply-adds unasked, and the choice must not change a bake.
    #[test]
    fn both_builds_of_the_photon_loop_give_the_same_bits() {
        let n = 10usize;
        let sigma: Vec<f32> = (0..n * n * n).map(|i| if (i * 7919) % 5 < 3 { 0.8 } else { 0.0 }).collect();
        let medium = Medium { sigma_t: &sigma, dims: [n; 3], voxel_size: 1.0, albedo: 0.99, g: 0.7 };
        let env = Environment { sun: Vec3::new(0.3, 0.2, 0.93).normalize(), ground_albedo: Some(0.3) };
        let truncation = Truncation::new(0.99, 0.7, 3, true);
        let settings = BakeSettings {
            noise: 0.0,
            time_budget: 60.0,
            max_photons: 8 * 4096,
            seed: 3,
            of: NoiseOf::Light,
        };
        let run = |baseline: bool| {
            BASELINE_ONLY.store(baseline, Ordering::Relaxed);
            let r = bake(
                &medium,
                &truncation,
                &env,
                &[Component::Sun],
                &[[1.0; 3]],
                &Effects::all(),
                3,
                &settings,
            );
            BASELINE_ONLY.store(false, Ordering::Relaxed);
            r.into_iter().next().expect("one component").0.diffuse
        };
        let (fast, baseline) = (run(false), run(true));
        assert!(fast.iter().any(|&v| v != 0.0), "the bake lit nothing");
        let same = fast.iter().zip(&baseline).all(|(a, b)| a.to_bits() == b.to_bits());
        assert!(same, "the two builds of the photon loop differ");
    }

    /// An n³ lattice holding a ball of σt `value` (voxels within n/2 − 1 of the centre).
    fn ball(n: usize, value: f32) -> Vec<f32> {
        let c = (n as f32 - 1.0) / 2.0;
        (0..n * n * n)
            .map(|i| {
                let p =
                    Vec3::new((i % n) as f32, ((i / n) % n) as f32, (i / (n * n)) as f32) - Vec3::splat(c);
                if p.length() <= c - 0.5 {
                    value
                } else {
                    0.0
                }
            })
            .collect()
    }

    /// Judged on the light as the scene colours it, the bake spends its
    /// photons where the light is: a dim sky gets fewer rounds than the
    /// sun, and the noise it reports for the coloured sum is the spread of
    /// that sum over seeds (within the factor 8 buckets allow).
    #[test]
    fn the_noise_of_the_coloured_light_is_honest_and_the_dim_sky_gets_fewer_photons() {
        let (n, sigma) = (10, ball(10, 1.0));
        let medium = Medium { sigma_t: &sigma, dims: [n; 3], voxel_size: 1.0, albedo: 0.99, g: 0.85 };
        let env = Environment { sun: Vec3::new(0.4, -0.3, 0.87).normalize(), ground_albedo: Some(0.3) };
        let truncation = Truncation::new(0.99, 0.85, 2, true);
        let components = [Component::Sun, Component::SkyZenith, Component::SkyHorizon];
        let colors = [[8.0; 3], [0.1; 3], [0.3; 3]];
        let runs: Vec<Vec<(Lit, BakeReport)>> = (0..6)
            .map(|seed| {
                let settings = BakeSettings {
                    noise: 0.02,
                    time_budget: 60.0,
                    max_photons: 1 << 24,
                    seed,
                    of: NoiseOf::Light,
                };
                bake(&medium, &truncation, &env, &components, &colors, &Effects::all(), 2, &settings)
            })
            .collect();
        let k = sh::coefficient_count(2);
        for r in &runs {
            assert_eq!(r[0].1.stopped_by, "noise");
            assert!(r[0].1.light_noise <= 0.02);
            assert!(
                r[1].1.photons < r[0].1.photons,
                "sky {} photons, sun {}",
                r[1].1.photons,
                r[0].1.photons
            );
        }
        // The light as the renderers see it: the beam added back to the sun's.
        let tau = &runs[0][0].0.tau_sun;
        let y0 = 0.5 / std::f64::consts::PI.sqrt();
        let light = |r: &[(Lit, BakeReport)], cell: usize| -> f64 {
            let beam = (-(tau[cell] as f64)).exp() * y0;
            (0..3)
                .map(|i| {
                    colors[i][0] as f64 * (r[i].0.diffuse[cell * k] as f64 + if i == 0 { beam } else { 0.0 })
                })
                .sum()
        };
        let judged: Vec<usize> = (0..sigma.len()).filter(|&i| sigma[i] > 0.0 && tau[i] >= 1.0).collect();
        let (mut sum_sq, mut count) = (0.0, 0.0);
        for &cell in &judged {
            let values: Vec<f64> = runs.iter().map(|r| light(r, cell)).collect();
            let mean = values.iter().sum::<f64>() / values.len() as f64;
            for v in &values {
                sum_sq += ((v - mean) / mean).powi(2) * values.len() as f64 / (values.len() - 1) as f64;
                count += 1.0;
            }
        }
        let actual = (sum_sq / count).sqrt();
        let estimated =
            (runs.iter().map(|r| r[0].1.light_noise.powi(2)).sum::<f64>() / runs.len() as f64).sqrt();
        println!("noise of the coloured light: actual {actual:.4}, estimated {estimated:.4}");
        assert!(
            estimated > 0.7 * actual && estimated < 1.4 * actual,
            "actual {actual}, estimated {estimated}"
        );
    }

    /// The honesty check: over 10 seeds, each seed's band 0 lies
    /// within 2 of its estimated standard errors of the truth (the other
    /// nine seeds' mean, whose own error is counted) in ≥ 90% of voxels.
    /// With σ from 8 buckets the deviation over σ is Student-t with 7
    /// degrees of freedom, P(|t| ≤ 2) = 0.914.
    #[test]
    fn the_estimated_standard_error_covers_the_true_error() {
        let (n, sigma) = (12, ball(12, 1.2));
        let medium = Medium { sigma_t: &sigma, dims: [n; 3], voxel_size: 1.0, albedo: 0.99, g: 0.85 };
        let env = Environment { sun: Vec3::new(0.4, -0.3, 0.87).normalize(), ground_albedo: Some(0.3) };
        let truncation = Truncation::new(0.99, 0.85, 2, true);
        let effects = Effects::all();
        let runs: Vec<Vec<(Lit, BakeReport)>> = (0..10)
            .map(|seed| {
                let settings = BakeSettings {
                    noise: 0.0,
                    time_budget: 60.0,
                    max_photons: 8 * 8192,
                    seed,
                    of: NoiseOf::Light,
                };
                bake(&medium, &truncation, &env, &[Component::Sun], &[[1.0; 3]], &effects, 2, &settings)
            })
            .collect();
        let k = sh::coefficient_count(2);
        let (mut inside, mut count) = (0usize, 0usize);
        for cell in (0..sigma.len()).filter(|&i| sigma[i] > 0.0) {
            let values: Vec<f64> = runs.iter().map(|r| r[0].0.diffuse[cell * k] as f64).collect();
            for (i, r) in runs.iter().enumerate() {
                let others = (values.iter().sum::<f64>() - values[i]) / 9.0;
                let error = r[0].1.standard_error[cell] as f64;
                assert!(error > 0.0, "cell {cell}: no error estimate");
                inside +=
                    usize::from((values[i] - others).abs() <= 2.0 * error * (1.0f64 + 1.0 / 9.0).sqrt());
                count += 1;
            }
        }
        let share = inside as f64 / count as f64;
        println!("within 2 estimated standard errors: {:.3} of {count}", share);
        assert!(share >= 0.90, "only {share:.3} of the voxels' errors within 2σ");
    }
}
