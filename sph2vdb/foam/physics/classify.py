"""Spray, foam or bubble: a diffuse particle's type from its fluid neighbours (seed V.E).

A particle with fewer than ``spray_max`` fluid particles within the neighbour
radius is spray (out in the air), one with more than ``bubble_min`` is a bubble
(under water), and foam otherwise (at the surface).  The same search gives the
fluid velocity at the particle, a weighted mean over that radius,
which carries foam and drags bubbles; its weight ``(1 - r^2/R^2)^3`` needs
no square root, which keeps the per-sub-step search cheap.

The default radius is 2 dp, SPlisHSPlasH's ``4 r``.  Still water holds
``4/3 pi 2^3 = 33.5`` particles in it, a particle on a flat surface about half
that (17), so the default band ``[6, 20]`` is centred on the surface: spray
has less than a fifth of the bulk around it, bubbles more than three fifths.
(VisualSPHysics counts within h with 6 / 9; with DualSPHysics' h = 1.73 dp a
surface particle then already counts as a bubble.)
"""

from __future__ import annotations

import numpy as np

SPRAY, FOAM, BUBBLE = 0, 1, 2
DEAD = 255  # inside a frame's sub-steps: removed, dropped when the frame ends
TYPE_NAMES = ("spray", "foam", "bubble")


def classify_counts(counts: np.ndarray, spray_max: int, bubble_min: int) -> np.ndarray:
    """Type of each particle from its neighbour count: 0 spray, 1 foam, 2 bubble.

    Examples
    --------
    >>> classify_counts(np.array([0, 5, 6, 20, 21]), 6, 20).tolist()
    [0, 0, 1, 1, 2]
    """
    counts = np.asarray(counts)
    types = np.full(counts.shape, FOAM, np.uint8)
    types[counts < spray_max] = SPRAY
    types[counts > bubble_min] = BUBBLE
    return types
