"""Reads .vdb files with python3-openvdb, the independent reader the fuzz and
kill tests trust: every grid's metadata (readAllGridMetadata) and every grid
with its tree (readAll); with --finite also every active value must be
finite. Prints one JSON line per file: {"path", "ok", "error", "grids"}.
A file that crashes the interpreter gives no line (the caller retries alone).

Usage: /usr/bin/python3 vdb_check.py [--finite] FILE...
"""
import json
import sys

import numpy as np
import pyopenvdb as vdb


def check(path, finite):
    metas = vdb.readAllGridMetadata(path)
    grids, _ = vdb.readAll(path)
    if len(grids) != len(metas):
        raise ValueError(f"{len(metas)} grid descriptors but {len(grids)} grids")
    for g in grids:
        if not finite or g.activeVoxelCount() == 0:
            continue
        lo, hi = g.evalActiveVoxelBoundingBox()
        shape = tuple(h - l + 1 for l, h in zip(lo, hi))
        if 0 in shape:
            raise ValueError(f"grid '{g.name}': empty active box {lo}..{hi}")
        if np.prod(shape) > 64_000_000:
            # Too big to copy densely here (a damaged leaf origin spreads a
            # few voxels far apart): look at the active values one by one.
            bad = sum(1 for v in g.citerOnValues() if not np.isfinite(v["value"]).all())
            if bad:
                raise ValueError(f"grid '{g.name}': {bad} NaN/Inf values")
            continue
        if isinstance(g, (vdb.Vec3SGrid,)):
            shape = shape + (3,)
        a = np.zeros(shape, dtype=np.float32)
        g.copyToArray(a, ijk=lo)
        if not np.isfinite(a).all():
            raise ValueError(f"grid '{g.name}': {int((~np.isfinite(a)).sum())} NaN/Inf values")
    return [g.name for g in grids]


def main():
    finite = "--finite" in sys.argv
    for path in [a for a in sys.argv[1:] if a != "--finite"]:
        try:
            names = check(path, finite)
            print(json.dumps({"path": path, "ok": True, "error": "", "grids": names}), flush=True)
        except Exception as e:  # noqa: BLE001 - every failure is an answer here
            print(json.dumps({"path": path, "ok": False, "error": f"{type(e).__name__}: {e}"}), flush=True)


main()
