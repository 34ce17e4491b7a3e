//! Reading glTF 2.0 scenes (`.gltf`, `.glb`): opening a file, walking a
//! scene's nodes with their world transforms, and turning glTF's Y-up
//! space into cumulus's Z-up world. Every reader of glTF in cumulus goes
//! through here: the shot a scene file takes its camera and sun from
//! ([`shot`]) and the terrain mesh (`simulate/terrain.rs`).
//!
//! - **Axes** (docs/conventions.md, Axes and units). glTF is right-handed
//!   with +Y up and the asset's front facing +Z (glTF 2.0 spec, §3.4
//!   "Coordinate System and Units"); cumulus is Z-up. [`z_up`] maps
//!   `(x, y, z)_gltf → (x, −z, y)_world`, a +90° rotation about x, exactly
//!   what Blender's importer does (io_scene_gltf2 `convert_loc`, "glTF Y-Up
//!   space --> Blender Z-up space"), so what was exported from Blender comes
//!   back where it was; [`y_up`] is its inverse, for writing.
//! - **Nodes.** [`walk`] visits the nodes of a scene depth first, a parent
//!   before its children and children in their order, each with its world
//!   transform (its ancestors' local transforms times its own, in glTF
//!   space).
//!
//! The `.glb` that `cumulus run` writes is `export/gltf.rs`'s, which
//! maps axes the other way with [`y_up`].

pub mod shot;

use std::path::Path;

use anyhow::{anyhow, ensure, Context, Result};
use glam::{DMat4, DVec3, Vec3};

/// Lumens per watt in glTF's photometric units (and Blender's importer):
/// a directional light's lux ÷ this is its irradiance.
pub const LUMENS_PER_WATT: f32 = 683.0;

/// How deep a node hierarchy may nest. The spec forbids cycles, but a
/// broken file must not make a walk loop.
const MAX_DEPTH: usize = 256;

/// A vector or point of glTF space (Y-up) in cumulus's world (Z-up).
pub fn z_up(v: DVec3) -> DVec3 {
    DVec3::new(v.x, -v.z, v.y)
}

/// A vector or point of cumulus's world (Z-up) in glTF space (Y-up), in
/// the f32 a `.glb` stores: the inverse of [`z_up`].
pub fn y_up(v: Vec3) -> Vec3 {
    Vec3::new(v.x, v.z, -v.y)
}

/// Opens a `.gltf` or `.glb`; a missing file or a folder is named as such
/// before the parser would say something less clear.
pub fn open(path: &Path) -> Result<::gltf::Gltf> {
    let meta = std::fs::metadata(path).map_err(|e| anyhow!("cannot open: {e}"))?;
    ensure!(!meta.is_dir(), "is a folder, not a file");
    ::gltf::Gltf::open(path).context("cannot read it as glTF")
}

/// The scene a viewer shows: the file's default scene, else its first.
pub fn default_scene(document: &::gltf::Document) -> Option<::gltf::Scene<'_>> {
    document.default_scene().or_else(|| document.scenes().next())
}

/// Calls `visit` with every node of `scene` and its world transform (glTF
/// space), depth first, parents before children; stops at `visit`'s first
/// error.
pub fn walk<'a>(
    scene: ::gltf::Scene<'a>,
    mut visit: impl FnMut(&::gltf::Node<'a>, &DMat4) -> Result<()>,
) -> Result<()> {
    let mut stack: Vec<(::gltf::Node, DMat4, usize)> =
        scene.nodes().map(|n| (n, DMat4::IDENTITY, 0)).collect();
    stack.reverse();
    while let Some((node, parent, depth)) = stack.pop() {
        ensure!(depth < MAX_DEPTH, "its node hierarchy is deeper than {MAX_DEPTH} levels (a cycle?)");
        let local = node.transform().matrix().map(|col| col.map(f64::from));
        let world = parent * DMat4::from_cols_array_2d(&local);
        visit(&node, &world)?;
        for child in node.children().collect::<Vec<_>>().into_iter().rev() {
            stack.push((child, world, depth + 1));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn z_up_is_blenders_rotation_about_x() {
        // glTF's up (+Y) is world +Z, its front (+Z) is world −Y.
        assert_eq!(z_up(DVec3::Y), DVec3::Z);
        assert_eq!(z_up(DVec3::Z), DVec3::NEG_Y);
        assert_eq!(z_up(DVec3::X), DVec3::X);
        // A rotation: lengths and handedness are kept.
        let (a, b) = (DVec3::new(1.0, 2.0, 3.0), DVec3::new(-4.0, 0.5, 2.0));
        assert!((z_up(a).cross(z_up(b)) - z_up(a.cross(b))).length() < 1e-12);
        // Writing and reading back is the identity.
        for v in [Vec3::X, Vec3::Y, Vec3::Z, Vec3::new(0.3, -2.0, 7.5)] {
            assert_eq!(z_up(y_up(v).as_dvec3()).as_vec3(), v);
        }
    }

    #[test]
    fn the_walk_visits_parents_first_with_world_transforms() {
        // Root a (translated by x = 1) with children b (y = 2) and c, b with
        // child d (scaled by 3); root e after a's subtree.
        let text = r#"{"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0, 4]}],
            "nodes": [
                {"name": "a", "translation": [1, 0, 0], "children": [1, 2]},
                {"name": "b", "translation": [0, 2, 0], "children": [3]},
                {"name": "c"},
                {"name": "d", "scale": [3, 3, 3]},
                {"name": "e"}]}"#;
        let g = ::gltf::Gltf::from_slice(text.as_bytes()).unwrap();
        let mut seen = Vec::new();
        walk(default_scene(&g).unwrap(), |node, m| {
            seen.push((node.name().unwrap().to_string(), m.transform_point3(DVec3::ONE)));
            Ok(())
        })
        .unwrap();
        let names: Vec<&str> = seen.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(names, ["a", "b", "d", "c", "e"]);
        assert_eq!(seen[2].1, DVec3::new(4.0, 5.0, 3.0), "d: scaled, then b's and a's translations");
        assert_eq!(seen[4].1, DVec3::ONE);
    }
}
