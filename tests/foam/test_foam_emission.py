"""Emission counts, the emission cylinder, thresholds, random numbers, merging and settings."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sph2vdb.foam.physics.emission import emission_counts, emission_rates, emit
from sph2vdb.foam.physics.merge import merge_spheres
from sph2vdb.foam.physics.rng import uniform
from sph2vdb.foam.physics.thresholds import auto_thresholds, clamp_potential, floors
from sph2vdb.foam.settings import FoamSettings


def _emit(pos, vel, counts, intensity, dt=0.01, seed=0, stream=0, **kw):
    opts = dict(spread=0.0, lifetime=(1.0, 4.0), lifetime_jitter=0.0, radius=0.004,
                radius_jitter=0.0)  # fmt: skip
    opts.update(kw)
    return emit(
        np.asarray(pos, float), np.asarray(vel, float), 0.0124, np.asarray(counts),
        np.asarray(intensity, float), dt, seed=seed, stream=stream,
        keys=np.arange(len(counts)), **opts,
    )  # fmt: skip


def test_clamp_is_the_seeds_phi():
    values = np.array([-1.0, 0.0, 5.0, 7.5, 20.0, 100.0])
    assert clamp_potential(values, 5, 20).tolist() == pytest.approx([0, 0, 0, 1 / 6, 1, 1])


def test_rate_is_phi_k_times_weighted_sum():
    rate, intensity = emission_rates([1.0, 0.5], [0.0, 1.0], [1.0, 0.5], 40.0, 60.0)
    assert rate.tolist() == pytest.approx([40.0, 0.5 * (20.0 + 60.0)])
    assert intensity.tolist() == pytest.approx([0.4, 0.4])


def test_carry_makes_small_steps_emit_as_much_as_one_large_step():
    rate = np.array([0.7, 13.0, 2.5])
    big, _ = emission_counts(rate, 1.0, np.zeros(3))
    carry = np.zeros(3)
    total = np.zeros(3, int)
    for _ in range(1000):
        counts, carry = emission_counts(rate, 1e-3, carry)
        total += counts
    assert total.tolist() == big.tolist() == [0, 13, 2]


def test_drawn_rounding_is_right_on_average_and_seeded():
    rate = np.full(20000, 0.3)
    counts, none = emission_counts(rate, 1.0, None, seed=5, stream=1)
    assert none is None
    assert set(np.unique(counts)) <= {0, 1}
    assert counts.mean() == pytest.approx(0.3, abs=0.02)
    again, _ = emission_counts(rate, 1.0, None, seed=5, stream=1)
    other, _ = emission_counts(rate, 1.0, None, seed=6, stream=1)
    assert np.array_equal(counts, again) and not np.array_equal(counts, other)


def test_particles_fill_the_cylinder_along_the_velocity():
    v = np.array([[0.0, 3.0, 4.0]])  # |v| = 5
    dt, rv = 0.01, 0.0124
    e = _emit([[1.0, 2.0, 3.0]], v, [4000], [1.0], dt=dt)
    offset = e.positions - [1.0, 2.0, 3.0]
    axis = v[0] / 5.0
    along = offset @ axis
    radial = np.linalg.norm(offset - np.outer(along, axis), axis=1)
    assert along.min() >= 0 and along.max() <= dt * 5.0 + 1e-12
    assert radial.max() <= rv + 1e-9
    # Uniform in the disc: a quarter of the particles within half the radius.
    assert np.mean(radial < rv / 2) == pytest.approx(0.25, abs=0.03)
    assert np.mean(along < dt * 5.0 / 2) == pytest.approx(0.5, abs=0.03)
    assert e.velocities == pytest.approx(np.tile(v, (4000, 1)))  # spread 0: the fluid's velocity


def test_spread_adds_a_sideways_velocity_growing_to_the_rim():
    v = np.array([[2.0, 0.0, 0.0]])
    e = _emit([[0.0, 0.0, 0.0]], v, [500], [1.0], spread=0.1)
    side = e.velocities - v
    assert np.abs(side[:, 0]).max() < 1e-12  # perpendicular to v
    rho = np.linalg.norm(e.positions[:, 1:], axis=1) / 0.0124
    assert np.linalg.norm(side, axis=1) == pytest.approx(0.1 * 2.0 * rho, rel=1e-6)


def test_lifetime_grows_with_the_sources_strength():
    e = _emit([[0, 0, 0], [1, 0, 0]], [[1, 0, 0], [1, 0, 0]], [3, 3], [0.1, 0.9])
    assert e.lifetime[:3] == pytest.approx([1.3] * 3) and e.lifetime[3:] == pytest.approx([3.7] * 3)
    assert e.source.tolist() == [0, 0, 0, 1, 1, 1]


def test_radius_and_lifetime_jitter_stay_in_range():
    e = _emit([[0, 0, 0]], [[1, 0, 0]], [2000], [0.5], lifetime_jitter=0.2, radius_jitter=0.5)
    assert e.lifetime.min() >= 2.5 * 0.8 and e.lifetime.max() <= 2.5 * 1.2
    assert e.radius.min() >= 0.002 - 1e-9 and e.radius.max() <= 0.006 + 1e-9
    assert e.radius.std() > 0  # not every size the same


def test_still_particle_emits_without_nan():
    e = _emit([[0, 0, 0]], [[0, 0, 0]], [5], [1.0])
    assert np.all(np.isfinite(e.positions)) and np.all(np.isfinite(e.velocities))


def test_random_numbers_are_keyed_not_sequential():
    a = [uniform(1, 2, 3, k, 0) for k in range(1000)]
    assert a == [uniform(1, 2, 3, k, 0) for k in range(1000)]
    assert 0.45 < np.mean(a) < 0.55 and min(a) >= 0 and max(a) < 1
    assert uniform(1, 2, 3, 0, 0) != uniform(2, 2, 3, 0, 0) != uniform(1, 2, 4, 0, 0)


def test_automatic_ranges_scale_with_the_data_and_respect_floors():
    s = FoamSettings()
    floor = floors(0.02, 0.0346, (0, 0, -9.81))
    maxima = [{"trapped_air": 10.0, "wave_crest": 1.0, "kinetic": 3.0},
              {"trapped_air": 30.0, "wave_crest": 3.0, "kinetic": 5.0}]  # fmt: skip
    t = auto_thresholds(maxima, s, floor)
    assert t.trapped_air == pytest.approx((2.0, 20.0))
    assert t.wave_crest == pytest.approx((0.2, 2.0))
    assert t.kinetic == pytest.approx((0.4, 4.0))
    scaled = auto_thresholds(
        [{k: 1000 * v for k, v in m.items()} for m in maxima], s, floor
    )  # the same flow in other units: the same Phi everywhere
    assert scaled.trapped_air == pytest.approx((2000.0, 20000.0))
    still = auto_thresholds([{"trapped_air": 0.0, "wave_crest": 0.0, "kinetic": 1e-6}], s, floor)
    assert still.kinetic[0] == pytest.approx(0.5 * 9.81 * 0.02)  # |g| dp / 2
    assert all(lo < hi for lo, hi in (still.trapped_air, still.wave_crest, still.kinetic))


def test_merging_conserves_volume_and_keeps_types_apart():
    pos = np.array([[0, 0, 0], [0.003, 0, 0], [0.0055, 0, 0], [0, 0.001, 0], [1, 1, 1]], float)
    radius = np.array([0.002, 0.001, 0.002, 0.001, 0.003])
    types = np.array([1, 1, 1, 0, 1], np.uint8)
    ids = np.array([4, 7, 9, 5, 8])
    s = merge_spheres(pos, np.zeros((5, 3)), radius, types, ids, 0.004)
    # Leader id 4 takes id 7 (0.003 away) but not id 9 (0.0055 from the leader, though
    # 0.0025 from id 7): no chains.  Id 5 is spray: never merged with foam.
    assert s.members.tolist() == [2, 1, 1, 1]
    assert s.types.tolist() == [1, 0, 1, 1]
    assert (s.radius**3).sum() == pytest.approx((radius**3).sum())
    assert s.radius[0] == pytest.approx(math.cbrt(0.002**3 + 0.001**3))
    assert s.positions[0, 0] == pytest.approx(0.003 * 0.001**3 / (0.002**3 + 0.001**3))
    shuffled = np.array([4, 2, 0, 3, 1])
    again = merge_spheres(pos[shuffled], np.zeros((5, 3)), radius[shuffled], types[shuffled],
                          ids[shuffled], 0.004)  # fmt: skip
    assert np.array_equal(again.radius, s.radius)


def test_presets_and_settings():
    assert FoamSettings(preset="breaking") == FoamSettings.from_preset("breaking")
    assert FoamSettings.from_preset("breaking-waves").preset == "breaking"
    calm, violent = FoamSettings.from_preset("calm"), FoamSettings.from_preset("violent")
    assert calm.k_ta < FoamSettings().k_ta < violent.k_ta
    assert calm.auto_low > FoamSettings().auto_low > violent.auto_low
    assert FoamSettings.from_preset("calm", k_ta=7.0).k_ta == 7.0
    with pytest.raises(ValueError):
        FoamSettings.from_preset("stormy")
    with pytest.raises(ValueError):
        FoamSettings(kinetic=(5.0, 1.0))
    with pytest.raises(ValueError):
        FoamSettings(spray_max=30, bubble_min=20)
    a = FoamSettings(seed=1)
    assert a.simulation_hash() == FoamSettings(seed=1, voxel_size=0.5).simulation_hash()
    assert a.simulation_hash() != FoamSettings(seed=2).simulation_hash()
