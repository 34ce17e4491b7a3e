//! Viscosity and pressure (eq 2): `v* = v + k_v·Δv + k_p·∇(∇·v)`.
//!
//! Δ is the 1/6-normalised Laplacian (mean of the 6 face neighbours minus the
//! centre); ∇(∇·v) uses second differences on the diagonal and centred
//! cross differences off it, e.g. for x:
//! `v_x(x+1) − 2v_x + v_x(x−1) + ¼[v_y(x+1,y+1) − v_y(x+1,y−1) − v_y(x−1,y+1) + v_y(x−1,y−1)] + ¼[… v_z …]`.
//! Neighbours outside the lattice are the cell itself, or across periodic
//! sides the opposite side's cells (docs/conventions.md, Boundaries).
//!
//! Stability is decided by the operator's Fourier symbol (von Neumann
//! analysis): [`max_amplification`] is the largest |eigenvalue| of the 3×3
//! amplification matrix over all wave numbers, and must not exceed 1. The
//! scene's validation holds the coefficients to it, so the analysis lives
//! with the scene ([`crate::scene::stability`]); its symbol mirrors the
//! stencil here.
//!
//! [`max_amplification`]: crate::scene::stability::max_amplification

use rayon::prelude::*;

use super::state::{zero_normal_velocity, Edge, Fields};

/// One step of the operator; past an end the neighbour is as `edges` say.
pub fn viscosity_pressure(src: &[[f32; 3]], dst: &mut [[f32; 3]], edges: [Edge; 3], kv: f32, kp: f32) {
    let [ex, ey, ez] = edges;
    let [nx, ny, _] = edges.map(|e| e.n);
    let slab = nx * ny;
    dst.par_chunks_mut(slab).enumerate().for_each(|(z, out)| {
        for y in 0..ny {
            // The 9 rows around (y, z), r[dy + 1][dz + 1], past an end as
            // the edges say; along x the neighbours are x ± 1 but at the
            // row's ends.
            let row = |dy: isize, dz: isize| {
                let from = nx * ey.step(y, dy) + slab * ez.step(z, dz);
                &src[from..from + nx]
            };
            let r = [-1, 0, 1].map(|dy| [-1, 0, 1].map(|dz| row(dy, dz)));
            let out = &mut out[nx * y..nx * (y + 1)];
            for x in [0, nx - 1] {
                out[x] = cell_in_rows(&r, x, ex.step(x, -1), ex.step(x, 1), kv, kp);
            }
            for x in 1..nx.saturating_sub(1) {
                out[x] = cell_in_rows(&r, x, x - 1, x + 1, kv, kp);
            }
        }
    });
}

/// `cell` (the definition, in the tests) at x of a row, its neighbours read
/// from the 9 rows around it (`r[dy + 1][dz + 1]`) at x and its neighbours
/// `xm` and `xp`: the same operations in the same order (a test compares
/// the bits), with every load a row slice's, where the general form's index
/// closures cost more than the arithmetic.
#[inline(always)]
fn cell_in_rows(r: &[[&[[f32; 3]]; 3]; 3], x: usize, xm: usize, xp: usize, kv: f32, kp: f32) -> [f32; 3] {
    let mid = r[1][1];
    let c = mid[x];
    let n = [mid[xm], mid[xp], r[0][1][x], r[2][1][x], r[1][0][x], r[1][2][x]];
    let mut v = c;
    for a in 0..3 {
        let sum = n[0][a] + n[1][a] + n[2][a] + n[3][a] + n[4][a] + n[5][a];
        v[a] += kv * (sum * (1.0 / 6.0) - c[a]);
    }
    if kp != 0.0 {
        // `cell`'s cross(a, b): ¼ of f(+a, +b) − f(+a, −b) − f(−a, +b) +
        // f(−a, −b), f the neighbour's component b.
        let q = |f: [f32; 4]| 0.25 * (f[0] - f[1] - f[2] + f[3]);
        let (y0, y2, z0, z2) = (r[0][1], r[2][1], r[1][0], r[1][2]);
        let cross_xy = q([y2[xp][1], y0[xp][1], y2[xm][1], y0[xm][1]]);
        let cross_xz = q([z2[xp][2], z0[xp][2], z2[xm][2], z0[xm][2]]);
        let cross_yx = q([y2[xp][0], y2[xm][0], y0[xp][0], y0[xm][0]]);
        let cross_yz = q([r[2][2][x][2], r[2][0][x][2], r[0][2][x][2], r[0][0][x][2]]);
        let cross_zx = q([z2[xp][0], z2[xm][0], z0[xp][0], z0[xm][0]]);
        let cross_zy = q([r[2][2][x][1], r[0][2][x][1], r[2][0][x][1], r[0][0][x][1]]);
        let gx = n[1][0] - 2.0 * c[0] + n[0][0] + cross_xy + cross_xz;
        let gy = n[3][1] - 2.0 * c[1] + n[2][1] + cross_yx + cross_yz;
        let gz = n[5][2] - 2.0 * c[2] + n[4][2] + cross_zx + cross_zy;
        v[0] += kp * gx;
        v[1] += kp * gy;
        v[2] += kp * gz;
    }
    v
}

/// One cell of the operator; `at(dx, dy, dz)` is the index of a neighbour:
/// its definition, which `cell_in_rows` is checked against.
#[cfg(test)]
fn cell(src: &[[f32; 3]], at: impl Fn(isize, isize, isize) -> usize, kv: f32, kp: f32) -> [f32; 3] {
    let get = |dx: isize, dy: isize, dz: isize| src[at(dx, dy, dz)];
    let c = get(0, 0, 0);
    let n = [get(-1, 0, 0), get(1, 0, 0), get(0, -1, 0), get(0, 1, 0), get(0, 0, -1), get(0, 0, 1)];
    let mut v = c;
    for a in 0..3 {
        let sum = n[0][a] + n[1][a] + n[2][a] + n[3][a] + n[4][a] + n[5][a];
        v[a] += kv * (sum * (1.0 / 6.0) - c[a]);
    }
    if kp != 0.0 {
        let cross = |a: usize, b: usize| {
            // ¼ ∂_a ∂_b v_b by centred differences along axes a and b.
            let mut d = [[0isize; 3]; 4];
            for (s, (sa, sb)) in [(1, 1), (1, -1), (-1, 1), (-1, -1)].into_iter().enumerate() {
                d[s][a] = sa;
                d[s][b] = sb;
            }
            let f = |o: [isize; 3]| get(o[0], o[1], o[2])[b];
            0.25 * (f(d[0]) - f(d[1]) - f(d[2]) + f(d[3]))
        };
        let gx = n[1][0] - 2.0 * c[0] + n[0][0] + cross(0, 1) + cross(0, 2);
        let gy = n[3][1] - 2.0 * c[1] + n[2][1] + cross(1, 0) + cross(1, 2);
        let gz = n[5][2] - 2.0 * c[2] + n[4][2] + cross(2, 0) + cross(2, 1);
        v[0] += kp * gx;
        v[1] += kp * gy;
        v[2] += kp * gz;
    }
    v
}

/// The `viscosity_pressure` effect's step (registered in [`super::effects`]).
pub fn step(f: &mut Fields) {
    let (s, edges) = (f.settings, f.edges());
    viscosity_pressure(
        &f.state.velocity,
        f.scratch_velocity,
        edges,
        s.effect.viscosity_pressure.viscosity as f32,
        s.effect.viscosity_pressure.pressure as f32,
    );
    std::mem::swap(&mut f.state.velocity, f.scratch_velocity);
    zero_normal_velocity(&mut f.state.velocity, edges);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::stability::max_stable_pressure;

    #[test]
    fn a_uniform_flow_is_unchanged() {
        let dims = [5, 6, 7];
        let src = vec![[0.3f32, -0.2, 0.1]; 210];
        let mut dst = vec![[0.0; 3]; 210];
        viscosity_pressure(&src, &mut dst, Edge::walls(dims), 0.4, 0.2);
        assert!(dst.iter().all(|v| (0..3).all(|a| (v[a] - src[0][a]).abs() < 1e-7)));
    }

    #[test]
    fn pressure_term_matches_grad_div_of_a_quadratic_field() {
        // v = (x·y, 0, 0): ∇·v = y, ∇(∇·v) = (0, 1, 0) exactly for these stencils.
        let dims = [6, 6, 6];
        let mut src = vec![[0.0f32; 3]; 216];
        for z in 0..6 {
            for y in 0..6 {
                for x in 0..6 {
                    src[x + 6 * (y + 6 * z)] = [(x * y) as f32, 0.0, 0.0];
                }
            }
        }
        let mut dst = vec![[0.0; 3]; 216];
        viscosity_pressure(&src, &mut dst, Edge::walls(dims), 0.0, 0.5);
        let c = 2 + 6 * (3 + 6 * 2);
        assert!((dst[c][0] - src[c][0]).abs() < 1e-6);
        assert!((dst[c][1] - 0.5).abs() < 1e-6, "{:?}", dst[c]);
        assert!(dst[c][2].abs() < 1e-6);
    }

    /// The 6×5×7 test field through the operator, checked cell by cell
    /// against `cell` with neighbours past the sides clamped, or wrapped
    /// round them when `periodic` (z is always clamped).
    fn check_against_reference(periodic: bool) {
        use crate::scene::Boundaries;
        let dims = [6, 5, 7];
        let n = 210;
        let src: Vec<[f32; 3]> =
            (0..n).map(|i| [(i % 7) as f32 * 0.3, ((i * 5) % 11) as f32 - 4.0, (i as f32).sin()]).collect();
        let mut dst = vec![[0.0; 3]; n];
        let sides = if periodic { Boundaries::Periodic } else { Boundaries::Walls };
        viscosity_pressure(&src, &mut dst, Edge::of(dims, sides), 0.3, 0.2);
        let clamp = |v: usize, d: isize, n: usize| (v as isize + d).clamp(0, n as isize - 1) as usize;
        let side = |v: usize, d: isize, n: usize| {
            if periodic {
                (v as isize + d).rem_euclid(n as isize) as usize
            } else {
                clamp(v, d, n)
            }
        };
        for (i, got) in dst.iter().enumerate() {
            let (x, y, z) = (i % 6, (i / 6) % 5, i / 30);
            let want = cell(
                &src,
                |dx, dy, dz| side(x, dx, 6) + 6 * (side(y, dy, 5) + 5 * clamp(z, dz, 7)),
                0.3,
                0.2,
            );
            assert_eq!(*got, want, "periodic {periodic}: cell ({x}, {y}, {z})");
        }
    }

    #[test]
    fn interior_and_boundary_paths_agree_with_a_fully_clamped_reference() {
        check_against_reference(false);
    }

    #[test]
    fn at_the_bound_a_random_field_stays_bounded_and_past_it_grows() {
        let dims = [12, 12, 12];
        let n = 1728;
        let mut seed = 12345u64;
        let mut rnd = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((seed >> 40) as f32 / (1u64 << 24) as f32) - 0.5
        };
        let field: Vec<[f32; 3]> = (0..n).map(|_| [rnd(), rnd(), rnd()]).collect();
        let kv = 0.3f32;
        let kp = max_stable_pressure(kv as f64) as f32;
        let run = |kp: f32| {
            let mut a = field.clone();
            let mut b = field.clone();
            for _ in 0..400 {
                viscosity_pressure(&a, &mut b, Edge::walls(dims), kv, kp);
                std::mem::swap(&mut a, &mut b);
            }
            // NaN counts as infinitely large (f32::max would skip it).
            a.iter().flat_map(|v| v.iter()).fold(0.0f32, |m, x| {
                if x.is_finite() {
                    m.max(x.abs())
                } else {
                    f32::INFINITY
                }
            })
        };
        let (at, past) = (run(kp), run(kp * 1.5));
        assert!(at <= 0.5, "bounded at the bound");
        assert!(past > 10.0, "past the bound a mode grows");
    }

    #[test]
    fn periodic_sides_take_their_neighbours_from_the_opposite_side() {
        check_against_reference(true);
    }
}
