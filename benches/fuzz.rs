//! The long fuzz campaign (`cargo bench --bench fuzz`, release build): the
//! same mutation engine and contract as `tests/slow/fuzz.rs`, with more inputs.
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
//! - `CUMULUS_FUZZ_ONLY`: `vdb`, `exact` or `scenes` to run one part; `exact`
//!   is the length damage of `tests/slow/fuzz.rs`'s exact-read test (every 1/64th
//!   and every grid and block boundary of nine files, deleted and duplicated
//!   chunks) through `info` and `convert`, each accepted run compared with
//!   the intact file's

#[path = "../tests/fuzz/campaign.rs"]
mod campaign;
#[path = "../tests/common/mod.rs"]
mod common;
#[path = "../tests/fuzz/exact.rs"]
mod exact;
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

    if only.is_empty() || only == "exact" {
        let start = Instant::now();
        let mut bases = make_bases(&dir.path().join("exact-bases"), &limits);
        bases.extend(exact::vdb_tool_bases(&dir.path().join("exact-tool")));
        let mut rng = mutate::SplitMix64::new(seed);
        let mutants_dir = dir.path().join("exact-mutants");
        std::fs::create_dir_all(&mutants_dir).unwrap();
        let mut inputs = Vec::new();
        for base in &bases {
            let intact = mutants_dir.join(format!("intact-{}", base.name));
            std::fs::write(&intact, &base.bytes).unwrap();
            for m in exact::length_mutants(base, &bases, 8, &mut rng) {
                let path = mutants_dir.join(format!("{:05}-{}.vdb", inputs.len(), m.kind));
                std::fs::write(&path, &m.bytes).unwrap();
                inputs.push(VdbInput {
                    path,
                    kind: m.kind.to_string(),
                    description: m.description,
                    may_be_valid: true,
                    intact: Some(intact.clone()),
                });
            }
        }
        let verdicts =
            run_commands(&inputs, &["info", "convert"], &dir.path().join("exact-work"), &limits, workers);
        let title = format!(
            "{} length-damaged .vdb inputs ({} bases), {:.0} s",
            inputs.len(),
            bases.len(),
            start.elapsed().as_secs_f64()
        );
        println!("\n{}", table(&title, &verdicts));
        let kinds: Vec<(String, &Verdict)> =
            verdicts.iter().enumerate().map(|(i, v)| (inputs[i / 2].kind.clone(), v)).collect();
        println!("{}", kind_table(&kinds));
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
