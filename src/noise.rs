//! Seeded 3D noise. Every value is a pure function of the seed and the
//! position, so a voxel gets the same noise whichever thread computes it
//! and on any machine. Two families, one per use:
//!
//! - value noise and its normalised octave sum [`Fbm`]: the ground's
//!   evolving fluxes (`simulate::sources`; two axes of space and one of
//!   time);
//! - gradient noise (Perlin 2002's quintic fade, gradients hashed per
//!   lattice point), cellular noise (Worley 1996, the distance to the
//!   nearest of one feature point per cell) and their octave sums: the
//!   detail stage's billows and wisps (`detail`).
//!
//! ## Value noise
//!
//! Value noise: every integer lattice point gets a value uniform in [−1, 1)
//! hashed from the seed and its coordinates, and the noise between them is
//! the trilinear blend of its cell's 8 corners with the quintic fade
//! s(t) = 6t⁵ − 15t⁴ + 10t³ (zero slope and curvature at the corners, so
//! no creases). A point's value depends only on the seed and the point, not
//! on what was evaluated before or on which thread: any number of threads
//! gives the same field.
//!
//! Its variance is known exactly, which lets the octave sum be normalised
//! to unit variance: the lattice values are independent with variance 1/3,
//! and averaged over a cell each axis's blend weights contribute
//! ∫₀¹ (1 − s)² + s² dt = 181/231, so Var = ⅓·(181/231)³ ([`VALUE_VARIANCE`]).
//! The octaves (fractional Brownian motion, Musgrave's fBm) have independent
//! seeds, frequency ×2 and amplitude ×½ each: octave o adds variance
//! 4^−o·Var, and the sum is divided by the square root of the total.

use crate::rng::SplitMix64;

/// Variance of one octave over space (see the module doc): ⅓·(181/231)³.
pub const VALUE_VARIANCE: f64 = (181.0 * 181.0 * 181.0) / (3.0 * 231.0 * 231.0 * 231.0);

/// The quintic fade.
#[inline]
fn fade(t: f64) -> f64 {
    t * t * t * (t * (6.0 * t - 15.0) + 10.0)
}

/// The value at lattice point (i, j, k): uniform in [−1, 1).
#[inline]
fn lattice(seed: u64, i: i64, j: i64, k: i64) -> f64 {
    // Odd constants spread the three coordinates over 64 bits; the stream's
    // start is hashed again, so neighbouring points do not correlate.
    let key = (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (j as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
        ^ (k as u64).wrapping_mul(0x1656_67B1_9E37_79F9);
    2.0 * SplitMix64::for_stream(seed, key).next_f64() - 1.0
}

/// One octave of value noise at `p` (lattice units): in [−1, 1], mean 0,
/// variance [`VALUE_VARIANCE`].
pub fn value(seed: u64, p: [f64; 3]) -> f64 {
    let f = p.map(f64::floor);
    // Saturating casts: a coordinate past ±2^63 only freezes the noise.
    let [i, j, k] = f.map(|c| c as i64);
    let [sx, sy, sz] = [0, 1, 2].map(|a| fade(p[a] - f[a]));
    let lerp = |a: f64, b: f64, s: f64| a + (b - a) * s;
    let at =
        |di: i64, dj: i64, dk: i64| lattice(seed, i.wrapping_add(di), j.wrapping_add(dj), k.wrapping_add(dk));
    let plane =
        |dk: i64| lerp(lerp(at(0, 0, dk), at(1, 0, dk), sx), lerp(at(0, 1, dk), at(1, 1, dk), sx), sy);
    lerp(plane(0), plane(1), sz)
}

/// Several octaves of [`value`] noise, normalised to mean 0 and variance 1.
#[derive(Clone, Debug)]
pub struct Fbm {
    seeds: Vec<u64>,
    /// 1/√(Σ 4^−o · VALUE_VARIANCE).
    norm: f64,
}

impl Fbm {
    /// `octaves` ≥ 1, each seeded from `seed` on its own stream.
    pub fn new(seed: u64, octaves: usize) -> Fbm {
        let seeds = (0..octaves.max(1)).map(|o| SplitMix64::for_stream(seed, o as u64).next_u64()).collect();
        let variance: f64 = (0..octaves.max(1)).map(|o| 0.25f64.powi(o as i32)).sum::<f64>() * VALUE_VARIANCE;
        Fbm { seeds, norm: 1.0 / variance.sqrt() }
    }

    pub fn octaves(&self) -> usize {
        self.seeds.len()
    }

    /// The noise at `p`, in units of the first octave's lattice (its
    /// features are about one unit across).
    pub fn at(&self, p: [f64; 3]) -> f64 {
        let mut sum = 0.0;
        let (mut frequency, mut amplitude) = (1.0, 1.0);
        for &seed in &self.seeds {
            sum += amplitude * value(seed, p.map(|c| c * frequency));
            frequency *= 2.0;
            amplitude *= 0.5;
        }
        sum * self.norm
    }
}

// Gradient and cellular noise (the detail stage).
fn hash(seed: u64, c: [i64; 3]) -> u64 {
    // Lattice points from −2^20 to 2^20 per axis get distinct indices.
    let k = |v: i64| (v + (1 << 20)) as u64 & ((1 << 21) - 1);
    SplitMix64::for_stream(seed, k(c[0]) | k(c[1]) << 21 | k(c[2]) << 42).next_u64()
}

/// Perlin's 12 cube-edge gradients: no axis is favoured.
const GRADIENTS: [[f64; 3]; 12] = [
    [1.0, 1.0, 0.0],
    [-1.0, 1.0, 0.0],
    [1.0, -1.0, 0.0],
    [-1.0, -1.0, 0.0],
    [1.0, 0.0, 1.0],
    [-1.0, 0.0, 1.0],
    [1.0, 0.0, -1.0],
    [-1.0, 0.0, -1.0],
    [0.0, 1.0, 1.0],
    [0.0, -1.0, 1.0],
    [0.0, 1.0, -1.0],
    [0.0, -1.0, -1.0],
];

/// Gradient noise at `p` (one feature per unit): 0 at every integer point,
/// within about ±1, mean 0.
pub fn gradient(seed: u64, p: [f64; 3]) -> f64 {
    let base = p.map(|x| x.floor());
    let f = [0, 1, 2].map(|a| p[a] - base[a]);
    let b = base.map(|x| x as i64);
    let corner = |dx: i64, dy: i64, dz: i64| {
        let g = GRADIENTS[(hash(seed, [b[0] + dx, b[1] + dy, b[2] + dz]) % 12) as usize];
        g[0] * (f[0] - dx as f64) + g[1] * (f[1] - dy as f64) + g[2] * (f[2] - dz as f64)
    };
    let [u, v, w] = f.map(fade);
    let lerp = |a: f64, b: f64, t: f64| a + (b - a) * t;
    let x00 = lerp(corner(0, 0, 0), corner(1, 0, 0), u);
    let x10 = lerp(corner(0, 1, 0), corner(1, 1, 0), u);
    let x01 = lerp(corner(0, 0, 1), corner(1, 0, 1), u);
    let x11 = lerp(corner(0, 1, 1), corner(1, 1, 1), u);
    lerp(lerp(x00, x10, v), lerp(x01, x11, v), w)
}

/// Cellular noise at `p`: the distance to the nearest feature point, one
/// point per unit cell placed from the seed; 0 at a point, rarely above 1.
pub fn cellular(seed: u64, p: [f64; 3]) -> f64 {
    let b = p.map(|x| x.floor() as i64);
    let mut nearest = f64::INFINITY;
    for dz in -1..=1 {
        for dy in -1..=1 {
            for dx in -1..=1 {
                let c = [b[0] + dx, b[1] + dy, b[2] + dz];
                let mut r = SplitMix64::new(hash(seed ^ 0x5EED_CE11, c));
                let d2: f64 = (0..3).map(|a| (c[a] as f64 + r.next_f64() - p[a]).powi(2)).sum();
                nearest = nearest.min(d2);
            }
        }
    }
    nearest.sqrt()
}

/// `octaves` of `noise`, each `lacunarity` times the frequency and `gain`
/// times the amplitude of the last (the first has amplitude 1). A gain of
/// lacunarity^(−H) makes a fractal sum with Hurst exponent H over the
/// octaves' range.
pub fn octave_sum(
    octaves: usize,
    gain: f64,
    lacunarity: f64,
    p: [f64; 3],
    noise: impl Fn(usize, [f64; 3]) -> f64,
) -> f64 {
    let (mut sum, mut amp, mut freq) = (0.0, 1.0, 1.0);
    for o in 0..octaves {
        sum += amp * noise(o, p.map(|x| x * freq));
        amp *= gain;
        freq *= lacunarity;
    }
    sum
}

/// The amplitudes of `octaves` octaves of `gain` summed: 1 + gain + ….
pub fn amplitude_sum(octaves: usize, gain: f64) -> f64 {
    (0..octaves).map(|o| gain.powi(o as i32)).sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Points far apart (many lattice cells), so samples are nearly independent.
    fn points(n: usize, seed: u64) -> Vec<[f64; 3]> {
        let mut r = SplitMix64::new(seed);
        (0..n).map(|_| [0; 3].map(|_| 1000.0 * r.next_f64())).collect()
    }

    fn mean_var(v: &[f64]) -> (f64, f64) {
        let m = v.iter().sum::<f64>() / v.len() as f64;
        (m, v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() - 1) as f64)
    }

    #[test]
    fn the_fade_integral_is_181_over_231() {
        // Midpoint rule on 10⁵ intervals against the closed form.
        let n = 100_000;
        let sum: f64 = (0..n)
            .map(|i| {
                let s = fade((i as f64 + 0.5) / n as f64);
                (1.0 - s).powi(2) + s * s
            })
            .sum();
        assert!((sum / n as f64 - 181.0 / 231.0).abs() < 1e-9);
    }

    #[test]
    fn one_octave_has_its_analytic_variance_and_stays_in_range() {
        let v: Vec<f64> = points(40_000, 1).iter().map(|p| value(5, *p)).collect();
        let (m, var) = mean_var(&v);
        assert!(m.abs() < 0.01, "mean {m}");
        assert!((var / VALUE_VARIANCE - 1.0).abs() < 0.03, "variance {var} vs {VALUE_VARIANCE}");
        assert!(v.iter().all(|x| x.abs() <= 1.0));
        // At the lattice points the noise is the lattice value itself.
        assert_eq!(value(5, [3.0, -2.0, 7.0]), lattice(5, 3, -2, 7));
    }

    #[test]
    fn the_octave_sum_has_mean_zero_and_unit_variance() {
        for octaves in [1, 3, 6] {
            let f = Fbm::new(9, octaves);
            let v: Vec<f64> = points(40_000, 2).iter().map(|p| f.at(*p)).collect();
            let (m, var) = mean_var(&v);
            assert!(m.abs() < 0.02, "{octaves} octaves: mean {m}");
            assert!((var - 1.0).abs() < 0.04, "{octaves} octaves: variance {var}");
        }
    }

    /// Each octave adds the same gradient energy (frequency ×2, amplitude
    /// ×½), so the variance of a small step grows with the octaves: with
    /// unit variance overall, 3 octaves hold (1 + 1 + 1)/(1 + ¼ + ¹⁄₁₆) ≈ 2.3×
    /// one octave's small-scale energy.
    #[test]
    fn octaves_move_energy_to_small_scales() {
        let step_variance = |octaves: usize| {
            let f = Fbm::new(4, octaves);
            let d: Vec<f64> =
                points(20_000, 3).iter().map(|p| f.at([p[0] + 0.05, p[1], p[2]]) - f.at(*p)).collect();
            mean_var(&d).1
        };
        let (one, three) = (step_variance(1), step_variance(3));
        assert!((three / one - 3.0 / 1.3125).abs() < 0.25, "ratio {}", three / one);
    }

    #[test]
    fn a_seed_repeats_and_another_seed_differs() {
        let p = points(5000, 4);
        let (a, b) = (Fbm::new(1, 3), Fbm::new(2, 3));
        let va: Vec<f64> = p.iter().map(|q| a.at(*q)).collect();
        let again: Vec<f64> = p.iter().map(|q| Fbm::new(1, 3).at(*q)).collect();
        assert_eq!(va, again);
        let vb: Vec<f64> = p.iter().map(|q| b.at(*q)).collect();
        let corr = va.iter().zip(&vb).map(|(x, y)| x * y).sum::<f64>() / p.len() as f64;
        assert!(corr.abs() < 0.05, "seeds 1 and 2 correlate: {corr}");
    }

    #[test]
    fn the_noise_is_continuous() {
        let f = Fbm::new(3, 4);
        for p in points(1000, 5) {
            let (a, b) = (f.at(p), f.at([p[0] + 1e-7, p[1], p[2] + 1e-7]));
            assert!((a - b).abs() < 1e-4, "{p:?}: {a} vs {b}");
        }
    }

    fn samples(n: usize) -> impl Iterator<Item = [f64; 3]> {
        let mut r = SplitMix64::new(99);
        (0..n).map(move |_| [0; 3].map(|_| r.next_f64() * 40.0 - 20.0))
    }

    #[test]
    fn gradient_noise_is_zero_on_the_lattice_centred_and_bounded() {
        for c in [[0.0, 0.0, 0.0], [3.0, -7.0, 12.0]] {
            assert_eq!(gradient(1, c), 0.0);
        }
        let v: Vec<f64> = samples(20000).map(|p| gradient(1, p)).collect();
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        let rms = (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt();
        assert!(mean.abs() < 0.01, "mean {mean}");
        assert!((0.15..0.4).contains(&rms), "rms {rms}");
        assert!(v.iter().all(|x| x.abs() <= 1.5));
    }

    #[test]
    fn gradient_noise_is_smooth_and_the_seed_matters() {
        for p in samples(500) {
            let q = [p[0] + 1e-4, p[1], p[2]];
            assert!((gradient(3, p) - gradient(3, q)).abs() < 1e-3);
        }
        let same = samples(500).filter(|&p| gradient(3, p) == gradient(4, p)).count();
        assert!(same < 5, "{same} of 500 equal across seeds");
    }

    /// The brute-force reference: the nearest of every feature point in a
    /// 5³ block of cells around `p`.
    #[test]
    fn cellular_noise_finds_the_nearest_feature_point() {
        for p in samples(200) {
            let b = p.map(|x| x.floor() as i64);
            let mut best = f64::INFINITY;
            for dz in -2..=2 {
                for dy in -2..=2 {
                    for dx in -2..=2 {
                        let c = [b[0] + dx, b[1] + dy, b[2] + dz];
                        let mut r = SplitMix64::new(hash(7 ^ 0x5EED_CE11, c));
                        let d2: f64 = (0..3).map(|a| (c[a] as f64 + r.next_f64() - p[a]).powi(2)).sum();
                        best = best.min(d2.sqrt());
                    }
                }
            }
            assert_eq!(cellular(7, p), best);
        }
    }

    #[test]
    fn octave_sum_weighs_octaves_by_their_gains_and_frequencies() {
        let v = octave_sum(3, 0.5, 2.0, [1.0, 2.0, 3.0], |o, _| o as f64);
        assert!((v - (0.0 + 0.5 + 0.25 * 2.0)).abs() < 1e-12);
        let f = octave_sum(3, 0.8, 3.0, [1.0, 2.0, 3.0], |_, p| p[0]);
        assert!((f - (1.0 + 0.8 * 3.0 + 0.64 * 9.0)).abs() < 1e-12);
    }
}
