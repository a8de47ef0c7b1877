"""Emission of new diffuse particles from fluid particles (seed V.D, Fig. 5).

A fluid particle emits ``n = floor(Phi_k (k_ta Phi_ta + k_wc Phi_wc) dt)`` new
particles in a step of length ``dt``.  The fractional part is carried to the
next step per fluid particle (by its ``Idp``), so many small steps emit as
much as one large one; without particle ids it is resolved by a random draw,
which is right on average.  New particles are placed uniformly in the cylinder
of radius ``r_v`` (the radius of the fluid particle's volume) and height
``dt |v_f|`` along ``v_f``; their velocity is ``v_f`` plus a sideways part that
grows toward the cylinder's rim.

Particle ``k`` of fluid particle ``i`` finds its slot by a prefix sum of the
counts, and draws its random numbers from the key (seed, stream, Idp_i, k), so
the output does not depend on the number of threads.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from ..search.threads import in_parts
from .rng import stream_key, uniform_at

# Random components of one new particle.
_RADIUS, _ANGLE, _HEIGHT, _LIFE, _SIZE = 0, 1, 2, 3, 4
_ROUNDING = 1 << 20  # draw index of the rounding decision, apart from any particle's k
_FIRST_CARRY = -1  # stream of the starting fractions, apart from every step's


class Emitted(NamedTuple):
    """New diffuse particles of one step."""

    positions: np.ndarray  # float64 (M, 3)
    velocities: np.ndarray  # float64 (M, 3)
    lifetime: np.ndarray  # float64 (M,), seconds
    radius: np.ndarray  # float32 (M,)
    source: np.ndarray  # int64 (M,), index of the emitting fluid particle


def emission_rates(phi_ta, phi_wc, phi_k, k_ta: float, k_wc: float):
    """Emission rate (particles / s) and its intensity in [0, 1] per fluid particle.

    The intensity is the rate relative to the largest possible one,
    ``k_ta + k_wc``; it sets the lifetime of the particles emitted.
    """
    rate = np.asarray(phi_k, np.float64) * (
        k_ta * np.asarray(phi_ta, np.float64) + k_wc * np.asarray(phi_wc, np.float64)
    )
    top = k_ta + k_wc
    intensity = rate / top if top > 0 else np.zeros_like(rate)
    return rate, intensity


# The kernels below are serial and release the GIL; in_parts runs ranges of them on threads.
# As parallel=True (prange) kernels they cost several times more to compile on a first run,
# for the same values: every item is computed on its own.


@njit(cache=True, nogil=True)
def _counts(start, stop, rate, dt, carry, use_carry, seed, stream, keys, counts, left):
    for i in range(start, stop):
        x = rate[i] * dt + (carry[i] if use_carry else 0.0)
        whole = math.floor(x)
        frac = x - whole
        if use_carry:
            left[i] = frac
        elif frac > 0.0 and uniform_at(stream_key(seed, stream, keys[i]), _ROUNDING, 0) < frac:
            whole += 1.0
        counts[i] = np.int64(whole)


def emission_counts(
    rate: np.ndarray,
    dt: float,
    carry: np.ndarray | None,
    *,
    seed: int = 0,
    stream: int = 0,
    keys: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray | None]:
    """Whole number of particles each fluid particle emits in ``dt``.

    Parameters
    ----------
    rate : ndarray, shape (N,)
        Particles per second (:func:`emission_rates`).
    dt : float
        Step length (s).
    carry : ndarray, shape (N,), or None
        Fractions left from earlier steps (same order as ``rate``); None draws
        the fraction at random instead.
    seed, stream, keys
        Random-number keys for the drawn rounding.

    Returns
    -------
    (ndarray of int64, ndarray or None)
        Counts, and the new fractions when ``carry`` was given.

    Examples
    --------
    >>> c, left = emission_counts(np.array([30.0]), 0.05, np.array([0.75]))
    >>> int(c[0]), round(float(left[0]), 6)
    (2, 0.25)
    """
    rate = np.ascontiguousarray(rate, np.float64)
    if keys is None:
        keys = np.arange(len(rate), dtype=np.int64)
    use_carry = carry is not None
    carry_in = np.ascontiguousarray(carry if use_carry else np.zeros(0), np.float64)
    if use_carry and len(carry_in) != len(rate):
        raise ValueError("carry and rate differ in length")
    if not use_carry:
        carry_in = np.zeros(len(rate))
    counts = np.zeros(len(rate), np.int64)
    left = np.zeros(len(rate), np.float64)
    keys = np.ascontiguousarray(keys, np.int64)
    args = (rate, float(dt), carry_in, use_carry, np.int64(seed), np.int64(stream), keys)
    in_parts(_counts, len(rate), *args, counts, left)
    return counts, (left if use_carry else None)


@njit(cache=True)
def _dither(keys, seed):
    out = np.empty(keys.shape[0], np.float64)
    for i in range(keys.shape[0]):
        out[i] = uniform_at(stream_key(seed, _FIRST_CARRY, keys[i]), 0, 0)
    return out


def initial_carry(keys: np.ndarray, seed: int) -> np.ndarray:
    """Starting fraction of fluid particles not seen before: a fixed random value in [0, 1).

    Starting from 0 would hold back every particle's first emission until its
    own sum reached 1, so the onset of foam would lag by about half a particle
    per source; a random start is right on average from the first step.
    """
    return _dither(np.ascontiguousarray(keys, np.int64), np.int64(seed))


@njit(cache=True, inline="always")
def _basis(ax, ay, az):
    """Two unit vectors perpendicular to the unit vector a (and to each other)."""
    # Cross with the coordinate axis least aligned with a, which is never parallel to it.
    if abs(ax) <= abs(ay) and abs(ax) <= abs(az):
        bx, by, bz = 0.0, az, -ay
    elif abs(ay) <= abs(az):
        bx, by, bz = -az, 0.0, ax
    else:
        bx, by, bz = ay, -ax, 0.0
    nb = math.sqrt(bx * bx + by * by + bz * bz)
    bx, by, bz = bx / nb, by / nb, bz / nb
    return bx, by, bz, ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx


@njit(cache=True, nogil=True)
def _place(
    start,
    stop,
    pos,
    vel,
    r_v,
    counts,
    offsets,
    intensity,
    dt,
    seed,
    stream,
    keys,
    spread,
    life_min,
    life_max,
    life_jitter,
    radius,
    radius_jitter,
    out_pos,
    out_vel,
    out_life,
    out_radius,
    out_source,
):
    for i in range(start, stop):
        if counts[i] == 0:
            continue
        vx, vy, vz = np.float64(vel[i, 0]), np.float64(vel[i, 1]), np.float64(vel[i, 2])
        speed = math.sqrt(vx * vx + vy * vy + vz * vz)
        if speed > 0.0:
            ax, ay, az = vx / speed, vy / speed, vz / speed
        else:
            ax, ay, az = 0.0, 0.0, 1.0
        e1x, e1y, e1z, e2x, e2y, e2z = _basis(ax, ay, az)
        key = stream_key(seed, stream, keys[i])
        life = life_min + (life_max - life_min) * intensity[i]
        rv = np.float64(r_v[i])
        for k in range(counts[i]):
            slot = offsets[i] + k
            rho = math.sqrt(uniform_at(key, k, _RADIUS))  # sqrt: uniform over the disc's area
            angle = 2.0 * math.pi * uniform_at(key, k, _ANGLE)
            along = uniform_at(key, k, _HEIGHT) * dt * speed
            cx = math.cos(angle) * rho
            cy = math.sin(angle) * rho
            ox = cx * e1x + cy * e2x
            oy = cx * e1y + cy * e2y
            oz = cx * e1z + cy * e2z
            out_pos[slot, 0] = pos[i, 0] + rv * ox + along * ax
            out_pos[slot, 1] = pos[i, 1] + rv * oy + along * ay
            out_pos[slot, 2] = pos[i, 2] + rv * oz + along * az
            side = spread * speed
            out_vel[slot, 0] = vx + side * ox
            out_vel[slot, 1] = vy + side * oy
            out_vel[slot, 2] = vz + side * oz
            out_life[slot] = life * (1.0 + life_jitter * (2.0 * uniform_at(key, k, _LIFE) - 1.0))
            out_radius[slot] = radius * (
                1.0 + radius_jitter * (2.0 * uniform_at(key, k, _SIZE) - 1.0)
            )
            out_source[slot] = i


def emit(
    positions: np.ndarray,
    velocities: np.ndarray,
    volume_radius: np.ndarray | float,
    counts: np.ndarray,
    intensity: np.ndarray,
    dt: float,
    *,
    seed: int,
    stream: int,
    keys: np.ndarray,
    spread: float,
    lifetime: tuple[float, float],
    lifetime_jitter: float,
    radius: float,
    radius_jitter: float,
) -> Emitted:
    """Place ``counts[i]`` new particles in fluid particle ``i``'s emission cylinder.

    Parameters
    ----------
    positions, velocities : ndarray, shape (N, 3)
        Emitting fluid particles (m, m/s).
    volume_radius : ndarray (N,) or float
        ``r_v = (3 V / 4 pi)^(1/3)`` of each fluid particle (m).
    counts : ndarray of int, shape (N,)
    intensity : ndarray, shape (N,)
        Source strength in [0, 1]; lifetimes run from ``lifetime[0]`` at 0 to
        ``lifetime[1]`` at 1.
    dt : float
        Step length (s): the cylinder's height is ``dt |v|``.
    seed, stream : int
        Random-number keys of the run and of the step.
    keys : ndarray of int, shape (N,)
        Persistent id of each fluid particle (``Idp``, else its index).
    spread : float
        Sideways speed at the rim as a fraction of ``|v|``.
    lifetime : (float, float)
    lifetime_jitter, radius_jitter : float
        Relative random spreads.
    radius : float
        Mean radius of a new particle (m).

    Returns
    -------
    Emitted
        Particles of fluid particle 0 first, then 1, ... (a fixed order).
    """
    counts = np.ascontiguousarray(counts, np.int64)
    n = len(counts)
    offsets = np.zeros(n + 1, np.int64)
    np.cumsum(counts, out=offsets[1:])
    r_v = np.ascontiguousarray(np.broadcast_to(np.asarray(volume_radius, np.float32), (n,)))
    total = int(offsets[-1])
    out = (
        np.empty((total, 3), np.float64),
        np.empty((total, 3), np.float64),
        np.empty(total, np.float64),
        np.empty(total, np.float32),
        np.empty(total, np.int64),
    )
    in_parts(
        _place,
        n,
        np.ascontiguousarray(positions, np.float32),
        np.ascontiguousarray(velocities, np.float32),
        r_v,
        counts,
        offsets,
        np.ascontiguousarray(intensity, np.float64),
        float(dt),
        np.int64(seed),
        np.int64(stream),
        np.ascontiguousarray(keys, np.int64),
        float(spread),
        float(lifetime[0]),
        float(lifetime[1]),
        float(lifetime_jitter),
        float(radius),
        float(radius_jitter),
        *out,
    )
    return Emitted(*out)
