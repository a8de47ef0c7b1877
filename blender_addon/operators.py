"""Operators: import (File > Import), background conversion and foam, materials, textures.

Long work runs in a child process (:mod:`.jobs`); the operator turns modal, polls the child
on a timer, shows progress in the status bar and imports the result when the child ends.
Without a window (``blender --background``, tests) the same operators wait for the child
instead, so scripts can use them too.
"""

from __future__ import annotations

import os
from pathlib import Path

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, StringProperty
from bpy_extras.io_utils import ImportHelper

from . import foam_points, importer, jobs, materials, nodes, properties
from .output_layout import PARTICLE_SUFFIXES
from .sequence import SimulationImportError, read_manifest

#: The one background job of this Blender session (one at a time keeps the UI simple).
_active: dict = {"job": None, "cancel": False}


def _has_particle_files(folder: Path) -> bool:
    return any(e.name.lower().endswith(PARTICLE_SUFFIXES) for e in os.scandir(folder))


def _is_vdb_input(path: Path) -> bool:
    if path.is_dir():
        return any(e.name.lower().endswith(".vdb") for e in os.scandir(path))
    return path.suffix.lower() in (".vdb", ".json")


# --------------------------------------------------------------------------------------------
# background jobs


class _JobRunner:
    """Mixin: run a :class:`jobs.Job`, modal with a window, blocking without one."""

    _timer = None
    _job: jobs.Job | None = None
    _in_modal = False

    def start_job(self, context, args: list[str], label: str):
        if _active["job"] is not None and _active["job"].running:
            self.report({"ERROR"}, "another sph2vdb job is running; cancel it first")
            return {"CANCELLED"}
        try:
            command = jobs.sph2vdb_command(properties.preferences(context))
            job = jobs.Job(command + args, label=label).start()
        except jobs.JobError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        self._job = job
        _active.update(job=job, cancel=False)
        status = context.window_manager.sph2vdb_job
        status.running, status.progress, status.message = True, 0.0, f"{label}: starting"
        if not self.can_run_modal(context):
            # No event loop to drive a modal timer: wait for the child instead.
            job.wait()
            return self._end(context)
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.2, window=context.window)
        wm.progress_begin(0, 100)
        self.add_modal_handler(context)
        return {"RUNNING_MODAL"}

    @staticmethod
    def can_run_modal(context) -> bool:
        """False in background mode, where no event loop would call :meth:`modal`."""
        return context.window is not None and not bpy.app.background

    def add_modal_handler(self, context):
        # A job started from job_finished() runs under the handler already there.
        if not self._in_modal:
            context.window_manager.modal_handler_add(self)
            self._in_modal = True

    def modal(self, context, event):
        # Cancelled from the status bar's button (Esc is left to the rest of Blender: the UI
        # stays usable while the job runs).
        if _active["cancel"]:
            self._job.cancel()
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        running = self._job.poll()
        status = context.window_manager.sph2vdb_job
        status.progress = self._job.fraction
        status.message = f"{self._job.label}: {self._job.last_line}"[:200]
        context.window_manager.progress_update(int(100 * self._job.fraction))
        if context.workspace is not None:
            context.workspace.status_text_set(f"{self._job.label} {100 * self._job.fraction:.0f}%")
        for area in context.screen.areas if context.screen else ():
            if area.type == "PROPERTIES":
                area.tag_redraw()
        if running:
            return {"PASS_THROUGH"}
        return self._end(context)

    def _end(self, context):
        wm = context.window_manager
        if self._timer is not None:
            wm.event_timer_remove(self._timer)
            self._timer = None
            wm.progress_end()
            if context.workspace is not None:
                context.workspace.status_text_set(None)
        job, self._job = self._job, None
        _active.update(job=None, cancel=False)
        status = wm.sph2vdb_job
        status.running = False
        if job.cancelled:
            status.message = f"{job.label}: cancelled"
            self.report({"WARNING"}, f"{job.label} cancelled")
            return {"CANCELLED"}
        if job.returncode != 0:
            status.message = job.error_message()
            return self.job_failed(context, job)
        status.progress, status.message = 1.0, f"{job.label}: done"
        return self.job_finished(context, job)

    def job_finished(self, context, job):
        """Called when the child exited with 0; may start another job."""
        return {"FINISHED"}

    def job_failed(self, context, job):
        """Called when the child failed; reports its error by default."""
        self.report({"ERROR"}, job.error_message())
        return {"CANCELLED"}


class SPH2VDB_OT_cancel_job(bpy.types.Operator):
    """Stop the running sph2vdb background job"""

    bl_idname = "sph2vdb.cancel_job"
    bl_label = "Cancel sph2vdb Job"

    @classmethod
    def poll(cls, context):
        return _active["job"] is not None

    def execute(self, context):
        _active["cancel"] = True
        return {"FINISHED"}


# --------------------------------------------------------------------------------------------
# import


class SPH2VDB_OT_import_simulation(bpy.types.Operator, ImportHelper, _JobRunner):
    """Import an SPH simulation: an sph2vdb output folder, or raw particle files to convert"""

    bl_idname = "sph2vdb.import_simulation"
    bl_label = "Import SPH Simulation"
    bl_options = {"REGISTER", "UNDO", "PRESET"}

    filter_glob: StringProperty(
        default="*.vdb;*.json;*.vtk;*.vtp;*.vtu;*.bi4;*.ply;*.bgeo;*.bgeo.gz;*.csv;*.npz",
        options={"HIDDEN"},
    )
    directory: StringProperty(subtype="DIR_PATH", options={"HIDDEN", "SKIP_SAVE"})

    # Sequence
    frame_offset: IntProperty(
        name="Frame Offset", default=0, description="Scene frame N + offset shows file N"
    )
    sequence_mode: EnumProperty(
        name="Outside Range",
        default="CLIP",
        items=[
            ("CLIP", "Nothing", "Show nothing before the first and after the last file"),
            ("EXTEND", "Hold", "Hold the first and last file"),
            ("REPEAT", "Repeat", "Loop the sequence"),
            ("PING_PONG", "Ping-Pong", "Play forwards and backwards"),
        ],
    )
    # Water
    material: EnumProperty(name="Water", items=properties.PRESET_ITEMS, default="clear")
    refraction: BoolProperty(
        name="Refraction", default=True, description="Off: see objects inside the water undistorted"
    )
    smoothing: IntProperty(
        name="Smoothing",
        default=0,
        min=0,
        max=20,
        description="Mean-filter passes on the level set before meshing",
    )
    adaptivity: FloatProperty(name="Adaptivity", default=0.0, min=0.0, max=1.0)
    # Foam and volumes
    foam: BoolProperty(
        name="Foam, Spray, Bubbles",
        default=True,
        description="Points from diffuse_NNNN.ply, if the folder has them",
    )
    foam_scale: FloatProperty(
        name="Foam Size",
        default=importer.FOAM_SCALE,
        min=0.01,
        max=20.0,
        description="Render radius of foam, spray and bubbles relative to the radius in the files",
    )
    foam_volume: BoolProperty(
        name="Foam Volume",
        default=False,
        description="Render the foam/spray/bubble fog grids as a volume",
    )
    science_grid: StringProperty(
        name="Scientific Grid",
        default="",
        description="Grid to show through a colour ramp, e.g. density",
    )
    # Static boundary
    boundary: BoolProperty(
        name="Tank and Obstacles",
        default=True,
        description="Import boundary.obj (static tank and obstacles) if the folder has one",
    )
    cutaway: BoolProperty(
        name="Cut Away Near Walls",
        default=True,
        description="The camera sees through the tank walls between it and "
        "the water (shadows and reflections keep them)",
    )
    # Lighting and camera
    lighting: EnumProperty(
        name="Lighting",
        default="sky",
        items=[
            ("sky", "Physical Sky", "Sky texture, no file needed"),
            ("hdri", "HDRI", "Environment map from an image file"),
            ("none", "Keep World", "Leave the scene's world as it is"),
        ],
    )
    hdri: StringProperty(name="HDRI", subtype="FILE_PATH", default="")
    backdrop: BoolProperty(name="Backdrop", default=True)
    camera: BoolProperty(name="Camera", default=True)
    caustics: BoolProperty(name="Shadow Caustics", default=False)
    # Motion blur
    motion_blur: BoolProperty(name="Motion Blur", default=True)
    shutter: FloatProperty(
        name="Shutter",
        default=importer.SHUTTER,
        min=0.0,
        max=2.0,
        description="Shutter time in frames",
    )
    # Conversion of raw particles
    output: StringProperty(
        name="Output Folder",
        subtype="DIR_PATH",
        default="",
        description="Where converted .vdb files go (default: next to the "
        "particle files, in 'sph2vdb')",
    )
    voxel_size: FloatProperty(
        name="Voxel Size",
        default=0.0,
        min=0.0,
        precision=4,
        unit="LENGTH",
        description="0: the converter's default (dp/2)",
    )
    generate_foam: BoolProperty(
        name="Generate Foam",
        default=False,
        description="Also run 'sph2vdb foam' (default settings) before importing",
    )

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        sections = (
            ("Sequence", ("frame_offset", "sequence_mode")),
            ("Water", ("material", "refraction", "smoothing", "adaptivity")),
            ("Foam and Volumes", ("foam", "foam_scale", "foam_volume", "science_grid")),
            ("Boundary", ("boundary", "cutaway")),
            ("Lighting", ("lighting", "hdri", "backdrop", "camera", "caustics")),
            ("Motion Blur", ("motion_blur", "shutter")),
            ("Particle Files", ("output", "voxel_size", "generate_foam")),
        )
        for title, props in sections:
            box = layout.box()
            box.label(text=title)
            for prop in props:
                row = box.row()
                if prop == "hdri":
                    row.enabled = self.lighting == "hdri"
                if prop == "shutter":
                    row.enabled = self.motion_blur
                if prop == "cutaway":
                    row.enabled = self.boundary
                row.prop(self, prop)

    def _options(self) -> dict:
        return {
            "frame_offset": self.frame_offset,
            "sequence_mode": self.sequence_mode,
            "material": self.material,
            "refraction": self.refraction,
            "smoothing": self.smoothing,
            "adaptivity": self.adaptivity,
            "foam": self.foam,
            "foam_scale": self.foam_scale,
            "boundary": self.boundary,
            "cutaway": self.cutaway,
            "foam_volume": self.foam_volume,
            "science_grid": self.science_grid or None,
            "lighting": self.lighting,
            "hdri": self.hdri if self.lighting == "hdri" else None,
            "backdrop": self.backdrop,
            "camera": self.camera,
            "caustics": self.caustics,
            "motion_blur": self.motion_blur,
            "shutter": self.shutter,
        }

    def _chosen_path(self) -> Path:
        if self.filepath and not self.filepath.endswith(("/", "\\")):
            return Path(bpy.path.abspath(self.filepath))
        return Path(bpy.path.abspath(self.directory or self.filepath))

    def execute(self, context):
        path = self._chosen_path()
        if not path.exists():
            self.report({"ERROR"}, f"not found: {path}")
            return {"CANCELLED"}
        if _is_vdb_input(path) or (path.is_dir() and not _has_particle_files(path)):
            # Folders with neither kind of file get the importer's own clear error.
            return self._import(context, path)
        if path.is_file() and path.suffix.lower() not in PARTICLE_SUFFIXES:
            self.report({"ERROR"}, f"not a .vdb, manifest or particle file: {path.name}")
            return {"CANCELLED"}
        source = jobs.sequence_glob(path) if path.is_file() else str(path)
        base = path.parent if path.is_file() else path
        self._out = Path(bpy.path.abspath(self.output)) if self.output else base / "sph2vdb"
        self._source = source
        args = jobs.convert_args(source, str(self._out), voxel_size=self.voxel_size or None)
        return self.start_job(context, args, "sph2vdb convert")

    def job_finished(self, context, job):
        if job.label == "sph2vdb convert" and self.generate_foam:
            args = jobs.foam_args(self._source, str(self._out))
            return self.start_job(context, args, "sph2vdb foam")
        return self._import(context, self._out)

    def job_failed(self, context, job):
        if job.label == "sph2vdb foam":
            # The fluid converted fine: import it without foam rather than not at all.
            self.report({"WARNING"}, f"foam failed, importing without it: {job.error_message()}")
            return self._import(context, self._out)
        return super().job_failed(context, job)

    def _import(self, context, path):
        try:
            made = importer.import_simulation(str(path), scene=context.scene, **self._options())
        except (SimulationImportError, FileNotFoundError, ValueError) as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        for message in made["warnings"]:
            self.report({"WARNING"}, message)
        surface = made["surface"]
        context.view_layer.update()  # new collections join the view layer on update
        for obj in context.view_layer.objects.selected:
            obj.select_set(False)
        if surface.name in context.view_layer.objects:
            surface.select_set(True)
            context.view_layer.objects.active = surface
        self.report({"INFO"}, f"imported {len(made['frames'])} frames from {path}")
        return {"FINISHED"}


def menu_import(self, context):
    self.layout.operator(SPH2VDB_OT_import_simulation.bl_idname, text="SPH simulation (sph2vdb)")


# --------------------------------------------------------------------------------------------
# foam


class SPH2VDB_OT_generate_foam(bpy.types.Operator, _JobRunner):
    """Run 'sph2vdb foam' on this fluid's folder in the background and load the result"""

    bl_idname = "sph2vdb.generate_foam"
    bl_label = "Generate Foam"

    @classmethod
    def poll(cls, context):
        return properties.find_root(context.object) is not None and _active["job"] is None

    def execute(self, context):
        self._root_name = properties.find_root(context.object).name
        root = bpy.data.objects[self._root_name]
        folder = root.sph2vdb.folder
        if not folder or not os.path.isdir(folder):
            self.report({"ERROR"}, f"the fluid's folder does not exist: {folder}")
            return {"CANCELLED"}
        settings = root.sph2vdb.foam
        particles = bpy.path.abspath(settings.particles) if settings.particles else None
        if particles is None:
            particles = jobs.particle_source(folder, read_manifest(Path(folder)))
        if not particles:
            self.report(
                {"ERROR"},
                "cannot find the fluid's particle files: set Particle Files in the Foam panel",
            )
            return {"CANCELLED"}
        args = jobs.foam_args(particles, folder, settings)
        return self.start_job(context, args, "sph2vdb foam")

    def job_finished(self, context, job):
        root = bpy.data.objects.get(self._root_name)
        if root is None:
            return {"CANCELLED"}
        load_foam(root)
        self.report({"INFO"}, "foam generated and loaded")
        return {"FINISHED"}


def load_foam(root: bpy.types.Object) -> dict:
    """After ``sph2vdb foam``: re-read the files and add the foam objects the fluid lacks."""
    importer.reload_sequence(root)
    have = {c.sph2vdb.role for c in root.children}
    folder = root.sph2vdb.folder
    missing = tuple(k for k, _ in foam_points.KINDS if k.upper() not in have)
    made = {}
    has_ply = any(n.startswith("diffuse_") and n.endswith(".ply") for n in os.listdir(folder))
    if missing and has_ply and nodes.has_import_ply_node():
        collection = root.users_collection[0]
        name = root.name.removesuffix(" Volume")
        made = foam_points.add_diffuse_objects(
            collection, name, folder, root, velocity_scale=root.data.velocity_scale, kinds=missing
        )
        for kind, obj in made.items():
            obj["sph2vdb_role"] = kind.upper()
            obj.sph2vdb.role = kind.upper()
            obj.sph2vdb.folder = folder
            obj.sph2vdb.root = root
    return made


# --------------------------------------------------------------------------------------------
# materials and textures


class SPH2VDB_OT_apply_water_preset(bpy.types.Operator):
    """Rebuild the water material of this fluid from a preset (discards edits to it)"""

    bl_idname = "sph2vdb.apply_water_preset"
    bl_label = "Reset Water Material"
    bl_options = {"REGISTER", "UNDO"}

    preset: EnumProperty(name="Water", items=properties.PRESET_ITEMS, default="clear")

    @classmethod
    def poll(cls, context):
        return properties.find_root(context.object) is not None

    def execute(self, context):
        root = properties.find_root(context.object)
        mat = properties.water_material_of(root)
        if mat is None:
            self.report({"ERROR"}, "this fluid has no water surface material")
            return {"CANCELLED"}
        materials.water_material(mat.name, self.preset, root.sph2vdb.refraction, into=mat)
        root.sph2vdb.water_preset = self.preset
        return {"FINISHED"}


class SPH2VDB_OT_add_texture(bpy.types.Operator, ImportHelper):
    """Put an image texture and a bump map from it on the active object's material"""

    bl_idname = "sph2vdb.add_texture"
    bl_label = "Add Texture and Bump"
    bl_options = {"REGISTER", "UNDO"}

    filter_glob: StringProperty(
        default="*.png;*.jpg;*.jpeg;*.tif;*.tiff;*.exr;*.hdr", options={"HIDDEN"}
    )
    bump_strength: FloatProperty(name="Bump Strength", default=0.3, min=0.0, max=1.0)
    scale: FloatProperty(name="Scale", default=1.0, min=1e-4)

    @classmethod
    def poll(cls, context):
        obj = context.object
        return obj is not None and hasattr(obj.data, "materials")

    def execute(self, context):
        try:
            materials.add_texture(
                context.object, self.filepath, bump_strength=self.bump_strength, scale=self.scale
            )
        except (FileNotFoundError, ValueError, RuntimeError) as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        return {"FINISHED"}


class SPH2VDB_OT_reload(bpy.types.Operator):
    """Re-read this fluid's .vdb files from disk"""

    bl_idname = "sph2vdb.reload"
    bl_label = "Reload Files"

    @classmethod
    def poll(cls, context):
        return properties.find_root(context.object) is not None

    def execute(self, context):
        importer.reload_sequence(properties.find_root(context.object))
        return {"FINISHED"}


CLASSES = (
    SPH2VDB_OT_cancel_job,
    SPH2VDB_OT_import_simulation,
    SPH2VDB_OT_generate_foam,
    SPH2VDB_OT_apply_water_preset,
    SPH2VDB_OT_add_texture,
    SPH2VDB_OT_reload,
)


def register():
    for cls in CLASSES:
        bpy.utils.register_class(cls)
    bpy.types.TOPBAR_MT_file_import.append(menu_import)


def unregister():
    bpy.types.TOPBAR_MT_file_import.remove(menu_import)
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
