//! Buoyancy (eq 3, on the difference from the ambient profile): air warmer
//! than the ambient potential temperature of its height accelerates upward,
//! cloud water's weight pulls it down.
//!
//! The paper's form `k_b/4·[4E − ΣE(horizontal neighbours)]` measures
//! warmth against the four horizontal neighbours, which gives no force
//! inside a warm region wider than one cell; measuring it against the
//! ambient profile of the same height (docs/conventions.md, Stability of
//! the lattice) keeps the paper's intent (warm rises) at every width.

use rayon::prelude::*;

use super::state::{zero_normal_velocity, Fields};

pub fn buoyancy(
    velocity: &mut [[f32; 3]],
    theta: &[f32],
    water: &[f32],
    dims: [usize; 3],
    ambient: &[f32],
    kb: f32,
    kw: f32,
) {
    let slab = dims[0] * dims[1];
    velocity.par_chunks_mut(slab).enumerate().for_each(|(z, v)| {
        let base = z * slab;
        for n in 0..slab {
            v[n][2] += kb * (theta[base + n] - ambient[z]) - kw * water[base + n];
        }
    });
}

/// The `buoyancy` effect's step (registered in [`super::effects`]).
pub fn step(f: &mut Fields) {
    let edges = f.edges();
    let (st, s) = (&mut *f.state, f.settings);
    buoyancy(
        &mut st.velocity,
        &st.theta,
        &st.water,
        f.dims,
        &f.profile.theta,
        s.effect.buoyancy.buoyancy as f32,
        s.effect.buoyancy.water_weight as f32,
    );
    zero_normal_velocity(&mut st.velocity, edges);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn warm_cells_rise_cold_and_wet_cells_sink() {
        let dims = [3, 1, 2];
        let ambient = [10.0, 12.0];
        let theta = [11.0, 10.0, 9.0, 12.0, 14.0, 12.0];
        let water = [0.0, 0.0, 0.0, 0.0, 0.0, 2.0];
        let mut v = vec![[0.0f32; 3]; 6];
        buoyancy(&mut v, &theta, &water, dims, &ambient, 0.1, 0.05);
        let vz: Vec<f32> = v.iter().map(|c| c[2]).collect();
        let want = [0.1, 0.0, -0.1, 0.0, 0.2, -0.1];
        for (a, b) in vz.iter().zip(want) {
            assert!((a - b).abs() < 1e-6, "{vz:?}");
        }
        assert!(v.iter().all(|c| c[0] == 0.0 && c[1] == 0.0));
    }
}
