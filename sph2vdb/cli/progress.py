"""A one-line progress bar for frame loops: frames done, particles per second, time left."""

from __future__ import annotations

import sys
import time


class FrameProgress:
    """Prints ``[ 12/31] ######----  38%  1.2 M particles/s  ETA 0:14`` to a stream.

    On a terminal the line is redrawn in place; elsewhere (logs, CI, the
    Blender add-on reading a child's output) one line is printed per frame, so
    every line can be parsed on its own.
    """

    def __init__(self, total: int, stream=None, width: int = 20):
        self.total = max(total, 1)
        self.stream = stream or sys.stderr
        self.width = width
        self.started = time.perf_counter()
        self.particles = 0
        self.live = hasattr(self.stream, "isatty") and self.stream.isatty()

    def __call__(self, result, done: int, total: int) -> None:
        self.particles += getattr(result, "particles", 0)
        elapsed = time.perf_counter() - self.started
        fraction = done / self.total
        filled = int(round(self.width * fraction))
        bar = "#" * filled + "-" * (self.width - filled)
        rate = self.particles / elapsed if elapsed > 0 else 0.0
        left = elapsed / done * (self.total - done) if done else 0.0
        status = (
            "failed"
            if getattr(result, "error", None)
            else ("skipped" if getattr(result, "skipped", False) else "ok")
        )
        line = (
            f"[{done:>{len(str(self.total))}}/{self.total}] {bar} {fraction:4.0%}  "
            f"{rate / 1e6:.2f} M particles/s  ETA {int(left) // 60}:{int(left) % 60:02d}  "
            f"frame {result.number} {status}"
        )
        if self.live:
            end = "\n" if done >= self.total else ""
            self.stream.write("\r" + line + " " * 4 + end)
        else:
            self.stream.write(line + "\n")
        self.stream.flush()
