"""benchmarks/peer_visualsphysics.py: the peer's printed stages become the right phase times.

The output is laid out as VisualSPHysics prints it (stdout and stderr in one stream, the deletion
stage's line finished by a later one), in chunks stamped with known wall and CPU times.
"""

from __future__ import annotations

import sys

import pytest

from tests.conftest import REPO

sys.path.insert(0, str(REPO / "benchmarks"))
import peer_visualsphysics as peer  # noqa: E402


def frame_chunks(fluid: int, emitted: int, alive: int) -> list[str]:
    """One frame's output, a chunk per line the tool flushes."""
    return [
        "\n\n== [ Step 0 of 1 ] =====\nOpening: in/F_0000.vtk\n",
        "Number of buckets: 117670\n",
        "[read done]\n",
        f"Total fluid particles: {fluid}\n\n",
        "[Stage 1] trapped air potential, energy and colorfield...\n",
        "[Stage 2] gradient... \n",
        "[Stage 3] wave crests... \n",
        "[Stage 4] clamping function... \n",
        "[Stage 5] number of diffuse particles generated: ",
        f"{emitted}\n",
        "[Stage 6] calculate diffuse particle positions... \n",
        "[Stage 7] classify particles... \n",
        "[Stage 8] update particles... \n",
        "[Stage 9] delete particles... ",
        "Deleted: 0\n",
        f"[Stage 10] append new particles. Total diffuse particles: {alive}\n",
        "[Stage 11] save to file... \n",
        "\n=== Statistics:\nWave crests: [Min: 0 ] [Max: 4.3 ] \n",
    ]


def stamped(chunks: list[str], wall: list[float], cpu: list[float]):
    text, stamps = "", []
    for chunk, t, c in zip(chunks, wall, cpu, strict=True):
        stamps.append((len(text), t, c))
        text += chunk
    return text, stamps


def test_stages_become_phases_per_frame():
    chunks = frame_chunks(9600, 7, 0) + frame_chunks(9600, 3, 5) + [peer.END + "\n"]
    wall = [float(k * k) for k in range(len(chunks))]  # every span a different length
    cpu = [2.0 * t for t in wall]
    steps = peer._steps(*stamped(chunks, wall, cpu))
    assert len(steps) == 2
    one = len(chunks) // 2  # chunks in a frame
    for k, step in enumerate(steps):
        t = wall[k * one : (k + 1) * one + 1]  # this frame's chunk times and the next one's
        # chunk indices: 0 Opening, 1 buckets, 2 read done, 4 stage 1, 11 stage 7, 12 stage 8,
        # 13 stage 9, 15 stage 10, the next frame's first chunk the end
        assert step.wall["read"] == t[2] - t[1]
        assert step.wall["bin"] == (t[1] - t[0]) + (t[4] - t[2])
        assert step.wall["generation"] == t[11] - t[4]
        assert step.wall["classify_new"] == t[12] - t[11]
        assert step.wall["advection"] == t[15] - t[12]
        assert step.wall["total"] == t[-1] - t[0]
        assert step.cpu == {name: 2.0 * s for name, s in step.wall.items()}
    counts = [(s.fluid, s.emitted, s.alive_after_deletion) for s in steps]
    assert counts == [(9600, 7, 0), (9600, 3, 5)]


def test_a_missing_build_is_reported_with_the_script_to_run(tmp_path, monkeypatch):
    monkeypatch.setattr(peer, "CACHE", str(tmp_path))
    assert peer.find_build() is None
    line = peer.missing_line()
    assert "build_visualsphysics.sh" in line and str(tmp_path) in line and "\n" not in line
    (tmp_path / peer.MODULE).write_bytes(b"")
    (tmp_path / "BUILD_INFO").write_text("commit abc\npython /usr/bin/python3 3.11.2\n")
    info = (tmp_path / "BUILD_INFO").read_text()
    assert peer.find_build() == peer.Build(str(tmp_path), "/usr/bin/python3", info)


def test_a_frame_without_its_stage_lines_is_an_error():
    chunks = frame_chunks(10, 0, 0)
    del chunks[12]  # no "[Stage 8]"
    zeros = [0.0] * (len(chunks) + 1)
    text, stamps = stamped(chunks + [peer.END], zeros, zeros)
    with pytest.raises(ValueError):
        peer._steps(text, stamps)
