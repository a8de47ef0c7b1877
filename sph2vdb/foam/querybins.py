"""Binning for "which fluid particles are near this point" at many arbitrary points.

Diffuse particles search the fluid once per sub-step, so the search structure
is rebuilt every sub-step and must be cheap, and the search loop must run in
long contiguous stretches (a vectorised loop over 13 candidates is mostly
set-up; over 50 it runs at about 0.4 ns a candidate here, three times faster).

The fluid is sorted by a world-anchored key ``(i, j, k)`` (k fastest) of cells
``2R x 2R x R/Z_SPLIT`` for a search radius R.  A query at distance < R from a
wide cell's edge can only reach the next wide cell on that side, so its
neighbours lie in 2 x 2 of the wide columns, chosen by the quadrant of the
cell the query is in; in each column the sub-cells ``k - Z_SPLIT .. k +
Z_SPLIT`` are consecutive keys, so each column is one contiguous run of the
sorted fluid.  Queries are sorted by (quadrant, i, j, k); within one quadrant
every column's key grows with the query's key, so all runs are found by
monotone merge sweeps rather than searches.  Queries are visited in that
order, so neighbouring queries read the same fluid memory.

Sorting reuses the previous sub-step's order as a hint: the particles have
moved little, so the stable sort (timsort) sees an almost sorted input.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit, prange

_BITS = 20
_MASK = (1 << _BITS) - 1
_CENTRE = 1 << (_BITS - 1)  # coordinates in [-2^19, 2^19) are stored as 0 .. 2^20 - 1
Z_SPLIT = 2  # sub-cells per search radius along z: runs span 2.5 R instead of 3 R


class QueryBins(NamedTuple):
    """Fluid and query points sorted by cell, with the fluid runs around each query cell.

    Attributes
    ----------
    fluid_order : ndarray of int64, shape (N,)
        Fluid indices in key order.
    query_order : ndarray of int64, shape (M,)
        Query indices in key order.
    query_cell : ndarray of int64, shape (M,)
        For the t-th query in that order, the index of its cell in ``runs``.
    runs : ndarray of int64, shape (U, 4, 2)
        ``[start, end)`` in the sorted fluid of the 4 columns around each
        occupied query cell.
    """

    fluid_order: np.ndarray
    query_order: np.ndarray
    query_cell: np.ndarray
    runs: np.ndarray


@njit(cache=True, parallel=True)
def _keys(pos, inv_wide, inv_z, with_quadrant):
    n = pos.shape[0]
    keys = np.empty(n, np.int64)
    limit = np.float64(_CENTRE - 2 * Z_SPLIT)
    outside = 0
    for p in prange(n):
        if (
            abs(pos[p, 0] * inv_wide) >= limit
            or abs(pos[p, 1] * inv_wide) >= limit
            or abs(pos[p, 2] * inv_z) >= limit
        ):
            outside += 1
        # Coordinates in units of half a wide cell (= R): parity gives the quadrant.
        hx = np.int64(math.floor(np.float64(pos[p, 0]) * inv_wide * 2.0))
        hy = np.int64(math.floor(np.float64(pos[p, 1]) * inv_wide * 2.0))
        k = np.int64(math.floor(np.float64(pos[p, 2]) * inv_z)) + _CENTRE
        i = (hx >> 1) + _CENTRE  # arithmetic shift: floor(hx / 2) for negative hx too
        j = (hy >> 1) + _CENTRE
        key = (i << (2 * _BITS)) | (j << _BITS) | k
        if with_quadrant:
            key |= ((hx & 1) << (3 * _BITS + 1)) | ((hy & 1) << (3 * _BITS))
        keys[p] = key
    return keys, outside


@njit(cache=True)
def _cells(sorted_keys):
    """Distinct keys of a sorted key array and where each one's run starts (plus the end)."""
    n = sorted_keys.shape[0]
    count = 1 if n else 0
    for p in range(1, n):
        if sorted_keys[p] != sorted_keys[p - 1]:
            count += 1
    keys = np.empty(count, np.int64)
    start = np.empty(count + 1, np.int64)
    c = 0
    for p in range(n):
        if p == 0 or sorted_keys[p] != sorted_keys[p - 1]:
            keys[c] = sorted_keys[p]
            start[c] = p
            c += 1
    start[count] = n
    return keys, start


@njit(cache=True, parallel=True)
def _sweep(fluid_cells, fluid_start, query_cells, quadrant_start):
    """Runs of the 4 columns around every query cell, by 32 monotone merges."""
    n = fluid_cells.shape[0]
    runs = np.zeros((query_cells.shape[0], 4, 2), np.int64)
    cell_mask = (np.int64(1) << (3 * _BITS)) - 1
    for task in prange(32):
        quadrant = task // 8
        col = (task // 2) % 4
        upper = task % 2
        # Lower half of a wide cell: columns i-1 and i; upper half: i and i+1.
        di = col // 2 - 1 + (quadrant >> 1)
        dj = col % 2 - 1 + (quadrant & 1)
        # Fields never borrow (coordinates stay inside their bits), so a
        # neighbour's key is the cell's key plus a constant.
        shift = (di << (2 * _BITS)) + (dj << _BITS) + (Z_SPLIT if upper else -Z_SPLIT)
        p = 0
        for c in range(quadrant_start[quadrant], quadrant_start[quadrant + 1]):
            target = (query_cells[c] & cell_mask) + shift
            if upper:
                while p < n and fluid_cells[p] <= target:
                    p += 1
            else:
                while p < n and fluid_cells[p] < target:
                    p += 1
            runs[c, col, upper] = fluid_start[p]
    return runs


def _sorted(keys: np.ndarray, hint: np.ndarray | None) -> np.ndarray:
    if hint is not None and len(hint) == len(keys):
        return hint[np.argsort(keys[hint], kind="stable")]
    return np.argsort(keys, kind="stable")


def bin_queries(
    fluid: np.ndarray,
    queries: np.ndarray,
    radius: float,
    *,
    fluid_hint: np.ndarray | None = None,
    query_hint: np.ndarray | None = None,
) -> QueryBins:
    """Sort fluid and query points into cells and find the fluid runs around each query cell.

    Parameters
    ----------
    fluid : ndarray, shape (N, 3)
        Points searched.
    queries : ndarray, shape (M, 3)
        Points searching; they may lie anywhere, also far from any fluid.
    radius : float
        Search radius R: every fluid point closer than R to a query lies in
        the query's runs.
    fluid_hint, query_hint : ndarray of int64, optional
        Orders from a previous call on nearly the same points (makes sorting
        almost linear).

    Returns
    -------
    QueryBins
    """
    radius = float(radius)
    inv_wide, inv_z = 1.0 / (2.0 * radius), Z_SPLIT / radius
    fkeys, f_out = _keys(fluid, inv_wide, inv_z, False)
    qkeys, q_out = _keys(queries, inv_wide, inv_z, True)
    if f_out or q_out:
        raise ValueError(
            f"{f_out + q_out} points lie more than {_CENTRE // Z_SPLIT - 2:,} search radii "
            "from the origin"
        )
    forder = _sorted(fkeys, fluid_hint)
    qorder = _sorted(qkeys, query_hint)
    sorted_q = qkeys[qorder]
    first = np.ones(len(sorted_q), bool)
    first[1:] = sorted_q[1:] != sorted_q[:-1]
    query_cell = np.cumsum(first) - 1
    cells = sorted_q[first]
    quadrant_start = np.searchsorted(cells >> (3 * _BITS), np.arange(5))
    fluid_cells, fluid_start = _cells(fkeys[forder])
    runs = _sweep(fluid_cells, fluid_start, cells, quadrant_start)
    return QueryBins(forder, qorder, query_cell, runs)
