"""pyopenvdb side of `cargo bench --bench vdb_io` (see benches/vdb_io.rs).

Run by the Rust benchmark as `/usr/bin/python3 benches/vdb_io_pyopenvdb.py
RAW N VOXEL_SIZE OUT_VDB` (Debian's python3 with python3-openvdb and numpy).
RAW holds N^3 little-endian f32 values, x fastest (cumulus's layout).

The process stays up and answers one command per stdin line with one JSON
line on stdout, so interpreter start-up, imports and openvdb.initialize()
are paid once, like the Rust side, and the two sides can be interleaved:

    write           -> {"op": "write", "ms": ...}
    read            -> {"op": "read", "ms": ..., "shape": [...], "bbox_min": [...]}
    verify PATH     -> values of PATH's 'density' (untimed) compared with RAW
    quit

Only the OpenVDB work is timed (time.perf_counter), the same work that
cumulus's vdb::write / vdb::read_scalar do: build the sparse grid from the
dense array, set name, class and transform, write the file, free the grid;
open the file, read the grid, find its active bounding box, allocate a zeroed
array of that size, copy the grid into it, free the grid.
"""

import json
import os
import sys
import time

import numpy as np
import pyopenvdb as vdb


def reply(obj):
    sys.stdout.write(json.dumps(obj) + "\n")
    sys.stdout.flush()


def main():
    raw, n, voxel_size, out = sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), sys.argv[4]

    # cumulus stores index i + n*(j + n*k); as a C-order numpy array that is
    # a[k, j, i]. pyopenvdb's copyFromArray maps arr[i, j, k] to voxel (i, j, k)
    # and ignores strides (a transposed view lands values at the wrong
    # voxels), so make a C-contiguous arr[i, j, k] once, outside the timing:
    # that is the array a Python user would hand to pyopenvdb.
    flat = np.fromfile(raw, dtype="<f4")
    if flat.size != n * n * n:
        raise SystemExit(f"{raw}: {flat.size} values, expected {n}^3")
    arr = np.ascontiguousarray(flat.reshape(n, n, n).transpose(2, 1, 0), dtype=np.float32)
    del flat

    reply({
        "ready": True,
        "pyopenvdb_library_version": list(vdb.LIBRARY_VERSION),
        "numpy": np.__version__,
        "python": sys.version.split()[0],
        "executable": sys.executable,
        "active_in_array": int(np.count_nonzero(arr)),
    })

    for line in sys.stdin:
        cmd = line.split()
        if not cmd:
            continue
        if cmd[0] == "quit":
            break

        if cmd[0] == "write":
            if os.path.exists(out):
                os.remove(out)  # both sides write a fresh file (untimed)
            t0 = time.perf_counter()
            grid = vdb.FloatGrid()  # background 0
            grid.copyFromArray(arr)  # tolerance 0, like cumulus's default
            grid.name = "density"
            grid.gridClass = vdb.GridClass.FOG_VOLUME
            grid.transform = vdb.createLinearTransform(voxelSize=voxel_size)
            vdb.write(out, grids=[grid])
            del grid
            t1 = time.perf_counter()
            reply({"op": "write", "ms": (t1 - t0) * 1e3})

        elif cmd[0] == "read":
            t0 = time.perf_counter()
            grid = vdb.read(out, "density")
            lo, hi = grid.evalActiveVoxelBoundingBox()
            shape = tuple(h - l + 1 for l, h in zip(lo, hi))
            dense = np.zeros(shape, dtype=np.float32)
            grid.copyToArray(dense, ijk=lo)
            del grid
            t1 = time.perf_counter()
            reply({"op": "read", "ms": (t1 - t0) * 1e3, "shape": list(shape), "bbox_min": list(lo),
                   "sum": float(dense.sum(dtype=np.float64))})
            del dense

        elif cmd[0] == "verify":
            # Read another file (cumulus's) over the whole lattice and compare
            # voxel by voxel with the array this side wrote.
            grid = vdb.read(cmd[1], "density")
            dense = np.zeros(arr.shape, dtype=np.float32)
            grid.copyToArray(dense, ijk=(0, 0, 0))
            meta = {k: (v if isinstance(v, (str, int, float, bool)) else str(v))
                    for k, v in grid.metadata.items()}
            reply({
                "op": "verify",
                "equal": bool(np.array_equal(dense, arr)),
                "mismatches": int(np.count_nonzero(dense != arr)),
                "active_voxels": int(grid.activeVoxelCount()),
                "bbox": [list(c) for c in grid.evalActiveVoxelBoundingBox()],
                "metadata": meta,
            })
        else:
            reply({"error": f"unknown command {cmd[0]!r}"})


if __name__ == "__main__":
    main()
