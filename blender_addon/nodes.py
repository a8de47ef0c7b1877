"""Geometry Nodes groups built by the add-on.

Two groups, each an ordinary node tree users can open and edit:

``SPH2VDB Surface``
    Meshes the ``surface`` level set of a Volume object (Get Named Grid -> optional SDF smoothing
    -> Grid to Mesh) and stores a point attribute ``velocity`` sampled from the ``velocity`` grid,
    which Cycles uses for motion blur.  Needs Blender 5.0's grid nodes; see :func:`has_grid_nodes`.
``SPH2VDB Diffuse Points``
    Loads ``diffuse_NNNN.ply`` for the current scene frame with an Import PLY node whose path is
    built from the frame, keeps one particle type, and turns the vertices into points with the
    file's ``radius`` and a ``velocity`` attribute; each particle can become a cloud of jittered
    points (seeded by the particle's ``id``, so a cloud travels with its particle from frame to
    frame instead of flickering).  The frame-to-file mapping mirrors a Volume
    sequence (start, duration, offset, mode), so no frame-change handler is needed.

The groups are rebuilt when missing and reused otherwise; a custom property records the
layout version so an old tree from an earlier add-on version is rebuilt instead of reused.
"""

from __future__ import annotations

import bpy

SURFACE_GROUP = "SPH2VDB Surface"
DIFFUSE_GROUP = "SPH2VDB Diffuse Points"
_VERSION_KEY = "sph2vdb_layout"
_SURFACE_VERSION = 1
_DIFFUSE_VERSION = 4

#: Volume sequence modes in the order of their enum values (used by drivers and Index Switch).
SEQUENCE_MODES = ("CLIP", "EXTEND", "REPEAT", "PING_PONG")


def has_grid_nodes() -> bool:
    """True when Geometry Nodes can read volume grids (Blender 5.0 and later)."""
    return bpy.app.version >= (5, 0, 0) and hasattr(bpy.types, "GeometryNodeGridToMesh")


def has_format_string() -> bool:
    """True when Geometry Nodes has a Format String node (Blender 4.5 and later)."""
    return hasattr(bpy.types, "FunctionNodeFormatString")


def has_import_ply_node() -> bool:
    """True when Geometry Nodes has an Import PLY node (Blender 4.3 and later)."""
    return hasattr(bpy.types, "GeometryNodeImportPLY")


# --------------------------------------------------------------------------------------------
# small helpers


def _new_group(name: str, version: int) -> bpy.types.NodeTree:
    """Return an empty group called ``name``, replacing an outdated one of that name."""
    old = bpy.data.node_groups.get(name)
    if old is not None:
        bpy.data.node_groups.remove(old)
    tree = bpy.data.node_groups.new(name, "GeometryNodeTree")
    tree[_VERSION_KEY] = version
    return tree


def _current(name: str, version: int) -> bpy.types.NodeTree | None:
    tree = bpy.data.node_groups.get(name)
    if tree is not None and tree.get(_VERSION_KEY) == version:
        return tree
    return None


def _socket(tree, name, kind, *, out=False, default=None, lo=None, hi=None, description=""):
    sock = tree.interface.new_socket(
        name, in_out="OUTPUT" if out else "INPUT", socket_type=f"NodeSocket{kind}"
    )
    if description:
        sock.description = description
    if default is not None:
        sock.default_value = default
    if lo is not None:
        sock.min_value = lo
    if hi is not None:
        sock.max_value = hi
    return sock


def _node(tree, kind, x, y, label="", **props):
    node = tree.nodes.new(kind)
    node.location = (x, y)
    if label:
        node.label = label
        node.name = label
    for key, value in props.items():
        setattr(node, key, value)
    return node


def _math(tree, op, a, b=None, x=0, y=0, label="", c=None):
    """A float Math node fed from sockets or constants; returns its output socket."""
    node = _node(tree, "ShaderNodeMath", x, y, label, operation=op)
    for sock, value in zip(node.inputs, (a, b, c), strict=False):
        if value is None:
            continue
        if isinstance(value, int | float):
            sock.default_value = value
        else:
            tree.links.new(value, sock)
    return node.outputs[0]


# --------------------------------------------------------------------------------------------
# surface


def surface_group() -> bpy.types.NodeTree:
    """Return the ``SPH2VDB Surface`` group, building it if needed (Blender 5.0+)."""
    tree = _current(SURFACE_GROUP, _SURFACE_VERSION)
    if tree is not None:
        return tree
    if not has_grid_nodes():
        raise RuntimeError("the surface node group needs Blender 5.0's grid nodes")
    tree = _new_group(SURFACE_GROUP, _SURFACE_VERSION)
    _socket(tree, "Geometry", "Geometry", out=True)
    _socket(tree, "Volume", "Object", description="Volume object holding the VDB sequence")
    _socket(tree, "Surface Grid", "String", default="surface")
    _socket(tree, "Velocity Grid", "String", default="velocity")
    _socket(
        tree,
        "Threshold",
        "Float",
        default=0.0,
        description="Level-set value of the surface, in metres (negative shrinks)",
    )
    _socket(
        tree,
        "Adaptivity",
        "Float",
        default=0.0,
        lo=0.0,
        hi=1.0,
        description="Merge flat regions into fewer polygons",
    )
    _socket(
        tree,
        "Mean Iterations",
        "Int",
        default=0,
        lo=0,
        hi=20,
        description="Mean-filter smoothing passes of the level set (0 = off)",
    )
    _socket(tree, "Mean Width", "Int", default=1, lo=1, hi=5)
    _socket(
        tree,
        "Laplacian Iterations",
        "Int",
        default=0,
        lo=0,
        hi=20,
        description="Mean-curvature smoothing passes of the level set (0 = off)",
    )
    _socket(
        tree,
        "Velocity Scale",
        "Float",
        default=1.0,
        description="Multiplies the stored velocity (motion-blur length)",
    )
    _socket(tree, "Shade Smooth", "Bool", default=True)
    _socket(tree, "Material", "Material")

    links = tree.links
    gin = _node(tree, "NodeGroupInput", -1200, 0)
    gout = _node(tree, "NodeGroupOutput", 900, 0)
    info = _node(
        tree, "GeometryNodeObjectInfo", -1000, 100, "Volume Info", transform_space="RELATIVE"
    )
    links.new(gin.outputs["Volume"], info.inputs["Object"])

    level = _node(tree, "GeometryNodeGetNamedGrid", -800, 200, "Get Surface", data_type="FLOAT")
    links.new(info.outputs["Geometry"], level.inputs["Volume"])
    links.new(gin.outputs["Surface Grid"], level.inputs["Name"])

    mean = _node(tree, "GeometryNodeSDFGridMean", -600, 200, "Mean Smoothing")
    links.new(level.outputs["Grid"], mean.inputs["Grid"])
    links.new(gin.outputs["Mean Width"], mean.inputs["Width"])
    links.new(gin.outputs["Mean Iterations"], mean.inputs["Iterations"])
    lap = _node(tree, "GeometryNodeSDFGridLaplacian", -400, 200, "Laplacian Smoothing")
    links.new(mean.outputs["Grid"], lap.inputs["Grid"])
    links.new(gin.outputs["Laplacian Iterations"], lap.inputs["Iterations"])

    mesh = _node(tree, "GeometryNodeGridToMesh", -200, 200, "Grid to Mesh")
    links.new(lap.outputs["Grid"], mesh.inputs["Grid"])
    links.new(gin.outputs["Threshold"], mesh.inputs["Threshold"])
    links.new(gin.outputs["Adaptivity"], mesh.inputs["Adaptivity"])

    smooth = _node(tree, "GeometryNodeSetShadeSmooth", 0, 200, "Shade Smooth")
    links.new(mesh.outputs["Mesh"], smooth.inputs["Mesh"])
    links.new(gin.outputs["Shade Smooth"], smooth.inputs["Shade Smooth"])

    vgrid = _node(tree, "GeometryNodeGetNamedGrid", -800, -150, "Get Velocity", data_type="VECTOR")
    links.new(info.outputs["Geometry"], vgrid.inputs["Volume"])
    links.new(gin.outputs["Velocity Grid"], vgrid.inputs["Name"])
    pos = _node(tree, "GeometryNodeInputPosition", -400, -300)
    sample = _node(
        tree, "GeometryNodeSampleGrid", -200, -150, "Sample Velocity", data_type="VECTOR"
    )
    links.new(vgrid.outputs["Grid"], sample.inputs["Grid"])
    links.new(pos.outputs["Position"], sample.inputs["Position"])
    scale = _node(tree, "ShaderNodeVectorMath", 0, -150, "Scale Velocity", operation="SCALE")
    links.new(sample.outputs[0], scale.inputs[0])
    links.new(gin.outputs["Velocity Scale"], scale.inputs["Scale"])

    store = _node(
        tree,
        "GeometryNodeStoreNamedAttribute",
        250,
        100,
        "Store Velocity",
        data_type="FLOAT_VECTOR",
        domain="POINT",
    )
    store.inputs["Name"].default_value = "velocity"
    links.new(smooth.outputs["Mesh"], store.inputs["Geometry"])
    links.new(scale.outputs["Vector"], store.inputs["Value"])

    mat = _node(tree, "GeometryNodeSetMaterial", 500, 100, "Set Material")
    links.new(store.outputs["Geometry"], mat.inputs["Geometry"])
    links.new(gin.outputs["Material"], mat.inputs["Material"])
    links.new(mat.outputs["Geometry"], gout.inputs["Geometry"])
    return tree


# --------------------------------------------------------------------------------------------
# diffuse points


def _sequence_frame(tree, gin, x, y):
    """Nodes mapping the scene frame to a file number exactly as a Volume sequence does.

    Returns ``(file_number, visible)`` sockets: ``visible`` is False outside a CLIP range.
    """
    links = tree.links
    time = _node(tree, "GeometryNodeInputSceneTime", x, y)
    # Position in the sequence, 1-based: scene frame - start + 1.
    rel = _math(
        tree,
        "ADD",
        _math(tree, "SUBTRACT", time.outputs["Frame"], gin.outputs["Frame Start"], x + 200, y),
        1.0,
        x + 400,
        y,
    )
    dur = _math(tree, "MAXIMUM", gin.outputs["Frame Duration"], 1.0, x + 200, y - 200)
    # EXTEND: clamp to [1, duration].
    extend = _math(
        tree, "MINIMUM", _math(tree, "MAXIMUM", rel, 1.0, x + 600, y - 100), dur, x + 800, y - 100
    )
    # REPEAT: wrap into [1, duration].
    rel0 = _math(tree, "SUBTRACT", rel, 1.0, x + 600, y - 300)
    repeat = _math(
        tree,
        "ADD",
        _math(tree, "FLOORED_MODULO", rel0, dur, x + 800, y - 300),
        1.0,
        x + 1000,
        y - 300,
    )
    # PING_PONG: m = (rel-1) mod 2(d-1); file = m - 2*max(m-(d-1), 0) + 1.
    d1 = _math(tree, "SUBTRACT", dur, 1.0, x + 400, y - 500)
    period = _math(
        tree, "MAXIMUM", _math(tree, "MULTIPLY", d1, 2.0, x + 600, y - 500), 1.0, x + 800, y - 500
    )
    m = _math(tree, "FLOORED_MODULO", rel0, period, x + 1000, y - 500)
    excess = _math(
        tree, "MAXIMUM", _math(tree, "SUBTRACT", m, d1, x + 1200, y - 550), 0.0, x + 1400, y - 550
    )
    pingpong = _math(
        tree,
        "ADD",
        _math(
            tree,
            "SUBTRACT",
            m,
            _math(tree, "MULTIPLY", excess, 2.0, x + 1600, y - 550),
            x + 1800,
            y - 500,
        ),
        1.0,
        x + 2000,
        y - 500,
    )

    pick = _node(tree, "GeometryNodeIndexSwitch", x + 2200, y, "Sequence Mode", data_type="FLOAT")
    while len(pick.index_switch_items) < len(SEQUENCE_MODES):
        pick.index_switch_items.new()
    links.new(gin.outputs["Sequence Mode"], pick.inputs["Index"])
    for i, sock in enumerate((rel, extend, repeat, pingpong)):
        links.new(sock, pick.inputs[i + 1])
    number = _math(
        tree, "ADD", pick.outputs[0], gin.outputs["Frame Offset"], x + 2400, y, "File Number"
    )

    # Visible unless CLIP mode and outside [1, duration], or the sequence is empty.
    inside = _math(
        tree,
        "MULTIPLY",
        _math(tree, "GREATER_THAN", rel, 0.5, x + 600, y + 200),
        _math(
            tree,
            "LESS_THAN",
            rel,
            _math(tree, "ADD", gin.outputs["Frame Duration"], 0.5, x + 400, y + 300),
            x + 600,
            y + 300,
        ),
        x + 800,
        y + 250,
    )
    not_clip = _math(tree, "GREATER_THAN", gin.outputs["Sequence Mode"], 0.5, x + 800, y + 400)
    has_frames = _math(tree, "GREATER_THAN", gin.outputs["Frame Duration"], 0.5, x + 800, y + 500)
    visible = _math(
        tree,
        "MULTIPLY",
        _math(tree, "MAXIMUM", inside, not_clip, x + 1000, y + 300),
        has_frames,
        x + 1200,
        y + 350,
        "Visible",
    )
    return number, visible


def _frame_path(tree, gin, number, x, y):
    """A string socket with the PLY path for ``number`` (Format String from 4.5, else padding)."""
    links = tree.links
    if has_format_string():
        fmt = _node(tree, "FunctionNodeFormatString", x, y, "File Path")
        fmt.format_items.new("INT", "frame")
        links.new(gin.outputs["Path Format"], fmt.inputs["Format"])
        links.new(number, fmt.inputs[1])
        return fmt.outputs["String"]
    # Older Blender: prefix + zero padding + number + ".ply" (pattern is the prefix here).
    text = _node(tree, "FunctionNodeValueToString", x, y - 100)
    links.new(number, text.inputs["Value"])
    pad = None
    for limit, zeros in ((1000, "0"), (100, "00"), (10, "000")):
        step = _node(tree, "GeometryNodeSwitch", x - 200, y + 100, input_type="STRING")
        step.inputs["True"].default_value = zeros
        if pad is None:
            step.inputs["False"].default_value = ""
        else:
            links.new(pad.outputs[0], step.inputs["False"])
        links.new(
            _math(tree, "LESS_THAN", number, float(limit), x - 400, y + 100), step.inputs["Switch"]
        )
        pad = step
    join = _node(tree, "GeometryNodeStringJoin", x + 200, y)
    suffix = _node(tree, "FunctionNodeInputString", x, y - 250, string=".ply")
    # A multi-input socket lists its newest link first: link the parts last to first.
    for part in (
        suffix.outputs[0],
        text.outputs["String"],
        pad.outputs[0],
        gin.outputs["Path Format"],
    ):
        links.new(part, join.inputs["Strings"])
    return join.outputs["String"]


def diffuse_group() -> bpy.types.NodeTree:
    """Return the ``SPH2VDB Diffuse Points`` group, building it if needed (Blender 4.3+)."""
    tree = _current(DIFFUSE_GROUP, _DIFFUSE_VERSION)
    if tree is not None and tree.get("sph2vdb_format_string", True) == has_format_string():
        return tree
    if not has_import_ply_node():
        raise RuntimeError("the diffuse points node group needs the Import PLY node")
    tree = _new_group(DIFFUSE_GROUP, _DIFFUSE_VERSION)
    # The path input means a format ("…{frame:04}.ply") or, before 4.5, a prefix.
    tree["sph2vdb_format_string"] = has_format_string()
    _socket(tree, "Geometry", "Geometry", out=True)
    _socket(
        tree,
        "Path Format",
        "String",
        default="//diffuse_{frame:04}.ply",
        description="File path with {frame:04} where the file number goes (before "
        "Blender 4.5: the path up to the number)",
    )
    _socket(tree, "Frame Start", "Int", default=1)
    _socket(tree, "Frame Duration", "Int", default=1, lo=0)
    _socket(tree, "Frame Offset", "Int", default=0)
    _socket(
        tree,
        "Sequence Mode",
        "Int",
        default=0,
        lo=0,
        hi=3,
        description="0 clip, 1 extend, 2 repeat, 3 ping-pong (as the Volume sequence)",
    )
    _socket(
        tree,
        "Type",
        "Int",
        default=-1,
        lo=-1,
        hi=2,
        description="Particle type kept: 0 spray, 1 foam, 2 bubble, -1 all",
    )
    _socket(
        tree,
        "Radius Scale",
        "Float",
        default=1.0,
        lo=0.0,
        description="Render radius of each point relative to the radius in the file",
    )
    _socket(
        tree,
        "Points per Particle",
        "Int",
        default=1,
        lo=1,
        hi=256,
        description="Jittered points drawn for each diffuse particle",
    )
    _socket(
        tree,
        "Spread",
        "Float",
        default=0.0,
        lo=0.0,
        description="Radius of each particle's cloud of points, in file radii",
    )
    _socket(
        tree,
        "Core",
        "Float",
        default=1.0 / 3.0,
        lo=0.05,
        hi=1.0,
        description="Exponent of the points' distance from the particle: 1/3 fills the "
        "ball evenly, larger values crowd the centre",
    )
    _socket(
        tree,
        "Flatten",
        "Float",
        default=1.0,
        lo=0.0,
        hi=1.0,
        description="Vertical extent of the cloud relative to its width (foam lies flat)",
    )
    _socket(tree, "Velocity Scale", "Float", default=1.0)
    _socket(tree, "Material", "Material")

    links = tree.links
    gin = _node(tree, "NodeGroupInput", -1400, 0)
    gout = _node(tree, "NodeGroupOutput", 3600, 0)
    number, visible = _sequence_frame(tree, gin, -1200, 600)
    path = _frame_path(tree, gin, number, 1400, 600)

    ply = _node(tree, "GeometryNodeImportPLY", 1700, 300, "Import PLY")
    links.new(path, ply.inputs["Path"])
    # Only read a file when the frame is inside the sequence; the Switch is lazy.
    gate = _node(tree, "GeometryNodeSwitch", 1900, 300, "In Sequence", input_type="GEOMETRY")
    links.new(visible, gate.inputs["Switch"])
    links.new(ply.outputs["Mesh"], gate.inputs["True"])

    # Drop the other types: delete where Type >= 0 and type != Type.
    ptype = _node(tree, "GeometryNodeInputNamedAttribute", 1700, -100, data_type="FLOAT")
    ptype.inputs["Name"].default_value = "type"
    # COMPARE is 1 within the epsilon; types are whole numbers, so 0.25 is safe.
    same = _math(
        tree, "COMPARE", ptype.outputs["Attribute"], gin.outputs["Type"], 1900, -100, c=0.25
    )
    differs = _math(tree, "SUBTRACT", 1.0, same, 2100, -100)
    filtering = _math(tree, "GREATER_THAN", gin.outputs["Type"], -0.5, 1900, -250)
    drop = _math(tree, "MULTIPLY", differs, filtering, 2300, -150, "Other Types")
    delete = _node(tree, "GeometryNodeDeleteGeometry", 2500, 300, "Keep Type", domain="POINT")
    links.new(gate.outputs[0], delete.inputs["Geometry"])
    links.new(drop, delete.inputs["Selection"])

    radius = _node(tree, "GeometryNodeInputNamedAttribute", 2300, -300, data_type="FLOAT")
    radius.inputs["Name"].default_value = "radius"
    scaled = _math(
        tree, "MULTIPLY", radius.outputs["Attribute"], gin.outputs["Radius Scale"], 2500, -300
    )
    cloud = _jittered_cloud(
        tree, gin, delete.outputs["Geometry"], radius.outputs["Attribute"], 2500, 700
    )
    points = _node(tree, "GeometryNodeMeshToPoints", 2700, 300, "Mesh to Points", mode="VERTICES")
    links.new(cloud, points.inputs["Mesh"])
    links.new(scaled, points.inputs["Radius"])

    combine = _node(tree, "ShaderNodeCombineXYZ", 2700, -100)
    for axis in "xyz":
        comp = _node(tree, "GeometryNodeInputNamedAttribute", 2500, -500, data_type="FLOAT")
        comp.inputs["Name"].default_value = f"v{axis}"
        links.new(comp.outputs["Attribute"], combine.inputs[axis.upper()])
    vscale = _node(tree, "ShaderNodeVectorMath", 2900, -100, operation="SCALE")
    links.new(combine.outputs[0], vscale.inputs[0])
    links.new(gin.outputs["Velocity Scale"], vscale.inputs["Scale"])
    store = _node(
        tree,
        "GeometryNodeStoreNamedAttribute",
        3100,
        300,
        "Store Velocity",
        data_type="FLOAT_VECTOR",
        domain="POINT",
    )
    store.inputs["Name"].default_value = "velocity"
    links.new(points.outputs["Points"], store.inputs["Geometry"])
    links.new(vscale.outputs["Vector"], store.inputs["Value"])

    mat = _node(tree, "GeometryNodeSetMaterial", 3350, 300, "Set Material")
    links.new(store.outputs["Geometry"], mat.inputs["Geometry"])
    links.new(gin.outputs["Material"], mat.inputs["Material"])
    links.new(mat.outputs["Geometry"], gout.inputs["Geometry"])
    return tree


def _random(tree, data_type, lo, hi, ident, seed, x, y):
    """A Random Value node of ``data_type`` between ``lo`` and ``hi``; returns its output."""
    node = _node(tree, "FunctionNodeRandomValue", x, y, data_type=data_type)
    # Min/Max exist once per data type; only the pair of the chosen type is enabled.
    live = [s for s in node.inputs if s.enabled]
    named = {s.name: s for s in live}
    named["Min"].default_value = lo
    named["Max"].default_value = hi
    tree.links.new(ident, named["ID"])
    tree.links.new(seed, named["Seed"])
    return next(s for s in node.outputs if s.enabled)


def _jittered_cloud(tree, gin, geometry, radius, x, y):
    """``Points per Particle`` copies of each vertex, spread in a (flattened) ball, densest at
    its centre.

    The random numbers are keyed by the particle's ``id`` and the copy's index, so the same
    particle gets the same cloud in every frame: the cloud moves with it and does not flicker.
    """
    links = tree.links
    dup = _node(tree, "GeometryNodeDuplicateElements", x, y, "Points per Particle", domain="POINT")
    links.new(geometry, dup.inputs["Geometry"])
    links.new(gin.outputs["Points per Particle"], dup.inputs["Amount"])
    ident = _node(tree, "GeometryNodeInputNamedAttribute", x, y - 200, data_type="INT")
    ident.inputs["Name"].default_value = "id"
    copy = dup.outputs["Duplicate Index"]
    # Two seeds per copy: one for the direction, one for the distance.
    seed_dir = _math(tree, "MULTIPLY", copy, 2.0, x + 200, y - 300)
    seed_len = _math(tree, "ADD", seed_dir, 1.0, x + 400, y - 300)
    direction = _random(
        tree,
        "FLOAT_VECTOR",
        (-1.0, -1.0, -1.0),
        (1.0, 1.0, 1.0),
        ident.outputs["Attribute"],
        seed_dir,
        x + 400,
        y - 100,
    )
    unit = _node(tree, "ShaderNodeVectorMath", x + 600, y - 100, operation="NORMALIZE")
    links.new(direction, unit.inputs[0])
    # The distance is a uniform number to the power "Core": 1/3 fills the ball evenly, 1/2
    # is denser at the centre, so the clouds fray into each other instead of making discs.
    fraction = _random(
        tree, "FLOAT", 0.0, 1.0, ident.outputs["Attribute"], seed_len, x + 600, y - 300
    )
    distance = _math(
        tree,
        "MULTIPLY",
        _math(tree, "POWER", fraction, gin.outputs["Core"], x + 800, y - 300),
        _math(tree, "MULTIPLY", radius, gin.outputs["Spread"], x + 800, y - 450),
        x + 1000,
        y - 300,
    )
    squash = _node(tree, "ShaderNodeCombineXYZ", x + 800, y - 600)
    squash.inputs["X"].default_value = squash.inputs["Y"].default_value = 1.0
    links.new(gin.outputs["Flatten"], squash.inputs["Z"])
    shape = _node(tree, "ShaderNodeVectorMath", x + 1000, y - 100, operation="MULTIPLY")
    links.new(unit.outputs["Vector"], shape.inputs[0])
    links.new(squash.outputs[0], shape.inputs[1])
    offset = _node(tree, "ShaderNodeVectorMath", x + 1200, y - 100, operation="SCALE")
    links.new(shape.outputs["Vector"], offset.inputs[0])
    links.new(distance, offset.inputs["Scale"])
    moved = _node(tree, "GeometryNodeSetPosition", x + 1400, y, "Jitter")
    links.new(dup.outputs["Geometry"], moved.inputs["Geometry"])
    links.new(offset.outputs["Vector"], moved.inputs["Offset"])
    return moved.outputs["Geometry"]


# Geometry Nodes modifier inputs.  Blender up to 5.2 stores them as ID properties of the
# modifier (``modifier["Socket_0"]``); 5.3 moved them to ``modifier.properties.inputs``, one
# struct per socket with a ``value``.  Every access goes through the helpers below.


def _has_input_structs(modifier: bpy.types.Modifier) -> bool:
    return hasattr(getattr(modifier, "properties", None), "inputs")


def _inputs(modifier: bpy.types.Modifier):
    """The group's input sockets (panels and outputs left out)."""
    items = modifier.node_group.interface.items_tree
    return [item for item in items if getattr(item, "in_out", None) == "INPUT"]


def input_identifier(modifier: bpy.types.Modifier, name: str) -> str:
    """Identifier (``Socket_N``) of the Geometry Nodes modifier input called ``name``."""
    for item in _inputs(modifier):
        if item.name == name:
            return item.identifier
    raise KeyError(name)


def modifier_input_prop(modifier: bpy.types.Modifier, name: str) -> tuple[object, str]:
    """``(owner, property)`` of the input called ``name``, for ``layout.prop(owner, property)``."""
    identifier = input_identifier(modifier, name)
    if _has_input_structs(modifier):
        return getattr(modifier.properties.inputs, identifier), "value"
    return modifier, f'["{identifier}"]'


def _set_input(modifier: bpy.types.Modifier, identifier: str, value) -> None:
    if _has_input_structs(modifier):
        getattr(modifier.properties.inputs, identifier).value = value
    else:
        modifier[identifier] = value


def _get_input(modifier: bpy.types.Modifier, identifier: str):
    if _has_input_structs(modifier):
        return getattr(modifier.properties.inputs, identifier).value
    return modifier[identifier]


def set_modifier_inputs(modifier: bpy.types.Modifier, **values) -> None:
    """Set a Geometry Nodes modifier's group inputs by their interface names.

    ``set_modifier_inputs(mod, Threshold=0.0, Material=mat)``; spaces in socket names are
    written as underscores.
    """
    for key, value in values.items():
        _set_input(modifier, input_identifier(modifier, key.replace("_", " ")), value)


def get_modifier_input(modifier: bpy.types.Modifier, name: str):
    """The value of the Geometry Nodes modifier input called ``name``."""
    return _get_input(modifier, input_identifier(modifier, name))


def copy_modifier_inputs(source: bpy.types.Modifier, target: bpy.types.Modifier) -> None:
    """Give ``target`` (same node group) every input value of ``source``."""
    for identifier in (item.identifier for item in _inputs(source)):
        try:
            value = _get_input(source, identifier)
        except KeyError:  # an input left at its default has no ID property before 5.3
            continue
        _set_input(target, identifier, value)


def modifier_input_path(modifier: bpy.types.Modifier, name: str) -> str:
    """The data path (for drivers) of a Geometry Nodes modifier input called ``name``."""
    identifier = input_identifier(modifier, name)
    if _has_input_structs(modifier):
        return f'modifiers["{modifier.name}"].properties.inputs.{identifier}.value'
    return f'modifiers["{modifier.name}"]["{identifier}"]'
