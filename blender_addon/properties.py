"""Add-on preferences and the settings stored on imported objects.

* :class:`SPH2VDB_Preferences` — how to run the ``sph2vdb`` command in a background process.
* :class:`SPH2VDB_ObjectSettings` (``Object.sph2vdb``) — which part of an imported fluid an
  object is, its folder, the fluid's Volume object, the water preset and the foam generator
  settings shown in the fluid panel.
* :class:`SPH2VDB_JobStatus` (``WindowManager.sph2vdb_job``) — the running background job.
"""

from __future__ import annotations

import bpy
from bpy.props import (
    BoolProperty,
    EnumProperty,
    FloatProperty,
    IntProperty,
    PointerProperty,
    StringProperty,
)

from . import materials
from .output_layout import FOAM_DEFAULTS as _D

ROLES = [
    ("NONE", "None", "Not part of an imported simulation"),
    ("VOLUME", "Fluid Volume", "The VDB sequence every other part reads"),
    ("SURFACE", "Water Surface", "Mesh of the surface level set"),
    ("FOAM", "Foam", "Foam points"),
    ("SPRAY", "Spray", "Spray points"),
    ("BUBBLES", "Bubbles", "Bubble points"),
    ("FOAM_VOLUME", "Foam Volume", "Foam, spray and bubble fog grids"),
    ("SCIENCE", "Scientific Volume", "A grid coloured through a ramp"),
    ("CAMERA", "Camera", "Camera framing the fluid"),
    ("BACKDROP", "Backdrop", "Floor plane"),
    ("LIGHT", "Light", "Sun lamp"),
]

PRESET_ITEMS = [
    (key, value["label"], f"{value['label']} water")
    for key, value in materials.WATER_PRESETS.items()
]


def find_root(obj):
    """The fluid's Volume object for any imported part (itself for the Volume)."""
    if obj is None or not hasattr(obj, "sph2vdb"):
        return None
    settings = obj.sph2vdb
    if settings.role == "VOLUME":
        return obj
    return settings.root


def water_material_of(root):
    """The water material of the fluid whose Volume object is ``root``, if any."""
    for child in root.children if root else ():
        if child.sph2vdb.role == "SURFACE" and child.active_material is not None:
            return child.active_material
    return None


def _preset_changed(self, context):
    mat = water_material_of(find_root(self.id_data))
    if mat is not None:
        materials.apply_water_preset(mat, self.water_preset)


def _refraction_changed(self, context):
    mat = water_material_of(find_root(self.id_data))
    if mat is not None and "Refraction" in mat.node_tree.nodes:
        materials.set_refraction(mat, self.refraction)


class SPH2VDB_FoamSettings(bpy.types.PropertyGroup):
    """Settings of ``sph2vdb foam`` (Ihmsen et al. 2012 diffuse material).

    Defaults equal the generator's; only settings changed here are passed on, so a preset
    keeps its own values for the rest.
    """

    particles: StringProperty(
        name="Particle Files",
        subtype="FILE_PATH",
        default="",
        description="Fluid particle files with velocities (file, folder or glob); empty: "
        "the sources listed in the folder's manifest.json",
    )
    preset: EnumProperty(
        name="Preset",
        default="NONE",
        items=[
            ("NONE", "Default", "The generator's defaults (breaking waves)"),
            ("calm", "Calm", "Little foam, short-lived"),
            ("breaking", "Breaking Waves", "The defaults"),
            ("violent", "Violent Impact", "Much foam, long-lived"),
        ],
    )
    auto_thresholds: BoolProperty(
        name="Automatic Thresholds",
        default=True,
        description="Scale each potential's range to the sequence's own values (scale-free)",
    )
    trapped_air_min: FloatProperty(name="Trapped Air Min", default=_D["trapped_air"][0], min=0.0)
    trapped_air_max: FloatProperty(name="Trapped Air Max", default=_D["trapped_air"][1], min=0.0)
    wave_crest_min: FloatProperty(name="Wave Crest Min", default=_D["wave_crest"][0], min=0.0)
    wave_crest_max: FloatProperty(name="Wave Crest Max", default=_D["wave_crest"][1], min=0.0)
    kinetic_min: FloatProperty(
        name="Kinetic Energy Min",
        default=_D["kinetic"][0],
        min=0.0,
        description="In J/kg (|v|^2 / 2)",
    )
    kinetic_max: FloatProperty(name="Kinetic Energy Max", default=_D["kinetic"][1], min=0.0)
    k_ta: FloatProperty(
        name="Trapped Air Rate",
        default=_D["k_ta"],
        min=0.0,
        description="Particles per fluid particle per second at full trapped air",
    )
    k_wc: FloatProperty(
        name="Wave Crest Rate",
        default=_D["k_wc"],
        min=0.0,
        description="Particles per fluid particle per second at a full crest",
    )
    lifetime_min: FloatProperty(
        name="Lifetime Min",
        default=_D["lifetime_min"],
        min=0.0,
        unit="TIME_ABSOLUTE",
        description="Foam lifetime from the weakest sources, seconds",
    )
    lifetime_max: FloatProperty(
        name="Lifetime Max",
        default=_D["lifetime_max"],
        min=0.0,
        unit="TIME_ABSOLUTE",
        description="Foam lifetime from the strongest sources, seconds",
    )
    k_b: FloatProperty(
        name="Buoyancy",
        default=_D["k_b"],
        min=0.0,
        description="Bubble buoyancy as a fraction of gravity",
    )
    k_d: FloatProperty(
        name="Drag",
        default=_D["k_d"],
        min=0.0,
        description="Bubble drag rate toward the fluid velocity, 1/s",
    )
    spray_max: IntProperty(
        name="Spray Below",
        default=_D["spray_max"],
        min=0,
        description="Fewer fluid neighbours than this: spray",
    )
    bubble_min: IntProperty(
        name="Bubbles Above",
        default=_D["bubble_min"],
        min=0,
        description="More fluid neighbours than this: bubbles",
    )
    radius: FloatProperty(
        name="Radius",
        default=0.0,
        min=0.0,
        unit="LENGTH",
        precision=4,
        description="Mean diffuse particle radius; 0: a fifth of dp",
    )
    seed: IntProperty(name="Seed", default=_D["seed"], min=0)


class SPH2VDB_ObjectSettings(bpy.types.PropertyGroup):
    """Per-object settings of an imported simulation (``Object.sph2vdb``)."""

    role: EnumProperty(name="Role", items=ROLES, default="NONE")
    folder: StringProperty(
        name="Folder", subtype="DIR_PATH", description="The sph2vdb output folder this object reads"
    )
    root: PointerProperty(
        name="Fluid Volume",
        type=bpy.types.Object,
        description="The Volume object of this simulation",
    )
    water_preset: EnumProperty(
        name="Water", items=PRESET_ITEMS, default="clear", update=_preset_changed
    )
    refraction: BoolProperty(
        name="Refraction",
        default=True,
        update=_refraction_changed,
        description="Off: see objects inside the water undistorted",
    )
    foam: PointerProperty(type=SPH2VDB_FoamSettings)


class SPH2VDB_JobStatus(bpy.types.PropertyGroup):
    """State of the background job, shown in panels (``WindowManager.sph2vdb_job``)."""

    running: BoolProperty(default=False)
    progress: FloatProperty(default=0.0, min=0.0, max=1.0, subtype="FACTOR")
    message: StringProperty(default="")


class SPH2VDB_Preferences(bpy.types.AddonPreferences):
    """Where the ``sph2vdb`` command lives."""

    bl_idname = __package__

    command: StringProperty(
        name="sph2vdb Command",
        subtype="FILE_PATH",
        default="",
        description="The sph2vdb executable; empty: found on PATH or next to this Python",
    )
    python: StringProperty(
        name="Python",
        subtype="FILE_PATH",
        default="",
        description="A Python with sph2vdb installed (used as 'python -m sph2vdb' when set)",
    )

    def draw(self, context):
        layout = self.layout
        layout.prop(self, "python")
        layout.prop(self, "command")
        from . import jobs

        try:
            layout.label(text="Runs: " + " ".join(jobs.sph2vdb_command(self)))
        except jobs.JobError as exc:
            layout.label(text=str(exc), icon="ERROR")


def preferences(context=None):
    """The add-on preferences, or None when the add-on was registered as a plain package."""
    context = context or bpy.context
    addon = context.preferences.addons.get(__package__)
    return addon.preferences if addon is not None else None


CLASSES = (
    SPH2VDB_FoamSettings,
    SPH2VDB_ObjectSettings,
    SPH2VDB_JobStatus,
    SPH2VDB_Preferences,
)


def register():
    for cls in CLASSES:
        bpy.utils.register_class(cls)
    bpy.types.Object.sph2vdb = PointerProperty(type=SPH2VDB_ObjectSettings)
    bpy.types.WindowManager.sph2vdb_job = PointerProperty(type=SPH2VDB_JobStatus)


def unregister():
    del bpy.types.WindowManager.sph2vdb_job
    del bpy.types.Object.sph2vdb
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
