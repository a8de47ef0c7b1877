"""Neighbour search over contiguous runs of cell-sorted particles (fluid with fluid).

The shared cell list sorts cells by key ``(i, j, k)`` with ``k`` fastest, so the
three cells ``(i', j', k-1 .. k+1)`` of one column are adjacent in that order and
their particles form one contiguous run.  The 27 neighbour cells of a cell
therefore collapse into 9 runs, which keeps the inner loops of the foam kernels
short, branch-light and cache friendly.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ...neighbours import CellList, build_cell_list
from .threads import take_all


class SortedCells(NamedTuple):
    """Particles reordered by cell, with 9 column runs per occupied cell.

    Attributes
    ----------
    order : ndarray of int64, shape (N,)
        ``sorted[i] = original[order[i]]``.
    runs : ndarray of int64, shape (C, 9, 2)
        For each occupied cell, the ``[start, end)`` ranges (in sorted order)
        holding every particle of its 27 neighbour cells.
    particle_cell : ndarray of int64, shape (N,)
        Occupied-cell index of each particle, in original order.
    cell_size : float
    neighbours : ndarray of int64, shape (C, 27)
        The shared cell list's neighbour table (-1 for empty neighbours).
    """

    order: np.ndarray
    runs: np.ndarray
    particle_cell: np.ndarray
    cell_size: float
    neighbours: np.ndarray


def column_runs(neighbours, counts_start):
    """Collapse each cell's 27-neighbour table into 9 contiguous ranges.

    Parameters
    ----------
    neighbours : ndarray of int64, shape (C, 27)
        The cell list's neighbour table (slot ``9 (di+1) + 3 (dj+1) + (dk+1)``).
    counts_start : ndarray of int64, shape (C + 1,)
        Start of each cell's particles in the sorted array whose runs are wanted.

    Returns
    -------
    ndarray of int64, shape (C, 9, 2)
        From the start of the first existing cell of each column (dk = -1, 0, 1) to the
        end of its last; zeros for a column without cells.
    """
    columns = np.asarray(neighbours, np.int64).reshape(-1, 9, 3)
    there = columns >= 0
    first = np.take_along_axis(columns, there.argmax(axis=2)[..., None], axis=2)[..., 0]
    last = np.take_along_axis(columns, 2 - there[..., ::-1].argmax(axis=2)[..., None], axis=2)
    some = there.any(axis=2)
    runs = np.zeros(columns.shape[:2] + (2,), np.int64)
    runs[some, 0] = counts_start[first[some]]
    runs[some, 1] = counts_start[last[..., 0][some] + 1]
    return runs


def sort_into_cells(positions: np.ndarray, cell_size: float) -> SortedCells:
    """Bin particles into world-anchored cells and return their column runs.

    Parameters
    ----------
    positions : ndarray, shape (N, 3)
    cell_size : float
        Cell edge; at least the search radius, so 27 cells cover every neighbour.

    Returns
    -------
    SortedCells
    """
    cells: CellList = build_cell_list(positions, cell_size)
    runs = column_runs(cells.neighbours, cells.cell_start)
    return SortedCells(cells.order, runs, cells.particle_cell, cells.cell_size, cells.neighbours)


def gather_columns(a: np.ndarray, order: np.ndarray, dtype=np.float32):
    """``a[order]`` split into contiguous columns, gathered side by side on threads.

    Parameters
    ----------
    a : ndarray, shape (N, K)
    order : ndarray of int64, shape (M,)
    dtype : numpy dtype
        Type of the columns.

    Returns
    -------
    tuple of K ndarrays, shape (M,)

    Examples
    --------
    >>> x, y = gather_columns(np.array([[1.0, 2.0], [3.0, 4.0]]), np.array([1, 0]))
    >>> x.tolist(), y.tolist()
    ([3.0, 1.0], [4.0, 2.0])
    """
    a = np.asarray(a)
    order = np.asarray(order, np.int64)
    columns = take_all([a[:, k] for k in range(a.shape[1])], order)
    return tuple(np.asarray(column, dtype) for column in columns)
