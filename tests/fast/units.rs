//! Work units on one machine: `plan --units` lists them, `run --shard I/N`
//! over every I gives the files of one `run`, and bad selections are
//! refused naming what is wrong.

use crate::common;

use std::path::Path;
use std::process::Command;

use common::{assert_clean_failure, stderr};

fn library(count: usize) -> String {
    let body = common::small_default_scene([16, 16, 8], 250.0, 30, 1, [24, 12]);
    let body = &body[..body.find("[[output.vdb]]").unwrap()];
    format!(
        "{body}\n[[output.vdb]]\npath = \"lib.vdb\"\ngrids = [\"density\", \"sh\"]\n\n[[output.preview]]\npath = \"lib.png\"\n\n[library]\ncount = {count}\nseed = 9\n[library.vary]\n\"sources.vapor\" = [0.15, 0.3]\n"
    )
}

fn run_in(dir: &Path, args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_cumulus")).current_dir(dir).args(args).output().unwrap()
}

#[test]
fn shards_together_write_what_one_run_writes() {
    let (whole, sharded) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    for d in [&whole, &sharded] {
        std::fs::write(d.path().join("lib.toml"), library(5)).unwrap();
    }
    let o = run_in(whole.path(), &["run", "lib.toml"]);
    assert!(o.status.success(), "{}", stderr(&o));
    for i in 0..2 {
        let o = run_in(sharded.path(), &["run", "lib.toml", "--shard", &format!("{i}/2")]);
        assert!(o.status.success(), "{}", stderr(&o));
    }
    let plan = run_in(whole.path(), &["plan", "--units", "--json", "lib.toml"]);
    let units: serde_json::Value = serde_json::from_slice(&plan.stdout).unwrap();
    assert_eq!(units.as_array().unwrap().len(), 5);
    let mut files = common::files_in(whole.path());
    files.retain(|f| f != "lib.toml");
    assert_eq!(files.len(), 10, "{files:?}");
    assert_eq!(common::files_in(whole.path()), common::files_in(sharded.path()));
    for f in files.iter().filter(|f| f.ends_with(".png")) {
        assert_eq!(
            std::fs::read(whole.path().join(f)).unwrap(),
            std::fs::read(sharded.path().join(f)).unwrap(),
            "{f}"
        );
    }
    // Each variant's seed and parameters are its own.
    let u = &units[3];
    assert_eq!((u["kind"].as_str(), u["seed"].as_u64()), (Some("variant"), Some(12)));
    let vapor = u["parameters"]["sources.vapor"].as_f64().unwrap();
    assert!((0.15..=0.3).contains(&vapor), "{vapor}");
}

#[test]
fn bad_unit_selections_and_libraries_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("lib.toml"), library(3)).unwrap();
    assert_clean_failure(
        &run_in(dir.path(), &["run", "lib.toml", "--unit", "3"]),
        &["unit 3 is out of range", "3 units (0..=2)"],
    );
    assert_clean_failure(
        &run_in(dir.path(), &["run", "lib.toml", "--shard", "2/2"]),
        &["--shard must be I/N"],
    );
    let bad = library(3).replace("\"sources.vapor\" = [0.15, 0.3]", "\"sources.vapour\" = [0.15, 0.3]");
    std::fs::write(dir.path().join("typo.toml"), bad).unwrap();
    assert_clean_failure(
        &run_in(dir.path(), &["plan", "--units", "typo.toml"]),
        &["sources.vapour", "no key"],
    );
    let both = library(3) + "\n[[clouds]]\nname = \"a\"\norigin = [0.0, 0.0, 0.0]\n";
    std::fs::write(dir.path().join("both.toml"), both).unwrap();
    assert_clean_failure(&run_in(dir.path(), &["plan", "both.toml"]), &["library", "[[clouds]]"]);
    assert!(!common::files_in(dir.path()).iter().any(|f| f.ends_with(".vdb")), "nothing was written");
}
