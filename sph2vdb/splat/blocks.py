"""A frame splatted in spatial blocks whose grids equal those of the whole frame.

A block is a box of ``block_tiles`` (three edges, in tiles) of the
world-anchored lattice: block ``b`` holds the tiles whose origin lies in
``[b, b + 1) * block_tiles * 8`` voxels, axis by axis.  It is splatted from its
own particles plus those within a halo around it, and keeps only the tiles it
owns, so every tile is computed by exactly one block.  The halo is wide enough
that nothing an owned tile's values follow from is missing:

- a fog, velocity or attribute voxel sums the particles within the kernel's
  support, so the support (plus a tile, for the coarse or separate velocity
  lattices' tiles that start in the block but end beyond it);
- a level-set voxel follows from the raw level set, and which tiles exist,
  within :func:`influence` voxels: each redistancing only moves values along
  paths shorter than ``cap * sqrt(3)`` face steps (every step adds at least
  ``1 / sqrt(3)`` to a distance below ``cap``), the denoising filter reaches
  three tiles (two Gaussians and the interpolation on the half-resolution
  lattice), a smoothing pass one voxel; and a raw value follows from the
  particles within the support, a tile's existence from those within the band's
  reach.

Within a block, particles keep their order in the frame, so every voxel sums
the same particles in the same order as in the whole frame.

The finished tiles do not accumulate in memory: each block's are written to
unnamed temporary files (:class:`Spill`), and the grids handed on map an ordered
copy, so what stays in memory while the blocks run is the particles and the
tiles' origins, not their values.
"""

from __future__ import annotations

import math
import os
import tempfile
from collections.abc import Iterator
from dataclasses import replace

import numpy as np

from . import levelset
from .grids import LEVEL_SET, TILE, SparseGrid


def influence(cap: float, denoise: float, smoothing: int, fill: bool = False) -> float:
    """Voxels from which a level-set value's computation can read, raw values onwards."""
    solve = cap * math.sqrt(3.0) + 2.0  # the paths of the sweeps, the interface voxels' stencil
    domain = math.ceil(cap / TILE) * TILE + 1  # the band's tiles: interface tiles, dilated
    solves = 1 + (1 if denoise else 0) + smoothing + (1 if fill else 0)
    return domain + solves * solve + (3 * TILE + 2 if denoise else 0) + smoothing * 1.0


def halo(support: float, pad: float, cap: float, denoise: float, smoothing: int, *,
         surface: bool, widest_voxel: float, fill: bool = False) -> int:  # fmt: skip
    """Halo, in voxels, around a block for its owned tiles to be exact.

    ``widest_voxel`` is the largest voxel of the grids, in voxels of the
    block's lattice (a coarse velocity tile starting in the block reaches 8 of
    its voxels beyond its origin).
    """
    fog = support + TILE * widest_voxel
    level_set = (
        TILE + influence(cap, denoise, smoothing, fill) + max(support, pad) if surface else 0.0
    )
    return int(math.ceil(max(fog, level_set))) + 2


def split(
    positions: np.ndarray, voxel_size: float, block_tiles, halo_voxels: int, pad: float
) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """``(block, rows)`` of every block that may own a tile: its coordinates and its particles.

    ``rows`` are the indices, in the frame's order, of the particles within
    ``halo_voxels`` of the block; blocks are those within ``pad`` voxels (the
    farthest a tile lies from a particle) of a particle, in lexicographic order.
    """
    width = np.broadcast_to(np.asarray(block_tiles, np.int64), 3) * TILE
    cells = np.empty(positions.shape, np.int32)  # voxel indices, a chunk at a time
    for start in range(0, len(positions), 1 << 20):
        part = positions[start : start + (1 << 20)] * np.float64(1.0 / voxel_size)
        cells[start : start + len(part)] = np.floor(part)
    reach = np.ceil((pad + TILE) / width).astype(np.int64)
    held = np.unique(np.floor_divide(cells, width), axis=0)
    spans = [np.arange(-r, r + 1) for r in reach]
    offsets = np.stack(np.meshgrid(*spans, indexing="ij"), -1).reshape(-1, 3)
    candidates = np.unique((held[:, None, :] + offsets).reshape(-1, 3), axis=0)
    inside = np.empty(len(positions), np.bool_)
    for block in candidates:
        lo = block * width - halo_voxels
        hi = (block + 1) * width + halo_voxels
        inside[:] = True
        for a in range(3):  # one axis at a time: no (N, 3) temporaries
            inside &= (cells[:, a] >= lo[a]) & (cells[:, a] < hi[a])
        rows = np.flatnonzero(inside)
        if len(rows):
            yield block, rows


def owner(origins: np.ndarray, grid_voxel: float, voxel_size: float, block_tiles):
    """The block owning each tile of a grid: the one holding its origin (block coordinates).

    In float64: for lattices whose voxel is a whole number of the block
    lattice's voxels this is exact; for others it is still one owner per tile.
    """
    scale = grid_voxel / voxel_size / (np.broadcast_to(np.asarray(block_tiles), 3) * TILE)
    return np.floor(origins * scale).astype(np.int64)


def owned(
    grids: dict[str, SparseGrid], block: np.ndarray, voxel_size: float, block_tiles
) -> dict[str, tuple[SparseGrid, np.ndarray | None]]:
    """The tiles of each grid that ``block`` owns; for the surface, also which are fog tiles.

    The unblocked splatter lists a surface's tiles within the kernel's reach
    (the fog's tiles) first: :class:`Spill` puts them back in that order.
    """
    out = {}
    fog_keys = levelset.tile_keys(grids["density"].origins // TILE)
    for name, grid in grids.items():
        mine = np.all(owner(grid.origins, grid.voxel_size, voxel_size, block_tiles) == block, 1)
        near = None
        if grid.grid_class == LEVEL_SET:
            near = np.isin(levelset.tile_keys(grid.origins[mine] // TILE), fog_keys)
        out[name] = (replace(grid, origins=grid.origins[mine], values=grid.values[mine]), near)
    return out


class Spill:
    """The blocks' owned tiles, written to unnamed files as they come, read back in order.

    Only each tile's origin (and, for the surface, whether it is a fog tile) stays in
    memory; the values go to one temporary file a grid in ``folder`` (unnamed: removed by
    the system when the last reference goes, even if the process is killed).  :meth:`grids`
    puts every grid's tiles into the unblocked splatter's order in a second file and
    maps it, so the grids handed on hold the frame's values without holding its memory.
    """

    def __init__(self, folder: str | None):
        self.folder = folder
        self.files: dict[str, object] = {}
        self.heads: dict[str, SparseGrid] = {}  # each grid's first piece, emptied: its settings
        self.origins: dict[str, list[np.ndarray]] = {}
        self.near: dict[str, list[np.ndarray]] = {}

    def add(self, pieces: dict[str, tuple[SparseGrid, np.ndarray | None]], names) -> None:
        """Write the tiles of the grids ``names`` from one block's :func:`owned` pieces."""
        for name in names:
            grid, near = pieces[name]
            if name not in self.files:
                self.files[name] = tempfile.TemporaryFile(dir=self.folder)
                self.heads[name] = replace(
                    grid, origins=grid.origins[:0].copy(), values=grid.values[:0].copy()
                )
                self.origins[name], self.near[name] = [], []
            self.files[name].write(np.ascontiguousarray(grid.values, np.float32).data)
            self.origins[name].append(grid.origins)
            if near is not None:
                self.near[name].append(near)

    def grids(self) -> dict[str, SparseGrid]:
        """One grid per name, tiles by key (the surface's fog tiles first), values mapped."""
        out = {}
        for name in list(self.files):
            head, source = self.heads.pop(name), self.files.pop(name)
            origins = np.concatenate(self.origins.pop(name))
            keys = levelset.tile_keys(origins // TILE)
            near = self.near.pop(name)
            if head.grid_class == LEVEL_SET:
                order = np.lexsort((keys, ~np.concatenate(near)))
            else:
                order = np.argsort(keys, kind="stable")
            del keys
            with source:
                values = _reordered(source, order, head.values.shape[1:], self.folder)
            out[name] = replace(head, origins=origins[order], values=values)
        return out


_COPY_BYTES = 8 << 20  # bytes of tiles moved at a time from the spill to the ordered file


def _reordered(source, order: np.ndarray, shape: tuple, folder: str | None) -> np.ndarray:
    """Tiles ``order`` of the spill ``source`` in an ordered file, mapped read-only."""
    if len(order) == 0:
        return np.empty((0,) + shape, np.float32)
    tile = int(np.prod(shape)) * 4
    step = max(1, _COPY_BYTES // tile)
    buffer = np.empty((min(step, len(order)),) + shape, np.float32)
    source.flush()  # a last piece smaller than the file's buffer is not on disk yet
    fd = source.fileno()
    target = tempfile.TemporaryFile(dir=folder)
    with target:
        for at in range(0, len(order), step):
            wanted = order[at : at + step]
            # runs of consecutive source tiles: one read each (a block's row of tiles)
            cuts = np.flatnonzero(np.diff(wanted) != 1) + 1
            starts, ends = np.r_[0, cuts], np.r_[cuts, len(wanted)]
            chunk = buffer[: len(wanted)]
            view = memoryview(chunk.reshape(-1)).cast("B")
            for a, b in zip(starts.tolist(), ends.tolist(), strict=True):
                want = (b - a) * tile
                if os.preadv(fd, [view[a * tile : b * tile]], int(wanted[a]) * tile) != want:
                    raise OSError("the blocks' temporary file was cut short")
            target.write(view)
        target.flush()
        return np.memmap(target, np.float32, "r", shape=(len(order),) + shape)
