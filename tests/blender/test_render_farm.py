"""``sph2vdb render --scheduler``: chunks on Dask workers give the files of a local render.

LocalClusters of two workers, three frames at 64x48 and one sample: each chunk is a
Blender child, which takes seconds to start.  The kill is a real SIGKILL of a worker's PID
while its Blender child renders.
"""

from __future__ import annotations

import os
import signal
import threading
import time

import numpy as np
import pytest
from helpers.blender_fixtures import make_sequence

from sph2vdb.blender import render as rn
from sph2vdb.pipeline.cluster import Cluster

pytestmark = pytest.mark.blender
distributed = pytest.importorskip("dask.distributed")

OPTIONS = {"frames": "1:4", "resolution": "64x48", "samples": 1, "denoise": False}


@pytest.fixture(scope="module")
def sphere_seq(tmp_path_factory):
    folder = tmp_path_factory.mktemp("sphere")
    return make_sequence(
        folder, frames=range(1, 5), radius=0.5, step=(0.5, 0.0, 0.0), start=(-1.0, 0.0, 0.6)
    )


@pytest.fixture(scope="module")
def local_frames(sphere_seq, tmp_path_factory):
    """The frames of a local render, the reference of the cluster's."""
    folder = tmp_path_factory.mktemp("local")
    rn.render(sphere_seq.folder, folder, progress=lambda line: None, **OPTIONS)
    assert len(images(folder)) == 3
    return folder


def images(folder):
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.suffix == ".png"}


def assert_same_images(folder, reference):
    """The same PNG frames, pixel for pixel (the files' bytes differ: Blender stamps each
    with its render time and date)."""
    from matplotlib.image import imread

    names = sorted(images(reference))
    assert sorted(images(folder)) == names
    for name in names:
        np.testing.assert_array_equal(imread(folder / name), imread(reference / name), name)


def test_farm_render_equals_local_and_a_rerun_renders_only_the_missing(
    sphere_seq, local_frames, tmp_path
):
    local, farm = local_frames, tmp_path / "farm"
    lines = []
    written = rn.render(
        sphere_seq.folder,
        farm,
        scheduler="local",
        jobs=2,
        chunk=1,
        video=True,
        progress=lines.append,
        **OPTIONS,
    )
    assert [p.name for p in written] == ["frame_0001.png", "frame_0002.png", "frame_0003.png"]
    assert_same_images(farm, local)
    assert sorted(p.name for p in farm.iterdir()) == [
        "animation.mp4",
        "frame_0001.png",
        "frame_0002.png",
        "frame_0003.png",
    ]
    assert lines[0].startswith("Dask scheduler tcp://") and "2 worker(s), dashboard: " in lines[0]
    assert sum(" rendered on tcp://" in line for line in lines) == 3  # one line a chunk

    kept = {name: (farm / name).stat().st_mtime_ns for name in ("frame_0001.png", "frame_0003.png")}
    (farm / "frame_0002.png").unlink()
    (farm / ".partial-left-by-a-killed-child").mkdir()
    lines.clear()
    rn.render(
        sphere_seq.folder, farm, scheduler="local", video=True, progress=lines.append, **OPTIONS
    )
    assert "2 frame(s) already rendered, 1 to render in 1 chunk(s)" in lines
    assert [line for line in lines if " rendered on " in line][0].startswith("[1/1] frames 2 ")
    assert {name: (farm / name).stat().st_mtime_ns for name in kept} == kept
    assert_same_images(farm, local)
    assert sorted(p.name for p in farm.iterdir()) == [
        "animation.mp4",
        "frame_0001.png",
        "frame_0002.png",
        "frame_0003.png",
    ]
    import bpy

    clip = bpy.data.movieclips.load(str(farm / "animation.mp4"))
    try:
        assert clip.frame_duration == 3 and tuple(clip.size) == (64, 48)
    finally:
        bpy.data.movieclips.remove(clip)


def children_of(pid):
    """PIDs of the live processes whose parent is ``pid`` (from /proc)."""
    found = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat", encoding="ascii", errors="replace") as stat:
                    fields = stat.read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid and fields[0] != "Z":
                found.append(int(entry))
    return found


def test_a_worker_killed_while_its_blender_renders_leaves_the_frames_of_a_local_render(
    sphere_seq, local_frames, tmp_path
):
    """Issue 12.2: the chunk of the killed worker is rendered again elsewhere, nothing partial."""
    farm = tmp_path / "farm"
    (tmp_path / "workers").mkdir()
    here = os.getcwd()
    os.chdir(tmp_path / "workers")
    try:
        cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1,
                                           dashboard_address=None)  # fmt: skip
    finally:
        os.chdir(here)
    killed = {}

    def kill_a_rendering_worker(client, pids):
        """SIGKILL the first worker seen with a Blender child, while the child runs."""
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not killed:
            for worker, keys in sorted(client.processing().items()):
                blender = children_of(pids[worker]) if keys else []
                if blender:
                    time.sleep(0.5)  # well inside the render: the child started, not done
                    killed["frames"] = sorted(p.name for p in farm.glob("frame_*.png"))
                    os.kill(pids[worker], signal.SIGKILL)
                    killed["worker"] = worker
                    return
            time.sleep(0.05)

    with cluster, distributed.Client(cluster) as client:
        pids = client.run(os.getpid)
        killer = threading.Thread(target=kill_a_rendering_worker, args=(client, pids))
        killer.start()
        lines = []
        try:
            written = rn.render(sphere_seq.folder, farm, scheduler=Cluster(client), chunk=1,
                                progress=lines.append, **OPTIONS)  # fmt: skip
        finally:
            killer.join()
    assert killed.get("worker"), "no worker was seen rendering"
    assert len(killed["frames"]) < 3  # it was killed before the last frame was written
    assert [p.name for p in written] == ["frame_0001.png", "frame_0002.png", "frame_0003.png"]
    assert sorted(p.name for p in farm.iterdir()) == [p.name for p in written]  # no .partial-
    assert_same_images(farm, local_frames)
    done = [line for line in lines if " rendered on tcp://" in line]
    assert len(done) == 3 and not any("failed" in line for line in lines)
