//! A private single-node Slurm for the farm's test and benchmark: its own
//! munged (own key and socket), slurmctld and slurmd on free ports, every
//! file in one temporary folder, all stopped on drop. Needs root (as in CI)
//! and Debian's slurm-wlm and munge.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

pub struct Slurm {
    pub dir: PathBuf,
    /// CPUs of the node: this machine's.
    pub cpus: usize,
    pub conf: PathBuf,
    munged_pid: PathBuf,
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

fn run(cmd: &mut Command) -> std::process::Output {
    let out = cmd.output().unwrap_or_else(|e| panic!("{cmd:?}: {e} (apt-get install slurm-wlm munge)"));
    assert!(
        out.status.success(),
        "{cmd:?} failed: {}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

impl Slurm {
    pub fn start(dir: &Path) -> Slurm {
        assert!(
            unsafe { libc::geteuid() } == 0,
            "the private Slurm runs as root (slurmd starts jobs as their user)"
        );
        let dir = dir.to_path_buf();
        for d in ["state", "spool", "log"] {
            std::fs::create_dir_all(dir.join(d)).unwrap();
        }
        // Our own munged, so that neither a stale system socket nor a
        // missing /run/munge matters.
        let key = dir.join("munge.key");
        let bytes: Vec<u8> = (0..1024u32)
            .map(|i| (i.wrapping_mul(2654435761) >> 13) as u8 ^ std::process::id() as u8)
            .collect();
        std::fs::write(&key, bytes).unwrap();
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&key, std::fs::Permissions::from_mode(0o400)).unwrap();
        let socket = dir.join("munge.socket");
        let munged_pid = dir.join("munged.pid");
        run(Command::new("munged")
            .arg("--force")
            .arg(format!("--socket={}", socket.display()))
            .arg(format!("--key-file={}", key.display()))
            .arg(format!("--pid-file={}", munged_pid.display()))
            .arg(format!("--log-file={}", dir.join("log/munged.log").display()))
            .arg(format!("--seed-file={}", dir.join("munged.seed").display())));
        // slurmd finds its node by the short host name.
        let host = std::fs::read_to_string("/proc/sys/kernel/hostname")
            .unwrap()
            .trim()
            .split('.')
            .next()
            .unwrap()
            .to_string();
        let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
        // A node configured with more memory than it has is drained.
        let meminfo = std::fs::read_to_string("/proc/meminfo").unwrap();
        let kib: u64 = meminfo
            .lines()
            .find(|l| l.starts_with("MemTotal:"))
            .and_then(|l| l.split_whitespace().nth(1)?.parse().ok())
            .unwrap();
        let memory_mb = kib / 1024 * 8 / 10;
        let d = dir.display();
        let conf = dir.join("slurm.conf");
        std::fs::write(
            &conf,
            format!(
                "ClusterName=cumulus\nSlurmctldHost={host}(127.0.0.1)\nSlurmctldPort={}\nSlurmdPort={}\n\
                 AuthType=auth/munge\nAuthInfo=socket={}\nCredType=cred/munge\nSlurmUser=root\nSlurmdUser=root\n\
                 StateSaveLocation={d}/state\nSlurmdSpoolDir={d}/spool\nSlurmctldPidFile={d}/slurmctld.pid\n\
                 SlurmdPidFile={d}/slurmd.pid\nSlurmctldLogFile={d}/log/slurmctld.log\nSlurmdLogFile={d}/log/slurmd.log\n\
                 ProctrackType=proctrack/linuxproc\nTaskPlugin=task/none\nSelectType=select/cons_tres\n\
                 SchedulerType=sched/backfill\nReturnToService=2\nMaxArraySize=100001\n\
                 NodeName={host} NodeAddr=127.0.0.1 CPUs={cpus} RealMemory={memory_mb} State=UNKNOWN\n\
                 PartitionName=main Nodes=ALL Default=YES MaxTime=INFINITE State=UP\n",
                free_port(),
                free_port(),
                socket.display()
            ),
        )
        .unwrap();
        let slurm = Slurm { dir, cpus, conf, munged_pid };
        run(&mut slurm.command("slurmctld"));
        run(&mut slurm.command("slurmd"));
        slurm.wait_for("the node to come up", Duration::from_secs(60), || {
            let out = slurm.command("sinfo").args(["-h", "-o", "%T"]).output().ok()?;
            String::from_utf8_lossy(&out.stdout).trim().starts_with("idle").then_some(())
        });
        slurm
    }

    /// A Slurm command (or cumulus) that talks to this cluster.
    pub fn command(&self, program: impl AsRef<std::ffi::OsStr>) -> Command {
        let mut c = Command::new(program);
        c.env("SLURM_CONF", &self.conf);
        c
    }

    fn logs(&self) -> String {
        let mut s = String::new();
        for f in ["slurmctld.log", "slurmd.log", "munged.log"] {
            let text = std::fs::read_to_string(self.dir.join("log").join(f)).unwrap_or_default();
            let tail: Vec<&str> = text.lines().rev().take(12).collect();
            s += &format!("--- {f}:\n{}\n", tail.into_iter().rev().collect::<Vec<_>>().join("\n"));
        }
        s
    }

    pub fn wait_for<T>(&self, what: &str, limit: Duration, mut ready: impl FnMut() -> Option<T>) -> T {
        let start = Instant::now();
        loop {
            if let Some(t) = ready() {
                return t;
            }
            if start.elapsed() > limit {
                panic!("Slurm: waited {} s for {what}; the logs end:\n{}", limit.as_secs(), self.logs());
            }
            std::thread::sleep(Duration::from_millis(250));
        }
    }

    /// Waits until no job of this cluster is pending or running.
    pub fn wait_idle(&self, limit: Duration) {
        self.wait_for("the jobs to finish", limit, || {
            let out = self.command("squeue").args(["-h", "-o", "%i"]).output().ok()?;
            (out.status.success() && String::from_utf8_lossy(&out.stdout).trim().is_empty()).then_some(())
        });
    }
}

impl Drop for Slurm {
    fn drop(&mut self) {
        let _ = self.command("scontrol").arg("shutdown").output();
        std::thread::sleep(Duration::from_millis(500));
        for pid in ["slurmd.pid", "slurmctld.pid"] {
            if let Ok(p) = std::fs::read_to_string(self.dir.join(pid)) {
                let _ = Command::new("kill").arg(p.trim()).output();
            }
        }
        if let Ok(p) = std::fs::read_to_string(&self.munged_pid) {
            let _ = Command::new("kill").arg(p.trim()).output();
        }
    }
}
