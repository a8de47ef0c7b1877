"""OpenVDB output: finding the ``openvdb`` module, building grids from tiles, atomic writes.

The converter never loads Blender: when OpenVDB's bindings are only available
inside the ``bpy`` wheel, the folder that holds them is put on ``sys.path`` and
``openvdb`` is imported from there (about 0.1 s instead of 0.7 s for bpy).
"""

from __future__ import annotations

import glob
import importlib
import importlib.util
import os
import sys

import numpy as np

from ..errors import InputError, Sph2VdbError
from ..output_layout import atomic_write
from ..splat.grids import FOG_VOLUME, LEVEL_SET, TILE, SparseGrid
from ..version import CREATOR

INSTALL_HINT = (
    "OpenVDB's Python module was not found: it comes with Blender's bpy, "
    "install it with \"pip install 'sph2vdb[blender]'\""
)

_openvdb = None


def _bpy_bundled_site_packages() -> list[str]:
    """Folders inside an installed ``bpy`` wheel that hold Blender's bundled Python modules."""
    spec = importlib.util.find_spec("bpy")
    if spec is None or spec.origin is None:
        return []
    root = os.path.dirname(spec.origin)
    pattern = os.path.join(root, "*", "python", "lib", "python3*", "site-packages")
    return sorted(glob.glob(pattern))


def load_openvdb():
    """Import OpenVDB's Python bindings wherever they are installed.

    Tries ``import openvdb``, then the legacy ``pyopenvdb``, then the copy
    bundled in the ``bpy`` wheel (without importing Blender).

    Returns
    -------
    module
        The ``openvdb`` module.

    Raises
    ------
    Sph2VdbError
        With a one-line install hint when no copy is found, or the reason
        when the copy found cannot be loaded.
    """
    global _openvdb
    if _openvdb is not None:
        return _openvdb
    for name in ("openvdb", "pyopenvdb"):
        try:
            _openvdb = importlib.import_module(name)
            return _openvdb
        except ImportError:
            pass
    for folder in _bpy_bundled_site_packages():
        if glob.glob(os.path.join(folder, "openvdb*")):
            sys.path.append(folder)
            try:
                _openvdb = importlib.import_module("openvdb")
                return _openvdb
            except ImportError as error:
                sys.path.remove(folder)
                # found but not loadable (e.g. another TBB already loaded): say why, not "install"
                raise Sph2VdbError(
                    f"OpenVDB's Python module in {folder} cannot be loaded: {error}"
                ) from None
    raise Sph2VdbError(INSTALL_HINT)


def _metadata_value(value):
    """OpenVDB metadata takes bool, int, float, str and 3-tuples; anything else becomes a string."""
    if isinstance(value, (bool, int, float, str)):
        return value
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, (tuple, list, np.ndarray)) and len(value) == 3:
        return tuple(float(v) for v in value)
    return str(value)


# Tiles are copied in blocks of up to _BLOCK^3 tiles (64^3 voxels, 1 MB of floats): one
# copyFromArray of a block costs about a quarter of copying its tiles one call each (each call
# carries some 10 us of set-up, as much as copying the 512 voxels), so blocks that are at least
# _FILL full of tiles are copied at once, with the missing tiles at the background (inactive).
_BLOCK = 8
_FILL = 0.5


def _copy_tiles(out, grid: SparseGrid, tolerance) -> None:
    """Copy the tiles of ``grid`` into the OpenVDB grid ``out`` (see :data:`_BLOCK`)."""
    values = np.ascontiguousarray(grid.values, dtype=np.float32)
    origins = np.asarray(grid.origins, np.int64)
    if len(origins) == 0:
        return
    tail = values.shape[4:]
    background = np.float32(grid.background)
    # tiles entirely at the background add nothing (they would be pruned)
    differs = (values != background).reshape(len(values), -1).any(axis=1)
    if not differs.all():
        values, origins = values[differs], origins[differs]
    tiles = origins // TILE
    block = tiles // _BLOCK
    key = (block - block.min(axis=0)) @ np.array([1 << 42, 1 << 21, 1], np.int64)
    order = np.argsort(key, kind="stable")
    starts = np.flatnonzero(np.r_[True, key[order][1:] != key[order][:-1], True])
    for a, b in zip(starts[:-1], starts[1:], strict=True):
        members = order[a:b]
        lo = tiles[members].min(axis=0)
        span = tiles[members].max(axis=0) - lo + 1
        if len(members) == 1 or len(members) < _FILL * span.prod():
            for t in members.tolist():
                out.copyFromArray(values[t], ijk=tuple(origins[t].tolist()), tolerance=tolerance)
            continue
        dense = np.full((span[0], TILE, span[1], TILE, span[2], TILE) + tail, background)
        at = tiles[members] - lo
        dense[at[:, 0], :, at[:, 1], :, at[:, 2]] = values[members]
        dense = dense.reshape((span[0] * TILE, span[1] * TILE, span[2] * TILE) + tail)
        out.copyFromArray(dense, ijk=tuple((lo * TILE).tolist()), tolerance=tolerance)


def to_openvdb(
    grid: SparseGrid, *, half: bool = False, metadata: dict | None = None, release: bool = False
):
    """Build an OpenVDB grid from a :class:`~sph2vdb.splat.grids.SparseGrid`.

    Level sets get ``signedFloodFill`` so that inactive voxels inside the band
    read as negative (inside).

    Parameters
    ----------
    grid : SparseGrid
    half : bool
        Store floating-point values as 16-bit halves in the file.
    metadata : dict, optional
        Extra metadata for this grid (frame, time, ...).
    release : bool
        Empty ``grid`` (no tiles) once its values are copied, so that its
        arrays can be freed while the OpenVDB grid lives on.
    """
    vdb = load_openvdb()
    if grid.is_vector:
        out = vdb.Vec3SGrid(tuple([float(grid.background)] * 3))
        out.vectorType = vdb.VectorType.CONTRAVARIANT_RELATIVE
        tolerance = (grid.tolerance,) * 3
    else:
        out = vdb.FloatGrid(float(grid.background))
        tolerance = grid.tolerance
    out.name = grid.name
    out.transform = vdb.createLinearTransform(voxelSize=float(grid.voxel_size))
    if grid.grid_class == LEVEL_SET:
        out.gridClass = vdb.GridClass.LEVEL_SET
    elif grid.grid_class == FOG_VOLUME:
        out.gridClass = vdb.GridClass.FOG_VOLUME
    _copy_tiles(out, grid, tolerance)
    if release:
        grid.origins = grid.origins[:0].copy()
        grid.values = grid.values[:0].copy()
    if grid.grid_class == LEVEL_SET:
        out.signedFloodFill()
    out.prune(tolerance)
    out.saveFloatAsHalf = bool(half)
    out.creator = CREATOR
    for key, value in {**grid.metadata, **(metadata or {})}.items():
        if value is not None:
            out[key] = _metadata_value(value)
    return out


def _atomic_write(path: str, grids: list, file_metadata: dict) -> None:
    vdb = load_openvdb()
    atomic_write(path, lambda tmp: vdb.write(tmp, grids=grids, metadata=file_metadata))


def write_vdb(
    path: str | os.PathLike,
    grids: list[SparseGrid],
    metadata: dict | None = None,
    *,
    half: bool = False,
    release: bool = False,
    compress: bool = False,
) -> None:
    """Write grids to one ``.vdb`` file atomically (temporary file, then rename).

    By default the file is written by our own writer (:mod:`sph2vdb.vdb.vdbfile`):
    uncompressed apart from OpenVDB's active-mask scheme, several times faster
    than OpenVDB's Blosc-compressing writer, and read back by OpenVDB and
    Blender exactly as the compressed file.

    Parameters
    ----------
    path : str or os.PathLike
        Destination file; its folder must exist and be writable.
    grids : list of SparseGrid
    metadata : dict, optional
        Metadata set on every grid and on the file (frame, time, source, dp, h ...).
    half : bool
        Store float values as 16-bit halves.
    release : bool
        Empty every SparseGrid (no tiles left) as soon as its OpenVDB grid is
        built, so that its arrays are freed before the next grid is built and
        the file written (peak memory holds one copy of the grids, not two).
        For callers that have no further use for them.
    compress : bool
        Build OpenVDB grids and let OpenVDB write them Blosc-compressed:
        smaller files (about 20 % for a level set, fog and velocity), several times slower.

    Raises
    ------
    OutputError
        When the file cannot be written.
    """
    path = os.fspath(path)
    metadata = {k: v for k, v in (metadata or {}).items() if v is not None}
    file_metadata = {k: _metadata_value(v) for k, v in metadata.items()}
    file_metadata["creator"] = CREATOR
    if not compress:
        _write_own(path, grids, file_metadata, metadata, half=half, release=release)
        return
    vdb_grids = [to_openvdb(g, half=half, metadata=metadata, release=release) for g in grids]
    try:
        _atomic_write(path, vdb_grids, file_metadata)
    finally:
        del vdb_grids


def _write_own(path, grids, file_metadata, metadata, *, half, release) -> None:
    """``write_vdb`` through :mod:`sph2vdb.vdb.vdbfile` (metadata typed as for OpenVDB)."""
    from . import vdbfile

    per_grid = []
    for grid in grids:  # as to_openvdb sets it: creator, then the grid's own, then the frame's
        merged = {"creator": CREATOR, **grid.metadata, **metadata}
        per_grid.append({k: _metadata_value(v) for k, v in merged.items() if v is not None})

    def write(tmp):
        with open(tmp, "wb") as handle:
            vdbfile.write_grids(
                handle, grids, file_metadata, half=half, metadata=per_grid, release=release
            )

    atomic_write(path, write)


def read_vdb(path: str | os.PathLike):
    """Read every grid of a ``.vdb`` file: ``(list of openvdb grids, file metadata)``."""
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise InputError(path, "no such file")
    vdb = load_openvdb()
    try:
        return vdb.readAll(path)
    except Exception as exc:  # openvdb raises plain RuntimeError/ValueError for corrupt files
        raise InputError(path, f"not a readable OpenVDB file ({exc})") from exc


def add_grids(path: str | os.PathLike, grids: list[SparseGrid], *, half: bool = False) -> None:
    """Add grids to an existing ``.vdb`` file (replacing grids of the same name), atomically.

    The new grids inherit the file's metadata (frame, time, source ...).
    """
    path = os.fspath(path)
    existing, file_metadata = read_vdb(path)
    names = {g.name for g in grids}
    inherited = {k: v for k, v in file_metadata.items() if not k.startswith("file_")}
    kept = [g for g in existing if g.name not in names]
    added = [to_openvdb(g, half=half, metadata=inherited) for g in grids]
    try:
        _atomic_write(path, kept + added, file_metadata)
    finally:
        del existing, kept, added


def describe_vdb(path: str | os.PathLike) -> list[dict]:
    """Summarise every grid of a ``.vdb`` file for ``sph2vdb info``.

    Returns
    -------
    list of dict
        Per grid: name, class, type, active voxels, index bbox, value range,
        voxel size and the grid's metadata.
    """
    grids, _ = read_vdb(path)
    rows = []
    for grid in grids:
        meta = dict(grid.metadata)
        rows.append(
            {
                "name": grid.name,
                "class": str(grid.gridClass),
                "type": grid.valueTypeName,
                "active_voxels": int(grid.activeVoxelCount()),
                "bbox": grid.evalActiveVoxelBoundingBox(),
                "range": grid.evalMinMax(),
                "voxel_size": grid.transform.voxelSize()[0],
                "metadata": meta,
            }
        )
    del grids
    return rows
