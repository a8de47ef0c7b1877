"""The fluid on a dense cell grid, for "which fluid particles are near this point" (seed V.E).

Every sub-step, every diffuse particle counts the fluid particles within the
neighbour radius R and averages their velocity.  The fluid of a sub-step is
frame k's moved back along its own velocity, ``x_k - b v_k``, so it has to be
binned again each sub-step; a stable counting sort into a dense grid does that
in two linear passes, and a query then finds its cells by arithmetic instead
of a search or a sort of the queries.

Cells are ``2R x 2R`` across and ``R/4`` high; cells are ordered ``(i, j, k)``
with ``k`` fastest, so a query's cells in one column ``(i, j)`` are one
contiguous run of the sorted fluid.  A query can reach only the next column
on the side it is nearer to: 2 x 2 runs (3 in a line for a query within a
rounding margin of a column's centre), each ``2.25 R`` high.  Smaller cells
across would mean more, shorter runs, which cost more than the extra
candidates of these.

The search itself (:mod:`.advection`) runs its loop vectorised 8 lanes wide
and 2 deep, 16 candidates a pass; what is left of a run after whole passes
falls to a scalar remainder, which costs about three times as much per
candidate.  So runs are rounded up to whole passes (:data:`BLOCK`; any
value is correct, this one is fastest here): the extra candidates are real
fluid particles of the next cells, or sentinels far away after the last one
(:attr:`FluidGrid.soa` has room for them), and the distance test rejects
them; a run that reaches into the query's next run continues after it, so no
particle is counted twice.

The grid is fixed for a frame: it covers the fluid of every sub-step.
Points outside it are clamped into its border cells, on either side (fluid and
query alike), which keeps every neighbour in the query's runs; a box too
large for the particles is coarsened to keep the grid small.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numba import njit

from .scratch import fresh
from .threads import each_part

BLOCK = 16  # candidates per pass of the search's vector loop as compiled here: 8 lanes, 2 deep
_XY, _Z = 2.0, 0.25  # cell edges in search radii
_CELLS_PER_POINT = 4  # at most this many cells per fluid particle (else the cells grow)
_MIN_CELLS = 1 << 16
_MAX_CHUNKS = 4  # parallel parts of the counting sort (each has one count per cell)
_SENTINEL = np.float32(1e15)  # pads the sorted fluid: far from anything, finite when squared


@njit(cache=True)
def cell_index(f, n):
    """Cell index of the scaled coordinate ``f``, clamped to ``[0, n)`` (no overflow for any f)."""
    if f < 0.0:
        return 0
    if f >= n - 1:
        return n - 1
    return int(f)  # f >= 0: truncation is floor


def _extent(pos, vel, back):
    """Box around ``pos - b vel`` for every ``b`` in ``[0, back]`` (the ends suffice).

    NumPy, in float64 and a column at a time (see :mod:`sph2vdb.boxes`): run once a frame,
    it is not worth a compiled kernel's compile.
    """
    lo, hi = np.empty(3), np.empty(3)
    for axis in range(3):
        x = pos[:, axis].astype(np.float64)
        y = x - back * vel[:, axis].astype(np.float64)
        lo[axis] = min(x.min(), y.min())
        hi[axis] = max(x.max(), y.max())
    return lo, hi


# The counting sorts run as serial GIL-free kernels, one call per part on the threads
# (threads.each_part): as parallel=True (prange) kernels they cost about 9 CPU s to compile
# on a first run, these about a fifth of that.


@njit(cache=True, nogil=True)
def _bin_count(c0, c1, pos, vel, b, lo, inv, dims, cell, counts, moved):
    """Parts ``c0`` to ``c1`` of :func:`_bin`'s first pass: move, find the cell, count."""
    n = pos.shape[0]
    ni, nj, nk = dims[0], dims[1], dims[2]
    size = (n + counts.shape[0] - 1) // counts.shape[0]
    for c in range(c0, c1):
        for key in range(counts.shape[1]):
            counts[c, key] = 0
        for t in range(c * size, min(n, (c + 1) * size)):
            # The generator's fluid at the sub-step, in float32 as the emission sees it.
            x = pos[t, 0] - b * vel[t, 0]
            y = pos[t, 1] - b * vel[t, 1]
            z = pos[t, 2] - b * vel[t, 2]
            moved[t, 0] = x
            moved[t, 1] = y
            moved[t, 2] = z
            i = cell_index((np.float64(x) - lo[0]) * inv[0], ni)
            j = cell_index((np.float64(y) - lo[1]) * inv[1], nj)
            k = cell_index((np.float64(z) - lo[2]) * inv[2], nk)
            key = (i * nj + j) * nk + k
            cell[t] = key
            counts[c, key] += 1


@njit(cache=True)
def _slots(counts, start):
    """Counts to each part's first slot in each cell (stable: part c after parts < c).

    ``start`` (cells + 1, or empty) gets the first slot of each cell and the total.
    """
    total = 0
    ncell = counts.shape[1]
    for key in range(ncell):
        if start.shape[0]:
            start[key] = total
        for c in range(counts.shape[0]):
            here = counts[c, key]
            counts[c, key] = total  # becomes part c's next slot in this cell
            total += here
    if start.shape[0]:
        start[ncell] = total
    return total


@njit(cache=True, nogil=True)
def _bin_scatter(c0, c1, vel, cell, counts, soa, moved):
    """Parts ``c0`` to ``c1`` of :func:`_bin`'s second pass: each particle to its slot."""
    n = vel.shape[0]
    size = (n + counts.shape[0] - 1) // counts.shape[0]
    for c in range(c0, c1):
        for t in range(c * size, min(n, (c + 1) * size)):
            key = cell[t]
            d = counts[c, key]
            counts[c, key] = d + 1
            for a in range(3):
                soa[a, d] = moved[t, a]
                soa[3 + a, d] = vel[t, a]


def _bin(pos, vel, back, lo, inv, dims, cell, counts, start, soa, moved):
    """Stable counting sort of the fluid at ``pos - back vel`` into the grid's cells.

    Writes ``moved`` (the moved positions, input order), ``start`` (first
    sorted particle of each cell, plus the end) and ``soa`` (x, y, z, u, v, w
    in cell order).  The input is cut into ``len(counts)`` parts, each counted
    separately, so the parts can be scattered in parallel; the result is the
    stable order, whatever the number of parts.
    """
    parts = counts.shape[0]
    each_part(_bin_count, parts, pos, vel, np.float32(back), lo, inv, dims, cell, counts, moved)
    _slots(counts, start)
    each_part(_bin_scatter, parts, vel, cell, counts, soa, moved)


@njit(cache=True, nogil=True)
def _order_count(c0, c1, q, lo, inv, dims, keep, cell, counts):
    """Parts ``c0`` to ``c1`` of :func:`_cell_order`'s first pass: cell of each kept point."""
    m = q.shape[0]
    ni, nj, nk = dims[0], dims[1], dims[2]
    size = (m + counts.shape[0] - 1) // counts.shape[0]
    for c in range(c0, c1):
        for key in range(counts.shape[1]):
            counts[c, key] = 0
        for t in range(c * size, min(m, (c + 1) * size)):
            if not keep[t]:
                cell[t] = -1
                continue
            key = 0
            if math.isfinite(q[t, 0]) and math.isfinite(q[t, 1]) and math.isfinite(q[t, 2]):
                i = cell_index((q[t, 0] - lo[0]) * inv[0], ni)
                j = cell_index((q[t, 1] - lo[1]) * inv[1], nj)
                k = cell_index((q[t, 2] - lo[2]) * inv[2], nk)
                key = (i * nj + j) * nk + k
            cell[t] = key
            counts[c, key] += 1


@njit(cache=True, nogil=True)
def _order_scatter(c0, c1, cell, counts, order):
    """Parts ``c0`` to ``c1`` of :func:`_cell_order`'s second pass."""
    m = cell.shape[0]
    size = (m + counts.shape[0] - 1) // counts.shape[0]
    for c in range(c0, c1):
        for t in range(c * size, min(m, (c + 1) * size)):
            key = cell[t]
            if key >= 0:
                order[counts[c, key]] = t
                counts[c, key] += 1


def _cell_order(q, lo, inv, dims, keep, counts):
    """Indices of the kept points, stably sorted by grid cell (clamped)."""
    parts = counts.shape[0]
    cell = np.empty(len(q), np.int64)
    each_part(_order_count, parts, q, lo, inv, dims, keep, cell, counts)
    order = np.empty(_slots(counts, _NO_START), np.int64)
    each_part(_order_scatter, parts, cell, counts, order)
    return order


_NO_START = np.zeros(0, np.int32)


class FluidGrid:
    """One frame's fluid, binned at any sub-step's time into a dense grid.

    Parameters
    ----------
    positions, velocities : ndarray, shape (N, 3)
        The frame's fluid (converted to float32, as the searches use them).
    radius : float
        Search radius R (m).
    back_max : float
        Longest time the fluid will be moved back (s); the grid covers the
        fluid at every ``positions - b velocities``, ``0 <= b <= back_max``.
    scratch : Scratch, optional
        Where to take the working arrays from (those of an earlier grid that
        is no longer used); new arrays without it.

    Attributes
    ----------
    moved : ndarray of float32, shape (N, 3)
        The fluid at the time of the last :meth:`bin`, in input order.

    Examples
    --------
    >>> from sph2vdb.foam.physics.advection import sample
    >>> f = np.array([[0.0, 0, 0], [0.01, 0, 0]])
    >>> grid = FluidGrid(f, np.ones((2, 3)), 0.04)
    >>> _ = grid.bin(0.0)
    >>> c, v = sample(grid, np.zeros((1, 3)))
    >>> int(c[0]), v[0].tolist()
    (2, [1.0, 1.0, 1.0])
    """

    def __init__(self, positions, velocities, radius: float, back_max: float = 0.0, scratch=None):
        self.positions = np.ascontiguousarray(positions, np.float32).reshape(-1, 3)
        self.velocities = np.ascontiguousarray(velocities, np.float32).reshape(-1, 3)
        n = len(self.positions)
        self.radius = float(radius)
        if n:
            lo, hi = _extent(self.positions, self.velocities, float(back_max))
        else:
            lo, hi = np.zeros(3), np.zeros(3)
        edge = self.radius * np.array([_XY, _XY, _Z])
        span = np.maximum(hi - lo, 0.0)
        # Coarsen a box far too large for its particles (a stray fluid particle,
        # say): clamping keeps the search exact, only slower.
        limit = max(_CELLS_PER_POINT * n, _MIN_CELLS)
        while np.prod(np.floor(span / edge) + 1) > limit:
            edge *= 2.0
        self.lo = lo
        self.inv = 1.0 / edge
        self.dims = (np.floor(span / edge) + 1).astype(np.int64)
        # Margin for float32 rounding: a pair the float32 test accepts is closer
        # than this in exact arithmetic, so its cell is always searched.
        size = float(max(np.abs(lo).max(), np.abs(hi).max())) if n else 0.0
        self.reach = self.radius * (1.0 + 1e-5) + 2.0**-21 * (size + self.radius)
        ncell = int(np.prod(self.dims))
        parts = max(1, min(numba.get_num_threads(), _MAX_CHUNKS))
        take = fresh if scratch is None else scratch.take
        self._counts = take("grid counts", parts * ncell, np.int32).reshape(parts, ncell)
        self._cell = take("grid cell", n, np.int32)
        self.start = take("grid start", ncell + 1, np.int32)
        self.start[:] = 0  # stays so without fluid
        self.soa = take("grid soa", 6 * (n + BLOCK), np.float32).reshape(6, n + BLOCK)
        self.soa[:, n:] = _SENTINEL
        self.moved = take("grid moved", 3 * n, np.float32).reshape(n, 3)

    def bin(self, back: float) -> np.ndarray:
        """Sort the fluid at ``positions - back velocities`` into the grid.

        Returns
        -------
        ndarray of float32, shape (N, 3)
            That fluid, in input order (:attr:`moved`, overwritten by the next call).
        """
        if len(self.positions):
            _bin(self.positions, self.velocities, float(back), self.lo, self.inv, self.dims,
                 self._cell, self._counts, self.start, self.soa, self.moved)  # fmt: skip
        return self.moved

    def args(self) -> tuple:
        """The grid as the Numba kernels take it: ``lo, inv, dims, reach, radius, start, soa``."""
        return self.lo, self.inv, self.dims, self.reach, self.radius, self.start, self.soa

    def order(self, points, keep=None) -> np.ndarray:
        """Indices of ``points`` (those where ``keep``) in cell order, stable."""
        q = np.ascontiguousarray(points, np.float64).reshape(-1, 3)
        keep = np.ones(len(q), bool) if keep is None else np.ascontiguousarray(keep, bool)
        return _cell_order(q, self.lo, self.inv, self.dims, keep, self._counts)
