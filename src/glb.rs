//! The scene as glTF (`.glb`): the preview's camera, the sun and a node per
//! cloud, so a DCC tool sees exactly what the preview saw.
//!
//! - **Axes.** cumulus is Z-up, glTF Y-up: a point (x, y, z) is written as
//!   (x, z, −y), which Blender's importer maps back to (x, y, z).
//! - **Camera.** Orthographic, `xmag`/`ymag` half the view's width and
//!   height (Blender's importer sets ortho_scale = 2·max of the two).
//! - **Sun.** A `KHR_lights_punctual` directional light. glTF gives its
//!   intensity in lux; cumulus's sun irradiance E is radiometric (W/m² in
//!   Blender's terms), so the file holds E·683 lm/W, which Blender's
//!   importer turns back into a sun of strength E in its default `SPEC`
//!   lighting mode (`COMPAT` and `RAW` would read 683·E).
//! - **Clouds.** One node each; its `.vdb` (which carries its own transform)
//!   is named in the node's `extras` as `cumulus_vdb`, relative to the `.glb`.

use std::path::Path;

use anyhow::{Context, Result};
use glam::{Mat3, Quat, Vec3};
use serde_json::{json, Value};

use crate::render::camera::Camera;

/// Lumens per watt in glTF's photometric units (and Blender's importer).
pub const LUMENS_PER_WATT: f32 = 683.0;

fn to_gltf(v: Vec3) -> Vec3 {
    Vec3::new(v.x, v.z, -v.y)
}

/// The rotation (glTF space) that turns a camera's or light's local −Z to
/// `forward` and +Y as near `up` as it allows.
fn orientation(forward: Vec3, up: Vec3) -> [f32; 4] {
    let f = to_gltf(forward).normalize();
    let right = f.cross(to_gltf(up)).normalize();
    let right = if right.is_finite() { right } else { f.any_orthonormal_vector() };
    let up = right.cross(f);
    Quat::from_mat3(&Mat3::from_cols(right, up, -f)).normalize().to_array()
}

/// What the scene file holds.
pub struct SceneGlb<'a> {
    pub camera: &'a Camera,
    /// Towards the sun (world, Z-up).
    pub sun_direction: Vec3,
    /// Linear RGB of the sun, and its irradiance.
    pub sun_color: [f32; 3],
    pub sun_irradiance: f32,
    /// (name, `.vdb` path) per cloud.
    pub clouds: Vec<(String, std::path::PathBuf)>,
}

/// The glTF JSON of a scene.
pub fn document(s: &SceneGlb, base: &Path) -> Value {
    let cam = s.camera;
    let half = [cam.width as f32 * cam.pixel / 2.0, cam.height as f32 * cam.pixel / 2.0];
    // Far enough back that the whole view is in front of the camera.
    let back = (half[0].max(half[1]) * 4.0).max(1.0);
    let position = to_gltf(cam.centre - cam.direction * back);
    let mut nodes = vec![
        json!({
            "name": "cumulus camera",
            "camera": 0,
            "translation": position.to_array(),
            "rotation": orientation(cam.direction, cam.up),
        }),
        json!({
            "name": "cumulus sun",
            "rotation": orientation(-s.sun_direction.normalize(), Vec3::Z),
            "extensions": {"KHR_lights_punctual": {"light": 0}},
        }),
    ];
    for (name, path) in &s.clouds {
        let rel = path.strip_prefix(base).unwrap_or(path);
        nodes.push(json!({"name": name, "extras": {"cumulus_vdb": rel.to_string_lossy()}}));
    }
    json!({
        "asset": {"version": "2.0", "generator": concat!("cumulus ", env!("CARGO_PKG_VERSION"))},
        "extensionsUsed": ["KHR_lights_punctual"],
        "extensions": {"KHR_lights_punctual": {"lights": [{
            "name": "sun",
            "type": "directional",
            "color": s.sun_color,
            "intensity": s.sun_irradiance * LUMENS_PER_WATT,
        }]}},
        "cameras": [{
            "name": "preview",
            "type": "orthographic",
            "orthographic": {"xmag": half[0], "ymag": half[1], "znear": 0.01, "zfar": back * 2.0 + half[0].max(half[1]) * 4.0},
        }],
        "nodes": nodes,
        "scenes": [{"name": "cumulus", "nodes": (0..nodes.len()).collect::<Vec<_>>()}],
        "scene": 0,
    })
}

/// Writes `document` as a binary glTF (JSON chunk only) to `path`, atomically.
pub fn write(path: &Path, s: &SceneGlb) -> Result<()> {
    let base = path.parent().unwrap_or(Path::new(""));
    let mut json = serde_json::to_vec(&document(s, base))?;
    while json.len() % 4 != 0 {
        json.push(b' ');
    }
    let total = 12 + 8 + json.len();
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(b"glTF");
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&(total as u32).to_le_bytes());
    out.extend_from_slice(&(json.len() as u32).to_le_bytes());
    out.extend_from_slice(b"JSON");
    out.extend_from_slice(&json);
    crate::vdb::write_atomically(path, |tmp| std::fs::write(tmp, &out).context("writing glTF"))
        .with_context(|| format!("writing {}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_file_is_valid_gltf_with_the_camera_looking_where_the_preview_looks() {
        let cam =
            Camera::looking(Vec3::new(0.3, 1.0, -0.2), Vec3::Z, Vec3::new(10.0, 20.0, 30.0), 200, 100, 0.5);
        let s = SceneGlb {
            camera: &cam,
            sun_direction: Vec3::new(0.4, -0.3, 0.87),
            sun_color: [1.0, 0.9, 0.8],
            sun_irradiance: 8.0,
            clouds: vec![("a".into(), "/x/a.vdb".into())],
        };
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("scene.glb");
        write(&path, &s).unwrap();
        // The gltf crate (an independent reader) parses it.
        let g = gltf::Gltf::open(&path).unwrap();
        let camera = g.cameras().next().unwrap();
        let gltf::camera::Projection::Orthographic(o) = camera.projection() else { panic!("orthographic") };
        assert!((o.xmag() - 50.0).abs() < 1e-4 && (o.ymag() - 25.0).abs() < 1e-4);
        let node = g.nodes().find(|n| n.camera().is_some()).unwrap();
        let (t, r, _) = node.transform().decomposed();
        let forward = Quat::from_array(r) * Vec3::NEG_Z;
        assert!((forward - to_gltf(cam.direction)).length() < 1e-5, "{forward}");
        let up = Quat::from_array(r) * Vec3::Y;
        assert!((up - to_gltf(cam.up)).length() < 1e-5);
        // The image centre is straight ahead of the camera.
        let to_centre = to_gltf(cam.centre) - Vec3::from_array(t);
        assert!(to_centre.normalize().dot(forward) > 0.99999);
        let sun = g.nodes().find(|n| n.name() == Some("cumulus sun")).unwrap();
        let travel = Quat::from_array(sun.transform().decomposed().1) * Vec3::NEG_Z;
        assert!((travel + to_gltf(s.sun_direction.normalize())).length() < 1e-5);
        let cloud = g.nodes().find(|n| n.name() == Some("a")).unwrap();
        assert_eq!(cloud.extras().as_ref().unwrap().get(), r#"{"cumulus_vdb":"/x/a.vdb"}"#);
    }
}
