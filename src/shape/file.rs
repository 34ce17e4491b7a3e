//! Reading a `.vdb` for the shape measures. Files are untrusted: they go
//! through the crate's reader ([`crate::vdb`]: a worker process, every size
//! bounded), a NaN or infinite voxel is refused with the voxel named, and
//! a missing or wrongly typed grid makes the measures that need it absent.
//!
//! - `density` (σt) is read over its active box plus one cell of its
//!   background (0) on every side, so a silhouette never touches the
//!   picture's edge unless the cloud does.
//! - `velocity` is read over the lattice when the file says where it is
//!   (cumulus's `lattice_size`), so the divergence's one-sided differences
//!   fall on the lattice's walls; otherwise over its active box.
//! - The step's length comes from the file metadata [`STEP_KEY`] (cumulus
//!   writes it), else from `--step-seconds`; without either the divergence
//!   is in 1/s.

use std::path::Path;

use anyhow::{anyhow, bail, Context, Result};

use super::{check_step_seconds, divergence, Inputs, Options, Report, Step};
use crate::grid::{GridData, Meta, Metadata, NamedGrid, ScalarGrid, VectorGrid};
use crate::vdb::{self, GridInfo, Region};

/// The file metadata holding the simulation step's length in seconds.
pub const STEP_KEY: &str = "cml_step_seconds";
/// The metadata naming the lattice's side faces (walls, periodic, open).
pub const BOUNDARIES_KEY: &str = "cml_boundaries";
/// The file metadata holding the lattice's size in cells (index box 0..size).
pub const LATTICE_KEY: &str = "lattice_size";
/// The largest lattice axis a file may claim (the scenes' `MAX_*` bound).
const MAX_LATTICE_AXIS: f64 = (1u64 << 20) as f64;

/// Every shape measure of the `.vdb` at `path`; an error when the file
/// cannot be read, holds a non-finite voxel in a grid measured, records a
/// bad step length, or allows no measure at all.
pub fn measure_file(path: &Path, options: &Options) -> Result<Report> {
    options.check()?;
    let info = vdb::inspect(path, false)?;
    let names = || grid_list(&info.grids);
    let find = |name: &str| info.grids.iter().find(|g| g.name == name);
    let density_info = find(&options.density);
    let velocity_info = find(&options.velocity);
    if density_info.is_none() && velocity_info.is_none() {
        bail!(
            "{} has neither a '{}' nor a '{}' grid to measure (its grids: {})",
            path.display(),
            options.density,
            options.velocity,
            names()
        );
    }
    let missing = |name: &str| format!("no grid '{name}' (the file's grids: {})", names());
    // Measured upright in metres: the file stood in cumulus's frame.
    let frame = options.frame.resolve(&info.metadata).with_context(|| path.display().to_string())?;
    let density = match density_info {
        None => Err(missing(&options.density)),
        Some(g) if !g.is_scalar() => Err(format!("grid '{}' is {}, not a scalar grid", g.name, g.value_type)),
        Some(g) => Ok(frame.to_cumulus(read_checked(path, g, padded_active_box(g))?, true)?),
    };
    let velocity = match velocity_info {
        None => Err(missing(&options.velocity)),
        Some(g) if !g.is_vector() => Err(format!("grid '{}' is {}, not a vector grid", g.name, g.value_type)),
        Some(g) => Ok(frame.to_cumulus(read_checked(path, g, lattice_box(&info.metadata, g))?, false)?),
    };
    let step = match info.metadata.get(STEP_KEY) {
        Some(m) => {
            let seconds = match m {
                Meta::Float(f) => *f,
                Meta::Int(i) => *i as f64,
                other => bail!("{}: metadata {STEP_KEY} is not a number: {other:?}", path.display()),
            };
            check_step_seconds(seconds)
                .map_err(|e| anyhow!("{}: metadata {STEP_KEY} {e}", path.display()))?;
            Some(Step { seconds, source: format!("metadata {STEP_KEY}") })
        }
        None => options.step_seconds.map(|seconds| Step { seconds, source: "--step-seconds".into() }),
    };
    let origin = |g: &Result<NamedGrid, String>| g.as_ref().map_or([0; 3], |g| g.index_origin);
    let inputs = Inputs {
        density: scalar(&density),
        density_origin: origin(&density),
        velocity: vector(&velocity),
        velocity_origin: origin(&velocity),
        step,
        sides: divergence::Sides::from_metadata(match info.metadata.get(BOUNDARIES_KEY) {
            Some(Meta::String(s)) => Some(s.as_str()),
            _ => None,
        }),
    };
    let report = super::measure(path, &inputs, options)?;
    if report.is_empty() {
        let why: Vec<String> = report.absent().iter().map(|(m, r)| format!("{m}: {r}")).collect();
        bail!("{}: no shape measure can be computed ({})", path.display(), why.join("; "));
    }
    Ok(report)
}

/// The first few grid names of a file, for a message ("none" without any).
fn grid_list(grids: &[GridInfo]) -> String {
    const SHOWN: usize = 6;
    let mut list = grids.iter().take(SHOWN).map(|g| g.name.as_str()).collect::<Vec<_>>().join(", ");
    match grids.len() {
        0 => "none".into(),
        n if n > SHOWN => {
            list.push_str(&format!(", … {n} in all"));
            list
        }
        _ => list,
    }
}

/// Reads grid `g` of `path` over `region` and refuses a NaN or infinite voxel.
fn read_checked(path: &Path, g: &GridInfo, region: Region) -> Result<NamedGrid> {
    let grid = vdb::read_grid(path, &g.name, region)?;
    grid.check_finite().with_context(|| format!("{}: the shape measures refuse it", path.display()))?;
    Ok(grid)
}

/// The grid's active box grown by one cell on every side (its background
/// around it); the whole grid's own box when nothing is active.
fn padded_active_box(g: &GridInfo) -> Region {
    match g.bbox {
        Some((lo, hi)) => Region::Bounds(lo.map(|v| v.saturating_sub(1)), hi.map(|v| v.saturating_add(1))),
        None => Region::Active,
    }
}

/// The lattice's box 0..lattice_size when the file metadata gives a
/// plausible one (whole numbers from 1 to 2^20 per axis) that holds the
/// grid's active box; else (and for an empty grid) the active box.
fn lattice_box(meta: &Metadata, g: &GridInfo) -> Region {
    let Some(Meta::Vec3(n)) = meta.get(LATTICE_KEY) else { return Region::Active };
    if !n.iter().all(|&v| v.fract() == 0.0 && (1.0..=MAX_LATTICE_AXIS).contains(&v)) {
        return Region::Active;
    }
    let hi = n.map(|v| v as i32 - 1);
    match g.bbox {
        Some((a, b)) if (0..3).all(|i| a[i] >= 0 && b[i] <= hi[i]) => Region::Bounds([0; 3], hi),
        _ => Region::Active,
    }
}

fn scalar(g: &Result<NamedGrid, String>) -> Result<&ScalarGrid, String> {
    match g {
        Ok(NamedGrid { data: GridData::Scalar(s), .. }) => Ok(s),
        Ok(g) => Err(format!("the reader returned grid '{}' as a vector grid", g.name)),
        Err(e) => Err(e.clone()),
    }
}

fn vector(g: &Result<NamedGrid, String>) -> Result<&VectorGrid, String> {
    match g {
        Ok(NamedGrid { data: GridData::Vector(v), .. }) => Ok(v),
        Ok(g) => Err(format!("the reader returned grid '{}' as a scalar grid", g.name)),
        Err(e) => Err(e.clone()),
    }
}
