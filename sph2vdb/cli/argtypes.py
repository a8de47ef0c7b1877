"""Argument types shared by the subcommands, so a typo is a usage error, not a traceback."""

from __future__ import annotations

import argparse


def positive_float(text: str) -> float:
    """A number > 0."""
    value = float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be positive, not {text}")
    return value


def non_negative_float(text: str) -> float:
    """A number >= 0."""
    value = float(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must not be negative, not {text}")
    return value


def frame_range(text: str) -> str:
    """``START:STOP[:STEP]``, checked while parsing and passed on as text."""
    from ..io.sequence import parse_frame_range

    try:
        parse_frame_range(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text
