"""Spray, foam or bubble: a diffuse particle's type from its fluid neighbours (seed V.E).

A particle with fewer than ``spray_max`` fluid particles within the neighbour
radius is spray (out in the air), one with more than ``bubble_min`` is a bubble
(under water), and foam otherwise (at the surface).  The same search gives the
fluid velocity at the particle, a Wendland-weighted mean over that radius,
which carries foam and drags bubbles.

The default radius is 2 dp, SPlisHSPlasH's ``4 r``.  Still water holds
``4/3 pi 2^3 = 33.5`` particles in it, a particle on a flat surface about half
that (17), so the default band ``[6, 20]`` is centred on the surface: spray
has less than a fifth of the bulk around it, bubbles more than three fifths.
(VisualSPHysics counts within h with 6 / 9; with DualSPHysics' h = 1.73 dp a
surface particle then already counts as a bubble.)
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .columns import sort_with_queries
from .potentials import soa
from .shapes import wendland_shape

SPRAY, FOAM, BUBBLE = 0, 1, 2
TYPE_NAMES = ("spray", "foam", "bubble")


@njit(cache=True, parallel=True, fastmath=True)
def _neighbourhood(qx, qy, qz, q_cell, x, y, z, u, v, w, runs, radius):
    m = qx.shape[0]
    counts = np.zeros(m, np.int64)
    mean = np.zeros((m, 3), np.float32)
    r2max = np.float32(radius * radius)
    inv_half = np.float32(2.0 / radius)  # kernel support 2 h' = radius
    for d in prange(m):
        px, py, pz = np.float32(qx[d]), np.float32(qy[d]), np.float32(qz[d])
        cell = q_cell[d]
        c = np.int64(0)
        sw = np.float32(0.0)
        su = np.float32(0.0)
        sv = np.float32(0.0)
        sz = np.float32(0.0)
        for col in range(9):
            for j in range(np.uint64(runs[cell, col, 0]), np.uint64(runs[cell, col, 1])):
                dx = px - x[j]
                dy = py - y[j]
                dz = pz - z[j]
                r2 = dx * dx + dy * dy + dz * dz
                c += 1 if r2 < r2max else 0
                wt = wendland_shape(math.sqrt(r2) * inv_half)
                sw += wt
                su += wt * u[j]
                sv += wt * v[j]
                sz += wt * w[j]
        counts[d] = c
        if sw > 0.0:
            mean[d, 0] = su / sw
            mean[d, 1] = sv / sw
            mean[d, 2] = sz / sw
    return counts, mean


def fluid_neighbourhood(
    queries: np.ndarray, fluid_positions: np.ndarray, fluid_velocities: np.ndarray, radius: float
) -> tuple[np.ndarray, np.ndarray]:
    """Count fluid particles within ``radius`` of each query point and average their velocity.

    Parameters
    ----------
    queries : ndarray, shape (M, 3)
        Diffuse particle positions.
    fluid_positions, fluid_velocities : ndarray, shape (N, 3)
    radius : float
        Search radius (m); also the support of the Wendland weight of the mean.

    Returns
    -------
    (ndarray of int64 (M,), ndarray of float32 (M, 3))
        Neighbour counts (distance < radius) and weighted mean fluid velocity
        (zero where there is no neighbour).

    Examples
    --------
    >>> import numpy as np
    >>> f = np.array([[0.0, 0, 0], [0.01, 0, 0]])
    >>> c, v = fluid_neighbourhood(np.zeros((1, 3)), f, np.ones((2, 3)), 0.04)
    >>> int(c[0]), v[0].tolist()
    (2, [1.0, 1.0, 1.0])
    """
    queries = np.asarray(queries, np.float64).reshape(-1, 3)
    if len(queries) == 0:
        return np.zeros(0, np.int64), np.zeros((0, 3), np.float32)
    if len(fluid_positions) == 0:
        return np.zeros(len(queries), np.int64), np.zeros((len(queries), 3), np.float32)
    cells, q_cell = sort_with_queries(fluid_positions, queries, radius)
    order = cells.order
    x, y, z = soa(np.asarray(fluid_positions)[order])
    u, v, w = soa(np.asarray(fluid_velocities)[order])
    qx, qy, qz = (np.ascontiguousarray(queries[:, k]) for k in range(3))
    return _neighbourhood(qx, qy, qz, q_cell, x, y, z, u, v, w, cells.runs, float(radius))


def classify_counts(counts: np.ndarray, spray_max: int, bubble_min: int) -> np.ndarray:
    """Type of each particle from its neighbour count: 0 spray, 1 foam, 2 bubble.

    Examples
    --------
    >>> classify_counts(np.array([0, 5, 6, 20, 21]), 6, 20).tolist()
    [0, 0, 1, 1, 2]
    """
    counts = np.asarray(counts)
    types = np.full(counts.shape, FOAM, np.uint8)
    types[counts < spray_max] = SPRAY
    types[counts > bubble_min] = BUBBLE
    return types
