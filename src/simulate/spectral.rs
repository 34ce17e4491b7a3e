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

use rayon::prelude::*;
use rustfft::num_complex::Complex32;
use rustfft::{Fft, FftPlanner};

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
        let mut planner = FftPlanner::<f32>::new();
        let singular = z.sink.iter().all(|s| *s == 0.0);
        let forward = [planner.plan_fft_forward(nx), planner.plan_fft_forward(ny)];
        let inverse = [planner.plan_fft_inverse(nx), planner.plan_fft_inverse(ny)];
        let fft_len = forward.iter().chain(&inverse).map(|p| p.get_inplace_scratch_len()).max().unwrap_or(0);
        Direct { dims, lambda, forward, inverse, z, singular, fft_len }
    }

    /// f32 values of a [`Workspace`] for this box.
    pub fn workspace_len(&self) -> usize {
        5 * self.dims.iter().product::<usize>()
    }

    /// Solves K·p = g exactly (to rounding) into `p`.
    pub fn solve(&self, ws: &mut Workspace, g: &[f32], p: &mut [f32]) {
        let [nx, ny, nz] = self.dims;
        let layer = nx * ny;
        let cells = layer * nz;
        assert!(g.len() == cells && p.len() == cells);
        ws.layers.resize(cells, Complex32::default());
        ws.upper.resize(cells, 0.0);
        ws.rows.resize(cells, Complex32::default());
        // Per task (an empty Vec, no allocation, where no scratch is asked).
        let scratch = || vec![Complex32::default(); self.fft_len];
        // Each layer to Fourier space: rows along x, then (transposed) along y.
        let (fx, fy) = (&self.forward[0], &self.forward[1]);
        let Workspace { layers, upper, rows } = ws;
        let tasks = layers.par_chunks_mut(layer).zip(g.par_chunks(layer)).zip(rows.par_chunks_mut(layer));
        tasks.for_each_init(scratch, |fft, ((out, g), rows)| {
            rows.iter_mut().zip(g).for_each(|(c, v)| *c = Complex32::new(*v, 0.0));
            fx.process_with_scratch(rows, fft);
            transpose(rows, out, nx, ny);
            fy.process_with_scratch(out, fft);
        });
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
        // And back: along y, transposed back, along x; the real part over nx·ny.
        let (ix, iy) = (&self.inverse[0], &self.inverse[1]);
        let scale = 1.0 / layer as f32;
        let tasks = layers.par_chunks_mut(layer).zip(p.par_chunks_mut(layer)).zip(rows.par_chunks_mut(layer));
        tasks.for_each_init(scratch, |fft, ((modes, p), rows)| {
            iy.process_with_scratch(modes, fft);
            transpose(modes, rows, ny, nx);
            ix.process_with_scratch(rows, fft);
            p.iter_mut().zip(rows.iter()).for_each(|(v, c)| *v = c.re * scale);
        });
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
