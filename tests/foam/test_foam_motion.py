"""Types, motion, lifetime and removal of diffuse particles (seed V.E)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from helpers.foam_reference import advect, fluid_neighbourhood
from helpers.foam_scenes import DP, H, frame, lattice

from sph2vdb.foam.physics.classify import BUBBLE, FOAM, SPRAY, classify_counts
from sph2vdb.foam.runtime.generator import FoamGenerator
from sph2vdb.foam.runtime.particles import DiffuseParticles
from sph2vdb.foam.settings import FoamSettings

G = np.array([0.0, 0.0, -9.81])
R = 2 * DP  # default neighbour radius


def particles(pos, vel, types=FOAM, lifetime=10.0, radius=0.004):
    pos = np.atleast_2d(np.asarray(pos, float))
    n = len(pos)
    return DiffuseParticles(
        pos, np.broadcast_to(np.asarray(vel, float), (n, 3)).copy(), np.full(n, types, np.uint8),
        np.full(n, lifetime, float), np.full(n, radius, np.float32), np.arange(n),
    )  # fmt: skip


def explicit(**kw):
    """Explicit mode with ranges no still or slow scene reaches: no emission at all."""
    return FoamSettings(thresholds="explicit", kinetic=(1e6, 2e6), **kw)


def test_counts_match_brute_force_anywhere():
    fluid = lattice(14, 14, 10) + 0.3217 * H
    rng = np.random.default_rng(1)
    queries = rng.uniform(fluid.min(0) - 3 * DP, fluid.max(0) + 3 * DP, size=(3000, 3))
    queries = np.vstack([queries, fluid[::7] + [0.5 * DP, 0, 0], [[50.0, -20.0, 3.0]]])
    counts, _ = fluid_neighbourhood(queries, fluid, np.zeros_like(fluid), R)
    d2 = ((queries[:, None, :] - fluid[None, :, :].astype(np.float32)) ** 2).sum(-1)
    want = (d2 < R * R).sum(1)
    assert np.abs(counts - want).max() == 0 or np.mean(counts != want) < 1e-3  # float32 ties only
    assert counts[-1] == 0


def test_types_in_the_air_at_the_surface_and_under_water():
    fluid = lattice(16, 16, 16)
    top = fluid[:, 2].max()
    c = 7.5 * DP
    queries = np.array([
        [c, c, top + 10 * DP],   # high above: spray
        [c, c, top + 1.6 * DP],  # just above the surface: spray
        [c, c, top + 0.5 * DP],  # the free surface, half a spacing above the top layer: foam
        [7 * DP, 7 * DP, top + 0.5 * DP],  # the same over a lattice column: foam
        [c, c, 7.5 * DP],        # deep: bubble
    ])  # fmt: skip
    counts, _ = fluid_neighbourhood(queries, fluid, np.zeros_like(fluid), R)
    types = classify_counts(counts, 6, 20)
    assert types.tolist() == [SPRAY, SPRAY, FOAM, FOAM, BUBBLE]
    # By hand: over a lattice column 9 + 5 neighbours within 2 dp, between columns 12 + 4.
    assert counts.tolist() == [0, 4, 16, 14, 32]


def test_mean_fluid_velocity_is_a_weighted_average():
    fluid = lattice(10, 10, 10)
    vel = np.zeros_like(fluid)
    vel[:, 0] = 2.0
    vel[:, 1] = fluid[:, 0]  # a linear shear: the centred average equals the value at the point
    p = np.array([[4.5 * DP, 4.5 * DP, 4.5 * DP]])
    _, mean = fluid_neighbourhood(p, fluid, vel, R)
    assert mean[0] == pytest.approx([2.0, 4.5 * DP, 0.0], abs=1e-6)


def test_spray_follows_the_ballistic_formula_exactly():
    x = np.array([[0.1, 0.2, 0.3]])
    v0 = np.array([[1.5, -0.5, 4.0]])
    xs, vs = x.copy(), v0.copy()
    life = np.array([1.0])
    t = 0.0
    for dt in (0.01, 0.003, 0.05, 0.0217, 0.1):  # any mix of step lengths
        advect(xs, vs, np.array([SPRAY], np.uint8), np.zeros((1, 3)), life, dt, G, 0.8, 10.0)
        t += dt
    assert xs[0] == pytest.approx(x[0] + v0[0] * t + 0.5 * G * t * t, rel=1e-12, abs=1e-12)
    assert vs[0] == pytest.approx(v0[0] + G * t, rel=1e-12)
    assert life[0] == 1.0  # only foam ages


def test_spray_in_the_generator_is_ballistic_across_frames_and_substeps():
    fluid = lattice(8, 8, 4)
    box = ((-5.0, -5.0, -5.0), (5.0, 5.0, 5.0))
    gen = FoamGenerator(explicit(domain=box, substeps=3))
    gen.step(frame(fluid, time=0.0))
    x0, v0 = np.array([1.0, 1.0, 2.0]), np.array([0.7, 0.0, 3.0])
    gen.inject(particles(x0, v0, SPRAY))
    for k in range(1, 9):
        result = gen.step(frame(fluid, time=0.04 * k))
    t = 0.32
    p = result.particles
    assert p.types.tolist() == [SPRAY]
    assert p.positions[0] == pytest.approx(x0 + v0 * t + 0.5 * G * t * t, rel=1e-12)
    assert p.velocities[0] == pytest.approx(v0 + G * t, rel=1e-12)


def test_bubble_rises_and_takes_the_fluids_velocity():
    k_b, k_d, u = 0.8, 10.0, 0.3
    fluid = lattice(20, 20, 40)
    flow = np.array([u, 0.0, 0.0])
    gen = FoamGenerator(explicit(k_b=k_b, k_d=k_d, substeps=2, domain=((-1, -1, -1), (3, 2, 2))))
    gen.step(frame(fluid, flow, time=0.0))
    x0 = np.array([0.1, 0.19, 0.1])
    gen.inject(particles(x0, [0.0, 0.2, 0.0], BUBBLE))
    heights, speeds = [], []
    for k in range(1, 11):
        t = 0.05 * k
        result = gen.step(frame(fluid + flow * t, flow, time=t))  # uniform flow moving at u
        p = result.particles
        assert p.types.tolist() == [BUBBLE]
        heights.append(p.positions[0, 2])
        speeds.append(p.velocities[0].copy())
    assert np.all(np.diff(heights) > 0)  # rises
    rise = k_b * 9.81 / k_d
    decay = math.exp(-k_d * 0.5)
    # Exact solution of dv/dt = -k_b g + k_d (v_f - v) from v0 = (0, 0.2, 0):
    want = np.array([u * (1 - decay), 0.2 * decay, rise * (1 - decay)])
    assert speeds[-1] == pytest.approx(want, rel=1e-6, abs=1e-9)
    assert abs(speeds[-1][0] - u) < 0.01 * u and abs(speeds[-1][1]) < 0.01  # -> the fluid's


def test_foam_ages_and_dies_spray_and_bubbles_do_not():
    fluid = lattice(16, 16, 16)
    top = fluid[:, 2].max()
    gen = FoamGenerator(explicit(domain=((-1, -1, -1), (2, 2, 2)), substeps=1))
    gen.step(frame(fluid, time=0.0))
    c = 7.5 * DP
    surface = top + 0.5 * DP
    gen.inject(particles([[c, c, surface], [c, c, top + 0.5], [c, c, 0.15]], 0.0, FOAM, 0.12))
    r1 = by_id(gen.step(frame(fluid, time=0.05)).particles)
    assert r1.types.tolist() == [FOAM, SPRAY, BUBBLE]
    r2 = by_id(gen.step(frame(fluid, time=0.10)).particles)
    assert r2.lifetime.tolist() == pytest.approx([0.02, 0.12, 0.12])
    # The spray (0.5 m up) falls back meanwhile; only the foam has aged.
    r3 = gen.step(frame(fluid, time=0.15))
    assert r3.expired == 1 and len(r3.particles) == 2
    assert sorted(r3.particles.ids.tolist()) == [1, 2]


def by_id(p: DiffuseParticles) -> DiffuseParticles:
    return p.select(np.argsort(p.ids))


def test_particles_leaving_the_domain_are_removed_or_clamped():
    fluid = lattice(6, 6, 4)
    box = ((-0.1, -0.1, -0.1), (0.3, 0.3, 0.3))
    for mode in ("kill", "clamp"):
        gen = FoamGenerator(explicit(domain=box, boundary=mode, substeps=1))
        gen.step(frame(fluid, time=0.0))
        gen.inject(particles([0.25, 0.05, 0.25], [2.0, 0.0, 0.5], SPRAY))
        result = gen.step(frame(fluid, time=0.1))
        if mode == "kill":
            assert result.lost == 1 and len(result.particles) == 0
        else:
            assert result.lost == 0 and len(result.particles) == 1
            p = result.particles
            assert p.positions[0, 0] == pytest.approx(0.3) and p.velocities[0, 0] == 0.0
            assert np.all(p.positions[0] <= 0.3 + 1e-12)


def test_domain_without_a_case_follows_the_fluid_with_a_margin():
    fluid = lattice(10, 10, 5)  # extent 0.18 m: margin max(10 dp, 0.045) = 0.2 m
    gen = FoamGenerator(explicit(substeps=1))
    gen.step(frame(fluid, time=0.0))
    gen.inject(particles([[0.1, 0.1, 0.5], [0.1, 0.1, 0.25]], [0, 0, 0.5], SPRAY))
    result = gen.step(frame(fluid, time=0.01))
    assert result.lost == 1 and result.particles.ids.tolist() == [1]
    assert gen.case.margin == pytest.approx(10 * DP)
