"""Throughput on a local Dask cluster: frames per minute with 1 and 2 workers, convert and render,
and the first frame of a fresh worker whose Numba cache is empty.

    python benchmarks/bench_cluster.py [--repeat 3] [--render-frames 4]

Convert: the bundled sample (8 frames of the DualSPHysics dam break, 9,600 fluid particles).
Render: the sample's first ``--render-frames`` converted frames at 320x180, 8 samples, one
chunk per worker.  Each figure is taken ``--repeat`` times; the table gives the median and
the range, with the machine's load average next to it (wall-clock figures on a shared
machine move with its load).  The first-frame row starts one worker with ``NUMBA_CACHE_DIR``
on an empty folder (a new node without the shared cache) and one with the warm cache.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

import dask  # noqa: E402
from dask.distributed import Client, LocalCluster  # noqa: E402

import sph2vdb  # noqa: E402
from sph2vdb.blender.render import render  # noqa: E402
from sph2vdb.pipeline.cluster import Cluster  # noqa: E402

SAMPLE = REPO / "samples" / "dambreak_box" / "data"


def load() -> str:
    return f"{os.getloadavg()[0]:.1f}"


def timed(function) -> float:
    started = time.perf_counter()
    function()
    return time.perf_counter() - started


def cluster_of(workers: int, env: dict | None = None):
    # Before the spawn: a spawned worker re-imports this script, and with it sph2vdb and Numba,
    # whose cache folder is read once, at import (Dask's `env` is applied only after that).
    spawn_env = {**dask.config.get("distributed.nanny.pre-spawn-environ"), **(env or {})}
    with dask.config.set({"distributed.nanny.pre-spawn-environ": spawn_env}):
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, dashboard_address=None)
    return cluster, Client(cluster)


def convert_rate(workers: int, scratch: Path, repeat: int) -> list[tuple[float, str]]:
    cluster, client = cluster_of(workers)
    runs = []
    try:
        # a first run outside the timing: every worker imports and loads its kernels
        sph2vdb.convert(SAMPLE, scratch / f"warm{workers}", scheduler=Cluster(client))
        for k in range(repeat):
            out = scratch / f"convert{workers}_{k}"
            seconds = timed(lambda out=out: sph2vdb.convert(SAMPLE, out, scheduler=Cluster(client)))
            runs.append((8 / seconds * 60, load()))
    finally:
        client.close()
        cluster.close()
    return runs


def render_rate(workers: int, vdb: Path, scratch: Path, frames: int, repeat: int):
    cluster, client = cluster_of(workers)
    runs = []
    options = {"frames": f"14:{14 + frames}", "resolution": "320x180", "samples": 8}
    try:
        for k in range(repeat):
            out = scratch / f"render{workers}_{k}"

            def go(out=out):
                render(vdb, out, scheduler=Cluster(client), chunk=max(1, frames // workers),
                       progress=lambda line: None, **options)  # fmt: skip

            runs.append((frames / timed(go) * 60, load()))
    finally:
        client.close()
        cluster.close()
    return runs


def first_frame(scratch: Path, cache: str | None) -> tuple[float, float, str]:
    """Seconds of a fresh worker's first and second frame, with the cache given."""
    env = {"NUMBA_CACHE_DIR": cache} if cache else {}
    cluster, client = cluster_of(1, env)
    try:
        times = []
        for k in (0, 1):
            out = scratch / f"first_{bool(cache)}_{k}_{time.time_ns()}"
            # the whole call: a frame's own seconds leave out the worker's compile (its warm-up)
            times.append(timed(lambda out=out, k=k: sph2vdb.convert(
                SAMPLE, out, frames=f"{14 + k}:{15 + k}", scheduler=Cluster(client))))  # fmt: skip
    finally:
        client.close()
        cluster.close()
    return times[0], times[1], load()


def spread(runs) -> str:
    values = [v for v, _ in runs]
    loads = ", ".join(sorted({lo for _, lo in runs}))
    return f"{statistics.median(values):6.1f}  ({min(values):.1f}-{max(values):.1f})  load {loads}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--render-frames", type=int, default=4)
    args = parser.parse_args()
    scratch = Path(tempfile.mkdtemp(prefix="sph2vdb-bench-cluster-"))
    try:
        print(f"cores {os.cpu_count()}, load at start {load()}")
        empty = tempfile.mkdtemp(prefix="numba-empty-", dir=scratch)
        cold = first_frame(scratch, empty)
        warm = first_frame(scratch, None)
        print(f"fresh worker, empty Numba cache: first frame {cold[0]:.1f} s, "
              f"second {cold[1]:.1f} s (load {cold[2]})")  # fmt: skip
        print(f"fresh worker, warm Numba cache:  first frame {warm[0]:.1f} s, "
              f"second {warm[1]:.1f} s (load {warm[2]})")  # fmt: skip
        vdb = scratch / "warm1"
        rows = []
        for workers in (1, 2):
            rows.append(("convert", workers, spread(convert_rate(workers, scratch, args.repeat))))
        for workers in (1, 2):
            runs = render_rate(workers, vdb, scratch, args.render_frames, args.repeat)
            rows.append(("render", workers, spread(runs)))
        print("\nstage    workers  frames/min  median (range)")
        for stage, workers, text in rows:
            print(f"{stage:8} {workers:7}  {text}")
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


if __name__ == "__main__":
    main()
