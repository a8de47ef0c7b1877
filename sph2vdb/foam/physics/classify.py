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

from ..search.fluidgrid import FluidGrid

SPRAY, FOAM, BUBBLE = 0, 1, 2
DEAD = 255  # inside a frame's sub-steps: removed, dropped when the frame ends
TYPE_NAMES = ("spray", "foam", "bubble")


def fluid_neighbourhood(
    queries: np.ndarray, fluid_positions: np.ndarray, fluid_velocities: np.ndarray, radius: float
) -> tuple[np.ndarray, np.ndarray]:
    """Neighbour counts and weighted mean fluid velocity at each query.

    Parameters
    ----------
    queries : ndarray, shape (M, 3)
        Points anywhere (diffuse particle positions).
    fluid_positions, fluid_velocities : ndarray, shape (N, 3)
    radius : float
        Search radius (m); also the support of the weight of the mean.

    Returns
    -------
    (ndarray of int64, ndarray of float32)
        Fluid particles closer than ``radius`` (shape (M,)), and their mean
        velocity weighted by ``(1 - r^2/R^2)^3`` (shape (M, 3); zero without
        neighbours).

    Examples
    --------
    >>> import numpy as np
    >>> f = np.array([[0.0, 0, 0], [0.01, 0, 0]])
    >>> c, v = fluid_neighbourhood(np.zeros((1, 3)), f, np.ones((2, 3)), 0.04)
    >>> int(c[0]), v[0].tolist()
    (2, [1.0, 1.0, 1.0])
    """
    from .advection import sample  # it imports the types from here

    grid = FluidGrid(fluid_positions, fluid_velocities, radius)
    grid.bin(0.0)
    return sample(grid, queries)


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
