//! `cumulus light IN.vdb OUT.vdb`: lights the density grid of any `.vdb`
//! with the scene's lighting, adjusted by the options.

use crate::grid::names;
use std::path::{Path, PathBuf};

use anyhow::{anyhow, bail, Context, Result};

use super::{load_scene, print_json, InputFrameArgs, OutputFrameArgs};
use crate::grid::frame::Frame;
use crate::light::{self, lit_grid, LightReport, Settings};
use crate::scene::{LightMode, NoiseOf};
use crate::vdb::{self, Region};

// Numeric options take negative values as written (`--g -0.99`).
#[derive(clap::Args)]
#[command(allow_negative_numbers = true)]
pub struct Args {
    /// Input .vdb with a density grid (σt in 1/world-unit)
    input: PathBuf,
    /// Output .vdb: the density and the SH grids
    output: PathBuf,
    /// Scene whose [lighting], [sun], [sky] and [ground] to use (the default scene's without)
    #[arg(long)]
    scene: Option<PathBuf>,
    /// Name of the density grid in the input
    #[arg(long, default_value = names::DENSITY)]
    grid: String,
    /// SH bands (1..=8)
    #[arg(long)]
    bands: Option<usize>,
    /// fast (one sweep), converged (iterated to --tolerance) or path_traced
    /// (Monte Carlo light tracing to --noise or --time-budget)
    #[arg(long, value_enum)]
    mode: Option<LightMode>,
    /// Path-traced mode: stop at this RMS relative noise of band 0 (e.g. 0.01)
    #[arg(long)]
    noise: Option<f64>,
    /// Path-traced mode: judge --noise on the light as the scene colours it
    /// (light, the default) or on each light component alone (components)
    #[arg(long, value_enum)]
    noise_of: Option<NoiseOf>,
    /// Path-traced mode: seconds for the whole bake at most
    #[arg(long)]
    time_budget: Option<f64>,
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
    /// Without δ-M truncation of the phase function's forward peak (on by default)
    #[arg(long)]
    no_delta_m: bool,
    /// Leave this grid of the input out of the output (repeat for several; the output
    /// otherwise keeps every other float and vec3 grid, e.g. velocity and temperature)
    #[arg(long, value_name = "NAME")]
    drop: Vec<String>,
    #[command(flatten)]
    input_frame: InputFrameArgs,
    #[command(flatten)]
    output_frame: OutputFrameArgs,
    /// Print JSON instead of text
    #[arg(long)]
    json: bool,
}

pub fn run(a: &Args) -> Result<()> {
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
    if let Some(v) = a.noise {
        lt.noise = v;
    }
    if let Some(v) = a.noise_of {
        lt.noise_of = v;
    }
    if let Some(v) = a.time_budget {
        lt.time_budget = v;
    }
    if a.allow_unconverged {
        lt.allow_unconverged = true;
    }
    if a.no_delta_m {
        lt.delta_m = false;
    }
    if let Some(v) = &a.sun {
        let [x, y, z] = v[..] else { bail!("--sun takes three numbers X,Y,Z, got {}", v.len()) };
        scene.sun.direction = [x, y, z];
    }
    scene.validate_values().map_err(|e| anyhow!("{e:#}").context("command-line lighting options"))?;
    let settings = light::Settings::from_scene(&scene);
    let frames = (a.input_frame, a.output_frame.frame());
    let (report, kept) = light_file(&a.input, &a.output, &a.grid, &a.drop, frames, &settings)?;
    if a.json {
        print_json(&report)?;
    } else {
        print!("{}", report.to_text());
        if !kept.is_empty() {
            println!("kept from the input: {}", kept.join(", "));
        }
        println!("wrote {}", a.output.display());
    }
    Ok(())
}

/// Reads grid `grid` of `input` as σt, lights it and writes `output`: the
/// input's density (renamed `density`), every SH grid, the input's other
/// float and vec3 grids but those in `drop` (velocity for motion blur,
/// temperature for fire: a lit file is still the simulation's), and the
/// metadata of both the input file and the lighting. Light grids already in
/// the input belong to an older light and are left out. The input is read in
/// its frame and lit upright; the output is written in `frames.1` (its SH
/// coefficients keep cumulus's Z-up directions, docs/engines.md). Returns
/// the report and the names of the grids kept.
fn light_file(
    input: &Path,
    output: &Path,
    grid: &str,
    drop: &[String],
    (input_frame, output_frame): (InputFrameArgs, Frame),
    settings: &Settings,
) -> Result<(LightReport, Vec<String>)> {
    if !output.extension().is_some_and(|e| e.eq_ignore_ascii_case("vdb")) {
        bail!(
            "{}: the output is a .vdb; name it so (cumulus convert makes other formats of it)",
            output.display()
        );
    }
    if input == output || (output.exists() && same_file(input, output)) {
        bail!("{}: the output would replace the input; write to another file", output.display());
    }
    let header = vdb::inspect(input, false)?;
    crate::lit_file::find(input, &header, grid)?;
    if let Some(d) = drop.iter().find(|d| !header.grids.iter().any(|g| &g.name == *d)) {
        bail!("--drop {d}: {} has no grid of that name", input.display());
    }
    let others: Vec<&str> = header
        .grids
        .iter()
        .filter(|g| g.name != grid && g.name != lit_grid::DENSITY && !lit_grid::is_light_grid(&g.name))
        .filter(|g| !drop.contains(&g.name) && (g.is_scalar() || g.is_vector()))
        .map(|g| g.name.as_str())
        .collect();
    let frame = input_frame.frame(&header.metadata).with_context(|| input.display().to_string())?;
    let density = crate::lit_file::read_density(input, &header, grid, &frame)?;
    let lit =
        light::light(&density, settings).with_context(|| format!("{}: grid '{grid}'", input.display()))?;
    let mut grids = crate::lit_file::grids(&density, &lit)?;
    if !others.is_empty() {
        let kept = vdb::read_grids(input, &others, Region::Active)
            .with_context(|| format!("keeping {} (leave a grid out with --drop NAME)", others.join(", ")))?;
        for g in kept {
            grids.push(frame.to_cumulus(g, false)?);
        }
    }
    let mut metadata = header.metadata.clone();
    metadata.retain(|k, _| !vdb::is_reserved_key(k));
    metadata.extend(lit_grid::metadata(&lit));
    crate::export::vdb::write_in_frame(output, grids, metadata, &output_frame, false)?;
    Ok((lit.report, others.into_iter().map(String::from).collect()))
}

fn same_file(a: &Path, b: &Path) -> bool {
    match (a.canonicalize(), b.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    }
}
