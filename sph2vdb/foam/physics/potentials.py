"""Per-fluid-particle potentials for diffuse material (section V, eq. 1-10, of
"Advanced fluid visualisation with DualSPHysics and Blender").

Three unclamped potentials per fluid particle:

* trapped air, eq. (1): ``sum_j |v_ij| (1 - v^_ij . x^_ij) w_ij`` (m/s);
* wave crest, eq. (7)-(10): curvature over convex pairs of surface particles,
  kept only where the particle moves along its outward normal (dimensionless);
* kinetic energy per unit mass, ``|v|^2 / 2`` (J/kg), so thresholds do not
  depend on the particle mass (the paper's ``m v^2 / 2`` made its defaults
  unreachable at dp = 0.02).

The pair weight ``w_ij`` of eq. (1) and (7) is the kernel of eq. (4) divided by
its value at r = 0: a dimensionless weight in [0, 1], like Ihmsen et al.'s
``1 - r/h``.  The raw kernel carries 1/h^3, which would tie every threshold to
the resolution (about 10^4 at dp = 0.02).  The colour field (eq. 5) uses the
kernel itself with the volumes m/rho, so it is 1 in the bulk and about 1/2 at
a free surface.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from ...splat.kernels import SUPPORT, kernel, kernel_id
from ..search.columns import gather_columns, sort_into_cells
from ..search.threads import in_parts
from .shapes import shape


class Potentials(NamedTuple):
    """Potentials of every fluid particle.

    Attributes
    ----------
    trapped_air : ndarray of float32, shape (N,)
        Eq. (1), in m/s.
    wave_crest : ndarray of float32, shape (N,)
        Convex curvature (eq. 8-9) times the velocity-normal factor (eq. 10);
        zero for particles not on the surface.
    kinetic : ndarray of float32, shape (N,)
        Kinetic energy per unit mass, in J/kg.
    curvature : ndarray of float32, shape (N,)
        Convex curvature before the factor of eq. (10) (zero off the surface).
    colour : ndarray of float32, shape (N,)
        Smoothed colour field, eq. (5).
    normals : ndarray of float32, shape (N, 3)
        Outward unit surface normal, ``-grad c / |grad c|``; zero where the
        gradient vanishes.
    surface : ndarray of bool, shape (N,)
        Particles taken as free surface (colour below the threshold).
    """

    trapped_air: np.ndarray
    wave_crest: np.ndarray
    kinetic: np.ndarray
    curvature: np.ndarray
    colour: np.ndarray
    normals: np.ndarray
    surface: np.ndarray

    def reorder(self, index: np.ndarray) -> Potentials:
        """The same potentials with every array indexed by ``index``."""
        return Potentials(*(a[index] for a in self))


_TINY = np.float32(1e-30)
_SWEEPS = {}
# What a particle needs: nothing (no emitter within 2h), its colour field and
# normal (a neighbour of an emitter), or everything (an emitter).
_SKIP, _COLOUR, _FULL = 0, 1, 2


def _sweeps(kind: int):
    """The two neighbour sweeps compiled for one kernel.

    The kernel id is a closure constant, so each kernel gets its own machine
    code without a branch in the inner loop (18 % faster than passing it in).
    They are serial over particles ``first .. stop`` and run in parts by
    :func:`~.threads.in_parts`: a ``prange`` body with fast-math is compiled
    differently fresh and from the cache, which changed the results.
    """
    if kind in _SWEEPS:
        return _SWEEPS[kind]

    @njit(cache=True, nogil=True, fastmath=True)
    def colour_and_trapped_air(
        first, stop, x, y, z, u, v, w, vol, cell_of, runs, h, mode, colour, grad, trapped
    ):
        """Colour field and gradient (mode >= 1) and trapped air (mode 2) per particle."""
        inv_h = np.float32(1.0 / h)
        w0 = np.float32(kernel(kind, 0.0, h))
        for i in range(first, stop):
            xi, yi, zi = x[i], y[i], z[i]
            ui, vi, wi = u[i], v[i], w[i]
            c = np.float32(0.0)
            gx = np.float32(0.0)
            gy = np.float32(0.0)
            gz = np.float32(0.0)
            ta = np.float32(0.0)
            cell = cell_of[i]
            if mode[i] == _SKIP:
                continue
            for col in range(9):
                # Unsigned indices: no negative-index wraparound, so the loads stay
                # contiguous and the loop vectorises.
                start, stop = np.uint64(runs[cell, col, 0]), np.uint64(runs[cell, col, 1])
                if mode[i] == _FULL:
                    for j in range(start, stop):
                        dx = xi - x[j]
                        dy = yi - y[j]
                        dz = zi - z[j]
                        r2 = max(dx * dx + dy * dy + dz * dz, _TINY)
                        inv_r = np.float32(1.0) / math.sqrt(r2)
                        s, ds = shape(kind, r2 * inv_r * inv_h)  # both 0 beyond the support
                        c += vol[j] * s
                        g = vol[j] * ds * inv_r
                        gx += g * dx
                        gy += g * dy
                        gz += g * dz
                        du = ui - u[j]
                        dv = vi - v[j]
                        dw = wi - w[j]
                        # |v_ij| (1 - v^.x^) = |v_ij| - v_ij.x_ij / r: no division by |v_ij|,
                        # so a pair at equal velocity adds exactly 0, never NaN; j = i too.
                        speed = math.sqrt(du * du + dv * dv + dw * dw)
                        ta += (speed - (du * dx + dv * dy + dw * dz) * inv_r) * s
                else:
                    for j in range(start, stop):
                        dx = xi - x[j]
                        dy = yi - y[j]
                        dz = zi - z[j]
                        r2 = max(dx * dx + dy * dy + dz * dz, _TINY)
                        inv_r = np.float32(1.0) / math.sqrt(r2)
                        s, ds = shape(kind, r2 * inv_r * inv_h)
                        c += vol[j] * s
                        g = vol[j] * ds * inv_r
                        gx += g * dx
                        gy += g * dy
                        gz += g * dz
            colour[i] = c * w0
            grad[i, 0] = gx * w0 * inv_h
            grad[i, 1] = gy * w0 * inv_h
            grad[i, 2] = gz * w0 * inv_h
            trapped[i] = ta

    @njit(cache=True, nogil=True, fastmath=True)
    def convex_curvature(
        first, stop, x, y, z, u, v, w, nx, ny, nz, surface, cell_of, runs, h, vn_min, mode,
        curvature, crest,
    ):  # fmt: skip
        """Eq. (7)-(10) for active surface particles, summed over surface neighbours."""
        inv_h = np.float32(1.0 / h)
        one, zero = np.float32(1.0), np.float32(0.0)
        for i in range(first, stop):
            if surface[i] == 0.0 or mode[i] != _FULL:
                continue
            xi, yi, zi = x[i], y[i], z[i]
            ni, mi, li = nx[i], ny[i], nz[i]
            k = np.float32(0.0)
            cell = cell_of[i]
            for col in range(9):
                for j in range(np.uint64(runs[cell, col, 0]), np.uint64(runs[cell, col, 1])):
                    dx = x[j] - xi
                    dy = y[j] - yi
                    dz = z[j] - zi
                    r = math.sqrt(dx * dx + dy * dy + dz * dz)
                    s, _ = shape(kind, r * inv_h)
                    # Convex pair: the neighbour lies below i's tangent plane,
                    # x^_ji . n^_i < 0 (j = i has a zero offset and drops out here).
                    below = one if dx * ni + dy * mi + dz * li < 0.0 else zero
                    cos = ni * nx[j] + mi * ny[j] + li * nz[j]
                    k += (one - cos) * s * below * surface[j]
            curvature[i] = k
            speed = math.sqrt(u[i] * u[i] + v[i] * v[i] + w[i] * w[i])
            if speed > 0.0 and (u[i] * ni + v[i] * mi + w[i] * li) >= vn_min * speed:
                crest[i] = k

    _SWEEPS[kind] = (colour_and_trapped_air, convex_curvature)
    return _SWEEPS[kind]


@njit(cache=True, nogil=True, fastmath=True)
def _outward_normals(first, stop, grad, colour, threshold, normals, surface):
    for i in range(first, stop):
        g = math.sqrt(grad[i, 0] ** 2 + grad[i, 1] ** 2 + grad[i, 2] ** 2)
        if g > 0.0:
            # The gradient points into the fluid; the outward normal is its opposite.
            normals[i, 0] = -grad[i, 0] / g
            normals[i, 1] = -grad[i, 1] / g
            normals[i, 2] = -grad[i, 2] / g
            if colour[i] < threshold:
                surface[i] = 1.0


def _modes(kinetic, min_kinetic, cell_of, neighbours) -> np.ndarray:
    """What each particle (in cell order) needs computed: _SKIP, _COLOUR or _FULL."""
    if min_kinetic is None:
        return np.full(len(kinetic), _FULL, np.uint8)
    emits = kinetic > np.float32(min_kinetic)
    cell_emits = np.zeros(len(neighbours), bool)
    cell_emits[cell_of[emits]] = True
    near = (cell_emits[np.maximum(neighbours, 0)] & (neighbours >= 0)).any(axis=1)
    mode = np.where(near[cell_of], _COLOUR, _SKIP).astype(np.uint8)
    mode[emits] = _FULL
    return mode


def potentials_in_cell_order(
    positions,
    velocities,
    volumes,
    h,
    *,
    kernel_name="wendland",
    surface_threshold=0.75,
    vn_min=0.6,
    min_kinetic=None,
) -> tuple[np.ndarray, Potentials]:
    """Like :func:`compute_potentials`, but in cell order: returns ``(order, potentials)``.

    ``potentials`` row ``i`` belongs to input particle ``order[i]``; the
    generator keeps that order for emission, which saves scattering back.

    ``min_kinetic`` (J/kg): particles with less kinetic energy cannot emit
    (their kinetic factor is 0), so their trapped air and wave crest are left
    at 0 instead of computed, and so are the colour field and normal of
    particles with no emitter in their 27 cells (no emitter needs them).
    """
    pos = np.ascontiguousarray(positions, np.float32).reshape(-1, 3)
    vel = np.ascontiguousarray(velocities, np.float32).reshape(-1, 3)
    n = len(pos)
    if vel.shape != pos.shape:
        raise ValueError(f"velocities have shape {vel.shape}, positions {pos.shape}")
    vol = np.broadcast_to(np.asarray(volumes, np.float32), (n,))
    colour_and_trapped_air, convex_curvature = _sweeps(kernel_id(kernel_name))
    cells = sort_into_cells(pos, SUPPORT * h)
    order = cells.order
    x, y, z = gather_columns(pos, order)
    u, v, w = gather_columns(vel, order)
    kinetic = np.float32(0.5) * (u * u + v * v + w * w)
    cell_of = cells.particle_cell[order]
    mode = _modes(kinetic, min_kinetic, cell_of, cells.neighbours)
    colour, trapped = np.zeros(n, np.float32), np.zeros(n, np.float32)
    grad = np.zeros((n, 3), np.float32)
    in_parts(
        colour_and_trapped_air, n, x, y, z, u, v, w, np.ascontiguousarray(vol[order]), cell_of,
        cells.runs, float(h), mode, colour, grad, trapped,
    )  # fmt: skip
    normals, surface = np.zeros((n, 3), np.float32), np.zeros(n, np.float32)
    in_parts(_outward_normals, n, grad, colour, np.float32(surface_threshold), normals, surface)
    nx, ny, nz = gather_columns(normals, np.arange(n, dtype=np.int64))
    curvature, crest = np.zeros(n, np.float32), np.zeros(n, np.float32)
    in_parts(
        convex_curvature, n, x, y, z, u, v, w, nx, ny, nz, surface, cell_of, cells.runs,
        float(h), np.float32(vn_min), mode, curvature, crest,
    )  # fmt: skip
    return order, Potentials(trapped, crest, kinetic, curvature, colour, normals, surface > 0)


def compute_potentials(
    positions: np.ndarray,
    velocities: np.ndarray,
    volumes: np.ndarray | float,
    h: float,
    *,
    kernel_name: str = "wendland",
    surface_threshold: float = 0.75,
    vn_min: float = 0.6,
) -> Potentials:
    """Compute the trapped-air, wave-crest and kinetic-energy potentials.

    Parameters
    ----------
    positions, velocities : ndarray, shape (N, 3)
        Fluid particles of one frame (m, m/s).
    volumes : ndarray of shape (N,) or float
        Particle volumes m/rho (m^3) for the colour field.
    h : float
        Smoothing length (m); the kernel support is ``2 h``.
    kernel_name : {"wendland", "cubic"}
        Kernel of eq. (1), (5) and (7); the paper uses Wendland C2.
    surface_threshold : float
        Particles with a colour field below this are surface particles
        (VisualSPHysics uses 0.75).
    vn_min : float
        Minimum of ``v^ . n^`` for a crest (eq. 10).

    Returns
    -------
    Potentials
        In the order of ``positions``.

    Examples
    --------
    >>> import numpy as np
    >>> g = np.stack(np.meshgrid(*[np.arange(6)] * 3), -1).reshape(-1, 3) * 0.02
    >>> p = compute_potentials(g, np.zeros_like(g), 0.02**3, 0.0346)
    >>> float(p.trapped_air.max()), float(p.wave_crest.max())
    (0.0, 0.0)
    """
    order, pots = potentials_in_cell_order(
        positions,
        velocities,
        volumes,
        h,
        kernel_name=kernel_name,
        surface_threshold=surface_threshold,
        vn_min=vn_min,
    )
    inverse = np.empty_like(order)
    inverse[order] = np.arange(len(order))
    return pots.reorder(inverse)
