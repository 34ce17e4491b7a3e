//! The converged mode: multiple scattering iterated until it stops changing.
//!
//! Discrete ordinates with an SH source: each iteration marches every sample
//! direction across the whole grid along its own dominant axis, carrying
//! radiance with the half-segment rule and adding `albedo·(1 − T)·J` per
//! half segment, where J is the phase-weighted incident light of the
//! previous iteration (the sun's single scatter exact, the rest from SH);
//! the new coefficients are the projection of the marched radiance (eq 19
//! with every direction marched, none approximated by ξ).
//!
//! Plain source iteration converges like the spectral radius ρ (about the
//! albedo in thick cloud), so at albedo near 1 the change per iteration
//! badly underestimates the remaining error. The iteration therefore
//! estimates ρ from successive changes and stops on the estimated error
//! `change·ρ/(1 − ρ)` (with the slowest ρ seen), not on the change; it starts from the fast mode's
//! result, and once ρ is steady it jumps ahead by that estimate (Aitken
//! extrapolation along the slowest mode), which cuts the iterations at
//! albedo near 1. It reports iterations, the last change and the estimated error,
//! and says when `max_iterations` stopped it first.

use rayon::prelude::*;
use serde::Serialize;

use super::model::{henyey_greenstein, Component, Environment, Medium};
use super::sh::{self, Quadrature};
use super::sweep::March;
use super::{Effects, Lit};

#[derive(Clone, Debug, Serialize)]
pub struct Convergence {
    pub iterations: usize,
    /// Relative L2 change of the k = 0 coefficient in the last iteration.
    pub residual: f64,
    /// Estimated spectral radius of the iteration.
    pub rho: f64,
    /// `residual·ρ_max/(1 − ρ_max)` with the slowest ρ seen: the estimated
    /// remaining relative error.
    pub estimated_error: f64,
    pub converged: bool,
    /// How often the iteration jumped ahead along its slowest mode.
    pub extrapolations: usize,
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
    let dims = medium.dims;
    let cells = medium.sigma_t.len();
    let k_count = sh::coefficient_count(bands);
    let h = medium.voxel_size;
    let scatters = effects.forward_scattering || effects.backward_scattering;
    let albedo = if scatters { medium.albedo } else { 0.0 };
    let t_sun: Vec<f32> = start.tau_sun.iter().map(|t| (-t).exp()).collect();
    let zonal = sh::hg_zonal(medium.g, bands);
    let sun_lit = start.sun.is_some();

    struct Direction {
        march: March,
        proj: Vec<f32>,
        conv: Vec<f32>,
        sun_phase: f32,
        background: f32,
    }
    let directions: Vec<Direction> = dirs
        .directions
        .iter()
        .zip(&dirs.weights)
        .map(|(&w, &weight)| {
            let mut y = vec![0.0f32; k_count];
            sh::eval(bands, w, &mut y);
            let mut conv = y.clone();
            sh::convolve(&mut conv, &zonal);
            Direction {
                march: March::new(w, dims, h),
                proj: y.iter().map(|v| v * weight).collect(),
                conv,
                sun_phase: if sun_lit { henyey_greenstein(medium.g, env.sun.dot(w)) } else { 0.0 },
                background: env.background(component, w),
            }
        })
        .collect();

    // Changes are relative to the solution, but never to less than 1e-6 of
    // the start: in an opaque block light decays towards zero, and its
    // relative change would stay put although the iteration converges.
    let floor: f64 =
        1e-12 * start.diffuse.iter().step_by(k_count).map(|v| (*v as f64) * (*v as f64)).sum::<f64>();
    let mut old = start.diffuse;
    let mut new = vec![0.0f32; cells * k_count];
    let mut report = Convergence {
        iterations: 0,
        residual: f64::INFINITY,
        rho: 0.0,
        estimated_error: f64::INFINITY,
        converged: false,
        extrapolations: 0,
        diverged: false,
        problem: None,
        usable: true,
    };
    let (mut last_abs, mut min_abs, mut growing) = (f64::NAN, f64::INFINITY, 0usize);
    let mut last_change = f64::NAN;
    // Iterations since the start or the last extrapolation.
    let mut plain = 0usize;
    let mut rho_max = 0.0f64;
    // One bar per iteration over the directions, on a terminal only.
    let bar = crate::progress::bar(directions.len() as u64, component.name());
    while report.iterations < max_iterations {
        new.iter_mut().for_each(|v| *v = 0.0);
        bar.set_position(0);
        bar.set_message(format!("{} #{}", component.name(), report.iterations + 1));
        for d in &directions {
            bar.inc(1);
            let source = Source { t_sun: &t_sun, sun_phase: d.sun_phase, conv: &d.conv, coeffs: &old };
            march_one(medium, &d.march, d.background, albedo, &source, &d.proj, &mut new);
        }
        report.iterations += 1;
        let (mut diff, mut norm) = (0.0f64, 0.0f64);
        for c in 0..cells {
            let (a, b) = (new[k_count * c] as f64, old[k_count * c] as f64);
            diff += (a - b) * (a - b);
            norm += a * a;
        }
        let norm = norm.max(floor);
        let change = if norm > 0.0 { (diff / norm).sqrt() } else { 0.0 };
        std::mem::swap(&mut old, &mut new);
        plain += 1;
        if !(diff.is_finite() && norm.is_finite()) {
            report.residual = f64::INFINITY;
            report.diverged = true;
            report.problem = Some("diverged: its values overflowed, so it was stopped".into());
            report.usable = false;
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
            report.diverged = true;
            let how = if growing >= GROWING {
                format!("grew for {growing} iterations in a row")
            } else {
                format!("grew to {:.0}x its smallest", abs / min_abs)
            };
            report.problem =
                Some(format!("diverged: the change between iterations {how}, so it was stopped"));
            report.usable = false;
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
    bar.finish_and_clear();
    if report.problem.is_none() && !report.converged {
        report.problem = Some(format!(
            "did not converge: lighting.max_iterations ({max_iterations}) stopped it above the tolerance"
        ));
    }
    if report.usable {
        // The iteration marches non-negative radiance, so only a jump ahead
        // can make the mean radiance (k = 0) negative.
        let (mut worst, mut peak, mut at) = (0.0f32, 0.0f32, 0usize);
        for (c, v) in old.iter().step_by(k_count).enumerate() {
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
    (Lit { diffuse: old, ..start }, report)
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
