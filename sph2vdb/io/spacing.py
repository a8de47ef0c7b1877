"""Particle spacing dp of a sequence, decided once from the case or the first frame.

Never estimate dp per frame: particles pair up as a flow develops (in the
DualSPHysics dam break the median nearest-neighbour distance falls from dp to
about dp/2 by frame 10), which would make every frame's lattice different.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ..frame import ParticleFrame
from ..neighbours import build_cell_list

_MASS_NAMES = ("Mass", "mass", "m")
_DENSITY_NAMES = ("Rhop", "Rho", "rho", "density", "Density")


def array_named(frame: ParticleFrame, names) -> np.ndarray | None:
    """The first of ``names`` that the frame has as a per-particle array, else None."""
    for name in names:
        if name in frame.arrays:
            return frame.arrays[name]
    return None


@njit(cache=True, parallel=True)
def _nearest_distances(positions, order, cell_start, particle_cell, neighbours):
    n = positions.shape[0]
    out = np.full(n, np.inf, np.float32)
    for p in prange(n):
        c = particle_cell[p]
        best = np.inf
        for s in range(27):
            nc = neighbours[c, s]
            if nc < 0:
                continue
            for idx in range(cell_start[nc], cell_start[nc + 1]):
                q = order[idx]
                if q == p:
                    continue
                dx = positions[q, 0] - positions[p, 0]
                dy = positions[q, 1] - positions[p, 1]
                dz = positions[q, 2] - positions[p, 2]
                d2 = dx * dx + dy * dy + dz * dz
                if d2 < best:
                    best = d2
        out[p] = math.sqrt(best)
    return out


def nearest_neighbour_spacing(positions: np.ndarray) -> float:
    """Median distance from each particle to its nearest neighbour.

    The cell edge grows until at least half of the particles find a neighbour
    within their 27 cells, so sparse or stray particles do not matter.
    """
    positions = np.ascontiguousarray(positions, dtype=np.float32)
    if len(positions) < 2:
        raise ValueError("need at least two particles to estimate their spacing")
    extent = float(np.ptp(positions, axis=0).max()) or 1.0
    cell = extent / max(len(positions) ** (1 / 3), 1.0)
    for _ in range(40):
        cells = build_cell_list(positions, cell)
        d = _nearest_distances(
            positions, cells.order, cells.cell_start, cells.particle_cell, cells.neighbours
        )
        found = d[np.isfinite(d)]
        if len(found) * 2 >= len(d):
            # Only distances below the cell edge are exact nearest distances.
            return float(np.median(np.minimum(d, cell)))
        cell *= 2.0
    raise ValueError("could not find neighbours to estimate the particle spacing")


def particle_spacing(frame: ParticleFrame) -> tuple[float, str]:
    """Particle spacing dp and where it came from.

    In order: the case's ``dp`` (case XML), ``(Mass / rho0)^(1/3)`` from the
    particle mass and the reference (or median) density, the median
    nearest-neighbour distance of this frame.

    Returns
    -------
    (float, str)
        dp and a short phrase naming its source, for the manifest and messages.
    """
    dp = frame.meta.get("dp")
    if dp:
        return float(dp), "case file"
    mass = array_named(frame, _MASS_NAMES)
    if mass is not None and len(mass):
        rho0 = frame.meta.get("rho0")
        density = array_named(frame, _DENSITY_NAMES)
        if not rho0 and density is not None:
            rho0 = float(np.median(density))
        if rho0:
            return float((np.median(mass) / rho0) ** (1.0 / 3.0)), "Mass / rho0"
    return nearest_neighbour_spacing(frame.positions), "nearest-neighbour distance, first frame"


def particle_volumes(frame: ParticleFrame, dp: float) -> np.ndarray | float:
    """Per-particle volume m/ρ where mass and density are known, else dp³ for every particle."""
    mass = array_named(frame, _MASS_NAMES)
    density = array_named(frame, _DENSITY_NAMES)
    if mass is not None and density is not None:
        with np.errstate(divide="ignore", invalid="ignore"):
            volumes = np.asarray(mass, np.float32) / np.asarray(density, np.float32)
        if np.all(np.isfinite(volumes)) and np.all(volumes > 0):
            return volumes
    return float(dp) ** 3
