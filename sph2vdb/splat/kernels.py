"""SPH smoothing kernels in 3-D as Numba device functions.

Both kernels have compact support of radius ``2 h`` (q = r / h <= 2), so a
uniform grid with cells of edge ``2 h`` finds every neighbour in the 27 cells
around a point.  Kernels are chosen inside compiled code by an integer id.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

WENDLAND = 0
CUBIC_SPLINE = 1
KERNELS = {"wendland": WENDLAND, "cubic": CUBIC_SPLINE}

SUPPORT = 2.0  # support radius in units of h, for every kernel here

# float32 constants of kernel_shape: a float64 literal would promote vector loops to float64
_F0 = np.float32(0.0)
_F1 = np.float32(1.0)
_F2 = np.float32(2.0)
_HALF = np.float32(0.5)
_QUARTER = np.float32(0.25)


def kernel_id(name: str) -> int:
    """Return the integer id of a kernel name (``"wendland"`` or ``"cubic"``)."""
    try:
        return KERNELS[name]
    except KeyError:
        raise ValueError(f"unknown kernel {name!r}; choose one of {sorted(KERNELS)}") from None


@njit(cache=True, fastmath=True, inline="always")
def wendland_c2(r, h):
    """Wendland C2 kernel, seed eq. (4): 21/(16 pi h^3) (1 - q/2)^4 (2q + 1)."""
    q = r / h
    if q >= 2.0:
        return 0.0
    t = 1.0 - 0.5 * q
    return 21.0 / (16.0 * math.pi * h * h * h) * t * t * t * t * (2.0 * q + 1.0)


@njit(cache=True, fastmath=True, inline="always")
def wendland_c2_dw(r, h):
    """Radial derivative dW/dr of :func:`wendland_c2` (<= 0)."""
    q = r / h
    if q >= 2.0:
        return 0.0
    t = 1.0 - 0.5 * q
    # d/dq [(1 - q/2)^4 (2q + 1)] = -5 q (1 - q/2)^3
    return 21.0 / (16.0 * math.pi * h * h * h * h) * (-5.0 * q * t * t * t)


@njit(cache=True, fastmath=True, inline="always")
def cubic_spline(r, h):
    """Cubic B-spline (M4) kernel with support 2 h, normalised in 3-D by 1/(pi h^3)."""
    q = r / h
    sigma = 1.0 / (math.pi * h * h * h)
    if q < 1.0:
        return sigma * (1.0 - 1.5 * q * q + 0.75 * q * q * q)
    if q < 2.0:
        t = 2.0 - q
        return sigma * 0.25 * t * t * t
    return 0.0


@njit(cache=True, fastmath=True, inline="always")
def cubic_spline_dw(r, h):
    """Radial derivative dW/dr of :func:`cubic_spline` (<= 0)."""
    q = r / h
    sigma = 1.0 / (math.pi * h * h * h * h)
    if q < 1.0:
        return sigma * (-3.0 * q + 2.25 * q * q)
    if q < 2.0:
        t = 2.0 - q
        return -sigma * 0.75 * t * t
    return 0.0


@njit(cache=True, fastmath=True, inline="always")
def kernel(kind, r, h):
    """Kernel value W(r, h) for the kernel with integer id ``kind``."""
    if kind == CUBIC_SPLINE:
        return cubic_spline(r, h)
    return wendland_c2(r, h)


@njit(cache=True, fastmath=True, inline="always")
def kernel_dw(kind, r, h):
    """Radial derivative dW/dr for the kernel with integer id ``kind``."""
    if kind == CUBIC_SPLINE:
        return cubic_spline_dw(r, h)
    return wendland_c2_dw(r, h)


@njit(cache=True, fastmath=True, inline="always")
def kernel_shape(kind, q):
    """Kernel shape at q = r / h, branch-free so that loops over it vectorise.

    Wendland C2 is ``(1 - q/2)^4 (2 q + 1)``; the cubic spline is
    ``(2 - q)^3 / 4 - (1 - q)^3`` with each cube clamped at 0, which equals its
    two-piece form.  The clamps are ``np.maximum`` (one vector instruction; it
    also takes the NumPy arrays of :mod:`.calibration`).  Both are 1 at 0.
    """
    if kind == CUBIC_SPLINE:
        a = np.maximum(_F2 - q, _F0)
        b = np.maximum(_F1 - q, _F0)
        return _QUARTER * a * a * a - b * b * b
    t = np.maximum(_F1 - _HALF * q, _F0)
    t2 = t * t
    return t2 * t2 * (q + q + _F1)
