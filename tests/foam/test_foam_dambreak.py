"""Default settings on the real DualSPHysics dam break: foam where the water hits, none elsewhere.

Geometry (CaseDambreak.xml): a water column 0.4 x 0.67 x 0.3 m at the left of a
1.6 x 0.67 m tank; a building 0.12 x 0.12 m at x 0.9-1.02, y 0.24-0.36; the far
wall at x = 1.6.  Outputs every 0.05 s; gravity -Z; dp 0.02.
"""

from __future__ import annotations

import numpy as np
import pytest
from helpers.foam_scenes import DAMBREAK

from sph2vdb import read_particles
from sph2vdb.foam import FoamGenerator, FoamSettings


@pytest.fixture(scope="module")
def history(shared_data):
    frames = [read_particles(shared_data / DAMBREAK.format(k)) for k in range(21)]
    gen = FoamGenerator(FoamSettings())
    gen.calibrate(frames)
    rows, born_before = [], 0
    for k, f in enumerate(frames):
        result = gen.step(f, k)
        p = result.particles
        newborn = p.ids >= born_before
        born_before = gen._state.next_id
        rows.append((f, result, p.positions[newborn]))
    return gen, rows


def test_case_facts_come_from_the_xml(history):
    gen, _ = history
    assert gen.case.dp == 0.02 and gen.case.gravity == (0.0, 0.0, -9.81)
    assert gen.thresholds.source == "auto"


def test_nothing_in_the_undisturbed_tank_at_the_first_frames(history):
    _, rows = history
    for f, result, _ in rows[:5]:
        x = result.particles.positions[:, 0]
        front = f.positions[:, 0].max()
        assert np.all(x > 0.3)  # the back of the column has barely moved
        assert np.all(x < front + 0.05)  # nothing ahead of the front: that tank is still dry
    assert len(rows[0][1].particles) == 0 and rows[1][1].generated < 5


def test_foam_where_the_front_hits_the_building(history):
    _, rows = history
    near = 0
    for _, result, born in rows[6:10]:
        near += np.count_nonzero((born[:, 0] > 0.7) & (born[:, 0] < 1.1))
        assert result.generated > 0
    total = sum(r.generated for _, r, _ in rows[6:10])
    assert near > 200 and near > 0.6 * total
    p = rows[9][1].particles
    around = (np.abs(p.positions[:, 0] - 0.9) < 0.15) & (np.abs(p.positions[:, 1] - 0.3) < 0.3)
    assert np.count_nonzero(around & (p.types == 1)) > 100  # foam on the surface there


def test_foam_where_the_water_hits_the_far_wall(history):
    _, rows = history
    before = sum(np.count_nonzero(born[:, 0] > 1.35) for _, _, born in rows[:11])
    after = sum(np.count_nonzero(born[:, 0] > 1.35) for _, _, born in rows[12:17])
    assert before < 20 and after > 150
    p = rows[20][1].particles
    assert np.count_nonzero(p.positions[:, 0] > 1.35) > 300


def test_sensible_counts_throughout(history):
    _, rows = history
    alive = [len(r.particles) for _, r, _ in rows]
    assert alive[-1] > 1000 and max(alive) < 20 * 9600
    last = rows[-1][1]
    assert last.counts["foam"] > last.counts["bubble"] > last.counts["spray"] > 0
    for _, r, _ in rows:
        for a in (r.particles.positions, r.particles.velocities):
            assert np.all(np.isfinite(a))
