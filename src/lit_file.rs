//! The density a command lights, read and checked once: `cumulus run` with
//! an `[input]`, `cumulus light`, `cumulus render` of an unlit file and a
//! sequence's lit frames all go through [`read_density`] or [`density_of`],
//! so a file is refused the same way, with its name, grid and voxel,
//! whichever command reads it. What lighting makes is written by
//! [`crate::export::vdb::write_in_frame`] from [`grids`].

use std::path::Path;

use anyhow::{bail, Context, Result};

use crate::grid::frame::Frame;
use crate::grid::{GridData, NamedGrid, ScalarGrid};
use crate::light::{lit_grid, IncidentLight};
use crate::vdb::{self, FileInfo, GridInfo, Region};

/// Grid `grid` of the listing `info` of `path`, if it holds scalar values;
/// else an error that lists the file's grids or names the type it holds.
pub fn find<'a>(path: &Path, info: &'a FileInfo, grid: &str) -> Result<&'a GridInfo> {
    let Some(found) = info.grids.iter().find(|g| g.name == grid) else {
        let names: Vec<&str> = info.grids.iter().map(|g| g.name.as_str()).collect();
        bail!("{}: no grid named '{grid}' (it has: {})", path.display(), names.join(", "));
    };
    if !found.is_scalar() {
        bail!(
            "{}: grid '{grid}' holds {} values; lighting needs a scalar density",
            path.display(),
            found.value_type
        );
    }
    Ok(found)
}

/// The grid as a density to light: scalar, finite and non-negative at every
/// voxel (the error names the file, the grid and the first bad voxel).
pub fn density_of(path: &Path, grid: NamedGrid) -> Result<ScalarGrid> {
    let GridData::Scalar(density) = grid.data else {
        bail!("{}: grid '{}' is not a scalar grid", path.display(), grid.name);
    };
    if let Some(n) = density.data().iter().position(|v| !(v.is_finite() && *v >= 0.0)) {
        let [i, j, k] = density.coords(n);
        bail!(
            "{}: grid '{}' is negative or not finite at voxel ({i}, {j}, {k}): {}",
            path.display(),
            grid.name,
            density.data()[n]
        );
    }
    Ok(density)
}

/// Grid `grid` of `path` (listed in `info`) over its active voxels, stood
/// in cumulus's frame from `frame` and checked by [`density_of`].
pub fn read_density(path: &Path, info: &FileInfo, grid: &str, frame: &Frame) -> Result<ScalarGrid> {
    find(path, info, grid)?;
    let read = vdb::read_grid(path, grid, Region::Active)?;
    let upright =
        frame.to_cumulus(read, true).with_context(|| format!("{}: grid '{grid}'", path.display()))?;
    density_of(path, upright)
}

/// A lit file's own grids: the density (named `density`) and every SH grid.
pub fn grids(density: &ScalarGrid, lit: &IncidentLight) -> Result<Vec<NamedGrid>> {
    let mut grids = vec![NamedGrid::fog(lit_grid::DENSITY, density.clone())];
    grids.extend(lit.grids(density)?);
    Ok(grids)
}
