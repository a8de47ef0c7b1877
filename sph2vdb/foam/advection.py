"""Motion and ageing of diffuse particles over one sub-step (seed V.E).

* Spray is ballistic: ``x += v dt + g dt^2 / 2``, ``v += g dt``, exact for any
  step length.
* Foam moves with the fluid: ``v = v_f``, ``x += v_f dt``.
* Bubbles feel buoyancy ``-k_b g`` and a drag ``k_d (v_f - v)`` toward the
  fluid velocity.  The velocity equation is integrated exactly over the step,
  ``v(t) = v_inf + (v0 - v_inf) exp(-k_d t)`` with ``v_inf = v_f - k_b g / k_d``,
  so the step length cannot make it unstable.  (The peers' ``k_d`` is a
  fraction per solver step; here it is a rate in 1/s.)

Only foam ages: its lifetime counts down while it is foam.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .classify import BUBBLE, FOAM, SPRAY


@njit(cache=True, parallel=True)
def _advect(pos, vel, types, fluid_vel, life, dt, gx, gy, gz, k_b, k_d):
    g = (gx, gy, gz)
    decay = math.exp(-k_d * dt)
    # Integral of exp(-k_d t) over the step: what the velocity excess moves the particle.
    carry = (1.0 - decay) / k_d if k_d > 0.0 else dt
    for d in prange(pos.shape[0]):
        kind = types[d]
        if kind == SPRAY:
            for a in range(3):
                pos[d, a] += vel[d, a] * dt + 0.5 * g[a] * dt * dt
                vel[d, a] += g[a] * dt
        elif kind == FOAM:
            for a in range(3):
                vel[d, a] = fluid_vel[d, a]
                pos[d, a] += vel[d, a] * dt
            life[d] -= dt
        elif kind == BUBBLE:
            for a in range(3):
                if k_d > 0.0:
                    v_inf = fluid_vel[d, a] - k_b * g[a] / k_d
                    excess = vel[d, a] - v_inf
                    pos[d, a] += v_inf * dt + excess * carry
                    vel[d, a] = v_inf + excess * decay
                else:
                    pos[d, a] += vel[d, a] * dt - 0.5 * k_b * g[a] * dt * dt
                    vel[d, a] -= k_b * g[a] * dt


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
        Mean fluid velocity at each particle (:func:`~.classify.fluid_neighbourhood`).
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
