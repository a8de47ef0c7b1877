"""Benchmark: large frames under a memory bound — time and peak RSS at 1, 4, 10 and 20 M particles.

Each size is a dam-break-like block (the jittered 2:1:1 lattice of
``bench_convert.py``, dp = 0.01 m, with its swirling velocity) saved once as an
``.npz``.  Then, for every memory bound asked for, one child process converts it
with :func:`sph2vdb.convert` at the converter's defaults (zhu-bridson surface
denoised, density and velocity at voxel = dp/2 and dp, h = dp) after a small
warm-up frame (the kernels come from Numba's cache, not compiled in the timing),
so its peak RSS (``ru_maxrss``) is that frame's.  Beside it, the peak of the
process's anonymous memory (``RssAnon``, sampled every 20 ms): RSS also counts
the pages of mapped files that are resident (a blocked frame's grids are read
from such a mapping when written), which the kernel drops when memory is short;
the anonymous memory is what the process cannot give back.  A row gives the plan (the
frame at once, or blocks of B tiles a side, see :mod:`sph2vdb.splat.blocks`),
the estimate, the wall and CPU time of the conversion (read, splat, write) and
the peak RSS; a bound too small for the frame is refused in the time of the
estimate, and the row says so.  The load is printed beside the figures: on a
shared machine wall times are unreliable, CPU times less so.

Usage::

    python benchmarks/bench_large_frames.py [--sizes 1M,4M,10M,20M] [--bounds default,3G]
    python benchmarks/bench_large_frames.py --runs 1M:default,4M:1200M,10M:3G

``--runs`` gives the pairs to run (each size is made once); otherwise every
size is run under every bound.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import resource
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_convert import DP, dam_break_block  # noqa: E402


def _size(text: str) -> int:
    scale = {"k": 1_000, "m": 1_000_000}.get(text[-1].lower(), 1)
    return int(float(text[:-1] if scale > 1 else text) * scale)


class AnonymousPeak:
    """The largest ``RssAnon`` of this process seen while it runs, sampled on a thread."""

    def __init__(self, every: float = 0.02):
        self.every, self.peak, self._stop = every, 0, threading.Event()
        self._thread = threading.Thread(target=self._sample, daemon=True)

    @staticmethod
    def now() -> int:
        with open("/proc/self/status", encoding="ascii") as status:
            for line in status:
                if line.startswith("RssAnon:"):
                    return int(line.split()[1]) * 1024
        return 0

    def _sample(self):
        while not self._stop.is_set():
            self.peak = max(self.peak, self.now())
            self._stop.wait(self.every)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()
        self.peak = max(self.peak, self.now())


def child(path: str, out: str, bound: str) -> dict:
    """Convert one frame in this process; report the plan, times and peak RSS."""
    import sph2vdb
    from sph2vdb.cli.argtypes import memory_size
    from sph2vdb.errors import Sph2VdbError
    from sph2vdb.splat import plan_frame
    from sph2vdb.splat.budget import OverBudget, default_max_memory

    max_memory = default_max_memory() if bound == "default" else memory_size(bound)
    warm = os.path.join(out, "warm")
    os.makedirs(warm)
    pos, vel = dam_break_block(4000)
    np.savez(os.path.join(warm, "frame_0000.npz"), positions=pos, velocity=vel)
    sph2vdb.convert(warm, os.path.join(warm, "out"), dp=DP)

    data = np.load(path)
    kw = {"voxel_size": DP / 2, "h": DP, "volumes": DP**3, "velocity": data["velocity"],
          "velocity_voxel_size": DP}  # fmt: skip
    try:
        plan = plan_frame(data["positions"], max_memory=max_memory, **kw)
    except OverBudget as exc:
        return {"refused": True, "estimate": exc.whole.working, "needed": exc.needed,
                "bound": max_memory, "tiles": exc.whole.tiles}  # fmt: skip
    del data, kw
    cpu0, t0 = time.process_time(), time.perf_counter()
    try:
        with AnonymousPeak() as anonymous:
            summary = sph2vdb.convert(path, os.path.join(out, "vdb"), dp=DP, max_memory=max_memory)
    except Sph2VdbError as exc:
        return {"refused": True, "error": str(exc), "bound": max_memory}
    seconds, cpu = time.perf_counter() - t0, time.process_time() - cpu0
    written = summary.written[0].file
    return {
        "refused": False,
        "bound": max_memory,
        "estimate": plan.whole.working,
        "tiles": plan.whole.tiles,
        "block_tiles": plan.block_tiles,
        "block_peak": plan.peak,
        "seconds": seconds,
        "cpu": cpu,
        "rss": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024,
        "anonymous": anonymous.peak,
        "file": os.path.getsize(written),
        "sha256": _sha256(written),
    }


def _sha256(path: str) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as stream:
        for chunk in iter(lambda: stream.read(1 << 24), b""):
            digest.update(chunk)
    return digest.hexdigest()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="1M,4M,10M,20M")
    parser.add_argument("--bounds", default="default,3G")
    parser.add_argument("--runs", help="SIZE:BOUND pairs, comma-separated")
    parser.add_argument("--child", nargs=3, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        print(json.dumps(child(*args.child)))
        return
    from sph2vdb.splat.budget import default_max_memory, format_size

    print(f"default bound: {format_size(default_max_memory())} (half of this machine's memory)")
    print(f"{'particles':>10} {'bound':>8} {'plan':>14} {'estimate':>10} {'peak RSS':>10} "
          f"{'anonymous':>10} {'wall s':>8} {'CPU s':>8} {'file':>9} {'bytes':>10}"
          "  load (1 min)")  # fmt: skip
    with tempfile.TemporaryDirectory(prefix="bench_large_") as tmp:
        if args.runs:
            pairs = [pair.split(":") for pair in args.runs.split(",")]
        else:
            pairs = [(size, b) for size in args.sizes.split(",") for b in args.bounds.split(",")]
        sizes = list(dict.fromkeys(size for size, _ in pairs))
        for text in sizes:
            n = _size(text)
            path = os.path.join(tmp, f"frame_{n}.npz")
            pos, vel = dam_break_block(n)
            np.savez(path, positions=pos, velocity=vel)
            del pos, vel
            first_hash = None
            for bound in [b for size, b in pairs if size == text]:
                out = tempfile.mkdtemp(dir=tmp)
                env = {**os.environ, "PYTHONPATH": os.getcwd()}
                run = subprocess.run(
                    [sys.executable, __file__, "--child", path, out, bound],
                    capture_output=True, text=True, env=env, check=False,
                )  # fmt: skip
                load = os.getloadavg()[0]
                if run.returncode:
                    print(f"{n:>10} {bound:>8} failed: {run.stderr.strip().splitlines()[-1]}")
                    continue
                r = json.loads(run.stdout.strip().splitlines()[-1])
                shown = format_size(r["bound"])
                if r["refused"]:
                    print(f"{n:>10} {shown:>8} {'refused':>14} "
                          f"{format_size(r.get('estimate', 0)):>10}  (needs "
                          f"{format_size(r.get('needed', 0))} in the smallest blocks)"
                          f"{'':>12} {load:.1f}")  # fmt: skip
                    continue
                plan = "at once" if r["block_tiles"] is None else f"blocks of {r['block_tiles']}"
                # Every bound must give the same file, byte for byte, as the size's first run.
                if first_hash is None:
                    first_hash, same = r["sha256"], "first"
                else:
                    same = "identical" if r["sha256"] == first_hash else "DIFFERENT"
                print(f"{n:>10} {shown:>8} {plan:>14} {format_size(r['estimate']):>10} "
                      f"{format_size(r['rss']):>10} {format_size(r['anonymous']):>10} "
                      f"{r['seconds']:8.1f} {r['cpu']:8.1f} "
                      f"{format_size(r['file']):>9} {same:>10}  {load:.1f}",
                      flush=True)  # fmt: skip
            os.remove(path)


if __name__ == "__main__":
    main()
