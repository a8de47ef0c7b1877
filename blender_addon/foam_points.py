"""Foam, spray and bubbles from ``diffuse_NNNN.ply`` as point clouds, one object per type.

Each object is an empty mesh with the ``SPH2VDB Diffuse Points`` Geometry Nodes modifier,
which imports the PLY of the current frame itself (Import PLY node, path built from the
frame).  The modifier's sequence inputs are driven by the fluid's Volume datablock (start,
duration, offset, mode) with plain single-property drivers, which need no Python at render
time, so foam always shows the same file number as the fluid and no frame handler is used.

Whitewater is drawn as production renders draw it: many small points at about the physical
size of the diffuse particles, a cloud of them around each particle (the particle stands for
the air in its neighbourhood), rather than one large ball.  Each type has its own cloud
(:data:`DIFFUSE_LOOKS`): foam a flat layer on the surface, spray a few droplets, bubbles a loose
cloud under the water.
"""

from __future__ import annotations

import bpy

from . import nodes, sequence, whitewater_materials

MODIFIER = "SPH2VDB Diffuse"

#: (object suffix, ``type`` value in the PLY) for the three objects.
KINDS = (("foam", 1), ("spray", 0), ("bubbles", 2))

#: Cloud of each type: points per particle, point radius and cloud radius (spread) in particle
#: radii, the exponent of a point's distance from the particle (core: 1/3 fills the ball
#: evenly, 1/2 crowds the centre) and the cloud's height relative to its width.  Foam is many
#: fine points lying flat on the water, whose clouds fray into patches and lacing; spray
#: keeps its droplets close so motion blur streaks each one; bubbles are a loose cloud.
DIFFUSE_LOOKS = {
    "foam": {"points": 48, "size": 0.4, "spread": 4.0, "core": 0.5, "flatten": 0.3},
    "spray": {"points": 6, "size": 0.5, "spread": 1.5, "core": 1.0 / 3.0, "flatten": 1.0},
    "bubbles": {"points": 4, "size": 1.0, "spread": 3.0, "core": 1.0 / 3.0, "flatten": 1.0},
}


def points_per_particle(kind: str, density: float = 1.0) -> int:
    """Points drawn per particle of ``kind`` with ``density`` times the default count (>= 1)."""
    return max(1, round(DIFFUSE_LOOKS[kind]["points"] * density))


# Volume property feeding each modifier input through a driver.
_DRIVEN = (
    ("Frame Start", "frame_start"),
    ("Frame Duration", "frame_duration"),
    ("Frame Offset", "frame_offset"),
    ("Sequence Mode", "sequence_mode"),
)


def path_format(folder: str, merged: bool = False) -> str:
    """The modifier's "Path Format" value for ``folder`` (braces in the path are escaped)."""
    stem = "diffuse_merged_" if merged else "diffuse_"
    base = bpy.path.native_pathsep(str(folder)).rstrip("/\\")
    sep = "\\" if "\\" in base and "/" not in base else "/"
    if nodes.has_format_string():
        escaped = base.replace("{", "{{").replace("}", "}}")
        return f"{escaped}{sep}{stem}{{frame:04}}.ply"
    # Older Blender builds the padded number itself and appends ".ply".
    return f"{base}{sep}{stem}"


def _drive(obj: bpy.types.Object, modifier, volume: bpy.types.Volume) -> None:
    for socket_name, prop in _DRIVEN:
        path = nodes.modifier_input_path(modifier, socket_name)
        obj.driver_remove(path)
        fcurve = obj.driver_add(path)
        driver = fcurve.driver
        # SUM of one variable: evaluated natively, no Python expression (safe with auto-run off).
        driver.type = "SUM"
        var = driver.variables.new()
        var.name = "value"
        var.type = "SINGLE_PROP"
        var.targets[0].id_type = "VOLUME"
        var.targets[0].id = volume
        var.targets[0].data_path = prop


def add_diffuse_objects(
    collection: bpy.types.Collection,
    name: str,
    folder: str,
    volume_obj: bpy.types.Object,
    *,
    velocity_scale: float = 1.0,
    radius_scale: float = 1.0,
    density: float = 1.0,
    merged: bool = False,
    kinds=("foam", "spray", "bubbles"),
) -> dict[str, bpy.types.Object]:
    """Create one point object per diffuse type; returns ``{kind: object}``.

    ``volume_obj`` is the fluid's Volume object: the objects follow its sequence settings and
    are parented to it.  ``radius_scale`` multiplies each point's radius, ``density`` the
    number of points per particle of :data:`DIFFUSE_LOOKS`.
    """
    group = nodes.diffuse_group()
    # where a diffuse file is missing, the one before it holds, as the fluid's frames do
    fmt = path_format(str(sequence.contiguous_diffuse_folder(folder, merged)), merged)
    created = {}
    for kind, type_value in KINDS:
        if kind not in kinds:
            continue
        obj_name = f"{name} {kind.capitalize()}"
        mesh = bpy.data.meshes.new(obj_name)
        obj = bpy.data.objects.new(obj_name, mesh)
        collection.objects.link(obj)
        obj.parent = volume_obj
        mat = whitewater_materials.diffuse_material(kind, f"{name} {kind.capitalize()}")
        mesh.materials.append(mat)
        mod = obj.modifiers.new(MODIFIER, "NODES")
        mod.node_group = group
        look = DIFFUSE_LOOKS[kind]
        nodes.set_modifier_inputs(
            mod,
            Path_Format=fmt,
            Type=type_value,
            Material=mat,
            Velocity_Scale=float(velocity_scale),
            Radius_Scale=float(radius_scale * look["size"]),
            Points_per_Particle=points_per_particle(kind, density),
            Spread=float(look["spread"]),
            Core=float(look["core"]),
            Flatten=float(look["flatten"]),
        )
        if kind == "bubbles":
            # Air pockets in water cast no shadow (the material hides them from shadow rays
            # too; this spares Cycles the shader calls).
            obj.visible_shadow = False
        _drive(obj, mod, volume_obj.data)
        created[kind] = obj
    return created
