//! Scene files: what to simulate, how to light and view it, and what to write.
//!
//! A scene is TOML. Unknown keys, wrong types and out-of-range values are
//! errors naming the key and its line. [`DEFAULT_SCENE`] is built into the
//! binary so that `cumulus run` works with no argument.
//!
//! This module is the scene's data and its checks only, and imports no
//! stage and no glTF code: the stages read their settings from it.
//!
//! - here: the types, their defaults, parsing ([`Scene::from_toml`]) and the
//!   bounds every value is held to (the `MAX_*` constants);
//! - [`effects`]: each simulation effect's keys, defaults and bounds, one
//!   file per effect, flattened into `[simulation]`;
//! - [`validate`](Scene::validate_values): the range checks;
//! - [`stability`]: the CML's stability bounds the checks rely on.
//!
//! A scene file is read by `Scene::load` / `Scene::parse`, which also take
//! a `[gltf]` shot's camera, sun and terrain; they live with the glTF
//! reader, in `gltf/shot.rs`.

pub mod effects;
mod exact;
pub mod library;
pub mod stability;
mod validate;

use crate::grid::names;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{anyhow, Result};
use serde::{Deserialize, Serialize};

use crate::grid::frame::{Frame, FrameChoice, Units, Up};
use crate::grid::NanoValues;
pub use effects::{AdvectionScheme, AdvectionTrace, MAX_PROJECTION_ITERATIONS, MAX_SUBSTEPS, MAX_VORTICITY};

/// The built-in scene (`cumulus run` with no argument; `cumulus scene` prints it).
pub const DEFAULT_SCENE: &str = include_str!("default.toml");

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    pub name: String,
    pub lattice: Lattice,
    /// Read the cloud from a `.vdb` instead of simulating it.
    pub input: Option<Input>,
    #[serde(default)]
    pub simulation: SimulationSettings,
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
    pub clouds: Vec<CloudPlacement>,
    /// Many varied clouds from this scene (`library`): asset packs, training sets.
    pub library: Option<library::Library>,
    /// Detail finer than the lattice, added to the density before it is
    /// lit and exported (the detail stage; absent: none).
    pub detail: Option<Detail>,
    #[serde(default)]
    pub lighting: Lighting,
    #[serde(default)]
    pub sun: Sun,
    #[serde(default)]
    pub sky: Sky,
    #[serde(default)]
    pub ground: Ground,
    #[serde(default)]
    pub camera: CameraSettings,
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
    #[serde(deserialize_with = "exact::array")]
    pub size: [usize; 3],
    /// Edge of one cell in world units (metres in the default scene).
    pub voxel_size: f64,
    /// World position of the centre of cell (0, 0, 0).
    #[serde(default, deserialize_with = "exact::array")]
    pub origin: [f64; 3],
    #[serde(default)]
    pub seed: u64,
}

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct CloudPlacement {
    /// Used in file names: letters, digits, `-` and `_`.
    pub name: String,
    /// World position of the centre of this cloud's cell (0, 0, 0).
    #[serde(deserialize_with = "exact::array")]
    pub origin: [f64; 3],
    pub seed: Option<u64>,
    #[serde(default, deserialize_with = "exact::option")]
    pub size: Option<[usize; 3]>,
}

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Input {
    pub vdb: PathBuf,
    #[serde(default = "default_density_name")]
    pub grid: String,
    /// The file's up axis (`y` for Houdini's, Maya's, Unity's files); it is
    /// stood upright. Absent: what the file records, else `z`.
    pub up: Option<Up>,
    /// The file's world unit (`m`, `cm`, … or metres per unit). Absent:
    /// what the file records, else metres.
    pub units: Option<Units>,
    /// σt per file unit = `density_scale` × the file's density (for 0–1 fogs).
    pub density_scale: Option<f64>,
}

impl Input {
    /// Grid `grid` of `vdb` in the frame the file records.
    pub fn new(vdb: PathBuf, grid: &str) -> Input {
        Input { vdb, grid: grid.into(), up: None, units: None, density_scale: None }
    }
    pub fn frame(&self) -> FrameChoice {
        FrameChoice { up: self.up, units: self.units, density_scale: self.density_scale }
    }
}

fn default_density_name() -> String {
    names::DENSITY.into()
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
    /// Extra mixing of vapour and heat inside the boundary layer.
    BoundaryLayerMixing,
    Buoyancy,
    /// Nudges each layer's mean horizontal velocity towards `[atmosphere] wind`.
    Wind,
    PhaseTransition,
    VorticityConfinement,
    PressureProjection,
}

/// What the lattice's four side faces are (`simulation.boundaries`); the
/// ground and the top are always walls.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Boundaries {
    /// No flow through them (zero normal velocity, zero flux).
    #[default]
    Walls,
    /// Each side continues at the opposite one.
    Periodic,
    /// Air passes (pressure 0 outside; the velocity's normal gradient is 0).
    Open,
}

impl Boundaries {
    pub fn name(self) -> &'static str {
        match self {
            Boundaries::Walls => "walls",
            Boundaries::Periodic => "periodic",
            Boundaries::Open => "open",
        }
    }
}

/// The simulation's settings: the run's own keys here, each effect's
/// coefficients in its file of [`effects`] (flattened, so `[simulation]`
/// is one table). Coefficients are per step in lattice units (velocity in
/// cells per step); their stability bounds are checked when the scene is
/// read.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(default)]
pub struct SimulationSettings {
    pub steps: usize,
    pub effects: Vec<SimEffect>,
    /// Seconds one step stands for (only to write velocity in world units per second).
    pub step_seconds: f64,
    /// Extinction σt per g/kg of cloud water, in 1/world-unit: `density = extinction · w_l`.
    pub extinction: f64,
    /// Write every k-th step as a numbered file (0: only the last step).
    pub write_every: usize,
    /// The lattice's side faces (the ground and the top are walls).
    pub boundaries: Boundaries,
    /// Each effect's coefficients.
    #[serde(flatten)]
    pub effect: effects::Effects,
    /// The table's keys (the effects' too): those no part reads are refused
    /// by the checks with the list of known ones (`deny_unknown_fields`
    /// does not work beside `flatten`).
    #[serde(flatten, skip_serializing)]
    pub unknown: BTreeMap<String, toml::Value>,
}

impl SimulationSettings {
    /// The keys of `[simulation]` that are the run's own, not an effect's.
    pub const KEYS: [&'static str; 6] =
        ["steps", "effects", "step_seconds", "extinction", "write_every", "boundaries"];
}

impl Default for SimulationSettings {
    fn default() -> Self {
        SimulationSettings {
            steps: 0,
            effects: Vec::new(),
            step_seconds: 5.0,
            extinction: 0.05,
            write_every: 0,
            boundaries: Boundaries::Walls,
            effect: effects::Effects::default(),
            unknown: BTreeMap::new(),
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
    /// The wind by height, `[height, speed, direction]` rows: world height,
    /// world units per second, degrees the wind blows *from*, clockwise from
    /// +y (north; 270 blows towards +x). Heights increase; the components are
    /// interpolated linearly between rows and held beyond them
    /// (docs/conventions.md, Wind). Empty: no wind. Only the `wind` effect
    /// reads it.
    #[serde(deserialize_with = "exact::rows")]
    pub wind: Vec<[f64; 3]>,
}

impl Atmosphere {
    /// The ambient air at world height `z`: its temperature (°C) and the
    /// dry adiabat's cooling from the ground, Γ_d·z (K), so that its
    /// potential temperature is their sum. The simulation's ambient profile
    /// and the scene's validation both start from these.
    pub fn ambient(&self, z: f64) -> (f64, f64) {
        let km = z / self.units_per_km;
        let inv = self.inversion_height / self.units_per_km;
        let t = self.ground_temperature
            - if km <= inv {
                self.lapse_rate * km
            } else {
                self.lapse_rate * inv + self.inversion_lapse_rate * (km - inv)
            };
        (t, self.dry_lapse_rate * km)
    }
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
            wind: Vec::new(),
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
    /// Relative modulation of the bubbles' heat and vapour by an evolving
    /// noise over the ground: the noise's standard deviation (0: none). The
    /// mean flux stays the bubbles' own and no flux goes negative.
    pub noise: f64,
    /// Size of the noise's largest features, world units.
    pub noise_scale: f64,
    /// Octaves of the noise (each half the size and half the amplitude of the last).
    pub noise_octaves: usize,
    /// How fast the noise pattern renews, world units per second: a feature
    /// of size `noise_scale` changes in `noise_scale / noise_speed` seconds.
    pub noise_speed: f64,
    /// Random potential-temperature perturbations at the start, K (RMS per
    /// layer, zero mean per layer; 0: none).
    pub perturbation: f64,
    /// The perturbations fill the layers below this world height.
    pub boundary_layer: f64,
    /// Log-normal σ of the bubbles' radii (0: all `radius`); their mean is `radius`.
    pub radius_spread: f64,
    /// Log-normal σ of the bubbles' heat and vapour (0: all `heat` and
    /// `vapor`); their mean is the scene's.
    pub strength_spread: f64,
}

impl Default for Sources {
    fn default() -> Self {
        Sources {
            bubbles: 14,
            radius: 450.0,
            spread: 900.0,
            heat: 0.4,
            vapor: 0.2,
            toggle: 0.02,
            noise: 0.0,
            noise_scale: 800.0,
            noise_octaves: 3,
            noise_speed: 1.0,
            perturbation: 0.0,
            boundary_layer: 500.0,
            radius_spread: 0.0,
            strength_spread: 0.0,
        }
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

impl TerrainSettings {
    /// The terrain at `path` with every other key at its default, as a
    /// `[terrain]` table holding only `path` reads.
    pub fn at(path: PathBuf) -> TerrainSettings {
        TerrainSettings {
            path,
            base: 0.0,
            scale: default_terrain_scale(),
            elevation_gain: default_elevation_gain(),
        }
    }
}

fn default_terrain_scale() -> f64 {
    500.0
}
fn default_elevation_gain() -> f64 {
    1.0
}

/// The lighting effects of section 5 plus sky and ground light: the words
/// `lighting.effects` may use (`ALL` and `name()` are the registry's,
/// `light/effects.rs`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum LightEffect {
    DirectSun,
    ForwardScattering,
    BackwardScattering,
    Sky,
    Ground,
}

/// `[lighting]` as the file says it. The light stage reads it, with
/// `[sun]`, `[sky]` and `[ground]`, only through `light::Settings`, whose
/// `from_scene` is the one translation.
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
    /// δ-M truncation of the phase function's forward peak for the SH
    /// bands (docs/conventions.md, "δ-M truncation").
    #[serde(default = "default_delta_m")]
    pub delta_m: bool,
    /// Path-traced mode: stop at this RMS relative standard error of band 0
    /// (over the voxels more than one optical depth from the sun)…
    #[serde(default = "default_noise")]
    pub noise: f64,
    /// …of the light as the scene colours it (`light`), or of every
    /// component on its own (`components`: for files whose sun and sky
    /// will be recoloured a lot)…
    #[serde(default)]
    pub noise_of: NoiseOf,
    /// …or after this many seconds for the whole bake (shared by the sun's
    /// and the sky's)…
    #[serde(default = "default_time_budget")]
    pub time_budget: f64,
    /// …or this many photons per component, whichever comes first.
    #[serde(default = "default_max_photons")]
    pub max_photons: u64,
}

fn default_delta_m() -> bool {
    true
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize, Serialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum LightMode {
    #[default]
    Fast,
    Converged,
    /// Monte Carlo light tracing to a noise target (`light::path_traced`).
    #[value(name = "path_traced")]
    PathTraced,
}

impl LightMode {
    pub fn name(self) -> &'static str {
        match self {
            LightMode::Fast => "fast",
            LightMode::Converged => "converged",
            LightMode::PathTraced => "path_traced",
        }
    }
}

/// What `lighting.noise` is judged on.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize, Serialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum NoiseOf {
    /// The voxel's light in the scene's colours (sun + sky, worst RGB channel).
    #[default]
    Light,
    /// Each light component's own (sun, sky zenith, sky horizon).
    Components,
}

impl NoiseOf {
    pub fn name(self) -> &'static str {
        match self {
            NoiseOf::Light => "light",
            NoiseOf::Components => "components",
        }
    }
}

fn default_noise() -> f64 {
    0.01
}
fn default_time_budget() -> f64 {
    60.0
}
fn default_max_photons() -> u64 {
    1 << 32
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
            albedo: 0.99999,
            phase_g: 0.8,
            mode: LightMode::Fast,
            directions: default_directions(),
            tolerance: default_tolerance(),
            max_iterations: default_max_iterations(),
            threshold: default_threshold(),
            allow_unconverged: false,
            delta_m: default_delta_m(),
            noise: default_noise(),
            noise_of: NoiseOf::Light,
            time_budget: default_time_budget(),
            max_photons: default_max_photons(),
        }
    }
}

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Sun {
    /// Direction from the scene towards the sun (normalised on use).
    #[serde(deserialize_with = "exact::array")]
    pub direction: [f64; 3],
    /// Linear RGB colour, multiplied by `intensity` (irradiance, W/m²-like units).
    #[serde(deserialize_with = "exact::array")]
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
    #[serde(deserialize_with = "exact::array")]
    pub zenith: [f64; 3],
    #[serde(deserialize_with = "exact::array")]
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
pub struct CameraSettings {
    /// Direction the camera looks along (parallel projection).
    #[serde(deserialize_with = "exact::array")]
    pub direction: [f64; 3],
    #[serde(deserialize_with = "exact::array")]
    pub up: [f64; 3],
    /// Image size in pixels.
    #[serde(deserialize_with = "exact::array")]
    pub image: [usize; 2],
    /// Width of the view in world units; 0 frames the lattice.
    #[serde(default)]
    pub width: f64,
    /// A world point the view's central ray passes through; default: the
    /// clouds' centre.
    #[serde(default, deserialize_with = "exact::option")]
    pub centre: Option<[f64; 3]>,
    /// Linear RGB behind the cloud.
    #[serde(default, deserialize_with = "exact::array")]
    pub background: [f64; 3],
}

impl Default for CameraSettings {
    fn default() -> Self {
        CameraSettings {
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
            OutputGrid::Density => names::DENSITY,
            OutputGrid::Vapor => names::VAPOR,
            OutputGrid::Temperature => names::TEMPERATURE,
            OutputGrid::Velocity => names::VELOCITY,
            OutputGrid::Sh => "sh",
        }
    }
}

#[derive(Clone, Debug, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Outputs {
    #[serde(default)]
    pub vdb: Vec<VdbOutput>,
    /// NanoVDB files of the same grids.
    #[serde(default)]
    pub nvdb: Vec<NvdbOutput>,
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
    /// The file's up axis (`y` for Houdini, Maya, Unity); default `z`.
    #[serde(default)]
    pub up: Up,
    /// The file's world unit (`cm` for Unreal); densities are rescaled so
    /// that optical depths stay the same. Default metres.
    #[serde(default = "metres")]
    pub units: Units,
}

/// A NanoVDB file (`[[output.nvdb]]`): the grids of a `.vdb` output, for
/// GPU renderers and engines (docs/engines.md).
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct NvdbOutput {
    pub path: PathBuf,
    pub grids: Vec<OutputGrid>,
    /// How scalar grids are stored: `float`, `fp16` or `fp8`.
    #[serde(default)]
    pub values: NanoValues,
    /// Per grid by name, over `values` (e.g. `density = "fp8"`).
    #[serde(default)]
    pub grid_values: BTreeMap<String, NanoValues>,
    #[serde(default)]
    pub up: Up,
    #[serde(default = "metres")]
    pub units: Units,
}

fn metres() -> Units {
    Units::METRES
}

impl VdbOutput {
    /// A Z-up, metre file of `grids`.
    pub fn new(path: PathBuf, grids: Vec<OutputGrid>) -> VdbOutput {
        VdbOutput { path, grids, half: false, up: Up::Z, units: Units::METRES }
    }
    pub fn frame(&self) -> Frame {
        Frame { up: self.up, units: self.units, density_scale: 1.0 }
    }
}

impl NvdbOutput {
    pub fn frame(&self) -> Frame {
        Frame { up: self.up, units: self.units, density_scale: 1.0 }
    }
}

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct PreviewOutput {
    /// `.png` (tone-mapped) or `.exr` (linear).
    pub path: PathBuf,
    /// More than 1: an orbit about the vertical axis, numbered files
    /// (`NAME_0000.png`, ...).
    #[serde(default = "default_frames")]
    pub frames: usize,
    /// `fourier` (the preview) or `reference` (ray-marched, exact
    /// transmittance; slow).
    #[serde(default)]
    pub renderer: Renderer,
}

fn default_frames() -> usize {
    1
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

/// How the preview's slice reads the 3D spectrum between its samples (the
/// kernels are in `render/spectrum.rs`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Interpolation {
    /// 1 tap: the nearest frequency sample.
    Nearest,
    /// 2×2×2 taps.
    Trilinear,
    /// 4×4×4 taps of the Catmull–Rom (Keys, a = −½) cubic.
    Tricubic,
}

/// How the preview's spectra are stored (`render.spectra`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Precision {
    /// bfloat16 (f32's upper 16 bits, rounded): half the memory, at most
    /// 2⁻⁸ relative error per value (docs/conventions.md, Fourier preview).
    #[default]
    Half,
    /// f32.
    Full,
}

impl Interpolation {
    pub const ALL: [Interpolation; 3] =
        [Interpolation::Nearest, Interpolation::Trilinear, Interpolation::Tricubic];

    pub fn name(self) -> &'static str {
        match self {
            Interpolation::Nearest => "nearest",
            Interpolation::Trilinear => "trilinear",
            Interpolation::Tricubic => "tricubic",
        }
    }
}

/// `[detail]`: billows and wisps finer than the lattice (`detail::refine`).
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Detail {
    /// Fine voxels per lattice cell along each axis: 2, 3 or 4.
    #[serde(default = "default_refine")]
    pub refine: usize,
    /// 0..=1: how far the tops billow out (1: up to 1.5 lattice cells).
    #[serde(default = "default_billow")]
    pub billow: f64,
    /// 0..=1: how much the sides fray into wisps.
    #[serde(default = "default_wisp")]
    pub wisp: f64,
    /// The largest octave's size in lattice cells (0.5..=16).
    #[serde(default = "default_detail_scale")]
    pub scale: f64,
    /// Each octave's amplitude over the last (0.3..=0.95): octaves whose
    /// amplitude falls by `gain` as their frequency rises by `lacunarity`
    /// sum to a field of Hurst exponent H = −ln gain / ln lacunarity
    /// (0.79 and 2: H = 1/3, Kolmogorov's), rougher as the gain rises.
    #[serde(default = "default_gain")]
    pub gain: f64,
    /// Each octave's frequency over the last (1.5..=3).
    #[serde(default = "default_lacunarity")]
    pub lacunarity: f64,
    /// Octaves of noise (1..=8), from `scale` down.
    #[serde(default = "default_octaves")]
    pub octaves: usize,
    /// 0..=0.8: a sharp edge. Density below about this share of its own
    /// cloud's peak (the densest lattice cell within 3 cells) fades out,
    /// smoothly from half of it to 1.5 times it; 0 keeps the edge as the
    /// lattice made it.
    #[serde(default)]
    pub sharpen: f64,
    /// Flat, sharp bases at each cloud's condensation level, fragments
    /// below it evaporated (`detail::base`).
    #[serde(default = "default_flat_base")]
    pub flat_base: bool,
}

fn default_gain() -> f64 {
    0.5
}
fn default_octaves() -> usize {
    3
}
fn default_lacunarity() -> f64 {
    2.0
}

fn default_flat_base() -> bool {
    true
}

fn default_refine() -> usize {
    2
}
fn default_billow() -> f64 {
    0.6
}
fn default_wisp() -> f64 {
    0.4
}
fn default_detail_scale() -> f64 {
    1.5
}

/// The Fourier preview's settings.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Render {
    #[serde(default = "default_interpolation")]
    pub interpolation: Interpolation,
    /// Zero padding of the spectra: 1 or 2 (8× the memory, and no ghosts
    /// of the cloud's periodic copies in oblique views).
    #[serde(default = "default_padding")]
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
    /// Each connected cloud its own spectra, composited along each pixel's
    /// ray so that nearer clouds hide farther ones exactly.
    #[serde(default = "default_per_cloud")]
    pub per_cloud: bool,
    /// Slabs per cloud across the axis nearest the view, composited the
    /// same way (1: the paper's method, one volume per cloud).
    #[serde(default = "default_slabs")]
    pub slabs: usize,
    /// Storage of the spectra.
    #[serde(default)]
    pub spectra: Precision,
}

/// `render.slabs` at most.
pub const MAX_SLABS: usize = 64;

fn default_per_cloud() -> bool {
    true
}
fn default_slabs() -> usize {
    8
}

fn default_interpolation() -> Interpolation {
    Interpolation::Tricubic
}
fn default_padding() -> usize {
    2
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
            padding: default_padding(),
            premultiply: false,
            per_cloud: default_per_cloud(),
            slabs: default_slabs(),
            spectra: Precision::Half,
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
    /// The built-in scene; its outputs go to the current folder.
    pub fn default_scene() -> Scene {
        Scene::from_toml(DEFAULT_SCENE, PathBuf::from(".")).expect("the built-in scene is valid")
    }

    /// A scene from its TOML text, validated, with `[gltf]` not yet taken
    /// (what [`Scene::parse`] does before it reads the glTF file).
    pub fn from_toml(text: &str, base_dir: PathBuf) -> Result<Scene> {
        // toml's own errors point at a line and column; say the key too.
        let mut scene: Scene = toml::from_str(text).map_err(|e: toml::de::Error| {
            // serde reads `[simulation]`'s flattened keys from a copy
            // without their places: find the key by reading them one by one.
            let key = e.span().and_then(|span| key_at(text, span.start));
            let culprit = match key.as_deref() {
                None | Some("simulation") => simulation_culprit(text),
                _ => None,
            };
            match (culprit, key) {
                (Some((key, msg)), _) => anyhow!("{}{msg}", location(text, &key)),
                (None, Some(key)) => anyhow!("{}{}", location(text, &key), e.message().trim()),
                (None, None) => anyhow!("{e}"),
            }
        })?;
        scene.base_dir = base_dir;
        scene.validate().map_err(|(key, msg)| anyhow!("{}{msg}", location(text, &key)))?;
        Ok(scene)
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
        for out in &mut self.output.nvdb {
            out.grids.retain(|g| *g != OutputGrid::Sh);
        }
        self.output.nvdb.retain(|o| !o.grids.is_empty());
    }

    /// A scene path resolved against the scene's folder.
    pub fn resolve(&self, path: &Path) -> PathBuf {
        if path.is_absolute() {
            path.to_path_buf()
        } else {
            self.base_dir.join(path)
        }
    }
}

/// Every word a unit-variant enum of the scene accepts, with its value, as
/// serde lists them (the registries' tests hold their names against these).
#[cfg(test)]
pub(crate) fn words<T: serde::de::DeserializeOwned>() -> Vec<(String, T)> {
    let err = serde_json::from_str::<T>("\"no such word\"").err().expect("not a word").to_string();
    let (_, list) = err.split_once("expected one of").expect("serde lists the variants");
    list.split('`')
        .skip(1)
        .step_by(2)
        .map(|w| (w.to_string(), serde_json::from_str(&format!("\"{w}\"")).expect("a listed word reads")))
        .collect()
}

/// The first key of `[simulation]` whose value alone does not read, and
/// why.
fn simulation_culprit(text: &str) -> Option<(String, String)> {
    let doc: toml::Table = toml::from_str(text).ok()?;
    let table = doc.get("simulation")?.as_table()?;
    table.iter().find_map(|(k, v)| {
        let alone = toml::Table::from_iter([(k.clone(), v.clone())]);
        let err = SimulationSettings::deserialize(toml::Value::Table(alone)).err()?;
        Some((format!("simulation.{k}"), err.message().trim().to_string()))
    })
}

/// `dir/cloud.vdb` and "0007" → `dir/cloud_0007.vdb`: the names of a
/// scene's clouds, library variants and animation frames.
pub fn suffixed(path: &Path, suffix: &str) -> PathBuf {
    let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    let ext = path.extension().map(|e| format!(".{}", e.to_string_lossy())).unwrap_or_default();
    path.with_file_name(format!("{stem}_{suffix}{ext}"))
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
/// Rows of `atmosphere.wind`.
pub const MAX_WIND_ROWS: usize = 10_000;
/// Octaves of the ground's noise (each doubles its cost).
pub const MAX_NOISE_OCTAVES: usize = 8;
/// Log-normal σ of the bubbles' spreads: at 3 one bubble in a thousand is
/// e^(3·3.1 − 4.5) ≈ 120× the mean.
pub const MAX_SPREAD: f64 = 3.0;

/// "line N, key K: " for a dotted key path (numbers index arrays of
/// tables), found through toml_edit's spans: the prefix of an error about
/// that key of the scene's `text`.
/// The dotted key (`lattice.size`, `output.vdb.0.path`) of the innermost
/// value of `text` whose span holds byte `offset`.
fn key_at(text: &str, offset: usize) -> Option<String> {
    use toml_edit::{Item, Table, Value};
    fn in_value(v: &Value, offset: usize, path: &mut Vec<String>) -> bool {
        if !v.span().is_some_and(|s| s.contains(&offset)) {
            return false;
        }
        if let Value::InlineTable(t) = v {
            for (k, v) in t.iter() {
                path.push(k.to_string());
                if in_value(v, offset, path) {
                    return true;
                }
                path.pop();
            }
        }
        true
    }
    fn in_table(t: &Table, offset: usize, path: &mut Vec<String>) -> bool {
        for (k, item) in t.iter() {
            path.push(k.to_string());
            let found = match item {
                Item::Value(v) => in_value(v, offset, path),
                Item::Table(t) => in_table(t, offset, path),
                Item::ArrayOfTables(a) => a.iter().enumerate().any(|(n, t)| {
                    path.push(n.to_string());
                    let found = in_table(t, offset, path);
                    if !found {
                        path.pop();
                    }
                    found
                }),
                Item::None => false,
            };
            if found {
                return true;
            }
            path.pop();
        }
        false
    }
    let doc = toml_edit::ImDocument::parse(text).ok()?;
    let mut path = Vec::new();
    in_table(doc.as_table(), offset, &mut path).then(|| path.join("."))
}

pub fn location(text: &str, key: &str) -> String {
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
