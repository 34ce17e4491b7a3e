//! Bad inputs through the real binary: each must give a clear error naming
//! the file, key or grid, exit code 1 (no panic, no abort) and no output file.

mod common;
#[allow(dead_code)]
#[path = "fuzz/mutate.rs"]
mod mutate;

use std::path::{Path, PathBuf};

use common::*;
use cumulus::grid::{Metadata, NamedGrid, ScalarGrid};
use cumulus::vdb::{self, WriteOptions};
use mutate::SplitMix64;

fn good_vdb(dir: &Path) -> PathBuf {
    let path = dir.join("good.vdb");
    let mut g = ScalarGrid::new([24, 24, 24], 1.0, [0.0; 3]).unwrap();
    for (n, v) in g.data_mut().iter_mut().enumerate() {
        *v = (n % 97) as f32 * 0.01 + 0.001;
    }
    vdb::write(&path, &[NamedGrid::fog("density", g)], &Metadata::new(), &WriteOptions::default()).unwrap();
    path
}

/// `cumulus info FILE` and `cumulus convert FILE out.vdb` both fail cleanly
/// and the conversion leaves nothing behind.
fn assert_unreadable(dir: &Path, file: &Path, expect: &[&str]) {
    let name = file.file_name().unwrap().to_str().unwrap();
    let mut expect = expect.to_vec();
    expect.push(name);
    assert_clean_failure(&cumulus(&["info", file.to_str().unwrap()]), &expect);
    let out_dir = dir.join(format!("out-{name}"));
    std::fs::create_dir(&out_dir).unwrap();
    let out = out_dir.join("out.vdb");
    assert_clean_failure(&cumulus(&["convert", file.to_str().unwrap(), out.to_str().unwrap()]), &expect);
    assert!(files_in(&out_dir).is_empty(), "output left behind: {:?}", files_in(&out_dir));
}

/// 1-based line of the first line starting with `start`.
fn line_of(text: &str, start: &str) -> usize {
    text.lines().position(|l| l.starts_with(start)).expect("line present") + 1
}

#[test]
fn missing_file() {
    let dir = tempfile::tempdir().unwrap();
    assert_unreadable(dir.path(), &dir.path().join("nothing-here.vdb"), &["cannot open"]);
}

#[test]
fn empty_file() {
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("empty.vdb");
    std::fs::write(&f, b"").unwrap();
    assert_unreadable(dir.path(), &f, &["empty"]);
}

#[test]
fn text_file_named_vdb() {
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("notes.vdb");
    std::fs::write(&f, "these are not voxels\n".repeat(20)).unwrap();
    assert_unreadable(dir.path(), &f, &["not a VDB file"]);
}

#[test]
fn truncated_file() {
    let dir = tempfile::tempdir().unwrap();
    let good = std::fs::read(good_vdb(dir.path())).unwrap();
    for cut in [good.len() / 2, good.len() - 9, 30] {
        let f = dir.path().join(format!("truncated-{cut}.vdb"));
        std::fs::write(&f, &good[..cut]).unwrap();
        assert_unreadable(dir.path(), &f, &[]);
    }
}

#[test]
fn file_with_flipped_bytes() {
    let dir = tempfile::tempdir().unwrap();
    let good = std::fs::read(good_vdb(dir.path())).unwrap();
    // Damage the header, the grid descriptor, and the middle of the tree.
    for (n, at) in [8, 40, 150, good.len() / 2].into_iter().enumerate() {
        let mut bad = good.clone();
        for b in &mut bad[at..at + 8] {
            *b = !*b;
        }
        let f = dir.path().join(format!("flipped-{n}.vdb"));
        std::fs::write(&f, &bad).unwrap();
        let o = cumulus(&["info", f.to_str().unwrap()]);
        // Flipped value bytes can still be a valid file; it must never crash.
        if !o.status.success() {
            assert_clean_failure(&o, &[f.file_name().unwrap().to_str().unwrap()]);
        }
    }
}

#[test]
fn grid_name_that_does_not_exist() {
    let dir = tempfile::tempdir().unwrap();
    let good = good_vdb(dir.path());
    let out = dir.path().join("out.npy");
    let o = cumulus(&["convert", good.to_str().unwrap(), out.to_str().unwrap(), "--grid", "densty"]);
    assert_clean_failure(&o, &["densty", "good.vdb", "density"]);
    assert!(!out.exists());
}

/// `cumulus plan` on the default scene with `from` replaced by `to`, written
/// as `name`; must fail naming the file, the line of `to` and `expect`.
fn assert_scene_error(name: &str, from: &str, to: &str, expect: &[&str]) {
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join(name);
    let text = common::PAPER_SCENE.replace(from, to);
    std::fs::write(&f, &text).unwrap();
    let line = format!("line {}", line_of(&text, to));
    let mut expect = expect.to_vec();
    expect.extend([name, line.as_str()]);
    assert_clean_failure(&cumulus(&["plan", f.to_str().unwrap()]), &expect);
}

#[test]
fn scene_with_a_typo_in_a_key() {
    assert_scene_error("typo.toml", "voxel_size = 50.0", "voxelsize = 50.0", &["voxelsize"]);
}

#[test]
fn scene_with_a_negative_lattice_size() {
    assert_scene_error("negative.toml", "size = [128, 128, 64]", "size = [128, -128, 64]", &["-128"]);
}

#[test]
fn scene_with_an_out_of_range_value_names_key_and_line() {
    assert_scene_error("albedo.toml", "albedo = 0.99999", "albedo = 1.5", &["lighting.albedo", "1.5"]);
}

#[test]
fn lattice_larger_than_memory_is_refused_before_allocating() {
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("huge.toml");
    let text = common::PAPER_SCENE.replace("size = [128, 128, 64]", "size = [100000, 100000, 10000]");
    std::fs::write(&f, text).unwrap();
    for cmd in ["plan", "run"] {
        let o = cumulus(&[cmd, f.to_str().unwrap()]);
        assert_clean_failure(&o, &["lattice.size", "GiB", "available"]);
    }
    assert_eq!(files_in(dir.path()), vec!["huge.toml"]);
}

#[test]
fn nonfinite_values_are_refused_with_their_voxel() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("nan.vdb");
    let mut g = ScalarGrid::new([4, 4, 4], 1.0, [0.0; 3]).unwrap();
    g.data_mut().fill(0.5);
    g.set(1, 2, 3, f32::NAN);
    let grids = [NamedGrid::fog("density", g)];
    // cumulus refuses to write it unless told...
    let e = vdb::write(&path, &grids, &Metadata::new(), &WriteOptions::default()).unwrap_err();
    assert!(format!("{e:#}").contains("(1, 2, 3)"), "{e:#}");
    assert!(!path.exists());
    // ...and then keeps the NaN (OpenVDB's dense copy alone would drop it).
    let allow = WriteOptions { allow_nonfinite: true, ..Default::default() };
    vdb::write(&path, &grids, &Metadata::new(), &allow).unwrap();
    assert_eq!(vdb::inspect(&path, true).unwrap().grids[0].stats.unwrap().nonfinite, 1);
    let out = dir.path().join("out.vdb");
    let o = cumulus(&["convert", path.to_str().unwrap(), out.to_str().unwrap()]);
    assert_clean_failure(&o, &["nan.vdb", "density", "(1, 2, 3)", "NaN"]);
    assert!(!out.exists());
    let o = cumulus(&["convert", path.to_str().unwrap(), out.to_str().unwrap(), "--allow-nonfinite"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let info = vdb::inspect(&out, true).unwrap();
    assert_eq!(info.grids[0].stats.unwrap().nonfinite, 1);
}

#[test]
fn convert_refuses_to_overwrite_its_input() {
    let dir = tempfile::tempdir().unwrap();
    let good = good_vdb(dir.path());
    let before = std::fs::read(&good).unwrap();
    let o = cumulus(&["convert", good.to_str().unwrap(), good.to_str().unwrap(), "--half"]);
    assert_clean_failure(&o, &["overwrite", "--overwrite-input"]);
    assert_eq!(std::fs::read(&good).unwrap(), before);
    let o =
        cumulus(&["convert", good.to_str().unwrap(), good.to_str().unwrap(), "--half", "--overwrite-input"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(vdb::inspect(&good, false).unwrap().grids[0].half_float);
}

/// A copy of `file` with one run of bytes past the header deleted or duplicated.
fn chunk_edit(rng: &mut SplitMix64, file: &[u8]) -> Vec<u8> {
    let at = 60 + rng.below(file.len() - 60);
    let len = 1 + rng.below(4096.min(file.len() - at));
    if rng.next_u64() % 2 == 0 {
        [&file[..at + len], &file[at..]].concat()
    } else {
        [&file[..at], &file[at + len..]].concat()
    }
}

/// Files that make OpenVDB's own `vdb_print` die by a signal (heap
/// corruption, segfaults: its reader is not safe on damaged files) are
/// refused by every reading command with a clean error, and nothing is left
/// behind: cumulus reads in a child process.
#[test]
fn files_that_crash_openvdb_itself_are_refused_cleanly() {
    use std::os::unix::process::ExitStatusExt;
    let dir = tempfile::tempdir().unwrap();
    let good = std::fs::read(good_vdb(dir.path())).unwrap();
    let mut rng = SplitMix64::new(12);
    let mut crashers = Vec::new();
    for n in 0..400 {
        let f = dir.path().join(format!("mutant-{n}.vdb"));
        std::fs::write(&f, chunk_edit(&mut rng, &good)).unwrap();
        // (`timeout`: some mutants make vdb_print allocate for minutes.)
        let o = std::process::Command::new("timeout")
            .args(["--signal=KILL", "3", "vdb_print", "-l", f.to_str().unwrap()])
            .output()
            .expect("vdb_print (libopenvdb-tools) runs");
        // timeout(1) reports its child's death by a signal as 128 + the signal.
        let died = o.status.signal().is_some() || o.status.code().is_some_and(|c| c > 128 && c != 137);
        if died {
            crashers.push(f);
            if crashers.len() == 3 {
                break;
            }
        } else {
            std::fs::remove_file(&f).unwrap();
        }
    }
    assert!(!crashers.is_empty(), "no mutant crashed vdb_print: the test lost its cases");
    for f in &crashers {
        let name = f.file_name().unwrap().to_str().unwrap();
        assert_unreadable(dir.path(), f, &[]);
        let out_dir = dir.path().join(format!("render-{name}"));
        std::fs::create_dir(&out_dir).unwrap();
        let png = out_dir.join("p.png");
        let o = cumulus(&["render", f.to_str().unwrap(), "-o", png.to_str().unwrap()]);
        assert_clean_failure(&o, &[name]);
        assert!(files_in(&out_dir).is_empty(), "left behind: {:?}", files_in(&out_dir));
    }
}

/// A few voxels spread over a huge box (what a flipped coordinate makes) are
/// refused before the dense grid is allocated; `info` still describes them.
#[test]
fn voxels_spread_over_a_huge_box_are_refused_before_allocating() {
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("spread.vdb");
    python(
        "import pyopenvdb as vdb, sys\n\
         g = vdb.FloatGrid(); g.name = 'density'; a = g.getAccessor()\n\
         a.setValueOn((0, 0, 0), 1.0); a.setValueOn((3000, 2000, 1000), 1.0)\n\
         vdb.write(sys.argv[1], [g])",
        &[f.to_str().unwrap()],
    );
    let info = cumulus(&["info", f.to_str().unwrap()]);
    assert!(info.status.success(), "{}", stderr(&info));
    let expect = ["spread.vdb", "3001x2001x1001", "2 active voxels"];
    for (cmd, out) in [("convert", "out.vdb"), ("light", "lit.vdb")] {
        let out = dir.path().join(out);
        assert_clean_failure(&cumulus(&[cmd, f.to_str().unwrap(), out.to_str().unwrap()]), &expect);
    }
    assert_eq!(files_in(dir.path()), vec!["spread.vdb"]);
}

/// Special files are named for what they are, not read.
#[test]
fn fifos_and_devices_are_named_not_read() {
    let dir = tempfile::tempdir().unwrap();
    let fifo = dir.path().join("pipe.vdb");
    let made = std::process::Command::new("mkfifo").arg(&fifo).status().unwrap();
    assert!(made.success());
    assert_unreadable(dir.path(), &fifo, &["a FIFO"]);
    assert_clean_failure(&cumulus(&["info", "/dev/urandom"]), &["/dev/urandom", "a device"]);
}

/// `convert` keeps every voxel's index: a grid whose data starts at index
/// (3, 1, 4) comes back there, with the same transform (python3-openvdb reads both).
#[test]
fn convert_keeps_the_index_space() {
    let dir = tempfile::tempdir().unwrap();
    let (src, out) = (dir.path().join("src.vdb"), dir.path().join("out.vdb"));
    python(
        "import pyopenvdb as vdb, numpy as np, sys\n\
         g = vdb.FloatGrid(); g.name = 'density'\n\
         g.copyFromArray(np.ones((5, 6, 7), np.float32), ijk=(3, 1, 4))\n\
         g.transform = vdb.createLinearTransform(0.25); g.transform.translate((1.0, -2.0, 0.5))\n\
         vdb.write(sys.argv[1], [g])",
        &[src.to_str().unwrap()],
    );
    let o = cumulus(&["convert", src.to_str().unwrap(), out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let describe = "import pyopenvdb as vdb, sys\n\
                    g = vdb.read(sys.argv[1], 'density')\n\
                    print(g.evalActiveVoxelBoundingBox(), g.transform.indexToWorld((0, 0, 0)))";
    let (a, b) = (python(describe, &[src.to_str().unwrap()]), python(describe, &[out.to_str().unwrap()]));
    assert!(a.contains("(3, 1, 4), (7, 6, 10)"), "{a}");
    assert_eq!(a, b);
}

/// A read that takes longer than its limit (here 1 µs, set through
/// `CUMULUS_READ_TIMEOUT`) is stopped, and says how to allow more.
#[test]
fn a_read_past_its_time_limit_is_stopped_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let good = good_vdb(dir.path());
    let out = dir.path().join("out.vdb");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_cumulus"))
        .args(["convert", good.to_str().unwrap(), out.to_str().unwrap()])
        .env("CUMULUS_READ_TIMEOUT", "0.000001")
        .output()
        .unwrap();
    assert_clean_failure(&o, &["good.vdb", "reader stopped after 0.000001 s", "CUMULUS_READ_TIMEOUT"]);
    assert!(!out.exists());
    // The next read, with the default limit, is served normally.
    assert!(cumulus(&["info", good.to_str().unwrap()]).status.success());
}
