"""Particle file readers: one module a format, each returning a ParticleFrame."""

from __future__ import annotations

import os
from pathlib import Path

from ..errors import InputError
from ..frame import ParticleFrame

# Suffix -> reader module (imported lazily so `sph2vdb info` on one format does not load them all).
READERS = {
    ".vtk": "vtk_legacy",
    ".vtp": "vtk_xml",
    ".vtu": "vtk_xml",
    ".bi4": "bi4",
    ".ply": "ply",
    ".bgeo": "bgeo",
    ".csv": "csv_format",
    ".asc": "csv_format",
    ".xyz": "csv_format",
    ".txt": "csv_format",
    ".npz": "npz",
}

PARTICLE_KINDS = ("fluid", "boundary", "fixed", "moving", "floating", "all")


def reader_for(path: str | os.PathLike):
    """Return the reader module for a file, chosen by its suffix."""
    name = Path(path).name.lower()
    suffix = ".bgeo" if name.endswith((".bgeo.gz", ".bgeo.sc")) else Path(name).suffix
    try:
        module = READERS[suffix]
    except KeyError:
        known = ", ".join(sorted(set(READERS)))
        raise InputError(path, f"unknown particle file type {suffix!r} (known: {known})") from None
    from importlib import import_module

    return import_module(f".{module}", __name__)


def read_particles(
    path: str | os.PathLike, *, particles: str = "fluid", **options
) -> ParticleFrame:
    """Read one particle file.

    Parameters
    ----------
    path : str or os.PathLike
        A particle file; the format is chosen by its suffix (``.vtk``, ``.vtp``,
        ``.vtu``, ``.bi4``, ``.ply``, ``.bgeo``/``.bgeo.gz``, ``.csv``, ``.asc``,
        ``.xyz``, ``.txt``, ``.npz``).
    particles : {"fluid", "boundary", "fixed", "moving", "floating", "all"}
        Which DualSPHysics particles to keep where the file holds several kinds
        (``.bi4``, or VTK files with a ``Type`` array); other formats ignore it.
    **options
        Passed to the format's reader (e.g. ``case_xml`` for ``.bi4``).

    Returns
    -------
    ParticleFrame

    Raises
    ------
    InputError
        When the file is missing, truncated, corrupt or has inconsistent arrays.

    Examples
    --------
    >>> frame = read_particles("samples/dambreak_box/PartFluid_0000.vtk")  # doctest: +SKIP
    >>> frame.positions.shape  # doctest: +SKIP
    (9600, 3)
    """
    if particles not in PARTICLE_KINDS:
        raise ValueError(f"particles must be one of {PARTICLE_KINDS}, not {particles!r}")
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise InputError(path, "no such file")
    reader = reader_for(path)
    try:
        frame = reader.read(path, particles=particles, **options)
    except InputError:
        raise
    except (OSError, ValueError, KeyError, IndexError, EOFError) as exc:
        raise InputError(path, f"cannot be read ({exc})") from exc
    if not frame.source:
        frame.source = path
    return frame
