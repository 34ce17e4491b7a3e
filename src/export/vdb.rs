//! A scene's `.vdb` and NanoVDB outputs (`[[output.vdb]]`,
//! `[[output.nvdb]]`), each in the axes and units it asks for: which grids go into which
//! file, the file names of several clouds and of animation frames, and the
//! file metadata every output carries (`scene`, `creator`, and what the
//! stages recorded of how the grids were made). The bytes are written by
//! the OpenVDB bridge, [`crate::vdb::write`].

use std::path::{Path, PathBuf};

use anyhow::{bail, Result};

use super::CloudProducts;
use crate::grid::frame::Frame;
use crate::grid::{GridData, Meta, Metadata, NamedGrid, NanoValues};
use crate::light::lit_grid;
use crate::scene::Scene;
use crate::vdb::WriteOptions;

/// Writes the scene's `.vdb` outputs for one cloud (`cloud.vdb` →
/// `cloud_<name>.vdb` when the scene has several); with `frame`, as numbered
/// files (`cloud_0001.vdb`, a sequence Blender imports as one) and only those
/// outputs whose grids exist at that point. Returns the paths written, in
/// the scene's order.
pub fn write(
    scene: &Scene,
    cloud: Option<&str>,
    products: &impl CloudProducts,
    frame: Option<usize>,
) -> Result<Vec<PathBuf>> {
    let mut written = Vec::new();
    let files = scene.output.vdb.iter().map(|o| (&o.path, &o.grids[..], o.frame(), Some(o)));
    let nano = scene.output.nvdb.iter().map(|o| (&o.path, &o.grids[..], o.frame(), None));
    for (n, (path, wanted, axes, vdb_out)) in files.chain(nano).enumerate() {
        let grids = wanted.iter().map(|g| products.grids(*g)).collect::<Result<Vec<_>>>()?;
        if frame.is_some() && grids.iter().any(Option::is_none) {
            continue;
        }
        let mut named = Vec::new();
        for (g, grid) in wanted.iter().zip(grids) {
            match grid {
                Some(grid) => named.extend(grid),
                None => bail!("output {}: no stage of this run produced grid '{}'", path.display(), g.name()),
            }
        }
        let mut meta = products.metadata().clone();
        meta.insert("scene".into(), Meta::String(scene.name.clone()));
        meta.insert("creator".into(), Meta::String(format!("cumulus {}", env!("CARGO_PKG_VERSION"))));
        let mut path = scene.resolve(path);
        if let Some(name) = cloud {
            path = suffixed(&path, name);
        }
        if let Some(n) = frame {
            path = suffixed(&path, &format!("{n:04}"));
        }
        match vdb_out {
            Some(out) => write_in_frame(&path, named, meta, &out.frame(), out.half)?,
            None => {
                let named = axes.all_from_cumulus(named, lit_grid::DENSITY)?;
                let out = &scene.output.nvdb[n - scene.output.vdb.len()];
                if let Some(name) = out.grid_values.keys().find(|k| !named.iter().any(|g| g.name == **k)) {
                    bail!("output.nvdb grid_values: no grid '{name}' goes into {}", path.display());
                }
                let values: Vec<NanoValues> = named
                    .iter()
                    .map(|g| match (&g.data, out.grid_values.get(&g.name)) {
                        (_, Some(v)) => *v,
                        (GridData::Scalar(_), None) => out.values,
                        (GridData::Vector(_), None) => NanoValues::Float,
                    })
                    .collect();
                crate::vdb::write_nanovdb(&path, &named, &values, &WriteOptions::default())?
            }
        }
        written.push(path);
    }
    Ok(written)
}

/// Writes `grids` (in cumulus's axes and units) with `meta` to `path`
/// turned and scaled to `frame` (recorded in the metadata), in half floats
/// if `half`. The one writer of lit and simulated `.vdb` files: a scene's
/// outputs, a sequence's frames lit one at a time (`units`) and `cumulus
/// light`'s file.
pub fn write_in_frame(
    path: &Path,
    grids: Vec<NamedGrid>,
    mut meta: Metadata,
    frame: &Frame,
    half: bool,
) -> Result<()> {
    let grids = frame.all_from_cumulus(grids, lit_grid::DENSITY)?;
    frame.record(&mut meta);
    crate::vdb::write(path, &grids, &meta, &WriteOptions { half, ..Default::default() })
}

pub use crate::scene::suffixed;
