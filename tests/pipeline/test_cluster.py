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


def start_two_workers(folder):
    """A LocalCluster of two single-threaded worker processes (each restarted by its nanny),
    started in ``folder``."""
    here = os.getcwd()
    os.chdir(folder)
    try:
        return distributed.LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=None)
    finally:
        os.chdir(here)


@pytest.fixture(scope="module")
def two_workers(elsewhere):
    """Two workers shared by the tests that kill none."""
    with start_two_workers(elsewhere) as cluster, distributed.Client(cluster) as client:
        yield client


@pytest.fixture()
def workers_to_kill(tmp_path):
    """Two workers of a test's own: the workers it kills cannot slow the other tests down."""
    folder = tmp_path / "workers"
    folder.mkdir()
    with start_two_workers(folder) as cluster, distributed.Client(cluster) as client:
        yield client


def test_relative_paths_reach_workers_that_run_elsewhere(
    tmp_path, monkeypatch, two_workers, elsewhere
):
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


def test_a_worker_killed_mid_run_leaves_the_files_of_a_serial_run(tmp_path, workers_to_kill):
    """Issue 12.2: SIGKILL of a busy worker; its frame is redone elsewhere, nothing partial."""
    source = write_sequence(tmp_path / "in", range(1, 7), n=(24, 20, 16))
    serial = sph2vdb.convert(source, tmp_path / "serial", dp=DP)
    client = workers_to_kill
    pids = client.run(os.getpid)
    killed = []

    def kill_a_busy_worker(result, done, total):
        if killed:
            return
        busy = {worker: keys for worker, keys in client.processing().items() if keys}
        worker = sorted(busy)[0]  # five frames are left for two workers: both are busy
        os.kill(pids[worker], signal.SIGKILL)
        killed.append(busy[worker])

    summary = sph2vdb.convert(
        source, tmp_path / "dask", dp=DP, scheduler=Cluster(client), progress=kill_a_busy_worker
    )
    assert killed and killed[0], "the worker was killed while it had a frame"
    assert [f.number for f in summary.written] == list(range(1, 7)) and not summary.failures
    assert file_bytes(tmp_path / "dask") == file_bytes(tmp_path / "serial")
    assert len(file_bytes(tmp_path / "serial")) == len(serial.written) == 6
    assert leftovers(tmp_path / "dask") == []


def test_a_bad_frame_on_the_cluster_is_reported_once_by_name(tmp_path, two_workers):
    source = write_sequence(tmp_path / "in", (1, 2, 3))
    (source / "frame_0002.npz").write_bytes(b"not a zip")
    summary = sph2vdb.convert(
        source, tmp_path / "out", dp=DP, scheduler=Cluster(two_workers), keep_going=True
    )
    assert [f.number for f in summary.written] == [1, 3]
    assert [f.number for f in summary.failures] == [2]
    assert "frame_0002.npz" in summary.failures[0].error
    with pytest.raises(InputError, match="frame_0002.npz"):
        sph2vdb.convert(source, tmp_path / "stop", dp=DP, scheduler=Cluster(two_workers))


def test_a_frame_that_kills_every_worker_is_given_up_by_name(
    tmp_path, workers_to_kill, monkeypatch
):
    """A frame whose conversion kills the process (a crash, the OOM killer) is not retried
    forever: after Dask's allowed failures it is one failure naming the file."""
    import dask

    source = write_sequence(tmp_path / "in", (2,))
    crashing = source / "frame_0002.npz"

    def convert_or_crash(task, *args, **kwargs):
        from sph2vdb.pipeline.convert import convert_frame

        if task.path.endswith("frame_0002.npz"):
            os.kill(os.getpid(), signal.SIGKILL)
        return convert_frame(task, *args, **kwargs)

    monkeypatch.setattr("sph2vdb.pipeline.convert.convert_frame", convert_or_crash)
    with dask.config.set({"distributed.scheduler.allowed-failures": 1}):
        workers_to_kill.run_on_scheduler(_set_allowed_failures, 1)
        summary = sph2vdb.convert(
            source, tmp_path / "out", dp=DP, scheduler=Cluster(workers_to_kill), keep_going=True
        )
    assert summary.written == []
    (failure,) = summary.failures
    assert failure.source == str(crashing)
    assert (
        failure.error == f"{crashing}: lost 2 Dask workers while working on it "
        "(out of memory or a crash), not tried again"
    )


def _set_allowed_failures(count, dask_scheduler=None):
    dask_scheduler.allowed_failures = count


def run_cli(*argv, **popen):
    env = {**os.environ, "PYTHONPATH": os.getcwd()}
    return subprocess.Popen(
        [sys.executable, "-m", "sph2vdb.cli", *argv], env=env, stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True, **popen,
    )  # fmt: skip


@pytest.mark.parametrize("how", [signal.SIGINT, signal.SIGKILL], ids=["ctrl-c", "kill-9"])
def test_a_client_stopped_mid_run_leaves_a_folder_a_rerun_completes(tmp_path, two_workers, how):
    source = write_sequence(tmp_path / "in", range(1, 9), n=(24, 20, 16))
    sph2vdb.convert(source, tmp_path / "serial", dp=DP)
    out = tmp_path / "out"
    address = two_workers.scheduler.address
    argv = ("convert", str(source), "-o", str(out), "--dp", str(DP), "--scheduler", address)
    client = run_cli(*argv)
    deadline = time.monotonic() + 120
    while not list(out.glob("fluid_*.vdb")) and time.monotonic() < deadline:
        time.sleep(0.05)
    client.send_signal(how)
    _, err = client.communicate(timeout=60)
    if how == signal.SIGINT:
        assert client.returncode == 130 and err.strip().endswith("sph2vdb: interrupted"), err
    assert 1 <= len(list(out.glob("fluid_*.vdb"))) < 8
    rerun = run_cli(*argv)
    _, err = rerun.communicate(timeout=300)
    assert rerun.returncode == 0, err
    assert f"Dask scheduler {address}, 2 worker(s), dashboard: " in err
    assert "frames written" in err and "skipped" in err
    assert file_bytes(out) == file_bytes(tmp_path / "serial")
    assert leftovers(out) == []


def test_foam_on_the_cluster_gives_the_local_files(shared_data, tmp_path, two_workers):
    """The foam generator steps here in time order; each frame's files are written on the
    workers, and the files equal a run without Dask, byte for byte.
    """
    import shutil

    from helpers.foam_scenes import DAMBREAK

    from sph2vdb.foam import FoamSettings
    from sph2vdb.pipeline.foam import generate_foam

    case = shared_data / "dualsphysics" / "dambreak_v54"
    shutil.copy(case / "CaseDambreak.xml", tmp_path)
    (tmp_path / "particles").mkdir()
    for k in range(4):
        shutil.copy(shared_data / DAMBREAK.format(k), tmp_path / "particles")
    for out, cluster in (("local", None), ("dask", Cluster(two_workers))):
        summary = generate_foam(
            tmp_path / "particles", tmp_path / out, FoamSettings(), cluster=cluster
        )
        assert summary.done == [0, 1, 2, 3]
    local = file_bytes(tmp_path / "local", ".ply")
    assert len(local) == 8 and file_bytes(tmp_path / "dask", ".ply") == local
    states = [file_bytes(tmp_path / out / "foam_state", ".npz") for out in ("local", "dask")]
    assert len(states[0]) == 4 and states[0] == states[1]
