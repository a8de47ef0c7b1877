"""Child side of ``sph2vdb export-usd``: the imported scene as USD, the surface as Alembic.

Run as ``python -m blender_addon.export_scene JOB.json`` by
:func:`sph2vdb.blender.export.export_usd`. Blender's own exporters do the writing:
``wm.usd_export`` stores the surface mesh with its ``velocities``, the fluid
Volume as OpenVDB asset prims whose file path follows the ``.vdb`` sequence,
foam as points and the bodies with their motion; ``wm.alembic_export`` stores
the surface mesh sequence (its vertex count changes every frame). Files are
written under a ``.partial-`` name and renamed when complete.
"""

from __future__ import annotations

import os

import bpy

from . import job_scene, nodes
from .headless import JobError, check_vdb_files, exit_now, progress, run_main


def _tree_meshes_grid(tree, seen=None) -> bool:
    """Whether a node tree (or a group inside it) turns a grid into a mesh."""
    seen = set() if seen is None else seen
    if tree is None or tree.name in seen:
        return False
    seen.add(tree.name)
    for node in tree.nodes:
        if node.bl_idname in ("GeometryNodeGridToMesh", "GeometryNodeVolumeToMesh"):
            return True
        if node.bl_idname == "GeometryNodeGroup" and _tree_meshes_grid(node.node_tree, seen):
            return True
    return False


def surface_objects(scene: bpy.types.Scene) -> list[bpy.types.Object]:
    """Mesh objects whose geometry is meshed from a grid: the fluid surface."""
    found = []
    for obj in scene.objects:
        if obj.type != "MESH":
            continue
        for mod in obj.modifiers:
            if mod.type == "VOLUME_TO_MESH" or (
                mod.type == "NODES" and _tree_meshes_grid(mod.node_group)
            ):
                found.append(obj)
                break
    return found


DIFFUSE_ROLES = ("FOAM", "SPRAY", "BUBBLES")


def _copy_drivers(source: bpy.types.Object, target: bpy.types.Object) -> None:
    """Recreate ``source``'s drivers on ``target`` (same paths, variables and targets)."""
    if source.animation_data is None:
        return
    for fcurve in source.animation_data.drivers:
        # A scalar property refuses an index, even 0.
        args = (fcurve.data_path, fcurve.array_index) if fcurve.array_index else (fcurve.data_path,)
        new = target.driver_add(*args).driver
        old = fcurve.driver
        new.type = old.type
        new.expression = old.expression
        for var in old.variables:
            copy = new.variables.new()
            copy.name, copy.type = var.name, var.type
            for src, dst in zip(var.targets, copy.targets, strict=True):
                if var.type == "SINGLE_PROP":
                    dst.id_type = src.id_type
                dst.id = src.id
                dst.data_path = src.data_path
                dst.transform_type, dst.transform_space = src.transform_type, src.transform_space


def pointcloud_twin(obj: bpy.types.Object) -> bpy.types.Object:
    """A PointCloud object that evaluates to the same points as the mesh object ``obj``.

    The importer makes foam as an empty mesh whose Geometry Nodes output points; Blender's
    USD exporter writes such an object as an empty Mesh and drops the points, while a
    PointCloud object with the same modifier becomes a ``Points`` prim (with velocities
    and widths). The twin gets the same modifiers, drivers, parent, material and name.
    """
    name = obj.name
    obj.name = name + " (mesh)"  # the twin takes the name, so the USD prim keeps it
    twin = bpy.data.objects.new(name, bpy.data.pointclouds.new(name))
    for collection in obj.users_collection:
        collection.objects.link(twin)
    twin.parent = obj.parent
    twin.matrix_world = obj.matrix_world.copy()
    for material in obj.data.materials:
        twin.data.materials.append(material)
    for mod in obj.modifiers:
        if mod.type != "NODES":
            continue
        copy = twin.modifiers.new(mod.name, "NODES")
        copy.node_group = mod.node_group
        nodes.copy_modifier_inputs(mod, copy)
    _copy_drivers(obj, twin)
    for key in obj.keys():
        if key.startswith("sph2vdb"):
            twin[key] = obj[key]
    obj.hide_render = True  # the exporter's render evaluation now skips the empty mesh
    return twin


def diffuse_as_points(scene: bpy.types.Scene) -> list[bpy.types.Object]:
    """Give every foam/spray/bubble mesh object of the scene its PointCloud twin."""
    meshes = [
        o for o in scene.objects if o.type == "MESH" and o.get("sph2vdb_role") in DIFFUSE_ROLES
    ]
    return [pointcloud_twin(o) for o in meshes]


def _partial(path: str) -> str:
    folder, name = os.path.split(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    return os.path.join(folder, ".partial-" + name)


def _finish(partial: str, path: str, what: str) -> None:
    if not os.path.isfile(partial) or os.path.getsize(partial) == 0:
        raise JobError(f"{path}: Blender's {what} exporter wrote nothing")
    os.replace(partial, path)


def frame_range(prepared, job: dict) -> tuple[int, int]:
    """Scene frames of the job's first and last frame."""
    numbers = [f["number"] for f in job["frames"]]
    return prepared.scene_frame(min(numbers)), prepared.scene_frame(max(numbers))


def export_usd(prepared, path: str, start: int, end: int) -> None:
    """Write the whole scene, animated from ``start`` to ``end``, as USD."""
    scene = prepared.scene
    # The Volume usually only feeds the surface and is hidden from render; the hand-off
    # wants its grids, so make it visible to the exporter's render evaluation.
    for obj in {prepared.volume_object, *job_scene.fluid_volumes()}:
        obj.hide_render = False
    diffuse_as_points(scene)
    scene.frame_start, scene.frame_end = start, end
    scene.frame_set(start)
    partial = _partial(path)
    textures = os.path.join(os.path.dirname(partial), "textures")
    had_textures = os.path.isdir(textures)
    try:
        bpy.ops.wm.usd_export(
            filepath=partial,
            export_animation=True,
            export_meshes=True,
            export_volumes=True,
            export_points=True,
            export_materials=True,
            export_cameras=True,
            export_lights=True,
            relative_paths=True,  # written beside the final name, so relative paths stay right
            evaluation_mode="RENDER",
        )
        _finish(partial, path, "USD")
    finally:
        if os.path.exists(partial):
            os.remove(partial)
        # The exporter makes a textures folder even with no image to copy into it.
        if not had_textures and os.path.isdir(textures) and not os.listdir(textures):
            os.rmdir(textures)


def export_alembic(prepared, path: str, start: int, end: int) -> None:
    """Write the fluid surface mesh sequence from ``start`` to ``end`` as Alembic."""
    scene = prepared.scene
    surfaces = surface_objects(scene)
    if not surfaces:
        raise JobError("the scene has no surface mesh to export as Alembic")
    for obj in scene.objects:
        obj.select_set(obj in surfaces)
    bpy.context.view_layer.objects.active = surfaces[0]
    scene.frame_start, scene.frame_end = start, end
    partial = _partial(path)
    try:
        bpy.ops.wm.alembic_export(
            filepath=partial,
            start=start,
            end=end,
            selected=True,
            init_scene_frame_range=False,
            evaluation_mode="RENDER",
            normals=True,
            uvs=False,
        )
        _finish(partial, path, "Alembic")
    finally:
        if os.path.exists(partial):
            os.remove(partial)


def run_export(job: dict) -> None:
    """Carry out an export job (see :func:`sph2vdb.blender.export.export_job`)."""
    check_vdb_files(job["frames"])
    prepared = job_scene.prepare(job)
    start, end = frame_range(prepared, job)
    output = job["output"]
    if output.get("usd"):
        export_usd(prepared, output["usd"], start, end)
        progress(f"USD {output['usd']} (frames {start}-{end})")
    if output.get("alembic"):
        export_alembic(prepared, output["alembic"], start, end)
        progress(f"Alembic {output['alembic']} (frames {start}-{end})")


if __name__ == "__main__":
    exit_now(run_main(run_export))
