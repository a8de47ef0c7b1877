"""Working buffers kept from one frame to the next.

Memory fresh from the operating system costs a page fault per 4 kB page on
first write, which is slow in a virtual machine: filling 24 MB of new memory
took 120 ms here, 4 ms once the pages were in use.  A frame of a million
particles needs a few hundred MB of working arrays (the fluid grid, the
particles during the sub-steps), so the generator keeps them for the next
frame instead of allocating them afresh.
"""

from __future__ import annotations

import numpy as np


class Scratch:
    """Named flat buffers that grow as needed and are handed out as views.

    Examples
    --------
    >>> s = Scratch()
    >>> a = s.take("x", 10, np.float32)
    >>> b = s.take("x", 8, np.float32)  # the same memory, for the next frame
    >>> bool(np.shares_memory(a, b)), b.shape
    (True, (8,))
    """

    def __init__(self):
        self._buffers: dict[str, np.ndarray] = {}

    def take(self, name: str, size: int, dtype) -> np.ndarray:
        """A contiguous array of ``size`` elements (contents undefined), valid until
        the next call with the same ``name``."""
        dtype = np.dtype(dtype)
        buf = self._buffers.get(name)
        if buf is None or buf.size < size or buf.dtype != dtype:
            # A quarter more: a growing run does not reallocate every frame.
            buf = self._buffers[name] = np.empty(size + size // 4, dtype)
        return buf[:size]


def fresh(name: str, size: int, dtype) -> np.ndarray:
    """:meth:`Scratch.take` without keeping anything: a new array."""
    return np.empty(size, dtype)
