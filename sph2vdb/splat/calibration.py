"""Constants that put a flat face of a particle lattice where the continuum it samples ends.

The splatter's level-set methods are calibrated on a semi-infinite cubic
lattice: the Zhu-Bridson radius and the union-of-spheres shift that put its
flat face half a spacing beyond the outermost centres, and the colour field's
slope across that face.
"""

from __future__ import annotations

import math
from functools import cache, lru_cache
from typing import NamedTuple

import numpy as np
from numba import njit

from .kernels import SUPPORT, kernel, kernel_id, kernel_shape


def _flat_face(kind, h, radius, samples):
    """Mean Zhu-Bridson offset and mean union-of-spheres height over a flat lattice face.

    The lattice is cubic with unit spacing and its top layer at z = -1/2, so the
    continuum it samples ends at z = 0.  Returns ``(offset, height)`` averaged
    over ``samples^2`` points of one lattice cell: ``offset`` is ``|x - xbar|`` at
    z = 0 (kernel ``kind``, smoothing length ``h``), ``height`` the top of the
    union of spheres of radius ``radius``.  In NumPy, not Numba: it runs once per
    setting, and compiling it cost more than a second of the first frame.
    """
    reach = int(math.ceil(max(SUPPORT * h, radius))) + 1
    s = (np.arange(samples) + 0.5) / samples
    near = np.arange(-reach, reach + 1, dtype=np.float64)
    # axes: sample a, sample b, lattice i, lattice j, layer
    dx = (s[:, None] - near[None, :])[:, None, :, None, None]
    dy = (s[:, None] - near[None, :])[None, :, None, :, None]
    dz = (np.arange(reach + 1) + 0.5)[None, None, None, None, :]
    # the normalisation cancels in the weighted mean: the kernel's shape suffices
    w = kernel_shape.py_func(kind, np.sqrt(dx * dx + dy * dy + dz * dz) / h)
    total = w.sum(axis=(2, 3, 4))
    ox, oy, oz = ((w * d).sum(axis=(2, 3, 4)) for d in (dx, dy, dz))
    offset = np.sqrt(ox * ox + oy * oy + oz * oz) / total
    lateral = radius * radius - dx * dx - dy * dy
    with np.errstate(invalid="ignore"):
        tops = np.where(lateral >= 0.0, np.sqrt(lateral) - dz, -np.inf)
    height = tops.max(axis=(2, 3, 4))
    return float(offset.mean()), float(height.mean())


@njit(cache=True)
def centre_value(kind, h):
    """``W(0, h)``, the kernel's normalisation: both shapes in :func:`_weights` are 1 at q = 0."""
    return kernel(kind, 0.0, h)


def face_slope(kernel_name: str, h: float) -> float:
    """Slope of the colour field across a flat face of a uniform fluid, per unit of length.

    It is the kernel integrated over the plane through its centre,
    ``2 pi int_0^2h W(r) r dr``, so ``(1/2 - c) / slope`` approximates the
    signed distance near the surface.  ``h`` is in the unit of the result's
    reciprocal (voxels in the splatter).

    Examples
    --------
    >>> round(face_slope("wendland", 1.0), 4), round(face_slope("cubic", 1.0), 4)
    (0.75, 0.7)
    """
    return _unit_face_slope(kernel_id(kernel_name)) / h


@cache
def _unit_face_slope(kind: int) -> float:
    r = np.linspace(0.0, SUPPORT, 4001)
    shape = kernel_shape.py_func(kind, r.astype(np.float32))  # the gather's float32 values
    w = centre_value(kind, 1.0) * shape.astype(np.float64)
    f = w * r
    # The trapezoidal rule as numpy writes it (np.trapz in 1.x, np.trapezoid in 2.x).
    return float(2.0 * math.pi * (np.diff(r) * (f[1:] + f[:-1]) / 2.0).sum())


@lru_cache(maxsize=64)
def flat_face_calibration(kernel_name: str, h_over_dp: float, radius_over_dp: float = 1.0):
    """Constants that put a flat face of a particle lattice half a spacing beyond its centres.

    A cubic lattice of spacing ``dp`` samples a continuum that ends ``dp / 2``
    beyond its outermost centres.  Returns, in units of ``dp``:

    ``zb_radius``
        The Zhu-Bridson radius ``rbar``: the mean ``|x - xbar|`` on that plane.
    ``sphere_height``
        The mean height of the union of spheres of radius ``radius_over_dp``
        above that plane (the inward shift that puts the face on it on average).

    Examples
    --------
    >>> zb, top = flat_face_calibration("wendland", 1.0, 1.0)
    >>> round(zb, 3), round(top, 3)
    (0.514, 0.411)
    """
    kind = kernel_id(kernel_name)
    return _flat_face(kind, float(h_over_dp), float(radius_over_dp), 16)


class FaceProfile(NamedTuple):
    """How ellipsoidal kernels' colour field crosses a flat lattice face (lengths in dp).

    ``depth`` is how far below the continuum boundary its 1/2 iso-surface lies
    (the outward shift that puts the face back); ``colour`` (increasing) and
    ``height`` give the mean height above that iso-surface at which the field
    takes each value: ``numpy.interp(c, colour, height)`` is a signed distance
    for a flat face, where the field itself is steep and far from linear.
    """

    depth: float
    colour: np.ndarray
    height: np.ndarray


@lru_cache(maxsize=16)
def flat_face_profile(kernel_name: str, h_over_dp: float, lam: float) -> FaceProfile:
    """The :class:`FaceProfile` of ``"anisotropic"`` surfaces (:mod:`sph2vdb.splat.anisotropy`).

    A cubic lattice of unit spacing with its top layer at z = -1/2 gets its
    kernels as a frame would (wide enough around the measured cell for them to
    be a semi-infinite lattice's); the field is sampled over 8 x 8 columns of
    one cell.  The kernels' centres move towards their neighbours' mean (by
    ``lam``, :data:`sph2vdb.splat.anisotropy.LAMBDA`), so the 1/2 iso-surface
    lies below z = 0.
    """
    from . import anisotropy

    kind = kernel_id(kernel_name)
    h = float(h_over_dp)
    kernel_reach = SUPPORT * h * anisotropy.MAX_STRETCH
    side = int(math.ceil(anisotropy.RADIUS * h + kernel_reach)) + 1
    lateral = np.arange(-side, side + 1, dtype=np.float64)
    layers = -0.5 - np.arange(side + 1, dtype=np.float64)
    x, y, z = np.meshgrid(lateral, lateral, layers, indexing="ij")
    lattice = np.stack([x.ravel(), y.ravel(), z.ravel()], axis=1)
    kernels = anisotropy.ellipsoids(lattice, h, 1.0, lam=lam)
    reach = SUPPORT * h * float(kernels.stretch.max())
    near = (np.abs(lattice[:, :2] - 0.5).max(axis=1) < reach + 1.0 + lam) & (
        lattice[:, 2] > -3.0 - reach - anisotropy.RADIUS * h
    )
    centres = kernels.centres[near].astype(np.float64)
    inverse = kernels.inverse[near].astype(np.float64)
    scale = kernels.scale[near].astype(np.float64)

    def field(points):  # the colour field at (P, 3) points
        offsets = points[:, None, :] - centres[None, :, :]
        q = np.linalg.norm(np.einsum("pab,spb->spa", inverse, offsets), axis=2) / h
        shape = kernel_shape.py_func(kind, q.astype(np.float32)).astype(np.float64)
        return centre_value(kind, h) * (scale[None, :] * shape).sum(axis=1)

    s = (np.arange(8) + 0.5) / 8.0
    columns = np.stack(np.meshgrid(s, s, indexing="ij"), -1).reshape(-1, 2)
    above = np.full(len(columns), 1.0)  # outside: no kernel reaches a spacing above the face
    below = np.full(len(columns), -3.0)  # inside: the bulk's field is about 1
    for _ in range(30):  # bisection of each column's crossing, to 4e-9 dp
        middle = 0.5 * (above + below)
        inside = field(np.column_stack([columns, middle])) > 0.5
        below = np.where(inside, middle, below)
        above = np.where(inside, above, middle)
    crossing = float(np.mean(0.5 * (above + below)))
    # the mean field down the columns, from above its reach to a spacing below the crossing,
    # kept increasing (the bulk's ripple would fold it back)
    heights = np.arange(1.0, crossing - 1.0, -1.0 / 32.0)
    points = np.column_stack(
        [np.repeat(columns, len(heights), axis=0), np.tile(heights, len(columns))]
    )
    mean = field(points).reshape(len(columns), len(heights)).mean(axis=0)
    mean = np.maximum.accumulate(mean)
    rising = np.concatenate(([True], np.diff(mean) > 1e-9))
    return FaceProfile(-crossing, mean[rising], heights[rising] - crossing)
