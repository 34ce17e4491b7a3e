//! The README's quick start stays true: its first command installs every
//! package `.ci/run` installs for the tests (so a user who types the two
//! commands on a fresh machine gets what CI gets), and its second command is
//! the one `.ci/run` runs.

fn read(path: &str) -> String {
    std::fs::read_to_string(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(path)).unwrap()
}

/// The commands of the README's first ```sh block after "## Quick start".
fn quick_start_commands() -> Vec<String> {
    let readme = read("README.md");
    let section = &readme[readme.find("## Quick start").expect("README has a quick start")..];
    let block = section.split("```sh").nth(1).and_then(|b| b.split("```").next()).expect("a sh block");
    block.lines().map(str::trim).filter(|l| !l.is_empty()).map(String::from).collect()
}

#[test]
fn the_first_command_installs_what_ci_installs_and_runs_the_default_scene() {
    let commands = quick_start_commands();
    assert_eq!(commands.len(), 2, "two commands: {commands:?}");
    let ci = read(".ci/run");
    let list =
        ci.split("packages=(").nth(1).and_then(|l| l.split(')').next()).expect("packages=(...) in .ci/run");
    let ci_packages: Vec<&str> = list.split_whitespace().collect();
    assert!(ci_packages.contains(&"blender") && ci_packages.contains(&"python3-openvdb"));
    let install =
        commands[0].split("&&").find(|c| c.contains("apt-get install")).expect("an apt-get install");
    let readme_packages: Vec<&str> = install
        .split_whitespace()
        .skip_while(|w| *w != "install")
        .skip(1)
        .filter(|w| !w.starts_with('-'))
        .collect();
    let (mut a, mut b) = (readme_packages.clone(), ci_packages.clone());
    a.sort();
    b.sort();
    assert_eq!(a, b, "README installs {readme_packages:?}, .ci/run {ci_packages:?}");
    assert!(commands[0].ends_with("cargo run --release -- run"), "{}", commands[0]);
}

#[test]
fn the_second_command_is_the_one_ci_runs() {
    let commands = quick_start_commands();
    let ci = read(".ci/run");
    let last = ci.lines().map(str::trim).filter(|l| !l.is_empty() && !l.starts_with('#')).last().unwrap();
    assert_eq!(commands[1], last);
}

/// The command lines of the README's "### Examples" block, continuation
/// lines joined, comments dropped.
fn example_commands() -> Vec<String> {
    let readme = read("README.md");
    let section = &readme[readme.find("### Examples").expect("README has examples")..];
    let block = section.split("```sh").nth(1).and_then(|b| b.split("```").next()).expect("a sh block");
    let mut commands: Vec<String> = Vec::new();
    let mut open = false;
    for line in block.lines().map(str::trim) {
        let line = line.split(" # ").next().unwrap().trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let (text, continues) = match line.strip_suffix('\\') {
            Some(t) => (t.trim(), true),
            None => (line, false),
        };
        if open {
            let last = commands.last_mut().unwrap();
            last.push(' ');
            last.push_str(text);
        } else {
            commands.push(text.to_string());
        }
        open = continues;
    }
    commands
}

/// Every example of the README runs as written, in order, with bash in a
/// folder holding the `smoke.vdb` (a 0–1 fog density with a velocity, as
/// Mantaflow writes) and the Y-up `houdini.vdb` they start from. The one
/// edit the README leaves to the reader ("edit, then") makes the default
/// scene's lattice smaller (a third of the cells per axis, three times the
/// cell size, a sixth of the steps) so that the test takes seconds; the
/// outputs are still the default scene's, lit and with their wind.
#[test]
fn the_readme_examples_run_as_written() {
    use cumulus::grid::{Metadata, NamedGrid, ScalarGrid, VectorGrid};
    use cumulus::vdb::{self, WriteOptions};
    let dir = tempfile::tempdir().unwrap();
    let at = |name: &str| dir.path().join(name);
    let n = 16;
    let mut smoke = cumulus::light::accuracy::sphere(n, 1.0);
    let max = smoke.data().iter().cloned().fold(0.0f32, f32::max);
    smoke.data_mut().iter_mut().for_each(|v| *v /= max);
    let wind = VectorGrid::from_vec([n; 3], 1.0, [0.0; 3], vec![[0.5, 0.0, 1.0]; n * n * n]).unwrap();
    let grids = [NamedGrid::fog("density", smoke), NamedGrid::vector("velocity", wind)];
    vdb::write(&at("smoke.vdb"), &grids, &Metadata::new(), &WriteOptions::default()).unwrap();
    // Y-up: a wide base at low y, a narrow column above it.
    let mut tower = ScalarGrid::new([20, 24, 20], 10.0, [0.0; 3]).unwrap();
    for idx in 0..tower.len() {
        let [i, j, k] = tower.coords(idx);
        let r = ((i as f32 - 9.5).powi(2) + (k as f32 - 9.5).powi(2)).sqrt();
        if (j < 4 && r < 9.0) || r < 3.0 {
            tower.data_mut()[idx] = 0.3;
        }
    }
    vdb::write(
        &at("houdini.vdb"),
        &[NamedGrid::fog("density", tower)],
        &Metadata::new(),
        &WriteOptions::default(),
    )
    .unwrap();

    let bin = std::path::Path::new(env!("CARGO_BIN_EXE_cumulus")).parent().unwrap();
    let path = format!("{}:{}", bin.display(), std::env::var("PATH").unwrap_or_default());
    let commands = example_commands();
    assert!(commands.len() >= 15, "{commands:?}");
    for command in &commands {
        // pipefail: `cumulus info --json … | jq` fails when cumulus does.
        let o = std::process::Command::new("bash")
            .args(["-e", "-o", "pipefail", "-c", command])
            .current_dir(dir.path())
            .env("PATH", &path)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(o.status.success(), "README example failed: {command}\n{err}");
        if command.starts_with("cumulus scene > my.toml") {
            let scene = std::fs::read_to_string(at("my.toml")).unwrap();
            let edited = scene
                .replacen("size = [144, 144, 72]", "size = [32, 32, 16]", 1)
                .replacen("voxel_size = 40.0", "voxel_size = 180.0", 1)
                .replacen("steps = 240", "steps = 40", 1)
                .replacen("image = [512, 256]", "image = [128, 64]", 1);
            assert_ne!(edited, scene, "the edit finds the default scene's lattice");
            std::fs::write(at("my.toml"), edited).unwrap();
        }
    }
    for out in [
        "report.json",
        "cumulus_default.vdb",
        "lit_0003.png",
        "coarse.vdb",
        "density.npy.json",
        "back.vdb",
        "houdini_lit.vdb",
        "for_unreal.vdb",
        "cloud.nvdb",
        "engine.vdb",
    ] {
        assert!(at(out).exists(), "the examples write {out}");
    }
}
