//! The `wind` effect: each layer's mean horizontal velocity relaxes towards
//! the ambient wind profile (`[atmosphere] wind`, in the
//! [`Profile`](super::atmosphere::Profile) as cells per step).
//!
//! `v_h += r·(w(z) − ⟨v_h⟩_z)`, with ⟨·⟩_z the mean over the layer and r =
//! `simulation.wind_relaxation` per step: the same shift for every cell of
//! a layer, so the turbulence (each cell's departure from the layer's mean)
//! is untouched, while the mean closes the gap to the profile like
//! (1 − r)^n. A wind that changes with height shears the plumes; the clouds
//! lean downwind. The lattice starts with the profile's velocity
//! ([`start`]), so the wind needs no spin-up.
//!
//! Walls on the sides block a mean flow through them (their normal velocity
//! is zero): wind wants periodic or open sides (docs/conventions.md, Wind).
//!
//! Each layer's mean is summed over its cells in order, layers in parallel:
//! the same for any number of threads.

use rayon::prelude::*;

use super::state::{zero_normal_velocity, Edge, Fields};

/// Layer `z`'s mean horizontal velocity (summed in f64, in cell order).
pub fn layer_mean(layer: &[[f32; 3]]) -> [f64; 2] {
    let (mut x, mut y) = (0.0f64, 0.0f64);
    for v in layer {
        x += v[0] as f64;
        y += v[1] as f64;
    }
    let n = layer.len().max(1) as f64;
    [x / n, y / n]
}

/// One step of the relaxation: every layer's mean horizontal velocity moves
/// the fraction `r` of the way to `target[z]` (cells per step).
pub fn relax(velocity: &mut [[f32; 3]], dims: [usize; 3], target: &[[f32; 2]], r: f32) {
    let slab = dims[0] * dims[1];
    velocity.par_chunks_mut(slab).zip(target).for_each(|(layer, w)| {
        let mean = layer_mean(layer);
        let shift = [0, 1].map(|a| (r as f64 * (w[a] as f64 - mean[a])) as f32);
        for v in layer.iter_mut() {
            v[0] += shift[0];
            v[1] += shift[1];
        }
    });
}

/// The lattice's starting velocity: the profile's wind in every cell of
/// each layer (nothing without a profile).
pub fn start(velocity: &mut [[f32; 3]], edges: [Edge; 3], target: &[[f32; 2]]) {
    let slab = edges[0].n * edges[1].n;
    velocity.par_chunks_mut(slab).zip(target).for_each(|(layer, w)| {
        layer.iter_mut().for_each(|v| [v[0], v[1]] = *w);
    });
    zero_normal_velocity(velocity, edges);
}

/// The `wind` effect's step (registered in [`super::effects`]); nothing
/// without a wind profile.
pub fn step(f: &mut Fields) {
    if f.profile.wind.is_empty() {
        return;
    }
    relax(&mut f.state.velocity, f.dims, &f.profile.wind, f.settings.effect.wind.wind_relaxation as f32);
    let edges = f.edges();
    zero_normal_velocity(&mut f.state.velocity, edges);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::SplitMix64;

    fn turbulent(dims: [usize; 3], seed: u64) -> Vec<[f32; 3]> {
        let mut r = SplitMix64::new(seed);
        (0..dims.iter().product::<usize>()).map(|_| [0; 3].map(|_| 2.0 * r.next_f64() as f32 - 1.0)).collect()
    }

    /// The mean's gap to the profile after n steps is (1 − r)^n of the
    /// first, and each cell keeps its departure from the mean.
    #[test]
    fn the_layer_mean_closes_on_the_profile_like_one_minus_r_to_the_n() {
        let dims = [12, 9, 3];
        let slab = 12 * 9;
        let target = [[0.3f32, -0.2], [0.0, 0.5], [-0.4, 0.1]];
        let mut v = turbulent(dims, 1);
        let start_means: Vec<[f64; 2]> = v.chunks(slab).map(layer_mean).collect();
        let departures = |v: &[[f32; 3]]| -> Vec<f64> {
            v.chunks(slab)
                .flat_map(|l| {
                    let m = layer_mean(l);
                    l.iter().map(move |c| c[0] as f64 - m[0] + c[1] as f64 - m[1]).collect::<Vec<_>>()
                })
                .collect()
        };
        let before = departures(&v);
        let r = 0.1f32;
        for n in 1..=40 {
            relax(&mut v, dims, &target, r);
            let decay = (1.0 - r as f64).powi(n);
            for (z, l) in v.chunks(slab).enumerate() {
                let m = layer_mean(l);
                for a in 0..2 {
                    let want = target[z][a] as f64 + (start_means[z][a] - target[z][a] as f64) * decay;
                    assert!((m[a] - want).abs() < 1e-5, "step {n} layer {z}: {} vs {want}", m[a]);
                }
            }
        }
        for (a, b) in before.iter().zip(departures(&v)) {
            assert!((a - b).abs() < 1e-5, "turbulence kept: {a} vs {b}");
        }
        assert!(v.iter().zip(turbulent(dims, 1)).all(|(a, b)| a[2] == b[2]), "vertical velocity untouched");
        // r = 1 sets the mean in one step.
        relax(&mut v, dims, &target, 1.0);
        let m = layer_mean(&v[..slab]);
        assert!((m[0] - 0.3).abs() < 1e-6 && (m[1] + 0.2).abs() < 1e-6);
    }

    #[test]
    fn the_lattice_starts_with_the_profile_inside_its_walls() {
        let dims = [4, 3, 3];
        let target = [[0.3f32, -0.2], [0.0, 0.5], [-0.4, 0.1]];
        let mut v = vec![[0.0f32; 3]; 36];
        start(&mut v, Edge::walls(dims), &target);
        for (n, c) in v.iter().enumerate() {
            let (x, y, z) = (n % 4, (n / 4) % 3, n / 12);
            let wall_x = x == 0 || x == 3;
            let wall_y = y == 0 || y == 2;
            assert_eq!(c[0], if wall_x { 0.0 } else { target[z][0] });
            assert_eq!(c[1], if wall_y { 0.0 } else { target[z][1] });
            assert_eq!(c[2], 0.0);
        }
    }

    #[test]
    fn one_and_two_threads_relax_identically() {
        let dims = [64, 48, 5];
        let target = [[0.3f32, -0.2]; 5];
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            pool.install(|| {
                let mut v = turbulent(dims, 2);
                for _ in 0..10 {
                    relax(&mut v, dims, &target, 0.05);
                }
                v
            })
        };
        assert_eq!(run(1), run(2));
    }
}
