//! `.npy` files checked against real NumPy (Debian's python3-numpy): NumPy
//! loads what cumulus writes, and cumulus reads what NumPy saves in C and
//! Fortran order, as f4 and f8, in format versions 1.0 to 3.0.

use crate::common;

use std::path::Path;

use common::python;
use cumulus::export::npy::{read_npy, write_npy};
use cumulus::grid::{Grid, GridData};

/// The value of component `c` of voxel (i, j, k) in every test array
/// (exact in f32 for the sizes used here).
fn value(i: usize, j: usize, k: usize, c: usize) -> f32 {
    (i + 10 * j + 100 * k + 1000 * c) as f32
}

fn scalar(dims: [usize; 3]) -> GridData {
    let mut g = Grid::new(dims, 0.5, [1.0, 2.0, 3.0]).unwrap();
    for n in 0..g.len() {
        let [i, j, k] = g.coords(n);
        g.data_mut()[n] = value(i, j, k, 0);
    }
    GridData::Scalar(g)
}

fn vector(dims: [usize; 3]) -> GridData {
    let mut g = Grid::new(dims, 0.5, [1.0, 2.0, 3.0]).unwrap();
    for n in 0..g.len() {
        let [i, j, k] = g.coords(n);
        g.data_mut()[n] = [0, 1, 2].map(|c| value(i, j, k, c));
    }
    GridData::Vector(g)
}

fn arg(path: &Path) -> &str {
    path.to_str().unwrap()
}

/// Loads argv[1] with NumPy, checks dtype, shape (argv[2]) and every value
/// against `value`, and prints the values at a few indices.
const CHECK: &str = r#"
import sys
import numpy as np
a = np.load(sys.argv[1])
shape = tuple(int(s) for s in sys.argv[2].split(","))
assert a.dtype == np.dtype("<f4"), a.dtype
assert a.shape == shape, (a.shape, shape)
i, j, k = np.indices(shape[:3])
expect = i + 10 * j + 100 * k
if a.ndim == 4:
    expect = np.stack([expect + 1000 * c for c in range(3)], axis=-1)
bad = np.argwhere(a != expect)
assert len(bad) == 0, f"{len(bad)} wrong values, first at {tuple(bad[0])}: {a[tuple(bad[0])]}"
print(a[1, 2, 0].tolist(), a[shape[0] - 1, 0, shape[2] - 1].tolist())
"#;

#[test]
fn numpy_loads_scalar_grids_as_arr_ijk() {
    let dir = tempfile::tempdir().unwrap();
    // The large one spans several transposition slabs.
    for dims in [[7, 5, 3], [300, 64, 64]] {
        let path = dir.path().join("s.npy");
        write_npy(&path, &scalar(dims)).unwrap();
        let out = python(CHECK, &[arg(&path), &format!("{},{},{}", dims[0], dims[1], dims[2])]);
        let last = value(dims[0] - 1, 0, dims[2] - 1, 0);
        assert_eq!(out.trim(), format!("{:?} {:?}", value(1, 2, 0, 0), last));
    }
}

#[test]
fn numpy_loads_vector_grids_as_arr_ijkc() {
    let dir = tempfile::tempdir().unwrap();
    for dims in [[4, 3, 2], [300, 64, 64]] {
        let path = dir.path().join("v.npy");
        write_npy(&path, &vector(dims)).unwrap();
        let out = python(CHECK, &[arg(&path), &format!("{},{},{},3", dims[0], dims[1], dims[2])]);
        let v = |i, j, k| format!("{:?}", [0, 1, 2].map(|c| value(i, j, k, c)));
        assert_eq!(out.trim(), format!("{} {}", v(1, 2, 0), v(dims[0] - 1, 0, dims[2] - 1)));
    }
}

/// Saves in argv[1] the test arrays of shape (9, 4, 5) and (6, 3, 2, 3) in
/// every combination of order, dtype and format version.
const SAVE: &str = r#"
import os, sys
import numpy as np
def array(shape):
    i, j, k = np.indices(shape[:3])
    a = i + 10 * j + 100 * k
    return np.stack([a + 1000 * c for c in range(3)], axis=-1) if len(shape) == 4 else a
for kind, shape in [("scalar", (9, 4, 5)), ("vector", (6, 3, 2, 3))]:
    for order in "CF":
        for dtype in ["<f4", "<f8"]:
            for version in [(1, 0), (2, 0), (3, 0)]:
                a = np.asarray(array(shape), dtype=dtype, order=order)
                name = f"{kind}_{order}_{dtype[1:]}_v{version[0]}.npy"
                with open(os.path.join(sys.argv[1], name), "wb") as f:
                    np.lib.format.write_array(f, a, version=version)
np.save(os.path.join(sys.argv[1], "big_endian.npy"), array((2, 2, 2)).astype(">f4"))
np.save(os.path.join(sys.argv[1], "int.npy"), array((2, 2, 2)).astype("<i4"))
np.save(os.path.join(sys.argv[1], "flat.npy"), np.zeros((4, 6), dtype="<f4"))
np.save(os.path.join(sys.argv[1], "rgba.npy"), np.zeros((2, 2, 2, 4), dtype="<f4"))
"#;

#[test]
fn reads_arrays_saved_by_numpy_in_every_order_dtype_and_version() {
    let dir = tempfile::tempdir().unwrap();
    python(SAVE, &[arg(dir.path())]);
    let mut read = 0;
    for kind in ["scalar", "vector"] {
        for order in ["C", "F"] {
            for dtype in ["f4", "f8"] {
                for version in 1..=3 {
                    let path = dir.path().join(format!("{kind}_{order}_{dtype}_v{version}.npy"));
                    let header = std::fs::read(&path).unwrap();
                    let header = String::from_utf8_lossy(&header[..128]);
                    assert!(
                        header.contains(&format!(
                            "'fortran_order': {}",
                            if order == "F" { "True" } else { "False" }
                        )),
                        "{header}"
                    );
                    let grid = read_npy(&path, 0.5, [1.0, 2.0, 3.0]).unwrap();
                    let expected = if kind == "scalar" { scalar([9, 4, 5]) } else { vector([6, 3, 2]) };
                    assert_eq!(grid, expected, "{}", path.display());
                    read += 1;
                }
            }
        }
    }
    assert_eq!(read, 24);

    for (name, expect) in [
        ("big_endian.npy", "big-endian"),
        ("int.npy", "dtype '<i4' is not supported"),
        ("flat.npy", "shape (4, 6) is not a grid"),
        ("rgba.npy", "shape (2, 2, 2, 4) is not a grid"),
    ] {
        let err = format!("{:#}", read_npy(&dir.path().join(name), 1.0, [0.0; 3]).unwrap_err());
        assert!(err.contains(name) && err.contains(expect), "{name}: {err}");
    }
}
