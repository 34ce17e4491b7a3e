//! The fast mode's sparse kernel: the dense kernel's sweep
//! ([`super::dense`]), with the work that cannot change anything left out
//! (docs/lighting.md, "Sparse sweeps").
//!
//! - **Marching**: a slice is cut into tiles of [`TILE_B`] × [`TILE_C`]
//!   voxels. Per forward sample, each tile carries the rectangle of its
//!   cells whose light may differ from the background (T = 1, nothing
//!   emitted): its voxels with medium, and the cells whose taps read a
//!   cell that differed in the slice before. A backward pass per sample
//!   marks the tiles whose light reaches a cell whose coefficients are
//!   formed; only those are marched, over their rectangle's rows. What
//!   differed two slices ago is set back to the background, so outside
//!   the rectangles the slice buffers hold the background exactly. A
//!   cloud's shadow and scattered light still cross the clear air between
//!   clouds, voxel by voxel, as in the dense sweep.
//! - **Projecting**: the SH coefficients, and each sample's J and emission
//!   from them, are formed only at the voxels with medium (the result) and
//!   at the cells whose J a voxel with medium in the next slice borrows
//!   through its taps. Clear voxels elsewhere scatter nothing (T = 1), so
//!   their J is never used.
//!
//! Each value is computed by the same expression, in the same order, as in
//! the dense kernel; where the dense kernel marches a background through
//! clear air, its bilinear weights (summing to 1 within rounding) may move
//! the last bits, so the two agree within f32 rounding
//! (tests/fast/light_sparse.rs compares them). Every value is computed by
//! one task, so the result does not depend on the thread count.

use rayon::prelude::*;

use super::{with_coefficient_count, Behind, Sample, Sweep};

/// Tile size in voxels of a slice: along its rows (b), which the march
/// reads as contiguous runs, and across them (c).
pub const TILE_B: usize = 16;
pub const TILE_C: usize = 8;

/// A rectangle of a slice's cells, bounds inclusive (empty when b0 > b1).
#[derive(Clone, Copy, Debug, PartialEq)]
struct Rect {
    b0: isize,
    b1: isize,
    c0: isize,
    c1: isize,
}

impl Rect {
    const EMPTY: Rect = Rect { b0: 0, b1: -1, c0: 0, c1: -1 };

    fn is_empty(&self) -> bool {
        self.b0 > self.b1 || self.c0 > self.c1
    }

    fn union(self, o: Rect) -> Rect {
        match (self.is_empty(), o.is_empty()) {
            (true, _) => o,
            (_, true) => self,
            _ => Rect {
                b0: self.b0.min(o.b0),
                b1: self.b1.max(o.b1),
                c0: self.c0.min(o.c0),
                c1: self.c1.max(o.c1),
            },
        }
    }

    fn intersect(self, o: Rect) -> Rect {
        let r = Rect {
            b0: self.b0.max(o.b0),
            b1: self.b1.min(o.b1),
            c0: self.c0.max(o.c0),
            c1: self.c1.min(o.c1),
        };
        if r.is_empty() {
            Rect::EMPTY
        } else {
            r
        }
    }

    /// Shifted by (db, dc) and grown by `grow` cells towards +b and +c.
    fn moved(self, db: isize, dc: isize, grow: isize) -> Rect {
        if self.is_empty() {
            return self;
        }
        Rect { b0: self.b0 + db, b1: self.b1 + db + grow, c0: self.c0 + dc, c1: self.c1 + dc + grow }
    }
}

/// A slice's tiles: their rectangles, and which tiles a rectangle meets.
struct Tiles {
    across_b: usize,
    across_c: usize,
    nb: usize,
    nc: usize,
}

impl Tiles {
    fn count(&self) -> usize {
        self.across_b * self.across_c
    }

    fn rect(&self, t: usize) -> Rect {
        let (tb, tc) = ((t % self.across_b) as isize, (t / self.across_b) as isize);
        let (b, c) = (TILE_B as isize, TILE_C as isize);
        Rect {
            b0: tb * b,
            b1: ((tb + 1) * b).min(self.nb as isize) - 1,
            c0: tc * c,
            c1: ((tc + 1) * c).min(self.nc as isize) - 1,
        }
    }

    /// Calls `f` with every tile `r` meets (clipped to the slice).
    fn meeting(&self, r: Rect, mut f: impl FnMut(usize)) {
        let r = r.intersect(Rect { b0: 0, b1: self.nb as isize - 1, c0: 0, c1: self.nc as isize - 1 });
        if r.is_empty() {
            return;
        }
        let (b, c) = (TILE_B as isize, TILE_C as isize);
        for tc in r.c0 / c..=r.c1 / c {
            for tb in r.b0 / b..=r.b1 / b {
                f(tb as usize + self.across_b * tc as usize);
            }
        }
    }
}

/// One forward sample's slice: its lanes (T, then per component L, Q =
/// (1 − T)·J and J, each a padded slice) and, per tile, the cells that
/// may differ from the background.
struct Slice {
    lanes: Vec<f32>,
    dirty: Vec<Rect>,
}

/// Per forward sample, slice (in sweep order) and tile: whether the tile's
/// light reaches a cell whose coefficients are formed (`seeds`), in this
/// slice or downstream. Found backwards from each slice's seeds through
/// the cells their taps read; a tile that does not is never marched (its
/// light is never used).
fn needed_tiles(tiles: &Tiles, seeds: &[Vec<Rect>], taps: (isize, isize)) -> Vec<Vec<bool>> {
    let (db, dc) = taps;
    let mut needed = vec![Vec::new(); seeds.len()];
    let mut reach = vec![Rect::EMPTY; tiles.count()];
    for pos in (0..seeds.len()).rev() {
        for (r, c) in reach.iter_mut().zip(&seeds[pos]) {
            *r = r.union(*c);
        }
        needed[pos] = reach.iter().map(|r| !r.is_empty()).collect();
        // What this slice's needed cells read in the slice before.
        let mut before = vec![Rect::EMPTY; tiles.count()];
        for r in reach.iter().filter(|r| !r.is_empty()) {
            let read = r.moved(db, dc, 1);
            tiles.meeting(read, |t| before[t] = before[t].union(read.intersect(tiles.rect(t))));
        }
        reach = before;
    }
    needed
}

/// Per component, the coefficients of the voxels `voxels` lists (sorted
/// cells of the medium), in that order.
pub fn sweep(sw: &Sweep, voxels: &[usize]) -> Vec<Vec<f32>> {
    with_coefficient_count!(sw.k_count, sweep_k(sw, voxels))
}

fn sweep_k<const K: usize>(sw: &Sweep, voxels: &[usize]) -> Vec<Vec<f32>> {
    let medium = sw.medium;
    let (dims, nc) = (medium.dims, sw.nc);
    let (march, shape, samples) = (&sw.march, sw.shape, &sw.samples);
    let len = lane_len(&shape);
    let (l, q, jj) = (|c: usize| 1 + c, |c: usize| 1 + nc + c, |c: usize| 1 + 2 * nc + c);
    let lanes = 1 + 3 * nc;
    let grid = Tiles {
        across_b: shape.nb.div_ceil(TILE_B),
        across_c: shape.nc.div_ceil(TILE_C),
        nb: shape.nb,
        nc: shape.nc,
    };
    let tiles = grid.count();
    let fresh = |s: &Sample| {
        let mut v = vec![0.0f32; lanes * len];
        v[..len].fill(1.0);
        for c in 0..nc {
            v[l(c) * len..][..len].fill(s.background[c]);
            v[jj(c) * len..][..len].fill(s.clear_j[c]);
        }
        Slice { lanes: v, dirty: vec![Rect::EMPTY; tiles] }
    };
    let mut prev: Vec<Slice> = samples.iter().map(fresh).collect();
    let mut cur: Vec<Slice> = samples.iter().map(fresh).collect();
    // Every in-slice offset through which a voxel reads the slice before.
    let mut reads: Vec<(isize, isize)> =
        samples.iter().flat_map(|s| s.march.taps.iter().map(|t| (t.0, t.1))).collect();
    reads.sort_unstable();
    reads.dedup();

    let mut out = vec![vec![0.0f32; voxels.len() * K]; nc];
    let slab = shape.nb * shape.nc;
    let per_voxel = nc * K;
    // Per slice: σt, and the cloud's voxels and tiles; of the next slice too.
    let gather = |ia: usize, sigma: &mut Vec<f32>, cloud: &mut Vec<usize>| {
        cloud.clear();
        for ic in 0..shape.nc {
            for ib in 0..shape.nb {
                let v = ib + shape.nb * ic;
                sigma[v] = medium.sigma_t[march.cell(dims, ia, ib, ic)];
                if sigma[v] > 0.0 {
                    cloud.push(v);
                }
            }
        }
    };
    // Per slice (in sweep order) and tile, the rectangle of its voxels with medium.
    let cloud_rects: Vec<Vec<Rect>> = march
        .order
        .par_iter()
        .map(|&ia| {
            let mut rects = vec![Rect::EMPTY; tiles];
            for ic in 0..shape.nc {
                for ib in 0..shape.nb {
                    if medium.sigma_t[march.cell(dims, ia, ib, ic)] > 0.0 {
                        let (b, c) = (ib as isize, ic as isize);
                        let t = ib / TILE_B + grid.across_b * (ic / TILE_C);
                        rects[t] = rects[t].union(Rect { b0: b, b1: b, c0: c, c1: c });
                    }
                }
            }
            rects
        })
        .collect();
    // The cells whose coefficients are formed, per slice and tile: those
    // with medium and (as rectangles) those the next slice's voxels with
    // medium read through any sample's taps. Every sample's light is
    // needed there.
    let (db_lo, db_hi) = reads.iter().fold((isize::MAX, isize::MIN), |(a, b), r| (a.min(r.0), b.max(r.0)));
    let (dc_lo, dc_hi) = reads.iter().fold((isize::MAX, isize::MIN), |(a, b), r| (a.min(r.1), b.max(r.1)));
    let seeds: Vec<Vec<Rect>> = (0..cloud_rects.len())
        .map(|pos| {
            let mut rects = cloud_rects[pos].clone();
            for r in cloud_rects.get(pos + 1).into_iter().flatten().filter(|r| !r.is_empty()) {
                let read = Rect { b0: r.b0 + db_lo, b1: r.b1 + db_hi, c0: r.c0 + dc_lo, c1: r.c1 + dc_hi };
                grid.meeting(read, |t| rects[t] = rects[t].union(read.intersect(grid.rect(t))));
            }
            rects
        })
        .collect();
    let needed_by: Vec<Vec<Vec<bool>>> = samples
        .par_iter()
        .map(|s| needed_tiles(&grid, &seeds, (s.march.taps[0].0, s.march.taps[0].1)))
        .collect();
    let (mut sigma, mut next_sigma) = (vec![0.0f32; slab], vec![0.0f32; slab]);
    let (mut cloud, mut next_cloud) = (Vec::new(), Vec::new());
    if let Some(&first) = march.order.first() {
        gather(first, &mut next_sigma, &mut next_cloud);
    }
    // The voxels of this slice whose coefficients are formed (marked, and
    // listed: the voxels with medium first).
    let mut needed = vec![false; slab];
    let mut need: Vec<usize> = Vec::new();
    let mut slice_tsun = vec![0.0f32; slab];
    let mut behind: Vec<Behind> = Vec::new();
    let mut slice_coeffs: Vec<f32> = Vec::new();
    let mut slice_clear: Vec<f32> = Vec::new();
    for (pos, &ia) in march.order.iter().enumerate() {
        std::mem::swap(&mut sigma, &mut next_sigma);
        std::mem::swap(&mut cloud, &mut next_cloud);
        match march.order.get(pos + 1) {
            Some(&next) => gather(next, &mut next_sigma, &mut next_cloud),
            None => next_cloud.clear(),
        }
        let cloud_tiles = &cloud_rects[pos];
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
        }
        let cell_of = |v: usize| march.cell(dims, ia, v % shape.nb, v / shape.nb);
        behind.clear();
        behind.par_extend(need.par_iter().map(|&v| sw.behind(cell_of(v))));
        for &v in &need {
            slice_tsun[v] = (-sw.tau_sun[cell_of(v)]).exp();
        }

        // March each forward sample through the tiles whose light can
        // differ from the background and reaches a voxel with medium.
        cur.par_iter_mut().zip(prev.par_iter()).zip(samples.par_iter().zip(&needed_by)).for_each(
            |((cur, prev), (s, needed))| {
                let slice =
                    Marching { sw, grid: &grid, cloud: cloud_tiles, sigma: &sigma, t_sun: &slice_tsun };
                slice.sample(s, &needed[pos], prev, cur)
            },
        );

        // Coefficients of the needed voxels.
        slice_coeffs.resize(need.len() * per_voxel, 0.0);
        slice_clear.resize(need.len() * nc, 0.0);
        const CHUNK: usize = 64;
        slice_coeffs
            .par_chunks_mut(CHUNK * per_voxel)
            .zip(slice_clear.par_chunks_mut(CHUNK * nc))
            .zip(need.par_chunks(CHUNK).zip(behind.par_chunks(CHUNK)))
            .for_each(|((coeffs, clear), (need, behind))| {
                for (i, (&v, behind)) in need.iter().zip(behind).enumerate() {
                    let n = shape.at(v % shape.nb, v / shape.nb);
                    for c in 0..nc {
                        let coeff = (&mut coeffs[per_voxel * i + K * c..][..K]).try_into().expect("K");
                        let radiance = |s: usize| cur[s].lanes[l(c) * len + n];
                        let scatter = sw.coefficients::<K>(c, behind, slice_tsun[v], radiance, coeff);
                        clear[nc * i + c] = if sigma[v] == 0.0 { scatter } else { 0.0 };
                    }
                }
            });
        // J and emission of the needed voxels for every forward sample, for
        // the next slice. A clear voxel's reflected light stays out of the J
        // its downstream neighbour borrows (as in the dense kernel).
        cur.par_iter_mut().zip(samples.par_iter()).for_each(|(b, s)| {
            for (i, &v) in need.iter().enumerate() {
                let n = shape.at(v % shape.nb, v / shape.nb);
                let t = b.lanes[n];
                for c in 0..nc {
                    let coeff = slice_coeffs[per_voxel * i + K * c..][..K].try_into().expect("K");
                    let diffuse = Sweep::diffuse_j::<K>(s, coeff, slice_clear[nc * i + c]);
                    b.lanes[jj(c) * len + n] = diffuse;
                    b.lanes[q(c) * len + n] = (1.0 - t) * (slice_tsun[v] * s.sun_phase[c] + diffuse).max(0.0);
                }
            }
        });
        // The result: the voxels with medium, listed first in `need`.
        for (i, &v) in need[..cloud.len()].iter().enumerate() {
            let slot = voxels.binary_search(&cell_of(v)).expect("every voxel with medium is listed");
            for (c, out) in out.iter_mut().enumerate() {
                out[K * slot..][..K].copy_from_slice(&slice_coeffs[per_voxel * i + K * c..][..K]);
            }
        }
        std::mem::swap(&mut prev, &mut cur);
    }
    out
}

/// What marching one slice reads: the sweep, the slice's tiles and the
/// rectangles of their voxels with medium, its σt and transmittance to the
/// sun.
struct Marching<'a> {
    sw: &'a Sweep<'a>,
    grid: &'a Tiles,
    cloud: &'a [Rect],
    sigma: &'a [f32],
    t_sun: &'a [f32],
}

impl Marching<'_> {
    /// Marches sample `s` through the tiles `needed` marks whose light can
    /// differ from the background.
    fn sample(&self, s: &Sample, needed: &[bool], prev: &Slice, cur: &mut Slice) {
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the processor has AVX2 (checked just above).
            return unsafe { self.sample_avx2(s, needed, prev, cur) };
        }
        self.sample_any(s, needed, prev, cur)
    }

    /// [`Marching::sample`] compiled for AVX2: the same operations in the
    /// same order, eight lanes at a time instead of four, so the same
    /// values (no fused multiply-add is enabled).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn sample_avx2(&self, s: &Sample, needed: &[bool], prev: &Slice, cur: &mut Slice) {
        self.sample_any(s, needed, prev, cur)
    }

    #[inline(always)]
    fn sample_any(&self, s: &Sample, needed: &[bool], prev: &Slice, cur: &mut Slice) {
        let sw = self.sw;
        let (shape, nc, len) = (sw.shape, sw.nc, lane_len(&sw.shape));
        let (l, q) = (|c: usize| 1 + c, |c: usize| 1 + nc + c);
        let (db, dc) = (s.march.taps[0].0, s.march.taps[0].1);
        for t in (0..self.grid.count()).filter(|&t| needed[t]) {
            let tile = self.grid.rect(t);
            // A cell reads the cells (db, dc) and one more along b
            // and c away in the slice before: those that differed
            // there make it differ.
            let mut differs = self.cloud[t];
            self.grid.meeting(tile.moved(db, dc, 1), |p| {
                differs = differs.union(prev.dirty[p].moved(-db - 1, -dc - 1, 1).intersect(tile));
            });
            // Rows of `differs` are marched over its width, and
            // what else differed two slices ago is set back to the
            // background, so that outside `differs` the slice holds
            // the background exactly (a cell marched from upstream
            // cells that were not needed holds a value no needed
            // cell reads, and must not be taken for the background).
            let stale = cur.dirty[t];
            let reset = |lanes: &mut [f32], ic: usize, b0: isize, b1: isize| {
                if b0 > b1 {
                    return;
                }
                let (n, w) = (shape.at(b0 as usize, ic), (b1 - b0 + 1) as usize);
                lanes[n..n + w].fill(1.0);
                for c in 0..nc {
                    lanes[l(c) * len + n..][..w].fill(s.background[c]);
                    lanes[q(c) * len + n..][..w].fill(0.0);
                }
            };
            let rows = stale.union(differs);
            for ic in rows.c0..=rows.c1 {
                let row = ic as usize;
                let marched = !differs.is_empty() && (differs.c0..=differs.c1).contains(&ic);
                let (m0, m1) = (differs.b0, differs.b1);
                if marched {
                    let (b0, b1) = (m0 as usize, m1 as usize + 1);
                    march_row(sw, s, prev, &mut cur.lanes, row, b0, b1, self.sigma, self.t_sun);
                }
                if !stale.is_empty() && (stale.c0..=stale.c1).contains(&ic) {
                    if marched {
                        reset(&mut cur.lanes, row, stale.b0, stale.b1.min(m0 - 1));
                        reset(&mut cur.lanes, row, stale.b0.max(m1 + 1), stale.b1);
                    } else {
                        reset(&mut cur.lanes, row, stale.b0, stale.b1);
                    }
                }
            }
            cur.dirty[t] = differs;
        }
    }
}

/// The bilinear upstream value of a tile row's cells from one lane of the
/// slice before, the taps given as offsets of the row's first cell.
#[inline(always)]
fn upstream_row(p: &[f32], taps: &[(usize, f32); 4], out: &mut [f32; TILE_B]) {
    let row =
        |i: usize| -> &[f32; TILE_B] { p[taps[i].0..taps[i].0 + TILE_B].try_into().expect("a tile row") };
    let (r0, r1, r2, r3) = (row(0), row(1), row(2), row(3));
    let [w0, w1, w2, w3] = taps.map(|t| t.1);
    for x in 0..TILE_B {
        out[x] = w0 * r0[x] + w1 * r1[x] + w2 * r2[x] + w3 * r3[x];
    }
}

/// A lane's length: a padded slice, and room for a whole tile row read
/// past its end (the march reads [`TILE_B`] cells whatever the tile's width).
fn lane_len(shape: &crate::light::sweep::SliceShape) -> usize {
    shape.len + TILE_B
}

/// Marches one forward sample through cells b0..b1 of row `ic`: the dense
/// kernel's expressions for every cell, evaluated as runs over the row so
/// that they vectorise (clear air has T = 1, where the emission term is 0
/// and Q is 0; the needed voxels' Q is formed after their coefficients).
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn march_row(
    sw: &Sweep,
    s: &Sample,
    prev: &Slice,
    cur: &mut [f32],
    ic: usize,
    b0: usize,
    b1: usize,
    sigma: &[f32],
    slice_tsun: &[f32],
) {
    let (shape, nc, albedo) = (sw.shape, sw.nc, sw.medium.albedo);
    let len = lane_len(&shape);
    let w = b1 - b0;
    let n0 = shape.at(b0, ic);
    let v0 = b0 + shape.nb * ic;
    let half = 0.5 * s.march.step;
    let (mut t_here, mut t_sun) = ([1.0f32; TILE_B], [0.0f32; TILE_B]);
    for x in 0..w {
        let sigma = sigma[v0 + x];
        if sigma != 0.0 {
            t_here[x] = (-half * sigma).exp();
        }
        t_sun[x] = slice_tsun[v0 + x];
    }
    let taps = s.march.taps.map(|(db, dc, wt)| ((n0 as isize + db + dc * shape.width as isize) as usize, wt));
    // A whole tile row of each tap, whatever the tile's width: fixed-length
    // runs the compiler vectorises.
    let lane = |i: usize| &prev.lanes[i * len..(i + 1) * len];
    let forward = if sw.forward_scattering { 1.0 } else { 0.0 };
    let (mut t_up, mut l_up, mut q_up, mut j_up) =
        ([0.0; TILE_B], [0.0; TILE_B], [0.0; TILE_B], [0.0; TILE_B]);
    upstream_row(lane(0), &taps, &mut t_up);
    cur[n0..n0 + w].copy_from_slice(&t_here[..w]);
    for c in 0..nc {
        upstream_row(lane(1 + c), &taps, &mut l_up);
        upstream_row(lane(1 + nc + c), &taps, &mut q_up);
        upstream_row(lane(1 + 2 * nc + c), &taps, &mut j_up);
        let phase = s.sun_phase[c];
        let mut l_out = [0.0f32; TILE_B];
        for x in 0..TILE_B {
            // As the dense kernel: the voxel's own J is not known yet in one
            // sweep; its sun single scatter is exact, the upstream voxel's
            // diffuse part stands in for the rest.
            let q = forward * q_up[x];
            let j = forward * (t_sun[x] * phase + j_up[x]).max(0.0);
            l_out[x] = t_here[x] * (t_up[x] * l_up[x] + albedo * q) + (1.0 - t_here[x]) * albedo * j;
        }
        cur[(1 + c) * len + n0..][..w].copy_from_slice(&l_out[..w]);
        cur[(1 + nc + c) * len + n0..][..w].fill(0.0);
    }
}
