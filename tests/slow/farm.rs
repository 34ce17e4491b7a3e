//! `cumulus farm` on a real single-node Slurm (munge, slurmctld, slurmd;
//! tests/slurm): a library and a two-cloud sequence go through `farm slurm
//! --submit` and come back bit-identical (voxels, metadata, pixels) to
//! `cumulus run` on one machine; a cancelled unit, a damaged output, a
//! changed scene and a unit out of range each get an error naming them.

use crate::common;
use crate::slurm;

use std::path::Path;
use std::process::{Command, Output};
use std::time::Duration;

use common::{assert_clean_failure, stderr};
use serde_json::Value;

/// The paper's scene cut down (tiny lattice, few steps) with `outputs`.
fn scene(simulation: &str, outputs: &str, rest: &str) -> String {
    let body = common::small_default_scene([16, 16, 8], 250.0, 40, 2, [32, 16]);
    let body = &body[..body.find("[[output.vdb]]").expect("the scene's outputs")];
    format!(
        "{}\n{outputs}\n{rest}",
        body.replacen("[simulation]\n", &format!("[simulation]\n{simulation}\n"), 1)
    )
}

fn library() -> String {
    scene(
        "",
        "[[output.vdb]]\npath = \"lib.vdb\"\ngrids = [\"density\", \"sh\"]\n\n[[output.preview]]\npath = \"lib.png\"\n\n[output.report]\npath = \"lib.json\"\n",
        "[library]\ncount = 4\nseed = 40\n[library.vary]\n\"sources.heat\" = [0.3, 0.6]\n\"atmosphere.inversion_height\" = { values = [1200.0, 1600.0] }\n",
    )
}

fn sequence() -> String {
    scene(
        "write_every = 20",
        "[[output.vdb]]\npath = \"frames.vdb\"\ngrids = [\"density\"]\n\n[[output.vdb]]\npath = \"seq.vdb\"\ngrids = [\"density\", \"sh\"]\n\n[[output.preview]]\npath = \"seq.png\"\n",
        "[[clouds]]\nname = \"west\"\norigin = [-4000.0, -2000.0, 125.0]\nseed = 3\n\n[[clouds]]\nname = \"east\"\norigin = [200.0, -2000.0, 125.0]\nseed = 4\nsize = [12, 12, 8]\n",
    )
}

fn cumulus(slurm: &slurm::Slurm, args: &[&str]) -> Output {
    slurm.command(env!("CARGO_BIN_EXE_cumulus")).args(args).output().unwrap()
}

fn ok(o: Output) -> String {
    assert!(o.status.success(), "cumulus failed:\n{}", stderr(&o));
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn units(slurm: &slurm::Slurm, scene: &Path) -> Vec<Value> {
    let v: Value =
        serde_json::from_str(&ok(cumulus(slurm, &["plan", "--units", "--json", scene.to_str().unwrap()])))
            .unwrap();
    v.as_array().unwrap().clone()
}

/// Voxels (dense over the active box) and metadata of every grid, and the
/// file's metadata, read by python3-openvdb: identical in both files.
fn assert_same_vdb(a: &Path, b: &Path) {
    let script = r#"
import sys, numpy as np, pyopenvdb as vdb
def load(p):
    grids, meta = vdb.readAll(p)
    out = {}
    for g in grids:
        lo, hi = g.evalActiveVoxelBoundingBox()
        shape = tuple(h - l + 1 for l, h in zip(lo, hi)) if g.activeVoxelCount() else (0, 0, 0)
        if isinstance(g, vdb.Vec3SGrid): shape = shape + (3,)
        arr = np.zeros(shape, dtype=np.float32)
        if g.activeVoxelCount(): g.copyToArray(arr, ijk=lo)
        out[g.name] = (lo, arr.tobytes(), sorted((k, repr(v)) for k, v in g.metadata.items()))
    return out, sorted((k, repr(v)) for k, v in meta.items())
a, b = load(sys.argv[1]), load(sys.argv[2])
print("same" if a == b else "differ: %s" % [k for k in set(a[0]) | set(b[0]) if a[0].get(k) != b[0].get(k)] + str(a[1] == b[1]))
"#;
    let out = common::python(script, &[a.to_str().unwrap(), b.to_str().unwrap()]);
    assert_eq!(out.trim(), "same", "{} and {}", a.display(), b.display());
}

/// Every output of `units` in `farmed` against the same file in `local`.
fn assert_same_outputs(units: &[Value], farmed: &Path, local: &Path) -> usize {
    let mut n = 0;
    for u in units {
        for out in u["outputs"].as_array().unwrap() {
            let a = Path::new(out.as_str().unwrap());
            let b = local.join(a.strip_prefix(farmed).unwrap());
            match a.extension().and_then(|e| e.to_str()) {
                Some("vdb") => assert_same_vdb(a, &b),
                // Reports hold times.
                Some("json") => assert!(b.exists(), "{}", b.display()),
                _ => assert!(
                    std::fs::read(a).unwrap() == std::fs::read(&b).unwrap(),
                    "{} differs",
                    a.display()
                ),
            }
            n += 1;
        }
    }
    n
}

#[test]
fn a_library_and_a_sequence_through_slurm_are_identical_to_one_machine_and_a_lost_unit_is_resubmitted() {
    let root = tempfile::tempdir().unwrap();
    let slurm = slurm::Slurm::start(&root.path().join("slurm"));
    let (farmed, local, cancel) =
        (root.path().join("farmed"), root.path().join("local"), root.path().join("cancel"));
    for d in [&farmed, &local, &cancel] {
        std::fs::create_dir_all(d).unwrap();
        std::fs::write(d.join("lib.toml"), library()).unwrap();
        std::fs::write(d.join("seq.toml"), sequence()).unwrap();
    }
    let farmed = farmed.canonicalize().unwrap();
    let lib = farmed.join("lib.toml");
    let seq = farmed.join("seq.toml");
    for s in [&lib, &seq] {
        ok(cumulus(&slurm, &["farm", "slurm", "--submit", s.to_str().unwrap()]));
    }
    // The per-frame and compose stage waits for the clouds (afterok).
    let script = std::fs::read_to_string(farmed.join("seq.stage2.sbatch")).unwrap();
    assert!(script.contains("#SBATCH --array=2-4"), "{script}");
    for s in ["lib.toml", "seq.toml"] {
        ok(Command::new(env!("CARGO_BIN_EXE_cumulus"))
            .current_dir(&local)
            .args(["run", s])
            .output()
            .unwrap());
    }
    slurm.wait_idle(Duration::from_secs(600));
    for s in [&lib, &seq] {
        ok(cumulus(&slurm, &["farm", "gather", s.to_str().unwrap()]));
    }
    // Real clouds, not empty grids, are compared.
    let report: Value =
        serde_json::from_str(&std::fs::read_to_string(farmed.join("lib_v0000.json")).unwrap()).unwrap();
    assert!(report["simulation"][0]["max_cloud_water"].as_f64().unwrap() > 0.0, "variant 0 grew no cloud");
    let lib_units = units(&slurm, &lib);
    let seq_units = units(&slurm, &seq);
    assert_eq!(lib_units.len(), 4);
    let kinds: Vec<&str> = seq_units.iter().map(|u| u["kind"].as_str().unwrap()).collect();
    assert_eq!(kinds, ["cloud", "cloud", "compose", "frame", "frame"]);
    let compared = assert_same_outputs(&lib_units, &farmed, &local.canonicalize().unwrap())
        + assert_same_outputs(&seq_units, &farmed, &local.canonicalize().unwrap());
    assert!(compared >= 4 * 3 + 2 * 4 + 1 + 2 * 3, "compared {compared} files");
    // The manifest lists every file with its unit's seed and parameters.
    let manifest: Value =
        serde_json::from_str(&std::fs::read_to_string(farmed.join("lib.manifest.json")).unwrap()).unwrap();
    let files = manifest["files"].as_array().unwrap();
    assert_eq!(files.len(), 4 * 3);
    assert!(files
        .iter()
        .all(|f| f["fnv1a64"].as_str().unwrap().len() == 16 && f["bytes"].as_u64().unwrap() > 0));
    assert_eq!(files[3]["seed"], 41);
    assert!(files[3]["parameters"]["sources.heat"].as_f64().is_some());
    assert!(farmed.join("lib_contact.png").exists() && farmed.join("lib.report.json").exists());

    // A damaged output names its unit; so does an index out of range.
    let damaged = farmed.join("lib_v0001.vdb");
    let bytes = std::fs::read(&damaged).unwrap();
    std::fs::write(&damaged, &bytes[..bytes.len() / 2]).unwrap();
    let o = cumulus(&slurm, &["farm", "gather", lib.to_str().unwrap()]);
    assert_clean_failure(&o, &["1 of 4 units are incomplete", "unit 1 (variant 1)"]);
    assert!(
        String::from_utf8_lossy(&o.stdout).contains("lib_v0001.vdb: not readable"),
        "{}",
        String::from_utf8_lossy(&o.stdout)
    );
    assert_clean_failure(
        &cumulus(&slurm, &["run", lib.to_str().unwrap(), "--unit", "4"]),
        &["unit 4 is out of range", "4 units"],
    );
    // A scene changed after submission is refused.
    std::fs::write(&lib, library() + "\n# changed\n").unwrap();
    assert_clean_failure(
        &cumulus(&slurm, &["farm", "gather", lib.to_str().unwrap()]),
        &["the scene changed since it was submitted"],
    );

    // A unit whose job is cancelled is named by gather and runs again.
    let lib = cancel.canonicalize().unwrap().join("lib.toml");
    let cpus = slurm.cpus.to_string();
    let out =
        ok(cumulus(&slurm, &["farm", "slurm", "--submit", "--json", "--cpus", &cpus, lib.to_str().unwrap()]));
    let job = serde_json::from_str::<Value>(&out).unwrap()["jobs"][0].as_str().unwrap().to_string();
    // Every CPU to a unit: one runs at a time and unit 3 is still pending.
    let o = slurm.command("scancel").arg(format!("{job}_3")).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    slurm.wait_idle(Duration::from_secs(600));
    assert_clean_failure(
        &cumulus(&slurm, &["farm", "gather", lib.to_str().unwrap()]),
        &["1 of 4 units", "unit 3 (variant 3)"],
    );
    ok(cumulus(&slurm, &["farm", "gather", "--resubmit", lib.to_str().unwrap()]));
    slurm.wait_idle(Duration::from_secs(600));
    ok(cumulus(&slurm, &["farm", "gather", lib.to_str().unwrap()]));
    assert_same_vdb(&cancel.join("lib_v0003.vdb"), &farmed.join("lib_v0003.vdb"));
}
