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
//!   from the exact lobe, normalised over the sample directions
//!   ([`sh::sun_lobe`]), the rest from the upstream voxel's SH coefficients).
//! - **backward light**, the paper's constant ξ, for the other directions:
//!   what the background would give through the cloud behind the voxel,
//!   plus what that cloud reflects back: the cloud behind is taken as a
//!   homogeneous slab of the optical depth τ_b behind the voxel along the
//!   sweep axis, whose two-stream reflectance ([`TwoStream`]) returns the
//!   forward samples' irradiance and the sun's beam as isotropic radiance
//!   over the backward samples. The forward samples re-scatter it
//!   downstream, so back-scatter reaches the lit side and the sweep's J
//!   holds multiple scattering (docs/conventions.md, "Fast lighting's
//!   back-scatter"). In clear air with no cloud behind it is exactly the
//!   background.
//!
//! One sweep: what the slab closure misses (light that leaves the cloud
//! behind sideways, horizon light entering from the side) the converged
//! mode measures (docs/lighting.md).

use glam::Vec3;
use rayon::prelude::*;

use super::model::{Component, Environment, Medium};
use super::sh::{self, Quadrature};
use super::sweep::{optical_depth, sun_optical_depth, Lanes, March, LANES};
use super::two_stream::TwoStream;
use super::{Effects, Lit};

/// Sun, sky zenith and sky horizon.
pub const MAX_COMPONENTS: usize = 3;

/// Forward samples are those whose cosine with the sweep axis is above this
/// (about 78°: 40% of the sphere). Closer to 90° the step to the upstream
/// slice grows as 1/cos; 0.2 keeps it within 5 cells.
const FORWARD_COS: f32 = 0.2;

/// What the backward samples hold besides the background seen through the
/// cloud behind.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Backward {
    /// The cloud behind's two-stream reflection: the fast mode.
    Reflected,
    /// Nothing more: the sweep's light is then a partial sum of scattering
    /// orders, from below, the converged mode's start. (From the reflected
    /// start, which can lie above the solution, the converged mode's
    /// change-based error estimate came out 23% below the true error in
    /// tests/fast/light_converged.rs.)
    Background,
}

/// Lights every component in one sweep: they share every lookup weight and
/// transmittance, and differ only in their background and sun terms.
pub fn light(
    backward: Backward,
    medium: &Medium,
    env: &Environment,
    components: &[Component],
    effects: &Effects,
    bands: usize,
    dirs: &Quadrature,
) -> Vec<Lit> {
    assert!(components.len() <= MAX_COMPONENTS, "at most {MAX_COMPONENTS} light components");
    let nc = components.len();
    if nc == 0 {
        // No light source among the effects: nothing to sweep.
        return Vec::new();
    }
    let dims = medium.dims;
    let cells = medium.sigma_t.len();
    let k_count = sh::coefficient_count(bands);
    let (albedo, h) = (medium.albedo, medium.voxel_size);
    let sun_lit: Vec<bool> = components.iter().map(|c| *c == Component::Sun && effects.direct_sun).collect();
    let tau_sun = if sun_lit.contains(&true) { sun_optical_depth(medium, env.sun) } else { vec![0.0; cells] };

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
    // What that cloud reflects, of diffuse light and of the sun's beam.
    let sun_axis_cos = env.sun.dot(axis_dir).max(0.0);
    let behind_slab = TwoStream::new(medium.albedo, medium.g);
    // (Not needed for the converged mode's start, which has no reflection.)
    let reflect = backward == Backward::Reflected && effects.backward_scattering;
    let reflectance: Vec<[f32; 2]> = if reflect {
        tau_back
            .par_iter()
            .map(|&t| {
                [
                    behind_slab.diffuse_reflectance(t) as f32,
                    behind_slab.beam_reflectance(t, sun_axis_cos) as f32,
                ]
            })
            .collect()
    } else {
        Vec::new()
    };

    let basis = |w: Vec3| {
        let mut y = vec![0.0f32; k_count];
        sh::eval(bands, w, &mut y);
        y
    };
    let zonal = sh::hg_zonal(medium.g, bands);
    // Per forward direction: its march, its basis weighted for projection,
    // the phase-convolved basis (J from SH coefficients), and per component
    // the sun's single-scatter phase, the background radiance and the
    // diffuse J of clear air (the background light, phase weighted: what
    // lies upstream of the grid's boundary).
    struct Sample {
        march: March,
        proj: Vec<f32>,
        conv: Vec<f32>,
        axis_weight: f32,
        back_conv: f32,
        sun_phase: [f32; MAX_COMPONENTS],
        background: [f32; MAX_COMPONENTS],
        clear_j: [f32; MAX_COMPONENTS],
    }
    let mut clear = vec![vec![0.0f32; k_count]; nc];
    for (&w, &weight) in dirs.directions.iter().zip(&dirs.weights) {
        let y = basis(w);
        for (c, comp) in components.iter().enumerate() {
            let bg = env.background(*comp, w);
            y.iter().zip(&mut clear[c]).for_each(|(y, v)| *v += weight * bg * y);
        }
    }
    let per_component = |f: &dyn Fn(usize) -> f32| std::array::from_fn(|c| if c < nc { f(c) } else { 0.0 });
    // The sun's lobe normalised over the directions ([`sh::sun_lobe`]).
    let lobe = sh::sun_lobe(medium.g, env.sun, dirs);
    let mut samples: Vec<Sample> = fwd
        .iter()
        .map(|&j| {
            let w = dirs.directions[j];
            let y = basis(w);
            let mut conv = y.clone();
            sh::convolve(&mut conv, &zonal);
            let sun_phase = lobe[j];
            Sample {
                march: March::new_along(w, sweep.axis, dims, h),
                proj: y.iter().map(|v| v * dirs.weights[j]).collect(),
                axis_weight: dirs.weights[j] * w.dot(axis_dir),
                back_conv: 0.0,
                sun_phase: per_component(&|c| if sun_lit[c] { sun_phase } else { 0.0 }),
                background: per_component(&|c| env.background(components[c], w)),
                clear_j: per_component(&|c| clear[c].iter().zip(&conv).map(|(a, b)| a * b).sum()),
                conv,
            }
        })
        .collect();
    // Backward samples enter only through these projections: of each
    // component's background, and of a constant.
    let mut back_bg = vec![vec![0.0f32; k_count]; nc];
    let mut back_one = vec![0.0f32; k_count];
    for &j in &bwd {
        let (w, y) = (dirs.directions[j], basis(dirs.directions[j]));
        for k in 0..k_count {
            back_one[k] += dirs.weights[j] * y[k];
        }
        for (c, comp) in components.iter().enumerate() {
            let bg = env.background(*comp, w);
            back_bg[c].iter_mut().zip(&y).for_each(|(v, y)| *v += dirs.weights[j] * bg * y);
        }
    }

    // J of a unit radiance over the backward samples, per forward sample.
    for s in &mut samples {
        s.back_conv = s.conv.iter().zip(&back_one).map(|(a, b)| a * b).sum();
    }
    let pad = samples.iter().map(|s| s.march.reach()).max().unwrap_or(0);
    let shape = sweep.shape_with_pad(dims, pad);
    let nf = samples.len();
    // Per forward sample and slice, per voxel: its half-segment
    // transmittance T and, per component, its radiance, the light it emits
    // over that half, (1 − T)·J, and its diffuse J — packed so one upstream
    // lookup reads them all. Interpolating T and (1 − T)·J rather than σ and
    // J keeps a uniform field uniform at the cloud's edges (clear air: T = 1,
    // nothing emitted).
    const T: usize = 0;
    let (l, q, jj) = (|c: usize| 1 + 3 * c, |c: usize| 2 + 3 * c, |c: usize| 3 + 3 * c);
    let fresh: Vec<Vec<Lanes>> = samples
        .iter()
        .map(|s| {
            let mut v = [0.0; LANES];
            v[T] = 1.0;
            for c in 0..nc {
                (v[l(c)], v[jj(c)]) = (s.background[c], s.clear_j[c]);
            }
            vec![v; shape.len]
        })
        .collect();
    let (mut prev, mut cur) = (fresh.clone(), fresh);
    let mut coeffs = vec![vec![0.0f32; cells * k_count]; nc];
    let slab = shape.nb * shape.nc;
    // Per voxel of the slice, per component, the coefficients.
    let per_voxel = nc * k_count;
    let mut slice_coeffs = vec![0.0f32; slab * per_voxel];
    let mut slice_tsun = vec![0.0f32; slab];
    // Per voxel of the slice and component, the reflected radiance of clear voxels.
    let mut slice_clear = vec![0.0f32; slab * nc];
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
                    let sigma = medium.sigma_t[sweep.cell(dims, ia, ib, ic)];
                    let up = s.march.upstream_lanes(&shape, prev, n);
                    let t_here = if sigma == 0.0 { 1.0 } else { (-half * sigma).exp() };
                    let t_sun = slice_tsun[ib + shape.nb * ic];
                    let out = &mut cur[n];
                    out[T] = t_here;
                    for c in 0..nc {
                        // The voxel's own J is not known yet in one sweep:
                        // its sun single scatter is exact, the upstream
                        // voxel's diffuse part stands in for the rest.
                        let (q_up, j_here) = if effects.forward_scattering {
                            (up[q(c)], (t_sun * s.sun_phase[c] + up[jj(c)]).max(0.0))
                        } else {
                            (0.0, 0.0)
                        };
                        out[l(c)] =
                            t_here * (up[T] * up[l(c)] + albedo * q_up) + (1.0 - t_here) * albedo * j_here;
                    }
                }
            }
        });
        // Coefficients of this slice's voxels.
        slice_coeffs
            .par_chunks_mut(per_voxel * shape.nb)
            .zip(slice_clear.par_chunks_mut(nc * shape.nb))
            .enumerate()
            .for_each(|(ic, (row, clear_row))| {
                for ib in 0..shape.nb {
                    let (n, v) = (shape.at(ib, ic), ib + shape.nb * ic);
                    let cell = sweep.cell(dims, ia, ib, ic);
                    let behind = (-tau_back[cell]).exp();
                    for c in 0..nc {
                        let coeff = &mut row[per_voxel * ib + k_count * c..][..k_count];
                        coeff.iter_mut().for_each(|v| *v = 0.0);
                        // The forward samples' irradiance on the cloud behind
                        // the voxel, which it reflects back as a Lambertian
                        // surface would: radiance R·E/π on every backward sample.
                        let mut down = 0.0;
                        for (s, b) in samples.iter().zip(&cur) {
                            let radiance = b[n][l(c)];
                            down += radiance * s.axis_weight;
                            coeff.iter_mut().zip(&s.proj).for_each(|(v, p)| *v += radiance * p);
                        }
                        let scatter = if reflect && nf > 0 {
                            let [diffuse, beam] = reflectance[cell];
                            let sun = if sun_lit[c] { beam * slice_tsun[v] * sun_axis_cos } else { 0.0 };
                            (diffuse * down + sun) / std::f32::consts::PI
                        } else {
                            0.0
                        };
                        for k in 0..k_count {
                            coeff[k] += behind * back_bg[c][k] + scatter * back_one[k];
                        }
                        clear_row[nc * ib + c] = if medium.sigma_t[cell] == 0.0 { scatter } else { 0.0 };
                    }
                }
            });
        // J of this slice for every forward sample, for the next slice.
        cur.par_iter_mut().zip(samples.par_iter()).for_each(|(b, s)| {
            for ic in 0..shape.nc {
                for ib in 0..shape.nb {
                    let v = ib + shape.nb * ic;
                    let n = shape.at(ib, ic);
                    for c in 0..nc {
                        let coeff = &slice_coeffs[per_voxel * v + k_count * c..][..k_count];
                        // A clear voxel's reflected light stays out of the J
                        // its downstream neighbour borrows: outside the grid
                        // the padding has none, and a cloud's light must not
                        // depend on the clear air around it.
                        let diffuse: f32 = coeff.iter().zip(&s.conv).map(|(a, b)| a * b).sum::<f32>()
                            - slice_clear[nc * v + c] * s.back_conv;
                        b[n][jj(c)] = diffuse;
                        b[n][q(c)] = (1.0 - b[n][T]) * (slice_tsun[v] * s.sun_phase[c] + diffuse).max(0.0);
                    }
                }
            }
        });
        for ic in 0..shape.nc {
            for ib in 0..shape.nb {
                let v = ib + shape.nb * ic;
                let cell = sweep.cell(dims, ia, ib, ic);
                for (c, out) in coeffs.iter_mut().enumerate() {
                    out[k_count * cell..k_count * (cell + 1)]
                        .copy_from_slice(&slice_coeffs[per_voxel * v + k_count * c..][..k_count]);
                }
            }
        }
        std::mem::swap(&mut prev, &mut cur);
    }
    coeffs
        .into_iter()
        .zip(&sun_lit)
        .map(|(diffuse, &lit)| Lit::new(diffuse, tau_sun.clone(), bands, lit.then_some(env.sun)))
        .collect()
}
