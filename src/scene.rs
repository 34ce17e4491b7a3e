//! Scene files: what to simulate, how to light and view it, and what to write.
//!
//! A scene is TOML. Unknown keys, wrong types and out-of-range values are
//! errors naming the key and its line. [`DEFAULT_SCENE`] is built into the
//! binary so that `cumulus run` works with no argument.

use std::path::{Path, PathBuf};

use anyhow::{anyhow, bail, Context, Result};
use serde::{Deserialize, Serialize};

/// The built-in scene (`cumulus run` with no argument; `cumulus scene` prints it).
pub const DEFAULT_SCENE: &str = include_str!("default_scene.toml");

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    pub name: String,
    pub lattice: Lattice,
    /// Read the cloud from a `.vdb` instead of simulating it.
    pub input: Option<Input>,
    #[serde(default)]
    pub simulation: Simulation,
    #[serde(default)]
    pub atmosphere: Atmosphere,
    #[serde(default)]
    pub sources: Sources,
    /// Ground shape that decides where the ground heats most.
    pub terrain: Option<TerrainSettings>,
    /// A glTF scene whose camera, sun and terrain replace `[camera]`'s
    /// view, `[sun]` and `[terrain]`.
    pub gltf: Option<GltfScene>,
    /// Several clouds: each a lattice of its own (the `[lattice]` with these
    /// overrides) placed in world space, simulated alone, written to its own
    /// files (`NAME.vdb` → `NAME_<cloud>.vdb`). Empty: one cloud, `[lattice]`.
    #[serde(default)]
    pub clouds: Vec<Cloud>,
    #[serde(default)]
    pub lighting: Lighting,
    #[serde(default)]
    pub sun: Sun,
    #[serde(default)]
    pub sky: Sky,
    #[serde(default)]
    pub ground: Ground,
    #[serde(default)]
    pub camera: Camera,
    #[serde(default)]
    pub render: Render,
    #[serde(default)]
    pub output: Outputs,
    /// Folder the scene's relative paths are resolved against (not in the file).
    #[serde(skip)]
    pub base_dir: PathBuf,
}

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Lattice {
    /// Cells along x, y, z.
    pub size: [usize; 3],
    /// Edge of one cell in world units (metres in the default scene).
    pub voxel_size: f64,
    /// World position of the centre of cell (0, 0, 0).
    #[serde(default)]
    pub origin: [f64; 3],
    #[serde(default)]
    pub seed: u64,
}

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Cloud {
    /// Used in file names: letters, digits, `-` and `_`.
    pub name: String,
    /// World position of the centre of this cloud's cell (0, 0, 0).
    pub origin: [f64; 3],
    pub seed: Option<u64>,
    pub size: Option<[usize; 3]>,
}

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Input {
    pub vdb: PathBuf,
    #[serde(default = "default_density_name")]
    pub grid: String,
}

fn default_density_name() -> String {
    "density".into()
}

/// The names `simulation.effects` may list: the paper's CML effects
/// (section 4). Only the words: the run order, each effect's variables,
/// coefficients and step, and `ALL` and `name()` are the registry's
/// (`simulate::effects`); the order here is only that of serde's messages.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SimEffect {
    ViscosityPressure,
    Advection,
    VaporDiffusion,
    ThermalDiffusion,
    Buoyancy,
    PhaseTransition,
}

/// The simulation's settings. Coefficients are per step in lattice units
/// (velocity in cells per step); their stability bounds are checked when
/// the scene is read.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct Simulation {
    pub steps: usize,
    pub effects: Vec<SimEffect>,
    /// Seconds one step stands for (only to write velocity in world units per second).
    pub step_seconds: f64,
    /// k_v of eq 2 (0..=1).
    pub viscosity: f64,
    /// k_p of eq 2; its bound depends on k_v (von Neumann analysis, see simulate/velocity.rs).
    pub pressure: f64,
    /// k_wv of eq 4 (0..=1, or more with `substeps`).
    pub vapor_diffusion: f64,
    /// k_E of eq 5 (0..=1, or more with `substeps`).
    pub thermal_diffusion: f64,
    /// Upward acceleration per kelvin of potential-temperature excess over the
    /// ambient profile (cells/step²/K).
    pub buoyancy: f64,
    /// Downward acceleration per g/kg of cloud water (its weight).
    pub water_weight: f64,
    /// Fraction of the distance to saturation closed per step (0..=1).
    pub phase_rate: f64,
    /// Warming per g/kg of vapour condensed (K per g/kg; L/c_p ≈ 2.5).
    pub latent_heat: f64,
    /// Extinction σt per g/kg of cloud water, in 1/world-unit: `density = extinction · w_l`.
    pub extinction: f64,
    /// Split a diffusion coefficient above 1 into stable sub-steps instead of refusing it.
    pub substeps: bool,
    /// Write every k-th step as a numbered file (0: only the last step).
    pub write_every: usize,
}

impl Default for Simulation {
    fn default() -> Self {
        Simulation {
            steps: 0,
            effects: Vec::new(),
            step_seconds: 5.0,
            viscosity: 0.2,
            pressure: 0.1,
            vapor_diffusion: 0.05,
            thermal_diffusion: 0.05,
            buoyancy: 0.02,
            water_weight: 0.005,
            phase_rate: 0.5,
            latent_heat: 2.5,
            extinction: 0.05,
            substeps: false,
            write_every: 0,
        }
    }
}

/// The ambient atmosphere the cloud grows in. A temperature that falls with
/// height and a saturation that falls with temperature make rising moist air
/// condense at about one height: the flat cloud base.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct Atmosphere {
    /// Air temperature at z = 0, °C.
    pub ground_temperature: f64,
    /// Fall of the ambient temperature with height, K/km (6.5 is the standard atmosphere).
    pub lapse_rate: f64,
    /// Above this height (world units) the ambient lapse rate is `inversion_lapse_rate`.
    pub inversion_height: f64,
    pub inversion_lapse_rate: f64,
    /// Cooling of rising unsaturated air, K/km (dry adiabat).
    pub dry_lapse_rate: f64,
    /// Relative humidity of the ambient air at the ground and at the lattice top (0..=1).
    pub ground_humidity: f64,
    pub top_humidity: f64,
    /// World units per km (1000 for metres).
    pub units_per_km: f64,
}

impl Default for Atmosphere {
    fn default() -> Self {
        Atmosphere {
            ground_temperature: 20.0,
            lapse_rate: 6.5,
            inversion_height: 1600.0,
            inversion_lapse_rate: -4.0,
            dry_lapse_rate: 9.8,
            ground_humidity: 0.8,
            top_humidity: 0.3,
            units_per_km: 1000.0,
        }
    }
}

/// Heat and vapour entering from the ground as random bubbles.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct Sources {
    pub bubbles: usize,
    /// Bubble radius, world units.
    pub radius: f64,
    /// Bubble centres lie within this distance of the lattice's centre axis (world units).
    pub spread: f64,
    /// Heating at a bubble's centre, K per step.
    pub heat: f64,
    /// Vapour added at a bubble's centre, g/kg per step.
    pub vapor: f64,
    /// Chance per step that a bubble switches on or off.
    pub toggle: f64,
}

impl Default for Sources {
    fn default() -> Self {
        Sources { bubbles: 14, radius: 450.0, spread: 900.0, heat: 0.4, vapor: 0.2, toggle: 0.02 }
    }
}

/// A terrain under the lattice: a height map image (`.png`, grey 0..1 →
/// `base + scale·grey`, top row = +y edge) or a glTF/GLB mesh (world units,
/// Y-up converted to Z-up as Blender does).
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct TerrainSettings {
    pub path: PathBuf,
    #[serde(default)]
    pub base: f64,
    #[serde(default = "default_terrain_scale")]
    pub scale: f64,
    /// How much more the highest ground heats than the lowest (1: twice as much).
    #[serde(default = "default_elevation_gain")]
    pub elevation_gain: f64,
}

/// A glTF scene (`.gltf`/`.glb`, exported from Blender or written by
/// `cumulus run`) that supplies the view, the sun and the terrain.
///
/// - **Camera** (the first met walking the default scene's nodes): its
///   pose becomes `[camera]`'s `direction`, `up` and `centre`. Orthographic:
///   the view is `2·xmag` wide. Perspective (the preview is a parallel
///   view): the view is as wide as the camera sees at the distance of the
///   clouds' centre. `[camera]`'s image size and background stay.
/// - **Sun** (the first directional `KHR_lights_punctual` light): its
///   direction, colour and intensity ÷ 683 lux (Blender's exporter writes
///   strength × 683) replace `[sun]`.
/// - **Terrain**: every mesh of the default scene, read as
///   [`TerrainSettings`] with this path would read it.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct GltfScene {
    pub path: PathBuf,
    /// What to take; each listed part must be in the file. Default: every
    /// part the file has. After loading, what was taken.
    pub take: Option<Vec<GltfPart>>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum GltfPart {
    Camera,
    Sun,
    Terrain,
}

fn default_terrain_scale() -> f64 {
    500.0
}
fn default_elevation_gain() -> f64 {
    1.0
}

/// The lighting effects of section 5 plus sky and ground light.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum LightEffect {
    DirectSun,
    ForwardScattering,
    BackwardScattering,
    Sky,
    Ground,
}

impl LightEffect {
    pub const ALL: [LightEffect; 5] = [
        LightEffect::DirectSun,
        LightEffect::ForwardScattering,
        LightEffect::BackwardScattering,
        LightEffect::Sky,
        LightEffect::Ground,
    ];
    pub fn name(self) -> &'static str {
        match self {
            LightEffect::DirectSun => "direct_sun",
            LightEffect::ForwardScattering => "forward_scattering",
            LightEffect::BackwardScattering => "backward_scattering",
            LightEffect::Sky => "sky",
            LightEffect::Ground => "ground",
        }
    }
}

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Lighting {
    pub effects: Vec<LightEffect>,
    /// SH bands (1..=8); band count b stores b² coefficients per voxel.
    pub bands: usize,
    /// Single-scattering albedo of the cloud (0..=1).
    pub albedo: f64,
    /// Henyey–Greenstein asymmetry (-1 < g < 1).
    pub phase_g: f64,
    /// `fast` (the paper's one sweep) or `converged` (iterated to `tolerance`).
    #[serde(default)]
    pub mode: LightMode,
    /// Sample directions per voxel (eq 19's N).
    #[serde(default = "default_directions")]
    pub directions: usize,
    /// Converged mode: stop when the estimated relative error is below this.
    #[serde(default = "default_tolerance")]
    pub tolerance: f64,
    #[serde(default = "default_max_iterations")]
    pub max_iterations: usize,
    /// Voxels with σt above this (1/world-unit) get SH grids (active voxels).
    #[serde(default = "default_threshold")]
    pub threshold: f64,
    /// Converged mode: write a result that did not reach `tolerance`
    /// (recorded as `light_converged = false`) instead of refusing it.
    #[serde(default)]
    pub allow_unconverged: bool,
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize, Serialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum LightMode {
    #[default]
    Fast,
    Converged,
}

impl LightMode {
    pub fn name(self) -> &'static str {
        match self {
            LightMode::Fast => "fast",
            LightMode::Converged => "converged",
        }
    }
}

fn default_directions() -> usize {
    64
}
fn default_tolerance() -> f64 {
    1e-3
}
fn default_max_iterations() -> usize {
    200
}
fn default_threshold() -> f64 {
    1e-4
}

impl Default for Lighting {
    fn default() -> Self {
        Lighting {
            effects: Vec::new(),
            bands: 3,
            albedo: 0.9,
            phase_g: 0.8,
            mode: LightMode::Fast,
            directions: default_directions(),
            tolerance: default_tolerance(),
            max_iterations: default_max_iterations(),
            threshold: default_threshold(),
            allow_unconverged: false,
        }
    }
}

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Sun {
    /// Direction from the scene towards the sun (normalised on use).
    pub direction: [f64; 3],
    /// Linear RGB colour, multiplied by `intensity` (irradiance, W/m²-like units).
    pub color: [f64; 3],
    pub intensity: f64,
}

impl Default for Sun {
    fn default() -> Self {
        Sun { direction: [0.3, 0.2, 1.0], color: [1.0, 1.0, 1.0], intensity: 1.0 }
    }
}

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Sky {
    /// Radiance at the zenith and at the horizon (linear RGB); equal for a uniform sky.
    pub zenith: [f64; 3],
    pub horizon: [f64; 3],
}

impl Default for Sky {
    fn default() -> Self {
        Sky { zenith: [0.1, 0.15, 0.3], horizon: [0.3, 0.35, 0.4] }
    }
}

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Ground {
    /// Lambertian albedo of the ground plane z = lattice origin z.
    pub albedo: f64,
}

impl Default for Ground {
    fn default() -> Self {
        Ground { albedo: 0.3 }
    }
}

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Camera {
    /// Direction the camera looks along (parallel projection).
    pub direction: [f64; 3],
    pub up: [f64; 3],
    /// Image size in pixels.
    pub image: [usize; 2],
    /// Width of the view in world units; 0 frames the lattice.
    #[serde(default)]
    pub width: f64,
    /// A world point the view's central ray passes through; default: the
    /// clouds' centre.
    #[serde(default)]
    pub centre: Option<[f64; 3]>,
    /// Linear RGB behind the cloud.
    #[serde(default)]
    pub background: [f64; 3],
}

impl Default for Camera {
    fn default() -> Self {
        Camera {
            direction: [0.0, 1.0, 0.0],
            up: [0.0, 0.0, 1.0],
            image: [256, 256],
            width: 0.0,
            centre: None,
            background: [0.0; 3],
        }
    }
}

/// Grids a `.vdb` output can hold.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum OutputGrid {
    Density,
    Vapor,
    Temperature,
    Velocity,
    /// All SH coefficient grids `sh_<k>`.
    Sh,
}

impl OutputGrid {
    pub fn name(self) -> &'static str {
        match self {
            OutputGrid::Density => "density",
            OutputGrid::Vapor => "vapor",
            OutputGrid::Temperature => "temperature",
            OutputGrid::Velocity => "velocity",
            OutputGrid::Sh => "sh",
        }
    }
}

#[derive(Clone, Debug, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Outputs {
    #[serde(default)]
    pub vdb: Vec<VdbOutput>,
    #[serde(default)]
    pub preview: Vec<PreviewOutput>,
    pub report: Option<ReportOutput>,
    /// The scene as glTF: the preview's camera, the sun, a node per cloud.
    pub gltf: Option<ReportOutput>,
}

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct VdbOutput {
    pub path: PathBuf,
    pub grids: Vec<OutputGrid>,
    #[serde(default)]
    pub half: bool,
}

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct PreviewOutput {
    /// `.png` (tone-mapped) or `.exr` (linear).
    pub path: PathBuf,
    /// More than 1: an orbit about the vertical axis, numbered files
    /// (`NAME_0000.png`, ...).
    #[serde(default = "one")]
    pub frames: usize,
    /// `fourier` (the preview) or `reference` (ray-marched, exact
    /// transmittance; slow).
    #[serde(default)]
    pub renderer: Renderer,
}

fn one() -> usize {
    1
}
fn two() -> usize {
    2
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize, Serialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Renderer {
    #[default]
    Fourier,
    Reference,
}

/// What stands in for the transmittance to the eye in the Fourier preview.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize, Serialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum DepthCue {
    /// The paper's ψ(η): the mean transmittance of a layer of the cloud's mean chord.
    #[default]
    Psi,
    /// Totsuka & Levoy's linear depth cue (`render.cue_strength`).
    Linear,
    /// None: X-ray emission.
    None,
}

/// The Fourier preview's settings.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Render {
    #[serde(default = "default_interpolation")]
    pub interpolation: crate::render::spectrum::Interpolation,
    /// Zero padding of the spectra: 1 or 2 (8× the memory, and no ghosts
    /// of the cloud's periodic copies in oblique views).
    #[serde(default = "two")]
    pub padding: usize,
    /// Divide the volume by the interpolation kernel's roll-off first
    /// (brightens the box's border, but also the copies of the volume the
    /// slice sees beyond it: off unless the cloud leaves the border clear).
    #[serde(default)]
    pub premultiply: bool,
    #[serde(default)]
    pub depth: DepthCue,
    /// Linear cue: weight 1 at the cloud's front, 1 − strength at its back.
    #[serde(default = "default_cue_strength")]
    pub cue_strength: f64,
    /// PNG only: linear radiance is multiplied by this before tone mapping.
    #[serde(default = "default_exposure")]
    pub exposure: f64,
}

fn default_interpolation() -> crate::render::spectrum::Interpolation {
    crate::render::spectrum::Interpolation::Tricubic
}
fn default_cue_strength() -> f64 {
    0.5
}
fn default_exposure() -> f64 {
    1.0
}

impl Default for Render {
    fn default() -> Self {
        Render {
            interpolation: default_interpolation(),
            padding: 2,
            premultiply: false,
            depth: DepthCue::Psi,
            cue_strength: default_cue_strength(),
            exposure: default_exposure(),
        }
    }
}

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ReportOutput {
    pub path: PathBuf,
}

impl Scene {
    /// Reads and validates a scene file; relative paths in it are resolved
    /// against the file's folder.
    pub fn load(path: &Path) -> Result<Scene> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading scene {}", path.display()))?;
        let base = path.parent().map(Path::to_path_buf).unwrap_or_default();
        Scene::parse(&text, base).with_context(|| format!("scene {}", path.display()))
    }

    /// The built-in scene; its outputs go to the current folder.
    pub fn default_scene() -> Scene {
        Scene::parse(DEFAULT_SCENE, PathBuf::from(".")).expect("the built-in scene is valid")
    }

    pub fn parse(text: &str, base_dir: PathBuf) -> Result<Scene> {
        // toml's own errors already name the key, line and column.
        let mut scene: Scene = toml::from_str(text).map_err(|e| anyhow!("{e}"))?;
        scene.base_dir = base_dir;
        scene.validate().map_err(|(key, msg)| anyhow!("{}{key}: {msg}", location(text, &key)))?;
        scene.take_from_gltf().map_err(|e| anyhow!("{}{e:#}", location(text, "gltf.path")))?;
        Ok(scene)
    }

    /// Replaces the view, sun and terrain by `[gltf]`'s (see [`GltfScene`]).
    fn take_from_gltf(&mut self) -> Result<()> {
        let Some(g) = &self.gltf else { return Ok(()) };
        let path = self.resolve(&g.path);
        let found = crate::glb::read(&path)?;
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
                crate::glb::Projection::Orthographic { xmag, .. } => 2.0 * xmag,
                crate::glb::Projection::Perspective { yfov, aspect } => {
                    let centres: Vec<glam::DVec3> = self
                        .per_cloud()
                        .iter()
                        .map(|(_, s)| {
                            let l = &s.lattice;
                            let size = glam::DVec3::from_array(l.size.map(|n| n as f64 - 1.0));
                            glam::DVec3::from_array(l.origin) + size * (l.voxel_size / 2.0)
                        })
                        .collect();
                    let centre = centres.iter().sum::<glam::DVec3>() / centres.len() as f64;
                    let distance = (centre - c.position).dot(c.forward);
                    if !(distance > 0.0) {
                        bail!(
                            "{}: camera {:?} looks away from the clouds (their centre is {:.1} behind it)",
                            path.display(),
                            c.name,
                            -distance
                        );
                    }
                    let [w, h] = self.camera.image;
                    let aspect = aspect.unwrap_or(w as f64 / h as f64);
                    2.0 * distance * (yfov / 2.0).tan() * aspect
                }
            };
            if !(width.is_finite() && width > 0.0) {
                bail!("{}: camera {:?} gives a view {width} wide", path.display(), c.name);
            }
            let cam = &mut self.camera;
            cam.width = width;
            cam.direction = c.forward.to_array();
            cam.up = c.up.to_array();
            cam.centre = Some(c.position.to_array());
        }
        if let Some(sun) = found.sun.as_ref().filter(|_| take.contains(&GltfPart::Sun)) {
            self.sun = Sun { direction: sun.towards.to_array(), color: sun.color, intensity: sun.irradiance };
        }
        if take.contains(&GltfPart::Terrain) {
            if self.terrain.is_some() {
                bail!(
                    "{}: the terrain is given twice, by [terrain] and by this file's meshes; drop one (or leave \"terrain\" out of gltf.take)",
                    path.display()
                );
            }
            self.terrain = Some(TerrainSettings {
                path: g.path.clone(),
                base: 0.0,
                scale: default_terrain_scale(),
                elevation_gain: default_elevation_gain(),
            });
        }
        self.gltf.as_mut().expect("checked above").take = Some(take);
        Ok(())
    }

    /// One scene per cloud, each with its lattice in place of `[lattice]`,
    /// and the cloud's name (None for a scene without `[[clouds]]`).
    pub fn per_cloud(&self) -> Vec<(Option<String>, Scene)> {
        if self.clouds.is_empty() {
            return vec![(None, self.clone())];
        }
        self.clouds
            .iter()
            .map(|c| {
                let mut s = self.clone();
                s.clouds.clear();
                s.lattice.origin = c.origin;
                s.lattice.seed = c.seed.unwrap_or(self.lattice.seed);
                s.lattice.size = c.size.unwrap_or(self.lattice.size);
                (Some(c.name.clone()), s)
            })
            .collect()
    }

    /// Drops the outputs that need more than the simulation (SH grids,
    /// previews), for `cumulus simulate`.
    pub fn simulation_outputs_only(&mut self) {
        self.output.preview.clear();
        for out in &mut self.output.vdb {
            out.grids.retain(|g| *g != OutputGrid::Sh);
        }
        self.output.vdb.retain(|o| !o.grids.is_empty());
    }

    /// A scene path resolved against the scene's folder.
    pub fn resolve(&self, path: &Path) -> PathBuf {
        if path.is_absolute() {
            path.to_path_buf()
        } else {
            self.base_dir.join(path)
        }
    }

    /// The range checks of [`Scene::load`], for a scene changed after loading
    /// (e.g. by command-line options); the error names the key.
    pub fn validate_values(&self) -> Result<()> {
        self.validate().map_err(|(key, msg)| anyhow!("{key}: {msg}"))
    }

    /// Range checks serde cannot express; the error names the key (dotted path).
    ///
    /// Every number a scene carries is bounded here, before any work: sizes
    /// and counts that drive allocation or time have stated limits (see the
    /// `MAX_*` constants), and every real number is finite and small enough
    /// that it and the positions, products and f32 casts made from it stay
    /// finite.
    fn validate(&self) -> std::result::Result<(), (String, String)> {
        let err = |key: &str, msg: String| Err((key.to_string(), msg));
        let l = &self.lattice;
        let sizes = |key: &str, size: [usize; 3]| -> std::result::Result<(), (String, String)> {
            if size.iter().any(|&n| n == 0 || n > MAX_LATTICE_AXIS) {
                return err(
                    key,
                    format!("every size must be between 1 and {MAX_LATTICE_AXIS}, got {size:?}"),
                );
            }
            Ok(())
        };
        sizes("lattice.size", l.size)?;
        if !(l.voxel_size.is_finite() && l.voxel_size > 0.0) {
            return err("lattice.voxel_size", format!("must be a positive number, got {}", l.voxel_size));
        }
        if !(VOXEL_SIZE_RANGE.0..=VOXEL_SIZE_RANGE.1).contains(&l.voxel_size) {
            return err(
                "lattice.voxel_size",
                format!(
                    "must be between {:e} and {:e} world units, got {:e}",
                    VOXEL_SIZE_RANGE.0, VOXEL_SIZE_RANGE.1, l.voxel_size
                ),
            );
        }
        placed("lattice.origin", l.origin, l.size, l.voxel_size)?;
        let mut names = std::collections::BTreeSet::new();
        for (n, c) in self.clouds.iter().enumerate() {
            let ok = !c.name.is_empty()
                && c.name.chars().all(|ch| ch.is_ascii_alphanumeric() || ch == '-' || ch == '_');
            if !ok || !names.insert(c.name.as_str()) {
                return err(
                    &format!("clouds.{n}.name"),
                    format!("{:?} must be unique, non-empty letters, digits, - or _", c.name),
                );
            }
            if let Some(s) = c.size {
                sizes(&format!("clouds.{n}.size"), s)?;
            }
            placed(&format!("clouds.{n}.origin"), c.origin, c.size.unwrap_or(l.size), l.voxel_size)?;
        }
        if self.clouds.len() > MAX_CLOUDS {
            return err("clouds", format!("at most {MAX_CLOUDS} clouds, got {}", self.clouds.len()));
        }
        let sim = &self.simulation;
        let unit = |key: &str, v: f64| -> std::result::Result<(), (String, String)> {
            if (0.0..=1.0).contains(&v) {
                Ok(())
            } else {
                err(key, format!("must be between 0 and 1, got {v}"))
            }
        };
        // A non-negative number at most `max`.
        let upto = |key: &str, v: f64, max: f64| -> std::result::Result<(), (String, String)> {
            if v.is_finite() && v >= 0.0 && v <= max {
                Ok(())
            } else {
                err(key, format!("must be a number between 0 and {max:e}, got {v}"))
            }
        };
        let within = |key: &str, v: f64, max: f64| -> std::result::Result<(), (String, String)> {
            if v.is_finite() && v.abs() <= max {
                Ok(())
            } else {
                err(key, format!("must be a number between {:e} and {max:e}, got {v}", -max))
            }
        };
        if sim.steps > MAX_STEPS {
            return err("simulation.steps", format!("must be at most {MAX_STEPS}, got {}", sim.steps));
        }
        if sim.write_every > 0 && sim.steps / sim.write_every > MAX_FILES {
            return err(
                "simulation.write_every",
                format!(
                    "{} steps written every {} step(s) would write {} numbered files per output; at most {MAX_FILES}",
                    sim.steps,
                    sim.write_every,
                    sim.steps / sim.write_every
                ),
            );
        }
        unit("simulation.viscosity", sim.viscosity)?;
        unit("simulation.phase_rate", sim.phase_rate)?;
        for (key, v) in [
            ("simulation.vapor_diffusion", sim.vapor_diffusion),
            ("simulation.thermal_diffusion", sim.thermal_diffusion),
        ] {
            if sim.substeps {
                // One sub-step per unit of the coefficient: this bounds the time.
                upto(key, v, MAX_SUBSTEPS as f64)?;
            } else if !(0.0..=1.0).contains(&v) {
                return err(key, format!("{v} is past the stability bound 1 of explicit diffusion (set simulation.substeps = true to split it into stable sub-steps)"));
            }
        }
        for (key, v) in [
            ("simulation.pressure", sim.pressure),
            ("simulation.buoyancy", sim.buoyancy),
            ("simulation.water_weight", sim.water_weight),
            ("simulation.latent_heat", sim.latent_heat),
        ] {
            upto(key, v, MAX_COEFFICIENT)?;
        }
        upto("simulation.extinction", sim.extinction, MAX_EXTINCTION)?;
        if !(sim.step_seconds.is_finite() && sim.step_seconds >= 1e-6 && sim.step_seconds <= 1e9) {
            return err(
                "simulation.step_seconds",
                format!("must be between 1e-6 and 1e9, got {}", sim.step_seconds),
            );
        }
        // One amplification scan decides; the bound (a bisection of 30 scans,
        // 0.15 s unoptimised) is only worked out for the message.
        if sim.pressure > 0.0
            && crate::simulate::velocity::max_amplification(sim.viscosity, sim.pressure) > 1.0 + 1e-9
        {
            let bound = crate::simulate::velocity::max_stable_pressure(sim.viscosity);
            {
                return err(
                    "simulation.pressure",
                    format!("{} is past the stability bound {bound:.4} for viscosity = {} (von Neumann analysis of eq 2)", sim.pressure, sim.viscosity),
                );
            }
        }
        let atm = &self.atmosphere;
        unit("atmosphere.ground_humidity", atm.ground_humidity)?;
        unit("atmosphere.top_humidity", atm.top_humidity)?;
        within("atmosphere.ground_temperature", atm.ground_temperature, 1e3)?;
        within("atmosphere.lapse_rate", atm.lapse_rate, MAX_LAPSE_RATE)?;
        within("atmosphere.inversion_lapse_rate", atm.inversion_lapse_rate, MAX_LAPSE_RATE)?;
        within("atmosphere.dry_lapse_rate", atm.dry_lapse_rate, MAX_LAPSE_RATE)?;
        within("atmosphere.inversion_height", atm.inversion_height, MAX_LENGTH)?;
        if !(atm.units_per_km.is_finite() && atm.units_per_km >= 1e-6 && atm.units_per_km <= 1e12) {
            return err(
                "atmosphere.units_per_km",
                format!("must be between 1e-6 and 1e12, got {}", atm.units_per_km),
            );
        }
        if !(-60.0..=60.0).contains(&atm.ground_temperature) {
            return err(
                "atmosphere.ground_temperature",
                format!("must be between -60 and 60 °C, got {}", atm.ground_temperature),
            );
        }
        // The saturation curve A·exp(−B/(T + C)) has a pole at T = −237 °C
        // (past it saturation overflows), and the state is f32: the ambient
        // air must stay above −150 °C over every lattice's heights. Hot air
        // is only unphysical, not a numerical hazard: its bound is loose.
        for (name, s) in self.per_cloud() {
            let l = &s.lattice;
            let heights = [l.origin[2], l.origin[2] + l.voxel_size * (l.size[2] - 1) as f64];
            let p = crate::simulate::atmosphere::Profile::new(atm, heights.into_iter());
            for (z, (theta, dry)) in heights.iter().zip(p.theta.iter().zip(&p.dry_offset)) {
                let t = theta - dry;
                if !(t.is_finite() && (-150.0..=1e4).contains(&t) && theta.abs() <= 1e6) {
                    let at = name.as_ref().map_or(String::new(), |n| format!(" of cloud '{n}'"));
                    return err(
                        "atmosphere.lapse_rate",
                        format!(
                            "the ambient air at height {z}{at} would be {t:.1} °C (potential temperature {theta:.1} °C); \
                             keep it within -150..=10000 °C (atmosphere.lapse_rate, inversion_height, inversion_lapse_rate, \
                             dry_lapse_rate and units_per_km set it)"
                        ),
                    );
                }
            }
        }
        let src = &self.sources;
        if src.bubbles > MAX_BUBBLES {
            return err("sources.bubbles", format!("must be at most {MAX_BUBBLES}, got {}", src.bubbles));
        }
        unit("sources.toggle", src.toggle)?;
        upto("sources.radius", src.radius, MAX_LENGTH)?;
        upto("sources.spread", src.spread, MAX_LENGTH)?;
        upto("sources.heat", src.heat, MAX_SOURCE)?;
        upto("sources.vapor", src.vapor, MAX_SOURCE)?;
        if let Some(t) = &self.terrain {
            within("terrain.base", t.base, MAX_LENGTH)?;
            within("terrain.scale", t.scale, MAX_LENGTH)?;
            within("terrain.elevation_gain", t.elevation_gain, MAX_COEFFICIENT)?;
        }
        let lt = &self.lighting;
        if !(1..=8).contains(&lt.bands) {
            return err("lighting.bands", format!("must be between 1 and 8, got {}", lt.bands));
        }
        if !(0.0..=1.0).contains(&lt.albedo) {
            return err("lighting.albedo", format!("must be between 0 and 1, got {}", lt.albedo));
        }
        if !(lt.phase_g > -1.0 && lt.phase_g < 1.0) {
            return err("lighting.phase_g", format!("must be strictly between -1 and 1, got {}", lt.phase_g));
        }
        if !(6..=4096).contains(&lt.directions) {
            return err("lighting.directions", format!("must be between 6 and 4096, got {}", lt.directions));
        }
        if !(lt.tolerance >= 1e-9 && lt.tolerance < 1.0) {
            return err(
                "lighting.tolerance",
                format!("must be at least 1e-9 and below 1, got {}", lt.tolerance),
            );
        }
        if !(1..=MAX_ITERATIONS).contains(&lt.max_iterations) {
            return err(
                "lighting.max_iterations",
                format!("must be between 1 and {MAX_ITERATIONS}, got {}", lt.max_iterations),
            );
        }
        upto("lighting.threshold", lt.threshold, MAX_EXTINCTION)?;
        if let Err(msg) = direction(self.sun.direction) {
            return err("sun.direction", msg);
        }
        for (key, c) in [
            ("sun.color", self.sun.color),
            ("sky.zenith", self.sky.zenith),
            ("sky.horizon", self.sky.horizon),
            ("camera.background", self.camera.background),
        ] {
            if !c.iter().all(|v| v.is_finite() && *v >= 0.0 && *v <= MAX_LIGHT) {
                return err(key, format!("colours must be between 0 and {MAX_LIGHT:e}, got {c:?}"));
            }
        }
        upto("sun.intensity", self.sun.intensity, MAX_LIGHT)?;
        if !(0.0..=1.0).contains(&self.ground.albedo) {
            return err("ground.albedo", format!("must be between 0 and 1, got {}", self.ground.albedo));
        }
        let c = &self.camera;
        if let Err(msg) = direction(c.direction) {
            return err("camera.direction", msg);
        }
        if direction(c.up).is_err() || parallel(c.direction, c.up) {
            return err(
                "camera.up",
                "must be a finite non-zero vector (largest component between 1e-18 and 1e18), not parallel to camera.direction".into(),
            );
        }
        if c.image.iter().any(|&n| n == 0 || n > MAX_IMAGE_SIDE) {
            return err(
                "camera.image",
                format!("sizes must be between 1 and {MAX_IMAGE_SIDE}, got {:?}", c.image),
            );
        }
        upto("camera.width", c.width, MAX_LENGTH)?;
        if let Some(centre) = c.centre {
            if !centre.iter().all(|v| v.is_finite() && v.abs() <= MAX_LENGTH) {
                return err(
                    "camera.centre",
                    format!("must be finite, within ±{MAX_LENGTH:e}, got {centre:?}"),
                );
            }
        }
        for (n, out) in self.output.vdb.iter().enumerate() {
            if out.grids.is_empty() {
                return err(&format!("output.vdb.{n}.grids"), "lists no grid".into());
            }
        }
        for (n, out) in self.output.preview.iter().enumerate() {
            let ext = out.path.extension().and_then(|e| e.to_str()).unwrap_or("");
            if !matches!(ext, "png" | "exr") {
                return err(
                    &format!("output.preview.{n}.path"),
                    format!("must end in .png or .exr, got {:?}", out.path),
                );
            }
            if !(1..=MAX_FRAMES).contains(&out.frames) {
                return err(
                    &format!("output.preview.{n}.frames"),
                    format!("must be between 1 and {MAX_FRAMES}, got {}", out.frames),
                );
            }
        }
        let r = &self.render;
        if !(1..=2).contains(&r.padding) {
            return err("render.padding", format!("must be 1 or 2, got {}", r.padding));
        }
        if !(0.0..=1.0).contains(&r.cue_strength) {
            return err("render.cue_strength", format!("must be within 0..=1, got {}", r.cue_strength));
        }
        if !(r.exposure.is_finite() && r.exposure >= 1e-9 && r.exposure <= 1e9) {
            return err("render.exposure", format!("must be between 1e-9 and 1e9, got {}", r.exposure));
        }
        Ok(())
    }
}

/// Cells per lattice axis (2^20, as far as f32 positions resolve voxels:
/// [`MAX_VOXELS_FROM_ZERO`]). What fits is the plan's memory check; an axis
/// past this is a typo, not a lattice.
pub const MAX_LATTICE_AXIS: usize = 1 << 20;
/// World units per voxel. Past either end f32 positions, σt·h and the
/// grid transform lose their meaning.
pub const VOXEL_SIZE_RANGE: (f64, f64) = (1e-6, 1e9);
/// How far (in voxels) a lattice may lie from world 0: f32 positions there
/// still resolve 1/16 of a voxel (2^24 / 2^20).
pub const MAX_VOXELS_FROM_ZERO: f64 = (1u64 << 20) as f64;
pub const MAX_CLOUDS: usize = 1024;
/// Simulation steps (time: the default's 300 steps take ~20 s at 128×128×64).
pub const MAX_STEPS: usize = 100_000;
/// Numbered files one output may write (`simulation.write_every`).
pub const MAX_FILES: usize = 10_000;
/// Diffusion sub-steps per step with `simulation.substeps`.
pub const MAX_SUBSTEPS: usize = 100;
/// Ground bubbles: each one touches up to its disc's cells every step.
pub const MAX_BUBBLES: usize = 10_000;
/// Frames of one preview orbit (one minute at 60 fps).
pub const MAX_FRAMES: usize = 3600;
pub const MAX_IMAGE_SIDE: usize = 16384;
pub const MAX_ITERATIONS: usize = 100_000;
/// Per-step CML coefficients (stable ones are below 1; this only keeps the
/// f32 state finite long enough for the simulation's own check to name
/// the cell that blows up).
pub const MAX_COEFFICIENT: f64 = 1e6;
/// Heat (K) and vapour (g/kg) a bubble adds per step.
pub const MAX_SOURCE: f64 = 1e3;
/// σt per g/kg and thresholds on σt (1/world-unit): f32 holds σt up to
/// 3e38, so this leaves room for the cloud water it multiplies.
pub const MAX_EXTINCTION: f64 = 1e30;
/// Lengths in world units (radii, heights, view widths, positions).
pub const MAX_LENGTH: f64 = 1e15;
/// Colours and intensities (their product is taken in f32).
pub const MAX_LIGHT: f64 = 1e9;
/// |lapse rate| in K per km.
pub const MAX_LAPSE_RATE: f64 = 100.0;

/// A lattice placed at `origin` must keep every voxel centre representable:
/// its far corner within [`MAX_VOXELS_FROM_ZERO`] voxels of world 0.
fn placed(
    key: &str,
    origin: [f64; 3],
    size: [usize; 3],
    voxel_size: f64,
) -> std::result::Result<(), (String, String)> {
    if !origin.iter().all(|v| v.is_finite()) {
        return Err((key.into(), format!("must be finite, got {origin:?}")));
    }
    let far = (0..3).map(|a| origin[a].abs() + voxel_size * (size[a] - 1) as f64).fold(0.0, f64::max);
    if far > MAX_VOXELS_FROM_ZERO * voxel_size {
        return Err((
            key.into(),
            format!(
                "{origin:?} puts the lattice {:.3e} voxels from world 0; at most {MAX_VOXELS_FROM_ZERO:e} (f32 positions must still tell its voxels apart): move the origin closer or use larger voxels",
                far / voxel_size
            ),
        ));
    }
    Ok(())
}

/// A direction whose f32 form can be normalised: finite, non-zero, its
/// largest component within 1e-18..=1e18 (squares stay within f32).
fn direction(v: [f64; 3]) -> std::result::Result<(), String> {
    let largest = v.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    if nonzero_finite(v) && (1e-18..=1e18).contains(&largest) {
        Ok(())
    } else {
        Err(format!(
            "must be a finite, non-zero vector with its largest component between 1e-18 and 1e18, got {v:?}"
        ))
    }
}

fn nonzero_finite(v: [f64; 3]) -> bool {
    v.iter().all(|x| x.is_finite()) && v.iter().any(|x| *x != 0.0)
}

fn parallel(a: [f64; 3], b: [f64; 3]) -> bool {
    let c = [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
    let n = |v: [f64; 3]| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    n(c) <= 1e-9 * n(a) * n(b)
}

/// "line N, key K: " for a dotted key path (numbers index arrays of
/// tables), found through toml_edit's spans.
fn location(text: &str, key: &str) -> String {
    use toml_edit::{Item, Table};
    enum Node<'a> {
        Item(&'a Item),
        Table(&'a Table),
    }
    let line = (|| {
        let doc = toml_edit::ImDocument::parse(text).ok()?;
        let mut node = Node::Table(doc.as_table());
        for part in key.split('.') {
            node = match (node, part.parse::<usize>()) {
                (Node::Item(item), Ok(n)) => Node::Table(item.as_array_of_tables()?.get(n)?),
                (Node::Item(item), Err(_)) => Node::Item(item.get(part)?),
                (Node::Table(table), _) => Node::Item(table.get(part)?),
            };
        }
        let span = match node {
            Node::Item(item) => item.span()?,
            Node::Table(table) => table.span()?,
        };
        Some(text[..span.start].matches('\n').count() + 1)
    })();
    match line {
        Some(n) => format!("line {n}, key {key}: "),
        None => format!("key {key}: "),
    }
}
