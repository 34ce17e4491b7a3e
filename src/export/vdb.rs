//! A scene's `.vdb` outputs (`[[output.vdb]]`): which grids go into which
//! file, the file names of several clouds and of animation frames, and the
//! file metadata every output carries (`scene`, `creator`, and what the
//! stages recorded of how the grids were made). The bytes are written by
//! the OpenVDB bridge, [`crate::vdb::write`].

use std::path::PathBuf;

use anyhow::{bail, Result};

use super::CloudProducts;
use crate::grid::Meta;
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
    for out in &scene.output.vdb {
        let grids = out.grids.iter().map(|g| products.grids(*g)).collect::<Result<Vec<_>>>()?;
        if frame.is_some() && grids.iter().any(Option::is_none) {
            continue;
        }
        let mut named = Vec::new();
        for (g, grid) in out.grids.iter().zip(grids) {
            match grid {
                Some(grid) => named.extend(grid),
                None => {
                    bail!("output {}: no stage of this run produced grid '{}'", out.path.display(), g.name())
                }
            }
        }
        let mut meta = products.metadata().clone();
        meta.insert("scene".into(), Meta::String(scene.name.clone()));
        meta.insert("creator".into(), Meta::String(format!("cumulus {}", env!("CARGO_PKG_VERSION"))));
        let mut path = scene.resolve(&out.path);
        if let Some(name) = cloud {
            path = suffixed(&path, name);
        }
        if let Some(n) = frame {
            path = suffixed(&path, &format!("{n:04}"));
        }
        crate::vdb::write(&path, &named, &meta, &WriteOptions { half: out.half, ..Default::default() })?;
        written.push(path);
    }
    Ok(written)
}

pub use crate::scene::suffixed;
