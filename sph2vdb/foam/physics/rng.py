"""Counter-based random numbers: a value is a pure function of its key.

Every random number of the generator is ``uniform(seed, stream, particle, k,
component)``, hashed with the SplitMix64 finaliser.  No state is shared between
threads, so the result is the same for any thread count and any scheduling,
and a resumed run draws exactly the numbers the uninterrupted run would have.
"""

from __future__ import annotations

import numpy as np
from numba import njit

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30 = np.uint64(30)
_S27 = np.uint64(27)
_S31 = np.uint64(31)
_S11 = np.uint64(11)
_S16 = np.uint64(16)
_INV53 = 1.0 / 9007199254740992.0  # 2^-53


@njit(cache=True, inline="always")
def _mix(z):
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


@njit(cache=True, inline="always")
def stream_key(seed, stream, particle):
    """Hash of (seed, stream, particle); combine with :func:`uniform_at`."""
    z = _mix(np.uint64(seed) * _GOLDEN + np.uint64(stream))
    return _mix(z ^ (np.uint64(particle) * _GOLDEN))


@njit(cache=True, inline="always")
def uniform_at(key, k, component):
    """Uniform float in [0, 1) for draw ``k``, ``component`` under ``key``."""
    z = _mix(key ^ ((np.uint64(k) << _S16) + np.uint64(component)) * _M2)
    return np.float64(z >> _S11) * _INV53


@njit(cache=True)
def uniform(seed, stream, particle, k, component):
    """Uniform float in [0, 1) as a pure function of its five integer keys.

    Examples
    --------
    >>> uniform(1, 2, 3, 4, 5) == uniform(1, 2, 3, 4, 5)
    True
    """
    return uniform_at(stream_key(seed, stream, particle), k, component)
