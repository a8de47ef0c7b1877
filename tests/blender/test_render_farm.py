"""``sph2vdb render --scheduler``: chunks on Dask workers give the files of a local render.

One LocalCluster of two workers, three frames at 64x48 and one sample: each chunk is a
Blender child, which takes seconds to start.
"""

from __future__ import annotations

import numpy as np
import pytest
from helpers.blender_fixtures import make_sequence

from sph2vdb.blender import render as rn

pytestmark = pytest.mark.blender
distributed = pytest.importorskip("dask.distributed")

OPTIONS = {"frames": "1:4", "resolution": "64x48", "samples": 1, "denoise": False}


@pytest.fixture(scope="module")
def sphere_seq(tmp_path_factory):
    folder = tmp_path_factory.mktemp("sphere")
    return make_sequence(folder, frames=range(1, 5), radius=0.5, step=(0.5, 0.0, 0.0),
                         start=(-1.0, 0.0, 0.6))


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


def test_farm_render_equals_local_and_a_rerun_renders_only_the_missing(sphere_seq, tmp_path):
    local, farm = tmp_path / "local", tmp_path / "farm"
    rn.render(sphere_seq.folder, local, progress=lambda line: None, **OPTIONS)
    lines = []
    written = rn.render(sphere_seq.folder, farm, scheduler="local", jobs=2, chunk=1,
                        video=True, progress=lines.append, **OPTIONS)
    assert [p.name for p in written] == ["frame_0001.png", "frame_0002.png", "frame_0003.png"]
    assert len(images(local)) == 3
    assert_same_images(farm, local)
    assert sorted(p.name for p in farm.iterdir()) == [
        "animation.mp4", "frame_0001.png", "frame_0002.png", "frame_0003.png"]
    assert lines[0].startswith("Dask scheduler tcp://") and "2 worker(s), dashboard: " in lines[0]
    assert sum(" rendered on tcp://" in line for line in lines) == 3  # one line a chunk

    kept = {name: (farm / name).stat().st_mtime_ns for name in ("frame_0001.png",
                                                                 "frame_0003.png")}
    (farm / "frame_0002.png").unlink()
    (farm / ".partial-left-by-a-killed-child").mkdir()
    lines.clear()
    rn.render(sphere_seq.folder, farm, scheduler="local", video=True, progress=lines.append,
              **OPTIONS)
    assert "2 frame(s) already rendered, 1 to render in 1 chunk(s)" in lines
    assert [line for line in lines if " rendered on " in line][0].startswith("[1/1] frames 2 ")
    assert {name: (farm / name).stat().st_mtime_ns for name in kept} == kept
    assert_same_images(farm, local)
    assert sorted(p.name for p in farm.iterdir()) == [
        "animation.mp4", "frame_0001.png", "frame_0002.png", "frame_0003.png"]
    import bpy

    clip = bpy.data.movieclips.load(str(farm / "animation.mp4"))
    try:
        assert clip.frame_duration == 3 and tuple(clip.size) == (64, 48)
    finally:
        bpy.data.movieclips.remove(clip)
