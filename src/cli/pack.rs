//! `cumulus pack LIT.vdb OUT.vdb|OUT.nvdb`: a lit cloud's light packed into
//! 8 channels for game engines and renderers that read emission and
//! density grids (`export::engine`, docs/engines.md).

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use serde::Serialize;

use super::{parse_nano_values, print_json, InputFrameArgs, OutputFrameArgs};
use crate::export::engine;
use crate::grid::{GridData, NanoValues};
use crate::light::lit_grid::{self, LitGrids};
use crate::vdb::{self, Region, WriteOptions};

#[derive(clap::Args)]
pub struct Args {
    /// A lit .vdb (density and sh_* grids, as `cumulus run` or `cumulus light` write)
    input: PathBuf,
    /// Output: .vdb, or .nvdb (NanoVDB) for GPU renderers and engines
    output: PathBuf,
    /// How a .nvdb stores float grids: float, fp16 or fp8; NAME=KIND for one grid (repeat)
    #[arg(long = "values", value_name = "[NAME=]KIND")]
    values: Vec<String>,
    #[command(flatten)]
    input_frame: InputFrameArgs,
    #[command(flatten)]
    output_frame: OutputFrameArgs,
    /// Print JSON instead of text
    #[arg(long)]
    json: bool,
}

#[derive(Serialize)]
struct Report {
    input: PathBuf,
    output: PathBuf,
    grids: Vec<String>,
    /// Channels in all (scalars 1, vectors 3): at most 8.
    channels: usize,
    formula: &'static str,
    /// The packed J(d) against the SH light's: relative RMS over the lit
    /// voxels, 64 directions and three colours (`export::engine::packing_error`).
    packing_error: f64,
}

pub fn run(a: &Args) -> Result<()> {
    let nano = a.output.extension().is_some_and(|e| e.eq_ignore_ascii_case("nvdb"));
    if !nano && !a.output.extension().is_some_and(|e| e.eq_ignore_ascii_case("vdb")) {
        bail!("{}: the output must end in .vdb or .nvdb", a.output.display());
    }
    if !nano && !a.values.is_empty() {
        bail!("--values applies only to a .nvdb output, not {}", a.output.display());
    }
    let (default_values, named_values) = parse_nano_values(&a.values)?;
    let source = a.input.display().to_string();
    let info = vdb::inspect(&a.input, false)?;
    let density = crate::render::cloud::density_info(&info, &source)?;
    let Some((lo, hi)) = density.bbox else { bail!("{source}: grid 'density' has no active voxels") };
    let names: Vec<&str> = std::iter::once(lit_grid::DENSITY)
        .chain(info.grids.iter().filter(|g| lit_grid::is_light_grid(&g.name)).map(|g| g.name.as_str()))
        .collect();
    if names.len() == 1 {
        bail!("{source}: no sh_* grids; light the file with `cumulus light` first");
    }
    let frame = a.input_frame.frame(&info.metadata).with_context(|| source.clone())?;
    let mut grids = frame
        .all_to_cumulus(vdb::read_grids(&a.input, &names, Region::Bounds(lo, hi))?, lit_grid::DENSITY)?;
    let GridData::Scalar(sigma_t) = grids.remove(0).data else {
        bail!("{source}: grid 'density' is not a scalar grid")
    };
    let meta = crate::render::cloud::metadata(&info, &source)?;
    let lit = LitGrids::read(&sigma_t, grids, &meta, &source)?;
    let (packed, error) = engine::pack(&sigma_t, lit, &meta)?;
    let packed = packed.in_frame(&a.output_frame.frame())?;
    let mut file_meta = packed.metadata.clone();
    for k in ["scene", "creator"] {
        if let Some(v) = info.metadata.get(k) {
            file_meta.insert(k.into(), v.clone());
        }
    }
    if nano {
        for (name, _) in &named_values {
            if !packed.grids.iter().any(|g| g.name == *name) {
                bail!("--values {name}=…: the packed file has no grid '{name}'");
            }
        }
        let values: Vec<NanoValues> = packed
            .grids
            .iter()
            .map(|g| match (named_values.iter().find(|(n, _)| *n == g.name), &g.data) {
                (Some((_, v)), _) => *v,
                (None, GridData::Scalar(_)) => default_values,
                (None, GridData::Vector(_)) => NanoValues::Float,
            })
            .collect();
        vdb::write_nanovdb(&a.output, &packed.grids, &values, &WriteOptions::default())?;
    } else {
        vdb::write(&a.output, &packed.grids, &file_meta, &WriteOptions::default())?;
    }
    let channels =
        packed.grids.iter().map(|g| if matches!(g.data, GridData::Vector(_)) { 3 } else { 1 }).sum();
    let report = Report {
        input: a.input.clone(),
        output: a.output.clone(),
        grids: packed.grids.iter().map(|g| g.name.clone()).collect(),
        channels,
        formula: engine::FORMULA,
        packing_error: error,
    };
    if a.json {
        print_json(&report)
    } else {
        println!("{}: {} ({} channels)", report.output.display(), report.grids.join(", "), report.channels);
        println!("{}", report.formula);
        println!(
            "packed J(d) against the SH light: {:.2}% RMS over the lit voxels and {} directions",
            100.0 * error,
            engine::ERROR_DIRECTIONS
        );
        Ok(())
    }
}
