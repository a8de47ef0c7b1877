"""NumPy ``.npz`` particle files: a reader and the matching writer.

Layout: positions under ``positions`` (or ``pos``, or ``x``) as an (N, 3) array
(or 1-D ``x``, ``y``, ``z``), velocity under ``velocity`` (or ``vel``, ``v``) as
(N, 3), an optional scalar ``time``; every other array with N rows is a
per-particle array, and other 0-d (scalar) entries are case facts for
``frame.meta``.
"""

from __future__ import annotations

import os
import zipfile
import zlib

import numpy as np

from ..errors import InputError
from ..frame import ParticleFrame
from ..output_layout import atomic_write

POSITION_KEYS = ("positions", "pos", "x")
VELOCITY_KEYS = ("velocity", "vel", "v")


def read(path: str | os.PathLike, particles: str = "fluid", **_) -> ParticleFrame:
    """Read a particle frame from an ``.npz`` archive.

    Parameters
    ----------
    path : str or os.PathLike
        The archive.
    particles : str
        Accepted for the common reader interface and ignored.

    Returns
    -------
    ParticleFrame

    Raises
    ------
    InputError
        When the archive is damaged, holds object (pickled) arrays, has no
        positions, or has arrays whose length is not the particle count.
    """
    path = os.fspath(path)
    try:
        loaded = np.load(path, allow_pickle=False)
        if not isinstance(loaded, np.lib.npyio.NpzFile):
            raise InputError(path, "is a single .npy array, not an .npz archive")
        with loaded as archive:
            entries = {key: archive[key] for key in archive.files}
    except (zipfile.BadZipFile, EOFError, zlib.error) as exc:
        raise InputError(path, f"damaged or truncated .npz archive ({exc})") from None
    except ValueError as exc:
        # Also how np.load refuses object arrays, which would need unpickling.
        raise InputError(path, f"cannot be read ({exc})") from None

    positions = _take_positions(path, entries)
    n = len(positions)
    velocity = None
    for key in VELOCITY_KEYS:
        if key in entries:
            velocity = entries.pop(key)
            if velocity.shape != (n, 3):
                raise InputError(path, f"{key!r} has shape {velocity.shape}, expected ({n}, 3)")
            break
    time = None
    if "time" in entries:
        value = entries.pop("time")
        if value.size != 1 or value.dtype.kind not in "iuf":
            raise InputError(path, f"'time' must be one number, not shape {value.shape}")
        time = float(value.reshape(-1)[0])
    arrays, meta = {}, {}
    for key, value in entries.items():
        if value.ndim == 0:
            meta[key] = value.item()
        elif len(value) == n:
            arrays[key] = value
        else:
            raise InputError(path, f"array {key!r} has {len(value)} rows for {n} particles")
    return ParticleFrame(
        positions=positions, velocity=velocity, arrays=arrays, time=time, source=path, meta=meta
    )


def _take_positions(path, entries):
    for key in POSITION_KEYS:
        if key in entries and entries[key].ndim == 2:
            positions = entries.pop(key)
            if positions.shape[1] != 3:
                raise InputError(path, f"{key!r} has shape {positions.shape}, expected (N, 3)")
            return positions
    if all(k in entries and entries[k].ndim == 1 for k in "xyz"):
        columns = [entries.pop(k) for k in "xyz"]
        if len({len(c) for c in columns}) != 1:
            raise InputError(path, "'x', 'y' and 'z' differ in length")
        return np.stack(columns, axis=1)
    raise InputError(path, "no positions (expected 'positions', 'pos' or 'x' as an (N, 3) array)")


def write_npz(path: str | os.PathLike, frame: ParticleFrame, *, compressed: bool = True) -> str:
    """Write a frame in the layout :func:`read` expects, atomically.

    Parameters
    ----------
    path : str or os.PathLike
        Where to write (conventionally ending in ``.npz``; NumPy appends it when
        missing, so it is added here the same way).
    frame : ParticleFrame
        Positions go to ``positions``, velocity to ``velocity``, time to
        ``time``, each of ``frame.arrays`` under its name, and the number,
        string and bool entries of ``frame.meta`` as scalars (others are left out).
    compressed : bool
        Deflate the arrays (smaller, slower).

    Returns
    -------
    str
        The path written.

    Raises
    ------
    ValueError
        When an array or meta name clashes with ``positions``/``velocity``/``time``
        or their aliases (it would be read back as something else).
    OutputError
        When the file cannot be written.
    """
    path = os.fspath(path)
    if not path.endswith(".npz"):
        path += ".npz"
    reserved = set(POSITION_KEYS + VELOCITY_KEYS + ("time", "y", "z"))
    entries = {"positions": frame.positions}
    if frame.velocity is not None:
        entries["velocity"] = frame.velocity
    if frame.time is not None:
        entries["time"] = np.float64(frame.time)
    for source, values in (("array", frame.arrays), ("meta", _scalar_meta(frame.meta))):
        for key, value in values.items():
            if key in reserved:
                raise ValueError(f"{source} name {key!r} is reserved in the .npz layout")
            entries[key] = value
    save = np.savez_compressed if compressed else np.savez

    def write(temp):
        # An open file object stops NumPy from appending ".npz" to the temporary name.
        with open(temp, "wb") as f:
            save(f, **entries)

    atomic_write(path, write)
    return path


def _scalar_meta(meta):
    """The meta entries that survive as 0-d arrays."""
    return {
        k: np.asarray(v)
        for k, v in meta.items()
        if isinstance(v, (bool, int, float, str, np.generic)) and not isinstance(v, bytes)
    }
