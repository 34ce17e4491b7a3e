//! `cumulus light IN.vdb OUT.vdb`: lights the density grid of any `.vdb`
//! and writes it again with its SH grids.

use std::path::Path;

use anyhow::{bail, Context, Result};

use super::{light, lit_grid, LightReport, Settings};
use crate::vdb::{self, Region, WriteOptions};

/// Reads grid `grid` of `input` as σt, lights it and writes `output`: the
/// input's density (renamed `density`), every SH grid and the metadata of
/// both the input file and the lighting.
pub fn light_file(input: &Path, output: &Path, grid: &str, settings: &Settings) -> Result<LightReport> {
    if input == output || (output.exists() && same_file(input, output)) {
        bail!("{}: the output would replace the input; write to another file", output.display());
    }
    let header = vdb::inspect(input, false)?;
    let Some(found) = header.grids.iter().find(|g| g.name == grid) else {
        let names: Vec<&str> = header.grids.iter().map(|g| g.name.as_str()).collect();
        bail!("{}: no grid named '{grid}' (it has: {})", input.display(), names.join(", "));
    };
    if found.value_type != "float" && found.value_type != "double" {
        bail!(
            "{}: grid '{grid}' holds {} values; lighting needs a scalar density",
            input.display(),
            found.value_type
        );
    }
    let density = vdb::read_scalar(input, grid, Region::Active)?;
    let lit = light(&density, settings).with_context(|| format!("{}: grid '{grid}'", input.display()))?;
    let mut grids = vec![crate::grid::NamedGrid::fog(lit_grid::DENSITY, density.clone())];
    grids.extend(lit_grid::LitGrids::from_lighting(&density, &lit)?.into_grids());
    let mut metadata = header.metadata.clone();
    metadata.retain(|k, _| !vdb::is_reserved_key(k));
    metadata.extend(lit_grid::metadata(&lit));
    vdb::write(output, &grids, &metadata, &WriteOptions::default())?;
    Ok(lit.report)
}

fn same_file(a: &Path, b: &Path) -> bool {
    match (a.canonicalize(), b.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    }
}
