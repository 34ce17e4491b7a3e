"""cumulus clouds in Blender: a File > Import add-on and a headless command.

    blender -b --factory-startup --python blender/cumulus_blender.py -- \\
        cloud.vdb [--sequence] [--render out.exr --size 64x64 --samples 16] [--report r.json]

The file is laid out as Blender's bundled glTF add-on is: the import logic
(plain functions of their inputs, usable from scripts), then the operator
and its registration, then the headless command.

What the import reproduces (cumulus's docs/conventions.md): the `density` grid is the
extinction coefficient σt in 1/world unit, so a Principled Volume with
Density 1 and Absorption Color black has exactly σt = Density × grid; its
Color is the file's single-scattering `albedo` and its Anisotropy the
Henyey–Greenstein `phase_g`. Cycles samples a VDB half a voxel further
along +x, +y and +z than OpenVDB's voxel-centre convention (its NanoVDB
interpolator subtracts ½ from the index), so the object is moved back by
half a voxel.
"""

bl_info = {
    "name": "cumulus clouds (.vdb)",
    "author": "cumulus",
    "version": (0, 1, 0),
    "blender": (3, 4, 0),
    "location": "File > Import > cumulus cloud (.vdb) / cumulus scene (.glb)",
    "description": "Import cumulus OpenVDB clouds with a material that reproduces their medium",
    "category": "Import-Export",
}

import json
import math
import os
import re
import struct
import sys
import traceback

import bpy
from mathutils import Matrix, Vector

# The names of cumulus's lit-grid format (grids and metadata keys). cumulus's
# src/light/lit_grid.rs owns the format and generates this table
# (`lit_grid::python_table`); a test there fails when the two differ.
LIT_GRID = {
    "density": "density",
    "sun_transmittance": "sun_transmittance",
    "coefficient": "sh_",
    "bands": "sh_bands",
    "components": "sh_components",
    "default_components": "sun",
    "beam_component": "sun",
    "albedo": "albedo",
    "phase_g": "phase_g",
    "delta_m_fraction": "delta_m_fraction",
    "sun_direction": "sun_direction",
    "sun_color": "sun_color",
    # per light component: (its grids' name prefix, its colour's metadata key)
    "component": {
        "sun": ("", "sun_color"),
        "sky_zenith": ("sky_zenith_", "sky_zenith"),
        "sky_horizon": ("sky_horizon_", "sky_horizon"),
    },
}

# ---------------------------------------------------------------- import logic


class CumulusError(Exception):
    """A bad input, reported with the file it concerns."""


def read_metadata(path):
    """The file-level metadata of a .vdb (Blender does not expose it): the
    header is magic, version, library version, UUID, then name/type/value
    entries."""
    try:
        with open(path, "rb") as f:
            def u32():
                b = f.read(4)
                if len(b) != 4:
                    raise CumulusError("%s: truncated header" % path)
                return struct.unpack("<I", b)[0]

            def string():
                return f.read(u32()).decode("utf-8", "replace")

            if struct.unpack("<q", f.read(8).ljust(8, b"\0"))[0] != 0x56444220:
                raise CumulusError("%s: not an OpenVDB file" % path)
            version = u32()
            if version >= 211:
                f.read(8)
            if version >= 212:
                f.read(1)
            f.read(36)
            formats = {"float": "<f", "double": "<d", "int32": "<i", "int64": "<q", "bool": "<?",
                       "vec3s": "<3f", "vec3d": "<3d", "vec3i": "<3i"}
            meta = {}
            for _ in range(struct.unpack("<i", f.read(4))[0]):
                name, kind = string(), string()
                raw = f.read(u32())
                if kind == "string":
                    meta[name] = raw.decode("utf-8", "replace")
                elif kind in formats and struct.calcsize(formats[kind]) == len(raw):
                    v = struct.unpack(formats[kind], raw)
                    meta[name] = v[0] if len(v) == 1 else tuple(v)
            return meta
    except OSError as e:
        raise CumulusError("%s: %s" % (path, e.strerror))


def sequence_files(path):
    """The numbered files of the sequence `path` belongs to (the last run of
    digits in its name), in order; a gap is an error."""
    folder, name = os.path.split(os.path.abspath(path))
    m = re.match(r"^(.*?)(\d+)(\D*)$", name)
    if not m:
        raise CumulusError("%s: no frame number in the name" % path)
    head, digits, tail = m.groups()
    pattern = re.compile(r"^%s(\d+)%s$" % (re.escape(head), re.escape(tail)))
    numbers = sorted(int(p.group(1)) for p in map(pattern.match, os.listdir(folder)) if p)
    for a, b in zip(numbers, numbers[1:]):
        if b != a + 1:
            raise CumulusError("%s: the sequence has a gap after frame %d (next is %d)"
                               % (os.path.join(folder, head + "#" + tail), a, b))
    width = len(digits)
    return [os.path.join(folder, "%s%0*d%s" % (head, width, n, tail)) for n in numbers], numbers[0]


def check_grids(volume, path):
    """Refuses what cannot be a cumulus cloud, naming the file."""
    names = {g.name: g for g in volume.grids}
    density = LIT_GRID["density"]
    if density not in names:
        kinds = ", ".join("%s (%s)" % (g.name, g.data_type) for g in volume.grids) or "no grids"
        raise CumulusError("%s: no grid named '%s' (it has: %s)" % (path, density, kinds))
    if names[density].data_type != "FLOAT" and names[density].channels != 1:
        raise CumulusError("%s: grid '%s' is %s, a cloud needs a scalar density"
                           % (path, density, names[density].data_type))


def load_volume(path, sequence=False, name=None):
    """A Volume object for `path` (or its numbered sequence), placed by the
    file's transform. Returns (object, metadata, files)."""
    if not os.path.isfile(path):
        raise CumulusError("%s: no such file" % path)
    files, first = sequence_files(path) if sequence else ([os.path.abspath(path)], None)
    meta = read_metadata(files[0])
    volume = bpy.data.volumes.new(name or os.path.splitext(os.path.basename(path))[0])
    volume.filepath = files[0]
    # The first file is checked before the volume becomes a sequence: an
    # unevaluated sequence loads the grids of frame 0, which need not exist.
    for f in files:
        probe = bpy.data.volumes.new("probe")
        probe.filepath = f
        if not probe.grids.load():
            raise CumulusError("%s: Blender cannot read it: %s" % (f, probe.grids.error_message))
        check_grids(probe, f)
        bpy.data.volumes.remove(probe)
    m = volume.grids[LIT_GRID["density"]].matrix_object.copy() if volume.grids.load() else None
    if sequence:
        volume.is_sequence = True
        volume.frame_start = 1
        volume.frame_duration = len(files)
        volume.frame_offset = first - 1
    obj = bpy.data.objects.new(volume.name, volume)
    bpy.context.scene.collection.objects.link(obj)
    obj.location = -0.5 * (m.to_3x3() @ Vector((1.0, 1.0, 1.0)))
    return obj, meta, files


def physical_material(meta, name="cumulus medium"):
    """Principled Volume with σt = density, albedo and g from the file."""
    mat = bpy.data.materials.new(name)
    mat.use_nodes = True
    nodes = mat.node_tree.nodes
    for n in list(nodes):
        if n.type != "OUTPUT_MATERIAL":
            nodes.remove(n)
    pv = nodes.new("ShaderNodeVolumePrincipled")
    albedo = float(meta.get(LIT_GRID["albedo"], 1.0))
    pv.inputs["Color"].default_value = (albedo, albedo, albedo, 1.0)
    pv.inputs["Density"].default_value = 1.0
    pv.inputs["Density Attribute"].default_value = LIT_GRID["density"]
    pv.inputs["Anisotropy"].default_value = float(meta.get(LIT_GRID["phase_g"], 0.0))
    pv.inputs["Absorption Color"].default_value = (0.0, 0.0, 0.0, 1.0)
    out = nodes["Material Output"]
    mat.node_tree.links.new(pv.outputs["Volume"], out.inputs["Volume"])
    return mat


def sh_basis(bands, d):
    """cumulus's real SH basis at unit direction d: orthonormal, no
    Condon–Shortley phase, k = l(l+1)+m, band 1 = 0.488603·(y, z, x)."""
    from math import factorial, pi, sqrt, atan2, cos, sin
    x, y, z = d
    phi = atan2(y, x)
    s = sqrt(max(0.0, 1.0 - z * z))
    out = [0.0] * (bands * bands)
    for l in range(bands):
        for m in range(0, l + 1):
            # P_l^m(z) without the (−1)^m phase, by the standard recurrences.
            p_mm = 1.0
            for i in range(1, m + 1):
                p_mm *= (2 * i - 1) * s
            if l == m:
                p = p_mm
            else:
                p_prev, p = p_mm, z * (2 * m + 1) * p_mm
                for ll in range(m + 2, l + 1):
                    p_prev, p = p, ((2 * ll - 1) * z * p - (ll + m - 1) * p_prev) / (ll - m)
            k = sqrt((2 * l + 1) / (4 * pi) * factorial(l - m) / factorial(l + m))
            if m == 0:
                out[l * (l + 1)] = k * p
            else:
                out[l * (l + 1) + m] = sqrt(2) * k * p * cos(m * phi)
                out[l * (l + 1) - m] = sqrt(2) * k * p * sin(m * phi)
    return out


def henyey_greenstein(g, cos_theta):
    from math import pi
    return (1 - g * g) / (4 * pi * (1 + g * g - 2 * g * cos_theta) ** 1.5)


def baked_material(meta, grids, view, name="cumulus baked light"):
    """Emits cumulus's own in-scattered light towards a camera looking along
    `view`, absorbs by `density`, scatters nothing: Cycles then renders
    cumulus's lighting model, which separates the lighting's error from the
    preview's. Per unit length the emission is
    `albedo·σt·Σ_c colour_c·Σ_k g^l·Y_k(view)·sh_k` — the light a voxel
    scatters towards the eye, J(view) as cumulus's src/light/lit_grid.rs
    defines it and its renderers compute it — with the sun's unscattered
    share scattered by the exact Henyey–Greenstein lobe when the file has
    `sun_transmittance`. When the light was solved with δ-M truncation
    (`delta_m_fraction` f > 0) the medium is the scaled one the light stage
    lit, as cumulus's renderers draw it (src/light/delta_m.rs): absorption
    by σt' = (1 − albedo·f)·σt, emission by σs' = albedo·(1 − f)·σt, the
    moments (g^l − f)/(1 − f) of δ-M's scaled lobe for the coefficients and
    the beam's exact lobe of g divided by (1 − f)."""
    for key in (LIT_GRID["bands"], LIT_GRID["albedo"], LIT_GRID["phase_g"]):
        if key not in meta:
            raise CumulusError("the file has no '%s' metadata: light it with `cumulus light` first" % key)
    bands = int(meta[LIT_GRID["bands"]])
    g, albedo = float(meta[LIT_GRID["phase_g"]]), float(meta[LIT_GRID["albedo"]])
    f = float(meta.get(LIT_GRID["delta_m_fraction"], 0.0))
    if not (0.0 <= f <= abs(g) < 1.0):
        raise CumulusError("metadata '%s' %g is outside 0..|%s| (%g)"
                           % (LIT_GRID["delta_m_fraction"], f, LIT_GRID["phase_g"], g))
    extinction = 1.0 - albedo * f
    scattering = albedo * (1.0 - f)
    d = Vector(view).normalized()
    w = sh_basis(bands, d)
    for l in range(bands):
        for k in range(l * l, (l + 1) * (l + 1)):
            w[k] *= (g ** l - f) / (1.0 - f)
    components = str(meta.get(LIT_GRID["components"], LIT_GRID["default_components"])).split()
    mat = bpy.data.materials.new(name)
    mat.use_nodes = True
    nt = mat.node_tree
    nodes, links = nt.nodes, nt.links
    for n in list(nodes):
        if n.type != "OUTPUT_MATERIAL":
            nodes.remove(n)

    def attribute(grid):
        if grid not in grids:
            raise CumulusError("grid '%s' is missing for the baked light (%s = %d)"
                               % (grid, LIT_GRID["bands"], bands))
        a = nodes.new("ShaderNodeAttribute")
        a.attribute_type = "GEOMETRY"
        a.attribute_name = grid
        return a.outputs["Fac"]

    def math(op, a, b, c=None):
        n = nodes.new("ShaderNodeMath")
        n.operation = op
        for i, v in enumerate((a, b, c)[: 3 if c is not None else 2]):
            if isinstance(v, float):
                n.inputs[i].default_value = v
            else:
                links.new(v, n.inputs[i])
        return n.outputs[0]

    color_sum = None
    for comp in components:
        prefix, color_key = LIT_GRID["component"].get(comp, (comp + "_", ""))
        total = 0.0
        for k in range(bands * bands):
            total = math("MULTIPLY_ADD", attribute("%s%s%d" % (prefix, LIT_GRID["coefficient"], k)),
                         float(w[k]), total)
        transmittance = LIT_GRID["sun_transmittance"]
        if (comp == LIT_GRID["beam_component"] and transmittance in grids
                and LIT_GRID["sun_direction"] in meta):
            # The coefficients hold the beam's projection T·Y(sun): it is
            # taken out and scattered by the exact lobe instead.
            sun = Vector(meta[LIT_GRID["sun_direction"]]).normalized()
            y_sun = sh_basis(bands, sun)
            weight = henyey_greenstein(g, sun.dot(d)) / (1.0 - f) - sum(a * b for a, b in zip(w, y_sun))
            total = math("MULTIPLY_ADD", attribute(transmittance), float(weight), total)
        rgb = meta.get(color_key, (1.0, 1.0, 1.0))
        scaled = nodes.new("ShaderNodeVectorMath")
        scaled.operation = "SCALE"
        scaled.inputs[0].default_value = tuple(float(c) for c in rgb)
        links.new(total if not isinstance(total, float) else math("ADD", 0.0, 0.0), scaled.inputs["Scale"])
        if color_sum is None:
            color_sum = scaled.outputs[0]
        else:
            add = nodes.new("ShaderNodeVectorMath")
            add.operation = "ADD"
            links.new(color_sum, add.inputs[0])
            links.new(scaled.outputs[0], add.inputs[1])
            color_sum = add.outputs[0]
    emission = nodes.new("ShaderNodeEmission")
    links.new(color_sum, emission.inputs["Color"])
    links.new(math("MULTIPLY", attribute(LIT_GRID["density"]), scattering), emission.inputs["Strength"])
    absorption = nodes.new("ShaderNodeVolumeAbsorption")
    absorption.inputs["Color"].default_value = (0.0, 0.0, 0.0, 1.0)
    links.new(math("MULTIPLY", attribute(LIT_GRID["density"]), extinction), absorption.inputs["Density"])
    both = nodes.new("ShaderNodeAddShader")
    links.new(emission.outputs[0], both.inputs[0])
    links.new(absorption.outputs[0], both.inputs[1])
    links.new(both.outputs[0], nodes["Material Output"].inputs["Volume"])
    return mat


def add_sun(scene, meta):
    """The file's sun (`sun_direction`, `sun_color` = colour × irradiance)
    as a Blender sun of that strength; None when the file has none."""
    direction, color = LIT_GRID["sun_direction"], LIT_GRID["sun_color"]
    if direction not in meta or color not in meta:
        return None
    rgb = [float(c) for c in meta[color]]
    energy = max(rgb) if max(rgb) > 0 else 0.0
    data = bpy.data.lights.new("cumulus sun", "SUN")
    data.energy = energy
    data.color = [c / energy for c in rgb] if energy > 0 else (1.0, 1.0, 1.0)
    data.angle = 0.0
    sun = bpy.data.objects.new("cumulus sun", data)
    # A sun lamp shines along its local −Z: point it away from the sun.
    sun.rotation_euler = Vector(meta[direction]).normalized().to_track_quat("Z", "Y").to_euler()
    scene.collection.objects.link(sun)
    return sun


def setup_cycles(scene, samples=64, bounces=16, seed=0):
    """Cycles settings for clouds: multiple scattering (volume bounces; the
    default 0 is single scattering only), a fine step, the Standard view."""
    scene.render.engine = "CYCLES"
    c = scene.cycles
    c.device = "CPU"
    c.samples = samples
    c.seed = seed
    c.use_denoising = False
    c.volume_bounces = bounces
    # Blender clamps indirect light at 10 by default, which darkens a cloud
    # lit at irradiance 8 by ~3%: a reference must not clamp.
    c.sample_clamp_direct = 0.0
    c.sample_clamp_indirect = 0.0
    c.max_bounces = max(c.max_bounces, bounces)
    c.transparent_max_bounces = max(c.transparent_max_bounces, bounces)
    c.volume_step_rate = 0.25
    c.volume_max_steps = 1024
    # One pixel, one box: the preview samples each pixel's centre ray.
    c.pixel_filter_type = "BOX"
    c.filter_width = 1.0
    scene.view_settings.view_transform = "Standard"
    scene.view_settings.look = "None"


def stand_upright(obj, meta, up="auto"):
    """Stands a Y-up file (Houdini, Maya, Unity) upright in Blender's Z-up
    world with the rotation Blender's own importers apply, +90 degrees about
    X (file (x, y, z) is Blender (x, -z, y)), and scales a file that
    records its unit (cumulus_metres_per_unit) to metres. `up` is "y", "z",
    or "auto": what the file's metadata records (cumulus_up), else Z. See
    docs/engines.md, Axes and units."""
    if up == "auto":
        up = str(meta.get("cumulus_up", "z")).lower()
    if up not in ("y", "z"):
        raise CumulusError("up axis %r: expected y or z" % up)
    scale = float(meta.get("cumulus_metres_per_unit", 1.0))
    if not (1e-3 <= scale <= 1e6):
        raise CumulusError("cumulus_metres_per_unit %r: expected 1e-3 to 1e6" % scale)
    turn = Matrix.Rotation(math.pi / 2, 4, "X") if up == "y" else Matrix.Identity(4)
    # The half-voxel offset load_volume set is in the file's axes: it turns too.
    obj.matrix_world = turn @ Matrix.Scale(scale, 4) @ Matrix.Translation(obj.location)
    return up


def import_cloud(path, sequence=False, material="physical", view=None, up="auto"):
    """The object and its material, and nothing else of the user's scene
    (render settings are `setup_cycles`, the sun `add_sun`: File > Import
    offers both, the headless command does both). `material` is "physical"
    (Cycles scatters) or "baked" (cumulus's light, for a camera looking
    along `view`). A Y-up file is stood upright (`stand_upright`)."""
    obj, meta, files = load_volume(path, sequence)
    stand_upright(obj, meta, up)
    if material == "baked":
        if view is None:
            raise CumulusError("%s: the baked light needs the view direction (--view)" % path)
        grids = {g.name for g in evaluated_grids(obj)}
        obj.data.materials.append(baked_material(meta, grids, view))
    else:
        obj.data.materials.append(physical_material(meta))
    return obj, meta, files


def evaluated_grids(obj):
    """The grids of the volume at the current frame (a sequence's frame)."""
    volume = obj.evaluated_get(bpy.context.evaluated_depsgraph_get()).data
    volume.grids.load()
    return volume.grids


def first_node(material, idname):
    """The material's first node of type `idname`, or None."""
    if material is None or not material.use_nodes:
        return None
    return next((n for n in material.node_tree.nodes if n.bl_idname == idname), None)


def describe(obj, meta, files, sun=None):
    """What was imported, for scripts and tests (JSON-friendly)."""
    volume = obj.data
    grids = evaluated_grids(obj)
    m = grids[LIT_GRID["density"]].matrix_object
    mat = volume.materials[0]
    pv = first_node(mat, "ShaderNodeVolumePrincipled")
    return {
        "object": obj.name,
        "files": files,
        "is_sequence": volume.is_sequence,
        "frame_duration": volume.frame_duration if volume.is_sequence else 1,
        "grids": sorted(g.name for g in grids),
        "index_to_object": [list(row) for row in m],
        "voxel_size": [m.col[i].to_3d().length for i in range(3)],
        "location": list(obj.location),
        "matrix_world": [list(row) for row in obj.matrix_world],
        "material": {
            "name": mat.name,
            "color": list(pv.inputs["Color"].default_value)[:3],
            "density": pv.inputs["Density"].default_value,
            "density_attribute": pv.inputs["Density Attribute"].default_value,
            "anisotropy": pv.inputs["Anisotropy"].default_value,
        } if pv else {"name": mat.name,
                      "attributes": sorted({n.attribute_name for n in mat.node_tree.nodes
                                            if n.bl_idname == "ShaderNodeAttribute"})},
        "metadata": {k: (list(v) if isinstance(v, tuple) else v) for k, v in meta.items()
                     if isinstance(v, (int, float, str, tuple))},
        "cycles": {"volume_bounces": bpy.context.scene.cycles.volume_bounces,
                   "view_transform": bpy.context.scene.view_settings.view_transform},
        "sun": describe_sun(sun) if sun is not None else None,
    }


def describe_scene(camera, sun, clouds, terrains):
    """The imported glTF scene's camera, sun, clouds and terrain meshes, in
    world space."""
    m = camera.matrix_world
    out = {
        "camera": {"type": camera.data.type, "ortho_scale": camera.data.ortho_scale,
                   "location": list(m.translation),
                   "forward": list(m.to_3x3() @ Vector((0, 0, -1))),
                   "up": list(m.to_3x3() @ Vector((0, 1, 0)))},
        "clouds": [{"name": c.name, "node": c.parent.name,
                    "node_matrix": [list(row) for row in c.parent.matrix_world],
                    "index_to_object": [list(row) for row in evaluated_grids(c)[LIT_GRID["density"]].matrix_object],
                    "location": list(c.matrix_world.translation)} for c in clouds],
        "terrains": [],
    }
    for t in terrains:
        points = [t.matrix_world @ v.co for v in t.data.vertices]
        bsdf = first_node(t.active_material, "ShaderNodeBsdfDiffuse")
        out["terrains"].append({
            "name": t.name, "vertices": len(points), "faces": len(t.data.polygons),
            "min": [min(p[i] for p in points) for i in range(3)],
            "max": [max(p[i] for p in points) for i in range(3)],
            "points": [list(p) for p in points[:4]],
            "diffuse_color": list(bsdf.inputs["Color"].default_value)[:3] if bsdf else None,
        })
    if sun is not None:
        out["sun"] = describe_sun(sun)
    return out


def describe_sun(sun):
    return {"energy": sun.data.energy, "color": list(sun.data.color),
            "travel": list(sun.matrix_world.to_3x3() @ Vector((0, 0, -1)))}


def set_world(scene, color):
    """A uniform world of `color` (it also lights the cloud)."""
    world = bpy.data.worlds.new("cumulus sky")
    world.use_nodes = True
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (*color, 1.0)
    world.node_tree.nodes["Background"].inputs["Strength"].default_value = 1.0
    scene.world = world


def scene_world(scene, background=None):
    """The world of an imported cumulus .glb: its `cumulus_surroundings` when
    it has them (camera rays see `background`, default the preview's), else
    a uniform `background` (default black)."""
    s = scene.get("cumulus_surroundings")
    if s is None:
        set_world(scene, background or [0.0, 0.0, 0.0])
    else:
        set_surroundings(scene, list(s["zenith"]), list(s["horizon"]), list(s["ground"]),
                         background or list(s["background"]))


def set_surroundings(scene, zenith, horizon, ground, background):
    """cumulus's light around the clouds as the world: towards ω above the
    horizon `zenith·ω_z + horizon·(1 − ω_z)`, below it the ground's uniform
    radiance; camera rays see `background`, as the preview does."""
    world = bpy.data.worlds.new("cumulus surroundings")
    world.use_nodes = True
    nodes, links = world.node_tree.nodes, world.node_tree.links
    direction = nodes.new("ShaderNodeSeparateXYZ")
    links.new(nodes.new("ShaderNodeTexCoord").outputs["Generated"], direction.inputs[0])
    sky = nodes.new("ShaderNodeMixRGB")
    links.new(direction.outputs["Z"], sky.inputs["Fac"])
    sky.inputs["Color1"].default_value = (*horizon, 1.0)
    sky.inputs["Color2"].default_value = (*zenith, 1.0)
    above = nodes.new("ShaderNodeMath")
    above.operation = "GREATER_THAN"
    above.inputs[1].default_value = 0.0
    links.new(direction.outputs["Z"], above.inputs[0])
    env = nodes.new("ShaderNodeMixRGB")
    links.new(above.outputs[0], env.inputs["Fac"])
    env.inputs["Color1"].default_value = (*ground, 1.0)
    links.new(sky.outputs[0], env.inputs["Color2"])
    seen = nodes.new("ShaderNodeMixRGB")
    links.new(nodes.new("ShaderNodeLightPath").outputs["Is Camera Ray"], seen.inputs["Fac"])
    links.new(env.outputs[0], seen.inputs["Color1"])
    seen.inputs["Color2"].default_value = (*background, 1.0)
    links.new(seen.outputs[0], nodes["Background"].inputs["Color"])
    nodes["Background"].inputs["Strength"].default_value = 1.0
    scene.world = world


def ground_material(color):
    """Lambertian, as cumulus's ground is."""
    mat = bpy.data.materials.new("cumulus ground")
    mat.use_nodes = True
    nodes = mat.node_tree.nodes
    nodes.clear()
    bsdf = nodes.new("ShaderNodeBsdfDiffuse")
    bsdf.inputs["Color"].default_value = (*color, 1.0)
    mat.node_tree.links.new(bsdf.outputs[0], nodes.new("ShaderNodeOutputMaterial").inputs["Surface"])
    return mat


def import_scene_gltf(path, material="physical", without_terrain=False):
    """A cumulus scene (.glb) through Blender's bundled glTF importer: the
    preview's camera becomes the scene camera, the sun arrives with
    strength = cumulus's irradiance (the file holds it ×683 lux, which the
    importer's default SPEC mode divides back), every node naming a
    `cumulus_vdb` is imported as a cloud, and the terrain meshes (marked
    `cumulus_terrain`) get a Lambertian material of the glTF's ground colour,
    or are left out with `without_terrain`. The scene's
    `cumulus_surroundings` (sky, ground, background) become scene custom
    properties. Returns (camera, sun, clouds, terrains)."""
    if not os.path.isfile(path):
        raise CumulusError("%s: no such file" % path)
    # SMOOTH shading: the terrain is a smooth surface, and the default
    # (NORMALS) path of Blender 3.4's importer uses np.bool, which Debian's
    # numpy 1.24 no longer has.
    if bpy.ops.import_scene.gltf(filepath=path, convert_lighting_mode="SPEC",
                                 import_shading="SMOOTH") != {"FINISHED"}:
        raise CumulusError("%s: Blender's glTF importer failed" % path)
    scene = bpy.context.scene
    cameras = [o for o in scene.objects if o.type == "CAMERA"]
    suns = [o for o in scene.objects if o.type == "LIGHT" and o.data.type == "SUN"]
    if not cameras:
        raise CumulusError("%s: no camera in the scene" % path)
    scene.camera = cameras[0]
    view = cameras[0].matrix_world.to_3x3() @ Vector((0.0, 0.0, -1.0))
    clouds = []
    for o in list(scene.objects):
        vdb = o.get("cumulus_vdb")
        if vdb:
            full = vdb if os.path.isabs(vdb) else os.path.join(os.path.dirname(os.path.abspath(path)), vdb)
            cloud = import_cloud(full, material=material, view=view)[0]
            # Under its node (whose transform is the grid's index → world
            # map), keeping the placement the .vdb gives it.
            cloud.parent = o
            cloud.matrix_parent_inverse = o.matrix_world.inverted()
            clouds.append(cloud)
    terrains = [o for o in scene.objects if o.type == "MESH" and o.get("cumulus_terrain")]
    if without_terrain:
        for t in terrains:
            bpy.data.objects.remove(t)
        terrains = []
    for t in terrains:
        bsdf = first_node(t.active_material, "ShaderNodeBsdfPrincipled")
        color = list(bsdf.inputs["Base Color"].default_value)[:3] if bsdf else [0.8, 0.8, 0.8]
        t.data.materials.clear()
        t.data.materials.append(ground_material(color))
    return cameras[0], (suns[0] if suns else None), clouds, terrains


# ---------------------------------------------------------------- operator

try:
    from bpy_extras.io_utils import ImportHelper
    from bpy.props import BoolProperty, EnumProperty, StringProperty

    class ImportCumulusCloud(bpy.types.Operator, ImportHelper):
        """Import a cumulus cloud (.vdb) with a material that reproduces its medium"""
        bl_idname = "import_scene.cumulus_cloud"
        bl_label = "Import cumulus cloud"
        bl_options = {"REGISTER", "UNDO"}
        filename_ext = ".vdb"
        filter_glob: StringProperty(default="*.vdb", options={"HIDDEN"})
        sequence: BoolProperty(name="Sequence", description="Import the numbered files as an animation",
                               default=False)
        sun: BoolProperty(name="Sun", description="Add the file's sun (direction, colour and irradiance "
                          "from its metadata)", default=True)
        up: EnumProperty(
            name="Up axis",
            items=[("auto", "From the file", "Y when the file records cumulus_up = y, else Z"),
                   ("y", "Y up", "Houdini, Maya, Unity: rotate +90 degrees about X, as Blender's importers do"),
                   ("z", "Z up", "Blender, cumulus, Unreal: as it is")],
            default="auto")
        render_settings: BoolProperty(
            name="Cycles settings for clouds",
            description="Switch to Cycles with the settings cumulus compares against (volume bounces, "
                        "no clamping, box filter, Standard view); off, the scene's render settings stay",
            default=False)

        def execute(self, context):
            try:
                obj, meta, files = import_cloud(self.filepath, self.sequence, up=self.up)
                if self.sun:
                    add_sun(context.scene, meta)
                if self.render_settings:
                    setup_cycles(context.scene)
            except CumulusError as e:
                self.report({"ERROR"}, str(e))
                return {"CANCELLED"}
            return {"FINISHED"}

    class ImportCumulusScene(bpy.types.Operator, ImportHelper):
        """Import a cumulus scene (.glb): the preview's camera, the sun, the terrain and every cloud"""
        bl_idname = "import_scene.cumulus_scene"
        bl_label = "Import cumulus scene"
        bl_options = {"REGISTER", "UNDO"}
        filename_ext = ".glb"
        filter_glob: StringProperty(default="*.glb;*.gltf", options={"HIDDEN"})
        material: EnumProperty(
            name="Material",
            items=[("physical", "Physical", "Principled Volume from the file's medium; Cycles scatters"),
                   ("baked", "Baked light", "cumulus's SH light towards the scene camera; no scattering")],
            default="physical")

        def execute(self, context):
            try:
                import_scene_gltf(self.filepath, self.material)
                scene_world(context.scene)
            except CumulusError as e:
                self.report({"ERROR"}, str(e))
                return {"CANCELLED"}
            return {"FINISHED"}

    def menu_import(self, context):
        self.layout.operator(ImportCumulusCloud.bl_idname, text="cumulus cloud (.vdb)")
        self.layout.operator(ImportCumulusScene.bl_idname, text="cumulus scene (.glb)")

    def register():
        bpy.utils.register_class(ImportCumulusCloud)
        bpy.utils.register_class(ImportCumulusScene)
        bpy.types.TOPBAR_MT_file_import.append(menu_import)

    def unregister():
        bpy.types.TOPBAR_MT_file_import.remove(menu_import)
        bpy.utils.unregister_class(ImportCumulusScene)
        bpy.utils.unregister_class(ImportCumulusCloud)
except ImportError:  # bpy_extras missing: the headless command still works
    pass


# ---------------------------------------------------------------- headless command

def main(argv):
    import argparse
    p = argparse.ArgumentParser(prog="blender -b --factory-startup --python cumulus_blender.py --",
                                description="Import a cumulus cloud; optionally render it with Cycles.")
    p.add_argument("vdb", help="a cumulus .vdb (or the first file of a numbered sequence), or a cumulus scene .glb")
    p.add_argument("--sequence", action="store_true", help="import the numbered files as an animation")
    p.add_argument("--report", help="write what was imported as JSON here")
    p.add_argument("--render", help="render to this linear EXR")
    p.add_argument("--size", default="64x64", help="render size WIDTHxHEIGHT")
    p.add_argument("--samples", type=int, default=64)
    p.add_argument("--bounces", type=int, default=16, help="volume bounces (0: single scattering)")
    p.add_argument("--seed", type=int, default=0, help="Cycles' sampling seed (two seeds measure its noise)")
    p.add_argument("--view", help="add an orthographic camera looking along X,Y,Z that frames the cloud")
    p.add_argument("--background", help="R,G,B (linear) behind everything; for a .vdb also the world's light "
                                         "(default black, or a .glb's preview background)")
    p.add_argument("--material", choices=["physical", "baked"], default="physical",
                   help="physical: Principled Volume from the file's medium; baked: cumulus's SH light "
                        "(needs --view, or the camera of a .glb)")
    p.add_argument("--up", choices=["auto", "y", "z"], default="auto",
                   help="the file's up axis: y stands a Houdini/Maya file upright (+90 degrees about X); "
                        "auto: what the file records, else z")
    p.add_argument("--without-terrain", action="store_true",
                   help="leave a .glb's terrain out (its surroundings already hold cumulus's ground)")
    a = p.parse_args(argv)
    if a.render and not a.render.lower().endswith(".exr"):
        # Blender would write an EXR under the name anyway (quick.png -> quick.exr).
        raise CumulusError("--render %s: the render is linear float RGB, written as OpenEXR: name it .exr"
                           % a.render)
    for o in list(bpy.data.objects):
        bpy.data.objects.remove(o)
    view = Vector(numbers(a.view, 3, "--view")) if a.view else None
    if a.vdb.lower().endswith((".glb", ".gltf")):
        camera, sun, clouds, terrains = import_scene_gltf(a.vdb, a.material, a.without_terrain)
        setup_cycles(bpy.context.scene, a.samples, a.bounces, a.seed)
        scene_world(bpy.context.scene, numbers(a.background, 3, "--background") if a.background else None)
        if a.report:
            with open(a.report, "w") as f:
                json.dump(describe_scene(camera, sun, clouds, terrains), f, indent=2)
        if a.render:
            render_still(a.render, a.size)
        return
    obj, meta, files = import_cloud(a.vdb, a.sequence, a.material, view, a.up)
    sun = add_sun(bpy.context.scene, meta) if a.material == "physical" else None
    setup_cycles(bpy.context.scene, a.samples, a.bounces, a.seed)
    set_world(bpy.context.scene, numbers(a.background, 3, "--background") if a.background else [0.0, 0.0, 0.0])
    if a.view:
        frame_camera(bpy.context.scene, obj, Vector(numbers(a.view, 3, "--view")))
    if a.report:
        with open(a.report, "w") as f:
            json.dump(describe(obj, meta, files, sun), f, indent=2)
    if a.render:
        render_still(a.render, a.size)


def numbers(text, count, option):
    try:
        values = [float(x) for x in text.split(",")]
    except ValueError:
        values = []
    if len(values) != count:
        raise CumulusError("%s %r: expected %d comma-separated numbers" % (option, text, count))
    return values


def frame_camera(scene, obj, direction, margin=1.1):
    """An orthographic camera looking along `direction` at the cloud's box,
    wide enough for its projection."""
    if direction.length == 0:
        raise CumulusError("--view: the direction must not be zero")
    d = direction.normalized()
    corners = [obj.matrix_world @ Vector(c) for c in obj.bound_box]
    centre = sum(corners, Vector()) / 8.0
    up = Vector((0, 0, 1)) if abs(d.z) < 0.99 else Vector((0, 1, 0))
    right = d.cross(up).normalized()
    up = right.cross(d)
    half = max(max(abs((c - centre).dot(right)), abs((c - centre).dot(up))) for c in corners)
    data = bpy.data.cameras.new("cumulus camera")
    data.type = "ORTHO"
    data.ortho_scale = 2.0 * half * margin + 1e-6
    reach = max((c - centre).length for c in corners) + 1.0
    data.clip_start, data.clip_end = 0.01, 4.0 * reach
    cam = bpy.data.objects.new("cumulus camera", data)
    cam.location = centre - d * (2.0 * reach)
    cam.rotation_euler = (-d).to_track_quat("Z", "Y").to_euler()
    scene.collection.objects.link(cam)
    scene.camera = cam
    return cam


def render_still(path, size):
    """A linear EXR through the scene's camera."""
    scene = bpy.context.scene
    try:
        w, h = (int(x) for x in size.split("x"))
    except ValueError:
        raise CumulusError("--size %r: expected WIDTHxHEIGHT" % size)
    if scene.camera is None:
        raise CumulusError("%s: the scene has no camera to render with" % path)
    scene.render.resolution_x, scene.render.resolution_y = w, h
    scene.render.resolution_percentage = 100
    im = scene.render.image_settings
    im.file_format = "OPEN_EXR"
    im.color_depth = "32"
    scene.render.filepath = path
    bpy.ops.render.render(write_still=True)


if __name__ == "__main__":
    if "--" in sys.argv and bpy.app.background:
        try:
            main(sys.argv[sys.argv.index("--") + 1:])
        except CumulusError as e:
            print("error: %s" % e, file=sys.stderr)
            sys.exit(1)
        except SystemExit:
            raise
        except Exception:
            traceback.print_exc()
            sys.exit(1)
    else:
        register()
