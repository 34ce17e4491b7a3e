//! Exact reads: a damaged file that reads at all reads as its intact
//! original, voxel for voxel, metadata and all (`docs/robustness.md`,
//! "Exact reads"). The damage here is the kind that changes a file's
//! length – truncation at every 1/64th of each file and at every grid and
//! block boundary, deleted and duplicated chunks – which a reader can
//! always detect, because OpenVDB's descriptors record where each grid ends.
//! Damage that keeps the length (a flipped bit in a voxel's value) is not
//! detectable without a checksum, which the format lacks.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Command;

use cumulus::grid::NamedGrid;
use cumulus::vdb::{self, Region};

use super::mutate::{parse_layout, Base, Budget, Mutant, SplitMix64};

/// What a read returns: the file's description (as `info --json` prints
/// it, without its path) and every grid loaded densely.
#[derive(Debug, PartialEq)]
pub struct Reading {
    pub info: serde_json::Value,
    pub grids: Vec<NamedGrid>,
}

/// Reads `path` the two ways the commands do: `vdb::inspect` with
/// statistics (`info`) and `vdb::read_grids` of every grid (`convert`).
/// Either may fail; each is returned on its own.
pub fn read_both(
    path: &Path,
    names: &[String],
) -> (Result<serde_json::Value, String>, Result<Vec<NamedGrid>, String>) {
    let info = vdb::inspect(path, true)
        .map(|i| {
            let mut v = serde_json::to_value(&i).unwrap();
            v.as_object_mut().unwrap().remove("path");
            v
        })
        .map_err(|e| format!("{e:#}"));
    let names: Vec<&str> = names.iter().map(String::as_str).collect();
    let grids = vdb::read_grids(path, &names, Region::Active).map_err(|e| format!("{e:#}"));
    (info, grids)
}

/// Files written by OpenVDB's own `vdb_tool` (libopenvdb-tools): a ZIP
/// fog volume, the same written to a stream (descriptors without offsets:
/// `io::Stream`), and a three-level LOD pyramid; another writer's layout.
pub fn vdb_tool_bases(dir: &Path) -> Vec<Base> {
    std::fs::create_dir_all(dir).unwrap();
    let run = |args: &[&str], out: &str, to_stdout: bool| {
        let mut c = Command::new("vdb_tool");
        c.arg("-quiet").args(args);
        let o = c.output().expect("vdb_tool runs (apt-get install libopenvdb-tools)");
        assert!(o.status.success(), "vdb_tool {args:?}: {}", String::from_utf8_lossy(&o.stderr));
        if to_stdout {
            std::fs::write(dir.join(out), &o.stdout).unwrap();
        }
        Base { name: out.to_string(), bytes: std::fs::read(dir.join(out)).unwrap() }
    };
    let p = |n: &str| dir.join(n).to_str().unwrap().to_string();
    vec![
        run(
            &["-sphere", "r=1.0", "d=24", "-ls2fog", "-write", "codec=zip", &p("tool-zip.vdb")],
            "tool-zip.vdb",
            false,
        ),
        run(&["-sphere", "r=1.0", "d=24", "-ls2fog", "-write", "stdout.vdb"], "tool-stream.vdb", true),
        run(
            &["-sphere", "r=1.0", "d=24", "-ls2fog", "-multires", "l=3", "-write", &p("tool-lod.vdb")],
            "tool-lod.vdb",
            false,
        ),
    ]
}

/// The length-changing mutants of `base`: truncation at every 1/64th and
/// at every chunk boundary the layout parser finds (grids, their offsets,
/// metadata, compressed blocks) and one byte either side, then `extra`
/// deleted and duplicated chunks.
pub fn length_mutants(base: &Base, bases: &[Base], extra: usize, rng: &mut SplitMix64) -> Vec<Mutant> {
    let len = base.bytes.len();
    let layout = parse_layout(&base.bytes);
    let mut cuts: Vec<usize> = (1..64).map(|i| len * i / 64).collect();
    cuts.extend(layout.boundaries(len).into_iter().flat_map(|b| [b - 1, b, b + 1]));
    cuts.retain(|&c| c < len);
    cuts.sort_unstable();
    cuts.dedup();
    let mut out: Vec<Mutant> = cuts
        .into_iter()
        .map(|cut| Mutant {
            kind: "truncate",
            description: format!(
                "{}: truncated to {cut} of {len} bytes ({})",
                base.name,
                layout.describe(cut)
            ),
            bytes: base.bytes[..cut].to_vec(),
        })
        .collect();
    let budget = Budget { delete: extra, duplicate: extra, ..Budget::uniform(0) };
    out.extend(super::mutate::mutants(base, bases, &budget, rng));
    out
}

/// One mutant's verdict: `None` when it was refused or read exactly as the
/// intact file, else what differs.
pub fn judge(mutant: &Mutant, path: &Path, intact: &Reading, names: &[String]) -> (usize, Option<String>) {
    std::fs::write(path, &mutant.bytes).unwrap();
    let (info, grids) = read_both(path, names);
    let mut accepted = 0;
    let mut wrong = Vec::new();
    if let Ok(info) = info {
        accepted += 1;
        if info != intact.info {
            wrong.push(format!(
                "inspect returned a different file: {}",
                first_difference(&info, &intact.info)
            ));
        }
    }
    if let Ok(grids) = grids {
        accepted += 1;
        if grids != intact.grids {
            let what = grids
                .iter()
                .zip(&intact.grids)
                .find(|(a, b)| a != b)
                .map(|(a, b)| describe_grid_difference(a, b))
                .unwrap_or_else(|| format!("{} grids instead of {}", grids.len(), intact.grids.len()));
            wrong.push(format!("read_grids returned different grids: {what}"));
        }
    }
    let _ = std::fs::remove_file(path);
    (accepted, (!wrong.is_empty()).then(|| format!("{}: {}", mutant.description, wrong.join("; "))))
}

fn describe_grid_difference(a: &NamedGrid, b: &NamedGrid) -> String {
    if a.data.dims() != b.data.dims() {
        return format!("grid '{}' is {:?} instead of {:?}", a.name, a.data.dims(), b.data.dims());
    }
    if a.data != b.data {
        return format!("grid '{}' holds other voxel values", a.name);
    }
    format!("grid '{}' differs in its name, class or metadata", a.name)
}

fn first_difference(a: &serde_json::Value, b: &serde_json::Value) -> String {
    let (a, b) = (a.to_string(), b.to_string());
    let at = a.chars().zip(b.chars()).take_while(|(x, y)| x == y).count();
    let show = |s: &str| s.chars().skip(at.saturating_sub(40)).take(100).collect::<String>();
    format!("…{}… instead of …{}…", show(&a), show(&b))
}

/// Reads the intact `base` (written to `path`), which must succeed.
pub fn intact_reading(base: &Base, path: &PathBuf) -> (Reading, Vec<String>) {
    std::fs::write(path, &base.bytes).unwrap();
    let info = vdb::inspect(path, true)
        .unwrap_or_else(|e| panic!("{}: the intact file does not read: {e:#}", base.name));
    let names: Vec<String> = info.grids.iter().map(|g| g.name.clone()).collect();
    let (info, grids) = read_both(path, &names);
    let reading = Reading {
        info: info.unwrap_or_else(|e| panic!("{}: {e}", base.name)),
        grids: grids.unwrap_or_else(|e| panic!("{}: {e}", base.name)),
    };
    (reading, names)
}
