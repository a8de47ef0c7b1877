"""Benchmark: where a first run's compile time goes, kernel by kernel, on an empty Numba cache.

Two measurements, each in a fresh process with ``NUMBA_CACHE_DIR`` pointed at an
empty temporary folder:

- ``kernels`` (default): one frame of the bundled sample converted in one
  process with the warm-up's helper processes switched off, so that Numba's
  compile events (``numba.core.event``) of every dispatcher are seen; prints
  the CPU seconds of each (exclusive of the kernels it calls, and inclusive),
  the total and the process's CPU time.  Numba's own implementations of NumPy
  calls inside a kernel (``arrayobj.impl`` for ``np.empty``, ...) are listed
  with the sph2vdb kernel that compiled them.  CPU seconds, not wall: the machine
  may be shared, and CPU time barely depends on the load.
- ``--cli``: ``sph2vdb convert`` of that frame as a user runs it (warm-up
  helpers included): wall time and the CPU time of the process and its
  children.

``--foam`` adds the first foam steps (three frames) to the ``kernels`` run and
reports their compile separately.  Not a test: it prints a table.

Usage::

    python benchmarks/bench_compile.py [--top 25] [--foam]
    python benchmarks/bench_compile.py --cli
"""

from __future__ import annotations

import argparse
import io
import os
import resource
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SAMPLE = os.path.join(ROOT, "samples", "dambreak_box", "data")
FRAMES = "14:15"


def _name(dispatcher) -> str:
    func = dispatcher.py_func
    return f"{func.__module__.rsplit('.', 1)[-1]}.{func.__name__}"


def _ours(dispatcher) -> bool:
    return dispatcher.py_func.__module__.startswith("sph2vdb")


def compile_times(run) -> tuple[dict, dict, dict]:
    """Run ``run()``; per dispatcher name: exclusive and inclusive CPU seconds, and compiles."""
    from numba.core import event

    marks = []

    class Listener(event.Listener):
        def on_start(self, e):
            marks.append((time.process_time(), e))

        def on_end(self, e):
            marks.append((time.process_time(), e))

    listener = Listener()
    event.register("numba:compile", listener)
    try:
        run()
    finally:
        event.unregister("numba:compile", listener)
    exclusive, inclusive, count = {}, {}, {}
    stack = []  # [name, start, seconds of nested compiles]
    for clock, e in marks:
        if e.is_start:
            name = _name(e.data["dispatcher"])
            if not _ours(e.data["dispatcher"]):  # NumPy's np.empty, searchsorted...: whose?
                caller = next((s[0] for s in reversed(stack) if " in " not in s[0]), "?")
                name = f"{name} in {caller}"
            stack.append([name, clock, 0.0])
            continue
        name, start, nested = stack.pop()
        spent = clock - start
        inclusive[name] = inclusive.get(name, 0.0) + spent
        exclusive[name] = exclusive.get(name, 0.0) + spent - nested
        count[name] = count.get(name, 0) + 1
        if stack:
            stack[-1][2] += spent
    return exclusive, inclusive, count


def report(title: str, times: tuple[dict, dict, dict], top: int) -> None:
    exclusive, inclusive, count = times
    total = sum(exclusive.values())
    print(f"\n{title}: {len(exclusive)} dispatchers, {sum(count.values())} compiles, "
          f"{total:.1f} CPU s in compiling")  # fmt: skip
    print("| kernel | CPU s (own) | CPU s (with callees) | compiles |\n|---|---|---|---|")
    for name in sorted(exclusive, key=exclusive.get, reverse=True)[:top]:
        print(f"| {name} | {exclusive[name]:.2f} | {inclusive[name]:.2f} | {count[name]} |")


def kernels_child(top: int, foam: bool) -> None:
    from sph2vdb.pipeline import convert, warmup

    warmup.prepare = lambda *args, **kwargs: False  # one process: every compile event is seen
    out = tempfile.mkdtemp(prefix="bench_compile_")
    cpu = time.process_time()
    times = compile_times(lambda: convert.convert(SAMPLE, out, frames=FRAMES, bodies=False))
    print(f"first frame: {time.process_time() - cpu:.1f} CPU s in all")
    report("convert, first frame", times, top)
    if foam:
        from sph2vdb.pipeline.foam import generate_foam

        cpu = time.process_time()
        steps = lambda: generate_foam(SAMPLE, out, frames="14:17", stream=io.StringIO())  # noqa: E731
        times = compile_times(steps)
        print(f"\nfirst foam steps: {time.process_time() - cpu:.1f} CPU s in all")
        report("foam, first steps", times, top)


def cli_run() -> None:
    with tempfile.TemporaryDirectory(prefix="bench_compile_") as tmp:
        env = dict(os.environ, NUMBA_CACHE_DIR=os.path.join(tmp, "cache"))
        argv = [sys.executable, "-m", "sph2vdb", "convert", SAMPLE, "-o", os.path.join(tmp, "o")]
        started = time.perf_counter()
        subprocess.run(argv + ["--frames", FRAMES], env=env, check=True, cwd=ROOT)
        wall = time.perf_counter() - started
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    print(f"sph2vdb convert, first frame on an empty cache: {wall:.1f} s wall, "
          f"{usage.ru_utime + usage.ru_stime:.1f} CPU s with its helper processes")  # fmt: skip


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--top", type=int, default=25, help="kernels listed")
    parser.add_argument("--foam", action="store_true", help="also the first foam steps")
    parser.add_argument("--cli", action="store_true", help="time `sph2vdb convert` instead")
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    print(f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}")
    if args.child:
        kernels_child(args.top, args.foam)
    elif args.cli:
        cli_run()
    else:
        with tempfile.TemporaryDirectory(prefix="bench_compile_cache_") as cache:
            child = [sys.executable, os.path.abspath(__file__), "--child", "--top", str(args.top)]
            env = dict(os.environ, NUMBA_CACHE_DIR=cache)
            subprocess.run(child + (["--foam"] if args.foam else []), env=env, check=True)
    print(f"load average after the run: {os.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
