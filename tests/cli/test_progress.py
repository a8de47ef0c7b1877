"""The frame progress bar: one parseable ASCII line a frame in a log, rates in fitting units."""

from __future__ import annotations

import io
import re
from types import SimpleNamespace

from sph2vdb.cli.progress import FrameProgress


def frame(number, particles, error=None, skipped=False):
    return SimpleNamespace(number=number, particles=particles, error=error, skipped=skipped)


def test_a_log_gets_one_plain_line_per_frame():
    out = io.StringIO()
    progress = FrameProgress(12, out)
    progress.state("compiling kernels (first run only)")
    progress(frame(14, 2_000_000), 1, 12)
    progress(frame(15, 0, skipped=True), 2, 12)
    progress(frame(16, 0, error="bad"), 3, 12)
    lines = out.getvalue().splitlines()
    assert lines[0] == "compiling kernels (first run only)"
    assert [line[:8] for line in lines[1:]] == ["[ 1/12] ", "[ 2/12] ", "[ 3/12] "]
    assert lines[1].endswith("frame 14 ok") and lines[2].endswith("frame 15 skipped")
    assert lines[3].endswith("frame 16 failed")
    assert all(line.isascii() and "\r" not in line for line in lines)
    # the add-on's parser reads the count; the rate carries its unit prefix (k, M, G)
    assert re.search(r"\[\s*3\s*/\s*12\s*\]", lines[3])
    # the compiling first frame tells no rate and no time left; the frames after it do
    assert re.search(r"\| compiled and converted in \d+ s  ETA --:--  frame 14", lines[1])
    assert re.search(r"particles/s  ETA \d\d:\d\d", lines[2])
    assert " 25%|#####" in lines[3]


def test_the_summary_rate_leaves_the_compile_out():
    """A first run's summary: the rate of the frames' own work, and the compile said apart."""
    from sph2vdb.cli.progress import print_summary

    settings = SimpleNamespace(dp=0.02, dp_source="case file", voxel_size=0.01,
                               smoothing_length=0.02, surface="zhu-bridson", surface_denoise=3.0,
                               kernel="wendland")  # fmt: skip
    frames = [
        SimpleNamespace(particles=9600, compile_seconds=20.0, file="a", skipped=False, error=None),
        SimpleNamespace(particles=9600, compile_seconds=0.0, file="b", skipped=False, error=None),
    ]
    summary = SimpleNamespace(settings=settings, frames=frames, written=frames, skipped=[],
                              failures=[], seconds=21.2, output="out", strays=None,
                              bodies=None, walls=None)  # fmt: skip
    out = io.StringIO()
    print_summary(summary, out)
    first = out.getvalue().splitlines()[0]
    # 19,200 particles in the 1.2 s left after the compile: 16k, not 906 particles/s
    assert "in 21.2 s (16.0k particles/s after 20 s compiling kernels, first run only)" in first
    frames[0].compile_seconds = 0.0
    out = io.StringIO()
    print_summary(summary, out)
    assert "(906 particles/s) -> out" in out.getvalue()
