"""Floating and moving bodies in Blender: keys from ``bodies.json``, proxies, static boundary.

``sph2vdb bodies`` (or ``convert`` on input with floating particles) writes
``bodies.json``: for every rigid body, per source frame, a rotation and a
translation that carry the body's particles from their first-frame (rest)
positions to that frame's.  Here those transforms become ordinary object
keyframes (location + quaternion rotation), so

* any mesh the user models and textures for the body keeps its UV mapping, as
  it moves only by its object transform (Fig. 2d of the DualSPHysics-Blender paper, a wooden box);
* Cycles' native object motion blur works, as it reads the keyframes.

**Binding is relative.**  The bound object's placement at the scene frame that
shows the body's first output is taken as its rest pose ``M0``; at output ``i``
its world matrix becomes ``T_i @ T_0^-1 @ M0`` where ``T_i`` is the fitted
rigid transform.  So model the object where the body is at the first frame
(or snap it there with a proxy), then bind.  Rebinding is harmless: the first
key keeps the placement the object has there.

This module needs only Blender and numpy (no ``sph2vdb`` import): it runs
inside Blender's own Python.
"""

from __future__ import annotations

import os

import bpy
import numpy as np
from bpy.props import EnumProperty, StringProperty
from mathutils import Matrix, Vector

from .nodes import _math  # the add-on's one Math-node helper
from .output_layout import BODIES_FILE, BOUNDARY_FILE, InputError, number_of
from .output_layout import read_bodies as read_bodies_file

KEY_GROUP = "sph2vdb body"
_INTERPOLATION = {"CONSTANT": 0, "LINEAR": 1, "BEZIER": 2}


# --------------------------------------------------------------------------- reading


def read_bodies(path: str) -> dict:
    """Load ``bodies.json`` (a file or the output folder holding it).

    Returns
    -------
    dict
        The document: ``bodies`` is a list of dicts with ``mk``, ``name``,
        ``centroid``, ``bounds``, ``dp`` and ``frames`` (``number``, ``time``,
        ``rotation`` 3×3 row-major, ``translation``).

    Raises
    ------
    ValueError
        When the file is missing or is not a bodies file this add-on can read.
    """
    try:
        document = read_bodies_file(bpy.path.abspath(path))
    except InputError as exc:
        raise ValueError(str(exc)) from None
    if not document.get("bodies"):
        raise ValueError(f"{document['path']}: lists no bodies")
    return document


def find_body(document: dict, key) -> dict:
    """The body whose ``mk`` or ``name`` is ``key`` (an int, or a string of either)."""
    for body in document["bodies"]:
        if key == body.get("name") or str(key) == str(body.get("mk")):
            return body
    names = ", ".join(f"{b['name']} (mk {b.get('mk')})" for b in document["bodies"])
    raise ValueError(f"no body {key!r} in {document.get('path', BODIES_FILE)}; it has {names}")


def body_matrices(body: dict) -> list[Matrix]:
    """The rigid transforms of a body's frames as 4×4 world matrices (rest -> frame)."""
    matrices = []
    for frame in body["frames"]:
        m = Matrix.Identity(4)
        for row in range(3):
            for col in range(3):
                m[row][col] = frame["rotation"][row][col]
            m[row][3] = frame["translation"][row]
        matrices.append(m)
    return matrices


# --------------------------------------------------------------------------- frame mapping


def _fluid_volume(scene):
    """The importer's fluid Volume sequence, whose timing the bodies must follow, if any."""
    for obj in scene.objects:
        if obj.type == "VOLUME" and obj.data.is_sequence:
            if number_of(os.path.basename(obj.data.filepath)) is not None:
                return obj
    return None


def scene_frames(scene, numbers, first_frame: int | None = None) -> list[int]:
    """Scene frame of every source frame number.

    With ``first_frame`` the first output lands there and the rest follow by
    their number.  Otherwise the fluid Volume's sequence settings decide (file
    ``n`` shows at ``n + frame_start - 1 - frame_offset``), so bodies and fluid
    stay in step; without a Volume the first output lands on ``scene.frame_start``.
    """
    numbers = [int(n) for n in numbers]
    if first_frame is None:
        volume = _fluid_volume(scene)
        if volume is not None:
            vol = volume.data
            return [n + vol.frame_start - 1 - vol.frame_offset for n in numbers]
        first_frame = scene.frame_start
    return [int(first_frame) + n - numbers[0] for n in numbers]


# --------------------------------------------------------------------------- keyframes


def _ensure_curve(action, obj, data_path: str, index: int):
    """The F-Curve of ``data_path[index]`` for ``obj``, in the :data:`KEY_GROUP` channel group.

    Blender 5.0 takes the group as ``group_name``; 4.4-4.5 have no such parameter, so the
    curve is put into the group of the action's channel bag afterwards.
    """
    ensure = action.fcurve_ensure_for_datablock
    if "group_name" in type(action).bl_rna.functions["fcurve_ensure_for_datablock"].parameters:
        return ensure(obj, data_path, index=index, group_name=KEY_GROUP)
    curve = ensure(obj, data_path, index=index)
    if curve.group is None or curve.group.name != KEY_GROUP:
        bag = action.layers[0].strips[0].channelbag(obj.animation_data.action_slot)
        curve.group = bag.groups.get(KEY_GROUP) or bag.groups.new(KEY_GROUP)
    return curve


def _set_keys(action, obj, data_path: str, frames, values, interpolation: str) -> None:
    """Replace the keys of ``data_path`` (all components) by ``values`` (F, n) at ``frames``."""
    values = np.asarray(values, dtype=np.float64)
    for index in range(values.shape[1]):
        curve = _ensure_curve(action, obj, data_path, index)
        points = curve.keyframe_points
        points.clear()
        points.add(len(frames))
        co = np.empty((len(frames), 2))
        co[:, 0] = frames
        co[:, 1] = values[:, index]
        points.foreach_set("co", co.ravel())
        points.foreach_set("interpolation", [_INTERPOLATION[interpolation]] * len(frames))
        curve.update()


def bind_body(
    obj,
    body: dict,
    *,
    scene=None,
    first_frame: int | None = None,
    interpolation: str = "LINEAR",
) -> list[int]:
    """Keyframe ``obj`` so that it follows ``body``'s rigid motion.

    Parameters
    ----------
    obj : bpy.types.Object
        Any object; its placement at the body's first scene frame is its rest
        pose (see the module notes).  Parented objects work when the parent
        does not move.
    body : dict
        One entry of :func:`read_bodies`'s ``bodies``.
    scene : bpy.types.Scene, optional
        Default: the context scene.
    first_frame : int, optional
        Scene frame of the first output (default: see :func:`scene_frames`).
    interpolation : {"LINEAR", "BEZIER", "CONSTANT"}
        Between outputs.  LINEAR follows the solver's samples without overshoot.

    Returns
    -------
    list of int
        The scene frames keyed.
    """
    if interpolation not in _INTERPOLATION:
        raise ValueError(f"interpolation must be one of {tuple(_INTERPOLATION)}")
    scene = scene or bpy.context.scene
    frames = scene_frames(scene, [f["number"] for f in body["frames"]], first_frame)
    transforms = body_matrices(body)
    keep = scene.frame_current
    scene.frame_set(frames[0])
    rest = transforms[0].inverted() @ obj.matrix_world.copy()
    parent_world = (
        obj.parent.matrix_world @ obj.matrix_parent_inverse if obj.parent else Matrix.Identity(4)
    ).inverted()
    scene.frame_set(keep)

    obj.rotation_mode = "QUATERNION"
    locations, quaternions = [], []
    previous = None
    for transform in transforms:
        basis = parent_world @ transform @ rest
        location, rotation, _scale = basis.decompose()
        if previous is not None:
            rotation.make_compatible(previous)  # same hemisphere: no flip between keys
        previous = rotation
        locations.append(tuple(location))
        quaternions.append(tuple(rotation))

    data = obj.animation_data or obj.animation_data_create()
    if data.action is None:
        data.action = bpy.data.actions.new(f"{obj.name} body motion")
    _set_keys(data.action, obj, "location", frames, locations, interpolation)
    _set_keys(data.action, obj, "rotation_quaternion", frames, quaternions, interpolation)
    obj["sph2vdb_body"] = body.get("name", "")
    scene.frame_set(keep)
    return frames


# --------------------------------------------------------------------------- proxy mesh


def _node_material(name: str):
    """A new node-based material (5.0 gives materials a node tree from the start)."""
    material = bpy.data.materials.new(name)
    if material.node_tree is None:  # Blender before 5.0
        material.use_nodes = True
    return material


def wood_material(name: str = "SPH2VDB Wood", image: str | None = None):
    """A wood material mapped through the mesh's UVs (so it sticks to the moving body).

    Parameters
    ----------
    name : str
        Reused when a material of that name exists.
    image : str, optional
        An image file for the colour; default is a procedural grain (rings of a
        Wave texture, broken up by noise) with a matching bump.
    """
    material = bpy.data.materials.get(name)
    if material is not None:
        return material
    if image is not None and not os.path.isfile(bpy.path.abspath(image)):
        raise FileNotFoundError(f"wood texture {image!r} does not exist")
    material = _node_material(name)
    tree = material.node_tree
    nodes, links = tree.nodes, tree.links
    principled = nodes.get("Principled BSDF")
    principled.inputs["Roughness"].default_value = 0.55
    uv = nodes.new("ShaderNodeTexCoord")
    uv.location = (-1100, 0)
    if image is not None:
        texture = nodes.new("ShaderNodeTexImage")
        texture.image = bpy.data.images.load(bpy.path.abspath(image), check_existing=True)
        texture.location = (-500, 100)
        links.new(uv.outputs["UV"], texture.inputs["Vector"])
        links.new(texture.outputs["Color"], principled.inputs["Base Color"])
        return material
    mapping = nodes.new("ShaderNodeMapping")
    mapping.location = (-900, 0)
    mapping.inputs["Scale"].default_value = (1.0, 4.0, 1.0)  # long grain along u
    links.new(uv.outputs["UV"], mapping.inputs["Vector"])
    noise = nodes.new("ShaderNodeTexNoise")
    noise.location = (-700, 200)
    noise.inputs["Scale"].default_value = 3.0
    wave = nodes.new("ShaderNodeTexWave")
    wave.location = (-500, 0)
    wave.wave_type = "RINGS"
    wave.inputs["Scale"].default_value = 1.2
    wave.inputs["Distortion"].default_value = 8.0
    wave.inputs["Detail"].default_value = 4.0
    links.new(mapping.outputs["Vector"], noise.inputs["Vector"])
    links.new(mapping.outputs["Vector"], wave.inputs["Vector"])
    links.new(noise.outputs["Fac"], wave.inputs["Phase Offset"])
    ramp = nodes.new("ShaderNodeValToRGB")
    ramp.location = (-300, 100)
    ramp.color_ramp.elements[0].color = (0.20, 0.09, 0.03, 1.0)
    ramp.color_ramp.elements[1].color = (0.62, 0.38, 0.18, 1.0)
    links.new(wave.outputs["Fac"], ramp.inputs["Fac"])
    links.new(ramp.outputs["Color"], principled.inputs["Base Color"])
    bump = nodes.new("ShaderNodeBump")
    bump.location = (-200, -200)
    bump.inputs["Strength"].default_value = 0.15
    links.new(wave.outputs["Fac"], bump.inputs["Height"])
    links.new(bump.outputs["Normal"], principled.inputs["Normal"])
    return material


def _box_mesh(name: str, lo, hi):
    """A box mesh between corners ``lo`` and ``hi`` with one full 0–1 UV square per face."""
    x0, y0, z0 = lo
    x1, y1, z1 = hi
    vertices = [
        (x0, y0, z0), (x1, y0, z0), (x1, y1, z0), (x0, y1, z0),
        (x0, y0, z1), (x1, y0, z1), (x1, y1, z1), (x0, y1, z1),
    ]  # fmt: skip
    # Counter-clockwise seen from outside, so normals point out.
    faces = [(0, 3, 2, 1), (4, 5, 6, 7), (0, 1, 5, 4), (1, 2, 6, 5), (2, 3, 7, 6), (3, 0, 4, 7)]
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(vertices, [], faces)
    uv = mesh.uv_layers.new(name="UVMap")
    square = [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)]
    for polygon in mesh.polygons:
        for corner, loop in enumerate(polygon.loop_indices):
            uv.data[loop].uv = square[corner]
    mesh.update()
    return mesh


def create_proxy(body: dict, *, collection=None, material=None, name: str | None = None):
    """A textured box standing in for ``body``, placed where it is at its first frame (not keyed).

    The box spans the body's rest particle bounds grown by ``dp / 2`` on every
    side (particles sit half a spacing inside the solid's surface), with its
    origin at the rest centroid so it turns about its centre of mass.  It is
    moved by the first frame's transform: the identity, unless the frames were
    chosen from later in the run (the rest pose is the run's first output).
    """
    centroid = Vector(body["centroid"])
    half = 0.5 * float(body.get("dp") or 0.0)
    lo = Vector(body["bounds"]["min"]) - centroid - Vector((half, half, half))
    hi = Vector(body["bounds"]["max"]) - centroid + Vector((half, half, half))
    name = name or body.get("name", "body")
    obj = bpy.data.objects.new(name, _box_mesh(name, lo, hi))
    obj.matrix_world = body_matrices(body)[0] @ Matrix.Translation(centroid)
    obj.data.materials.append(material or wood_material())
    (collection or bpy.context.scene.collection).objects.link(obj)
    return obj


def add_body_proxies(path: str, *, scene=None, first_frame=None, collection=None) -> list:
    """Create and bind a wooden proxy box for every body in ``bodies.json``."""
    scene = scene or bpy.context.scene
    document = read_bodies(path)
    objects = []
    for body in document["bodies"]:
        obj = create_proxy(body, collection=collection or scene.collection)
        bind_body(obj, body, scene=scene, first_frame=first_frame)
        objects.append(obj)
    return objects


# --------------------------------------------------------------------------- static boundary


def _read_obj(path: str) -> list[tuple[str, list, list]]:
    """The objects of a Wavefront OBJ as (name, vertices, faces); faces index per object."""
    objects: list[tuple[str, list, list]] = []
    vertices: list = []
    with open(path, encoding="utf-8") as stream:
        lines = stream.read().splitlines()
    for raw in lines:
        parts = raw.split()
        if not parts or parts[0].startswith("#"):
            continue
        if parts[0] == "o":
            objects.append((" ".join(parts[1:]), [], []))
        elif parts[0] == "v":
            vertices.append(tuple(float(v) for v in parts[1:4]))
        elif parts[0] == "f":
            if not objects:
                objects.append(("boundary", [], []))
            objects[-1][2].append([int(p.split("/")[0]) - 1 for p in parts[1:]])
    # Rebase each object's faces onto its own vertices.
    result = []
    for name, _, faces in objects:
        used = sorted({i for face in faces for i in face})
        local = {g: i for i, g in enumerate(used)}
        result.append(
            (name, [vertices[i] for i in used], [[local[i] for i in face] for face in faces])
        )
    return result


def boundary_material(name: str = "SPH2VDB Boundary"):
    """A light concrete-grey material for obstacles (and tank walls shown in full)."""
    material = bpy.data.materials.get(name)
    if material is None:
        material = _node_material(name)
        principled = material.node_tree.nodes.get("Principled BSDF")
        principled.inputs["Base Color"].default_value = (0.60, 0.57, 0.52, 1.0)
        principled.inputs["Roughness"].default_value = 0.7
    return material


def _vector_math(tree, operation, a, b=None, x=0, y=0):
    """A Vector Math node fed from sockets or constant vectors; returns its first output."""
    node = tree.nodes.new("ShaderNodeVectorMath")
    node.operation = operation
    node.location = (x, y)
    for sock, value in zip(node.inputs, (a, b), strict=False):
        if value is None:
            continue
        if isinstance(value, tuple | list | Vector):
            sock.default_value = tuple(value)
        else:
            tree.links.new(value, sock)
    out = "Value" if operation == "DOT_PRODUCT" else "Vector"
    return node.outputs[out]


#: The tank's two tile colours: near white, as real tanks are, a shade apart so the tiles show.
TANK_TILE_COLORS = ((0.62, 0.68, 0.70, 1.0), (0.30, 0.38, 0.42, 1.0))


def tank_tile(lo, hi) -> float:
    """Edge of the tank's tiles (m): a tenth of its shorter horizontal side."""
    size = Vector(hi) - Vector(lo)
    return max(0.1 * min(size.x, size.y), 1e-4)


def cutaway_material(lo, hi, *, name: str = "SPH2VDB Tank", wall: float | None = None):
    """Tank walls that the camera sees through where they stand between it and the water.

    A shading point is cut away for camera rays when it lies within ``wall`` metres of one
    of the four vertical sides of the tank's box ``lo``..``hi`` and its face's plane has the
    camera on one side and the tank's centre on the other.  So the walls nearest the camera
    vanish while the far walls and the floor stay, from any camera position, whichever way
    the faces' normals point and whether the walls are thin outlines or thick voxel slabs.
    The side is the camera's, not the ray's: rays refracted or reflected by the water, and
    light bouncing in the tank, do not see the cut walls either (seen from inside, their
    unlit inner face darkened the water along them).  Shadow rays still see every wall, so
    the cut walls keep their shadows.

    Parameters
    ----------
    lo, hi : sequence of 3 floats
        World-space corners of the tank (its mesh is static).
    wall : float, optional
        Thickness of the shell treated as wall; default 8 % of the tank's shorter side.
    """
    lo, hi = Vector(lo), Vector(hi)
    size = hi - lo
    if wall is None:
        wall = 0.08 * max(min(size.x, size.y), 1e-6)
    material = _node_material(name)
    material["sph2vdb_cutaway"] = True
    tree = material.node_tree
    nodes, links = tree.nodes, tree.links
    principled = nodes.get("Principled BSDF")
    principled.name = principled.label = "Tank BSDF"
    principled.inputs["Roughness"].default_value = 0.6
    output = nodes.get("Material Output")
    output.location = (900, 0)

    geometry = nodes.new("ShaderNodeNewGeometry")
    geometry.location = (-1200, 0)
    # Pale tiles, as in a lab tank or a pool: the water tints them blue-green with depth and
    # bends their edges, which is how the eye tells clear water from glass or nothing.
    tiles = nodes.new("ShaderNodeTexChecker")
    tiles.name = tiles.label = "Tank Tiles"
    tiles.location = (-200, -200)
    tiles.inputs["Color1"].default_value = TANK_TILE_COLORS[0]
    tiles.inputs["Color2"].default_value = TANK_TILE_COLORS[1]
    tiles.inputs["Scale"].default_value = 1.0 / tank_tile(lo, hi)
    # A quarter tile off the grid, so a floor or wall lying on a tile edge is not speckled.
    shifted = _vector_math(
        tree, "ADD", geometry.outputs["Position"], (0.25 * tank_tile(lo, hi),) * 3, -400, -200
    )
    links.new(shifted, tiles.inputs["Vector"])
    links.new(tiles.outputs["Color"], principled.inputs["Base Color"])
    path = nodes.new("ShaderNodeLightPath")
    path.location = (-200, 400)
    position, normal = geometry.outputs["Position"], geometry.outputs["True Normal"]
    # Which side of the face's plane the camera and the tank's centre are on.  Camera Data's
    # view vector is the direction from the camera to the shading point, for any ray.
    camera = nodes.new("ShaderNodeCameraData")
    camera.location = (-1400, 300)
    to_point = nodes.new("ShaderNodeVectorTransform")
    to_point.name = to_point.label = "Camera To World"
    to_point.location = (-1200, 300)
    to_point.vector_type = "VECTOR"
    to_point.convert_from, to_point.convert_to = "CAMERA", "WORLD"
    links.new(camera.outputs["View Vector"], to_point.inputs["Vector"])
    viewer = _vector_math(tree, "DOT_PRODUCT", normal, to_point.outputs["Vector"], -900, 200)
    to_centre = _vector_math(tree, "SUBTRACT", tuple(0.5 * (lo + hi)), position, -1000, 0)
    centre = _vector_math(tree, "DOT_PRODUCT", normal, to_centre, -800, 0)
    # ``viewer`` points from the camera to the point: the camera is across the plane from the
    # centre when both dot products have the same sign.
    opposite = _math(
        tree, "GREATER_THAN", _math(tree, "MULTIPLY", viewer, centre, -600, 100), 0.0, -400, 100
    )
    # Near a vertical side: distance to the box's x or y sides below ``wall``.
    separate = nodes.new("ShaderNodeSeparateXYZ")
    separate.location = (-1000, -300)
    links.new(position, separate.inputs[0])
    near = None
    for i, axis in enumerate("XY"):
        coordinate = separate.outputs[axis]
        to_lo = _math(tree, "SUBTRACT", coordinate, float(lo[i]), -800, -300 - 200 * i)
        to_hi = _math(tree, "SUBTRACT", float(hi[i]), coordinate, -800, -400 - 200 * i)
        gap = _math(tree, "MINIMUM", to_lo, to_hi, -600, -300 - 200 * i)
        side = _math(tree, "LESS_THAN", gap, float(wall), -400, -300 - 200 * i)
        near = side if near is None else _math(tree, "MAXIMUM", near, side, -200, -400)
    unshadowing = _math(tree, "SUBTRACT", 1.0, path.outputs["Is Shadow Ray"], 0, 300)
    cut = _math(
        tree, "MULTIPLY", _math(tree, "MULTIPLY", opposite, near, 0, 0), unshadowing, 200, 200
    )
    cut.node.name = cut.node.label = "Cutaway"
    clear = nodes.new("ShaderNodeBsdfTransparent")
    clear.location = (300, -200)
    mix = nodes.new("ShaderNodeMixShader")
    mix.name = mix.label = "Cutaway Mix"
    mix.location = (600, 0)
    links.new(cut, mix.inputs[0])
    links.new(principled.outputs[0], mix.inputs[1])
    links.new(clear.outputs[0], mix.inputs[2])
    links.new(mix.outputs[0], output.inputs["Surface"])
    return material


def _box_of(vertices) -> tuple[Vector, Vector]:
    points = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    return Vector(points.min(axis=0)), Vector(points.max(axis=0))


def is_container(lo, hi, fluid_bounds, band: float = 0.0) -> bool:
    """Whether a boundary object with box ``lo``..``hi`` is the tank holding the fluid.

    True when the fluid's horizontal centre lies inside the object's horizontal extent and
    the fluid is no wider than the object.  The fluid's box includes the level set's narrow
    band, ``band`` wide on each side (world units), so the fluid may exceed the object by
    twice that, or by 10 % where the band is not known.
    """
    if fluid_bounds is None:
        return False
    flo, fhi = Vector(fluid_bounds[0]), Vector(fluid_bounds[1])
    centre = 0.5 * (flo + fhi)
    for i in range(2):
        extent = hi[i] - lo[i]
        allowed = max(1.1 * extent, extent + 2.0 * band) + 1e-9
        if not lo[i] <= centre[i] <= hi[i] or (fhi[i] - flo[i]) > allowed:
            return False
        if extent < 0.5 * (fhi[i] - flo[i]):
            return False
    return True


def import_boundary(
    path: str,
    *,
    collection=None,
    material=None,
    fluid_bounds=None,
    band: float = 0.0,
    cutaway: bool = True,
) -> list:
    """Import ``boundary.obj`` (the static tank and obstacles) as one mesh object per Mk.

    Parameters
    ----------
    path : str
        The OBJ, or the output folder holding ``boundary.obj``.
    collection : bpy.types.Collection, optional
        Where the objects go (default: the scene's collection).
    material : bpy.types.Material, optional
        For every object (default :func:`boundary_material`, and, with ``cutaway``, a
        :func:`cutaway_material` on the tank).
    fluid_bounds : (min, max), optional
        The fluid's world box; an object around it is the tank (:func:`is_container`),
        tagged ``sph2vdb_role = "TANK"`` (obstacles are ``"BOUNDARY"``).
    band : float
        Width of the narrow band the fluid's box includes on each side (world units).
    cutaway : bool
        Let the camera see through the tank walls between it and the water.

    Raises
    ------
    FileNotFoundError
        When there is no boundary file.
    """
    path = bpy.path.abspath(path)
    if os.path.isdir(path):
        path = os.path.join(path, BOUNDARY_FILE)
    if not os.path.isfile(path):
        raise FileNotFoundError(f"{path}: no boundary mesh (sph2vdb bodies writes it)")
    collection = collection or bpy.context.scene.collection
    plain = material or boundary_material()
    objects = []
    for name, vertices, faces in _read_obj(path):
        mesh = bpy.data.meshes.new(name)
        mesh.from_pydata(vertices, [], faces)
        mesh.update()
        tank = bool(vertices) and is_container(*_box_of(vertices), fluid_bounds, band)
        if tank and cutaway and material is None:
            mesh.materials.append(cutaway_material(*_box_of(vertices), name=f"{name} Tank"))
        else:
            mesh.materials.append(plain)
        obj = bpy.data.objects.new(name, mesh)
        obj["sph2vdb_role"] = "TANK" if tank else "BOUNDARY"
        collection.objects.link(obj)
        objects.append(obj)
    return objects


# --------------------------------------------------------------------------- UI


_ENUM_CACHE: list = []  # Blender needs dynamic enum strings kept alive by Python


def _body_items(self, context):
    """Enum items for the bodies in the chosen file (a placeholder when it cannot be read)."""
    try:
        document = read_bodies(self.filepath)
        items = [
            (b["name"], f"{b['name']} (mk {b.get('mk')})", f"{b.get('count', '?')} particles")
            for b in document["bodies"]
        ]
    except ValueError:
        items = [("NONE", f"(no {BODIES_FILE})", "")]
    _ENUM_CACHE[:] = items
    return _ENUM_CACHE


class SPH2VDB_OT_bind_body(bpy.types.Operator):
    """Keyframe an object to follow a body; its placement at the first frame is the rest pose"""

    bl_idname = "sph2vdb.bind_body"
    bl_label = "Bind Body to Object"
    bl_options = {"REGISTER", "UNDO"}

    filepath: StringProperty(name=BODIES_FILE, subtype="FILE_PATH", default="//" + BODIES_FILE)
    body: EnumProperty(name="Body", items=_body_items)
    target: StringProperty(name="Object", description="Object to move (default: the active one)")
    interpolation: EnumProperty(
        name="Interpolation",
        items=[("LINEAR", "Linear", ""), ("BEZIER", "Bezier", ""), ("CONSTANT", "Constant", "")],
        default="LINEAR",
    )

    def invoke(self, context, event):
        if not self.target and context.active_object:
            self.target = context.active_object.name
        return context.window_manager.invoke_props_dialog(self)

    def draw(self, context):
        layout = self.layout
        layout.prop(self, "filepath")
        layout.prop(self, "body")
        layout.prop_search(self, "target", context.scene, "objects")
        layout.prop(self, "interpolation")

    def execute(self, context):
        obj = context.scene.objects.get(self.target) if self.target else context.active_object
        if obj is None:
            self.report({"ERROR"}, "choose an object to bind")
            return {"CANCELLED"}
        try:
            body = find_body(read_bodies(self.filepath), self.body)
            frames = bind_body(obj, body, scene=context.scene, interpolation=self.interpolation)
        except ValueError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        self.report({"INFO"}, f"{obj.name} follows {body['name']}: {len(frames)} keys")
        return {"FINISHED"}


class SPH2VDB_OT_add_body_proxies(bpy.types.Operator):
    """Add a wooden box for every body of bodies.json, keyed to its motion"""

    bl_idname = "sph2vdb.add_body_proxies"
    bl_label = "Add Body Proxies"
    bl_options = {"REGISTER", "UNDO"}

    filepath: StringProperty(name=BODIES_FILE, subtype="FILE_PATH", default="//" + BODIES_FILE)

    def execute(self, context):
        try:
            objects = add_body_proxies(self.filepath, scene=context.scene)
        except ValueError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        self.report({"INFO"}, f"added {len(objects)} body proxies")
        return {"FINISHED"}


class SPH2VDB_OT_import_boundary(bpy.types.Operator):
    """Import the static boundary (tank, obstacles) from boundary.obj"""

    bl_idname = "sph2vdb.import_boundary"
    bl_label = "Import Static Boundary"
    bl_options = {"REGISTER", "UNDO"}

    filepath: StringProperty(name="boundary.obj", subtype="FILE_PATH", default="//boundary.obj")

    def execute(self, context):
        try:
            objects = import_boundary(self.filepath, collection=context.scene.collection)
        except (FileNotFoundError, ValueError) as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        self.report({"INFO"}, f"imported {len(objects)} boundary objects")
        return {"FINISHED"}


class SPH2VDB_PT_bodies(bpy.types.Panel):
    """Sidebar section for floating/moving bodies and the static boundary."""

    bl_label = "Bodies"
    bl_idname = "SPH2VDB_PT_bodies"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "sph2vdb"

    def draw(self, context):
        column = self.layout.column(align=True)
        column.operator(SPH2VDB_OT_add_body_proxies.bl_idname, icon="MESH_CUBE")
        column.operator(SPH2VDB_OT_bind_body.bl_idname, icon="CON_CHILDOF")
        column.operator(SPH2VDB_OT_import_boundary.bl_idname, icon="MOD_BUILD")
        obj = context.active_object
        if obj is not None and obj.get("sph2vdb_body"):
            self.layout.label(text=f"{obj.name} follows {obj['sph2vdb_body']}")


classes = (
    SPH2VDB_OT_bind_body,
    SPH2VDB_OT_add_body_proxies,
    SPH2VDB_OT_import_boundary,
    SPH2VDB_PT_bodies,
)


def register():
    """Register the operators and the panel."""
    for cls in classes:
        bpy.utils.register_class(cls)


def unregister():
    """Unregister in reverse order."""
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
