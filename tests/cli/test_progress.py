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
