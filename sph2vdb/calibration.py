"""Constants that put a flat face of a particle lattice where the continuum it samples ends.

The splatter's level-set methods are calibrated on a semi-infinite cubic
lattice: the Zhu-Bridson radius and the union-of-spheres shift that put its
flat face half a spacing beyond the outermost centres, and the colour field's
slope across that face.
"""

from __future__ import annotations

import math
from functools import cache, lru_cache

import numpy as np
from numba import njit

from .gather import kernel_shape
from .kernels import SUPPORT, kernel, kernel_id


@njit(cache=True)
def _flat_face(kind, h, radius, samples):
    """Mean Zhu-Bridson offset and mean union-of-spheres height over a flat lattice face.

    The lattice is cubic with unit spacing and its top layer at z = -1/2, so the
    continuum it samples ends at z = 0.  Returns ``(offset, height)`` averaged
    over ``samples^2`` points of one lattice cell: ``offset`` is ``|x - xbar|`` at
    z = 0 (kernel ``kind``, smoothing length ``h``), ``height`` the top of the
    union of spheres of radius ``radius``.
    """
    reach = int(math.ceil(max(SUPPORT * h, radius))) + 1
    offset = 0.0
    height = 0.0
    for a in range(samples):
        for b in range(samples):
            x = (a + 0.5) / samples
            y = (b + 0.5) / samples
            total = 0.0
            ox = 0.0
            oy = 0.0
            oz = 0.0
            top = -np.inf
            for i in range(-reach, reach + 1):
                for j in range(-reach, reach + 1):
                    for layer in range(reach + 1):
                        dx = x - i
                        dy = y - j
                        dz = layer + 0.5
                        w = kernel(kind, math.sqrt(dx * dx + dy * dy + dz * dz), h)
                        total += w
                        ox += w * dx
                        oy += w * dy
                        oz += w * dz
                        lateral = radius * radius - dx * dx - dy * dy
                        if lateral >= 0.0:
                            top = max(top, math.sqrt(lateral) - dz)
            offset += math.sqrt(ox * ox + oy * oy + oz * oz) / total
            height += top
    n = samples * samples
    return offset / n, height / n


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
    w = np.array([centre_value(kind, 1.0) * kernel_shape(kind, np.float32(x)) for x in r])
    return float(2.0 * math.pi * np.trapezoid(w * r, r))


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
