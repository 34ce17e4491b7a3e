//! Helpers shared by the integration tests: the real cumulus binary, Debian's
//! python3 with python3-openvdb and numpy, and OpenVDB's command-line tools.
#![allow(dead_code)]

use std::path::Path;
use std::process::{Command, Output};

/// Debian's interpreter: python3-openvdb is not in other pythons on PATH.
pub const PYTHON: &str = "/usr/bin/python3";

pub fn cumulus(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_cumulus")).args(args).output().expect("cumulus binary runs")
}

pub fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Asserts a clean failure: exit code 1 (not a panic's 101 or an abort's
/// signal) and an error message containing every part of `expect`.
pub fn assert_clean_failure(o: &Output, expect: &[&str]) {
    let err = stderr(o);
    assert_eq!(o.status.code(), Some(1), "expected exit code 1, got {:?}; stderr:\n{err}", o.status);
    assert!(!err.contains("panicked"), "panic instead of an error:\n{err}");
    assert!(err.lines().any(|l| l.starts_with("error: ")), "no error message:\n{err}");
    for e in expect {
        assert!(err.contains(e), "error message lacks {e:?}:\n{err}");
    }
}

/// Runs a Python script with Debian's python3 and returns its stdout.
pub fn python(script: &str, args: &[&str]) -> String {
    let o = Command::new(PYTHON).arg("-c").arg(script).args(args).output().unwrap_or_else(|e| {
        panic!("{PYTHON} must be installed (apt-get install python3-openvdb python3-numpy): {e}")
    });
    assert!(o.status.success(), "python failed:\n{}\n{}", stdout(&o), stderr(&o));
    stdout(&o)
}

pub fn run_tool(tool: &str, args: &[&str]) -> String {
    let o = Command::new(tool)
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("{tool} must be installed (apt-get install libopenvdb-tools): {e}"));
    assert!(o.status.success(), "{tool} failed:\n{}\n{}", stdout(&o), stderr(&o));
    stdout(&o) + &stderr(&o)
}

/// Files in a folder, for checking that a failure left nothing behind.
pub fn files_in(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

/// The paper's one-cloud scene on a small lattice with fewer steps, SH bands and
/// pixels: the whole pipeline in about a second.
#[allow(dead_code)]
pub fn small_default_scene(
    size: [usize; 3],
    voxel_size: f64,
    steps: usize,
    bands: usize,
    image: [usize; 2],
) -> String {
    PAPER_SCENE
        .replace("size = [128, 128, 64]", &format!("size = [{}, {}, {}]", size[0], size[1], size[2]))
        .replace("voxel_size = 50.0 ", &format!("voxel_size = {voxel_size:?}"))
        .replace("steps = 300", &format!("steps = {steps}"))
        .replace("bands = 3", &format!("bands = {bands}"))
        .replace("image = [512, 256]", &format!("image = [{}, {}]", image[0], image[1]))
}

/// The one-cloud scene of the paper's CML effects (examples/single_cloud.toml,
/// the built-in scene before the cloudscape) with the built-in scene's
/// output names: the tests' small scenes are this one cut down.
/// Its two comment lines and name stand where the built-in scene has its
/// own, so the line numbers tests expect in errors are the built-in scene's.
pub static PAPER_SCENE: std::sync::LazyLock<String> = std::sync::LazyLock::new(|| {
    let file = include_str!("../../examples/single_cloud.toml");
    let body = &file[file.find("name = \"single_cloud\"").expect("the example's name")..];
    format!(
        "# The paper's one-cloud scene, examples/single_cloud.toml, with the\n# built-in scene's name and output names.\n{}",
        body.replacen("name = \"single_cloud\"", "name = \"default\"", 1).replace("\"single_cloud.", "\"cumulus_default.")
    )
});
