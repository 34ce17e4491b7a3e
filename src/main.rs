//! The `cumulus` command line. Each subcommand is a thin layer over the
//! library: parse arguments, call one function, print text or `--json`.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{anyhow, bail, Result};
use clap::{Args, Parser, Subcommand};

use cumulus::convert::{self, ConvertOptions};
use cumulus::export::raw::SidecarFormat;
use cumulus::light;
use cumulus::scene::{LightMode, Scene, DEFAULT_SCENE};
use cumulus::vdb::Compression;
use cumulus::{info, pipeline, plan};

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
    Run(SceneArgs),
    /// Run only the simulation of a scene: its outputs without SH grids and previews
    Simulate(SceneArgs),
    /// Print the stages and effects a scene will run, and why others are skipped
    Plan(SceneArgs),
    /// Print the built-in default scene (a starting point for your own)
    Scene,
    /// Describe .vdb files: grids, types, bounding boxes, statistics, metadata
    Info {
        #[arg(required = true)]
        files: Vec<PathBuf>,
        /// Print JSON instead of text
        #[arg(long)]
        json: bool,
    },
    /// Convert between .vdb, raw f32 (+ .json/.toml sidecar) and .npy
    Convert(ConvertArgs),
    /// Light a density grid: write it with per-voxel SH incident light (sh_<k> grids)
    Light(LightArgs),
    /// Render previews of lit .vdb files (or saved .cuspec spectra) with the Fourier method
    Render(RenderArgs),
    /// Compare the preview with Cycles (baked light and path-traced) on the same camera and sun
    Compare {
        /// Scene file (TOML); the built-in default scene when omitted
        scene: Option<PathBuf>,
        /// Folder for the renders, compare.png and compare.json
        #[arg(short, long, default_value = "compare")]
        out: PathBuf,
        /// The Blender executable
        #[arg(long, default_value = "blender")]
        blender: PathBuf,
        /// The cumulus Blender script (default: the one in this source tree)
        #[arg(long)]
        script: Option<PathBuf>,
        /// Cycles samples per pixel
        #[arg(long, default_value_t = 64)]
        samples: usize,
        /// Print JSON instead of text
        #[arg(long)]
        json: bool,
    },
    /// Compare the fast and converged lighting with a Monte Carlo reference on three small clouds
    LightAccuracy {
        /// Grid size per axis of the test clouds
        #[arg(long, default_value_t = 16)]
        size: usize,
        /// Monte Carlo paths per voxel
        #[arg(long, default_value_t = 4096)]
        paths: usize,
        /// SH bands
        #[arg(long, default_value_t = 3)]
        bands: usize,
        /// Sample directions per voxel
        #[arg(long, default_value_t = 64)]
        directions: usize,
        /// Print JSON instead of text
        #[arg(long)]
        json: bool,
    },
}

// Numeric options take negative values as written (`--g -0.99`).
#[derive(Args)]
#[command(allow_negative_numbers = true)]
struct LightArgs {
    /// Input .vdb with a density grid (σt in 1/world-unit)
    input: PathBuf,
    /// Output .vdb: the density and the SH grids
    output: PathBuf,
    /// Scene whose [lighting], [sun], [sky] and [ground] to use (the default scene's without)
    #[arg(long)]
    scene: Option<PathBuf>,
    /// Name of the density grid in the input
    #[arg(long, default_value = "density")]
    grid: String,
    /// SH bands (1..=8)
    #[arg(long)]
    bands: Option<usize>,
    /// fast (one sweep) or converged (iterated to --tolerance)
    #[arg(long, value_enum)]
    mode: Option<LightMode>,
    /// Single-scattering albedo
    #[arg(long)]
    albedo: Option<f64>,
    /// Henyey-Greenstein asymmetry g
    #[arg(long)]
    g: Option<f64>,
    /// Direction towards the sun: X,Y,Z
    #[arg(long, value_delimiter = ',', value_name = "X,Y,Z", allow_hyphen_values = true)]
    sun: Option<Vec<f64>>,
    /// Converged mode: stop when the estimated relative error is below this
    #[arg(long)]
    tolerance: Option<f64>,
    /// Converged mode: write a result that did not reach the tolerance (recorded as light_converged = false) instead of failing
    #[arg(long)]
    allow_unconverged: bool,
    /// Print JSON instead of text
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
#[command(allow_negative_numbers = true)]
struct RenderArgs {
    /// Lit .vdb files (density + sh_* grids; a bare density is lit first) or .cuspec spectra; one cloud each
    #[arg(required = true)]
    inputs: Vec<PathBuf>,
    /// Output image: .png (tone-mapped) or .exr (linear); numbered when --frames > 1
    #[arg(short, long, default_value = "preview.png")]
    output: PathBuf,
    /// Scene whose [camera], [render] and (for bare densities) [lighting] to use (the default scene's without)
    #[arg(long)]
    scene: Option<PathBuf>,
    /// View direction X,Y,Z (the camera looks along it)
    #[arg(long, value_delimiter = ',', value_name = "X,Y,Z", allow_hyphen_values = true)]
    direction: Option<Vec<f64>>,
    /// Image size WIDTHxHEIGHT
    #[arg(long, value_name = "WxH")]
    size: Option<String>,
    /// Width of the view in world units (0 frames the clouds)
    #[arg(long)]
    view_width: Option<f64>,
    #[arg(long, value_enum)]
    interpolation: Option<cumulus::render::spectrum::Interpolation>,
    /// Zero padding of the spectra: 1 or 2
    #[arg(long)]
    padding: Option<usize>,
    /// Divide the volumes by the interpolation kernel's roll-off first
    #[arg(long)]
    premultiply: bool,
    /// Depth cue: psi (the paper's), linear (Totsuka & Levoy) or none
    #[arg(long, value_enum)]
    depth: Option<cumulus::scene::DepthCue>,
    /// Multiply radiance by this before tone mapping (PNG)
    #[arg(long)]
    exposure: Option<f64>,
    /// Frames of an orbit about the vertical axis (numbered files)
    #[arg(long, default_value_t = 1)]
    frames: usize,
    /// Also ray-march the first frame (exact transmittance), write it as NAME_reference.EXT and report the difference
    #[arg(long)]
    reference: bool,
    /// Save the spectra to this .cuspec file, to render again without rebuilding them
    #[arg(long)]
    save_spectra: Option<PathBuf>,
    /// Print JSON instead of text
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
struct SceneArgs {
    /// Scene file (TOML); the built-in default scene when omitted
    scene: Option<PathBuf>,
    /// Print JSON instead of text
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
struct ConvertArgs {
    /// Input file (.vdb, .raw with its sidecar, or .npy)
    input: PathBuf,
    /// Output file (.vdb, .raw or .npy)
    output: PathBuf,
    /// Keep only this grid (repeat for several)
    #[arg(long = "grid", value_name = "NAME")]
    grids: Vec<String>,
    /// Leave this grid out (repeat for several)
    #[arg(long, value_name = "NAME")]
    drop: Vec<String>,
    /// Rename a grid: OLD=NEW (repeat for several)
    #[arg(long, value_name = "OLD=NEW")]
    rename: Vec<String>,
    /// Store floats as 16-bit halves
    #[arg(long, conflicts_with = "full")]
    half: bool,
    /// Store full 32-bit floats (default: keep each grid's own setting)
    #[arg(long)]
    full: bool,
    /// Compression of the output .vdb
    #[arg(long, value_enum, default_value = "blosc")]
    compression: Compression,
    /// Make values within this distance of the background inactive (sparser output)
    #[arg(long, value_name = "TOLERANCE", default_value_t = 0.0)]
    prune: f32,
    /// Resample to this voxel size (trilinear; same world-space box)
    #[arg(long, value_name = "SIZE")]
    voxel_size: Option<f64>,
    /// Keep NaN and Inf values instead of refusing them
    #[arg(long)]
    allow_nonfinite: bool,
    /// Allow the output to replace the input file
    #[arg(long)]
    overwrite_input: bool,
    /// Sidecar format for raw output
    #[arg(long, value_enum, default_value = "json")]
    sidecar: SidecarFormat,
    /// Voxel size of .npy input that has no sidecar
    #[arg(long, default_value_t = 1.0)]
    npy_voxel_size: f64,
    /// Print JSON instead of text
    #[arg(long)]
    json: bool,
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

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

fn run(cli: Cli) -> Result<()> {
    let simulate_only = matches!(cli.command, Command::Simulate(_));
    match cli.command {
        Command::Run(a) | Command::Simulate(a) => {
            let mut scene = load_scene(&a.scene)?;
            if simulate_only {
                scene.simulation_outputs_only();
            }
            let plan = plan::make_plan(&scene)?;
            if !a.json {
                eprint!("{}", plan.to_text());
            }
            let report = pipeline::run(&scene, plan)?;
            if a.json {
                print_json(&report)?;
            } else {
                for t in &report.times {
                    println!("{:<9} {:.3} s", t.stage.name(), t.seconds);
                }
                for sim in &report.simulation {
                    let [x, y, z] = sim.dims;
                    println!("simulation {x}x{y}x{z}, {} steps, time per step:", sim.steps);
                    for e in sim.effects.iter().filter(|e| e.runs > 0) {
                        println!("  {:<20} {:8.2} ms", e.effect, e.ms_per_step);
                    }
                    println!(
                        "  water: {:.1} initial + {:.1} from sources = {:.1} at the end; max cloud water {:.2} g/kg",
                        sim.water_initial, sim.water_injected, sim.water_final, sim.max_cloud_water
                    );
                }
                for l in &report.lighting {
                    print!("{}", l.to_text());
                }
                if let Some(r) = &report.render {
                    print!("{}", r.to_text());
                }
                for p in &report.outputs {
                    println!("wrote {}", p.display());
                }
            }
        }
        Command::Plan(a) => {
            let scene = load_scene(&a.scene)?;
            let plan = plan::make_plan(&scene)?;
            if a.json {
                print_json(&plan)?;
            } else {
                print!("{}", plan.to_text());
            }
        }
        Command::Scene => print!("{DEFAULT_SCENE}"),
        Command::Info { files, json } => {
            let infos = info::inspect_files(&files)?;
            if json {
                print_json(&infos)?;
            } else {
                print!("{}", info::to_text(&infos));
            }
        }
        Command::Convert(a) => {
            let rename = a
                .rename
                .iter()
                .map(|r| {
                    r.split_once('=')
                        .filter(|(o, n)| !o.is_empty() && !n.is_empty())
                        .map(|(o, n)| (o.to_string(), n.to_string()))
                        .ok_or_else(|| anyhow!("--rename {r:?}: expected OLD=NEW"))
                })
                .collect::<Result<Vec<_>>>()?;
            if !(a.npy_voxel_size.is_finite() && a.npy_voxel_size > 0.0) {
                bail!("--npy-voxel-size must be positive");
            }
            let opt = ConvertOptions {
                grids: a.grids,
                drop: a.drop,
                rename,
                half: if a.half {
                    Some(true)
                } else if a.full {
                    Some(false)
                } else {
                    None
                },
                compression: a.compression,
                tolerance: a.prune,
                voxel_size: a.voxel_size,
                allow_nonfinite: a.allow_nonfinite,
                overwrite_input: a.overwrite_input,
                sidecar: a.sidecar,
                npy_voxel_size: a.npy_voxel_size,
                npy_origin: [0.0; 3],
            };
            let summary = convert::convert(&a.input, &a.output, &opt)?;
            if a.json {
                print_json(&summary)?;
            } else {
                for g in &summary.grids {
                    println!(
                        "{} -> {}: {} {}x{}x{} voxel size {}{}",
                        summary.input.display(),
                        summary.output.display(),
                        g.name,
                        g.dims[0],
                        g.dims[1],
                        g.dims[2],
                        g.voxel_size,
                        if g.half { " (half)" } else { "" }
                    );
                }
            }
        }
        Command::Light(a) => {
            let mut scene = load_scene(&a.scene)?;
            let lt = &mut scene.lighting;
            if let Some(b) = a.bands {
                lt.bands = b;
            }
            if let Some(m) = a.mode {
                lt.mode = m;
            }
            if let Some(v) = a.albedo {
                lt.albedo = v;
            }
            if let Some(v) = a.g {
                lt.phase_g = v;
            }
            if let Some(v) = a.tolerance {
                lt.tolerance = v;
            }
            if a.allow_unconverged {
                lt.allow_unconverged = true;
            }
            if let Some(v) = &a.sun {
                let [x, y, z] = v[..] else { bail!("--sun takes three numbers X,Y,Z, got {}", v.len()) };
                scene.sun.direction = [x, y, z];
            }
            scene.validate_values().map_err(|e| anyhow!("{e:#}").context("command-line lighting options"))?;
            let settings = light::Settings::from_scene(&scene);
            let report = light::command::light_file(&a.input, &a.output, &a.grid, &settings)?;
            if a.json {
                print_json(&report)?;
            } else {
                print!("{}", report.to_text());
                println!("wrote {}", a.output.display());
            }
        }
        Command::Render(a) => {
            let mut scene = load_scene(&a.scene)?;
            if let Some(v) = &a.direction {
                let [x, y, z] = v[..] else {
                    bail!("--direction takes three numbers X,Y,Z, got {}", v.len())
                };
                scene.camera.direction = [x, y, z];
            }
            if let Some(s) = &a.size {
                let parsed = s.split_once('x').and_then(|(w, h)| Some([w.parse().ok()?, h.parse().ok()?]));
                scene.camera.image =
                    parsed.ok_or_else(|| anyhow!("--size {s:?}: expected WIDTHxHEIGHT, e.g. 512x256"))?;
            }
            if let Some(w) = a.view_width {
                scene.camera.width = w;
            }
            let r = &mut scene.render;
            if let Some(i) = a.interpolation {
                r.interpolation = i;
            }
            if let Some(p) = a.padding {
                r.padding = p;
            }
            if a.premultiply {
                r.premultiply = true;
            }
            if let Some(d) = a.depth {
                r.depth = d;
            }
            if let Some(e) = a.exposure {
                r.exposure = e;
            }
            scene.validate_values().map_err(|e| anyhow!("{e:#}").context("command-line render options"))?;
            let request = cumulus::render::command::RenderRequest {
                inputs: a.inputs,
                output: a.output,
                frames: a.frames,
                save_spectra: a.save_spectra,
                reference: a.reference,
            };
            let report = cumulus::render::command::render_files(&scene, &request)?;
            if a.json {
                print_json(&report)?;
            } else {
                print!("{}", report.to_text());
                for p in &report.outputs {
                    println!("wrote {}", p.display());
                }
            }
        }
        Command::Compare { scene, out, blender, script, samples, json } => {
            let scene = load_scene(&scene)?;
            let script = script.unwrap_or_else(cumulus::compare::default_script);
            let r = cumulus::compare::compare(&scene, &out, &blender, &script, samples.max(1))?;
            if json {
                print_json(&r)?;
            } else {
                for (name, m) in [
                    ("preview vs Cycles path-traced", &r.preview_vs_path_traced),
                    ("preview vs Cycles baked", &r.preview_vs_baked),
                    ("Cycles baked vs path-traced", &r.baked_vs_path_traced),
                ] {
                    println!(
                        "{name:<30} RMSE {:.4}  relative RMSE {:.4}  mean relative error on the cloud {:.4}  SSIM {:.4}",
                        m.rmse, m.relative_rmse, m.mean_relative_error_on_cloud, m.ssim
                    );
                }
                let t = &r.seconds;
                println!(
                    "times: pipeline {:.1} s, preview frame {:.1} ms, Cycles baked {:.1} s, path-traced {:.1} s; heat map full scale {:.4}",
                    t.pipeline,
                    t.preview_frame * 1e3,
                    t.cycles_baked,
                    t.cycles_path_traced,
                    r.heat_map_scale
                );
                for p in &r.outputs {
                    println!("wrote {}", p.display());
                }
            }
        }
        Command::LightAccuracy { size, paths, bands, directions, json } => {
            if !(4..=64).contains(&size) || paths == 0 || !(1..=8).contains(&bands) || directions < 6 {
                bail!("--size must be 4..=64, --paths at least 1, --bands 1..=8, --directions at least 6");
            }
            let s =
                light::accuracy::AccuracySettings { size, paths, bands, directions, ..Default::default() };
            let results = light::accuracy::run(&s)?;
            if json {
                print_json(&results)?;
            } else {
                print!("{}", light::accuracy::to_text(&s, &results));
            }
        }
    }
    Ok(())
}
