"""The generator as a whole: still water, determinism, translation, resuming, bad input."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys

import numpy as np
import pytest
from helpers.foam_scenes import DAMBREAK, DP, frame, lattice

from sph2vdb import InputError, read_particles
from sph2vdb.foam.runtime.generator import FoamGenerator
from sph2vdb.foam.runtime.state import load_state
from sph2vdb.foam.settings import FoamSettings
from sph2vdb.frame import ParticleFrame

CASE = {"dp": 0.02, "h": 0.034641016151, "gravity": (0.0, 0.0, -9.81)}


@pytest.fixture(scope="module")
def dambreak(shared_data):
    """Frames 0-12 of the real DualSPHysics dam break (fluid only), with their times."""
    frames = []
    for k in range(13):
        f = read_particles(shared_data / DAMBREAK.format(k))
        f.time = 0.05 * k if f.time is None else f.time
        frames.append(f)
    return frames


def bare(f: ParticleFrame, offset=0.0) -> ParticleFrame:
    """The frame without its file (so no case XML), moved by ``offset``, with the case facts."""
    return ParticleFrame(
        positions=f.positions.astype(np.float64) + offset, velocity=f.velocity,
        arrays=dict(f.arrays), time=f.time, meta=dict(CASE),
    )  # fmt: skip


def fingerprint(result) -> str:
    p = result.particles
    h = hashlib.sha256()
    for a in (p.positions, p.velocities, p.types, p.lifetime, p.radius, p.ids):
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def run(frames, settings=None, **kw):
    gen = FoamGenerator(settings or FoamSettings(**{"seed": 3, **kw}))
    return gen, [gen.step(f, k) for k, f in enumerate(frames)]


@pytest.mark.parametrize("mode", ["online", "calibrated", "explicit"])
def test_water_at_rest_in_a_tank_generates_nothing(mode):
    still = lattice(30, 20, 12)
    rng = np.random.default_rng(0)
    frames = []
    for k in range(8):
        jitter = rng.normal(scale=1e-3, size=still.shape)  # an SPH solver's resting noise, m/s
        frames.append(frame(still + rng.normal(scale=1e-4, size=still.shape), jitter, 0.05 * k))
    settings = FoamSettings(thresholds="explicit" if mode == "explicit" else "auto")
    gen = FoamGenerator(settings)
    if mode == "calibrated":
        gen.calibrate(frames)
    results = [gen.step(f) for f in frames]
    assert sum(r.generated for r in results) == 0
    assert all(len(r.particles) == 0 for r in results)


def test_all_velocities_zero_gives_no_nan(dambreak):
    gen = FoamGenerator(FoamSettings(seed=1))
    gen.calibrate(dambreak[:6])
    for k in range(6):
        gen.step(dambreak[k], k)
    zero = bare(dambreak[6])
    zero.velocity = np.zeros_like(zero.velocity)
    zero.time = dambreak[6].time
    result = gen.step(zero, 6)
    p = result.particles
    assert len(p) > 0
    for a in (p.positions, p.velocities, p.lifetime, p.radius):
        assert np.all(np.isfinite(a))
    assert all(np.isfinite(v) for v in result.maxima.values())
    assert result.generated == 0  # no kinetic energy, no emission


def test_same_seed_same_particles_other_seed_other_particles(dambreak):
    _, a = run(dambreak[:8])
    _, b = run(dambreak[:8])
    _, c = run(dambreak[:8], seed=4)
    assert [fingerprint(r) for r in a] == [fingerprint(r) for r in b]
    assert fingerprint(a[-1]) != fingerprint(c[-1])
    assert len(a[-1].particles) > 50


_THREADS_SCRIPT = """
import hashlib, sys
import numpy as np
import sph2vdb.foam.search.threads as threads
threads.SERIAL_BELOW = 0  # use every thread even for this small case
from sph2vdb import read_particles
from sph2vdb.foam import FoamGenerator, FoamSettings
import numba
gen = FoamGenerator(FoamSettings(seed=11))
frames = [read_particles(sys.argv[1].format(k)) for k in range(10)]
gen.calibrate(frames)
h = hashlib.sha256()
for k, f in enumerate(frames):
    p = gen.step(f, k).particles
    for a in (p.positions, p.velocities, p.types, p.lifetime, p.radius, p.ids):
        h.update(np.ascontiguousarray(a).tobytes())
print(numba.get_num_threads(), len(p), h.hexdigest())
"""


def test_determinism_across_thread_counts(shared_data):
    pattern = str(shared_data / DAMBREAK)
    out = {}
    for threads in ("1", "2"):
        env = dict(os.environ, NUMBA_NUM_THREADS=threads)
        done = subprocess.run(
            [sys.executable, "-c", _THREADS_SCRIPT, pattern],
            env=env, capture_output=True, text=True, timeout=300,
        )  # fmt: skip
        assert done.returncode == 0, done.stderr
        out[threads] = done.stdout.split()
    assert out["1"][0] == "1" and out["2"][0] == "2"
    assert int(out["1"][1]) > 50
    assert out["1"][1:] == out["2"][1:]


def test_translated_scene_gives_the_same_counts(dambreak):
    h = CASE["h"]
    offset = np.array([0.3217 * h] * 3)
    _, a = run([bare(f) for f in dambreak])
    _, b = run([bare(f, offset) for f in dambreak])
    for ra, rb in zip(a, b, strict=True):
        assert (ra.generated, ra.counts) == (rb.generated, rb.counts)
    assert a[-1].counts["foam"] > 50
    moved = b[-1].particles.positions - offset
    assert np.abs(np.sort(moved[:, 0]) - np.sort(a[-1].particles.positions[:, 0])).max() < 1e-3


def test_resuming_from_a_saved_state_gives_the_same_particles(dambreak, tmp_path):
    settings = FoamSettings(seed=5)
    _, straight = run(dambreak[:9], settings)
    first = FoamGenerator(FoamSettings(seed=5))
    for k in range(5):
        first.step(dambreak[k], k)
    first.save(tmp_path / "state_0004.npz")
    second = FoamGenerator.load(tmp_path / "state_0004.npz", FoamSettings(seed=5))
    resumed = [second.step(dambreak[k], k) for k in range(5, 9)]
    assert [fingerprint(r) for r in resumed] == [fingerprint(r) for r in straight[5:]]
    with pytest.raises(ValueError, match="other settings"):
        FoamGenerator(FoamSettings(seed=6)).load_state_dict(load_state(tmp_path / "state_0004.npz"))


def test_bad_frames_raise_and_leave_the_state_alone(dambreak):
    gen = FoamGenerator(FoamSettings(seed=2))
    for k in range(6):
        gen.step(dambreak[k], k)
    before = json.dumps(gen.state_dict()["meta"], sort_keys=True)
    bad = []
    no_velocity = bare(dambreak[6])
    no_velocity.velocity = None
    bad.append((no_velocity, "no velocity"))
    repeated = bare(dambreak[5])
    bad.append((repeated, "not after"))
    earlier = bare(dambreak[2])
    bad.append((earlier, "not after"))
    empty = ParticleFrame(np.zeros((0, 3)), np.zeros((0, 3)), time=0.3, meta=dict(CASE))
    bad.append((empty, "no fluid particles"))
    nan = bare(dambreak[6])
    nan.positions[3, 1] = np.nan
    bad.append((nan, "NaN"))
    for f, message in bad:
        with pytest.raises(InputError, match=message):
            gen.step(f, 6)
        assert json.dumps(gen.state_dict()["meta"], sort_keys=True) == before
    after = gen.step(dambreak[6], 6)
    _, clean = run(dambreak[:7], FoamSettings(seed=2))
    assert fingerprint(after) == fingerprint(clean[-1])


def test_particles_leaving_and_changing_counts_are_fine(dambreak):
    rng = np.random.default_rng(4)
    frames = []
    for k, f in enumerate(dambreak[:10]):
        keep = rng.random(len(f)) > 0.02 * k  # a few more fluid particles gone each frame
        frames.append(f.select(keep))
    _, results = run(frames)
    assert [r.fluid for r in results] == [len(f) for f in frames]
    assert results[-1].generated > 0


def test_frames_without_time_use_the_case_or_dt():
    still = lattice(6, 6, 6)
    f = frame(still)
    f.time = None
    gen = FoamGenerator(FoamSettings())
    gen.step(f)
    with pytest.raises(InputError, match="no time"):
        gen.step(f)
    gen = FoamGenerator(FoamSettings(dt=0.04))
    gen.step(f, 10)
    assert gen.step(f, 11).time == pytest.approx(0.44)
    f.meta["time_out"] = 0.1
    gen = FoamGenerator(FoamSettings())
    gen.step(f, 3)
    assert gen.time == pytest.approx(0.3)


def test_gravity_spacing_and_domain_come_from_the_case(dambreak):
    gen = FoamGenerator(FoamSettings())
    gen.step(dambreak[0], 0)
    c = gen.case
    assert c.dp == pytest.approx(DP) and c.h == pytest.approx(0.034641016151)
    assert c.gravity == (0.0, 0.0, -9.81)
    lo, hi = c.domain
    assert lo[0] < 0.01 and hi[0] > 1.61 and hi[2] > 0.6  # the case XML's domain, 50 % headroom
    splish = frame(lattice(4, 4, 4))
    splish.meta = {"dp": DP}
    splish.source = "/data/ParticleData_Fluid_12.bgeo"
    gen = FoamGenerator(FoamSettings())
    gen.step(splish)
    assert gen.case.gravity == (0.0, -9.81, 0.0)
    gen = FoamGenerator(FoamSettings(gravity=(0.0, 0.0, -1.62)))
    gen.step(splish)
    assert gen.case.gravity == (0.0, 0.0, -1.62)


def test_emission_stops_at_max_particles(dambreak):
    _, results = run(dambreak, FoamSettings(max_particles=150))
    assert max(len(r.particles) for r in results) <= 150
    assert any(r.capped for r in results)
    _, free = run(dambreak)
    assert len(free[-1].particles) > 150


def test_a_chosen_domain_limits_where_foam_is_born(dambreak):
    """Fluid outside ``domain`` emits nothing: no particle is written outside it, even in the
    frame it was born (before its first move could remove it)."""
    frames = [bare(f) for f in dambreak]
    for f, src in zip(frames, dambreak, strict=True):
        f.time = src.time
    _, free = run(frames, substeps=1)
    x = free[-1].particles.positions[:, 0]
    split = float(np.median(x))  # half the foam is born beyond this plane, half before it
    domain = ((split, -1.0, -1.0), (3.0, 2.0, 2.0))
    _, kept = run(frames, substeps=1, domain=domain)
    inside = kept[-1].particles.positions
    assert len(inside) > 50  # fewer than half: much of the foam beyond was born before it
    # born within the emission cylinder of a fluid particle inside: a few cm at most
    assert inside[:, 0].min() > split - 0.05, (inside[:, 0].min(), split)
