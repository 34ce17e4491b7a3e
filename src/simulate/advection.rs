//! Semi-Lagrangian advection (Stam 1999): each cell takes the value found by
//! tracing its velocity one step back, interpolated trilinearly. The
//! back-trace is clamped to the lattice (wrapped round periodic sides:
//! docs/conventions.md, Boundaries) and the interpolated value to the
//! range of the 8 cells it came from, so advection is unconditionally stable
//! and creates no new extrema (no negative water).
//!
//! Velocity is in cells per step. Each field is carried in its own pass
//! along the same (old) velocity: the caller then needs one scratch field per
//! type, not a copy of the whole state, which keeps the simulation's memory
//! under twice its raw state.

use rayon::prelude::*;

use super::state::{zero_normal_velocity, Edge, Fields};

/// A value trilinear interpolation can carry: f32 or a velocity.
pub trait Lanes: Copy + Send + Sync {
    fn lerp(a: Self, b: Self, t: f32) -> Self;
    fn min(a: Self, b: Self) -> Self;
    fn max(a: Self, b: Self) -> Self;
    fn clamp(v: Self, lo: Self, hi: Self) -> Self;
}

// Plain comparisons rather than f32::min/max: they compile to one minss /
// maxss each, where the NaN-aware library versions take four instructions.
// The state is checked finite after every step, so NaN never gets here.
impl Lanes for f32 {
    #[inline(always)]
    fn lerp(a: f32, b: f32, t: f32) -> f32 {
        a + (b - a) * t
    }
    #[inline(always)]
    fn min(a: f32, b: f32) -> f32 {
        if a < b {
            a
        } else {
            b
        }
    }
    #[inline(always)]
    fn max(a: f32, b: f32) -> f32 {
        if a > b {
            a
        } else {
            b
        }
    }
    #[inline(always)]
    fn clamp(v: f32, lo: f32, hi: f32) -> f32 {
        Self::min(Self::max(v, lo), hi)
    }
}

impl Lanes for [f32; 3] {
    #[inline(always)]
    fn lerp(a: Self, b: Self, t: f32) -> Self {
        [f32::lerp(a[0], b[0], t), f32::lerp(a[1], b[1], t), f32::lerp(a[2], b[2], t)]
    }
    #[inline(always)]
    fn min(a: Self, b: Self) -> Self {
        [<f32 as Lanes>::min(a[0], b[0]), <f32 as Lanes>::min(a[1], b[1]), <f32 as Lanes>::min(a[2], b[2])]
    }
    #[inline(always)]
    fn max(a: Self, b: Self) -> Self {
        [<f32 as Lanes>::max(a[0], b[0]), <f32 as Lanes>::max(a[1], b[1]), <f32 as Lanes>::max(a[2], b[2])]
    }
    #[inline(always)]
    fn clamp(v: Self, lo: Self, hi: Self) -> Self {
        [
            <f32 as Lanes>::clamp(v[0], lo[0], hi[0]),
            <f32 as Lanes>::clamp(v[1], lo[1], hi[1]),
            <f32 as Lanes>::clamp(v[2], lo[2], hi[2]),
        ]
    }
}

/// Carries `field` along `velocity` into `out` (`field` may be the velocity
/// itself); back-traces leaving the lattice are clamped to it, or wrap
/// round a periodic axis.
pub fn advect<T: Lanes>(velocity: &[[f32; 3]], field: &[T], out: &mut [T], edges: [Edge; 3]) {
    let [nx, ny, _] = edges.map(|e| e.n);
    let slab = nx * ny;
    let lattice = Lattice::new(edges);
    out.par_chunks_mut(slab).enumerate().for_each(|(z, out)| {
        for y in 0..ny {
            let row = nx * y;
            let v_row = &velocity[row + slab * z..row + slab * z + nx];
            let mut xf = 0.0f32;
            for (o, v) in out[row..row + nx].iter_mut().zip(v_row) {
                let p = [xf - v[0], y as f32 - v[1], z as f32 - v[2]];
                *o = lattice.stencil(p).sample(field);
                xf += 1.0;
            }
        }
    });
}

/// Per-axis constants of a lattice's trilinear lookups, computed once.
pub struct Lattice {
    /// The last cell's coordinate.
    max: [f32; 3],
    /// The largest lower corner: one below the last cell (0 on an axis of
    /// one cell).
    lo_max: [i32; 3],
    stride: [usize; 3],
    /// Index step to the upper corner (0 on an axis of one cell).
    step: [usize; 3],
    edges: [Edge; 3],
}

impl Lattice {
    pub fn new(edges: [Edge; 3]) -> Lattice {
        let dims = edges.map(|e| e.n);
        let stride = [1, dims[0], dims[0] * dims[1]];
        Lattice {
            max: dims.map(|n| (n - 1) as f32),
            lo_max: dims.map(|n| n.saturating_sub(2) as i32),
            stride,
            step: std::array::from_fn(|a| if dims[a] > 1 { stride[a] } else { 0 }),
            edges,
        }
    }

    /// The lookup at `p` (cell coordinates), clamped to the lattice or
    /// wrapped round a periodic axis; a non-finite coordinate lands on the
    /// first cell.
    #[inline(always)]
    pub fn stencil(&self, p: [f32; 3]) -> Stencil {
        let (mut base, mut t, mut step) = (0, [0f32; 3], self.step);
        for a in 0..3 {
            if self.edges[a].wraps() {
                let (lo, w) = self.edges[a].wrapped(p[a]);
                t[a] = w;
                base += lo * self.stride[a];
                // From the last cell the upper corner is the first: a step
                // back (in wrapping arithmetic; 0 on an axis of one cell).
                if lo + 1 == self.edges[a].n {
                    step[a] = 0usize.wrapping_sub(lo * self.stride[a]);
                }
                continue;
            }
            // max(NaN, 0) is 0: NaN and -inf land on 0, +inf on the last cell.
            let q = p[a].max(0.0).min(self.max[a]);
            // SAFETY: q is finite and in [0, max], so it fits an i32.
            let lo = unsafe { q.to_int_unchecked::<i32>() }.min(self.lo_max[a]);
            // The upper corner is always lo + 1 (t = 1 on the far face).
            t[a] = q - lo as f32;
            base += lo as usize * self.stride[a];
        }
        Stencil { base, step, t }
    }
}

/// The 8 cells and weights of a trilinear lookup: the lower corner's index,
/// the index steps to the upper corner (wrapping arithmetic: a step may
/// lead back round a periodic axis) and the weights.
pub struct Stencil {
    base: usize,
    step: [usize; 3],
    t: [f32; 3],
}

impl Stencil {
    /// Trilinear interpolation, clamped to the corners' range (no new
    /// extrema: no negative water).
    #[inline(always)]
    pub fn sample<T: Lanes>(&self, f: &[T]) -> T {
        let [sx, sy, sz] = self.step;
        let [tx, ty, tz] = self.t;
        let b = self.base;
        let at = |s: usize| f[b.wrapping_add(s)];
        let c = [
            f[b],
            at(sx),
            at(sy),
            at(sx.wrapping_add(sy)),
            at(sz),
            at(sx.wrapping_add(sz)),
            at(sy.wrapping_add(sz)),
            at(sx.wrapping_add(sy).wrapping_add(sz)),
        ];
        let x00 = T::lerp(c[0], c[1], tx);
        let x10 = T::lerp(c[2], c[3], tx);
        let x01 = T::lerp(c[4], c[5], tx);
        let x11 = T::lerp(c[6], c[7], tx);
        let v = T::lerp(T::lerp(x00, x10, ty), T::lerp(x01, x11, ty), tz);
        let lo = c.iter().fold(c[0], |m, &x| T::min(m, x));
        let hi = c.iter().fold(c[0], |m, &x| T::max(m, x));
        T::clamp(v, lo, hi)
    }
}

/// The `advection` effect's step (registered in [`super::effects`]).
pub fn step(f: &mut Fields) {
    let edges = f.edges();
    let (st, dims) = (&mut *f.state, f.dims);
    let before = st.total_water(dims);
    // Scalars first, all along the old velocity; the velocity itself last.
    for field in [&mut st.vapor, &mut st.water, &mut st.theta] {
        advect(&st.velocity, field, f.scratch_scalar, edges);
        std::mem::swap(field, f.scratch_scalar);
    }
    advect(&st.velocity, &st.velocity, f.scratch_velocity, edges);
    std::mem::swap(&mut st.velocity, f.scratch_velocity);
    zero_normal_velocity(&mut st.velocity, edges);
    // Only advection's own error is corrected: the water budget test checks
    // that everything else conserves.
    st.restore_water(before, dims);
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(vel: &[[f32; 3]], field: &[f32], dims: [usize; 3]) -> Vec<f32> {
        let mut out = vec![0.0; field.len()];
        advect(vel, field, &mut out, Edge::walls(dims));
        out
    }

    #[test]
    fn a_constant_field_stays_constant() {
        let dims = [7, 5, 6];
        let n = 210;
        let vel: Vec<[f32; 3]> =
            (0..n).map(|i| [(i % 3) as f32 * 0.7, -1.3, (i % 5) as f32 * 0.4 - 1.0]).collect();
        let out = run(&vel, &vec![2.5; n], dims);
        assert!(out.iter().all(|v| *v == 2.5));
    }

    #[test]
    fn a_blob_moves_by_v_dt() {
        let dims = [20, 12, 12];
        let n = 20 * 144;
        let at = |x: usize, y: usize, z: usize| x + 20 * (y + 12 * z);
        let mut blob = vec![0.0f32; n];
        blob[at(5, 6, 6)] = 1.0;
        blob[at(6, 6, 6)] = 0.5;
        // Whole-cell velocity: the blob moves exactly, by 3 cells along x per step.
        let vel = vec![[3.0, 0.0, 0.0]; n];
        let out = run(&vel, &blob, dims);
        assert_eq!(out[at(8, 6, 6)], 1.0);
        assert_eq!(out[at(9, 6, 6)], 0.5);
        assert_eq!(out.iter().sum::<f32>(), 1.5);
        // Half a cell: the centre of mass moves by 0.5.
        let vel = vec![[0.0, 0.0, 0.5]; n];
        let out = run(&vel, &blob, dims);
        let com = |f: &[f32]| {
            let total: f32 = f.iter().sum();
            (0..n).map(|i| f[i] * (i / 240) as f32).sum::<f32>() / total
        };
        assert!((com(&out) - (com(&blob) + 0.5)).abs() < 1e-5);
    }

    #[test]
    fn the_back_trace_is_clamped_to_the_lattice() {
        let dims = [4, 4, 4];
        let field: Vec<f32> = (0..64).map(|i| (i % 4) as f32).collect();
        let vel = vec![[100.0, f32::NAN, -1e30]; 64];
        let out = run(&vel, &field, dims);
        assert!(out.iter().all(|v| *v == 0.0), "traces land on x = 0");
    }

    /// Naive reference: clamp the back-traced point, floor it, interpolate
    /// with min(lo + 1, n − 1) as the upper corner.
    fn naive(vel: &[[f32; 3]], field: &[f32], dims: [usize; 3]) -> Vec<f32> {
        let [nx, ny, nz] = dims;
        let at = |x: usize, y: usize, z: usize| field[x + nx * (y + ny * z)];
        let mut out = vec![0.0; field.len()];
        for z in 0..nz {
            for y in 0..ny {
                for x in 0..nx {
                    let n = x + nx * (y + ny * z);
                    let p = [x as f32 - vel[n][0], y as f32 - vel[n][1], z as f32 - vel[n][2]];
                    let mut lo = [0; 3];
                    let mut hi = [0; 3];
                    let mut t = [0.0f32; 3];
                    for a in 0..3 {
                        let q = p[a].clamp(0.0, (dims[a] - 1) as f32);
                        lo[a] = q.floor() as usize;
                        hi[a] = (lo[a] + 1).min(dims[a] - 1);
                        t[a] = q - lo[a] as f32;
                    }
                    let mut v = 0.0;
                    let (mut min, mut max) = (f32::INFINITY, f32::NEG_INFINITY);
                    for c in 0..8 {
                        let pick =
                            |a: usize| if c >> a & 1 == 1 { (hi[a], t[a]) } else { (lo[a], 1.0 - t[a]) };
                        let ((i, wx), (j, wy), (k, wz)) = (pick(0), pick(1), pick(2));
                        let f = at(i, j, k);
                        v += wx * wy * wz * f;
                        min = min.min(f);
                        max = max.max(f);
                    }
                    out[n] = v.clamp(min, max);
                }
            }
        }
        out
    }

    #[test]
    fn matches_the_naive_interpolation_on_odd_and_degenerate_lattices() {
        for dims in [[1, 1, 7], [13, 1, 1], [5, 7, 11], [2, 3, 1], [1, 1, 1]] {
            let n: usize = dims.iter().product();
            // Pseudo-random velocities up to ±4 cells, some landing outside.
            let r = |i: usize, s: usize| ((i * 2654435761 + s * 40503) % 1000) as f32 / 125.0 - 4.0;
            let vel: Vec<[f32; 3]> = (0..n).map(|i| [r(i, 1), r(i, 2), r(i, 3)]).collect();
            let field: Vec<f32> = (0..n).map(|i| ((i * 37) % 11) as f32).collect();
            let got = run(&vel, &field, dims);
            let want = naive(&vel, &field, dims);
            for (i, (a, b)) in got.iter().zip(&want).enumerate() {
                assert!((a - b).abs() <= 1e-5 * b.abs().max(1.0), "{dims:?} cell {i}: {a} vs {b}");
            }
        }
    }

    /// Reference for periodic sides: the corners wrap round x and y, z is clamped.
    fn naive_periodic(vel: &[[f32; 3]], field: &[f32], dims: [usize; 3]) -> Vec<f32> {
        let [nx, ny, nz] = dims;
        let mut out = vec![0.0; field.len()];
        for n in 0..field.len() {
            let c = [n % nx, (n / nx) % ny, n / (nx * ny)];
            let (mut lo, mut hi, mut t) = ([0; 3], [0; 3], [0.0f32; 3]);
            for a in 0..3 {
                let p = c[a] as f32 - vel[n][a];
                let len = dims[a];
                if a < 2 {
                    let q = p.rem_euclid(len as f32);
                    let q = if q >= len as f32 { 0.0 } else { q };
                    lo[a] = q.floor() as usize;
                    hi[a] = (lo[a] + 1) % len;
                    t[a] = q - lo[a] as f32;
                } else {
                    let q = p.clamp(0.0, (len - 1) as f32);
                    lo[a] = q.floor() as usize;
                    hi[a] = (lo[a] + 1).min(len - 1);
                    t[a] = q - lo[a] as f32;
                }
            }
            let (mut v, mut min, mut max) = (0.0, f32::INFINITY, f32::NEG_INFINITY);
            for corner in 0..8 {
                let pick = |a: usize| if corner >> a & 1 == 1 { (hi[a], t[a]) } else { (lo[a], 1.0 - t[a]) };
                let ((i, wx), (j, wy), (k, wz)) = (pick(0), pick(1), pick(2));
                let f = field[i + nx * (j + ny * k)];
                v += wx * wy * wz * f;
                min = min.min(f);
                max = max.max(f);
            }
            let _ = nz;
            out[n] = v.clamp(min, max);
        }
        out
    }

    #[test]
    fn periodic_sides_wrap_the_back_trace() {
        use crate::scene::Boundaries;
        for dims in [[6, 5, 4], [1, 7, 3], [9, 1, 1], [2, 2, 5]] {
            let n: usize = dims.iter().product();
            let r = |i: usize, s: usize| ((i * 2654435761 + s * 40503) % 1000) as f32 / 100.0 - 5.0;
            let vel: Vec<[f32; 3]> = (0..n).map(|i| [r(i, 1), r(i, 2), r(i, 3)]).collect();
            let field: Vec<f32> = (0..n).map(|i| ((i * 37) % 11) as f32).collect();
            let mut got = vec![0.0; n];
            advect(&vel, &field, &mut got, Edge::of(dims, Boundaries::Periodic));
            let want = naive_periodic(&vel, &field, dims);
            for (i, (a, b)) in got.iter().zip(&want).enumerate() {
                assert!((a - b).abs() <= 1e-4 * b.abs().max(1.0), "{dims:?} cell {i}: {a} vs {b}");
            }
        }
        // A blob leaving through +x comes back in at x = 0, whole.
        let dims = [6, 4, 3];
        let mut blob = vec![0.0f32; 72];
        blob[5 + 6 * (1 + 4)] = 1.0;
        let mut out = vec![0.0; 72];
        advect(&vec![[1.0, 0.0, 0.0]; 72], &blob, &mut out, Edge::of(dims, Boundaries::Periodic));
        assert_eq!(out[6 * (1 + 4)], 1.0);
        assert_eq!(out.iter().sum::<f32>(), 1.0);
        // Non-finite traces land on the first cell.
        advect(
            &vec![[f32::NAN, f32::INFINITY, 0.0]; 72],
            &blob,
            &mut out,
            Edge::of(dims, Boundaries::Periodic),
        );
        assert!(out.iter().all(|v| v.is_finite()));
    }
}
