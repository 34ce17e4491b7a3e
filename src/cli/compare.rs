//! `cumulus compare`: the preview beside Cycles renders (baked light and
//! path-traced) of the same scene, camera and sun.

use std::path::PathBuf;

use anyhow::Result;

use super::{load_scene, print_json};

#[derive(clap::Args)]
pub struct Args {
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
    /// Cycles samples per pixel (each of the two path-traced renders)
    #[arg(long, default_value_t = 256)]
    samples: usize,
    /// Cycles volume bounces for the path-traced renders
    #[arg(long, default_value_t = 256)]
    bounces: usize,
    /// Print JSON instead of text
    #[arg(long)]
    json: bool,
}

pub fn run(a: &Args) -> Result<()> {
    let scene = load_scene(&a.scene)?;
    let script = a.script.clone().unwrap_or_else(crate::compare::default_script);
    let cycles = crate::compare::Cycles { samples: a.samples.max(1), bounces: a.bounces };
    let r = crate::compare::compare(&scene, &a.out, &a.blender, &script, cycles)?;
    if a.json {
        return print_json(&r);
    }
    for (name, m) in [
        ("preview vs Cycles path-traced", &r.preview_vs_path_traced),
        ("preview vs Cycles baked", &r.preview_vs_baked),
        ("Cycles baked vs path-traced", &r.baked_vs_path_traced),
        ("ray-marched vs path-traced", &r.ray_marched_vs_path_traced),
        ("path-traced vs path-traced", &r.path_traced_noise),
    ] {
        println!(
            "{name:<30} RMSE {:.4}  relative RMSE {:.4}  mean relative error on the cloud {:.4}  SSIM {:.4}",
            m.rmse, m.relative_rmse, m.mean_relative_error_on_cloud, m.ssim
        );
    }
    let m = &r.mean_on_cloud;
    println!(
        "mean on the cloud: preview {:.4} ({:+.1}%), ray-marched {:.4} ({:+.1}%), baked {:.4} ({:+.1}%), path-traced {:.4} and {:.4} (two seeds); the sky behind {:.4}",
        m.preview,
        100.0 * (m.preview / m.path_traced - 1.0),
        m.ray_marched,
        100.0 * (m.ray_marched / m.path_traced - 1.0),
        m.baked,
        100.0 * (m.baked / m.path_traced - 1.0),
        m.path_traced,
        m.path_traced_second,
        m.background
    );
    let t = &r.seconds;
    println!(
        "times: pipeline {:.1} s, preview frame {:.1} ms, Cycles baked {:.1} s, path-traced {:.1} s and {:.1} s ({} samples, {} bounces); heat map full scale {:.4}",
        t.pipeline,
        t.preview_frame * 1e3,
        t.cycles_baked,
        t.cycles_path_traced[0],
        t.cycles_path_traced[1],
        r.cycles.samples,
        r.cycles.bounces,
        r.heat_map_scale
    );
    for p in &r.outputs {
        println!("wrote {}", p.display());
    }
    Ok(())
}
