"""Human-readable descriptions of particle, diffuse-particle and VDB files for ``sph2vdb info``."""

from __future__ import annotations

import os

import numpy as np

from ..io import read_particles
from ..io.sequence import FrameFile, find_frames
from ..io.spacing import nearest_neighbour_spacing
from ..output_layout import converter_name, numbered_files


def _is_diffuse_ply(path: str) -> bool:
    return os.path.basename(path).startswith("diffuse") and path.lower().endswith(".ply")


def describe(path: str) -> str:
    """Describe a ``.vdb`` file's grids, a diffuse file's counts or a particle file's arrays.

    A folder, glob or pattern is described as a sequence: its frame count and
    numbers, then its first file.
    """
    if not os.path.isfile(path):
        return describe_sequence(path)
    if path.lower().endswith(".vdb"):
        return describe_vdb_file(path)
    if _is_diffuse_ply(path):
        from ..foam.runtime.output import describe_diffuse_file

        return describe_diffuse_file(path)
    return describe_particle_file(path)


def describe_sequence(source: str) -> str:
    """The frames of a folder (particle files, or converted ``.vdb`` files), and its first."""
    converted = numbered_files(source, converter_name(source)) if os.path.isdir(source) else {}
    if converted:
        paths = [FrameFile(number, converted[number]) for number in sorted(converted)]
    else:
        paths = find_frames(source)
    numbers = f"numbers {paths[0].number} to {paths[-1].number}" if len(paths) > 1 else ""
    head = f"{source}: {len(paths)} frame{'s' if len(paths) != 1 else ''}"
    return f"{head}{', ' + numbers if numbers else ''}; the first:\n" + describe(paths[0].path)


def describe_vdb_file(path: str) -> str:
    from ..vdb import describe_vdb

    lines = [path]
    for row in describe_vdb(path):
        lo, hi = row["bbox"]
        vmin, vmax = row["range"]
        # an empty grid's bbox is OpenVDB's inverted sentinel: say it is empty instead
        extent = (
            f"bbox {tuple(lo)}..{tuple(hi)}  range {_fmt(vmin)}..{_fmt(vmax)}"
            if row["active_voxels"]
            else "empty"
        )
        lines.append(
            f"  {row['name']:<10} {row['class']:<11} {row['type']:<6} "
            f"{row['active_voxels']:>10,} active voxels  {extent}  voxel {row['voxel_size']:g}"
        )
    meta = describe_vdb(path)[0]["metadata"] if lines[1:] else {}
    facts = {k: meta[k] for k in ("frame", "time", "source", "dp", "h", "creator") if k in meta}
    if facts:
        lines.append("  " + ", ".join(f"{k} {v}" for k, v in facts.items()))
    return "\n".join(lines)


def _fmt(value) -> str:
    if isinstance(value, tuple):
        return "(" + ", ".join(f"{v:.4g}" for v in value) + ")"
    return f"{value:.4g}"


def describe_particle_file(path: str) -> str:
    frame = read_particles(path, particles="all")
    n = len(frame)
    lines = [
        f"{path}: {n:,} particles" + (f", time {frame.time:g} s" if frame.time is not None else "")
    ]
    if n:
        lo, hi = frame.positions.min(axis=0), frame.positions.max(axis=0)
        lines.append(f"  bounds {np.round(lo, 6).tolist()} .. {np.round(hi, 6).tolist()}")
    if n > 1:
        lines.append(
            f"  nearest-neighbour spacing {nearest_neighbour_spacing(frame.positions):.6g}"
        )
    columns = {"velocity": frame.velocity} if frame.velocity is not None else {}
    columns.update(frame.arrays)
    for name, values in columns.items():
        values = np.asarray(values)
        shape = "x".join(str(s) for s in values.shape[1:]) or "1"
        span = ""
        if n and values.dtype.kind in "fiu":
            span = f"  {values.min():.6g} .. {values.max():.6g}"
        lines.append(f"  {name:<10} {str(values.dtype):<8} {shape}{span}")
    for key, value in sorted(frame.meta.items()):
        if isinstance(value, (int, float, str, tuple, list)) and len(str(value)) < 80:
            lines.append(f"  case {key} = {value}")
    return "\n".join(lines)
