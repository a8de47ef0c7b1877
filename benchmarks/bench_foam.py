"""Throughput of the foam generator beside the paper's own C++/OpenMP foam simulator, on the real
dam break tiled to 100 k and 1 M fluid particles, with 1 and 2 threads.

Prints one table (Markdown): for each size and thread count a row for sph2vdb, one for the peer,
VisualSPHysics (built by ``benchmarks/build_visualsphysics.sh``; one line says so when it is not),
and their ratio. Every cell is the median (min-max) of ``--repeat`` runs, the two tools run
alternately; the ratio row gives sph2vdb's advantage by wall time and, after "cpu", by the CPU time
of all threads (steadier on a shared machine).

* read: the frame's VTK file (sph2vdb ``read_particles``; the peer's VTK 9 reader).
* potentials + emission, fluid particles per second for one frame: sph2vdb's cell list, colour
  field, normals, trapped air, curvature, kinetic energy, clamping, counts and placement of the new
  particles; the peer's stages 1-6 (the same quantities; its cell list is built while reading and
  is in "per frame"). Thresholds are 10-100 % of each tool's own maxima on the frame (sph2vdb's auto
  mode), multipliers 40 and 40 (the defaults of both); the emitted counts are shown.
* advection, diffuse particles moved per second: sph2vdb one sub-step (neighbour count and fluid
  velocity at every particle, type, motion, ageing, domain test), without and with binning the
  fluid at that sub-step's time, the particles as a frame leaves them; the peer's stages 8-9 (the
  same work, one step a frame), and with binning its bucket grid of the frame's fluid. Its diffuse
  particles are its own: a first frame emits one per fluid particle (clamps saturated), the second
  frame moves them, so they lie within h of the fluid as sph2vdb's do (within 2 dp).
* per frame, once for all sub-steps: sph2vdb copying the particles into the working pool, setting
  up the grid, sorting, gathering and typing the survivors; the peer its bucket grid and the
  neighbour counts of its new particles (stage 7).
* whole step, reading excluded: sph2vdb a generator step (every sub-step) with about n diffuse
  particles alive; the peer bin + stages 1-7 of the first run plus stages 8-9 of the second.

The peer's stages are timed from outside by the arrival of the lines it prints as each starts
(and its CPU time then, from /proc), so they carry a few milliseconds of jitter.

Run: ``python benchmarks/bench_foam.py [--sizes 100000 1000000] [--repeat 3] [--threads 1 2]``.
The frame is ``PartFluid_0010.vtk`` (t = 0.5 s, the front past the building), tiled side by side
with gaps, so neighbourhoods are the solver's own (h = 1.73 dp).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from dataclasses import replace

import numpy as np
import peer_visualsphysics as peer
from bench_convert import write_partvtk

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
MASS = 1000.0 * DP**3  # the case's massfluid
FRAME_DT = 0.05  # the data's output interval: one foam frame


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
    pos, vel, ids, rhop = [], [], [], []
    for c in range(copies):
        shift = np.array([c % side * extent[0], c // side * extent[1], 0.0], np.float32)
        pos.append(frame.positions + shift)
        vel.append(frame.velocity)
        ids.append(frame.arrays["Idp"].astype(np.int64) + c * 100_000)
        rhop.append(frame.arrays["Rhop"])
    arrays = {"Idp": np.concatenate(ids)[:n], "Rhop": np.concatenate(rhop)[:n]}
    return ParticleFrame(np.concatenate(pos)[:n], np.concatenate(vel)[:n], arrays=arrays,
                         time=frame.time, meta={"dp": DP, "h": H, "gravity": G})  # fmt: skip


def timed(fn) -> tuple[float, float]:
    """Wall and CPU seconds (all threads) of one call."""
    wall, cpu = time.perf_counter(), time.process_time()
    fn()
    return time.perf_counter() - wall, time.process_time() - cpu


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


def whole_step(f: ParticleFrame, pos, vel, thresholds) -> tuple[tuple[float, float], int]:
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
    result = []
    wall_cpu = timed(lambda: result.append(gen.step(frame_at(0.5))))
    return wall_cpu, result[0].substeps


def peer_params(f: ParticleFrame, settings: FoamSettings) -> peer.Params:
    """The peer's settings for frame f: sph2vdb's physics constants, its own units."""
    margin = 3 * H
    lo, hi = f.positions.min(axis=0) - margin, f.positions.max(axis=0) + margin
    return peer.Params(
        h=H, mass=MASS, timestep=FRAME_DT,
        domain=(tuple(map(float, lo)), tuple(map(float, hi))),
        trapped_air=(0.0, 1.0), wave_crest=(0.0, 1.0), kinetic=(0.0, 1.0),  # set from its maxima
        k_ta=settings.k_ta, k_wc=settings.k_wc,
        spray=settings.spray_max, bubbles=settings.bubble_min, k_b=settings.k_b,
        k_d=min(settings.k_d * FRAME_DT, 1.0),  # its drag is the fraction closed in one step
    )  # fmt: skip


def auto_ranges(p: peer.Params, maxima: dict, settings: FoamSettings) -> peer.Params:
    """The clamps at [auto_low, auto_high] times the peer's own maxima (sph2vdb's auto mode)."""
    ranges = {k: (settings.auto_low * v, settings.auto_high * v) for k, v in maxima.items()}
    return replace(p, **ranges)


def one_each(p: peer.Params) -> peer.Params:
    """Clamps saturated so that every moving fluid particle emits exactly one diffuse particle."""
    tiny = 1e-12
    return replace(p, trapped_air=(0.0, tiny), kinetic=(0.0, tiny), wave_crest=(0.0, 1e30),
                   k_ta=1.5 / p.timestep, k_wc=0.0)  # fmt: skip


def spread(values) -> str:
    """Median (min-max) of positive figures, to three significant digits (units from 100 on)."""
    v = sorted(values)

    def fig(x: float) -> str:
        return f"{x:.0f}" if x >= 100 else f"{x:.3g}"

    return f"{fig(statistics.median(v))} ({fig(v[0])}–{fig(v[-1])})"


class Row:
    """One tool's timings at one size and thread count: (wall, cpu) per run and column."""

    def __init__(self):
        self.runs: dict[str, list[tuple[float, float]]] = {}
        self.count: dict[str, int] = {}

    def add(self, column: str, wall_cpu: tuple[float, float], count: int = 1):
        self.runs.setdefault(column, []).append(wall_cpu)
        self.count[column] = count

    def rates(self, column: str, clock: int = 0) -> list[float]:
        """Particles per second (millions), one per run."""
        return [self.count[column] / run[clock] / 1e6 for run in self.runs[column]]

    def seconds(self, column: str, clock: int = 0) -> list[float]:
        return [run[clock] for run in self.runs[column]]


RATE_COLUMNS = ("generation", "advection", "advection+binning")
TIME_COLUMNS = ("read", "per frame", "whole step")


def print_rows(threads: int, n: int, ours: Row, theirs: Row | None, emitted: dict, substeps: int):
    def cells(row: Row, emit: int) -> list[str]:
        return [spread(row.seconds("read")), spread(row.rates("generation")), f"{emit:,}",
                f"{row.count['advection']:,}", spread(row.rates("advection")),
                spread(row.rates("advection+binning")),
                spread([s * 1e3 for s in row.seconds("per frame")]),
                spread(row.seconds("whole step"))]  # fmt: skip

    print(f"| {threads} | {n:,} | sph2vdb | " + " | ".join(cells(ours, emitted["ours"]))
          + f" ({substeps} sub-steps) |")  # fmt: skip
    if theirs is None:
        return
    print(f"| {threads} | {n:,} | VisualSPHysics | "
          + " | ".join(cells(theirs, emitted["theirs"])) + " |")  # fmt: skip

    def ratio(name: str) -> str:
        med = statistics.median
        if name in RATE_COLUMNS:
            by = [med(ours.rates(name, c)) / med(theirs.rates(name, c)) for c in (0, 1)]
        else:
            by = [med(theirs.seconds(name, c)) / med(ours.seconds(name, c)) for c in (0, 1)]
        return f"**{by[0]:.1f}×** cpu {by[1]:.1f}×"

    print(f"| {threads} | {n:,} | ratio | {ratio('read')} | {ratio('generation')} | | | "
          f"{ratio('advection')} | {ratio('advection+binning')} | {ratio('per frame')} | "
          f"{ratio('whole step')} |")  # fmt: skip


def run_peer(build, folder: str, n: int, p: peer.Params, threads: int, row: Row) -> int:
    """One frame with realistic thresholds, then two that move one diffuse particle per fluid
    particle; returns the count the first emitted."""
    (gen,) = peer.run(build, folder, "Single_", 1, p, threads)
    moved = peer.run(build, folder, "Twice_", 2, one_each(p), threads)
    if gen.fluid != n:
        print(f"note: VisualSPHysics kept {gen.fluid:,} of {n:,} fluid particles")
    first, second = moved
    advected = first.emitted + first.alive_after_deletion

    def phase(step, *names):
        return tuple(sum(getattr(step, clock)[k] for k in names) for clock in ("wall", "cpu"))

    row.add("read", phase(gen, "read"))
    row.add("generation", phase(gen, "generation"), n)
    row.add("advection", phase(second, "advection"), advected)
    row.add("advection+binning", phase(second, "advection", "bin"), advected)
    row.add("per frame", phase(gen, "bin", "classify_new"))
    whole = [a + b for a, b in zip(phase(gen, "bin", "generation", "classify_new"),
                                   phase(second, "advection"), strict=True)]  # fmt: skip
    row.add("whole step", tuple(whole))
    return gen.emitted


def frame_files(folder: str, f: ParticleFrame):
    """The frame as PartVTK files: Single_0000 for one frame, Twice_0000/0001 for two."""
    path = os.path.join(folder, "Single_0000.vtk")
    write_partvtk(path, f.positions, f.velocity, f.arrays["Rhop"], DP)
    for k in (0, 1):
        target = os.path.join(folder, f"Twice_000{k}.vtk")
        if os.path.lexists(target):
            os.remove(target)
        os.symlink(path, target)
    return path


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[100_000, 1_000_000])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--no-peer", action="store_true", help="time sph2vdb alone")
    args = parser.parse_args(argv)
    import numba

    base = read_particles(os.path.join(find_data(), DATA.format(10)))
    settings = FoamSettings()
    _, p = potentials_in_cell_order(base.positions, base.velocity, DP**3, H)
    thresholds = auto_thresholds([frame_maxima(p)], settings, floors(DP, H, G))
    radius = settings.neighbour_radius * DP
    build = None if args.no_peer else peer.find_build()
    if build is None and not args.no_peer:
        print(peer.missing_line())
    print(f"foam benchmark: dam break frame 10 tiled, median (min–max) of {args.repeat} runs; "
          f"load average {os.getloadavg()[0]:.1f} at the start")  # fmt: skip
    if build is not None:
        print("VisualSPHysics: " + "; ".join(build.info.strip().splitlines()))
    print("| threads | fluid particles | tool | read s | potentials+emission M fluid/s | emitted "
          "| diffuse particles | advection M diffuse/s | advection+binning M diffuse/s "
          "| per frame ms | whole step s |")  # fmt: skip
    print("|" + "---|" * 11)
    generation(tiled(base, 20_000), thresholds, settings)  # compile outside the timing
    with tempfile.TemporaryDirectory(prefix="bench_foam_") as folder:
        if build is not None:
            frame_files(folder, base)
            p_base = auto_ranges(peer_params(base, settings), peer.maxima(
                build, folder, "Single_", peer_params(base, settings)), settings)  # fmt: skip
        for n in args.sizes:
            f = tiled(base, n)
            path = frame_files(folder, f)
            pos, vel = diffuse_near_surface(f, n, radius)
            types, life = np.ones(n, np.uint8), np.full(n, 3.0)
            kernel = advection_kernel(f, pos, vel, types, life, radius, settings)
            substep = advection_substep(f, pos, vel, types, life, radius, settings)
            overhead = frame_overhead(f, pos, vel, radius, settings)
            kernel(), substep(), overhead()  # compile, touch the buffers, outside the timing
            p_n = replace(p_base, domain=peer_params(f, settings).domain) if build else None
            for threads in args.threads:
                numba.set_num_threads(threads)
                ours, theirs = Row(), (Row() if build else None)
                emitted = {}
                for _ in range(args.repeat):
                    ours.add("read", timed(lambda path=path: read_particles(path)))
                    born = []
                    ours.add("generation", timed(lambda f=f, born=born: born.append(
                        generation(f, thresholds, settings))), n)  # fmt: skip
                    emitted["ours"] = born[0]
                    ours.add("advection", timed(kernel), n)
                    ours.add("advection+binning", timed(substep), n)
                    ours.add("per frame", timed(overhead))
                    step, substeps = whole_step(f, pos, vel, thresholds)
                    ours.add("whole step", step)
                    if build is not None:
                        emitted["theirs"] = run_peer(build, folder, n, p_n, threads, theirs)
                print_rows(threads, n, ours, theirs, emitted, substeps)
    print(f"load average {os.getloadavg()[0]:.1f} at the end; numba's threading layer: "
          f"{numba.threading_layer()}")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
