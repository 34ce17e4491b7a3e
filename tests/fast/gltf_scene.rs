//! A glTF scene given to cumulus (`[gltf]`): the scene `.glb` cumulus
//! writes, read back, reproduces the same preview; bad files and
//! contradictions are clear errors. (A shot made in Blender is in
//! `tests/slow/blender.rs`.)

use crate::common;

use common::{assert_clean_failure, cumulus, stderr};
use cumulus::render::picture;

/// The default scene on a small lattice, previewed to EXR, viewed
/// obliquely so that the camera's pose matters.
fn small_scene() -> String {
    common::small_default_scene([24, 24, 12], 250.0, 20, 1, [48, 24])
        .replace("path = \"cumulus_default.png\"", "path = \"preview.exr\"")
        .replace("direction = [0.0, 1.0, 0.0]", "direction = [0.3, 1.0, -0.2]")
}

#[test]
fn the_scene_glb_given_back_to_cumulus_reproduces_the_preview() {
    let dir = tempfile::tempdir().unwrap();
    let first = dir.path().join("first.toml");
    std::fs::write(&first, small_scene()).unwrap();
    let o = cumulus(&["run", first.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let before = picture::read_exr(&dir.path().join("preview.exr")).unwrap();
    std::fs::rename(dir.path().join("cumulus_default.glb"), dir.path().join("shot.glb")).unwrap();

    // The same scene with the camera and sun taken from the .glb, after
    // [camera] and [sun] are set to something else: the glTF must win.
    let second = dir.path().join("second.toml");
    let text = small_scene()
        .replace("direction = [0.3, 1.0, -0.2]", "direction = [1.0, 0.0, 0.0]")
        .replace("direction = [0.4, -0.3, 0.87]", "direction = [0.0, 0.0, 1.0]")
        .replace("intensity = 8.0", "intensity = 1.0")
        + "\n[gltf]\npath = \"shot.glb\"\n";
    std::fs::write(&second, text).unwrap();
    let s = cumulus::scene::Scene::load(&second).unwrap();
    use cumulus::scene::GltfPart;
    // cumulus's glb has no mesh without a terrain: only camera and sun.
    assert_eq!(s.gltf.as_ref().unwrap().take, Some(vec![GltfPart::Camera, GltfPart::Sun]));
    assert!((s.sun.intensity - 8.0).abs() < 1e-5, "sun irradiance {}", s.sun.intensity);
    let d = glam::DVec3::from_array(s.camera.direction);
    assert!((d - glam::DVec3::new(0.3, 1.0, -0.2).normalize()).length() < 1e-6, "view direction {d}");
    let o = cumulus(&["run", second.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let after = picture::read_exr(&dir.path().join("preview.exr")).unwrap();
    assert_eq!((after.width, after.height), (before.width, before.height));
    let peak = before.rgb.iter().flatten().fold(0.0f32, |a, &b| a.max(b));
    let worst = before
        .rgb
        .iter()
        .flatten()
        .zip(after.rgb.iter().flatten())
        .fold(0.0f32, |a, (x, y)| a.max((x - y).abs()));
    println!("largest pixel difference {worst:.2e} of peak {peak:.3}");
    assert!(worst < 1e-3 * peak, "the preview changed by {worst} (peak {peak})");
}

/// A glTF with a scene, one node and nothing else: no camera, light or mesh.
const EMPTY_GLTF: &str =
    r#"{"asset": {"version": "2.0"}, "scenes": [{"nodes": [0]}], "scene": 0, "nodes": [{"name": "empty"}]}"#;

#[test]
fn bad_gltf_scenes_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("empty.gltf"), EMPTY_GLTF).unwrap();
    std::fs::write(dir.path().join("notes.glb"), "not a glTF").unwrap();
    // One triangle, its three vertices in an external buffer.
    let tri: Vec<u8> =
        [0.0f32, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0].iter().flat_map(|v| v.to_le_bytes()).collect();
    std::fs::write(dir.path().join("tri.bin"), tri).unwrap();
    let triangle = r#"{"asset": {"version": "2.0"}, "scenes": [{"nodes": [0]}], "scene": 0,
        "nodes": [{"mesh": 0}], "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}],
        "accessors": [{"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3", "min": [0, 0, 0], "max": [1, 0, 1]}],
        "bufferViews": [{"buffer": 0, "byteLength": 36}], "buffers": [{"uri": "tri.bin", "byteLength": 36}]}"#;
    std::fs::write(dir.path().join("tri.gltf"), triangle).unwrap();
    let perspective_behind = r#"{"asset": {"version": "2.0"}, "scenes": [{"nodes": [0]}], "scene": 0,
        "cameras": [{"type": "perspective", "perspective": {"yfov": 0.7, "znear": 0.1}}],
        "nodes": [{"name": "behind", "camera": 0, "translation": [0, 0, -90000]}]}"#;
    std::fs::write(dir.path().join("behind.gltf"), perspective_behind).unwrap();
    let case = |name: &str, extra: &str, expect: &[&str]| {
        let path = dir.path().join(format!("{name}.toml"));
        std::fs::write(&path, small_scene() + extra).unwrap();
        let o = cumulus(&["run", path.to_str().unwrap()]);
        assert_clean_failure(&o, expect);
        assert!(!dir.path().join("cumulus_default.vdb").exists(), "{name}: an output was written");
    };
    case("missing", "\n[gltf]\npath = \"nowhere.glb\"\n", &["nowhere.glb", "cannot open"]);
    case("text", "\n[gltf]\npath = \"notes.glb\"\n", &["notes.glb", "cannot read it as glTF"]);
    case("no camera", "\n[gltf]\npath = \"empty.gltf\"\ntake = [\"camera\"]\n", &["empty.gltf", "no camera"]);
    case(
        "no sun",
        "\n[gltf]\npath = \"empty.gltf\"\ntake = [\"sun\"]\n",
        &["empty.gltf", "no directional light"],
    );
    case("bad part", "\n[gltf]\npath = \"empty.gltf\"\ntake = [\"moon\"]\n", &["moon"]);
    // A perspective camera at y = +90 km looking along +y (glTF −z), away
    // from the lattice.
    case(
        "behind",
        "\n[gltf]\npath = \"behind.gltf\"\n",
        &["behind.gltf", "\"behind\"", "looks away from the clouds"],
    );
    case("no mesh", "\n[gltf]\npath = \"empty.gltf\"\ntake = [\"terrain\"]\n", &["empty.gltf", "no mesh"]);
    // The terrain twice: a [terrain] section and a file whose mesh is taken.
    case(
        "twice",
        "\n[terrain]\npath = \"tri.gltf\"\n\n[gltf]\npath = \"tri.gltf\"\n",
        &["tri.gltf", "the terrain is given twice"],
    );
}
