//! `cumulus convert`: between `.vdb`, raw f32 with a sidecar, and `.npy`.

use std::path::PathBuf;

use anyhow::{anyhow, bail, Result};

use super::{parse_nano_values, print_json, InputFrameArgs, OutputFrameArgs};
use crate::convert::{self, ConvertOptions};
use crate::export::raw::SidecarFormat;
use crate::vdb::Compression;

#[derive(clap::Args)]
pub struct Args {
    /// Input file (.vdb, .raw with its sidecar, or .npy)
    input: PathBuf,
    /// Output file (.vdb, .nvdb for NanoVDB, .raw or .npy)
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
    /// Resample to this voxel size in world units (trilinear; same world-space box)
    #[arg(long, value_name = "SIZE", conflicts_with = "resample")]
    voxel_size: Option<f64>,
    /// Resample by this factor of the resolution: 0.5 halves the voxels per axis, 2 doubles them
    #[arg(long, value_name = "FACTOR")]
    resample: Option<f64>,
    /// How a .nvdb stores float grids: float (exact), fp16 or fp8 (quantised
    /// per 8³ block); NAME=KIND for one grid (repeat)
    #[arg(long = "values", value_name = "[NAME=]KIND")]
    values: Vec<String>,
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
    #[command(flatten)]
    input_frame: InputFrameArgs,
    #[command(flatten)]
    output_frame: OutputFrameArgs,
    /// Print JSON instead of text
    #[arg(long)]
    json: bool,
}

pub fn run(a: Args) -> Result<()> {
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
    if let Some(f) = a.resample {
        if !(f.is_finite() && (1.0 / 64.0..=8.0).contains(&f)) {
            bail!("--resample {f}: expected a factor between 1/64 and 8 (0.5 halves the voxels per axis)");
        }
    }
    if !(a.npy_voxel_size.is_finite() && a.npy_voxel_size > 0.0) {
        bail!("--npy-voxel-size must be positive");
    }
    let (nano_values, nano_grid_values) = parse_nano_values(&a.values)?;
    if !a.values.is_empty() && !a.output.extension().is_some_and(|e| e.eq_ignore_ascii_case("nvdb")) {
        bail!("--values applies only to a .nvdb output, not {}", a.output.display());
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
        resample: a.resample,
        allow_nonfinite: a.allow_nonfinite,
        overwrite_input: a.overwrite_input,
        sidecar: a.sidecar,
        npy_voxel_size: a.npy_voxel_size,
        npy_origin: [0.0; 3],
        nano_values,
        nano_grid_values,
        input_frame: a.input_frame.choice(),
        output_frame: a.output_frame.frame(),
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
    Ok(())
}
