"""Uniform-grid cell lists, shared by the splatter and the foam generator.

Cells are anchored to the world origin (cell ``(i, j, k)`` covers
``[i s, (i + 1) s)`` on each axis), so translating a scene by whole cells moves
every particle to the same relative cell, and the lattice never depends on a
frame's bounding box.  Only occupied cells are stored (sorted keys), so a stray
particle far away costs one cell, not a huge dense array.  With a cell edge of
at least the kernel support, the 27 cells around a particle's cell hold all of
its neighbours: nothing is truncated.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

_BITS = 21
_OFFSET = 1 << (_BITS - 1)  # keys hold cell coordinates in [-2^20, 2^20)
_MASK = (1 << _BITS) - 1


class CellList(NamedTuple):
    """Particles sorted into occupied cells of a uniform grid.

    Attributes
    ----------
    cell_size : float
        Edge length of a cell.
    order : ndarray of int64, shape (N,)
        Particle indices sorted by cell; the particles of cell ``c`` are
        ``order[cell_start[c]:cell_start[c + 1]]``.
    cell_start : ndarray of int64, shape (C + 1,)
    cell_coords : ndarray of int64, shape (C, 3)
        Integer coordinates of each occupied cell.
    particle_cell : ndarray of int64, shape (N,)
        Index (into the occupied cells) of each particle's cell.
    neighbours : ndarray of int64, shape (C, 27)
        For each occupied cell, the indices of the occupied cells among its 27
        neighbours (itself included), or -1 where that neighbour is empty.
    """

    cell_size: float
    order: np.ndarray
    cell_start: np.ndarray
    cell_coords: np.ndarray
    particle_cell: np.ndarray
    neighbours: np.ndarray


# Whole-array NumPy rather than kernels: the same integers, and nothing to compile on a
# first run (the two parallel kernels and their searchsorted cost 6 CPU s to compile).


def _cell_keys(positions, inv_size):
    """The key of each particle's cell: its three cell coordinates packed into an int64."""
    cells = np.floor(positions.astype(np.float64) * inv_size).astype(np.int64) + _OFFSET
    return (cells[:, 0] << (2 * _BITS)) | (cells[:, 1] << _BITS) | cells[:, 2]


def _neighbour_table(unique_keys):
    """Coordinates of the occupied cells (sorted keys) and their 27 neighbours' indices (or -1)."""
    c = unique_keys.shape[0]
    coords = (
        np.stack([(unique_keys >> shift) & _MASK for shift in (2 * _BITS, _BITS, 0)], axis=1)
        - _OFFSET
    )
    steps = np.stack(np.meshgrid(*(np.arange(-1, 2),) * 3, indexing="ij"), -1).reshape(-1, 3)
    # a neighbour's key is the cell's plus its packed step (di slowest): build_cell_list keeps
    # every coordinate two cells inside its field, so no step carries into the next field
    packed_steps = (steps[:, 0] << (2 * _BITS)) + (steps[:, 1] << _BITS) + steps[:, 2]
    keys = unique_keys[:, None] + packed_steps[None, :]
    at = np.minimum(np.searchsorted(unique_keys, keys), max(c - 1, 0))
    found = unique_keys[at] == keys if c else np.zeros(keys.shape, bool)
    table = np.where(found, at, -1).astype(np.int64)
    return coords.astype(np.int64), table


def build_cell_list(positions: np.ndarray, cell_size: float) -> CellList:
    """Sort particles into the occupied cells of a world-anchored uniform grid.

    Parameters
    ----------
    positions : ndarray, shape (N, 3)
        Finite particle positions.
    cell_size : float
        Cell edge; use at least the kernel support radius (``2 h``).

    Returns
    -------
    CellList

    Examples
    --------
    >>> import numpy as np
    >>> cells = build_cell_list(np.zeros((4, 3), np.float32), 0.1)
    >>> len(cells.cell_start) - 1
    1
    """
    positions = np.ascontiguousarray(positions, dtype=np.float32)
    if cell_size <= 0:
        raise ValueError("cell_size must be positive")
    if len(positions):
        extent = np.abs(positions).max() / cell_size
        if extent >= _OFFSET - 2:
            raise ValueError(
                f"particles lie {extent:.3g} cells from the origin; the grid holds {_OFFSET - 2}"
            )
    keys = _cell_keys(positions, np.float64(1.0 / cell_size))
    order = np.argsort(keys, kind="stable")
    sorted_keys = keys[order]
    boundaries = np.flatnonzero(np.diff(sorted_keys)) + 1
    cell_start = np.concatenate(([0], boundaries, [len(keys)])).astype(np.int64)
    if len(keys) == 0:
        cell_start = np.zeros(1, np.int64)
    unique_keys = sorted_keys[cell_start[:-1]]
    coords, table = _neighbour_table(unique_keys)
    particle_cell = np.empty(len(keys), np.int64)
    particle_cell[order] = np.repeat(np.arange(len(unique_keys)), np.diff(cell_start))
    return CellList(float(cell_size), order, cell_start, coords, particle_cell, table)
