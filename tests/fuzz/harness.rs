//! Runs cumulus on hostile inputs and judges each run against the contract
//! (shared by `tests/slow/fuzz.rs` and `benches/fuzz.rs`):
//!
//! - exit status 1 with a line on stderr that starts with `error:` and names
//!   the input's path: a clean error;
//! - exit status 0 only where the input may still be valid, and then every
//!   output must be readable (cumulus info and python3-openvdb) and finite;
//! - never a signal, never exit 101 (a panic), never a hang (the harness
//!   kills the whole process group after `kill_after`);
//! - nothing left in the output folder: no output after an error, and never
//!   a hidden (temporary) file.
#![allow(dead_code)]

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::{Duration, Instant};

pub const CUMULUS: &str = env!("CARGO_BIN_EXE_cumulus");
/// Debian's interpreter: python3-openvdb is not in other pythons on PATH.
pub const PYTHON: &str = "/usr/bin/python3";

/// How cumulus is run: the isolated reader's own timeout (seconds, passed as
/// `CUMULUS_READ_TIMEOUT`) and the harness's kill timeout, which must be
/// larger so that a reader that honours its timeout is never killed here.
#[derive(Clone, Debug)]
pub struct Limits {
    pub read_timeout: u64,
    pub kill_after: Duration,
}

impl Limits {
    pub fn from_env(default_kill_after: u64) -> Self {
        let get = |name: &str, default: u64| {
            std::env::var(name).ok().and_then(|v| v.parse().ok()).unwrap_or(default)
        };
        Limits {
            read_timeout: get("CUMULUS_FUZZ_READ_TIMEOUT", 5),
            kill_after: Duration::from_secs(get("CUMULUS_FUZZ_KILL_AFTER", default_kill_after)),
        }
    }
}

/// What one process did.
#[derive(Debug)]
pub struct Finished {
    pub status: Option<ExitStatus>,
    /// Killed by the harness after `kill_after`.
    pub hung: bool,
    pub stdout: String,
    pub stderr: String,
    pub seconds: f64,
}

/// Runs `cmd` in its own process group with stdout and stderr in files in
/// `log_dir` (outside the output folder, so they are not leftovers); kills
/// the whole group (cumulus and any reader child) at the deadline.
pub fn run_with_timeout(mut cmd: Command, kill_after: Duration, log_dir: &Path, tag: &str) -> Finished {
    let out_path = log_dir.join(format!("{tag}.stdout"));
    let err_path = log_dir.join(format!("{tag}.stderr"));
    let start = Instant::now();
    cmd.stdin(Stdio::null())
        .stdout(std::fs::File::create(&out_path).unwrap())
        .stderr(std::fs::File::create(&err_path).unwrap())
        .process_group(0);
    let mut child = cmd.spawn().expect("the command starts");
    let mut hung = false;
    let status = loop {
        match child.try_wait().unwrap() {
            Some(s) => break Some(s),
            None if start.elapsed() > kill_after => {
                hung = true;
                kill_group(child.id());
                break child.wait().ok();
            }
            // Short naps first: most runs take well under a second.
            None => std::thread::sleep(Duration::from_millis(if start.elapsed().as_millis() < 200 {
                2
            } else {
                10
            })),
        }
    };
    // Any grandchild left in the group goes too (e.g. a reader child that
    // outlived its parent).
    kill_group(child.id());
    let read = |p: &Path| String::from_utf8_lossy(&std::fs::read(p).unwrap_or_default()).into_owned();
    let f = Finished {
        status,
        hung,
        stdout: read(&out_path),
        stderr: read(&err_path),
        seconds: start.elapsed().as_secs_f64(),
    };
    let _ = std::fs::remove_file(out_path);
    let _ = std::fs::remove_file(err_path);
    f
}

/// SIGKILL to a process group. std has no kill(2) and the libc crate is not
/// a dependency, but std links the C library, so declare the one function.
pub fn kill_group(pgid: u32) {
    extern "C" {
        fn kill(pid: i32, sig: i32) -> i32;
    }
    const SIGKILL: i32 = 9;
    // SAFETY: kill(2) takes plain integers; a group that is gone gives ESRCH.
    unsafe {
        kill(-(pgid as i32), SIGKILL);
    }
}

/// A cumulus command with the test environment: the reader's timeout and
/// one rayon thread (the machine is shared; results do not depend on it).
pub fn cumulus_command(args: &[&str], limits: &Limits) -> Command {
    let mut c = Command::new(CUMULUS);
    c.args(args)
        .env("CUMULUS_READ_TIMEOUT", limits.read_timeout.to_string())
        .env("RAYON_NUM_THREADS", "1")
        .env("RUST_BACKTRACE", "0");
    c
}

/// The verdict on one run.
#[derive(Clone, Debug, PartialEq)]
pub enum Outcome {
    CleanError,
    AcceptedValid,
    Signal(i32),
    Panic,
    Hang,
    /// Anything else against the contract, said in words.
    Bad(String),
}

impl Outcome {
    pub fn is_ok(&self) -> bool {
        matches!(self, Outcome::CleanError | Outcome::AcceptedValid)
    }
}

/// One judged run, with what is needed to reproduce it.
#[derive(Clone, Debug)]
pub struct Verdict {
    pub command: String,
    pub input: String,
    pub outcome: Outcome,
    /// Files left in the output folder that should not be there.
    pub leftovers: Vec<String>,
    pub seconds: f64,
    pub stderr_tail: String,
}

impl Verdict {
    pub fn failed(&self) -> bool {
        !self.outcome.is_ok() || !self.leftovers.is_empty()
    }

    pub fn line(&self) -> String {
        let mut s = format!("{:<8} {:?}", self.command, self.outcome);
        if !self.leftovers.is_empty() {
            let _ = write!(s, " leftovers {:?}", self.leftovers);
        }
        let _ = write!(s, " [{:.1} s] on {}", self.seconds, self.input);
        if !self.stderr_tail.is_empty() {
            let _ = write!(s, "\n           stderr: {}", self.stderr_tail);
        }
        s
    }
}

/// What stderr says, for the failure list: the panic message, else the
/// `error:` line, else the last two lines.
pub fn tail(text: &str) -> String {
    let lines: Vec<&str> = text.lines().filter(|l| !l.trim().is_empty()).collect();
    let picked = if let Some(i) = lines.iter().position(|l| l.contains("panicked at")) {
        lines[i..(i + 2).min(lines.len())].join(" | ")
    } else if let Some(l) = lines.iter().find(|l| l.starts_with("error:")) {
        l.to_string()
    } else {
        lines[lines.len().saturating_sub(2)..].join(" | ")
    };
    picked.chars().take(400).collect()
}

/// Judges the process itself: signal, panic, hang, exit code, error message.
/// `Ok(())` for exit 0 (the caller checks the outputs); `need_in_error` must
/// appear on the `error:` line.
pub fn judge_exit(f: &Finished, need_in_error: Option<&str>) -> Result<(), Outcome> {
    if f.hung {
        return Err(Outcome::Hang);
    }
    let Some(status) = f.status else { return Err(Outcome::Bad("no exit status".into())) };
    if let Some(sig) = status.signal() {
        return Err(Outcome::Signal(sig));
    }
    if status.code() == Some(101) || f.stderr.contains("panicked at") {
        return Err(Outcome::Panic);
    }
    match status.code() {
        Some(0) => Ok(()),
        Some(1) => {
            let lines: Vec<&str> = f.stderr.lines().filter(|l| l.starts_with("error:")).collect();
            if lines.is_empty() {
                return Err(Outcome::Bad("exit 1 without an `error:` line".into()));
            }
            if let Some(p) = need_in_error {
                if !lines.iter().any(|l| l.contains(p)) {
                    return Err(Outcome::Bad("the `error:` line does not name the input".into()));
                }
            }
            Err(Outcome::CleanError)
        }
        Some(c) => Err(Outcome::Bad(format!("exit code {c}"))),
        None => Err(Outcome::Bad("no exit code".into())),
    }
}

/// What is in a folder, sorted.
pub fn list_dir(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .map(|r| r.filter_map(|e| e.ok()).map(|e| e.file_name().to_string_lossy().into_owned()).collect())
        .unwrap_or_default();
    v.sort();
    v
}

/// Entries of `dir` other than `allowed`: every hidden file counts (cumulus's
/// temporaries are hidden: `.cumulus-tmp-*`, before that `.NAME.PID.tmp`).
pub fn leftovers(dir: &Path, allowed: &[&str]) -> Vec<String> {
    list_dir(dir).into_iter().filter(|n| n.starts_with('.') || !allowed.contains(&n.as_str())).collect()
}

/// `cumulus info --json FILE` on an output: readable, and no NaN or Inf in
/// any grid's statistics. Returns the grid names.
pub fn check_with_info(
    file: &Path,
    limits: &Limits,
    log_dir: &Path,
    tag: &str,
) -> Result<Vec<String>, String> {
    let f = run_with_timeout(
        cumulus_command(&["info", "--json", file.to_str().unwrap()], limits),
        limits.kill_after,
        log_dir,
        tag,
    );
    if f.status.map(|s| s.success()) != Some(true) {
        return Err(format!("cumulus info on the output failed: {:?} {}", f.status, tail(&f.stderr)));
    }
    let json: serde_json::Value =
        serde_json::from_str(&f.stdout).map_err(|e| format!("info --json is not JSON: {e}"))?;
    let mut names = Vec::new();
    for file in json.as_array().into_iter().flatten() {
        for g in file["grids"].as_array().into_iter().flatten() {
            let name = g["name"].as_str().unwrap_or("?").to_string();
            let nonfinite = g["stats"]["nonfinite"].as_u64().unwrap_or(0);
            if nonfinite > 0 {
                return Err(format!("output grid '{name}' has {nonfinite} NaN/Inf values"));
            }
            names.push(name);
        }
    }
    Ok(names)
}

/// Reads `.vdb` files with python3-openvdb (every grid's metadata and
/// values; with `finite`, also checks values are finite). One Python for all
/// files; if it dies (pyopenvdb is no more hardened than cumulus's reader),
/// each file again alone, so one broken file does not hide the others.
pub fn check_with_python(files: &[PathBuf], finite: bool) -> Vec<Result<(), String>> {
    if files.is_empty() {
        return Vec::new();
    }
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/scripts/vdb_check.py");
    let run = |files: &[PathBuf]| {
        let mut c = Command::new(PYTHON);
        c.arg(script);
        if finite {
            c.arg("--finite");
        }
        c.args(files).output().expect("python3 runs")
    };
    let parse = |stdout: &[u8]| -> BTreeMap<String, Result<(), String>> {
        String::from_utf8_lossy(stdout)
            .lines()
            .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
            .map(|j| {
                let path = j["path"].as_str().unwrap_or("").to_string();
                let r = if j["ok"].as_bool() == Some(true) {
                    Ok(())
                } else {
                    Err(format!("python3-openvdb: {}", j["error"].as_str().unwrap_or("?")))
                };
                (path, r)
            })
            .collect()
    };
    let o = run(files);
    let mut found = parse(&o.stdout);
    if !o.status.success() {
        for f in files {
            let key = f.to_string_lossy().into_owned();
            if found.contains_key(&key) {
                continue;
            }
            let alone = run(std::slice::from_ref(f));
            let r = parse(&alone.stdout).remove(&key).unwrap_or_else(|| {
                Err(format!(
                    "python3-openvdb died reading it: {:?} {}",
                    alone.status,
                    tail(&String::from_utf8_lossy(&alone.stderr))
                ))
            });
            found.insert(key, r);
        }
    }
    files
        .iter()
        .map(|f| {
            found
                .remove(&*f.to_string_lossy())
                .unwrap_or_else(|| Err("python3-openvdb gave no answer".into()))
        })
        .collect()
}

/// Runs `jobs` on `workers` threads; results in the jobs' order.
pub fn parallel<T: Send, R: Send>(jobs: Vec<T>, workers: usize, f: impl Fn(usize, T) -> R + Sync) -> Vec<R> {
    let n = jobs.len();
    let queue = Mutex::new(jobs.into_iter().enumerate().collect::<Vec<_>>().into_iter());
    let results: Mutex<Vec<Option<R>>> = Mutex::new((0..n).map(|_| None).collect());
    let done = AtomicUsize::new(0);
    std::thread::scope(|s| {
        for _ in 0..workers.max(1) {
            s.spawn(|| loop {
                let next = queue.lock().unwrap().next();
                let Some((i, job)) = next else { break };
                let r = f(i, job);
                results.lock().unwrap()[i] = Some(r);
                done.fetch_add(1, Ordering::Relaxed);
            });
        }
    });
    results.into_inner().unwrap().into_iter().map(|r| r.expect("every job ran")).collect()
}

/// Counts per command: the table the bench prints and the test shows.
#[derive(Default, Clone, Debug)]
pub struct Tally {
    pub tries: usize,
    pub clean: usize,
    pub accepted: usize,
    pub signals: usize,
    pub panics: usize,
    pub hangs: usize,
    pub leftovers: usize,
    pub other: usize,
    pub seconds: f64,
}

pub fn tally(verdicts: &[Verdict]) -> BTreeMap<String, Tally> {
    let mut t: BTreeMap<String, Tally> = BTreeMap::new();
    for v in verdicts {
        let e = t.entry(v.command.clone()).or_default();
        e.tries += 1;
        e.seconds += v.seconds;
        match v.outcome {
            Outcome::CleanError => e.clean += 1,
            Outcome::AcceptedValid => e.accepted += 1,
            Outcome::Signal(_) => e.signals += 1,
            Outcome::Panic => e.panics += 1,
            Outcome::Hang => e.hangs += 1,
            Outcome::Bad(_) => e.other += 1,
        }
        if !v.leftovers.is_empty() {
            e.leftovers += 1;
        }
    }
    t
}

pub fn table(title: &str, verdicts: &[Verdict]) -> String {
    let mut s = format!(
        "{title}\n{:<10} {:>6} {:>6} {:>8} {:>7} {:>6} {:>5} {:>9} {:>5} {:>8}\n",
        "command", "tries", "clean", "accepted", "signals", "panics", "hangs", "leftovers", "other", "mean s"
    );
    for (cmd, t) in tally(verdicts) {
        let _ = writeln!(
            s,
            "{cmd:<10} {:>6} {:>6} {:>8} {:>7} {:>6} {:>5} {:>9} {:>5} {:>8.2}",
            t.tries,
            t.clean,
            t.accepted,
            t.signals,
            t.panics,
            t.hangs,
            t.leftovers,
            t.other,
            t.seconds / t.tries.max(1) as f64
        );
    }
    s
}

/// Outcomes by input kind and command: which mutations are refused, which
/// accepted, which break the contract.
pub fn kind_table(rows: &[(String, &Verdict)]) -> String {
    let mut counts: BTreeMap<(String, String), [usize; 4]> = BTreeMap::new();
    for (kind, v) in rows {
        let e = counts.entry((kind.clone(), v.command.clone())).or_default();
        e[0] += 1;
        e[1] += (v.outcome == Outcome::CleanError) as usize;
        e[2] += (v.outcome == Outcome::AcceptedValid) as usize;
        e[3] += v.failed() as usize;
    }
    let mut s = format!(
        "{:<15} {:<8} {:>6} {:>6} {:>8} {:>8}\n",
        "kind", "command", "tries", "clean", "accepted", "failures"
    );
    for ((k, c), [n, clean, accepted, failed]) in counts {
        let _ = writeln!(s, "{k:<15} {c:<8} {n:>6} {clean:>6} {accepted:>8} {failed:>8}");
    }
    s
}

/// Copies a failing input to `CUMULUS_FUZZ_KEEP` (if set) with its
/// description beside it, so it can be replayed by hand.
pub fn keep_failing_input(name: &str, bytes: &[u8], description: &str) {
    let Ok(dir) = std::env::var("CUMULUS_FUZZ_KEEP") else { return };
    let dir = PathBuf::from(dir);
    let _ = std::fs::create_dir_all(&dir);
    let _ = std::fs::write(dir.join(name), bytes);
    let _ = std::fs::write(dir.join(format!("{name}.txt")), format!("{description}\n"));
}
