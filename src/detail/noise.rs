//! Seeded 3D noise for the detail stage: gradient noise (Perlin 2002's
//! quintic fade, gradients hashed per lattice point) and cellular noise
//! (Worley 1996, the distance to the nearest of one feature point per cell).
//!
//! Every value is a pure function of the seed and the position, so a voxel
//! gets the same noise whichever thread computes it and on any machine.

use crate::rng::SplitMix64;

fn hash(seed: u64, c: [i64; 3]) -> u64 {
    // Lattice points from −2^20 to 2^20 per axis get distinct indices.
    let k = |v: i64| (v + (1 << 20)) as u64 & ((1 << 21) - 1);
    SplitMix64::for_stream(seed, k(c[0]) | k(c[1]) << 21 | k(c[2]) << 42).next_u64()
}

fn fade(t: f64) -> f64 {
    t * t * t * (t * (t * 6.0 - 15.0) + 10.0)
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
