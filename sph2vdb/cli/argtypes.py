"""What the subcommands share: argument types (a typo is a usage error, not a traceback), names."""

from __future__ import annotations

import argparse
import math

#: The paper whose method the renders and the foam follow, as help texts name it.
PAPER = '"Advanced fluid visualisation with DualSPHysics and Blender"'


def positive_float(text: str) -> float:
    """A number > 0."""
    value = float(text)
    if not math.isfinite(value) or not value > 0:
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, not {text}")
    return value


def positive_int(text: str) -> int:
    """A whole number >= 1 (a count of jobs, workers ...)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number, not {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be 1 or more, not {text}")
    return value


_UNITS = {"": 1, "k": 1 << 10, "m": 1 << 20, "g": 1 << 30, "t": 1 << 40}


def memory_size(text: str) -> int:
    """A size in bytes with binary units: ``4G``, ``800M``, ``1.5GB``, ``2048k`` or bytes."""
    raw = text.strip().lower().removesuffix("b").removesuffix("i")
    unit = raw[-1:] if raw[-1:] in _UNITS else ""
    try:
        value = float(raw[: len(raw) - len(unit)])
    except ValueError:
        problem = f"must be a size such as 800M or 4G, not {text!r}"
        raise argparse.ArgumentTypeError(problem) from None
    if not (math.isfinite(value) and value * _UNITS[unit] >= 1):
        raise argparse.ArgumentTypeError(f"must be a size of at least one byte, not {text!r}")
    return int(value * _UNITS[unit])


def non_negative_float(text: str) -> float:
    """A number >= 0."""
    value = float(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must not be negative, not {text}")
    return value


def file_prefix(text: str) -> str:
    """A ``--name``: a file prefix that keeps every file in the output folder."""
    from ..output_layout import name_problem

    problem = name_problem(text)
    if problem:
        raise argparse.ArgumentTypeError(f"{problem}, not {text!r}")
    return text


def frame_range(text: str) -> str:
    """``START:STOP[:STEP]``, checked while parsing and passed on as text."""
    from ..io.sequence import parse_frame_range

    try:
        parse_frame_range(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text
