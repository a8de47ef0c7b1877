"""Errors that carry the offending file, so every failure prints as one line."""

from __future__ import annotations

import os


class Sph2VdbError(Exception):
    """Base class of every error sph2vdb raises on purpose."""


class InputError(Sph2VdbError):
    """A particle or VDB file that cannot be used.

    Parameters
    ----------
    path : str or os.PathLike
        The file (or pattern) at fault.
    problem : str
        What is wrong with it, as a short phrase without a trailing full stop.
    """

    def __init__(self, path: str | os.PathLike, problem: str):
        self.path = os.fspath(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


class OutputError(Sph2VdbError):
    """An output location that cannot be written, or a settings clash with earlier output."""

    def __init__(self, path: str | os.PathLike, problem: str):
        self.path = os.fspath(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")
