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
