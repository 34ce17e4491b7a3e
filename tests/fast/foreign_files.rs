//! Files written by other programs: a smoke simulation baked by real Blender
//! Mantaflow (headless, made by the test itself).

use crate::common;

use std::path::PathBuf;
use std::process::Command;

use common::*;
use cumulus::grid::GridClass;
use cumulus::vdb::{self, Region};

/// Bakes a 32³ Mantaflow smoke + fire simulation and returns its last frame.
fn bake_mantaflow(dir: &std::path::Path) -> PathBuf {
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/blender/bake_mantaflow.py");
    let o = Command::new("blender")
        .args(["-b", "--factory-startup", "--python-exit-code", "1", "--python", script, "--"])
        .arg(dir)
        .output()
        .expect("blender must be installed (apt-get install blender)");
    let out = stdout(&o);
    assert!(o.status.success(), "Mantaflow bake failed:\n{out}\n{}", stderr(&o));
    let line = out.lines().find_map(|l| l.strip_prefix("BAKED ")).expect("the script names the baked file");
    PathBuf::from(line.trim())
}

#[test]
fn reads_a_mantaflow_bake() {
    let dir = tempfile::tempdir().unwrap();
    let path = bake_mantaflow(dir.path());
    let info = vdb::inspect(&path, true).unwrap();
    let mut names: Vec<&str> = info.grids.iter().map(|g| g.name.as_str()).collect();
    names.sort();
    assert_eq!(names, ["density", "flame", "shadow", "temperature", "velocity"]);
    for g in &info.grids {
        assert!(g.half_float, "Mantaflow saves {} as half floats", g.name);
        assert_eq!(g.voxel_size, [0.125; 3], "{}: a 4-unit domain at resolution 32", g.name);
        let stats = g.stats.expect("float and vec3 grids have statistics");
        assert_eq!(stats.nonfinite, 0);
        if g.name == "velocity" {
            assert_eq!(g.value_type, "vec3s");
            assert_eq!(g.class, GridClass::Staggered);
        } else {
            assert_eq!(g.value_type, "float");
            assert_eq!(g.class, GridClass::FogVolume);
        }
    }
    let density = info.grids.iter().find(|g| g.name == "density").unwrap();
    assert!(density.active_voxels > 100, "smoke was emitted: {}", density.active_voxels);
    let s = density.stats.unwrap();
    assert!(s.min >= 0.0 && s.max <= 1.5 && s.mean > 0.0, "{s:?}");

    // The dense copy agrees with the sparse statistics.
    let d = vdb::read_scalar(&path, "density", Region::Active).unwrap();
    let active: Vec<f32> = d.data().iter().copied().filter(|v| *v != 0.0).collect();
    assert_eq!(active.len() as u64, density.active_voxels);
    let max = active.iter().cloned().fold(0.0f32, f32::max);
    assert_eq!(max as f64, s.max);
    let v = vdb::read_vector(&path, "velocity", Region::Active).unwrap();
    assert!(v.data().iter().any(|c| c[2] > 0.0), "smoke rises");

    // The command line reports the same, and converts the file.
    let o = cumulus(&["info", "--json", path.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let j: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(j[0]["grids"].as_array().unwrap().len(), 5);
    let out = dir.path().join("smoke.vdb");
    let o =
        cumulus(&["convert", path.to_str().unwrap(), out.to_str().unwrap(), "--drop", "shadow", "--full"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let converted = vdb::inspect(&out, true).unwrap();
    assert_eq!(converted.grids.len(), 4);
    let cd = converted.grids.iter().find(|g| g.name == "density").unwrap();
    assert!(!cd.half_float);
    assert_eq!(cd.active_voxels, density.active_voxels);
    assert_eq!(cd.stats.unwrap().max, s.max, "half values widen to float exactly");
}

/// Files written by OpenVDB's own `vdb_tool` (libopenvdb-tools): a ZIP fog
/// volume, the same grid written to a stream (`io::Stream`: descriptors
/// without grid offsets, which cumulus reads grid after grid and checks
/// against the file's end), a half-float level set and a LOD pyramid.
#[test]
fn reads_vdb_tool_files_written_to_a_file_and_to_a_stream() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n).to_str().unwrap().to_string();
    let tool = |args: &[&str]| {
        let o = Command::new("vdb_tool")
            .arg("-quiet")
            .args(args)
            .output()
            .expect("vdb_tool (libopenvdb-tools) runs");
        assert!(o.status.success(), "vdb_tool {args:?}: {}", stderr(&o));
        o.stdout
    };
    let sphere = ["-sphere", "r=1.0", "d=32", "-ls2fog"];
    tool(&[&sphere[..], &["-write", "codec=zip", &p("zip.vdb")]].concat());
    std::fs::write(dir.path().join("stream.vdb"), tool(&[&sphere[..], &["-write", "stdout.vdb"]].concat()))
        .unwrap();
    tool(&["-sphere", "r=1.0", "d=32", "-write", "bits=16", &p("half-ls.vdb")]);
    tool(&[&sphere[..], &["-multires", "l=3", "-write", &p("lod.vdb")]].concat());

    let zip = vdb::read_scalar(&dir.path().join("zip.vdb"), "ls2fog_sphere", Region::Active).unwrap();
    let streamed = vdb::read_scalar(&dir.path().join("stream.vdb"), "ls2fog_sphere", Region::Active).unwrap();
    assert_eq!(zip, streamed, "the streamed file holds the same voxels");
    assert!(zip.data().contains(&1.0) && zip.data().contains(&0.0), "a fog sphere");

    let ls = vdb::inspect(&dir.path().join("half-ls.vdb"), true).unwrap();
    assert!(ls.grids[0].half_float && ls.grids[0].class == GridClass::LevelSet, "{:?}", ls.grids[0]);
    let lod = vdb::inspect(&dir.path().join("lod.vdb"), true).unwrap();
    assert_eq!(lod.grids.len(), 3, "three levels");
    for g in &lod.grids {
        vdb::read_scalar(&dir.path().join("lod.vdb"), &g.name, Region::Active).unwrap();
    }
    // A stream cut anywhere is refused, never read as a smaller cloud.
    let bytes = std::fs::read(dir.path().join("stream.vdb")).unwrap();
    for i in 1..16 {
        let cut = dir.path().join("cut.vdb");
        std::fs::write(&cut, &bytes[..bytes.len() * i / 16]).unwrap();
        let e = vdb::read_scalar(&cut, "ls2fog_sphere", Region::Active).expect_err("a cut stream is refused");
        assert!(format!("{e:#}").contains("cut.vdb"), "{e:#}");
    }
}
