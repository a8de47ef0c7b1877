"""Conversion on a Dask cluster: paths the workers see, workers killed mid-run, bad frames.

Real LocalClusters of worker processes; kills are real SIGKILLs of a worker's PID.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

import sph2vdb
from sph2vdb.errors import InputError, Sph2VdbError
from sph2vdb.pipeline.cluster import Cluster

distributed = pytest.importorskip("dask.distributed")

DP = 0.02


def block(n, origin):
    axes = [origin[a] + DP * np.arange(n[a]) for a in range(3)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3).astype(np.float32)


def write_sequence(folder, numbers, n=(8, 6, 5)):
    folder.mkdir(parents=True, exist_ok=True)
    for number in numbers:
        pos = block(n, (0.1 + 0.01 * number, 0.2, 0.3))
        np.savez(folder / f"frame_{number:04d}.npz", positions=pos, velocity=np.ones_like(pos))
    return folder


def file_bytes(folder, suffix=".vdb"):
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.name.endswith(suffix)}


def leftovers(folder):
    return sorted(p.name for p in folder.iterdir() if p.name.endswith(".tmp"))


@pytest.fixture(scope="module")
def elsewhere(tmp_path_factory):
    """The working folder of the cluster's workers: not the tests' own."""
    return tmp_path_factory.mktemp("elsewhere")


@pytest.fixture(scope="module")
def two_workers(elsewhere):
    """A LocalCluster of two single-threaded worker processes (each restarted by its nanny)."""
    here = os.getcwd()
    os.chdir(elsewhere)  # the workers start in this folder
    try:
        cluster = distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, dashboard_address=None
        )
    finally:
        os.chdir(here)
    with cluster, distributed.Client(cluster) as client:
        yield client


def test_relative_paths_reach_workers_that_run_elsewhere(tmp_path, monkeypatch, two_workers,
                                                         elsewhere):
    """Issue 11.1: a relative input and -o mean this process's folder, not the workers'."""
    write_sequence(tmp_path / "in", (1, 2))
    assert set(two_workers.run(os.getcwd).values()) == {str(elsewhere)}
    monkeypatch.chdir(tmp_path)
    summary = sph2vdb.convert("in", "out", dp=DP, scheduler=Cluster(two_workers))
    assert sorted(f.file for f in summary.written) == ["out/fluid_0001.vdb", "out/fluid_0002.vdb"]
    assert sorted(f.source for f in summary.written) == ["in/frame_0001.npz", "in/frame_0002.npz"]
    assert sorted(os.listdir("out")) == ["fluid_0001.vdb", "fluid_0002.vdb", "manifest.json"]
    assert os.listdir(elsewhere) == []


def test_each_worker_is_asked_whether_it_sees_the_inputs_and_can_write_the_output(
    tmp_path, two_workers
):
    cluster = Cluster(two_workers)
    seen, missing = tmp_path / "in.npz", tmp_path / "not_on_this_node.npz"
    seen.write_bytes(b"x")
    cluster.check_paths(readable=[str(seen)], writable=[str(tmp_path)])
    with pytest.raises(Sph2VdbError, match=r"^--scheduler: worker tcp://\S+ cannot see .*not_on_"):
        cluster.check_paths(readable=[str(seen), str(missing)])
    with pytest.raises(Sph2VdbError, match=r"cannot write to .*in\.npz.*shared storage\)?$"):
        cluster.check_paths(writable=[str(seen)])  # a file, not a folder: nothing can go in it
