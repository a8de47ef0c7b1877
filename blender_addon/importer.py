"""The Python API of the add-on: :func:`import_simulation`.

One call turns an sph2vdb output folder into a scene:

* ``<name> Volume`` — a native Volume sequence (no frame handler; Blender loads only the
  file of the current frame), hidden from render, feeding every other part;
* ``<name> Surface`` — the water mesh made by Geometry Nodes from the ``surface`` level set,
  with a ``velocity`` point attribute for motion blur (Volume to Mesh modifier on Blender
  before 5.0, without velocity);
* ``<name> Foam`` / ``Spray`` / ``Bubbles`` — points from ``diffuse_NNNN.ply``;
* optional ``<name> Foam Volume`` (the foam fog grids) and ``<name> Science`` (a grid through
  a colour ramp), both sharing the Volume's datablock and sequence settings;
* the static tank and obstacles of ``boundary.obj`` (when the folder has one), the tank's
  walls on the camera's side cut away for camera rays so the water stays in view;
* a world (physical sky or HDRI), an optional backdrop plane, camera and sun, and the sun's
  highlight on the water where the camera sees calm water mirror it.

Other add-on modules and ``sph2vdb render`` build on this function; its keyword arguments and
the keys of the returned dict are kept stable.
"""

from __future__ import annotations

import dataclasses
import os
import warnings
from dataclasses import dataclass

import bpy
from mathutils import Vector

from . import bodies as bodies_module  # the name `boundary` is a keyword argument
from . import foam_points, gridinfo, materials, nodes
from . import glint as glint_module  # the name `glint` is a keyword argument
from . import lighting as lighting_module  # the name `lighting` is a keyword argument
from .output_layout import MANIFEST
from .sequence import (
    HOLD_LIMIT,
    MissingFileError,
    SimulationImportError,
    contiguous_first_file,
    scan,
)

__all__ = [
    "ImportOptions",
    "import_simulation",
    "build_scene",
    "SimulationImportError",
    "MissingFileError",
    "RESULT_KEYS",
]

SURFACE_MODIFIER = "SPH2VDB Surface"
LIGHTING_CHOICES = ("sky", "hdri", "none")
#: Default render size of diffuse points relative to the particles' physical radius: each
#: particle is drawn as a cloud of points of its own size (see ``foam_points.DIFFUSE_LOOKS``).
FOAM_SCALE = 1.0
#: Default shutter in frames: about a 100 degree shutter, as action footage is shot; water
#: and spray streak along their motion without smearing into a haze (0.5 did, on the dam break).
SHUTTER = 0.3
#: Transparent bounces a ray may make: bubbles and the cut-away walls are crossed this way.
TRANSPARENT_BOUNCES = 32
#: Default mean-filter passes on the level set: removes most of the particle-layer stripes
#: of h = dp splatting while moving the surface by well under a voxel.
SMOOTHING = 2
#: The first Blender whose SDF Grid Mean node is safe under motion blur: 5.0.1 crashed Cycles
#: intermittently (SIGSEGV) when it evaluated the scene at motion-blur steps; 5.3.1 rendered 24
#: blurred frames of the sample with two passes without a fault.  5.1 and 5.2 were not tried.
SMOOTHING_UNDER_BLUR_SINCE = (5, 3, 0)


def default_smoothing(motion_blur: bool) -> int:
    """Mean-filter passes used when the caller gives none (none under blur before 5.3)."""
    if motion_blur and bpy.app.version < SMOOTHING_UNDER_BLUR_SINCE:
        return 0
    return SMOOTHING


#: Keys of the dict :func:`import_simulation` returns (objects are None when not created).
RESULT_KEYS = (
    "collection",
    "volume",
    "surface",
    "foam",
    "spray",
    "bubbles",
    "foam_volume",
    "science",
    "camera",
    "backdrop",
    "sun",
    "world",
    "materials",
    "frames",
    "warnings",
    "boundary",
)


#: The warning of an import on Blender 4.x, whose Geometry Nodes cannot read volume grids.
LEGACY_SURFACE_WARNING = "Blender before 5.0: surface meshed by Volume to Mesh, without velocity"


class SequenceWarning(UserWarning):
    """Something about the input was odd but the import went on (gaps, missing velocity)."""


def _tag(obj, role, root, folder):
    """Record which part of the simulation ``obj`` is (for panels and other modules)."""
    obj["sph2vdb_role"] = role
    if hasattr(obj, "sph2vdb"):
        settings = obj.sph2vdb
        settings.role = role
        settings.folder = folder
        if obj is not root:
            settings.root = root


def _set_frame_rate(scene, time_step, speed):
    """Make playback run at ``speed`` times real time (one file per scene frame)."""
    fps = speed / time_step
    whole = max(1, round(fps))
    scene.render.fps = whole
    scene.render.fps_base = whole / fps


def _velocity_scale(scene, time_step):
    """Factor from the files' m/s to the motion between two displayed frames.

    Cycles blurs ``velocity × shutter / fps``; when one scene frame shows one file the true
    motion per frame is ``velocity × time_step``, so the velocity is scaled by
    ``time_step × fps``.  Without times in the manifest the velocity is used as is.
    """
    if not time_step:
        return 1.0
    return time_step * scene.render.fps / scene.render.fps_base


def _bounds(seq, first_grids, last_grids):
    """World bounds of the fluid: the manifest's if it has them, else the grids' boxes."""
    box = seq.manifest.get("bounds")
    if isinstance(box, dict) and "min" in box and "max" in box:
        return tuple(map(float, box["min"])), tuple(map(float, box["max"]))
    if isinstance(box, list | tuple) and len(box) == 2:
        return tuple(map(float, box[0])), tuple(map(float, box[1]))
    boxes = []
    for grids in (first_grids, last_grids):
        info = grids.get("surface") or grids.get("density")
        if info is not None:
            boxes.append(info.bounds)
    return gridinfo.union(boxes) or ((-1.0, -1.0, 0.0), (1.0, 1.0, 1.0))


def _band_width(seq) -> float:
    """How far the grids reach beyond the water (world units): the band and one voxel."""
    settings = seq.manifest.get("settings")
    if not isinstance(settings, dict):
        return 0.0
    try:
        return (float(settings["half_width"]) + 1.0) * float(settings["voxel_size"])
    except (KeyError, TypeError, ValueError):
        return 0.0


def _volume_material_slot(obj, material):
    """Give ``obj`` its own material while it shares the Volume datablock with others."""
    if not obj.data.materials:
        obj.data.materials.append(None)
    slot = obj.material_slots[0]
    slot.link = "OBJECT"
    slot.material = material


def _box(objects):
    """World box (min, max) of mesh objects, or None for no objects."""
    corners = [obj.matrix_world @ Vector(corner) for obj in objects for corner in obj.bound_box]
    if not corners:
        return None
    return (
        tuple(min(c[i] for c in corners) for i in range(3)),
        tuple(max(c[i] for c in corners) for i in range(3)),
    )


def _floor_box(tanks, fluid_bounds):
    """The tanks' box cut off at the top of the fluid, or None without tanks."""
    box = _box(tanks)
    if box is None:
        return None
    top = min(box[1][2], fluid_bounds[1][2])
    return box[0], (box[1][0], box[1][1], max(top, box[0][2]))


def _new_object(name, data, collection, parent=None):
    obj = bpy.data.objects.new(name, data)
    collection.objects.link(obj)
    if parent is not None:
        obj.parent = parent
    return obj


def _surface_object(name, collection, root, water, velocity_scale, smoothing, adaptivity, legacy):
    mesh = bpy.data.meshes.new(f"{name} Surface")
    obj = _new_object(f"{name} Surface", mesh, collection, root)
    mesh.materials.append(water)
    if legacy:
        # Blender < 5.0: no grid nodes, so the built-in modifier meshes the level set.
        mod = obj.modifiers.new(SURFACE_MODIFIER, "VOLUME_TO_MESH")
        mod.object = root
        mod.grid_name = "surface"
        mod.threshold = 0.0
        mod.adaptivity = adaptivity
        mod.use_smooth_shade = True
        return obj
    mod = obj.modifiers.new(SURFACE_MODIFIER, "NODES")
    mod.node_group = nodes.surface_group()
    nodes.set_modifier_inputs(
        mod,
        Volume=root,
        Material=water,
        Adaptivity=float(adaptivity),
        Mean_Iterations=int(smoothing),
        Velocity_Scale=float(velocity_scale),
    )
    return obj


@dataclass
class ImportOptions:
    """What :func:`import_simulation` builds; its keyword arguments, as one object.

    Field meanings and defaults are those of :func:`import_simulation`'s parameters.
    :meth:`checked` validates them before anything is created.
    """

    name: str | None = None
    frame_offset: int = 0
    sequence_mode: str = "CLIP"
    speed: float | None = None
    material: str = "clear"
    refraction: bool = True
    foam: bool = True
    foam_merged: bool = False
    foam_scale: float = FOAM_SCALE
    foam_density: float = 1.0
    foam_volume: bool = False
    science_grid: str | None = None
    boundary: bool = True
    cutaway: bool = True
    smoothing: int | None = None
    adaptivity: float = 0.0
    motion_blur: bool = True
    shutter: float = SHUTTER
    lighting: str = "sky"
    hdri: str | None = None
    hdri_strength: float = 1.0
    backdrop: bool = True
    camera: bool = True
    sun: bool = True
    glint: bool = True
    color_management: bool = True
    caustics: bool = False
    set_frame_range: bool = True

    def checked(self) -> ImportOptions:
        """A copy with the derived defaults filled in; raises for a bad option or HDRI path."""
        o = dataclasses.replace(self)
        if o.sequence_mode not in nodes.SEQUENCE_MODES:
            choices = ", ".join(nodes.SEQUENCE_MODES)
            raise SimulationImportError(f"sequence_mode must be one of {choices}")
        if o.smoothing is None:
            o.smoothing = default_smoothing(o.motion_blur)
        if o.foam_scale <= 0:
            raise SimulationImportError("foam_scale must be positive")
        if o.foam_density <= 0:
            raise SimulationImportError("foam_density must be positive")
        if o.material not in materials.WATER_PRESETS:
            raise SimulationImportError(
                f"unknown material {o.material!r}; choose from {', '.join(materials.WATER_PRESETS)}"
            )
        if o.hdri:
            o.lighting = "hdri"
        if o.lighting not in LIGHTING_CHOICES:
            raise SimulationImportError(f"lighting must be one of {', '.join(LIGHTING_CHOICES)}")
        if o.lighting == "hdri" and not o.hdri:
            raise MissingFileError("lighting='hdri' needs an hdri file path")
        if o.lighting == "hdri" and not os.path.isfile(bpy.path.abspath(o.hdri)):
            # Checked before anything is created, so a bad path leaves the scene untouched.
            raise MissingFileError(f"HDRI file not found: {o.hdri}")
        return o


def import_simulation(folder, *, scene: bpy.types.Scene | None = None, **options) -> dict:
    """Import an sph2vdb output folder into ``scene`` and return what was created.

    The keyword arguments are the fields of :class:`ImportOptions`; the work is done by
    :func:`build_scene` in small steps.

    Parameters
    ----------
    folder : str or path
        The output folder of ``sph2vdb convert`` (or any ``.vdb`` file inside it).
    name : str, optional
        Prefix of the created objects; default: the folder's name.
    frame_offset : int
        Scene frame ``N + frame_offset`` shows file number ``N`` (default: frame N shows file N).
    sequence_mode : {"CLIP", "EXTEND", "REPEAT", "PING_PONG"}
        What the Volume sequence shows outside its range (Blender's own modes).
    speed : float, optional
        Set the scene frame rate so playback runs ``speed`` times real time (needs the
        manifest's frame times); default: keep the scene's frame rate.
    material : {"clear", "ocean", "murky"}
        Water preset; ``refraction=False`` shows objects inside the water undistorted.
    foam : bool
        Add foam, spray and bubble point objects if ``diffuse_NNNN.ply`` files exist
        (``foam_merged`` uses ``diffuse_merged_NNNN.ply``).
    foam_scale : float
        Render radius of the diffuse points relative to the radius in the files
        (default :data:`FOAM_SCALE`); the "Size" of each point object in the Foam panel.
    foam_density : float
        Number of points drawn per diffuse particle, relative to each type's default
        (``foam_points.DIFFUSE_LOOKS``); fewer for fast previews.
    foam_volume : bool
        Add a Volume object rendering the ``foam``/``spray``/``bubble`` fog grids, if present.
    science_grid : str, optional
        Add a Volume object colouring this grid (e.g. ``"density"`` or an attribute) by a ramp.
    boundary, cutaway : bool
        Import the static tank and obstacles from ``boundary.obj`` when the folder has one;
        with ``cutaway`` the tank's walls between the camera and the water are invisible to
        camera rays (they still cast shadows and show in reflections).
    smoothing, adaptivity : int, float
        Mean-filter passes on the level set before meshing (default :func:`default_smoothing`:
        :data:`SMOOTHING`, but 0 under motion blur before Blender 5.3; 0 meshes the raw level
        set); mesh adaptivity (0..1).
    motion_blur, shutter : bool, float
        Scene motion blur and shutter (in frames).
    lighting : {"sky", "hdri", "none"}
        Physical sky world, an HDRI from ``hdri`` (missing file: ``MissingFileError``), or
        leave the world alone.  Passing ``hdri`` implies ``"hdri"``.
    backdrop, camera : bool
        Add a floor plane under the fluid and a camera framing it (the scene camera).
    sun : bool
        Light the scene with a sun lamp at the sky's sun (crisp shadows and highlights; the
        sky's own sun disc is then off); ``False`` leaves the sun in the sky texture.
    glint : bool
        With the sky, the sun lamp and a scene camera, let the water show the sun's highlight
        where calm water mirrors it into that camera (:mod:`glint`): a highlight without a
        second light or shadow.
    color_management : bool
        Set the default look's view transform, contrast and exposure
        (:func:`lighting.apply_view`); ``False`` keeps the scene's.
    caustics : bool
        Flag surface, backdrop, sun and world for Cycles shadow caustics (adds the sun lamp).
    set_frame_range : bool
        Set the scene's frame range to the sequence.
    scene : bpy.types.Scene, optional
        Default: the context scene.

    Returns
    -------
    dict
        Keys :data:`RESULT_KEYS`: the collection and objects (None when not made),
        ``"world"``, ``"materials"`` (dict by role), ``"frames"`` (file numbers) and
        ``"warnings"`` (list of one-line strings, also issued as :class:`SequenceWarning`).

    Raises
    ------
    SimulationImportError
        No ``.vdb`` files, no ``surface`` grid, a bad option; ``MissingFileError`` (a subclass)
        for a missing HDRI.

    Example
    -------
    >>> made = import_simulation("out", material="ocean", shutter=0.3)   # doctest: +SKIP
    >>> made["surface"].modifiers["SPH2VDB Surface"]                     # doctest: +SKIP
    """
    return build_scene(folder, ImportOptions(**options), scene or bpy.context.scene)


@dataclass
class _Input:
    """What the folder holds, read before anything is created."""

    seq: object
    first_path: object
    first_grids: dict
    last_grids: dict
    warnings: list


def _read_input(folder, o: ImportOptions) -> _Input:
    """Scan the folder and read the grids of its first and last files; collect warnings."""
    seq = scan(folder)
    found = []
    first_path = seq.files[seq.first]
    try:
        first_grids = gridinfo.read_grids(str(first_path))
    except ValueError as exc:
        raise SimulationImportError(str(exc)) from None
    if "surface" not in first_grids:
        have = ", ".join(sorted(first_grids)) or "none"
        raise SimulationImportError(f"{first_path.name} has no 'surface' grid (grids: {have})")
    if "velocity" not in first_grids:
        found.append(f"{first_path.name} has no 'velocity' grid: no motion blur from velocity")
    if o.science_grid and o.science_grid not in first_grids:
        have = ", ".join(sorted(first_grids))
        raise SimulationImportError(
            f"{first_path.name} has no grid {o.science_grid!r} (grids: {have})"
        )
    if seq.gap_count:
        shown = ", ".join(map(str, seq.gaps(5))) + (" ..." if seq.gap_count > 5 else "")
        shows = (
            "each holds the previous file"
            if seq.holds_gaps
            else f"more than {HOLD_LIMIT:,} frames from the first file to the last, so they "
            "are not held and show no water"
        )
        found.append(f"{seq.gap_count:,} missing frame(s) ({shown}): {shows}")
    last_grids = gridinfo.read_grids(str(seq.files[seq.last])) if seq.last != seq.first else {}
    return _Input(seq, first_path, first_grids, last_grids, found)


def _timing(scene, seq, o: ImportOptions) -> float:
    """Set the frame rate for ``speed`` (when given); the velocity scale for motion blur."""
    time_step = seq.time_step
    if o.speed is not None:
        if not time_step:
            raise SimulationImportError(f"speed needs frame times in {MANIFEST}")
        if o.speed <= 0:
            raise SimulationImportError("speed must be positive")
        _set_frame_rate(scene, time_step, o.speed)
    return _velocity_scale(scene, time_step)


def _world(scene, o: ImportOptions):
    """The world first: an unreadable HDRI fails before any object exists."""
    if o.lighting == "sky":
        return lighting_module.sky_world(scene, sun_disc=not (o.sun or o.caustics))
    if o.lighting == "hdri":
        try:
            return lighting_module.hdri_world(scene, o.hdri, strength=o.hdri_strength)
        except FileNotFoundError as exc:
            raise MissingFileError(str(exc)) from None
        except ValueError as exc:
            raise SimulationImportError(str(exc)) from None
    return None


def _volume_root(name, seq, collection, folder_str, vscale, o: ImportOptions):
    """The Volume sequence: scene frame F shows file F - frame_start + 1 + frame_offset."""
    vol = bpy.data.volumes.new(f"{name} Volume")
    vol.filepath = str(contiguous_first_file(seq))
    vol.is_sequence = True
    vol.frame_duration = seq.last - seq.first + 1
    vol.frame_start = seq.first + int(o.frame_offset)
    vol.frame_offset = seq.first - 1
    vol.sequence_mode = o.sequence_mode
    vol.render.precision = "FULL"  # level sets need full float precision
    # ``velocity_grid`` already defaults to "velocity"; assigning it before the grids are
    # loaded fails and clears it, so it is left alone.
    vol.velocity_unit = "SECOND"
    vol.velocity_scale = vscale
    vol.display.wireframe_type = "BOUNDS"
    root = _new_object(f"{name} Volume", vol, collection)
    root.hide_render = True
    root.display_type = "WIRE"
    _tag(root, "VOLUME", root, folder_str)
    if hasattr(root, "sph2vdb"):
        root.sph2vdb.water_preset = o.material
        root.sph2vdb.refraction = o.refraction
    return root


def _add_foam(made, name, seq, collection, root, folder_str, vscale, o: ImportOptions):
    """Foam, spray and bubble points from the diffuse PLY files, when there are any."""
    plys = seq.diffuse_files(merged=o.foam_merged)
    if plys and nodes.has_import_ply_node():
        parts = foam_points.add_diffuse_objects(
            collection,
            name,
            folder_str,
            root,
            velocity_scale=vscale,
            merged=o.foam_merged,
            radius_scale=float(o.foam_scale),
            density=float(o.foam_density),
        )
        for kind, obj in parts.items():
            _tag(obj, kind.upper(), root, folder_str)
            made[kind] = obj
            made["materials"][kind] = obj.active_material
    elif plys:
        made["warnings"].append("this Blender has no Import PLY node (4.3+): foam points skipped")


def _add_foam_volume(made, name, inp, collection, root, folder_str):
    """A Volume object rendering the foam fog grids, when the files have them."""
    vol = root.data
    fog = [g for g in ("foam", "spray", "bubble") if g in inp.first_grids]
    if not fog:
        made["warnings"].append("no foam/spray/bubble grids in the files: run 'sph2vdb foam' first")
        return
    obj = _new_object(f"{name} Foam Volume", vol, collection, root)
    mat = materials.foam_volume_material(f"{name} Foam Volume", grids=fog)
    _volume_material_slot(obj, mat)
    _tag(obj, "FOAM_VOLUME", root, folder_str)
    made["foam_volume"] = obj
    made["materials"]["foam_volume"] = mat


def _add_science(made, name, inp, collection, root, folder_str, grid):
    """A Volume object colouring ``grid`` through a ramp over its value range."""
    value_range = gridinfo.value_range(str(inp.first_path), grid) or (0.0, 1.0)
    mask = "density" if "density" in inp.first_grids else grid
    obj = _new_object(f"{name} Science", root.data, collection, root)
    mat = materials.science_material(grid, value_range, name=f"{name} Science", mask_grid=mask)
    _volume_material_slot(obj, mat)
    _tag(obj, "SCIENCE", root, folder_str)
    made["science"] = obj
    made["materials"]["science"] = mat


def _add_surroundings(made, name, inp, collection, root, folder_str, scene, o: ImportOptions):
    """The static boundary, then the backdrop and camera around it all, and caustics."""
    bounds = _bounds(inp.seq, inp.first_grids, inp.last_grids)
    made["boundary"] = []
    obj_file = inp.seq.folder / bodies_module.BOUNDARY_FILE
    if o.boundary and obj_file.is_file():
        try:
            made["boundary"] = bodies_module.import_boundary(
                str(obj_file),
                collection=collection,
                fluid_bounds=bounds,
                band=_band_width(inp.seq),
                cutaway=o.cutaway,
            )
        except (OSError, ValueError, IndexError) as exc:
            made["warnings"].append(f"{obj_file.name} not imported: {exc}")
    obstacles = [b for b in made["boundary"] if b.get("sph2vdb_role") != "TANK"]
    tanks = [b for b in made["boundary"] if b.get("sph2vdb_role") == "TANK"]
    # The camera frames the fluid, the obstacles in it and the tank's floor up to the water's
    # height (a tall tank's empty upper walls would push the water into a corner of the image);
    # the backdrop goes under everything.
    framed = (
        gridinfo.union([b for b in (bounds, _box(obstacles), _floor_box(tanks, bounds)) if b])
        or bounds
    )
    ground = gridinfo.union([b for b in (bounds, _box(made["boundary"])) if b]) or bounds
    if o.backdrop:
        obj = lighting_module.add_backdrop(collection, f"{name} Backdrop", ground)
        _tag(obj, "BACKDROP", root, folder_str)
        made["backdrop"] = obj
        made["materials"]["backdrop"] = obj.active_material
    if o.camera:
        obj = lighting_module.add_camera(collection, f"{name} Camera", framed, scene)
        _tag(obj, "CAMERA", root, folder_str)
        made["camera"] = obj
    if o.sun or o.caustics:
        rotation = lighting_module.sun_rotation_for(framed)
        sun = lighting_module.add_sun(collection, f"{name} Sun", rotation=rotation)
        if o.lighting == "sky":
            lighting_module.aim_sky_sun(made["world"], rotation=rotation)
        _tag(sun, "LIGHT", root, folder_str)
        made["sun"] = sun
    _aim_glint(made, scene, bounds, o)
    if o.caustics:
        # Cycles traces the refracted light itself: the surface must block shadow rays.
        materials.set_clear_shadows(made["materials"]["water"], False)
        receivers = [made["backdrop"]] if made["backdrop"] else []
        materials.set_caustics(
            casters=[made["surface"]],
            receivers=receivers,
            lights=[made["sun"]],
            world=made["world"],
        )


def _aim_glint(made, scene, bounds, o: ImportOptions):
    """Point the water's glint where the scene camera sees calm water mirror the sun."""
    camera = scene.camera
    direction = None
    # The glint is the sun lamp's reflection: an HDRI or the user's world has its own sun.
    if o.glint and o.lighting == "sky" and made["sun"] is not None and camera is not None:
        # A new object's world matrix is stale until the depsgraph is next evaluated.
        seen_from = camera.location if camera == made["camera"] else camera.matrix_world.translation
        direction = lighting_module.glint_direction(seen_from, bounds)
    glint_module.set_glint(made["materials"]["water"], direction, lighting_module.SUN_STRENGTH)


def _render_settings(scene, seq, o: ImportOptions):
    """Cycles, motion blur and the scene's frame range."""
    render = scene.render
    render.engine = "CYCLES"
    render.use_motion_blur = bool(o.motion_blur)
    render.motion_blur_shutter = float(o.shutter)
    # Light inside wavy water is totally reflected at its surface again and again, a glossy
    # bounce each time: at Blender's 4 such paths end black (dark streaks over the water).
    scene.cycles.glossy_bounces = max(
        scene.cycles.glossy_bounces, scene.cycles.transmission_bounces
    )
    if o.color_management:
        lighting_module.apply_view(scene)
    if o.set_frame_range:
        start = seq.first + int(o.frame_offset)
        scene.frame_start = max(start, 0)
        scene.frame_end = max(start + seq.last - seq.first, scene.frame_start)
        if not scene.frame_start <= scene.frame_current <= scene.frame_end:
            scene.frame_current = scene.frame_start


def build_scene(folder, options: ImportOptions, scene: bpy.types.Scene) -> dict:
    """:func:`import_simulation` with its options as one object, step by step."""
    o = options.checked()
    inp = _read_input(folder, o)
    seq = inp.seq
    name = o.name or seq.folder.name or "Fluid"
    folder_str = str(seq.folder)
    legacy = not nodes.has_grid_nodes()
    if legacy:
        inp.warnings.append(LEGACY_SURFACE_WARNING)
    vscale = _timing(scene, seq, o)
    world = _world(scene, o)

    collection = bpy.data.collections.new(name)  # everything of this import
    scene.collection.children.link(collection)
    root = _volume_root(name, seq, collection, folder_str, vscale, o)
    made = dict.fromkeys(RESULT_KEYS)
    made.update(
        collection=collection,
        volume=root,
        world=world,
        materials={},
        frames=seq.numbers,
        warnings=inp.warnings,
    )

    water = materials.water_material(f"{name} Water", o.material, o.refraction)
    made["materials"]["water"] = water
    surface = _surface_object(
        name, collection, root, water, vscale, o.smoothing, o.adaptivity, legacy
    )
    _tag(surface, "SURFACE", root, folder_str)
    made["surface"] = surface
    if o.foam:
        _add_foam(made, name, seq, collection, root, folder_str, vscale, o)
        # A camera ray crosses every bubble point it meets (they are transparent to it):
        # allow for a dense cloud, or the ray stops there and draws a black speck.
        scene.cycles.transparent_max_bounces = max(
            scene.cycles.transparent_max_bounces, TRANSPARENT_BOUNCES
        )
    if o.foam_volume:
        _add_foam_volume(made, name, inp, collection, root, folder_str)
    if o.science_grid:
        _add_science(made, name, inp, collection, root, folder_str, o.science_grid)
    _add_surroundings(made, name, inp, collection, root, folder_str, scene, o)
    _render_settings(scene, seq, o)

    for message in made["warnings"]:
        warnings.warn(message, SequenceWarning, stacklevel=3)
    return made


def reload_sequence(root: bpy.types.Object) -> None:
    """Make Blender re-read a fluid's files (after ``sph2vdb foam`` rewrote them)."""
    vol = root.data
    path = vol.filepath
    vol.filepath = path  # assigning the path drops the cached grids
    vol.grids.load()


def frame_of_file(root: bpy.types.Object, number: int) -> int:
    """Scene frame at which the fluid shows file ``number`` (inverse of Blender's mapping)."""
    vol = root.data
    return int(number) + vol.frame_start - 1 - vol.frame_offset


def file_of_frame(root: bpy.types.Object, frame: int) -> int | None:
    """File number the fluid shows at scene ``frame`` (None outside a CLIP range)."""
    vol = root.data
    duration = vol.frame_duration
    if duration <= 0:
        return None
    rel = int(frame) - vol.frame_start + 1
    mode = vol.sequence_mode
    if mode == "CLIP" and not 1 <= rel <= duration:
        return None
    if mode == "EXTEND":
        rel = min(max(rel, 1), duration)
    elif mode == "REPEAT":
        rel = (rel - 1) % duration + 1
    elif mode == "PING_PONG":
        period = max(2 * (duration - 1), 1)
        m = (rel - 1) % period
        rel = (m if m < duration else period - m) + 1
    return rel + vol.frame_offset
