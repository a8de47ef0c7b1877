"""World lighting, a backdrop plane and a camera framing the fluid.

``sky_world`` needs no file (a physical sky texture); ``hdri_world`` uses the user's image and
refuses a missing file with a clear error instead of leaving the pink "missing texture" world.
"""

from __future__ import annotations

import math
import os

import bpy
from mathutils import Vector

from . import materials

SKY_WORLD = "SPH2VDB Sky"
HDRI_WORLD = "SPH2VDB HDRI"


def _fresh_world(name: str) -> bpy.types.World:
    world = bpy.data.worlds.get(name) or bpy.data.worlds.new(name)
    if world.node_tree is None:
        world.use_nodes = True
    world.node_tree.nodes.clear()
    return world


def _sky_type(node) -> str:
    """The best physical sky model of this Blender (5.0 renamed Nishita)."""
    kinds = [item.identifier for item in node.bl_rna.properties["sky_type"].enum_items]
    for kind in ("MULTIPLE_SCATTERING", "NISHITA", "SINGLE_SCATTERING", "HOSEK_WILKIE"):
        if kind in kinds:
            return kind
    return kinds[0]


#: Ground below the horizon of Blender 4.5's Nishita sky, as a fraction of the zenith sky's
#: radiance: about what 5.x's multiple-scattering sky shows there (Nishita's ground is black).
NISHITA_GROUND = 0.08


def _nishita_ground(tree, sky):
    """The sky's colour with a dim ground under the horizon instead of Nishita's black one.

    Without it everything seen below the horizon (and so refracted through the water) is
    black on Blender 4.5, where 5.x's sky shows a faintly lit ground.
    """
    nodes, links = tree.nodes, tree.links
    zenith = nodes.new("ShaderNodeTexSky")
    zenith.name = zenith.label = "Zenith Sky"
    zenith.location = (-300, -300)
    for prop in (
        "sky_type",
        "sun_disc",
        "sun_size",
        "sun_intensity",
        "sun_elevation",
        "sun_rotation",
        "altitude",
        "air_density",
        "dust_density",
        "ozone_density",
    ):
        setattr(zenith, prop, getattr(sky, prop))
    zenith.sun_disc = False
    up = nodes.new("ShaderNodeCombineXYZ")
    up.location = (-500, -300)
    up.inputs["Z"].default_value = 1.0
    links.new(up.outputs[0], zenith.inputs["Vector"])
    ground = nodes.new("ShaderNodeVectorMath")
    ground.name = ground.label = "Ground"
    ground.operation = "SCALE"
    ground.location = (-100, -300)
    ground.inputs["Scale"].default_value = NISHITA_GROUND
    links.new(zenith.outputs["Color"], ground.inputs[0])
    coords = nodes.new("ShaderNodeTexCoord")
    coords.location = (-700, 200)
    split = nodes.new("ShaderNodeSeparateXYZ")
    split.location = (-500, 200)
    links.new(coords.outputs["Generated"], split.inputs[0])
    below = nodes.new("ShaderNodeMath")
    below.operation = "LESS_THAN"
    below.location = (-300, 250)
    below.inputs[1].default_value = 0.0
    links.new(split.outputs["Z"], below.inputs[0])
    mix = nodes.new("ShaderNodeMix")
    mix.name = mix.label = "Sky Over Ground"
    mix.data_type = "RGBA"
    mix.location = (100, 0)
    ins = {s.identifier: s for s in mix.inputs}
    links.new(below.outputs[0], ins["Factor_Float"])
    links.new(sky.outputs["Color"], ins["A_Color"])
    links.new(ground.outputs[0], ins["B_Color"])
    return next(s for s in mix.outputs if s.identifier == "Result_Color")


#: The default light: a sun high enough that the tank's walls cast short shadows, not ones
#: that cover the water (at 35 degrees from the far side the far wall shaded the whole tank,
#: so the water was lit by the sky alone and read as black), coming along the tank's long
#: axis from the camera's end, turned a little towards the camera so the far wall behind the
#: water is sunlit (see :func:`sun_rotation_for`).  The sky fills the shadows in blue; its own
#: sun disc is off when the lamp stands for the sun.
SUN_ELEVATION = 50.0
#: Azimuth of the sun when nothing is known of the scene (degrees from +X around +Z).
SUN_ROTATION = -15.0
#: How far the sun is turned from the tank's long axis towards the camera (degrees).
SUN_TOWARDS_CAMERA = 15.0
SUN_STRENGTH = 4.0
#: Bright enough that the water mirrors a pale blue sky (a dark sky turns it to black glass)
#: and that the shadows stay open.
SKY_STRENGTH = 0.15
#: Colour management of the default look: AgX keeps bright foam and sun glints from clipping
#: to flat white, and its medium-high contrast look gives the water depth.  AgX bleaches
#: bright colours towards white, so the exposure is lowered until the sunlit sand keeps its
#: colour.
VIEW_TRANSFORM = "AgX"
VIEW_LOOK = "AgX - Medium High Contrast"
EXPOSURE = -0.6
#: The default camera's direction from the scene's centre (degrees; see :func:`add_camera`).
CAMERA_ELEVATION = 22.0
CAMERA_AZIMUTH = -55.0


def sun_rotation_for(bounds, camera_azimuth: float = CAMERA_AZIMUTH) -> float:
    """The sun's azimuth (degrees) for a scene in the box ``bounds`` (min, max corners).

    Along the box's longer horizontal side, from the end nearer the camera, turned by
    :data:`SUN_TOWARDS_CAMERA` towards it: walls along the long side then throw only thin
    shadows into the tank, and the walls the camera looks at are sunlit.
    """
    lo, hi = Vector(bounds[0]), Vector(bounds[1])
    size = hi - lo
    ends = (0.0, 180.0) if size.x >= size.y else (90.0, -90.0)

    def apart(a, b):
        return (a - b + 180.0) % 360.0 - 180.0

    axis = min(ends, key=lambda end: abs(apart(end, camera_azimuth)))
    turn = math.copysign(SUN_TOWARDS_CAMERA, apart(camera_azimuth, axis))
    return axis + turn


def aim_sky_sun(
    world: bpy.types.World | None,
    *,
    elevation: float = SUN_ELEVATION,
    rotation: float = SUN_ROTATION,
) -> None:
    """Point the sun of the add-on's sky world (and of its Nishita ground) at a direction."""
    if world is None or world.node_tree is None:
        return
    for name in ("Sky", "Zenith Sky"):
        sky = world.node_tree.nodes.get(name)
        if sky is not None and hasattr(sky, "sun_elevation"):
            sky.sun_elevation = math.radians(elevation)
            sky.sun_rotation = math.radians(rotation)


def sky_world(
    scene: bpy.types.Scene,
    *,
    strength: float = SKY_STRENGTH,
    sun_elevation: float = SUN_ELEVATION,
    sun_rotation: float = SUN_ROTATION,
    sun_disc: bool = True,
) -> bpy.types.World:
    """Give ``scene`` a physical sky world (angles in degrees) and return it.

    ``sun_disc=False`` leaves the sun out of the sky, for scenes lit by a sun lamp.
    """
    world = _fresh_world(SKY_WORLD)
    tree = world.node_tree
    sky = tree.nodes.new("ShaderNodeTexSky")
    sky.name = sky.label = "Sky"
    sky.location = (-300, 0)
    sky.sky_type = _sky_type(sky)
    if hasattr(sky, "sun_elevation"):
        sky.sun_elevation = math.radians(sun_elevation)
        sky.sun_rotation = math.radians(sun_rotation)
    if hasattr(sky, "sun_disc"):
        sky.sun_disc = bool(sun_disc)
    background = tree.nodes.new("ShaderNodeBackground")
    background.name = background.label = "Sky Strength"
    background.inputs["Strength"].default_value = strength
    out = tree.nodes.new("ShaderNodeOutputWorld")
    out.location = (300, 0)
    colour = sky.outputs["Color"]
    if sky.sky_type == "NISHITA":
        colour = _nishita_ground(tree, sky)
    tree.links.new(colour, background.inputs["Color"])
    tree.links.new(background.outputs[0], out.inputs["Surface"])
    scene.world = world
    return world


def hdri_world(
    scene: bpy.types.Scene, path: str, *, strength: float = 1.0, rotation: float = 0.0
) -> bpy.types.World:
    """Give ``scene`` an environment-map world from the image at ``path`` (rotation in degrees).

    Raises ``FileNotFoundError`` with a one-line message if the file is missing, and
    ``ValueError`` if Blender cannot read it.
    """
    full = bpy.path.abspath(path) if path else ""
    if not full or not os.path.isfile(full):
        raise FileNotFoundError(f"HDRI file not found: {path or '(no path given)'}")
    try:
        image = bpy.data.images.load(full, check_existing=True)
    except RuntimeError as exc:
        raise ValueError(f"cannot read HDRI {path}: {exc}") from None
    # Loading is lazy: asking for the size decodes the file, and 0 x 0 means it could not.
    if tuple(image.size) == (0, 0):
        bpy.data.images.remove(image)
        raise ValueError(f"cannot read HDRI {path}: not an image Blender can open")
    world = _fresh_world(HDRI_WORLD)
    tree = world.node_tree
    coords = tree.nodes.new("ShaderNodeTexCoord")
    coords.location = (-900, 0)
    mapping = tree.nodes.new("ShaderNodeMapping")
    mapping.name = mapping.label = "HDRI Rotation"
    mapping.location = (-700, 0)
    mapping.inputs["Rotation"].default_value = (0.0, 0.0, math.radians(rotation))
    env = tree.nodes.new("ShaderNodeTexEnvironment")
    env.name = env.label = "HDRI"
    env.location = (-450, 0)
    env.image = image
    background = tree.nodes.new("ShaderNodeBackground")
    background.name = background.label = "HDRI Strength"
    background.inputs["Strength"].default_value = strength
    out = tree.nodes.new("ShaderNodeOutputWorld")
    out.location = (300, 0)
    links = tree.links
    links.new(coords.outputs["Generated"], mapping.inputs["Vector"])
    links.new(mapping.outputs["Vector"], env.inputs["Vector"])
    links.new(env.outputs["Color"], background.inputs["Color"])
    links.new(background.outputs[0], out.inputs["Surface"])
    scene.world = world
    return world


def add_sun(
    collection: bpy.types.Collection,
    name: str,
    *,
    strength: float = SUN_STRENGTH,
    elevation: float = SUN_ELEVATION,
    rotation: float = SUN_ROTATION,
) -> bpy.types.Object:
    """A sun lamp at the sky's sun direction: crisp shadows, highlights, shadow caustics."""
    light = bpy.data.lights.new(name, "SUN")
    light.energy = strength
    # About twice the real sun's disc: shadows stay crisp, glints on the water a little wider.
    light.angle = math.radians(1.0)
    obj = bpy.data.objects.new(name, light)
    # A sun shines along its -Z: tilt it down from the zenith by (90 - elevation).
    obj.rotation_euler = (math.radians(90.0 - elevation), 0.0, math.radians(rotation + 90.0))
    collection.objects.link(obj)
    return obj


#: Below this elevation (degrees) the water would mirror the glint into the camera only at a
#: grazing angle, where it reads as a white sheet rather than a highlight.
GLINT_MIN_ELEVATION = 5.0


def glint_direction(camera_location, water_bounds) -> Vector | None:
    """Unit vector towards the sun whose reflection in flat water the camera sees.

    The camera's line of sight to the centre of ``water_bounds`` (min, max corners),
    reflected in a horizontal surface: the highlight lands where that line of sight meets
    the water, whatever the water's height.  The key sun stands on the camera's side (see
    :func:`sun_rotation_for`), so calm water mirrors no sun of its own.  None when the
    camera is less than :data:`GLINT_MIN_ELEVATION` above the water's centre.
    """
    lo, hi = Vector(water_bounds[0]), Vector(water_bounds[1])
    sight = 0.5 * (lo + hi) - Vector(camera_location)
    if sight.length == 0.0:
        return None
    mirrored = Vector((sight.x, sight.y, -sight.z)).normalized()
    if math.degrees(math.asin(mirrored.z)) < GLINT_MIN_ELEVATION:
        return None
    return mirrored


def apply_view(scene: bpy.types.Scene, *, exposure: float = EXPOSURE) -> None:
    """The default look's colour management: AgX, medium-high contrast, ``exposure`` stops."""
    view = scene.view_settings
    view.view_transform = VIEW_TRANSFORM
    try:
        view.look = VIEW_LOOK
    except TypeError:  # a colour configuration without AgX's looks: keep its base look
        pass
    view.exposure = float(exposure)
    view.gamma = 1.0


def add_backdrop(
    collection: bpy.types.Collection, name: str, bounds, *, size_factor: float = 6.0
) -> bpy.types.Object:
    """A square floor plane just under ``bounds`` (min, max corners), several times as wide."""
    lo, hi = Vector(bounds[0]), Vector(bounds[1])
    extent = max((hi - lo).x, (hi - lo).y, (hi - lo).z, 1e-3)
    half = 0.5 * extent * size_factor
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(
        [(-half, -half, 0), (half, -half, 0), (half, half, 0), (-half, half, 0)], [], [(0, 1, 2, 3)]
    )
    mesh.uv_layers.new(name="UVMap")
    obj = bpy.data.objects.new(name, mesh)
    centre = 0.5 * (lo + hi)
    # Slightly below the lowest fluid point so they never z-fight.
    obj.location = (centre.x, centre.y, lo.z - 1e-3 * extent)
    mat = materials.backdrop_material(f"{name} Material", tile=extent / 8.0)
    mesh.materials.append(mat)
    collection.objects.link(obj)
    return obj


def _fits(corners, position, rotation, tan_x, tan_y) -> bool:
    """True if every corner is in front of a camera at ``position`` and inside its view."""
    inverse = rotation.to_matrix().transposed()
    for corner in corners:
        local = inverse @ (corner - position)
        depth = -local.z
        if depth <= 0 or abs(local.x) > tan_x * depth or abs(local.y) > tan_y * depth:
            return False
    return True


def add_camera(
    collection: bpy.types.Collection,
    name: str,
    bounds,
    scene: bpy.types.Scene,
    *,
    elevation: float = CAMERA_ELEVATION,
    azimuth: float = CAMERA_AZIMUTH,
    margin: float = 1.03,
    lens: float = 40.0,
) -> bpy.types.Object:
    """A camera looking at the centre of ``bounds`` from just far enough to see all of it.

    ``azimuth`` is measured from +X around +Z (degrees); the default is a three-quarter view
    from the front-left and a little above, low enough to see the water's side.  The
    distance is the smallest at which the eight corners of the box (grown by ``margin``)
    fit the image.  The camera becomes the scene camera.
    """
    lo, hi = Vector(bounds[0]), Vector(bounds[1])
    centre = 0.5 * (lo + hi)
    half = 0.5 * (hi - lo) * margin
    radius = max(half.length, 1e-3)
    corners = [
        centre + Vector((sx * half.x, sy * half.y, sz * half.z))
        for sx in (-1, 1)
        for sy in (-1, 1)
        for sz in (-1, 1)
    ]
    cam = bpy.data.cameras.new(name)
    cam.lens = lens
    obj = bpy.data.objects.new(name, cam)
    collection.objects.link(obj)

    # With the automatic sensor fit ``cam.angle`` spans the longer image side.
    aspect = (
        scene.render.resolution_x
        * scene.render.pixel_aspect_x
        / max(scene.render.resolution_y * scene.render.pixel_aspect_y, 1e-6)
    )
    tan_long = math.tan(0.5 * cam.angle)
    tan_x, tan_y = (tan_long, tan_long / aspect) if aspect >= 1 else (tan_long * aspect, tan_long)
    el, az = math.radians(elevation), math.radians(azimuth)
    direction = Vector((math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)))
    rotation = (-direction).to_track_quat("-Z", "Y")
    # Bisect the distance: the bounding sphere's distance always fits, a tiny one never does.
    near, far = 1e-3 * radius, radius / math.sin(math.atan(min(tan_x, tan_y))) + radius
    for _ in range(40):
        mid = 0.5 * (near + far)
        if _fits(corners, centre + direction * mid, rotation, tan_x, tan_y):
            far = mid
        else:
            near = mid
    obj.location = centre + direction * far
    obj.rotation_euler = rotation.to_euler()
    cam.clip_start = max(far - 4 * radius, far * 1e-3)
    cam.clip_end = far + 20 * radius
    scene.camera = obj
    return obj
