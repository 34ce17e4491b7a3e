//! The fuzz harness, short run for the suite (`cargo test slow::fuzz`):
//! damaged and hostile `.vdb` inputs through every command that reads one
//! (`info`, `convert`, `light`, `render`), and hostile scenes through
//! `cumulus plan` and (a sample of the accepted ones, made small) `cumulus
//! run`. The contract is in `fuzz/harness.rs`; the longer campaign is
//! `cargo bench --bench fuzz`.
//!
//! Knobs: `CUMULUS_FUZZ_SEED`, `CUMULUS_FUZZ_KILL_AFTER` (seconds before the
//! harness kills a run as hung; default 30), `CUMULUS_FUZZ_READ_TIMEOUT`
//! (passed to cumulus as `CUMULUS_READ_TIMEOUT`; default 5) and
//! `CUMULUS_FUZZ_KEEP` (a folder to keep failing inputs in).

use crate::{campaign, exact, harness, mutate};

use campaign::*;
use harness::*;
use mutate::{parse_layout, Budget, SplitMix64};

fn seed() -> u64 {
    std::env::var("CUMULUS_FUZZ_SEED").ok().and_then(|s| s.parse().ok()).unwrap_or(12)
}

/// Two workers: the machine has two cores, shared with other builds.
const WORKERS: usize = 2;

/// The suite's budget for base file `i`: two truncations and one hostile
/// size field on every base, and two of the seven other kinds in turn, so
/// the six bases cover every kind (24 random mutants; with the fixed cases
/// and the special inputs about 40 inputs, each through four commands).
fn suite_budget(i: usize) -> Budget {
    let mut b = Budget { truncate: 2, size_field: 1, ..Budget::uniform(0) };
    for k in 0..2 {
        match (2 * i + k) % 7 {
            0 => b.delete = 1,
            1 => b.duplicate = 1,
            2 => b.swap = 1,
            3 => b.splice = 1,
            4 => b.byte_flip = 1,
            5 => b.bit_flip = 1,
            _ => b.zero = 1,
        }
    }
    b
}

fn report(title: &str, verdicts: &[Verdict]) -> Vec<String> {
    println!("{}", table(title, verdicts));
    let failures: Vec<String> = verdicts.iter().filter(|v| v.failed()).map(Verdict::line).collect();
    for f in &failures {
        println!("FAIL {f}");
    }
    failures
}

#[test]
fn layout_parser_finds_the_chunks_of_a_pyopenvdb_file() {
    let dir = tempfile::tempdir().unwrap();
    let limits = Limits::from_env(30);
    let bases = make_bases(dir.path(), &limits);
    for b in &bases {
        let layout = parse_layout(&b.bytes);
        let names: Vec<&str> = layout.chunks.iter().map(|c| c.what.as_str()).collect();
        // The parser must get through the header and the first grid's
        // descriptor, else the chunk mutations degrade to random cuts.
        for must in ["magic", "UUID", "file metadata", "grid count", "grid 0 'density' offsets"] {
            assert!(names.contains(&must), "{}: no {must:?} in {names:?}", b.name);
        }
        assert!(
            names.iter().any(|n| n.starts_with("block at")),
            "{}: no compressed block found in {names:?}",
            b.name
        );
        assert!(layout.size_fields.len() > 10, "{}: only {:?}", b.name, layout.size_fields);
    }
    // The same seed gives the same mutants.
    let a = mutate::mutants(&bases[0], &bases, &Budget::uniform(2), &mut SplitMix64::new(3));
    let b = mutate::mutants(&bases[0], &bases, &Budget::uniform(2), &mut SplitMix64::new(3));
    assert_eq!(
        a.iter().map(|m| &m.description).collect::<Vec<_>>(),
        b.iter().map(|m| &m.description).collect::<Vec<_>>()
    );
}

#[test]
fn damaged_and_hostile_vdb_inputs_fail_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let limits = Limits::from_env(30);
    let bases = make_bases(&dir.path().join("bases"), &limits);
    let mut inputs = mutant_inputs(&dir.path().join("mutants"), &bases, &suite_budget, seed());
    inputs.extend(special_inputs(&dir.path().join("special"), &dir.path().join("bases/fog.vdb")));
    // A control: an undamaged file, accepted and compared with itself (the
    // check every accepted length-damaged file goes through).
    let fog = dir.path().join("bases/fog.vdb");
    inputs.push(VdbInput {
        path: fog.clone(),
        kind: "control".into(),
        description: "the intact fog.vdb".into(),
        may_be_valid: true,
        intact: Some(fog),
    });
    let verdicts = run_vdb_campaign(&inputs, &dir.path().join("work"), &limits, WORKERS);
    keep_failures(&inputs, &verdicts);
    println!("{}", kind_table(&vdb_kinds(&inputs, &verdicts)));
    let failures = report(&format!("{} inputs, seed {}", inputs.len(), seed()), &verdicts);
    let control: Vec<&Verdict> =
        verdicts.iter().filter(|v| v.input.starts_with("the intact fog.vdb")).collect();
    assert!(control.len() == 4 && control.iter().all(|v| v.outcome == Outcome::AcceptedValid), "{control:?}");
    assert!(
        failures.is_empty(),
        "{} of {} runs broke the contract (listed above)",
        failures.len(),
        verdicts.len()
    );
}

#[test]
fn hostile_scenes_are_accepted_or_refused_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let limits = Limits::from_env(30);
    let default_scene = std::process::Command::new(CUMULUS).arg("scene").output().unwrap();
    let default_scene = String::from_utf8(default_scene.stdout).unwrap();
    let scenes = scene_inputs(&dir.path().join("scenes"), &default_scene, 104, seed());
    let (plans, runs) = run_scene_campaign(&scenes, &dir.path().join("work"), &limits, WORKERS, 10, seed());
    keep_scene_failures(&scenes, &plans, &runs);
    let kinds: Vec<(String, &Verdict)> = scenes.iter().map(|s| s.kind.clone()).zip(&plans).collect();
    println!("{}", kind_table(&kinds));
    let mut failures = report(&format!("{} scenes through plan, seed {}", scenes.len(), seed()), &plans);
    failures.extend(report(&format!("{} of them (accepted, made small) through run", runs.len()), &runs));
    assert!(failures.is_empty(), "{} scene runs broke the contract (listed above)", failures.len());
}

/// A read is exact or refused: over ≥ 2,000 files damaged in ways that
/// change their length (every 1/64th and every grid and block boundary of
/// nine files from python3-openvdb, cumulus and vdb_tool, plus deleted and
/// duplicated chunks), every read that succeeds returns exactly the intact
/// file's description, voxels and metadata.
#[test]
fn length_damage_reads_exactly_as_the_original_or_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let limits = Limits::from_env(30);
    let mut bases = make_bases(&dir.path().join("bases"), &limits);
    bases.extend(exact::vdb_tool_bases(&dir.path().join("tool")));
    let mut rng = SplitMix64::new(seed());
    let (mut files, mut accepted, mut wrong, mut rows) = (0, 0, Vec::new(), Vec::new());
    for base in &bases {
        let (intact, names) = exact::intact_reading(base, &dir.path().join(format!("intact-{}", base.name)));
        let mutants = exact::length_mutants(base, &bases, 8, &mut rng);
        let path = dir.path().join(format!("damaged-{}", base.name));
        let mut reads_accepted = 0;
        for m in &mutants {
            let (a, w) = exact::judge(m, &path, &intact, &names);
            reads_accepted += a;
            wrong.extend(w);
        }
        rows.push(format!(
            "{:<18} {:>7} bytes {:>5} files {:>5} reads accepted",
            base.name,
            base.bytes.len(),
            mutants.len(),
            reads_accepted
        ));
        files += mutants.len();
        accepted += reads_accepted;
    }
    println!(
        "{}\n{files} damaged files, {} reads, {accepted} accepted, {} not exact",
        rows.join("\n"),
        2 * files,
        wrong.len()
    );
    for w in &wrong {
        println!("NOT EXACT {w}");
    }
    assert!(files >= 2000, "only {files} damaged files");
    assert!(wrong.is_empty(), "{} damaged files read as a different cloud (listed above)", wrong.len());
}
