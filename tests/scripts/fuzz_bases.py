"""Writes the base files the fuzz harness mutates, with python3-openvdb
(another program's writer, so cumulus's reader sees foreign files):

  fog.vdb    a 12^3 fog volume 'density' (float), file metadata
  half.vdb   the same grid saved as half floats
  multi.vdb  a fog 'density', a plain float grid and a vec3s 'velocity'
  medium.vdb (with --medium N) an N^3 fog volume of noisy values, for the
             kill test's `cumulus convert` (large enough that writing takes
             a moment)

pyopenvdb's write() uses the library's default compression: in OpenVDB 10
that is Blosc + active mask (each grid's file_compression metadata says
"blosc + active values"), so these files are Blosc-compressed too.

Usage: /usr/bin/python3 fuzz_bases.py OUT_DIR [--medium N]
"""
import sys

import numpy as np
import pyopenvdb as vdb


def sphere(n):
    x, y, z = np.mgrid[0:n, 0:n, 0:n].astype(np.float32)
    r = np.sqrt((x - n / 2) ** 2 + (y - n / 2) ** 2 + (z - n / 2) ** 2)
    return np.clip(1.0 - r / (n / 2), 0, None).astype(np.float32)


def fog(values, name="density"):
    g = vdb.FloatGrid()
    g.copyFromArray(values)
    g.name = name
    g.gridClass = vdb.GridClass.FOG_VOLUME
    g.transform = vdb.createLinearTransform(voxelSize=0.5)
    return g


def main():
    out = sys.argv[1]
    if "--medium" in sys.argv:
        n = int(sys.argv[sys.argv.index("--medium") + 1])
        rng = np.random.default_rng(12)
        values = (sphere(n) * rng.uniform(0.5, 1.5, (n, n, n))).astype(np.float32)
        vdb.write(out + "/medium.vdb", grids=[fog(values)])
        return
    d = sphere(12)
    g = fog(d)
    vdb.write(out + "/fog.vdb", grids=[g], metadata={"creator": "fuzz_bases.py", "note": "fog"})
    h = g.deepCopy()
    h.saveFloatAsHalf = True
    vdb.write(out + "/half.vdb", grids=[h])
    plain = g.deepCopy()
    plain.gridClass = vdb.GridClass.UNKNOWN
    plain.name = "plain"
    v = vdb.Vec3SGrid()
    v.copyFromArray(np.stack([d, d * 0.5, -d], axis=-1))
    v.name = "velocity"
    vdb.write(out + "/multi.vdb", grids=[g, plain, v], metadata={"note": "multi", "count": 3})


main()
