//! A lit cloud cut into the pieces the Fourier preview renders one by one
//! and composites along each pixel's ray ([`super::fourier::render`]).
//!
//! Why: the Fourier method sums emission along a ray; it has no occlusion.
//! Within one volume the depth term (ψ) only stands in for the
//! transmittance to the eye, so light from the far side of a cloud, and
//! from clouds behind clouds, reaches the frame too bright
//! (docs/accuracy.md: the default field's preview read +41% on the cloud's
//! mean). Between pieces the transmittance is exact: each piece's
//! optical-depth image is exact, and a pixel's pieces are composited front
//! to back, `L ← S_near + e^{−τ_near}·L_behind`.
//!
//! - **Clouds**: the 26-connected clouds ψ finds ([`Cloud::components`];
//!   faint voxels join the nearest), each over the box of its voxels. Boxes
//!   that come within [`MARGIN`] voxels of each other (the reach of the
//!   slice's tricubic interpolation) are merged into one group, so that the
//!   pieces along any ray are crossed one after the other: two disjoint
//!   boxes meet a ray in disjoint intervals, whatever the view.
//! - **Slabs**: each group cut into `slabs` layers of whole voxels across
//!   the axis nearest the view, for depth inside a cloud; 1 is the paper's
//!   method. Every voxel is in exactly one piece, so the pieces' emission
//!   sums to the whole volume's (no seam: the slice is linear), and only
//!   the transmittance between them is added.
//!
//! The contract and the measured errors: docs/conventions.md, "Fourier
//! preview".

use crate::grid::names;
use std::path::Path;

use anyhow::{bail, Result};

use super::cloud::{self, Cloud, NO_LABEL};
use crate::grid::frame::FrameChoice;
use crate::light::lit_grid::{self, truncation_of};
use crate::scene::MAX_SLABS;
use crate::vdb::{self, Region};

/// Connected clouds at most before merging; past it the lattice is one group.
pub const MAX_CLOUDS: usize = 16 * MAX_GROUPS;
/// Voxels between two pieces' boxes below which they are one group.
pub const MARGIN: usize = 2;
/// Groups of clouds at most; past it the lattice is one group (each piece
/// costs a slice and two inverse FFTs a frame).
pub const MAX_GROUPS: usize = 256;

/// How a cloud is cut.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Cut {
    /// Each connected cloud (or group of them) a piece of its own.
    pub per_cloud: bool,
    /// Layers per piece, across `axis` (0, 1, 2: x, y, z).
    pub slabs: usize,
    pub axis: usize,
    /// σt above which a voxel is cloud (as for ψ's chords).
    pub threshold: f32,
}

impl Default for Cut {
    fn default() -> Self {
        Cut { per_cloud: false, slabs: 1, axis: 0, threshold: 1e-4 }
    }
}

/// The axis a view looks most nearly along: the slabs' normal.
pub fn axis_nearest(view: glam::Vec3) -> usize {
    let a = view.abs();
    if a.x >= a.y && a.x >= a.z {
        0
    } else if a.y >= a.z {
        1
    } else {
        2
    }
}

/// An inclusive index box.
pub type IndexBox = ([usize; 3], [usize; 3]);

fn union(a: IndexBox, b: IndexBox) -> IndexBox {
    (std::array::from_fn(|i| a.0[i].min(b.0[i])), std::array::from_fn(|i| a.1[i].max(b.1[i])))
}

/// Whether two boxes come within [`MARGIN`] voxels of each other on every axis.
fn near(a: &IndexBox, b: &IndexBox) -> bool {
    (0..3).all(|i| a.0[i] <= b.1[i] + MARGIN && b.0[i] <= a.1[i] + MARGIN)
}

/// The boxes of the groups of clouds, disjoint and apart by more than
/// [`MARGIN`]; one box of the whole cloud when there are more than
/// [`MAX_CLOUDS`] clouds or [`MAX_GROUPS`] groups, or nothing is cloud.
/// A box holds every voxel with σt > 0 of its clouds (faint ones join the
/// nearest cloud, [`Cloud::spread_labels`]).
pub fn group_boxes(cloud: &Cloud, threshold: f32) -> Vec<IndexBox> {
    let dims = cloud.sigma_t.dims();
    let whole = ([0; 3], dims.map(|d| d - 1));
    let (mut label, counts) = cloud.components(threshold);
    // Merging compares boxes pairwise: a speckled file's 10⁵ one-voxel
    // clouds would take hours.
    if counts.len() <= 1 || counts.len() > MAX_CLOUDS {
        return vec![whole];
    }
    cloud.spread_labels(&mut label);
    let mut boxes: Vec<Option<IndexBox>> = vec![None; counts.len()];
    for (n, (&l, &s)) in label.iter().zip(cloud.sigma_t.data()).enumerate() {
        if s > 0.0 && l != NO_LABEL {
            let c = cloud.sigma_t.coords(n);
            let b = &mut boxes[l as usize];
            *b = Some(b.map_or((c, c), |b| union(b, (c, c))));
        }
    }
    let mut boxes: Vec<IndexBox> = boxes.into_iter().flatten().collect();
    // Merge until no two boxes are near: a merged box may reach a third.
    loop {
        let mut merged = false;
        let mut i = 0;
        while i < boxes.len() {
            let mut j = i + 1;
            while j < boxes.len() {
                if near(&boxes[i], &boxes[j]) {
                    boxes[i] = union(boxes[i], boxes.swap_remove(j));
                    merged = true;
                } else {
                    j += 1;
                }
            }
            i += 1;
        }
        if !merged {
            break;
        }
    }
    if boxes.len() > MAX_GROUPS || boxes.is_empty() {
        return vec![whole];
    }
    // A fixed order, whatever the merging's.
    boxes.sort();
    boxes
}

/// The clouds of a lit `.vdb`, each group of [`group_boxes`] read over its
/// own box: a sparse file's far-apart puffs cost the puffs' boxes in
/// memory, not the box around them all. The density alone is read over
/// its whole active box first, to find them; it is checked there, so that
/// a bad voxel outside every group is still reported.
pub fn read_groups(
    path: &Path,
    info: &vdb::FileInfo,
    threshold: f32,
    frame: &FrameChoice,
) -> Result<Vec<Cloud>> {
    let source = path.display().to_string();
    let Some((lo, hi)) = cloud::density_info(info, &source)?.bbox else {
        bail!("{source}: grid '{}' has no active voxels", lit_grid::DENSITY)
    };
    let mut sigma_t = vdb::read_scalar(path, lit_grid::DENSITY, Region::Bounds(lo, hi))?;
    if let Some(n) = sigma_t.data().iter().position(|v| !v.is_finite() || *v < 0.0) {
        let [i, j, k] = sigma_t.coords(n);
        bail!("{source}: density is negative or not finite at voxel ({i}, {j}, {k})");
    }
    // The groups the render will cut: on σt as the spectra see it (δ-M
    // scaled, per metre).
    truncation_of(&cloud::metadata(info, &source)?, &source)?.scale_extinction(sigma_t.data_mut());
    let f = frame.resolve(&info.metadata)?;
    let per_metre = (f.density_scale / f.units.metres) as f32;
    sigma_t.data_mut().iter_mut().for_each(|v| *v *= per_metre);
    let regions: Vec<Region> = group_boxes(&Cloud::unlit(names::DENSITY, sigma_t), threshold)
        .into_iter()
        .map(|(l, h)| {
            let at = |b: [usize; 3]| std::array::from_fn(|a| lo[a] + b[a] as i32);
            Region::Bounds(at(l), at(h))
        })
        .collect();
    // Grouping is the same in any frame: the boxes are the file's.
    Cloud::read_over(path, info, &regions, frame)
}

/// The index boxes of the pieces of `cloud` (already cropped to its
/// medium), in a fixed order; each holds some σt. A cut that leaves no
/// piece gives the whole cloud.
pub fn piece_boxes(cloud: &Cloud, cut: &Cut) -> Vec<IndexBox> {
    let slabs = cut.slabs.clamp(1, MAX_SLABS);
    let a = cut.axis.min(2);
    let g = &cloud.sigma_t;
    let whole = ([0; 3], g.dims().map(|d| d - 1));
    let groups = if cut.per_cloud { group_boxes(cloud, cut.threshold) } else { vec![whole] };
    let holds_medium = |(l, h): &IndexBox| {
        (l[2]..=h[2]).any(|k| {
            (l[1]..=h[1])
                .any(|j| g.data()[g.index(l[0], j, k)..=g.index(h[0], j, k)].iter().any(|&v| v > 0.0))
        })
    };
    let mut out = Vec::new();
    for (lo, hi) in groups {
        let extent = hi[a] - lo[a] + 1;
        let k = slabs.min(extent);
        for s in 0..k {
            let (mut l, mut h) = (lo, hi);
            l[a] = lo[a] + s * extent / k;
            h[a] = lo[a] + (s + 1) * extent / k - 1;
            if holds_medium(&(l, h)) {
                out.push((l, h));
            }
        }
    }
    if out.is_empty() {
        out.push(whole);
    }
    out
}

/// The pieces themselves (each a copy of its box; the renderer copies one
/// at a time from [`piece_boxes`]).
#[cfg(test)]
fn pieces(cloud: &Cloud, cut: &Cut) -> Vec<Cloud> {
    piece_boxes(cloud, cut).into_iter().map(|(l, h)| cloud.crop_box(l, h)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::ScalarGrid;

    fn cloud(dims: [usize; 3], boxes: &[IndexBox]) -> Cloud {
        let mut data = vec![0.0f32; dims.iter().product()];
        for (lo, hi) in boxes {
            for k in lo[2]..=hi[2] {
                for j in lo[1]..=hi[1] {
                    for i in lo[0]..=hi[0] {
                        data[i + dims[0] * (j + dims[1] * k)] = 1.0 + (i + j + k) as f32;
                    }
                }
            }
        }
        Cloud::unlit("boxes", ScalarGrid::from_vec(dims, 1.0, [0.0; 3], data).unwrap())
    }

    /// The pieces hold every voxel of the cloud exactly once.
    fn assert_partition(whole: &Cloud, pieces: &[Cloud]) {
        let total: f64 = whole.sigma_t.data().iter().map(|&v| v as f64).sum();
        let parts: f64 = pieces.iter().flat_map(|p| p.sigma_t.data()).map(|&v| v as f64).sum();
        assert_eq!(total, parts, "σt summed over the pieces");
        let count = |c: &Cloud| c.sigma_t.data().iter().filter(|&&v| v > 0.0).count();
        assert_eq!(count(whole), pieces.iter().map(count).sum::<usize>());
    }

    #[test]
    fn clouds_apart_are_pieces_and_clouds_near_are_one() {
        // Two cubes far apart, and a third 2 voxels from the second.
        let c = cloud(
            [30, 10, 10],
            &[([1, 1, 1], [5, 5, 5]), ([14, 2, 2], [17, 6, 6]), ([19, 2, 2], [21, 4, 4])],
        );
        let cut = Cut { per_cloud: true, ..Cut::default() };
        let p = pieces(&c, &cut);
        assert_eq!(p.len(), 2);
        assert_eq!(p[0].sigma_t.dims(), [5, 5, 5]);
        assert_eq!(p[1].sigma_t.dims(), [8, 5, 5]);
        assert_partition(&c, &p);
        assert_eq!(pieces(&c, &Cut::default()).len(), 1);
    }

    #[test]
    fn slabs_cut_every_group_across_the_view() {
        let c = cloud([30, 10, 12], &[([1, 1, 0], [5, 5, 11]), ([14, 2, 2], [17, 6, 6])]);
        let cut = Cut { per_cloud: true, slabs: 4, axis: 2, threshold: 1e-4 };
        let p = pieces(&c, &cut);
        assert_eq!(p.len(), 8);
        assert_eq!(p.iter().take(4).map(|p| p.sigma_t.dims()[2]).collect::<Vec<_>>(), vec![3; 4]);
        assert_partition(&c, &p);
        // More slabs than voxels: one a voxel.
        let thin = Cut { slabs: 64, ..cut };
        assert_eq!(pieces(&c, &thin).len(), 12 + 5);
        assert_eq!(axis_nearest(glam::Vec3::new(0.2, -0.9, 0.3)), 1);
    }
}
