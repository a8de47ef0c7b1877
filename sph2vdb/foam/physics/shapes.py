"""Branch-free kernel shapes for the vectorised neighbour loops of the foam kernels.

They equal :func:`sph2vdb.splat.kernels.kernel` up to the normalisation constant
(``W(r, h) = shape(r / h) * W(0, h) / shape(0)``), but without the early
``return`` for ``q >= 2``: clamping with ``max`` instead lets LLVM vectorise the
loops that call them, which makes the potentials about twice as fast.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ...splat.kernels import CUBIC_SPLINE

_ZERO = np.float32(0.0)
_ONE = np.float32(1.0)


@njit(cache=True, fastmath=True, inline="always")
def shape(kind, q):
    """Return ``(s(q), ds/dq)`` with ``s(0) = 1`` and ``s(q) = 0`` for ``q >= 2``.

    Wendland C2: ``s = (1 - q/2)^4 (2q + 1)``; cubic spline (M4):
    ``s = (2 - q)^3 / 4 - (1 - q)^3`` with negative parts clamped to zero.
    """
    if kind == CUBIC_SPLINE:
        a = max(_ZERO, np.float32(2.0) - q)
        b = max(_ZERO, _ONE - q)
        return (
            np.float32(0.25) * a * a * a - b * b * b,
            np.float32(3.0) * b * b - np.float32(0.75) * a * a,
        )
    t = max(_ZERO, _ONE - np.float32(0.5) * q)
    t3 = t * t * t
    return t3 * t * (np.float32(2.0) * q + _ONE), np.float32(-5.0) * q * t3
