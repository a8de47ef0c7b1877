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
from numba import njit, prange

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


@njit(cache=True, parallel=True)
def _cell_keys(positions, inv_size):
    n = positions.shape[0]
    keys = np.empty(n, np.int64)
    for p in prange(n):
        i = np.int64(np.floor(positions[p, 0] * inv_size)) + _OFFSET
        j = np.int64(np.floor(positions[p, 1] * inv_size)) + _OFFSET
        k = np.int64(np.floor(positions[p, 2] * inv_size)) + _OFFSET
        keys[p] = (i << (2 * _BITS)) | (j << _BITS) | k
    return keys


@njit(cache=True)
def _decode(key):
    i = (key >> (2 * _BITS)) & _MASK
    j = (key >> _BITS) & _MASK
    k = key & _MASK
    return i - _OFFSET, j - _OFFSET, k - _OFFSET


@njit(cache=True)
def _encode(i, j, k):
    return ((i + _OFFSET) << (2 * _BITS)) | ((j + _OFFSET) << _BITS) | (k + _OFFSET)


@njit(cache=True, parallel=True)
def _neighbour_table(unique_keys):
    c = unique_keys.shape[0]
    coords = np.empty((c, 3), np.int64)
    table = np.full((c, 27), -1, np.int64)
    for n in prange(c):
        i, j, k = _decode(unique_keys[n])
        coords[n, 0] = i
        coords[n, 1] = j
        coords[n, 2] = k
        slot = 0
        for di in range(-1, 2):
            for dj in range(-1, 2):
                for dk in range(-1, 2):
                    key = _encode(i + di, j + dj, k + dk)
                    at = np.searchsorted(unique_keys, key)
                    if at < c and unique_keys[at] == key:
                        table[n, slot] = at
                    slot += 1
    return coords, table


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
