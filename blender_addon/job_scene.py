"""Preparing the scene of a headless job: import the sequence, or open a .blend and swap it in.

Used by :mod:`blender_addon.render_setup` and :mod:`blender_addon.export_scene`.
Whatever the route, the result tells which scene frame shows which source
frame, read back from the fluid Volume's own sequence settings, so the
frame mapping chosen by the importer (or saved in a user's .blend) is the
one that is rendered.
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass, field

import bpy

from .headless import JobError, progress
from .output_layout import DEFAULT_NAME, frame_file, number_of


@dataclass
class PreparedScene:
    """A scene ready to render or export, and its fluid Volume object."""

    scene: bpy.types.Scene
    volume_object: bpy.types.Object
    bodies: list = field(default_factory=list)  # proxies made from bodies.json
    boundary: list = field(default_factory=list)  # static meshes from boundary.obj

    def scene_frame(self, number: int) -> int:
        """The scene frame at which the Volume sequence shows file ``number``.

        Inverts Blender's mapping ``file = frame - frame_start + 1 + frame_offset``.
        """
        vol = self.volume_object.data
        return int(number) + vol.frame_start - 1 - vol.frame_offset


def fluid_volumes() -> list[bpy.types.Object]:
    """The fluid Volume objects of the current file.

    Those the importer tagged as the fluid's Volume, and any other Volume whose
    sequence reads ``fluid_NNNN.vdb`` files (a scene put together by hand).
    """
    found = []
    for obj in bpy.data.objects:
        if obj.type != "VOLUME":
            continue
        tagged = obj.get("sph2vdb_role") == "VOLUME"
        name = os.path.basename(bpy.path.abspath(obj.data.filepath))
        if tagged or number_of(name) is not None:
            found.append(obj)
    return found


def sequence_span(job: dict) -> tuple[int, int]:
    """First and last file number of the whole sequence in the job's folder."""
    numbers = job.get("sequence") or [f["number"] for f in job["frames"]]
    return min(numbers), max(numbers)


def swap_sequence(job: dict) -> PreparedScene:
    """Open ``job["scene"]["blend"]`` and point its fluid Volumes at the job's folder.

    The Volume keeps the .blend's timing (``frame_start``, ``frame_offset``),
    only its files and length change, so a scene laid out for one run renders
    the next run of the same case unchanged.
    """
    blend = job["scene"]["blend"]
    try:
        bpy.ops.wm.open_mainfile(filepath=blend, load_ui=False)
    except RuntimeError as exc:
        raise JobError(f"{blend}: cannot open ({exc})") from None
    volumes = fluid_volumes()
    if not volumes:
        raise JobError(f"{blend}: no Volume object reading {DEFAULT_NAME}_NNNN.vdb files to swap")
    first, last = sequence_span(job)
    first_file = job.get("first_file") or os.path.join(job["vdb_dir"], frame_file(first))
    for obj in volumes:
        vol = obj.data
        vol.filepath = first_file
        vol.is_sequence = True
        # Keep the saved start frame; the offset makes that frame show file ``first``.
        vol.frame_offset = first - 1
        vol.frame_duration = last - first + 1
        vol.grids.load()
    progress(f"opened {os.path.basename(blend)}, {len(volumes)} volume(s) swapped to the new run")
    return PreparedScene(bpy.context.scene, volumes[0])


def import_sequence(job: dict, **options) -> PreparedScene:
    """Import the job's folder into an empty scene with the add-on's importer.

    ``options`` go to :func:`blender_addon.importer.import_simulation` on top
    of the job's own settings; the importer's warnings become progress lines.
    Floating bodies in ``bodies.json`` get their textured proxies.
    """
    from .importer import SHUTTER, SimulationImportError, import_simulation

    bpy.ops.wm.read_factory_settings(use_empty=True)
    # The importer frames its camera for the scene's aspect ratio: set the size first.
    apply_resolution(bpy.context.scene, job.get("render", {}).get("resolution"))
    settings = job["scene"]
    kwargs = {
        "material": settings.get("preset", "clear"),
        "foam": settings.get("foam", True),
        "motion_blur": settings.get("motion_blur", True),
        "shutter": settings.get("shutter", SHUTTER),
        "backdrop": settings.get("backdrop", True),
        # The tank and obstacles of boundary.obj, the tank's near walls cut away.
        "boundary": settings.get("boundary", True),
        "cutaway": settings.get("cutaway", True),
    }
    for key in ("foam_scale", "foam_density", "smoothing"):
        if settings.get(key) is not None:
            kwargs[key] = settings[key]
    if settings.get("hdri"):
        kwargs["hdri"] = settings["hdri"]
    kwargs.update(options)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            made = import_simulation(job["vdb_dir"], **kwargs)
        except SimulationImportError as exc:
            raise JobError(f"{job['vdb_dir']}: {exc}") from None
    for warning in caught:
        progress(f"warning: {warning.message}")
    bodies = []
    if settings.get("bodies", True):
        bodies = add_bodies(job["vdb_dir"], made.get("collection"))
    boundary = list(made.get("boundary") or [])
    if boundary:
        tanks = sum(o.get("sph2vdb_role") == "TANK" for o in boundary)
        progress(
            f"static boundary from boundary.obj ({len(boundary)} object(s), "
            f"{tanks} tank(s){' cut away' if kwargs['cutaway'] and tanks else ''})"
        )
    return PreparedScene(bpy.context.scene, made["volume"], bodies, boundary)


def apply_resolution(scene: bpy.types.Scene, resolution: dict | None) -> None:
    """Set ``{"size": [w, h]}`` or ``{"percentage": n}`` on the scene; None keeps its own."""
    resolution = resolution or {}
    if "size" in resolution:
        scene.render.resolution_x, scene.render.resolution_y = resolution["size"]
        scene.render.resolution_percentage = 100
    elif "percentage" in resolution:
        scene.render.resolution_percentage = int(resolution["percentage"])


def add_bodies(folder: str, collection) -> list:
    """Textured proxies for the bodies of ``folder/bodies.json``, when there is one."""
    from . import bodies

    path = os.path.join(folder, bodies.BODIES_FILE)
    if not os.path.isfile(path):
        return []
    try:
        made = bodies.add_body_proxies(path, collection=collection)
    except (ValueError, KeyError) as exc:
        raise JobError(f"{path}: {exc}") from None
    kind = "body" if len(made) == 1 else "bodies"
    progress(f"{len(made)} floating {kind} from {bodies.BODIES_FILE}")
    return made


def prepare(job: dict, **options) -> PreparedScene:
    """Set up the job's scene by the route its settings ask for."""
    if job["scene"].get("blend"):
        prepared = swap_sequence(job)
    else:
        prepared = import_sequence(job, **options)
    use_camera(prepared.scene, job["scene"].get("camera"))
    return prepared


def use_camera(scene: bpy.types.Scene, name: str | None) -> None:
    """Make the camera object called ``name`` the scene's camera."""
    if not name:
        return
    obj = bpy.data.objects.get(name)
    if obj is None or obj.type != "CAMERA":
        cameras = ", ".join(o.name for o in bpy.data.objects if o.type == "CAMERA") or "none"
        raise JobError(f"no camera object named {name!r} (cameras: {cameras})")
    scene.camera = obj
