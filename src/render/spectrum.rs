//! 3D spectra of real volumes and their central slices (projection–slice
//! theorem, eq 20–21).
//!
//! A volume of `dims` voxels (size h) is zero-padded into a box of
//! `n = smooth(padding·dims)` per axis, its voxel `dims/2` moved to index 0
//! (ifftshift) before the forward FFT: the rotation centre is the spatial
//! origin, so slices through frequency 0 need no phase fix-up.
//!
//! - **Half spectra.** Volumes are real, so `F(−k) = conj F(k)` and only
//!   `x ≥ 0` is kept (`n₀/2 + 1` planes). Two volumes share one complex FFT
//!   (`a + i·b`) and are separated afterwards.
//! - **Interleaved.** All of a cloud's volumes are stored together,
//!   `[frequency][volume]`: a slice computes each tap's position and weight
//!   once and reads every volume's value from one run of memory — the
//!   slice's cost is taps × volumes, laid out for the cache.
//! - **Premultiplication.** Interpolating in frequency multiplies the
//!   periodic volume by the kernel's transform K̂ (docs/conventions.md,
//!   Fourier preview): the border of an unpadded volume darkens to
//!   sinc²(½) ≈ 0.405 with trilinear taps.
//!   Dividing the volume by K̂ before the FFT cancels that for one kernel.
//! - **Half precision.** With [`Precision::Half`] each value is kept as two
//!   bfloat16 (f32's sign, exponent and top 7 mantissa bits, rounded to
//!   nearest even): half the memory, f32's range (a spectrum spans many
//!   decades from its DC term down, which IEEE half's 5-bit exponent would
//!   clip), and a relative error of at most 2⁻⁸ per value (~0.16% RMS). By
//!   Parseval, independent errors of ε RMS per value make an image error of
//!   about ε times the image's own RMS: 0.1–0.2% (measured in the tests),
//!   under an 8-bit PNG's step of 0.4%.
//! - **Band limit.** Frequencies outside the box's Nyquist cube are zero:
//!   the image is the projection of the band-limited volume, and a slice
//!   finer than the voxels (zoomed in) interpolates instead of aliasing.
//!
//! rustfft is unnormalised: forward transforms are left as they are and
//! [`Spectra::project`] scales by `h³/(p²·W·H)` (p: pixel size), so images
//! hold line integrals in world units (optical depth, for σt).

use std::sync::Arc;

use anyhow::{ensure, Result};
use cumulus_fft::{Fft, Planner};
use glam::Vec3;
use rayon::prelude::*;
use rustfft::num_complex::Complex32;

use crate::grid::check_allocation;
use crate::scene::{Interpolation, Precision};

// The kernels of the scene's `render.interpolation` setting.
impl Interpolation {
    /// The kernel at distance `t` (in frequency samples).
    fn kernel(self, t: f64) -> f64 {
        let t = t.abs();
        match self {
            Interpolation::Nearest => f64::from(t < 0.5),
            Interpolation::Trilinear => (1.0 - t).max(0.0),
            Interpolation::Tricubic if t < 1.0 => 1.5 * t * t * t - 2.5 * t * t + 1.0,
            Interpolation::Tricubic if t < 2.0 => -0.5 * t * t * t + 2.5 * t * t - 4.0 * t + 2.0,
            Interpolation::Tricubic => 0.0,
        }
    }

    /// The kernel's continuous transform at `nu` (cycles per frequency
    /// sample, i.e. spatial offset / box size): the factor interpolation
    /// multiplies the volume by there. Numerical (Simpson), for any kernel.
    pub fn response(self, nu: f64) -> f64 {
        let reach = match self {
            Interpolation::Nearest => 0.5,
            Interpolation::Trilinear => 1.0,
            Interpolation::Tricubic => 2.0,
        };
        // Even kernel: K̂(ν) = 2∫₀^reach k(t)·cos(2πνt) dt. 2000 intervals
        // put every kink of these kernels on a node.
        let m = 2000;
        let dt = reach / m as f64;
        let f = |t: f64| self.kernel(t) * (2.0 * std::f64::consts::PI * nu * t).cos();
        // The end node takes the left limit (the box kernel jumps there).
        let end = self.kernel(reach * (1.0 - 1e-12)) * (2.0 * std::f64::consts::PI * nu * reach).cos();
        let mut s = f(0.0) + end;
        for i in 1..m {
            s += f(i as f64 * dt) * if i % 2 == 1 { 4.0 } else { 2.0 };
        }
        2.0 * s * dt / 3.0
    }

    /// First tap offset and the weights of the taps for fractional
    /// position `x` (in samples).
    #[inline]
    fn taps(self, x: f32) -> (i64, [f32; 4]) {
        match self {
            Interpolation::Nearest => (x.round() as i64, [1.0, 0.0, 0.0, 0.0]),
            Interpolation::Trilinear => {
                let f = x.floor();
                let t = x - f;
                (f as i64, [1.0 - t, t, 0.0, 0.0])
            }
            Interpolation::Tricubic => {
                let f = x.floor();
                let t = x - f;
                let (t2, t3) = (t * t, t * t * t);
                (
                    f as i64 - 1,
                    [
                        -0.5 * t3 + t2 - 0.5 * t,
                        1.5 * t3 - 2.5 * t2 + 1.0,
                        -1.5 * t3 + 2.0 * t2 + 0.5 * t,
                        0.5 * t3 - 0.5 * t2,
                    ],
                )
            }
        }
    }

    fn tap_count(self) -> usize {
        match self {
            Interpolation::Nearest => 1,
            Interpolation::Trilinear => 2,
            Interpolation::Tricubic => 4,
        }
    }
}

/// The padded box of a volume of `dims`: per axis the smooth size of
/// `padding·dims`.
pub fn padded_size(dims: [usize; 3], padding: [f32; 3]) -> [usize; 3] {
    std::array::from_fn(|a| smooth_size((padding[a] * dims[a] as f32).ceil() as usize))
}

/// The smallest size ≥ `n` whose only prime factors are 2, 3 and 5 (fast
/// FFTs; other factors fall back to much slower algorithms).
pub fn smooth_size(n: usize) -> usize {
    (n.max(1)..)
        .find(|&m| {
            let mut m = m;
            for p in [2, 3, 5] {
                while m % p == 0 {
                    m /= p;
                }
            }
            m == 1
        })
        .expect("smooth sizes are unbounded")
}

/// A complex value as two bfloat16 (real in the low half).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[repr(transparent)]
pub struct HalfComplex(pub u32);

/// f32 → bfloat16 bits, rounded to nearest even (finite values only: the
/// volumes are finite and capped, so their spectra are).
fn bf16(x: f32) -> u32 {
    let b = x.to_bits();
    (b + 0x7FFF + ((b >> 16) & 1)) >> 16
}

impl HalfComplex {
    pub fn new(c: Complex32) -> HalfComplex {
        HalfComplex(bf16(c.re) | (bf16(c.im) << 16))
    }
}

/// A stored spectrum value.
pub trait Stored: Copy + Send + Sync {
    fn get(self) -> Complex32;
    fn put(c: Complex32) -> Self;
}

impl Stored for Complex32 {
    #[inline]
    fn get(self) -> Complex32 {
        self
    }
    fn put(c: Complex32) -> Self {
        c
    }
}

impl Stored for HalfComplex {
    #[inline]
    fn get(self) -> Complex32 {
        Complex32::new(f32::from_bits(self.0 << 16), f32::from_bits(self.0 & 0xFFFF_0000))
    }
    fn put(c: Complex32) -> Self {
        HalfComplex::new(c)
    }
}

/// The stored values of a [`Spectra`].
#[derive(Clone, Debug)]
pub enum Values {
    Full(Vec<Complex32>),
    Half(Vec<HalfComplex>),
}

impl Values {
    pub fn len(&self) -> usize {
        match self {
            Values::Full(v) => v.len(),
            Values::Half(v) => v.len(),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub fn precision(&self) -> Precision {
        match self {
            Values::Full(_) => Precision::Full,
            Values::Half(_) => Precision::Half,
        }
    }

    /// Value `i`, as f32.
    pub fn get(&self, i: usize) -> Complex32 {
        match self {
            Values::Full(v) => v[i],
            Values::Half(v) => v[i].get(),
        }
    }
}

impl Precision {
    /// Bytes per stored complex value.
    pub fn bytes(self) -> usize {
        match self {
            Precision::Full => 8,
            Precision::Half => 4,
        }
    }
}

/// The half spectra of `count` real volumes of one size, interleaved.
#[derive(Clone, Debug)]
pub struct Spectra {
    /// Voxels per axis of the volumes.
    pub dims: [usize; 3],
    /// Padded box per axis.
    pub n: [usize; 3],
    pub count: usize,
    pub voxel_size: f32,
    pub padding: usize,
    /// The kernel whose roll-off the volumes were divided by, if any.
    pub premultiplied: Option<Interpolation>,
    /// `[(x + (n₀/2+1)·(y + n₁·z))·count + s]`, x ≥ 0, y and z wrapped.
    pub(crate) data: Values,
}

/// A raw pointer that may cross threads; every use writes disjoint indices.
#[derive(Clone, Copy)]
struct Shared(*mut Complex32);
unsafe impl Send for Shared {}
unsafe impl Sync for Shared {}

/// Stores volumes `pair` (and `pair + 1` when `second`) of one transform
/// of `a + i·b`: `A(k) = (Z(k) + Z*(−k))/2`, `B(k) = (Z(k) − Z*(−k))/(2i)`.
fn separate<T: Stored>(
    work: &[Complex32],
    n: [usize; 3],
    count: usize,
    pair: usize,
    second: bool,
    data: &mut [T],
) {
    let half = n[0] / 2 + 1;
    let neg = |x: usize, m: usize| (m - x) % m;
    let planes = half * n[1] * count;
    data.par_chunks_mut(planes).enumerate().for_each(|(z, plane)| {
        for y in 0..n[1] {
            for x in 0..half {
                let zk = work[x + n[0] * (y + n[1] * z)];
                let zm = work[neg(x, n[0]) + n[0] * (neg(y, n[1]) + n[1] * neg(z, n[2]))].conj();
                let at = (x + half * y) * count + pair;
                plane[at] = T::put((zk + zm) * 0.5);
                if second {
                    plane[at + 1] = T::put((zk - zm) * Complex32::new(0.0, -0.5));
                }
            }
        }
    });
}

/// In-place complex 3D FFT of an `n` box (x fastest).
fn fft_3d(data: &mut [Complex32], n: [usize; 3], inverse: bool) {
    let mut planner = Planner::new();
    let plan = |len: usize, p: &mut Planner| {
        if inverse {
            p.inverse(len)
        } else {
            p.forward(len)
        }
    };
    // x: lines are contiguous.
    let fx = plan(n[0], &mut planner);
    data.par_chunks_mut(n[0] * n[1]).for_each(|plane| fx.process(plane));
    // y and z: gather lines into contiguous blocks, transform, scatter back.
    let ptr = Shared(data.as_mut_ptr());
    for axis in [1, 2] {
        let f = plan(n[axis], &mut planner);
        let len = n[axis];
        let stride = if axis == 1 { n[0] } else { n[0] * n[1] };
        // One block per line of the remaining axis: `n[0]` lines of `len`.
        let outer = if axis == 1 { n[2] } else { n[1] };
        let outer_stride = if axis == 1 { n[0] * n[1] } else { n[0] };
        (0..outer).into_par_iter().for_each(|o| {
            let ptr = ptr;
            let mut block = vec![Complex32::default(); n[0] * len];
            for i in 0..len {
                for x in 0..n[0] {
                    // SAFETY: block `o` reads and writes only indices
                    // o·outer_stride + i·stride + x, disjoint between blocks.
                    block[x * len + i] = unsafe { *ptr.0.add(o * outer_stride + i * stride + x) };
                }
            }
            f.process(&mut block);
            for i in 0..len {
                for x in 0..n[0] {
                    unsafe { *ptr.0.add(o * outer_stride + i * stride + x) = block[x * len + i] };
                }
            }
        });
    }
}

impl Spectra {
    /// The spectra of `count` volumes of `dims` zero-padded into a box of
    /// `n` voxels (at least `dims`; [`padded_size`] gives it for a padding,
    /// recorded as `padding`), where `fill(s, out)` writes volume `s` into
    /// `out` (x fastest). Volumes are produced two at a time so that a
    /// cloud's volumes never need to exist all at once.
    #[allow(clippy::too_many_arguments)]
    pub fn build(
        dims: [usize; 3],
        n: [usize; 3],
        voxel_size: f32,
        count: usize,
        padding: usize,
        premultiply: Option<Interpolation>,
        precision: Precision,
        fill: impl Fn(usize, &mut [f32]) + Sync,
    ) -> Result<Spectra> {
        ensure!(count >= 1, "no volumes to transform");
        ensure!((0..3).all(|a| n[a] >= dims[a]), "a box of {n:?} cannot hold {dims:?} voxels");
        let half = n[0] / 2 + 1;
        let box_cells = n[0] * n[1] * n[2];
        let stored = half * n[1] * n[2] * count;
        check_allocation(
            stored as u128 * precision.bytes() as u128 + box_cells as u128 * 8,
            &format!("{count} spectra of a {}x{}x{} box", n[0], n[1], n[2]),
        )?;
        // Spatial weights: the shift puts voxel dims/2 at index 0; the
        // kernel's roll-off at offset m along axis a is K̂(m / n_a).
        let offset = |a: usize, i: usize| (i + n[a] - dims[a] / 2) % n[a];
        let weights: [Vec<f32>; 3] = std::array::from_fn(|a| {
            (0..dims[a])
                .map(|i| match premultiply {
                    None => 1.0,
                    Some(k) => {
                        let m = i as f64 - (dims[a] / 2) as f64;
                        (1.0 / k.response(m / n[a] as f64).max(0.05)) as f32
                    }
                })
                .collect()
        });
        let cells = dims[0] * dims[1] * dims[2];
        let mut data = match precision {
            Precision::Full => Values::Full(vec![Complex32::default(); stored]),
            Precision::Half => Values::Half(vec![HalfComplex::default(); stored]),
        };
        let mut work = vec![Complex32::default(); box_cells];
        let (mut re, mut im) = (vec![0.0f32; cells], vec![0.0f32; cells]);
        for pair in (0..count).step_by(2) {
            fill(pair, &mut re);
            let second = pair + 1 < count;
            if second {
                fill(pair + 1, &mut im);
            }
            work.iter_mut().for_each(|c| *c = Complex32::default());
            for k in 0..dims[2] {
                for j in 0..dims[1] {
                    let w_jk = weights[1][j] * weights[2][k];
                    let row = offset(1, j) * n[0] + offset(2, k) * n[0] * n[1];
                    for i in 0..dims[0] {
                        let v = i + dims[0] * (j + dims[1] * k);
                        let w = weights[0][i] * w_jk;
                        work[row + offset(0, i)] =
                            Complex32::new(re[v] * w, if second { im[v] * w } else { 0.0 });
                    }
                }
            }
            fft_3d(&mut work, n, false);
            match &mut data {
                Values::Full(d) => separate(&work, n, count, pair, second, d),
                Values::Half(d) => separate(&work, n, count, pair, second, d),
            }
        }
        Ok(Spectra { dims, n, count, voxel_size, padding, premultiplied: premultiply, data })
    }

    /// Bytes the spectra occupy.
    pub fn bytes(&self) -> usize {
        self.data.len() * self.data.precision().bytes()
    }

    /// Every volume's spectrum at fractional frequency `k` (in samples) into
    /// `out`, or false (and zeros) outside the band.
    fn sample(
        &self,
        k: Vec3,
        interp: Interpolation,
        out: &mut [Complex32],
        scratch: &mut [Complex32],
    ) -> bool {
        out.iter_mut().for_each(|c| *c = Complex32::default());
        let n = self.n;
        if (0..3).any(|a| k[a].abs() > (n[a] / 2) as f32) {
            return false;
        }
        scratch.iter_mut().for_each(|c| *c = Complex32::default());
        let taps = interp.tap_count();
        let (bx, wx) = interp.taps(k.x);
        let (by, wy) = interp.taps(k.y);
        let (bz, wz) = interp.taps(k.z);
        let half = n[0] / 2 + 1;
        let wrap = |v: i64, m: usize| v.rem_euclid(m as i64) as usize;
        // Per axis, each tap's stored index, and for y and z also the
        // mirrored one: x taps beyond n₀/2 read F(−k) = conj F(k).
        let mut xs = [(0usize, false); 4];
        let (mut ys, mut zs) = ([(0usize, 0usize); 4], [(0usize, 0usize); 4]);
        for t in 0..taps {
            let x = wrap(bx + t as i64, n[0]);
            xs[t] = if x < half { (x, false) } else { (n[0] - x, true) };
            let y = wrap(by + t as i64, n[1]);
            ys[t] = (y, (n[1] - y) % n[1]);
            let z = wrap(bz + t as i64, n[2]);
            zs[t] = (z, (n[2] - z) % n[2]);
        }
        match &self.data {
            Values::Full(d) => {
                accumulate(d, n, self.count, taps, (&xs, &ys, &zs), (&wx, &wy, &wz), out, scratch)
            }
            Values::Half(d) => {
                accumulate(d, n, self.count, taps, (&xs, &ys, &zs), (&wx, &wy, &wz), out, scratch)
            }
        }
        for (o, s) in out.iter_mut().zip(scratch.iter()) {
            *o += s.conj();
        }
        true
    }
}

/// A slice sample's taps per axis: the stored index and whether it is
/// mirrored (x), the stored index and its mirror (y, z).
type Taps<'a> = (&'a [(usize, bool); 4], &'a [(usize, usize); 4], &'a [(usize, usize); 4]);

/// Sums every volume's weighted tap values into `out`; taps past `n₀/2` in
/// x read `F(−k)` and go to `scratch`, which the caller conjugates.
#[allow(clippy::too_many_arguments)]
#[inline]
fn accumulate<T: Stored>(
    data: &[T],
    n: [usize; 3],
    count: usize,
    taps: usize,
    (xs, ys, zs): Taps,
    (wx, wy, wz): (&[f32; 4], &[f32; 4], &[f32; 4]),
    out: &mut [Complex32],
    scratch: &mut [Complex32],
) {
    let half = n[0] / 2 + 1;
    for c in 0..taps {
        for b in 0..taps {
            let wbc = wy[b] * wz[c];
            if wbc == 0.0 {
                continue;
            }
            for a in 0..taps {
                let w = wx[a] * wbc;
                if w == 0.0 {
                    continue;
                }
                let (x, flip) = xs[a];
                let (y, z) = if flip { (ys[b].1, zs[c].1) } else { (ys[b].0, zs[c].0) };
                let at = (x + half * (y + n[1] * z)) * count;
                let target = if flip { &mut *scratch } else { &mut *out };
                for (acc, v) in target.iter_mut().zip(&data[at..at + count]) {
                    *acc += v.get() * w;
                }
            }
        }
    }
}

/// Where the image samples sit: the image plane spanned by unit, orthogonal
/// `u` (image x) and `v` (image y, up), `width × height` samples `pixel`
/// apart, with the rotation centre at sample position
/// `(width/2, height/2) + shift/pixel`.
#[derive(Clone, Copy, Debug)]
pub struct View {
    pub u: Vec3,
    pub v: Vec3,
    pub width: usize,
    pub height: usize,
    pub pixel: f32,
    /// World offset of the rotation centre from sample (width/2, height/2),
    /// along u and v.
    pub shift: [f32; 2],
}

/// Totsuka & Levoy's linear depth cue: the volumes from `first` on are
/// weighted by `front + slope·s`, s the distance along `u × v` (away from
/// the eye) from the rotation centre, computed in frequency space from the
/// derivative of the spectrum along the view (`FT{s·f} = (i/2π)·∂F/∂k_w`).
#[derive(Clone, Copy, Debug)]
pub struct LinearCue {
    pub front: f32,
    pub slope: f32,
    pub first: usize,
}

/// Cached inverse FFT plans, per length.
#[derive(Default)]
pub struct Plans {
    plans: std::sync::Mutex<std::collections::HashMap<usize, Arc<dyn Fft<f32>>>>,
}

impl Plans {
    fn get(&self, len: usize) -> Arc<dyn Fft<f32>> {
        let mut plans = self.plans.lock().expect("no panics while planning");
        plans.entry(len).or_insert_with(|| Planner::new().inverse(len)).clone()
    }
}

/// Images from one slice: `images[o]` is output o (`width × height`,
/// x fastest, y up), and the largest |imaginary part| of an output that was
/// not paired with another (≈ 0 for a correct slice; 0 when all are paired).
pub struct Projection {
    pub images: Vec<Vec<f32>>,
    pub worst_imaginary: f32,
}

impl Spectra {
    /// The projections of `Σ_s mix[o][s]·volume_s` for each output o,
    /// seen through `view`: one slice (every volume sampled once per
    /// sample), weighted in frequency space, then one inverse 2D FFT per
    /// pair of outputs (`out_2j + i·out_2j+1`; both are real images).
    pub fn project(
        &self,
        view: &View,
        mix: &[Vec<f32>],
        interp: Interpolation,
        cue: Option<LinearCue>,
        plans: &Plans,
    ) -> Projection {
        let (w, h) = (view.width, view.height);
        let pairs = mix.len().div_ceil(2);
        let h_vox = self.voxel_size;
        // Index-space step per image frequency sample along u and v.
        let scale = |d: Vec3, len: usize| {
            Vec3::new(d.x * self.n[0] as f32, d.y * self.n[1] as f32, d.z * self.n[2] as f32) * h_vox
                / (len as f32 * view.pixel)
        };
        let (du, dv) = (scale(view.u, w), scale(view.v, h));
        // Half an index step along the view, for the cue's derivative.
        let normal = view.u.cross(view.v);
        let delta_f = 0.5 / (self.n.iter().copied().max().unwrap_or(1) as f32 * h_vox);
        let dn =
            Vec3::new(normal.x * self.n[0] as f32, normal.y * self.n[1] as f32, normal.z * self.n[2] as f32)
                * (h_vox * delta_f);
        let signed = |i: usize, len: usize| if i < len - len / 2 { i as i64 } else { i as i64 - len as i64 };
        // The shift theorem moves the rotation centre off the sample grid.
        let phase = |i: usize, len: usize, shift: f32| {
            let f = signed(i, len) as f32 / (len as f32 * view.pixel);
            let t = -std::f32::consts::TAU * f * shift;
            Complex32::new(t.cos(), t.sin())
        };
        let phase_u: Vec<Complex32> = (0..w).map(|i| phase(i, w, view.shift[0])).collect();
        let phase_v: Vec<Complex32> = (0..h).map(|i| phase(i, h, view.shift[1])).collect();
        let amplitude = h_vox.powi(3) / (view.pixel * view.pixel * (w * h) as f32);
        // Even sizes: sample −len/2 also stands for +len/2; the average of
        // the two keeps the slice Hermitian, so the images are real.
        let aliases = |i: usize, len: usize| -> ([i64; 2], usize) {
            let s = signed(i, len);
            if len % 2 == 0 && s == -((len / 2) as i64) {
                ([s, -s], 2)
            } else {
                ([s, 0], 1)
            }
        };
        // The slice of a real volume is Hermitian, S(−k) = conj S(k), and so
        // is each output's: only half the samples are taken, the rest are
        // their mirror. A row or column that is its own mirror (0, and the
        // Nyquist one of an even size) is taken from its non-negative half.
        let own_mirror = |i: usize, len: usize| i == 0 || (len % 2 == 0 && i == len / 2);
        let taken = |i: usize, len: usize| signed(i, len) >= 0 || own_mirror(i, len);
        let rows: Vec<usize> = (0..h).filter(|&y| taken(y, h)).collect();
        // Per row taken: its samples' x and, for each, the outputs' values.
        let computed: Vec<(usize, Vec<usize>, Vec<Complex32>)> = rows
            .into_par_iter()
            .map(|y| {
                let (mut xs, mut values) = (Vec::with_capacity(w), Vec::with_capacity(w * mix.len()));
                let mut value = vec![Complex32::default(); self.count];
                let mut sum = vec![Complex32::default(); self.count];
                let mut scratch = vec![Complex32::default(); self.count];
                let mut plus = vec![Complex32::default(); self.count];
                let mut minus = vec![Complex32::default(); self.count];
                let (bs, nb) = aliases(y, h);
                for x in (0..w).filter(|&x| !own_mirror(y, h) || taken(x, w)) {
                    let (as_, na) = aliases(x, w);
                    sum.iter_mut().for_each(|c| *c = Complex32::default());
                    let mut any = false;
                    for &b in &bs[..nb] {
                        for &a in &as_[..na] {
                            let k = du * a as f32 + dv * b as f32;
                            if !self.sample(k, interp, &mut value, &mut scratch) {
                                continue;
                            }
                            any = true;
                            if let Some(c) = cue {
                                self.sample(k + dn, interp, &mut plus, &mut scratch);
                                self.sample(k - dn, interp, &mut minus, &mut scratch);
                                let d =
                                    Complex32::new(0.0, c.slope / (std::f32::consts::TAU * 2.0 * delta_f));
                                for s in c.first..self.count {
                                    value[s] = value[s] * c.front + (plus[s] - minus[s]) * d;
                                }
                            }
                            for (t, v) in sum.iter_mut().zip(&value) {
                                *t += v;
                            }
                        }
                    }
                    if !any {
                        continue;
                    }
                    // Each output's spectrum at this sample, moved by the shift.
                    let shift = phase_u[x] * phase_v[y] * (amplitude / (na * nb) as f32);
                    xs.push(x);
                    values.extend(mix.iter().map(|m| {
                        sum.iter().zip(m).fold(Complex32::default(), |acc, (v, w)| acc + v * w) * shift
                    }));
                }
                (y, xs, values)
            })
            .collect();
        let mut slices = vec![vec![Complex32::default(); w * h]; pairs];
        let i = Complex32::new(0.0, 1.0);
        for (y, xs, values) in computed {
            let my = (h - y) % h;
            for (x, outputs) in xs.into_iter().zip(values.chunks(mix.len())) {
                let mx = (w - x) % w;
                for (p, slice) in slices.iter_mut().enumerate() {
                    let re = outputs[2 * p];
                    let im = outputs.get(2 * p + 1).copied().unwrap_or_default();
                    slice[x + w * y] = re + i * im;
                    slice[mx + w * my] = re.conj() + i * im.conj();
                }
            }
        }
        let (fw, fh) = (plans.get(w), plans.get(h));
        let mut images = Vec::with_capacity(mix.len());
        let mut worst_imaginary = 0.0f32;
        for (p, mut slice) in slices.into_iter().enumerate() {
            inverse_2d(&mut slice, w, h, &*fw, &*fh);
            // ifftshift: sample x sits at offset x − w/2 from the centre.
            let (sx, sy): (Vec<usize>, Vec<usize>) = (
                (0..w).map(|x| (x + w - w / 2) % w).collect(),
                (0..h).map(|y| w * ((y + h - h / 2) % h)).collect(),
            );
            let shifted = || sy.iter().flat_map(|&row| sx.iter().map(move |&x| row + x));
            let re: Vec<f32> = shifted().map(|i| slice[i].re).collect();
            images.push(re);
            if 2 * p + 1 < mix.len() {
                images.push(shifted().map(|i| slice[i].im).collect());
            } else {
                worst_imaginary = shifted().map(|i| slice[i].im.abs()).fold(worst_imaginary, f32::max);
            }
        }
        Projection { images, worst_imaginary }
    }
}

/// Unnormalised inverse 2D FFT of a `w × h` array (x fastest), in place.
pub fn inverse_2d(data: &mut [Complex32], w: usize, h: usize, fw: &dyn Fft<f32>, fh: &dyn Fft<f32>) {
    fw.process(data);
    let mut t = vec![Complex32::default(); w * h];
    for y in 0..h {
        for x in 0..w {
            t[y + h * x] = data[x + w * y];
        }
    }
    fh.process(&mut t);
    for y in 0..h {
        for x in 0..w {
            data[x + w * y] = t[y + h * x];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::ScalarGrid;

    fn spectra_of(vols: &[&ScalarGrid], padding: usize, premultiply: Option<Interpolation>) -> Spectra {
        stored(vols, padding, premultiply, Precision::Full)
    }

    fn stored(
        vols: &[&ScalarGrid],
        padding: usize,
        premultiply: Option<Interpolation>,
        precision: Precision,
    ) -> Spectra {
        let d = vols[0].dims();
        Spectra::build(
            d,
            padded_size(d, [padding as f32; 3]),
            vols[0].voxel_size() as f32,
            vols.len(),
            padding,
            premultiply,
            precision,
            |s, out: &mut [f32]| out.copy_from_slice(vols[s].data()),
        )
        .unwrap()
    }

    #[test]
    fn bfloat16_rounds_to_nearest_even_and_keeps_f32s_range() {
        for x in [1.0f32, -3.5, 2f32.powi(-100), 3.0 * 2f32.powi(120), 0.0, -0.0] {
            assert_eq!(HalfComplex::new(Complex32::new(x, -x)).get(), Complex32::new(x, -x), "{x} is exact");
        }
        // 1 + 2⁻⁸ lies halfway between 1 and 1 + 2⁻⁷: it goes to the even one (1).
        let halfway = 1.0 + 2f32.powi(-8);
        assert_eq!(HalfComplex::new(Complex32::new(halfway, 0.0)).get().re, 1.0);
        let x = 1.0 + 3.0 * 2f32.powi(-8);
        assert_eq!(HalfComplex::new(Complex32::new(x, 0.0)).get().re, 1.0 + 2f32.powi(-6));
        for i in 0..1000 {
            let x = (i as f32 * 0.7297).sin() * 10f32.powi(i % 40 - 20);
            let y = HalfComplex::new(Complex32::new(0.0, x)).get().im;
            assert!((y - x).abs() <= x.abs() * 2f32.powi(-8), "{x} → {y}");
        }
    }

    #[test]
    fn half_precision_images_are_within_three_parts_in_a_thousand_of_full() {
        let (a, b) = (blob(24, 12.0), volume([24, 24, 24]));
        let (full, half) =
            (stored(&[&a, &b], 2, None, Precision::Full), stored(&[&a, &b], 2, None, Precision::Half));
        assert_eq!(half.bytes() * 2, full.bytes());
        let (u, v) = (Vec3::new(0.6, 0.8, 0.0), Vec3::new(-0.32, 0.24, 0.9165).normalize());
        let v = (v - u * u.dot(v)).normalize();
        let plans = Plans::default();
        let mix = [vec![1.0, 0.0], vec![0.0, 1.0], vec![0.7, -0.4]];
        let (f, h) = [&full, &half]
            .map(|s| s.project(&view(u, v, 64, 64, 0.8), &mix, Interpolation::Tricubic, None, &plans))
            .into();
        for (o, (x, y)) in f.images.iter().zip(&h.images).enumerate() {
            let rms = (x.iter().map(|v| v * v).sum::<f32>() / x.len() as f32).sqrt();
            let diff = (x.iter().zip(y).map(|(p, q)| (p - q).powi(2)).sum::<f32>() / x.len() as f32).sqrt();
            // Parseval: ~0.16% RMS per value, about the same share of the image.
            assert!(diff <= 3e-3 * rms, "output {o}: RMS difference {diff}, image RMS {rms}");
        }
    }

    fn volume(dims: [usize; 3]) -> ScalarGrid {
        let data = (0..dims.iter().product::<usize>()).map(|i| ((i * 7919) % 13) as f32 * 0.1).collect();
        ScalarGrid::from_vec(dims, 0.5, [0.0; 3], data).unwrap()
    }

    fn view(u: Vec3, v: Vec3, width: usize, height: usize, pixel: f32) -> View {
        View { u, v, width, height, pixel, shift: [0.0, 0.0] }
    }

    /// Brute force: h·Σ along the third axis at each (u, v) pixel, the
    /// volume's centre voxel at pixel (w/2, h/2).
    fn line_sums(vol: &ScalarGrid, w: usize, h: usize, uaxis: usize, vaxis: usize) -> Vec<f32> {
        let d = vol.dims();
        let mut img = vec![0.0f32; w * h];
        for k in 0..d[2] {
            for j in 0..d[1] {
                for i in 0..d[0] {
                    let p = [i, j, k];
                    let x = p[uaxis] + w / 2 - d[uaxis] / 2;
                    let y = p[vaxis] + h / 2 - d[vaxis] / 2;
                    img[x + w * y] += vol.voxel_size() as f32 * vol.data()[vol.index(i, j, k)];
                }
            }
        }
        img
    }

    fn max_error(a: &[f32], b: &[f32]) -> f32 {
        a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
    }

    #[test]
    fn smooth_sizes_have_only_small_prime_factors() {
        assert_eq!(smooth_size(7), 8);
        assert_eq!(smooth_size(11), 12);
        assert_eq!(smooth_size(97), 100);
        assert_eq!(smooth_size(256), 256);
    }

    #[test]
    fn kernel_responses_match_their_closed_forms() {
        let sinc = |x: f64| {
            if x == 0.0 {
                1.0
            } else {
                (std::f64::consts::PI * x).sin() / (std::f64::consts::PI * x)
            }
        };
        for nu in [0.0, 0.1, 0.25, 0.5] {
            assert!((Interpolation::Nearest.response(nu) - sinc(nu)).abs() < 1e-6, "{nu}");
            assert!((Interpolation::Trilinear.response(nu) - sinc(nu).powi(2)).abs() < 1e-6, "{nu}");
        }
        assert!((Interpolation::Trilinear.response(0.5) - 0.405).abs() < 1e-3);
        assert!((Interpolation::Tricubic.response(0.0) - 1.0).abs() < 1e-6);
        // The cubic passes more of the band than the triangle.
        assert!(Interpolation::Tricubic.response(0.5) > Interpolation::Trilinear.response(0.5));
    }

    #[test]
    fn axis_views_equal_the_line_sums_for_odd_even_and_prime_sizes() {
        for dims in [[8, 8, 8], [7, 7, 7], [5, 6, 7], [11, 4, 9]] {
            let vol = volume(dims);
            for padding in [1, 2] {
                let s = spectra_of(&[&vol], padding, None);
                let plans = Plans::default();
                for (u, v, ua, va) in
                    [(Vec3::X, Vec3::Y, 0, 1), (Vec3::Y, Vec3::Z, 1, 2), (Vec3::X, Vec3::Z, 0, 2)]
                {
                    let (w, h) = (s.n[ua], s.n[va]);
                    let want = line_sums(&vol, w, h, ua, va);
                    let peak = want.iter().cloned().fold(0.0, f32::max);
                    for interp in Interpolation::ALL {
                        let p = s.project(&view(u, v, w, h, 0.5), &[vec![1.0]], interp, None, &plans);
                        let err = max_error(&p.images[0], &want);
                        assert!(
                            err <= 1e-5 * peak.max(1.0),
                            "{dims:?} pad {padding} {u:?} {v:?} {interp:?}: {err}"
                        );
                        assert!(
                            p.worst_imaginary <= 1e-5 * peak.max(1.0),
                            "imaginary part {}",
                            p.worst_imaginary
                        );
                    }
                }
            }
        }
    }

    /// Brute force for any view: march each sample's ray through the
    /// trilinearly interpolated volume (zero outside) in steps of h/8.
    fn ray_marched(vol: &ScalarGrid, w: usize, h: usize, u: Vec3, v: Vec3) -> Vec<f32> {
        let d = vol.dims();
        let hv = vol.voxel_size() as f32;
        let n = u.cross(v);
        let at = |p: Vec3| -> f32 {
            let q = p + Vec3::new((d[0] / 2) as f32, (d[1] / 2) as f32, (d[2] / 2) as f32);
            let f = q.floor();
            let t = q - f;
            let mut s = 0.0;
            for c in 0..8 {
                let o = [c & 1, (c >> 1) & 1, (c >> 2) & 1];
                let idx = [f.x as i64 + o[0] as i64, f.y as i64 + o[1] as i64, f.z as i64 + o[2] as i64];
                if (0..3).all(|a| idx[a] >= 0 && idx[a] < d[a] as i64) {
                    let wt = (0..3).map(|a| if o[a] == 1 { t[a] } else { 1.0 - t[a] }).product::<f32>();
                    s += wt * vol.data()[vol.index(idx[0] as usize, idx[1] as usize, idx[2] as usize)];
                }
            }
            s
        };
        let reach = d.iter().copied().max().unwrap() as f32 * 2.0;
        (0..w * h)
            .map(|p| {
                let (x, y) = ((p % w) as f32 - (w / 2) as f32, (p / w) as f32 - (h / 2) as f32);
                let steps = (reach * 8.0) as usize;
                let sum: f32 =
                    (0..steps).map(|s| at(u * x + v * y + n * (-reach / 2.0 + (s as f32 + 0.5) / 8.0))).sum();
                sum * hv / 8.0
            })
            .collect()
    }

    fn blob(n: usize, sigma2: f32) -> ScalarGrid {
        let c = (n / 2) as f32;
        let data = (0..n * n * n)
            .map(|i| {
                let p =
                    Vec3::new((i % n) as f32, ((i / n) % n) as f32, (i / (n * n)) as f32) - Vec3::splat(c);
                (-(p.length_squared()) / sigma2).exp()
            })
            .collect();
        ScalarGrid::from_vec([n; 3], 1.0, [0.0; 3], data).unwrap()
    }

    #[test]
    fn oblique_views_match_the_ray_marched_and_the_exact_line_integral() {
        // A smooth, well-sampled Gaussian (σ = √6 voxels): its exact
        // projection is √(πσ²)·e^{−r²/σ²} (r: the ray's distance from the
        // centre), and the ray march of the trilinear grid is near it.
        let (size, s2) = (16, 6.0f32);
        let vol = blob(size, s2);
        let dir = Vec3::new(0.3, -0.5, 0.81).normalize();
        let u = dir.any_orthonormal_vector();
        let v = dir.cross(u);
        let plans = Plans::default();
        let mut failed = Vec::new();
        // Bounds on the error against the ray march (the test) and
        // the exact integral: each measured (printed) with ~1.5× room. The
        // ray march reconstructs the grid trilinearly, the spectrum is the
        // band-limited volume's: on this blob they differ by ~5% at the
        // peak, which is most of the error against the march.
        for (padding, interp, premultiply, bound_march, bound_exact) in [
            (1, Interpolation::Nearest, false, 0.13, 0.21),
            (1, Interpolation::Trilinear, false, 0.05, 0.055),
            (1, Interpolation::Trilinear, true, 0.1, 0.03),
            (1, Interpolation::Tricubic, false, 0.07, 0.011),
            (1, Interpolation::Tricubic, true, 0.075, 0.01),
            (2, Interpolation::Nearest, false, 0.06, 0.062),
            (2, Interpolation::Trilinear, false, 0.066, 0.016),
            (2, Interpolation::Trilinear, true, 0.08, 0.006),
            (2, Interpolation::Tricubic, true, 0.08, 0.001),
        ] {
            let s = spectra_of(&[&vol], padding, premultiply.then_some(interp));
            let side = s.n[0];
            let p = s.project(&view(u, v, side, side, 1.0), &[vec![1.0]], interp, None, &plans);
            let march = ray_marched(&vol, side, side, u, v);
            let exact: Vec<f32> = (0..side * side)
                .map(|i| {
                    let (x, y) =
                        ((i % side) as f32 - (side / 2) as f32, (i / side) as f32 - (side / 2) as f32);
                    (std::f32::consts::PI * s2).sqrt() * (-(x * x + y * y) / s2).exp()
                })
                .collect();
            let peak = exact.iter().cloned().fold(0.0, f32::max);
            let (em, ee) = (max_error(&p.images[0], &march) / peak, max_error(&p.images[0], &exact) / peak);
            println!(
                "padding {padding} {:9} premultiplied {premultiply:5}: max error {em:.4} (ray march), \
                 {ee:.4} (exact) of the peak; |imaginary| {:.1e}",
                interp.name(),
                p.worst_imaginary / peak
            );
            if em >= bound_march || ee >= bound_exact {
                failed.push(format!("padding {padding} {interp:?} premultiplied {premultiply}: {em} {ee}"));
            }
            assert!(p.worst_imaginary < 1e-5 * peak, "imaginary part {}", p.worst_imaginary);
        }
        let march_vs_exact = {
            let side = 16;
            let march = ray_marched(&vol, side, side, u, v);
            let exact_peak = (std::f32::consts::PI * s2).sqrt();
            (march.iter().cloned().fold(0.0, f32::max) - exact_peak).abs() / exact_peak
        };
        println!("ray march against exact at the peak: {march_vs_exact:.4}");
        assert!(failed.is_empty(), "{failed:?}");
    }

    #[test]
    fn finer_pixels_and_shifts_move_and_magnify_the_image() {
        // Pixels of h/2 and a centre shifted by (1.5, −2) voxels: the image
        // is the band-limited projection, so compare with the ray march of
        // the same (smooth) blob sampled at those points.
        let vol = blob(16, 8.0);
        let s = spectra_of(&[&vol], 2, Some(Interpolation::Tricubic));
        let (u, v) = (Vec3::X, Vec3::Y);
        let mut vw = view(u, v, 64, 64, 0.5);
        vw.shift = [1.5, -2.0];
        let p = s.project(&vw, &[vec![1.0]], Interpolation::Tricubic, None, &Plans::default());
        let peak = p.images[0].iter().cloned().fold(0.0, f32::max);
        // Peak of the projected Gaussian: √(π·σ²)·1 at the shifted centre.
        let want_peak = (std::f32::consts::PI * 8.0).sqrt();
        assert!((peak - want_peak).abs() < 0.01 * want_peak, "{peak} vs {want_peak}");
        let at = |x: usize, y: usize| p.images[0][x + 64 * y];
        // The centre moved to sample (32 + 3, 32 − 4).
        let (mut best, mut bx, mut by) = (0.0, 0, 0);
        for y in 0..64 {
            for x in 0..64 {
                if at(x, y) > best {
                    (best, bx, by) = (at(x, y), x, y);
                }
            }
        }
        assert_eq!((bx, by), (35, 28));
    }

    #[test]
    fn projection_is_linear_and_weighting_in_frequency_equals_weighting_images() {
        let a = volume([9, 8, 7]);
        let b = ScalarGrid::from_vec(
            [9, 8, 7],
            0.5,
            [0.0; 3],
            (0..504).map(|i| ((i * 31) % 17) as f32 * 0.05).collect(),
        )
        .unwrap();
        let sum = ScalarGrid::from_vec(
            [9, 8, 7],
            0.5,
            [0.0; 3],
            a.data().iter().zip(b.data()).map(|(x, y)| 0.7 * x - 1.3 * y).collect(),
        )
        .unwrap();
        let dir = Vec3::new(-0.2, 0.6, 0.77).normalize();
        let u = dir.any_orthonormal_vector();
        let v = dir.cross(u);
        let plans = Plans::default();
        for padding in [1, 2] {
            let both = spectra_of(&[&a, &b], padding, None);
            let of_sum = spectra_of(&[&sum], padding, None);
            let vw = view(u, v, 20, 18, 0.4);
            for interp in Interpolation::ALL {
                // Outputs: a, b, and the weighted sum — three images from
                // one slice and two inverse FFTs.
                let p = both.project(
                    &vw,
                    &[vec![1.0, 0.0], vec![0.0, 1.0], vec![0.7, -1.3]],
                    interp,
                    None,
                    &plans,
                );
                let s = of_sum.project(&vw, &[vec![1.0]], interp, None, &plans);
                let peak = s.images[0].iter().map(|x| x.abs()).fold(0.0, f32::max);
                for i in 0..p.images[0].len() {
                    let after = 0.7 * p.images[0][i] - 1.3 * p.images[1][i];
                    // The render of the sum is the sum of the renders...
                    assert!(
                        (s.images[0][i] - after).abs() <= 1e-4 * peak,
                        "pad {padding} {interp:?} sample {i}"
                    );
                    // ...and weighting slices before the inverse FFT equals
                    // weighting the images after it.
                    assert!(
                        (p.images[2][i] - after).abs() <= 1e-4 * peak,
                        "pad {padding} {interp:?} sample {i}"
                    );
                }
                assert!(p.worst_imaginary <= 1e-5 * peak, "imaginary part {}", p.worst_imaginary);
            }
        }
    }

    #[test]
    fn the_linear_depth_cue_equals_weighting_the_volume_by_depth() {
        // Cue 1 − 0.04·s (s: voxels along the view from the centre) applied
        // in frequency space, against the projection of the cued volume.
        // Off the rotation centre: a blob centred on a ray has no first
        // moment along it, and the cue would change nothing.
        let vol = {
            let data = (0..16 * 16 * 16)
                .map(|i| {
                    let p = Vec3::new((i % 16) as f32, ((i / 16) % 16) as f32, (i / 256) as f32);
                    (-(p - Vec3::new(10.0, 6.0, 11.0)).length_squared() / 4.0).exp()
                })
                .collect();
            ScalarGrid::from_vec([16; 3], 1.0, [0.0; 3], data).unwrap()
        };
        let dir = Vec3::new(0.2, 0.4, 0.89).normalize();
        let u = dir.any_orthonormal_vector();
        let v = dir.cross(u);
        let c = Vec3::splat(8.0);
        let cued = ScalarGrid::from_vec(
            [16; 3],
            1.0,
            [0.0; 3],
            vol.data()
                .iter()
                .enumerate()
                .map(|(i, f)| {
                    let p = Vec3::new((i % 16) as f32, ((i / 16) % 16) as f32, (i / 256) as f32) - c;
                    f * (1.0 - 0.04 * p.dot(dir))
                })
                .collect(),
        )
        .unwrap();
        let plans = Plans::default();
        let vw = view(u, v, 32, 32, 1.0);
        let cue = LinearCue { front: 1.0, slope: -0.04, first: 0 };
        let s = spectra_of(&[&vol], 2, None);
        let got = s.project(&vw, &[vec![1.0]], Interpolation::Tricubic, Some(cue), &plans);
        let want =
            spectra_of(&[&cued], 2, None).project(&vw, &[vec![1.0]], Interpolation::Tricubic, None, &plans);
        let plain = s.project(&vw, &[vec![1.0]], Interpolation::Tricubic, None, &plans);
        let peak = want.images[0].iter().cloned().fold(0.0, f32::max);
        let err = max_error(&got.images[0], &want.images[0]) / peak;
        let effect = max_error(&plain.images[0], &want.images[0]) / peak;
        println!("linear cue: error {err:.2e} of the peak; the cue itself changes the image by {effect:.2e}");
        assert!(err < 0.1 * effect, "cue error {err} against its effect {effect}");
        assert!(got.worst_imaginary < 1e-4 * peak);
    }
}
