//! Round trips through real OpenVDB, checked by cumulus itself and by
//! independent readers (python3-openvdb, vdb_print).

use crate::common;

use common::*;
use cumulus::grid::{GridClass, Meta, Metadata, NamedGrid, ScalarGrid, VectorGrid};
use cumulus::vdb::{self, Region, WriteOptions};

/// A field with every kind of float: signs, tiny and large magnitudes, exact zeros.
fn scalar_field(dims: [usize; 3], h: f64, origin: [f64; 3]) -> ScalarGrid {
    let mut g = ScalarGrid::new(dims, h, origin).unwrap();
    for n in 0..g.len() {
        let [i, j, k] = g.coords(n);
        let v = if (i + j + k) % 5 == 0 {
            0.0
        } else {
            ((i as f32 * 0.37).sin() + j as f32 * 1e-3) * 10f32.powi(k as i32 % 7 - 3)
        };
        g.data_mut()[n] = v;
    }
    g
}

fn vector_field(dims: [usize; 3], h: f64, origin: [f64; 3]) -> VectorGrid {
    let mut g = VectorGrid::new(dims, h, origin).unwrap();
    for n in 0..g.len() {
        let [i, j, k] = g.coords(n);
        g.data_mut()[n] = [i as f32 * 0.5, -(j as f32) / 3.0, (k as f32).sqrt() + 0.1];
    }
    g
}

fn metadata() -> Metadata {
    let mut m = Metadata::new();
    m.insert("albedo".into(), Meta::Float(0.875));
    m.insert("steps".into(), Meta::Int(400));
    m.insert("big".into(), Meta::Int(1 << 40));
    m.insert("sun_direction".into(), Meta::Vec3([0.25, -0.5, 0.75]));
    m.insert("sh_basis".into(), Meta::String("real orthonormal, no Condon-Shortley phase".into()));
    m.insert("converged".into(), Meta::Bool(true));
    m
}

fn write_test_file(dir: &std::path::Path, half: bool) -> (std::path::PathBuf, ScalarGrid, VectorGrid) {
    let path = dir.join(if half { "half.vdb" } else { "full.vdb" });
    let density = scalar_field([13, 7, 9], 0.25, [-1.5, 2.0, 0.125]);
    let velocity = vector_field([5, 6, 7], 0.25, [-1.5, 2.0, 0.125]);
    let mut d = NamedGrid::fog("density", density.clone());
    d.metadata.insert("units".into(), Meta::String("1/m".into()));
    let v = NamedGrid::vector("velocity", velocity.clone());
    vdb::write(&path, &[d, v], &metadata(), &WriteOptions { half, ..Default::default() }).unwrap();
    (path, density, velocity)
}

#[test]
fn full_floats_round_trip_bit_for_bit_with_transform_and_metadata() {
    let dir = tempfile::tempdir().unwrap();
    let (path, density, velocity) = write_test_file(dir.path(), false);
    // A box larger than the grid: the written grid must sit exactly at index 0..n.
    let d = vdb::read_scalar(&path, "density", Region::Bounds([0, 0, 0], [12, 6, 8])).unwrap();
    assert_eq!(d.dims(), density.dims());
    assert_eq!(d.origin(), density.origin());
    assert_eq!(d.voxel_size(), density.voxel_size());
    for (a, b) in d.data().iter().zip(density.data()) {
        assert_eq!(a.to_bits(), b.to_bits(), "{a} != {b}");
    }
    let v = vdb::read_vector(&path, "velocity", Region::Bounds([0, 0, 0], [4, 5, 6])).unwrap();
    assert_eq!(v.data(), velocity.data());

    let info = vdb::inspect(&path, true).unwrap();
    assert_eq!(info.metadata, metadata());
    let g = &info.grids.iter().find(|g| g.name == "density").unwrap();
    assert_eq!(g.class, GridClass::FogVolume);
    assert!(!g.half_float);
    assert_eq!(g.metadata.get("units"), Some(&Meta::String("1/m".into())));
    assert_eq!(g.voxel_size, [0.25; 3]);
    assert_eq!(g.translation(), [-1.5, 2.0, 0.125]);
    let nonzero = density.data().iter().filter(|v| **v != 0.0).count() as u64;
    assert_eq!(g.active_voxels, nonzero, "exact zeros are inactive background");
    let s = g.stats.unwrap();
    let max = density.data().iter().cloned().fold(f32::MIN, f32::max) as f64;
    assert_eq!(s.max, max);
}

#[test]
fn active_region_read_crops_to_active_voxels_and_keeps_world_positions() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("blob.vdb");
    let mut g = ScalarGrid::new([10, 10, 10], 2.0, [100.0, 0.0, -50.0]).unwrap();
    g.set(3, 4, 5, 1.0);
    g.set(6, 4, 7, 2.0);
    vdb::write(&path, &[NamedGrid::fog("density", g)], &Metadata::new(), &WriteOptions::default()).unwrap();
    let d = vdb::read_scalar(&path, "density", Region::Active).unwrap();
    assert_eq!(d.dims(), [4, 1, 3]);
    assert_eq!(d.origin(), [106.0, 8.0, -40.0]);
    assert_eq!(d.get(0, 0, 0), 1.0);
    assert_eq!(d.get(3, 0, 2), 2.0);
}

#[test]
fn half_floats_round_trip_within_half_rounding() {
    let dir = tempfile::tempdir().unwrap();
    let (path, density, velocity) = write_test_file(dir.path(), true);
    let d = vdb::read_scalar(&path, "density", Region::Bounds([0, 0, 0], [12, 6, 8])).unwrap();
    for (a, b) in d.data().iter().zip(density.data()) {
        // Half has an 11-bit significand; values under 2^-14 lose precision as subnormals.
        let tol = (b.abs() * 2f32.powi(-11)).max(2f32.powi(-24));
        assert!((a - b).abs() <= tol, "{a} vs {b}");
    }
    let v = vdb::read_vector(&path, "velocity", Region::Bounds([0, 0, 0], [4, 5, 6])).unwrap();
    for (a, b) in v.flat().iter().zip(velocity.flat()) {
        assert!((a - b).abs() <= b.abs() * 2f32.powi(-11) + 1e-7, "{a} vs {b}");
    }
    assert!(vdb::inspect(&path, false).unwrap().grids.iter().all(|g| g.half_float));
}

#[test]
fn pruning_tolerance_drops_small_values() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("pruned.vdb");
    let g = scalar_field([16, 16, 16], 1.0, [0.0; 3]);
    let tol = 0.05;
    let expected = g.data().iter().filter(|v| v.abs() > tol).count() as u64;
    let options = WriteOptions { tolerance: tol, ..Default::default() };
    vdb::write(&path, &[NamedGrid::fog("density", g.clone())], &Metadata::new(), &options).unwrap();
    let info = vdb::inspect(&path, false).unwrap();
    assert_eq!(info.grids[0].active_voxels, expected);
    let back = vdb::read_scalar(&path, "density", Region::Bounds([0; 3], [15; 3])).unwrap();
    for (a, b) in back.data().iter().zip(g.data()) {
        assert_eq!(*a, if b.abs() > tol { *b } else { 0.0 });
    }
}

#[test]
fn python_openvdb_reads_the_same_values_transform_and_metadata() {
    let dir = tempfile::tempdir().unwrap();
    let (path, density, velocity) = write_test_file(dir.path(), false);
    let script = r#"
import sys, json, pyopenvdb as vdb
grids, meta = vdb.readAll(sys.argv[1])
out = {"meta": {k: (list(v) if isinstance(v, tuple) else v) for k, v in meta.items()}, "grids": {}}
for g in grids:
    acc = g.getConstAccessor()
    vals = {}
    for ijk in [(0,0,0), (1,2,3), (4,5,6), (12,6,8), (3,0,1)]:
        v, active = acc.probeValue(ijk)
        vals["%d,%d,%d" % ijk] = list(v) if isinstance(v, tuple) else v
    out["grids"][g.name] = {"type": g.valueTypeName, "class": str(g.gridClass), "values": vals,
        "voxel": list(g.transform.voxelSize()), "origin": list(g.transform.indexToWorld((0,0,0))),
        "active": g.activeVoxelCount()}
print(json.dumps(out))
"#;
    let out: serde_json::Value = serde_json::from_str(&python(script, &[path.to_str().unwrap()])).unwrap();
    assert_eq!(out["meta"]["albedo"], 0.875);
    assert_eq!(out["meta"]["steps"], 400);
    assert_eq!(out["meta"]["sh_basis"], "real orthonormal, no Condon-Shortley phase");
    assert_eq!(out["meta"]["sun_direction"], serde_json::json!([0.25, -0.5, 0.75]));
    let d = &out["grids"]["density"];
    assert_eq!(d["type"], "float");
    assert_eq!(d["class"], "fog volume");
    assert_eq!(d["voxel"], serde_json::json!([0.25, 0.25, 0.25]));
    assert_eq!(d["origin"], serde_json::json!([-1.5, 2.0, 0.125]));
    for (key, [i, j, k]) in [("1,2,3", [1, 2, 3]), ("12,6,8", [12, 6, 8]), ("3,0,1", [3, 0, 1])] {
        // Python floats are doubles: the f32 converts exactly.
        assert_eq!(d["values"][key].as_f64().unwrap(), density.get(i, j, k) as f64, "density at {key}");
    }
    let v = &out["grids"]["velocity"];
    assert_eq!(v["type"], "vec3s");
    let want = velocity.get(4, 5, 6).map(|c| c as f64);
    let got: Vec<f64> =
        v["values"]["4,5,6"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
    assert_eq!(got, want.to_vec());
}

#[test]
fn vdb_print_sees_the_grids() {
    let dir = tempfile::tempdir().unwrap();
    let (path, density, _) = write_test_file(dir.path(), false);
    let text = run_tool("vdb_print", &["-l", path.to_str().unwrap()]);
    assert!(text.contains("density"), "{text}");
    assert!(text.contains("velocity"), "{text}");
    assert!(text.contains("fog volume"), "{text}");
    let active = density.data().iter().filter(|v| **v != 0.0).count();
    assert!(text.contains(&format!("{active} active voxel")) || text.contains(&active.to_string()), "{text}");
}

#[test]
fn reads_a_file_written_by_python_openvdb() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("py.vdb");
    let script = r#"
import sys, numpy as np, pyopenvdb as vdb
a = np.zeros((6, 5, 4), dtype=np.float32)
for i in range(6):
    for j in range(5):
        for k in range(4):
            a[i, j, k] = i + 10 * j + 100 * k
g = vdb.FloatGrid()
g.copyFromArray(a, ijk=(2, 3, 4))
g.name = "density"
g.gridClass = vdb.GridClass.FOG_VOLUME
g.transform = vdb.createLinearTransform(voxelSize=0.5)
v = vdb.Vec3SGrid()
v.name = "velocity"
v.getAccessor().setValueOn((1, 1, 1), (1.0, 2.0, 3.0))
vdb.write(sys.argv[1], grids=[g, v], metadata={"author": "python3-openvdb", "count": 3})
"#;
    python(script, &[path.to_str().unwrap()]);
    let info = vdb::inspect(&path, true).unwrap();
    assert_eq!(info.metadata.get("author"), Some(&Meta::String("python3-openvdb".into())));
    assert_eq!(info.metadata.get("count"), Some(&Meta::Int(3)));
    let d = info.grids.iter().find(|g| g.name == "density").unwrap();
    // Voxel (2,3,4) holds 0 and is inactive; everything else is active.
    assert_eq!(d.active_voxels, 6 * 5 * 4 - 1);
    assert_eq!(d.bbox, Some(([2, 3, 4], [7, 7, 7])));
    assert_eq!(d.stats.unwrap().max, 5.0 + 40.0 + 300.0);
    let dense = vdb::read_scalar(&path, "density", Region::Bounds([2, 3, 4], [7, 7, 7])).unwrap();
    assert_eq!(dense.get(5, 4, 3), 5.0 + 40.0 + 300.0);
    assert_eq!(dense.origin(), [1.0, 1.5, 2.0]);
    let v = vdb::read_vector(&path, "velocity", Region::Active).unwrap();
    assert_eq!(v.data(), &[[1.0, 2.0, 3.0]]);

    let o = cumulus(&["info", "--json", path.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let j: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(j[0]["grids"].as_array().unwrap().len(), 2);
}

#[test]
fn failed_write_leaves_no_file_and_keeps_the_old_one() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("keep.vdb");
    std::fs::write(&path, b"previous contents").unwrap();
    let grid = NamedGrid::fog("density", scalar_field([4, 4, 4], 1.0, [0.0; 3]));
    // Writing into a folder that does not exist fails before anything is written.
    let missing = dir.path().join("no/such/folder/out.vdb");
    let e = vdb::write(&missing, std::slice::from_ref(&grid), &Metadata::new(), &WriteOptions::default())
        .unwrap_err();
    assert!(format!("{e:#}").contains("does not exist"), "{e:#}");
    // Make the rename fail: the target is a non-empty folder.
    let blocked = dir.path().join("blocked.vdb");
    std::fs::create_dir(&blocked).unwrap();
    std::fs::write(blocked.join("x"), b"").unwrap();
    let e = vdb::write(&blocked, &[grid], &Metadata::new(), &WriteOptions::default()).unwrap_err();
    assert!(format!("{e:#}").contains("blocked.vdb"), "{e:#}");
    assert_eq!(files_in(dir.path()), vec!["blocked.vdb", "keep.vdb"], "no temporary file left behind");
    assert_eq!(std::fs::read(&path).unwrap(), b"previous contents");
}

#[test]
fn wrong_grid_name_and_type_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let (path, _, _) = write_test_file(dir.path(), false);
    let e = format!("{:#}", vdb::read_scalar(&path, "densty", Region::Active).unwrap_err());
    assert!(e.contains("densty") && e.contains("density, velocity") && e.contains("full.vdb"), "{e}");
    let e = format!("{:#}", vdb::read_scalar(&path, "velocity", Region::Active).unwrap_err());
    assert!(e.contains("vec3s") && e.contains("not scalars") && e.contains("full.vdb"), "{e}");
    let e = format!("{:#}", vdb::read_vector(&path, "density", Region::Active).unwrap_err());
    assert!(e.contains("not 3-vectors"), "{e}");
}
