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
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import replace

import numpy as np

from . import levelset
from .grids import LEVEL_SET, TILE, SparseGrid


def influence(cap: float, denoise: float, smoothing: int) -> float:
    """Voxels from which a level-set value's computation can read, raw values onwards."""
    solve = cap * math.sqrt(3.0) + 2.0  # the paths of the sweeps, the interface voxels' stencil
    domain = math.ceil(cap / TILE) * TILE + 1  # the band's tiles: interface tiles, dilated
    solves = 1 + (1 if denoise else 0) + smoothing
    return domain + solves * solve + (3 * TILE + 2 if denoise else 0) + smoothing * 1.0


def halo(support: float, pad: float, cap: float, denoise: float, smoothing: int, *,
         surface: bool, widest_voxel: float) -> int:  # fmt: skip
    """Halo, in voxels, around a block for its owned tiles to be exact.

    ``widest_voxel`` is the largest voxel of the grids, in voxels of the
    block's lattice (a coarse velocity tile starting in the block reaches 8 of
    its voxels beyond its origin).
    """
    fog = support + TILE * widest_voxel
    level_set = TILE + influence(cap, denoise, smoothing) + max(support, pad) if surface else 0.0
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
    (the fog's tiles) first: :func:`merge` puts them back in that order.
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


def merge(pieces: list[dict[str, tuple[SparseGrid, np.ndarray | None]]]) -> dict[str, SparseGrid]:
    """One grid per name from the blocks' pieces, tiles in the unblocked splatter's order.

    That order is by tile key, the surface's fog tiles first; the pieces are
    freed grid by grid as the grids are assembled.
    """
    grids = {}
    for name in list(pieces[0]):
        parts = [piece.pop(name) for piece in pieces]
        first = parts[0][0]
        origins = np.concatenate([grid.origins for grid, _ in parts])
        keys = levelset.tile_keys(origins // TILE)
        if first.grid_class == LEVEL_SET:
            near = np.concatenate([near for _, near in parts])
            order = np.lexsort((keys, ~near))
        else:
            order = np.argsort(keys, kind="stable")
        place = np.empty_like(order)  # where each source tile goes
        place[order] = np.arange(len(order))
        values = np.empty((len(order),) + first.values.shape[1:], first.values.dtype)
        at = 0
        for grid, _ in parts:  # placed piece by piece, each freed once placed
            count = len(grid.origins)
            values[place[at : at + count]] = grid.values
            at += count
            grid.values = np.empty((0,) + grid.values.shape[1:], grid.values.dtype)
        del parts
        grids[name] = replace(first, origins=origins[order], values=values)
    return grids
