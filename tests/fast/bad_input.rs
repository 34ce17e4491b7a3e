//! Bad inputs through the real binary: each must give a clear error naming
//! the file, key or grid, exit code 1 (no panic, no abort) and no output file.

use crate::common;
use crate::mutate;
#[allow(dead_code)]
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

/// Runs `cumulus ARGS` (under `prlimit --as=BYTES` when given) and returns
/// its output with the peak resident memory (KiB) and CPU seconds of the
/// whole process tree: the reader server is waited at exit, so wait4 sees
/// every worker it waited for.
fn run_measured(args: &[&str], address_space: Option<u64>) -> (std::process::Output, i64, f64) {
    use std::os::unix::process::ExitStatusExt;
    let exe = env!("CARGO_BIN_EXE_cumulus");
    let mut c = match address_space {
        Some(bytes) => {
            let mut c = std::process::Command::new("prlimit");
            c.arg(format!("--as={bytes}")).arg(exe);
            c
        }
        None => std::process::Command::new(exe),
    };
    let dir = tempfile::tempdir().unwrap();
    let (out, err) = (dir.path().join("out"), dir.path().join("err"));
    let child = c
        .args(args)
        .stdout(std::fs::File::create(&out).unwrap())
        .stderr(std::fs::File::create(&err).unwrap())
        .spawn()
        .expect("prlimit (util-linux) and cumulus run");
    let mut status = 0;
    // SAFETY: an all-zero rusage is valid; wait4 fills it for our own child.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    let r = unsafe { libc::wait4(child.id() as i32, &mut status, 0, &mut usage) };
    assert_eq!(r, child.id() as i32, "wait4 failed");
    let seconds = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    let o = std::process::Output {
        status: std::process::ExitStatus::from_raw(status),
        stdout: std::fs::read(&out).unwrap(),
        stderr: std::fs::read(&err).unwrap(),
    };
    (o, usage.ru_maxrss, seconds(usage.ru_utime) + seconds(usage.ru_stime))
}

/// A file whose transform's type name claims 4 GiB: OpenVDB allocates and
/// fills a string of that length before it reads a byte of it. The frame
/// check leaves the transform to OpenVDB, so it reaches the worker, whose
/// address-space cap turns it into a clean error at once.
fn file_asking_for_4_gib(dir: &Path) -> PathBuf {
    let mut bytes = std::fs::read(good_vdb(dir)).unwrap();
    let name = b"UniformScaleTranslateMap";
    let at =
        bytes.windows(name.len()).position(|w| w == name).expect("cumulus writes a scale-translate map") - 4;
    assert_eq!(u32::from_le_bytes(bytes[at..at + 4].try_into().unwrap()) as usize, name.len());
    bytes[at..at + 4].copy_from_slice(&u32::MAX.to_le_bytes());
    let path = dir.join("asks-4-gib.vdb");
    std::fs::write(&path, bytes).unwrap();
    path
}

/// Under an inherited hard RLIMIT_AS (a batch scheduler's 8 GiB; a process
/// can lower its limits but not raise a hard one) the worker still caps
/// itself: the damaged file costs the same memory and time as without it.
#[test]
fn an_inherited_hard_address_space_limit_keeps_the_readers_cap() {
    let dir = tempfile::tempdir().unwrap();
    let bomb = file_asking_for_4_gib(dir.path());
    let args = ["info", bomb.to_str().unwrap()];
    let (free, free_kib, free_cpu) = run_measured(&args, None);
    let (limited, limited_kib, limited_cpu) = run_measured(&args, Some(8 << 30));
    println!("without a limit: {free_kib} KiB, {free_cpu:.2} s CPU; under a hard 8 GiB: {limited_kib} KiB, {limited_cpu:.2} s CPU");
    for o in [&free, &limited] {
        assert_clean_failure(o, &["asks-4-gib.vdb", "far more memory than a file of its size"]);
    }
    // Uncapped, the worker would fill 4 GiB (seconds, gigabytes).
    assert!(
        limited_kib < 2 * free_kib + (64 << 10),
        "peak {limited_kib} KiB under the limit, {free_kib} KiB without"
    );
    assert!(limited_kib < 1 << 20, "the reader used {limited_kib} KiB: its cap did not hold");
    assert!(
        limited_cpu < 3.0 * free_cpu + 0.5,
        "{limited_cpu:.2} s CPU under the limit, {free_cpu:.2} s without"
    );
}

/// A hard limit below what any read needs is named as the reason, with the
/// numbers; one between that and the usual budget is named when a read
/// runs out of it.
#[test]
fn a_hard_address_space_limit_too_small_for_the_reader_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let good = good_vdb(dir.path());
    let (o, _, _) = run_measured(&["info", good.to_str().unwrap()], Some(200 << 20));
    assert_clean_failure(
        &o,
        &["good.vdb", "the reader needs at least", "inherited a hard limit of 200.0 MiB", "RLIMIT_AS"],
    );
    let bomb = file_asking_for_4_gib(dir.path());
    let (o, _, _) = run_measured(&["info", bomb.to_str().unwrap()], Some(500 << 20));
    assert_clean_failure(&o, &["asks-4-gib.vdb", "an inherited hard RLIMIT_AS"]);
}

/// `cumulus plan` and `run` on the default scene (made small) with `edit`
/// applied; returns plan's output and the folder.
fn plan_edited(dir: &Path, edit: impl Fn(String) -> String) -> std::process::Output {
    let text = small_default_scene([16, 16, 8], 50.0, 2, 1, [32, 16]);
    let scene = dir.join("scene.toml");
    std::fs::write(&scene, edit(text)).unwrap();
    cumulus(&["plan", scene.to_str().unwrap()])
}

/// Output paths that cannot be written are refused before any work, naming
/// the key, and nothing is written under any name.
#[test]
fn output_paths_that_cannot_be_written_are_refused_at_plan_time() {
    let cases: [(&str, &str, &str); 5] = [
        ("\\u0000x", "output.vdb.0.path", "control character (U+0000)"),
        ("a\\u001bb.vdb", "output.vdb.0.path", "control character (U+001B)"),
        ("a-folder", "output.vdb.0.path", "is a folder, not a file"),
        ("no-such-folder/x.vdb", "output.vdb.0.path", "does not exist"),
        ("a-file/x.vdb", "output.vdb.0.path", "is not a folder"),
    ];
    for (path, key, why) in cases {
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir(dir.path().join("a-folder")).unwrap();
        std::fs::write(dir.path().join("a-file"), "x").unwrap();
        let edit = |t: String| t.replacen("path = \"cumulus_default.vdb\"", &format!("path = \"{path}\""), 1);
        let o = plan_edited(dir.path(), edit);
        assert_clean_failure(&o, &[key, why]);
        let scene = dir.path().join("scene.toml");
        let run = cumulus(&["run", scene.to_str().unwrap()]);
        assert_clean_failure(&run, &[key, why]);
        assert_eq!(
            files_in(dir.path()),
            ["a-file", "a-folder", "scene.toml"],
            "{path}: something was written"
        );
    }
    // A name too long for the file system once the temporary prefix is added.
    let dir = tempfile::tempdir().unwrap();
    let long = format!("{}.vdb", "c".repeat(240));
    let o = plan_edited(dir.path(), |t| {
        t.replacen("path = \"cumulus_default.vdb\"", &format!("path = \"{long}\""), 1)
    });
    assert_clean_failure(&o, &["output.vdb.0.path", "244 bytes long"]);
}

/// Arrays of the wrong length are refused with the key and the length.
#[test]
fn arrays_of_the_wrong_length_are_refused_naming_key_and_length() {
    let cases: [(&str, &str, &str); 4] = [
        ("size = [16, 16, 8]", "size = [16, 16, 8, 1]", "lattice.size: invalid length 4, expected exactly 3"),
        (
            "size = [16, 16, 8]",
            "size = [16, 16, 8, 1, 1, 1]",
            "lattice.size: invalid length 6, expected exactly 3",
        ),
        ("image = [32, 16]", "image = [32, 16, 7]", "camera.image: invalid length 3, expected exactly 2"),
        (
            "[sun]\ndirection = [",
            "[sun]\ndirection = [1, ",
            "sun.direction: invalid length 4, expected exactly 3",
        ),
    ];
    for (from, to, expect) in cases {
        let dir = tempfile::tempdir().unwrap();
        let o = plan_edited(dir.path(), |t| {
            assert!(t.contains(from), "the scene has no {from:?}");
            t.replacen(from, to, 1)
        });
        assert_clean_failure(&o, &["key", expect]);
    }
}

/// A 5,000-character path is not echoed whole: the error keeps its start
/// and end around an ellipsis, and stays one readable line.
#[test]
fn a_very_long_path_is_cut_in_the_message() {
    let long = format!("/tmp/{}/cloud.vdb", "d".repeat(5000));
    let o = cumulus(&["info", &long]);
    assert_clean_failure(&o, &["/tmp/ddd", "…", "cloud.vdb"]);
    let err = stderr(&o);
    assert!(err.len() < 600, "{} bytes of error: {err}", err.len());
}

/// Under an inherited hard CPU limit (`ulimit -t`) the worker sets its soft
/// limit just below it, so a file that makes OpenVDB spin is stopped by
/// SIGXCPU with the inherited limit named, not killed unexplained.
#[test]
fn an_inherited_hard_cpu_limit_is_named_when_a_read_reaches_it() {
    let dir = tempfile::tempdir().unwrap();
    let mut bytes = std::fs::read(good_vdb(dir.path())).unwrap();
    // After the transform (its type name and six Vec3d) come the tree's
    // buffer count, the root's background and its tile count: 2^32-1 tiles
    // make OpenVDB loop for minutes, reading nothing from a failed stream.
    let name = b"UniformScaleTranslateMap";
    let at = bytes.windows(name.len()).position(|w| w == name).unwrap() + name.len() + 6 * 24 + 4 + 4;
    assert_eq!(u32::from_le_bytes(bytes[at..at + 4].try_into().unwrap()), 0, "cumulus writes no root tiles");
    bytes[at..at + 4].copy_from_slice(&u32::MAX.to_le_bytes());
    let spin = dir.path().join("spins.vdb");
    std::fs::write(&spin, bytes).unwrap();
    let o = std::process::Command::new("prlimit")
        .args(["--cpu=3", env!("CARGO_BIN_EXE_cumulus"), "info", spin.to_str().unwrap()])
        .output()
        .unwrap();
    assert_clean_failure(&o, &["spins.vdb", "reader stopped after 3 s of CPU", "RLIMIT_CPU"]);
}
