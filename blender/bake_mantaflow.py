"""Bake a tiny Mantaflow smoke+fire simulation to OpenVDB with Blender, headless.

Why this exists: cumulus reads OpenVDB files, and this script produces a real
third-party input for its test suite and for `cumulus accuracy` (its cloud
that cumulus did not make). The file is written by Blender's
Mantaflow cache (built against the OpenVDB library), not by cumulus, so tests
on it check that we read what other programs write: half floats, Blosc
compression, a vec3s velocity grid, Blender's file metadata, and so on.

Command line (run from the repository root; tested with Blender 3.4.1):

    blender -b --factory-startup --python-exit-code 1 \
        --python blender/bake_mantaflow.py -- OUT_DIR [RESOLUTION] [FRAMES] [STEPS]

    RESOLUTION  domain resolution along the longest axis (default 32)
    FRAMES      number of frames to bake, starting at frame 1 (default 4)
    STEPS       solver steps per frame, fixed (timesteps_min = timesteps_max;
                default Blender's 1-4 chosen by the CFL condition). The
                simulate bench bakes with 1 and 3 to time one solver step:
                a frame's cost grows by the same amount with each step.

On success this line is printed on stdout, among Blender's own output (grep
for '^BAKED '):

    BAKED /abs/path/OUT_DIR/data/fluid_data_0004.vdb

the data cache of the last frame. With Blender 3.4.1 it holds the grids
density, flame, shadow, temperature (float, saved as half) and velocity
(vec3s, class 'staggered'), Blosc-compressed; a run takes about a second.
An existing cache in OUT_DIR is replaced. On failure a message goes to
stderr and the exit code is 1. The script calls sys.exit(1) itself; `--python-exit-code 1` also makes
Blender exit with 1 if the script fails in a way that escapes the handler
(e.g. a syntax error). Without it Blender exits 0 after a Python error.
"""

import glob
import os
import sys
import traceback

import bpy


def parse_args():
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
    if not 1 <= len(argv) <= 4:
        raise SystemExit("usage: blender -b --factory-startup --python-exit-code 1 "
                         "--python bake_mantaflow.py -- OUT_DIR [RESOLUTION] [FRAMES] [STEPS]")
    out_dir = os.path.abspath(argv[0])
    resolution = int(argv[1]) if len(argv) > 1 else 32
    frames = int(argv[2]) if len(argv) > 2 else 4
    steps = int(argv[3]) if len(argv) > 3 else None
    if resolution < 4 or frames < 1 or (steps is not None and not 1 <= steps <= 100):
        raise ValueError("RESOLUTION must be >= 4, FRAMES >= 1 and STEPS 1..100")
    return out_dir, resolution, frames, steps


def build_scene(out_dir, resolution, frames, steps=None):
    # Factory startup has a Camera, a Cube and a Light: start from nothing.
    for obj in list(bpy.data.objects):
        bpy.data.objects.remove(obj, do_unlink=True)

    scene = bpy.context.scene
    scene.frame_start = 1
    scene.frame_end = frames

    # Create both meshes first and add the Fluid modifiers afterwards, flow
    # before domain. Each bpy.ops call re-evaluates the scene; if the domain is
    # evaluated before the fire emitter exists, the next evaluation adds the
    # fire grids and Blender 3.4 leaves a stray Python error behind
    # ("'NoneType' object has no attribute 'getDataPointer'"), which the next
    # operator call then raises as a SystemError.
    bpy.ops.mesh.primitive_cube_add(size=4.0, location=(0.0, 0.0, 2.0))
    domain = bpy.context.active_object
    domain.name = "Domain"              # a 4x4x4 box standing on the origin
    bpy.ops.mesh.primitive_uv_sphere_add(radius=0.6, location=(0.0, 0.0, 0.8))
    flow = bpy.context.active_object
    flow.name = "Emitter"               # a small sphere near the domain floor

    fmod = flow.modifiers.new("Fluid", "FLUID")
    fmod.fluid_type = "FLOW"
    f = fmod.flow_settings
    f.flow_type = "BOTH"                # smoke + fire: density, flame, temperature
    f.flow_behavior = "INFLOW"
    f.flow_source = "MESH"
    f.surface_distance = 1.0

    mod = domain.modifiers.new("Fluid", "FLUID")
    mod.fluid_type = "DOMAIN"
    d = mod.domain_settings
    d.domain_type = "GAS"
    d.resolution_max = resolution
    d.cache_type = "ALL"
    d.cache_directory = out_dir
    d.cache_frame_start = 1
    d.cache_frame_end = frames
    d.cache_data_format = "OPENVDB"
    d.openvdb_data_depth = "16"         # half floats ('32' = full)
    d.openvdb_cache_compress_type = "BLOSC"
    d.use_noise = False                 # no high-res noise pass: keep it fast
    if steps is not None:
        # Each bound clamps the other, so max, min, then max again.
        d.timesteps_max = steps
        d.timesteps_min = steps
        d.timesteps_max = steps

    bpy.context.view_layer.objects.active = domain
    domain.select_set(True)
    return domain


def main():
    out_dir, resolution, frames, steps = parse_args()
    os.makedirs(out_dir, exist_ok=True)
    domain = build_scene(out_dir, resolution, frames, steps)

    # From Python the operator runs its exec() path, which bakes synchronously.
    with bpy.context.temp_override(object=domain, active_object=domain):
        result = bpy.ops.fluid.bake_all()
    if result != {"FINISHED"}:
        raise RuntimeError(f"bpy.ops.fluid.bake_all() returned {result}")

    files = sorted(glob.glob(os.path.join(out_dir, "data", "fluid_data_*.vdb")))
    if not files:
        raise RuntimeError(f"no fluid_data_*.vdb written under {out_dir}/data")
    last = os.path.abspath(files[-1])
    expected = os.path.join(out_dir, "data", f"fluid_data_{frames:04d}.vdb")
    if last != expected:
        raise RuntimeError(f"last data file is {last}, expected {expected}")
    print(f"BAKED {last}", flush=True)


if __name__ == "__main__":
    try:
        main()
    except SystemExit as e:
        if e.code not in (None, 0):
            print(f"bake_mantaflow.py: {e.code}", file=sys.stderr, flush=True)
            sys.exit(1)
    except BaseException:
        traceback.print_exc()
        print("bake_mantaflow.py: FAILED", file=sys.stderr, flush=True)
        sys.stderr.flush()
        sys.exit(1)
