//! Heat and vapour entering from the ground: round bubbles in the lowest
//! layer that switch on and off at random (seeded, so runs repeat exactly),
//! and the boundary layer's random start.
//!
//! A turbulent ground (docs/conventions.md, A turbulent ground), every part
//! off unless `[sources]` asks for it:
//! - bubble radii and strengths drawn log-normally around the scene's
//!   values (`radius_spread`, `strength_spread`);
//! - the bubbles' fluxes modulated by an evolving noise over the ground
//!   (`noise`, `noise_scale`, `noise_octaves`, `noise_speed`; [`super::noise`]),
//!   rescaled each step so the total heat and vapour stay what the bubbles
//!   alone would add;
//! - random potential-temperature perturbations in the boundary layer at
//!   the start ([`perturb_boundary_layer`]).
//!
//! Every random number comes from `lattice.seed` through streams of its own:
//! the bubbles' placement and switching draw the same sequence as without
//! these options, so a scene that does not ask for them runs as before.

use rayon::prelude::*;

use super::terrain::Terrain;
use crate::noise::Fbm;
use crate::rng::SplitMix64;
use crate::scene::Sources;

/// Stream tags, so each random part of the ground draws numbers of its own.
const SPREAD_STREAM: u64 = 0x5350_5245_4144; // "SPREAD"
const NOISE_STREAM: u64 = 0x4E_4F49_5345; // "NOISE"
const PERTURBATION_STREAM: u64 = 0x5045_5254_5552; // "PERTUR"

#[derive(Clone, Debug)]
struct Bubble {
    x: f64,
    y: f64,
    on: bool,
    /// Heating strength relative to `Sources::heat` (terrain weight × spread).
    strength: f32,
    /// Vapour strength relative to `Sources::vapor` (spread).
    vapor_strength: f32,
    /// Radius in cells.
    radius: f64,
    /// Layer the bubble feeds: the first above the ground (or the terrain).
    layer: usize,
}

/// The heat and vapour one step puts into one cell.
#[derive(Clone, Copy, Debug)]
struct Flux {
    cell: usize,
    heat: f32,
    vapor: f32,
}

/// The noise that modulates the fluxes, in lattice units.
#[derive(Clone, Debug)]
struct GroundNoise {
    fbm: Fbm,
    /// Relative standard deviation of the modulation.
    amplitude: f64,
    /// Noise units per cell (voxel size / noise scale).
    per_cell: f64,
    /// Noise units of time per step (step seconds · speed / scale).
    per_step: f64,
}

/// The ground's bubbles, in cell units.
#[derive(Clone, Debug)]
pub struct GroundSources {
    bubbles: Vec<Bubble>,
    heat: f32,
    vapor: f32,
    toggle: f64,
    rng: SplitMix64,
    noise: Option<GroundNoise>,
    /// Steps applied so far (the noise's clock).
    step: u64,
    /// This step's fluxes (kept to reuse the allocation).
    fluxes: Vec<Flux>,
}

/// Where the ground heats: per-column weights (mean 1) and the layer just
/// above the ground of each column.
pub struct HeatMap {
    pub weights: Vec<f32>,
    pub layers: Vec<usize>,
}

impl HeatMap {
    /// The terrain's heating weights, each column feeding the first layer
    /// above its ground (at least layer 1, above the ground wall).
    pub fn from_terrain(
        t: &Terrain,
        origin_z: f64,
        voxel_size: f64,
        sun: [f64; 3],
        elevation_gain: f64,
    ) -> HeatMap {
        let layers = t
            .heights
            .iter()
            .map(|h| (((*h as f64 - origin_z) / voxel_size).ceil().max(0.0) as usize).max(1))
            .collect();
        HeatMap { weights: t.heating_weights(sun, elevation_gain), layers }
    }
}

/// A standard normal number (Box–Muller; `next_open_f64` keeps ln finite).
fn standard_normal(rng: &mut SplitMix64) -> f64 {
    let (u, v) = (rng.next_open_f64(), rng.next_f64());
    (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
}

/// A log-normal factor of mean 1: e^(σZ − σ²/2), Z standard normal, so
/// ln of it has mean −σ²/2 and standard deviation σ.
pub fn log_normal(rng: &mut SplitMix64, sigma: f64) -> f64 {
    (sigma * standard_normal(rng) - 0.5 * sigma * sigma).exp()
}

/// `n` log-normal factors of spread `sigma` from their own stream, scaled
/// so their mean is exactly 1 (the drawn bubbles' mean is the scene's
/// value, not only its expectation); all 1 when `sigma` is 0.
fn spread_factors(seed: u64, tag: u64, n: usize, sigma: f64) -> Vec<f64> {
    if sigma == 0.0 || n == 0 {
        return vec![1.0; n];
    }
    let mut rng = SplitMix64::for_stream(seed, SPREAD_STREAM ^ tag);
    let f: Vec<f64> = (0..n).map(|_| log_normal(&mut rng, sigma)).collect();
    let mean = f.iter().sum::<f64>() / n as f64;
    f.iter().map(|x| x / mean).collect()
}

impl GroundSources {
    /// Bubbles uniform over a disc of radius `spread` around the lattice's
    /// centre axis, or, with a terrain's `heat` map, anywhere on the lattice
    /// with probability and strength proportional to the map's weight.
    /// `step_seconds` sets the noise's clock.
    pub fn new(
        s: &Sources,
        dims: [usize; 3],
        voxel_size: f64,
        step_seconds: f64,
        seed: u64,
        heat: Option<&HeatMap>,
    ) -> GroundSources {
        let mut rng = SplitMix64::new(seed);
        let (nx, ny) = (dims[0], dims[1]);
        let (cx, cy) = ((nx - 1) as f64 / 2.0, (ny - 1) as f64 / 2.0);
        let spread = s.spread / voxel_size;
        let radius = s.radius / voxel_size;
        let free_layer = usize::from(dims[2] > 1);
        let radii = spread_factors(seed, 1, s.bubbles, s.radius_spread);
        let strengths = spread_factors(seed, 2, s.bubbles, s.strength_spread);
        let bubbles = (0..s.bubbles)
            .map(|n| {
                let (sr, ss) = (radii[n], strengths[n] as f32);
                let radius = if sr == 1.0 { radius } else { radius * sr };
                match heat {
                    None => {
                        let r = spread * rng.next_f64().sqrt();
                        let a = std::f64::consts::TAU * rng.next_f64();
                        let (x, y) = (cx + r * a.cos(), cy + r * a.sin());
                        let on = rng.next_f64() < 0.5;
                        Bubble { x, y, on, strength: ss, vapor_strength: ss, radius, layer: free_layer }
                    }
                    Some(map) => {
                        let max = map.weights.iter().cloned().fold(0.0f32, f32::max).max(1e-6) as f64;
                        let column = |x: f64, y: f64| x.round() as usize + nx * y.round() as usize;
                        // Rejection sampling, bounded so a map of zeros cannot loop forever.
                        let mut pick = (cx, cy);
                        for _ in 0..10_000 {
                            let (x, y) = (rng.next_f64() * (nx - 1) as f64, rng.next_f64() * (ny - 1) as f64);
                            if rng.next_f64() * max < map.weights[column(x, y)] as f64 {
                                pick = (x, y);
                                break;
                            }
                        }
                        let c = column(pick.0, pick.1);
                        let layer = map.layers[c].min(dims[2] - 1);
                        Bubble {
                            x: pick.0,
                            y: pick.1,
                            on: rng.next_f64() < 0.5,
                            strength: map.weights[c] * ss,
                            vapor_strength: ss,
                            radius,
                            layer,
                        }
                    }
                }
            })
            .collect();
        let noise = (s.noise > 0.0).then(|| GroundNoise {
            fbm: Fbm::new(SplitMix64::for_stream(seed, NOISE_STREAM).next_u64(), s.noise_octaves),
            amplitude: s.noise,
            per_cell: voxel_size / s.noise_scale,
            per_step: step_seconds * s.noise_speed / s.noise_scale,
        });
        GroundSources {
            bubbles,
            heat: s.heat as f32,
            vapor: s.vapor as f32,
            toggle: s.toggle,
            rng,
            noise,
            step: 0,
            fluxes: Vec::new(),
        }
    }

    /// Adds one step of heat and vapour to each bubble's layer: the lowest
    /// that can move (layer 1 on flat ground: layer 0 is the ground wall,
    /// where vertical velocity is zero, so heat put there could only diffuse
    /// away), or the first above the terrain. Returns the vapour added
    /// (summed serially, so it is the same for any thread count).
    pub fn apply(&mut self, theta: &mut [f32], vapor: &mut [f32], dims: [usize; 3]) -> f64 {
        for b in &mut self.bubbles {
            if self.rng.next_f64() < self.toggle {
                b.on = !b.on;
            }
        }
        let [nx, ny, _] = dims;
        self.fluxes.clear();
        for b in self.bubbles.iter().filter(|b| b.on) {
            let r = b.radius.max(0.5);
            let base = nx * ny * b.layer;
            let (x0, x1) = ((b.x - r).floor().max(0.0) as usize, ((b.x + r).ceil() as usize).min(nx - 1));
            let (y0, y1) = ((b.y - r).floor().max(0.0) as usize, ((b.y + r).ceil() as usize).min(ny - 1));
            for y in y0..=y1 {
                for x in x0..=x1 {
                    let d2 = ((x as f64 - b.x).powi(2) + (y as f64 - b.y).powi(2)) / (r * r);
                    if d2 >= 1.0 {
                        continue;
                    }
                    // A smooth bump: (1 − d²)² vanishes with its slope at the rim.
                    let w = ((1.0 - d2) * (1.0 - d2)) as f32;
                    self.fluxes.push(Flux {
                        cell: base + x + nx * y,
                        heat: self.heat * b.strength * w,
                        vapor: self.vapor * b.vapor_strength * w,
                    });
                }
            }
        }
        if let Some(noise) = &self.noise {
            noise.modulate(&mut self.fluxes, self.step, nx, ny);
        }
        self.step += 1;
        let mut added = 0.0;
        for f in &self.fluxes {
            theta[f.cell] += f.heat;
            vapor[f.cell] += f.vapor;
            added += f.vapor as f64;
        }
        added
    }
}

impl GroundNoise {
    /// Multiplies each flux by max(0, 1 + amplitude·N(x, y, t)), then the
    /// heat and the vapour each by one factor that gives back their totals:
    /// the noise moves flux about the bubbles, it does not add any. (If the
    /// clamp left nothing, the fluxes stay as they were.)
    fn modulate(&self, fluxes: &mut [Flux], step: u64, nx: usize, ny: usize) {
        let t = step as f64 * self.per_step;
        // Each cell's factor depends only on its position and the step.
        let m: Vec<f64> = fluxes
            .par_iter()
            .map(|f| {
                let (x, y) = ((f.cell % nx) as f64, ((f.cell / nx) % ny) as f64);
                (1.0 + self.amplitude * self.fbm.at([x * self.per_cell, y * self.per_cell, t])).max(0.0)
            })
            .collect();
        let (mut heat, mut heat_m, mut vapor, mut vapor_m) = (0.0, 0.0, 0.0, 0.0);
        for (f, m) in fluxes.iter().zip(&m) {
            heat += f.heat as f64;
            heat_m += f.heat as f64 * m;
            vapor += f.vapor as f64;
            vapor_m += f.vapor as f64 * m;
        }
        let (kh, kv) = (heat / heat_m, vapor / vapor_m);
        for (f, m) in fluxes.iter_mut().zip(&m) {
            if heat_m > 0.0 {
                f.heat = (f.heat as f64 * m * kh) as f32;
            }
            if vapor_m > 0.0 {
                f.vapor = (f.vapor as f64 * m * kv) as f32;
            }
        }
    }
}

/// Random potential-temperature perturbations in the layers whose centre
/// lies below world height `s.boundary_layer`: white noise per cell, from a
/// stream per layer, shifted to zero mean per layer (it moves heat about,
/// adds none) and scaled to RMS `s.perturbation` K. Nothing when
/// `s.perturbation` is 0.
pub fn perturb_boundary_layer(
    theta: &mut [f32],
    dims: [usize; 3],
    origin_z: f64,
    voxel_size: f64,
    s: &Sources,
    seed: u64,
) {
    if s.perturbation == 0.0 {
        return;
    }
    let slab = dims[0] * dims[1];
    let seed = SplitMix64::for_stream(seed, PERTURBATION_STREAM).next_u64();
    theta.par_chunks_mut(slab).enumerate().for_each(|(k, layer)| {
        if origin_z + voxel_size * k as f64 >= s.boundary_layer {
            return;
        }
        let mut rng = SplitMix64::for_stream(seed, k as u64);
        let mut d: Vec<f64> = (0..slab).map(|_| 2.0 * rng.next_f64() - 1.0).collect();
        let mean = d.iter().sum::<f64>() / slab as f64;
        d.iter_mut().for_each(|x| *x -= mean);
        let rms = (d.iter().map(|x| x * x).sum::<f64>() / slab as f64).sqrt();
        if rms > 0.0 {
            let k = s.perturbation / rms;
            layer.iter_mut().zip(&d).for_each(|(t, x)| *t += (x * k) as f32);
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_same_seed_gives_the_same_sources() {
        let s = Sources::default();
        let dims = [64, 64, 4];
        let run = |seed| {
            let mut g = GroundSources::new(&s, dims, 50.0, 5.0, seed, None);
            let (mut t, mut v) = (vec![0.0; 64 * 64 * 4], vec![0.0; 64 * 64 * 4]);
            let added: f64 = (0..100).map(|_| g.apply(&mut t, &mut v, dims)).sum();
            (t, v, added)
        };
        let a = run(7);
        assert_eq!(a, run(7));
        assert_ne!(a.0, run(8).0);
        let total: f64 = a.1.iter().map(|x| *x as f64).sum();
        assert!((total - a.2).abs() < 1e-3 * a.2, "reported budget = vapour added");
        assert!(a.2 > 0.0);
    }

    #[test]
    fn a_heat_map_places_and_scales_bubbles() {
        let dims = [20, 10, 8];
        // Only the east half heats, twice as strongly in its last column; the
        // terrain there lifts the feeding layer to 3.
        let mut weights = vec![0.0f32; 200];
        for y in 0..10 {
            for x in 10..20 {
                weights[x + 20 * y] = if x == 19 { 2.0 } else { 1.0 };
            }
        }
        let map = HeatMap { weights, layers: vec![3; 200] };
        let s = Sources { bubbles: 40, toggle: 0.0, ..Sources::default() };
        let g = GroundSources::new(&s, dims, 50.0, 5.0, 3, Some(&map));
        assert!(g.bubbles.iter().all(|b| b.x >= 9.5 && b.layer == 3), "{:?}", g.bubbles);
        assert!(g.bubbles.iter().any(|b| b.strength == 2.0));
    }

    fn totals(t: &[f32], v: &[f32]) -> (f64, f64) {
        (t.iter().map(|x| *x as f64).sum(), v.iter().map(|x| *x as f64).sum())
    }

    /// The noise moves each step's flux about the bubbles: the totals stay
    /// the bubbles' own, no cell gets a negative flux, and the pattern
    /// changes from cell to cell and from step to step.
    #[test]
    fn noise_keeps_the_mean_flux_and_no_flux_goes_negative() {
        let dims = [64, 64, 3];
        let n = 64 * 64 * 3;
        let plain = Sources { bubbles: 30, radius: 300.0, spread: 1200.0, ..Sources::default() };
        let noisy = Sources { noise: 0.8, noise_scale: 400.0, noise_speed: 20.0, ..plain.clone() };
        let mut a = GroundSources::new(&plain, dims, 50.0, 5.0, 11, None);
        let mut b = GroundSources::new(&noisy, dims, 50.0, 5.0, 11, None);
        let mut first_heat = Vec::new();
        for step in 0..60 {
            let (mut ta, mut va) = (vec![0.0f32; n], vec![0.0f32; n]);
            let (mut tb, mut vb) = (vec![0.0f32; n], vec![0.0f32; n]);
            let added_a = a.apply(&mut ta, &mut va, dims);
            let added_b = b.apply(&mut tb, &mut vb, dims);
            let ((ha, wa), (hb, wb)) = (totals(&ta, &va), totals(&tb, &vb));
            assert!(
                (hb - ha).abs() <= 1e-5 * ha && (wb - wa).abs() <= 1e-5 * wa,
                "step {step}: heat {hb} vs {ha}, vapour {wb} vs {wa}"
            );
            assert!(
                (added_a - wa).abs() <= 1e-6 * wa && (added_b - wb).abs() <= 1e-6 * wb,
                "the budget reports what was added"
            );
            assert!(tb.iter().chain(&vb).all(|x| *x >= 0.0), "step {step}: a negative flux");
            assert!(
                ta.iter().zip(&tb).all(|(a, b)| (*a > 0.0) == (*b > 0.0) || *b == 0.0),
                "only the bubbles' cells"
            );
            let ratio: Vec<f64> =
                ta.iter().zip(&tb).filter(|(a, _)| **a > 1e-3).map(|(a, b)| (*b / *a) as f64).collect();
            let mean = ratio.iter().sum::<f64>() / ratio.len() as f64;
            let sd = (ratio.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / ratio.len() as f64).sqrt();
            assert!(sd > 0.3, "step {step}: the modulation varies over the ground ({sd})");
            if step == 0 {
                first_heat = tb;
            } else if step == 59 {
                let moved =
                    first_heat.iter().zip(&tb).filter(|(x, y)| (**x - **y).abs() > 1e-3 * x.abs().max(1e-3));
                assert!(moved.count() > 100, "the pattern evolves");
            }
        }
    }

    #[test]
    fn log_normal_draws_have_mean_one_and_the_asked_spread() {
        for sigma in [0.25, 0.5, 1.0] {
            let mut r = SplitMix64::new(21);
            let n = 5000;
            let f: Vec<f64> = (0..n).map(|_| log_normal(&mut r, sigma)).collect();
            let mean = f.iter().sum::<f64>() / n as f64;
            // Standard error of the mean: √(e^σ² − 1)/√n.
            let se = ((sigma * sigma).exp() - 1.0).sqrt() / (n as f64).sqrt();
            assert!((mean - 1.0).abs() < 4.0 * se, "σ {sigma}: mean {mean} (se {se})");
            let logs: Vec<f64> = f.iter().map(|x| x.ln()).collect();
            let lm = logs.iter().sum::<f64>() / n as f64;
            let ls = (logs.iter().map(|l| (l - lm).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt();
            assert!(
                (lm + sigma * sigma / 2.0).abs() < 4.0 * sigma / (n as f64).sqrt(),
                "σ {sigma}: ln mean {lm}"
            );
            assert!((ls / sigma - 1.0).abs() < 0.04, "σ {sigma}: ln sd {ls}");
        }
    }

    /// Spreads change sizes and strengths, not where the bubbles are or when
    /// they switch (their draws come from streams of their own); the drawn
    /// set's mean radius and strength are the scene's.
    #[test]
    fn spreads_vary_bubbles_around_the_scenes_mean() {
        let dims = [64, 64, 3];
        let plain = Sources { bubbles: 200, ..Sources::default() };
        let spread = Sources { radius_spread: 0.5, strength_spread: 0.7, ..plain.clone() };
        let (a, b) = (
            GroundSources::new(&plain, dims, 50.0, 5.0, 4, None),
            GroundSources::new(&spread, dims, 50.0, 5.0, 4, None),
        );
        for (p, q) in a.bubbles.iter().zip(&b.bubbles) {
            assert_eq!((p.x, p.y, p.on), (q.x, q.y, q.on));
            assert_eq!((p.radius, p.strength, p.vapor_strength), (450.0 / 50.0, 1.0, 1.0));
        }
        let mean = |f: &dyn Fn(&Bubble) -> f64| b.bubbles.iter().map(f).sum::<f64>() / 200.0;
        assert!((mean(&|b| b.radius) - 9.0).abs() < 1e-9);
        assert!((mean(&|b| b.strength as f64) - 1.0).abs() < 1e-5);
        assert!(b.bubbles.iter().all(|b| b.strength == b.vapor_strength), "one strength for heat and vapour");
        let ln_sd = |f: &dyn Fn(&Bubble) -> f64| {
            let l: Vec<f64> = b.bubbles.iter().map(|b| f(b).ln()).collect();
            let m = l.iter().sum::<f64>() / 200.0;
            (l.iter().map(|x| (x - m).powi(2)).sum::<f64>() / 199.0).sqrt()
        };
        assert!((ln_sd(&|b| b.radius) - 0.5).abs() < 0.1, "{}", ln_sd(&|b| b.radius));
        assert!((ln_sd(&|b| b.strength as f64) - 0.7).abs() < 0.14);
        // The same toggles: both switch the same bubbles on every step.
        let (mut a, mut b) = (a, b);
        let (mut t, mut v) = (vec![0.0; 64 * 64 * 3], vec![0.0; 64 * 64 * 3]);
        for _ in 0..20 {
            a.apply(&mut t, &mut v, dims);
            b.apply(&mut t, &mut v, dims);
            assert!(a.bubbles.iter().zip(&b.bubbles).all(|(p, q)| p.on == q.on));
        }
    }

    #[test]
    fn the_boundary_layer_is_perturbed_with_zero_mean_and_the_asked_rms() {
        let dims = [40, 30, 12];
        let slab = 1200;
        let s = Sources { perturbation: 0.3, boundary_layer: 500.0, ..Sources::default() };
        let run = |seed: u64, threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            let mut theta: Vec<f32> = (0..slab * 12).map(|n| 20.0 + 0.5 * (n / slab) as f32).collect();
            pool.install(|| perturb_boundary_layer(&mut theta, dims, 25.0, 50.0, &s, seed));
            theta
        };
        let theta = run(7, 1);
        assert_eq!(theta, run(7, 2), "the same for 1 and 2 threads");
        assert_ne!(theta, run(8, 1), "another seed, other perturbations");
        for k in 0..12 {
            let d: Vec<f64> =
                theta[k * slab..(k + 1) * slab].iter().map(|t| *t as f64 - (20.0 + 0.5 * k as f64)).collect();
            let mean = d.iter().sum::<f64>() / slab as f64;
            let rms = (d.iter().map(|x| x * x).sum::<f64>() / slab as f64).sqrt();
            // Layer centres 25, 75, ..., 475 m lie in the boundary layer.
            if k < 10 {
                assert!(mean.abs() < 1e-5, "layer {k}: mean {mean}");
                assert!((rms - 0.3).abs() < 1e-5, "layer {k}: rms {rms}");
                assert!(d.iter().all(|x| x.abs() <= 1.1 * 0.3 * 3f64.sqrt()), "uniform: within about √3·rms");
            } else {
                assert!(d.iter().all(|x| *x == 0.0), "layer {k} lies above the boundary layer");
            }
        }
        let mut untouched: Vec<f32> = vec![20.0; slab * 12];
        perturb_boundary_layer(&mut untouched, dims, 25.0, 50.0, &Sources::default(), 7);
        assert!(untouched.iter().all(|t| *t == 20.0), "perturbation = 0: nothing");
    }
}
