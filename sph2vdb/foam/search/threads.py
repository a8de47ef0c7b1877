"""Run small workloads on one thread, and fast-math kernels in parts on threads.

A parallel region costs a few microseconds on an idle machine, but when the
cores are shared every region waits for the slowest thread, which may be
descheduled for a whole time slice (measured: 16 ms spikes for a 500-element
loop).  A frame of a small case runs dozens of regions, so below a size where
threads pay off the foam kernels run on one thread.  Results do not depend on
the thread count (see rng.py), only the speed does.

:func:`in_parts` runs the kernels with vectorised sums (the searches and
potentials) without ``prange``; see there why.
"""

from __future__ import annotations

import contextlib
from concurrent.futures import ThreadPoolExecutor

import numba
import numpy as np

SERIAL_BELOW = 50_000  # particles; below this, one core finishes before threads would help


@contextlib.contextmanager
def threads_for(work: int):
    """Use one thread inside the block when ``work`` (particles) is small."""
    if work >= SERIAL_BELOW:
        yield
        return
    before = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        yield
    finally:
        numba.set_num_threads(before)


MIN_PART = 1_024  # items; smaller parts cost more in hand-over than they save
_PARTS_PER_THREAD = 8  # uneven parts (emitters in a few places, empty air) even out
_pools: dict[int, ThreadPoolExecutor] = {}


def in_parts(kernel, n: int, *args) -> list:
    """Run ``kernel(start, stop, *args)`` over ``[0, n)`` in parts, on Numba's thread count.

    For kernels compiled with ``nogil=True`` and without ``parallel``: Numba
    compiles the body of a ``prange`` loop as a separate function, and with
    fast-math flags such a function ran code that differed between a fresh
    compile and one loaded from the cache (sums of a vectorised reduction in
    another order, so curvatures and mean velocities differed in the last
    bits): a run continued in a new process would not repeat an uninterrupted
    one, and a fresh checkout failed the thread-count test, whose two
    processes compile and load.  A serial kernel called from Python came out
    the same both ways; Python threads run its parts side by side, and any
    parts give the same result, as each item is computed on its own.

    Returns
    -------
    list
        The kernel's results, in the order of the parts.
    """
    threads = numba.get_num_threads()
    parts = min(threads * _PARTS_PER_THREAD, n // MIN_PART)
    if threads <= 1 or parts <= 1:
        return [kernel(0, n, *args)]
    pool = _pool(threads)
    bounds = [n * k // parts for k in range(parts + 1)]
    futures = [pool.submit(kernel, bounds[k], bounds[k + 1], *args) for k in range(parts)]
    return [f.result() for f in futures]


def each_part(kernel, parts: int, *args) -> None:
    """Run ``kernel(c, c + 1, *args)`` for every part ``c`` of ``[0, parts)``, on the threads.

    For kernels whose parts are fixed chunks (a counting sort's count per part);
    on one thread (see :func:`threads_for`) one call does them all.
    """
    threads = numba.get_num_threads()
    if threads <= 1 or parts <= 1:
        kernel(0, parts, *args)
        return
    pool = _pool(threads)
    for future in [pool.submit(kernel, c, c + 1, *args) for c in range(parts)]:
        future.result()


def _pool(threads: int) -> ThreadPoolExecutor:
    pool = _pools.get(threads)
    if pool is None:
        pool = _pools[threads] = ThreadPoolExecutor(threads, thread_name_prefix="sph2vdb-foam")
    return pool


def take_all(arrays, index: np.ndarray) -> list:
    """``[a[index] for a in arrays]``, the arrays side by side on Numba's thread count.

    NumPy's fancy indexing releases the GIL, so Python threads gather separate
    arrays at once: a parallel gather with nothing to compile.
    """
    threads = numba.get_num_threads()
    if threads <= 1 or len(index) < SERIAL_BELOW:
        return [a[index] for a in arrays]
    return list(_pool(threads).map(lambda a: a[index], arrays))
