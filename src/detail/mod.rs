//! The detail stage: detail finer than the simulation's cells, added when a
//! cloud is exported, as production cloud tools do (docs/conventions.md,
//! "Detail beyond the lattice").
//!
//! The density is refined ×2 to ×4 (the same world-space box, `refine`³
//! times the voxels). Each fine voxel takes the lattice's density looked up
//! at a displaced point and then eroded:
//! - **billows** on the tops and the sunlit side: the lookup moves inwards
//!   along the surface normal by cellular noise, so the surface bulges out
//!   in rounded cauliflower lobes;
//! - **wisps** at the sides: the lookup is pushed along a vector of gradient
//!   noise and the thin edge is eroded by it, so edges fray into wisps;
//! - the **base**, where the normal points down, gets no noise: it is made
//!   flat and sharp at each cloud's condensation level ([`base`]);
//! - with `sharpen`, the **edge** is made sharp: density that is a small
//!   share of its own cloud's peak fades out.
//!
//! The noise is `octaves` octaves from `scale` lattice cells down, each
//! `lacunarity` times finer and `gain` times weaker than the last.
//!
//! Only the edge (density below the cloud's typical density) changes; the
//! core keeps the lattice's values. The lighting and the preview then work
//! on the refined grid; the other grids (vapour, temperature, velocity)
//! keep the lattice's cells.

pub mod base;

use anyhow::Result;
use rayon::prelude::*;

use crate::grid::{check_allocation, Meta, Metadata, ScalarGrid};
use crate::noise;
use crate::scene::Detail;

/// How far (lattice cells) a billow may push the surface out.
const BILLOW_REACH: f64 = 1.5;
/// How far (lattice cells) a wisp may pull the edge sideways.
const WISP_REACH: f64 = 1.0;
/// How far (lattice cells) along each axis a voxel looks for its cloud's
/// peak density, against which `detail.sharpen` measures the edge.
const PEAK_REACH: usize = 3;

/// The refined density: `refine`× finer along each axis, covering the same
/// box (the first fine voxel centred on the first lattice voxel).
pub fn refine(density: &ScalarGrid, d: &Detail, seed: u64, sun: [f64; 3]) -> Result<ScalarGrid> {
    let r = d.refine;
    let coarse = density.dims();
    let dims = coarse.map(|n| (n - 1) * r + 1);
    let cells = crate::grid::cell_count(dims)?;
    check_allocation(cells as u128 * 4, &format!("the refined density {dims:?} (detail.refine = {r})"))?;
    let reference = typical_density(density);
    let mut out = ScalarGrid::new(dims, density.voxel_size() / r as f64, density.origin())?;
    if reference <= 0.0 {
        return Ok(out);
    }
    let near = near_cloud(density);
    let peak = (d.sharpen > 0.0).then(|| local_peak(density, PEAK_REACH));
    let norm = noise::amplitude_sum(d.octaves, d.gain);
    let field = Field { density, peak: peak.as_ref(), reference, sun: normalised(sun), d, norm, seed };
    let [nx, ny, _] = dims;
    let bar = crate::progress::bar(dims[2] as u64, "detail");
    out.data_mut().par_chunks_mut(nx * ny).enumerate().for_each(|(k, slab)| {
        for j in 0..ny {
            for i in 0..nx {
                let p = [i, j, k].map(|c| c as f64 / r as f64);
                let c = p.map(|x| x.round() as usize);
                if near[c[0] + coarse[0] * (c[1] + coarse[1] * c[2])] {
                    slab[i + nx * j] = field.at(p);
                }
            }
        }
        bar.inc(1);
    });
    bar.finish_and_clear();
    if d.flat_base {
        base::flatten(&mut out, r, base::CELL_DEPTH);
    }
    Ok(out)
}

/// What a refined density records in its file's metadata.
pub fn metadata(d: &Detail) -> Metadata {
    let mut m = Metadata::new();
    m.insert("detail_refine".into(), Meta::Int(d.refine as i64));
    m.insert("detail_billow".into(), Meta::Float(d.billow));
    m.insert("detail_wisp".into(), Meta::Float(d.wisp));
    m.insert("detail_scale".into(), Meta::Float(d.scale));
    m.insert("detail_octaves".into(), Meta::Int(d.octaves as i64));
    m.insert("detail_gain".into(), Meta::Float(d.gain));
    m.insert("detail_lacunarity".into(), Meta::Float(d.lacunarity));
    m.insert("detail_sharpen".into(), Meta::Float(d.sharpen));
    m.insert("detail_flat_base".into(), Meta::Bool(d.flat_base));
    m
}

/// The cloud's typical density: the 90th percentile of the voxels above 1%
/// of the largest. Below it a voxel counts as edge.
fn typical_density(g: &ScalarGrid) -> f32 {
    let max = g.data().iter().cloned().fold(0.0, f32::max);
    let mut v: Vec<f32> = g.data().iter().cloned().filter(|&x| x > 0.01 * max).collect();
    if v.is_empty() {
        return 0.0;
    }
    let n = (v.len() - 1) * 9 / 10;
    *v.select_nth_unstable_by(n, |a, b| a.total_cmp(b)).1
}

/// Lattice cells within the reach of a displaced lookup of some cloud: only
/// their fine voxels are computed, the rest stay empty. (A dilation of the
/// cloud's cells, one axis at a time.)
fn near_cloud(g: &ScalarGrid) -> Vec<bool> {
    let dims = g.dims();
    let reach = BILLOW_REACH.max(WISP_REACH).ceil() as usize + 1;
    let mut near: Vec<bool> = g.data().iter().map(|v| *v > 0.0).collect();
    let stride = [1, dims[0], dims[0] * dims[1]];
    for a in 0..3 {
        let was = near.clone();
        for (n, out) in near.iter_mut().enumerate() {
            let c = g.coords(n)[a];
            let lo = c.saturating_sub(reach);
            let hi = (c + reach).min(dims[a] - 1);
            *out = (lo..=hi).any(|x| was[n - c * stride[a] + x * stride[a]]);
        }
    }
    near
}

/// The largest density within `reach` cells along each axis (a box
/// neighbourhood, one axis at a time): each cloud's own peak near it.
fn local_peak(g: &ScalarGrid, reach: usize) -> ScalarGrid {
    let dims = g.dims();
    let stride = [1, dims[0], dims[0] * dims[1]];
    let mut v: Vec<f32> = g.data().to_vec();
    for a in 0..3 {
        let was = v.clone();
        for (m, out) in v.iter_mut().enumerate() {
            let c = g.coords(m)[a];
            let (lo, hi) = (c.saturating_sub(reach), (c + reach).min(dims[a] - 1));
            let start = m - c * stride[a];
            *out = (lo..=hi).map(|x| was[start + x * stride[a]]).fold(0.0, f32::max);
        }
    }
    let mut out = g.clone();
    out.data_mut().copy_from_slice(&v);
    out
}

fn normalised(v: [f64; 3]) -> [f64; 3] {
    let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    if l > 0.0 {
        v.map(|c| c / l)
    } else {
        [0.0, 0.0, 1.0]
    }
}

fn smoothstep(lo: f64, hi: f64, x: f64) -> f64 {
    let t = ((x - lo) / (hi - lo)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

struct Field<'a> {
    density: &'a ScalarGrid,
    /// The local peak density, when the edge is sharpened.
    peak: Option<&'a ScalarGrid>,
    reference: f32,
    sun: [f64; 3],
    d: &'a Detail,
    /// The octaves' amplitudes summed, which [`Field::fractal`] divides by.
    norm: f64,
    seed: u64,
}

impl Field<'_> {
    fn sample(&self, p: [f64; 3]) -> f64 {
        self.density.sample(p) as f64 / self.reference as f64
    }

    /// The outward normal at `p` (lattice index units), or None where the
    /// density is flat.
    fn normal(&self, p: [f64; 3]) -> Option<[f64; 3]> {
        let g = [0, 1, 2].map(|a| {
            let (mut lo, mut hi) = (p, p);
            lo[a] -= 0.5;
            hi[a] += 0.5;
            self.sample(lo) - self.sample(hi)
        });
        let l = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt();
        (l > 1e-6).then(|| g.map(|c| c / l))
    }

    /// `detail.octaves` of `noise` from `detail.scale` lattice cells down,
    /// their amplitudes summing to 1.
    fn fractal(&self, p: [f64; 3], noise: impl Fn(usize, [f64; 3]) -> f64) -> f64 {
        let d = self.d;
        noise::octave_sum(d.octaves, d.gain, d.lacunarity, p, noise) / self.norm
    }

    /// The refined density at lattice index position `p`.
    fn at(&self, p: [f64; 3]) -> f32 {
        let Some(n) = self.normal(p) else {
            return (self.sample(p) * self.reference as f64) as f32;
        };
        let s = self.d.scale;
        let q = p.map(|x| x / s);
        // Tops and the sunlit side billow; the base (normal down) stays flat.
        let up = n[2].max(n[0] * self.sun[0] + n[1] * self.sun[1] + n[2] * self.sun[2]);
        let top = smoothstep(-0.1, 0.6, up);
        let side = (1.0 - top) * (1.0 - smoothstep(0.2, 0.7, -n[2]));
        let billow =
            1.0 - self.fractal(q, |o, x| noise::cellular(self.seed.wrapping_add(o as u64), x)).min(1.0);
        let push = self.d.billow * BILLOW_REACH * top * billow;
        let warp = [0u64, 1, 2].map(|a| {
            self.fractal(q.map(|x| 2.0 * x), |o, x| noise::gradient(self.seed ^ (a * 16 + o as u64 + 101), x))
        });
        let pull = self.d.wisp * WISP_REACH * side;
        let at = [0, 1, 2].map(|a| p[a] - n[a] * push + warp[a] * pull);
        let u = self.sample(at);
        // Erosion of the edge only (u < 1): the core keeps its density.
        let edge = 1.0 - smoothstep(0.0, 1.0, u);
        let wisp = 0.5 + 0.5 * warp[0];
        let erosion = (edge * (self.d.billow * top * (1.0 - billow) + self.d.wisp * side * wisp)).min(0.9);
        let mut v = ((u - erosion) / (1.0 - erosion)).max(0.0);
        // A sharp edge: density that is a small share of its own cloud's
        // peak (not of the whole field's, which would erase small clouds)
        // fades out, so the silhouette follows the billows' surface rather
        // than a haze integrated along the view.
        if let Some(peak) = self.peak {
            let pk = peak.sample(p) as f64 / self.reference as f64;
            if pk > 0.0 {
                let t = self.d.sharpen;
                v *= smoothstep(0.5 * t, 1.5 * t, u / pk);
            }
        }
        (v * self.reference as f64) as f32
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn settings(billow: f64, wisp: f64) -> Detail {
        Detail {
            refine: 2,
            billow,
            wisp,
            scale: 1.5,
            octaves: 3,
            gain: 0.5,
            sharpen: 0.0,
            lacunarity: 2.0,
            flat_base: false,
        }
    }

    /// A ball of density 1 (smooth edge) on a 16³ lattice.
    fn ball() -> ScalarGrid {
        let mut g = ScalarGrid::new([16, 16, 16], 10.0, [0.0; 3]).unwrap();
        for k in 0..16 {
            for j in 0..16 {
                for i in 0..16 {
                    let r = [i, j, k].map(|c| c as f64 - 7.5);
                    let d = (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt();
                    g.set(i, j, k, (1.0 - smoothstep(4.0, 6.0, d)) as f32);
                }
            }
        }
        g
    }

    #[test]
    fn without_noise_it_is_the_trilinear_refinement() {
        let g = ball();
        let fine = refine(&g, &settings(0.0, 0.0), 1, [0.0, 0.0, 1.0]).unwrap();
        assert_eq!(fine.dims(), [31, 31, 31]);
        assert_eq!(fine.voxel_size(), 5.0);
        assert_eq!(fine.origin(), g.origin());
        for n in (0..fine.len()).step_by(7) {
            let [i, j, k] = fine.coords(n);
            let want = g.sample([i, j, k].map(|c| c as f64 / 2.0));
            assert!((fine.data()[n] - want).abs() < 1e-6, "voxel ({i}, {j}, {k})");
        }
    }

    #[test]
    fn a_sharpened_edge_fades_density_below_a_share_of_its_clouds_peak() {
        let g = ball();
        let d = Detail { sharpen: 0.3, ..settings(0.0, 0.0) };
        let fine = refine(&g, &d, 1, [0.0, 0.0, 1.0]).unwrap();
        // Every voxel with density lies within 3 cells of the ball's core
        // (density 1), so its cloud's peak is 1 and the factor is
        // smoothstep(0.15, 0.45, u) of the trilinear density u.
        let mut faded = 0;
        for n in 0..fine.len() {
            let [i, j, k] = fine.coords(n);
            let u = g.sample([i, j, k].map(|c| c as f64 / 2.0)) as f64;
            let want = u * smoothstep(0.15, 0.45, u);
            assert!(
                (fine.data()[n] as f64 - want).abs() < 1e-6,
                "voxel ({i}, {j}, {k}): {} vs {want}",
                fine.data()[n]
            );
            faded += (u > 0.0 && u < 0.15) as usize;
        }
        assert!(faded > 100, "{faded} voxels of the thin edge faded out");
    }

    #[test]
    fn a_faint_cloud_far_from_a_dense_one_keeps_its_core() {
        // A dense ball and, 9 cells away, a faint one a tenth as dense.
        let mut g = ScalarGrid::new([24, 12, 12], 10.0, [0.0; 3]).unwrap();
        for (centre, density) in [(5.5, 1.0), (16.5, 0.1)] {
            for k in 0..12 {
                for j in 0..12 {
                    for i in 0..24 {
                        let r = [i as f64 - centre, j as f64 - 5.5, k as f64 - 5.5];
                        let d = (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt();
                        let v = density * (1.0 - smoothstep(2.0, 4.0, d));
                        g.set(i, j, k, g.get(i, j, k).max(v as f32));
                    }
                }
            }
        }
        let fine = refine(&g, &Detail { sharpen: 0.3, ..settings(0.0, 0.0) }, 1, [0.0, 0.0, 1.0]).unwrap();
        // The faint ball's centre (lattice (16.5, 5.5, 5.5): fine (33, 11, 11)).
        let core = g.sample([16.5, 5.5, 5.5]);
        assert!(core > 0.09);
        assert_eq!(fine.get(33, 11, 11), core, "its own peak: its core is whole");
        // Its rim, 3.5 cells out at about 0.16 of its peak, fades out.
        let rim = g.sample([20.0, 5.5, 5.5]);
        assert!(rim > 0.0 && rim < 0.2 * core, "rim {rim}");
        assert!(fine.get(40, 11, 11) < 0.01 * rim, "the rim fades: {}", fine.get(40, 11, 11));
    }

    #[test]
    fn billows_change_the_top_and_leave_the_base_and_core() {
        let g = ball();
        let plain = refine(&g, &settings(0.0, 0.0), 1, [0.0, 0.0, 1.0]).unwrap();
        let fine = refine(&g, &settings(1.0, 0.0), 1, [0.0, 0.0, 1.0]).unwrap();
        let diff = |i: usize, j: usize, k: usize| (fine.get(i, j, k) - plain.get(i, j, k)).abs();
        let top: f32 = (0..31).flat_map(|i| (0..31).map(move |j| (i, j))).map(|(i, j)| diff(i, j, 26)).sum();
        let base: f32 = (0..31).flat_map(|i| (0..31).map(move |j| (i, j))).map(|(i, j)| diff(i, j, 4)).sum();
        assert!(top > 1.0, "the top changed by {top}");
        assert!(base < 0.05 * top, "the base changed by {base}, the top by {top}");
        assert_eq!(fine.get(15, 15, 15), plain.get(15, 15, 15), "the core keeps its density");
        assert!(fine.data().iter().all(|v| v.is_finite() && *v >= 0.0));
    }

    #[test]
    fn it_is_reproducible_and_the_seed_matters() {
        let g = ball();
        let a = refine(&g, &settings(0.7, 0.5), 3, [0.3, 0.2, 0.9]).unwrap();
        let b = refine(&g, &settings(0.7, 0.5), 3, [0.3, 0.2, 0.9]).unwrap();
        let c = refine(&g, &settings(0.7, 0.5), 4, [0.3, 0.2, 0.9]).unwrap();
        assert_eq!(a, b);
        assert_ne!(a, c);
    }

    #[test]
    fn an_empty_grid_stays_empty() {
        let g = ScalarGrid::new([4, 1, 3], 1.0, [0.0; 3]).unwrap();
        let fine = refine(&g, &Detail { refine: 4, ..settings(1.0, 1.0) }, 1, [0.0, 0.0, 1.0]).unwrap();
        assert_eq!(fine.dims(), [13, 1, 9]);
        assert!(fine.data().iter().all(|v| *v == 0.0));
    }
}
