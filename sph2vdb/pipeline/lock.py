"""One writer at a time in an output folder: the ``.sph2vdb.lock`` a run holds while it writes.

Two runs writing the same folder at once (two ``foam``s, or ``convert`` and ``foam``) would
overwrite each other's manifest, history and frames.  The run that writes takes an exclusive
lock on ``OUTPUT/.sph2vdb.lock`` (``flock``, so the kernel lets go of it when the run ends in
any way, ``kill -9`` too) and writes its PID and host into the file; a second run is refused
in one line naming that PID.  A lock file left by a dead run holds no lock, so the next run
takes it over.  The file is removed when the run ends.
"""

from __future__ import annotations

import contextlib
import errno
import os
import socket

from ..errors import OutputError
from ..output_layout import LOCK_FILE

#: errno values of a lock that another process holds.
_HELD = {errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK}


def _try_lock(fd: int) -> bool:
    """Take the exclusive lock of ``fd`` without waiting; False when another process has it."""
    try:
        import fcntl
    except ImportError:  # Windows
        import msvcrt

        try:
            msvcrt.locking(fd, msvcrt.LK_NBLCK, 1)
        except OSError:
            return False
        return True
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as exc:
        if exc.errno in _HELD:
            return False
        raise
    return True


def _holder(fd: int) -> str:
    """Who holds the lock, from the file's text: ``pid 1234`` (and ``on HOST`` if not here)."""
    os.lseek(fd, 0, os.SEEK_SET)
    words = os.read(fd, 256).decode("utf-8", "replace").split()
    if not words:
        return "pid unknown"
    host = words[1] if len(words) > 1 else None
    return f"pid {words[0]}" + (f" on {host}" if host and host != socket.gethostname() else "")


def _acquire(folder: str) -> int:
    path = os.path.join(folder, LOCK_FILE)
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
        try:
            if not _try_lock(fd):
                holder = _holder(fd)
                raise OutputError(
                    folder,
                    f"another sph2vdb run is writing into it ({holder}); wait for it to end "
                    "or choose another folder",
                )
            # The run that held it may have removed the file meanwhile: lock the one in place.
            with contextlib.suppress(FileNotFoundError):
                if os.fstat(fd).st_ino == os.stat(path).st_ino:
                    os.ftruncate(fd, 0)
                    os.write(fd, f"{os.getpid()} {socket.gethostname()}\n".encode())
                    return fd
        except BaseException:
            os.close(fd)
            raise
        os.close(fd)


@contextlib.contextmanager
def writing_into(folder: str | os.PathLike):
    """Hold ``folder``'s lock for the ``with`` block (the folder must exist).

    Raises
    ------
    OutputError
        One line naming the folder and the PID of the run that is writing into it, or saying
        that the lock file cannot be made.
    """
    folder = os.fspath(folder)
    try:
        fd = _acquire(folder)
    except OSError as exc:
        raise OutputError(folder, f"cannot be locked ({exc.strerror or exc})") from None
    try:
        yield
    finally:
        with contextlib.suppress(OSError):
            os.unlink(os.path.join(folder, LOCK_FILE))  # while still holding it: no one else has it
        os.close(fd)
