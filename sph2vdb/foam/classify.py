"""Spray, foam or bubble: a diffuse particle's type from its fluid neighbours (seed V.E).

A particle with fewer than ``spray_max`` fluid particles within the neighbour
radius is spray (out in the air), one with more than ``bubble_min`` is a bubble
(under water), and foam otherwise (at the surface).  The same search gives the
fluid velocity at the particle, a weighted mean over that radius,
which carries foam and drags bubbles; its weight ``(1 - r^2/R^2)^3`` needs
no square root, which keeps the per-sub-step search cheap.

The default radius is 2 dp, SPlisHSPlasH's ``4 r``.  Still water holds
``4/3 pi 2^3 = 33.5`` particles in it, a particle on a flat surface about half
that (17), so the default band ``[6, 20]`` is centred on the surface: spray
has less than a fifth of the bulk around it, bubbles more than three fifths.
(VisualSPHysics counts within h with 6 / 9; with DualSPHysics' h = 1.73 dp a
surface particle then already counts as a bubble.)
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit, prange

from .columns import gather_columns
from .querybins import bin_queries

SPRAY, FOAM, BUBBLE = 0, 1, 2
TYPE_NAMES = ("spray", "foam", "bubble")


@njit(cache=True, parallel=True, fastmath=True)
def _neighbourhood(qx, qy, qz, q_order, q_cell, x, y, z, u, v, w, runs, radius):
    m = qx.shape[0]
    counts = np.zeros(m, np.int64)
    mean = np.zeros((m, 3), np.float32)
    inv_r2 = np.float32(1.0 / (radius * radius))
    zero = np.float32(0.0)
    one = np.float32(1.0)
    for t in prange(m):
        d = q_order[t]  # cell order: neighbouring queries read the same fluid
        px, py, pz = np.float32(qx[d]), np.float32(qy[d]), np.float32(qz[d])
        cell = q_cell[t]
        # float32 accumulators only (the count too): mixed lane widths stop vectorisation.
        c = zero
        sw = zero
        su = zero
        sv = zero
        sz = zero
        for col in range(runs.shape[1]):
            # Unsigned indices: no wraparound checks, so the loop vectorises.
            for j in range(np.uint64(runs[cell, col, 0]), np.uint64(runs[cell, col, 1])):
                dx = px - x[j]
                dy = py - y[j]
                dz = pz - z[j]
                a = max(zero, one - (dx * dx + dy * dy + dz * dz) * inv_r2)
                c += one if a > zero else zero
                wt = a * a * a  # (1 - r^2/R^2)^3: smooth, compact, and no square root
                sw += wt
                su += wt * u[j]
                sv += wt * v[j]
                sz += wt * w[j]
        counts[d] = np.int64(c)
        if sw > zero:
            mean[d, 0] = su / sw
            mean[d, 1] = sv / sw
            mean[d, 2] = sz / sw
    return counts, mean


class FluidSample(NamedTuple):
    """What the fluid looks like at each query point.

    Attributes
    ----------
    counts : ndarray of int64, shape (M,)
        Fluid particles closer than the radius.
    velocity : ndarray of float32, shape (M, 3)
        Weighted mean fluid velocity (zero without neighbours).
    query_order, fluid_order : ndarray of int64
        The cell orders found; storing the queries in ``query_order`` and
        passing ``fluid_order`` back as a hint makes the next search cheaper.
    """

    counts: np.ndarray
    velocity: np.ndarray
    query_order: np.ndarray
    fluid_order: np.ndarray


def sample_fluid(
    queries: np.ndarray,
    fluid_positions: np.ndarray,
    fluid_velocities: np.ndarray,
    radius: float,
    *,
    fluid_hint: np.ndarray | None = None,
) -> FluidSample:
    """Count fluid neighbours within ``radius`` of each query and average their velocity.

    Parameters
    ----------
    queries : ndarray, shape (M, 3)
        Diffuse particle positions (anywhere).
    fluid_positions, fluid_velocities : ndarray, shape (N, 3)
    radius : float
        Search radius (m); also the support of the weight of the mean.
    fluid_hint : ndarray of int64, optional
        ``fluid_order`` of a previous call on nearly the same fluid.

    Returns
    -------
    FluidSample
    """
    queries = np.asarray(queries, np.float64).reshape(-1, 3)
    m = len(queries)
    if m == 0 or len(fluid_positions) == 0:
        empty = np.zeros(0, np.int64)
        return FluidSample(np.zeros(m, np.int64), np.zeros((m, 3), np.float32),
                           np.arange(m, dtype=np.int64), empty)  # fmt: skip
    bins = bin_queries(fluid_positions, queries, radius, fluid_hint=fluid_hint)
    order = bins.fluid_order
    x, y, z = gather_columns(np.asarray(fluid_positions, np.float32), order)
    u, v, w = gather_columns(np.asarray(fluid_velocities, np.float32), order)
    qx, qy, qz = gather_columns(queries, np.arange(m, dtype=np.int64))
    counts, mean = _neighbourhood(
        qx, qy, qz, bins.query_order, bins.query_cell, x, y, z, u, v, w, bins.runs, float(radius)
    )
    return FluidSample(counts, mean, bins.query_order, order)


def fluid_neighbourhood(
    queries: np.ndarray, fluid_positions: np.ndarray, fluid_velocities: np.ndarray, radius: float
) -> tuple[np.ndarray, np.ndarray]:
    """Neighbour counts and mean fluid velocity at each query (:func:`sample_fluid`).

    Examples
    --------
    >>> import numpy as np
    >>> f = np.array([[0.0, 0, 0], [0.01, 0, 0]])
    >>> c, v = fluid_neighbourhood(np.zeros((1, 3)), f, np.ones((2, 3)), 0.04)
    >>> int(c[0]), v[0].tolist()
    (2, [1.0, 1.0, 1.0])
    """
    sample = sample_fluid(queries, fluid_positions, fluid_velocities, radius)
    return sample.counts, sample.velocity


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
