//! A direct Poisson solve for a box periodic along x and y and bounded
//! along z: the 7-point operator's Fourier modes across x and y do not
//! couple, so a 2D FFT of each layer leaves one tridiagonal system along z
//! per mode, solved exactly (Hockney 1965, "A fast direct solution of
//! Poisson's equation using Fourier analysis", J. ACM 12). The pressure
//! projection's sub-lattices of a cloudscape with periodic sides are such
//! boxes (docs/conventions.md, Pressure projection).
//!
//! The operator is [`super::poisson`]'s: K = −Δ in conservative form, with
//! unit weights and conductances along the periodic axes (a periodic axis
//! has no ends), so the mode (kx, ky) sees K as the z axis's own tridiagonal
//! operator plus (λx + λy)·W_z, λ = 2 − 2·cos(2πk/n). Each line is solved by
//! the Thomas algorithm, stable without pivoting because the matrix is
//! diagonally dominant. When nothing fixes p anywhere the (0, 0) mode is
//! singular; it is solved with its first cell pinned to 0 and the caller
//! removes the weighted mean.
//!
//! The FFTs (rustfft) work on whole layers, the tridiagonal solves on
//! fixed chunks of a layer's modes, each independent of the others and in
//! parallel: results are bit-identical for any number of threads.

use std::sync::Arc;

use cumulus_fft::{Fft, Planner};
use rayon::prelude::*;
use rustfft::num_complex::Complex32;

/// The z axis of the box: per cell its weight, its conductances to the
/// cells below and above (0 past an end) and its coupling to a fixed p = 0.
pub struct ZAxis {
    pub weight: Vec<f32>,
    pub below: Vec<f32>,
    pub above: Vec<f32>,
    pub sink: Vec<f32>,
}

/// The solver for one box: its FFT plans and each mode's λx + λy.
pub struct Direct {
    dims: [usize; 3],
    z: ZAxis,
    /// λx + λy of mode (kx, ky), stored ky-major like the transformed
    /// layers (mode index kx·ny + ky).
    lambda: Vec<f32>,
    forward: [Arc<dyn Fft<f32>>; 2],
    inverse: [Arc<dyn Fft<f32>>; 2],
    /// No fixed p = 0 anywhere: mode (0, 0) is defined up to a constant.
    singular: bool,
    /// The largest scratch the plans ask for: none for many lengths (64,
    /// the bench's, among them), and then a solve allocates none for it.
    fft_len: usize,
}

/// Work vectors, reused from solve to solve.
#[derive(Default)]
pub struct Workspace {
    /// The box's layers, transformed.
    layers: Vec<Complex32>,
    /// The Thomas algorithm's modified upper diagonal, laid out as `layers`.
    upper: Vec<f32>,
    /// Each layer in row order on its way to and from Fourier space.
    rows: Vec<Complex32>,
}

impl Workspace {
    /// f32 values this workspace holds.
    pub fn len(&self) -> usize {
        2 * (self.layers.len() + self.rows.len()) + self.upper.len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

impl Direct {
    pub fn new(dims: [usize; 3], z: ZAxis) -> Direct {
        let [nx, ny, nz] = dims;
        assert!(nx > 0 && ny > 0 && nz > 0 && z.weight.len() == nz);
        let eigen = |n: usize, k: usize| 2.0 - 2.0 * (2.0 * std::f64::consts::PI * k as f64 / n as f64).cos();
        let lambda = (0..nx * ny).map(|m| (eigen(nx, m / ny) + eigen(ny, m % ny)) as f32).collect();
        let mut planner = Planner::new();
        let singular = z.sink.iter().all(|s| *s == 0.0);
        let forward = [planner.forward(nx), planner.forward(ny)];
        let inverse = [planner.inverse(nx), planner.inverse(ny)];
        let fft_len = forward.iter().chain(&inverse).map(|p| p.get_inplace_scratch_len()).max().unwrap_or(0);
        Direct { dims, lambda, forward, inverse, z, singular, fft_len }
    }

    /// f32 values of a [`Workspace`] for this box.
    pub fn workspace_len(&self) -> usize {
        5 * self.dims.iter().product::<usize>()
    }

    /// Solves K·p = −W·(f − f̄) exactly (to rounding) into `p`, where f̄ is
    /// f's weighted mean if the box is singular (0 otherwise), and then
    /// gives p weighted mean 0 if it is; likewise `second`, if given, in
    /// the same pass. Two boxes go through at once as the real and
    /// imaginary parts of one complex problem: K is real, so the two do not
    /// mix, and the transforms and line solves are shared. Returns each
    /// problem's f̄ and max |f − f̄| (the residual of p = 0).
    ///
    /// Both means are taken in Fourier space: a layer's mode (0, 0) is its
    /// sum. f̄ comes from the layers' sums (in f64, while the layers are
    /// read), and mode (0, 0) of the right-hand side is then set to −w·(sum
    /// − nx·ny·f̄) exactly; p's weighted mean is taken off mode (0, 0) before
    /// the inverse transform. Neither needs a pass of its own.
    pub fn solve(
        &self,
        ws: &mut Workspace,
        f: &[f32],
        p: &mut [f32],
        second: Option<(&[f32], &mut [f32])>,
    ) -> [(f32, f32); 2] {
        let [nx, ny, nz] = self.dims;
        let layer = nx * ny;
        let cells = layer * nz;
        let (f2, p2) = second.unzip();
        assert!(f.len() == cells && p.len() == cells);
        assert!(f2.is_none_or(|f| f.len() == cells) && p2.as_ref().is_none_or(|p| p.len() == cells));
        ws.layers.resize(cells, Complex32::default());
        ws.upper.resize(cells, 0.0);
        ws.rows.resize(cells, Complex32::default());
        // Per task (an empty Vec, no allocation, where no scratch is asked).
        let scratch = || vec![Complex32::default(); self.fft_len];
        // Each layer to Fourier space: rows along x, then (transposed) along
        // y; on the way, each problem's layer sum (f64) and range.
        let (fx, fy) = (&self.forward[0], &self.forward[1]);
        let Workspace { layers, upper, rows } = ws;
        let wz = &self.z.weight;
        let tasks = layers.par_chunks_mut(layer).zip(rows.par_chunks_mut(layer)).enumerate();
        let sums: Vec<[LayerSum; 2]> = tasks
            .map_init(scratch, |fft, (k, (out, rows))| {
                let a = &f[layer * k..layer * (k + 1)];
                let mut sum = [LayerSum::default(); 2];
                let w = wz[k];
                match f2 {
                    Some(f2) => {
                        let b = &f2[layer * k..layer * (k + 1)];
                        for ((c, &u), &v) in rows.iter_mut().zip(a).zip(b) {
                            *c = Complex32::new(-w * u, -w * v);
                            sum[0].add(u);
                            sum[1].add(v);
                        }
                    }
                    None => {
                        for (c, &u) in rows.iter_mut().zip(a) {
                            *c = Complex32::new(-w * u, 0.0);
                            sum[0].add(u);
                        }
                    }
                }
                fx.process_with_scratch(rows, fft);
                transpose(rows, out, nx, ny);
                fy.process_with_scratch(out, fft);
                sum
            })
            .collect();
        // f̄ = Σ w·sum / (nx·ny·Σ w), and mode (0, 0) of each layer the exact
        // −w·(sum − nx·ny·f̄).
        let total_weight: f64 = wz.iter().map(|&w| w as f64).sum();
        let mean = |i: usize| {
            if !self.singular {
                return 0.0;
            }
            let s: f64 = sums.iter().zip(wz).map(|(s, &w)| w as f64 * s[i].sum).sum();
            s / (layer as f64 * total_weight)
        };
        let means = [mean(0), mean(1)];
        for (k, s) in sums.iter().enumerate() {
            let zero = |i: usize| (-(wz[k] as f64) * (s[i].sum - layer as f64 * means[i])) as f32;
            layers[layer * k] = Complex32::new(zero(0), if f2.is_some() { zero(1) } else { 0.0 });
        }
        // Each mode's line along z, solved for many modes at once (a layer
        // holds every mode): the modes in fixed chunks, in parallel.
        let chunk = layer.div_ceil(MODE_CHUNKS);
        let mut parts: Vec<Vec<(&mut [Complex32], &mut [f32])>> =
            (0..layer.div_ceil(chunk)).map(|_| Vec::with_capacity(nz)).collect();
        for (x, u) in layers.chunks_mut(layer).zip(upper.chunks_mut(layer)) {
            for (part, xu) in parts.iter_mut().zip(x.chunks_mut(chunk).zip(u.chunks_mut(chunk))) {
                part.push(xu);
            }
        }
        parts.into_par_iter().enumerate().for_each(|(c, mut lines)| self.thomas(chunk * c, &mut lines));
        if self.singular {
            // A layer's p sums to its mode (0, 0) (the inverse transform is
            // scaled by 1/(nx·ny) below): p's weighted mean off every layer.
            let (mut re, mut im) = (0.0f64, 0.0f64);
            for (k, &w) in wz.iter().enumerate() {
                re += w as f64 * layers[layer * k].re as f64;
                im += w as f64 * layers[layer * k].im as f64;
            }
            let shift = Complex32::new((re / total_weight) as f32, (im / total_weight) as f32);
            for k in 0..nz {
                layers[layer * k] -= shift;
            }
        }
        // And back: along y, transposed back, along x; the real (and
        // imaginary) part over nx·ny.
        let (ix, iy) = (&self.inverse[0], &self.inverse[1]);
        let scale = 1.0 / layer as f32;
        let second_out = p2.map(|p| p.par_chunks_mut(layer));
        let inverse = |fft: &mut Vec<Complex32>, modes: &mut [Complex32], rows: &mut [Complex32]| {
            iy.process_with_scratch(modes, fft);
            transpose(modes, rows, ny, nx);
            ix.process_with_scratch(rows, fft);
        };
        let tasks = layers.par_chunks_mut(layer).zip(rows.par_chunks_mut(layer)).zip(p.par_chunks_mut(layer));
        match second_out {
            Some(p2) => tasks.zip(p2).for_each_init(scratch, |fft, (((modes, rows), p), p2)| {
                inverse(fft, modes, rows);
                for ((a, b), c) in p.iter_mut().zip(p2.iter_mut()).zip(rows.iter()) {
                    (*a, *b) = (c.re * scale, c.im * scale);
                }
            }),
            None => tasks.for_each_init(scratch, |fft, ((modes, rows), p)| {
                inverse(fft, modes, rows);
                p.iter_mut().zip(rows.iter()).for_each(|(v, c)| *v = c.re * scale);
            }),
        }
        let worst = |i: usize| {
            let (lo, hi) = sums
                .iter()
                .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), s| (lo.min(s[i].min), hi.max(s[i].max)));
            let m = means[i] as f32;
            // max |f − f̄| is at f's largest or smallest value (rounding is
            // monotonic, so these are the same bits as a pass over f).
            if lo > hi {
                0.0
            } else {
                (hi - m).max(m - lo)
            }
        };
        [(means[0] as f32, worst(0)), (means[1] as f32, if f2.is_some() { worst(1) } else { 0.0 })]
    }

    /// (K_z + λ·W_z)·x = d along z for the modes `first..` that `layers`
    /// hold (one slice per layer, with the Thomas algorithm's modified upper
    /// diagonal beside it), in place. Mode 0 of a singular box has x = 0 in
    /// the first layer and drops its first equation.
    fn thomas(&self, first: usize, layers: &mut [(&mut [Complex32], &mut [f32])]) {
        let ZAxis { weight, below, above, sink } = &self.z;
        let n = layers.len();
        let pinned = first == 0 && self.singular;
        for k in 0..n {
            let (lower, w, diagonal) = (-below[k], weight[k], below[k] + above[k] + sink[k]);
            let (done, rest) = layers.split_at_mut(k);
            let (x, upper) = &mut rest[0];
            let lambda = &self.lambda[first..first + x.len()];
            let inverse = |pivot: f32| if pivot != 0.0 { 1.0 / pivot } else { 0.0 };
            if let Some((xb, ub)) = done.last() {
                // The lower diagonal (−below) eliminated; x holds d'.
                for m in 0..x.len() {
                    let inv = inverse(lambda[m] * w + diagonal - lower * ub[m]);
                    upper[m] = -above[k] * inv;
                    x[m] = (x[m] - xb[m] * lower) * inv;
                }
            } else {
                for m in 0..x.len() {
                    let inv = inverse(lambda[m] * w + diagonal);
                    upper[m] = -above[k] * inv;
                    x[m] *= inv;
                }
            }
            if pinned && k == 0 {
                // A zero pivot only where the line itself is singular (caught
                // here); `inverse` keeps rounding from making a NaN.
                x[0] = Complex32::default();
                upper[0] = 0.0;
            }
        }
        for k in (0..n.saturating_sub(1)).rev() {
            let (head, tail) = layers.split_at_mut(k + 1);
            let ((x, upper), (next, _)) = (&mut head[k], &tail[0]);
            for m in 0..x.len() {
                x[m] -= next[m] * upper[m];
            }
        }
    }
}

/// One layer's sum (f64) and range, of one problem.
#[derive(Clone, Copy)]
struct LayerSum {
    sum: f64,
    min: f32,
    max: f32,
}

impl Default for LayerSum {
    fn default() -> LayerSum {
        LayerSum { sum: 0.0, min: f32::INFINITY, max: f32::NEG_INFINITY }
    }
}

impl LayerSum {
    #[inline(always)]
    fn add(&mut self, v: f32) {
        self.sum += v as f64;
        self.min = self.min.min(v);
        self.max = self.max.max(v);
    }
}

/// The modes of a layer fall into this many chunks, solved in parallel
/// (fixed, so the work per chunk never depends on the threads).
const MODE_CHUNKS: usize = 16;

/// `a` (rows of `width`, `height` of them) transposed into `out`.
fn transpose(a: &[Complex32], out: &mut [Complex32], width: usize, height: usize) {
    for (r, row) in a.chunks(width).enumerate().take(height) {
        for (c, v) in row.iter().enumerate() {
            out[r + height * c] = *v;
        }
    }
}
