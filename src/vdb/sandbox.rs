//! Reading untrusted `.vdb` files in a child process.
//!
//! OpenVDB's reader is not written for hostile input: damaged files make it
//! corrupt its heap, crash or spin for minutes (`docs/robustness.md`), and no
//! check in front of it can catch every case. So, as browsers do with their
//! parsers, every read runs in a child process: this same executable,
//! started again through `/proc/self/exe` with [`CHILD_ENV`] set and caught
//! before `main` by an `.init_array` entry, so that test and bench binaries
//! linking the library serve as their own reader too. The child runs under a
//! cap on address space and CPU time, the parent under a wall-clock deadline;
//! a crash, a signal or a timeout of the child becomes a clean error naming
//! the file. Writing stays in-process: cumulus trusts its own grids.
//!
//! The request goes to the child's stdin, the reply comes back on its stdout
//! in the [`wire`] format: headers first, then dense voxel data, which the
//! parent checks against its memory before it allocates.

use std::io::{BufReader, Read, Write};
use std::os::unix::process::ExitStatusExt;
use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Context, Result};

use super::wire::{Refused, WireReader, WireWriter};
use super::{check_dense_box, FileInfo, GridData, GridInfo, Region};
use crate::grid::Grid;

/// Set (to [`CHILD_TOKEN`]) in the environment of a reader child.
const CHILD_ENV: &str = "CUMULUS_INTERNAL_VDB_READER";
const CHILD_TOKEN: &str = "1";
/// Overrides the reader's time limit (seconds of CPU and of wall time).
pub const TIMEOUT_ENV: &str = "CUMULUS_READ_TIMEOUT";
/// Largest header part of a reply (metadata and grid descriptions).
const MAX_HEADER_BYTES: u64 = 256 << 20;
/// z-layers the child copies to dense form at a time: its memory stays the
/// tree plus one slab, whatever the grid's size.
const SLAB_BYTES: u64 = 32 << 20;

/// What a child is asked to do.
pub(super) enum Request {
    Inspect {
        with_stats: bool,
    },
    /// Load these grids densely over `region`; `kind` says which types are acceptable.
    Load {
        names: Vec<String>,
        kind: Kind,
        region: Region,
    },
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Kind {
    Scalar,
    Vector,
    Any,
}

/// A grid as the child hands it over: its description, the index of its
/// first dense voxel and the dense data.
pub(super) struct DenseGrid {
    pub info: GridInfo,
    pub index_min: [i32; 3],
    pub data: GridData,
}

pub(super) fn inspect(path: &Path, with_stats: bool) -> Result<FileInfo> {
    let mut info = exchange(path, &Request::Inspect { with_stats }, |r| r.file_info())?;
    info.path = path.to_path_buf();
    Ok(info)
}

pub(super) fn load(path: &Path, names: &[&str], kind: Kind, region: Region) -> Result<Vec<DenseGrid>> {
    let request = Request::Load { names: names.iter().map(|n| n.to_string()).collect(), kind, region };
    exchange(path, &request, |r| {
        let count = r.len(names.len() as u64)?;
        (0..count).map(|_| receive_grid(path, r)).collect()
    })
}

/// Reads one grid of a reply: description, box, then exactly as many values
/// as the box holds, allocated only once the box has passed the checks.
fn receive_grid(path: &Path, r: &mut WireReader<impl Read>) -> Result<DenseGrid> {
    let info = r.grid_info()?;
    let index_min = r.i32x3()?;
    let dims = r.u64x3()?.map(|d| d as usize);
    let vector = r.bool()?;
    let bytes_per_cell = if vector { 12 } else { 4 };
    check_dense_box(&info, dims, bytes_per_cell)?;
    let origin = super::origin_of(&info, index_min);
    let h = super::uniform_voxel(&info, path)?;
    let data = if vector {
        let mut g = Grid::<[f32; 3]>::new(dims, h, origin)?;
        r.f32s(g.data_mut().as_flattened_mut())?;
        GridData::Vector(g)
    } else {
        let mut g = Grid::<f32>::new(dims, h, origin)?;
        r.f32s(g.data_mut())?;
        GridData::Scalar(g)
    };
    Ok(DenseGrid { info, index_min, data })
}

/// The time limit for reading `path`: generous for the file's size (OpenVDB
/// reads well over 100 MB/s here), tight for a small damaged file that asks
/// for minutes of work.
fn time_limit(path: &Path) -> Result<Duration> {
    if let Some(v) = std::env::var_os(TIMEOUT_ENV) {
        let s = v.to_string_lossy();
        let secs: f64 =
            s.parse().ok().filter(|x: &f64| x.is_finite() && *x > 0.0 && *x <= 1e6).ok_or_else(|| {
                anyhow!("{TIMEOUT_ENV}={s:?}: expected a number of seconds between 0 and 1e6")
            })?;
        return Ok(Duration::from_secs_f64(secs));
    }
    let mib = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0) >> 20;
    Ok(Duration::from_secs(10 + mib))
}

/// Runs one request in a child and decodes its reply with `decode`.
fn exchange<T>(
    path: &Path,
    request: &Request,
    decode: impl FnOnce(&mut WireReader<BufReader<std::process::ChildStdout>>) -> Result<T>,
) -> Result<T> {
    let limit = time_limit(path)?;
    let mut child = Command::new("/proc/self/exe")
        .env(CHILD_ENV, CHILD_TOKEN)
        // One malloc arena: the address-space cap then measures the heap,
        // not per-thread arena reservations.
        .env("MALLOC_ARENA_MAX", "1")
        .env(TIMEOUT_ENV, format!("{}", limit.as_secs_f64()))
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .context("starting the .vdb reader process")?;
    let mut stdin = child.stdin.take().expect("piped");
    let stdout = child.stdout.take().expect("piped");
    {
        use std::os::fd::AsRawFd;
        // A 1 MiB pipe instead of 64 KiB: dense data crosses in far fewer wake-ups.
        // SAFETY: fcntl on a pipe this process owns; failure only leaves the default size.
        unsafe { libc::fcntl(stdout.as_raw_fd(), libc::F_SETPIPE_SZ, 1 << 20) };
    }
    let stderr = child.stderr.take().expect("piped");
    let mut message = WireWriter::default();
    message.request(path, request);
    // The child reads the whole request before it writes, so this cannot block on a full stdout pipe.
    let _ = stdin.write_all(&message.into_bytes());
    drop(stdin);

    // While the reply is read, a watchdog kills the child at the deadline;
    // only this thread reaps it, and only after the watchdog has stopped, so
    // the watchdog never signals a reused pid.
    let deadline = Instant::now() + limit;
    let pid = child.id() as libc::pid_t;
    let (done, finished) = mpsc::channel::<()>();
    let watchdog = std::thread::spawn(move || {
        if finished.recv_timeout(limit) == Err(mpsc::RecvTimeoutError::Timeout) {
            // SAFETY: the child is not reaped before this thread is joined.
            unsafe { libc::kill(pid, libc::SIGKILL) };
            return true;
        }
        false
    });
    // The reader's own messages (OpenVDB warnings, glibc's abort text), kept short.
    let errors = std::thread::spawn(move || {
        let (mut stderr, mut text) = (stderr, Vec::new());
        let _ = (&mut stderr).take(64 << 10).read_to_end(&mut text);
        let _ = std::io::copy(&mut stderr, &mut std::io::sink()); // so the child never blocks on it
        String::from_utf8_lossy(&text).trim().to_string()
    });

    let mut reader = WireReader::new(BufReader::with_capacity(1 << 20, stdout), MAX_HEADER_BYTES);
    let reply = reader.status().and_then(|ok| match ok {
        Ok(()) => decode(&mut reader).map(Ok),
        Err(message) => Ok(Err(message)),
    });
    let complete = reply.is_ok() && reader.at_end();
    drop(reader); // closes the pipe: a child still writing a refused reply stops
    let _ = done.send(());
    let mut timed_out = watchdog.join().unwrap_or(false);
    if let (true, false, Ok(Ok(_))) = (complete, timed_out, &reply) {
        // The whole reply arrived and decoded: the child has nothing left to
        // do but exit, which need not be waited for (a thread reaps it).
        std::thread::spawn(move || child.wait());
        return reply.and_then(|r| r.map_err(|m| anyhow!(m)));
    }
    if !complete && !timed_out {
        // Nothing more is wanted from it.
        let _ = child.kill();
    }
    let status = loop {
        if let Some(status) = child.try_wait().context("waiting for the .vdb reader")? {
            break status;
        }
        if Instant::now() >= deadline {
            let _ = child.kill();
            timed_out = true;
        }
        std::thread::sleep(Duration::from_millis(1));
    };
    let stderr_text = errors.join().unwrap_or_default();

    if timed_out {
        bail!(
            "damaged or unreadable .vdb (reader stopped after {:.0} s; set {TIMEOUT_ENV} to allow more)",
            limit.as_secs_f64()
        );
    }
    let crashed = |status: std::process::ExitStatus| -> String {
        let extra = last_line(&stderr_text).map(|l| format!(": {}", printable(l))).unwrap_or_default();
        match status.signal() {
            Some(libc::SIGXCPU) => format!(
                "damaged or unreadable .vdb (reader stopped after {:.0} s of CPU; set {TIMEOUT_ENV} to allow more)",
                limit.as_secs_f64()
            ),
            Some(signal) => format!("damaged or unreadable .vdb (reader stopped by {}{extra})", signal_name(signal)),
            None => format!("damaged or unreadable .vdb (reader exited with {status}{extra})"),
        }
    };
    match reply {
        // A clean refusal from the reader: OpenVDB's own exception, or a check of ours.
        Ok(Err(message)) if status.success() => Err(anyhow!(printable(&message))),
        // The parent refused what the child sent (a box too big for memory).
        Err(e) if e.downcast_ref::<Refused>().is_some() => Err(e),
        Err(e) if status.success() => {
            Err(e.context("damaged or unreadable .vdb (malformed reply from the reader)"))
        }
        _ => bail!(crashed(status)),
    }
}

/// A message from a damaged file's contents, made fit to print: control
/// characters and runs of blanks collapsed, cut to a readable length.
fn printable(message: &str) -> String {
    const MAX_CHARS: usize = 400;
    let mut out = String::new();
    for word in message.split(|c: char| c.is_whitespace() || c.is_control()).filter(|w| !w.is_empty()) {
        if !out.is_empty() {
            out.push(' ');
        }
        out.push_str(word);
        if out.chars().count() > MAX_CHARS {
            return out.chars().take(MAX_CHARS).collect::<String>() + "…";
        }
    }
    out
}

fn last_line(text: &str) -> Option<&str> {
    text.lines().rev().map(str::trim).find(|l| !l.is_empty())
}

fn signal_name(signal: i32) -> String {
    let name = match signal {
        libc::SIGSEGV => "SIGSEGV",
        libc::SIGABRT => "SIGABRT",
        libc::SIGBUS => "SIGBUS",
        libc::SIGFPE => "SIGFPE",
        libc::SIGILL => "SIGILL",
        libc::SIGKILL => "SIGKILL",
        libc::SIGTERM => "SIGTERM",
        libc::SIGPIPE => "SIGPIPE",
        libc::SIGTRAP => "SIGTRAP",
        _ => return format!("signal {signal}"),
    };
    name.to_string()
}

// ---------------------------------------------------------------------------
// The child.

/// Runs before `main` in every binary that links cumulus: a no-op unless this
/// process was started as a reader child.
extern "C" fn reader_child_entry() {
    if std::env::var_os(CHILD_ENV).is_some_and(|v| v == CHILD_TOKEN) {
        let code = std::panic::catch_unwind(serve).unwrap_or(3);
        // The reply is flushed; skip freeing the tree and C++'s static
        // destructors, which only cost time.
        // SAFETY: _exit ends the process at once; nothing is left to run.
        unsafe { libc::_exit(code) };
    }
}

#[used]
#[link_section = ".init_array"]
static READER_CHILD_ENTRY: extern "C" fn() = reader_child_entry;

/// The child's whole life: read the request, apply the limits, answer.
fn serve() -> i32 {
    let mut input = Vec::new();
    if std::io::stdin().take(1 << 20).read_to_end(&mut input).is_err() {
        return 2;
    }
    let Ok((path, request)) = WireReader::new(&input[..], 1 << 20).request() else { return 2 };
    let file_bytes = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
    let seconds = std::env::var(TIMEOUT_ENV).ok().and_then(|s| s.parse::<f64>().ok()).unwrap_or(10.0);
    apply_limits(file_bytes, seconds);
    let mut out = std::io::stdout().lock();
    let result = answer(&path, &request, &mut out);
    let written = match result {
        Ok(()) => Ok(()),
        Err(e) => {
            // An error before any byte of the reply: say so cleanly. (Errors
            // after it began are write errors: the parent stopped reading.)
            let mut w = WireWriter::default();
            w.error(&format!("{e:#}"));
            out.write_all(&w.into_bytes())
        }
    };
    if written.and_then(|()| out.flush()).is_err() {
        return 2;
    }
    0
}

/// Caps the child's CPU time and its address space. The budget is what is in
/// use now plus 1024x the file's size (Blosc and ZIP rarely expand voxel data
/// by ~100x), at least 1 GiB, at most what the machine has free, plus the
/// one slab of dense data it copies at a time. A corrupted size field then
/// ends in std::bad_alloc (a clean error) instead of exhausting memory.
fn apply_limits(file_bytes: u64, seconds: f64) {
    let budget = (file_bytes.saturating_mul(1024))
        .max(1 << 30)
        .min(crate::grid::available_memory_bytes().max(1 << 30))
        + 4 * SLAB_BYTES;
    let cap = in_use_bytes().saturating_add(budget);
    let cpu = seconds.ceil().max(1.0) as libc::rlim_t;
    // SAFETY: setrlimit only reads the struct it is given.
    unsafe {
        libc::setrlimit(
            libc::RLIMIT_AS,
            &libc::rlimit { rlim_cur: cap as libc::rlim_t, rlim_max: libc::RLIM_INFINITY },
        );
        libc::setrlimit(libc::RLIMIT_CPU, &libc::rlimit { rlim_cur: cpu, rlim_max: libc::RLIM_INFINITY });
    }
}

fn in_use_bytes() -> u64 {
    let pages: u64 = std::fs::read_to_string("/proc/self/statm")
        .ok()
        .and_then(|s| s.split_whitespace().next().and_then(|p| p.parse().ok()))
        .unwrap_or(0);
    pages * 4096
}

fn answer(path: &Path, request: &Request, out: &mut impl Write) -> Result<()> {
    match request {
        Request::Inspect { with_stats } => {
            let info = super::inspect_in_process(path, *with_stats)?;
            let mut w = WireWriter::default();
            w.ok();
            w.file_info(&info);
            out.write_all(&w.into_bytes())?;
        }
        Request::Load { names, kind, region } => {
            // Load every grid before answering, so that an error in any of
            // them is a clean refusal rather than a reply cut short.
            let mut loaded = Vec::new();
            for name in names {
                let grid = super::LoadedGrid::open(path, name)?;
                let vector = match (kind, grid.info.is_vector(), grid.info.is_scalar()) {
                    (Kind::Scalar | Kind::Any, _, true) => false,
                    (Kind::Vector | Kind::Any, true, _) => true,
                    _ => bail!(
                        "{}: grid '{name}' holds {} values, not {}",
                        path.display(),
                        grid.info.value_type,
                        match kind {
                            Kind::Scalar => "scalars (float or double)",
                            Kind::Vector => "3-vectors (vec3s or vec3d)",
                            Kind::Any => "scalars or 3-vectors",
                        }
                    ),
                };
                let (min, dims) = grid.dense_box(path, *region)?;
                check_dense_box(&grid.info, dims, if vector { 12 } else { 4 })?;
                loaded.push((grid, vector, min, dims));
            }
            let mut w = WireWriter::default();
            w.ok();
            w.len(loaded.len());
            out.write_all(&w.into_bytes())?;
            for (grid, vector, min, dims) in &loaded {
                let mut w = WireWriter::default();
                w.grid_info(&grid.info);
                w.i32x3(*min);
                w.u64x3(dims.map(|d| d as u64));
                w.bool(*vector);
                out.write_all(&w.into_bytes())?;
                send_slabs(path, grid, *vector, *min, *dims, out)?;
            }
        }
    }
    Ok(())
}

/// Copies the box to dense form a slab of z-layers at a time and sends it.
fn send_slabs(
    path: &Path,
    grid: &super::LoadedGrid,
    vector: bool,
    min: [i32; 3],
    dims: [usize; 3],
    out: &mut impl Write,
) -> Result<()> {
    let components = if vector { 3 } else { 1 };
    let layer = dims[0] * dims[1] * components;
    let layers = ((SLAB_BYTES as usize / 4) / layer.max(1)).clamp(1, dims[2]);
    let mut buffer = vec![0f32; layer * layers];
    let mut z = 0;
    while z < dims[2] {
        let n = layers.min(dims[2] - z);
        let slab = &mut buffer[..layer * n];
        let slab_min = [min[0], min[1], min[2] + z as i32];
        grid.copy(path, vector, slab_min, [dims[0], dims[1], n], slab)?;
        out.write_all(super::wire::f32_bytes(slab))?;
        z += n;
    }
    Ok(())
}
