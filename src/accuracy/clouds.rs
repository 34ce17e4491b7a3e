//! The four clouds `cumulus accuracy` measures on: the default scene's field
//! (simulated, and simulated again at half the cells), a thin wispy cloud, an
//! optically thick one, and a smoke another program made (Blender's
//! Mantaflow). Each is a density grid (σt in 1/world-unit) with the scene it
//! is lit and seen in: the default scene's sun, sky and camera direction,
//! with a camera pinned to the full-resolution cloud so every setting (and
//! Cycles) sees exactly the same view.

use crate::grid::names;
use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{bail, Context, Result};

use crate::grid::ScalarGrid;
use crate::noise::Fbm;
use crate::render::camera::Camera;
use crate::scene::{OutputGrid, Scene, VdbOutput};

/// One cloud of the sweep.
pub struct TestCloud {
    pub name: &'static str,
    pub description: String,
    pub density: ScalarGrid,
    /// The same cloud on half the cells (the lattice-resolution knob).
    pub half: ScalarGrid,
    /// Its lighting, camera (pinned: `camera.centre` and `camera.width` set)
    /// and render settings; `[input]` points at `density` written as `.vdb`
    /// by [`TestCloud::write_input`].
    pub scene: Scene,
}

impl TestCloud {
    pub fn camera(&self) -> Camera {
        crate::render::preview::scene_camera(&self.scene, &[])
    }

    /// Writes the density where the scene's `[input]` reads it (Cycles'
    /// comparison runs the pipeline on it).
    pub fn write_input(&mut self, dir: &Path) -> Result<()> {
        let path = dir.join(format!("{}_density.vdb", self.name));
        crate::vdb::write(
            &path,
            &[crate::grid::NamedGrid::fog(names::DENSITY, self.density.clone())],
            &Default::default(),
            &Default::default(),
        )?;
        // What the pipeline reads back (the file's active box), so that
        // the sweep and `cumulus compare` light the same grid.
        self.density = crate::vdb::read_scalar(&path, names::DENSITY, crate::vdb::Region::Active)?;
        self.scene.input = Some(crate::scene::Input::new(path, names::DENSITY));
        self.scene.lattice.size = self.density.dims();
        self.scene.lattice.voxel_size = self.density.voxel_size();
        self.scene.lattice.origin = self.density.origin();
        self.scene.detail = None;
        self.scene.clouds.clear();
        Ok(())
    }
}

/// How big the sweep's clouds are.
#[derive(Clone, Copy, Debug)]
pub struct Sizes {
    /// The default scene's lattice is divided by this (1: as shipped).
    pub default_divisor: usize,
    /// Cells along the thin and thick clouds' longest side.
    pub synthetic: usize,
    /// Mantaflow's domain resolution and frames.
    pub mantaflow: (usize, usize),
    pub image_default: [usize; 2],
    pub image: [usize; 2],
}

impl Sizes {
    pub fn full() -> Sizes {
        Sizes {
            default_divisor: 1,
            synthetic: 64,
            mantaflow: (64, 24),
            image_default: [160, 80],
            image: [96, 96],
        }
    }
    pub fn quick() -> Sizes {
        Sizes {
            default_divisor: 3,
            synthetic: 24,
            mantaflow: (24, 10),
            image_default: [64, 32],
            image: [40, 40],
        }
    }
}

/// The built-in scene with only the outputs the sweep needs.
fn base_scene() -> Scene {
    let mut s = Scene::default_scene();
    s.output = Default::default();
    s.base_dir = std::env::temp_dir();
    s
}

/// Pins `scene`'s camera to frame `density` (so a coarser version of it is
/// seen in the same view).
fn pin_camera(scene: &mut Scene, density: &ScalarGrid, image: [usize; 2]) {
    scene.camera.image = image;
    scene.camera.width = 0.0;
    scene.camera.centre = None;
    let cloud = crate::render::cloud::grid_bounds(density);
    let cam = crate::render::preview::scene_camera(scene, &[cloud]);
    scene.camera.centre = Some(cam.centre.to_array().map(|c| c as f64));
    scene.camera.width = (cam.pixel * image[0] as f32) as f64;
}

/// The default scene simulated (with its detail stage) on its lattice
/// divided by `divisor`.
fn simulate_default(divisor: usize, dir: &Path, tag: &str) -> Result<ScalarGrid> {
    let mut s = base_scene();
    let l = &mut s.lattice;
    let corner = l.origin.map(|o| o - 0.5 * l.voxel_size);
    l.size = l.size.map(|n| (n / divisor).max(4));
    l.voxel_size *= divisor as f64;
    l.origin = corner.map(|c| c + 0.5 * l.voxel_size);
    let path = dir.join(format!("default_{tag}.vdb"));
    s.output.vdb = vec![VdbOutput::new(path.clone(), vec![OutputGrid::Density])];
    let plan = crate::plan::make_plan(&s)?;
    crate::pipeline::run(&s, plan).context("simulating the default scene")?;
    crate::vdb::read_scalar(&path, names::DENSITY, crate::vdb::Region::Active)
}

/// The default scene's field of cumulus.
pub fn default_field(sizes: Sizes, dir: &Path) -> Result<TestCloud> {
    let density = simulate_default(sizes.default_divisor, dir, "full")?;
    let half = simulate_default(2 * sizes.default_divisor, dir, "half")?;
    let mut scene = base_scene();
    pin_camera(&mut scene, &density, sizes.image_default);
    let [x, y, z] = density.dims();
    Ok(TestCloud {
        name: "default",
        description: format!(
            "the built-in scene's field of cumulus ({x}×{y}×{z} voxels after detail; `lattice ½` simulates it on half the cells)"
        ),
        density,
        half,
        scene,
    })
}

/// Half the cells along each axis, each coarse voxel the mean of the fine
/// ones it covers (the optical depth across the cloud is kept).
pub fn downsample(g: &ScalarGrid) -> ScalarGrid {
    let d = g.dims();
    let n = d.map(|a| a.div_ceil(2));
    let mut data = vec![0.0f32; n[0] * n[1] * n[2]];
    for (i, v) in data.iter_mut().enumerate() {
        let (x, y, z) = (i % n[0], (i / n[0]) % n[1], i / (n[0] * n[1]));
        let (mut sum, mut count) = (0.0, 0);
        for c in 0..8 {
            let (a, b, e) = (2 * x + (c & 1), 2 * y + ((c >> 1) & 1), 2 * z + (c >> 2));
            if a < d[0] && b < d[1] && e < d[2] {
                sum += g.get(a, b, e);
                count += 1;
            }
        }
        *v = sum / count as f32;
    }
    let h = g.voxel_size();
    let origin = g.origin().map(|o| o + 0.5 * h);
    ScalarGrid::from_vec(n, 2.0 * h, origin, data).expect("sizes match")
}

/// Scales `g` so that its largest optical depth along the view (+y, the
/// default camera's direction) is `tau`.
fn scale_to_view_depth(mut g: ScalarGrid, tau: f32) -> ScalarGrid {
    let [nx, ny, nz] = g.dims();
    let h = g.voxel_size() as f32;
    let mut most = 0.0f32;
    for z in 0..nz {
        for x in 0..nx {
            most = most.max((0..ny).map(|y| g.get(x, y, z)).sum::<f32>() * h);
        }
    }
    if most > 0.0 {
        g.data_mut().iter_mut().for_each(|v| *v *= tau / most);
    }
    g
}

/// A grid of `dims` cells of `h` metres standing on the ground at the
/// origin of x and y.
fn grid_with(dims: [usize; 3], h: f64, f: impl Fn([f64; 3]) -> f32) -> ScalarGrid {
    let origin = [-(dims[0] as f64 - 1.0) * h / 2.0, -(dims[1] as f64 - 1.0) * h / 2.0, 600.0];
    let data = (0..dims[0] * dims[1] * dims[2])
        .map(|i| {
            let p = [i % dims[0], (i / dims[0]) % dims[1], i / (dims[0] * dims[1])];
            // Unit cube coordinates, centred.
            f([0, 1, 2].map(|a| (p[a] as f64 + 0.5) / dims[a] as f64 - 0.5))
        })
        .collect();
    ScalarGrid::from_vec(dims, h, origin, data).expect("sizes match")
}

fn synthetic(name: &'static str, description: String, density: ScalarGrid, image: [usize; 2]) -> TestCloud {
    let mut scene = base_scene();
    pin_camera(&mut scene, &density, image);
    TestCloud { name, description, half: downsample(&density), density, scene }
}

/// Wisps of fractal noise in a flat ellipsoid, at most optical depth 2
/// across: light scatters about once.
pub fn thin(sizes: Sizes) -> TestCloud {
    let n = sizes.synthetic;
    let noise = Fbm::new(11, 4);
    let g = grid_with([n, n / 2, n / 2], 3000.0 / n as f64, |p| {
        let r2 = (p[0] / 0.45).powi(2) + (p[1] / 0.22).powi(2) + ((p[2] + 0.05) / 0.2).powi(2);
        let envelope = (1.0 - r2).max(0.0);
        let q = [p[0] * 6.0, p[1] * 6.0, p[2] * 6.0];
        ((noise.at(q) - 0.2).max(0.0) * envelope) as f32
    });
    let g = scale_to_view_depth(g, 2.0);
    let [x, y, z] = g.dims();
    synthetic(
        "thin",
        format!("wisps of fractal noise, optical depth ≤ 2 along the view ({x}×{y}×{z})"),
        g,
        sizes.image,
    )
}

/// A smooth sphere of optical depth 40 through its centre: light scatters
/// many times before it leaves.
pub fn thick(sizes: Sizes) -> TestCloud {
    let n = sizes.synthetic.min(48);
    let h = 1500.0 / n as f64;
    let unit = crate::light::accuracy::sphere(n, 40.0);
    let data = unit.data().iter().map(|v| v / h as f32).collect();
    let origin = [-(n as f64 - 1.0) * h / 2.0, -(n as f64 - 1.0) * h / 2.0, 600.0];
    let g = ScalarGrid::from_vec([n; 3], h, origin, data).expect("sizes match");
    synthetic(
        "thick",
        format!("a smooth sphere of optical depth 40 through its centre ({n}³)"),
        g,
        sizes.image,
    )
}

/// A Mantaflow smoke plume: the `density` grid of `vdb` (another program's
/// file), or one baked now with Blender and `blender/bake_mantaflow.py`,
/// scaled to optical depth 10 along the view.
pub fn mantaflow(sizes: Sizes, vdb: Option<&Path>, blender: &Path, dir: &Path) -> Result<TestCloud> {
    let path = match vdb {
        Some(p) => p.to_path_buf(),
        None => bake_mantaflow(blender, dir, sizes.mantaflow)?,
    };
    let g = crate::vdb::read_scalar(&path, names::DENSITY, crate::vdb::Region::Active)
        .with_context(|| format!("{}: reading the foreign smoke", path.display()))?;
    if g.data().iter().all(|v| *v <= 0.0) {
        bail!("{}: grid 'density' is empty", path.display());
    }
    // Mantaflow's domain is a few Blender units across: stretched to a
    // cloud's size, so that the sweep's scene (sun, sky) fits it.
    let [x, y, z] = g.dims();
    let h = 1500.0 / x.max(y).max(z) as f64;
    let origin = [-(x as f64 - 1.0) * h / 2.0, -(y as f64 - 1.0) * h / 2.0, 600.0];
    let g = ScalarGrid::from_vec([x, y, z], h, origin, g.into_data()).expect("sizes match");
    let g = scale_to_view_depth(g, 10.0);
    Ok(synthetic(
        "mantaflow",
        format!(
            "a smoke plume baked by Blender's Mantaflow ({}; {x}×{y}×{z}), scaled to optical depth 10 along the view",
            path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default()
        ),
        g,
        sizes.image,
    ))
}

/// The Mantaflow bake script shipped in `blender/`.
pub fn bake_script() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/blender/bake_mantaflow.py"))
}

fn bake_mantaflow(blender: &Path, dir: &Path, (resolution, frames): (usize, usize)) -> Result<PathBuf> {
    let out = Command::new(blender)
        .args(["-b", "--factory-startup", "--python-exit-code", "1", "--python"])
        .arg(bake_script())
        .arg("--")
        .arg(dir.join("mantaflow"))
        .args([resolution.to_string(), frames.to_string()])
        .output()
        .with_context(|| {
            format!("running Blender as '{}' (pass --foreign FILE.vdb or --blender PATH)", blender.display())
        })?;
    let stdout = String::from_utf8_lossy(&out.stdout);
    match stdout.lines().find_map(|l| l.strip_prefix("BAKED ")) {
        Some(p) if out.status.success() => Ok(PathBuf::from(p.trim())),
        _ => bail!(
            "baking the Mantaflow smoke failed ({}): {}",
            out.status,
            String::from_utf8_lossy(&out.stderr).lines().rev().take(5).collect::<Vec<_>>().join(" | ")
        ),
    }
}
