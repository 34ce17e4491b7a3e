//! The paper's fast mode (eq 12–19): one sweep of slices away from the sun.
//!
//! Per voxel the incident light is sampled in N directions (a Fibonacci
//! set) and projected to SH with weights 4π/N (eq 19):
//! - **direct sun** (eq 12–15): the sun's beam, `T_sun·δ(ω − sun)`, kept
//!   exact: its transmittance is marched as optical depth and its
//!   projection is `T_sun·Y(sun)`. (The paper weights the sun sample by 4π/N
//!   like the others, which would make the sun's energy depend on N.)
//! - **forward light** (eq 16–18) for the sample directions within 78° of
//!   the sweep axis towards the sun: their upstream point lies in the slice
//!   just computed, so each sample carries the upstream sample, attenuated,
//!   plus the light the upstream voxel scatters into it, `albedo·(1 − T)·J`,
//!   where J is the phase-weighted incident light (the sun's single scatter
//!   exactly, the rest from the upstream voxel's SH coefficients).
//! - **backward light**, the paper's constant ξ, for the other directions:
//!   what the background would give through the cloud behind the voxel,
//!   plus that cloud's back-scatter, estimated as a share of
//!   `albedo·(1 − e^{−τ_b})` times the voxel's mean forward radiance, where τ_b is the optical depth
//!   behind the voxel along the sweep axis. In clear air it is exactly the
//!   background.
//!
//! One sweep, so light only ever moves downstream: the fast mode misses
//! light that scatters back towards the sun. The converged mode measures
//! what that costs.

use glam::Vec3;
use rayon::prelude::*;

use super::model::{henyey_greenstein, Component, Environment, Medium};
use super::sh::{self, Quadrature};
use super::sweep::{optical_depth, March};
use super::{Effects, Lit};

/// Forward samples are those whose cosine with the sweep axis is above this
/// (about 78°: 40% of the sphere). Closer to 90° the step to the upstream
/// slice grows as 1/cos; 0.2 keeps it within 5 cells.
const FORWARD_COS: f32 = 0.2;

/// The backward light's scattered part as a share of `albedo·(1 − e^{−τ_b})`
/// times the mean forward radiance. Chosen against the Monte Carlo
/// reference (`cumulus light-accuracy --paths 2048`: 16³ spheres of optical
/// diameter 0.5, 4 and 20, albedo 0.9, g 0.6). Fluence errors
/// (thin / medium / thick) for shares 0, 0.25, 0.5, 0.75 and 1:
/// 0.25/0.42/0.65, 0.22/0.30/0.52, 0.20/0.18/0.39, 0.18/0.14/0.30,
/// 0.16/0.24/0.34; the error of J seen from the sun's side grows past 0.5
/// (0.39 → 0.63 → 0.93 on the medium sphere), so 0.5 balances the two.
const BACKWARD_SHARE: f32 = 0.5;

pub fn light(
    medium: &Medium,
    env: &Environment,
    component: Component,
    effects: &Effects,
    bands: usize,
    dirs: &Quadrature,
) -> Lit {
    let dims = medium.dims;
    let cells = medium.sigma_t.len();
    let k_count = sh::coefficient_count(bands);
    let (albedo, h) = (medium.albedo, medium.voxel_size);
    let sun_lit = component == Component::Sun && effects.direct_sun;
    let tau_sun = if sun_lit { optical_depth(medium.sigma_t, dims, h, env.sun) } else { vec![0.0; cells] };

    // The sweep follows the sun's dominant axis whatever the component, so
    // every component sees the same forward/backward split.
    let sweep = March::new(env.sun, dims, h);
    let mut axis_dir = [0.0f32; 3];
    axis_dir[sweep.axis] = if env.sun.to_array()[sweep.axis] > 0.0 { 1.0 } else { -1.0 };
    let axis_dir = Vec3::from(axis_dir);
    let (fwd, bwd): (Vec<usize>, Vec<usize>) =
        (0..dirs.directions.len()).partition(|&j| dirs.directions[j].dot(axis_dir) > FORWARD_COS);

    // Behind-the-voxel optical depth, along the sweep axis away from the sun.
    let tau_back = optical_depth(medium.sigma_t, dims, h, -axis_dir);

    let basis = |w: Vec3| {
        let mut y = vec![0.0f32; k_count];
        sh::eval(bands, w, &mut y);
        y
    };
    let zonal = sh::hg_zonal(medium.g, bands);
    // Per forward direction: its march, its basis weighted for projection,
    // the phase-convolved basis (J from SH coefficients), the sun's single
    // scatter phase and its background radiance.
    struct Sample {
        march: March,
        proj: Vec<f32>,
        conv: Vec<f32>,
        sun_phase: f32,
        background: f32,
        /// The diffuse J of clear air (the background light, phase
        /// weighted): what lies upstream of the grid's boundary.
        clear_j: f32,
    }
    let mut clear = vec![0.0f32; k_count];
    for (&w, &weight) in dirs.directions.iter().zip(&dirs.weights) {
        let bg = env.background(component, w);
        basis(w).iter().zip(&mut clear).for_each(|(y, c)| *c += weight * bg * y);
    }
    let samples: Vec<Sample> = fwd
        .iter()
        .map(|&j| {
            let w = dirs.directions[j];
            let y = basis(w);
            let mut conv = y.clone();
            sh::convolve(&mut conv, &zonal);
            Sample {
                march: March::new_along(w, sweep.axis, dims, h),
                proj: y.iter().map(|v| v * dirs.weights[j]).collect(),
                sun_phase: if sun_lit { henyey_greenstein(medium.g, env.sun.dot(w)) } else { 0.0 },
                background: env.background(component, w),
                clear_j: clear.iter().zip(&conv).map(|(a, b)| a * b).sum(),
                conv,
            }
        })
        .collect();
    let fwd_weight: f32 = fwd.iter().map(|&j| dirs.weights[j]).sum();
    // Backward samples enter only through these two projections.
    let mut back_bg = vec![0.0f32; k_count];
    let mut back_one = vec![0.0f32; k_count];
    for &j in &bwd {
        let (w, y) = (dirs.directions[j], basis(dirs.directions[j]));
        let bg = env.background(component, w);
        for k in 0..k_count {
            back_bg[k] += dirs.weights[j] * bg * y[k];
            back_one[k] += dirs.weights[j] * y[k];
        }
    }

    let pad = samples.iter().map(|s| s.march.reach()).max().unwrap_or(0);
    let shape = sweep.shape_with_pad(dims, pad);
    let nf = samples.len();
    // Per forward sample and slice, per voxel: radiance, its half-segment
    // transmittance T, the light it emits over that half, (1 − T)·J, and
    // its diffuse J, packed so one upstream lookup reads all four.
    // Interpolating T and (1 − T)·J rather than σ and J keeps a uniform
    // field uniform at the cloud's edges (clear air: T = 1, nothing emitted).
    const L: usize = 0;
    const T: usize = 1;
    const Q: usize = 2;
    const J: usize = 3;
    let fresh: Vec<Vec<[f32; 4]>> =
        samples.iter().map(|s| vec![[s.background, 1.0, 0.0, s.clear_j]; shape.len]).collect();
    let (mut prev, mut cur) = (fresh.clone(), fresh);
    let mut coeffs = vec![0.0f32; cells * k_count];
    let slab = shape.nb * shape.nc;
    let mut slice_coeffs = vec![0.0f32; slab * k_count];
    let mut slice_tsun = vec![0.0f32; slab];
    for &ia in &sweep.order {
        for ic in 0..shape.nc {
            for ib in 0..shape.nb {
                slice_tsun[ib + shape.nb * ic] = (-tau_sun[sweep.cell(dims, ia, ib, ic)]).exp();
            }
        }
        // Forward samples, each its own slice buffers.
        cur.par_iter_mut().zip(prev.par_iter()).zip(samples.par_iter()).for_each(|((cur, prev), s)| {
            let half = 0.5 * s.march.step;
            for ic in 0..shape.nc {
                for ib in 0..shape.nb {
                    let n = shape.at(ib, ic);
                    let cell = sweep.cell(dims, ia, ib, ic);
                    let sigma = medium.sigma_t[cell];
                    let up = s.march.upstream4(&shape, prev, n);
                    let (q_up, j_up) = if effects.forward_scattering { (up[Q], up[J]) } else { (0.0, 0.0) };
                    let t_here = if sigma == 0.0 { 1.0 } else { (-half * sigma).exp() };
                    // The voxel's own J is not known yet in one sweep: its
                    // sun single scatter is exact, the upstream voxel's
                    // diffuse part stands in for the rest.
                    let j_here = if effects.forward_scattering {
                        (slice_tsun[ib + shape.nb * ic] * s.sun_phase + j_up).max(0.0)
                    } else {
                        0.0
                    };
                    cur[n][L] = t_here * (up[T] * up[L] + albedo * q_up) + (1.0 - t_here) * albedo * j_here;
                    cur[n][T] = t_here;
                }
            }
        });
        // Coefficients of this slice's voxels.
        slice_coeffs.par_chunks_mut(k_count * shape.nb).enumerate().for_each(|(ic, row)| {
            for ib in 0..shape.nb {
                let n = shape.at(ib, ic);
                let cell = sweep.cell(dims, ia, ib, ic);
                let c = &mut row[k_count * ib..k_count * (ib + 1)];
                c.iter_mut().for_each(|v| *v = 0.0);
                let mut mean = 0.0;
                for ((s, b), &j) in samples.iter().zip(&cur).zip(&fwd) {
                    let l = b[n][L];
                    mean += l * dirs.weights[j];
                    for k in 0..k_count {
                        c[k] += l * s.proj[k];
                    }
                }
                let behind = (-tau_back[cell]).exp();
                let scatter = if effects.backward_scattering && nf > 0 {
                    BACKWARD_SHARE * albedo * (1.0 - behind) * mean / fwd_weight
                } else {
                    0.0
                };
                for k in 0..k_count {
                    c[k] += behind * back_bg[k] + scatter * back_one[k];
                }
            }
        });
        // J of this slice for every forward sample, for the next slice.
        cur.par_iter_mut().zip(samples.par_iter()).for_each(|(b, s)| {
            for ic in 0..shape.nc {
                for ib in 0..shape.nb {
                    let v = ib + shape.nb * ic;
                    let c = &slice_coeffs[k_count * v..k_count * (v + 1)];
                    let diffuse: f32 = c.iter().zip(&s.conv).map(|(a, b)| a * b).sum();
                    let n = shape.at(ib, ic);
                    b[n][J] = diffuse;
                    b[n][Q] = (1.0 - b[n][T]) * (slice_tsun[v] * s.sun_phase + diffuse).max(0.0);
                }
            }
        });
        for ic in 0..shape.nc {
            for ib in 0..shape.nb {
                let v = ib + shape.nb * ic;
                let cell = sweep.cell(dims, ia, ib, ic);
                coeffs[k_count * cell..k_count * (cell + 1)]
                    .copy_from_slice(&slice_coeffs[k_count * v..k_count * (v + 1)]);
            }
        }
        std::mem::swap(&mut prev, &mut cur);
    }
    Lit::new(coeffs, tau_sun, bands, sun_lit.then_some(env.sun))
}
