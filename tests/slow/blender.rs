//! `blender/cumulus_blender.py` in real Blender, headless: what it imports,
//! the medium Cycles renders from it, and its errors.

use crate::common;

use std::path::Path;
use std::process::{Command, Output};

use common::stderr;
use cumulus::grid::{Meta, Metadata, NamedGrid, ScalarGrid};
use cumulus::render::picture;
use cumulus::vdb::{self, WriteOptions};

const SCRIPT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/blender/cumulus_blender.py");

fn blender(args: &[&str]) -> Output {
    Command::new("blender")
        .args(["-b", "--factory-startup", "--python", SCRIPT, "--"])
        .args(args)
        .output()
        .expect("blender must be installed (apt-get install blender)")
}

/// Runs the script with `--report` and returns what it reports.
fn blender_report(dir: &Path, args: &[&str]) -> serde_json::Value {
    let report = dir.join("report.json");
    let o = blender(&[args, &["--report", report.to_str().unwrap()]].concat());
    assert!(o.status.success(), "{}", stderr(&o));
    serde_json::from_slice(&std::fs::read(&report).unwrap()).unwrap()
}

/// Renders `input` with `options` to a 16×16 EXR at `out` and reads it back.
fn render16(input: &Path, options: &[&str], out: &Path, samples: &str) -> picture::Frame {
    let render = ["--render", out.to_str().unwrap(), "--size", "16x16", "--samples", samples];
    let o = blender(&[&[input.to_str().unwrap()], options, &render].concat());
    assert!(o.status.success(), "{}", stderr(&o));
    picture::read_exr(out).unwrap()
}

fn write(path: &Path, grids: Vec<NamedGrid>, meta: Metadata) {
    vdb::write(path, &grids, &meta, &WriteOptions::default()).unwrap();
}

fn medium_meta(albedo: f64, g: f64) -> Metadata {
    let mut m = Metadata::new();
    m.insert("albedo".into(), Meta::Float(albedo));
    m.insert("phase_g".into(), Meta::Float(g));
    m
}

#[test]
fn import_places_the_grids_and_reproduces_the_medium() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("cloud.vdb");
    let density = ScalarGrid::from_vec([4, 5, 6], 0.5, [1.0, -2.0, 3.0], vec![0.3; 120]).unwrap();
    let sh = ScalarGrid::from_vec([4, 5, 6], 0.5, [1.0, -2.0, 3.0], vec![0.1; 120]).unwrap();
    write(
        &path,
        vec![NamedGrid::fog("density", density), NamedGrid::fog("sh_0", sh)],
        medium_meta(0.85, 0.6),
    );
    let r = blender_report(dir.path(), &[path.to_str().unwrap()]);
    assert_eq!(r["grids"], serde_json::json!(["density", "sh_0"]));
    for (a, h) in r["voxel_size"].as_array().unwrap().iter().zip([0.5; 3]) {
        assert!((a.as_f64().unwrap() - h).abs() < 1e-6, "voxel size {a}");
    }
    // Index (0,0,0) sits at the file's origin, and the object is moved back
    // by Cycles' half voxel.
    let m = &r["index_to_object"];
    for (row, o) in [1.0, -2.0, 3.0].iter().enumerate() {
        assert!((m[row][3].as_f64().unwrap() - o).abs() < 1e-6, "translation row {row}: {m}");
        assert!((r["location"][row].as_f64().unwrap() + 0.25).abs() < 1e-6);
    }
    let mat = &r["material"];
    assert!((mat["color"][0].as_f64().unwrap() - 0.85).abs() < 1e-6);
    assert!((mat["anisotropy"].as_f64().unwrap() - 0.6).abs() < 1e-6);
    assert_eq!(mat["density"], 1.0);
    assert_eq!(mat["density_attribute"], "density");
    assert!(r["cycles"]["volume_bounces"].as_i64().unwrap() > 0);
    assert_eq!(r["cycles"]["view_transform"], "Standard");
}

#[test]
fn cycles_transmittance_through_a_slab_is_exp_of_minus_tau() {
    // A pure absorber (albedo 0): σt = 0.25 over 16 voxels of 0.25 along z,
    // τ = 1 through the middle, seen against a white world.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("slab.vdb");
    let n = [12, 12, 16];
    let slab = ScalarGrid::from_vec(n, 0.25, [0.0; 3], vec![0.25; 12 * 12 * 16]).unwrap();
    write(&path, vec![NamedGrid::fog("density", slab)], medium_meta(0.0, 0.0));
    let out = dir.path().join("slab.exr");
    let frame = render16(&path, &["--view", "0,0,-1", "--background", "1,1,1", "--bounces", "0"], &out, "16");
    let centre = frame.rgb[8 + 16 * 8];
    let want = (-1.0f32).exp();
    println!("Cycles through τ = 1: {centre:?}, exp(−1) = {want:.4}");
    for c in centre {
        assert!((c - want).abs() < 0.01, "{c} vs {want}");
    }
}

#[test]
fn a_numbered_sequence_imports_as_an_animation() {
    let dir = tempfile::tempdir().unwrap();
    for i in 1..=3 {
        let d = ScalarGrid::from_vec([3, 3, 3], 1.0, [0.0; 3], vec![0.1 * i as f32; 27]).unwrap();
        write(
            &dir.path().join(format!("cloud_{i:04}.vdb")),
            vec![NamedGrid::fog("density", d)],
            medium_meta(0.9, 0.5),
        );
    }
    let first = dir.path().join("cloud_0001.vdb");
    let r = blender_report(dir.path(), &[first.to_str().unwrap(), "--sequence"]);
    assert_eq!(r["is_sequence"], true);
    assert_eq!(r["frame_duration"], 3);
    assert_eq!(r["files"].as_array().unwrap().len(), 3);
}

#[test]
fn bad_inputs_fail_with_a_message_and_a_non_zero_exit() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n).to_str().unwrap().to_string();
    let check = |o: Output, expect: &[&str]| {
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(1), "exit code; stderr:\n{err}");
        for e in expect {
            assert!(err.contains(e), "message lacks {e:?}:\n{err}");
        }
    };
    check(blender(&[&p("missing.vdb")]), &["missing.vdb", "no such file"]);
    let t = ScalarGrid::from_vec([2, 2, 2], 1.0, [0.0; 3], vec![1.0; 8]).unwrap();
    write(&dir.path().join("temp.vdb"), vec![NamedGrid::fog("temperature", t)], Metadata::new());
    check(blender(&[&p("temp.vdb")]), &["temp.vdb", "no grid named 'density'", "temperature"]);
    let v = cumulus::grid::VectorGrid::from_vec([2, 2, 2], 1.0, [0.0; 3], vec![[1.0, 0.0, 0.0]; 8]).unwrap();
    write(&dir.path().join("vec.vdb"), vec![NamedGrid::vector("velocity", v)], Metadata::new());
    check(blender(&[&p("vec.vdb")]), &["vec.vdb", "no grid named 'density'", "velocity"]);
    std::fs::write(dir.path().join("text.vdb"), "not a vdb").unwrap();
    check(blender(&[&p("text.vdb")]), &["text.vdb"]);
    for i in [1, 2, 4] {
        let d = ScalarGrid::from_vec([2, 2, 2], 1.0, [0.0; 3], vec![0.1; 8]).unwrap();
        write(
            &dir.path().join(format!("gap_{i:04}.vdb")),
            vec![NamedGrid::fog("density", d)],
            Metadata::new(),
        );
    }
    check(blender(&[&p("gap_0001.vdb"), "--sequence"]), &["gap", "after frame 2"]);
    // The output's name says its format: a PNG name is refused, not written as EXR.
    check(blender(&[&p("gap_0001.vdb"), "--render", &p("quick.png")]), &["--render", "quick.png", ".exr"]);
    assert!(!dir.path().join("quick.png").exists() && !dir.path().join("quick.exr").exists());
}

#[test]
fn the_baked_material_emits_cumulus_light_towards_the_camera() {
    // A homogeneous slab with constant 2-band light of one coloured
    // component; seen obliquely, L = albedo·J·(1 − e^{−σt·ℓ}) per channel,
    // J = Σ g^l·c_k·Y_k(view) in cumulus's own basis (so this also checks
    // the script's SH basis against `light::sh::eval`).
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("lit.vdb");
    let (n, h, sigma) = ([12, 12, 16], 0.25, 0.25f32);
    let cells = 12 * 12 * 16;
    let coeffs = [0.5f32, 0.1, -0.2, 0.3];
    let mut grids =
        vec![NamedGrid::fog("density", ScalarGrid::from_vec(n, h, [0.0; 3], vec![sigma; cells]).unwrap())];
    for (k, c) in coeffs.iter().enumerate() {
        grids.push(NamedGrid::fog(
            &format!("sh_{k}"),
            ScalarGrid::from_vec(n, h, [0.0; 3], vec![*c; cells]).unwrap(),
        ));
    }
    let (albedo, g, color) = (0.7f32, 0.6f32, [1.0f32, 0.5, 0.25]);
    let mut meta = medium_meta(albedo as f64, g as f64);
    meta.insert("sh_bands".into(), Meta::Int(2));
    meta.insert("sh_components".into(), Meta::String("sun".into()));
    meta.insert("sun_color".into(), Meta::Vec3(color.map(f64::from)));
    write(&path, grids, meta);
    let view = glam::Vec3::new(0.3, -0.2, -1.0).normalize();
    let out = dir.path().join("baked.exr");
    let view_arg = format!("{},{},{}", view.x, view.y, view.z);
    let frame = render16(&path, &["--material", "baked", "--view", &view_arg, "--bounces", "0"], &out, "16");
    let mut y = [0.0f32; 4];
    cumulus::light::sh::eval(2, view, &mut y);
    let j: f32 =
        coeffs.iter().zip(&y).enumerate().map(|(k, (c, y))| c * y * if k == 0 { 1.0 } else { g }).sum();
    // Through the slab's middle the ray leaves by its top and bottom. Both
    // Cycles and cumulus interpolate the grids linearly towards zero over
    // the half voxel beyond the outer voxel centres, so the emission
    // (σt·sh, a product of two ramps) is integrated numerically along z.
    let ramp = |z: f64| ((z + h) / h).clamp(0.0, 1.0).min(((3.75 + h) - z) / h).clamp(0.0, 1.0);
    let (steps, z0, z1) = (200_000, -h, 3.75 + h);
    let dz = (z1 - z0) / steps as f64;
    let ds = dz / view.z.abs() as f64;
    let (mut light, mut tau) = (0.0f64, 0.0f64);
    for i in 0..steps {
        let r = ramp(z0 + (i as f64 + 0.5) * dz);
        light += (albedo * j) as f64 * sigma as f64 * r * r * (-tau).exp() * ds;
        tau += sigma as f64 * r * ds;
    }
    let got = frame.rgb[8 + 16 * 8];
    for c in 0..3 {
        let want = (light * color[c] as f64) as f32;
        println!("channel {c}: Cycles {:.5}, cumulus {want:.5}", got[c]);
        assert!((got[c] - want).abs() < 0.01 * want.abs() + 1e-4, "channel {c}: {} vs {want}", got[c]);
    }
}

#[test]
fn the_scene_gltf_brings_the_preview_camera_and_the_sun_into_blender() {
    // `cumulus run` of a small scene writes the .vdb and the .glb; Blender's
    // own glTF importer must give the same camera pose and scale, and a sun
    // of the scene's irradiance (checked through the importer's unit
    // conversion, not assumed).
    let dir = tempfile::tempdir().unwrap();
    let text = common::small_default_scene([24, 24, 12], 250.0, 20, 1, [32, 16])
        .replace("direction = [0.0, 1.0, 0.0]", "direction = [0.3, 1.0, -0.2]");
    let scene = dir.path().join("scene.toml");
    std::fs::write(&scene, text).unwrap();
    let o = common::cumulus(&["run", scene.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let glb = dir.path().join("cumulus_default.glb");
    let r = blender_report(dir.path(), &[glb.to_str().unwrap()]);
    let forward = vec3(&r["camera"]["forward"]);
    let want = glam::DVec3::new(0.3, 1.0, -0.2).normalize();
    assert!((forward - want).length() < 1e-4, "camera looks along {forward}, the preview along {want}");
    assert!(vec3(&r["camera"]["up"]).z > 0.9);
    assert_eq!(r["camera"]["type"], "ORTHO");
    // The preview's view width (2·xmag, landscape) is Blender's ortho scale.
    let g = gltf::Gltf::open(&glb).unwrap();
    let camera = g.cameras().next().unwrap();
    let gltf::camera::Projection::Orthographic(o) = camera.projection() else { panic!() };
    let scale = r["camera"]["ortho_scale"].as_f64().unwrap() as f32;
    assert!((scale - 2.0 * o.xmag().max(o.ymag())).abs() < 1e-3 * scale, "{scale} vs {}", 2.0 * o.xmag());
    let sc = cumulus::scene::Scene::load(&scene).unwrap();
    let energy = r["sun"]["energy"].as_f64().unwrap();
    assert!(
        (energy - sc.sun.intensity).abs() < 1e-4 * sc.sun.intensity,
        "sun strength {energy} vs irradiance {}",
        sc.sun.intensity
    );
    let travel = vec3(&r["sun"]["travel"]);
    let towards = glam::DVec3::new(0.4, -0.3, 0.87).normalize();
    assert!((travel + towards).length() < 1e-4, "sunlight travels along {travel}");
    assert_eq!(r["clouds"].as_array().unwrap().len(), 1);
    // The cloud's node carries the grid's index → world map: Blender's
    // reading of the .vdb's own transform (OpenVDB inside Blender) agrees.
    let c = &r["clouds"][0];
    for row in 0..4 {
        for col in 0..4 {
            let (node, grid) = (
                c["node_matrix"][row][col].as_f64().unwrap(),
                c["index_to_object"][row][col].as_f64().unwrap(),
            );
            assert!((node - grid).abs() < 1e-3, "row {row} col {col}: node {node}, grid {grid}\n{c}");
        }
    }
    // Parented under its node, the volume keeps its half-voxel place.
    let h = sc.lattice.voxel_size;
    for axis in 0..3 {
        assert!((c["location"][axis].as_f64().unwrap() + h / 2.0).abs() < 1e-3, "{c}");
    }
}

/// Blender builds a shot (an orthographic camera, a sun of strength 5 and
/// a tilted ground plane `z = 300 + 0.05·x + 0.02·y`), exports it with its
/// own glTF exporter as `ortho.glb`, and again with the camera made
/// perspective as `persp.glb`; `poses.json` holds the poses Blender had.
const BLENDER_SHOT: &str = r#"
import bpy, json, math, sys
from mathutils import Euler, Vector
out = sys.argv[sys.argv.index("--") + 1]
for o in list(bpy.data.objects):
    bpy.data.objects.remove(o)
scene = bpy.context.scene
scene.render.resolution_x, scene.render.resolution_y = 32, 16
cam = bpy.data.objects.new("shot", bpy.data.cameras.new("shot"))
cam.data.type = "ORTHO"
cam.data.ortho_scale = 5000.0
cam.location = (300.0, -9000.0, 1500.0)
cam.rotation_euler = Euler((math.radians(85), 0.0, math.radians(8)))
scene.collection.objects.link(cam)
scene.camera = cam
sun = bpy.data.objects.new("sun", bpy.data.lights.new("sun", "SUN"))
sun.data.energy = 5.0
sun.data.color = (1.0, 0.9, 0.8)
sun.rotation_euler = Euler((0.6, 0.2, 1.1))
scene.collection.objects.link(sun)
f = lambda x, y: 300.0 + 0.05 * x + 0.02 * y
corners = [(-5000, -5000), (5000, -5000), (5000, 5000), (-5000, 5000)]
mesh = bpy.data.meshes.new("ground")
mesh.from_pydata([(x, y, f(x, y)) for x, y in corners], [], [(0, 1, 2, 3)])
mesh.update()
scene.collection.objects.link(bpy.data.objects.new("ground", mesh))
bpy.context.view_layer.update()
def pose(o):
    m = o.matrix_world.to_3x3()
    return {"location": list(o.matrix_world.translation), "forward": list(m @ Vector((0, 0, -1))),
            "up": list(m @ Vector((0, 1, 0)))}
poses = {"camera": pose(cam), "sun": pose(sun)}
def export(name):
    r = bpy.ops.export_scene.gltf(filepath=out + "/" + name, export_format="GLB",
                                  export_cameras=True, export_lights=True)
    assert r == {"FINISHED"}, r
export("ortho.glb")
cam.data.type = "PERSP"
cam.data.lens = 35.0
poses["angle"] = cam.data.angle
export("persp.glb")
with open(out + "/poses.json", "w") as fh:
    json.dump(poses, fh)
"#;

fn vec3(x: &serde_json::Value) -> glam::DVec3 {
    glam::DVec3::new(x[0].as_f64().unwrap(), x[1].as_f64().unwrap(), x[2].as_f64().unwrap())
}

#[test]
fn a_shot_exported_from_blender_gives_cumulus_its_camera_sun_and_terrain_and_goes_back() {
    let dir = tempfile::tempdir().unwrap();
    let shot = dir.path().join("shot.py");
    std::fs::write(&shot, BLENDER_SHOT).unwrap();
    let o = Command::new("blender")
        .args(["-b", "--factory-startup", "--python-exit-code", "1", "--python"])
        .arg(&shot)
        .arg("--")
        .arg(dir.path())
        .output()
        .expect("blender must be installed");
    assert!(o.status.success(), "{}", stderr(&o));
    let poses: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("poses.json")).unwrap()).unwrap();
    let (forward, up) = (vec3(&poses["camera"]["forward"]), vec3(&poses["camera"]["up"]));
    let location = vec3(&poses["camera"]["location"]);
    let sun_travel = vec3(&poses["sun"]["forward"]);
    let scene_text = |glb: &str| {
        common::small_default_scene([24, 24, 12], 250.0, 20, 1, [32, 16])
            + &format!("\n[gltf]\npath = \"{glb}\"\n")
    };
    let close = |a: glam::DVec3, b: glam::DVec3, what: &str| {
        assert!((a - b).length() < 1e-4 * b.length().max(1.0), "{what}: cumulus {a}, Blender {b}")
    };

    // Orthographic: the pose, the view width (Blender's ortho scale spans
    // the wider side), the sun and the plane, as cumulus loads them.
    let path = dir.path().join("ortho.toml");
    std::fs::write(&path, scene_text("ortho.glb")).unwrap();
    let s = cumulus::scene::Scene::load(&path).unwrap();
    let d = |a: [f64; 3]| glam::DVec3::from_array(a);
    close(d(s.camera.direction), forward, "view direction");
    close(d(s.camera.up), up, "image up");
    close(d(s.camera.centre.unwrap()), location, "camera position");
    assert!((s.camera.width - 5000.0).abs() < 1e-3, "view width {}", s.camera.width);
    close(d(s.sun.direction), -sun_travel, "towards the sun");
    assert!((s.sun.intensity - 5.0).abs() < 1e-5, "sun irradiance {}", s.sun.intensity);
    close(d(s.sun.color), glam::DVec3::new(1.0, 0.9, 0.8), "sun colour");
    use cumulus::scene::GltfPart;
    assert_eq!(s.gltf.as_ref().unwrap().take, Some(vec![GltfPart::Camera, GltfPart::Sun, GltfPart::Terrain]));
    let terrain = cumulus::simulate::terrain::Terrain::for_scene(&s).unwrap().unwrap();
    let plane = |x: f64, y: f64| 300.0 + 0.05 * x + 0.02 * y;
    let column = |i: usize, j: usize| {
        let l = &s.lattice;
        (l.origin[0] + l.voxel_size * i as f64, l.origin[1] + l.voxel_size * j as f64)
    };
    for (n, &h) in terrain.heights.iter().enumerate() {
        let (x, y) = column(n % 24, n / 24);
        assert!((h as f64 - plane(x, y)).abs() < 1e-2, "column {n}: height {h}, plane {}", plane(x, y));
    }

    // Perspective: a parallel view as wide as Blender's camera sees at the
    // lattice's centre (horizontal field of view, landscape image).
    let path = dir.path().join("persp.toml");
    std::fs::write(&path, scene_text("persp.glb")).unwrap();
    let p = cumulus::scene::Scene::load(&path).unwrap();
    let l = &p.lattice;
    let centre = d(l.origin) + glam::DVec3::new(23.0, 23.0, 11.0) * (l.voxel_size / 2.0);
    let want = 2.0 * (centre - location).dot(forward) * (poses["angle"].as_f64().unwrap() / 2.0).tan();
    assert!(
        (p.camera.width - want).abs() < 1e-3 * want,
        "perspective view width {} vs {want}",
        p.camera.width
    );

    // Back to Blender: `cumulus run` writes its scene .glb with that camera,
    // sun and the terrain mesh, and Blender's importer sees what it exported.
    let o = common::cumulus(&["run", dir.path().join("ortho.toml").to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let glb = dir.path().join("cumulus_default.glb");
    let r = blender_report(dir.path(), &[glb.to_str().unwrap()]);
    close(vec3(&r["camera"]["forward"]), forward, "camera forward after the round trip");
    close(vec3(&r["camera"]["up"]), up, "camera up after the round trip");
    let scale = r["camera"]["ortho_scale"].as_f64().unwrap();
    assert!((scale - 5000.0).abs() < 1e-2, "ortho scale {scale}");
    close(vec3(&r["sun"]["travel"]), sun_travel, "sunlight after the round trip");
    assert!((r["sun"]["energy"].as_f64().unwrap() - 5.0).abs() < 1e-4);
    let t = &r["terrains"][0];
    assert_eq!(t["vertices"], 24 * 24);
    assert_eq!(t["faces"], 2 * 23 * 23);
    let (lo, hi) = (column(0, 0), column(23, 23));
    assert!((t["min"][2].as_f64().unwrap() - plane(lo.0, lo.1)).abs() < 1e-2, "lowest vertex {t}");
    assert!((t["max"][2].as_f64().unwrap() - plane(hi.0, hi.1)).abs() < 1e-2, "highest vertex {t}");
    for p in t["points"].as_array().unwrap() {
        let p = vec3(p);
        assert!((p.z - plane(p.x, p.y)).abs() < 1e-2, "vertex {p} is off the plane");
    }
    // Lambertian with the ground's albedo, as cumulus's ground is.
    for c in 0..3 {
        assert!(
            (t["diffuse_color"][c].as_f64().unwrap() - s.ground.albedo).abs() < 1e-6,
            "ground colour {t}"
        );
    }
    let r = blender_report(dir.path(), &[glb.to_str().unwrap(), "--without-terrain"]);
    assert_eq!(r["terrains"], serde_json::json!([]), "--without-terrain leaves it out");
}

#[test]
fn a_vdb_files_sun_shines_away_from_its_direction_with_its_irradiance() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("lit.vdb");
    let density = ScalarGrid::from_vec([2, 2, 2], 1.0, [0.0; 3], vec![0.5; 8]).unwrap();
    let mut meta = medium_meta(0.9, 0.8);
    let towards = glam::DVec3::new(0.4, -0.3, 0.87);
    meta.insert("sun_direction".into(), Meta::Vec3(towards.to_array()));
    meta.insert("sun_color".into(), Meta::Vec3([8.0, 7.76, 7.36]));
    write(&path, vec![NamedGrid::fog("density", density)], meta);
    let r = blender_report(dir.path(), &[path.to_str().unwrap()]);
    let sun = &r["sun"];
    let travel = vec3(&sun["travel"]);
    assert!((travel + towards.normalize()).length() < 1e-5, "sunlight travels along {travel}");
    assert!((sun["energy"].as_f64().unwrap() - 8.0).abs() < 1e-5, "{sun}");
    let color = vec3(&sun["color"]);
    assert!((color - glam::DVec3::new(1.0, 0.97, 0.92)).length() < 1e-5, "{sun}");
}

/// Installs and enables the script as an add-on the way a user does
/// (Preferences > Add-ons > Install), then runs its two File > Import
/// operators: on a cloud, on a missing file (the error Blender reports) and
/// on a scene `.glb`.
const ADDON_SESSION: &str = r#"
import bpy, json, sys
script, vdb, glb, missing, out = sys.argv[sys.argv.index("--") + 1:]
bpy.ops.preferences.addon_install(filepath=script)
bpy.ops.preferences.addon_enable(module="cumulus_blender")
for o in list(bpy.data.objects):
    bpy.data.objects.remove(o)
# A user's scene with its own render settings: the import must leave them.
# (Blender 3.4's factory settings, which the import used to overwrite.)
sc = bpy.context.scene
sc.render.engine = "BLENDER_EEVEE"
sc.cycles.samples = 4096
sc.cycles.filter_width = 1.5
sc.view_settings.view_transform = "Filmic"
def settings():
    return [sc.render.engine, sc.cycles.samples, sc.cycles.filter_width, sc.view_settings.view_transform]
before = settings()
r = {"cloud": sorted(bpy.ops.import_scene.cumulus_cloud(filepath=vdb))}
r["settings"] = [before, settings()]
r["suns"] = [o.name for o in sc.objects if o.type == "LIGHT" and o.data.type == "SUN"]
r["volumes"] = [o.name for o in bpy.context.scene.objects if o.type == "VOLUME"]
bpy.ops.import_scene.cumulus_cloud(filepath=vdb, sun=False, render_settings=True)
r["asked"] = settings()
try:
    bpy.ops.import_scene.cumulus_cloud(filepath=missing)
    r["missing"] = None
except RuntimeError as e:
    r["missing"] = str(e)
for o in list(bpy.data.objects):
    bpy.data.objects.remove(o)
r["scene"] = sorted(bpy.ops.import_scene.cumulus_scene(filepath=glb, material="baked"))
r["camera"] = bpy.context.scene.camera.name if bpy.context.scene.camera else None
r["scene_volumes"] = [(o.name, o.data.materials[0].name) for o in bpy.context.scene.objects if o.type == "VOLUME"]
with open(out, "w") as fh:
    json.dump(r, fh)
"#;

#[test]
fn the_add_on_installs_and_its_import_operators_work() {
    let dir = tempfile::tempdir().unwrap();
    let text = common::small_default_scene([24, 24, 12], 250.0, 20, 1, [32, 16]);
    let scene = dir.path().join("scene.toml");
    std::fs::write(&scene, text).unwrap();
    let o = common::cumulus(&["run", scene.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let session = dir.path().join("session.py");
    std::fs::write(&session, ADDON_SESSION).unwrap();
    let (vdb, glb) = (dir.path().join("cumulus_default.vdb"), dir.path().join("cumulus_default.glb"));
    let (missing, out) = (dir.path().join("nowhere.vdb"), dir.path().join("addon.json"));
    // The add-on is installed into a private user folder, not the user's own.
    let o = Command::new("blender")
        .env("BLENDER_USER_SCRIPTS", dir.path().join("user_scripts"))
        .env("BLENDER_USER_CONFIG", dir.path().join("user_config"))
        .args(["-b", "--factory-startup", "--python-exit-code", "1", "--python"])
        .arg(&session)
        .arg("--")
        .args([Path::new(SCRIPT), &vdb, &glb, &missing, &out])
        .output()
        .expect("blender must be installed");
    assert!(o.status.success(), "{}\n{}", common::stdout(&o), stderr(&o));
    let r: serde_json::Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    assert_eq!(r["cloud"], serde_json::json!(["FINISHED"]), "{r}");
    assert_eq!(r["settings"][0], r["settings"][1], "the import changed the scene's render settings: {r}");
    assert_eq!(r["suns"].as_array().unwrap().len(), 1, "File > Import adds the file's sun: {r}");
    assert_eq!(r["asked"][0], "CYCLES", "asked, it sets up Cycles: {r}");
    assert_eq!(r["asked"][3], "Standard", "{r}");
    assert_eq!(r["volumes"].as_array().unwrap().len(), 1, "{r}");
    let missing = r["missing"].as_str().unwrap_or_else(|| panic!("no error for a missing file: {r}"));
    assert!(missing.contains("nowhere.vdb"), "the error does not name the file: {missing}");
    assert_eq!(r["scene"], serde_json::json!(["FINISHED"]), "{r}");
    assert_eq!(r["camera"], "cumulus camera", "{r}");
    assert_eq!(r["scene_volumes"].as_array().unwrap().len(), 1, "{r}");
    assert!(r["scene_volumes"][0][1].as_str().unwrap().contains("baked"), "{r}");
}

/// A flat ground (a 2 × 2 terrain, 1 km wide, albedo 0.3) under the given
/// surroundings and sun, seen straight down (or up) by a 16 m wide
/// orthographic camera: the scene `.glb` as `cumulus run` writes it.
fn ground_glb(
    path: &Path,
    look: glam::Vec3,
    sun: glam::Vec3,
    irradiance: f32,
    s: cumulus::light::Surroundings,
) {
    use cumulus::render::camera::Camera;
    use cumulus::simulate::terrain::Terrain;
    let up = if look.z.abs() > 0.9 { glam::Vec3::Y } else { glam::Vec3::Z };
    let camera = Camera::looking(look, up, glam::Vec3::ZERO, 16, 16, 1.0);
    let terrain = Terrain { dims: [2, 2], heights: vec![0.0; 4], normals: vec![[0.0, 0.0, 1.0]; 4] };
    let ground = cumulus::export::gltf::GroundMesh {
        name: "terrain".into(),
        terrain,
        voxel_size: 1000.0,
        origin: [-500.0, -500.0, 0.0],
    };
    let scene = cumulus::export::gltf::SceneGlb {
        camera: &camera,
        sun_direction: sun,
        sun_color: [1.0, 0.8, 0.6],
        sun_irradiance: irradiance,
        clouds: vec![],
        terrains: vec![ground],
        ground_albedo: 0.3,
        surroundings: s,
    };
    cumulus::export::gltf::write(path, &scene).unwrap();
}

fn mean_pixel(f: &picture::Frame) -> [f64; 3] {
    let mut m = [0.0f64; 3];
    for px in &f.rgb {
        for c in 0..3 {
            m[c] += px[c] as f64 / f.rgb.len() as f64;
        }
    }
    m
}

#[test]
fn cycles_lights_the_ground_with_the_sun_sky_and_ground_light_cumulus_assumes() {
    // The units end to end: cumulus's sun irradiance E through the glb's
    // lux and Blender's importer, and its sky and ground radiance through
    // the world the script builds. A Lambertian ground of albedo ρ seen from
    // above has radiance ρ/π·(E·sun_z·colour + zenith·2π/3 + horizon·π/3)
    // (the light stage's horizontal irradiances); its underside sees only
    // the uniform ground light G below the horizon, so it has ρ·G.
    use cumulus::light::Surroundings;
    let dir = tempfile::tempdir().unwrap();
    let sun = glam::Vec3::new(0.4, -0.3, 0.6).normalize();
    let s = Surroundings { zenith: [0.1, 0.2, 0.4], horizon: [0.3, 0.35, 0.4], ground: [0.2, 0.1, 0.05] };
    let (irradiance, rho) = (2.0f32, 0.3f64);
    let colour = [1.0, 0.8, 0.6];
    for (name, look) in [("above", -glam::Vec3::Z), ("below", glam::Vec3::Z)] {
        let glb = dir.path().join(format!("{name}.glb"));
        ground_glb(&glb, look, sun, irradiance, s);
        let exr = dir.path().join(format!("{name}.exr"));
        let got = mean_pixel(&render16(&glb, &[], &exr, "64"));
        for c in 0..3 {
            use std::f64::consts::PI;
            let want = if name == "above" {
                let e = irradiance as f64 * sun.z as f64 * colour[c]
                    + s.zenith[c] as f64 * 2.0 * PI / 3.0
                    + s.horizon[c] as f64 * PI / 3.0;
                rho / PI * e
            } else {
                rho * s.ground[c] as f64
            };
            println!("ground seen from {name}, channel {c}: Cycles {:.5}, cumulus {want:.5}", got[c]);
            assert!((got[c] - want).abs() < 0.005 * want, "{name}, channel {c}: Cycles {} vs {want}", got[c]);
        }
    }
}

/// A file cumulus wrote for Houdini and Unreal (`--out-up y --out-units
/// cm`) imports into Blender where the cloud was: the add-on reads the
/// frame the file records, turns it +90° about X as Blender's own
/// importers turn Y-up files, and scales it back to metres. Every corner
/// voxel lands on its cumulus position. Told `--up z`, the same file lies
/// on its side.
#[test]
fn a_y_up_centimetre_export_stands_upright_in_blender_at_its_size() {
    let dir = tempfile::tempdir().unwrap();
    let (src, out) = (dir.path().join("cloud.vdb"), dir.path().join("houdini_cm.vdb"));
    let (dims, h, o) = ([4usize, 5, 6], 0.5, [1.0, -2.0, 3.0]);
    let density = ScalarGrid::from_vec(dims, h, o, vec![0.3; 120]).unwrap();
    write(&src, vec![NamedGrid::fog("density", density)], medium_meta(0.85, 0.6));
    let o_ = common::cumulus(&[
        "convert",
        src.to_str().unwrap(),
        out.to_str().unwrap(),
        "--out-up",
        "y",
        "--out-units",
        "cm",
    ]);
    assert!(o_.status.success(), "{}", stderr(&o_));
    let (lo, hi) = vdb::inspect(&out, false).unwrap().grids[0].bbox.unwrap();
    // Blender's world position of voxel ijk's centre (its cells span ijk..ijk+1).
    let corners = |r: &serde_json::Value| -> Vec<glam::DVec3> {
        let m = |key: &str| {
            let rows: Vec<Vec<f64>> = serde_json::from_value(r[key].clone()).unwrap();
            glam::DMat4::from_cols_array_2d(&std::array::from_fn(|c| std::array::from_fn(|row| rows[row][c])))
        };
        let to_world = m("matrix_world") * m("index_to_object");
        (0..8)
            .map(|n| {
                let ijk = glam::DVec3::from_array(std::array::from_fn(|a| {
                    (if n >> a & 1 == 0 { lo[a] } else { hi[a] }) as f64 + 0.5
                }));
                to_world.transform_point3(ijk)
            })
            .collect()
    };
    let bounds = |p: &[glam::DVec3]| {
        (
            p.iter().fold(glam::DVec3::INFINITY, |a, b| a.min(*b)),
            p.iter().fold(glam::DVec3::NEG_INFINITY, |a, b| a.max(*b)),
        )
    };
    let want = (
        glam::DVec3::from_array(o),
        glam::DVec3::from_array(std::array::from_fn(|a| o[a] + h * (dims[a] - 1) as f64)),
    );
    let (a, b) = bounds(&corners(&blender_report(dir.path(), &[out.to_str().unwrap()])));
    assert!(
        (a - want.0).abs().max_element() < 1e-4 && (b - want.1).abs().max_element() < 1e-4,
        "upright: {a}..{b}, want {:?}",
        want
    );
    let (a, b) = bounds(&corners(&blender_report(dir.path(), &[out.to_str().unwrap(), "--up", "z"])));
    assert!((b - a - (want.1 - want.0)).abs().max_element() > 0.1, "told z, it lies on its side: {a}..{b}");
}
