//! The fast mode's dense kernel: every voxel of every slice, for every
//! forward sample, projected and convolved. The reference the sparse
//! kernel ([`super::sparse`]) is tested against; it is the kernel cumulus
//! ran before the sparse one.

use rayon::prelude::*;

use super::{with_coefficient_count, Sweep};
use crate::light::sweep::{Lanes, LANES};

/// Per component, the coefficients of every voxel (`[cell][k]`).
pub fn sweep(sw: &Sweep) -> Vec<Vec<f32>> {
    with_coefficient_count!(sw.k_count, sweep_k(sw))
}

fn sweep_k<const K: usize>(sw: &Sweep) -> Vec<Vec<f32>> {
    let medium = sw.medium;
    let (dims, nc, k_count) = (medium.dims, sw.nc, K);
    let cells = medium.sigma_t.len();
    let albedo = medium.albedo;
    let (march, shape, samples) = (&sw.march, sw.shape, &sw.samples);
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
    for &ia in &march.order {
        for ic in 0..shape.nc {
            for ib in 0..shape.nb {
                slice_tsun[ib + shape.nb * ic] = (-sw.tau_sun[march.cell(dims, ia, ib, ic)]).exp();
            }
        }
        // Forward samples, each its own slice buffers.
        cur.par_iter_mut().zip(prev.par_iter()).zip(samples.par_iter()).for_each(|((cur, prev), s)| {
            let half = 0.5 * s.march.step;
            for ic in 0..shape.nc {
                for ib in 0..shape.nb {
                    let n = shape.at(ib, ic);
                    let sigma = medium.sigma_t[march.cell(dims, ia, ib, ic)];
                    let up = s.march.upstream_lanes(&shape, prev, n);
                    let t_here = if sigma == 0.0 { 1.0 } else { (-half * sigma).exp() };
                    let t_sun = slice_tsun[ib + shape.nb * ic];
                    let out = &mut cur[n];
                    out[T] = t_here;
                    for c in 0..nc {
                        // The voxel's own J is not known yet in one sweep:
                        // its sun single scatter is exact, the upstream
                        // voxel's diffuse part stands in for the rest.
                        let (q_up, j_here) = if sw.forward_scattering {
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
                    let cell = march.cell(dims, ia, ib, ic);
                    let behind = sw.behind(cell);
                    for c in 0..nc {
                        let coeff = (&mut row[per_voxel * ib + K * c..][..K]).try_into().expect("K");
                        let scatter =
                            sw.coefficients::<K>(c, &behind, slice_tsun[v], |i| cur[i][n][l(c)], coeff);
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
                        let coeff = slice_coeffs[per_voxel * v + K * c..][..K].try_into().expect("K");
                        // A clear voxel's reflected light stays out of the J
                        // its downstream neighbour borrows: outside the grid
                        // the padding has none, and a cloud's light must not
                        // depend on the clear air around it.
                        let diffuse = Sweep::diffuse_j::<K>(s, coeff, slice_clear[nc * v + c]);
                        b[n][jj(c)] = diffuse;
                        b[n][q(c)] = (1.0 - b[n][T]) * (slice_tsun[v] * s.sun_phase[c] + diffuse).max(0.0);
                    }
                }
            }
        });
        for ic in 0..shape.nc {
            for ib in 0..shape.nb {
                let v = ib + shape.nb * ic;
                let cell = march.cell(dims, ia, ib, ic);
                for (c, out) in coeffs.iter_mut().enumerate() {
                    out[k_count * cell..k_count * (cell + 1)]
                        .copy_from_slice(&slice_coeffs[per_voxel * v + k_count * c..][..k_count]);
                }
            }
        }
        std::mem::swap(&mut prev, &mut cur);
    }
    coeffs
}
