//! The converged mode: multiple scattering iterated until it stops changing.
//!
//! Discrete ordinates with an SH source: each iteration (one *sweep*)
//! marches every sample direction across the whole grid along its own
//! dominant axis, carrying radiance with the half-segment rule and adding
//! `albedo·(1 − T)·J` per half segment, where J is the phase-weighted
//! incident light of the previous iterate (the sun's single scatter exact,
//! the rest from SH, clamped at 0); the new coefficients are the projection
//! of the marched radiance (eq 19 with every direction marched, none
//! approximated by ξ). Call one sweep `x ↦ F(x)`; the solution is its fixed
//! point. Iterations are counted in sweeps.
//!
//! Plain source iteration (`x ← F(x)`, [`Method::Plain`]) converges like the
//! spectral radius ρ of F, which in thick cloud is about the albedo: at
//! albedo 0.999 a 1e-3 error takes thousands of sweeps. The default,
//! [`Method::Accelerated`], needs tens:
//!
//! - **Diffusion synthetic acceleration (DSA).** After each sweep the slow
//!   error, nearly isotropic and smooth, obeys a diffusion equation driven
//!   by the sweep's change: `−∇·D∇ε + σa·ε = σs·(F(x) − x)₀` on the cloud's
//!   voxels (cell-centred, 7 points, harmonic-mean face coefficients,
//!   Marshak vacuum faces towards clear air and the box; `D = 1/(3σt(1 −
//!   albedo·g))`, `σa = (1 − albedo)·σt`), solved by conjugate gradients with a
//!   multigrid preconditioner ([`super::diffusion`]), to a tolerance that
//!   tightens as the iteration converges. `G(x) = F(x) + ε` (ε added to the k = 0
//!   coefficient) has the same fixed point as F, and its spectral radius is
//!   far below F's.
//! - **Anderson acceleration** (Walker & Ni 2011; for a linear map it is
//!   GMRES on `(I − G)x = b`, a Krylov method on the preconditioned sweep)
//!   on G with the last [`WINDOW`] differences: robust where the diffusion
//!   discretisation is not consistent with the transport (optically thick
//!   voxels), and, unlike GMRES, it works on the clamped, slightly nonlinear
//!   F itself, so the fixed point is exactly plain iteration's.
//!
//! The result is always the last sweep's output F(x), whose mean radiance
//! (k = 0) is non-negative because the sweep marches non-negative radiance;
//! its error is estimated as `|ε| + |G(x) − x|·ρ/(1 − ρ)` (relative L2 of
//! k = 0): the diffusion solve's predicted correction plus what the
//! accelerated iteration has left, contracting at ρ, the largest spectral
//! radius of G estimated so far from Anderson's history (the eigenvalues of
//! G restricted to the span of its last steps). Plain iteration estimates ρ
//! from successive changes and stops on `change·ρ/(1 − ρ)`; it jumps ahead
//! along its slowest mode once ρ is steady (Aitken extrapolation). Both
//! report iterations, the last change and the estimated error, and say
//! when `max_iterations` stopped them first.

use rayon::prelude::*;
use serde::Serialize;

use super::diffusion::Diffusion;
use super::model::{Component, Environment, Medium};
use super::sh::{self, Quadrature};
use super::sweep::March;
use super::{Effects, Lit};

/// How the converged mode iterates (see the module documentation).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub enum Method {
    /// Source iteration with Aitken jumps: thousands of sweeps near albedo 1.
    Plain,
    /// Diffusion-synthetic acceleration with Anderson acceleration on top.
    #[default]
    Accelerated,
}

#[derive(Clone, Debug, Serialize)]
pub struct Convergence {
    pub method: Method,
    /// Sweeps of all directions.
    pub iterations: usize,
    /// Relative L2 change of the k = 0 coefficient in the last sweep
    /// (`|F(x) − x| / |F(x)|`).
    pub residual: f64,
    /// Estimated spectral radius of the iteration (plain: of the sweep;
    /// accelerated: of the diffusion-accelerated sweep G).
    pub rho: f64,
    /// The estimated remaining relative error of the result (k = 0, L2).
    pub estimated_error: f64,
    pub converged: bool,
    /// Plain: how often the iteration jumped ahead along its slowest mode.
    /// Accelerated: how many steps used Anderson's history.
    pub extrapolations: usize,
    /// Conjugate-gradient iterations of all diffusion solves (accelerated).
    pub diffusion_iterations: usize,
    /// Seconds spent in the sweeps and in the diffusion solves.
    pub sweep_seconds: f64,
    pub diffusion_seconds: f64,
    /// The change grew instead of shrinking: the iteration was stopped.
    pub diverged: bool,
    /// Why the result is not a converged solution (None when it is).
    pub problem: Option<String>,
    /// False when the result must not be written at all (diverged, not
    /// finite), whatever `allow_unconverged` says.
    pub usable: bool,
}

/// Consecutive plain iterations whose absolute change grew that make the
/// iteration count as diverging. A contraction's changes shrink
/// geometrically; a few growing in a row (after the first iterations from
/// the start or a jump) only happen when the operator gains energy (e.g.
/// clamped, ringing SH lobes at albedo 1 and |g| near 1).
const GROWING: usize = 4;
/// An absolute change this many times the smallest seen is divergence too,
/// however it got there.
const BLOW_UP: f64 = 1e3;
/// Anderson acceleration's history: the last this many steps.
pub const WINDOW: usize = 6;
/// The diffusion solve stops at this relative residual (it only has to be
/// a good preconditioner: Anderson absorbs the rest).
const DIFFUSION_TOLERANCE: f64 = 1e-3;
/// Relative changes above this are resolved by f32 arithmetic (well above
/// its rounding, ~6e-8).
const RESOLVED: f64 = 1e-5;
/// The smallest relative error an f32 solve resolves near albedo 1: two
/// solves of the same fixed point differ by about 1e-6, and the changes of
/// one stall at rounding (~7e-8, ×ρ/(1 − ρ) and the diffusion's gain).
/// A tolerance below it is met at it.
pub const RESOLUTION: f64 = 3e-6;
/// Elements per chunk of the deterministic parallel reductions: the sums
/// are formed per chunk and added in order, so the result does not depend
/// on the thread count.
const CHUNK: usize = 1 << 14;

/// Writes to disjoint cells of one buffer from parallel rows.
#[derive(Clone, Copy)]
struct Shared(*mut f32);
// SAFETY: every parallel task writes a distinct set of cells (see `march_one`).
unsafe impl Send for Shared {}
unsafe impl Sync for Shared {}

impl Shared {
    /// # Safety
    /// `i` is in bounds and no other thread touches it meanwhile.
    unsafe fn add(&self, i: usize, v: f32) {
        *self.0.add(i) += v;
    }
}

#[allow(clippy::too_many_arguments)]
pub fn light(
    medium: &Medium,
    env: &Environment,
    component: Component,
    effects: &Effects,
    bands: usize,
    dirs: &Quadrature,
    start: Lit,
    tolerance: f64,
    max_iterations: usize,
) -> (Lit, Convergence) {
    light_with(
        Method::Accelerated,
        medium,
        env,
        component,
        effects,
        bands,
        dirs,
        start,
        tolerance,
        max_iterations,
    )
}

/// [`light`] with a chosen [`Method`].
#[allow(clippy::too_many_arguments)]
pub fn light_with(
    method: Method,
    medium: &Medium,
    env: &Environment,
    component: Component,
    effects: &Effects,
    bands: usize,
    dirs: &Quadrature,
    start: Lit,
    tolerance: f64,
    max_iterations: usize,
) -> (Lit, Convergence) {
    // The iteration holds every voxel (the fast sweep's start holds the
    // voxels with medium).
    let start = start.to_dense(medium.sigma_t.len());
    let transport = Transport::new(medium, env, component, effects, bands, dirs, &start);
    let k_count = transport.k_count;
    // Changes are relative to the solution, but never to less than 1e-6 of
    // the start: in an opaque block light decays towards zero, and its
    // relative change would stay put although the iteration converges.
    let floor: f64 =
        1e-12 * start.diffuse.iter().step_by(k_count).map(|v| (*v as f64) * (*v as f64)).sum::<f64>();
    let mut report = Convergence {
        method,
        iterations: 0,
        residual: f64::INFINITY,
        rho: 0.0,
        estimated_error: f64::INFINITY,
        converged: false,
        extrapolations: 0,
        diffusion_iterations: 0,
        sweep_seconds: 0.0,
        diffusion_seconds: 0.0,
        diverged: false,
        problem: None,
        usable: true,
    };
    // One bar per iteration over the directions, on a terminal only.
    let bar = crate::progress::bar(transport.directions.len() as u64, component.name());
    let x = start.diffuse.clone();
    let mut result = match method {
        Method::Plain => plain(&transport, x, floor, tolerance, max_iterations, &mut report, &bar),
        Method::Accelerated => {
            accelerated(&transport, x, floor, tolerance, max_iterations, &mut report, &bar)
        }
    };
    if method == Method::Accelerated && report.diverged && report.iterations < max_iterations {
        // The accelerated steps can overshoot where the diffusion
        // correction is far from the transport (optically very thick
        // voxels): fall back to plain iteration from the start, which
        // judges divergence as it always has. Iterations count both.
        let spent = report.iterations;
        report.iterations = 0;
        (report.diverged, report.problem, report.usable, report.rho) = (false, None, true, 0.0);
        report.method = Method::Plain;
        result = plain(
            &transport,
            start.diffuse.clone(),
            floor,
            tolerance,
            max_iterations - spent,
            &mut report,
            &bar,
        );
        report.iterations += spent;
    }
    bar.finish_and_clear();
    if report.problem.is_none() && !report.converged {
        report.problem = Some(format!(
            "did not converge: lighting.max_iterations ({max_iterations}) stopped it above the tolerance"
        ));
    }
    if report.usable {
        // The sweep marches non-negative radiance, so only a jump ahead
        // (plain) could make the mean radiance (k = 0) negative.
        let (mut worst, mut peak, mut at) = (0.0f32, 0.0f32, 0usize);
        for (c, v) in result.iter().step_by(k_count).enumerate() {
            if !v.is_finite() {
                report.problem = Some(format!("produced a non-finite radiance at cell {c}"));
                report.usable = false;
                break;
            }
            peak = peak.max(*v);
            if *v < worst {
                (worst, at) = (*v, c);
            }
        }
        if report.usable && worst < -1e-6 * peak.max(f32::MIN_POSITIVE) {
            report.converged = false;
            let p = format!("produced a negative mean radiance ({worst:.3e} at cell {at}, peak {peak:.3e})");
            report.problem = Some(match report.problem.take() {
                Some(q) => format!("{q}, and {p}"),
                None => p,
            });
        }
    }
    (Lit { diffuse: result, ..start }, report)
}

/// Source iteration with Aitken jumps along the slowest mode.
fn plain(
    transport: &Transport,
    mut old: Vec<f32>,
    floor: f64,
    tolerance: f64,
    max_iterations: usize,
    report: &mut Convergence,
    bar: &indicatif::ProgressBar,
) -> Vec<f32> {
    let k_count = transport.k_count;
    let mut new = vec![0.0f32; old.len()];
    let (mut last_abs, mut min_abs, mut growing) = (f64::NAN, f64::INFINITY, 0usize);
    let mut last_change = f64::NAN;
    // Iterations since the start or the last extrapolation.
    let mut plain = 0usize;
    let mut rho_max = 0.0f64;
    while report.iterations < max_iterations {
        let t = std::time::Instant::now();
        transport.sweep(&old, &mut new, bar, report.iterations + 1);
        report.sweep_seconds += t.elapsed().as_secs_f64();
        report.iterations += 1;
        let (diff, norm) = change_k0(&new, &old, k_count);
        let norm = norm.max(floor);
        let change = if norm > 0.0 { (diff / norm).sqrt() } else { 0.0 };
        std::mem::swap(&mut old, &mut new);
        plain += 1;
        if !(diff.is_finite() && norm.is_finite()) {
            overflowed(report);
            break;
        }
        // The absolute change (not relative to the solution, which grows
        // with a diverging iteration and hides it).
        let abs = diff.sqrt();
        if plain >= 2 {
            growing = if abs > last_abs { growing + 1 } else { 0 };
            min_abs = min_abs.min(abs);
        }
        last_abs = abs;
        if abs > 0.0 && (growing >= GROWING || abs > BLOW_UP * min_abs) {
            report.residual = change;
            let how = if growing >= GROWING {
                format!("grew for {growing} iterations in a row")
            } else {
                format!("grew to {:.0}x its smallest", abs / min_abs)
            };
            diverged(report, &how);
            break;
        }
        let last_rho = report.rho;
        // ρ is only measured across plain iterations, and not from the
        // first change after the start or a jump, which is of another kind
        // (e.g. the fast mode's own error).
        if plain >= 3 && last_change > 0.0 {
            report.rho = (change / last_change).min(0.999_999);
        }
        last_change = change;
        report.residual = change;
        report.estimated_error = if change == 0.0 {
            0.0
        } else if plain >= 3 {
            // The slowest ρ seen so far: a jump removes most of the slowest
            // mode but not all, and what is left still decays at that rate.
            rho_max = rho_max.max(report.rho);
            change * rho_max / (1.0 - rho_max)
        } else {
            f64::INFINITY
        };
        if report.estimated_error < tolerance {
            report.converged = true;
            break;
        }
        // Once the slowest mode dominates (ρ steady), jump ahead along it:
        // the remaining error is about ρ/(1 − ρ) times the last change
        // (Aitken extrapolation), capped so a poor estimate cannot blow up.
        if plain >= 5 && (report.rho - last_rho).abs() < 0.02 * report.rho && report.rho < 0.999 {
            let f = (report.rho / (1.0 - report.rho)).min(10.0) as f32;
            old.iter_mut().zip(&new).for_each(|(a, b)| *a += f * (*a - *b));
            report.extrapolations += 1;
            plain = 0;
        }
    }
    old
}

fn overflowed(report: &mut Convergence) {
    report.residual = f64::INFINITY;
    report.diverged = true;
    report.problem = Some("diverged: its values overflowed, so it was stopped".into());
    report.usable = false;
}

fn diverged(report: &mut Convergence, how: &str) {
    report.diverged = true;
    report.problem = Some(format!("diverged: the change between iterations {how}, so it was stopped"));
    report.usable = false;
}

/// Σ (a − b)² and Σ a² over the k = 0 coefficients.
fn change_k0(a: &[f32], b: &[f32], k_count: usize) -> (f64, f64) {
    let (mut diff, mut norm) = (0.0f64, 0.0f64);
    for (x, y) in a.iter().step_by(k_count).zip(b.iter().step_by(k_count)) {
        let (x, y) = (*x as f64, *y as f64);
        diff += (x - y) * (x - y);
        norm += x * x;
    }
    (diff, norm)
}

/// Diffusion-synthetic acceleration with Anderson acceleration on top (see
/// the module documentation). Returns the last sweep's output.
fn accelerated(
    transport: &Transport,
    mut x: Vec<f32>,
    floor: f64,
    tolerance: f64,
    max_iterations: usize,
    report: &mut Convergence,
    bar: &indicatif::ProgressBar,
) -> Vec<f32> {
    let k_count = transport.k_count;
    let n = x.len();
    let cells = n / k_count;
    let diffusion = Diffusion::new(transport.medium, transport.albedo);
    let mut fx = vec![0.0f32; n];
    // G(x) − x, and the previous x and G(x) − x for the next differences.
    let mut f = vec![0.0f32; n];
    let (mut x_prev, mut f_prev, mut fx_prev) = (vec![0.0f32; n], vec![0.0f32; n], vec![0.0f32; n]);
    let mut history = History::new(WINDOW, n);
    let mut rhs = vec![0.0f64; cells];
    let mut eps = vec![0.0f64; cells];
    let mut scratch = diffusion.scratch();
    let (mut min_abs, mut last_abs, mut growing) = (f64::INFINITY, f64::NAN, 0usize);
    let mut rho_max = 0.0f64;
    while report.iterations < max_iterations {
        let t = std::time::Instant::now();
        transport.sweep(&x, &mut fx, bar, report.iterations + 1);
        report.sweep_seconds += t.elapsed().as_secs_f64();
        report.iterations += 1;
        let (diff, norm) = change_k0(&fx, &x, k_count);
        if !(diff.is_finite() && norm.is_finite()) {
            overflowed(report);
            break;
        }
        let norm = norm.max(floor);
        let change = if norm > 0.0 { (diff / norm).sqrt() } else { 0.0 };
        report.residual = change;
        // The diffusion correction of the sweep's change.
        for c in 0..cells {
            rhs[c] = diffusion.scattering[c] * (fx[k_count * c] as f64 - x[k_count * c] as f64);
        }
        // Solved as accurately as the iteration needs: a relative error δ
        // in ε leaves about δ·change for the next steps, so far from the
        // solution a loose solve does (inexact Newton's forcing term).
        let inner = (0.1 * change).clamp(DIFFUSION_TOLERANCE, 0.1);
        let t = std::time::Instant::now();
        report.diffusion_iterations += diffusion.solve(&rhs, &mut eps, inner, &mut scratch);
        report.diffusion_seconds += t.elapsed().as_secs_f64();
        let eps_norm: f64 = eps.iter().map(|e| e * e).sum();
        // f = G(x) − x = F(x) + ε − x.
        f.par_chunks_mut(CHUNK * k_count)
            .zip(fx.par_chunks(CHUNK * k_count))
            .zip(x.par_chunks(CHUNK * k_count))
            .enumerate()
            .for_each(|(i, ((f, fx), x))| {
                for ((a, b), c) in f.iter_mut().zip(fx).zip(x) {
                    *a = b - c;
                }
                for (j, a) in f.iter_mut().step_by(k_count).enumerate() {
                    *a += eps[i * CHUNK + j] as f32;
                }
            });
        let f_diff: f64 = f.iter().step_by(k_count).map(|v| (*v as f64) * (*v as f64)).sum();
        // Divergence: the accelerated change is not monotone, so only a
        // blow-up or a long growth counts.
        let abs = diff.sqrt();
        if report.iterations >= 2 {
            growing = if abs > last_abs { growing + 1 } else { 0 };
            min_abs = min_abs.min(abs);
        }
        last_abs = abs;
        if abs > 0.0 && (growing >= 2 * GROWING || abs > BLOW_UP * min_abs) {
            let how = if growing >= 2 * GROWING {
                format!("grew for {growing} iterations in a row")
            } else {
                format!("grew to {:.0}x its smallest", abs / min_abs)
            };
            diverged(report, &how);
            break;
        }
        // The history's newest step.
        if report.iterations >= 2 {
            history.push(&x, &x_prev, &f, &f_prev, &fx, &fx_prev);
        }
        // Near f32's resolution the differences are rounding noise: ρ is
        // then no longer measured, and the iteration continues without
        // Anderson's history (a deterministic map that settles).
        let resolved = change > RESOLVED;
        let rho = if resolved { history.spectral_radius(false) } else { 0.0 };
        if resolved && history.len() >= 2 {
            rho_max = rho_max.max(rho);
            // Plain iteration would diverge when the sweep itself gains
            // energy along some mode (clamped, ringing lobes at albedo 1):
            // its fixed point is then no sum of scattering orders, and is
            // refused even though the accelerated iteration may reach it.
            let rho_sweep = history.spectral_radius(true);
            if rho_sweep >= 1.0 || rho_max >= 1.0 {
                diverged(
                    report,
                    &format!(
                        "would grow by {:.3} per iteration along its slowest mode",
                        rho_sweep.max(rho_max)
                    ),
                );
                break;
            }
        }
        report.rho = rho_max;
        report.estimated_error = if change == 0.0 {
            0.0
        } else if history.len() >= 2 {
            ((eps_norm / norm).sqrt() + (f_diff / norm).sqrt() * rho_max / (1.0 - rho_max)).max(change)
        } else {
            f64::INFINITY
        };
        if report.estimated_error < tolerance.max(RESOLUTION) {
            report.converged = true;
            break;
        }
        if report.iterations >= max_iterations {
            break;
        }
        // The next x: x + f − (ΔX + ΔF)·γ with γ = argmin |f − ΔF·γ|.
        x_prev.copy_from_slice(&x);
        f_prev.copy_from_slice(&f);
        fx_prev.copy_from_slice(&fx);
        let gamma = if resolved { history.least_squares(&f) } else { Vec::new() };
        if !gamma.is_empty() {
            report.extrapolations += 1;
        }
        history.step(&mut x, &f, &gamma);
    }
    fx
}

/// Anderson acceleration's last differences ΔX = x − x_prev and
/// ΔF = f − f_prev, with their inner products.
struct History {
    dx: Vec<Vec<f32>>,
    df: Vec<Vec<f32>>,
    /// The sweep's own residual differences Δ(F(x) − x), for F's spectral radius.
    dd: Vec<Vec<f32>>,
    /// The order in which the slots were filled, oldest first.
    order: Vec<usize>,
    window: usize,
    /// Inner products by slot: ΔF·ΔF, ΔX·ΔX, ΔX_i·ΔF_j.
    ff: Vec<Vec<f64>>,
    xx: Vec<Vec<f64>>,
    xf: Vec<Vec<f64>>,
    xd: Vec<Vec<f64>>,
}

impl History {
    fn new(window: usize, _n: usize) -> History {
        History {
            dx: Vec::new(),
            df: Vec::new(),
            dd: Vec::new(),
            order: Vec::new(),
            window,
            ff: vec![vec![0.0; window]; window],
            xx: vec![vec![0.0; window]; window],
            xf: vec![vec![0.0; window]; window],
            xd: vec![vec![0.0; window]; window],
        }
    }

    fn len(&self) -> usize {
        self.order.len()
    }

    #[allow(clippy::too_many_arguments)]
    fn push(&mut self, x: &[f32], x_prev: &[f32], f: &[f32], f_prev: &[f32], fx: &[f32], fx_prev: &[f32]) {
        let slot = if self.dx.len() < self.window {
            self.dx.push(vec![0.0; x.len()]);
            self.df.push(vec![0.0; x.len()]);
            self.dd.push(vec![0.0; x.len()]);
            self.dx.len() - 1
        } else {
            self.order.remove(0)
        };
        self.order.retain(|s| *s != slot);
        self.dx[slot].par_iter_mut().zip(x.par_iter().zip(x_prev)).for_each(|(d, (a, b))| *d = a - b);
        self.df[slot].par_iter_mut().zip(f.par_iter().zip(f_prev)).for_each(|(d, (a, b))| *d = a - b);
        // Δ(F(x) − x) = ΔF(x) − ΔX.
        self.dd[slot]
            .par_iter_mut()
            .zip(fx.par_iter().zip(fx_prev))
            .zip(&self.dx[slot])
            .for_each(|((d, (a, b)), dx)| *d = (a - b) - dx);
        self.order.push(slot);
        for s in 0..self.dx.len() {
            self.xd[slot][s] = dot(&self.dx[slot], &self.dd[s]);
            self.xd[s][slot] = dot(&self.dx[s], &self.dd[slot]);
            let ff = dot(&self.df[slot], &self.df[s]);
            let xx = dot(&self.dx[slot], &self.dx[s]);
            (self.ff[slot][s], self.ff[s][slot]) = (ff, ff);
            (self.xx[slot][s], self.xx[s][slot]) = (xx, xx);
            self.xf[slot][s] = dot(&self.dx[slot], &self.df[s]);
            self.xf[s][slot] = dot(&self.dx[s], &self.df[slot]);
        }
    }

    /// γ = argmin |f − ΔF·γ| over the history (oldest first), by the normal
    /// equations in f64, dropping the oldest steps while they are singular.
    fn least_squares(&self, f: &[f32]) -> Vec<f64> {
        let rhs: Vec<f64> = self.order.iter().map(|&s| dot(&self.df[s], f)).collect();
        for skip in 0..self.order.len() {
            let slots = &self.order[skip..];
            let a: Vec<Vec<f64>> =
                slots.iter().map(|&i| slots.iter().map(|&j| self.ff[i][j]).collect()).collect();
            if let Some(g) = cholesky_solve(&a, &rhs[skip..]) {
                let mut gamma = vec![0.0; skip];
                gamma.extend(g);
                return gamma;
            }
        }
        Vec::new()
    }

    /// x ← x + f − (ΔX + ΔF)·γ.
    fn step(&self, x: &mut [f32], f: &[f32], gamma: &[f64]) {
        let cols: Vec<(&[f32], &[f32], f32)> = self
            .order
            .iter()
            .zip(gamma)
            .filter(|(_, g)| **g != 0.0)
            .map(|(&s, &g)| (&self.dx[s][..], &self.df[s][..], g as f32))
            .collect();
        x.par_chunks_mut(CHUNK).zip(f.par_chunks(CHUNK)).enumerate().for_each(|(i, (x, f))| {
            let o = i * CHUNK;
            for (j, (x, f)) in x.iter_mut().zip(f).enumerate() {
                let mut v = *x + *f;
                for (dx, df, g) in &cols {
                    v -= g * (dx[o + j] + df[o + j]);
                }
                *x = v;
            }
        });
    }

    /// The spectral radius of G (or, `of_sweep`, of F) restricted to the history's span: with
    /// G·ΔX = ΔX + ΔF (exact for a linear G), the least-squares matrix
    /// M = I + (ΔXᵀΔX)⁻¹ΔXᵀΔF, and ρ(M) = lim |M^(2^s)|^(1/2^s).
    fn spectral_radius(&self, of_sweep: bool) -> f64 {
        let slots = &self.order;
        let cross = if of_sweep { &self.xd } else { &self.xf };
        let m = slots.len();
        if m == 0 {
            return 0.0;
        }
        let a: Vec<Vec<f64>> =
            slots.iter().map(|&i| slots.iter().map(|&j| self.xx[i][j]).collect()).collect();
        let mut mat = vec![vec![0.0; m]; m];
        for (col, &j) in slots.iter().enumerate() {
            let b: Vec<f64> = slots.iter().map(|&i| cross[i][j]).collect();
            let Some(c) = cholesky_solve(&a, &b) else { return 0.0 };
            for row in 0..m {
                mat[row][col] = c[row] + if row == col { 1.0 } else { 0.0 };
            }
        }
        spectral_radius(mat)
    }
}

/// ρ(M) by repeated squaring: |M^(2^s)|^(1/2^s), normalised every step.
fn spectral_radius(mut mat: Vec<Vec<f64>>) -> f64 {
    let m = mat.len();
    let mut log = 0.0f64;
    let mut power = 1.0f64;
    for _ in 0..40 {
        let norm = mat.iter().flatten().map(|v| v * v).sum::<f64>().sqrt();
        if !(norm > 0.0 && norm.is_finite()) {
            return if norm == 0.0 { 0.0 } else { f64::INFINITY };
        }
        mat.iter_mut().flatten().for_each(|v| *v /= norm);
        log += norm.ln() / power;
        let mut sq = vec![vec![0.0; m]; m];
        for i in 0..m {
            for k in 0..m {
                let a = mat[i][k];
                for j in 0..m {
                    sq[i][j] += a * mat[k][j];
                }
            }
        }
        mat = sq;
        power *= 2.0;
    }
    let norm = mat.iter().flatten().map(|v| v * v).sum::<f64>().sqrt();
    if norm > 0.0 {
        (log + norm.ln() / power).exp()
    } else {
        0.0
    }
}

/// Solves A·x = b for a symmetric positive definite A; None when it is
/// not (numerically).
fn cholesky_solve(a: &[Vec<f64>], b: &[f64]) -> Option<Vec<f64>> {
    let m = b.len();
    let mut l = vec![vec![0.0; m]; m];
    let scale = (0..m).map(|i| a[i][i]).fold(0.0f64, f64::max);
    for i in 0..m {
        for j in 0..=i {
            let mut s = a[i][j];
            for k in 0..j {
                s -= l[i][k] * l[j][k];
            }
            if i == j {
                if !(s > 1e-13 * scale) {
                    return None;
                }
                l[i][i] = s.sqrt();
            } else {
                l[i][j] = s / l[j][j];
            }
        }
    }
    let mut y = vec![0.0; m];
    for i in 0..m {
        let s: f64 = (0..i).map(|k| l[i][k] * y[k]).sum();
        y[i] = (b[i] - s) / l[i][i];
    }
    let mut x = vec![0.0; m];
    for i in (0..m).rev() {
        let s: f64 = (i + 1..m).map(|k| l[k][i] * x[k]).sum();
        x[i] = (y[i] - s) / l[i][i];
    }
    x.iter().all(|v| v.is_finite()).then_some(x)
}

/// Σ a·b in f64, in fixed chunks summed in order (thread-count independent).
fn dot(a: &[f32], b: &[f32]) -> f64 {
    let parts: Vec<f64> = a
        .par_chunks(CHUNK)
        .zip(b.par_chunks(CHUNK))
        .map(|(a, b)| a.iter().zip(b).map(|(x, y)| *x as f64 * *y as f64).sum())
        .collect();
    parts.iter().sum()
}

/// One component's sweep: every direction marched with the SH source of
/// the previous iterate.
struct Transport<'a> {
    medium: &'a Medium<'a>,
    directions: Vec<Direction>,
    t_sun: Vec<f32>,
    albedo: f32,
    k_count: usize,
    name: &'static str,
}

struct Direction {
    march: March,
    proj: Vec<f32>,
    conv: Vec<f32>,
    sun_phase: f32,
    background: f32,
}

impl<'a> Transport<'a> {
    fn new(
        medium: &'a Medium<'a>,
        env: &Environment,
        component: Component,
        effects: &Effects,
        bands: usize,
        dirs: &Quadrature,
        start: &Lit,
    ) -> Transport<'a> {
        let dims = medium.dims;
        let k_count = sh::coefficient_count(bands);
        let h = medium.voxel_size;
        let scatters = effects.forward_scattering || effects.backward_scattering;
        let albedo = if scatters { medium.albedo } else { 0.0 };
        let t_sun: Vec<f32> = start.tau_sun.iter().map(|t| (-t).exp()).collect();
        let zonal = sh::hg_zonal(medium.g, bands);
        let sun_lit = start.sun.is_some();
        // The sun's lobe normalised over the directions ([`sh::sun_lobe`]).
        let lobe = sh::sun_lobe(medium.g, env.sun, dirs);
        let directions = dirs
            .directions
            .iter()
            .zip(&dirs.weights)
            .zip(&lobe)
            .map(|((&w, &weight), &sun_phase)| {
                let mut y = vec![0.0f32; k_count];
                sh::eval(bands, w, &mut y);
                let mut conv = y.clone();
                sh::convolve(&mut conv, &zonal);
                Direction {
                    march: March::new(w, dims, h),
                    proj: y.iter().map(|v| v * weight).collect(),
                    conv,
                    sun_phase: if sun_lit { sun_phase } else { 0.0 },
                    background: env.background(component, w),
                }
            })
            .collect();
        Transport { medium, directions, t_sun, albedo, k_count, name: component.name() }
    }

    /// out = F(coeffs): one sweep of every direction.
    fn sweep(&self, coeffs: &[f32], out: &mut [f32], bar: &indicatif::ProgressBar, iteration: usize) {
        out.iter_mut().for_each(|v| *v = 0.0);
        bar.set_position(0);
        bar.set_message(format!("{} #{iteration}", self.name));
        for d in &self.directions {
            bar.inc(1);
            let source = Source { t_sun: &self.t_sun, sun_phase: d.sun_phase, conv: &d.conv, coeffs };
            march_one(self.medium, &d.march, d.background, self.albedo, &source, &d.proj, out);
        }
    }
}

/// The phase-weighted incident light J of the previous iteration, for one
/// direction: the sun's single scatter plus the convolved SH coefficients.
struct Source<'a> {
    t_sun: &'a [f32],
    sun_phase: f32,
    conv: &'a [f32],
    coeffs: &'a [f32],
}

impl Source<'_> {
    #[inline(always)]
    fn at(&self, cell: usize) -> f32 {
        let k = self.conv.len();
        let c = &self.coeffs[k * cell..k * (cell + 1)];
        let diffuse: f32 = c.iter().zip(self.conv).map(|(a, b)| a * b).sum();
        (self.t_sun[cell] * self.sun_phase + diffuse).max(0.0)
    }
}

/// One direction's march over the whole grid, adding its projection
/// (`proj`: basis times quadrature weight) to `acc`.
fn march_one(
    medium: &Medium,
    march: &March,
    background: f32,
    albedo: f32,
    source: &Source,
    proj: &[f32],
    acc: &mut [f32],
) {
    let k_count = proj.len();
    let dims = medium.dims;
    let shape = march.shape(dims);
    let half = 0.5 * march.step;
    // Per slice: radiance, and per voxel its half-segment transmittance and
    // the light its half segment emits, (1 − T)·J. Interpolating T and
    // (1 − T)·J (rather than σ and J) keeps a uniform field exactly uniform
    // at the cloud's edges, where clear air (T = 1, nothing emitted) meets
    // cloud.
    let mut prev_l = vec![background; shape.len];
    let mut cur_l = vec![background; shape.len];
    let (mut prev_t, mut cur_t) = (vec![1.0f32; shape.len], vec![1.0f32; shape.len]);
    let (mut prev_q, mut cur_q) = (vec![0.0f32; shape.len], vec![0.0f32; shape.len]);
    let out = Shared(acc.as_mut_ptr());
    let len = acc.len();
    for &ia in &march.order {
        let width = shape.width;
        // Rows of the slice in parallel; each writes its own padded rows of
        // the slice buffers and its own cells of `acc`.
        let start = shape.pad * width;
        let l_rows = cur_l[start..].par_chunks_mut(width).take(shape.nc);
        let t_rows = cur_t[start..].par_chunks_mut(width).take(shape.nc);
        let q_rows = cur_q[start..].par_chunks_mut(width).take(shape.nc);
        l_rows.zip(t_rows).zip(q_rows).enumerate().for_each(|(ic, ((l_row, t_row), q_row))| {
            for ib in 0..shape.nb {
                let n = shape.at(ib, ic);
                let t_up = march.upstream(&shape, &prev_t, n);
                let q_up = march.upstream(&shape, &prev_q, n);
                let l_up = march.upstream(&shape, &prev_l, n);
                let cell = march.cell(dims, ia, ib, ic);
                let sigma = medium.sigma_t[cell];
                let x = ib + shape.pad;
                if sigma == 0.0 {
                    // Clear air: nothing scatters here, and nothing here is
                    // written out.
                    (t_row[x], q_row[x]) = (1.0, 0.0);
                    l_row[x] = t_up * l_up + albedo * q_up;
                    continue;
                }
                let t_here = (-half * sigma).exp();
                let q_here = (1.0 - t_here) * source.at(cell);
                (t_row[x], q_row[x]) = (t_here, q_here);
                let l = t_here * (t_up * l_up + albedo * q_up) + albedo * q_here;
                l_row[x] = l;
                assert!(k_count * (cell + 1) <= len);
                for (k, p) in proj.iter().enumerate() {
                    // SAFETY: `cell` is distinct for every (ib, ic) of the
                    // slice, and in bounds (checked above).
                    unsafe { out.add(k_count * cell + k, l * p) };
                }
            }
        });
        std::mem::swap(&mut prev_l, &mut cur_l);
        std::mem::swap(&mut prev_t, &mut cur_t);
        std::mem::swap(&mut prev_q, &mut cur_q);
    }
}
