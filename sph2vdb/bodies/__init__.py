"""Rigid bodies of an SPH run: per-frame rigid transforms, ``bodies.json``, the static boundary.

DualSPHysics moves floating and moving bodies as rigid sets of boundary particles.
Rendering wants a mesh that keeps its texture while it moves, so instead of
re-meshing the particles every frame we fit one rigid transform per frame
(least squares, Kabsch with a guard against reflections) that maps the body's
particles at the first frame (its *rest pose*) onto their positions at that
frame.  Particles are matched across frames by ``Idp``, because the solver
reorders them between outputs.

The fixed boundary (tank, obstacles) does not move; :func:`boundary_meshes`
turns it into a static mesh, preferring GenCase's own shape outlines
(``<Case>_<Shape>_Dp.vtk``, real polygons) and falling back to a voxel surface of
the boundary particles when there are none.

Examples
--------
>>> import sph2vdb.bodies as bodies
>>> info = bodies.bodies_from_sequence("dambreak_box_v54/data", "out")  # doctest: +SKIP
>>> tracks = bodies.read_bodies_json("out/bodies.json")  # doctest: +SKIP
>>> tracks[0].mk, tracks[0].rms.max() < 1e-4  # doctest: +SKIP
(60, True)
"""

from __future__ import annotations

from .boundary import (
    Mesh,
    boundary_meshes,
    boundary_points,
    outline_meshes,
    voxel_surface,
    write_obj,
)
from .fit import (
    TYPE_FIXED,
    TYPE_FLOATING,
    TYPE_MOVING,
    BodyTrack,
    continuous_quaternions,
    fit_bodies,
    fit_rigid,
    rotation_to_quaternion,
)
from .sequence import bodies_from_sequence
from .tracks import read_bodies_json, write_bodies_json

__all__ = [
    "TYPE_FIXED",
    "TYPE_FLOATING",
    "TYPE_MOVING",
    "BodyTrack",
    "Mesh",
    "bodies_from_sequence",
    "boundary_meshes",
    "boundary_points",
    "continuous_quaternions",
    "fit_bodies",
    "fit_rigid",
    "outline_meshes",
    "read_bodies_json",
    "rotation_to_quaternion",
    "voxel_surface",
    "write_bodies_json",
    "write_obj",
]
