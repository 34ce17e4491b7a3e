//! The long fuzz campaign (`cargo bench --bench fuzz`, release build): the
//! same mutation engine and contract as `tests/fuzz.rs`, with more inputs.
//! Prints, per command, the tries, clean errors, accepted-valid outputs,
//! signals, panics, hangs, runs that left files behind and other breaches;
//! the same for scenes; then every failure with the input's description.
//!
//! Counts from the environment:
//! - `CUMULUS_FUZZ_PER_KIND` mutants of each kind per base file (default 8:
//!   six bases, nine kinds, four commands, about 1750 runs; 18 minutes on
//!   this machine, shared, with today's in-process reader)
//! - `CUMULUS_FUZZ_SCENES` scene mutants through `plan` (default 500)
//! - `CUMULUS_FUZZ_SCENE_RUNS` accepted ones through `run` (default 40;
//!   scenes take about a minute)
//! - `CUMULUS_FUZZ_WORKERS` runs at a time (default 2)
//! - `CUMULUS_FUZZ_SEED`, `CUMULUS_FUZZ_KILL_AFTER` (default 30 s),
//!   `CUMULUS_FUZZ_READ_TIMEOUT` (default 5 s)
//! - `CUMULUS_FUZZ_KEEP`: a folder where failing inputs are kept, each with
//!   its description in a `.txt` beside it
//! - `CUMULUS_FUZZ_ONLY`: `vdb` or `scenes` to run one half

#[path = "../tests/fuzz/campaign.rs"]
mod campaign;
#[path = "../tests/common/mod.rs"]
mod common;
#[path = "../tests/fuzz/harness.rs"]
mod harness;
#[path = "../tests/fuzz/mutate.rs"]
mod mutate;
#[path = "../tests/fuzz/scenes.rs"]
mod scenes;

use std::time::Instant;

use campaign::*;
use harness::*;
use mutate::Budget;

fn env_or(name: &str, default: u64) -> u64 {
    std::env::var(name).ok().and_then(|v| v.parse().ok()).unwrap_or(default)
}

fn print_failures(verdicts: &[Verdict]) -> usize {
    let failures: Vec<&Verdict> = verdicts.iter().filter(|v| v.failed()).collect();
    for f in &failures {
        println!("FAIL {}", f.line());
    }
    failures.len()
}

fn main() {
    // `cargo bench` passes `--bench`; nothing else to parse.
    let seed = env_or("CUMULUS_FUZZ_SEED", 12);
    let workers = env_or("CUMULUS_FUZZ_WORKERS", 2) as usize;
    let limits = Limits::from_env(30);
    let only = std::env::var("CUMULUS_FUZZ_ONLY").unwrap_or_default();
    let dir = tempfile::tempdir().unwrap();
    let mut failed = 0;
    println!("cumulus fuzz: seed {seed}, {workers} workers, {limits:?}, binary {CUMULUS}");

    if only.is_empty() || only == "vdb" {
        let start = Instant::now();
        let bases = make_bases(&dir.path().join("bases"), &limits);
        let budget = Budget::uniform(env_or("CUMULUS_FUZZ_PER_KIND", 8) as usize);
        let mut inputs = mutant_inputs(&dir.path().join("mutants"), &bases, &|_| budget, seed);
        inputs.extend(special_inputs(&dir.path().join("special"), &dir.path().join("bases/fog.vdb")));
        let verdicts = run_vdb_campaign(&inputs, &dir.path().join("work"), &limits, workers);
        keep_failures(&inputs, &verdicts);
        println!(
            "\n{}",
            table(
                &format!(
                    "{} .vdb inputs ({} bases), {:.0} s",
                    inputs.len(),
                    bases.len(),
                    start.elapsed().as_secs_f64()
                ),
                &verdicts
            )
        );
        println!("{}", kind_table(&vdb_kinds(&inputs, &verdicts)));
        failed += print_failures(&verdicts);
    }

    if only.is_empty() || only == "scenes" {
        let start = Instant::now();
        let default_scene = cumulus::scene::DEFAULT_SCENE;
        let count = env_or("CUMULUS_FUZZ_SCENES", 500) as usize;
        let scenes = scene_inputs(&dir.path().join("scenes"), default_scene, count, seed);
        let runs = env_or("CUMULUS_FUZZ_SCENE_RUNS", 40) as usize;
        let (plans, run_verdicts) =
            run_scene_campaign(&scenes, &dir.path().join("scene-work"), &limits, workers, runs, seed);
        keep_scene_failures(&scenes, &plans, &run_verdicts);
        let kinds: Vec<(String, &Verdict)> = scenes.iter().map(|s| s.kind.clone()).zip(&plans).collect();
        println!("{}", kind_table(&kinds));
        let mut all = plans.clone();
        all.extend(run_verdicts.iter().cloned());
        println!(
            "\n{}",
            table(&format!("{} scenes, {:.0} s", scenes.len(), start.elapsed().as_secs_f64()), &all)
        );
        failed += print_failures(&all);
    }
    println!("\n{failed} failure(s)");
}
