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

from .binning import candidates_of, sub_in_reach
from .grids import TILE, in_parts
from .kernels import kernel_shape


@njit(cache=True, fastmath=True, inline="always")
def _column_sum(kind, fk, z, w, a0, b0, c0, az, bz, cz):
    """The field at height ``fk`` of a column from its kernels' per-column terms.

    ``a0 + az dz`` (and b, c) is the kernel's offset mapped to the round
    kernel, ``dz = fk - z``; beyond the support the shape is exactly 0, so the
    loop has no branch and vectorises.
    """
    total = np.float32(0.0)
    for r in range(z.shape[0]):
        dz = fk - z[r]
        a = a0[r] + az[r] * dz
        b = b0[r] + bz[r] * dz
        c = c0[r] + cz[r] * dz
        total += w[r] * kernel_shape(kind, math.sqrt(a * a + b * b + c * c))
    return total


def _kernel(kind):
    @njit(cache=True, fastmath=True, nogil=True)
    def tiles(t0, t1, tile_coords, table, ranges, ring, first, last, centres, inverse, weight,
              reach, colour, height, phi):  # fmt: skip
        """Tiles ``t0`` to ``t1`` of :func:`raw_level_set`."""
        n_cap = 0
        found = np.empty(0, np.int64)
        cx = np.empty(0, np.float32)
        cy = np.empty(0, np.float32)
        cz = np.empty(0, np.float32)
        cw = np.empty(0, np.float32)
        cr = np.empty(0, np.float32)
        cm = np.empty((9, 0), np.float32)
        gz = np.empty(0, np.float32)
        gw = np.empty(0, np.float32)
        ga = np.empty((6, 0), np.float32)
        top = np.float32(TILE - 1)
        for t in range(t0, t1):
            ox = np.float32(tile_coords[t, 0] * TILE)
            oy = np.float32(tile_coords[t, 1] * TILE)
            oz = np.float32(tile_coords[t, 2] * TILE)
            total = candidates_of(t, table, ranges, ring, first, last)
            if total > n_cap:
                n_cap = total
                found = np.empty(total, np.int64)
                cx = np.empty(total, np.float32)
                cy = np.empty(total, np.float32)
                cz = np.empty(total, np.float32)
                cw = np.empty(total, np.float32)
                cr = np.empty(total, np.float32)
                cm = np.empty((9, total), np.float32)
                gz = np.empty(total, np.float32)
                gw = np.empty(total, np.float32)
                ga = np.empty((6, total), np.float32)
            # 1. the kernels whose box reaches the tile, sorted by height
            n = 0
            for slot in range(table.shape[1]):
                o = table[t, slot]
                if o < 0:
                    continue
                for sub in range(8):
                    if not sub_in_reach(slot, sub, ring, first, last):
                        continue
                    for p in range(ranges[o, sub, 0], ranges[o, sub, 1]):
                        r = reach[p]
                        x = centres[p, 0] - ox
                        y = centres[p, 1] - oy
                        z = centres[p, 2] - oz
                        if -r < x < top + r and -r < y < top + r and -r < z < top + r:
                            found[n] = p
                            cz[n] = z
                            n += 1
            by_height = np.argsort(cz[:n])
            longest = np.float32(0.0)
            for q in range(n):
                p = found[by_height[q]]
                cx[q] = centres[p, 0] - ox
                cy[q] = centres[p, 1] - oy
                cw[q] = weight[p]
                cr[q] = reach[p]
                longest = max(longest, reach[p])
                for a in range(9):
                    cm[a, q] = inverse[p, a // 3, a % 3]
            for q in range(n):
                cz[q] = centres[found[by_height[q]], 2] - oz
            # 2. per column: the kernels whose bounding cylinder holds it, with the column's
            # share of their mapped offsets; 3. the field up the column over a window of them
            for i in range(TILE):
                fi = np.float32(i)
                for j in range(TILE):
                    fj = np.float32(j)
                    g = 0
                    for q in range(n):
                        dx = fi - cx[q]
                        dy = fj - cy[q]
                        if dx * dx + dy * dy < cr[q] * cr[q]:
                            gz[g] = cz[q]
                            gw[g] = cw[q]
                            ga[0, g] = cm[0, q] * dx + cm[1, q] * dy
                            ga[1, g] = cm[3, q] * dx + cm[4, q] * dy
                            ga[2, g] = cm[6, q] * dx + cm[7, q] * dy
                            ga[3, g] = cm[2, q]
                            ga[4, g] = cm[5, q]
                            ga[5, g] = cm[8, q]
                            g += 1
                    lo = 0
                    hi = 0
                    for k in range(TILE):
                        fk = np.float32(k)
                        while lo < g and gz[lo] <= fk - longest:
                            lo += 1
                        while hi < g and gz[hi] < fk + longest:
                            hi += 1
                        s = _column_sum(kind, fk, gz[lo:hi], gw[lo:hi], ga[0, lo:hi],
                                        ga[1, lo:hi], ga[2, lo:hi], ga[3, lo:hi], ga[4, lo:hi],
                                        ga[5, lo:hi])  # fmt: skip
                        phi[t, i, j, k] = np.interp(s, colour, height)

    return tiles


_compiled: dict[int, object] = {}


def raw_level_set(lookup, centres, inverse, weight, reach, colour, height, kind, phi) -> None:
    """Write the raw level set of the ellipsoidal kernels' colour field ``c`` into ``phi``.

    ``phi`` (T, 8, 8, 8) gets ``numpy.interp(c, colour, height)``: ``c`` mapped
    through a flat face's profile (:class:`sph2vdb.splat.calibration.FaceProfile`)
    so that it grows like a distance across the surface, whose crossing the
    redistancing then finds by linear interpolation without the phase errors
    of a steep field.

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
    colour, height : ndarray of float32
        The profile: the field's values (increasing) and their heights above
        its 1/2 iso-surface, in voxels.
    kind : int
        Kernel shape (:data:`sph2vdb.splat.kernels.WENDLAND` ...).
    """
    kernel = _compiled.get(kind)
    if kernel is None:
        kernel = _compiled[kind] = _kernel(kind)
    tile_coords, table, ranges, ring, first, last = lookup
    args = (tile_coords, table, ranges, ring, first, last, centres, inverse, weight, reach)
    in_parts(kernel, len(tile_coords), 512, *args, colour, height, phi)
