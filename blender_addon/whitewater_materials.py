"""Cycles materials of the diffuse particles: foam, spray and bubbles.

The points are drawn at about their physical size, many to a particle (``foam_points``), so
each material gives the look of the stuff itself rather than of a ball:

* **foam** is a layer of countless tiny bubbles: light scatters many times inside it, so it is
  white in the sun and a lighter grey-white in shade, never the dark underside of a bead.  The
  points are shaded with a normal that points mostly up (a flat layer, not spheres), pass part
  of the light through (translucency), let most shadow rays through (a point under other points
  is not in their full shadow) and glow faintly white (the light scattered in from the rest of
  the layer, which a path tracer at a few bounces does not find by itself);
* **spray** droplets are bright and partly clear;
* **bubbles** are seen only by rays refracted into the water (transmission rays), so they
  show only through the water and cast no shadow.
"""

from __future__ import annotations

import bpy

from .materials import BUBBLE_IOR, WATER_IOR, _new_material, _node

#: Diffuse particle types as written in ``diffuse_NNNN.ply`` (``type`` property).
DIFFUSE_TYPES = {"spray": 0, "foam": 1, "bubbles": 2}

#: Foam's albedo: sea foam reflects about 0.9 of visible light, evenly over colours.
FOAM_ALBEDO = (0.9, 0.9, 0.9, 1.0)
#: Share of foam's light that passes through it (a thin layer glows when back-lit).
FOAM_TRANSLUCENCY = 0.3
#: Weight of each point's own round normal against "up" in foam's shading normal: a little of
#: it gives the layer grain, all of it gives beads.
FOAM_GRAIN = 0.35
#: Share of shadow rays that pass a foam point: foam under foam is not in its full shadow.
FOAM_SHADOW_PASS = 0.6
#: Radiance of the white glow of foam (W/m^2/sr; the default sun gives white foam about 1.0).
FOAM_GLOW = 0.25
#: Glow of spray droplets, which also scatter light among themselves.
SPRAY_GLOW = 0.08
#: How much of a bubble shows, where it shows at all (through the water): a faint white.
BUBBLE_OPACITY = 0.35


def diffuse_material(kind: str, name: str | None = None) -> bpy.types.Material:
    """Material for one diffuse type: ``"foam"``, ``"spray"`` or ``"bubbles"``."""
    if kind not in DIFFUSE_TYPES:
        raise ValueError(f"unknown diffuse type {kind!r}; choose from {sorted(DIFFUSE_TYPES)}")
    mat = _new_material(name or f"SPH2VDB {kind.capitalize()}")
    tree = mat.node_tree
    out = _node(tree, "ShaderNodeOutputMaterial", 900, 0, "Output")
    surface = {"foam": _foam_shader, "spray": _spray_shader, "bubbles": _bubble_shader}[kind]
    tree.links.new(surface(tree), out.inputs["Surface"])
    return mat


def _op(tree, kind, operation, x, y, name=""):
    """A math or vector math node set to ``operation``."""
    node = _node(tree, kind, x, y, name)
    node.operation = operation
    return node


def _add(tree, a, b, x, y, name=""):
    node = _node(tree, "ShaderNodeAddShader", x, y, name)
    tree.links.new(a, node.inputs[0])
    tree.links.new(b, node.inputs[1])
    return node.outputs[0]


def _mix(tree, fac, a, b, x, y, name=""):
    """Mix shader: ``a`` where ``fac`` is 0, ``b`` where it is 1 (``fac`` a socket or number)."""
    node = _node(tree, "ShaderNodeMixShader", x, y, name)
    if isinstance(fac, float):
        node.inputs["Fac"].default_value = fac
    else:
        tree.links.new(fac, node.inputs["Fac"])
    tree.links.new(a, node.inputs[1])
    tree.links.new(b, node.inputs[2])
    return node.outputs[0]


def _glow(tree, strength, x, y, name):
    return _node(
        tree, "ShaderNodeEmission", x, y, name, Color=(1.0, 1.0, 1.0, 1.0), Strength=strength
    ).outputs[0]


def _layer_normal(tree, x, y):
    """A shading normal mostly up, with :data:`FOAM_GRAIN` of the point's own normal."""
    geometry = _node(tree, "ShaderNodeNewGeometry", x, y)
    grain = _op(tree, "ShaderNodeVectorMath", "SCALE", x + 200, y)
    tree.links.new(geometry.outputs["Normal"], grain.inputs[0])
    grain.inputs["Scale"].default_value = FOAM_GRAIN
    tilt = _op(tree, "ShaderNodeVectorMath", "ADD", x + 400, y)
    tree.links.new(grain.outputs["Vector"], tilt.inputs[0])
    tilt.inputs[1].default_value = (0.0, 0.0, 1.0)
    unit = _op(tree, "ShaderNodeVectorMath", "NORMALIZE", x + 600, y, "Foam Layer Normal")
    tree.links.new(tilt.outputs["Vector"], unit.inputs[0])
    return unit.outputs["Vector"]


def _foam_shader(tree):
    links = tree.links
    normal = _layer_normal(tree, -900, 300)
    lit = _node(tree, "ShaderNodeBsdfDiffuse", -100, 200, "Foam Diffuse", Color=FOAM_ALBEDO)
    through = _node(
        tree, "ShaderNodeBsdfTranslucent", -100, 0, "Foam Translucency", Color=FOAM_ALBEDO
    )
    links.new(normal, lit.inputs["Normal"])
    links.new(normal, through.inputs["Normal"])
    body = _mix(tree, FOAM_TRANSLUCENCY, lit.outputs[0], through.outputs[0], 150, 100, "Foam Mix")
    shaded = _add(tree, body, _glow(tree, FOAM_GLOW, -100, -200, "Foam Glow"), 350, 0)
    path = _node(tree, "ShaderNodeLightPath", 150, 450, "Foam Rays")
    passing = _op(tree, "ShaderNodeMath", "MULTIPLY", 350, 400, "Foam Shadow Pass")
    links.new(path.outputs["Is Shadow Ray"], passing.inputs[0])
    passing.inputs[1].default_value = FOAM_SHADOW_PASS
    clear = _node(tree, "ShaderNodeBsdfTransparent", 350, -200, "Foam Clear")
    return _mix(tree, passing.outputs[0], shaded, clear.outputs[0], 600, 0, "Foam Shadow Mix")


def _spray_shader(tree):
    """Spray: droplets, clear in part, bright in the many small highlights of their faces."""
    bsdf = _node(tree, "ShaderNodeBsdfPrincipled", -100, 0, "Spray BSDF")
    bsdf.inputs["Base Color"].default_value = (1.0, 1.0, 1.0, 1.0)
    bsdf.inputs["Roughness"].default_value = 0.15
    bsdf.inputs["IOR"].default_value = WATER_IOR
    bsdf.inputs["Transmission Weight"].default_value = 0.3
    return _add(tree, bsdf.outputs[0], _glow(tree, SPRAY_GLOW, -100, -300, "Spray Glow"), 300, 0)


def _bubble_shader(tree):
    """Bubbles: seen only by rays that came through the water, faintly; invisible to all others.

    A camera ray meets a bubble directly only where no water covers it (a bubble the foam
    model left outside the water, or one between the camera and the surface); there it is
    drawn as nothing, and so are its mirror image in the water's top and its shadow.  Behind
    the water surface the ray has been refracted, so it is a transmission ray and sees the
    faint white of the air pocket; light that left the water again (an even number of
    passes through the surface) does not, so a bubble above the water lights nothing.
    """
    links = tree.links
    bsdf = _node(tree, "ShaderNodeBsdfPrincipled", -100, 0, "Bubble BSDF")
    bsdf.inputs["Base Color"].default_value = (1.0, 1.0, 1.0, 1.0)
    bsdf.inputs["Roughness"].default_value = 0.2
    bsdf.inputs["IOR"].default_value = BUBBLE_IOR
    bsdf.inputs["Transmission Weight"].default_value = 0.5
    path = _node(tree, "ShaderNodeLightPath", -300, 300, "Bubble Rays")
    # A ray from the camera (outside) is in the water after an odd number of passes through
    # its surface: there, and only there, a bubble shows, at BUBBLE_OPACITY.
    inside = _op(tree, "ShaderNodeMath", "FLOORED_MODULO", -100, 450, "Inside Water")
    links.new(path.outputs["Transmission Depth"], inside.inputs[0])
    inside.inputs[1].default_value = 2.0
    seen = _op(tree, "ShaderNodeMath", "MULTIPLY", 50, 350)
    links.new(path.outputs["Is Transmission Ray"], seen.inputs[0])
    links.new(inside.outputs[0], seen.inputs[1])
    weight = _op(tree, "ShaderNodeMath", "MULTIPLY", 200, 300, "Bubble Weight")
    links.new(seen.outputs[0], weight.inputs[0])
    weight.inputs[1].default_value = BUBBLE_OPACITY
    clear = _node(tree, "ShaderNodeBsdfTransparent", 0, -300, "Bubble Clear")
    return _mix(tree, weight.outputs[0], clear.outputs[0], bsdf.outputs[0], 450, 0, "Bubble Mix")
