"""The README's sphere table: the baked light against Cycles path-traced on a
smooth sphere of optical depth 20 across, lit by the sun alone, converged,
for several g and SH band counts, with and without δ-M.

    /usr/bin/python3 tests/scripts/sphere_table.py CUMULUS OUT_DIR [--samples N] [--size N]
        [--g 0.6,0.8,0.9] [--bands 2,3,4,5] [--no-delta-m]
        [--mode converged|path_traced] [--noise 0.01] [--time-budget 30]

Writes the sphere (the profile of cumulus's light::accuracy::sphere: radius
0.4·n, σt ∝ 1 − d²/r², 20 across the centre) with python3-openvdb, one scene
per (g, bands) with it as [input], runs `cumulus compare` on each, and
prints baked ÷ path-traced of the mean radiance over the cloud's pixels,
with the two path-traced seeds' ratio as Cycles' own noise.
"""

import argparse
import json
import os
import subprocess
import sys

import numpy as np
import pyopenvdb as vdb


def sphere(n, tau):
    c = (n - 1) / 2.0
    r = 0.4 * n
    i = np.arange(n, dtype=np.float32)
    x, y, z = np.meshgrid(i, i, i, indexing="ij")
    d = np.sqrt((x - c) ** 2 + (y - c) ** 2 + (z - c) ** 2)
    shape = np.maximum(1.0 - (d / r) ** 2, 0.0)
    return (shape * tau / (4.0 * r / 3.0)).astype(np.float32)


SCENE = """name = "sphere"
[lattice]
size = [{n}, {n}, {n}]
voxel_size = 1.0
origin = [0.0, 0.0, 0.0]
[input]
vdb = "sphere.vdb"
[lighting]
effects = ["direct_sun", "forward_scattering", "backward_scattering"]
bands = {bands}
albedo = {albedo}
phase_g = {g}
mode = "{mode}"
noise = {noise}
time_budget = {time_budget}
tolerance = 1e-3
max_iterations = 400
delta_m = {delta_m}
[sun]
direction = [0.4, -0.3, 0.87]
color = [1.0, 1.0, 1.0]
intensity = 1.0
[sky]
zenith = [0.0, 0.0, 0.0]
horizon = [0.0, 0.0, 0.0]
[ground]
albedo = 0.0
[camera]
direction = [0.0, 1.0, 0.0]
up = [0.0, 0.0, 1.0]
image = [{image}, {image}]
background = [0.0, 0.0, 0.0]
"""


def main():
    p = argparse.ArgumentParser()
    p.add_argument("cumulus")
    p.add_argument("out")
    p.add_argument("--samples", type=int, default=256)
    p.add_argument("--size", type=int, default=24)
    p.add_argument("--image", type=int, default=96)
    p.add_argument("--albedo", default="0.99999")
    p.add_argument("--g", default="0.6,0.8,0.9")
    p.add_argument("--bands", default="2,3,4,5")
    p.add_argument("--no-delta-m", action="store_true")
    p.add_argument("--mode", default="converged", choices=["converged", "path_traced", "fast"])
    p.add_argument("--noise", type=float, default=0.01, help="the path-traced bake's noise target")
    p.add_argument("--time-budget", type=float, default=30.0, help="the path-traced bake's seconds")
    a = p.parse_args()
    os.makedirs(a.out, exist_ok=True)
    grid = vdb.FloatGrid()
    grid.copyFromArray(sphere(a.size, 20.0))
    grid.name = "density"
    vdb.write(os.path.join(a.out, "sphere.vdb"), grids=[grid])
    print("mode %s" % a.mode)
    print("| g | SH bands | δ-M | baked | Cycles path-traced (two seeds) | baked ÷ Cycles | Cycles ÷ Cycles |")
    print("|---:|---:|---|---:|---:|---:|---:|")
    for g in a.g.split(","):
        for bands in a.bands.split(","):
            name = "g%s_b%s" % (g, bands)
            scene = os.path.join(a.out, name + ".toml")
            with open(scene, "w") as f:
                f.write(SCENE.format(n=a.size, bands=bands, albedo=a.albedo, g=g, image=a.image,
                                     mode=a.mode, noise=a.noise, time_budget=a.time_budget,
                                     delta_m="false" if a.no_delta_m else "true"))
            r = subprocess.run([a.cumulus, "compare", scene, "-o", os.path.join(a.out, name),
                                "--samples", str(a.samples), "--json"], capture_output=True, text=True)
            if r.returncode != 0:
                sys.exit("%s: %s" % (scene, r.stderr))
            m = json.loads(r.stdout)["mean_on_cloud"]
            print("| %s | %s | %s | %.4f | %.4f / %.4f | %.3f | %.3f |" % (
                g, bands, "off" if a.no_delta_m else "on", m["baked"], m["path_traced"],
                m["path_traced_second"], m["baked"] / m["path_traced"],
                m["path_traced_second"] / m["path_traced"]), flush=True)


if __name__ == "__main__":
    main()
