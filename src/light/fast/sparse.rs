//! The fast mode's sparse kernel: the dense kernel's sweep
//! ([`super::dense`]), with the work that cannot change anything left out.
//!
//! - **Marching**: per forward sample, a slice is marched in tiles of
//!   [`TILE`]² voxels, and only the tiles whose light can differ from the
//!   background: those with medium, and those whose upstream taps read a
//!   tile that differed in the slice before. Elsewhere the light is the
//!   background (T = 1, nothing emitted), which the slice buffers hold
//!   already; a tile that differed two slices ago is reset to it. A cloud's
//!   shadow and scattered light still cross the clear air between clouds,
//!   voxel by voxel, as in the dense sweep.
//! - **Projecting**: the SH coefficients, and each sample's J and emission
//!   from them, are formed only at the voxels with medium (the result) and
//!   at those whose J a voxel with medium in the next slice borrows through
//!   its taps. Clear voxels elsewhere scatter nothing (T = 1), so their
//!   J is never used.
//!
//! Each value is computed by the same expression, in the same order, as in
//! the dense kernel; where the dense kernel marches a background through
//! clear air, its bilinear weights (summing to 1 within rounding) may move
//! the last bits, so the two agree within f32 rounding (tests/fast/light.rs
//! compares them). Every value is computed by one task, so the result does
//! not depend on the thread count.

use rayon::prelude::*;

use super::Sweep;

/// Tile side, in voxels of a slice.
pub const TILE: usize = 8;

/// One forward sample's slice: its lanes (T, then per component L, Q =
/// (1 − T)·J and J, each a padded slice) and which tiles differ from the
/// background.
struct Slice {
    lanes: Vec<f32>,
    dirty: Vec<bool>,
}

/// Per component, the coefficients of the voxels `voxels` lists (sorted
/// cells of the medium), in that order.
pub fn sweep(sw: &Sweep, voxels: &[usize]) -> Vec<Vec<f32>> {
    let medium = sw.medium;
    let (dims, nc, k_count) = (medium.dims, sw.nc, sw.k_count);
    let albedo = medium.albedo;
    let (march, shape, samples) = (&sw.march, sw.shape, &sw.samples);
    let len = shape.len;
    let (l, q, jj) = (|c: usize| 1 + c, |c: usize| 1 + nc + c, |c: usize| 1 + 2 * nc + c);
    let lanes = 1 + 3 * nc;
    let (tiles_b, tiles_c) = (shape.nb.div_ceil(TILE), shape.nc.div_ceil(TILE));
    let tiles = tiles_b * tiles_c;
    let fresh = |s: &super::Sample| {
        let mut v = vec![0.0f32; lanes * len];
        v[..len].fill(1.0);
        for c in 0..nc {
            v[l(c) * len..][..len].fill(s.background[c]);
            v[jj(c) * len..][..len].fill(s.clear_j[c]);
        }
        Slice { lanes: v, dirty: vec![false; tiles] }
    };
    let mut prev: Vec<Slice> = samples.iter().map(fresh).collect();
    let mut cur: Vec<Slice> = samples.iter().map(fresh).collect();
    // Per sample, its taps as offsets in a padded slice.
    let taps: Vec<[(isize, f32); 4]> =
        samples.iter().map(|s| s.march.taps.map(|(db, dc, w)| (db + dc * shape.width as isize, w))).collect();
    // Every in-slice offset through which a voxel reads the slice before.
    let mut reads: Vec<(isize, isize)> =
        samples.iter().flat_map(|s| s.march.taps.iter().map(|t| (t.0, t.1))).collect();
    reads.sort_unstable();
    reads.dedup();

    let mut out = vec![vec![0.0f32; voxels.len() * k_count]; nc];
    let slab = shape.nb * shape.nc;
    let per_voxel = nc * k_count;
    // Per slice: σt, and the cloud's voxels and tiles; of the next slice too.
    let gather = |ia: usize, sigma: &mut Vec<f32>, cloud: &mut Vec<usize>, tiles_with: &mut Vec<bool>| {
        cloud.clear();
        tiles_with.iter_mut().for_each(|t| *t = false);
        for ic in 0..shape.nc {
            for ib in 0..shape.nb {
                let v = ib + shape.nb * ic;
                sigma[v] = medium.sigma_t[march.cell(dims, ia, ib, ic)];
                if sigma[v] > 0.0 {
                    cloud.push(v);
                    tiles_with[ib / TILE + tiles_b * (ic / TILE)] = true;
                }
            }
        }
    };
    let (mut sigma, mut next_sigma) = (vec![0.0f32; slab], vec![0.0f32; slab]);
    let (mut cloud, mut next_cloud) = (Vec::new(), Vec::new());
    let (mut cloud_tiles, mut next_cloud_tiles) = (vec![false; tiles], vec![false; tiles]);
    if let Some(&first) = march.order.first() {
        gather(first, &mut next_sigma, &mut next_cloud, &mut next_cloud_tiles);
    }
    // The voxels of this slice whose coefficients are formed (marked, and listed).
    let mut needed = vec![false; slab];
    let mut need: Vec<usize> = Vec::new();
    let mut slice_tsun = vec![0.0f32; slab];
    let mut slice_coeffs: Vec<f32> = Vec::new();
    let mut slice_clear: Vec<f32> = Vec::new();
    for (pos, &ia) in march.order.iter().enumerate() {
        std::mem::swap(&mut sigma, &mut next_sigma);
        std::mem::swap(&mut cloud, &mut next_cloud);
        std::mem::swap(&mut cloud_tiles, &mut next_cloud_tiles);
        match march.order.get(pos + 1) {
            Some(&next) => gather(next, &mut next_sigma, &mut next_cloud, &mut next_cloud_tiles),
            None => next_cloud.clear(),
        }
        // This slice's voxels with medium, and those the next slice's
        // voxels with medium read.
        need.clear();
        need.extend_from_slice(&cloud);
        for &v in &cloud {
            needed[v] = true;
        }
        for &v in &next_cloud {
            let (ib, ic) = ((v % shape.nb) as isize, (v / shape.nb) as isize);
            for &(db, dc) in &reads {
                let (b, c) = (ib + db, ic + dc);
                if (0..shape.nb as isize).contains(&b) && (0..shape.nc as isize).contains(&c) {
                    let u = b as usize + shape.nb * c as usize;
                    if !needed[u] {
                        needed[u] = true;
                        need.push(u);
                    }
                }
            }
        }
        for &v in &need {
            needed[v] = false;
            let (ib, ic) = (v % shape.nb, v / shape.nb);
            slice_tsun[v] = (-sw.tau_sun[march.cell(dims, ia, ib, ic)]).exp();
        }

        // March each forward sample through the tiles that can differ.
        cur.par_iter_mut().zip(prev.par_iter()).zip(samples.par_iter().zip(&taps)).for_each(
            |((cur, prev), (s, taps))| {
                let half = 0.5 * s.march.step;
                let (db, dc) = (s.march.taps[0].0, s.march.taps[0].1);
                for tc in 0..tiles_c {
                    let (c0, c1) = (tc * TILE, ((tc + 1) * TILE).min(shape.nc));
                    for tb in 0..tiles_b {
                        let (b0, b1) = (tb * TILE, ((tb + 1) * TILE).min(shape.nb));
                        let t = tb + tiles_b * tc;
                        // The tiles of the slice before that this one's taps read.
                        let span = |lo: usize, hi: usize, d: isize, n: usize, count: usize| {
                            let a = (lo as isize + d).clamp(0, n as isize - 1) as usize / TILE;
                            let b = (hi as isize + d).clamp(0, n as isize - 1) as usize / TILE;
                            (a, b.min(count - 1))
                        };
                        let (pb0, pb1) = span(b0, b1, db, shape.nb, tiles_b);
                        let (pc0, pc1) = span(c0, c1, dc, shape.nc, tiles_c);
                        let upstream_differs =
                            (pc0..=pc1).any(|y| (pb0..=pb1).any(|x| prev.dirty[x + tiles_b * y]));
                        if !(cloud_tiles[t] || upstream_differs) {
                            if cur.dirty[t] {
                                for ic in c0..c1 {
                                    for ib in b0..b1 {
                                        let n = shape.at(ib, ic);
                                        cur.lanes[n] = 1.0;
                                        for c in 0..nc {
                                            cur.lanes[l(c) * len + n] = s.background[c];
                                            cur.lanes[q(c) * len + n] = 0.0;
                                        }
                                    }
                                }
                                cur.dirty[t] = false;
                            }
                            continue;
                        }
                        cur.dirty[t] = true;
                        let up = |lane: usize, n: usize| {
                            let p = &prev.lanes[lane * len..][..len];
                            let mut v = 0.0;
                            for &(o, w) in taps {
                                v += w * p[(n as isize + o) as usize];
                            }
                            v
                        };
                        for ic in c0..c1 {
                            for ib in b0..b1 {
                                let n = shape.at(ib, ic);
                                let v = ib + shape.nb * ic;
                                let sigma = sigma[v];
                                let t_up = up(0, n);
                                if sigma == 0.0 {
                                    // Clear air: T = 1 and nothing emitted,
                                    // so L = T_up·L_up + albedo·Q_up.
                                    cur.lanes[n] = 1.0;
                                    for c in 0..nc {
                                        let q_up = if sw.forward_scattering { up(q(c), n) } else { 0.0 };
                                        cur.lanes[l(c) * len + n] = t_up * up(l(c), n) + albedo * q_up;
                                        cur.lanes[q(c) * len + n] = 0.0;
                                    }
                                    continue;
                                }
                                let t_here = (-half * sigma).exp();
                                let t_sun = slice_tsun[v];
                                cur.lanes[n] = t_here;
                                for c in 0..nc {
                                    let (q_up, j_here) = if sw.forward_scattering {
                                        (up(q(c), n), (t_sun * s.sun_phase[c] + up(jj(c), n)).max(0.0))
                                    } else {
                                        (0.0, 0.0)
                                    };
                                    cur.lanes[l(c) * len + n] = t_here * (t_up * up(l(c), n) + albedo * q_up)
                                        + (1.0 - t_here) * albedo * j_here;
                                }
                            }
                        }
                    }
                }
            },
        );

        // Coefficients of the needed voxels.
        slice_coeffs.resize(need.len() * per_voxel, 0.0);
        slice_clear.resize(need.len() * nc, 0.0);
        const CHUNK: usize = 64;
        slice_coeffs
            .par_chunks_mut(CHUNK * per_voxel)
            .zip(slice_clear.par_chunks_mut(CHUNK * nc))
            .zip(need.par_chunks(CHUNK))
            .for_each(|((coeffs, clear), need)| {
                for (i, &v) in need.iter().enumerate() {
                    let (ib, ic) = (v % shape.nb, v / shape.nb);
                    let n = shape.at(ib, ic);
                    let cell = march.cell(dims, ia, ib, ic);
                    for c in 0..nc {
                        let coeff = &mut coeffs[per_voxel * i + k_count * c..][..k_count];
                        let scatter =
                            sw.coefficients(c, cell, slice_tsun[v], |s| cur[s].lanes[l(c) * len + n], coeff);
                        clear[nc * i + c] = if sigma[v] == 0.0 { scatter } else { 0.0 };
                    }
                }
            });
        // J and emission of the needed voxels for every forward sample, for the next slice.
        cur.par_iter_mut().zip(samples.par_iter()).for_each(|(b, s)| {
            for (i, &v) in need.iter().enumerate() {
                let n = shape.at(v % shape.nb, v / shape.nb);
                let t = b.lanes[n];
                for c in 0..nc {
                    let coeff = &slice_coeffs[per_voxel * i + k_count * c..][..k_count];
                    let diffuse: f32 = coeff.iter().zip(&s.conv).map(|(a, b)| a * b).sum::<f32>()
                        - slice_clear[nc * i + c] * s.back_conv;
                    b.lanes[jj(c) * len + n] = diffuse;
                    b.lanes[q(c) * len + n] = (1.0 - t) * (slice_tsun[v] * s.sun_phase[c] + diffuse).max(0.0);
                }
            }
        });
        // The result: the voxels with medium, listed first in `need`.
        for (i, &v) in need[..cloud.len()].iter().enumerate() {
            let cell = march.cell(dims, ia, v % shape.nb, v / shape.nb);
            let slot = voxels.binary_search(&cell).expect("every voxel with medium is listed");
            for (c, out) in out.iter_mut().enumerate() {
                out[k_count * slot..][..k_count]
                    .copy_from_slice(&slice_coeffs[per_voxel * i + k_count * c..][..k_count]);
            }
        }
        std::mem::swap(&mut prev, &mut cur);
    }
    out
}
