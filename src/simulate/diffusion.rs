//! Diffusion of a scalar field (eq 4 for vapour, eq 5 for temperature):
//! `u* = u + k·(mean of the 6 face neighbours − u)`.
//!
//! In this normalisation explicit diffusion is stable and monotone for
//! 0 ≤ k ≤ 1 (docs/conventions.md, Stability of the lattice). Neighbours outside the lattice are the cell itself (zero flux
//! through every boundary) or, across periodic sides, the opposite side's
//! cells (docs/conventions.md, Boundaries), so diffusion conserves the total.

use rayon::prelude::*;

use super::state::{Edge, Fields};

/// One step of `u + k·Δu`; past an end the neighbour is as `edges` say
/// (the cell itself, or the opposite end on a periodic axis).
pub fn diffuse(src: &[f32], dst: &mut [f32], edges: [Edge; 3], k: f32) {
    let [ex, ey, ez] = edges;
    let [nx, ny, _] = edges.map(|e| e.n);
    let slab = nx * ny;
    dst.par_chunks_mut(slab).enumerate().for_each(|(z, out)| {
        let (zm, zp) = (ez.step(z, -1), ez.step(z, 1));
        for y in 0..ny {
            let (ym, yp) = (ey.step(y, -1), ey.step(y, 1));
            let row = nx * y + slab * z;
            let (row_ym, row_yp) = (nx * ym + slab * z, nx * yp + slab * z);
            let (row_zm, row_zp) = (nx * y + slab * zm, nx * y + slab * zp);
            let [c, ym, yp, zm, zp] = [row, row_ym, row_yp, row_zm, row_zp].map(|r| &src[r..r + nx]);
            let out = &mut out[nx * y..nx * (y + 1)];
            // Sum in a fixed order so the result is independent of threads.
            let cell = |x: usize, xm: usize, xp: usize| {
                let sum = c[xm] + c[xp] + ym[x] + yp[x] + zm[x] + zp[x];
                c[x] + k * (sum * (1.0 / 6.0) - c[x])
            };
            // The row's end cells take their x neighbours from the edge;
            // between them they are x ± 1, a loop the compiler vectorises
            // (the same operations per cell: the same bits).
            for x in [0, nx - 1] {
                out[x] = cell(x, ex.step(x, -1), ex.step(x, 1));
            }
            for x in 1..nx.saturating_sub(1) {
                out[x] = cell(x, x - 1, x + 1);
            }
        }
    });
}

/// One step of diffusion confined to the lowest `layers` layers: `u += k·Δu`
/// where every neighbour past the top of those layers (or past an end) is
/// the cell itself, so nothing crosses the boundary layer's top and the
/// total is conserved; the layers above are copied.
pub fn mix_below(src: &[f32], dst: &mut [f32], edges: [Edge; 3], k: f32, layers: usize) {
    let [nx, ny, nz] = edges.map(|e| e.n);
    let layers = layers.min(nz);
    let slab = nx * ny;
    if layers == 0 || k == 0.0 {
        dst.copy_from_slice(src);
        return;
    }
    let below = Edge { n: layers, kind: edges[2].kind };
    diffuse(&src[..slab * layers], &mut dst[..slab * layers], [edges[0], edges[1], below], k);
    dst[slab * layers..].copy_from_slice(&src[slab * layers..]);
}

/// The `boundary_layer_mixing` effect's step (registered in
/// [`super::effects`]): vapour and potential temperature mixed within the
/// layers below `sources.boundary_layer`.
pub fn boundary_layer_step(f: &mut Fields) {
    let (edges, k, layers) = (
        f.edges(),
        f.settings.effect.boundary_layer_mixing.boundary_layer_mixing as f32,
        f.profile.boundary_layers,
    );
    let layers = layers.min(edges[2].n);
    if layers == 0 || k == 0.0 {
        return;
    }
    // What `mix_below` and a swap give, with only the mixed layers copied
    // back instead of the untouched ones above them copied over (most of
    // the field).
    let below = edges[0].n * edges[1].n * layers;
    let under = [edges[0], edges[1], Edge { n: layers, kind: edges[2].kind }];
    for field in [&mut f.state.vapor, &mut f.state.theta] {
        let scratch = &mut f.scratch_scalar[..below];
        diffuse(&field[..below], scratch, under, k);
        field[..below].copy_from_slice(scratch);
    }
}

/// The `vapor_diffusion` effect's step (registered in [`super::effects`]).
pub fn vapor_step(f: &mut Fields) {
    let edges = f.edges();
    diffuse_substeps(
        &mut f.state.vapor,
        f.scratch_scalar,
        edges,
        f.settings.effect.diffusion.vapor_diffusion,
    );
}

/// The `thermal_diffusion` effect's step (registered in [`super::effects`]).
pub fn thermal_step(f: &mut Fields) {
    let edges = f.edges();
    diffuse_substeps(
        &mut f.state.theta,
        f.scratch_scalar,
        edges,
        f.settings.effect.diffusion.thermal_diffusion,
    );
}

/// A coefficient `k` as ⌈k⌉ sub-steps (at least one) of `k/⌈k⌉` each: past
/// 1 (allowed with `simulation.substeps`) each sub-step stays stable.
pub fn substeps(k: f64) -> (usize, f32) {
    let n = k.ceil().max(1.0) as usize;
    (n, (k / n as f64) as f32)
}

fn diffuse_substeps(field: &mut Vec<f32>, scratch: &mut Vec<f32>, edges: [Edge; 3], k: f64) {
    let (n, k) = substeps(k);
    for _ in 0..n {
        diffuse(field, scratch, edges, k);
        std::mem::swap(field, scratch);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Naive reference: the same stencil with explicit index arithmetic;
    /// past an end the cell itself, or round a periodic side (x and y) the
    /// opposite one.
    fn naive(src: &[f32], dims: [usize; 3], k: f32) -> Vec<f32> {
        naive_with(src, dims, k, false)
    }

    fn naive_with(src: &[f32], dims: [usize; 3], k: f32, periodic: bool) -> Vec<f32> {
        let [nx, ny, nz] = dims;
        let c = |v: isize, n: usize| v.clamp(0, n as isize - 1) as usize;
        let side = |v: isize, n: usize| if periodic { v.rem_euclid(n as isize) as usize } else { c(v, n) };
        let at = |x: isize, y: isize, z: isize| src[side(x, nx) + nx * (side(y, ny) + ny * c(z, nz))];
        let mut out = vec![0.0; src.len()];
        for z in 0..nz as isize {
            for y in 0..ny as isize {
                for x in 0..nx as isize {
                    let c = at(x, y, z);
                    let s = at(x - 1, y, z)
                        + at(x + 1, y, z)
                        + at(x, y - 1, z)
                        + at(x, y + 1, z)
                        + at(x, y, z - 1)
                        + at(x, y, z + 1);
                    out[x as usize + nx * (y as usize + ny * z as usize)] = c + k * (s / 6.0 - c);
                }
            }
        }
        out
    }

    #[test]
    fn a_point_spreads_by_the_discrete_kernel_and_keeps_its_total() {
        let dims = [9, 9, 9];
        let mut u = vec![0.0f32; 729];
        u[4 + 9 * (4 + 9 * 4)] = 1.0;
        let mut v = vec![0.0; 729];
        diffuse(&u, &mut v, Edge::walls(dims), 0.6);
        assert!((v[4 + 9 * (4 + 9 * 4)] - 0.4).abs() < 1e-7);
        assert!((v[5 + 9 * (4 + 9 * 4)] - 0.1).abs() < 1e-7);
        assert!((v.iter().sum::<f32>() - 1.0).abs() < 1e-6);
        // Many steps: still conserved, and the discrete kernel matches the naive one.
        for _ in 0..50 {
            diffuse(&v.clone(), &mut u, Edge::walls(dims), 0.6);
            let want = naive(&v, dims, 0.6);
            assert!(u.iter().zip(&want).all(|(a, b)| (a - b).abs() <= 1e-6 * b.abs().max(1e-6)));
            v.copy_from_slice(&u);
        }
        assert!((v.iter().map(|x| *x as f64).sum::<f64>() - 1.0).abs() < 1e-5);
    }

    #[test]
    fn matches_the_naive_stencil_on_odd_and_degenerate_lattices() {
        for dims in [[1, 1, 7], [13, 1, 1], [5, 7, 11], [2, 3, 1]] {
            let n = dims.iter().product();
            let src: Vec<f32> = (0..n).map(|i| ((i * 37) % 11) as f32).collect();
            let mut dst = vec![0.0; n];
            diffuse(&src, &mut dst, Edge::walls(dims), 1.0);
            assert!(
                dst.iter().zip(naive(&src, dims, 1.0)).all(|(a, b)| (a - b).abs() <= 1e-6 * b.abs().max(1.0)),
                "{dims:?}"
            );
        }
    }

    #[test]
    fn k_at_the_bound_stays_monotone() {
        // At k = 1 a checkerboard must not overshoot its range.
        let dims = [8, 8, 8];
        let src: Vec<f32> = (0..512).map(|i| ((i % 8 + (i / 8) % 8 + i / 64) % 2) as f32).collect();
        let mut dst = vec![0.0; 512];
        diffuse(&src, &mut dst, Edge::walls(dims), 1.0);
        assert!(dst.iter().all(|v| (0.0..=1.0).contains(v)));
    }

    #[test]
    fn periodic_sides_wrap_and_conserve() {
        use crate::scene::Boundaries;
        for dims in [[5, 7, 4], [1, 3, 2], [2, 1, 3], [6, 6, 1]] {
            let [nx, ny, nz] = dims;
            let n = nx * ny * nz;
            let src: Vec<f32> = (0..n).map(|i| ((i * 37) % 11) as f32).collect();
            let mut dst = vec![0.0; n];
            diffuse(&src, &mut dst, Edge::of(dims, Boundaries::Periodic), 0.7);
            let want = naive_with(&src, dims, 0.7, true);
            for (i, (got, want)) in dst.iter().zip(&want).enumerate() {
                assert!((got - want).abs() <= 1e-5 * want.abs().max(1.0), "{dims:?} cell {i}");
            }
            let total = |v: &[f32]| v.iter().map(|x| *x as f64).sum::<f64>();
            assert!((total(&dst) - total(&src)).abs() < 1e-3, "{dims:?}");
        }
    }

    /// The effect's step is `mix_below` of vapour and θ, bit for bit.
    #[test]
    fn the_boundary_layer_step_is_mix_below() {
        use crate::simulate::{atmosphere::Profile, State};
        let dims = [6, 5, 7];
        let n: usize = dims.iter().product();
        for (layers, sides) in [(3, crate::scene::Boundaries::Periodic), (9, crate::scene::Boundaries::Walls)]
        {
            let mut profile = Profile::new(&Default::default(), (0..7).map(|k| 100.0 * k as f64));
            profile.boundary_layers = layers;
            let mut settings = crate::scene::SimulationSettings { boundaries: sides, ..Default::default() };
            settings.effect.boundary_layer_mixing.boundary_layer_mixing = 0.4;
            let mut st = State::ambient(dims, &profile);
            st.vapor = (0..n).map(|i| ((i * 37) % 13) as f32).collect();
            st.theta = (0..n).map(|i| ((i * 11) % 17) as f32 + 280.0).collect();
            let edges = Edge::of(dims, sides);
            let (mut vapor, mut theta) = (vec![0.0; n], vec![0.0; n]);
            mix_below(&st.vapor, &mut vapor, edges, 0.4, layers);
            mix_below(&st.theta, &mut theta, edges, 0.4, layers);
            boundary_layer_step(&mut Fields {
                state: &mut st,
                scratch_velocity: &mut vec![[0.0; 3]; n],
                scratch_scalar: &mut vec![0.0; n],
                dims,
                profile: &profile,
                settings: &settings,
                workspace: &mut None,
            });
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&st.vapor), bits(&vapor), "{sides:?}");
            assert_eq!(bits(&st.theta), bits(&theta), "{sides:?}");
        }
    }

    #[test]
    fn mixing_below_a_height_stays_below_it_and_conserves_the_total() {
        use crate::scene::Boundaries;
        let dims = [5, 4, 6];
        let n: usize = dims.iter().product();
        let src: Vec<f32> = (0..n).map(|i| ((i * 37) % 13) as f32).collect();
        for kind in [Boundaries::Walls, Boundaries::Periodic] {
            let edges = Edge::of(dims, kind);
            let mut dst = vec![0.0; n];
            mix_below(&src, &mut dst, edges, 0.5, 3);
            // The lowest 3 layers are exactly a 5×4×3 lattice diffused alone
            // (walls at its top), the rest untouched.
            let slab = 20;
            let mut want = vec![0.0; slab * 3];
            diffuse(&src[..slab * 3], &mut want, Edge::of([5, 4, 3], kind), 0.5);
            assert_eq!(&dst[..slab * 3], &want[..], "{kind:?}");
            assert_eq!(&dst[slab * 3..], &src[slab * 3..], "{kind:?}");
            let sum = |v: &[f32]| v.iter().map(|&x| x as f64).sum::<f64>();
            assert!((sum(&dst) - sum(&src)).abs() < 1e-3, "{kind:?}: the total changes");
            // No layers, or layers past the top: a copy, or all of it.
            mix_below(&src, &mut dst, edges, 0.5, 0);
            assert_eq!(dst, src);
            mix_below(&src, &mut dst, edges, 0.5, 99);
            let mut all = vec![0.0; n];
            diffuse(&src, &mut all, edges, 0.5);
            assert_eq!(dst, all);
        }
    }
}
