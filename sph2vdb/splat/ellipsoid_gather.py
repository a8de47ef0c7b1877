"""The raw level set of ellipsoidal kernels (:mod:`sph2vdb.splat.anisotropy`), tile by tile.

A separate gather from :mod:`sph2vdb.splat.gather`, for the level set only:
each kernel has its own axes, so the shared gather's per-voxel distance (and
its 2 x 2 voxel vector loops) does not apply.  It uses the same binning
(:func:`sph2vdb.splat.binning.layout`): particles are found by the sub-cells of
their positions, with a reach that covers the longest kernel axis plus the
farthest a kernel's centre moved from its particle.  Each tile keeps the
kernels whose box reaches it, each voxel column those whose ellipsoid's
bounding cylinder holds it; a tile writes only its own voxels, so results do
not depend on the threads.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .binning import sub_in_reach
from .grids import TILE, in_parts
from .kernels import kernel_shape


def _kernel(kind):
    @njit(cache=True, fastmath=True, nogil=True)
    def tiles(t0, t1, tile_coords, table, ranges, ring, first, last, centres, inverse, weight,
              reach, iso, phi):  # fmt: skip
        """Tiles ``t0`` to ``t1`` of :func:`raw_level_set`."""
        n_cap = 0
        cx = np.empty(0, np.float32)
        cy = np.empty(0, np.float32)
        cz = np.empty(0, np.float32)
        cw = np.empty(0, np.float32)
        cr = np.empty(0, np.float32)
        cm = np.empty((0, 9), np.float32)
        col = np.empty(0, np.int64)
        for t in range(t0, t1):
            ox = np.float32(tile_coords[t, 0] * TILE)
            oy = np.float32(tile_coords[t, 1] * TILE)
            oz = np.float32(tile_coords[t, 2] * TILE)
            top = np.float32(TILE - 1)
            total = 0
            for slot in range(table.shape[1]):
                o = table[t, slot]
                if o >= 0:
                    for sub in range(8):
                        if sub_in_reach(slot, sub, ring, first, last):
                            total += ranges[o, sub, 1] - ranges[o, sub, 0]
            if total > n_cap:
                n_cap = total
                cx = np.empty(total, np.float32)
                cy = np.empty(total, np.float32)
                cz = np.empty(total, np.float32)
                cw = np.empty(total, np.float32)
                cr = np.empty(total, np.float32)
                cm = np.empty((total, 9), np.float32)
                col = np.empty(total, np.int64)
            n = 0
            for slot in range(table.shape[1]):
                o = table[t, slot]
                if o < 0:
                    continue
                for sub in range(8):
                    if not sub_in_reach(slot, sub, ring, first, last):
                        continue
                    for p in range(ranges[o, sub, 0], ranges[o, sub, 1]):
                        x = centres[p, 0] - ox
                        y = centres[p, 1] - oy
                        z = centres[p, 2] - oz
                        r = reach[p]
                        if -r < x < top + r and -r < y < top + r and -r < z < top + r:
                            cx[n] = x
                            cy[n] = y
                            cz[n] = z
                            cw[n] = weight[p]
                            cr[n] = r
                            for a in range(9):
                                cm[n, a] = inverse[p, a // 3, a % 3]
                            n += 1
            for i in range(TILE):
                fi = np.float32(i)
                for j in range(TILE):
                    fj = np.float32(j)
                    g = 0
                    for q in range(n):  # the kernels whose bounding cylinder holds this column
                        dx = fi - cx[q]
                        dy = fj - cy[q]
                        if dx * dx + dy * dy < cr[q] * cr[q]:
                            col[g] = q
                            g += 1
                    for k in range(TILE):
                        fk = np.float32(k)
                        s = np.float32(0.0)
                        for r in range(g):
                            q = col[r]
                            dz = fk - cz[q]
                            if abs(dz) >= cr[q]:
                                continue
                            dx = fi - cx[q]
                            dy = fj - cy[q]
                            a = cm[q, 0] * dx + cm[q, 1] * dy + cm[q, 2] * dz
                            b = cm[q, 3] * dx + cm[q, 4] * dy + cm[q, 5] * dz
                            c = cm[q, 6] * dx + cm[q, 7] * dy + cm[q, 8] * dz
                            s += cw[q] * kernel_shape(kind, math.sqrt(a * a + b * b + c * c))
                        phi[t, i, j, k] = iso - s

    return tiles


_compiled: dict[int, object] = {}


def raw_level_set(lookup, centres, inverse, weight, reach, iso, kind, phi) -> None:
    """Write ``iso - c`` into ``phi`` (T, 8, 8, 8), ``c`` the ellipsoidal kernels' colour field.

    Parameters
    ----------
    lookup : :class:`sph2vdb.splat.gather.Lookup`
        The tiles and where their particles are, with ``first`` and ``last``
        covering ``reach`` plus the centres' moves.
    centres : ndarray of float32, shape (N, 3)
        Kernel centres in voxels, in the binning's particle order.
    inverse : ndarray of float32, shape (N, 3, 3)
        Each kernel's ``A^-1 / h`` in voxels: maps an offset to ``q = r / h``.
    weight : ndarray of float32, shape (N,)
        ``V W(0, h) / det A`` per voxel volume: each kernel's value at its centre.
    reach : ndarray of float32, shape (N,)
        Each kernel's longest semi-axis, ``2 h max(s)``, in voxels.
    iso : float
        The colour field's value on the surface.
    kind : int
        Kernel shape (:data:`sph2vdb.splat.kernels.WENDLAND` ...).
    """
    kernel = _compiled.get(kind)
    if kernel is None:
        kernel = _compiled[kind] = _kernel(kind)
    tile_coords, table, ranges, ring, first, last = lookup
    args = (tile_coords, table, ranges, ring, first, last, centres, inverse, weight, reach)
    in_parts(kernel, len(tile_coords), 512, *args, np.float32(iso), phi)
