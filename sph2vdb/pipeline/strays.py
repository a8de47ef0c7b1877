"""Stray particles: the few a solver lets fly far from the rest, dropped before splatting.

DualSPHysics itself excludes the particles that leave its domain (it moves them to
``PartOut``); a file can still hold one far away (a case written mid-step, a corrupt
position, another solver without such a rule).  A single particle 1e30 m off would make the
frame's grids span the distance, so such particles are dropped, counted, and the count is
said in the summary.  The bound is the case's domain when the file states it (``.bi4``:
``MapPosMin`` .. ``MapPosMax``), else :data:`BULK_REACH` times the size of the bulk (the
middle 98 % of the particles on each axis) around the bulk.
"""

from __future__ import annotations

import numpy as np

from ..frame import ParticleFrame

#: Without a case domain, particles farther than this many times the bulk's size from the
#: bulk are strays: a splash flies a few times the fluid's size at most.
BULK_REACH = 10.0
#: The quantiles on each axis that bound the bulk.
BULK_QUANTILES = (0.01, 0.99)

IN_DOMAIN = "outside the case domain"
NEAR_BULK = f"more than {BULK_REACH:g} x the bulk's size away from it"


def stray_bounds(frame: ParticleFrame) -> tuple[np.ndarray, np.ndarray, str]:
    """``(low, high, rule)``: the box the frame's particles must lie in, and what it is."""
    domain = frame.meta.get("solver_domain")
    if domain is not None:
        low, high = (np.asarray(corner, dtype=np.float64) for corner in domain)
        slack = 1e-6 * float(np.max(high - low))  # float32 positions on the domain's edge
        return low - slack, high + slack, IN_DOMAIN
    positions = frame.positions
    low = np.quantile(positions, BULK_QUANTILES[0], axis=0, method="higher").astype(np.float64)
    high = np.quantile(positions, BULK_QUANTILES[1], axis=0, method="lower").astype(np.float64)
    reach = BULK_REACH * float(np.max(high - low))
    return low - reach, high + reach, NEAR_BULK


def drop_strays(frame: ParticleFrame) -> tuple[ParticleFrame, int, str | None]:
    """The frame without its stray particles, how many were dropped, and by which rule.

    Returns the frame itself (no copy) and ``(frame, 0, None)`` when none strays.

    Raises
    ------
    InputError
        For NaN or infinite positions: a broken file, not a stray (see
        :meth:`ParticleFrame.check_finite`).
    """
    frame.check_finite()
    if len(frame) == 0:
        return frame, 0, None
    low, high, rule = stray_bounds(frame)
    inside = ((frame.positions >= low) & (frame.positions <= high)).all(axis=1)
    dropped = len(frame) - int(np.count_nonzero(inside))
    if dropped == 0:
        return frame, 0, None
    return frame.select(inside), dropped, rule
