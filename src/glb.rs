//! Reading glTF scenes: the camera and sun of any glTF file (a shot
//! exported from Blender, or the scene `.glb` cumulus writes, see
//! `export/gltf.rs`) for a scene's `[gltf]`.
//!
//! cumulus is Z-up, glTF Y-up: a glTF point (x, y, z) is the cumulus point
//! (x, −z, y). A sun's intensity in lux is read as the radiometric
//! irradiance lux ÷ [`LUMENS_PER_WATT`], as Blender's importer reads it in
//! its default `SPEC` lighting mode.

use std::path::Path;

use anyhow::{anyhow, ensure, Context, Result};
use glam::{DMat4, DVec3};

/// Lumens per watt in glTF's photometric units (and Blender's importer).
pub const LUMENS_PER_WATT: f32 = 683.0;

/// A camera found in a glTF file, in cumulus's world (Z-up).
#[derive(Clone, Debug, PartialEq)]
pub struct FoundCamera {
    pub name: String,
    pub position: DVec3,
    /// Unit view direction and image up.
    pub forward: DVec3,
    pub up: DVec3,
    pub projection: Projection,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Projection {
    /// Half the view's width and height.
    Orthographic { xmag: f64, ymag: f64 },
    /// Vertical field of view (radians) and width/height, if the file says.
    Perspective { yfov: f64, aspect: Option<f64> },
}

/// A directional light found in a glTF file.
#[derive(Clone, Debug, PartialEq)]
pub struct FoundSun {
    pub name: String,
    /// Unit direction towards the sun (world, Z-up).
    pub towards: DVec3,
    pub color: [f64; 3],
    /// The file's lux ÷ 683 (the inverse of what cumulus's glTF writer and Blender's
    /// exporter in its default mode do).
    pub irradiance: f64,
}

/// What a glTF scene offers cumulus: the first camera and the first
/// directional light met walking its default scene's nodes depth first,
/// and how many of its nodes carry a mesh.
#[derive(Clone, Debug, PartialEq)]
pub struct FoundScene {
    pub camera: Option<FoundCamera>,
    pub sun: Option<FoundSun>,
    pub meshes: usize,
}

/// Reads the camera, sun and mesh count of a `.gltf` or `.glb`.
pub fn read(path: &Path) -> Result<FoundScene> {
    read_scene(path).with_context(|| format!("glTF scene {}", path.display()))
}

fn read_scene(path: &Path) -> Result<FoundScene> {
    let meta = std::fs::metadata(path).map_err(|e| anyhow!("cannot open: {e}"))?;
    ensure!(!meta.is_dir(), "is a folder, not a file");
    let g = gltf::Gltf::open(path).context("cannot read it as glTF")?;
    let scene = g.default_scene().or_else(|| g.scenes().next()).ok_or_else(|| anyhow!("has no scene"))?;
    let mut found = FoundScene { camera: None, sun: None, meshes: 0 };
    let mut stack: Vec<(gltf::Node, DMat4, usize)> = scene.nodes().map(|n| (n, DMat4::IDENTITY, 0)).collect();
    stack.reverse();
    while let Some((node, parent, depth)) = stack.pop() {
        ensure!(depth < 256, "its node hierarchy is deeper than 256 levels (a cycle?)");
        let local = node.transform().matrix().map(|col| col.map(f64::from));
        let m = parent * DMat4::from_cols_array_2d(&local);
        let name = || node.name().map_or_else(|| format!("node {}", node.index()), str::to_string);
        // Directions in glTF space, then to cumulus's Z-up world.
        let axis = |v: DVec3| from_gltf(m.transform_vector3(v)).normalize();
        let position = from_gltf(m.transform_point3(DVec3::ZERO));
        found.meshes += node.mesh().is_some() as usize;
        if let (None, Some(c)) = (&found.camera, node.camera()) {
            let projection = match c.projection() {
                gltf::camera::Projection::Orthographic(o) => {
                    Projection::Orthographic { xmag: o.xmag() as f64, ymag: o.ymag() as f64 }
                }
                gltf::camera::Projection::Perspective(p) => {
                    Projection::Perspective { yfov: p.yfov() as f64, aspect: p.aspect_ratio().map(f64::from) }
                }
            };
            let (forward, up) = (axis(DVec3::NEG_Z), axis(DVec3::Y));
            ensure!(
                forward.is_finite() && up.is_finite() && position.is_finite(),
                "camera {:?}: its node's transform is degenerate or not finite",
                name()
            );
            found.camera = Some(FoundCamera { name: name(), position, forward, up, projection });
        }
        if let (None, Some(light)) = (&found.sun, node.light()) {
            if let gltf::khr_lights_punctual::Kind::Directional = light.kind() {
                let towards = -axis(DVec3::NEG_Z);
                let irradiance = light.intensity() as f64 / LUMENS_PER_WATT as f64;
                let color = light.color().map(f64::from);
                ensure!(
                    towards.is_finite()
                        && irradiance.is_finite()
                        && irradiance >= 0.0
                        && color.iter().all(|c| c.is_finite() && *c >= 0.0),
                    "light {:?}: direction, colour or intensity is not a finite non-negative value",
                    name()
                );
                found.sun = Some(FoundSun { name: name(), towards, color, irradiance });
            }
        }
        for child in node.children().collect::<Vec<_>>().into_iter().rev() {
            stack.push((child, m, depth + 1));
        }
    }
    Ok(found)
}

fn from_gltf(v: DVec3) -> DVec3 {
    DVec3::new(v.x, -v.z, v.y)
}
