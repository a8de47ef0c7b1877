"""A minimal scene for headless jobs while ``blender_addon.importer`` is not there yet.

Volume sequence (hidden from render) feeding a Geometry Nodes surface mesh
with a ``velocity`` attribute, a glass-like material, a sun, a camera that
frames the volume. Removed once the importer lands.
"""

from __future__ import annotations

import math
import os

import bpy
from mathutils import Vector


def _surface_tree(volume_object) -> bpy.types.NodeTree:
    tree = bpy.data.node_groups.new("sph2vdb_surface", "GeometryNodeTree")
    tree.interface.new_socket("Geometry", in_out="OUTPUT", socket_type="NodeSocketGeometry")
    nodes, links = tree.nodes, tree.links
    info = nodes.new("GeometryNodeObjectInfo")
    info.inputs["Object"].default_value = volume_object
    surface = nodes.new("GeometryNodeGetNamedGrid")
    surface.inputs["Name"].default_value = "surface"
    links.new(info.outputs["Geometry"], surface.inputs["Volume"])
    mesh = nodes.new("GeometryNodeGridToMesh")
    mesh.inputs["Threshold"].default_value = 0.0  # the level set's zero crossing
    links.new(surface.outputs["Grid"], mesh.inputs["Grid"])
    velocity = nodes.new("GeometryNodeGetNamedGrid")
    velocity.data_type = "VECTOR"
    velocity.inputs["Name"].default_value = "velocity"
    links.new(info.outputs["Geometry"], velocity.inputs["Volume"])
    sample = nodes.new("GeometryNodeSampleGrid")
    sample.data_type = "VECTOR"
    links.new(velocity.outputs["Grid"], sample.inputs["Grid"])
    links.new(nodes.new("GeometryNodeInputPosition").outputs[0], sample.inputs["Position"])
    store = nodes.new("GeometryNodeStoreNamedAttribute")
    store.data_type = "FLOAT_VECTOR"
    store.inputs["Name"].default_value = "velocity"
    links.new(mesh.outputs["Mesh"], store.inputs["Geometry"])
    links.new(sample.outputs["Value"], store.inputs["Value"])
    links.new(store.outputs["Geometry"], nodes.new("NodeGroupOutput").inputs[0])
    return tree


def _water_material() -> bpy.types.Material:
    mat = bpy.data.materials.new("sph2vdb_water")
    mat.use_nodes = True
    bsdf = mat.node_tree.nodes.get("Principled BSDF")
    bsdf.inputs["Base Color"].default_value = (0.2, 0.45, 0.8, 1.0)
    bsdf.inputs["Roughness"].default_value = 0.05
    return mat


def _frame_camera(scene, lo: Vector, hi: Vector) -> None:
    cam = bpy.data.objects.new("sph2vdb_camera", bpy.data.cameras.new("sph2vdb_camera"))
    scene.collection.objects.link(cam)
    centre = (lo + hi) / 2
    size = max((hi - lo).length, 1e-3)
    cam.location = centre + Vector((0.0, -1.6 * size, 0.6 * size))
    cam.rotation_euler = (centre - cam.location).to_track_quat("-Z", "Y").to_euler()
    scene.camera = cam


def build(job: dict) -> None:
    """Build the stand-in scene for the job's folder in the current (empty) file."""
    scene = bpy.context.scene
    numbers = job.get("sequence") or [f["number"] for f in job["frames"]]
    first, last = min(numbers), max(numbers)
    vol = bpy.data.volumes.new("fluid")
    vol.filepath = os.path.join(job["vdb_dir"], f"fluid_{first:04d}.vdb")
    vol.is_sequence = True
    vol.frame_start = first
    vol.frame_offset = first - 1
    vol.frame_duration = last - first + 1
    vol.velocity_unit = "SECOND"
    volume_object = bpy.data.objects.new("fluid_volume", vol)
    scene.collection.objects.link(volume_object)
    volume_object.hide_render = True
    surface = bpy.data.objects.new("fluid_surface", bpy.data.meshes.new("fluid_surface"))
    scene.collection.objects.link(surface)
    surface.modifiers.new("surface", "NODES").node_group = _surface_tree(volume_object)
    surface.data.materials.append(_water_material())
    sun = bpy.data.objects.new("sun", bpy.data.lights.new("sun", "SUN"))
    sun.rotation_euler = (math.radians(40), 0.0, math.radians(30))
    scene.collection.objects.link(sun)
    world = bpy.data.worlds.new("sky")
    world.use_nodes = True
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (0.6, 0.7, 0.9, 1.0)
    scene.world = world
    scene.frame_start, scene.frame_end = first, last
    scene.frame_set(job["frames"][len(job["frames"]) // 2]["number"])
    evaluated = volume_object.evaluated_get(bpy.context.evaluated_depsgraph_get())
    corners = [Vector(c) for c in evaluated.bound_box]
    lo = Vector([min(c[i] for c in corners) for i in range(3)])
    hi = Vector([max(c[i] for c in corners) for i in range(3)])
    _frame_camera(scene, lo, hi)
