//! `cumulus farm slurm SCENE` and `cumulus farm gather SCENE`.

use std::path::PathBuf;

use anyhow::{bail, Result};

use super::print_json;
use crate::farm::{self, Resources};
use crate::scene::Scene;

#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    command: Farm,
}

#[derive(clap::Subcommand)]
enum Farm {
    /// Write the scene's sbatch scripts (a job array per stage of its units), and submit them with --submit
    Slurm(SlurmArgs),
    /// Check every unit's outputs; write the manifest, combined report and contact sheet, or name what is missing
    Gather(GatherArgs),
}

#[derive(clap::Args)]
struct SlurmArgs {
    /// Scene file (TOML), on a filesystem every node sees
    scene: PathBuf,
    /// Submit the scripts with sbatch (stage 2 after stage 1)
    #[arg(long)]
    submit: bool,
    /// Slurm partition
    #[arg(long)]
    partition: Option<String>,
    /// Slurm account
    #[arg(long)]
    account: Option<String>,
    /// Time limit per unit in Slurm's format (default: 3x the plan's estimate, at least 10 minutes)
    #[arg(long)]
    time: Option<String>,
    /// CPUs per unit
    #[arg(long, default_value_t = 1)]
    cpus: usize,
    /// The cumulus executable the nodes run (default: this one)
    #[arg(long)]
    exe: Option<PathBuf>,
    /// Print JSON instead of text
    #[arg(long)]
    json: bool,
}

#[derive(clap::Args)]
struct GatherArgs {
    /// Scene file (TOML)
    scene: PathBuf,
    /// Submit the incomplete units again (as submitted before)
    #[arg(long)]
    resubmit: bool,
    /// Print JSON instead of text
    #[arg(long)]
    json: bool,
}

pub fn run(a: &Args) -> Result<()> {
    match &a.command {
        Farm::Slurm(a) => slurm(a),
        Farm::Gather(a) => gather(a),
    }
}

fn slurm(a: &SlurmArgs) -> Result<()> {
    if !(1..=1024).contains(&a.cpus) {
        bail!("--cpus must be 1..=1024, got {}", a.cpus);
    }
    let scene = Scene::load(&a.scene)?;
    let units = crate::units::units(&scene)?;
    let exe = match &a.exe {
        Some(e) => e.clone(),
        None => std::env::current_exe()?,
    };
    let r = Resources {
        partition: a.partition.clone(),
        account: a.account.clone(),
        time: a.time.clone(),
        cpus: a.cpus,
        exe,
    };
    let mut s = farm::write_scripts(&a.scene, &scene, &units, &r)?;
    if a.submit {
        s.jobs = farm::submit(&s, None)?;
    }
    let record = farm::write_submission(&s)?;
    if a.json {
        return print_json(&s);
    }
    for st in &s.stages {
        println!("wrote {} ({} units)", st.script.display(), st.units.len());
    }
    println!("wrote {}", record.display());
    if !s.jobs.is_empty() {
        println!("submitted jobs {}", s.jobs.join(", "));
    }
    Ok(())
}

fn gather(a: &GatherArgs) -> Result<()> {
    let scene = Scene::load(&a.scene)?;
    let submission = farm::read_submission(&a.scene)?;
    let units = crate::units::units(&scene)?;
    let g = farm::gather(&a.scene, &scene, &units)?;
    let mut resubmitted = Vec::new();
    if a.resubmit && !g.incomplete.is_empty() {
        let Some(s) = &submission else {
            bail!(
                "{}: nothing was submitted (no {})",
                a.scene.display(),
                farm::beside(&a.scene, ".farm.json").display()
            );
        };
        let mut only: Vec<usize> = g.incomplete.iter().map(|u| u.index).collect();
        // A stage-2 unit reads stage 1's files: it runs again after them.
        if units.iter().any(|u| u.stage == 1 && only.contains(&u.index)) {
            only.extend(units.iter().filter(|u| u.stage == 2).map(|u| u.index));
            only.sort_unstable();
            only.dedup();
        }
        resubmitted = farm::submit(s, Some(&only))?;
    }
    if a.json {
        print_json(&serde_json::json!({ "gathered": g, "resubmitted": resubmitted }))?;
    } else {
        for u in &g.incomplete {
            println!("{}:", u.label);
            for p in &u.problems {
                println!("  {p}");
            }
        }
        for p in [&g.manifest, &g.report, &g.contact_sheet].into_iter().flatten() {
            println!("wrote {}", p.display());
        }
        if !resubmitted.is_empty() {
            println!("resubmitted as jobs {}", resubmitted.join(", "));
        }
    }
    if !g.incomplete.is_empty() && resubmitted.is_empty() {
        let names: Vec<String> = g.incomplete.iter().map(|u| u.label.clone()).collect();
        bail!(
            "{} of {} units are incomplete: {} (cumulus farm gather --resubmit runs them again)",
            g.incomplete.len(),
            g.units,
            names.join(", ")
        );
    }
    Ok(())
}
