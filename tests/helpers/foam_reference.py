"""Reference implementations the foam tests compare the fused kernels with (no library use).

:func:`advect` moves particles by their type's rule in a plain parallel loop over the
same per-axis step as the generator's fused sub-step; :func:`fluid_neighbourhood` counts
fluid neighbours and averages their velocity through the library's own search, one query
at a time.  The tests check that the one-pass sub-step (``advection.advance``) agrees.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from sph2vdb.foam.physics.advection import _axis, _rates, sample
from sph2vdb.foam.physics.classify import FOAM
from sph2vdb.foam.search.fluidgrid import FluidGrid


@njit(cache=True, parallel=True)
def _advect(pos, vel, types, fluid_vel, life, dt, gx, gy, gz, k_b, k_d):
    decay, carry = _rates(dt, k_d)
    for d in prange(pos.shape[0]):
        kind = types[d]
        for a, g in ((0, gx), (1, gy), (2, gz)):
            pos[d, a], vel[d, a] = _axis(kind, pos[d, a], vel[d, a], fluid_vel[d, a], g, dt,
                                         k_b, k_d, decay, carry)  # fmt: skip
        if kind == FOAM:
            life[d] -= dt  # only foam ages


def advect(
    positions: np.ndarray,
    velocities: np.ndarray,
    types: np.ndarray,
    fluid_velocity: np.ndarray,
    lifetime: np.ndarray,
    dt: float,
    gravity,
    k_b: float,
    k_d: float,
) -> None:
    """Move every particle by its type's rule over ``dt``, in place.

    Parameters
    ----------
    positions, velocities : ndarray of float64, shape (M, 3)
        Updated in place.
    types : ndarray of uint8, shape (M,)
        0 spray, 1 foam, 2 bubble.
    fluid_velocity : ndarray, shape (M, 3)
        Mean fluid velocity at each particle (:func:`fluid_neighbourhood`).
    lifetime : ndarray of float64, shape (M,)
        Seconds left; foam's decreases by ``dt`` (in place).
    dt : float
        Step length (s).
    gravity : sequence of 3 floats
        m/s^2.
    k_b : float
        Buoyancy as a fraction of gravity.
    k_d : float
        Drag rate (1/s).

    Examples
    --------
    >>> import numpy as np
    >>> x, v = np.zeros((1, 3)), np.array([[1.0, 0.0, 0.0]])
    >>> advect(x, v, np.zeros(1, np.uint8), np.zeros((1, 3)), np.ones(1), 1.0,
    ...        (0, 0, -10), 0.8, 10.0)
    >>> x.tolist(), v.tolist()
    ([[1.0, 0.0, -5.0]], [[1.0, 0.0, -10.0]])
    """
    gx, gy, gz = (float(c) for c in gravity)
    _advect(
        positions,
        velocities,
        np.ascontiguousarray(types, np.uint8),
        np.ascontiguousarray(fluid_velocity, np.float64),
        lifetime,
        float(dt),
        gx,
        gy,
        gz,
        float(k_b),
        float(k_d),
    )


def fluid_neighbourhood(
    queries: np.ndarray, fluid_positions: np.ndarray, fluid_velocities: np.ndarray, radius: float
) -> tuple[np.ndarray, np.ndarray]:
    """Neighbour counts and weighted mean fluid velocity at each query.

    Parameters
    ----------
    queries : ndarray, shape (M, 3)
        Points anywhere (diffuse particle positions).
    fluid_positions, fluid_velocities : ndarray, shape (N, 3)
    radius : float
        Search radius (m); also the support of the weight of the mean.

    Returns
    -------
    (ndarray of int64, ndarray of float32)
        Fluid particles closer than ``radius`` (shape (M,)), and their mean
        velocity weighted by ``(1 - r^2/R^2)^3`` (shape (M, 3); zero without
        neighbours).

    Examples
    --------
    >>> import numpy as np
    >>> f = np.array([[0.0, 0, 0], [0.01, 0, 0]])
    >>> c, v = fluid_neighbourhood(np.zeros((1, 3)), f, np.ones((2, 3)), 0.04)
    >>> int(c[0]), v[0].tolist()
    (2, [1.0, 1.0, 1.0])
    """
    grid = FluidGrid(fluid_positions, fluid_velocities, radius)
    grid.bin(0.0)
    return sample(grid, queries)
