//! A fuzz campaign: base files, hostile inputs, and the runs of cumulus on
//! them, judged by `harness`. The suite test and the bench differ only in
//! how many inputs they draw.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Command;

use super::harness::*;
use super::mutate::{mutants, Base, Budget, Edit, Mutant, SplitMix64};
use super::scenes::{fixed_scene_mutants, scene_mutants, shrink_for_run};

/// The commands that read a `.vdb`, with the arguments that keep each run
/// short (few SH bands, a tiny image) without changing what is read.
pub const VDB_COMMANDS: [&str; 4] = ["info", "convert", "light", "render"];

/// The default scene on a small lattice (the tests' helper), as a file in
/// `dir` with `extra` lines added to `[simulation]`.
pub fn small_scene_text(size: [usize; 3], steps: usize, extra_simulation: &str) -> String {
    let text = crate::common::small_default_scene(size, 50.0 * 128.0 / size[0] as f64, steps, 1, [64, 32]);
    text.replacen(&format!("steps = {steps}"), &format!("steps = {steps}\n{extra_simulation}"), 1)
}

/// Writes the base files into `dir`: three from python3-openvdb (fog, half
/// floats, several grids; Blosc, the library's default) and three made by
/// cumulus (its own writer: a lit file with SH grids, a ZIP-compressed
/// conversion, and the output of a tiny `cumulus run`).
pub fn make_bases(dir: &Path, limits: &Limits) -> Vec<Base> {
    std::fs::create_dir_all(dir).unwrap();
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/scripts/fuzz_bases.py");
    let o = Command::new(PYTHON).arg(script).arg(dir).output().expect("python3 runs");
    assert!(o.status.success(), "fuzz_bases.py failed: {}", String::from_utf8_lossy(&o.stderr));
    let p = |n: &str| dir.join(n).to_str().unwrap().to_string();
    let must = |args: &[&str]| {
        let f = run_with_timeout(cumulus_command(args, limits), limits.kill_after, dir, "base");
        assert!(f.status.map(|s| s.success()) == Some(true), "cumulus {args:?} failed: {}", f.stderr);
    };
    must(&["light", &p("fog.vdb"), &p("cumulus-lit.vdb"), "--bands", "2"]);
    must(&["convert", &p("multi.vdb"), &p("cumulus-zip.vdb"), "--compression", "zip"]);
    let run_dir = dir.join("base-run");
    std::fs::create_dir_all(&run_dir).unwrap();
    std::fs::write(run_dir.join("scene.toml"), small_scene_text([16, 16, 8], 12, "")).unwrap();
    must(&["run", run_dir.join("scene.toml").to_str().unwrap()]);
    std::fs::copy(run_dir.join("cumulus_default.vdb"), dir.join("cumulus-run.vdb")).unwrap();
    ["fog.vdb", "half.vdb", "multi.vdb", "cumulus-lit.vdb", "cumulus-zip.vdb", "cumulus-run.vdb"]
        .iter()
        .map(|n| Base { name: n.to_string(), bytes: std::fs::read(dir.join(n)).unwrap() })
        .collect()
}

/// One input for the `.vdb` commands: a file (or not-a-file) on disk.
#[derive(Clone, Debug)]
pub struct VdbInput {
    pub path: PathBuf,
    pub kind: String,
    pub description: String,
    /// Exit 0 is allowed only where the input may still be a valid file
    /// (mutants; a chmod-000 file when running as root).
    pub may_be_valid: bool,
    /// For damage that changes the file's length (truncated, deleted or
    /// duplicated chunks): the intact file, whose output an accepted run
    /// must reproduce exactly (`docs/robustness.md`, "Exact reads").
    pub intact: Option<PathBuf>,
}

/// Mutant kinds whose damage changes the file's length: a reader can always
/// tell, so a success must be the intact file's.
pub const LENGTH_KINDS: [&str; 3] = ["truncate", "delete", "duplicate"];

/// Mutants that broke the contract in earlier campaigns (seed 12), replayed
/// on every run. Offsets hold because python3-openvdb writes the same layout
/// each time (only the UUID's characters differ).
pub fn fixed_mutants(bases: &[Base]) -> Vec<Mutant> {
    let cases: [(&str, Edit, &str); 4] = [
        ("multi.vdb", Edit::Xor { at: 17972, n: 1, mask: 0x50 }, "aborted: double free or corruption"),
        ("multi.vdb", Edit::Xor { at: 2013, n: 2, mask: 0x11 }, "aborted: malloc(): invalid size"),
        ("multi.vdb", Edit::Fill { start: 16829, end: 17037, byte: 0xff }, "aborted: heap corruption"),
        ("half.vdb", Edit::Duplicate { start: 12436, end: 12584 }, "SIGSEGV / SIGABRT after a read error"),
    ];
    cases
        .iter()
        .filter_map(|(name, edit, why)| {
            let base = bases.iter().find(|b| b.name == *name)?;
            edit.apply(base, bases, why)
        })
        .collect()
}

/// Writes the fixed mutants and random mutants of every base into `dir`;
/// `budget_for(i)` is base i's budget.
pub fn mutant_inputs(
    dir: &Path,
    bases: &[Base],
    budget_for: &dyn Fn(usize) -> Budget,
    seed: u64,
) -> Vec<VdbInput> {
    std::fs::create_dir_all(dir).unwrap();
    let mut rng = SplitMix64::new(seed);
    let mut inputs: Vec<VdbInput> = Vec::new();
    let mut add = |prefix: &str, m: Mutant, intact: Option<PathBuf>| {
        let path = dir.join(format!("{prefix}{:04}-{}.vdb", inputs.len(), m.kind));
        std::fs::write(&path, &m.bytes).unwrap();
        let intact = intact.filter(|_| LENGTH_KINDS.contains(&m.kind));
        inputs.push(VdbInput {
            path,
            kind: m.kind.to_string(),
            description: m.description,
            may_be_valid: true,
            intact,
        });
    };
    for m in fixed_mutants(bases) {
        add("f", m, None);
    }
    for (i, base) in bases.iter().enumerate() {
        let intact = dir.join(format!("intact-{}", base.name));
        std::fs::write(&intact, &base.bytes).unwrap();
        for m in mutants(base, bases, &budget_for(i), &mut rng) {
            add("m", m, Some(intact.clone()));
        }
    }
    inputs
}

/// The special inputs: not VDB files at all, or not regular files.
pub fn special_inputs(dir: &Path, fog: &Path) -> Vec<VdbInput> {
    std::fs::create_dir_all(dir).unwrap();
    let mut v = Vec::new();
    let mut add = |path: PathBuf, description: &str, may_be_valid: bool| {
        v.push(VdbInput {
            path,
            kind: "special".into(),
            description: description.into(),
            may_be_valid,
            intact: None,
        })
    };
    add(dir.join("missing.vdb"), "a file that does not exist", false);
    std::fs::write(dir.join("empty.vdb"), b"").unwrap();
    add(dir.join("empty.vdb"), "an empty file", false);
    std::fs::write(dir.join("text.vdb"), "these are not voxels\n".repeat(50)).unwrap();
    add(dir.join("text.vdb"), "a text file", false);
    std::fs::copy(concat!(env!("CARGO_MANIFEST_DIR"), "/docs/default_density.png"), dir.join("picture.vdb"))
        .unwrap();
    add(dir.join("picture.vdb"), "a PNG picture named .vdb", false);
    std::fs::write(dir.join("zeros.vdb"), vec![0u8; 4096]).unwrap();
    add(dir.join("zeros.vdb"), "4096 zero bytes", false);
    let sparse = std::fs::File::create(dir.join("sparse.vdb")).unwrap();
    sparse.set_len(1 << 40).unwrap();
    add(dir.join("sparse.vdb"), "a sparse file of 1 TiB of zeros", false);
    std::fs::create_dir_all(dir.join("folder.vdb")).unwrap();
    add(dir.join("folder.vdb"), "a directory", false);
    let _ = std::os::unix::fs::symlink(dir.join("loop-b.vdb"), dir.join("loop-a.vdb"));
    let _ = std::os::unix::fs::symlink(dir.join("loop-a.vdb"), dir.join("loop-b.vdb"));
    add(dir.join("loop-a.vdb"), "a symlink loop", false);
    let fifo = dir.join("fifo.vdb");
    let made = Command::new("mkfifo").arg(&fifo).status().map(|s| s.success()).unwrap_or(false);
    assert!(made, "mkfifo works");
    add(fifo, "a FIFO nobody writes to", false);
    add(PathBuf::from("/dev/urandom"), "/dev/urandom (endless random bytes)", false);
    add(PathBuf::from("/dev/null"), "/dev/null", false);
    // chmod 000: unreadable, except for root, who reads it anyway; then it
    // is a valid file and exit 0 is right.
    let locked = dir.join("unreadable.vdb");
    std::fs::copy(fog, &locked).unwrap();
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&locked, std::fs::Permissions::from_mode(0o000)).unwrap();
    let readable = std::fs::File::open(&locked).is_ok();
    add(
        locked,
        if readable { "a chmod-000 file (readable: running as root)" } else { "a chmod-000 file" },
        readable,
    );
    v
}

/// The arguments of `command` on input `inp`, writing into folder `out`,
/// and the name of the file it writes there (none for `info`).
fn vdb_args(command: &str, inp: &str, out: &Path) -> (Vec<String>, Option<&'static str>) {
    match command {
        "info" => (vec!["info".into(), "--json".into(), inp.into()], None),
        "convert" => (
            vec!["convert".into(), inp.into(), out.join("out.vdb").to_str().unwrap().into()],
            Some("out.vdb"),
        ),
        "light" => (
            vec![
                "light".into(),
                inp.into(),
                out.join("out.vdb").to_str().unwrap().into(),
                "--bands".into(),
                "1".into(),
            ],
            Some("out.vdb"),
        ),
        "render" => (
            vec![
                "render".into(),
                inp.into(),
                "-o".into(),
                out.join("out.png").to_str().unwrap().into(),
                "--size".into(),
                "32x16".into(),
            ],
            Some("out.png"),
        ),
        _ => unreachable!(),
    }
}

/// Runs one `.vdb` command on one input in a fresh output folder `out`, and
/// judges it. Output `.vdb` files to check with python3-openvdb are returned
/// (one Python for the whole campaign is much faster than one per run).
pub fn run_vdb_case(
    command: &str,
    input: &VdbInput,
    out: &Path,
    logs: &Path,
    limits: &Limits,
) -> (Verdict, Option<PathBuf>) {
    std::fs::create_dir_all(out).unwrap();
    let inp = input.path.to_str().unwrap();
    let (args, output) = vdb_args(command, inp, out);
    let tag = out.file_name().unwrap().to_string_lossy().into_owned();
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let f = run_with_timeout(cumulus_command(&args, limits), limits.kill_after, logs, &tag);
    let mut to_python = None;
    let outcome = match judge_exit(&f, Some(inp)) {
        Err(o) => o,
        Ok(()) if !input.may_be_valid => Outcome::Bad("exit 0 on an input that is not a valid file".into()),
        Ok(()) => match (command, output) {
            ("info", _) => match serde_json::from_str::<serde_json::Value>(&f.stdout) {
                Ok(_) => Outcome::AcceptedValid,
                Err(e) => Outcome::Bad(format!("exit 0 but info --json printed no JSON: {e}")),
            },
            ("render", Some(name)) => match image::open(out.join(name)) {
                Ok(img) if img.width() == 32 && img.height() == 16 => Outcome::AcceptedValid,
                Ok(img) => Outcome::Bad(format!("exit 0 but the PNG is {}x{}", img.width(), img.height())),
                Err(e) => Outcome::Bad(format!("exit 0 but the PNG does not load: {e}")),
            },
            (_, Some(name)) => match check_with_info(&out.join(name), limits, logs, &format!("{tag}-info")) {
                Ok(_) => {
                    to_python = Some(out.join(name));
                    Outcome::AcceptedValid
                }
                Err(e) => Outcome::Bad(format!("exit 0 but {e}")),
            },
            _ => unreachable!(),
        },
    };
    let outcome = match (&outcome, &input.intact) {
        (Outcome::AcceptedValid, Some(intact)) => {
            match same_as_intact(command, &f.stdout, output.map(|n| out.join(n)), intact, out, logs, limits) {
                Ok(()) => outcome,
                Err(e) => Outcome::Bad(format!("exit 0 on a file of another length, but {e}")),
            }
        }
        _ => outcome,
    };
    let allowed: Vec<&str> = match (&outcome, output) {
        (Outcome::AcceptedValid, Some(n)) => vec![n],
        (Outcome::Bad(_), Some(n)) => vec![n],
        _ => vec![],
    };
    let verdict = Verdict {
        command: command.to_string(),
        input: format!("{} ({})", input.description, input.path.display()),
        outcome,
        leftovers: leftovers(out, &allowed),
        seconds: f.seconds,
        stderr_tail: tail(&f.stderr),
    };
    (verdict, to_python)
}

/// Runs `command` on the intact file and compares: `info`'s JSON but for
/// the path, the grids of a `.vdb` output voxel for voxel, a PNG byte for byte.
fn same_as_intact(
    command: &str,
    stdout: &str,
    output: Option<PathBuf>,
    intact: &Path,
    out: &Path,
    logs: &Path,
    limits: &Limits,
) -> Result<(), String> {
    let twin = out.with_file_name(format!("{}-intact", out.file_name().unwrap().to_string_lossy()));
    std::fs::create_dir_all(&twin).unwrap();
    let (args, _) = vdb_args(command, intact.to_str().unwrap(), &twin);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let tag = twin.file_name().unwrap().to_string_lossy().into_owned();
    let f = run_with_timeout(cumulus_command(&args, limits), limits.kill_after, logs, &tag);
    let without_paths = |s: &str| -> serde_json::Value {
        let mut v: serde_json::Value = serde_json::from_str(s).unwrap_or_default();
        for file in v.as_array_mut().into_iter().flatten() {
            file.as_object_mut().map(|o| o.remove("path"));
        }
        v
    };
    let read = |p: &Path| -> Result<Vec<cumulus::grid::NamedGrid>, String> {
        let info = cumulus::vdb::inspect(p, false).map_err(|e| format!("{e:#}"))?;
        let names: Vec<&str> = info.grids.iter().map(|g| g.name.as_str()).collect();
        cumulus::vdb::read_grids(p, &names, cumulus::vdb::Region::Active).map_err(|e| format!("{e:#}"))
    };
    let result = if f.status.map(|s| s.success()) != Some(true) {
        Err(format!("the intact file failed: {}", tail(&f.stderr)))
    } else if let Some(file) = output {
        let twin_file = twin.join(file.file_name().unwrap());
        let same = if file.extension().is_some_and(|e| e == "png") {
            std::fs::read(&file).ok() == std::fs::read(&twin_file).ok()
        } else {
            read(&file)? == read(&twin_file)?
        };
        same.then_some(()).ok_or_else(|| "its output differs from the intact file's".to_string())
    } else if without_paths(stdout) != without_paths(&f.stdout) {
        Err("info describes another file than the intact one".to_string())
    } else {
        Ok(())
    };
    let _ = std::fs::remove_dir_all(&twin);
    result
}

/// Every command on every input, `workers` at a time; then the accepted
/// outputs through python3-openvdb.
pub fn run_vdb_campaign(inputs: &[VdbInput], work: &Path, limits: &Limits, workers: usize) -> Vec<Verdict> {
    run_commands(inputs, &VDB_COMMANDS, work, limits, workers)
}

/// [`run_vdb_campaign`] with only `commands`.
pub fn run_commands(
    inputs: &[VdbInput],
    commands: &[&'static str],
    work: &Path,
    limits: &Limits,
    workers: usize,
) -> Vec<Verdict> {
    let logs = work.join("logs");
    std::fs::create_dir_all(&logs).unwrap();
    let jobs: Vec<(usize, &VdbInput, &str)> =
        inputs.iter().enumerate().flat_map(|(i, inp)| commands.iter().map(move |c| (i, inp, *c))).collect();
    let results = parallel(jobs, workers, |_, (i, input, command)| {
        let out = work.join(format!("out-{i:04}-{command}"));
        run_vdb_case(command, input, &out, &logs, limits)
    });
    let (mut verdicts, outputs): (Vec<Verdict>, Vec<Option<PathBuf>>) = results.into_iter().unzip();
    let checked: Vec<(usize, PathBuf)> =
        outputs.into_iter().enumerate().filter_map(|(i, p)| p.map(|p| (i, p))).collect();
    let files: Vec<PathBuf> = checked.iter().map(|(_, p)| p.clone()).collect();
    for ((i, _), r) in checked.iter().zip(check_with_python(&files, true)) {
        if let Err(e) = r {
            verdicts[*i].outcome = Outcome::Bad(format!("exit 0 but the output fails {e}"));
        }
    }
    verdicts
}

/// Each verdict with its input's kind, for `kind_table` (the verdicts come
/// in the inputs' order, one per command).
pub fn vdb_kinds<'a>(inputs: &[VdbInput], verdicts: &'a [Verdict]) -> Vec<(String, &'a Verdict)> {
    verdicts.iter().enumerate().map(|(i, v)| (inputs[i / VDB_COMMANDS.len()].kind.clone(), v)).collect()
}

/// Keeps every failing mutant's file (see `keep_failing_input`).
pub fn keep_failures(inputs: &[VdbInput], verdicts: &[Verdict]) {
    for inp in inputs {
        let key = format!("{} ({})", inp.description, inp.path.display());
        if verdicts.iter().any(|v| v.failed() && v.input == key) {
            if let Ok(bytes) = std::fs::read(&inp.path) {
                keep_failing_input(
                    &inp.path.file_name().unwrap().to_string_lossy(),
                    &bytes,
                    &inp.description,
                );
            }
        }
    }
}

/// Keeps every scene mutant that failed in `plan` or (made small) in `run`.
pub fn keep_scene_failures(scenes: &[SceneInput], plans: &[Verdict], runs: &[Verdict]) {
    for (s, plan) in scenes.iter().zip(plans) {
        let path = s.path.to_string_lossy();
        let failed_run = runs.iter().any(|r| r.failed() && r.input.contains(&*path));
        if plan.failed() || failed_run {
            let name = s.path.parent().unwrap().file_name().unwrap().to_string_lossy().into_owned();
            let how = if plan.failed() { "fails in plan" } else { "fails in run, made small" };
            keep_failing_input(&format!("{name}.toml"), &s.bytes, &format!("{} ({how})", s.description));
        }
    }
}

/// A scene mutant written to disk.
#[derive(Clone, Debug)]
pub struct SceneInput {
    pub path: PathBuf,
    pub kind: String,
    pub description: String,
    pub bytes: Vec<u8>,
}

/// The fixed scene cases (failures found before), then `count` random ones.
pub fn scene_inputs(dir: &Path, default_scene: &str, count: usize, seed: u64) -> Vec<SceneInput> {
    let mut rng = SplitMix64::new(seed);
    let mut all = fixed_scene_mutants(default_scene);
    all.extend(scene_mutants(default_scene, count, &mut rng));
    all.into_iter()
        .enumerate()
        .map(|(i, m)| {
            let folder = dir.join(format!("s{i:04}-{}", m.kind));
            std::fs::create_dir_all(&folder).unwrap();
            let path = folder.join("scene.toml");
            std::fs::write(&path, &m.bytes).unwrap();
            SceneInput { path, kind: m.kind.to_string(), description: m.description, bytes: m.bytes }
        })
        .collect()
}

/// `cumulus plan SCENE`: accepted or a clean error, nothing written.
pub fn run_plan_case(scene: &SceneInput, logs: &Path, limits: &Limits, tag: &str) -> Verdict {
    let f = run_with_timeout(
        cumulus_command(&["plan", scene.path.to_str().unwrap()], limits),
        limits.kill_after,
        logs,
        tag,
    );
    let outcome = match judge_exit(&f, None) {
        Err(o) => o,
        Ok(()) => Outcome::AcceptedValid,
    };
    Verdict {
        command: "plan".into(),
        input: format!("{} ({})", scene.description, scene.path.display()),
        outcome,
        leftovers: leftovers(scene.path.parent().unwrap(), &["scene.toml"]),
        seconds: f.seconds,
        stderr_tail: tail(&f.stderr),
    }
}

/// `cumulus run` of an accepted scene made small: a clean error, or success
/// with every output the report lists present, readable and finite, and
/// nothing else (no hidden temporary) in the folder.
pub fn run_scene_case(
    scene: &SceneInput,
    folder: &Path,
    logs: &Path,
    limits: &Limits,
) -> (Verdict, Vec<PathBuf>) {
    std::fs::create_dir_all(folder).unwrap();
    let input = format!("{} (made small; from {})", scene.description, scene.path.display());
    let Some(text) = shrink_for_run(&scene.bytes, 6) else {
        let v = Verdict {
            command: "run".into(),
            input,
            outcome: Outcome::Bad("plan accepted a scene toml_edit cannot parse".into()),
            leftovers: vec![],
            seconds: 0.0,
            stderr_tail: String::new(),
        };
        return (v, vec![]);
    };
    let path = folder.join("scene.toml");
    std::fs::write(&path, text).unwrap();
    let tag = folder.file_name().unwrap().to_string_lossy().into_owned();
    let f = run_with_timeout(
        cumulus_command(&["run", path.to_str().unwrap(), "--json"], limits),
        limits.kill_after,
        logs,
        &tag,
    );
    let mut vdbs = Vec::new();
    let mut allowed: Vec<String> = vec!["scene.toml".into()];
    let outcome = match judge_exit(&f, None) {
        Err(o) => o,
        Ok(()) => match serde_json::from_str::<serde_json::Value>(&f.stdout) {
            Err(e) => Outcome::Bad(format!("run --json printed no JSON: {e}")),
            Ok(report) => {
                let mut bad = None;
                for o in report["outputs"].as_array().into_iter().flatten() {
                    let p = PathBuf::from(o.as_str().unwrap_or(""));
                    if let Ok(rel) = p.strip_prefix(folder) {
                        allowed.push(
                            rel.components().next().unwrap().as_os_str().to_string_lossy().into_owned(),
                        );
                    }
                    if !p.is_file() {
                        bad = Some(format!("the report lists {} but it is not there", p.display()));
                    } else if p.extension().map(|e| e == "vdb") == Some(true) {
                        match check_with_info(&p, limits, logs, &format!("{tag}-info")) {
                            Ok(_) => vdbs.push(p),
                            Err(e) => bad = Some(format!("{}: {e}", p.display())),
                        }
                    }
                }
                match bad {
                    Some(b) => Outcome::Bad(b),
                    None => Outcome::AcceptedValid,
                }
            }
        },
    };
    let allowed: Vec<&str> = if outcome == Outcome::CleanError {
        vec!["scene.toml"]
    } else {
        allowed.iter().map(String::as_str).collect()
    };
    let v = Verdict {
        command: "run".into(),
        input,
        outcome,
        leftovers: leftovers(folder, &allowed),
        seconds: f.seconds,
        stderr_tail: tail(&f.stderr),
    };
    (v, vdbs)
}

/// Plans every scene mutant, then runs `run_count` of the accepted ones
/// (plus the unmutated default, made small, as a control).
pub fn run_scene_campaign(
    scenes: &[SceneInput],
    work: &Path,
    limits: &Limits,
    workers: usize,
    run_count: usize,
    seed: u64,
) -> (Vec<Verdict>, Vec<Verdict>) {
    let logs = work.join("logs");
    std::fs::create_dir_all(&logs).unwrap();
    let plans = parallel(scenes.iter().collect(), workers, |i, s| {
        run_plan_case(s, &logs, limits, &format!("plan{i}"))
    });
    let control = SceneInput {
        path: work.join("default.toml"),
        kind: "control".into(),
        description: "the default scene, unmutated".into(),
        bytes: cumulus::scene::DEFAULT_SCENE.as_bytes().to_vec(),
    };
    // Every accepted fixed case runs; the others are a sample.
    let accepted = |fixed: bool| -> Vec<SceneInput> {
        scenes
            .iter()
            .zip(&plans)
            .filter(|(s, v)| v.outcome == Outcome::AcceptedValid && (s.kind == "fixed") == fixed)
            .map(|(s, _)| s.clone())
            .collect()
    };
    let mut rng = SplitMix64::new(seed);
    let mut sample = vec![control];
    sample.extend(accepted(true));
    sample.extend(rng.sample(&accepted(false), run_count));
    let results = parallel(sample, workers, |i, s| {
        run_scene_case(&s, &work.join(format!("run-{i:04}")), &logs, limits)
    });
    let (mut runs, vdbs): (Vec<Verdict>, Vec<Vec<PathBuf>>) = results.into_iter().unzip();
    for (i, files) in vdbs.iter().enumerate() {
        for (f, r) in files.iter().zip(check_with_python(files, true)) {
            if let Err(e) = r {
                runs[i].outcome = Outcome::Bad(format!("{}: {e}", f.display()));
            }
        }
    }
    (plans, runs)
}
