"""Throughput of the foam generator on the real dam break, tiled to 100 k and 1 M fluid particles.

Prints one table:

* potentials + emission: fluid particles processed per second for one frame
  (cell list, colour field, normals, trapped air, curvature, kinetic energy,
  clamping, counts and placement of new particles);
* advection: diffuse particles moved per second in one sub-step (neighbour
  count and fluid velocity at every particle, type, motion, ageing, domain
  test), without and with binning the fluid at that sub-step's time, as the
  generator runs it (the particles in the cell order a frame leaves them in);
* per frame, once for all its sub-steps: copying the particles into the
  working pool, setting up the fluid grid, and sorting, gathering and typing
  the survivors at the frame's end;
* a whole generator step (frame to frame, every sub-step) for reference.

Run: ``python benchmarks/bench_foam.py [--sizes 100000 1000000] [--repeat 3]``.
The frame is ``PartFluid_0010.vtk`` (t = 0.5 s, the front past the building),
tiled side by side with gaps, so neighbourhoods are the solver's own (h = 1.73 dp).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

from sph2vdb import read_particles
from sph2vdb.foam.physics.advection import advance, sample
from sph2vdb.foam.physics.classify import classify_counts
from sph2vdb.foam.physics.emission import emission_counts, emission_rates, emit
from sph2vdb.foam.physics.potentials import potentials_in_cell_order
from sph2vdb.foam.physics.thresholds import auto_thresholds, clamp_potential, floors, frame_maxima
from sph2vdb.foam.runtime.generator import FoamGenerator
from sph2vdb.foam.runtime.particles import DiffuseParticles, ParticlePool
from sph2vdb.foam.search.fluidgrid import FluidGrid
from sph2vdb.foam.search.scratch import Scratch
from sph2vdb.foam.settings import FoamSettings
from sph2vdb.frame import ParticleFrame

DATA = "dualsphysics/dambreak_v54/particles/PartFluid_{:04d}.vtk"
DP, H, G = 0.02, 0.034641016151, (0.0, 0.0, -9.81)
SEED_CPP = 0.46e6  # the seed's C++/OpenMP simulator here, 2 threads (quoted from DESIGN.md)


def find_data() -> str:
    for root in (os.environ.get("SPH2VDB_SHARED_DATA"), "../shared/data", "/work/shared/data"):
        if root and os.path.isdir(os.path.join(root, "dualsphysics")):
            return root
    sys.exit("bench_foam: set SPH2VDB_SHARED_DATA to the shared data folder")


def tiled(frame: ParticleFrame, n: int) -> ParticleFrame:
    """Copies of the frame side by side (0.1 m apart) until there are n particles."""
    copies = -(-n // len(frame))
    side = int(np.ceil(np.sqrt(copies)))
    extent = np.ptp(frame.positions, axis=0) + 0.1
    pos, vel, ids = [], [], []
    for c in range(copies):
        shift = np.array([c % side * extent[0], c // side * extent[1], 0.0], np.float32)
        pos.append(frame.positions + shift)
        vel.append(frame.velocity)
        ids.append(frame.arrays["Idp"].astype(np.int64) + c * 100_000)
    arrays = {"Idp": np.concatenate(ids)[:n]}
    return ParticleFrame(np.concatenate(pos)[:n], np.concatenate(vel)[:n], arrays=arrays,
                         time=frame.time, meta={"dp": DP, "h": H, "gravity": G})  # fmt: skip


def best(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def generation(f: ParticleFrame, thresholds, settings: FoamSettings):
    """One frame of potentials and emission (one sub-step of 0.05 s)."""
    order, p = potentials_in_cell_order(
        f.positions, f.velocity, DP**3, H, min_kinetic=thresholds.kinetic[0]
    )
    rate, intensity = emission_rates(
        clamp_potential(p.trapped_air, *thresholds.trapped_air),
        clamp_potential(p.wave_crest, *thresholds.wave_crest),
        clamp_potential(p.kinetic, *thresholds.kinetic),
        settings.k_ta,
        settings.k_wc,
    )
    keys = f.arrays["Idp"][order]
    counts, _ = emission_counts(rate, 0.05, np.zeros(len(rate)), keys=keys)
    born = emit(f.positions[order], f.velocity[order], 0.0124, counts, intensity, 0.05, seed=0,
                stream=1, keys=keys, spread=0.1, lifetime=(1.0, 4.0), lifetime_jitter=0.2,
                radius=0.004, radius_jitter=0.5)  # fmt: skip
    return len(born.radius)


def diffuse_near_surface(f: ParticleFrame, m: int, radius: float, seed: int = 0):
    """m diffuse particles around random fluid particles (within 2 dp), as foam would be,
    stored in the generator's cell order."""
    rng = np.random.default_rng(seed)
    pick = rng.integers(0, len(f), m)
    pos = f.positions[pick].astype(np.float64) + rng.uniform(-2 * DP, 2 * DP, (m, 3))
    grid = FluidGrid(f.positions, f.velocity, radius)
    first = grid.order(pos)
    return pos[first], f.velocity[pick].astype(np.float64)[first]


SUB_DT = 1e-4  # short sub-steps: the particles stay where they are over the repeats
BACK = 0.0125  # how far back the fluid is moved (a sub-step of a frame of 4)
BOX = (np.full(3, -1e3), np.full(3, 1e3))


def advection_kernel(f: ParticleFrame, pos, vel, types, life, radius, s: FoamSettings):
    """One sub-step's search, classification, motion and domain test, the fluid binned."""
    grid = FluidGrid(f.positions, f.velocity, radius, 3 * BACK)
    grid.bin(BACK)

    def run():
        advance(pos, vel, types, life, grid, SUB_DT, G, s.k_b, s.k_d, s.spray_max,
                s.bubble_min, BOX, False)  # fmt: skip

    return run


def advection_substep(f: ParticleFrame, pos, vel, types, life, radius, s: FoamSettings):
    """One sub-step as the generator runs it: bin the fluid at its time, then the kernel."""
    grid = FluidGrid(f.positions, f.velocity, radius, 3 * BACK)

    def run():
        grid.bin(BACK)
        advance(pos, vel, types, life, grid, SUB_DT, G, s.k_b, s.k_d, s.spray_max,
                s.bubble_min, BOX, False)  # fmt: skip

    return run


def frame_overhead(f: ParticleFrame, pos, vel, radius, s: FoamSettings):
    """Once a frame, as the generator does it: copy the particles into the working pool,
    set up the grid, and at the end sort the survivors by cell, gather and type them
    (the grid of the last sub-step is the frame's own fluid: no binning of its own)."""
    m = len(pos)
    particles = DiffuseParticles(pos, vel, np.ones(m, np.uint8), np.full(m, 3.0),
                                 np.full(m, 0.004, np.float32), np.arange(m))  # fmt: skip
    scratch = Scratch()
    warm = FluidGrid(f.positions, f.velocity, radius, 3 * BACK, scratch)
    warm.bin(0.0)  # as the sub-steps leave it (and the working arrays in use)
    ParticlePool(particles, scratch)

    def run():
        pool = ParticlePool(particles, scratch)
        grid = FluidGrid(f.positions, f.velocity, radius, 3 * BACK, scratch)
        p = pool.take(grid.order(pool.views()[0], pool.alive_mask()))
        counts, _ = sample(warm, p.positions, velocity=False)
        classify_counts(counts, s.spray_max, s.bubble_min)

    return run


def whole_step(f: ParticleFrame, pos, vel, thresholds) -> tuple[float, int]:
    """A generator step over 0.05 s with about m particles alive at its start.

    The m particles go through one untimed step first, as in a running
    sequence, where the working arrays of the last frame are there to reuse.
    """
    settings = FoamSettings(
        thresholds="explicit",
        trapped_air=thresholds.trapped_air,
        wave_crest=thresholds.wave_crest,
        kinetic=thresholds.kinetic,
        domain=((-1e3,) * 3, (1e3,) * 3),
    )
    gen = FoamGenerator(settings)

    def frame_at(t):
        return ParticleFrame(f.positions, f.velocity, arrays=f.arrays, time=t, meta=f.meta)

    gen.step(frame_at(0.40))
    m = len(pos)
    gen.inject(
        DiffuseParticles(pos.copy(), vel.copy(), np.ones(m, np.uint8), np.full(m, 3.0),
                         np.full(m, 0.004, np.float32), np.arange(m))
    )  # fmt: skip
    gen.step(frame_at(0.45))
    began = time.perf_counter()
    result = gen.step(frame_at(0.5))
    return time.perf_counter() - began, result.substeps


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[100_000, 1_000_000])
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args(argv)
    import numba

    base = read_particles(os.path.join(find_data(), DATA.format(10)))
    settings = FoamSettings()
    _, p = potentials_in_cell_order(base.positions, base.velocity, DP**3, H)
    thresholds = auto_thresholds([frame_maxima(p)], settings, floors(DP, H, G))
    radius = settings.neighbour_radius * DP
    print(f"sph2vdb foam benchmark: dam break frame 10 tiled, {numba.get_num_threads()} threads, "
          f"best of {args.repeat}; load average {os.getloadavg()[0]:.1f}")  # fmt: skip
    print(f"{'fluid':>10} {'potentials+emission':>20} {'diffuse':>10} {'advection':>11} "
          f"{'advection+binning':>18} {'per frame':>10} {'whole step':>14}")  # fmt: skip
    print(f"{'particles':>10} {'fluid particles/s':>20} {'particles':>10} {'diffuse/s':>11} "
          f"{'diffuse/s':>18} {'ms':>10} {'s (sub-steps)':>14}")  # fmt: skip
    generation(tiled(base, 20_000), thresholds, settings)  # compile outside the timing
    for n in args.sizes:
        f = tiled(base, n)
        t_gen = best(lambda f=f: generation(f, thresholds, settings), args.repeat)
        pos, vel = diffuse_near_surface(f, n, radius)
        types, life = np.ones(n, np.uint8), np.full(n, 3.0)
        kernel = advection_kernel(f, pos, vel, types, life, radius, settings)
        substep = advection_substep(f, pos, vel, types, life, radius, settings)
        kernel(), substep()  # compile, and touch the buffers, outside the timing
        t_adv = best(kernel, args.repeat)
        t_bin = best(substep, args.repeat)
        t_frame = best(frame_overhead(f, pos, vel, radius, settings), args.repeat)
        t_step, substeps = whole_step(f, pos, vel, thresholds)
        print(f"{n:>10,} {n / t_gen / 1e6:>14.2f} M/s {n:>10,} {n / t_adv / 1e6:>7.2f} M/s "
              f"{n / t_bin / 1e6:>14.2f} M/s {t_frame * 1e3:>10.0f} "
              f"{t_step:>9.2f} ({substeps})")  # fmt: skip
    print(
        f"reference: the seed's C++/OpenMP simulator, about {SEED_CPP / 1e6:.2f} M fluid "
        "particle-frames/s on this machine with 2 threads (quoted from DESIGN.md; not rebuilt)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
