//! Reading untrusted `.vdb` files in worker processes.
//!
//! OpenVDB's reader is not written for hostile input: damaged files make it
//! corrupt its heap, crash or spin for minutes (`docs/robustness.md`), and no
//! check in front of it can catch every case. So, as browsers do with their
//! parsers, every read runs in a worker process. At the first read a reader
//! server starts: this same executable, started again through
//! `/proc/self/exe` with [`CHILD_ENV`] set and caught before `main` by an
//! `.init_array` entry (so test and bench binaries linking the library serve
//! as their own reader too). The server is single-threaded, never reads a
//! file, and forks a fresh worker for each request, so one damaged file
//! cannot touch the next read, and libopenvdb is linked once, not per read.
//! A worker runs under caps on address space and CPU time; the server kills
//! it at the deadline. A crash, a signal or a timeout becomes a clean error
//! naming the file. Writing stays in-process: cumulus trusts its own grids.
//!
//! The request goes over the server's socket with the worker's reply and
//! error pipes attached; the reply comes back in the [`super::wire`] format:
//! headers first, then dense voxel data, which the parent checks against
//! its memory before it allocates.

use std::io::{BufReader, Read, Write};
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd, RawFd};
use std::os::unix::process::ExitStatusExt;
use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::{mpsc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Context, Result};

use super::wire::{Kind, Refused, Request, WireReader, WireWriter, MAX_REGIONS};
use super::{check_dense_box, FileInfo, GridInfo, Region};
use crate::grid::{Grid, GridData};

/// Set (to [`SERVER_TOKEN`]) in the environment of the reader server.
const CHILD_ENV: &str = "CUMULUS_INTERNAL_VDB_READER";
const SERVER_TOKEN: &str = "server";
/// Overrides the reader's time limit (seconds of CPU and of wall time).
pub const TIMEOUT_ENV: &str = "CUMULUS_READ_TIMEOUT";
/// Largest header part of a reply (metadata and grid descriptions).
const MAX_HEADER_BYTES: u64 = 256 << 20;
/// z-layers a worker copies to dense form at a time: its memory stays the
/// tree plus one slab, whatever the grid's size.
const SLAB_BYTES: u64 = 32 << 20;

/// A grid as a worker hands it over: its description, the index of its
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

/// The grids `names` over each region: one list per region, in order.
pub(super) fn load(
    path: &Path,
    names: &[&str],
    kind: Kind,
    regions: &[Region],
) -> Result<Vec<Vec<DenseGrid>>> {
    if regions.len() > MAX_REGIONS {
        bail!("{} regions in one read, at most {MAX_REGIONS}", regions.len());
    }
    let request = Request::Load {
        names: names.iter().map(|n| n.to_string()).collect(),
        kind,
        regions: regions.to_vec(),
    };
    exchange(path, &request, |r| {
        (0..regions.len())
            .map(|_| {
                let count = r.len(names.len() as u64)?;
                (0..count).map(|_| receive_grid(r)).collect()
            })
            .collect()
    })
}

/// Reads one grid of a reply: description, box, then exactly as many values
/// as the box holds, allocated only once the box has passed the checks.
fn receive_grid(r: &mut WireReader<impl Read>) -> Result<DenseGrid> {
    let info = r.grid_info()?;
    let index_min = r.i32x3()?;
    let dims = r.u64x3()?.map(|d| d as usize);
    let vector = r.bool()?;
    let bytes_per_cell = if vector { 12 } else { 4 };
    check_dense_box(&info, dims, bytes_per_cell)?;
    let origin = super::origin_of(&info, index_min);
    let h = super::uniform_voxel(&info)?;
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

/// The reader server: a process started once (this executable again, which
/// links libopenvdb once) that forks a fresh worker for every request. Its
/// socket is held under the lock for a whole exchange, so requests from
/// several threads take turns.
struct Server {
    process: std::process::Child,
    socket: OwnedFd,
}

static SERVER: Mutex<Option<Server>> = Mutex::new(None);

/// The running server, started when there is none or it has stopped.
fn running_server(slot: &mut Option<Server>) -> Result<&mut Server> {
    if let Some(server) = slot {
        if matches!(server.process.try_wait(), Ok(None)) {
            return Ok(slot.as_mut().expect("checked"));
        }
    }
    *slot = None;
    let (ours, theirs) = socket_pair().context("creating the .vdb reader's socket")?;
    let process = Command::new("/proc/self/exe")
        .env(CHILD_ENV, SERVER_TOKEN)
        // One malloc arena: the address-space cap then measures the heap,
        // not per-thread arena reservations.
        .env("MALLOC_ARENA_MAX", "1")
        .stdin(Stdio::from(theirs))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .context("starting the .vdb reader process")?;
    Ok(slot.insert(Server { process, socket: ours }))
}

/// Stops the reader server, if one runs, and waits for it: at the end of a
/// command, so that the server and its workers are accounted to this
/// process (a `time` or `wait4` of cumulus then sees the reads' memory and
/// CPU). The server ends when its socket closes.
pub fn stop_server() {
    let mut slot = SERVER.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    if let Some(Server { mut process, socket }) = slot.take() {
        drop(socket);
        let _ = process.wait();
    }
}

/// Runs one request in a worker of the reader server and decodes its reply
/// with `decode`.
fn exchange<T>(
    path: &Path,
    request: &Request,
    decode: impl FnOnce(&mut WireReader<BufReader<std::fs::File>>) -> Result<T>,
) -> Result<T> {
    let limit = time_limit(path)?;
    let mut slot = SERVER.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    match exchange_with(running_server(&mut slot)?, path, request, limit, decode) {
        Ok(outcome) => outcome,
        Err(Broken(e)) => {
            // The server itself failed: start a new one next time.
            if let Some(mut server) = slot.take() {
                let _ = server.process.kill();
                let _ = server.process.wait();
            }
            Err(e)
        }
    }
}

/// A failure of the reader server itself (not of a worker or a file).
struct Broken(anyhow::Error);

fn exchange_with<T>(
    server: &mut Server,
    path: &Path,
    request: &Request,
    limit: Duration,
    decode: impl FnOnce(&mut WireReader<BufReader<std::fs::File>>) -> Result<T>,
) -> std::result::Result<Result<T>, Broken> {
    let broken = |e: std::io::Error| Broken(anyhow!("the .vdb reader process failed: {e}"));
    let (reply_read, reply_write) = pipe().map_err(broken)?;
    let (errors_read, errors_write) = pipe().map_err(broken)?;
    // A 1 MiB pipe instead of 64 KiB: dense data crosses in far fewer wake-ups.
    // SAFETY: fcntl on a pipe this process owns; failure only leaves the default size.
    unsafe { libc::fcntl(reply_read.as_raw_fd(), libc::F_SETPIPE_SZ, 1 << 20) };
    let mut message = limit.as_secs_f64().to_le_bytes().to_vec();
    let mut wire = WireWriter::default();
    // The server's working folder is the one it started in: send an absolute path.
    let absolute = std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf());
    wire.request(&absolute, request);
    message.extend(wire.into_bytes());
    send_with_fds(&server.socket, &message, &[reply_write.as_raw_fd(), errors_write.as_raw_fd()])
        .map_err(broken)?;
    // The worker holds them now; ours must close, or the reply never ends.
    drop((reply_write, errors_write));
    let started = receive(&server.socket).map_err(broken)?;
    let Some(Event::Started(pid)) = started else {
        return Err(Broken(anyhow!("the .vdb reader process did not start a worker")));
    };

    // The server kills a worker at the deadline; this watchdog is for a
    // server that stops answering (it is then killed too).
    let server_pid = server.process.id() as libc::pid_t;
    let (done, finished) = mpsc::channel::<()>();
    let watchdog = std::thread::spawn(move || {
        if finished.recv_timeout(limit + Duration::from_secs(5)) == Err(mpsc::RecvTimeoutError::Timeout) {
            // SAFETY: kill only sends signals; the server is this process's
            // child and not reaped while this thread runs.
            unsafe {
                libc::kill(pid, libc::SIGKILL);
                libc::kill(server_pid, libc::SIGKILL);
            }
            return true;
        }
        false
    });
    // The worker's own messages (OpenVDB warnings, glibc's abort text), kept short.
    let errors = std::thread::spawn(move || {
        let (mut stderr, mut text) = (std::fs::File::from(errors_read), Vec::new());
        let _ = (&mut stderr).take(64 << 10).read_to_end(&mut text);
        let _ = std::io::copy(&mut stderr, &mut std::io::sink()); // so the worker never blocks on it
        String::from_utf8_lossy(&text).trim().to_string()
    });

    let mut reader =
        WireReader::new(BufReader::with_capacity(1 << 20, std::fs::File::from(reply_read)), MAX_HEADER_BYTES);
    let reply = reader.status().and_then(|ok| match ok {
        Ok(()) => decode(&mut reader).map(Ok),
        Err(message) => Ok(Err(message)),
    });
    let complete = reply.is_ok() && reader.at_end();
    drop(reader); // closes the pipe: a worker still writing a refused reply stops
    if !complete {
        // Nothing more is wanted from it; the server stops it.
        let _ = send_with_fds(&server.socket, b"stop", &[]);
    }
    let ended = receive(&server.socket);
    let _ = done.send(());
    let watchdog_fired = watchdog.join().unwrap_or(false);
    let stderr_text = errors.join().unwrap_or_default();
    let (status, timed_out) = match ended {
        Ok(Some(Event::Ended { status, timed_out })) if !watchdog_fired => (status, timed_out),
        Ok(_) | Err(_) if watchdog_fired => {
            return Err(Broken(anyhow!(
                "damaged or unreadable .vdb (reader stopped after {} s; set {TIMEOUT_ENV} to allow more)",
                limit.as_secs_f64()
            )))
        }
        Ok(_) => return Err(Broken(anyhow!("the .vdb reader process sent no status"))),
        Err(e) => return Err(broken(e)),
    };
    Ok(judge(reply, complete, status, timed_out, limit, &stderr_text))
}

/// The outcome of one exchange, from the reply and how the worker ended.
fn judge<T>(
    reply: Result<std::result::Result<T, String>>,
    complete: bool,
    status: std::process::ExitStatus,
    timed_out: bool,
    limit: Duration,
    stderr_text: &str,
) -> Result<T> {
    if timed_out {
        bail!(
            "damaged or unreadable .vdb (reader stopped after {} s; set {TIMEOUT_ENV} to allow more)",
            limit.as_secs_f64()
        );
    }
    let crashed = || -> String {
        let extra = last_line(stderr_text).map(|l| format!(": {}", printable(l))).unwrap_or_default();
        match status.signal() {
            Some(libc::SIGXCPU) | Some(libc::SIGKILL) if cpu_capped(limit) => format!(
                "damaged or unreadable .vdb (reader stopped after {} s of CPU, the hard limit this process inherited: RLIMIT_CPU, `ulimit -t`)",
                hard_limit(libc::RLIMIT_CPU)
            ),
            Some(libc::SIGXCPU) => format!(
                "damaged or unreadable .vdb (reader stopped after {} s of CPU; set {TIMEOUT_ENV} to allow more)",
                limit.as_secs_f64()
            ),
            Some(signal) => format!("damaged or unreadable .vdb (reader stopped by {}{extra})", signal_name(signal)),
            None => format!("damaged or unreadable .vdb (reader exited with {status}{extra})"),
        }
    };
    match reply {
        // The whole reply arrived and decoded.
        Ok(Ok(value)) if complete => Ok(value),
        // A clean refusal from the reader: OpenVDB's own exception, or a check of ours.
        Ok(Err(message)) if status.success() => Err(anyhow!(printable(&message))),
        // The parent refused what the worker sent (a box too big for memory).
        Err(e) if e.downcast_ref::<Refused>().is_some() => Err(e),
        // A reply the parent stopped reading (the worker then dies of SIGPIPE
        // or is stopped): the parent's own finding is the reason.
        Err(e) if status.success() || matches!(status.signal(), Some(libc::SIGPIPE | libc::SIGKILL)) => {
            Err(e.context("damaged or unreadable .vdb (malformed reply from the reader)"))
        }
        Ok(Ok(_)) if matches!(status.signal(), Some(libc::SIGPIPE | libc::SIGKILL)) || status.success() => {
            bail!("damaged or unreadable .vdb (malformed reply from the reader: more data than its headers announced)")
        }
        _ => bail!(crashed()),
    }
}

// ---------------------------------------------------------------------------
// Sockets and pipes (libc: std has no SCM_RIGHTS on stable Rust).

/// What the server tells the parent about a worker.
enum Event {
    Started(libc::pid_t),
    Ended { status: std::process::ExitStatus, timed_out: bool },
}

fn socket_pair() -> std::io::Result<(OwnedFd, OwnedFd)> {
    let mut fds = [0; 2];
    // SAFETY: socketpair writes two descriptors into `fds`, which are then owned here.
    let r = unsafe {
        libc::socketpair(libc::AF_UNIX, libc::SOCK_SEQPACKET | libc::SOCK_CLOEXEC, 0, fds.as_mut_ptr())
    };
    if r != 0 {
        return Err(std::io::Error::last_os_error());
    }
    // SAFETY: both descriptors are fresh and owned by nobody else.
    Ok(unsafe { (OwnedFd::from_raw_fd(fds[0]), OwnedFd::from_raw_fd(fds[1])) })
}

fn pipe() -> std::io::Result<(OwnedFd, OwnedFd)> {
    let mut fds = [0; 2];
    // SAFETY: pipe2 writes two descriptors into `fds`, which are then owned here.
    if unsafe { libc::pipe2(fds.as_mut_ptr(), libc::O_CLOEXEC) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    // SAFETY: both descriptors are fresh and owned by nobody else.
    Ok(unsafe { (OwnedFd::from_raw_fd(fds[0]), OwnedFd::from_raw_fd(fds[1])) })
}

/// Sends one message on a SOCK_SEQPACKET socket, with descriptors attached.
fn send_with_fds(socket: &impl AsRawFd, data: &[u8], fds: &[RawFd]) -> std::io::Result<()> {
    let mut iov = libc::iovec { iov_base: data.as_ptr() as *mut libc::c_void, iov_len: data.len() };
    let fd_bytes = std::mem::size_of_val(fds) as u32;
    // SAFETY: CMSG_SPACE is arithmetic.
    let space = if fds.is_empty() { 0 } else { (unsafe { libc::CMSG_SPACE(fd_bytes) }) as usize };
    let mut control = vec![0u8; space];
    // SAFETY: an all-zero msghdr is valid; the pointers set below outlive the call.
    let mut msg: libc::msghdr = unsafe { std::mem::zeroed() };
    msg.msg_iov = &mut iov;
    msg.msg_iovlen = 1;
    if !fds.is_empty() {
        msg.msg_control = control.as_mut_ptr() as *mut libc::c_void;
        msg.msg_controllen = space as _;
        // SAFETY: the control buffer has room for one header and the descriptors (CMSG_SPACE).
        unsafe {
            let cmsg = libc::CMSG_FIRSTHDR(&msg);
            (*cmsg).cmsg_level = libc::SOL_SOCKET;
            (*cmsg).cmsg_type = libc::SCM_RIGHTS;
            (*cmsg).cmsg_len = libc::CMSG_LEN(fd_bytes) as _;
            std::ptr::copy_nonoverlapping(fds.as_ptr(), libc::CMSG_DATA(cmsg) as *mut RawFd, fds.len());
        }
    }
    // SAFETY: msg describes valid buffers.
    if unsafe { libc::sendmsg(socket.as_raw_fd(), &msg, libc::MSG_NOSIGNAL) } < 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok(())
}

/// Receives one message of at most `max` bytes and up to two descriptors;
/// None when the other side has closed the socket.
fn receive_with_fds(
    socket: RawFd,
    max: usize,
    flags: i32,
) -> std::io::Result<Option<(Vec<u8>, Vec<OwnedFd>)>> {
    let mut data = vec![0u8; max];
    let mut iov = libc::iovec { iov_base: data.as_mut_ptr() as *mut libc::c_void, iov_len: max };
    // SAFETY: CMSG_SPACE is arithmetic.
    let space = unsafe { libc::CMSG_SPACE(2 * std::mem::size_of::<RawFd>() as u32) } as usize;
    let mut control = vec![0u8; space];
    // SAFETY: an all-zero msghdr is valid; the pointers set below outlive the call.
    let mut msg: libc::msghdr = unsafe { std::mem::zeroed() };
    msg.msg_iov = &mut iov;
    msg.msg_iovlen = 1;
    msg.msg_control = control.as_mut_ptr() as *mut libc::c_void;
    msg.msg_controllen = space as _;
    // SAFETY: msg describes valid buffers.
    let n = unsafe { libc::recvmsg(socket, &mut msg, libc::MSG_CMSG_CLOEXEC | flags) };
    if n < 0 {
        return Err(std::io::Error::last_os_error());
    }
    if n == 0 {
        return Ok(None);
    }
    data.truncate(n as usize);
    let mut fds = Vec::new();
    // SAFETY: the kernel filled the control buffer; the walk stays within msg_controllen.
    unsafe {
        let mut cmsg = libc::CMSG_FIRSTHDR(&msg);
        while !cmsg.is_null() {
            if (*cmsg).cmsg_level == libc::SOL_SOCKET && (*cmsg).cmsg_type == libc::SCM_RIGHTS {
                let count =
                    ((*cmsg).cmsg_len as usize - libc::CMSG_LEN(0) as usize) / std::mem::size_of::<RawFd>();
                let first = libc::CMSG_DATA(cmsg) as *const RawFd;
                for i in 0..count {
                    fds.push(OwnedFd::from_raw_fd(std::ptr::read_unaligned(first.add(i))));
                }
            }
            cmsg = libc::CMSG_NXTHDR(&msg, cmsg);
        }
    }
    Ok(Some((data, fds)))
}

/// One event from the server.
fn receive(socket: &OwnedFd) -> std::io::Result<Option<Event>> {
    let Some((data, _)) = receive_with_fds(socket.as_raw_fd(), 16, 0)? else { return Ok(None) };
    let word = |at: usize| data.get(at..at + 4).map(|b| i32::from_le_bytes(b.try_into().expect("4 bytes")));
    Ok(match (data.first(), word(1)) {
        (Some(0), Some(pid)) => Some(Event::Started(pid)),
        (Some(1), Some(raw)) => Some(Event::Ended {
            status: std::process::ExitStatus::from_raw(raw),
            timed_out: data.get(5) == Some(&1),
        }),
        _ => None,
    })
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
// The server and its workers (in the reader process, before main).

/// Runs before `main` in every binary that links cumulus: a no-op unless this
/// process was started as the reader server.
extern "C" fn reader_child_entry() {
    if std::env::var_os(CHILD_ENV).is_some_and(|v| v == SERVER_TOKEN) {
        let code = std::panic::catch_unwind(serve_requests).unwrap_or(3);
        // SAFETY: _exit ends the process at once; nothing is left to run.
        unsafe { libc::_exit(code) };
    }
}

#[used]
#[link_section = ".init_array"]
static READER_CHILD_ENTRY: extern "C" fn() = reader_child_entry;

/// The server: single-threaded, it never reads a file itself. Each request
/// arrives on its socket (stdin) with the worker's reply and error pipes; a
/// forked worker answers it, and the server reports how the worker ended,
/// killing it at the request's deadline or when the parent says stop.
fn serve_requests() -> i32 {
    super::initialize();
    loop {
        let Ok(Some((message, fds))) = receive_with_fds(0, 1 << 20, 0) else { return 0 };
        let (Ok([reply, errors]), Some(limit)) = (<[OwnedFd; 2]>::try_from(fds), message.get(..8)) else {
            continue; // not a request (a late "stop"): nothing to do
        };
        let seconds = f64::from_le_bytes(limit.try_into().expect("8 bytes"));
        let deadline = Instant::now() + Duration::from_secs_f64(seconds.clamp(1e-6, 1e6));
        // SAFETY: this process is single-threaded (before main, no threads
        // started), so the child may run anything.
        let pid = unsafe { libc::fork() };
        if pid == 0 {
            // SAFETY: plain descriptor juggling in the fresh child.
            unsafe {
                libc::dup2(reply.as_raw_fd(), 1);
                libc::dup2(errors.as_raw_fd(), 2);
                libc::close(0);
            }
            drop((reply, errors));
            let code = std::panic::catch_unwind(|| work(&message[8..], seconds)).unwrap_or(3);
            // SAFETY: the reply is flushed; skip freeing the tree and C++'s static destructors.
            unsafe { libc::_exit(code) };
        }
        drop((reply, errors));
        if pid < 0 {
            continue; // no worker: the parent sees its reply end at once
        }
        let mut started = vec![0u8];
        started.extend(pid.to_le_bytes());
        if send_with_fds(&BorrowedStdin, &started, &[]).is_err() {
            return 0;
        }
        let (status, timed_out) = wait_for(pid, deadline);
        let mut ended = vec![1u8];
        ended.extend(status.to_le_bytes());
        ended.push(timed_out as u8);
        if send_with_fds(&BorrowedStdin, &ended, &[]).is_err() {
            return 0;
        }
    }
}

/// The server's socket, fd 0.
struct BorrowedStdin;
impl AsRawFd for BorrowedStdin {
    fn as_raw_fd(&self) -> RawFd {
        0
    }
}

/// Waits for worker `pid`, killing it at `deadline` or when the parent sends
/// "stop"; returns its raw wait status and whether it overran the deadline
/// (also when it finished just after it: the limit is the longest a read
/// may take, whoever notices first).
fn wait_for(pid: libc::pid_t, deadline: Instant) -> (i32, bool) {
    loop {
        let mut status = 0;
        // SAFETY: waitpid on this process's own child.
        let r = unsafe { libc::waitpid(pid, &mut status, libc::WNOHANG) };
        if r == pid || r < 0 {
            return (status, Instant::now() > deadline);
        }
        let stop = matches!(receive_with_fds(0, 16, libc::MSG_DONTWAIT), Ok(Some(_)) | Ok(None));
        if stop || Instant::now() >= deadline {
            // SAFETY: the worker is not reaped yet, so the pid is still its.
            unsafe { libc::kill(pid, libc::SIGKILL) };
            if stop {
                let mut status = 0;
                // SAFETY: as above.
                unsafe { libc::waitpid(pid, &mut status, 0) };
                // A stop that comes after the deadline does not hide it.
                return (status, Instant::now() >= deadline);
            }
        }
        std::thread::sleep(Duration::from_micros(500));
    }
}

/// A worker's whole life: apply the limits, answer the request on stdout.
fn work(request: &[u8], seconds: f64) -> i32 {
    let Ok((path, request)) = WireReader::new(request, 1 << 20).request() else { return 2 };
    let file_bytes = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
    let mut out = std::io::stdout().lock();
    let result = apply_limits(file_bytes, seconds)
        .and_then(|limits| answer(&path, &request, &mut out).map_err(|e| explain_limits(e, &limits)));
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

/// An out-of-memory error under an inherited hard limit is the limit's
/// doing, not the file's: say which.
fn explain_limits(e: anyhow::Error, limits: &Limits) -> anyhow::Error {
    let text = format!("{e:#}");
    if limits.inherited_cap && text.contains("far more memory") {
        return anyhow!(
            "reading it needs more than the {} of address space this process may use (an inherited hard RLIMIT_AS, `ulimit -v`, below cumulus's usual budget): raise the limit, or the file is damaged",
            crate::messages::bytes(limits.address_space)
        );
    }
    e
}

/// Caps a worker's CPU time and address space within what it inherited. A
/// process without CAP_SYS_RESOURCE may lower its limits but never raise a
/// hard one, and a batch scheduler (Slurm) hands its jobs a hard RLIMIT_AS:
/// so only soft limits are set, each at most the inherited hard limit
/// (`docs/robustness.md`, "Limits in the worker").
///
/// The address-space budget is what is in use now plus 1024x the file's
/// size (Blosc and ZIP rarely expand voxel data by ~100x), at least 1 GiB,
/// at most what the machine has free, plus room for the slabs of dense data
/// it copies. A corrupted size field then ends in std::bad_alloc (a clean
/// error) instead of exhausting memory. When the hard limit leaves less
/// than [`min_read_bytes`], the read is refused at once, saying so.
fn apply_limits(file_bytes: u64, seconds: f64) -> Result<Limits> {
    let in_use = in_use_bytes();
    let budget = (file_bytes.saturating_mul(1024))
        .max(1 << 30)
        .min(crate::grid::available_memory_bytes().max(1 << 30))
        + 4 * SLAB_BYTES;
    let wanted = in_use.saturating_add(budget);
    let hard = hard_limit(libc::RLIMIT_AS);
    let needed = in_use.saturating_add(min_read_bytes(file_bytes));
    if hard < needed {
        bail!(
            "the reader needs at least {} of address space for a file of this size, but this process inherited a hard limit of {} (RLIMIT_AS, `ulimit -v`; set by the shell or a batch scheduler); raise it",
            crate::messages::bytes(needed),
            crate::messages::bytes(hard)
        );
    }
    let address_space = wanted.min(hard);
    set_soft_limit(libc::RLIMIT_AS, address_space)?;
    let cpu_wanted = seconds.ceil().max(1.0) as u64;
    let cpu_hard = hard_limit(libc::RLIMIT_CPU);
    // Below the hard limit, so SIGXCPU (a clean message) comes before SIGKILL.
    let cpu = cpu_wanted.min(cpu_hard.saturating_sub(1).max(1));
    set_soft_limit(libc::RLIMIT_CPU, cpu)?;
    Ok(Limits { address_space, inherited_cap: address_space < wanted })
}

/// Whether the inherited hard CPU limit is below what a worker would get
/// for `limit` (the worker's own soft limit is then just under it).
fn cpu_capped(limit: Duration) -> bool {
    hard_limit(libc::RLIMIT_CPU) < limit.as_secs_f64().ceil().max(1.0) as u64
}

/// The limits a worker runs under, for its messages.
struct Limits {
    address_space: u64,
    /// The inherited hard limit, not cumulus's budget, set the address space.
    inherited_cap: bool,
}

/// The least address space a read gets beyond what the worker already
/// maps: the slabs of dense data, OpenVDB's working memory, and room for
/// the file's data to expand 4x.
fn min_read_bytes(file_bytes: u64) -> u64 {
    4 * SLAB_BYTES + (64 << 20) + file_bytes.saturating_mul(4)
}

/// The hard limit of `resource` (u64::MAX when unlimited or unknown).
fn hard_limit(resource: libc::__rlimit_resource_t) -> u64 {
    let mut r = libc::rlimit { rlim_cur: 0, rlim_max: 0 };
    // SAFETY: getrlimit writes into the struct it is given.
    if unsafe { libc::getrlimit(resource, &mut r) } != 0 || r.rlim_max == libc::RLIM_INFINITY {
        return u64::MAX;
    }
    r.rlim_max
}

/// Sets the soft limit of `resource` to `value` (at most its hard limit),
/// leaving the hard limit as inherited.
fn set_soft_limit(resource: libc::__rlimit_resource_t, value: u64) -> Result<()> {
    let mut r = libc::rlimit { rlim_cur: 0, rlim_max: 0 };
    // SAFETY: getrlimit and setrlimit only read and write the struct given.
    unsafe {
        if libc::getrlimit(resource, &mut r) != 0 {
            bail!("the reader could not read its resource limits: {}", std::io::Error::last_os_error());
        }
        let cur = (value as libc::rlim_t).min(r.rlim_max);
        if libc::setrlimit(resource, &libc::rlimit { rlim_cur: cur, rlim_max: r.rlim_max }) != 0 {
            bail!("the reader could not set its resource limits: {}", std::io::Error::last_os_error());
        }
    }
    Ok(())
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
        Request::Load { names, kind, regions } => {
            // Load every grid and check every box before answering, so that
            // an error in any of them is a clean refusal rather than a reply
            // cut short.
            let mut grids = Vec::new();
            for name in names {
                let grid = super::LoadedGrid::open(path, name)?;
                let vector = match (kind, grid.info.is_vector(), grid.info.is_scalar()) {
                    (Kind::Scalar | Kind::Any, _, true) => false,
                    (Kind::Vector | Kind::Any, true, _) => true,
                    _ => bail!(
                        "grid '{name}' holds {} values, not {}",
                        grid.info.value_type,
                        match kind {
                            Kind::Scalar => "scalars (float or double)",
                            Kind::Vector => "3-vectors (vec3s or vec3d)",
                            Kind::Any => "scalars or 3-vectors",
                        }
                    ),
                };
                grids.push((grid, vector));
            }
            let mut boxes = Vec::new();
            for region in regions {
                let mut per_grid = Vec::new();
                for (grid, vector) in &grids {
                    let (min, dims) = grid.dense_box(*region)?;
                    check_dense_box(&grid.info, dims, if *vector { 12 } else { 4 })?;
                    per_grid.push((min, dims));
                }
                boxes.push(per_grid);
            }
            let mut w = WireWriter::default();
            w.ok();
            out.write_all(&w.into_bytes())?;
            for per_grid in &boxes {
                let mut w = WireWriter::default();
                w.len(grids.len());
                out.write_all(&w.into_bytes())?;
                for ((grid, vector), (min, dims)) in grids.iter().zip(per_grid) {
                    let mut w = WireWriter::default();
                    w.grid_info(&grid.info);
                    w.i32x3(*min);
                    w.u64x3(dims.map(|d| d as u64));
                    w.bool(*vector);
                    out.write_all(&w.into_bytes())?;
                    send_slabs(grid, *vector, *min, *dims, out)?;
                }
            }
        }
    }
    Ok(())
}

/// Copies the box to dense form a slab of z-layers at a time and sends it.
fn send_slabs(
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
        grid.copy(vector, slab_min, [dims[0], dims[1], n], slab)?;
        out.write_all(super::wire::f32_bytes(slab))?;
        z += n;
    }
    Ok(())
}
