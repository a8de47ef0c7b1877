"""Per-frame output of the generator: PLY point files, merged spheres and fog grids.

For frame ``NNNN`` in ``OUTDIR``:

* ``diffuse_NNNN.ply`` — every diffuse particle: ``x y z vx vy vz`` (float),
  ``type`` (uchar: 0 spray, 1 foam, 2 bubble), ``lifetime`` (float, seconds
  left), ``radius`` (float, m), ``id`` (uint, modulo 2^32);
* ``diffuse_merged_NNNN.ply`` — merged spheres: ``x y z vx vy vz radius``
  (float), ``type`` (uchar);
* fog grids ``foam``, ``spray`` and ``bubble``: added to the converter's
  ``NAME_NNNN.vdb`` (``fluid`` unless ``--name``) when it has written it
  (replacing grids of the same names), else written to ``foam_NNNN.vdb``.
  Each is ``sum_d dp^3 W(x - x_d, h)``: a number density in units of one
  particle per fluid-particle volume, so 1 is as dense as the fluid's own
  particles.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from ...io.ply import read as read_ply
from ...io.ply import write_ply
from ...output_layout import DEFAULT_NAME, diffuse_file, foam_file, frame_file
from ..physics.classify import TYPE_NAMES
from ..physics.merge import merge_spheres
from .generator import FoamResult
from .particles import DiffuseParticles


@dataclass
class OutputOptions:
    """How to write a frame.

    Attributes
    ----------
    dp : float
        Particle spacing (m): the fog weight and default sizes.
    merge_distance : float
        Merge distance (m); 0 writes no merged file.
    voxel_size, splat_h : float
        Fog grid voxel and smoothing length (m).
    kernel : str
        Splatting kernel.
    fog : bool
        Write the fog grids.
    name : str
        The converter's ``--name``: fog grids go into its ``NAME_NNNN.vdb``.
    """

    dp: float
    merge_distance: float
    voxel_size: float
    splat_h: float
    kernel: str = "wendland"
    fog: bool = True
    name: str = DEFAULT_NAME


def diffuse_columns(p: DiffuseParticles) -> dict:
    """PLY columns of the diffuse particles (the layout in the module text)."""
    pos = p.positions.astype(np.float32)
    vel = p.velocities.astype(np.float32)
    return {
        "x": pos[:, 0],
        "y": pos[:, 1],
        "z": pos[:, 2],
        "vx": vel[:, 0],
        "vy": vel[:, 1],
        "vz": vel[:, 2],
        "type": p.types.astype(np.uint8),
        "lifetime": p.lifetime.astype(np.float32),
        "radius": p.radius.astype(np.float32),
        "id": (p.ids % (1 << 32)).astype(np.uint32),
    }


def write_particles(path: str, p: DiffuseParticles, comments=()) -> str:
    """Write ``diffuse_NNNN.ply``."""
    return write_ply(path, diffuse_columns(p), comments=comments)


def write_merged(path: str, p: DiffuseParticles, distance: float, comments=()) -> int:
    """Merge the particles and write ``diffuse_merged_NNNN.ply``; returns the sphere count."""
    s = merge_spheres(p.positions, p.velocities, p.radius, p.types, p.ids, distance)
    pos = s.positions.astype(np.float32)
    vel = s.velocities.astype(np.float32)
    columns = {
        "x": pos[:, 0],
        "y": pos[:, 1],
        "z": pos[:, 2],
        "vx": vel[:, 0],
        "vy": vel[:, 1],
        "vz": vel[:, 2],
        "radius": s.radius.astype(np.float32),
        "type": s.types.astype(np.uint8),
    }
    write_ply(path, columns, comments=comments)
    return len(s.radius)


def fog_grids(p: DiffuseParticles, options: OutputOptions) -> list:
    """Fog grids ``spray``, ``foam`` and ``bubble`` (empty grids for absent types)."""
    from ...splat import splat_fog

    grids = []
    for kind, name in enumerate(TYPE_NAMES):
        pos = p.positions[p.types == kind]
        grid = splat_fog(
            pos,
            options.dp**3,
            voxel_size=options.voxel_size,
            h=options.splat_h,
            kernel=options.kernel,
            name=name,
        )
        grids.append(grid)
    return grids


def write_fog(outdir: str, number: int, p: DiffuseParticles, options: OutputOptions, metadata):
    """Add the fog grids to the converter's ``NAME_NNNN.vdb`` if it exists, else ``foam_NNNN.vdb``.

    Returns
    -------
    str
        The file written.
    """
    from ...vdb import add_grids, write_vdb

    grids = fog_grids(p, options)
    fluid = os.path.join(outdir, frame_file(number, options.name))
    if os.path.exists(fluid):
        add_grids(fluid, grids)
        return fluid
    path = os.path.join(outdir, foam_file(number))
    write_vdb(path, grids, metadata)
    return path


def write_frame(outdir: str, number: int, result: FoamResult, options: OutputOptions) -> list[str]:
    """Write every output file of one frame; returns the paths written."""
    comments = [f"sph2vdb diffuse particles, frame {number}, time {result.time:.9g} s"]
    written = [
        write_particles(os.path.join(outdir, diffuse_file(number)), result.particles, comments)
    ]
    if options.merge_distance > 0:
        path = os.path.join(outdir, diffuse_file(number, merged=True))
        write_merged(path, result.particles, options.merge_distance, comments)
        written.append(path)
    if options.fog:
        metadata = {"frame": number, "time": result.time, "dp": options.dp, "units": "1/dp^3"}
        written.append(write_fog(outdir, number, result.particles, options, metadata))
    return written


def describe_diffuse_file(path: str) -> str:
    """One paragraph about a diffuse PLY for ``sph2vdb info``: counts per type and ranges.

    Examples
    --------
    >>> print(describe_diffuse_file("out/diffuse_0010.ply"))  # doctest: +SKIP
    out/diffuse_0010.ply: 1,234 diffuse particles (spray 12, foam 1,000, bubble 222)
      radius 2.1..5.9 mm, lifetime left 0..3.8 s, speed up to 2.41 m/s
    """
    frame = read_ply(path)
    n = len(frame)
    types = frame.arrays.get("type")
    if types is None:
        return f"{path}: {n:,} points (no type column: not a diffuse particle file)"
    per_type = np.bincount(np.asarray(types, np.int64), minlength=3)
    parts = ", ".join(f"{name} {per_type[k]:,}" for k, name in enumerate(TYPE_NAMES))
    lines = [f"{path}: {n:,} diffuse particles ({parts})"]
    extra = [int(v) for v in np.flatnonzero(per_type[3:]) + 3]
    if extra:
        lines.append(f"  unknown type values: {extra}")
    facts = []
    if n and "radius" in frame.arrays:
        r = frame.arrays["radius"]
        facts.append(f"radius {r.min() * 1e3:.3g}..{r.max() * 1e3:.3g} mm")
    if n and "lifetime" in frame.arrays:
        life = frame.arrays["lifetime"]
        facts.append(f"lifetime left {life.min():.3g}..{life.max():.3g} s")
    if n and frame.velocity is not None:
        facts.append(f"speed up to {np.linalg.norm(frame.velocity, axis=1).max():.3g} m/s")
    if facts:
        lines.append("  " + ", ".join(facts))
    return "\n".join(lines)
