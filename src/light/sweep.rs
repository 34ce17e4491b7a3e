//! Marching light through the grid slice by slice, as the paper's sweeps do
//! (eq 12–18): every voxel takes its value from the point one slice
//! upstream, interpolated bilinearly in the previous slice.
//!
//! For a direction ω (where the light comes from) the sweep axis is ω's
//! dominant axis a; slices are visited starting from the side the light
//! enters. The upstream point of a voxel lies one slice towards ω, offset in
//! the slice by ω_b/|ω_a| and ω_c/|ω_a| cells: the same offset for every
//! voxel, so the bilinear taps are fixed per direction and a slice is read as
//! shifted rows. Slices are padded with a border wide enough for every tap;
//! the border holds what lies outside the grid (no medium; the background
//! radiance for light).
//!
//! A segment from the upstream point to a voxel centre is half in the
//! upstream voxel and half in the voxel itself (exactly so along an axis), so
//! its optical depth is `ℓ/2·(σ_up + σ)`.

use glam::Vec3;
use rayon::prelude::*;

use super::model::Medium;
use super::sun_depth;

/// Values marched together per voxel: a transmittance and, for up to three
/// light components, radiance, emitted light and J.
pub const LANES: usize = 10;
pub type Lanes = [f32; LANES];

/// How one direction crosses the grid.
#[derive(Clone, Debug)]
pub struct March {
    /// Sweep axis and the two in-slice axes (b varies fastest in a slice).
    pub axis: usize,
    pub b: usize,
    pub c: usize,
    /// The slice indices along `axis`, upstream first.
    pub order: Vec<usize>,
    /// Length of the segment from the upstream slice to a voxel, in world
    /// units.
    pub step: f32,
    /// Bilinear taps into the previous (padded) slice, as offsets in (b, c)
    /// and weights.
    pub taps: [(isize, isize, f32); 4],
}

/// Slices of one march: width and height with padding, and the grid strides
/// of the in-slice axes.
#[derive(Clone, Copy, Debug)]
pub struct SliceShape {
    pub nb: usize,
    pub nc: usize,
    pub pad: usize,
    pub width: usize,
    pub len: usize,
}

impl SliceShape {
    /// Index in a padded slice of in-slice cell (ib, ic).
    #[inline(always)]
    pub fn at(&self, ib: usize, ic: usize) -> usize {
        (ib + self.pad) + self.width * (ic + self.pad)
    }
}

impl March {
    /// The march for light coming from unit direction `w` through `dims`,
    /// along w's dominant axis.
    pub fn new(w: Vec3, dims: [usize; 3], voxel_size: f32) -> March {
        let wa = w.to_array();
        let axis = (0..3).max_by(|&i, &j| wa[i].abs().total_cmp(&wa[j].abs())).unwrap_or(2);
        Self::new_along(w, axis, dims, voxel_size)
    }

    /// The march for `w` along a given axis (w must not be perpendicular to
    /// it: the in-slice offsets grow as 1/|w_axis|).
    pub fn new_along(w: Vec3, axis: usize, dims: [usize; 3], voxel_size: f32) -> March {
        let wa = w.to_array();
        let (b, c) = match axis {
            0 => (1, 2),
            1 => (0, 2),
            _ => (0, 1),
        };
        let along = wa[axis].abs().max(1e-6);
        // The light comes from the + side when w points there: start at the top.
        let order: Vec<usize> =
            if wa[axis] > 0.0 { (0..dims[axis]).rev().collect() } else { (0..dims[axis]).collect() };
        let (ob, oc) = (wa[b] / along, wa[c] / along);
        let (ib, ic) = (ob.floor(), oc.floor());
        let (fb, fc) = (ob - ib, oc - ic);
        let (ib, ic) = (ib as isize, ic as isize);
        March {
            axis,
            b,
            c,
            order,
            step: voxel_size / along,
            taps: [
                (ib, ic, (1.0 - fb) * (1.0 - fc)),
                (ib + 1, ic, fb * (1.0 - fc)),
                (ib, ic + 1, (1.0 - fb) * fc),
                (ib + 1, ic + 1, fb * fc),
            ],
        }
    }

    /// How far the taps reach outside the slice.
    pub fn reach(&self) -> usize {
        self.taps.iter().map(|t| t.0.unsigned_abs().max(t.1.unsigned_abs())).max().unwrap_or(0)
    }

    /// The padded slice shape for these taps.
    pub fn shape(&self, dims: [usize; 3]) -> SliceShape {
        self.shape_with_pad(dims, self.reach())
    }

    /// A slice shape padded by `pad` cells (at least the taps' reach).
    pub fn shape_with_pad(&self, dims: [usize; 3], pad: usize) -> SliceShape {
        let (nb, nc) = (dims[self.b], dims[self.c]);
        let width = nb + 2 * pad;
        SliceShape { nb, nc, pad, width, len: width * (nc + 2 * pad) }
    }

    /// Grid index of in-slice cell (ib, ic) in slice `ia`.
    #[inline(always)]
    pub fn cell(&self, dims: [usize; 3], ia: usize, ib: usize, ic: usize) -> usize {
        let mut p = [0; 3];
        p[self.axis] = ia;
        p[self.b] = ib;
        p[self.c] = ic;
        p[0] + dims[0] * (p[1] + dims[1] * p[2])
    }

    /// The upstream value of padded-slice index `n` in `prev`.
    #[inline(always)]
    pub fn upstream(&self, shape: &SliceShape, prev: &[f32], n: usize) -> f32 {
        let mut v = 0.0;
        for &(db, dc, w) in &self.taps {
            let m = n as isize + db + dc * shape.width as isize;
            v += w * prev[m as usize];
        }
        v
    }

    /// [`March::upstream`] of packed values ([`Lanes`]) at once.
    #[inline(always)]
    pub fn upstream_lanes(&self, shape: &SliceShape, prev: &[Lanes], n: usize) -> Lanes {
        let mut v = [0.0; LANES];
        for &(db, dc, w) in &self.taps {
            let m = n as isize + db + dc * shape.width as isize;
            let p = &prev[m as usize];
            for i in 0..LANES {
                v[i] += w * p[i];
            }
        }
        v
    }

    /// Copies slice `ia` of a grid field into a padded slice (the border is
    /// left as it is).
    pub fn gather(&self, dims: [usize; 3], field: &[f32], ia: usize, shape: &SliceShape, out: &mut [f32]) {
        for ic in 0..shape.nc {
            for ib in 0..shape.nb {
                out[shape.at(ib, ic)] = field[self.cell(dims, ia, ib, ic)];
            }
        }
    }
}

/// The largest optical depth kept: exp(−τ) is 0 in f32 long before
/// (τ ≈ 104), and sums of a few capped values stay finite.
pub const MAX_TAU: f32 = 1e30;

/// Optical depth from every voxel centre to the grid's boundary towards `w`
/// (the sun's, for direct light), marched with the half-segment rule:
/// exact along an axis, bilinear in between. Accumulated as τ, never as a
/// product of transmittances, so deep voxels reach exp(−τ) = 0 without
/// underflow trouble.
pub fn optical_depth(sigma_t: &[f32], dims: [usize; 3], voxel_size: f32, w: Vec3) -> Vec<f32> {
    let march = March::new(w, dims, voxel_size);
    let shape = march.shape(dims);
    let mut tau = vec![0.0f32; sigma_t.len()];
    let (mut prev_tau, mut prev_sigma) = (vec![0.0f32; shape.len], vec![0.0f32; shape.len]);
    let (mut cur_tau, mut cur_sigma) = (vec![0.0f32; shape.len], vec![0.0f32; shape.len]);
    let half = 0.5 * march.step;
    for &ia in &march.order {
        march.gather(dims, sigma_t, ia, &shape, &mut cur_sigma);
        for ic in 0..shape.nc {
            for ib in 0..shape.nb {
                let n = shape.at(ib, ic);
                let up_sigma = march.upstream(&shape, &prev_sigma, n);
                // Each product is capped before the sum: σ·ℓ of a huge but
                // finite σ overflows f32, and an infinite τ turns into NaN
                // where a zero tap weight meets it in the next slice.
                let segment = (half * up_sigma).min(MAX_TAU) + (half * cur_sigma[n]).min(MAX_TAU);
                let t = (march.upstream(&shape, &prev_tau, n) + segment).min(MAX_TAU);
                cur_tau[n] = t;
                tau[march.cell(dims, ia, ib, ic)] = t;
            }
        }
        std::mem::swap(&mut prev_tau, &mut cur_tau);
        std::mem::swap(&mut prev_sigma, &mut cur_sigma);
    }
    tau
}

/// The optical depth towards the sun per voxel: exact (a 3D DDA through the
/// piecewise-constant voxels, [`sun_depth::to_boundary`])
/// where σt > 0, [`optical_depth`]'s march elsewhere. The march's bilinear
/// upstream taps overestimate τ where it curves (a cloud's lit edge): on a
/// τ = 20 sphere its σt-weighted transmittance was 3% low and up to 44% off
/// in single voxels, and the light looking into the sun (J(+sun) against
/// Monte Carlo, converged) 0.064 off against 0.026 exact. Clear voxels
/// scatter nothing, so the march is enough there; the exact walk costs
/// O(n) per cloud voxel (+12% of the fast mode on a 116³ sphere that fills
/// 51% of its box).
pub fn sun_optical_depth(medium: &Medium, sun: Vec3) -> Vec<f32> {
    let dims = medium.dims;
    let mut tau = optical_depth(medium.sigma_t, dims, medium.voxel_size, sun);
    tau.par_iter_mut().enumerate().filter(|(c, _)| medium.sigma_t[*c] > 0.0).for_each(|(c, t)| {
        let cell = [c % dims[0], (c / dims[0]) % dims[1], c / (dims[0] * dims[1])];
        *t = (sun_depth::to_boundary(medium.sigma_t, dims, medium.voxel_size, sun, cell) as f32).min(MAX_TAU);
    });
    tau
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_slab_along_each_axis_is_exact() {
        // σ = 0.3 per unit, h = 2: voxel k from the lit side has τ = σh(k + ½).
        let dims = [4, 5, 6];
        let sigma = vec![0.3f32; 120];
        for (w, axis, from_top) in
            [(Vec3::Z, 2, true), (Vec3::NEG_Z, 2, false), (Vec3::X, 0, true), (Vec3::NEG_Y, 1, false)]
        {
            let tau = optical_depth(&sigma, dims, 2.0, w);
            for k in 0..120 {
                let p = [k % 4, (k / 4) % 5, k / 20];
                let depth = if from_top { dims[axis] - 1 - p[axis] } else { p[axis] };
                let want = 0.3 * 2.0 * (depth as f32 + 0.5);
                assert!((tau[k] - want).abs() <= 1e-5 * want, "{w:?} cell {p:?}: {} vs {want}", tau[k]);
            }
        }
    }

    #[test]
    fn the_sun_depth_of_cloud_voxels_is_the_chord_to_the_boundary() {
        // A homogeneous box with clear air in its lower half, an oblique
        // sun: a cloud voxel's τ is σ times the distance from its centre to
        // the box's boundary along the sun (the clear half is below, so
        // that ray never crosses it).
        let (dims, h, s) = ([7usize, 9, 10], 2.0f32, 0.05f32);
        let sigma: Vec<f32> = (0..7 * 9 * 10).map(|c| if c / 63 >= 5 { s } else { 0.0 }).collect();
        let sun = Vec3::new(0.4, -0.3, 0.87).normalize();
        let medium = Medium { sigma_t: &sigma, dims, voxel_size: h, albedo: 0.9, g: 0.6 };
        let tau = sun_optical_depth(&medium, sun);
        for c in (0..sigma.len()).filter(|&c| sigma[c] > 0.0) {
            let p = [c % 7, (c / 7) % 9, c / 63].map(|v| v as f32 + 0.5);
            let w = sun.to_array();
            let dist = (0..3)
                .map(|a| if w[a] > 0.0 { (dims[a] as f32 - p[a]) / w[a] } else { -p[a] / w[a] })
                .fold(f32::INFINITY, f32::min);
            let want = s * h * dist;
            assert!((tau[c] - want).abs() <= 1e-4 * want, "cell {c}: {} vs {want}", tau[c]);
        }
    }

    #[test]
    fn a_diagonal_through_a_homogeneous_cube_has_the_path_length() {
        // Along (1,1,1)/√3 the upstream point of an interior voxel is the
        // voxel diagonally up; deep inside, τ grows by σ·h·√3 per slice.
        let n = 8;
        let dims = [n, n, n];
        let sigma = vec![0.1f32; n * n * n];
        let tau = optical_depth(&sigma, dims, 1.0, Vec3::ONE.normalize());
        let at = |i: usize| tau[i + n * (i + n * i)];
        let step = at(3) - at(4);
        assert!((step - 0.1 * 3f32.sqrt()).abs() < 1e-5, "{step}");
    }
}
