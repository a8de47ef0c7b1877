"""Properties-editor panels: the fluid panel on imported objects, and a texture helper.

The fluid panel (Object tab, "SPH Fluid") appears on every part of an imported simulation and
shows the settings of the whole fluid: its sequence timing (the Volume's own properties), the
water material, motion blur, and the foam generator with its "Generate Foam" button.  While a
background job runs, the status bar shows its progress and a cancel button.
"""

from __future__ import annotations

import bpy

from . import foam_points, glint, importer, nodes, properties


class _FluidPanel:
    bl_space_type = "PROPERTIES"
    bl_region_type = "WINDOW"
    bl_context = "object"

    @classmethod
    def poll(cls, context):
        return properties.find_root(context.object) is not None


class SPH2VDB_PT_fluid(_FluidPanel, bpy.types.Panel):
    """The fluid's folder and what part the selected object is"""

    bl_label = "SPH Fluid"
    bl_idname = "SPH2VDB_PT_fluid"

    def draw(self, context):
        layout = self.layout
        obj = context.object
        root = properties.find_root(obj)
        role = dict((key, label) for key, label, _ in properties.ROLES)[obj.sph2vdb.role]
        layout.label(text=f"{root.name}: {role}")
        layout.prop(root.sph2vdb, "folder", text="")
        layout.operator("sph2vdb.reload", icon="FILE_REFRESH")


class SPH2VDB_PT_fluid_sequence(_FluidPanel, bpy.types.Panel):
    """Which file is shown at which scene frame (the Volume sequence settings)"""

    bl_label = "Sequence"
    bl_parent_id = "SPH2VDB_PT_fluid"

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        root = properties.find_root(context.object)
        vol = root.data
        layout.prop(vol, "frame_start", text="Start")
        layout.prop(vol, "frame_offset", text="Offset")
        layout.prop(vol, "frame_duration", text="Frames")
        layout.prop(vol, "sequence_mode", text="Mode")
        number = importer.file_of_frame(root, context.scene.frame_current)
        layout.label(
            text=f"Frame {context.scene.frame_current} shows file "
            f"{number if number is not None else '(none)'}"
        )


class SPH2VDB_PT_fluid_water(_FluidPanel, bpy.types.Panel):
    """Water material and surface meshing"""

    bl_label = "Water"
    bl_parent_id = "SPH2VDB_PT_fluid"

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        root = properties.find_root(context.object)
        layout.prop(root.sph2vdb, "water_preset")
        layout.prop(root.sph2vdb, "refraction")
        layout.operator("sph2vdb.apply_water_preset").preset = root.sph2vdb.water_preset
        water = properties.water_material_of(root)
        glint_strength = water.node_tree.nodes.get(glint.STRENGTH_NODE) if water else None
        if glint_strength is not None:
            # The sun's irradiance the glint reflects: 0 switches it off.
            layout.prop(glint_strength.outputs[0], "default_value", text="Sun Glint")
        surface = next((c for c in root.children if c.sph2vdb.role == "SURFACE"), None)
        mod = surface.modifiers.get(importer.SURFACE_MODIFIER) if surface else None
        if mod is None:
            return
        if mod.type == "NODES" and mod.node_group is not None:
            for name in ("Threshold", "Adaptivity", "Mean Iterations", "Laplacian Iterations"):
                layout.prop(*nodes.modifier_input_prop(mod, name), text=name)
        elif mod.type == "VOLUME_TO_MESH":
            layout.prop(mod, "threshold")
            layout.prop(mod, "adaptivity")
        if hasattr(surface, "cycles"):
            layout.prop(surface.cycles, "is_caustics_caster", text="Casts Caustics")


class SPH2VDB_PT_fluid_motion(_FluidPanel, bpy.types.Panel):
    """Motion blur from the velocity grid and velocity attributes"""

    bl_label = "Motion Blur"
    bl_parent_id = "SPH2VDB_PT_fluid"
    bl_options = {"DEFAULT_CLOSED"}

    def draw_header(self, context):
        self.layout.prop(context.scene.render, "use_motion_blur", text="")

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        root = properties.find_root(context.object)
        layout.active = context.scene.render.use_motion_blur
        layout.prop(context.scene.render, "motion_blur_shutter", text="Shutter")
        layout.prop(root.data, "velocity_scale", text="Volume Velocity Scale")


class SPH2VDB_PT_fluid_foam(_FluidPanel, bpy.types.Panel):
    """Foam generator settings and the Generate Foam button"""

    bl_label = "Foam"
    bl_parent_id = "SPH2VDB_PT_fluid"

    def draw(self, context):
        layout = self.layout
        root = properties.find_root(context.object)
        foam = root.sph2vdb.foam
        status = context.window_manager.sph2vdb_job
        col = layout.column()
        col.use_property_split = True
        col.prop(foam, "particles")
        col.prop(foam, "preset")
        col.prop(foam, "auto_thresholds")
        sub = col.column(align=True)
        sub.active = not foam.auto_thresholds
        for lo, hi in (
            ("trapped_air_min", "trapped_air_max"),
            ("wave_crest_min", "wave_crest_max"),
            ("kinetic_min", "kinetic_max"),
        ):
            sub.prop(foam, lo)
            sub.prop(foam, hi, text="Max")
        for prop in (
            "k_ta",
            "k_wc",
            "lifetime_min",
            "lifetime_max",
            "k_b",
            "k_d",
            "spray_max",
            "bubble_min",
            "radius",
            "seed",
        ):
            col.prop(foam, prop)
        row = layout.row()
        if status.running:
            row.progress(factor=status.progress, text=status.message[:60] or "Running")
            layout.operator("sph2vdb.cancel_job", icon="CANCEL")
        else:
            row.operator("sph2vdb.generate_foam", icon="MOD_FLUIDSIM")
            if status.message:
                layout.label(text=status.message[:80])
        parts = [c for c in root.children if c.get("sph2vdb_role") in ("FOAM", "SPRAY", "BUBBLES")]
        for part in parts:
            mod = part.modifiers.get(foam_points.MODIFIER)
            if mod is None or mod.node_group is None:
                continue
            row = layout.row()
            row.prop(
                part,
                "hide_render",
                text="",
                invert_checkbox=True,
                emboss=False,
                icon="RESTRICT_RENDER_OFF",
            )
            row.label(text=part.name)
            row.prop(*nodes.modifier_input_prop(mod, "Radius Scale"), text="Size")
            row.prop(*nodes.modifier_input_prop(mod, "Points per Particle"), text="Points")


class SPH2VDB_PT_texture(bpy.types.Panel):
    """Image texture and bump map on any object (Material tab)"""

    bl_label = "Texture (sph2vdb)"
    bl_idname = "SPH2VDB_PT_texture"
    bl_space_type = "PROPERTIES"
    bl_region_type = "WINDOW"
    bl_context = "material"
    bl_options = {"DEFAULT_CLOSED"}

    @classmethod
    def poll(cls, context):
        obj = context.object
        return obj is not None and hasattr(obj.data, "materials")

    def draw(self, context):
        self.layout.operator("sph2vdb.add_texture", icon="TEXTURE")


def draw_status(self, context):
    """Status bar: the running job's progress and a cancel button."""
    status = context.window_manager.sph2vdb_job
    if not status.running:
        return
    row = self.layout.row(align=True)
    row.progress(factor=status.progress, text=status.message[:48] or "sph2vdb")
    row.operator("sph2vdb.cancel_job", text="", icon="CANCEL")


CLASSES = (
    SPH2VDB_PT_fluid,
    SPH2VDB_PT_fluid_sequence,
    SPH2VDB_PT_fluid_water,
    SPH2VDB_PT_fluid_motion,
    SPH2VDB_PT_fluid_foam,
    SPH2VDB_PT_texture,
)


def register():
    for cls in CLASSES:
        bpy.utils.register_class(cls)
    bpy.types.STATUSBAR_HT_header.append(draw_status)


def unregister():
    bpy.types.STATUSBAR_HT_header.remove(draw_status)
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
