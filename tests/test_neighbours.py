"""The shared cell lists: cells anchored to the world, and each cell's 27 neighbours found."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from sph2vdb.neighbours import build_cell_list


@pytest.mark.parametrize("n, scale", [(1, 1.0), (3000, 0.3), (3000, 40.0)])
def test_cells_and_their_neighbours_by_brute_force(n, scale):
    rng = np.random.default_rng(n)
    positions = (rng.normal(size=(n, 3)) * scale).astype(np.float32)
    size = 0.05
    cells = build_cell_list(positions, size)
    expected = np.floor(positions.astype(np.float64) / size).astype(np.int64)
    # every particle sits in the cell whose coordinates its position gives
    np.testing.assert_array_equal(cells.cell_coords[cells.particle_cell], expected)
    for c in range(len(cells.cell_start) - 1):
        members = cells.order[cells.cell_start[c] : cells.cell_start[c + 1]]
        assert (cells.particle_cell[members] == c).all()
    index = {tuple(x): c for c, x in enumerate(cells.cell_coords.tolist())}
    assert len(index) == len(cells.cell_coords)  # each occupied cell once
    offsets = list(itertools.product((-1, 0, 1), repeat=3))  # -1, -1, -1 first, as stored
    for c, coords in enumerate(cells.cell_coords.tolist()):
        wanted = [index.get(tuple(np.add(coords, o)), -1) for o in offsets]
        assert cells.neighbours[c].tolist() == wanted


def test_every_neighbour_within_a_cell_is_in_the_27_cells():
    rng = np.random.default_rng(5)
    positions = rng.uniform(-0.2, 0.2, (2000, 3)).astype(np.float32)
    size = 0.04
    cells = build_cell_list(positions, size)
    for p in rng.choice(len(positions), 40, replace=False):
        near = np.flatnonzero(np.linalg.norm(positions - positions[p], axis=1) < size)
        around = cells.neighbours[cells.particle_cell[p]]
        listed = set()
        for c in around[around >= 0]:
            listed.update(cells.order[cells.cell_start[c] : cells.cell_start[c + 1]].tolist())
        assert set(near.tolist()) <= listed


def test_no_particles():
    cells = build_cell_list(np.zeros((0, 3), np.float32), 0.1)
    assert len(cells.cell_start) == 1 and cells.neighbours.shape == (0, 27)
