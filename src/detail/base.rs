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
//!   would; near the cloud's edge the fill stops short of the level, so the
//!   base rounds up into the sides instead of hanging a curtain;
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
/// lie to take the field's (one mixed layer), and the radius over which a
/// filled base rounds up at the cloud's edge: a height (7.5 cells of the
/// default's 40 m lattice), so that the rule means the same air at any cell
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
        let rise = edge_rise(&cloud, nx, ny, g.voxel_size());
        let data = g.data_mut();
        for (c, base) in starts {
            for k in level + rise[c]..base {
                data[c + nx * ny * k] = fill_value;
            }
        }
    }
}

/// Per column (indexed by column, 0 outside `cloud`), how many voxels
/// above the level a filled base stays: within [`FILL_METRES`] of clear air
/// in the top view the base curves up along a quarter circle of that
/// radius, as a cumulus's base rounds into its sides, instead of ending in
/// a vertical wall of filled haze (a curtain, in the side view). The
/// distance is counted in 8-connected steps to the nearest column outside
/// the cloud, the edge column half a voxel from clear air.
fn edge_rise(cloud: &[usize], nx: usize, ny: usize, h: f64) -> Vec<usize> {
    let mut steps = vec![usize::MAX; nx * ny];
    for &c in cloud {
        steps[c] = usize::MAX - 1;
    }
    let edge: Vec<usize> = cloud
        .iter()
        .copied()
        .filter(|&c| {
            neighbours(c, nx, ny).count() < 8 || neighbours(c, nx, ny).any(|d| steps[d] == usize::MAX)
        })
        .collect();
    for &c in &edge {
        steps[c] = 0;
    }
    let mut queue = edge;
    let mut next = 0;
    while next < queue.len() {
        let c = queue[next];
        next += 1;
        for d in neighbours(c, nx, ny) {
            if steps[d] == usize::MAX - 1 {
                steps[d] = steps[c] + 1;
                queue.push(d);
            }
        }
    }
    let r = FILL_METRES;
    steps
        .iter()
        .map(|&n| {
            if n >= usize::MAX - 1 {
                return 0;
            }
            let e = (n as f64 + 0.5) * h;
            if e >= r {
                0
            } else {
                ((r - (r * r - (r - e) * (r - e)).sqrt()) / h).floor() as usize
            }
        })
        .collect()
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

    /// The base of `g`'s column (i, j): its first voxel with cloud.
    fn base_of(g: &ScalarGrid, i: usize, j: usize) -> Option<usize> {
        (0..g.dims()[2]).find(|&k| g.get(i, j, k) * g.voxel_size() as f32 > 0.01)
    }

    /// Steps (8-connected) from column (i, j) of the square patch
    /// `lo..hi` × `lo..hi` to the nearest column outside it.
    fn steps_to_edge(i: usize, j: usize, lo: usize, hi: usize) -> usize {
        [i - lo, hi - 1 - i, j - lo, hi - 1 - j].into_iter().min().unwrap()
    }

    /// A cloud over a 42×42 patch of 30 m columns whose base steps between
    /// layers 4 and 7, one overhanging column starting at 19, with a
    /// fragment hanging down to layer 1 in one column: flattened, every
    /// column at least FILL_METRES from clear air (but the overhanging
    /// flank) starts at one layer, the ones nearer stay at or above it, and
    /// the fragment is gone.
    #[test]
    fn a_ragged_base_becomes_flat_and_fragments_below_evaporate() {
        let (lo, hi) = (1, 43);
        let mut g = ScalarGrid::new([44, 44, 24], 30.0, [0.0; 3]).unwrap();
        let base = |i: usize, j: usize| 4 + (i * 7 + j * 3) % 4;
        for j in lo..hi {
            for i in lo..hi {
                let b = if (i, j) == (30, 30) { 19 } else { base(i, j) };
                for k in b..22 {
                    g.set(i, j, k, 0.05);
                }
            }
        }
        g.set(5, 5, 1, 0.02);
        flatten(&mut g, 2, 0.01);
        let columns = || (lo..hi).flat_map(|j| (lo..hi).map(move |i| (i, j))).filter(|&c| c != (30, 30));
        let inner: Vec<usize> = columns()
            .filter(|&(i, j)| steps_to_edge(i, j, lo, hi) >= 10)
            .map(|(i, j)| base_of(&g, i, j).unwrap())
            .collect();
        let level = inner[0];
        assert!(inner.iter().all(|&b| b == level), "flat: {inner:?}");
        assert!((4..=6).contains(&level), "at the cloud's low percentile: {level}");
        for (i, j) in columns() {
            let b = base_of(&g, i, j).unwrap();
            assert!(b >= level && b <= base(i, j).max(level), "({i}, {j}) starts at {b}");
        }
        assert_eq!(g.get(5, 5, 1), 0.0, "the fragment below evaporated");
        // The flank 13 or more layers up (past FILL_METRES, 10 voxels of
        // 30 m) keeps its base.
        assert_eq!((0..24).find(|&k| g.get(30, 30, k) > 0.0), Some(19));
    }

    /// A cloud whose core reaches layer 4 and whose flank, 8 layers up
    /// (240 m, within FILL_METRES), runs out to clear air: the flank's
    /// filled base follows a quarter circle of radius FILL_METRES up to its
    /// edge, within a voxel, so the side view shows a rounded base, not a
    /// wall of haze down to the level.
    #[test]
    fn a_filled_base_rounds_up_at_the_cloud_edge() {
        let (lo, hi, h) = (1, 45, 30.0);
        let mut g = ScalarGrid::new([46, 46, 24], h, [0.0; 3]).unwrap();
        for j in lo..hi {
            for i in lo..hi {
                for k in if i < 20 { 4 } else { 12 }..22 {
                    g.set(i, j, k, 0.05);
                }
            }
        }
        flatten(&mut g, 2, 0.01);
        let j = 22;
        assert_eq!(base_of(&g, 10, j), Some(4), "the core sets the level");
        let mut last = 4;
        for i in 20..hi {
            let b = base_of(&g, i, j).unwrap();
            let e = (steps_to_edge(i, j, lo, hi) as f64 + 0.5) * h;
            let r = FILL_METRES;
            let circle = if e >= r { 0.0 } else { r - (r * r - (r - e).powi(2)).sqrt() };
            let want = (4.0 + circle / h).min(12.0);
            assert!((b as f64 - want).abs() <= 1.0, "column {i}: base {b}, the quarter circle {want:.1}");
            assert!(b >= last, "the base only rises towards the edge ({i}: {b} after {last})");
            last = b;
        }
        assert!(last >= 4 + 6, "the edge column's base stays well above the level: {last}");
    }

    /// A cloud whose flat core reaches the level, a band of flank columns
    /// starting a little above it beside the core, and beyond an
    /// overhanging flank a wisp a little above the level: the flank next to
    /// the core is filled down to the level (away from the cloud's edge),
    /// the wisp cut off from it keeps its base (filled, it would hang a
    /// pillar under itself).
    #[test]
    fn only_columns_joined_to_the_flat_base_are_filled() {
        let mut g = ScalarGrid::new([40, 40, 24], 30.0, [0.0; 3]).unwrap();
        let mut column = |i: usize, j: usize, from: usize, to: usize| {
            for k in from..to {
                g.set(i, j, k, 0.05);
            }
        };
        for j in 2..38 {
            for i in 2..20 {
                column(i, j, 4, 20);
            }
            for i in 20..34 {
                column(i, j, 8, 20); // beside the core, 4 layers up
            }
        }
        column(34, 20, 18, 21); // an overhang, 14 layers up: past FILL_METRES
        column(35, 20, 8, 12); // a wisp beyond it, 4 layers up
        flatten(&mut g, 2, 0.01);
        let base = |i: usize, j: usize| (0..24).find(|&k| g.get(i, j, k) > 0.0);
        assert_eq!(base(10, 20), Some(4), "the core sets the level");
        for j in 12..28 {
            for i in 20..23 {
                assert_eq!(base(i, j), Some(4), "the flank beside the core is filled ({i}, {j})");
            }
        }
        assert_eq!(base(34, 20), Some(18), "the overhang keeps its base");
        assert_eq!(base(35, 20), Some(8), "the wisp cut off from the base is not filled");
    }
}
