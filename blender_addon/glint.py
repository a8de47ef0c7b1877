"""The sun's highlight on the water: a glint the water material draws for camera rays.

The default key sun stands on the camera's side of the tank (its walls then shade little
of the water), so calm water, a mirror, shows the camera no sun at all.  A real second sun
where the water would mirror it does not help: seen from the camera's 22 degrees, the
mirrored rays of most of the water run into the tank's far walls, which hide that sun; let
through the walls by shadow linking, it also lights the floor and the ground through the
water's reflections (brighter water along the tank's front, speckles on the ground) and
costs samples.  So the water material itself adds the reflection of a sun disc in the
glint's direction (:func:`blender_addon.lighting.glint_direction`): for camera rays, on the
water's outer side, weighted by the water's Fresnel reflectance.  Calm water shows one soft
spot where the mirror direction lands, ripples a scatter of sparkles; nothing else in the
scene changes, no shadow is added, and nothing is sampled.

Nodes are named ``Glint ...``; :func:`set_glint` edits them in a tree the user extended.
"""

from __future__ import annotations

import math

import bpy

#: The disc's angular radius (degrees): full strength inside, easing out to the outer one.
#: About three times the sun's, so calm water shows a spot some tens of pixels wide at
#: 960 x 540.
GLINT_INNER = 0.5
GLINT_OUTER = 1.5
#: A dim halo around the disc (its outer angular radius in degrees, its share of the
#: reflected sunlight): the glitter of ripples far smaller than the surface's voxels, which
#: make real water catch the sun over a wider patch than a smooth mirror would.
GLINT_HALO = 6.0
GLINT_HALO_SHARE = 0.01

STRENGTH_NODE = "Glint Strength"
DIRECTION_NODE = "Glint Direction"


def _node(tree, kind, x, y, name):
    node = tree.nodes.new(kind)
    node.location = (x, y)
    node.name = node.label = name
    return node


def _math(tree, operation, x, y, name, a, b):
    node = _node(tree, "ShaderNodeMath", x, y, name)
    node.operation = operation
    tree.links.new(a, node.inputs[0])
    tree.links.new(b, node.inputs[1])
    return node.outputs[0]


def _falloff(tree, x, y, name, cosine, inner, outer, share):
    """Radiance per unit of sun irradiance within ``inner`` degrees of the glint's
    direction, easing to 0 at ``outer``: ``share`` of the light spread over the disc."""
    mean = math.radians(0.5 * (inner + outer))
    node = _node(tree, "ShaderNodeMapRange", x, y, name)
    node.interpolation_type = "SMOOTHSTEP"
    tree.links.new(cosine, node.inputs["Value"])
    node.inputs["From Min"].default_value = math.cos(math.radians(outer))
    node.inputs["From Max"].default_value = math.cos(math.radians(inner))
    node.inputs["To Max"].default_value = share / (math.pi * mean * mean)
    return node.outputs["Result"]


def add_glint_nodes(material: bpy.types.Material, surface, ior: float, x: float = 0.0):
    """Add the glint's emission to the shader socket ``surface`` of ``material``'s tree;
    return the sum's socket.

    Off (strength 0, pointing straight up) until :func:`set_glint` aims it.
    """
    tree = material.node_tree
    links = tree.links
    y = 900.0
    geometry = _node(tree, "ShaderNodeNewGeometry", x - 900, y, "Glint Geometry")
    # Geometry's Incoming points back at the viewer: the mirrored ray is its reflection
    # about the normal, turned around.
    towards_viewer = _node(tree, "ShaderNodeVectorMath", x - 700, y, "Glint View")
    towards_viewer.operation = "SCALE"
    links.new(geometry.outputs["Incoming"], towards_viewer.inputs[0])
    towards_viewer.inputs["Scale"].default_value = -1.0
    mirrored = _node(tree, "ShaderNodeVectorMath", x - 500, y, "Glint Mirrored Ray")
    mirrored.operation = "REFLECT"
    links.new(towards_viewer.outputs["Vector"], mirrored.inputs[0])
    links.new(geometry.outputs["Normal"], mirrored.inputs[1])
    direction = _node(tree, "ShaderNodeCombineXYZ", x - 500, y - 200, DIRECTION_NODE)
    direction.inputs["Z"].default_value = 1.0
    cosine = _node(tree, "ShaderNodeVectorMath", x - 300, y, "Glint Cosine")
    cosine.operation = "DOT_PRODUCT"
    links.new(mirrored.outputs["Vector"], cosine.inputs[0])
    links.new(direction.outputs["Vector"], cosine.inputs[1])
    core = _falloff(
        tree,
        x - 100,
        y,
        "Glint Disc",
        cosine.outputs["Value"],
        GLINT_INNER,
        GLINT_OUTER,
        1.0 - GLINT_HALO_SHARE,
    )
    halo = _falloff(
        tree,
        x - 100,
        y - 150,
        "Glint Halo",
        cosine.outputs["Value"],
        0.0,
        GLINT_HALO,
        GLINT_HALO_SHARE,
    )
    profile = _math(tree, "ADD", x + 100, y + 100, "Glint Profile", core, halo)

    fresnel = _node(tree, "ShaderNodeFresnel", x - 300, y - 350, "Glint Fresnel")
    fresnel.inputs["IOR"].default_value = ior
    path = _node(tree, "ShaderNodeLightPath", x - 300, y - 500, "Glint Light Path")
    strength = _node(tree, "ShaderNodeValue", x - 100, y - 350, STRENGTH_NODE)
    strength.outputs[0].default_value = 0.0
    # Camera rays on the water's outer side only: not its underside seen from within, not
    # light scattered onto anything else.
    outside = _math(
        tree,
        "SUBTRACT",
        x - 100,
        y - 500,
        "Glint Outside",
        path.outputs["Is Camera Ray"],
        geometry.outputs["Backfacing"],
    )
    outside.node.use_clamp = True  # 0, not -1, for a backface seen by any other ray
    weight = _math(tree, "MULTIPLY", x + 100, y, "Glint Weight", profile, fresnel.outputs[0])
    weight = _math(tree, "MULTIPLY", x + 100, y - 200, "Glint Seen", weight, outside)
    weight = _math(
        tree, "MULTIPLY", x + 100, y - 400, "Glint Radiance", weight, strength.outputs[0]
    )
    emission = _node(tree, "ShaderNodeEmission", x + 300, y - 200, "Glint Emission")
    emission.inputs["Color"].default_value = (1.0, 1.0, 1.0, 1.0)
    links.new(weight, emission.inputs["Strength"])
    # Seen by camera rays only, so never a light to sample: Cycles would otherwise make every
    # triangle of the surface a light and spend its light samples on them.
    material.cycles.emission_sampling = "NONE"
    total = _node(tree, "ShaderNodeAddShader", x + 500, y - 100, "Glint Add")
    links.new(surface, total.inputs[0])
    links.new(emission.outputs[0], total.inputs[1])
    return total.outputs[0]


def set_glint(material: bpy.types.Material, direction, strength: float) -> None:
    """Aim a water material's glint at ``direction`` (towards its sun).

    ``strength`` is the sun's irradiance (a sun lamp's strength, W/m^2): the glint's
    centre then has the radiance of that sun's disc, times the water's reflectance.
    ``direction`` None switches the glint off.
    """
    nodes = material.node_tree.nodes
    if DIRECTION_NODE not in nodes or STRENGTH_NODE not in nodes:
        raise ValueError(f"material {material.name!r} has no glint nodes")
    if direction is None:
        strength, direction = 0.0, (0.0, 0.0, 1.0)
    aim = nodes[DIRECTION_NODE].inputs
    aim["X"].default_value, aim["Y"].default_value, aim["Z"].default_value = direction
    nodes[STRENGTH_NODE].outputs[0].default_value = float(strength)
