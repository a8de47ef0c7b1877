"""Cycles materials: water presets, foam fog volume, volumes, backdrop, textures, caustics.

Every material is an ordinary node tree.  Nodes that presets and switches change have fixed
names ("Water BSDF", "Refraction", "Water Volume", ...), so :func:`apply_water_preset`
and :func:`set_refraction` can edit a tree the user has extended without rebuilding it.

Water model: a Principled BSDF with full transmission and IOR 1.333 for the surface, a
Principled Volume (absorption, optional scattering) for the body of water.  A "Refraction"
value mixes the refracting surface with a non-refracting one (transparent + Fresnel-weighted
gloss) so objects inside the water can be seen undistorted (the DualSPHysics-Blender
paper, section IV.C).
"""

from __future__ import annotations

import os

import bpy

from . import glint

WATER_IOR = 1.333
#: Air bubbles seen from inside water: the relative index of refraction is 1 / 1.333.
BUBBLE_IOR = 1.0 / WATER_IOR

#: Water presets for the Principled Volume of the water body: ``scatter_color`` is the
#: scattering albedo (black: no scattering), ``absorption_color`` the colour that survives
#: absorption (white: none), ``density`` scales both, per metre.
WATER_PRESETS: dict[str, dict] = {
    # The default.  Far stronger absorption than real water (whose red fades over metres), so
    # a tank-sized pool tints blue-green with depth as a pool does: light that crosses 0.4 m of
    # it keeps less than half of its red, four fifths of its green and nine tenths of its blue
    # (absorption per metre: density x (1 - absorption colour)).  Shallow water stays clear.
    "clear": {
        "label": "Clear water",
        "scatter_color": (0.0, 0.0, 0.0, 1.0),
        "absorption_color": (0.40, 0.85, 0.92, 1.0),
        "density": 3.5,
        "anisotropy": 0.0,
        "roughness": 0.0,
    },
    "ocean": {
        "label": "Ocean",
        "scatter_color": (0.02, 0.07, 0.08, 1.0),
        "absorption_color": (0.15, 0.55, 0.60, 1.0),
        "density": 3.0,
        "anisotropy": 0.3,
        "roughness": 0.02,
    },
    "murky": {
        "label": "Murky",
        "scatter_color": (0.30, 0.26, 0.14, 1.0),
        "absorption_color": (0.40, 0.38, 0.15, 1.0),
        "density": 8.0,
        "anisotropy": 0.1,
        "roughness": 0.05,
    },
}


def _fresh_tree(material: bpy.types.Material) -> bpy.types.NodeTree:
    """Give ``material`` an empty node tree (Blender 4.x needs ``use_nodes`` switched on)."""
    if material.node_tree is None:
        material.use_nodes = True
    tree = material.node_tree
    tree.nodes.clear()
    return tree


def _node(tree, kind, x, y, name="", **inputs):
    node = tree.nodes.new(kind)
    node.location = (x, y)
    if name:
        node.name = node.label = name
    for key, value in inputs.items():
        node.inputs[key.replace("_", " ")].default_value = value
    return node


def _factor(attribute_node):
    """An Attribute node's scalar output: named ``Fac`` before Blender 5.0, ``Factor`` after."""
    return next(o for o in attribute_node.outputs if o.identifier == "Fac")


def _new_material(name: str, into: bpy.types.Material | None = None) -> bpy.types.Material:
    """A new material called ``name`` (Blender adds .001 on a clash), or ``into`` emptied."""
    mat = into if into is not None else bpy.data.materials.new(name)
    _fresh_tree(mat)
    return mat


# --------------------------------------------------------------------------------------------
# water


def water_material(
    name: str = "SPH2VDB Water",
    preset: str = "clear",
    refraction: bool = True,
    *,
    into: bpy.types.Material | None = None,
) -> bpy.types.Material:
    """A new water material with ``preset`` applied; ``into`` rebuilds an existing one."""
    if preset not in WATER_PRESETS:
        raise ValueError(f"unknown water preset {preset!r}; choose from {sorted(WATER_PRESETS)}")
    mat = _new_material(name, into)
    tree = mat.node_tree
    links = tree.links
    out = _node(tree, "ShaderNodeOutputMaterial", 600, 0, "Output")

    glass = _node(tree, "ShaderNodeBsdfPrincipled", -300, 300, "Water BSDF")
    glass.inputs["Base Color"].default_value = (1.0, 1.0, 1.0, 1.0)
    glass.inputs["IOR"].default_value = WATER_IOR
    glass.inputs["Transmission Weight"].default_value = 1.0

    # Without refraction: light passes straight through, reflections keep Fresnel falloff.
    clear = _node(tree, "ShaderNodeBsdfTransparent", -300, -50, "See Through")
    gloss = _node(tree, "ShaderNodeBsdfGlossy", -300, -200, "Reflection")
    fresnel = _node(tree, "ShaderNodeFresnel", -300, 50, "Fresnel", IOR=WATER_IOR)
    flat = _node(tree, "ShaderNodeMixShader", -50, 0, "No Refraction")
    links.new(fresnel.outputs[0], flat.inputs[0])
    links.new(clear.outputs[0], flat.inputs[1])
    links.new(gloss.outputs[0], flat.inputs[2])

    switch = _node(tree, "ShaderNodeValue", -50, 350, "Refraction")
    mix = _node(tree, "ShaderNodeMixShader", 250, 100, "Refraction Switch")
    links.new(switch.outputs[0], mix.inputs[0])
    links.new(flat.outputs[0], mix.inputs[1])
    links.new(glass.outputs[0], mix.inputs[2])

    # Shadow rays pass the surface as if it were not there (the volume below still absorbs
    # them): a refracting surface is opaque to Cycles' shadow rays, so without this the sun
    # never reaches what lies under the water, and the floor seen through it reads as black.
    path = _node(tree, "ShaderNodeLightPath", 250, 450, "Water Light Path")
    shadows = _node(tree, "ShaderNodeValue", 250, 300, "Clear Shadows")
    shadows.outputs[0].default_value = 1.0
    gate = _node(tree, "ShaderNodeMath", 400, 400, "Clear Shadow Rays")
    gate.operation = "MULTIPLY"
    links.new(path.outputs["Is Shadow Ray"], gate.inputs[0])
    links.new(shadows.outputs[0], gate.inputs[1])
    passing = _node(tree, "ShaderNodeBsdfTransparent", 250, -150, "Shadow Through")
    lit = _node(tree, "ShaderNodeMixShader", 450, 100, "Shadow Switch")
    links.new(gate.outputs[0], lit.inputs[0])
    links.new(glint.add_glint_nodes(mat, mix.outputs[0], WATER_IOR, x=250), lit.inputs[1])
    links.new(passing.outputs[0], lit.inputs[2])
    links.new(lit.outputs[0], out.inputs["Surface"])

    # One Principled Volume for absorption and scattering: an Add Shader of Volume Absorption
    # and Volume Scatter overflows Cycles' closure limit in 5.0.
    body = _node(tree, "ShaderNodeVolumePrincipled", 250, -450, "Water Volume")
    links.new(body.outputs[0], out.inputs["Volume"])

    apply_water_preset(mat, preset)
    set_refraction(mat, refraction)
    return mat


def apply_water_preset(material: bpy.types.Material, preset: str) -> None:
    """Set the preset's colours and densities on a material built by :func:`water_material`."""
    if preset not in WATER_PRESETS:
        raise ValueError(f"unknown water preset {preset!r}; choose from {sorted(WATER_PRESETS)}")
    values = WATER_PRESETS[preset]
    nodes = material.node_tree.nodes
    if "Water BSDF" in nodes:
        nodes["Water BSDF"].inputs["Roughness"].default_value = values["roughness"]
    if "Reflection" in nodes:
        nodes["Reflection"].inputs["Roughness"].default_value = values["roughness"]
    if "Water Volume" in nodes:
        body = nodes["Water Volume"].inputs
        body["Color"].default_value = values["scatter_color"]
        body["Absorption Color"].default_value = values["absorption_color"]
        body["Density"].default_value = values["density"]
        body["Anisotropy"].default_value = values["anisotropy"]
    material["sph2vdb_preset"] = preset


def set_clear_shadows(material: bpy.types.Material, enabled: bool) -> None:
    """Let shadow rays through a water material's surface (on), or let it block them (off).

    Off is for shadow caustics, where Cycles traces the light refracted by the surface itself.
    """
    node = material.node_tree.nodes.get("Clear Shadows")
    if node is None:
        raise ValueError(f"material {material.name!r} has no 'Clear Shadows' switch node")
    node.outputs[0].default_value = 1.0 if enabled else 0.0


def set_refraction(material: bpy.types.Material, enabled: bool) -> None:
    """Switch refraction on or off on a water material (off: see objects inside undistorted)."""
    node = material.node_tree.nodes.get("Refraction")
    if node is None:
        raise ValueError(f"material {material.name!r} has no 'Refraction' switch node")
    node.outputs[0].default_value = 1.0 if enabled else 0.0


# --------------------------------------------------------------------------------------------
# foam fog volume (the points' materials are in whitewater_materials)


def foam_volume_material(
    name: str = "SPH2VDB Foam Volume", density: float = 20.0, grids=("foam", "spray", "bubble")
) -> bpy.types.Material:
    """White scattering volume from the foam fog grids (summed), for a Volume object."""
    mat = _new_material(name)
    tree = mat.node_tree
    links = tree.links
    out = _node(tree, "ShaderNodeOutputMaterial", 600, 0, "Output")
    vol = _node(tree, "ShaderNodeVolumePrincipled", 300, 0, "Foam Volume")
    vol.inputs["Color"].default_value = (0.95, 0.97, 1.0, 1.0)
    vol.inputs["Anisotropy"].default_value = 0.3
    total = None
    for i, grid in enumerate(grids):
        attr = tree.nodes.new("ShaderNodeAttribute")
        attr.location = (-500, 200 - 200 * i)
        attr.attribute_name = grid
        if total is None:
            total = _factor(attr)
            continue
        add = _node(tree, "ShaderNodeMath", -250, 100 - 200 * i)
        add.operation = "ADD"
        links.new(total, add.inputs[0])
        links.new(_factor(attr), add.inputs[1])
        total = add.outputs[0]
    scale = _node(tree, "ShaderNodeMath", 0, 0, "Foam Density")
    scale.operation = "MULTIPLY"
    scale.inputs[1].default_value = density
    links.new(total, scale.inputs[0])
    links.new(scale.outputs[0], vol.inputs["Density"])
    links.new(vol.outputs[0], out.inputs["Volume"])
    return mat


# A perceptually ordered ramp (dark blue -> teal -> yellow), for scientific colouring.
_SCIENCE_RAMP = (
    (0.0, (0.07, 0.02, 0.33, 1.0)),
    (0.25, (0.10, 0.25, 0.55, 1.0)),
    (0.5, (0.05, 0.55, 0.55, 1.0)),
    (0.75, (0.35, 0.80, 0.30, 1.0)),
    (1.0, (0.99, 0.91, 0.14, 1.0)),
)


def science_material(
    grid: str,
    value_range: tuple[float, float],
    *,
    name: str | None = None,
    density: float = 5.0,
    mask_grid: str = "density",
) -> bpy.types.Material:
    """Emissive volume coloured by ``grid`` through a colour ramp over ``value_range``.

    The volume's opacity follows ``mask_grid`` (the fluid's fog density) so empty space stays
    empty whatever the attribute's background value is.
    """
    lo, hi = value_range
    if not hi > lo:
        hi = lo + 1.0
    mat = _new_material(name or f"SPH2VDB Science {grid}")
    tree = mat.node_tree
    links = tree.links
    out = _node(tree, "ShaderNodeOutputMaterial", 800, 0, "Output")
    vol = _node(tree, "ShaderNodeVolumePrincipled", 500, 0, "Science Volume")
    vol.inputs["Emission Strength"].default_value = 1.0
    attr = tree.nodes.new("ShaderNodeAttribute")
    attr.name = attr.label = "Value"
    attr.location = (-600, 100)
    attr.attribute_name = grid
    remap = _node(tree, "ShaderNodeMapRange", -350, 100, "Value Range")
    remap.inputs["From Min"].default_value = lo
    remap.inputs["From Max"].default_value = hi
    links.new(_factor(attr), remap.inputs["Value"])
    ramp = _node(tree, "ShaderNodeValToRGB", -100, 100, "Colour Ramp")
    elements = ramp.color_ramp.elements
    while len(elements) < len(_SCIENCE_RAMP):
        elements.new(0.5)
    for element, (pos, colour) in zip(elements, _SCIENCE_RAMP, strict=True):
        element.position = pos
        element.color = colour
    links.new(remap.outputs[0], ramp.inputs["Fac"])
    links.new(ramp.outputs["Color"], vol.inputs["Color"])
    links.new(ramp.outputs["Color"], vol.inputs["Emission Color"])
    mask = tree.nodes.new("ShaderNodeAttribute")
    mask.name = mask.label = "Mask"
    mask.location = (-350, -200)
    mask.attribute_name = mask_grid
    dens = _node(tree, "ShaderNodeMath", 200, -200, "Science Density")
    dens.operation = "MULTIPLY"
    dens.inputs[1].default_value = density
    links.new(_factor(mask), dens.inputs[0])
    links.new(dens.outputs[0], vol.inputs["Density"])
    links.new(vol.outputs[0], out.inputs["Volume"])
    return mat


# --------------------------------------------------------------------------------------------
# backdrop, textures, caustics


#: The ground's two tile colours: warm sand, which the blue-green of the water stands out
#: against (a grey floor under clear water reads as grey glass), light enough that the
#: shadows of the water and the bodies show on it.
GROUND_COLORS = ((0.50, 0.40, 0.27, 1.0), (0.40, 0.31, 0.20, 1.0))


def backdrop_material(name: str = "SPH2VDB Backdrop", tile: float = 0.25) -> bpy.types.Material:
    """A warm sand checker (tiles of ``tile`` metres), which shows refraction through water."""
    mat = _new_material(name)
    tree = mat.node_tree
    links = tree.links
    out = _node(tree, "ShaderNodeOutputMaterial", 600, 0, "Output")
    bsdf = _node(tree, "ShaderNodeBsdfPrincipled", 300, 0, "Backdrop BSDF", Roughness=0.8)
    coords = _node(tree, "ShaderNodeTexCoord", -400, 0)
    checker = _node(
        tree,
        "ShaderNodeTexChecker",
        0,
        0,
        "Checker",
        Color1=GROUND_COLORS[0],
        Color2=GROUND_COLORS[1],
        Scale=1.0 / max(tile, 1e-6),
    )
    links.new(coords.outputs["Object"], checker.inputs["Vector"])
    links.new(checker.outputs["Color"], bsdf.inputs["Base Color"])
    links.new(bsdf.outputs[0], out.inputs["Surface"])
    return mat


def _principled(material: bpy.types.Material):
    for node in material.node_tree.nodes:
        if node.bl_idname == "ShaderNodeBsdfPrincipled":
            return node
    return None


def add_texture(
    obj: bpy.types.Object, image_path: str, *, bump_strength: float = 0.3, scale: float = 1.0
) -> bpy.types.Material:
    """Put an image texture and a bump map from the same image on ``obj``'s material.

    The first material of ``obj`` is used (one is made if it has none).  Meshes with a UV map
    use it; others get box projection in object coordinates, so a moving body keeps its
    texture.  Raises ``FileNotFoundError`` if the image does not exist.
    """
    path = bpy.path.abspath(image_path)
    if not os.path.isfile(path):
        raise FileNotFoundError(f"texture image not found: {image_path}")
    if not hasattr(obj.data, "materials"):
        raise ValueError(f"object {obj.name!r} ({obj.type}) cannot hold materials")
    mat = obj.active_material
    if mat is None:
        mat = bpy.data.materials.new(f"{obj.name} Textured")
        _fresh_tree(mat)
        out = _node(mat.node_tree, "ShaderNodeOutputMaterial", 600, 0, "Output")
        bsdf = _node(mat.node_tree, "ShaderNodeBsdfPrincipled", 300, 0)
        mat.node_tree.links.new(bsdf.outputs[0], out.inputs["Surface"])
        obj.data.materials.append(mat)
    elif mat.node_tree is None:
        mat.use_nodes = True
    tree = mat.node_tree
    links = tree.links
    bsdf = _principled(mat)
    if bsdf is None:
        raise ValueError(f"material {mat.name!r} has no Principled BSDF to texture")
    for old in ("Texture Coordinates", "Texture Mapping", "Texture", "Texture Bump"):
        if old in tree.nodes:
            tree.nodes.remove(tree.nodes[old])

    x, y = bsdf.location
    coords = _node(tree, "ShaderNodeTexCoord", x - 900, y, "Texture Coordinates")
    mapping = _node(tree, "ShaderNodeMapping", x - 700, y, "Texture Mapping")
    mapping.inputs["Scale"].default_value = (scale, scale, scale)
    image = _node(tree, "ShaderNodeTexImage", x - 450, y, "Texture")
    image.image = bpy.data.images.load(path, check_existing=True)
    has_uv = getattr(obj.data, "uv_layers", None) and len(obj.data.uv_layers) > 0
    if has_uv:
        links.new(coords.outputs["UV"], mapping.inputs["Vector"])
    else:
        image.projection = "BOX"
        image.projection_blend = 0.2
        links.new(coords.outputs["Object"], mapping.inputs["Vector"])
    links.new(mapping.outputs["Vector"], image.inputs["Vector"])
    links.new(image.outputs["Color"], bsdf.inputs["Base Color"])
    bump = _node(tree, "ShaderNodeBump", x - 200, y - 300, "Texture Bump", Strength=bump_strength)
    links.new(image.outputs["Color"], bump.inputs["Height"])
    links.new(bump.outputs["Normal"], bsdf.inputs["Normal"])
    return mat


def set_caustics(*, casters=(), receivers=(), lights=(), world=None, enabled=True) -> None:
    """Flag objects, lights and the world for Cycles shadow caustics (MNEE).

    Water surfaces are casters, floors and bodies receivers; at least one light (or the
    world) must be a caustics light for Cycles to trace them.
    """
    for obj in casters:
        obj.cycles.is_caustics_caster = enabled
    for obj in receivers:
        obj.cycles.is_caustics_receiver = enabled
    for light in lights:
        data = light.data if isinstance(light, bpy.types.Object) else light
        data.cycles.is_caustics_light = enabled
    if world is not None:
        world.cycles.is_caustics_light = enabled
