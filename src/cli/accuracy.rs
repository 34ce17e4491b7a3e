//! `cumulus accuracy`: the sweep of every accuracy knob on four clouds, and
//! its page (`docs/accuracy.md` in this repository).

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};

use super::print_json;
use crate::accuracy::{self, page, plot, Options, Report};
use crate::compare::Cycles;

#[derive(clap::Args)]
pub struct Args {
    /// A small version: smaller clouds and images, one run per stage, Cycles on the default cloud only
    #[arg(long)]
    quick: bool,
    /// The page to write; its plot and images go to a folder beside it named after it, its report
    /// beside it as JSON
    #[arg(long, default_value = "accuracy.md")]
    page: PathBuf,
    /// Without the Cycles renders
    #[arg(long)]
    no_cycles: bool,
    /// Cycles samples per pixel (default 128; 16 with --quick)
    #[arg(long)]
    samples: Option<usize>,
    /// Cycles volume bounces (default 128; 32 with --quick)
    #[arg(long)]
    bounces: Option<usize>,
    /// Runs per stage, the median reported (default 3; 1 with --quick)
    #[arg(long)]
    repeats: Option<usize>,
    /// A .vdb with a `density` grid made by another program, instead of baking a Mantaflow smoke
    #[arg(long)]
    foreign: Option<PathBuf>,
    /// The Blender executable (Cycles renders and the Mantaflow bake)
    #[arg(long, default_value = "blender")]
    blender: PathBuf,
    /// A previous run's JSON report: the page states how far this run's errors and times are from it
    #[arg(long)]
    previous: Option<PathBuf>,
    /// Print the report as JSON
    #[arg(long)]
    json: bool,
}

fn folder_beside(page: &Path) -> PathBuf {
    let stem =
        page.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "accuracy".into());
    page.with_file_name(stem)
}

pub fn run(a: &Args) -> Result<()> {
    if a.page.extension().and_then(|e| e.to_str()) != Some("md") {
        bail!("{}: --page must be a .md file", a.page.display());
    }
    let repeats = a.repeats.unwrap_or(if a.quick { 1 } else { 3 });
    if !(1..=20).contains(&repeats) {
        bail!("--repeats must be 1..=20, got {repeats}");
    }
    let samples = a.samples.unwrap_or(if a.quick { 16 } else { 128 });
    let bounces = a.bounces.unwrap_or(if a.quick { 32 } else { 128 });
    if !(1..=65536).contains(&samples) || bounces > 4096 {
        bail!("--samples must be 1..=65536 and --bounces at most 4096");
    }
    let previous: Option<Report> = match &a.previous {
        Some(p) => Some(
            serde_json::from_str(
                &std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?,
            )
            .with_context(|| format!("{}: not an accuracy report", p.display()))?,
        ),
        None => None,
    };
    let options = Options {
        quick: a.quick,
        repeats,
        cycles: (!a.no_cycles).then_some(Cycles { samples, bounces }),
        cycles_everywhere: !a.quick,
        blender: a.blender.clone(),
        foreign: a.foreign.clone(),
        work: std::env::temp_dir().join(format!("cumulus-accuracy-{}", std::process::id())),
    };
    let command = format!("cumulus {}", std::env::args().skip(1).collect::<Vec<_>>().join(" "));
    let mut frames = Vec::new();
    let result = accuracy::run(&options, &command, &mut frames);
    let _ = std::fs::remove_dir_all(&options.work);
    let report = result?;
    let folder = folder_beside(&a.page);
    std::fs::create_dir_all(&folder).with_context(|| format!("creating {}", folder.display()))?;
    let rel = |f: &str| {
        format!("{}/{f}", folder.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default())
    };
    plot::draw(&report, &folder.join("front.png"))?;
    let mut images = Vec::new();
    for (i, (cloud, setting, frame)) in frames.iter().enumerate() {
        let file = format!("{cloud}_{i}.png");
        crate::render::picture::write(&folder.join(&file), frame, 1.0)?;
        images.push((cloud.clone(), setting.clone(), rel(&file)));
    }
    let text = page::write(&report, &images, &rel("front.png"), previous.as_ref());
    crate::output::write_text(&a.page, &text)?;
    crate::output::write_text(&a.page.with_extension("json"), &serde_json::to_string_pretty(&report)?)?;
    if a.json {
        return print_json(&report);
    }
    println!("wrote {} ({:.0} s)", a.page.display(), report.seconds);
    if let Some(s) = page::summary(&report) {
        println!("{s}");
    }
    for c in &report.clouds {
        for u in &c.uses {
            println!(
                "{:<10} {:<18} {}",
                c.name,
                u.name,
                u.setting.as_ref().map_or("nothing fits".into(), |s| format!(
                    "{s} ({:.3} s, rel. RMSE {:.3})",
                    u.seconds, u.relative_rmse
                ))
            );
        }
    }
    Ok(())
}
