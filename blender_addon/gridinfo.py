"""What a ``.vdb`` file holds: grid names, types, world bounds and value ranges.

Uses the ``openvdb`` module bundled with Blender (metadata only, no voxels, for names and
bounds), and falls back to loading the file into a temporary Volume datablock where that
module is not available.
"""

from __future__ import annotations

from dataclasses import dataclass

import bpy


@dataclass
class GridInfo:
    """One grid of a file."""

    name: str
    value_type: str  # "float", "vec3s", ... (openvdb) or FLOAT/VECTOR_FLOAT (Blender)
    grid_class: str  # "level set", "fog volume", "unknown"
    bounds: tuple | None  # ((xmin, ymin, zmin), (xmax, ymax, zmax)) in world space, or None


_openvdb = None


def _module():
    """The ``openvdb`` module, or None if this Blender does not expose it."""
    global _openvdb
    if _openvdb is None:
        try:
            expose = getattr(bpy.utils, "expose_bundled_modules", None)
            if expose is not None:
                expose()
            import openvdb

            _openvdb = openvdb
        except ImportError:
            _openvdb = False
    return _openvdb or None


def _world_box(grid) -> tuple | None:
    meta = grid.metadata
    if "file_bbox_min" not in meta or "file_bbox_max" not in meta:
        return None
    lo = grid.transform.indexToWorld(tuple(meta["file_bbox_min"]))
    hi = grid.transform.indexToWorld(tuple(meta["file_bbox_max"]))
    return (
        tuple(min(a, b) for a, b in zip(lo, hi, strict=True)),
        tuple(max(a, b) for a, b in zip(lo, hi, strict=True)),
    )


def read_grids(path: str) -> dict[str, GridInfo]:
    """Grids of the file at ``path`` by name (raises ``ValueError`` if it cannot be read)."""
    vdb = _module()
    if vdb is not None:
        try:
            grids = vdb.readAllGridMetadata(str(path))
        except Exception as exc:  # noqa: BLE001 - openvdb raises several kinds
            raise ValueError(f"cannot read {path}: {exc}") from None
        out = {}
        for grid in grids:
            out[grid.name] = GridInfo(
                grid.name, grid.valueTypeName, str(grid.gridClass), _world_box(grid)
            )
        del grids
        return out
    return _read_with_blender(path)


def _read_with_blender(path: str) -> dict[str, GridInfo]:
    volume = bpy.data.volumes.new("sph2vdb probe")
    try:
        volume.filepath = str(path)
        if not volume.grids.load():
            raise ValueError(f"cannot read {path}: {volume.grids.error_message}")
        return {g.name: GridInfo(g.name, g.data_type, "unknown", None) for g in volume.grids}
    finally:
        bpy.data.volumes.remove(volume)


def value_range(path: str, grid: str) -> tuple[float, float] | None:
    """Minimum and maximum active value of a float grid, or None if unavailable."""
    vdb = _module()
    if vdb is None:
        return None
    try:
        data = vdb.read(str(path), grid)
        lo, hi = data.evalMinMax()
        del data
    except Exception:  # noqa: BLE001 - a missing grid or a vector grid: no range
        return None
    if isinstance(lo, tuple):
        return None
    return float(lo), float(hi)


def union(boxes) -> tuple | None:
    """Smallest box holding all given boxes (``None`` entries are skipped)."""
    boxes = [b for b in boxes if b]
    if not boxes:
        return None
    lo = tuple(min(b[0][i] for b in boxes) for i in range(3))
    hi = tuple(max(b[1][i] for b in boxes) for i in range(3))
    return lo, hi
