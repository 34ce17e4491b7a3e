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
//! - **Clouds.** One node each, whose transform is the grid's index → world
//!   map (translation: voxel (0, 0, 0)'s centre; scale: the voxel size; in
//!   the node's Y-up frame index (i, j, k) is the point (i, k, −j), as for
//!   world points), so a tool that reads volumes in index space places them
//!   from the node. Its `.vdb` is named in the node's `extras` as
//!   `cumulus_vdb`, relative to the `.glb`.
//! - **Terrain.** The ground the simulation heated, one mesh per lattice: a
//!   vertex on every column centre at the terrain's height, with its
//!   normal, in the file's binary chunk; a grey material of the ground's
//!   albedo; `extras.cumulus_terrain = true`. Read back as a terrain it
//!   gives the same heights (the columns sit on the vertices).
//! - **Surroundings.** The scene's `extras.cumulus_surroundings`: the sky
//!   and ground radiance the light stage assumed and the preview's
//!   background, which the Blender script builds as the world.
//!
//! [`crate::gltf::shot::read`] goes the other way: the camera and sun of any glTF
//! scene (a shot exported from Blender, or this file) for a scene's `[gltf]`.

use std::path::{Path, PathBuf};

use anyhow::{bail, ensure, Context, Result};
use glam::{Mat3, Quat, Vec3};
use serde_json::{json, Value};

use super::CloudProducts;
use crate::gltf::{y_up, LUMENS_PER_WATT};
use crate::grid::ScalarGrid;
use crate::light::Surroundings;
use crate::render::camera::Camera;
use crate::scene::Scene;
use crate::simulate::terrain::Terrain;

/// The rotation (glTF space) that turns a camera's or light's local −Z to
/// `forward` and +Y as near `up` as it allows.
fn orientation(forward: Vec3, up: Vec3) -> [f32; 4] {
    let f = y_up(forward).normalize();
    let right = f.cross(y_up(up)).normalize();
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
    pub clouds: Vec<GlbCloud>,
    pub terrains: Vec<GroundMesh>,
    /// Lambertian albedo of the ground (the terrains' material).
    pub ground_albedo: f32,
    /// The sky and ground radiance the lighting assumed.
    pub surroundings: Surroundings,
}

/// A cloud's `.vdb` and its grid's placement.
pub struct GlbCloud {
    pub name: String,
    pub vdb: PathBuf,
    /// World position of voxel (0, 0, 0)'s centre, and the voxel size.
    pub origin: [f64; 3],
    pub voxel_size: f64,
}

/// A terrain and where its columns are.
pub struct GroundMesh {
    pub name: String,
    pub terrain: Terrain,
    /// The lattice's voxel size and the world position of column (0, 0)'s
    /// centre (its z is not used: the heights are world z).
    pub voxel_size: f64,
    pub origin: [f64; 3],
}

/// Writes the scene's `[output.gltf]`, if it has one, for the run's clouds
/// (`vdbs[n]`: the `.vdb` files written for cloud n): the preview's camera
/// framing every cloud's density, the sun, a node per cloud placing its
/// first `.vdb`, and the terrain of each cloud's lattice. Returns the path
/// written.
pub fn write_scene<P: CloudProducts>(
    scene: &Scene,
    clouds: &[(Option<String>, P)],
    vdbs: &[Vec<PathBuf>],
) -> Result<Option<PathBuf>> {
    let Some(out) = &scene.output.gltf else { return Ok(None) };
    let placed = clouds
        .iter()
        .zip(vdbs)
        .filter_map(|((name, p), files)| {
            let (vdb, d) = (files.first()?, p.density()?);
            Some(GlbCloud {
                name: name.clone().unwrap_or_else(|| scene.name.clone()),
                vdb: vdb.clone(),
                origin: d.origin(),
                voxel_size: d.voxel_size(),
            })
        })
        .collect();
    let boxes: Vec<_> = clouds.iter().filter_map(|(_, p)| p.density()).map(grid_box).collect();
    let path = scene.resolve(&out.path);
    if boxes.is_empty() {
        bail!("{}: the glTF scene needs a cloud to frame; no stage produced a density", path.display());
    }
    let camera = crate::render::preview::scene_camera(scene, &boxes);
    let mut terrains = Vec::new();
    for (cloud, s) in scene.per_cloud() {
        // The simulation's own terrain when it ran on one; loaded here only
        // when no simulation did (a cloud read from `[input]`).
        let simulated = clouds.iter().find(|(name, _)| *name == cloud).and_then(|(_, p)| p.terrain());
        let terrain = match simulated {
            Some(t) => Some(t.clone()),
            None => Terrain::for_scene(&s)?,
        };
        if let Some(terrain) = terrain {
            terrains.push(GroundMesh {
                name: cloud.map_or("terrain".into(), |c| format!("terrain_{c}")),
                terrain,
                voxel_size: s.lattice.voxel_size,
                origin: s.lattice.origin,
            });
        }
    }
    let sun = &scene.sun;
    let v = |a: [f64; 3]| Vec3::new(a[0] as f32, a[1] as f32, a[2] as f32);
    write(
        &path,
        &SceneGlb {
            camera: &camera,
            sun_direction: v(sun.direction),
            sun_color: sun.color.map(|c| c as f32),
            sun_irradiance: sun.intensity as f32,
            clouds: placed,
            terrains,
            ground_albedo: scene.ground.albedo as f32,
            surroundings: crate::light::Settings::from_scene(scene).surroundings(),
        },
    )?;
    Ok(Some(path))
}

/// World box of a grid's voxels (centres ± h/2).
fn grid_box(g: &ScalarGrid) -> (Vec3, Vec3) {
    let h = g.voxel_size() as f32;
    let o = Vec3::from_array(g.origin().map(|c| c as f32));
    let d = Vec3::from_array(g.dims().map(|n| n as f32));
    (o - Vec3::splat(h / 2.0), o + (d - Vec3::splat(0.5)) * h)
}

/// Appends `data` to the binary chunk as a buffer view and accessor;
/// returns the accessor's index.
fn accessor(
    bin: &mut Vec<u8>,
    views: &mut Vec<Value>,
    accessors: &mut Vec<Value>,
    data: &[u8],
    mut acc: Value,
    target: u32,
) -> usize {
    views.push(json!({"buffer": 0, "byteOffset": bin.len(), "byteLength": data.len(), "target": target}));
    bin.extend_from_slice(data);
    acc["bufferView"] = json!(views.len() - 1);
    accessors.push(acc);
    accessors.len() - 1
}

/// The mesh of a terrain: vertices, normals and two triangles per quad of
/// columns, wound counter-clockwise seen from above. None for a lattice one
/// column wide, which has no quads.
fn terrain_mesh(
    t: &GroundMesh,
    bin: &mut Vec<u8>,
    views: &mut Vec<Value>,
    accessors: &mut Vec<Value>,
) -> Option<Value> {
    let [nx, ny] = t.terrain.dims;
    if nx < 2 || ny < 2 {
        return None;
    }
    let (h, o) = (t.voxel_size, t.origin);
    let points: Vec<Vec3> = (0..nx * ny)
        .map(|n| {
            let (i, j) = ((n % nx) as f64, (n / nx) as f64);
            let world = Vec3::new((o[0] + h * i) as f32, (o[1] + h * j) as f32, t.terrain.heights[n]);
            y_up(world)
        })
        .collect();
    let (lo, hi) = points
        .iter()
        .fold((Vec3::splat(f32::MAX), Vec3::splat(f32::MIN)), |(a, b), p| (a.min(*p), b.max(*p)));
    let bytes = |v: &mut dyn Iterator<Item = f32>| v.flat_map(f32::to_le_bytes).collect::<Vec<u8>>();
    let position = bytes(&mut points.iter().flat_map(|p| p.to_array()));
    let normal = bytes(&mut t.terrain.normals.iter().flat_map(|n| y_up(Vec3::from_array(*n)).to_array()));
    let mut index = Vec::with_capacity((nx - 1) * (ny - 1) * 24);
    for j in 0..ny - 1 {
        for i in 0..nx - 1 {
            let a = (i + nx * j) as u32;
            let (b, c, d) = (a + 1, a + 1 + nx as u32, a + nx as u32);
            for v in [a, b, c, a, c, d] {
                index.extend_from_slice(&v.to_le_bytes());
            }
        }
    }
    const VERTICES: u32 = 34962;
    const INDICES: u32 = 34963;
    let vec3 = |count: usize| json!({"componentType": 5126, "count": count, "type": "VEC3"});
    let mut pos_acc = vec3(points.len());
    pos_acc["min"] = json!(lo.to_array());
    pos_acc["max"] = json!(hi.to_array());
    let p = accessor(bin, views, accessors, &position, pos_acc, VERTICES);
    let n = accessor(bin, views, accessors, &normal, vec3(points.len()), VERTICES);
    let count = index.len() / 4;
    let i = accessor(
        bin,
        views,
        accessors,
        &index,
        json!({"componentType": 5125, "count": count, "type": "SCALAR"}),
        INDICES,
    );
    Some(
        json!({"name": t.name, "primitives": [{"attributes": {"POSITION": p, "NORMAL": n}, "indices": i, "mode": 4, "material": 0}]}),
    )
}

/// The glTF JSON of a scene and its binary chunk.
pub fn document(s: &SceneGlb, base: &Path) -> (Value, Vec<u8>) {
    let cam = s.camera;
    let half = [cam.width as f32 * cam.pixel / 2.0, cam.height as f32 * cam.pixel / 2.0];
    // Far enough back that the whole view is in front of the camera.
    let back = (half[0].max(half[1]) * 4.0).max(1.0);
    let position = y_up(cam.centre - cam.direction * back);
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
    for c in &s.clouds {
        let rel = c.vdb.strip_prefix(base).unwrap_or(&c.vdb);
        nodes.push(json!({
            "name": c.name,
            "translation": y_up(Vec3::from_array(c.origin.map(|x| x as f32))).to_array(),
            "scale": Vec3::splat(c.voxel_size as f32).to_array(),
            "extras": {"cumulus_vdb": rel.to_string_lossy()},
        }));
    }
    let (mut bin, mut views, mut accessors, mut meshes) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for t in &s.terrains {
        if let Some(mesh) = terrain_mesh(t, &mut bin, &mut views, &mut accessors) {
            meshes.push(mesh);
            nodes
                .push(json!({"name": t.name, "mesh": meshes.len() - 1, "extras": {"cumulus_terrain": true}}));
        }
    }
    let mut doc = json!({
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
        "scenes": [{
            "name": "cumulus",
            "nodes": (0..nodes.len()).collect::<Vec<_>>(),
            "extras": {"cumulus_surroundings": {
                "zenith": s.surroundings.zenith,
                "horizon": s.surroundings.horizon,
                "ground": s.surroundings.ground,
                "background": cam.background,
            }},
        }],
        "scene": 0,
    });
    if !meshes.is_empty() {
        let albedo = s.ground_albedo;
        doc["meshes"] = json!(meshes);
        doc["accessors"] = json!(accessors);
        doc["bufferViews"] = json!(views);
        doc["buffers"] = json!([{"byteLength": bin.len()}]);
        doc["materials"] = json!([{
            "name": "ground",
            "pbrMetallicRoughness": {"baseColorFactor": [albedo, albedo, albedo, 1.0], "metallicFactor": 0.0, "roughnessFactor": 1.0},
        }]);
    }
    (doc, bin)
}

/// Writes `document` as a binary glTF to `path`, atomically.
pub fn write(path: &Path, s: &SceneGlb) -> Result<()> {
    let base = path.parent().unwrap_or(Path::new(""));
    let (doc, bin) = document(s, base);
    let mut json = serde_json::to_vec(&doc)?;
    while json.len() % 4 != 0 {
        json.push(b' ');
    }
    let chunk = |out: &mut Vec<u8>, kind: &[u8], data: &[u8]| {
        out.extend_from_slice(&(data.len() as u32).to_le_bytes());
        out.extend_from_slice(kind);
        out.extend_from_slice(data);
    };
    let total = 12 + 8 + json.len() + if bin.is_empty() { 0 } else { 8 + bin.len() };
    ensure!(
        total <= u32::MAX as usize,
        "{}: the scene is too big for a .glb ({total} bytes)",
        path.display()
    );
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(b"glTF");
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&(total as u32).to_le_bytes());
    chunk(&mut out, b"JSON", &json);
    if !bin.is_empty() {
        chunk(&mut out, b"BIN\0", &bin);
    }
    crate::output::write_atomically(path, |tmp| std::fs::write(tmp, &out).context("writing glTF"))
        .with_context(|| format!("writing {}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gltf::shot::{read, Projection};
    use glam::DVec3;

    #[test]
    fn the_file_is_valid_gltf_with_the_camera_looking_where_the_preview_looks() {
        let cam =
            Camera::looking(Vec3::new(0.3, 1.0, -0.2), Vec3::Z, Vec3::new(10.0, 20.0, 30.0), 200, 100, 0.5);
        let s = SceneGlb {
            camera: &cam,
            sun_direction: Vec3::new(0.4, -0.3, 0.87),
            sun_color: [1.0, 0.9, 0.8],
            sun_irradiance: 8.0,
            clouds: vec![GlbCloud {
                name: "a".into(),
                vdb: "/x/a.vdb".into(),
                origin: [100.0, -200.0, 25.0],
                voxel_size: 50.0,
            }],
            terrains: vec![],
            ground_albedo: 0.3,
            surroundings: Surroundings { zenith: [0.1; 3], horizon: [0.3; 3], ground: [0.05; 3] },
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
        assert!((forward - y_up(cam.direction)).length() < 1e-5, "{forward}");
        let up = Quat::from_array(r) * Vec3::Y;
        assert!((up - y_up(cam.up)).length() < 1e-5);
        // The image centre is straight ahead of the camera.
        let to_centre = y_up(cam.centre) - Vec3::from_array(t);
        assert!(to_centre.normalize().dot(forward) > 0.99999);
        let sun = g.nodes().find(|n| n.name() == Some("cumulus sun")).unwrap();
        let travel = Quat::from_array(sun.transform().decomposed().1) * Vec3::NEG_Z;
        assert!((travel + y_up(s.sun_direction.normalize())).length() < 1e-5);
        let cloud = g.nodes().find(|n| n.name() == Some("a")).unwrap();
        assert_eq!(cloud.extras().as_ref().unwrap().get(), r#"{"cumulus_vdb":"/x/a.vdb"}"#);
        // The node maps index (i, j, k) to the world point origin + h·(i, j, k).
        let m = glam::Mat4::from_cols_array_2d(&cloud.transform().matrix());
        for ijk in [Vec3::ZERO, Vec3::X, Vec3::Y, Vec3::Z, Vec3::new(3.0, -2.0, 5.0)] {
            let want = y_up(Vec3::new(100.0, -200.0, 25.0) + 50.0 * ijk);
            assert!((m.transform_point3(y_up(ijk)) - want).length() < 1e-3, "index {ijk}");
        }
    }

    #[test]
    fn the_terrain_mesh_reads_back_as_the_same_terrain_and_the_view_as_the_same_view() {
        let dims = [5, 4];
        let (h, origin) = (10.0, [-20.0, 5.0, 0.0]);
        let heights: Vec<f32> = (0..20).map(|n| ((n % 5) * (n / 5)) as f32 * 3.0 + 7.0).collect();
        let terrain = Terrain { dims, normals: vec![[0.0, 0.0, 1.0]; 20], heights: heights.clone() };
        let cam = Camera::looking(Vec3::new(0.2, 1.0, -0.3), Vec3::Z, Vec3::new(1.0, 2.0, 3.0), 64, 32, 2.0);
        let s = SceneGlb {
            camera: &cam,
            sun_direction: Vec3::new(-0.5, 0.2, 0.8),
            sun_color: [1.0, 0.5, 0.25],
            sun_irradiance: 3.0,
            clouds: vec![],
            terrains: vec![GroundMesh { name: "terrain".into(), terrain, voxel_size: h, origin }],
            ground_albedo: 0.3,
            surroundings: Surroundings { zenith: [0.1; 3], horizon: [0.3; 3], ground: [0.05; 3] },
        };
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("scene.glb");
        write(&path, &s).unwrap();
        // The gltf crate validates the binary chunk, accessors and indices.
        let (doc, buffers, _) = gltf::import(&path).unwrap();
        let mesh = doc.meshes().next().unwrap();
        let prim = mesh.primitives().next().unwrap();
        let reader = prim.reader(|b| Some(&buffers[b.index()].0[..]));
        assert_eq!(reader.read_positions().unwrap().count(), 20);
        assert_eq!(reader.read_indices().unwrap().into_u32().count(), 3 * 2 * 4 * 3);
        // Every triangle faces up (counter-clockwise seen from above).
        let p: Vec<[f32; 3]> = reader.read_positions().unwrap().collect();
        let idx: Vec<u32> = reader.read_indices().unwrap().into_u32().collect();
        for t in idx.chunks(3) {
            let [a, b, c] = [t[0], t[1], t[2]].map(|i| Vec3::from_array(p[i as usize]));
            assert!((b - a).cross(c - a).y > 0.0, "triangle {t:?} faces down");
        }
        let back = Terrain::from_gltf(&path, dims, h, origin).unwrap();
        for (a, b) in back.heights.iter().zip(&heights) {
            assert!((a - b).abs() < 1e-4, "{:?} vs {heights:?}", back.heights);
        }
        let found = read(&path).unwrap();
        let c = found.camera.unwrap();
        let f = |v: Vec3| v.as_dvec3();
        assert!((c.forward - f(cam.direction)).length() < 1e-6 && (c.up - f(cam.up)).length() < 1e-6);
        assert!(
            (c.position - f(cam.centre)).cross(c.forward).length() < 1e-3,
            "the centre is on the central ray"
        );
        assert_eq!(c.projection, Projection::Orthographic { xmag: 64.0, ymag: 32.0 });
        let sun = found.sun.unwrap();
        assert!((sun.towards - DVec3::new(-0.5, 0.2, 0.8).normalize()).length() < 1e-6);
        assert!((sun.irradiance - 3.0).abs() < 1e-6 && sun.color == [1.0, 0.5, 0.25]);
        assert_eq!(found.meshes, 1);
    }
}
