//! Flat bases: real cumulus have flat bases at the condensation level, flat
//! to within ~100 m. For every column (i, j) that holds cloud, its base is
//! the height of its lowest cloudy cell; the measure is the share of those
//! columns whose base lies within a tolerance of the median base.
//!
//! A cell holds cloud when its optical depth across, σt·h, is above a
//! threshold (default [`DEFAULT_CELL_DEPTH`]): thin enough to catch a
//! cloud's visible edge, thick enough to ignore the faint haze a simulation
//! spreads around it. Heights are those of cell centres
//! (docs/conventions.md, Axes and units).

use serde::Serialize;

use crate::grid::ScalarGrid;

/// The optical depth across a cell above which it holds cloud. At the
/// default scene's 50 m cells and 0.05 /m per g/kg this is 0.004 g/kg of
/// cloud water.
pub const DEFAULT_CELL_DEPTH: f64 = 0.01;

/// The cloud bases of a density grid.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Bases {
    /// A cell holds cloud when σt·h exceeds this.
    pub cell_depth: f64,
    /// Columns of the grid, and those holding cloud.
    pub columns: usize,
    pub cloudy_columns: usize,
    /// The median base (world height of a cell centre): the lower median
    /// of the columns' bases, so it is a layer of the grid.
    pub median_base: f64,
    /// That layer's index in the file's index space.
    pub median_layer: i64,
    /// The lowest and highest base.
    pub lowest_base: f64,
    pub highest_base: f64,
    /// World units either side of the median.
    pub tolerance: f64,
    /// Share of cloudy columns with a base within the tolerance.
    pub share_within: f64,
}

/// The base layer of each column holding cloud (None for clear columns), x fastest.
pub fn column_bases(density: &ScalarGrid, cell_depth: f64) -> Vec<Option<usize>> {
    let [nx, ny, nz] = density.dims();
    let h = density.voxel_size();
    let mut bases = Vec::with_capacity(nx * ny);
    for j in 0..ny {
        for i in 0..nx {
            bases.push((0..nz).find(|&k| density.get(i, j, k) as f64 * h > cell_depth));
        }
    }
    bases
}

/// The bases of `density` (σt); None when no column holds cloud.
/// `first_layer` is the file's index of the grid's layer 0.
pub fn measure(density: &ScalarGrid, first_layer: i64, cell_depth: f64, tolerance: f64) -> Option<Bases> {
    let all = column_bases(density, cell_depth);
    let mut layers: Vec<usize> = all.iter().flatten().copied().collect();
    if layers.is_empty() {
        return None;
    }
    layers.sort_unstable();
    let n = layers.len();
    let median_layer = layers[(n - 1) / 2];
    let (h, z0) = (density.voxel_size(), density.origin()[2]);
    let height = |k: usize| z0 + h * k as f64;
    let median_base = height(median_layer);
    // Distances in whole layers times h, so that ±2 cells of 50 m are within 100 exactly.
    let within = layers.iter().filter(|&&k| k.abs_diff(median_layer) as f64 * h <= tolerance).count();
    Some(Bases {
        cell_depth,
        columns: all.len(),
        cloudy_columns: n,
        median_base,
        median_layer: first_layer + median_layer as i64,
        lowest_base: height(layers[0]),
        highest_base: height(layers[n - 1]),
        tolerance,
        share_within: within as f64 / n as f64,
    })
}
