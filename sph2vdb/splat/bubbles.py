"""Small air pockets enclosed by water, found and filled in a tiled level set.

A *pocket* is a 6-connected region of voxels outside the water (``phi > 0``)
that touches no tile missing from the set: the splatter stores every tile
within reach of a particle, so a missing tile is open air, and a region that
reaches one is connected to the air around the fluid.  Pockets are labelled
by a flood fill over the tiles' face neighbours (serial: it visits each
outside voxel once, far less work than the gather).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from .grids import TILE

# slots of the six face neighbours in a 27-neighbour table: -x, +x, -y, +y, -z, +z
_FACES = np.array([4, 22, 10, 16, 12, 14], np.int64)
_VOXELS = TILE**3


class Regions(NamedTuple):
    """The outside regions of a tiled level set.

    Attributes
    ----------
    label : ndarray of int32, shape (T, 8, 8, 8)
        Each outside voxel's region, -1 inside the water.
    size : ndarray of int64, shape (R,)
        Each region's voxel count.
    enclosed : ndarray of bool, shape (R,)
        Whether the region touches no missing tile (a pocket).
    """

    label: np.ndarray
    size: np.ndarray
    enclosed: np.ndarray


@njit(cache=True)
def _label(phi, faces):
    """Flood-fill the ``phi > 0`` voxels; see :class:`Regions`."""
    n_tiles = phi.shape[0]
    label = np.full(phi.shape, -1, np.int32)
    flat = label.reshape(-1)
    values = phi.reshape(-1)
    stack = np.empty(4096, np.int64)  # grown as needed: most regions are small
    sizes = []
    enclosed = []
    for seed in range(n_tiles * _VOXELS):
        if values[seed] <= 0.0 or flat[seed] >= 0:
            continue
        region = len(sizes)
        flat[seed] = region
        stack[0] = seed
        top = 1
        count = 0
        closed = True
        while top:
            top -= 1
            at = stack[top]
            count += 1
            t = at // _VOXELS
            rest = at - t * _VOXELS
            ijk = (rest // (TILE * TILE), (rest // TILE) % TILE, rest % TILE)
            for f in range(6):
                axis = f // 2
                step = 1 if f % 2 else -1
                i, j, k = ijk
                c = ijk[axis] + step
                other = t
                if c < 0 or c >= TILE:
                    other = faces[t, f]
                    if other < 0:
                        closed = False  # open air beyond the stored tiles
                        continue
                    c %= TILE
                if axis == 0:
                    i = c
                elif axis == 1:
                    j = c
                else:
                    k = c
                nb = other * _VOXELS + (i * TILE + j) * TILE + k
                if values[nb] > 0.0 and flat[nb] < 0:
                    flat[nb] = region
                    if top == stack.shape[0]:
                        grown = np.empty(2 * top, np.int64)
                        grown[:top] = stack
                        stack = grown
                    stack[top] = nb
                    top += 1
        sizes.append(count)
        enclosed.append(closed)
    size = np.empty(len(sizes), np.int64)
    shut = np.empty(len(sizes), np.bool_)
    for r in range(len(sizes)):
        size[r] = sizes[r]
        shut[r] = enclosed[r]
    return label, size, shut


def regions(phi: np.ndarray, table: np.ndarray) -> Regions:
    """Label the outside regions of raw or redistanced level-set tiles.

    Parameters
    ----------
    phi : ndarray of float32, shape (T, 8, 8, 8)
        Level-set values, negative inside the water.
    table : ndarray of int64, shape (T, 27)
        Each tile's neighbours (:func:`sph2vdb.splat.levelset.neighbour_table`);
        -1 where a tile is not stored, which counts as open air.
    """
    phi = np.ascontiguousarray(phi, np.float32)
    faces = np.ascontiguousarray(table[:, _FACES])
    return Regions(*_label(phi, faces))


def fill(phi: np.ndarray, table: np.ndarray, max_voxels: float, inside: float) -> int:
    """Fill in place every pocket of at most ``max_voxels`` voxels with the value ``inside``.

    ``inside`` is negative (a value deep in the water, such as minus the band's
    half width), so that the redistancing that follows treats the pocket as
    water.  Returns the number of pockets filled.
    """
    found = regions(phi, table)
    small = found.enclosed & (found.size <= max_voxels)
    if small.any():
        chosen = np.flatnonzero(small)
        hit = np.isin(found.label, chosen)
        phi[hit] = np.float32(inside)
    return int(small.sum())
