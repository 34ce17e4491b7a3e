//! `cumulus info`: what `.vdb` files hold.

use std::fmt::Write;
use std::path::{Path, PathBuf};

use anyhow::Result;

use super::print_json;
use crate::grid::{Meta, Metadata};
use crate::vdb::{self, FileInfo};

#[derive(clap::Args)]
pub struct Args {
    /// .vdb files to describe
    #[arg(required = true)]
    files: Vec<PathBuf>,
    /// Print JSON instead of text
    #[arg(long)]
    json: bool,
}

pub fn run(a: &Args) -> Result<()> {
    let infos = inspect_files(&a.files)?;
    if a.json {
        print_json(&infos)
    } else {
        print!("{}", to_text(&infos));
        Ok(())
    }
}

/// Reads every grid of every file, values included (for the statistics).
fn inspect_files(paths: &[impl AsRef<Path>]) -> Result<Vec<FileInfo>> {
    paths.iter().map(|p| vdb::inspect(p.as_ref(), true)).collect()
}

fn to_text(files: &[FileInfo]) -> String {
    let mut out = String::new();
    for f in files {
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
