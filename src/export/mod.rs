//! Export: every file that writes a scene's products for other tools, one
//! file per format.
//!
//! - [`vdb`]: the scene's `.vdb` outputs (`[[output.vdb]]`): which grids go
//!   into which file, per-cloud and per-frame file names, the file metadata;
//! - [`gltf`]: the scene as glTF (`[output.gltf]`): the preview's camera, the
//!   sun, a node per cloud and the terrain, for DCC tools;
//! - [`raw`] and [`npy`]: dense arrays for tools without OpenVDB (`cumulus
//!   convert`), raw little-endian `f32` with a JSON or TOML sidecar, and
//!   NumPy `.npy`; each holds one grid ([`GridData`](crate::grid::GridData)).
//!   Their readers sit beside their writers, so that a format is one file.
//!
//! [`outputs`] lists what a scene asks export to write and the grids each
//! file needs: the plan decides from it what the export stage needs and
//! whether it runs. [`write()`] is the export stage of `cumulus run`; it reads
//! the stages' products through [`CloudProducts`]. Every file is written to a
//! temporary file renamed at the end ([`crate::output::write_atomically`]),
//! so a failed write leaves no broken file.
//!
//! A new format is a file here, its entry in [`outputs`] and [`write()`], and
//! its table in the scene's `[output]`.

pub mod engine;
pub mod gltf;
pub mod npy;
pub mod raw;
pub mod vdb;

mod dense;

use std::path::{Path, PathBuf};

use anyhow::Result;

use crate::grid::{Metadata, NamedGrid, ScalarGrid};
use crate::scene::{OutputGrid, Scene};
use crate::simulate::terrain::Terrain;

/// What export reads of one cloud's products (the pipeline's stages make them).
pub trait CloudProducts {
    /// The grids an output name stands for (`sh`: every SH grid), or None
    /// when no stage of the run made them.
    fn grids(&self, g: OutputGrid) -> Result<Option<Vec<NamedGrid>>>;
    /// Metadata describing how the grids were made.
    fn metadata(&self) -> &Metadata;
    /// The cloud's density: it places and frames the cloud in the glTF scene.
    fn density(&self) -> Option<&ScalarGrid>;
    /// The terrain the simulation ran on, so that export need not load it again.
    fn terrain(&self) -> Option<&Terrain>;
}

/// A file (one per cloud and frame) that the scene asks export to write.
#[derive(Clone, Debug, PartialEq)]
pub struct Output<'a> {
    /// The scene key of its path, for messages (`output.vdb.0.path`).
    pub key: String,
    /// As the scene gives it (relative to the scene's folder).
    pub path: &'a Path,
    /// The grids the stages must make for it.
    pub grids: Vec<OutputGrid>,
}

/// The scene tables that ask for export outputs, for messages.
pub const TABLES: [&str; 3] = ["[[output.vdb]]", "[[output.nvdb]]", "[output.gltf]"];

/// Every export output of `scene`, in the order [`write()`] writes them.
pub fn outputs(scene: &Scene) -> Vec<Output<'_>> {
    let vdb = scene.output.vdb.iter().enumerate().map(|(n, o)| Output {
        key: format!("output.vdb.{n}.path"),
        path: &o.path,
        grids: o.grids.clone(),
    });
    let nvdb = scene.output.nvdb.iter().enumerate().map(|(n, o)| Output {
        key: format!("output.nvdb.{n}.path"),
        path: &o.path,
        grids: o.grids.clone(),
    });
    // The glTF scene frames the clouds' densities and places each from its grid.
    let gltf = scene.output.gltf.iter().map(|o| Output {
        key: "output.gltf.path".into(),
        path: &o.path,
        grids: vec![OutputGrid::Density],
    });
    vdb.chain(nvdb).chain(gltf).collect()
}

/// The export stage: each cloud's `.vdb` outputs, then the glTF scene.
/// Returns the paths written.
pub fn write<P: CloudProducts>(scene: &Scene, clouds: &[(Option<String>, P)]) -> Result<Vec<PathBuf>> {
    let mut vdbs = Vec::new();
    for (name, products) in clouds {
        vdbs.push(vdb::write(scene, name.as_deref(), products, None)?);
    }
    let gltf = gltf::write_scene(scene, clouds, &vdbs)?;
    Ok(vdbs.into_iter().flatten().chain(gltf).collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::DEFAULT_SCENE;

    fn scene(text: &str) -> Scene {
        Scene::parse(text, ".".into()).unwrap()
    }

    #[test]
    fn every_file_export_writes_is_listed_with_the_grids_it_needs() {
        let s = scene(DEFAULT_SCENE);
        let listed: Vec<_> =
            outputs(&s).into_iter().map(|o| (o.key, o.path.to_path_buf(), o.grids)).collect();
        assert_eq!(
            listed,
            [
                (
                    "output.vdb.0.path".into(),
                    "cumulus_default.vdb".into(),
                    vec![OutputGrid::Density, OutputGrid::Sh, OutputGrid::Velocity]
                ),
                ("output.gltf.path".into(), "cumulus_default.glb".into(), vec![OutputGrid::Density]),
            ]
        );
    }
}
