//! The diffusion correction of the converged mode's accelerated iteration
//! (DSA, [`super::converged`]): `−∇·D∇ε + σa·ε = b` on the medium's voxels,
//! cell-centred with 7 points, harmonic-mean face coefficients and Marshak
//! vacuum faces towards clear air and the box (`D = 1/(3σt(1 − albedo·g))`,
//! `σa = (1 − albedo)·σt`), solved by conjugate gradients preconditioned
//! with one multigrid V-cycle.
//!
//! The coefficients vary from voxel to voxel, so the hierarchy is built
//! from the operator itself (docs/lighting.md, "The diffusion solve"):
//!
//! - a coarse cell is a block of up to 2 voxels per axis, with an unknown
//!   when any of its voxels has medium; restriction sums the block's
//!   residuals over those voxels and prolongation copies the block's
//!   correction to them (each the other's transpose);
//! - its absorption is the sum of its voxels', its couplings to the next
//!   block and its vacuum faces half the sum of the fine ones they replace
//!   (the Galerkin product of piecewise-constant transfers overstates a
//!   smooth error's flux twice over; halving it is the coarse operator a
//!   rediscretisation would give, as the pressure projection's multigrid,
//!   `simulate/poisson.rs`, does);
//! - the smoother is damped Jacobi (ω = 6/7), two sweeps before and after,
//!   and the coarsest level is smoothed 32 times: the V-cycle is a fixed
//!   symmetric positive operator, as conjugate gradients need.
//!
//! Voxels without medium have the identity row (their unknown is 0).
//! Every pass writes each cell from its inputs alone, in parallel chunks;
//! sums are taken per chunk in f64 and then in order, so the result does
//! not depend on the thread count.

use rayon::prelude::*;

use super::model::Medium;

/// Elements per chunk of the parallel passes and the ordered sums.
const CHUNK: usize = 1 << 14;
/// Damped Jacobi's weight, and sweeps before and after the coarse correction.
const OMEGA: f64 = 6.0 / 7.0;
const SMOOTHING: usize = 2;
const COARSEST_SWEEPS: usize = 32;
/// A level this small (in cells) is the coarsest.
const COARSEST_CELLS: usize = 64;
/// Conjugate-gradient iterations at most per solve.
pub const MAX_ITERATIONS: usize = 500;

/// One level's operator: per cell its absorption, the sum of its vacuum
/// faces' terms, its couplings to the + neighbour along x, y, z (0 where
/// either side has no medium), whether it has an unknown, and the diagonal
/// (absorption + vacuum + every coupling; 1 without an unknown).
struct Level {
    dims: [usize; 3],
    absorption: Vec<f64>,
    vacuum: Vec<f64>,
    up: [Vec<f64>; 3],
    inside: Vec<bool>,
    diag: Vec<f64>,
}

impl Level {
    fn strides(&self) -> [usize; 3] {
        [1, self.dims[0], self.dims[0] * self.dims[1]]
    }

    fn finish(&mut self) {
        let n = self.inside.len();
        let stride = self.strides();
        self.diag = (0..n)
            .map(|c| {
                if !self.inside[c] {
                    return 1.0;
                }
                let mut d = self.absorption[c] + self.vacuum[c];
                for a in 0..3 {
                    d += self.up[a][c];
                    if c >= stride[a] {
                        d += self.up[a][c - stride[a]];
                    }
                }
                d
            })
            .collect();
    }

    /// y = A·v.
    fn apply(&self, v: &[f64], y: &mut [f64]) {
        let stride = self.strides();
        let n = v.len();
        y.par_chunks_mut(CHUNK).enumerate().for_each(|(i, y)| {
            for (j, y) in y.iter_mut().enumerate() {
                let c = i * CHUNK + j;
                let mut s = self.diag[c] * v[c];
                for a in 0..3 {
                    if c + stride[a] < n {
                        s -= self.up[a][c] * v[c + stride[a]];
                    }
                    if c >= stride[a] {
                        s -= self.up[a][c - stride[a]] * v[c - stride[a]];
                    }
                }
                *y = s;
            }
        });
    }

    /// The next coarser level (blocks of up to 2 cells per axis).
    fn coarsen(&self) -> Level {
        let fd = self.dims;
        let cd = fd.map(|d| d.div_ceil(2));
        let n = cd.iter().product();
        let mut coarse = Level {
            dims: cd,
            absorption: vec![0.0; n],
            vacuum: vec![0.0; n],
            up: [vec![0.0; n], vec![0.0; n], vec![0.0; n]],
            inside: vec![false; n],
            diag: Vec::new(),
        };
        for f in 0..self.inside.len() {
            if !self.inside[f] {
                continue;
            }
            let p = [f % fd[0], (f / fd[0]) % fd[1], f / (fd[0] * fd[1])];
            let b = p.map(|v| v / 2);
            let c = b[0] + cd[0] * (b[1] + cd[1] * b[2]);
            coarse.inside[c] = true;
            coarse.absorption[c] += self.absorption[f];
            coarse.vacuum[c] += 0.5 * self.vacuum[f];
            for a in 0..3 {
                // A fine coupling across a block face becomes half of the
                // blocks' coupling; one inside a block drops out.
                if self.up[a][f] != 0.0 && (p[a] + 1) / 2 != b[a] {
                    coarse.up[a][c] += 0.5 * self.up[a][f];
                }
            }
        }
        coarse.finish();
        coarse
    }

    /// Damped Jacobi sweeps on A·x = b.
    fn smooth(&self, b: &[f64], x: &mut [f64], t: &mut [f64], sweeps: usize) {
        for _ in 0..sweeps {
            self.apply(x, t);
            x.par_chunks_mut(CHUNK).zip(t.par_chunks(CHUNK)).enumerate().for_each(|(i, (x, t))| {
                for (j, (x, t)) in x.iter_mut().zip(t).enumerate() {
                    let c = i * CHUNK + j;
                    *x += OMEGA * (b[c] - t) / self.diag[c];
                }
            });
        }
    }
}

/// The diffusion operator and its multigrid hierarchy.
pub struct Diffusion {
    levels: Vec<Level>,
    /// Per voxel: σs = albedo·σt (the right-hand side's weight).
    pub scattering: Vec<f64>,
}

/// Work space of a solve: CG's vectors, and per level a right-hand side,
/// a solution and a temporary.
pub struct Scratch {
    r: Vec<f64>,
    z: Vec<f64>,
    p: Vec<f64>,
    q: Vec<f64>,
    levels: Vec<[Vec<f64>; 3]>,
}

impl Diffusion {
    pub fn new(medium: &Medium, albedo: f32) -> Diffusion {
        let dims = medium.dims;
        let h = medium.voxel_size as f64;
        let cells = medium.sigma_t.len();
        let (albedo, g) = (albedo as f64, medium.g as f64);
        let sigma = |c: usize| medium.sigma_t[c] as f64;
        // D = 1/(3σt(1 − albedo·g)), capped so that thin voxels stay finite
        // (their vacuum faces then leak about φ/2, the free-streaming limit).
        let d: Vec<f64> = (0..cells)
            .map(|c| {
                if sigma(c) > 0.0 {
                    (1.0 / (3.0 * sigma(c) * (1.0 - albedo * g).max(1e-3))).min(1e6 * h)
                } else {
                    0.0
                }
            })
            .collect();
        // Marshak vacuum face, per unit area and flux: D/(h/2 + 2D), over h.
        let vacuum_face = |dc: f64| dc / (0.5 * h + 2.0 * dc) / h;
        let mut fine = Level {
            dims,
            absorption: (0..cells).map(|c| (1.0 - albedo) * sigma(c)).collect(),
            vacuum: vec![0.0; cells],
            up: [vec![0.0; cells], vec![0.0; cells], vec![0.0; cells]],
            inside: (0..cells).map(|c| sigma(c) > 0.0).collect(),
            diag: Vec::new(),
        };
        let stride = [1, dims[0], dims[0] * dims[1]];
        for c in (0..cells).filter(|&c| fine.inside[c]) {
            let p = [c % dims[0], (c / dims[0]) % dims[1], c / (dims[0] * dims[1])];
            for a in 0..3 {
                for dir in [-1isize, 1] {
                    let inside = if dir < 0 { p[a] > 0 } else { p[a] + 1 < dims[a] };
                    let nb = inside.then(|| (c as isize + dir * stride[a] as isize) as usize);
                    match nb.filter(|&nb| sigma(nb) > 0.0) {
                        Some(nb) => {
                            if dir > 0 {
                                fine.up[a][c] = 2.0 * d[c] * d[nb] / (h * (d[c] + d[nb])) / h;
                            }
                        }
                        None => fine.vacuum[c] += vacuum_face(d[c]),
                    }
                }
            }
        }
        fine.finish();
        let mut levels = vec![fine];
        while levels.last().is_some_and(|l| l.inside.len() > COARSEST_CELLS && l.dims.iter().any(|&d| d > 1))
        {
            let next = levels.last().expect("a level").coarsen();
            levels.push(next);
        }
        let scattering = (0..cells).map(|c| albedo * sigma(c)).collect();
        Diffusion { levels, scattering }
    }

    pub fn scratch(&self) -> Scratch {
        let n = self.levels[0].inside.len();
        Scratch {
            r: vec![0.0; n],
            z: vec![0.0; n],
            p: vec![0.0; n],
            q: vec![0.0; n],
            levels: self.levels.iter().map(|l| std::array::from_fn(|_| vec![0.0; l.inside.len()])).collect(),
        }
    }

    /// Multigrid levels, finest first.
    pub fn depth(&self) -> usize {
        self.levels.len()
    }

    /// z ≈ A⁻¹·r by one V-cycle.
    fn precondition(&self, r: &[f64], z: &mut [f64], s: &mut [[Vec<f64>; 3]]) {
        s[0][0].copy_from_slice(r);
        self.cycle(0, s);
        z.copy_from_slice(&s[0][1]);
    }

    /// One V-cycle on level `l` from x = 0, with `s` the work space of
    /// level `l` and the coarser ones: right-hand side `s[0][0]`, solution
    /// into `s[0][1]`.
    fn cycle(&self, l: usize, s: &mut [[Vec<f64>; 3]]) {
        let level = &self.levels[l];
        let (here, coarser) = s.split_first_mut().expect("a level's work space");
        let [b, x, t] = here;
        x.iter_mut().for_each(|v| *v = 0.0);
        if l + 1 == self.levels.len() {
            level.smooth(b, x, t, COARSEST_SWEEPS);
            return;
        }
        level.smooth(b, x, t, SMOOTHING);
        // The residual, summed into the coarse blocks.
        level.apply(x, t);
        let coarse = &self.levels[l + 1];
        let (fd, cd) = (level.dims, coarse.dims);
        let cb = &mut coarser[0][0];
        cb.iter_mut().for_each(|v| *v = 0.0);
        for f in (0..b.len()).filter(|&f| level.inside[f]) {
            let c = (f % fd[0]) / 2 + cd[0] * (((f / fd[0]) % fd[1]) / 2 + cd[1] * (f / (fd[0] * fd[1]) / 2));
            cb[c] += b[f] - t[f];
        }
        self.cycle(l + 1, coarser);
        let cx = &coarser[0][1];
        x.par_chunks_mut(CHUNK).enumerate().for_each(|(i, x)| {
            for (j, x) in x.iter_mut().enumerate() {
                let f = i * CHUNK + j;
                if level.inside[f] {
                    let c = (f % fd[0]) / 2
                        + cd[0] * (((f / fd[0]) % fd[1]) / 2 + cd[1] * (f / (fd[0] * fd[1]) / 2));
                    *x += cx[c];
                }
            }
        });
        level.smooth(b, x, t, SMOOTHING);
    }

    /// Solves A·x = b to the relative residual `tolerance` by conjugate
    /// gradients with a V-cycle as preconditioner, from x = 0; returns the
    /// iterations.
    pub fn solve(&self, b: &[f64], x: &mut [f64], tolerance: f64, s: &mut Scratch) -> usize {
        let fine = &self.levels[0];
        x.iter_mut().for_each(|v| *v = 0.0);
        let bb = dot(b, b);
        if bb == 0.0 {
            return 0;
        }
        s.r.copy_from_slice(b);
        self.precondition(&s.r, &mut s.z, &mut s.levels);
        s.p.copy_from_slice(&s.z);
        let mut rz = dot(&s.r, &s.z);
        let target = tolerance * tolerance * bb;
        for it in 1..=MAX_ITERATIONS {
            fine.apply(&s.p, &mut s.q);
            let pq = dot(&s.p, &s.q);
            if !(pq > 0.0) {
                return it;
            }
            let alpha = rz / pq;
            x.par_iter_mut().zip(&s.p).for_each(|(x, p)| *x += alpha * p);
            s.r.par_iter_mut().zip(&s.q).for_each(|(r, q)| *r -= alpha * q);
            if dot(&s.r, &s.r) < target {
                return it;
            }
            self.precondition(&s.r, &mut s.z, &mut s.levels);
            let rz_new = dot(&s.r, &s.z);
            let beta = rz_new / rz;
            rz = rz_new;
            s.p.par_iter_mut().zip(&s.z).for_each(|(p, z)| *p = z + beta * *p);
        }
        MAX_ITERATIONS
    }

    /// y = A·v on the voxels (for tests).
    pub fn apply(&self, v: &[f64], y: &mut [f64]) {
        self.levels[0].apply(v, y);
    }
}

/// Σ a·b in fixed chunks summed in order (thread-count independent).
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let parts: Vec<f64> = a
        .par_chunks(CHUNK)
        .zip(b.par_chunks(CHUNK))
        .map(|(a, b)| a.iter().zip(b).map(|(x, y)| x * y).sum())
        .collect();
    parts.iter().sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A cloud of uneven σt with clear holes: the solve's residual meets
    /// its tolerance, and the solution agrees with many Jacobi-preconditioned
    /// iterations' (an independent solve of the same operator).
    #[test]
    fn the_multigrid_solve_meets_its_tolerance_on_an_uneven_cloud() {
        let dims = [19, 14, 11];
        let n: usize = dims.iter().product();
        let sigma: Vec<f32> = (0..n)
            .map(|c| {
                let p = [c % 19, (c / 19) % 14, c / (19 * 14)];
                let r2 =
                    (p[0] as f32 - 9.0).powi(2) + (p[1] as f32 - 7.0).powi(2) + (p[2] as f32 - 5.0).powi(2);
                if r2 < 40.0 && (p[0] + p[1] * 3 + p[2]) % 11 != 0 {
                    0.5 + 3.0 * ((p[0] * 7 + p[1] * 5 + p[2] * 3) % 13) as f32
                } else {
                    0.0
                }
            })
            .collect();
        let medium = Medium { sigma_t: &sigma, dims, voxel_size: 1.0, albedo: 0.999, g: 0.8 };
        let d = Diffusion::new(&medium, 0.999);
        assert!(d.depth() >= 3, "{} levels", d.depth());
        let b: Vec<f64> =
            (0..n).map(|c| if sigma[c] > 0.0 { ((c * 37) % 17) as f64 - 8.0 } else { 0.0 }).collect();
        let mut x = vec![0.0; n];
        let mut s = d.scratch();
        let iterations = d.solve(&b, &mut x, 1e-10, &mut s);
        assert!(iterations < MAX_ITERATIONS);
        let mut ax = vec![0.0; n];
        d.apply(&x, &mut ax);
        let (res, bb): (f64, f64) = (ax.iter().zip(&b).map(|(a, b)| (a - b).powi(2)).sum(), dot(&b, &b));
        assert!(res.sqrt() <= 1e-9 * bb.sqrt(), "residual {:e}", res.sqrt() / bb.sqrt());
        // Plain Jacobi-preconditioned CG, written out.
        let diag = &d.levels[0].diag;
        let (mut y, mut r) = (vec![0.0; n], b.clone());
        let mut z: Vec<f64> = r.iter().zip(diag).map(|(r, d)| r / d).collect();
        let mut p = z.clone();
        let mut rz = dot(&r, &z);
        for _ in 0..20_000 {
            let mut q = vec![0.0; n];
            d.apply(&p, &mut q);
            let alpha = rz / dot(&p, &q);
            y.iter_mut().zip(&p).for_each(|(y, p)| *y += alpha * p);
            r.iter_mut().zip(&q).for_each(|(r, q)| *r -= alpha * q);
            if dot(&r, &r) < 1e-26 * bb {
                break;
            }
            z = r.iter().zip(diag).map(|(r, d)| r / d).collect();
            let rz_new = dot(&r, &z);
            p = z.iter().zip(&p).map(|(z, p)| z + rz_new / rz * p).collect();
            rz = rz_new;
        }
        let scale = y.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        for c in 0..n {
            assert!((x[c] - y[c]).abs() <= 1e-7 * scale, "cell {c}: {} vs {}", x[c], y[c]);
        }
    }
}
