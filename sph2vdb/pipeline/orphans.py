"""Worker processes that end with the command that started them.

``convert --jobs N`` runs frames in a pool of processes.  When the command is killed
(``kill -9``, an out-of-memory kill, a closed terminal), nothing tells the pool's workers:
they would go on converting the frames already handed to them and write into the folder after
the command is gone.  :func:`die_with_parent`, the pool's initializer, ties each worker to its
parent: on Linux the kernel sends it SIGKILL when the parent ends (``PR_SET_PDEATHSIG``);
elsewhere a thread of the worker watches its parent's PID.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
import threading
import time

_PR_SET_PDEATHSIG = 1  # from <linux/prctl.h>
_WATCH_SECONDS = 0.5


def _kernel_kills_orphan() -> bool:
    """Ask Linux to SIGKILL this process when its parent ends; False where it cannot."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _watch(parent: int) -> None:
    while os.getppid() == parent:
        time.sleep(_WATCH_SECONDS)
    os._exit(1)


def die_with_parent(parent: int) -> None:
    """End this process as soon as process ``parent`` (the one that started it) has ended.

    Parameters
    ----------
    parent : int
        The PID of the parent, taken by the parent itself when it made the pool: if this
        process has already been handed to another parent, the command has ended meanwhile.
    """
    asked = _kernel_kills_orphan()
    if os.getppid() != parent:  # the parent ended before the kernel was asked
        os._exit(1)
    if not asked:
        threading.Thread(target=_watch, args=(parent,), name="die-with-parent", daemon=True).start()
