"""Ellipsoidal kernels from each particle's neighbourhood (Yu & Turk 2013).

After Yu & Turk, "Reconstructing surfaces of particle-based fluids using
anisotropic kernels" (ACM TOG 32(1), 2013).  For every particle ``i`` the
neighbours within ``r = RADIUS h`` weigh ``w_ij = 1 - (|x_i - x_j| / r)^3``.
Their weighted mean ``xw_i`` and weighted covariance ``C_i`` give the
kernel's axes: the eigenvectors of ``C_i``, with stretches ``s = k_s sigma``
from its eigenvalues ``sigma_1 >= sigma_2 >= sigma_3``, the two smaller
raised to at least ``sigma_1 / k_r`` so that no kernel is flatter than
``k_r`` to 1.  ``k_s`` is chosen so that a particle inside a uniform lattice
gets the round kernel of ``BASE h`` (Yu & Turk's kernel is the solver's
smoothing length, half the neighbourhood radius, about 2 dp; their
``k_s = 1400`` does the same in their scenes' units).  A particle with fewer
than ``n_eps`` neighbours (spray, thin filaments) gets the round stretch
``BASE k_n``.  The kernel's centre is moved towards its neighbours' mean,
``(1 - lam) x_i + lam xw_i`` (one step of Laplacian smoothing), which pulls
stragglers on a surface into it.

The splat of particle ``i`` at ``x`` is then ``V_i W(|A_i^-1 (x - c_i)|, h) /
det A_i`` with ``A_i = R_i diag(s) R_i^T``: the splatter's kernel, stretched by
``s_k`` along axis ``k``, with the same integral.  In a flat calm surface's
particles the smallest axis points along the normal, so the colour field
falls off in a layer thinner than the kernels are wide, and the particles'
ripple under it is averaged over a wide kernel.

Neighbours come from :func:`sph2vdb.neighbours.build_cell_list`.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import NamedTuple

import numpy as np
from numba import njit

from ..neighbours import build_cell_list
from .grids import in_parts

K_R = 4.0  # largest ratio of a kernel's longest axis to its shortest
K_N = 0.5  # stretch of the kernels of particles with few neighbours
N_EPS = 25  # fewer neighbours than this: the isotropic stretch K_N
LAMBDA = 0.9  # weight of the neighbours' mean in each kernel's centre
RADIUS = 4.0  # neighbourhood radius in splatting h: Yu & Turk's 2 h of a solver's h ~ 2 dp
BASE = RADIUS / 2  # the bulk's kernel in splatting h: Yu & Turk's is the solver's h, r / 2
MAX_STRETCH = 2.0 * BASE  # longest axis in splatting h: bounds the reach (a line gets 1.5 BASE)
_PARTS = 32


class Ellipsoids(NamedTuple):
    """Each particle's kernel: centre, inverse axes, volume factor and reach.

    Attributes
    ----------
    centres : ndarray of float32, shape (N, 3)
        Kernel centres, in the positions' units.
    inverse : ndarray of float32, shape (N, 3, 3)
        ``A^-1 = R diag(1 / s) R^T``: maps an offset from the centre to the
        isotropic kernel's offset.
    scale : ndarray of float32, shape (N,)
        ``1 / det A``: keeps each kernel's integral that of the isotropic one.
    stretch : ndarray of float32, shape (N,)
        The longest axis ``max(s)``: the kernel reaches ``stretch * 2 h``.
    """

    centres: np.ndarray
    inverse: np.ndarray
    scale: np.ndarray
    stretch: np.ndarray


@njit(cache=True, inline="always")
def _rotate(a, p, q, c, s):
    """Apply the Jacobi rotation of plane (p, q) to the symmetric 3 x 3 matrix ``a``, in place."""
    for k in range(3):
        akp = a[k, p]
        akq = a[k, q]
        a[k, p] = c * akp - s * akq
        a[k, q] = s * akp + c * akq
    for k in range(3):
        apk = a[p, k]
        aqk = a[q, k]
        a[p, k] = c * apk - s * aqk
        a[q, k] = s * apk + c * aqk


@njit(cache=True)
def eigen_symmetric(a):
    """Eigenvalues (descending) and eigenvectors (columns) of a symmetric 3 x 3 matrix.

    Cyclic Jacobi rotations in float64: a handful of sweeps reach machine
    precision for 3 x 3 (Numba's ``eigh`` needs SciPy's LAPACK, which the
    project does not depend on).
    """
    m = a.astype(np.float64).copy()
    v = np.eye(3)
    for _ in range(12):
        off = m[0, 1] ** 2 + m[0, 2] ** 2 + m[1, 2] ** 2
        if off <= 1e-30 * (m[0, 0] ** 2 + m[1, 1] ** 2 + m[2, 2] ** 2) + 1e-300:
            break
        for p, q in ((0, 1), (0, 2), (1, 2)):
            if m[p, q] == 0.0:
                continue
            theta = (m[q, q] - m[p, p]) / (2.0 * m[p, q])
            t = math.copysign(1.0, theta) / (abs(theta) + math.sqrt(theta * theta + 1.0))
            c = 1.0 / math.sqrt(t * t + 1.0)
            s = t * c
            _rotate(m, p, q, c, s)
            for k in range(3):
                vkp = v[k, p]
                vkq = v[k, q]
                v[k, p] = c * vkp - s * vkq
                v[k, q] = s * vkp + c * vkq
    values = np.array([m[0, 0], m[1, 1], m[2, 2]])
    order = np.argsort(-values)
    return values[order], v[:, order]


@njit(cache=True, nogil=True)
def _ellipsoid_part(p0, p1, positions, order, start, particle_cell, neighbours, radius, k_s,
                    k_r, k_n, n_eps, lam, most, centres, inverse, scale, stretch):  # fmt: skip
    """Particles ``p0`` to ``p1`` (excluded) of :func:`ellipsoids`."""
    r2 = radius * radius
    cov = np.empty((3, 3))
    mean = np.empty(3)
    d = np.empty(3)
    for i in range(p0, p1):
        xi = positions[i]
        total = 0.0
        count = 0
        mean[:] = 0.0
        cov[:, :] = 0.0
        cell = particle_cell[i]
        # one pass: the weighted moments of the offsets from x_i (float64, so that the
        # covariance's subtraction below loses nothing that matters)
        for slot in range(27):
            c = neighbours[cell, slot]
            if c < 0:
                continue
            for at in range(start[c], start[c + 1]):
                j = order[at]
                for a in range(3):
                    d[a] = positions[j, a] - xi[a]
                d2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
                if d2 < r2:
                    w = 1.0 - (math.sqrt(d2) / radius) ** 3
                    total += w
                    count += 1
                    for a in range(3):
                        mean[a] += w * d[a]
                        for b in range(a, 3):
                            cov[a, b] += w * d[a] * d[b]
        mean /= total  # the particle itself weighs 1: total >= 1
        for a in range(3):
            for b in range(a, 3):
                cov[a, b] = cov[a, b] / total - mean[a] * mean[b]
                cov[b, a] = cov[a, b]
            mean[a] += xi[a]
        for a in range(3):
            centres[i, a] = (1.0 - lam) * xi[a] + lam * mean[a]
        if count < n_eps:
            s = np.full(3, k_n)
            axes = np.eye(3)
        else:
            sigma, axes = eigen_symmetric(cov)
            s = np.empty(3)
            for k in range(3):
                s[k] = min(k_s * max(sigma[k], sigma[0] / k_r), most)
        for a in range(3):
            for b in range(3):
                value = 0.0
                for k in range(3):
                    value += axes[a, k] * axes[b, k] / s[k]
                inverse[i, a, b] = value
        scale[i] = 1.0 / (s[0] * s[1] * s[2])
        stretch[i] = max(s[0], max(s[1], s[2]))


def ellipsoids(positions: np.ndarray, h: float, spacing: float, **parameters) -> Ellipsoids:
    """Each particle's ellipsoidal kernel (see the module docstring).

    Parameters
    ----------
    positions : ndarray, shape (N, 3)
        Particle positions.
    h : float
        The splatter's smoothing length, in the positions' units.
    spacing : float
        The mean particle spacing ``dp``, in the same units (sets ``k_s``).
    **parameters
        ``radius`` (in h), ``k_r``, ``k_n``, ``n_eps``, ``lam``: Yu & Turk's
        constants, defaulting to this module's.
    """
    radius = parameters.get("radius", RADIUS) * h
    lam = parameters.get("lam", LAMBDA)
    k_r = parameters.get("k_r", K_R)
    k_n = parameters.get("k_n", K_N)
    n_eps = parameters.get("n_eps", N_EPS)
    positions = np.ascontiguousarray(positions, np.float64).reshape(-1, 3)
    n = len(positions)
    out = Ellipsoids(np.empty((n, 3), np.float32), np.empty((n, 3, 3), np.float32),
                     np.empty(n, np.float32), np.empty(n, np.float32))  # fmt: skip
    if n == 0:
        return out
    k_s = 1.0 / (bulk_variance(radius / spacing) * spacing * spacing)
    cells = build_cell_list(positions, radius)
    in_parts(
        _ellipsoid_part, n, _PARTS, positions, cells.order, cells.cell_start, cells.particle_cell,
        cells.neighbours, float(radius), BASE * k_s, float(k_r), BASE * k_n, int(n_eps),
        float(lam), MAX_STRETCH, *out,
    )  # fmt: skip
    return out


@lru_cache(maxsize=16)
def bulk_variance(radius: float) -> float:
    """The weighted variance along an axis of a unit cubic lattice's points within ``radius``.

    What a particle inside a uniform fluid measures, in ``dp^2``: ``k_s`` is its inverse.

    Examples
    --------
    >>> round(bulk_variance(4.0), 3)
    2.409
    """
    reach = int(math.ceil(radius))
    axis = np.arange(-reach, reach + 1, dtype=np.float64)
    x, y, z = np.meshgrid(axis, axis, axis, indexing="ij")
    d = np.sqrt(x * x + y * y + z * z)
    w = np.where(d < radius, 1.0 - (d / radius) ** 3, 0.0)
    return float((w * x * x).sum() / w.sum())
