//! Advection: every field carried along the velocity, by one of two
//! schemes (`simulation.advection_scheme`; docs/conventions.md, Advection).
//!
//! - **Semi-Lagrangian** (Stam 1999, the paper's and the default): each cell
//!   takes the value found by tracing its velocity one step back,
//!   interpolated trilinearly. The back-trace is clamped to the lattice
//!   (wrapped round periodic sides: docs/conventions.md, Boundaries) and
//!   the interpolated value to the range of the 8 cells it came from, so
//!   advection is unconditionally stable and creates no new extrema (no
//!   negative water).
//! - **MacCormack** (Selle et al. 2008): φ̂ = A(φ) is that step, φ̃ = A⁻¹(φ̂)
//!   carries φ̂ back again (the same step along −v), and half the error
//!   φ − φ̃ that the round trip shows is taken back: φ̂ + (φ − φ̃)/2. That is
//!   second order in space, and its numerical diffusion is a small fraction
//!   of one semi-Lagrangian step's (the tests measure both). The result is
//!   clamped to the 8 source values of the forward step, the same limiter as
//!   above, so it keeps the no-new-extrema property and stays stable. Its
//!   back-trace is the midpoint rule, x − v(x − v(x)/2), for both the forward
//!   and the backward step: with the one-step (Euler) trace the two are not
//!   each other's inverse where the flow curves, and the trajectory's own
//!   first-order error would spoil the second-order correction.
//!   Semi-Lagrangian keeps the one-step trace, so the paper's scheme and the
//!   default scene stay what they were.
//!
//! Velocity is in cells per step. Every field is carried along the same
//! (old) velocity. Semi-Lagrangian carries the scalars in one pass and the
//! velocity in another, with one scratch field per type. MacCormack carries
//! the whole state in one pass each way, each cell's stencils worked out
//! once for all six lanes; its copy of the state and φ̂ are
//! [`MACCORMACK_BYTES_PER_CELL`] more, allocated only when it runs
//! (docs/conventions.md, Advection).
//!
//! Every position goes through [`Lattice::stencil`], the one place that
//! decides what lies outside the lattice (clamped to the walls).

use rayon::prelude::*;

use super::state::{workspace, zero_normal_velocity, Edge, Fields, State};
use crate::scene::{AdvectionScheme, AdvectionTrace as Trace};

/// The extra scratch MacCormack needs: a copy of the whole state and its
/// φ̂, six lanes each (24 B per cell each).
pub const MACCORMACK_BYTES_PER_CELL: usize = 48;

/// MacCormack's scratch (the effect's work space), a cell per cell.
pub struct MacCormackScratch {
    /// φ̂ of the whole state.
    pub hat: Vec<Six>,
    /// The state before the step.
    pub state: Vec<Six>,
}

impl MacCormackScratch {
    pub fn new(cells: usize) -> MacCormackScratch {
        MacCormackScratch { hat: vec![Six::default(); cells], state: vec![Six::default(); cells] }
    }
}

/// One cell's velocity and its three scalars side by side, so that one
/// stencil's eight loads fetch all six lanes.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[repr(C)]
pub struct Six(pub [f32; 6]);

impl Six {
    #[inline(always)]
    pub fn join(a: [f32; 3], b: [f32; 3]) -> Six {
        Six([a[0], a[1], a[2], b[0], b[1], b[2]])
    }
    #[inline(always)]
    pub fn split(self) -> [[f32; 3]; 2] {
        let s = self.0;
        [[s[0], s[1], s[2]], [s[3], s[4], s[5]]]
    }
    #[inline(always)]
    fn lanes(a: Six, b: Six, op: impl Fn(f32, f32) -> f32) -> Six {
        Six(std::array::from_fn(|i| op(a.0[i], b.0[i])))
    }
}

/// A field a back-trace can read the velocity from: the velocity itself, or
/// the whole state side by side (its first three lanes).
pub trait Velocities: Sync {
    fn velocity_at(&self, s: &Stencil) -> [f32; 3];
}

impl Velocities for [[f32; 3]] {
    #[inline(always)]
    fn velocity_at(&self, s: &Stencil) -> [f32; 3] {
        s.sample(self)
    }
}

impl Velocities for [Six] {
    #[inline(always)]
    fn velocity_at(&self, s: &Stencil) -> [f32; 3] {
        #[cfg(target_arch = "x86_64")]
        return sse::sample_six_velocity(s, self);
        #[cfg(not(target_arch = "x86_64"))]
        return s.sample(self).split()[0];
    }
}

/// The velocity and the three scalars side by side, into `out`.
fn join_state(velocity: &[[f32; 3]], [a, b, c]: [&mut [f32]; 3], out: &mut [Six]) {
    out.par_chunks_mut(4096).enumerate().for_each(|(k, out)| {
        let from = 4096 * k;
        for (i, o) in out.iter_mut().enumerate() {
            let n = from + i;
            *o = Six::join(velocity[n], [a[n], b[n], c[n]]);
        }
    });
}

/// A value trilinear interpolation can carry: f32 or a velocity.
pub trait Lanes: Copy + Send + Sync {
    fn lerp(a: Self, b: Self, t: f32) -> Self;
    fn min(a: Self, b: Self) -> Self;
    fn max(a: Self, b: Self) -> Self;
    fn clamp(v: Self, lo: Self, hi: Self) -> Self;
    /// MacCormack's correction φ̂ + (φ − φ̃)/2.
    fn correct(hat: Self, phi: Self, tilde: Self) -> Self;
    /// [`Stencil::sample`]; a type may do it with vector instructions, lane
    /// by lane in the same order, so the result is the same bit for bit.
    #[inline(always)]
    fn sample(s: &Stencil, f: &[Self]) -> Self {
        s.sample_lanes(f)
    }
    /// The range of [`Stencil::corners`] (the limiter), as [`Self::sample`].
    #[inline(always)]
    fn corner_range(s: &Stencil, f: &[Self]) -> (Self, Self) {
        Stencil::range(&s.corners(f))
    }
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
    #[inline(always)]
    fn correct(hat: f32, phi: f32, tilde: f32) -> f32 {
        hat + 0.5 * (phi - tilde)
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
    #[inline(always)]
    fn correct(hat: Self, phi: Self, tilde: Self) -> Self {
        std::array::from_fn(|a| f32::correct(hat[a], phi[a], tilde[a]))
    }
    // Three lanes in one SSE register (x86_64 always has SSE2): the 8
    // corners' lerps, minima and maxima are then one instruction each
    // instead of three. The compiler does not find this by itself.
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    fn sample(s: &Stencil, f: &[Self]) -> Self {
        sse::sample(s, f)
    }
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    fn corner_range(s: &Stencil, f: &[Self]) -> (Self, Self) {
        sse::corner_range(s, f)
    }
}

impl Lanes for Six {
    #[inline(always)]
    fn lerp(a: Self, b: Self, t: f32) -> Self {
        Six::lanes(a, b, |a, b| f32::lerp(a, b, t))
    }
    #[inline(always)]
    fn min(a: Self, b: Self) -> Self {
        Six::lanes(a, b, <f32 as Lanes>::min)
    }
    #[inline(always)]
    fn max(a: Self, b: Self) -> Self {
        Six::lanes(a, b, <f32 as Lanes>::max)
    }
    #[inline(always)]
    fn clamp(v: Self, lo: Self, hi: Self) -> Self {
        Six(std::array::from_fn(|i| <f32 as Lanes>::clamp(v.0[i], lo.0[i], hi.0[i])))
    }
    #[inline(always)]
    fn correct(hat: Self, phi: Self, tilde: Self) -> Self {
        Six(std::array::from_fn(|i| f32::correct(hat.0[i], phi.0[i], tilde.0[i])))
    }
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    fn sample(s: &Stencil, f: &[Self]) -> Self {
        sse::sample_six(s, f)
    }
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    fn corner_range(s: &Stencil, f: &[Self]) -> (Self, Self) {
        sse::corner_range_six(s, f)
    }
}

/// Three-lane trilinear lookups with SSE: each operation is the scalar
/// code's (a + (b − a)·t, `a < b ? a : b`, ...), in the same order, on all
/// lanes at once; minps/maxps pick their operands exactly as the scalar
/// comparisons do, so the results are bit-identical to the scalar path.
#[cfg(target_arch = "x86_64")]
mod sse {
    use super::Stencil;
    use std::arch::x86_64::*;

    /// `[a, b, c, 0]` from one cell, without reading past it (the last
    /// cell of a field may end its allocation).
    #[inline(always)]
    fn load(c: &[f32; 3]) -> __m128 {
        let p = c.as_ptr();
        // SAFETY: p points at three f32; the loads read the first two and
        // the third.
        unsafe {
            let lo = _mm_castpd_ps(_mm_load_sd(p as *const f64));
            let hi = _mm_load_ss(p.add(2));
            _mm_movelh_ps(lo, hi)
        }
    }

    #[inline(always)]
    fn store(v: __m128) -> [f32; 3] {
        let mut o = [0f32; 4];
        // SAFETY: o holds four f32.
        unsafe { _mm_storeu_ps(o.as_mut_ptr(), v) };
        [o[0], o[1], o[2]]
    }

    #[inline(always)]
    fn corners(s: &Stencil, f: &[[f32; 3]]) -> [__m128; 8] {
        s.corner_indices().map(|i| load(&f[i]))
    }

    #[inline(always)]
    fn range(c: &[__m128; 8]) -> (__m128, __m128) {
        // SAFETY: SSE is part of x86_64.
        unsafe {
            let (mut lo, mut hi) = (c[0], c[0]);
            for &x in c {
                lo = _mm_min_ps(lo, x);
                hi = _mm_max_ps(hi, x);
            }
            (lo, hi)
        }
    }

    /// The clamped trilinear value from the 8 corners.
    #[inline(always)]
    fn interpolate(c: &[__m128; 8], t: [f32; 3]) -> __m128 {
        // SAFETY: SSE is part of x86_64.
        unsafe {
            let lerp = |a: __m128, b: __m128, t: __m128| _mm_add_ps(a, _mm_mul_ps(_mm_sub_ps(b, a), t));
            let [tx, ty, tz] = t.map(|t| _mm_set1_ps(t));
            let x00 = lerp(c[0], c[1], tx);
            let x10 = lerp(c[2], c[3], tx);
            let x01 = lerp(c[4], c[5], tx);
            let x11 = lerp(c[6], c[7], tx);
            let v = lerp(lerp(x00, x10, ty), lerp(x01, x11, ty), tz);
            let (lo, hi) = range(c);
            _mm_min_ps(_mm_max_ps(v, lo), hi)
        }
    }

    #[inline(always)]
    pub fn sample(s: &Stencil, f: &[[f32; 3]]) -> [f32; 3] {
        store(interpolate(&corners(s, f), s.t))
    }

    /// The corners of lanes `from..from + 4` of a six-lane field.
    #[inline(always)]
    fn corners_six(s: &Stencil, f: &[super::Six], from: usize) -> [__m128; 8] {
        // SAFETY: each load reads four of the six f32 of one cell (from ≤ 2).
        s.corner_indices().map(|i| unsafe { _mm_loadu_ps(f[i].0.as_ptr().add(from)) })
    }

    /// Six lanes from two overlapping four-lane halves (lanes 0–3 and 2–5):
    /// the lanes both hold are worked out twice by the same arithmetic, so
    /// either copy is the right value.
    #[inline(always)]
    fn six(lo: __m128, hi: __m128) -> super::Six {
        let mut o = [0f32; 6];
        // SAFETY: o holds six f32; the stores write lanes 0–3 and 2–5.
        unsafe {
            _mm_storeu_ps(o.as_mut_ptr(), lo);
            _mm_storeu_ps(o.as_mut_ptr().add(2), hi);
        }
        super::Six(o)
    }

    #[inline(always)]
    pub fn sample_six(s: &Stencil, f: &[super::Six]) -> super::Six {
        six(interpolate(&corners_six(s, f, 0), s.t), interpolate(&corners_six(s, f, 2), s.t))
    }

    /// The first three lanes (the velocity) of [`sample_six`]: lane 3 of
    /// the half is a scalar's, computed and thrown away.
    #[inline(always)]
    pub fn sample_six_velocity(s: &Stencil, f: &[super::Six]) -> [f32; 3] {
        store(interpolate(&corners_six(s, f, 0), s.t))
    }

    #[inline(always)]
    pub fn corner_range_six(s: &Stencil, f: &[super::Six]) -> (super::Six, super::Six) {
        let (lo0, hi0) = range(&corners_six(s, f, 0));
        let (lo2, hi2) = range(&corners_six(s, f, 2));
        (six(lo0, lo2), six(hi0, hi2))
    }

    #[inline(always)]
    pub fn corner_range(s: &Stencil, f: &[[f32; 3]]) -> ([f32; 3], [f32; 3]) {
        let (lo, hi) = range(&corners(s, f));
        (store(lo), store(hi))
    }
}

/// MacCormack's passes with the six lanes in one 8-lane AVX register (two
/// lanes unused): each operation is [`sse`]'s, lane for lane, so the bits
/// are the same (a test compares them); only the instruction count halves.
/// x86_64 CPUs without AVX, and other architectures, run the SSE or
/// portable code ([`available`]). `unsafe` only for the masked loads and
/// the stores, and for calling AVX code where AVX was detected.
mod avx {
    /// Whether this CPU runs AVX code (cached by the standard library).
    pub fn available() -> bool {
        #[cfg(target_arch = "x86_64")]
        return std::is_x86_feature_detected!("avx");
        #[cfg(not(target_arch = "x86_64"))]
        return false;
    }

    #[cfg(target_arch = "x86_64")]
    pub use imp::*;

    #[cfg(target_arch = "x86_64")]
    mod imp {
        use super::super::{Lattice, Six, Stencil, Trace};
        use std::arch::x86_64::*;

        /// The six lanes of a cell, lanes 6 and 7 zero: a masked load reads
        /// nothing past the cell (the last cell may end its allocation).
        #[target_feature(enable = "avx")]
        #[inline]
        fn load(c: &Six) -> __m256 {
            let mask = _mm256_setr_epi32(-1, -1, -1, -1, -1, -1, 0, 0);
            // SAFETY: the mask reads the cell's six f32 only.
            unsafe { _mm256_maskload_ps(c.0.as_ptr(), mask) }
        }

        #[target_feature(enable = "avx")]
        #[inline]
        fn store(v: __m256) -> Six {
            let mut o = [0f32; 8];
            // SAFETY: o holds eight f32.
            unsafe { _mm256_storeu_ps(o.as_mut_ptr(), v) };
            Six([o[0], o[1], o[2], o[3], o[4], o[5]])
        }

        #[target_feature(enable = "avx")]
        #[inline]
        fn corners(s: &Stencil, f: &[Six]) -> [__m256; 8] {
            s.corner_indices().map(|i| load(&f[i]))
        }

        /// As `sse::range`.
        #[target_feature(enable = "avx")]
        #[inline]
        fn range(c: &[__m256; 8]) -> (__m256, __m256) {
            let (mut lo, mut hi) = (c[0], c[0]);
            for &x in c {
                lo = _mm256_min_ps(lo, x);
                hi = _mm256_max_ps(hi, x);
            }
            (lo, hi)
        }

        /// As `sse::interpolate`.
        #[target_feature(enable = "avx")]
        #[inline]
        fn sample(s: &Stencil, f: &[Six]) -> __m256 {
            let c = corners(s, f);
            let lerp =
                |a: __m256, b: __m256, t: __m256| _mm256_add_ps(a, _mm256_mul_ps(_mm256_sub_ps(b, a), t));
            let [tx, ty, tz] = s.t.map(|t| _mm256_set1_ps(t));
            let x00 = lerp(c[0], c[1], tx);
            let x10 = lerp(c[2], c[3], tx);
            let x01 = lerp(c[4], c[5], tx);
            let x11 = lerp(c[6], c[7], tx);
            let v = lerp(lerp(x00, x10, ty), lerp(x01, x11, ty), tz);
            let (lo, hi) = range(&c);
            _mm256_min_ps(_mm256_max_ps(v, lo), hi)
        }

        /// [`super::super::forward_slab`] in AVX.
        #[target_feature(enable = "avx")]
        pub fn forward_slab(
            lattice: &Lattice,
            old: &[Six],
            dims: [usize; 3],
            z: usize,
            trace: Trace,
            hat: &mut [Six],
            points: &mut [[f32; 3]],
        ) {
            super::super::forward_slab(lattice, old, dims, z, trace, hat, points, |s, f| store(sample(s, f)));
        }

        /// [`super::super::backward_slab`] in AVX: φ̂ + (φ − φ̃)/2 (as
        /// `f32::correct`) clamped to the forward corners' range (as
        /// `Six::clamp`: max, then min).
        #[target_feature(enable = "avx")]
        #[allow(clippy::too_many_arguments)]
        pub fn backward_slab(
            lattice: &Lattice,
            old: &[Six],
            hat: &[Six],
            dims: [usize; 3],
            z: usize,
            trace: Trace,
            out: (&mut [[f32; 3]], [&mut [f32]; 3]),
        ) {
            super::super::backward_slab(lattice, old, dims, z, trace, hat, out, |tilde, forward, n| {
                let tilde = sample(tilde, hat);
                let (lo, hi) = range(&corners(forward, old));
                let half = _mm256_set1_ps(0.5);
                let v =
                    _mm256_add_ps(load(&hat[n]), _mm256_mul_ps(half, _mm256_sub_ps(load(&old[n]), tilde)));
                store(_mm256_min_ps(_mm256_max_ps(v, lo), hi))
            });
        }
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

/// Runs `cell(n, x)` for every cell n at lattice position x, slabs in
/// parallel, into `out[n]`.
#[inline(always)]
fn per_cell<T: Send>(out: &mut [T], dims: [usize; 3], cell: impl Fn(usize, [f32; 3]) -> T + Sync) {
    let [nx, ny, _] = dims;
    let slab = nx * ny;
    out.par_chunks_mut(slab).enumerate().for_each(|(z, out)| {
        for y in 0..ny {
            let row = nx * y;
            let mut xf = 0.0f32;
            for (x, o) in out[row..row + nx].iter_mut().enumerate() {
                *o = cell(slab * z + row + x, [xf, y as f32, z as f32]);
                xf += 1.0;
            }
        }
    });
}

/// One semi-Lagrangian step with the given back-trace (`sign` 1: along the
/// velocity; −1: against it, the step A⁻¹ of MacCormack).
pub fn advect_traced<T: Lanes>(
    velocity: &[[f32; 3]],
    field: &[T],
    out: &mut [T],
    edges: [Edge; 3],
    trace: Trace,
    sign: f32,
) {
    let lattice = Lattice::new(edges);
    per_cell(out, edges.map(|e| e.n), |n, x| {
        lattice.stencil(lattice.departure(velocity, x, velocity[n], trace, sign)).sample(field)
    });
}

/// MacCormack advection of `field` into `out`; `hat` is scratch (φ̂).
pub fn maccormack<T: Lanes>(
    velocity: &[[f32; 3]],
    field: &[T],
    hat: &mut [T],
    out: &mut [T],
    edges: [Edge; 3],
    trace: Trace,
) {
    advect_traced(velocity, field, hat, edges, trace, 1.0);
    let hat = &*hat;
    let lattice = Lattice::new(edges);
    per_cell(out, edges.map(|e| e.n), |n, x| corrected(&lattice, velocity, field, hat, n, x, trace));
}

/// MacCormack's result at cell n (position x), given φ̂ = `hat` everywhere.
#[inline(always)]
fn corrected<T: Lanes>(
    lattice: &Lattice,
    velocity: &[[f32; 3]],
    field: &[T],
    hat: &[T],
    n: usize,
    x: [f32; 3],
    trace: Trace,
) -> T {
    let v = velocity[n];
    // φ̃ at x: φ̂ carried back along −v (the same clamped step).
    let tilde = lattice.stencil(lattice.departure(velocity, x, v, trace, -1.0)).sample(hat);
    // The forward step's sources again (the same arithmetic as for φ̂):
    // their range is the limiter.
    let (lo, hi) = T::corner_range(&lattice.stencil(lattice.departure(velocity, x, v, trace, 1.0)), field);
    T::clamp(T::correct(hat[n], field[n], tilde), lo, hi)
}

/// [`per_cell`] for a cell function giving three scalars, written to three
/// separate fields: the scalars are traced together (one back-trace per
/// cell for all three) but live in the state as fields of their own.
#[inline(always)]
fn per_cell_split(
    outs: [&mut [f32]; 3],
    dims: [usize; 3],
    cell: impl Fn(usize, [f32; 3]) -> [f32; 3] + Sync,
) {
    let [nx, ny, _] = dims;
    let slab = nx * ny;
    let [a, b, c] = outs;
    a.par_chunks_mut(slab).zip(b.par_chunks_mut(slab)).zip(c.par_chunks_mut(slab)).enumerate().for_each(
        |(z, ((a, b), c))| {
            for y in 0..ny {
                let row = nx * y;
                let mut xf = 0.0f32;
                for i in row..row + nx {
                    let v = cell(slab * z + i, [xf, y as f32, z as f32]);
                    a[i] = v[0];
                    b[i] = v[1];
                    c[i] = v[2];
                    xf += 1.0;
                }
            }
        },
    );
}

/// Calls `cell(i, x)` for every cell of slab `z` in order: i from the
/// slab's start, x its lattice position.
#[inline(always)]
fn for_each_cell(dims: [usize; 3], z: usize, mut cell: impl FnMut(usize, [f32; 3])) {
    let [nx, ny, _] = dims;
    for y in 0..ny {
        let mut xf = 0.0f32;
        for i in nx * y..nx * (y + 1) {
            cell(i, [xf, y as f32, z as f32]);
            xf += 1.0;
        }
    }
}

/// Three scalar fields side by side in one (`[a, b, c]` per cell), so one
/// stencil's 8 loads fetch all three.
fn interleave(a: &[f32], b: &[f32], c: &[f32], out: &mut [[f32; 3]]) {
    out.par_chunks_mut(4096).enumerate().for_each(|(k, out)| {
        let from = 4096 * k;
        for (i, o) in out.iter_mut().enumerate() {
            *o = [a[from + i], b[from + i], c[from + i]];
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

    /// Where the air at `x` (velocity `v` there) was one step ago
    /// (`sign` 1) or will be one step ahead (`sign` −1), unclamped.
    #[inline(always)]
    pub fn departure<V: Velocities + ?Sized>(
        &self,
        velocity: &V,
        x: [f32; 3],
        v: [f32; 3],
        trace: Trace,
        sign: f32,
    ) -> [f32; 3] {
        let back = |v: [f32; 3]| std::array::from_fn(|a| x[a] - sign * v[a]);
        match trace {
            Trace::Euler => back(v),
            Trace::Midpoint => back(velocity.velocity_at(&self.stencil(back(v.map(|c| 0.5 * c))))),
        }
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
        T::sample(self, f)
    }

    /// [`Self::sample`] lane by lane.
    #[inline(always)]
    fn sample_lanes<T: Lanes>(&self, f: &[T]) -> T {
        let c = self.corners(f);
        let [tx, ty, tz] = self.t;
        let x00 = T::lerp(c[0], c[1], tx);
        let x10 = T::lerp(c[2], c[3], tx);
        let x01 = T::lerp(c[4], c[5], tx);
        let x11 = T::lerp(c[6], c[7], tx);
        let v = T::lerp(T::lerp(x00, x10, ty), T::lerp(x01, x11, ty), tz);
        let (lo, hi) = Self::range(&c);
        T::clamp(v, lo, hi)
    }

    /// The 8 source values, x fastest.
    #[inline(always)]
    pub fn corners<T: Lanes>(&self, f: &[T]) -> [T; 8] {
        self.corner_indices().map(|i| f[i])
    }

    /// The 8 source cells, x fastest.
    #[inline(always)]
    fn corner_indices(&self) -> [usize; 8] {
        let [sx, sy, sz] = self.step;
        let b = self.base;
        let at = |s: usize| b.wrapping_add(s);
        [
            b,
            at(sx),
            at(sy),
            at(sx.wrapping_add(sy)),
            at(sz),
            at(sx.wrapping_add(sz)),
            at(sy.wrapping_add(sz)),
            at(sx.wrapping_add(sy).wrapping_add(sz)),
        ]
    }

    /// The smallest and largest of the corners (per lane).
    #[inline(always)]
    pub fn range<T: Lanes>(c: &[T; 8]) -> (T, T) {
        let lo = c.iter().fold(c[0], |m, &x| T::min(m, x));
        let hi = c.iter().fold(c[0], |m, &x| T::max(m, x));
        (lo, hi)
    }
}

/// MacCormack's two passes over the whole state (`old`, six lanes per
/// cell), the result into `velocity` and the three scalars; `hat` is
/// scratch (φ̂). One pass each way: one forward stencil per cell gives φ̂ of
/// all six lanes, then one backward stencil the corrected result. The
/// forward departure points wait in `velocity` for the limiter, each cell
/// overwriting its own with its result.
///
/// With `use_avx` (only where the CPU has AVX) the six lanes' arithmetic
/// runs in one 8-lane AVX register instead of two overlapping 4-lane SSE
/// halves: the same operations in the same order on every lane, so the
/// same bits, with half the instructions. Measured at 128³ (the bench's
/// whole step, alternating runs, with [`prefetch_ahead`] in both): the
/// advection took 0.4–0.7× the time it takes without AVX. Without the
/// prefetching AVX alone gained nothing: the passes were waiting on loads.
#[allow(clippy::too_many_arguments)]
fn maccormack_state(
    lattice: &Lattice,
    old: &[Six],
    hat: &mut [Six],
    velocity: &mut [[f32; 3]],
    [a, b, c]: [&mut [f32]; 3],
    dims: [usize; 3],
    trace: Trace,
    use_avx: bool,
) {
    let slab = dims[0] * dims[1];
    hat.par_chunks_mut(slab).zip(velocity.par_chunks_mut(slab)).enumerate().for_each(|(z, (hat, points))| {
        if use_avx {
            #[cfg(target_arch = "x86_64")]
            // SAFETY: `use_avx` is only set where the CPU has AVX.
            unsafe {
                avx::forward_slab(lattice, old, dims, z, trace, hat, points)
            };
            #[cfg(not(target_arch = "x86_64"))]
            unreachable!("AVX is x86_64's");
        } else {
            forward_slab(lattice, old, dims, z, trace, hat, points, |s, f| Six::sample(s, f));
        }
    });
    let hat = &*hat;
    let outs = velocity.par_chunks_mut(slab).zip(a.par_chunks_mut(slab)).zip(b.par_chunks_mut(slab));
    outs.zip(c.par_chunks_mut(slab)).enumerate().for_each(|(z, (((v, a), b), c))| {
        let out = (v, [a, b, c]);
        if use_avx {
            #[cfg(target_arch = "x86_64")]
            // SAFETY: as above.
            unsafe {
                avx::backward_slab(lattice, old, hat, dims, z, trace, out)
            };
            #[cfg(not(target_arch = "x86_64"))]
            unreachable!("AVX is x86_64's");
        } else {
            backward_slab(lattice, old, dims, z, trace, hat, out, |tilde, forward, n| {
                let tilde = tilde.sample(hat);
                let (lo, hi) = Six::corner_range(forward, old);
                Six::clamp(Six::correct(hat[n], old[n], tilde), lo, hi)
            });
        }
    });
}

/// Asks for the cells two rows on from cell n, in its layer and the next:
/// the rows the stencils of the next row will reach first (at small
/// velocities). Without it the passes wait on those loads (measured: the
/// samples pile up behind the corner loads), as the rows were last read a
/// whole layer ago and the many rows read at once defeat the hardware's own
/// prefetching.
#[inline(always)]
fn prefetch_ahead(f: &[Six], n: usize, dims: [usize; 3]) {
    #[cfg(target_arch = "x86_64")]
    for ahead in [n + 2 * dims[0], n + 2 * dims[0] + dims[0] * dims[1]] {
        if ahead < f.len() {
            // SAFETY: a prefetch is only a hint (it reads nothing into the
            // program and cannot fault), of a cell inside the slice.
            unsafe {
                use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
                _mm_prefetch::<_MM_HINT_T0>(f.as_ptr().add(ahead) as *const i8)
            };
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (f, n, dims);
}

/// MacCormack's forward pass over slab `z`: φ̂ into `hat`, the departure
/// points into `points`; `sample` is [`Stencil::sample`] of `old`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn forward_slab(
    lattice: &Lattice,
    old: &[Six],
    dims: [usize; 3],
    z: usize,
    trace: Trace,
    hat: &mut [Six],
    points: &mut [[f32; 3]],
    sample: impl Fn(&Stencil, &[Six]) -> Six,
) {
    let slab = dims[0] * dims[1];
    for_each_cell(dims, z, |i, x| {
        prefetch_ahead(old, slab * z + i, dims);
        let p = lattice.departure(old, x, old[i + slab * z].split()[0], trace, 1.0);
        hat[i] = sample(&lattice.stencil(p), old);
        points[i] = p;
    })
}

/// MacCormack's backward pass over slab `z`: `velocity` holds the forward
/// points, and it and `[a, b, c]` receive the result; `cell(tilde,
/// forward, n)` is cell n's limited, corrected six lanes from the backward
/// stencil (φ̃ is its sample of φ̂) and the forward one (the limiter's
/// range).
#[inline(always)]
fn backward_slab(
    lattice: &Lattice,
    old: &[Six],
    dims: [usize; 3],
    z: usize,
    trace: Trace,
    hat: &[Six],
    (velocity, [a, b, c]): (&mut [[f32; 3]], [&mut [f32]; 3]),
    cell: impl Fn(&Stencil, &Stencil, usize) -> Six,
) {
    let slab = dims[0] * dims[1];
    for_each_cell(dims, z, |i, x| {
        let n = slab * z + i;
        prefetch_ahead(old, n, dims);
        prefetch_ahead(hat, n, dims);
        let v = old[n].split()[0];
        let tilde = lattice.stencil(lattice.departure(old, x, v, trace, -1.0));
        let [u, s] = cell(&tilde, &lattice.stencil(velocity[i]), n).split();
        velocity[i] = u;
        [a[i], b[i], c[i]] = s;
    })
}

/// The `advection` effect's step (registered in [`super::effects`]).
pub fn step(f: &mut Fields) {
    let edges = f.edges();
    let (st, dims) = (&mut *f.state, f.dims);
    let before = st.total_water(dims);
    let trace = f.settings.effect.advection.advection_trace;
    let lattice = Lattice::new(edges);
    // Every field along the old velocity. The scalars (or, with MacCormack,
    // the scalars and the velocity) are carried as one field of lanes side
    // by side, a copy of the state: each cell's back-trace and stencil are
    // then worked out once for all of them rather than once per field, and
    // each lane's arithmetic is its field's own, so the result is the same
    // bit for bit as carrying them one by one. The results go straight back
    // into the state's fields, which the copy frees.
    let State { velocity, vapor, water, theta } = &mut *st;
    match f.settings.effect.advection.advection_scheme {
        AdvectionScheme::SemiLagrangian => {
            let velocity: &[[f32; 3]] = velocity;
            let scalars = &mut *f.scratch_velocity;
            interleave(vapor, water, theta, scalars);
            let scalars = &*scalars;
            per_cell_split([vapor, water, theta], dims, |n, x| {
                let v = velocity[n];
                let p = match trace {
                    // As `advect` writes it: x − v.
                    Trace::Euler => [x[0] - v[0], x[1] - v[1], x[2] - v[2]],
                    _ => lattice.departure(velocity, x, v, trace, 1.0),
                };
                lattice.stencil(p).sample(scalars)
            });
            match trace {
                Trace::Euler => advect(velocity, velocity, f.scratch_velocity, edges),
                _ => advect_traced(velocity, velocity, f.scratch_velocity, edges, trace, 1.0),
            }
            std::mem::swap(&mut st.velocity, f.scratch_velocity);
        }
        AdvectionScheme::MacCormack => {
            let cells = velocity.len();
            let MacCormackScratch { hat, state: old } =
                workspace(f.workspace, || MacCormackScratch::new(cells));
            join_state(velocity, [vapor, water, theta], old);
            let old: &[Six] = old;
            maccormack_state(
                &lattice,
                old,
                hat,
                velocity,
                [vapor, water, theta],
                dims,
                trace,
                avx::available(),
            );
        }
    }
    zero_normal_velocity(&mut st.velocity, edges);
    // Only advection's own error is corrected: the water budget test checks
    // that everything else conserves.
    st.restore_water(before, dims);
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One `advection` step of `st` with fresh scratch.
    fn run_step(
        st: &mut State,
        dims: [usize; 3],
        profile: &super::super::atmosphere::Profile,
        settings: &crate::scene::SimulationSettings,
    ) {
        let n = dims.iter().product();
        let (mut sv, mut ss) = (vec![[0.0; 3]; n], vec![0.0; n]);
        step(&mut Fields {
            state: st,
            scratch_velocity: &mut sv,
            scratch_scalar: &mut ss,
            dims,
            profile,
            settings,
            workspace: &mut None,
        });
    }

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

    /// A Gaussian of width `sigma` (cells) centred at `c`, sampled on `dims`.
    fn gaussian(dims: [usize; 3], c: [f32; 3], sigma: f32) -> Vec<f32> {
        let [nx, ny, nz] = dims;
        let mut f = Vec::with_capacity(nx * ny * nz);
        for z in 0..nz {
            for y in 0..ny {
                for x in 0..nx {
                    let p = [x as f32, y as f32, z as f32];
                    let r2: f32 = (0..3).filter(|&a| dims[a] > 1).map(|a| (p[a] - c[a]).powi(2)).sum();
                    f.push((-r2 / (2.0 * sigma * sigma)).exp());
                }
            }
        }
        f
    }

    /// `steps` steps of a scheme (MacCormack or not) with a back-trace on a
    /// fixed velocity field.
    fn carry(
        vel: &[[f32; 3]],
        field: &[f32],
        dims: [usize; 3],
        steps: usize,
        mac: bool,
        trace: Trace,
    ) -> Vec<f32> {
        let (mut f, mut hat, mut out) = (field.to_vec(), vec![0.0; field.len()], vec![0.0; field.len()]);
        for _ in 0..steps {
            match (mac, trace) {
                (false, Trace::Euler) => advect(vel, &f, &mut out, Edge::walls(dims)),
                (false, _) => advect_traced(vel, &f, &mut out, Edge::walls(dims), trace, 1.0),
                (true, _) => maccormack(vel, &f, &mut hat, &mut out, Edge::walls(dims), trace),
            }
            std::mem::swap(&mut f, &mut out);
        }
        f
    }

    fn rms(a: &[f32], b: &[f32]) -> f64 {
        (a.iter().zip(b).map(|(x, y)| ((x - y) as f64).powi(2)).sum::<f64>() / a.len() as f64).sqrt()
    }

    #[test]
    fn maccormack_is_more_accurate_than_semi_lagrangian_in_uniform_flow() {
        // 1D along z (the updraft's axis) and 3D, fractional shifts per step.
        for (dims, v, c0, sigma, steps) in [
            ([1, 1, 128], [0.0, 0.0, 0.37], [0.0, 0.0, 30.0], 4.0, 100),
            ([40, 40, 40], [0.3, 0.2, 0.45], [12.0, 12.0, 12.0], 3.0, 30),
        ] {
            let n: usize = dims.iter().product();
            let vel = vec![v; n];
            let start = gaussian(dims, c0, sigma);
            let exact = gaussian(dims, std::array::from_fn(|a| c0[a] + steps as f32 * v[a]), sigma);
            let sl = rms(&carry(&vel, &start, dims, steps, false, Trace::Euler), &exact);
            let mac = rms(&carry(&vel, &start, dims, steps, true, Trace::Midpoint), &exact);
            eprintln!(
                "{dims:?}: rms error semi-Lagrangian {sl:.3e}, MacCormack {mac:.3e} ({:.1}x)",
                sl / mac
            );
            assert!(mac * 2.5 < sl, "{dims:?}: MacCormack {mac} vs semi-Lagrangian {sl}");
        }
    }

    /// The variance a Gaussian blob gains per step (cells²): numerical
    /// diffusion. Linear interpolation at a fractional shift α mixes each
    /// cell with its upstream neighbour in the ratio (1 − α) : α, which adds
    /// exactly α(1 − α) per step; MacCormack's correction cancels the k²
    /// term of that (its amplification is the exact shift to second order),
    /// so what is left comes from the limiter clipping its k³ (dispersive)
    /// error. That error grows with the shift, because the correction is
    /// added at the cell, not where its sources are: past a cell per step
    /// MacCormack keeps less of its advantage.
    #[test]
    fn numerical_diffusion_per_step_is_measured() {
        let dims = [1, 1, 400];
        let sigma = 4.0;
        let moments = |f: &[f32]| {
            let m0: f64 = f.iter().map(|&x| x as f64).sum();
            let m1: f64 = f.iter().enumerate().map(|(i, &x)| i as f64 * x as f64).sum::<f64>() / m0;
            let m2: f64 =
                f.iter().enumerate().map(|(i, &x)| (i as f64 - m1).powi(2) * x as f64).sum::<f64>() / m0;
            (m0, m1, m2)
        };
        // The default scene's updrafts in cells per step (median in cloud
        // 0.36, in updrafts 0.76, the fastest 1.6).
        for w in [0.1f32, 0.36, 0.5, 0.6, 0.76, 1.0, 1.6, 2.36] {
            let steps = 100;
            let vel = vec![[0.0, 0.0, w]; 400];
            let start = gaussian(dims, [0.0, 0.0, 40.0], sigma);
            let (_, _, v0) = moments(&start);
            let growth = |f: &[f32]| (moments(f).2 - v0) / steps as f64;
            let sl = growth(&carry(&vel, &start, dims, steps, false, Trace::Euler));
            let mac_f = carry(&vel, &start, dims, steps, true, Trace::Midpoint);
            let mac = growth(&mac_f);
            let a = (w - w.floor()) as f64;
            eprintln!(
                "w = {w} cells/step: variance growth semi-Lagrangian {sl:.4} (α(1−α) = {:.4}), MacCormack {mac:.5} cells²/step",
                a * (1.0 - a)
            );
            assert!((sl - a * (1.0 - a)).abs() <= 0.01 * a * (1.0 - a) + 1e-4, "w = {w}: {sl}");
            // Below a cell per step (most of the default's cloud) a
            // twentieth or less; a third at its fastest updraft, 1.6.
            let factor = if w < 1.0 {
                12.0
            } else if w < 2.0 {
                3.0
            } else {
                1.5
            };
            assert!(mac.abs() * factor <= sl, "w = {w}: MacCormack {mac} vs {sl}");
            // And the blob moved by w per step.
            let moved = (moments(&mac_f).1 - moments(&start).1) / steps as f64;
            assert!((moved - w as f64).abs() < 5e-3 * w as f64, "w = {w}: moved {moved} per step");
        }
    }

    /// Solid-body rotation, one revolution in 200 steps: the one-step trace
    /// lands outside the circle every step (at r·√(1 + θ²)), so
    /// semi-Lagrangian's blob spirals inwards and loses mass (÷(1 + θ²) per
    /// step); the midpoint trace keeps it on its circle. MacCormack's round
    /// trip sees the same drift and takes half of it back, which makes even
    /// its one-step trace second order in a steady flow: the midpoint trace
    /// gains it little.
    #[test]
    fn a_rotating_blob_stays_on_its_circle_with_the_midpoint_trace_or_maccormack() {
        let (nx, steps) = (64, 200);
        let dims = [nx, nx, 1];
        let c = (nx as f32 - 1.0) / 2.0;
        let turn = 2.0 * std::f32::consts::PI / steps as f32;
        let vel: Vec<[f32; 3]> = (0..nx * nx)
            .map(|n| {
                let (x, y) = ((n % nx) as f32 - c, (n / nx) as f32 - c);
                [-turn * y, turn * x, 0.0]
            })
            .collect();
        // One revolution brings the blob back where it started.
        let start = gaussian(dims, [c + 16.0, c, 0.0], 3.0);
        let run = |mac: bool, trace: Trace| {
            let f = carry(&vel, &start, dims, steps, mac, trace);
            let mass: f32 = f.iter().sum();
            let cx = f.iter().enumerate().map(|(n, v)| v * ((n % nx) as f32 - c)).sum::<f32>() / mass;
            let cy = f.iter().enumerate().map(|(n, v)| v * ((n / nx) as f32 - c)).sum::<f32>() / mass;
            let radius = (cx * cx + cy * cy).sqrt();
            eprintln!(
                "maccormack {mac}, {trace:?} trace: centroid radius {radius:.3} (16), mass {mass:.2} ({:.2}), rms error {:.3e}",
                start.iter().sum::<f32>(),
                rms(&f, &start)
            );
            (radius, rms(&f, &start))
        };
        let (sl, sl_mid) = (run(false, Trace::Euler), run(false, Trace::Midpoint));
        let (mac, mac_mid) = (run(true, Trace::Euler), run(true, Trace::Midpoint));
        assert!(sl.0 < 15.0, "semi-Lagrangian with the one-step trace spirals in: {}", sl.0);
        assert!((sl_mid.0 - 16.0).abs() < 0.1, "midpoint: {}", sl_mid.0);
        for (r, e) in [mac, mac_mid] {
            assert!((r - 16.0).abs() < 0.25, "MacCormack's radius {r}");
            assert!(e * 1.5 < sl_mid.1, "MacCormack {e} vs semi-Lagrangian {}", sl_mid.1);
        }
    }

    /// The limiter: every result lies within its forward step's 8 sources,
    /// so a step profile gains no over- or undershoot and water never goes
    /// negative.
    #[test]
    fn maccormack_makes_no_new_extrema() {
        let dims = [17, 13, 11];
        let n: usize = dims.iter().product();
        let r = |i: usize, s: usize| ((i * 2654435761 + s * 40503) % 1000) as f32 / 500.0 - 1.0;
        let vel: Vec<[f32; 3]> = (0..n).map(|i| [1.7 * r(i, 1), 1.3 * r(i, 2), 2.1 * r(i, 3)]).collect();
        let field: Vec<f32> =
            (0..n).map(|i| if (i % 17) < 8 { 1.0 } else { 0.0 } + 0.01 * r(i, 4).abs()).collect();
        let (mut hat, mut out) = (vec![0.0; n], vec![0.0; n]);
        maccormack(&vel, &field, &mut hat, &mut out, Edge::walls(dims), Trace::Midpoint);
        let lattice = Lattice::new(Edge::walls(dims));
        for z in 0..dims[2] {
            for y in 0..dims[1] {
                for x in 0..dims[0] {
                    let i = x + dims[0] * (y + dims[1] * z);
                    let p = [x as f32, y as f32, z as f32];
                    let src =
                        lattice.stencil(lattice.departure(vel.as_slice(), p, vel[i], Trace::Midpoint, 1.0));
                    let (lo, hi) = Stencil::range(&src.corners(&field));
                    assert!(lo <= out[i] && out[i] <= hi, "cell {i}: {} outside {lo}..{hi}", out[i]);
                }
            }
        }
        // A sharp step carried far: still within [0, 1].
        let dims = [1, 1, 200];
        let step: Vec<f32> = (0..200).map(|z| if (40..80).contains(&z) { 1.0 } else { 0.0 }).collect();
        let moved = carry(&vec![[0.0, 0.0, 0.43]; 200], &step, dims, 150, true, Trace::Midpoint);
        assert!(moved.iter().all(|v| (0.0..=1.0).contains(v)), "{moved:?}");
        // ... and it stays sharper than semi-Lagrangian's: fewer cells in the ramp.
        let ramp = |f: &[f32]| f.iter().filter(|v| **v > 0.05 && **v < 0.95).count();
        let sl = carry(&vec![[0.0, 0.0, 0.43]; 200], &step, dims, 150, false, Trace::Euler);
        assert!(
            ramp(&moved) * 2 < ramp(&sl),
            "ramp cells: MacCormack {}, semi-Lagrangian {}",
            ramp(&moved),
            ramp(&sl)
        );
    }

    /// The effect's step with MacCormack: the velocity too, the walls, and
    /// the water total restored where the flow converges.
    #[test]
    fn the_maccormack_step_conserves_water_and_keeps_the_walls() {
        let dims = [12, 10, 9];
        let n: usize = dims.iter().product();
        let mut settings = crate::scene::SimulationSettings::default();
        settings.effect.advection.advection_scheme = AdvectionScheme::MacCormack;
        let profile =
            super::super::atmosphere::Profile::new(&Default::default(), (0..9).map(|k| 100.0 * k as f64));
        let mut st = super::super::State::ambient(dims, &profile);
        // A flow converging on the lattice's centre, and a blob of cloud.
        let at = |n: usize| [(n % 12) as f32 - 5.5, ((n / 12) % 10) as f32 - 4.5, (n / 120) as f32 - 4.0];
        st.velocity = (0..n).map(|i| at(i).map(|c| -0.3 * c)).collect();
        st.water = gaussian(dims, [5.0, 4.0, 4.0], 2.0);
        let before = st.total_water(dims);
        for _ in 0..10 {
            run_step(&mut st, dims, &profile, &settings);
        }
        let after = st.total_water(dims);
        assert!((after - before).abs() <= 1e-6 * before, "{before} -> {after}");
        assert!(st.water.iter().chain(&st.vapor).all(|w| *w >= 0.0));
        for (i, v) in st.velocity.iter().enumerate() {
            let p = [i % 12, (i / 12) % 10, i / 120];
            for a in 0..3 {
                if p[a] == 0 || p[a] + 1 == dims[a] {
                    assert_eq!(v[a], 0.0, "cell {p:?}: normal velocity on a wall");
                }
            }
        }
    }

    /// The effect's MacCormack step, which carries all six lanes at once,
    /// gives bit for bit what [`maccormack`] gives field by field (then the
    /// walls and the water total, as the step does), on walls and on
    /// periodic sides.
    #[test]
    fn the_fused_maccormack_step_equals_field_by_field_maccormack() {
        let dims = [11, 9, 8];
        let n: usize = dims.iter().product();
        let profile =
            super::super::atmosphere::Profile::new(&Default::default(), (0..8).map(|k| 100.0 * k as f64));
        let noise = |seed: u64, scale: f32| -> Vec<f32> {
            crate::simulate::poisson::tests::noise(n, seed).iter().map(|v| scale * v.abs()).collect()
        };
        for sides in [crate::scene::Boundaries::Walls, crate::scene::Boundaries::Periodic] {
            let mut settings = crate::scene::SimulationSettings { boundaries: sides, ..Default::default() };
            settings.effect.advection = crate::scene::effects::Advection {
                advection_scheme: AdvectionScheme::MacCormack,
                advection_trace: Trace::Midpoint,
            };
            let edges = Edge::of(dims, sides);
            let mut st = super::super::State::ambient(dims, &profile);
            let (vx, vy, vz) = (noise(1, 1.5), noise(2, 1.5), noise(3, 1.0));
            st.velocity = (0..n).map(|i| [vx[i] - 0.7, 0.8 - vy[i], vz[i] - 0.5]).collect();
            zero_normal_velocity(&mut st.velocity, edges);
            (st.vapor, st.water, st.theta) = (noise(4, 8.0), noise(5, 2.0), noise(6, 300.0));
            let mut want = st.clone();
            let before = want.total_water(dims);
            let v = want.velocity.clone();
            let (mut hat, mut out) = (vec![0.0f32; n], vec![0.0f32; n]);
            for field in [&mut want.vapor, &mut want.water, &mut want.theta] {
                maccormack(&v, field, &mut hat, &mut out, edges, Trace::Midpoint);
                field.copy_from_slice(&out);
            }
            let (mut vhat, mut vout) = (vec![[0.0f32; 3]; n], vec![[0.0f32; 3]; n]);
            maccormack(&v, &v, &mut vhat, &mut vout, edges, Trace::Midpoint);
            want.velocity = vout;
            zero_normal_velocity(&mut want.velocity, edges);
            want.restore_water(before, dims);
            run_step(&mut st, dims, &profile, &settings);
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&st.vapor), bits(&want.vapor), "{sides:?}: vapour");
            assert_eq!(bits(&st.water), bits(&want.water), "{sides:?}: cloud water");
            assert_eq!(bits(&st.theta), bits(&want.theta), "{sides:?}: θ");
            assert_eq!(
                bits(st.velocity.as_flattened()),
                bits(want.velocity.as_flattened()),
                "{sides:?}: velocity"
            );
        }
    }

    /// MacCormack's passes give the same bits with AVX as with SSE (or the
    /// portable code), for both traces, on walls and periodic sides.
    #[test]
    fn maccormack_with_avx_equals_without() {
        if !avx::available() {
            eprintln!("no AVX on this CPU: nothing to compare");
            return;
        }
        let dims = [13, 10, 7];
        let n: usize = dims.iter().product();
        let r = crate::simulate::poisson::tests::noise(6 * n, 9);
        let old: Vec<Six> = (0..n)
            .map(|i| {
                let c = |k: usize| r[6 * i + k];
                Six([2.0 * c(0), 1.5 * c(1) - 0.3, c(2), 8.0 * c(3).abs(), c(4).abs(), 300.0 + c(5)])
            })
            .collect();
        for sides in [crate::scene::Boundaries::Walls, crate::scene::Boundaries::Periodic] {
            for trace in [Trace::Euler, Trace::Midpoint] {
                let lattice = Lattice::new(Edge::of(dims, sides));
                let run = |use_avx: bool| {
                    let (mut hat, mut v) = (vec![Six::default(); n], vec![[0.0f32; 3]; n]);
                    let (mut a, mut b, mut c) = (vec![0.0f32; n], vec![0.0f32; n], vec![0.0f32; n]);
                    maccormack_state(
                        &lattice,
                        &old,
                        &mut hat,
                        &mut v,
                        [&mut a, &mut b, &mut c],
                        dims,
                        trace,
                        use_avx,
                    );
                    let mut bits: Vec<u32> = v.as_flattened().iter().map(|x| x.to_bits()).collect();
                    bits.extend([a, b, c].iter().flatten().map(|x| x.to_bits()));
                    bits
                };
                assert_eq!(run(true), run(false), "{sides:?}, {trace:?}");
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
