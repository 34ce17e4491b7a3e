//! The path-traced bake: each voxel's incident light as SH coefficients,
//! estimated by Monte Carlo light tracing through the medium every other
//! method and renderer uses (the δ-M scaled σt, albedo and g of
//! [`super::delta_m`], piecewise constant per voxel as in [`super::model`]).
//!
//! Why: the sweeps carry light from slice to slice by interpolation, which
//! spreads beams sideways through cells of ~1.5 optical depths ("false
//! scattering"), so even the converged mode stays ~10% off a path tracer
//! however long it iterates (`docs/accuracy.md`). A Monte Carlo estimate has
//! no such bias, only noise, which falls as photons are added.
//!
//! **Photons.** Each component's light enters the cloud's box from outside:
//! - the sun (its component only, with the `direct_sun` effect) as a
//!   collimated beam of unit irradiance, photons spread uniformly over the
//!   box's shadow on a plane facing the sun;
//! - the background ([`Environment::background`]: sky, and the ground the
//!   sun or sky lights) through every face of the box, a uniform point on
//!   the surface and a cosine-weighted direction inward, weighted by the
//!   radiance it comes from.
//!
//! A photon flies exactly through the voxels (free-flight optical depth
//! −ln u walked by the reference's DDA), scatters with probability albedo
//! into an HG(g) direction, and ends by leaving the box or by Russian
//! roulette: no bounce cap (albedo 0.99999 needs hundreds of bounces). A
//! path that scatters [`MAX_EVENTS`] times is cut and counted in the report
//! (only an opaque voxel of σt·h ≫ 1 with albedo 1 gets there).
//!
//! **Track-length estimator.** Every segment adds length × weight × Y_k(d)
//! to the voxel it crosses, so each voxel a photon passes gets information,
//! not only those where it scatters: the volume average over the voxel of
//! ∫ L(x, ω) Y_k(ω) dω is (Φ / N) Σ ℓ·w·Y_k / V, and with ℓ in voxels and Φ
//! in voxel² the voxel size cancels. The sun's unscattered beam is left out
//! (its segments before the first scattering are not tallied): as in the
//! other modes it is the exact delta `e^{−τ_sun}·Y(sun)` of [`super::Lit`].
//!
//! **Batches, noise, reproducibility.** Photons come in batches of
//! [`BATCH_PHOTONS`], batch b drawing from its own stream
//! `SplitMix64::for_stream(seed, b)`. Tallies are integers (fixed point,
//! 2^-24), so their sums are exact and the same in any order: the result is
//! bit-identical on any number of threads. Batch b also adds its band-0
//! tally to bucket b mod [`BUCKETS`]; after every [`BUCKETS`] batches the
//! spread of the buckets gives each voxel's standard error, and the bake
//! stops when the RMS relative error of band 0 over the voxels more than one
//! optical depth from the sun is at most `noise`, or at `max_photons`, or
//! when `time_budget` seconds have passed, whichever comes first.

use std::sync::atomic::{AtomicI64, AtomicU64, AtomicUsize, Ordering};
use std::time::Instant;

use glam::Vec3;
use serde::Serialize;

use super::model::{Component, Environment, Medium};
use super::monte_carlo::{frame, sample_hg, Flight, Grid, RR_START, RR_THRESHOLD};
use super::{sh, sweep, Effects, Lit};
use crate::rng::SplitMix64;

/// Photons per batch: a batch is the unit of work of a thread and of the
/// noise estimate's streams.
pub const BATCH_PHOTONS: u64 = 4096;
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
    /// Seconds per component at most.
    pub time_budget: f64,
    pub max_photons: u64,
    pub seed: u64,
}

impl Default for BakeSettings {
    /// The scene's defaults: 1% noise, 60 s per component, seed 0.
    fn default() -> Self {
        BakeSettings { noise: 0.01, time_budget: 60.0, max_photons: 1 << 32, seed: 0 }
    }
}

/// What one component's bake did.
#[derive(Clone, Debug, Serialize)]
pub struct BakeReport {
    pub photons: u64,
    pub batches: u64,
    /// Scattering events and voxel crossings (tallied segments, in cloud voxels).
    pub events: u64,
    pub crossings: u64,
    pub seconds: f64,
    /// The estimated RMS relative standard error of band 0 reached, and the
    /// voxels it is taken over.
    pub noise: f64,
    pub noise_voxels: usize,
    /// "noise", "photons" or "time".
    pub stopped_by: &'static str,
    /// Paths cut at [`MAX_EVENTS`].
    pub cut_paths: u64,
}

/// The sun's beam: the plane's centre, its axes and half-extents (voxel
/// units), and the travel direction (−sun).
type Beam = ([f64; 3], Vec3, Vec3, [f64; 2], Vec3);
/// A photon: start point, its cell, direction, weight, and whether it is
/// tallied from the start (not the unscattered sun).
type Photon = ([f64; 3], [i64; 3], Vec3, f64, bool);

/// Where photons come from, and the total power they stand for.
struct Sources {
    beam: Option<Beam>,
    beam_power: f64,
    background_power: f64,
    dims: [f64; 3],
}

impl Sources {
    fn new(medium: &Medium, env: &Environment, component: Component, effects: &Effects) -> Sources {
        let dims = medium.dims.map(|d| d as f64);
        let beam = (component == Component::Sun && effects.direct_sun).then(|| {
            let d = -env.sun;
            let (t, b) = frame(d);
            let centre = dims.map(|x| x / 2.0);
            let mut half = [0.0f64; 2];
            for corner in 0..8 {
                let v = Vec3::new(
                    (if corner & 1 == 0 { 0.0 } else { dims[0] } - centre[0]) as f32,
                    (if corner & 2 == 0 { 0.0 } else { dims[1] } - centre[1]) as f32,
                    (if corner & 4 == 0 { 0.0 } else { dims[2] } - centre[2]) as f32,
                );
                half[0] = half[0].max(v.dot(t).abs() as f64);
                half[1] = half[1].max(v.dot(b).abs() as f64);
            }
            (centre, t, b, half, d)
        });
        let beam_power = beam.map_or(0.0, |(_, _, _, h, _)| 4.0 * h[0] * h[1]);
        // The background's power through the box: ∫ L cos over each face,
        // estimated once from a fixed set of directions (it only sets how
        // photons are shared between the sources, not what they carry).
        let area = 2.0 * (dims[0] * dims[1] + dims[1] * dims[2] + dims[0] * dims[2]);
        let dirs = sh::Quadrature::fibonacci(256);
        let mean: f64 = dirs.directions.iter().map(|w| env.background(component, *w) as f64).sum::<f64>()
            / dirs.directions.len() as f64;
        let background_power = std::f64::consts::PI * area * mean;
        Sources { beam, beam_power, background_power, dims }
    }

    fn power(&self) -> f64 {
        self.beam_power + self.background_power
    }

    /// A photon: start point, its cell, direction, weight relative to
    /// [`Sources::power`] / N, and whether it is the unscattered sun (not tallied).
    fn emit(&self, env: &Environment, component: Component, rng: &mut SplitMix64) -> Option<Photon> {
        let p_beam = self.beam_power / self.power();
        if let Some((centre, t, b, half, d)) = self.beam.filter(|_| rng.next_f64() < p_beam) {
            let u = (2.0 * rng.next_f64() - 1.0) * half[0];
            let v = (2.0 * rng.next_f64() - 1.0) * half[1];
            let far = self.dims.iter().map(|x| x * x).sum::<f64>().sqrt();
            let o: [f64; 3] =
                std::array::from_fn(|a| centre[a] + u * t[a] as f64 + v * b[a] as f64 - far * d[a] as f64);
            let (p, c) = self.enter(o, d)?;
            return Some((p, c, d, self.beam_power / p_beam / self.power(), false));
        }
        // The background through a face chosen by area, cosine-weighted inward.
        let [x, y, z] = self.dims;
        let faces = [y * z, y * z, x * z, x * z, x * y, x * y];
        let total: f64 = faces.iter().sum();
        let mut pick = rng.next_f64() * total;
        let mut face = 5;
        for (f, a) in faces.iter().enumerate() {
            if pick < *a {
                face = f;
                break;
            }
            pick -= a;
        }
        let axis = face / 2;
        let inward = if face % 2 == 0 { 1.0 } else { -1.0 };
        let mut p = [rng.next_f64() * x, rng.next_f64() * y, rng.next_f64() * z];
        p[axis] = if face % 2 == 0 { 0.0 } else { self.dims[axis] };
        let mut n = Vec3::ZERO;
        n[axis] = inward as f32;
        let (t, b) = frame(n);
        let r = rng.next_f64().sqrt();
        let phi = 2.0 * std::f64::consts::PI * rng.next_f64();
        let cos = (1.0 - r * r).max(0.0).sqrt();
        let d = (n * cos as f32 + t * (r * phi.cos()) as f32 + b * (r * phi.sin()) as f32).normalize();
        let radiance = env.background(component, -d) as f64;
        if radiance <= 0.0 {
            return None;
        }
        let weight = std::f64::consts::PI * total * radiance / (1.0 - p_beam) / self.power();
        Some((p, cell_of(p, self.dims), d, weight, true))
    }

    /// Where a ray from `o` along `d` enters the box, if it does.
    fn enter(&self, o: [f64; 3], d: Vec3) -> Option<([f64; 3], [i64; 3])> {
        let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
        for a in 0..3 {
            let da = d[a] as f64;
            if da == 0.0 {
                if o[a] < 0.0 || o[a] > self.dims[a] {
                    return None;
                }
                continue;
            }
            let (ta, tb) = ((0.0 - o[a]) / da, (self.dims[a] - o[a]) / da);
            t0 = t0.max(ta.min(tb));
            t1 = t1.min(ta.max(tb));
        }
        if t0 >= t1 {
            return None;
        }
        let p: [f64; 3] = std::array::from_fn(|a| o[a] + t0 * d[a] as f64);
        Some((p, cell_of(p, self.dims)))
    }
}

fn cell_of(p: [f64; 3], dims: [f64; 3]) -> [i64; 3] {
    std::array::from_fn(|a| (p[a].floor() as i64).clamp(0, dims[a] as i64 - 1))
}

/// Bakes one component's light over `medium` (the lit window). Returns the
/// [`Lit`] the other modes return (diffuse SH per voxel, the sun's optical
/// depth) and what the bake did.
pub fn bake(
    medium: &Medium,
    env: &Environment,
    component: Component,
    effects: &Effects,
    bands: usize,
    settings: &BakeSettings,
) -> (Lit, BakeReport) {
    let start = Instant::now();
    let cells = medium.sigma_t.len();
    let k = sh::coefficient_count(bands);
    let with_sun = component == Component::Sun && effects.direct_sun;
    let tau_sun = sweep::sun_optical_depth(medium, env.sun);
    let sources = Sources::new(medium, env, component, effects);
    let grid = Grid::new(medium);
    let dims = medium.dims;
    let threads = rayon::current_num_threads().max(1);
    let mut tallies: Vec<Vec<i64>> = (0..threads).map(|_| vec![0i64; cells * k]).collect();
    let buckets: Vec<AtomicI64> = (0..BUCKETS * cells).map(|_| AtomicI64::new(0)).collect();
    // The noise is judged where light has been scattered: voxels more than
    // one optical depth from the sun (all lit voxels in a thin cloud).
    let mut judged: Vec<usize> =
        (0..cells).filter(|&c| medium.sigma_t[c] > 0.0 && tau_sun[c] >= 1.0).collect();
    if judged.is_empty() {
        judged = (0..cells).filter(|&c| medium.sigma_t[c] > 0.0).collect();
    }
    let (events, crossings, cut) = (AtomicU64::new(0), AtomicU64::new(0), AtomicU64::new(0));
    let emitted = AtomicU64::new(0);
    // Batches look at the clock every 64 photons, so that even paths of
    // 10⁵ events (opaque voxels) cannot hold the bake past its budget.
    let deadline = start + std::time::Duration::from_secs_f64(settings.time_budget.clamp(0.0, 1e9));
    let mut report = BakeReport {
        photons: 0,
        batches: 0,
        events: 0,
        crossings: 0,
        seconds: 0.0,
        noise: f64::INFINITY,
        noise_voxels: judged.len(),
        stopped_by: "photons",
        cut_paths: 0,
    };
    let budget = settings.time_budget.max(0.0);
    let bar = crate::progress::bar((budget * 10.0).ceil() as u64, &format!("bake {}", component.name()));
    let nothing = sources.power() <= 0.0 || judged.is_empty();
    while !nothing {
        // One round: BUCKETS batches, shared out to the threads; every
        // batch writes integers, so who runs which does not matter.
        let first = report.batches;
        let next = AtomicUsize::new(0);
        std::thread::scope(|s| {
            for tally in tallies.iter_mut() {
                let (next, buckets, grid, sources) = (&next, &buckets, &grid, &sources);
                let (events, crossings, cut, emitted) = (&events, &crossings, &cut, &emitted);
                s.spawn(move || loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    if i >= BUCKETS {
                        break;
                    }
                    let batch = first + i as u64;
                    let bucket = &buckets[(batch as usize % BUCKETS) * cells..][..cells];
                    let mut rng = SplitMix64::for_stream(settings.seed, batch);
                    let mut walk = Walk {
                        grid,
                        dims,
                        k,
                        bands,
                        tally: tally.as_mut_slice(),
                        bucket,
                        events: 0,
                        crossings: 0,
                        cut: 0,
                    };
                    let mut n = 0;
                    while n < BATCH_PHOTONS {
                        if n % 64 == 0 && Instant::now() > deadline {
                            break;
                        }
                        walk.photon(sources, env, component, medium, &mut rng);
                        n += 1;
                    }
                    emitted.fetch_add(n, Ordering::Relaxed);
                    events.fetch_add(walk.events, Ordering::Relaxed);
                    crossings.fetch_add(walk.crossings, Ordering::Relaxed);
                    cut.fetch_add(walk.cut, Ordering::Relaxed);
                });
            }
        });
        report.batches += BUCKETS as u64;
        report.photons = emitted.load(Ordering::Relaxed);
        report.noise = noise(&buckets, cells, &judged);
        let elapsed = start.elapsed().as_secs_f64();
        bar.set_position(((elapsed * 10.0) as u64).min(bar.length().unwrap_or(0)));
        bar.set_message(format!("bake {} {:.2}%", component.name(), 100.0 * report.noise));
        if report.noise <= settings.noise {
            report.stopped_by = "noise";
            break;
        }
        if report.photons >= settings.max_photons {
            report.stopped_by = "photons";
            break;
        }
        if elapsed >= budget {
            report.stopped_by = "time";
            break;
        }
    }
    bar.finish_and_clear();
    let scale = if report.photons == 0 { 0.0 } else { sources.power() / report.photons as f64 / SCALE };
    let diffuse: Vec<f32> = (0..cells * k)
        .map(|n| (tallies.iter().map(|t| t[n] as i128).sum::<i128>() as f64 * scale) as f32)
        .collect();
    report.events = events.into_inner();
    report.crossings = crossings.into_inner();
    report.cut_paths = cut.into_inner();
    report.seconds = start.elapsed().as_secs_f64();
    if nothing {
        report.noise = 0.0;
        report.stopped_by = "noise";
    }
    let tau = if with_sun { tau_sun } else { vec![0.0; cells] };
    (Lit::new(diffuse, tau, bands, with_sun.then_some(env.sun)), report)
}

/// RMS relative standard error of band 0 over `judged`, from the buckets'
/// spread (a voxel no photon reached counts as 100%).
fn noise(buckets: &[AtomicI64], cells: usize, judged: &[usize]) -> f64 {
    let m = BUCKETS as f64;
    let sum: f64 = judged
        .iter()
        .map(|&c| {
            let x: Vec<f64> =
                (0..BUCKETS).map(|b| buckets[b * cells + c].load(Ordering::Relaxed) as f64).collect();
            let mean = x.iter().sum::<f64>() / m;
            if mean <= 0.0 {
                return 1.0;
            }
            let var = x.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / (m - 1.0);
            var / m / (mean * mean)
        })
        .sum();
    (sum / judged.len() as f64).sqrt()
}

/// One thread's photons of one batch.
struct Walk<'a> {
    grid: &'a Grid<'a>,
    dims: [usize; 3],
    k: usize,
    bands: usize,
    tally: &'a mut [i64],
    bucket: &'a [AtomicI64],
    events: u64,
    crossings: u64,
    cut: u64,
}

impl Walk<'_> {
    fn photon(
        &mut self,
        sources: &Sources,
        env: &Environment,
        component: Component,
        medium: &Medium,
        rng: &mut SplitMix64,
    ) {
        let Some((mut p, mut c, mut d, weight, mut tallied)) = sources.emit(env, component, rng) else {
            return;
        };
        let (albedo, g) = (medium.albedo as f64, medium.g);
        let mut throughput = 1.0f64;
        let mut y = [0.0f32; 64];
        let mut events = 0u32;
        loop {
            // SH of the incident light are over the direction light comes
            // from (the sky's zenith light has a positive z coefficient).
            sh::eval(self.bands, -d, &mut y[..self.k]);
            let w = throughput * weight * SCALE;
            let goal = -rng.next_open_f64().ln();
            let (dims, k, tally, bucket, sigma_t) =
                (self.dims, self.k, &mut *self.tally, self.bucket, medium.sigma_t);
            let mut crossed = 0u64;
            let flight = self.grid.fly_visiting(p, c, d, goal, |cell, length| {
                if !tallied {
                    return;
                }
                let n = cell[0] as usize + dims[0] * (cell[1] as usize + dims[1] * cell[2] as usize);
                // Clear air's light is never used: every renderer weights
                // it by σs, and the SH grids are written where σt > 0 only.
                if sigma_t[n] <= 0.0 {
                    return;
                }
                crossed += 1;
                let s = w * length;
                for (t, yk) in tally[n * k..(n + 1) * k].iter_mut().zip(&y[..k]) {
                    *t += (s * *yk as f64).round() as i64;
                }
                bucket[n].fetch_add((s * y[0] as f64).round() as i64, Ordering::Relaxed);
            });
            self.crossings += crossed;
            let Flight::Event { p: q, cell } = flight else { return };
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
            (p, c, tallied) = (q, cell, true);
        }
    }
}
