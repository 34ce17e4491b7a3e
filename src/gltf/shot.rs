//! A shot from a glTF scene: the camera and the sun found in it (a shot
//! exported from Blender, or the `.glb` `cumulus run` writes), and a scene
//! file's `[gltf]` section, which takes them and the terrain into the
//! [`Scene`] (see [`GltfScene`](crate::scene::GltfScene) for what each part becomes).
//!
//! Reading a scene file ([`Scene::load`], [`Scene::parse`]) is defined
//! here, not in `scene/`: it merges the shot between parsing the TOML and
//! handing the scene out, and the scene module imports no glTF code (nor
//! any stage), so the loader sits where it may use both.

use std::path::{Path, PathBuf};

use anyhow::{anyhow, bail, ensure, Context, Result};
use glam::DVec3;

use super::{walk, z_up, LUMENS_PER_WATT};
use crate::scene::{location, GltfPart, Scene, Sun, TerrainSettings};

impl Scene {
    /// Reads a scene file (see [`Scene::parse`]); relative paths in it are
    /// resolved against the file's folder.
    pub fn load(path: &Path) -> Result<Scene> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading scene {}", path.display()))?;
        let base = path.parent().map(Path::to_path_buf).unwrap_or_default();
        Scene::parse(&text, base).with_context(|| format!("scene {}", path.display()))
    }

    /// A scene from its TOML text: parsed and validated
    /// ([`Scene::from_toml`]), then with `[gltf]`'s shot taken; relative
    /// paths are resolved against `base_dir`.
    pub fn parse(text: &str, base_dir: PathBuf) -> Result<Scene> {
        let mut scene = Scene::from_toml(text, base_dir)?;
        take_shot(&mut scene).map_err(|e| anyhow!("{}{e:#}", location(text, "gltf.path")))?;
        Ok(scene)
    }
}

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
    /// The file's lux ÷ 683 (the inverse of what cumulus's `.glb` writer
    /// and Blender's exporter in its default mode do).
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
    let g = super::open(path)?;
    let scene = super::default_scene(&g).ok_or_else(|| anyhow!("has no scene"))?;
    let mut found = FoundScene { camera: None, sun: None, meshes: 0 };
    walk(scene, |node, m| {
        let name = || node.name().map_or_else(|| format!("node {}", node.index()), str::to_string);
        // Directions in glTF space, then to cumulus's Z-up world.
        let axis = |v: DVec3| z_up(m.transform_vector3(v)).normalize();
        let position = z_up(m.transform_point3(DVec3::ZERO));
        found.meshes += node.mesh().is_some() as usize;
        if let (None, Some(c)) = (&found.camera, node.camera()) {
            let projection = match c.projection() {
                ::gltf::camera::Projection::Orthographic(o) => {
                    Projection::Orthographic { xmag: o.xmag() as f64, ymag: o.ymag() as f64 }
                }
                ::gltf::camera::Projection::Perspective(p) => {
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
            if let ::gltf::khr_lights_punctual::Kind::Directional = light.kind() {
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
        Ok(())
    })?;
    Ok(found)
}

/// Replaces the scene's view, sun and terrain by `[gltf]`'s (see
/// [`GltfScene`](crate::scene::GltfScene)), and records in `gltf.take` what was taken.
fn take_shot(scene: &mut Scene) -> Result<()> {
    let Some(g) = &scene.gltf else { return Ok(()) };
    let path = scene.resolve(&g.path);
    let found = read(&path)?;
    let has = |p: GltfPart| match p {
        GltfPart::Camera => found.camera.is_some(),
        GltfPart::Sun => found.sun.is_some(),
        GltfPart::Terrain => found.meshes > 0,
    };
    let take = match &g.take {
        Some(list) => {
            if let Some(p) = list.iter().find(|p| !has(**p)) {
                let (part, missing) = match p {
                    GltfPart::Camera => ("camera", "camera"),
                    GltfPart::Sun => ("sun", "directional light"),
                    GltfPart::Terrain => ("terrain", "mesh"),
                };
                bail!("{}: take lists \"{part}\", but the file has no {missing}", path.display());
            }
            list.clone()
        }
        None => {
            [GltfPart::Camera, GltfPart::Sun, GltfPart::Terrain].into_iter().filter(|p| has(*p)).collect()
        }
    };
    if let Some(c) = found.camera.as_ref().filter(|_| take.contains(&GltfPart::Camera)) {
        let width = match c.projection {
            Projection::Orthographic { xmag, .. } => 2.0 * xmag,
            Projection::Perspective { yfov, aspect } => {
                let centres: Vec<DVec3> = scene
                    .per_cloud()
                    .iter()
                    .map(|(_, s)| {
                        let l = &s.lattice;
                        let size = DVec3::from_array(l.size.map(|n| n as f64 - 1.0));
                        DVec3::from_array(l.origin) + size * (l.voxel_size / 2.0)
                    })
                    .collect();
                let centre = centres.iter().sum::<DVec3>() / centres.len() as f64;
                let distance = (centre - c.position).dot(c.forward);
                if !(distance > 0.0) {
                    bail!(
                        "{}: camera {:?} looks away from the clouds (their centre is {:.1} behind it)",
                        path.display(),
                        c.name,
                        -distance
                    );
                }
                let [w, h] = scene.camera.image;
                let aspect = aspect.unwrap_or(w as f64 / h as f64);
                2.0 * distance * (yfov / 2.0).tan() * aspect
            }
        };
        if !(width.is_finite() && width > 0.0) {
            bail!("{}: camera {:?} gives a view {width} wide", path.display(), c.name);
        }
        let cam = &mut scene.camera;
        cam.width = width;
        cam.direction = c.forward.to_array();
        cam.up = c.up.to_array();
        cam.centre = Some(c.position.to_array());
    }
    if let Some(sun) = found.sun.as_ref().filter(|_| take.contains(&GltfPart::Sun)) {
        scene.sun = Sun { direction: sun.towards.to_array(), color: sun.color, intensity: sun.irradiance };
    }
    if take.contains(&GltfPart::Terrain) {
        if scene.terrain.is_some() {
            bail!(
                "{}: the terrain is given twice, by [terrain] and by this file's meshes; drop one (or leave \"terrain\" out of gltf.take)",
                path.display()
            );
        }
        scene.terrain = Some(TerrainSettings::at(g.path.clone()));
    }
    scene.gltf.as_mut().expect("checked above").take = Some(take);
    Ok(())
}
