"""Run the foam simulator of VisualSPHysics (the paper's C++/OpenMP tool) and time its stages.

The tool is built by ``benchmarks/build_visualsphysics.sh`` into a cache folder outside the
repository; it is a Python extension module for the system's python3, so it runs here in a child
process of that interpreter. It reads DualSPHysics PartVTK files ``<prefix><frame>.vtk`` (arrays
``Vel`` and ``Rhop``), advances its diffuse particles one step per file and prints a line as each
of its stages starts. The stages are timed from outside: every chunk of its output is stamped
when it arrives (the tool flushes each line), and a stage lasts from its line to the next one.
The build adds one line, ``[read done]``, after the VTK reader, to tell reading from binning.

Its stages, one frame each: open the file and make the bucket grid (cells of edge h), read the
file, put the particles into the buckets (and drop exact doubles), then stage 1 trapped air,
colour field and kinetic energy, 2 colour-field gradient, 3 wave crests, 4 clamping, 5 counts,
6 placing the new particles, 7 neighbour counts of the new particles, 8 moving the old ones
(neighbour count, fluid velocity, type, motion), 9 ageing and deleting, 10 appending, 11 output.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import time
from dataclasses import dataclass, replace

CACHE = os.environ.get("SPH2VDB_PEER_CACHE") or os.path.join(
    os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "sph2vdb", "visualsphysics"
)
MODULE = "diffuseparticles.so"

# The child: import the module from the cache, run it, say so, and leave without Python's
# shutdown, where the module's run() (it returns Py_True without taking a reference) makes
# Python abort.
CHILD = r"""
import json, os, sys
sys.path.insert(0, sys.argv[1])
import diffuseparticles
diffuseparticles.run(*json.loads(sys.argv[2]))
sys.stdout.write("[done]\n")
sys.stdout.flush()
os._exit(0)
"""

# Stage lines in the order the tool prints them within a frame; phases are spans between them.
MARKS = ("Opening:", "Number of buckets", "[read done]", "[Stage 1]", "[Stage 7]", "[Stage 8]",
         "[Stage 10]")  # fmt: skip
STEP = "== ["
END = "[done]"
FRAME_END = "end of frame"
PHASES = {
    "read": [("Number of buckets", "[read done]")],  # the VTK reader
    "bin": [("Opening:", "Number of buckets"), ("[read done]", "[Stage 1]")],  # buckets, doubles
    "generation": [("[Stage 1]", "[Stage 7]")],  # potentials, clamping, counts, placement
    "classify_new": [("[Stage 7]", "[Stage 8]")],  # neighbour counts of the new particles
    "advection": [("[Stage 8]", "[Stage 10]")],  # the old particles moved, aged and deleted
    "total": [("Opening:", FRAME_END)],
}


@dataclass(frozen=True)
class Build:
    """A built module: the folder it is in and the interpreter it was built for."""

    folder: str
    python: str
    info: str


@dataclass(frozen=True)
class Params:
    """What ``diffuseparticles.run`` takes besides the paths (names as in its example.ini)."""

    h: float
    mass: float
    timestep: float
    domain: tuple[tuple[float, float, float], tuple[float, float, float]]
    trapped_air: tuple[float, float]
    wave_crest: tuple[float, float]
    kinetic: tuple[float, float]
    k_ta: float
    k_wc: float
    spray: float
    bubbles: float
    k_b: float
    k_d: float
    lifetime: float = 10.0


@dataclass
class Step:
    """One frame of the tool: wall and CPU seconds (all its threads) per phase, and counts."""

    wall: dict[str, float]
    cpu: dict[str, float]
    fluid: int
    emitted: int
    alive_after_deletion: int


def find_build() -> Build | None:
    """The module in the cache folder, or None when it has not been built."""
    path = os.path.join(CACHE, MODULE)
    info_path = os.path.join(CACHE, "BUILD_INFO")
    if not (os.path.exists(path) and os.path.exists(info_path)):
        return None
    with open(info_path) as f:
        info = f.read()
    python = re.search(r"^python (\S+)", info, re.M)
    return Build(CACHE, python.group(1) if python else "python3", info)


def missing_line() -> str:
    return (f"VisualSPHysics: not built, peer rows skipped (benchmarks/build_visualsphysics.sh; "
            f"looked for {os.path.join(CACHE, MODULE)})")  # fmt: skip


def run(build: Build, folder: str, prefix: str, frames: int, p: Params, threads: int) -> list[Step]:
    """Run the tool over ``<folder>/<prefix>0000.vtk`` ... and return its frames' timings."""
    return _steps(*_launch(build, folder, prefix, frames, p, threads))


def maxima(build: Build, folder: str, prefix: str, p: Params) -> dict[str, float]:
    """The largest trapped-air, wave-crest and kinetic-energy potentials of the first frame, from
    the statistics the tool prints (with zero multipliers it emits nothing)."""
    out, _ = _launch(build, folder, prefix, 1, replace(p, k_ta=0.0, k_wc=0.0), 1)
    found = {}
    for key, name in (("Wave crests", "wave_crest"), ("Trapped air", "trapped_air"),
                      ("Energy", "kinetic")):  # fmt: skip
        found[name] = float(re.search(key + r":.*\[Max:\s*(\S+)\s*\]", out).group(1))
    return found


def _launch(build: Build, folder: str, prefix: str, frames: int, p: Params, threads: int):
    """The tool's output and, for each chunk of it, its offset, time of arrival and the CPU time
    the tool had used by then."""
    (lo, hi) = p.domain
    args = [folder, prefix, folder, "Diffuse_", "", 0, frames - 1, 4,
            False, False, False, False,  # no output files: stage 11 does nothing
            p.h, p.mass, p.timestep, *lo, *hi,
            *p.trapped_air, *p.wave_crest, *p.kinetic, p.k_ta, p.k_wc,
            p.spray, p.bubbles, p.lifetime, p.k_b, p.k_d]  # fmt: skip
    env = dict(os.environ, OMP_NUM_THREADS=str(threads))
    proc = subprocess.Popen(
        [build.python, "-c", CHILD, build.folder, json.dumps(args)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        env=env,
    )
    text, stamps, cpu = bytearray(), [], 0.0
    fd = proc.stdout.fileno()
    while chunk := os.read(fd, 1 << 16):
        cpu = _cpu_seconds(proc.pid, cpu)
        stamps.append((len(text), time.perf_counter(), cpu))
        text += chunk
    proc.wait()
    out = text.decode(errors="replace")
    if proc.returncode != 0 or END not in out:
        raise RuntimeError(f"VisualSPHysics failed (exit {proc.returncode}): {out[-500:]}")
    return out, stamps


def _cpu_seconds(pid: int, last: float) -> float:
    """CPU time of all the threads of a process so far (the last value once it has ended)."""
    total = 0
    try:
        for task in os.listdir(f"/proc/{pid}/task"):
            with open(f"/proc/{pid}/task/{task}/schedstat") as f:
                total += int(f.read().split()[0])  # nanoseconds on a CPU
    except (FileNotFoundError, ProcessLookupError):
        return last
    return max(total / 1e9, last)


def _steps(out: str, stamps: list[tuple[int, float, float]]) -> list[Step]:
    def when(offset: int) -> tuple[float, float]:
        # wall and CPU time at the arrival of the chunk the text at this offset came in
        return max((t, c) for start, t, c in stamps if start <= offset)

    starts = [m.start() for m in re.finditer(re.escape(STEP), out)] + [out.index(END)]
    steps = []
    for begin, end in zip(starts[:-1], starts[1:], strict=True):
        at, pos = {FRAME_END: when(end)}, begin
        for mark in MARKS:
            pos = out.index(mark, pos, end)
            at[mark] = when(pos)
        body = out[begin:end]
        steps.append(Step(
            wall={name: _seconds(at, 0, spans) for name, spans in PHASES.items()},
            cpu={name: _seconds(at, 1, spans) for name, spans in PHASES.items()},
            fluid=_count(r"Total fluid particles: (\d+)", body),
            emitted=_count(r"number of diffuse particles generated: (\d+)", body),
            alive_after_deletion=_count(r"Total diffuse particles: (\d+)", body),
        ))  # fmt: skip
    return steps


def _seconds(at: dict, clock: int, spans) -> float:
    """The length of a phase on one clock (0 wall, 1 CPU) from the times of its marks."""
    return sum(at[b][clock] - at[a][clock] for a, b in spans)


def _count(pattern: str, text: str) -> int:
    return int(re.search(pattern, text).group(1))
