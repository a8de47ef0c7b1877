"""Sparse voxel grids as dense 8^3 tiles, the hand-off from the splatter to the VDB writer.

Every grid of a conversion lives on one world-anchored lattice: voxel ``(i, j, k)``
sits at world position ``(i, j, k) * voxel_size`` (OpenVDB's linear transform
convention), so the lattice never moves between frames.  Tiles match OpenVDB leaf
nodes: a tile's origin is a multiple of :data:`TILE` on every axis.
"""

from __future__ import annotations

import contextlib
import itertools
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numba
import numpy as np

TILE = 8

LEVEL_SET = "level_set"
FOG_VOLUME = "fog_volume"
UNKNOWN = "unknown"

_pools: dict[int, ThreadPoolExecutor] = {}  # by thread count


class Waits:
    """Calls made before a step of the splatter, while a block holds them (see :meth:`held`).

    The first run's warm-up (:mod:`sph2vdb.pipeline.warmup`) waits there for the helper
    processes that compile that step's kernels, so that this process loads them from Numba's
    cache instead of compiling them a second time; earlier steps go on meanwhile.
    """

    def __init__(self):
        self._hooks = []

    @contextlib.contextmanager
    def held(self, hook):
        """Inside the block, the step calls ``hook()`` before its work."""
        self._hooks.append(hook)
        try:
            yield
        finally:
            self._hooks.remove(hook)

    def __call__(self) -> None:
        for hook in tuple(self._hooks):
            hook()


def in_parts(kernel, n: int, parts: int, *args) -> None:
    """Run ``kernel(start, stop, *args)`` over items ``[0, n)`` in ``parts`` parts on threads.

    For the serial kernels compiled with ``nogil=True`` whose items (tiles,
    particles, sort chunks) are independent: Python threads, as many as Numba's thread count,
    take the parts as they come free.  The parts depend on ``n`` and ``parts``
    only, never on the thread count (the gather reuses scratch within a part).
    A ``prange`` loop would do the same, but Numba's parallel passes and a
    second LLVM optimisation of the loop body made such kernels cost many
    times more to compile.
    """
    threads = numba.get_num_threads()
    parts = max(min(parts, n), 1)
    bounds = [n * c // parts for c in range(parts + 1)]
    if threads <= 1 or parts == 1:  # the same parts on one thread: a kernel may depend on them
        for c in range(parts):
            kernel(bounds[c], bounds[c + 1], *args)
        return
    pool = _pools.get(threads)
    if pool is None:
        pool = _pools[threads] = ThreadPoolExecutor(threads, thread_name_prefix="sph2vdb")
    # one task per thread, each taking the next part as it comes free: a future per part cost
    # a wake-up of this thread per part, which on a loaded machine held the workers up for
    # about 1 ms a part (2 s of a 20 k-particle frame's 2.7 s at load 20)
    claim = itertools.count()
    workers = [pool.submit(_take_parts, kernel, claim, bounds, args) for _ in range(threads)]
    for worker in workers:
        worker.result()


def _take_parts(kernel, claim, bounds, args) -> None:
    """Run the parts ``next(claim)`` of :func:`in_parts` until none is left."""
    parts = len(bounds) - 1
    for c in iter(claim.__next__, None):  # next() of a count is atomic under the GIL
        if c >= parts:
            return
        kernel(bounds[c], bounds[c + 1], *args)


@dataclass
class SparseGrid:
    """A sparse scalar or vector grid.

    Attributes
    ----------
    name : str
        Grid name in the VDB file (``surface``, ``density``, ``velocity`` ...).
    voxel_size : float
        Edge of a voxel in world units.
    origins : ndarray of int64, shape (T, 3)
        Index-space minimum corner of each tile (multiples of ``TILE``).
    values : ndarray of float32, shape (T, 8, 8, 8) or (T, 8, 8, 8, 3)
        Voxel values of each tile, indexed ``[t, i, j, k]`` (x fastest last).
    background : float
        Value of every voxel outside the tiles; voxels inside a tile equal to
        it (within ``tolerance``) are inactive.
    grid_class : str
        :data:`LEVEL_SET`, :data:`FOG_VOLUME` or :data:`UNKNOWN`.
    tolerance : float
        Values within this of the background are stored as inactive.
    metadata : dict
        Extra per-grid metadata (units, ...).
    """

    name: str
    voxel_size: float
    origins: np.ndarray
    values: np.ndarray
    background: float = 0.0
    grid_class: str = UNKNOWN
    tolerance: float = 0.0
    metadata: dict = field(default_factory=dict)

    @property
    def is_vector(self) -> bool:
        return self.values.ndim == 5

    def __len__(self) -> int:
        return len(self.origins)

    def to_dense(self):
        """``(array, ijk_min)``: a dense copy covering every tile (for tests and small grids)."""
        shape_tail = (3,) if self.is_vector else ()
        if len(self.origins) == 0:
            return np.full((0, 0, 0) + shape_tail, self.background, np.float32), np.zeros(3, int)
        lo = self.origins.min(axis=0)
        hi = self.origins.max(axis=0) + TILE
        dense = np.full(tuple(hi - lo) + shape_tail, self.background, np.float32)
        for origin, tile in zip(self.origins - lo, self.values, strict=True):
            i, j, k = origin
            dense[i : i + TILE, j : j + TILE, k : k + TILE] = tile
        return dense, lo
