"""Merging nearby diffuse particles into larger spheres for rendering (seed V.F).

Particles of the same type closer than a distance are merged into one sphere
that conserves their volume (``r = (sum r_i^3)^(1/3)``), centred at their
volume-weighted mean and moving with their volume-weighted mean velocity.
Clusters grow around leaders taken in id order, and a member must be within
the distance of its leader (not just of another member), so a dense sheet of
foam becomes many spheres, not one giant blob, and the result does not depend
on the order particles are stored in.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from ...neighbours import build_cell_list


class Spheres(NamedTuple):
    """Merged spheres."""

    positions: np.ndarray  # float64 (K, 3)
    velocities: np.ndarray  # float64 (K, 3)
    radius: np.ndarray  # float64 (K,)
    types: np.ndarray  # uint8 (K,)
    members: np.ndarray  # int64 (K,), particles merged into each sphere


@njit(cache=True)
def _clusters(pos, types, leaders, order, cell_start, particle_cell, neighbours, d2):
    n = pos.shape[0]
    label = np.full(n, -1, np.int64)
    count = 0
    for p in leaders:
        if label[p] >= 0:
            continue
        label[p] = count
        c = particle_cell[p]
        for s in range(27):
            nc = neighbours[c, s]
            if nc < 0:
                continue
            for idx in range(cell_start[nc], cell_start[nc + 1]):
                q = order[idx]
                if label[q] >= 0 or types[q] != types[p]:
                    continue
                dx = pos[q, 0] - pos[p, 0]
                dy = pos[q, 1] - pos[p, 1]
                dz = pos[q, 2] - pos[p, 2]
                if dx * dx + dy * dy + dz * dz < d2:
                    label[q] = count
        count += 1
    return label, count


def merge_spheres(
    positions: np.ndarray,
    velocities: np.ndarray,
    radius: np.ndarray,
    types: np.ndarray,
    ids: np.ndarray,
    distance: float,
) -> Spheres:
    """Merge particles of one type closer than ``distance`` to their cluster's leader.

    Parameters
    ----------
    positions, velocities : ndarray, shape (N, 3)
    radius : ndarray, shape (N,)
    types : ndarray of uint8, shape (N,)
    ids : ndarray of int, shape (N,)
        Persistent particle ids; leaders are taken in increasing id.
    distance : float
        Merge distance (m); 0 keeps every particle as its own sphere.

    Returns
    -------
    Spheres
        Ordered by leader id.

    Examples
    --------
    >>> import numpy as np
    >>> s = merge_spheres(np.array([[0.0, 0, 0], [0.001, 0, 0], [1.0, 0, 0]]), np.zeros((3, 3)),
    ...                   np.array([1.0, 1.0, 1.0]), np.ones(3, np.uint8), np.arange(3), 0.01)
    >>> s.radius.round(4).tolist(), s.members.tolist()
    ([1.2599, 1.0], [2, 1])
    """
    positions = np.asarray(positions, np.float64).reshape(-1, 3)
    n = len(positions)
    types = np.ascontiguousarray(types, np.uint8)
    radius = np.asarray(radius, np.float64)
    velocities = np.asarray(velocities, np.float64).reshape(-1, 3)
    leaders = np.argsort(np.asarray(ids), kind="stable")
    if n == 0 or distance <= 0:
        return Spheres(
            positions[leaders],
            velocities[leaders],
            radius[leaders],
            types[leaders],
            np.ones(n, np.int64),
        )
    cells = build_cell_list(positions, distance)
    label, count = _clusters(
        positions,
        types,
        leaders,
        cells.order,
        cells.cell_start,
        cells.particle_cell,
        cells.neighbours,
        float(distance) ** 2,
    )
    volume = radius**3
    total = np.bincount(label, weights=volume, minlength=count)
    members = np.bincount(label, minlength=count)
    safe = np.where(total > 0, total, 1.0)

    def weighted_mean(values):
        return np.stack(
            [
                np.bincount(label, weights=values[:, a] * volume, minlength=count) / safe
                for a in range(3)
            ],
            axis=1,
        )

    first = np.empty(count, np.int64)
    first[label[leaders][::-1]] = leaders[::-1]  # each cluster's leader
    return Spheres(
        weighted_mean(positions), weighted_mean(velocities), np.cbrt(total), types[first], members
    )
