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

The generator runs a sub-step as one pass over the particles (:func:`advance`):
each particle searches the fluid grid of the sub-step (:mod:`.fluidgrid`),
takes its type from the neighbour count, moves with the weighted mean fluid
velocity, and is checked against the domain, without arrays in between.  The
pass is a serial kernel that :func:`~.threads.in_parts` runs in parts on
several threads, so its results are the same on any number of threads and
whether Numba compiled it afresh or loaded it from its cache.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..search.fluidgrid import BLOCK, FluidGrid, cell_index
from ..search.threads import in_parts
from .classify import BUBBLE, DEAD, FOAM, SPRAY


@njit(cache=True, fastmath=False)  # explicit: a callee inherits its caller's fast-math
def _axis(kind, x, v, f, g, dt, k_b, k_d, decay, carry):
    """One coordinate's step by the type's rule: new position and velocity.

    ``f`` is the fluid velocity there and ``g`` gravity along this axis.
    Scalars in and out, and compiled without fast-math, so the fused sub-step
    and the reference ``advect`` of the tests (``tests/foam/reference.py``) compute exactly
    the same.
    """
    if kind == SPRAY:
        return x + (v * dt + 0.5 * g * dt * dt), v + g * dt
    if kind == FOAM:
        return x + f * dt, f
    if kind == BUBBLE:
        if k_d > 0.0:
            v_inf = f - k_b * g / k_d
            excess = v - v_inf
            return x + (v_inf * dt + excess * carry), v_inf + excess * decay
        return x + (v * dt - 0.5 * k_b * g * dt * dt), v - k_b * g * dt
    return x, v


@njit(cache=True, fastmath=False)
def _rates(dt, k_d):
    decay = math.exp(-k_d * dt)
    # Integral of exp(-k_d t) over the step: what the velocity excess moves the particle.
    carry = (1.0 - decay) / k_d if k_d > 0.0 else dt
    return decay, carry


# Enough to vectorise the search's sums (reassociation, fused multiply-add) and
# nothing that assumes finite values: the NaN and domain tests stay exact.
FASTMATH = {"reassoc", "nsz", "contract"}
COUNT, SAMPLE, ADVANCE = 0, 1, 2  # what _sweep computes


@njit(cache=True, nogil=True, fastmath=FASTMATH)
def _sweep(first, stop, mode, pos, vel, types, life, counts, mean,
           lo, inv, dims, reach, radius, start, soa,
           dt, gx, gy, gz, k_b, k_d, spray_max, bubble_min, box_lo, box_hi, clamp):  # fmt: skip
    """Points ``first .. stop``: their fluid neighbourhood, and in mode ``ADVANCE`` the sub-step.

    ``COUNT`` writes ``counts``, ``SAMPLE`` also ``mean``; ``ADVANCE``
    classifies, moves (:func:`_axis`, compiled apart without fast-math, so the
    motion is exact) and checks each live particle against the domain.  The
    search is written out here: as an inlined helper taking the grid's arrays
    it ran at half the speed (reference counting of the arrays per call, as
    far as the machine code shows).
    """
    zero = np.float32(0.0)
    one = np.float32(1.0)
    inv_r2 = np.float32(1.0 / (radius * radius))
    x, y, z, u, v, w = soa[0], soa[1], soa[2], soa[3], soa[4], soa[5]
    ni, nj, nk = dims[0], dims[1], dims[2]
    decay, carry = _rates(dt, k_d)
    expired = 0
    lost = 0
    removed = 0
    advancing = mode == ADVANCE
    for d in range(first, stop):
        if advancing and types[d] == DEAD:
            continue
        qx, qy, qz = pos[d, 0], pos[d, 1], pos[d, 2]
        # float32 accumulators only (the count too): mixed lane widths stop vectorisation.
        c = sw = su = sv = sz = zero
        if math.isfinite(qx) and math.isfinite(qy) and math.isfinite(qz):
            i0 = cell_index((qx - reach - lo[0]) * inv[0], ni)
            i1 = cell_index((qx + reach - lo[0]) * inv[0], ni)
            j0 = cell_index((qy - reach - lo[1]) * inv[1], nj)
            j1 = cell_index((qy + reach - lo[1]) * inv[1], nj)
            k0 = cell_index((qz - reach - lo[2]) * inv[2], nk)
            k1 = cell_index((qz + reach - lo[2]) * inv[2], nk)
            px, py, pz = np.float32(qx), np.float32(qy), np.float32(qz)
            done = 0  # candidates before this were visited
            for ci in range(i0, i1 + 1):
                for cj in range(j0, j1 + 1):
                    base = (ci * nj + cj) * nk
                    a0 = max(np.int64(start[base + k0]), done)
                    a1 = np.int64(start[base + k1 + 1])
                    if a1 <= a0:
                        continue
                    done = a0 + (a1 - a0 + BLOCK - 1) // BLOCK * BLOCK  # whole passes
                    # Unsigned indices: no wraparound checks, so the loops vectorise.
                    if mode == COUNT:  # half the loads: no velocities
                        for j in range(np.uint64(a0), np.uint64(done)):
                            dx = px - x[j]
                            dy = py - y[j]
                            dz = pz - z[j]
                            a = max(zero, one - (dx * dx + dy * dy + dz * dz) * inv_r2)
                            c += one if a > zero else zero
                        continue
                    for j in range(np.uint64(a0), np.uint64(done)):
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
        count = np.int64(c)
        if not advancing:
            counts[d] = count
            if mode == SAMPLE and sw > zero:
                mean[d, 0] = su / sw
                mean[d, 1] = sv / sw
                mean[d, 2] = sz / sw
            continue
        kind = FOAM
        if count < spray_max:
            kind = SPRAY
        if count > bubble_min:
            kind = BUBBLE
        fx = fy = fz = 0.0
        if sw > zero:
            fx, fy, fz = np.float64(su / sw), np.float64(sv / sw), np.float64(sz / sw)
        pos[d, 0], vel[d, 0] = _axis(kind, qx, vel[d, 0], fx, gx, dt, k_b, k_d, decay, carry)
        pos[d, 1], vel[d, 1] = _axis(kind, qy, vel[d, 1], fy, gy, dt, k_b, k_d, decay, carry)
        pos[d, 2], vel[d, 2] = _axis(kind, qz, vel[d, 2], fz, gz, dt, k_b, k_d, decay, carry)
        if kind == FOAM:
            life[d] -= dt  # only foam ages
        types[d] = kind
        if life[d] <= 0.0:
            expired += 1
        alive = life[d] > 0.0
        if clamp:
            for a in range(3):
                # Stop the motion out of the box, keep the motion along its faces.
                if pos[d, a] < box_lo[a]:
                    if vel[d, a] < 0.0:
                        vel[d, a] = 0.0
                    pos[d, a] = box_lo[a]
                elif pos[d, a] > box_hi[a]:
                    if vel[d, a] > 0.0:
                        vel[d, a] = 0.0
                    pos[d, a] = box_hi[a]
        else:
            inside = True
            for a in range(3):
                inside = inside and box_lo[a] <= pos[d, a] <= box_hi[a]
            if alive and not inside:
                lost += 1
                alive = False
        if not alive:
            types[d] = DEAD  # dropped when the frame's particles are gathered
            removed += 1
    return expired, lost, removed


_NO_VECTORS = np.zeros((0, 3))
_NO_TYPES = np.zeros(0, np.uint8)
_NO_SCALARS = np.zeros(0)
_NO_COUNTS = np.zeros(0, np.int64)
_NO_MEAN = np.zeros((0, 3), np.float32)
_ORIGIN = np.zeros(3)


def sample(
    grid: FluidGrid, points: np.ndarray, velocity: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """Fluid neighbour counts and weighted mean fluid velocity at each point.

    Parameters
    ----------
    grid : FluidGrid
        The fluid, binned (:meth:`~.fluidgrid.FluidGrid.bin`).
    points : ndarray, shape (M, 3)
        Anywhere (non-finite points have no neighbours).
    velocity : bool
        Also average the velocity (else the mean is left zero, and the search
        is faster).

    Returns
    -------
    (ndarray of int64, ndarray of float32)
        Fluid particles closer than the grid's radius (shape (M,)), and their
        mean velocity weighted by ``(1 - r^2/R^2)^3`` (shape (M, 3); zero
        without neighbours).
    """
    q = np.ascontiguousarray(points, np.float64).reshape(-1, 3)
    counts = np.zeros(len(q), np.int64)
    mean = np.zeros((len(q), 3), np.float32)
    in_parts(
        _sweep, len(q), SAMPLE if velocity else COUNT, q, _NO_VECTORS, _NO_TYPES, _NO_SCALARS,
        counts, mean, *grid.args(), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0, 0, _ORIGIN, _ORIGIN, False,
    )  # fmt: skip
    return counts, mean


def advance(
    positions: np.ndarray,
    velocities: np.ndarray,
    types: np.ndarray,
    lifetime: np.ndarray,
    grid: FluidGrid,
    dt: float,
    gravity,
    k_b: float,
    k_d: float,
    spray_max: int,
    bubble_min: int,
    box: tuple,
    clamp: bool,
) -> tuple[int, int, int]:
    """One sub-step of every particle in one pass: search, type, motion, ageing, domain.

    Each particle counts its fluid neighbours in ``grid`` (as binned for this
    sub-step), takes its type from the count (:func:`~.classify.classify_counts`),
    moves by its type's rule with the weighted mean fluid velocity
    (:func:`advect`), and is then checked against the domain.  Arrays are
    updated in place; particles that die get the type ``DEAD`` and are
    skipped from then on.

    Parameters
    ----------
    positions, velocities : ndarray of float64, shape (M, 3)
    types : ndarray of uint8, shape (M,)
        Input: ``DEAD`` or anything else (recomputed).  Output: the type used.
    lifetime : ndarray of float64, shape (M,)
    grid : FluidGrid
    dt, gravity, k_b, k_d
        As for :func:`advect`.
    spray_max, bubble_min : int
        Classification thresholds.
    box : (ndarray, ndarray)
        Domain corners.
    clamp : bool
        Clamp to the domain (and stop outward motion) instead of removing.

    Returns
    -------
    (int, int, int)
        Particles expired (life over), lost (left the domain) and removed
        (flagged ``DEAD``: those two, and any with a NaN lifetime) in this step.
    """
    gx, gy, gz = (float(c) for c in gravity)
    lo, hi = (np.ascontiguousarray(b, np.float64) for b in box)
    parts = in_parts(
        _sweep, len(positions), ADVANCE, positions, velocities, types, lifetime, _NO_COUNTS,
        _NO_MEAN, *grid.args(), float(dt), gx, gy, gz, float(k_b), float(k_d),
        int(spray_max), int(bubble_min), lo, hi, bool(clamp),
    )  # fmt: skip
    return tuple(int(sum(r[k] for r in parts)) for k in range(3))
