//! Writing output files so that no one ever sees half of one.
//!
//! Every file is written to a hidden temporary name in its target's folder
//! and renamed to the target when complete: a failed or killed write leaves
//! no broken file under the target's name. Within an [`OutputSet`] (one
//! `cumulus run`), the renames wait until the whole run has succeeded, so its
//! `.vdb` files, previews, glTF and report appear together or not at all.
//! Temporaries are named `.cumulus-tmp-<pid>-<n>-<name>`; one left behind by
//! a killed process is removed by the next cumulus that writes into the same
//! folder (`docs/robustness.md`).

use std::cell::RefCell;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use anyhow::{anyhow, bail, Context, Result};

/// The start of every temporary file's name.
pub const TEMP_PREFIX: &str = ".cumulus-tmp-";
/// The most bytes a temporary's name adds to its target's: the prefix, a
/// pid (up to 7 digits on Linux), a counter (up to 20) and two dashes.
pub const TEMP_NAME_EXTRA: usize = TEMP_PREFIX.len() + 7 + 20 + 2;

thread_local! {
    /// Renames waiting for the innermost open [`OutputSet`] on this thread.
    static OPEN_SETS: RefCell<Vec<Vec<(PathBuf, PathBuf)>>> = const { RefCell::new(Vec::new()) };
}

/// Runs `write` on a temporary file in `path`'s folder, then renames it to
/// `path` (at once, or when the open [`OutputSet`] commits). On failure the
/// temporary file is removed and `path` is untouched.
pub fn write_atomically(path: &Path, write: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    let tmp = temporary_path(path)?;
    if let Err(e) = write(&tmp) {
        let _ = std::fs::remove_file(&tmp);
        return Err(e);
    }
    let deferred = OPEN_SETS.with(|sets| match sets.borrow_mut().last_mut() {
        Some(pending) => {
            pending.push((tmp.clone(), path.to_path_buf()));
            true
        }
        None => false,
    });
    if deferred {
        return Ok(());
    }
    rename(&tmp, path)
}

fn rename(tmp: &Path, path: &Path) -> Result<()> {
    std::fs::rename(tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(tmp);
        anyhow!("renaming {} to {}: {e}", tmp.display(), path.display())
    })
}

/// The files of one run, renamed to their targets together by [`commit`];
/// dropped without it (an error on the way), it removes them all.
///
/// [`commit`]: OutputSet::commit
#[must_use = "an output set that is not committed discards its files"]
pub struct OutputSet {
    open: bool,
}

impl OutputSet {
    /// From now until commit or drop, files this thread writes through
    /// [`write_atomically`] wait for the set.
    pub fn begin() -> OutputSet {
        OPEN_SETS.with(|sets| sets.borrow_mut().push(Vec::new()));
        OutputSet { open: true }
    }

    /// Renames every file of the set to its target, in the order written.
    /// All or none: if one rename fails, the targets already renamed get
    /// back what they held before (or go, if they were new), and every
    /// temporary is removed.
    pub fn commit(mut self) -> Result<()> {
        self.open = false;
        let pending = OPEN_SETS.with(|sets| sets.borrow_mut().pop()).unwrap_or_default();
        let mut done: Vec<(&Path, Option<PathBuf>)> = Vec::new();
        let mut failure = None;
        for (i, (tmp, path)) in pending.iter().enumerate() {
            match replace_keeping_old(tmp, path) {
                Ok(old) => done.push((path, old)),
                Err(e) => {
                    failure = Some((i, e));
                    break;
                }
            }
        }
        let Some((failed, e)) = failure else {
            for (_, old) in done {
                if let Some(old) = old {
                    let _ = std::fs::remove_file(old);
                }
            }
            return Ok(());
        };
        for (path, old) in done.into_iter().rev() {
            match old {
                Some(old) => drop(std::fs::rename(old, path)),
                None => drop(std::fs::remove_file(path)),
            }
        }
        for (tmp, _) in &pending[failed..] {
            let _ = std::fs::remove_file(tmp);
        }
        Err(e)
    }
}

/// Renames `tmp` to `path`, first keeping what `path` holds under a
/// temporary name (a hard link, so that `path` is never missing; a copy
/// where links are not possible), which is returned for a rollback.
fn replace_keeping_old(tmp: &Path, path: &Path) -> Result<Option<PathBuf>> {
    let old = match std::fs::symlink_metadata(path) {
        Ok(m) if m.is_file() => {
            let keep = temporary_path(path)?;
            std::fs::hard_link(path, &keep)
                .or_else(|_| std::fs::copy(path, &keep).map(drop))
                .map_err(|e| anyhow!("keeping the old {} for a rollback: {e}", path.display()))?;
            Some(keep)
        }
        _ => None,
    };
    match std::fs::rename(tmp, path) {
        Ok(()) => Ok(old),
        Err(e) => {
            if let Some(keep) = old {
                let _ = std::fs::remove_file(keep);
            }
            Err(anyhow!("renaming {} to {}: {e}", tmp.display(), path.display()))
        }
    }
}

impl Drop for OutputSet {
    fn drop(&mut self) {
        if self.open {
            let pending = OPEN_SETS.with(|sets| sets.borrow_mut().pop()).unwrap_or_default();
            for (tmp, _) in pending {
                let _ = std::fs::remove_file(tmp);
            }
        }
    }
}

/// `dir/.cumulus-tmp-<pid>-<n>-<name>`: hidden, marked as cumulus's and
/// whose, and ending as the target does (writers that pick a format by the
/// extension see the target's). Also sweeps the folder of stale ones.
fn temporary_path(path: &Path) -> Result<PathBuf> {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let name = path
        .file_name()
        .filter(|n| !n.is_empty())
        .ok_or_else(|| anyhow!("{} is not a file path", path.display()))?
        .to_string_lossy();
    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    if !dir.is_dir() {
        bail!("folder {} does not exist", dir.display());
    }
    remove_stale_temporaries(&dir);
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    Ok(dir.join(format!("{TEMP_PREFIX}{}-{n}-{name}", std::process::id())))
}

/// Removes the temporaries in `dir` whose process no longer runs: files
/// that a killed cumulus left. Best effort: a folder that cannot be listed
/// is left alone (the write that follows reports any real problem).
pub fn remove_stale_temporaries(dir: &Path) {
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    for entry in entries.flatten() {
        let name = entry.file_name();
        let Some(pid) = name.to_str().and_then(writer_pid) else { continue };
        if pid != std::process::id() && !Path::new(&format!("/proc/{pid}")).exists() {
            let _ = std::fs::remove_file(entry.path());
        }
    }
}

/// The pid in a temporary's name, or None when `name` is not one.
fn writer_pid(name: &str) -> Option<u32> {
    let rest = name.strip_prefix(TEMP_PREFIX)?;
    let (pid, rest) = rest.split_once('-')?;
    let (n, _) = rest.split_once('-')?;
    n.parse::<u64>().ok()?;
    pid.parse().ok()
}

/// Whether files can be created in `dir`. Permission bits do not tell
/// (root, ACLs, read-only mounts), so a probe file is created and removed
/// at once; it is named as a temporary, so a kill in between leaves
/// nothing the next write would not sweep.
pub fn check_writable(dir: &Path) -> std::io::Result<()> {
    let probe = dir.join(format!("{TEMP_PREFIX}{}-0-probe", std::process::id()));
    match std::fs::OpenOptions::new().write(true).create_new(true).open(&probe) {
        Ok(_) => std::fs::remove_file(&probe),
        // Another thread of this process probing the same folder.
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => Ok(()),
        Err(e) => Err(e),
    }
}

/// Writes `text` to `path` atomically, naming the file in any error.
pub fn write_text(path: &Path, text: &str) -> Result<()> {
    write_atomically(path, |tmp| std::fs::write(tmp, text).map_err(Into::into))
        .with_context(|| format!("writing {}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_set_renames_together_and_a_dropped_set_leaves_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let (a, b) = (dir.path().join("a.txt"), dir.path().join("b.txt"));
        let set = OutputSet::begin();
        write_text(&a, "a").unwrap();
        write_text(&b, "b").unwrap();
        assert!(!a.exists() && !b.exists(), "nothing appears before the commit");
        set.commit().unwrap();
        assert_eq!(std::fs::read_to_string(&a).unwrap(), "a");
        assert_eq!(std::fs::read_to_string(&b).unwrap(), "b");

        let c = dir.path().join("c.txt");
        {
            let _set = OutputSet::begin();
            write_text(&c, "c").unwrap();
        }
        let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(names.len(), 2, "a dropped set removes its temporaries: {names:?}");
    }

    #[test]
    fn a_failed_rename_rolls_the_set_back() {
        let dir = tempfile::tempdir().unwrap();
        let (a, b, c) = (dir.path().join("a.txt"), dir.path().join("b"), dir.path().join("c.txt"));
        std::fs::write(&a, "old a").unwrap();
        // A rename onto a folder that holds a file fails: b's rename will.
        std::fs::create_dir(&b).unwrap();
        std::fs::write(b.join("inside"), "x").unwrap();
        let set = OutputSet::begin();
        write_text(&a, "new a").unwrap();
        write_text(&c, "new c").unwrap();
        write_text(&b, "new b").unwrap();
        let e = set.commit().unwrap_err();
        assert!(e.to_string().contains("renaming"), "{e}");
        assert_eq!(std::fs::read_to_string(&a).unwrap(), "old a", "the old file is back");
        assert!(!c.exists(), "a new file of the failed set is gone");
        let mut names: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        names.sort();
        assert_eq!(names, ["a.txt", "b"], "no temporary or kept copy is left");
    }

    #[test]
    fn stale_temporaries_of_dead_processes_are_removed_and_live_ones_kept() {
        let dir = tempfile::tempdir().unwrap();
        // pid 0 never names a running user process; our own pid is running.
        let dead = dir.path().join(format!("{TEMP_PREFIX}0-0-x.vdb"));
        let own = dir.path().join(format!("{TEMP_PREFIX}{}-0-y.vdb", std::process::id()));
        let other = dir.path().join(".cumulus-tmp-notes.txt");
        for p in [&dead, &own, &other] {
            std::fs::write(p, "x").unwrap();
        }
        write_text(&dir.path().join("out.txt"), "done").unwrap();
        assert!(!dead.exists());
        assert!(own.exists() && other.exists());
    }
}
