"""Stray particles (issue 11, item 14): outside the solver's domain, else far from the bulk."""

from __future__ import annotations

import numpy as np

from sph2vdb.io import read_particles
from sph2vdb.pipeline.strays import IN_DOMAIN, NEAR_BULK, drop_strays


def test_a_particle_outside_the_dualsphysics_domain_is_dropped_the_others_kept(shared_data):
    frame = read_particles(shared_data / "dualsphysics/dambreak_v54/data/Part_0010.bi4")
    low, high = (np.array(corner) for corner in frame.meta["solver_domain"])
    np.testing.assert_allclose(low, 0.008267949, atol=1e-8)  # the header's MapPosMin
    kept, dropped, rule = drop_strays(frame)
    assert kept is frame and dropped == 0 and rule is None  # the solver's own: all inside
    frame.positions[[3, 500]] = high + [0.05, 0.0, 0.0]  # 5 cm beyond the far wall's domain
    kept, dropped, rule = drop_strays(frame)
    assert dropped == 2 and rule == IN_DOMAIN and len(kept) == len(frame) - 2
    assert not np.isin(kept.arrays["Idp"], frame.arrays["Idp"][[3, 500]]).any()


def test_without_a_domain_the_bound_is_ten_times_the_bulk():
    from sph2vdb.frame import ParticleFrame

    bulk = np.random.default_rng(1).uniform(0, 1, (1000, 3)).astype(np.float32)
    near = np.array([[10.5, 0.5, 0.5]], np.float32)  # a splash 9.5 bulk sizes off: kept
    far = np.array([[0.5, -11.5, 0.5]], np.float32)  # 11.5 off: a stray
    frame = ParticleFrame(np.vstack([bulk, near, far]))
    kept, dropped, rule = drop_strays(frame)
    assert dropped == 1 and rule == NEAR_BULK
    np.testing.assert_array_equal(kept.positions, np.vstack([bulk, near]))


def test_a_nan_position_is_an_error_not_a_stray():
    import pytest

    from sph2vdb.errors import InputError
    from sph2vdb.frame import ParticleFrame

    positions = np.zeros((10, 3), np.float32)
    positions[4] = np.nan
    with pytest.raises(InputError, match="1 particle positions are NaN or infinite"):
        drop_strays(ParticleFrame(positions, source="f.npz"))


def test_the_bulk_box_is_numpys_higher_and_lower_quantiles_for_every_count():
    from sph2vdb.pipeline.strays import BULK_QUANTILES, _bulk_box

    rng = np.random.default_rng(3)
    for n in [*range(1, 260), 1001, 12_345]:
        positions = rng.standard_normal((n, 3)).astype(np.float32)
        positions[rng.integers(0, n, 3)] = positions[0]  # ties
        low, high = _bulk_box(positions)
        for q, method, got in (
            (BULK_QUANTILES[0], "higher", low),
            (BULK_QUANTILES[1], "lower", high),
        ):
            expected = np.quantile(positions, q, axis=0, method=method).astype(np.float64)
            np.testing.assert_array_equal(got, expected, err_msg=f"{n} particles, q = {q}")


def test_a_stray_on_any_side_of_any_axis_is_found():
    from sph2vdb.frame import ParticleFrame

    bulk = np.random.default_rng(2).uniform(0, 1, (500, 3)).astype(np.float32)
    for axis in range(3):
        for side in (-1, 1):
            positions = bulk.copy()
            positions[123, axis] = 0.5 + side * 12.0
            kept, dropped, rule = drop_strays(ParticleFrame(positions))
            assert dropped == 1 and rule == NEAR_BULK, (axis, side)
            np.testing.assert_array_equal(kept.positions, np.delete(positions, 123, axis=0))
