"""Run small workloads on one thread.

A parallel region costs a few microseconds on an idle machine, but when the
cores are shared every region waits for the slowest thread, which may be
descheduled for a whole time slice (measured: 16 ms spikes for a 500-element
loop).  A frame of a small case runs dozens of regions, so below a size where
threads pay off the foam kernels run on one thread.  Results do not depend on
the thread count (see rng.py), only the speed does.
"""

from __future__ import annotations

import contextlib

import numba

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
