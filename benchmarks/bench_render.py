"""Time the headless preview render of the bundled sample (``render_preview``).

    python benchmarks/bench_render.py [--vdb DIR] [--repeat 3] [--size 320x180] [--samples 16]

Without ``--vdb`` the sample is converted first (``sph2vdb convert``, not timed).
Each repeat runs :func:`sph2vdb.blender.render.render_preview` as the README's main job
does, in a fresh Blender child process, and splits its wall time into

* ``frame`` — the child's own time for the frame: Cycles syncs the scene (which
  reads the frame's ``.vdb`` and meshes the surface), renders, denoises, writes the PNG;
* ``start-up`` — the rest: starting the interpreter, loading Blender, importing the
  sequence and building the scene.

As a baseline in the same run it also times a child that only starts Python and
imports ``bpy``, the floor under any headless Blender job.
"""

from __future__ import annotations

import argparse
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
SAMPLE = REPO / "samples" / "dambreak_box" / "data"
_FRAME_TIME = re.compile(r"rendered in ([\d.]+) s")


def converted_sample(folder: Path) -> Path:
    """Convert the bundled sample into ``folder`` (untimed)."""
    done = subprocess.run(
        [sys.executable, "-m", "sph2vdb.cli", "convert", str(SAMPLE), "-o", str(folder)],
        capture_output=True,
        text=True,
    )
    if done.returncode != 0:
        raise SystemExit(f"bench_render: convert failed: {done.stderr.strip()}")
    return folder


def time_preview(vdb_dir: Path, png: Path, size, samples: int) -> tuple[float, float]:
    """Wall time of one ``render_preview`` and the child's own time for the frame."""
    from sph2vdb.blender.job import run_job
    from sph2vdb.blender.render import CHILD_MODULE, preview_job

    # The job render_preview runs, with a progress hook to read the frame time.
    job = preview_job(vdb_dir, png, resolution=size, samples=samples)
    lines = []
    started = time.perf_counter()
    run_job(CHILD_MODULE, job, progress=lines.append)
    wall = time.perf_counter() - started
    match = next(m for m in map(_FRAME_TIME.search, lines) if m)
    return wall, float(match.group(1))


def time_bpy_import() -> float:
    """Wall time of a child that only imports bpy."""
    started = time.perf_counter()
    subprocess.run([sys.executable, "-c", "import bpy"], check=True, capture_output=True)
    return time.perf_counter() - started


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--vdb", type=Path, help="converted folder (default: convert the sample)")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--size", default="320x180", help="WxH (render_preview's default)")
    parser.add_argument("--samples", type=int, default=16, help="(render_preview's default)")
    args = parser.parse_args(argv)

    from sph2vdb.blender.render import parse_resolution

    size = parse_resolution(args.size)["size"]
    with tempfile.TemporaryDirectory(prefix="sph2vdb-bench-") as tmp:
        vdb_dir = args.vdb or converted_sample(Path(tmp) / "sample")
        walls, frames = [], []
        for index in range(args.repeat):
            wall, frame = time_preview(
                vdb_dir, Path(tmp) / f"preview_{index}.png", size, args.samples
            )
            walls.append(wall)
            frames.append(frame)
        floor = min(time_bpy_import() for _ in range(args.repeat))
    wall, frame = statistics.median(walls), statistics.median(frames)
    print(
        f"preview of the sample, {size[0]}x{size[1]}, {args.samples} samples, Cycles CPU, "
        f"median of {args.repeat}:"
    )
    print(f"  total         {wall:6.2f} s  (min {min(walls):.2f}, max {max(walls):.2f})")
    print(f"  frame         {frame:6.2f} s  (.vdb read, surface meshed, Cycles, denoise, PNG)")
    print(
        f"  start-up      {wall - frame:6.2f} s  (python + import bpy alone: {floor:.2f} s; "
        "then the import)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
