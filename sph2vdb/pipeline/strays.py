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

from ..boxes import bounds, inside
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
    low, high = _bulk_box(frame.positions)
    reach = BULK_REACH * float(np.max(high - low))
    return low - reach, high + reach, NEAR_BULK


def _bulk_box(positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The :data:`BULK_QUANTILES` of the positions on each axis, as float64.

    The same order statistics as ``np.quantile(..., method="higher")`` and ``"lower"`` (the
    ranks ``ceil(q (n - 1))`` and ``floor(q (n - 1))``), found by one partition for both:
    a third of the time of two quantiles on a million particles.
    """
    last = len(positions) - 1
    ranks = (int(np.ceil(BULK_QUANTILES[0] * last)), int(np.floor(BULK_QUANTILES[1] * last)))
    ordered = np.partition(positions, ranks, axis=0)
    return ordered[ranks[0]].astype(np.float64), ordered[ranks[1]].astype(np.float64)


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
    positions = frame.positions
    lo, hi = bounds(positions)  # the usual case, told from the corners without a mask
    if (lo >= low).all() and (hi <= high).all():
        return frame, 0, None
    kept = inside(positions, low, high)
    dropped = len(frame) - int(np.count_nonzero(kept))
    if dropped == 0:
        return frame, 0, None
    return frame.select(kept), dropped, rule
