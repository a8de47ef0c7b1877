"""Benchmark: what making the water meet the tank's walls costs per frame (``--walls auto``).

Rows:

- the 1 M-particle dam-break block of ``bench_convert.py`` (jittered 2:1:1 lattice, dp =
  0.01 m) moved 0.4 dp off the origin, so that its outer layers sit 0.9 dp from the faces
  of a tank as wide as the block, twice as long, open at the top (the block fills
  the tank's width and stands on its floor against its back wall: four faces touched);
- the real frames the renders of ``docs/water-look/`` use: the wave flume's frame 30
  (a flume with a beach) and the dam break's frame 22 (a tank with a building), their
  walls from GenCase's outlines as ``sph2vdb convert`` finds them.

Each frame is splatted by :func:`sph2vdb.splat.splat_frame` with the converter's
defaults (``sph2vdb.pipeline.convert``), with and without the walls, alternately,
``--repeat`` times after a warm-up; the table gives the least CPU time of each (the
process's, all threads), their ratio, the ghosts added and the 1-minute load.  On a
shared machine the CPU times are the firmer figure.

Usage::

    python benchmarks/bench_walls.py [--repeat 3] [--size 1M] [--wave PATH] [--dambreak PATH]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_convert import DP, dam_break_block  # noqa: E402

WAVE = "/work/cases/wave_floating/data/Part_0030.bi4"
DAMBREAK = "/work/shared/data/dualsphysics/dambreak_box_v54/data/Part_0022.bi4"


def block_in_tank(n: int):
    """The block 0.9 dp off the tank's faces, and the tank's wall."""
    from sph2vdb.splat.walls import box, convex_wall

    pos, vel = dam_break_block(n)
    pos = pos + np.float32(0.4 * DP)
    size = pos.max(axis=0) + 0.9 * DP
    vertices, faces = box((0, 0, 0), (2 * size[0], size[1], 2 * size[2]))
    tank = (convex_wall(vertices, faces, container=True, name="tank"),)
    options = {"voxel_size": DP / 2, "h": DP, "volumes": DP**3, "velocity": vel,
               "velocity_voxel_size": DP, "kernel": "wendland"}  # fmt: skip
    return pos, tank, options


def real_frame(path: str):
    """A DualSPHysics frame, its walls and the converter's options for it."""
    from sph2vdb.io import read_particles
    from sph2vdb.pipeline.convert import _splat_options
    from sph2vdb.pipeline.settings import ConvertSettings
    from sph2vdb.pipeline.walls import tank_walls

    frame = read_particles(path, particles="fluid")
    settings = ConvertSettings().resolved(frame)
    tank, _ = tank_walls(frame)
    options = _splat_options(frame, settings, frame.velocity, {}, ())
    options.pop("tank")
    return frame.positions, tank, options


def measure(positions, tank, options, repeat: int) -> dict:
    from sph2vdb.splat import ghost_reach, splat_frame
    from sph2vdb.splat.walls import ghost_sources

    splat_frame(positions, tank=tank, **options)  # warm-up: kernels from the cache
    cpu = {"off": [], "on": []}
    for _ in range(repeat):
        for mode in ("off", "on"):
            start = time.process_time()
            splat_frame(positions, tank=tank if mode == "on" else (), **options)
            cpu[mode].append(time.process_time() - start)
    reach = ghost_reach(options["h"])
    spacing = float(np.cbrt(np.mean(options["volumes"])))
    ghosts = len(ghost_sources(tank, positions, reach, spacing))
    return {"off": min(cpu["off"]), "on": min(cpu["on"]), "ghosts": ghosts}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--size", default="1M")
    parser.add_argument("--wave", default=WAVE)
    parser.add_argument("--dambreak", default=DAMBREAK)
    args = parser.parse_args()
    n = int(float(args.size.rstrip("Mm")) * 1e6) if args.size[-1] in "Mm" else int(args.size)
    cases = [(f"block {args.size} in a tank", lambda: block_in_tank(n))]
    for name, path in (("wave flume, frame 30", args.wave), ("dam break, frame 22", args.dambreak)):
        if os.path.exists(path):
            cases.append((name, lambda path=path: real_frame(path)))
    print("| frame | particles | ghosts | CPU walls off | CPU walls on | ratio | load |")
    print("|---|---|---|---|---|---|---|")
    for name, make in cases:
        positions, tank, options = make()
        r = measure(positions, tank, options, args.repeat)
        load = os.getloadavg()[0]
        share = r["ghosts"] / len(positions)
        cells = [name, f"{len(positions):,}", f"{r['ghosts']:,} ({share:.0%})",
                 f"{r['off']:.2f} s", f"{r['on']:.2f} s", f"{r['on'] / r['off']:.2f}",
                 f"{load:.1f}"]  # fmt: skip
        print("| " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
