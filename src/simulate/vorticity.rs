//! Vorticity confinement (Fedkiw, Stam & Jensen 2001): puts back the swirl
//! that numerical diffusion takes out of small vortices.
//!
//! ω = ∇×v, N = ∇|ω| / (|∇|ω|| + tiny) points towards the vortex cores,
//! and the force f = ε·h·(N × ω), h = 1 cell, is added to v: it spins up a
//! vortex around its core, so a thermal rolls up into a turret instead of
//! smearing out. For a swirl that turns counter-clockwise about +z
//! (ω_z > 0), N points in towards the axis and N × ω along the flow.
//!
//! Derivatives are central differences; at a wall or open face the
//! missing neighbour is the cell itself and the difference is one-sided
//! (divided by the one cell it spans), round a periodic side the neighbour
//! is the opposite end cell, and on an axis of one cell it is 0.
//! The force is at most ε·|ω| per step. Past an ε of about 1 it feeds the
//! vortices faster than anything damps them (measured;
//! docs/conventions.md, Vorticity confinement); the scene's validation holds
//! ε to [`crate::scene::MAX_VORTICITY`].
//!
//! Two passes, each writing every cell from its inputs alone: ω into the
//! velocity scratch and |ω| into the scalar scratch, then v + f over ω.

use rayon::prelude::*;

use super::state::{zero_normal_velocity, Edge, Fields};

/// Guards N's division where |ω| is flat: far below any gradient that
/// matters (lattice units, 1/step per cell), and where it applies the force
/// (at most ε·|ω|) is as small as the vorticity.
const TINY: f32 = 1e-12;

/// A cell's neighbours along each axis for a central difference: their
/// indices and 1 / the cells between them.
#[derive(Clone, Copy)]
struct Neighbours {
    lo: [usize; 3],
    hi: [usize; 3],
    inv: [f32; 3],
}

impl Neighbours {
    #[inline(always)]
    fn of(p: [usize; 3], edges: [Edge; 3]) -> Neighbours {
        let dims = edges.map(|e| e.n);
        let stride = [1, dims[0], dims[0] * dims[1]];
        let n = p[0] + stride[1] * p[1] + stride[2] * p[2];
        let (mut lo, mut hi, mut inv) = ([n; 3], [n; 3], [0.0; 3]);
        for a in 0..3 {
            let (down, up) = (edges[a].step(p[a], -1), edges[a].step(p[a], 1));
            lo[a] = n - p[a] * stride[a] + down * stride[a];
            hi[a] = n - p[a] * stride[a] + up * stride[a];
            let span = (down != p[a]) as u32 + (up != p[a]) as u32;
            inv[a] = [0.0, 1.0, 0.5][span as usize];
        }
        Neighbours { lo, hi, inv }
    }

    /// ∂f/∂x_a of a value read by `f`.
    #[inline(always)]
    fn d(&self, a: usize, f: impl Fn(usize) -> f32) -> f32 {
        (f(self.hi[a]) - f(self.lo[a])) * self.inv[a]
    }

    /// ω = ∇×v.
    #[inline(always)]
    fn curl(&self, v: &[[f32; 3]]) -> [f32; 3] {
        let d = |a: usize, c: usize| self.d(a, |n| v[n][c]);
        [d(1, 2) - d(2, 1), d(2, 0) - d(0, 2), d(0, 1) - d(1, 0)]
    }
}

fn norm(v: [f32; 3]) -> f32 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

/// The confinement force ε·(N × ω) at every cell into `force`; `magnitude`
/// is scratch (|ω|).
pub fn force(v: &[[f32; 3]], magnitude: &mut [f32], force: &mut [[f32; 3]], edges: [Edge; 3], eps: f32) {
    apply(v, magnitude, force, edges, eps, false);
}

/// v + ε·(N × ω) into `out`; `magnitude` is scratch (|ω|).
pub fn confine(v: &[[f32; 3]], magnitude: &mut [f32], out: &mut [[f32; 3]], edges: [Edge; 3], eps: f32) {
    apply(v, magnitude, out, edges, eps, true);
}

fn apply(v: &[[f32; 3]], magnitude: &mut [f32], out: &mut [[f32; 3]], edges: [Edge; 3], eps: f32, add: bool) {
    let dims = edges.map(|e| e.n);
    // ω waits in `out` for the second pass, each cell overwriting its own.
    let [nx, ny, _] = dims;
    out.par_chunks_mut(nx * ny).zip(magnitude.par_chunks_mut(nx * ny)).enumerate().for_each(
        |(z, (out, magnitude))| {
            for y in 0..ny {
                let (out, magnitude) = (&mut out[nx * y..nx * (y + 1)], &mut magnitude[nx * y..nx * (y + 1)]);
                let rows = Rows::of(v, y, z, edges);
                for x in 1..nx.saturating_sub(1) {
                    let d = |a: usize, c: usize| rows.d(a, x, |r, i| r[i][c]);
                    out[x] = [d(1, 2) - d(2, 1), d(2, 0) - d(0, 2), d(0, 1) - d(1, 0)];
                    magnitude[x] = norm(out[x]);
                }
                for x in std::iter::once(0).chain((nx > 1).then_some(nx - 1)) {
                    out[x] = Neighbours::of([x, y, z], edges).curl(v);
                    magnitude[x] = norm(out[x]);
                }
            }
        },
    );
    let magnitude = &*magnitude;
    out.par_chunks_mut(nx * ny).enumerate().for_each(|(z, out)| {
        for y in 0..ny {
            let out = &mut out[nx * y..nx * (y + 1)];
            let rows = Rows::of(magnitude, y, z, edges);
            let n0 = nx * (y + ny * z);
            for x in 1..nx.saturating_sub(1) {
                let g = [0, 1, 2].map(|a| rows.d(a, x, |r, i| r[i]));
                out[x] = confined(g, if add { v[n0 + x] } else { [0.0; 3] }, out[x], eps);
            }
            for x in std::iter::once(0).chain((nx > 1).then_some(nx - 1)) {
                let nb = Neighbours::of([x, y, z], edges);
                let g = [0, 1, 2].map(|a| nb.d(a, |m| magnitude[m]));
                out[x] = confined(g, if add { v[n0 + x] } else { [0.0; 3] }, out[x], eps);
            }
        }
    });
}

/// The rows a central difference reads inside row (y, z), between its
/// ends: the row itself (x ± 1, spacing 2) and the rows beside it along y
/// and z, with 1 / the cells between them – [`Neighbours::of`]'s indices
/// and weights, in whole rows the compiler can vectorise over.
struct Rows<'a, T> {
    row: &'a [T],
    lo: [&'a [T]; 2],
    hi: [&'a [T]; 2],
    inv: [f32; 2],
}

impl<'a, T> Rows<'a, T> {
    #[inline(always)]
    fn of(f: &'a [T], y: usize, z: usize, edges: [Edge; 3]) -> Rows<'a, T> {
        let nx = edges[0].n;
        let nb = Neighbours::of([0, y, z], edges);
        let row = |start: usize| &f[start..start + nx];
        Rows {
            row: row(nx * (y + edges[1].n * z)),
            lo: [row(nb.lo[1]), row(nb.lo[2])],
            hi: [row(nb.hi[1]), row(nb.hi[2])],
            inv: [nb.inv[1], nb.inv[2]],
        }
    }

    /// ∂/∂x_a at x (not an end of the row) of the value `get(row, x)`.
    #[inline(always)]
    fn d(&self, a: usize, x: usize, get: impl Fn(&[T], usize) -> f32) -> f32 {
        match a {
            0 => (get(self.row, x + 1) - get(self.row, x - 1)) * 0.5,
            _ => (get(self.hi[a - 1], x) - get(self.lo[a - 1], x)) * self.inv[a - 1],
        }
    }
}

/// base + ε·(N × ω), N = g / |g| (g = ∇|ω|), given ω = `w`.
#[inline(always)]
fn confined(g: [f32; 3], base: [f32; 3], w: [f32; 3], eps: f32) -> [f32; 3] {
    let scale = 1.0 / (norm(g) + TINY);
    let nn = g.map(|c| c * scale);
    let f = [nn[1] * w[2] - nn[2] * w[1], nn[2] * w[0] - nn[0] * w[2], nn[0] * w[1] - nn[1] * w[0]];
    std::array::from_fn(|a| base[a] + eps * f[a])
}

/// The `vorticity_confinement` effect's step (registered in [`super::effects`]).
pub fn step(f: &mut Fields) {
    let eps = f.settings.effect.vorticity_confinement.vorticity as f32;
    if eps == 0.0 {
        return;
    }
    let edges = f.edges();
    let st = &mut *f.state;
    confine(&st.velocity, f.scratch_scalar, f.scratch_velocity, edges, eps);
    std::mem::swap(&mut st.velocity, f.scratch_velocity);
    zero_normal_velocity(&mut st.velocity, edges);
}

#[cfg(test)]
mod tests {
    use super::*;

    fn index(p: [usize; 3], dims: [usize; 3]) -> usize {
        p[0] + dims[0] * (p[1] + dims[1] * p[2])
    }

    fn cells(dims: [usize; 3]) -> impl Iterator<Item = [usize; 3]> {
        let [nx, ny, nz] = dims;
        (0..nz).flat_map(move |z| (0..ny).flat_map(move |y| (0..nx).map(move |x| [x, y, z])))
    }

    fn force_of(v: &[[f32; 3]], dims: [usize; 3], eps: f32) -> Vec<[f32; 3]> {
        let (mut m, mut f) = (vec![0.0; v.len()], vec![[0.0; 3]; v.len()]);
        force(v, &mut m, &mut f, Edge::walls(dims), eps);
        f
    }

    /// A Gaussian (Lamb–Oseen) vortex tube along z: v_θ = Γ/(2πr)·(1 −
    /// e^(−r²/r₀²)), vorticity ω_z = Γ/(πr₀²)·e^(−r²/r₀²), turning
    /// counter-clockwise. N points in to the axis, so N × ω points along the
    /// flow, with magnitude ε·ω_z.
    #[test]
    fn a_vortex_tube_is_spun_up_along_its_flow() {
        let dims = [41, 41, 6];
        let (c, r0, gamma, eps) = (20.0f32, 5.0f32, 2.0f32, 0.3f32);
        let v: Vec<[f32; 3]> = cells(dims)
            .map(|p| {
                let (x, y) = (p[0] as f32 - c, p[1] as f32 - c);
                let r2 = x * x + y * y;
                if r2 == 0.0 {
                    return [0.0; 3];
                }
                let s = gamma / (2.0 * std::f32::consts::PI * r2) * (1.0 - (-r2 / (r0 * r0)).exp());
                [-s * y, s * x, 0.0]
            })
            .collect();
        let f = force_of(&v, dims, eps);
        // Out to 1.6 r₀, where ω has fallen to 8% of its peak (further out
        // the differences of a fast-falling |ω| lose their relative accuracy).
        let mut checked = 0;
        for p in cells(dims) {
            let (x, y) = (p[0] as f32 - c, p[1] as f32 - c);
            let r = (x * x + y * y).sqrt();
            if !(1.0..=8.0).contains(&r) {
                continue;
            }
            let fv = f[index(p, dims)];
            let (theta, radial) = ((-y * fv[0] + x * fv[1]) / r, (x * fv[0] + y * fv[1]) / r);
            let omega = gamma / (std::f32::consts::PI * r0 * r0) * (-r * r / (r0 * r0)).exp();
            assert!(theta > 0.0, "at r = {r}: the force turns against the flow ({theta})");
            assert!(
                (theta - eps * omega).abs() <= 0.05 * eps * omega,
                "at r = {r}: {theta} vs ε·ω = {}",
                eps * omega
            );
            assert!(radial.abs() <= 0.05 * theta, "at r = {r}: radial {radial} vs {theta}");
            assert!(fv[2].abs() <= 1e-6 * theta, "no force along the tube");
            checked += 1;
        }
        assert!(checked > 800, "{checked}");
    }

    #[test]
    fn uniform_and_irrotational_flows_feel_no_force() {
        let dims = [9, 8, 7];
        let uniform = vec![[0.3, -1.2, 0.7]; 9 * 8 * 7];
        assert!(force_of(&uniform, dims, 1.0).iter().all(|f| *f == [0.0; 3]));
        // Potential flows: a strain and the gradient of the harmonic
        // x²y − y³/3 + z·x (central differences are exact on quadratics,
        // one-sided ones at the faces only on linear fields).
        let linear: Vec<[f32; 3]> =
            cells(dims).map(|p| [0.1 * p[0] as f32, -0.05 * p[1] as f32, -0.05 * p[2] as f32]).collect();
        assert!(force_of(&linear, dims, 1.0).iter().all(|f| *f == [0.0; 3]));
        let harmonic: Vec<[f32; 3]> = cells(dims)
            .map(|p| {
                let [x, y, z] = p.map(|c| c as f32 - 4.0);
                [0.01 * (2.0 * x * y + z), 0.01 * (x * x - y * y), 0.01 * x]
            })
            .collect();
        let f = force_of(&harmonic, dims, 1.0);
        for p in cells(dims) {
            if (0..3).all(|a| p[a] > 0 && p[a] + 1 < dims[a]) {
                let m = norm(f[index(p, dims)]);
                assert!(m <= 1e-7, "{p:?}: {m}");
            }
        }
    }

    #[test]
    fn confinement_adds_the_force_and_is_thread_count_independent() {
        let dims = [13, 11, 9];
        let n = 13 * 11 * 9;
        let r = |i: usize, s: usize| ((i * 2654435761 + s * 40503) % 1000) as f32 / 500.0 - 1.0;
        let v: Vec<[f32; 3]> = (0..n).map(|i| [r(i, 1), r(i, 2), r(i, 3)]).collect();
        let f = force_of(&v, dims, 0.25);
        let mut m = vec![0.0; n];
        let mut out = vec![[0.0; 3]; n];
        let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
        one.install(|| confine(&v, &mut m, &mut out, Edge::walls(dims), 0.25));
        for i in 0..n {
            assert_eq!(out[i], std::array::from_fn(|a| v[i][a] + f[i][a]));
            assert!(
                norm(f[i])
                    <= 0.25
                        * norm(Neighbours::of([i % 13, (i / 13) % 11, i / 143], Edge::walls(dims)).curl(&v))
                        * 1.0001
            );
        }
        let mut out2 = vec![[0.0; 3]; n];
        let two = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
        two.install(|| confine(&v, &mut m, &mut out2, Edge::walls(dims), 0.25));
        assert_eq!(out, out2);
    }

    #[test]
    fn periodic_sides_shift_with_the_field() {
        // Round periodic sides no cell is special: shifting the velocity by
        // whole cells along x or y shifts the force the same way.
        use crate::scene::Boundaries;
        let dims = [7, 6, 5];
        let e = Edge::of(dims, Boundaries::Periodic);
        let r = |i: usize, s: usize| ((i * 2654435761 + s * 40503) % 1000) as f32 / 500.0 - 1.0;
        let v: Vec<[f32; 3]> = (0..210).map(|i| [r(i, 1), r(i, 2), r(i, 3)]).collect();
        let shift = |f: &[[f32; 3]], dx: usize, dy: usize| -> Vec<[f32; 3]> {
            cells(dims)
                .map(|p| {
                    f[index([(p[0] + dims[0] - dx) % dims[0], (p[1] + dims[1] - dy) % dims[1], p[2]], dims)]
                })
                .collect()
        };
        let run = |v: &[[f32; 3]]| {
            let (mut m, mut f) = (vec![0.0; 210], vec![[0.0; 3]; 210]);
            force(v, &mut m, &mut f, e, 0.5);
            f
        };
        let f = run(&v);
        assert!(f.iter().any(|c| c.iter().any(|x| *x != 0.0)));
        for (dx, dy) in [(1, 0), (0, 1), (3, 5)] {
            assert_eq!(run(&shift(&v, dx, dy)), shift(&f, dx, dy), "shift ({dx}, {dy})");
        }
    }
}
