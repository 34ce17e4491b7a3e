//! A Poisson solver on a box of cells: Δp = f with the 7-point Laplacian in
//! sum form (`Σ_axes p(+1) + p(−1) − 2p`, no 1/6), solved by conjugate
//! gradients preconditioned with one multigrid V-cycle per iteration
//! (docs/conventions.md, Pressure projection) – or, for a box periodic
//! along x and y, directly ([`super::spectral`]).
//!
//! Each end of an axis says what stands in for the missing neighbour
//! ([`End`]), or the axis is periodic. Written in conservative form —
//! multiplied by a cell weight that halves a cell at a mirror end — the
//! operator is symmetric, and its coefficients are separable: a face's
//! conductance and a cell's weight are products of one number per axis.
//! The whole multigrid hierarchy is then a few short arrays per axis:
//!
//! - a coarse cell is a block of up to 2 cells per axis (an axis of one
//!   cell stays one cell), so any size coarsens down to a single cell;
//! - its weight is the sum of its cells' weights, the conductance between
//!   two blocks the fine face's divided by 2 (area over distance, the
//!   coarse operator a rediscretisation: half the Galerkin product of
//!   piecewise-constant transfers), its coupling to a fixed p = 0 likewise;
//! - restriction sums a block's residuals, prolongation copies a block's
//!   correction to its cells (each the other's transpose);
//! - the smoother is damped Jacobi (ω = 6/7, the best smoothing factor
//!   for the 3D 7-point stencil), two sweeps before and after: the V-cycle
//!   is a fixed symmetric linear operator, as conjugate gradients need.
//!
//! Without a fixed p = 0 anywhere the problem is singular up to a
//! constant: the right-hand side loses its weighted mean (what makes it
//! solvable) and the solution is returned with weighted mean 0.
//!
//! Every pass writes each cell from its inputs alone (slabs in parallel);
//! sums are taken per slab in f64 and then over slabs in order, so results
//! are bit-identical for any number of threads.

use rayon::prelude::*;

/// What stands in for the neighbour past one end of an axis.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum End {
    /// The cell itself: no flux through the face half a cell out.
    Closed,
    /// The mirror image of the neighbour inside: no flux through the end
    /// cell's centre (the end cell is half a cell).
    Mirror,
    /// Zero: p is fixed at 0 one cell out.
    Zero,
    /// Minus the cell itself: p = 0 half a cell out.
    Antisymmetric,
}

/// The boundary of one axis.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Ends {
    Both(End, End),
    Periodic,
}

/// One axis of one level: per cell its weight, its conductances to the
/// neighbours before and after it and its coupling to a fixed p = 0.
#[derive(Clone, Debug)]
struct Axis {
    weight: Vec<f32>,
    /// Conductance from cell i to i+1; the last joins n−1 to 0 (periodic)
    /// or is 0.
    face: Vec<f32>,
    sink: Vec<f32>,
    /// The neighbours' indices; a missing one is any index with
    /// conductance 0.
    before: Vec<usize>,
    after: Vec<usize>,
}

impl Axis {
    fn new(n: usize, ends: Ends) -> Axis {
        let mut weight = vec![1.0f32; n];
        let mut face = vec![1.0f32; n];
        let mut sink = vec![0.0f32; n];
        face[n - 1] = 0.0;
        match ends {
            Ends::Periodic => {
                if n > 1 {
                    face[n - 1] = 1.0;
                }
            }
            Ends::Both(lo, hi) => {
                for (end, cell) in [(lo, 0), (hi, n - 1)] {
                    match end {
                        // On an axis of one cell p does not vary along it:
                        // a mirror is the cell itself.
                        End::Closed => {}
                        End::Mirror => {
                            if n > 1 {
                                weight[cell] *= 0.5;
                            }
                        }
                        End::Zero => sink[cell] += 1.0,
                        End::Antisymmetric => sink[cell] += 2.0,
                    }
                }
            }
        }
        Axis::from_parts(weight, face, sink)
    }

    fn from_parts(weight: Vec<f32>, face: Vec<f32>, sink: Vec<f32>) -> Axis {
        let n = weight.len();
        Axis {
            before: (0..n).map(|i| if i == 0 { n - 1 } else { i - 1 }).collect(),
            after: (0..n).map(|i| if i + 1 == n { 0 } else { i + 1 }).collect(),
            weight,
            face,
            sink,
        }
    }

    fn len(&self) -> usize {
        self.weight.len()
    }

    /// Blocks of two cells (the last may be one); an axis of one cell stays.
    fn coarsen(&self) -> Axis {
        let n = self.len();
        if n == 1 {
            return self.clone();
        }
        let m = n.div_ceil(2);
        let block = |v: &[f32], c: usize| v[2 * c] + if 2 * c + 1 < n { v[2 * c + 1] } else { 0.0 };
        let weight = (0..m).map(|c| block(&self.weight, c)).collect();
        let sink = (0..m).map(|c| 0.5 * block(&self.sink, c)).collect();
        let mut face: Vec<f32> =
            (0..m).map(|c| if c + 1 < m { 0.5 * self.face[2 * c + 1] } else { 0.0 }).collect();
        // The wrap face joins the last block to the first (within one block
        // on a one-block axis: no face).
        if m > 1 {
            face[m - 1] = 0.5 * self.face[n - 1];
        }
        Axis::from_parts(weight, face, sink)
    }

    #[inline(always)]
    fn conductances(&self, i: usize) -> (f32, f32) {
        (self.face[self.before[i]], self.face[i])
    }
}

struct Level {
    dims: [usize; 3],
    axes: [Axis; 3],
}

impl Level {
    fn cells(&self) -> usize {
        self.dims.iter().product()
    }

    /// Row `j` of slab `k`: the five rows of `p` its stencil reads and its
    /// y and z coefficients.
    #[inline(always)]
    fn row<'a>(&self, p: &'a [f32], j: usize, k: usize) -> (Rows<'a>, YzCoefficients) {
        let [nx, ny, _] = self.dims;
        let [_, ay, az] = &self.axes;
        let slab = nx * ny;
        let (yb, ya, zb, za) = (ay.before[j], ay.after[j], az.before[k], az.after[k]);
        let at = |r: usize| &p[r..r + nx];
        let rows = Rows {
            p: at(nx * j + slab * k),
            yb: at(nx * yb + slab * k),
            ya: at(nx * ya + slab * k),
            zb: at(nx * j + slab * zb),
            za: at(nx * j + slab * za),
        };
        (rows, self.yz(j, k))
    }

    /// Row `j` of slab `k`'s y and z coefficients.
    #[inline(always)]
    fn yz(&self, j: usize, k: usize) -> YzCoefficients {
        let [_, ay, az] = &self.axes;
        let ((cyb, cya), (czb, cza)) = (ay.conductances(j), az.conductances(k));
        YzCoefficients {
            cyb,
            cya,
            sy: ay.sink[j],
            czb,
            cza,
            sz: az.sink[k],
            wy: ay.weight[j],
            wz: az.weight[k],
        }
    }

    /// Calls `emit(n, (K·p)_n, K_nn)` for every cell of slab `k` (K = −Δ in
    /// conservative form); `n` counts from the slab's start.
    #[inline(always)]
    fn slab(&self, p: &[f32], k: usize, mut emit: impl FnMut(usize, f32, f32)) {
        let [nx, ny, _] = self.dims;
        let ax = &self.axes[0];
        for j in 0..ny {
            let (rows, yz) = self.row(p, j, k);
            let cell = |i: usize, emit: &mut dyn FnMut(usize, f32, f32)| {
                let (kp, diag) = kp_diag1(ax, &rows, &yz, i, ax.before[i], ax.after[i]);
                emit(nx * j + i, kp, diag);
            };
            let mut i = 0;
            // As in `jacobi_slab`: between the row's end cells four cells'
            // K·p and diagonal at once, lane by lane the scalar code's
            // operations in its order, then emitted one by one in order.
            #[cfg(target_arch = "x86_64")]
            if nx > 1 {
                use std::arch::x86_64::*;
                cell(0, &mut emit);
                i = 1;
                while i + 4 < nx {
                    let (mut kp4, mut diag4) = ([0f32; 4], [0f32; 4]);
                    // SAFETY: SSE is part of x86_64; the stores write arrays
                    // of 4.
                    unsafe {
                        let (kp, diag) = kp_diag4(ax, &rows, &yz, i);
                        _mm_storeu_ps(kp4.as_mut_ptr(), kp);
                        _mm_storeu_ps(diag4.as_mut_ptr(), diag);
                    }
                    for a in 0..4 {
                        emit(nx * j + i + a, kp4[a], diag4[a]);
                    }
                    i += 4;
                }
            }
            while i < nx {
                cell(i, &mut emit);
                i += 1;
            }
        }
    }

    /// One damped Jacobi sweep of slab `k`: [`Self::slab`]'s K·x and
    /// diagonal, then `x + ω·(g − K·x)/diag`, written into `out`. Between
    /// a row's two end cells (whose neighbours may wrap) the neighbours are
    /// i ± 1 and every per-axis number is a contiguous load, so there four
    /// cells go at once in SSE registers, each lane doing the scalar
    /// code's operations in its order: the same result bit for bit, at a
    /// fraction of the time of the sweep that dominates the projection.
    fn jacobi_slab(&self, x: &[f32], g: &[f32], k: usize, out: &mut [f32]) {
        let [nx, ny, _] = self.dims;
        let ax = &self.axes[0];
        let slab = nx * ny;
        for j in 0..ny {
            let (rows, yz) = self.row(x, j, k);
            let g_row = &g[nx * j + slab * k..nx * j + slab * k + nx];
            let o_row = &mut out[nx * j..nx * j + nx];
            let cell = |i: usize, ib: usize, ia: usize| -> f32 {
                let (kp, diag) = kp_diag1(ax, &rows, &yz, i, ib, ia);
                let c = rows.p[i];
                if diag > 0.0 {
                    c + OMEGA * (g_row[i] - kp) / diag
                } else {
                    c
                }
            };
            o_row[0] = cell(0, ax.before[0], ax.after[0]);
            if nx == 1 {
                continue;
            }
            let mut i = 1;
            #[cfg(target_arch = "x86_64")]
            {
                use std::arch::x86_64::*;
                while i + 4 < nx {
                    let (g4, o4) = (&g_row[i..i + 4], &mut o_row[i..i + 4]);
                    // SAFETY: SSE is part of x86_64; the load and the store
                    // stay within their slices of 4.
                    unsafe {
                        let (kp, diag) = kp_diag4(ax, &rows, &yz, i);
                        let c = _mm_loadu_ps(rows.p[i..i + 4].as_ptr());
                        let step = _mm_div_ps(
                            _mm_mul_ps(_mm_set1_ps(OMEGA), _mm_sub_ps(_mm_loadu_ps(g4.as_ptr()), kp)),
                            diag,
                        );
                        let new = _mm_add_ps(c, step);
                        let keep = _mm_cmpgt_ps(diag, _mm_setzero_ps());
                        let v = _mm_or_ps(_mm_and_ps(keep, new), _mm_andnot_ps(keep, c));
                        _mm_storeu_ps(o4.as_mut_ptr(), v);
                    }
                    i += 4;
                }
            }
            while i + 1 < nx {
                o_row[i] = cell(i, i - 1, i + 1);
                i += 1;
            }
            o_row[nx - 1] = cell(nx - 1, ax.before[nx - 1], ax.after[nx - 1]);
        }
    }

    /// [`Self::jacobi_slab`] from x = 0: the diagonal alone (the same
    /// arithmetic as [`kp_diag1`]'s, per row), and the same update with
    /// x = K·x = 0, so the result is the same bit for bit.
    fn first_jacobi_slab(&self, g: &[f32], k: usize, out: &mut [f32]) {
        let [nx, ny, _] = self.dims;
        let ax = &self.axes[0];
        let slab = nx * ny;
        for j in 0..ny {
            let yz = self.yz(j, k);
            let (tx, yz_diag) = (yz.wy * yz.wz, yz.diag());
            let g_row = &g[nx * j + slab * k..nx * j + slab * k + nx];
            for (i, o) in out[nx * j..nx * j + nx].iter_mut().enumerate() {
                let (cxb, cxa) = ax.conductances(i);
                let diag = tx * (cxb + cxa + ax.sink[i]) + ax.weight[i] * yz_diag;
                let (c, kp) = (0.0f32, 0.0f32);
                *o = if diag > 0.0 { c + OMEGA * (g_row[i] - kp) / diag } else { c };
            }
        }
    }

    /// The cell weight of cell n.
    #[inline(always)]
    fn weight(&self, n: usize) -> f32 {
        let [nx, ny, _] = self.dims;
        let [ax, ay, az] = &self.axes;
        ax.weight[n % nx] * ay.weight[(n / nx) % ny] * az.weight[n / (nx * ny)]
    }
}

/// A row's five neighbour rows: its own values (x ± 1 within it) and the
/// rows before and after it in y and z.
struct Rows<'a> {
    p: &'a [f32],
    yb: &'a [f32],
    ya: &'a [f32],
    zb: &'a [f32],
    za: &'a [f32],
}

/// The y and z conductances, sinks and weights, one number each for a row.
#[derive(Clone, Copy)]
struct YzCoefficients {
    cyb: f32,
    cya: f32,
    sy: f32,
    czb: f32,
    cza: f32,
    sz: f32,
    wy: f32,
    wz: f32,
}

impl YzCoefficients {
    /// The y and z part of the diagonal, before the cell's x weight.
    #[inline(always)]
    fn diag(&self) -> f32 {
        self.wz * (self.cyb + self.cya + self.sy) + self.wy * (self.czb + self.cza + self.sz)
    }
}

/// K·p and the diagonal of cell i of a row whose x neighbours are `ib`
/// and `ia` (i ± 1 inside; the wrap or any index with conductance 0 at
/// the ends).
#[inline(always)]
fn kp_diag1(ax: &Axis, rows: &Rows, yz: &YzCoefficients, i: usize, ib: usize, ia: usize) -> (f32, f32) {
    let YzCoefficients { cyb, cya, sy, czb, cza, sz, wy, wz } = *yz;
    let (cxb, cxa) = ax.conductances(i);
    let (wx, sx) = (ax.weight[i], ax.sink[i]);
    let tx = wy * wz;
    let c = rows.p[i];
    let kx = cxb * (c - rows.p[ib]) + cxa * (c - rows.p[ia]) + sx * c;
    let ky = cyb * (c - rows.yb[i]) + cya * (c - rows.ya[i]) + sy * c;
    let kz = czb * (c - rows.zb[i]) + cza * (c - rows.za[i]) + sz * c;
    let kp = tx * kx + wx * (wz * ky + wy * kz);
    let diag = tx * (cxb + cxa + sx) + wx * yz.diag();
    (kp, diag)
}

/// K·p and the diagonal of cells i..i+4 of a row, 0 < i and i + 4 < nx (so
/// the neighbours in x are i ± 1 and every per-axis number is a contiguous
/// load), each lane doing the scalar code's operations in its order: the
/// same result bit for bit as [`kp_diag1`].
///
/// # Safety
/// The CPU has SSE (every x86_64 does). Every load is of a slice checked
/// to hold the 4 (or 6) values it reads.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn kp_diag4(
    ax: &Axis,
    rows: &Rows,
    yz: &YzCoefficients,
    i: usize,
) -> (std::arch::x86_64::__m128, std::arch::x86_64::__m128) {
    use std::arch::x86_64::*;
    let YzCoefficients { cyb, cya, sy, czb, cza, sz, wy, wz } = *yz;
    let (l, c4) = (&rows.p[i - 1..i + 5], &rows.p[i..i + 4]);
    let (yb4, ya4, zb4, za4) =
        (&rows.yb[i..i + 4], &rows.ya[i..i + 4], &rows.zb[i..i + 4], &rows.za[i..i + 4]);
    let (fb, fa) = (&ax.face[i - 1..i + 3], &ax.face[i..i + 4]);
    let (w4, s4) = (&ax.weight[i..i + 4], &ax.sink[i..i + 4]);
    let ld = |s: &[f32]| _mm_loadu_ps(s.as_ptr());
    let b = _mm_set1_ps;
    let (m, sub, add) = (_mm_mul_ps, _mm_sub_ps, _mm_add_ps);
    let tx = wy * wz;
    let c = ld(c4);
    let (pl, pr) = (ld(l), _mm_loadu_ps(l.as_ptr().add(2)));
    let (cxb, cxa, wx, sx) = (ld(fb), ld(fa), ld(w4), ld(s4));
    let kx = add(add(m(cxb, sub(c, pl)), m(cxa, sub(c, pr))), m(sx, c));
    let ky = add(add(m(b(cyb), sub(c, ld(yb4))), m(b(cya), sub(c, ld(ya4)))), m(b(sy), c));
    let kz = add(add(m(b(czb), sub(c, ld(zb4))), m(b(cza), sub(c, ld(za4)))), m(b(sz), c));
    let kp = add(m(b(tx), kx), m(wx, add(m(b(wz), ky), m(b(wy), kz))));
    let diag = add(m(b(tx), add(add(cxb, cxa), sx)), m(wx, b(yz.diag())));
    (kp, diag)
}

/// Runs `f(k, slab)` over the slabs of `out`, in parallel when the level is
/// large enough to pay for it; returns the per-slab values in slab order.
fn over_slabs<R: Send>(
    out: &mut [f32],
    slab: usize,
    f: impl Fn(usize, &mut [f32]) -> R + Sync + Send,
) -> Vec<R> {
    if out.len() >= 1 << 15 {
        out.par_chunks_mut(slab).enumerate().map(|(k, s)| f(k, s)).collect()
    } else {
        out.chunks_mut(slab).enumerate().map(|(k, s)| f(k, s)).collect()
    }
}

/// How the solve went.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Stats {
    /// Conjugate-gradient iterations (one V-cycle each).
    pub iterations: usize,
    /// max |f − Δp| at the start (the warm start's) and at the end.
    pub initial_residual: f32,
    pub residual: f32,
}

/// The solver for one box: its multigrid hierarchy (a few numbers per axis
/// and level; the vectors live in a [`Workspace`]).
pub struct Solver {
    levels: Vec<Level>,
    /// No fixed p = 0 anywhere: the solution is defined up to a constant.
    singular: bool,
    /// A box periodic along x and y is solved directly instead
    /// ([`super::spectral`]); the hierarchy then only measures residuals.
    direct: Option<super::spectral::Direct>,
}

/// Work vectors, reusable across solvers (they grow to the largest).
#[derive(Default)]
pub struct Workspace {
    r: Vec<f32>,
    d: Vec<f32>,
    q: Vec<f32>,
    /// Per level: right-hand side, correction, scratch.
    levels: Vec<[Vec<f32>; 3]>,
    direct: super::spectral::Workspace,
}

impl Workspace {
    /// f32 values this workspace holds.
    pub fn len(&self) -> usize {
        self.r.len()
            + self.d.len()
            + self.q.len()
            + self.levels.iter().flatten().map(Vec::len).sum::<usize>()
            + self.direct.len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Damped Jacobi's weight.
const OMEGA: f32 = 6.0 / 7.0;
/// Jacobi sweeps before and after each coarse correction.
const SWEEPS: usize = 2;

impl Solver {
    pub fn new(dims: [usize; 3], ends: [Ends; 3]) -> Solver {
        let mut s = Solver::multigrid(dims, ends);
        if ends[0] == Ends::Periodic && ends[1] == Ends::Periodic && ends[2] != Ends::Periodic {
            let z = &s.levels[0].axes[2];
            let (below, above) = (0..dims[2]).map(|k| z.conductances(k)).unzip();
            let z = super::spectral::ZAxis { weight: z.weight.clone(), below, above, sink: z.sink.clone() };
            s.direct = Some(super::spectral::Direct::new(dims, z));
        }
        s
    }

    /// The solver that always iterates (conjugate gradients, multigrid
    /// preconditioner), whatever the ends.
    pub fn multigrid(dims: [usize; 3], ends: [Ends; 3]) -> Solver {
        assert!(dims.iter().all(|&n| n > 0), "a box of at least one cell");
        let axes: [Axis; 3] = std::array::from_fn(|a| Axis::new(dims[a], ends[a]));
        let singular = axes.iter().all(|a| a.sink.iter().all(|s| *s == 0.0));
        let mut levels = vec![Level { dims, axes }];
        while levels.last().unwrap().cells() > 1 {
            let l = levels.last().unwrap();
            let axes: [Axis; 3] = std::array::from_fn(|a| l.axes[a].coarsen());
            levels.push(Level { dims: std::array::from_fn(|a| axes[a].len()), axes });
        }
        Solver { levels, singular, direct: None }
    }

    pub fn dims(&self) -> [usize; 3] {
        self.levels[0].dims
    }

    /// The number of cells of the box.
    pub fn cells(&self) -> usize {
        self.levels[0].cells()
    }

    /// Whether this solver solves directly (one step, no warm start).
    pub fn is_direct(&self) -> bool {
        self.direct.is_some()
    }

    /// f32 values a workspace for this solver holds.
    pub fn workspace_len(&self) -> usize {
        if let Some(direct) = &self.direct {
            // The residual pass's `q`, the transforms' buffers.
            return self.cells() + direct.workspace_len();
        }
        5 * self.cells() + self.levels[1..].iter().map(|l| 3 * l.cells()).sum::<usize>()
    }

    /// Solves Δp = f from the guess in `p` until max |f − Δp| ≤ `tolerance`
    /// or `max_iterations` iterations. A singular problem solves
    /// Δp = f − mean(f) (weighted) and returns p with weighted mean 0.
    pub fn solve(
        &self,
        ws: &mut Workspace,
        f: &[f32],
        p: &mut [f32],
        tolerance: f32,
        max_iterations: usize,
    ) -> Stats {
        let n = self.cells();
        assert!(f.len() == n && p.len() == n);
        self.prepare(ws);
        let fine = &self.levels[0];
        let slab = fine.dims[0] * fine.dims[1];
        if self.direct.is_some() {
            return self.solve_directly(ws, f, p, max_iterations);
        }
        let mean_f = if self.singular { self.weighted_mean(f) } else { 0.0 };
        // r = g − K·p with g = −W·(f − mean): the conservative form of f − Δp.
        let guess: &[f32] = p;
        let worst: Vec<f32> = over_slabs(&mut ws.r, slab, |k, out| {
            let mut worst = 0.0f32;
            fine.slab(guess, k, |m, kp, _| {
                let n = m + slab * k;
                let w = fine.weight(n);
                out[m] = -w * (f[n] - mean_f) - kp;
                worst = worst.max((out[m] / w).abs());
            });
            worst
        });
        let mut residual = worst.into_iter().fold(0.0, f32::max);
        let mut stats = Stats { iterations: 0, initial_residual: residual, residual };
        if residual > tolerance {
            let (r, d, q, levels) = (&mut ws.r, &mut ws.d, &mut ws.q, &mut ws.levels);
            self.precondition(r, levels);
            let z = &levels[0][1];
            let mut rho = dot(r, z);
            d.copy_from_slice(z);
            while stats.iterations < max_iterations {
                stats.iterations += 1;
                // q = K·d and d·q in one pass.
                let dq: f64 = over_slabs(q, slab, |k, out| {
                    let mut sum = 0.0f64;
                    fine.slab(d, k, |m, kd, _| {
                        out[m] = kd;
                        sum += (d[m + slab * k] * kd) as f64;
                    });
                    sum
                })
                .into_iter()
                .sum();
                if !(dq > 0.0 && rho > 0.0 && rho.is_finite()) {
                    break;
                }
                let alpha = (rho / dq) as f32;
                zip_update(p, d, |pv, dv| pv + alpha * dv);
                // r −= α·q with the weights taken per axis (not per cell
                // from its index: three integer divisions a cell cost more
                // than the rest of the pass).
                let [nx, ny, _] = fine.dims;
                let [ax, ay, az] = &fine.axes;
                let worst: Vec<f32> = over_slabs(r, slab, |k, out| {
                    let mut worst = 0.0f32;
                    let (q, wz) = (&q[slab * k..slab * (k + 1)], az.weight[k]);
                    for j in 0..ny {
                        let wy = ay.weight[j];
                        let (out, q) = (&mut out[nx * j..nx * (j + 1)], &q[nx * j..nx * (j + 1)]);
                        for ((rv, qv), wx) in out.iter_mut().zip(q).zip(&ax.weight) {
                            *rv -= alpha * qv;
                            worst = worst.max((*rv / (wx * wy * wz)).abs());
                        }
                    }
                    worst
                });
                residual = worst.into_iter().fold(0.0, f32::max);
                if residual <= tolerance {
                    break;
                }
                self.precondition(r, levels);
                let z = &levels[0][1];
                let rho_next = dot(r, z);
                let beta = (rho_next / rho) as f32;
                rho = rho_next;
                zip_update(d, z, |dv, zv| zv + beta * dv);
            }
            stats.residual = residual;
        }
        self.finish(p, stats)
    }

    /// The direct solve of a box periodic across ([`super::spectral`]): it
    /// needs no warm start, so none is measured; one iteration unless
    /// `max_iterations` is 0 (then `p` is left as it is, but for its mean),
    /// and the residual it leaves.
    fn solve_directly(&self, ws: &mut Workspace, f: &[f32], p: &mut [f32], max_iterations: usize) -> Stats {
        let direct = self.direct.as_ref().expect("a direct solver");
        if max_iterations > 0 {
            let [(mean_f, initial_residual), _] = direct.solve(&mut ws.direct, f, p, None);
            let residual = self.direct_residual(ws, f, mean_f, p);
            return Stats { iterations: 1, initial_residual, residual };
        }
        let mean_f = if self.singular { self.weighted_mean(f) } else { 0.0 };
        let initial_residual = f.iter().fold(0.0f32, |w, v| w.max((v - mean_f).abs()));
        let residual = self.direct_residual(ws, f, mean_f, p);
        self.finish(p, Stats { iterations: 0, initial_residual, residual })
    }

    /// Direct solves of two boxes of this solver's shape at once, as
    /// [`super::spectral::Direct::solve`] pairs them; false (and nothing
    /// done) if this solver iterates. The residual left is not measured: it
    /// is rounding, and the pressure projection measures the divergence it
    /// leaves, which is the same quantity.
    pub fn solve_two_directly(
        &self,
        ws: &mut Workspace,
        [f1, f2]: [&[f32]; 2],
        [p1, p2]: [&mut [f32]; 2],
    ) -> bool {
        let Some(direct) = &self.direct else { return false };
        direct.solve(&mut ws.direct, f1, p1, Some((f2, p2)));
        true
    }

    /// max |f − f̄ − Δp| of a periodic-across box (weights 1 along x and y:
    /// a cell's weight is its layer's, 1·1·w_z, without `Level::weight`'s
    /// divisions).
    fn direct_residual(&self, ws: &mut Workspace, f: &[f32], mean_f: f32, p: &[f32]) -> f32 {
        let fine = &self.levels[0];
        let slab = fine.dims[0] * fine.dims[1];
        let wz = &fine.axes[2].weight;
        debug_assert!(fine.axes[..2].iter().all(|a| a.weight.iter().all(|w| *w == 1.0)));
        let worst: Vec<f32> = over_slabs(&mut ws.q, slab, |k, _| {
            let mut worst = 0.0f32;
            fine.slab(p, k, |m, kp, _| {
                let n = m + slab * k;
                let g = -wz[k] * (f[n] - mean_f);
                worst = worst.max(((g - kp) / wz[k]).abs());
            });
            worst
        });
        worst.into_iter().fold(0.0, f32::max)
    }

    /// A singular problem's solution with weighted mean 0.
    fn finish(&self, p: &mut [f32], stats: Stats) -> Stats {
        if self.singular {
            let mean = self.weighted_mean(p);
            p.iter_mut().for_each(|v| *v -= mean);
        }
        stats
    }

    /// Σ W·v / Σ W, summed per slab in f64 and then in order.
    fn weighted_mean(&self, v: &[f32]) -> f32 {
        let fine = &self.levels[0];
        let [nx, ny, nz] = fine.dims;
        let [ax, ay, az] = &fine.axes;
        let (mut sum, mut total) = (0.0f64, 0.0f64);
        for k in 0..nz {
            for j in 0..ny {
                let wyz = (ay.weight[j] * az.weight[k]) as f64;
                for i in 0..nx {
                    let w = ax.weight[i] as f64 * wyz;
                    sum += w * v[i + nx * (j + ny * k)] as f64;
                    total += w;
                }
            }
        }
        (sum / total) as f32
    }

    fn prepare(&self, ws: &mut Workspace) {
        let n = self.cells();
        if self.direct.is_some() {
            // q as the residual pass's output.
            ws.q.resize(n, 0.0);
            return;
        }
        for v in [&mut ws.r, &mut ws.d, &mut ws.q] {
            v.resize(n, 0.0);
        }
        if ws.levels.len() < self.levels.len() {
            ws.levels.resize_with(self.levels.len(), Default::default);
        }
        for (n, (l, bufs)) in self.levels.iter().zip(ws.levels.iter_mut()).enumerate() {
            for (m, b) in bufs.iter_mut().enumerate() {
                // The fine level's right-hand side is the residual itself.
                b.resize(if n == 0 && m == 0 { 0 } else { l.cells() }, 0.0);
            }
        }
    }

    /// levels[0][1] = M·r, one V-cycle from zero.
    fn precondition(&self, r: &[f32], levels: &mut [[Vec<f32>; 3]]) {
        // The fine level's right-hand side is r itself (levels[0][0] unused).
        let ([_, x, t], coarser) = levels.split_first_mut().unwrap();
        self.vcycle(0, r, (x, t), coarser);
    }

    fn vcycle(
        &self,
        l: usize,
        g: &[f32],
        (x, t): (&mut Vec<f32>, &mut Vec<f32>),
        coarser: &mut [[Vec<f32>; 3]],
    ) {
        let lv = &self.levels[l];
        let slab = lv.dims[0] * lv.dims[1];
        if l + 1 == self.levels.len() {
            // One cell: exact (0 for the singular problem's constant).
            let zero = vec![0.0f32; x.len()];
            over_slabs(x, slab, |k, out| {
                lv.slab(&zero, k, |m, _, diag| {
                    out[m] = if diag > 0.0 { g[m + slab * k] / diag } else { 0.0 };
                })
            });
            return;
        }
        // The first sweep from x = 0 is x = ω·g/diag: no K·x to work out.
        over_slabs(x, slab, |k, out| lv.first_jacobi_slab(g, k, out));
        for _ in 1..SWEEPS {
            jacobi(lv, g, x, t);
        }
        // Residual, summed over blocks into the coarser level.
        over_slabs(t, slab, |k, out| {
            lv.slab(x, k, |m, kx, _| out[m] = g[m + slab * k] - kx);
        });
        let (next, rest) = coarser.split_first_mut().unwrap();
        let [gc, xc, tc] = next;
        let cl = &self.levels[l + 1];
        restrict(lv.dims, t, cl.dims, gc);
        self.vcycle(l + 1, gc, (xc, tc), rest);
        prolong_add(lv.dims, x, cl.dims, xc);
        for _ in 0..SWEEPS {
            jacobi(lv, g, x, t);
        }
    }
}

/// One damped Jacobi sweep of K·x = g (x updated through the scratch t).
fn jacobi(lv: &Level, g: &[f32], x: &mut Vec<f32>, t: &mut Vec<f32>) {
    let slab = lv.dims[0] * lv.dims[1];
    over_slabs(t, slab, |k, out| lv.jacobi_slab(x, g, k, out));
    std::mem::swap(x, t);
}

/// The fine index's block along one axis.
#[inline(always)]
fn block(i: usize, fine: usize) -> usize {
    if fine > 1 {
        i / 2
    } else {
        i
    }
}

/// Coarse value = the sum of its block's fine values.
fn restrict(fd: [usize; 3], fine: &[f32], cd: [usize; 3], coarse: &mut [f32]) {
    let cslab = cd[0] * cd[1];
    let span = |c: usize, a: usize| {
        if fd[a] > 1 {
            2 * c..(2 * c + 2).min(fd[a])
        } else {
            c..c + 1
        }
    };
    over_slabs(coarse, cslab, |kc, out| {
        for jc in 0..cd[1] {
            for ic in 0..cd[0] {
                let mut sum = 0.0f32;
                for k in span(kc, 2) {
                    for j in span(jc, 1) {
                        for i in span(ic, 0) {
                            sum += fine[i + fd[0] * (j + fd[1] * k)];
                        }
                    }
                }
                out[ic + cd[0] * jc] = sum;
            }
        }
    });
}

/// Fine value += its block's coarse value.
fn prolong_add(fd: [usize; 3], fine: &mut [f32], cd: [usize; 3], coarse: &[f32]) {
    let slab = fd[0] * fd[1];
    over_slabs(fine, slab, |k, out| {
        let kc = block(k, fd[2]);
        for j in 0..fd[1] {
            let row = cd[0] * (block(j, fd[1]) + cd[1] * kc);
            for i in 0..fd[0] {
                out[i + fd[0] * j] += coarse[row + block(i, fd[0])];
            }
        }
    });
}

/// y[n] = f(y[n], x[n]) for every n, chunks in parallel (each element
/// alone: the same bits on any number of threads).
fn zip_update(y: &mut [f32], x: &[f32], f: impl Fn(f32, f32) -> f32 + Sync) {
    const CHUNK: usize = 1 << 14;
    y.par_chunks_mut(CHUNK).zip(x.par_chunks(CHUNK)).for_each(|(y, x)| {
        for (yv, xv) in y.iter_mut().zip(x) {
            *yv = f(*yv, *xv);
        }
    });
}

/// Σ a·b in f64, per chunk and then in order (independent of threads).
fn dot(a: &[f32], b: &[f32]) -> f64 {
    const CHUNK: usize = 1 << 14;
    let parts: Vec<f64> = a
        .par_chunks(CHUNK)
        .zip(b.par_chunks(CHUNK))
        .map(|(a, b)| a.iter().zip(b).map(|(x, y)| (*x * *y) as f64).sum())
        .collect();
    parts.iter().sum()
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// Pseudo-random values in −1..1.
    pub(crate) fn noise(n: usize, seed: u64) -> Vec<f32> {
        let mut s = seed.wrapping_mul(0x9E3779B97F4A7C15) | 1;
        (0..n)
            .map(|_| {
                s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                ((s >> 40) as f32 / (1u64 << 23) as f32) - 1.0
            })
            .collect()
    }

    /// Solves the dense system `a·x = b` by Gaussian elimination with
    /// partial pivoting (f64).
    pub(crate) fn gauss(mut a: Vec<Vec<f64>>, mut b: Vec<f64>) -> Vec<f64> {
        let n = b.len();
        for c in 0..n {
            let piv = (c..n).max_by(|&x, &y| a[x][c].abs().total_cmp(&a[y][c].abs())).unwrap();
            assert!(a[piv][c].abs() > 1e-12, "singular at column {c}");
            a.swap(c, piv);
            b.swap(c, piv);
            for r in c + 1..n {
                let f = a[r][c] / a[c][c];
                if f != 0.0 {
                    for k in c..n {
                        a[r][k] -= f * a[c][k];
                    }
                    b[r] -= f * b[c];
                }
            }
        }
        let mut x = vec![0.0; n];
        for c in (0..n).rev() {
            let s: f64 = (c + 1..n).map(|k| a[c][k] * x[k]).sum();
            x[c] = (b[c] - s) / a[c][c];
        }
        x
    }

    /// The dense matrix of Δ, each missing neighbour replaced as its end
    /// says (written from the definitions, not from the solver's weights).
    fn dense_laplacian(dims: [usize; 3], ends: [Ends; 3]) -> Vec<Vec<f64>> {
        let n: usize = dims.iter().product();
        let mut m = vec![vec![0.0; n]; n];
        let index = |c: [usize; 3]| c[0] + dims[0] * (c[1] + dims[1] * c[2]);
        for row in 0..n {
            let cell = [row % dims[0], (row / dims[0]) % dims[1], row / (dims[0] * dims[1])];
            for a in 0..3 {
                let len = dims[a];
                for dir in [-1isize, 1] {
                    m[row][row] -= 1.0;
                    let to = cell[a] as isize + dir;
                    let mut other = cell;
                    if to >= 0 && (to as usize) < len {
                        other[a] = to as usize;
                        m[row][index(other)] += 1.0;
                        continue;
                    }
                    let end = match ends[a] {
                        Ends::Periodic => {
                            other[a] = to.rem_euclid(len as isize) as usize;
                            m[row][index(other)] += 1.0;
                            continue;
                        }
                        Ends::Both(lo, hi) => {
                            if dir < 0 {
                                lo
                            } else {
                                hi
                            }
                        }
                    };
                    match end {
                        End::Closed => m[row][row] += 1.0,
                        End::Mirror => {
                            // The neighbour on the other side (the cell itself on one cell).
                            other[a] = (cell[a] as isize - dir).clamp(0, len as isize - 1) as usize;
                            m[row][index(other)] += 1.0;
                        }
                        End::Zero => {}
                        End::Antisymmetric => m[row][row] -= 1.0,
                    }
                }
            }
        }
        m
    }

    /// Δp = f solved densely: p up to a constant when singular (the
    /// bordered system adds an unknown constant to f and fixes p's sum).
    fn dense_solve(dims: [usize; 3], ends: [Ends; 3], f: &[f32], singular: bool) -> Vec<f64> {
        let n = f.len();
        let mut a = dense_laplacian(dims, ends);
        let mut b: Vec<f64> = f.iter().map(|v| *v as f64).collect();
        if singular {
            for (r, row) in a.iter_mut().enumerate() {
                row.push(1.0);
                let _ = r;
            }
            let mut last = vec![1.0; n];
            last.push(0.0);
            a.push(last);
            b.push(0.0);
        }
        let mut x = gauss(a, b);
        x.truncate(n);
        x
    }

    fn solve(dims: [usize; 3], ends: [Ends; 3], f: &[f32], tol: f32, iterations: usize) -> (Vec<f32>, Stats) {
        let s = Solver::new(dims, ends);
        let mut p = vec![0.0; f.len()];
        let stats = s.solve(&mut Workspace::default(), f, &mut p, tol, iterations);
        (p, stats)
    }

    use End::*;
    const CASES: &[([usize; 3], [Ends; 3])] = &[
        ([6, 5, 4], [Ends::Both(Closed, Closed); 3]),
        ([6, 5, 4], [Ends::Both(Mirror, Mirror); 3]),
        ([6, 5, 4], [Ends::Both(Mirror, Closed), Ends::Both(Closed, Mirror), Ends::Both(Mirror, Mirror)]),
        ([6, 5, 4], [Ends::Periodic, Ends::Periodic, Ends::Both(Closed, Mirror)]),
        ([6, 5, 4], [Ends::Both(Zero, Antisymmetric), Ends::Periodic, Ends::Both(Mirror, Closed)]),
        ([6, 5, 4], [Ends::Both(Antisymmetric, Antisymmetric); 3]),
        ([7, 3, 5], [Ends::Periodic, Ends::Both(Mirror, Mirror), Ends::Both(Zero, Closed)]),
        ([2, 7, 3], [Ends::Periodic, Ends::Periodic, Ends::Both(Mirror, Zero)]),
        ([1, 1, 7], [Ends::Both(Mirror, Mirror), Ends::Periodic, Ends::Both(Mirror, Closed)]),
        ([5, 1, 1], [Ends::Both(Zero, Zero), Ends::Both(Mirror, Mirror), Ends::Periodic]),
        ([1, 1, 1], [Ends::Both(Closed, Closed); 3]),
        ([1, 1, 1], [Ends::Both(Zero, Antisymmetric); 3]),
        ([4, 4, 4], [Ends::Periodic; 3]),
        ([8, 6, 5], [Ends::Periodic, Ends::Periodic, Ends::Both(Zero, Antisymmetric)]),
        ([1, 4, 6], [Ends::Periodic, Ends::Periodic, Ends::Both(Mirror, Mirror)]),
        ([3, 2, 1], [Ends::Periodic, Ends::Periodic, Ends::Both(Closed, Closed)]),
    ];

    #[test]
    fn matches_a_dense_solve_for_every_kind_of_end() {
        for (case, &(dims, ends)) in CASES.iter().enumerate() {
            let n: usize = dims.iter().product();
            let f = noise(n, case as u64 + 1);
            let solver = Solver::new(dims, ends);
            let (p, stats) = solve(dims, ends, &f, 1e-6, 200);
            let want = dense_solve(dims, ends, &f, solver.singular);
            // Up to a constant where p is only defined up to one.
            let shift = |v: &[f64]| if solver.singular { v.iter().sum::<f64>() / n as f64 } else { 0.0 };
            let got: Vec<f64> = p.iter().map(|v| *v as f64).collect();
            let (sg, sw) = (shift(&got), shift(&want));
            let scale = want.iter().fold(1e-9f64, |m, v| m.max((v - sw).abs()));
            for (c, (g, w)) in got.iter().zip(&want).enumerate() {
                assert!(
                    ((g - sg) - (w - sw)).abs() <= 2e-5 * scale,
                    "case {case} {dims:?} {ends:?} cell {c}: {g} vs {w} ({stats:?})"
                );
            }
            assert!(stats.residual <= 1e-6, "case {case}: {stats:?}");
        }
    }

    /// The cases periodic along x and y (and not z) are solved directly:
    /// the dense comparison above checks that solve; here, that it is the
    /// one taken, in one step, to rounding.
    #[test]
    fn boxes_periodic_across_are_solved_directly_in_one_step() {
        let mut direct = 0;
        for (case, &(dims, ends)) in CASES.iter().enumerate() {
            let s = Solver::new(dims, ends);
            let across = ends[0] == Ends::Periodic && ends[1] == Ends::Periodic && ends[2] != Ends::Periodic;
            assert_eq!(s.direct.is_some(), across, "case {case}");
            if !across {
                continue;
            }
            direct += 1;
            let n: usize = dims.iter().product();
            let f = noise(n, case as u64 + 20);
            let (p, stats) = solve(dims, ends, &f, 1e-6, 100);
            assert_eq!(stats.iterations, 1, "case {case}: {stats:?}");
            assert!(stats.residual <= 1e-6 * stats.initial_residual.max(1.0), "case {case}: {stats:?}");
            assert!(p.iter().all(|v| v.is_finite()));
        }
        assert!(direct >= 4, "{direct} direct cases");
    }

    /// Two boxes solved together (the real and imaginary parts of one
    /// transform) give what each gives alone, to rounding, and p of
    /// weighted mean 0 where the box is singular.
    #[test]
    fn two_boxes_solved_together_equal_each_solved_alone() {
        let mut direct = 0;
        for (case, &(dims, ends)) in CASES.iter().enumerate() {
            let s = Solver::new(dims, ends);
            if !s.is_direct() {
                continue;
            }
            direct += 1;
            let n: usize = dims.iter().product();
            let (f1, f2) = (
                noise(n, case as u64 + 40),
                noise(n, case as u64 + 60).iter().map(|v| 30.0 * v + 2.0).collect::<Vec<_>>(),
            );
            let alone = |f: &[f32]| solve(dims, ends, f, 1e-6, 1).0;
            let (want1, want2) = (alone(&f1), alone(&f2));
            let (mut p1, mut p2) = (vec![0.0; n], vec![0.0; n]);
            assert!(s.solve_two_directly(&mut Workspace::default(), [&f1, &f2], [&mut p1, &mut p2]));
            for (got, want) in [(&p1, &want1), (&p2, &want2)] {
                let scale = want.iter().fold(1e-3f32, |m, v| m.max(v.abs()));
                let worst = got.iter().zip(want).fold(0.0f32, |m, (a, b)| m.max((a - b).abs()));
                assert!(worst <= 1e-5 * scale, "case {case} {dims:?} {ends:?}: {worst} of {scale}");
                if s.singular {
                    assert!(
                        s.weighted_mean(got).abs() <= 1e-6 * scale,
                        "case {case}: mean {}",
                        s.weighted_mean(got)
                    );
                }
            }
        }
        assert!(direct >= 4, "{direct} direct cases");
        let walls = Solver::new([4, 4, 4], [Ends::Both(Mirror, Mirror); 3]);
        let (f, mut p1, mut p2) = (vec![1.0; 64], vec![0.0; 64], vec![0.0; 64]);
        assert!(!walls.solve_two_directly(&mut Workspace::default(), [&f, &f], [&mut p1, &mut p2]));
    }

    #[test]
    fn a_singular_problem_returns_weighted_mean_zero_and_ignores_the_rhs_mean() {
        let dims = [6, 5, 4];
        let ends = [Ends::Both(Mirror, Closed), Ends::Periodic, Ends::Both(Mirror, Mirror)];
        let f = noise(120, 9);
        let (p, _) = solve(dims, ends, &f, 1e-6, 200);
        let solver = Solver::new(dims, ends);
        assert!(solver.weighted_mean(&p).abs() < 1e-6);
        let shifted: Vec<f32> = f.iter().map(|v| v + 3.0).collect();
        let (q, _) = solve(dims, ends, &shifted, 1e-6, 200);
        assert!(p.iter().zip(&q).all(|(a, b)| (a - b).abs() < 1e-4), "a constant in f changes nothing");
    }

    /// Residual after k iterations from zero, for k = 0..=count.
    fn history(dims: [usize; 3], ends: [Ends; 3], f: &[f32], count: usize) -> Vec<f32> {
        let s = Solver::multigrid(dims, ends);
        let mut ws = Workspace::default();
        (0..=count)
            .map(|k| {
                let mut p = vec![0.0; f.len()];
                s.solve(&mut ws, f, &mut p, 0.0, k).residual
            })
            .collect()
    }

    #[test]
    fn the_residual_falls_by_a_steady_factor_per_iteration() {
        for (dims, ends) in [
            ([32, 32, 32], [Ends::Both(Mirror, Closed); 3]),
            ([33, 31, 17], [Ends::Periodic, Ends::Periodic, Ends::Both(Closed, Mirror)]),
            ([40, 24, 20], [Ends::Both(Zero, Antisymmetric), Ends::Periodic, Ends::Both(Mirror, Mirror)]),
        ] {
            let n: usize = dims.iter().product();
            let f = noise(n, 5);
            let h = history(dims, ends, &f, 8);
            let factor = (h[8] / h[0]).powf(1.0 / 8.0);
            println!("{dims:?} {ends:?}: residuals {h:?}, mean factor {factor:.3}");
            assert!(h.windows(2).all(|w| w[1] < w[0]), "falls every iteration: {h:?}");
            assert!(factor < 0.3, "mean reduction per iteration {factor}");
        }
    }

    #[test]
    fn a_warm_start_at_the_solution_takes_no_iteration() {
        let dims = [9, 8, 7];
        let ends = [Ends::Periodic, Ends::Both(Zero, Zero), Ends::Both(Mirror, Mirror)];
        let f = noise(504, 3);
        let s = Solver::new(dims, ends);
        let mut ws = Workspace::default();
        let mut p = vec![0.0; 504];
        let first = s.solve(&mut ws, &f, &mut p, 1e-4, 100);
        assert!(first.iterations > 0 && first.residual <= 1e-4);
        let again = s.solve(&mut ws, &f, &mut p, 1e-4, 100);
        assert_eq!(again.iterations, 0);
        assert!(again.initial_residual <= 1e-4);
    }

    /// K·p and the diagonal of one cell, scalar, from the per-axis arrays:
    /// what the four-lane code must give bit for bit.
    fn scalar_kp_diag(l: &Level, p: &[f32], [i, j, k]: [usize; 3]) -> (f32, f32) {
        let [nx, ny, _] = l.dims;
        let [ax, ay, az] = &l.axes;
        let at = |i: usize, j: usize, k: usize| p[i + nx * (j + ny * k)];
        let c = at(i, j, k);
        let ((cxb, cxa), (cyb, cya), (czb, cza)) =
            (ax.conductances(i), ay.conductances(j), az.conductances(k));
        let (sx, sy, sz) = (ax.sink[i], ay.sink[j], az.sink[k]);
        let (wx, wy, wz) = (ax.weight[i], ay.weight[j], az.weight[k]);
        let kx = cxb * (c - at(ax.before[i], j, k)) + cxa * (c - at(ax.after[i], j, k)) + sx * c;
        let ky = cyb * (c - at(i, ay.before[j], k)) + cya * (c - at(i, ay.after[j], k)) + sy * c;
        let kz = czb * (c - at(i, j, az.before[k])) + cza * (c - at(i, j, az.after[k])) + sz * c;
        let kp = wy * wz * kx + wx * (wz * ky + wy * kz);
        let diag = wy * wz * (cxb + cxa + sx) + wx * (wz * (cyb + cya + sy) + wy * (czb + cza + sz));
        (kp, diag)
    }

    #[test]
    fn the_four_lane_operator_and_sweep_equal_the_scalar_formula_bit_for_bit() {
        for ends in [
            [Ends::Periodic, Ends::Both(Mirror, Closed), Ends::Both(Zero, Antisymmetric)],
            [Ends::Both(Mirror, Zero), Ends::Periodic, Ends::Periodic],
        ] {
            for nx in [5, 6, 9, 13] {
                let dims = [nx, 3, 4];
                let s = Solver::new(dims, ends);
                let level = &s.levels[0];
                let n = dims.iter().product();
                let (p, g) = (noise(n, 3), noise(n, 4));
                let mut out = vec![0.0f32; nx * 3];
                for k in 0..dims[2] {
                    level.slab(&p, k, |m, kp, diag| {
                        let want = scalar_kp_diag(level, &p, [m % nx, m / nx, k]);
                        assert_eq!((kp.to_bits(), diag.to_bits()), (want.0.to_bits(), want.1.to_bits()));
                    });
                    level.jacobi_slab(&p, &g, k, &mut out);
                    for (m, o) in out.iter().enumerate() {
                        let c = m + nx * 3 * k;
                        let (kp, diag) = scalar_kp_diag(level, &p, [m % nx, m / nx, k]);
                        let want = if diag > 0.0 { p[c] + OMEGA * (g[c] - kp) / diag } else { p[c] };
                        assert_eq!(o.to_bits(), want.to_bits(), "cell {m} of slab {k}, nx {nx}");
                    }
                }
            }
        }
    }

    #[test]
    fn one_and_two_threads_give_identical_bits() {
        let dims = [40, 40, 24];
        let ends = [Ends::Periodic, Ends::Both(Mirror, Closed), Ends::Both(Mirror, Mirror)];
        let f = noise(40 * 40 * 24, 11);
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            pool.install(|| solve(dims, ends, &f, 1e-5, 50))
        };
        let (a, sa) = run(1);
        let (b, sb) = run(2);
        assert_eq!(sa, sb);
        assert!(a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()));
    }
}
