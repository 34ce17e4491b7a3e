//! Flat bases at the condensation level (docs/conventions.md, Detail
//! beyond the lattice).
//!
//! Air rising from the same surface layer saturates at one height, the
//! lifting condensation level, so a cumulus's base is flat and sharp: below
//! it the air is clear, above it the updraft is cloud (Lawrence 2005:
//! z_LCL ≈ 125 m per kelvin of dew-point depression, the same for every
//! parcel of one mixed layer). The lattice resolves that level only to a
//! cell and leaves fragments of haze below it. Here the level is taken
//! from the clouds' lowest dense layer: a low percentile of the columns'
//! bases on the fine grid, the field's for every cloud whose own lies
//! within reach of it (one mixed layer), the cloud's own otherwise. Then:
//!
//! - every voxel of the cloud's columns below the level evaporates;
//! - a column whose cloud starts a little above the level (within
//!   [`FILL_METRES`], under at least a cell of cloud) and that
//!   joins the cloud's flat base (through neighbouring columns that reach
//!   the level or are filled) condenses down to it: the cloud's median
//!   density at those columns' bases fills the gap, as the updraft beneath
//!   would;
//! - columns whose cloud starts higher (an overhanging flank), and columns
//!   cut off from the flat base by clear ones (a wisp or a detached turret:
//!   filled, each would hang a pillar of haze down to the level), keep it.
//!
//! A cloud is a connected patch (8-neighbours) of cloudy columns in the top
//! view, as `cumulus shape` counts them.

use crate::grid::ScalarGrid;

/// A voxel holds cloud when σt·h exceeds this: the threshold of `cumulus
/// shape`'s flat-base measure (`shape::bases::DEFAULT_CELL_DEPTH`), so that
/// the bases made here are the ones it measures.
pub const CELL_DEPTH: f64 = 0.01;

/// How far above its cloud's level a column's base may lie and still be
/// filled down to it, and how near the field's level a cloud's own must
/// lie to take the field's (one mixed layer): a height, 5 cells of the
/// default's 60 m lattice, so that the rule means the same air at any cell
/// size.
pub const FILL_METRES: f64 = 300.0;
/// The percentile of the column bases taken as the level: low, because
/// the lattice's bases spread upwards from the true level (cells whose air
/// saturated late), not below it.
pub const LEVEL_PERCENTILE: f64 = 0.4;

/// Flattens the bases of the clouds of `g` (σt on the fine grid, `refine`
/// fine voxels per lattice cell); a voxel holds cloud when σt·h exceeds
/// `cell_depth` (the shape measure's threshold).
pub fn flatten(g: &mut ScalarGrid, refine: usize, cell_depth: f64) {
    let [nx, ny, nz] = g.dims();
    let threshold = (cell_depth / g.voxel_size()) as f32;
    let bases: Vec<Option<usize>> =
        (0..nx * ny).map(|c| (0..nz).find(|&k| g.data()[c + nx * ny * k] > threshold)).collect();
    let fill = (FILL_METRES / g.voxel_size()).round() as usize;
    let percentile = |mut levels: Vec<usize>| {
        let n = ((levels.len() - 1) as f64 * LEVEL_PERCENTILE) as usize;
        *levels.select_nth_unstable(n).1
    };
    let all: Vec<usize> = bases.iter().flatten().copied().collect();
    if all.is_empty() {
        return;
    }
    // One mixed layer has one condensation level: a cloud whose own level
    // lies within reach of the field's takes the field's.
    let field = percentile(all);
    for cloud in patches(&bases, nx, ny) {
        let own = percentile(cloud.iter().filter_map(|&c| bases[c]).collect());
        let level = if own.abs_diff(field) <= fill { field } else { own };
        // Evaporate below the level; find where each column's cloud starts above it.
        let starts: Vec<(usize, usize)> = cloud
            .iter()
            .filter_map(|&c| {
                let data = g.data_mut();
                for k in 0..level.min(nz) {
                    data[c + nx * ny * k] = 0.0;
                }
                let base = (level..nz).find(|&k| data[c + nx * ny * k] > threshold)?;
                // A gap is filled only under a lattice cell or more of
                // cloud: a wisp of haze above the level is not the top of an
                // updraft, and filling under it would draw a pillar.
                let depth = (base..nz).filter(|&k| data[c + nx * ny * k] > threshold).count();
                let gap = base - level;
                (gap > 0 && gap <= fill && depth >= refine).then_some((c, base))
            })
            .collect();
        let starts = joined_to_base(starts, &cloud, nx, ny, |c| {
            level < nz && g.data()[c + nx * ny * level] > threshold
        });
        if starts.is_empty() {
            continue;
        }
        // The gaps condense to one density per cloud, the median at the
        // columns' bases: copying each column's own base value down would
        // draw vertical streaks under the cloud.
        let mut at_base: Vec<f32> = starts.iter().map(|&(c, b)| g.data()[c + nx * ny * b]).collect();
        let m = at_base.len() / 2;
        let fill_value = *at_base.select_nth_unstable_by(m, |a, b| a.total_cmp(b)).1;
        let data = g.data_mut();
        for (c, base) in starts {
            for k in level..base {
                data[c + nx * ny * k] = fill_value;
            }
        }
    }
}

/// The columns of `starts` (column, base) that join the cloud's flat base:
/// reached from a column with cloud at the level (`at_level`) through
/// neighbouring columns (8-connected) that are themselves at the level or
/// filled, in the order of `starts`.
fn joined_to_base(
    starts: Vec<(usize, usize)>,
    cloud: &[usize],
    nx: usize,
    ny: usize,
    at_level: impl Fn(usize) -> bool,
) -> Vec<(usize, usize)> {
    let mut candidate = vec![false; nx * ny];
    for &(c, _) in &starts {
        candidate[c] = true;
    }
    let mut reached = vec![false; nx * ny];
    let seeds: Vec<usize> = cloud.iter().copied().filter(|&c| at_level(c)).collect();
    for &c in &seeds {
        reached[c] = true;
    }
    flood(seeds, nx, ny, |d| {
        let take = candidate[d] && !reached[d];
        reached[d] |= take;
        take
    });
    starts.into_iter().filter(|&(c, _)| reached[c]).collect()
}

/// Breadth-first growth from `seeds` over 8-connected columns: each
/// neighbour for which `take` says yes (and marks it taken) joins, in a
/// fixed order. Returns the seeds and every column that joined.
fn flood(seeds: Vec<usize>, nx: usize, ny: usize, mut take: impl FnMut(usize) -> bool) -> Vec<usize> {
    let mut queue = seeds;
    let mut next = 0;
    while next < queue.len() {
        let c = queue[next];
        next += 1;
        for d in neighbours(c, nx, ny) {
            if take(d) {
                queue.push(d);
            }
        }
    }
    queue
}

/// The up to 8 columns around column `c` (x fastest) within the grid.
fn neighbours(c: usize, nx: usize, ny: usize) -> impl Iterator<Item = usize> {
    let (i, j) = ((c % nx) as isize, (c / nx) as isize);
    (-1..=1)
        .flat_map(move |dj| (-1..=1).map(move |di| (i + di, j + dj)))
        .filter(move |&(a, b)| (a, b) != (i, j) && a >= 0 && b >= 0 && a < nx as isize && b < ny as isize)
        .map(move |(a, b)| a as usize + nx * b as usize)
}

/// The 8-connected patches of columns with a base, each a list of column
/// indices (x fastest), in a fixed order.
fn patches(bases: &[Option<usize>], nx: usize, ny: usize) -> Vec<Vec<usize>> {
    let mut label = vec![usize::MAX; bases.len()];
    let mut out = Vec::new();
    for start in 0..bases.len() {
        if bases[start].is_none() || label[start] != usize::MAX {
            continue;
        }
        let id = out.len();
        label[start] = id;
        out.push(flood(vec![start], nx, ny, |d| {
            let take = bases[d].is_some() && label[d] == usize::MAX;
            if take {
                label[d] = id;
            }
            take
        }));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A cloud over a 10×10 patch whose base steps between layers 4 and 7,
    /// one overhanging column starting at 19,
    /// with a fragment hanging down to layer 1 in one column: flattened,
    /// every column but the overhanging flank starts at one layer, and the
    /// fragment is gone.
    #[test]
    fn a_ragged_base_becomes_flat_and_fragments_below_evaporate() {
        let mut g = ScalarGrid::new([12, 12, 24], 30.0, [0.0; 3]).unwrap();
        let base = |i: usize, j: usize| 4 + (i * 7 + j * 3) % 4;
        for j in 1..11 {
            for i in 1..11 {
                let b = if (i, j) == (10, 10) { 19 } else { base(i, j) };
                for k in b..22 {
                    g.set(i, j, k, 0.05);
                }
            }
        }
        g.set(5, 5, 1, 0.02);
        flatten(&mut g, 2, 0.01);
        let bases: Vec<usize> = (1..11)
            .flat_map(|j| (1..11).map(move |i| (i, j)))
            .filter(|&(i, j)| (i, j) != (10, 10))
            .map(|(i, j)| (0..24).find(|&k| g.get(i, j, k) * 30.0 > 0.01).unwrap())
            .collect();
        let level = bases[0];
        assert!(bases.iter().all(|&b| b == level), "flat: {bases:?}");
        assert!((4..=6).contains(&level), "at the cloud's low percentile: {level}");
        assert_eq!(g.get(5, 5, 1), 0.0, "the fragment below evaporated");
        // The flank 13 or more layers up (past FILL_METRES, 10 voxels of
        // 30 m) keeps its base.
        assert_eq!((0..24).find(|&k| g.get(10, 10, k) > 0.0), Some(19));
    }

    /// A cloud whose flat core reaches the level, a row of flank columns
    /// starting a little above it beside the core, and beyond an
    /// overhanging flank a wisp a little above the level: the flank next to
    /// the core is filled down to the level, the wisp cut off from it keeps
    /// its base (filled, it would hang a pillar under itself).
    #[test]
    fn only_columns_joined_to_the_flat_base_are_filled() {
        let mut g = ScalarGrid::new([16, 16, 24], 30.0, [0.0; 3]).unwrap();
        let mut column = |i: usize, j: usize, from: usize, to: usize| {
            for k in from..to {
                g.set(i, j, k, 0.05);
            }
        };
        for j in 2..7 {
            for i in 2..7 {
                column(i, j, 4, 20);
            }
            column(7, j, 8, 20); // beside the core, 4 layers up
        }
        column(8, 4, 18, 21); // an overhang, 14 layers up: past FILL_METRES
        column(9, 4, 8, 12); // a wisp beyond it, 4 layers up
        flatten(&mut g, 2, 0.01);
        let base = |i: usize, j: usize| (0..24).find(|&k| g.get(i, j, k) > 0.0);
        assert_eq!(base(4, 4), Some(4), "the core sets the level");
        for j in 2..7 {
            assert_eq!(base(7, j), Some(4), "the flank beside the core is filled ({j})");
        }
        assert_eq!(base(8, 4), Some(18), "the overhang keeps its base");
        assert_eq!(base(9, 4), Some(8), "the wisp cut off from the base is not filled");
    }
}
