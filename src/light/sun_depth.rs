//! The exact optical depth from a voxel's centre to the grid's boundary
//! along a direction, through piecewise-constant voxels: what the fast
//! sweep takes as each cloud voxel's depth towards the sun.
//!
//! The Monte Carlo reference (`monte_carlo.rs`) that the sweep is checked
//! against walks the same voxels with its own Amanatides–Woo stepping.
//! This module's walk steps voxels too (it is most of the fast mode's
//! time otherwise), written apart from the reference; [`merged_walk`],
//! which steps no cell index, checks both, so an error of one would not
//! be the other's.

use glam::Vec3;

/// Optical depths past this are black for every use (e^−1000 is 0 even in
/// f64): the walk stops once past it.
const BLACK: f64 = 1000.0;

/// The optical depth from the centre of `cell` to the boundary of the
/// `dims` grid of σt (per world unit, voxels of `voxel_size`) along the
/// unit vector `w`; once past [`BLACK`] the walk stops, so a deeper
/// voxel reads somewhat over it.
///
/// The walk steps from voxel to voxel (the crossing next ahead is the
/// nearest of the three axes' next planes); [`merged_walk`] is the
/// module's first walk, slower (a floor per axis per interval) and kept as
/// this one's check.
pub fn to_boundary(sigma_t: &[f32], dims: [usize; 3], voxel_size: f32, w: Vec3, cell: [usize; 3]) -> f64 {
    let d = [w.x as f64, w.y as f64, w.z as f64];
    let h = voxel_size as f64;
    let stride = [1, dims[0] as isize, (dims[0] * dims[1]) as isize];
    let (mut first, mut gap, mut step) = ([f64::INFINITY; 3], [f64::INFINITY; 3], [0isize; 3]);
    for a in 0..3 {
        if d[a] != 0.0 {
            gap[a] = 1.0 / d[a].abs();
            first[a] = 0.5 * gap[a];
            step[a] = if d[a] > 0.0 { 1 } else { -1 };
        }
    }
    let mut at = cell.map(|c| c as isize);
    let mut index = (cell[0] + dims[0] * (cell[1] + dims[1] * cell[2])) as isize;
    let mut next = first;
    let mut crossed = [0u32; 3];
    let (mut t0, mut tau) = (0.0f64, 0.0f64);
    loop {
        // The nearest crossing (the lowest axis on a tie), chosen without
        // branches: which axis comes next is the walk's unpredictable part.
        let a01 = usize::from(next[1] < next[0]);
        let a = if next[2] < next[a01] { 2 } else { a01 };
        let t1 = next[a];
        tau += sigma_t[index as usize] as f64 * h * (t1 - t0);
        at[a] += step[a];
        if tau > BLACK || !(0..dims[a] as isize).contains(&at[a]) {
            return tau;
        }
        index += step[a] * stride[a];
        crossed[a] += 1;
        next[a] = first[a] + crossed[a] as f64 * gap[a];
        t0 = t1;
    }
}

/// [`to_boundary`] by another walk: the planes a ray crosses along each
/// axis are an arithmetic sequence in the ray's parameter, the three
/// sequences are merged in order, and each interval between two crossings
/// is charged to the voxel holding its midpoint. No cell index is stepped.
pub fn merged_walk(sigma_t: &[f32], dims: [usize; 3], voxel_size: f32, w: Vec3, cell: [usize; 3]) -> f64 {
    let p = cell.map(|c| c as f64 + 0.5);
    let d = [w.x as f64, w.y as f64, w.z as f64];
    let h = voxel_size as f64;
    // The ray leaves the grid at the nearest boundary plane ahead.
    let mut exit = f64::INFINITY;
    // The first plane crossed along each axis (half a voxel from a centre)
    // and the parameter between two crossings.
    let mut first = [f64::INFINITY; 3];
    let mut gap = [f64::INFINITY; 3];
    for a in 0..3 {
        if d[a] != 0.0 {
            let wall = if d[a] > 0.0 { dims[a] as f64 } else { 0.0 };
            exit = exit.min((wall - p[a]) / d[a]);
            gap[a] = 1.0 / d[a].abs();
            first[a] = 0.5 * gap[a];
        }
    }
    let mut crossed = [0u32; 3];
    let next = |a: usize, crossed: &[u32; 3]| first[a] + crossed[a] as f64 * gap[a];
    let (mut t0, mut tau) = (0.0f64, 0.0f64);
    while t0 < exit && tau <= BLACK {
        let t1 = (0..3).map(|a| next(a, &crossed)).fold(exit, f64::min);
        let mid = 0.5 * (t0 + t1);
        let voxel: [usize; 3] =
            std::array::from_fn(|a| ((p[a] + d[a] * mid).floor().max(0.0) as usize).min(dims[a] - 1));
        let index = voxel[0] + dims[0] * (voxel[1] + dims[1] * voxel[2]);
        tau += sigma_t[index] as f64 * h * (t1 - t0);
        for a in 0..3 {
            if next(a, &crossed) <= t1 {
                crossed[a] += 1;
            }
        }
        t0 = t1;
    }
    tau
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::light::model::Medium;
    use crate::light::monte_carlo;
    use crate::rng::SplitMix64;

    /// Along an axis through a grid of one σt the depth is σt·h times the
    /// half voxel plus the whole voxels ahead.
    #[test]
    fn along_each_axis_it_is_the_voxels_ahead() {
        let dims = [4, 5, 6];
        let sigma = vec![0.3f32; 120];
        for a in 0..3 {
            for sign in [1.0f32, -1.0] {
                let mut w = Vec3::ZERO;
                w[a] = sign;
                let cell = [1, 2, 3];
                let ahead = if sign > 0.0 { dims[a] - 1 - cell[a] } else { cell[a] };
                let want = 0.3 * 2.0 * (ahead as f64 + 0.5);
                for got in [to_boundary(&sigma, dims, 2.0, w, cell), merged_walk(&sigma, dims, 2.0, w, cell)]
                {
                    assert!((got - want).abs() < 1e-6, "axis {a} sign {sign}: {got} against {want}");
                }
            }
        }
    }

    /// On random media and directions (diagonals and grazing ones among
    /// them) it agrees with the Monte Carlo reference's own walk, within
    /// f32 rounding: a diagonal through voxel corners, its direction
    /// rounded to f32, crosses slivers of 1e-7 that the two walks charge to
    /// different neighbours.
    #[test]
    fn it_agrees_with_the_reference_walk() {
        let dims = [7, 9, 5];
        let mut rng = SplitMix64::new(3);
        let sigma: Vec<f32> =
            (0..dims.iter().product::<usize>()).map(|_| rng.next_f64() as f32 * 0.8).collect();
        let medium = Medium { sigma_t: &sigma, dims, voxel_size: 1.5, albedo: 0.9, g: 0.5 };
        let mut dirs =
            vec![Vec3::ONE.normalize(), Vec3::new(1.0, -1.0, 0.0).normalize(), Vec3::new(1e-4, 0.0, 1.0)];
        for _ in 0..20 {
            let v = Vec3::new(
                rng.next_f64() as f32 - 0.5,
                rng.next_f64() as f32 - 0.5,
                rng.next_f64() as f32 - 0.5,
            );
            dirs.push(v.normalize());
        }
        for w in dirs.into_iter().map(|w| w.normalize()) {
            for cell in [[0, 0, 0], [3, 4, 2], [6, 8, 4], [2, 7, 1]] {
                let want = monte_carlo::optical_depth_to_boundary(&medium, w, cell);
                for (name, walk) in
                    [("stepped", to_boundary as fn(_, _, _, _, _) -> f64), ("merged", merged_walk)]
                {
                    let got = walk(&sigma, dims, 1.5, w, cell);
                    assert!(
                        (got - want).abs() <= 1e-6 * want.max(1.0),
                        "{name} walk, {w:?} from {cell:?}: {got} against {want}"
                    );
                }
            }
        }
    }
}
