"""Errors that carry the offending file, so every failure prints as one line.

The classes are defined in :mod:`sph2vdb.output_layout`, beside the atomic writes that raise
them, so that module stays whole on its own (the Blender add-on loads it without this package).
"""

from __future__ import annotations

from .output_layout import InputError, OutputError, Sph2VdbError

__all__ = ["InputError", "OutputError", "Sph2VdbError"]
