//! `cumulus info`: what `.vdb` files hold.

use std::collections::BTreeMap;
use std::fmt::Write;
use std::path::PathBuf;

use anyhow::{Context, Result};
use serde::Serialize;

use super::{print_json, InputFrameArgs};
use crate::grid::frame::{Frame, Up};
use crate::grid::{Meta, Metadata};
use crate::light::lit_grid;
use crate::vdb::{self, FileInfo, GridInfo};

#[derive(clap::Args)]
pub struct Args {
    /// .vdb files to describe
    #[arg(required = true)]
    files: Vec<PathBuf>,
    #[command(flatten)]
    input_frame: InputFrameArgs,
    /// Print JSON instead of text
    #[arg(long)]
    json: bool,
}

/// A file as `info` describes it: what it holds, the frame cumulus reads it
/// in, each grid's box in that frame, and notes on what looks amiss.
#[derive(Serialize)]
struct Described {
    #[serde(flatten)]
    info: FileInfo,
    frame: Frame,
    /// Each grid's active box in cumulus's frame (Z-up, metres), by name.
    upright_boxes: BTreeMap<String, [[f64; 3]; 2]>,
    notes: Vec<String>,
}

pub fn run(a: &Args) -> Result<()> {
    let described = a
        .files
        .iter()
        .map(|p| {
            // Every grid is read, values included (for the statistics).
            let info = vdb::inspect(p, true)?;
            let frame = a.input_frame.frame(&info.metadata).with_context(|| p.display().to_string())?;
            let upright_boxes =
                info.grids.iter().filter_map(|g| Some((g.name.clone(), upright_box(g, &frame)?))).collect();
            let notes = notes(&info, &frame, &upright_boxes, a.input_frame.density_scale.is_some());
            Ok(Described { info, frame, upright_boxes, notes })
        })
        .collect::<Result<Vec<_>>>()?;
    if a.json {
        print_json(&described)
    } else {
        print!("{}", to_text(&described));
        Ok(())
    }
}

/// The world box of the centres of `g`'s active voxels, stood in cumulus's frame.
fn upright_box(g: &GridInfo, frame: &Frame) -> Option<[[f64; 3]; 2]> {
    let (lo, hi) = g.bbox?;
    let m = &g.index_to_world;
    let mut b = [[f64::INFINITY; 3], [f64::NEG_INFINITY; 3]];
    for corner in 0..8 {
        let ijk: [f64; 3] = std::array::from_fn(|a| if corner >> a & 1 == 0 { lo[a] } else { hi[a] } as f64);
        let world: [f64; 3] =
            std::array::from_fn(|r| (0..3).map(|c| m[r][c] * ijk[c]).sum::<f64>() + m[r][3]);
        let p = frame.point_to_cumulus(world);
        for a in 0..3 {
            b[0][a] = b[0][a].min(p[a]);
            b[1][a] = b[1][a].max(p[a]);
        }
    }
    Some(b)
}

/// A density whose values all lie in 0–1 in a file cumulus did not write is
/// likely a fog density without a unit (what Houdini and Blender write),
/// not σt per unit length: said, with the optical depth it would have.
fn notes(
    info: &FileInfo,
    frame: &Frame,
    boxes: &BTreeMap<String, [[f64; 3]; 2]>,
    scale_given: bool,
) -> Vec<String> {
    let by_cumulus =
        matches!(info.metadata.get("creator"), Some(Meta::String(c)) if c.starts_with("cumulus"));
    let Some(g) = info.grids.iter().find(|g| g.name == lit_grid::DENSITY) else { return vec![] };
    let (Some(s), Some(b)) = (&g.stats, boxes.get(&g.name)) else { return vec![] };
    if by_cumulus || scale_given || !(s.min >= 0.0 && s.max > 0.0 && s.max <= 1.0) {
        return vec![];
    }
    let height = b[1][2] - b[0][2] + g.voxel_size[0] * frame.units.metres;
    let tau = s.max / frame.units.metres * height;
    vec![format!(
        "density lies within 0–1 (max {:.4}), as a fog density without a unit does; cumulus reads it as σt \
         per {} of length, so at its densest it would be τ = {tau:.3} across the cloud's {height:.1} m height. \
         If it is a fog, give --density-scale FACTOR (σt per unit = FACTOR × density).",
        s.max, frame.units
    )]
}

fn to_text(files: &[Described]) -> String {
    let mut out = String::new();
    for d in files {
        let f = &d.info;
        let _ = writeln!(
            out,
            "{}: {} grid(s), file format {}, written by OpenVDB {}",
            f.path.display(),
            f.grids.len(),
            f.file_version,
            f.library_version
        );
        write_meta(&mut out, "  ", &f.metadata);
        for g in &f.grids {
            let _ = writeln!(
                out,
                "  {} ({}{}, {:?})",
                g.name,
                g.value_type,
                if g.half_float { ", saved as half" } else { "" },
                g.class
            );
            match g.bbox {
                Some((lo, hi)) => {
                    let dims = [0, 1, 2].map(|a| hi[a] - lo[a] + 1);
                    let _ =
                        writeln!(out, "    active bbox {lo:?}..{hi:?} ({}x{}x{})", dims[0], dims[1], dims[2]);
                }
                None => {
                    let _ = writeln!(out, "    no active voxels");
                }
            }
            let t = g.translation();
            let _ = writeln!(
                out,
                "    voxel size {:?}, index (0,0,0) at world {:?}{}",
                g.voxel_size,
                t,
                if g.linear { "" } else { ", non-linear transform" }
            );
            if let Some([lo, hi]) = d.upright_boxes.get(&g.name).filter(|_| !d.frame.is_cumulus()) {
                let size = [0, 1, 2].map(|a| hi[a] - lo[a]);
                let _ = writeln!(
                    out,
                    "    upright in metres (Z-up): voxel centres {lo:.3?}..{hi:.3?}, {:.3} x {:.3} x {:.3} m",
                    size[0], size[1], size[2]
                );
            }
            let _ = write!(out, "    active voxels {}", g.active_voxels);
            if let Some(s) = &g.stats {
                let what = if g.is_vector() { " (of |v|)" } else { "" };
                let _ = write!(out, ", min {:.6} max {:.6} mean {:.6}{what}", s.min, s.max, s.mean);
                if s.nonfinite > 0 {
                    let _ = write!(out, ", {} NaN or Inf", s.nonfinite);
                }
            }
            out.push('\n');
            let shown: Metadata = g
                .metadata
                .iter()
                .filter(|(k, _)| !vdb::is_reserved_key(k))
                .map(|(k, v)| (k.clone(), v.clone()))
                .collect();
            write_meta(&mut out, "    ", &shown);
        }
        if !d.frame.is_cumulus() {
            let fr = &d.frame;
            let _ = writeln!(
                out,
                "  read as {}-up, 1 unit = {} m, density × {}",
                if fr.up == Up::Y { "Y" } else { "Z" },
                fr.units.metres,
                fr.density_scale
            );
        }
        for n in &d.notes {
            let _ = writeln!(out, "  note: {n}");
        }
    }
    out
}

fn write_meta(out: &mut String, indent: &str, meta: &Metadata) {
    for (k, v) in meta {
        let text = match v {
            Meta::String(s) => format!("{s:?}"),
            Meta::Int(i) => i.to_string(),
            Meta::Float(f) => f.to_string(),
            Meta::Bool(b) => b.to_string(),
            Meta::Vec3(v) => format!("{v:?}"),
            Meta::Other { type_name, text } => format!("{text} ({type_name})"),
        };
        let _ = writeln!(out, "{indent}{k} = {text}");
    }
}
