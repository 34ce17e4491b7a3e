//! The `cumulus` command line, one file per command. Each command parses its
//! arguments, applies them to the scene (where it takes one), calls the
//! library and prints text or, with `--json`, the same report as JSON.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Result;
use clap::{Parser, Subcommand};

use crate::grid::frame::{Frame, FrameChoice, Units, Up};
use crate::grid::{Metadata, NanoValues};
use crate::scene::{Scene, DEFAULT_SCENE};

mod accuracy;
mod compare;
mod convert;
mod farm;
mod info;
mod light;
mod light_accuracy;
mod pack;
mod plan;
mod render;
mod run;
mod shape;

#[derive(Parser)]
#[command(
    name = "cumulus",
    version,
    about = "Volumetric clouds: simulate, light, preview and export as OpenVDB"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run the whole pipeline of a scene (the built-in default scene without SCENE)
    Run(RunArgs),
    /// Run only the simulation of a scene: its outputs without SH grids and previews
    Simulate(RunArgs),
    /// Print the stages and effects a scene will run, and why others are skipped
    Plan(PlanArgs),
    /// Print the built-in default scene (a starting point for your own)
    Scene,
    /// Describe .vdb files: grids, types, bounding boxes, statistics, metadata
    Info(info::Args),
    /// Convert between .vdb, raw f32 (+ .json/.toml sidecar) and .npy
    Convert(convert::Args),
    /// Light a density grid: write it with per-voxel SH incident light (sh_<k> grids)
    Light(light::Args),
    /// Pack a lit .vdb's light into 8 channels for game engines (Unreal SVT) and renderers
    Pack(pack::Args),
    /// Render previews of lit .vdb files (or saved .cuspec spectra) with the Fourier method
    Render(render::Args),
    /// Compare the preview with Cycles (baked light and path-traced) on the same camera and sun
    Compare(compare::Args),
    /// Measure what accuracy costs in time: every knob on four clouds, the Pareto front, a page
    ///
    /// Times each setting per stage and measures its image against the reference (converged
    /// lighting, ray-marched) and Cycles path-traced; writes the page (default accuracy.md), its plot
    /// and example images, and its report as JSON. About 20 minutes; --quick about one.
    Accuracy(accuracy::Args),
    /// Run a scene's work units as a Slurm job array, and gather and check their outputs
    Farm(farm::Args),
    /// Compare the fast and converged lighting with a Monte Carlo reference on three small clouds
    LightAccuracy(light_accuracy::Args),
    /// Measure how cumulus-like .vdb clouds are: divergence, downdrafts, flat bases, turrets, a field
    ///
    /// For each file: max and mean |div v| of `velocity` in lattice units (1/step); net / gross
    /// upward flux at the median cloud base; the share of cloudy columns whose base is within
    /// +-100 m of the median; the box-counting dimension of the side view's outline (tau > 1,
    /// at least 256 pixels tall); the separate clouds of the top view (tau > 1, 8-connected)
    /// and their areas. A measure whose grid is missing is reported as absent.
    Shape(shape::Args),
}

/// The scene a command works on, and its output format (run, simulate, plan).
#[derive(clap::Args)]
struct SceneArgs {
    /// Scene file (TOML); the built-in default scene when omitted
    scene: Option<PathBuf>,
    /// Print JSON instead of text
    #[arg(long)]
    json: bool,
}

/// `run` and `simulate`: a scene, and which of its work units.
#[derive(clap::Args)]
struct RunArgs {
    #[command(flatten)]
    scene: SceneArgs,
    /// Run only work unit I (`cumulus plan --units` lists them)
    #[arg(long, value_name = "I", conflicts_with = "shard")]
    unit: Option<usize>,
    /// Run the units whose index is I modulo N
    #[arg(long, value_name = "I/N")]
    shard: Option<String>,
}

/// `plan`: a scene, its stages or its work units.
#[derive(clap::Args)]
struct PlanArgs {
    #[command(flatten)]
    scene: SceneArgs,
    /// List the scene's work units, their outputs and estimates
    #[arg(long)]
    units: bool,
}

/// How an input file's axes, units and densities differ from cumulus's
/// (`grid::frame`); without these, what the file's metadata records, else
/// cumulus's own (Z-up, metres, σt).
#[derive(clap::Args, Clone, Copy)]
struct InputFrameArgs {
    /// Up axis of the input file (y: Houdini, Maya, Unity, glTF); it is stood upright
    #[arg(long, value_enum, value_name = "AXIS")]
    up: Option<Up>,
    /// Length of the input's world unit: m, cm, mm, km, ft, in or metres per unit
    #[arg(long, value_name = "UNITS")]
    units: Option<Units>,
    /// Multiply the input's density by this to get σt per input unit (a 0–1 fog has no unit)
    #[arg(long, value_name = "FACTOR")]
    density_scale: Option<f64>,
}

impl InputFrameArgs {
    fn choice(&self) -> FrameChoice {
        FrameChoice { up: self.up, units: self.units, density_scale: self.density_scale }
    }
    fn frame(&self, file_meta: &Metadata) -> Result<Frame> {
        self.choice().resolve(file_meta)
    }
}

/// The axes and units an output `.vdb` is written in (`grid::frame`).
#[derive(clap::Args, Clone, Copy)]
struct OutputFrameArgs {
    /// Up axis of the output (y for Houdini, Maya, Unity); default z, cumulus's and Blender's
    #[arg(long, value_enum, value_name = "AXIS")]
    out_up: Option<Up>,
    /// World unit of the output: m (default), cm (Unreal), mm, km, ft, in or metres per unit;
    /// densities are rescaled so that optical depths stay the same
    #[arg(long, value_name = "UNITS")]
    out_units: Option<Units>,
}

impl OutputFrameArgs {
    fn frame(&self) -> Frame {
        Frame {
            up: self.out_up.unwrap_or_default(),
            units: self.out_units.unwrap_or(Units::METRES),
            density_scale: 1.0,
        }
    }
}

/// `--values [NAME=]KIND` (repeated): how a `.nvdb` stores float grids, by
/// default and per grid.
fn parse_nano_values(values: &[String]) -> Result<(NanoValues, Vec<(String, NanoValues)>)> {
    let mut default = NanoValues::Float;
    let mut named = Vec::new();
    for v in values {
        let (name, kind) = match v.split_once('=') {
            Some((n, k)) if !n.is_empty() => (Some(n), k),
            _ => (None, v.as_str()),
        };
        let kind = <NanoValues as clap::ValueEnum>::from_str(kind, true).map_err(|_| {
            anyhow::anyhow!("--values {v:?}: expected float, fp16 or fp8, optionally after NAME=")
        })?;
        match name {
            Some(n) => named.push((n.to_string(), kind)),
            None => default = kind,
        }
    }
    Ok((default, named))
}

/// The program: parses the command line, runs the command, and turns an
/// error into one line on stderr and exit code 1.
pub fn main() -> ExitCode {
    let result = dispatch(Cli::parse());
    crate::vdb::stop_reader();
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", crate::messages::error_line(&e));
            ExitCode::FAILURE
        }
    }
}

fn dispatch(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Run(a) => run::run(&a, false),
        Command::Simulate(a) => run::run(&a, true),
        Command::Plan(a) => plan::run(&a),
        Command::Scene => {
            print!("{DEFAULT_SCENE}");
            Ok(())
        }
        Command::Info(a) => info::run(&a),
        Command::Convert(a) => convert::run(a),
        Command::Light(a) => light::run(&a),
        Command::Pack(a) => pack::run(&a),
        Command::Render(a) => render::run(a),
        Command::Compare(a) => compare::run(&a),
        Command::Accuracy(a) => accuracy::run(&a),
        Command::Farm(a) => farm::run(&a),
        Command::LightAccuracy(a) => light_accuracy::run(&a),
        Command::Shape(a) => shape::run(&a),
    }
}

/// The scene a command works on: the file's, or the built-in default.
fn load_scene(path: &Option<PathBuf>) -> Result<Scene> {
    match path {
        Some(p) => Scene::load(p),
        None => Ok(Scene::default_scene()),
    }
}

fn print_json(value: &impl serde::Serialize) -> Result<()> {
    println!("{}", serde_json::to_string_pretty(value)?);
    Ok(())
}
