//! `cumulus convert` end to end, through the real binary and real OpenVDB.

use crate::common;

use std::path::{Path, PathBuf};

use common::*;
use cumulus::grid::{Meta, Metadata, NamedGrid, ScalarGrid, VectorGrid};
use cumulus::vdb::{self, Region, WriteOptions};

/// density (linear in world position, positive), heat, velocity; origin off zero.
fn source(dir: &Path) -> (PathBuf, ScalarGrid) {
    let path = dir.join("src.vdb");
    let mut d = ScalarGrid::new([12, 10, 8], 0.5, [1.0, -2.0, 3.0]).unwrap();
    for n in 0..d.len() {
        let [x, y, z] = d.coords(n).map(|c| c as f32);
        d.data_mut()[n] = 1.0 + 0.5 * x + 0.25 * y + 2.0 * z;
    }
    let mut heat = d.clone();
    heat.data_mut().iter_mut().for_each(|v| *v = (*v * 0.1).sin().abs() * 0.01);
    let mut v = VectorGrid::new([4, 4, 4], 0.5, [1.0, -2.0, 3.0]).unwrap();
    v.data_mut().iter_mut().enumerate().for_each(|(n, c)| *c = [n as f32, 1.0, -2.0]);
    let mut m = Metadata::new();
    m.insert("scene".into(), Meta::String("test".into()));
    let grids = [
        NamedGrid::fog("density", d.clone()),
        NamedGrid::fog("heat", heat),
        NamedGrid::vector("velocity", v),
    ];
    vdb::write(&path, &grids, &m, &WriteOptions::default()).unwrap();
    (path, d)
}

/// `source`'s field is linear in position, so trilinear resampling
/// reproduces it: voxel (i, j, k) of `r` sits at source voxel `step`·(i, j, k).
fn assert_linear_source(r: &ScalarGrid, step: f32) {
    for n in 0..r.len() {
        let [i, j, k] = r.coords(n).map(|c| c as f32 * step);
        let want = 1.0 + 0.5 * i + 0.25 * j + 2.0 * k;
        assert!((r.data()[n] - want).abs() < 1e-4, "{} vs {want}", r.data()[n]);
    }
}

fn ok(args: &[&str]) -> String {
    let o = cumulus(args);
    assert!(o.status.success(), "cumulus {args:?} failed:\n{}", stderr(&o));
    stdout(&o)
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn select_rename_and_drop_grids() {
    let dir = tempfile::tempdir().unwrap();
    let (src, density) = source(dir.path());
    let out = dir.path().join("sel.vdb");
    ok(&["convert", s(&src), s(&out), "--drop", "heat", "--rename", "density=smoke"]);
    let info = vdb::inspect(&out, false).unwrap();
    let names: Vec<&str> = info.grids.iter().map(|g| g.name.as_str()).collect();
    assert_eq!(names, ["smoke", "velocity"]);
    assert_eq!(info.metadata.get("scene"), Some(&Meta::String("test".into())), "file metadata carried over");
    let smoke = vdb::read_scalar(&out, "smoke", Region::Active).unwrap();
    assert_eq!(smoke, density, "values, voxel size and origin unchanged");
    let text = run_tool("vdb_print", &[s(&out)]);
    assert!(text.contains("smoke") && !text.contains("heat"), "{text}");

    let only = dir.path().join("only.vdb");
    ok(&["convert", s(&src), s(&only), "--grid", "velocity"]);
    assert_eq!(vdb::inspect(&only, false).unwrap().grids.len(), 1);
}

#[test]
fn half_floats_and_compression() {
    let dir = tempfile::tempdir().unwrap();
    let (src, density) = source(dir.path());
    let mut sizes = Vec::new();
    for (name, args) in [
        ("none.vdb", vec!["--compression", "none"]),
        ("zip.vdb", vec!["--compression", "zip"]),
        ("blosc.vdb", vec![]),
        ("half.vdb", vec!["--half"]),
    ] {
        let out = dir.path().join(name);
        let mut a = vec!["convert", s(&src), s(&out)];
        a.extend(args);
        ok(&a);
        let info = vdb::inspect(&out, false).unwrap();
        let compression = |grid: &str| match info
            .grids
            .iter()
            .find(|g| g.name == grid)
            .unwrap()
            .metadata
            .get("file_compression")
        {
            Some(Meta::String(c)) => c.clone(),
            other => panic!("no file_compression metadata: {other:?}"),
        };
        sizes.push(std::fs::metadata(&out).unwrap().len());
        match name {
            "none.vdb" => assert_eq!(compression("density"), "none"),
            "zip.vdb" => {
                assert!(compression("velocity").contains("zip"), "{}", compression("velocity"));
                // OpenVDB never ZIPs fog volumes (io/Archive.cc), hence Blosc as the default.
                assert!(!compression("density").contains("zip"), "{}", compression("density"));
            }
            _ => assert!(compression("density").contains("blosc"), "{}", compression("density")),
        }
        assert_eq!(info.grids[0].half_float, name == "half.vdb");
        let back = vdb::read_scalar(&out, "density", Region::Active).unwrap();
        if name == "half.vdb" {
            for (a, b) in back.data().iter().zip(density.data()) {
                assert!((a - b).abs() <= b.abs() * 2f32.powi(-11), "{a} vs {b}");
            }
        } else {
            assert_eq!(back, density);
        }
    }
    assert!(sizes[0] > sizes[2], "Blosc shrinks the file: {sizes:?}");
    assert!(sizes[3] < sizes[2], "half floats shrink it further: {sizes:?}");
    // --full turns half floats back off.
    let full = dir.path().join("full.vdb");
    ok(&["convert", s(&dir.path().join("half.vdb")), s(&full), "--full"]);
    assert!(!vdb::inspect(&full, false).unwrap().grids[0].half_float);
}

#[test]
fn pruning_makes_small_values_inactive() {
    let dir = tempfile::tempdir().unwrap();
    let (src, _) = source(dir.path());
    let out = dir.path().join("pruned.vdb");
    ok(&["convert", s(&src), s(&out), "--grid", "heat", "--prune", "0.005"]);
    let heat = vdb::read_scalar(&src, "heat", Region::Active).unwrap();
    let expected = heat.data().iter().filter(|v| v.abs() > 0.005).count() as u64;
    assert_eq!(vdb::inspect(&out, false).unwrap().grids[0].active_voxels, expected);
    assert!(expected < heat.len() as u64 && expected > 0);
}

#[test]
fn voxel_size_change_resamples_in_world_space() {
    let dir = tempfile::tempdir().unwrap();
    let (src, density) = source(dir.path());
    let out = dir.path().join("coarse.vdb");
    ok(&["convert", s(&src), s(&out), "--grid", "density", "--voxel-size", "1.5"]);
    let r = vdb::read_scalar(&out, "density", Region::Active).unwrap();
    assert_eq!(r.voxel_size(), 1.5);
    assert_eq!(r.origin(), density.origin());
    assert_eq!(r.dims(), [4, 4, 3]);
    assert_linear_source(&r, 3.0);
}

/// `--resample 0.5` halves the resolution whatever the file's voxel size
/// (the README's example); a factor out of range is refused.
#[test]
fn resample_is_relative_to_each_grids_voxel_size() {
    let dir = tempfile::tempdir().unwrap();
    let (src, density) = source(dir.path());
    let out = dir.path().join("half.vdb");
    ok(&["convert", s(&src), s(&out), "--grid", "density", "--resample", "0.5"]);
    let r = vdb::read_scalar(&out, "density", Region::Active).unwrap();
    assert_eq!(r.voxel_size(), 2.0 * density.voxel_size());
    assert_eq!(r.dims(), [6, 5, 4]);
    assert_linear_source(&r, 2.0);
    for bad in ["0", "100", "nan"] {
        let o = cumulus(&["convert", s(&src), s(&dir.path().join("bad.vdb")), "--resample", bad]);
        assert!(!o.status.success() && stderr(&o).contains("--resample"), "{bad}: {}", stderr(&o));
        assert!(!dir.path().join("bad.vdb").exists());
    }
}

#[test]
fn raw_round_trip_with_json_and_toml_sidecars() {
    let dir = tempfile::tempdir().unwrap();
    let (src, density) = source(dir.path());
    for sidecar in ["json", "toml"] {
        let raw = dir.path().join(format!("d-{sidecar}.raw"));
        ok(&["convert", s(&src), s(&raw), "--grid", "density", "--sidecar", sidecar]);
        assert!(PathBuf::from(format!("{}.{sidecar}", raw.display())).exists());
        let bytes = std::fs::read(&raw).unwrap();
        assert_eq!(bytes.len(), density.len() * 4);
        let first = f32::from_le_bytes(bytes[4..8].try_into().unwrap());
        assert_eq!(first, density.get(1, 0, 0), "x-fastest little-endian f32");
        let back = dir.path().join(format!("back-{sidecar}.vdb"));
        ok(&["convert", s(&raw), s(&back)]);
        assert_eq!(vdb::read_scalar(&back, "density", Region::Active).unwrap(), density);
    }
    // More than one grid cannot go into one raw file.
    let o = cumulus(&["convert", s(&src), s(&dir.path().join("all.raw"))]);
    assert_clean_failure(&o, &["--grid", "density, heat, velocity"]);
}

#[test]
fn npy_round_trip_scalar_and_vector() {
    let dir = tempfile::tempdir().unwrap();
    let (src, density) = source(dir.path());
    let npy = dir.path().join("d.npy");
    ok(&["convert", s(&src), s(&npy), "--grid", "density"]);
    // NumPy sees arr[i, j, k] = voxel (i, j, k).
    let script =
        "import sys, numpy as np; a = np.load(sys.argv[1]); print(a.shape, a.dtype, float(a[3, 2, 1]))";
    let out = python(script, &[s(&npy)]);
    assert_eq!(out.trim(), format!("(12, 10, 8) float32 {:?}", density.get(3, 2, 1) as f64));
    let back = dir.path().join("back.vdb");
    ok(&["convert", s(&npy), s(&back), "--npy-voxel-size", "0.5"]);
    let b = vdb::read_scalar(&back, "density", Region::Active).unwrap();
    assert_eq!(b.data(), density.data());
    assert_eq!(b.voxel_size(), 0.5);

    let vnpy = dir.path().join("v.npy");
    ok(&["convert", s(&src), s(&vnpy), "--grid", "velocity"]);
    let out = python(
        "import sys, numpy as np; a = np.load(sys.argv[1]); print(a.shape, list(a[1, 0, 0]))",
        &[s(&vnpy)],
    );
    assert_eq!(out.trim(), "(4, 4, 4, 3) [1.0, 1.0, -2.0]");
}

/// `.vdb` → `.npy` → `.vdb` gives the same grids back: name, class, index
/// box, transform and values, for a scalar and a vector grid. The `.npy`
/// carries the values; its sidecar the rest.
#[test]
fn npy_round_trip_is_exact_through_its_sidecar() {
    let dir = tempfile::tempdir().unwrap();
    let (src, _) = source(dir.path());
    let before = vdb::inspect(&src, false).unwrap();
    for name in ["density", "velocity"] {
        let npy = dir.path().join(format!("{name}.npy"));
        let back = dir.path().join(format!("{name}_back.vdb"));
        ok(&["convert", s(&src), s(&npy), "--grid", name]);
        assert!(PathBuf::from(format!("{}.json", npy.display())).exists(), "the sidecar beside {name}.npy");
        ok(&["convert", s(&npy), s(&back)]);
        let after = vdb::inspect(&back, false).unwrap();
        let (a, b) = (before.grids.iter().find(|g| g.name == name).unwrap(), &after.grids[0]);
        assert_eq!(
            (&b.name, b.class, &b.value_type, b.bbox, b.voxel_size, b.index_to_world),
            (&a.name, a.class, &a.value_type, a.bbox, a.voxel_size, a.index_to_world),
            "{name}"
        );
        let (x, y) = (
            vdb::read_grid(&src, name, Region::Active).unwrap(),
            vdb::read_grid(&back, name, Region::Active).unwrap(),
        );
        assert_eq!(x.data, y.data, "{name}'s values");
        assert_eq!(x.index_origin, y.index_origin, "{name}'s index box");
    }
}

/// `.vdb` → `.nvdb` at each of NanoVDB's encodings, checked by NanoVDB's
/// own tools: `nanovdb_validate` passes every grid, `nanovdb_print` names
/// each grid's value type, and `nanovdb_convert` back to `.vdb` gives values
/// (read by pyopenvdb) within the bound each encoding has: exact for float,
/// (max − min)/65535 for Fp16 and (max − min)/255 for Fp8 (half of one
/// quantisation step of a block, whose range is at most the grid's).
#[test]
fn nanovdb_export_is_valid_and_keeps_values() {
    let dir = tempfile::tempdir().unwrap();
    let (src, _) = source(dir.path());
    let nvdb = dir.path().join("out.nvdb");
    ok(&["convert", s(&src), s(&nvdb), "--values", "fp16", "--values", "density=fp8"]);
    let validated = run_tool("nanovdb_validate", &["-v", s(&nvdb)]);
    for name in ["density", "heat", "velocity"] {
        assert!(validated.contains(&format!("\"{name}\": passed")), "{name} not validated:\n{validated}");
    }
    let printed = run_tool("nanovdb_print", &[s(&nvdb)]);
    let type_of = |name: &str| {
        let line = printed.lines().find(|l| l.split_whitespace().nth(1) == Some(name)).unwrap_or_else(|| {
            panic!("nanovdb_print lists no {name}:\n{printed}");
        });
        line.split_whitespace().nth(2).unwrap().to_string()
    };
    assert_eq!(type_of("density"), "Float8");
    assert_eq!(type_of("heat"), "Float16");
    assert_eq!(type_of("velocity"), "Vec3f");
    let back = dir.path().join("back.vdb");
    run_tool("nanovdb_convert", &["-f", s(&nvdb), s(&back)]);
    let report = python(
        r#"
import sys, numpy as np, pyopenvdb as vdb
src, back = sys.argv[1], sys.argv[2]
for name, steps in [("density", 255), ("heat", 65535), ("velocity", 0)]:
    a, b = vdb.read(src, name), vdb.read(back, name)
    lo, hi = a.evalActiveVoxelBoundingBox()
    assert b.evalActiveVoxelBoundingBox() == (lo, hi), name
    assert a.transform.indexToWorld((1, 2, 3)) == b.transform.indexToWorld((1, 2, 3)), name
    shape = tuple(h - l + 1 for l, h in zip(lo, hi)) + ((3,) if name == "velocity" else ())
    x, y = np.zeros(shape, np.float32), np.zeros(shape, np.float32)
    a.copyToArray(x, ijk=lo); b.copyToArray(y, ijk=lo)
    bound = (x.max() - x.min()) / steps if steps else 0.0
    err = float(np.abs(x - y).max())
    assert err <= bound * 1.0001, (name, err, bound)
    print(name, err, bound)
"#,
        &[s(&src), s(&back)],
    );
    assert_eq!(report.lines().count(), 3, "{report}");
    // NanoVDB is written, not read: a .nvdb input is refused with a way out.
    assert_clean_failure(&cumulus(&["convert", s(&nvdb), s(&back)]), &["out.nvdb", "nanovdb_convert"]);
}

/// `--out-up y --out-units cm` writes what a Y-up, centimetre tool expects,
/// checked by pyopenvdb on its own terms: voxel size ×100, every voxel of
/// the file at (x, z, −y)·100 of its cumulus position (an axis-aligned
/// transform, no resampling), densities per cm (÷100), velocities turned
/// and in cm/s. Read back without flags, the file's recorded frame stands
/// it up again.
#[test]
fn y_up_centimetre_export_reads_back_in_pyopenvdb_as_expected() {
    let dir = tempfile::tempdir().unwrap();
    let (src, density) = source(dir.path());
    let out = dir.path().join("houdini_cm.vdb");
    ok(&["convert", s(&src), s(&out), "--out-up", "y", "--out-units", "cm"]);
    let report = python(
        r#"
import sys, numpy as np, pyopenvdb as vdb
grids, meta = vdb.readAll(sys.argv[1])
assert meta["cumulus_up"] == "y" and abs(meta["cumulus_metres_per_unit"] - 0.01) < 1e-12, meta
g = {x.name: x for x in grids}
d, v = g["density"], g["velocity"]
assert d.transform.voxelSize() == (50.0, 50.0, 50.0), d.transform.voxelSize()
n = 0
for item in d.citerOnValues():
    (i, j, k), value = item.min, item.value
    x, y, z = d.transform.indexToWorld((i, j, k))
    # Back in cumulus's frame (metres, Z-up): (x, -z, y) / 100.
    cx, cy, cz = x / 100, -z / 100, y / 100
    # The source's density is linear in its voxel coordinates (origin (1, -2, 3), h 0.5).
    ci, cj, ck = (cx - 1) / 0.5, (cy + 2) / 0.5, (cz - 3) / 0.5
    for c in (ci, cj, ck):
        assert abs(c - round(c)) < 1e-6, (ci, cj, ck)
    want = (1 + 0.5 * ci + 0.25 * cj + 2 * ck) / 100
    assert abs(value - want) < 1e-6 * max(1, want), (value, want)
    n += 1
assert n == 12 * 10 * 8, n
# The source's velocity at cumulus voxel n is (n, 1, -2) m/s: in the file (x, z, -y) cm/s.
for item in v.citerOnValues():
    vx, vy, vz = item.value
    assert abs(vy - -200) < 1e-3 and abs(vz - -100) < 1e-3, item.value
print(n)
"#,
        &[s(&out)],
    );
    assert_eq!(report.trim(), "960");
    let back = dir.path().join("back.vdb");
    ok(&["convert", s(&out), s(&back)]);
    let g = vdb::read_scalar(&back, "density", Region::Active).unwrap();
    assert_eq!(g.dims(), density.dims());
    assert!((g.voxel_size() - 0.5).abs() < 1e-12);
    assert!((0..3).all(|a| (g.origin()[a] - density.origin()[a]).abs() < 1e-9), "{:?}", g.origin());
    for (a, b) in g.data().iter().zip(density.data()) {
        assert!((a - b).abs() <= 1e-6 * b.abs(), "{a} vs {b}");
    }
}
