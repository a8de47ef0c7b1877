"""The progress bar of frame loops (``tqdm``): frames done, particles per second, time left.

On a terminal tqdm redraws the bar in place; elsewhere (logs, CI, the Blender add-on reading
a child's output) one plain ASCII line is printed per frame, so every line can be parsed on
its own, e.g. ``[3/8]  38%|#######             | 1.23M particles/s  ETA 00:14  frame 16 ok``.
"""

from __future__ import annotations

import sys
import time

from tqdm import tqdm

_BAR = "[{n_fmt:>WIDTH}/{total_fmt}] {percentage:3.0f}%|{bar:20}| {desc}"


def rate_text(rate: float) -> str:
    """Particles per second with a unit prefix that fits: ``950``, ``12.3k``, ``1.23M``."""
    return f"{tqdm.format_sizeof(rate, divisor=1000)} particles/s"


class FrameProgress:
    """Called as ``progress(result, done, total)`` after every frame of a conversion.

    Parameters
    ----------
    total : int
        Frames in the run.
    stream : file, optional
        Where the bar goes (default ``sys.stderr``).
    """

    def __init__(self, total: int, stream=None):
        self.total = max(total, 1)
        self.stream = stream or sys.stderr
        self.live = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.bar_format = _BAR.replace("WIDTH", str(len(str(self.total))))
        self.particles = 0
        self.started = time.perf_counter()
        self._first = None  # (time, particles) when the first frame ended
        self._compiling = False  # the first frame compiles the kernels: no time left to tell
        self._bar = None
        if self.live:
            self._bar = tqdm(total=self.total, file=self.stream, bar_format=self.bar_format)

    def state(self, text: str) -> None:
        """Say what the run is doing until the next frame ends (e.g. compiling kernels).

        The one place a state between frames is shown: in the bar on a terminal, as a
        line of its own in a log.
        """
        self._compiling = self._compiling or text.startswith("compiling")
        if self._bar is not None:
            self._bar.set_description_str(text)
        else:
            self.stream.write(text + "\n")
            self.stream.flush()

    def note(self, text: str) -> None:
        """A line that stays (e.g. where the run goes: the Dask scheduler and dashboard)."""
        if self._bar is not None:
            self._bar.write(text, file=self.stream)
        else:
            self.stream.write(text + "\n")
            self.stream.flush()

    def __call__(self, result, done: int, total: int) -> None:
        self.particles += getattr(result, "particles", 0)
        now = time.perf_counter()
        elapsed = now - self.started
        # The first frame pays start-up and, on a first run, the kernels' compile: the rate
        # and the time left come from the frames after it as soon as there are any.
        if self._first is None:
            self._first = (now, self.particles)
        if done >= 2 and now > self._first[0]:
            span, count = now - self._first[0], done - 1
            rate = (self.particles - self._first[1]) / span
        else:
            span, count = elapsed, max(done, 1)
            rate = self.particles / elapsed if elapsed > 0 else 0.0
        left = span / count * (self.total - done)
        status = (
            "failed"
            if getattr(result, "error", None)
            else ("skipped" if getattr(result, "skipped", False) else "ok")
        )
        if self._compiling and done < 2:
            # a rate over the compile (70 particles/s for the sample) says nothing of the frames
            text = f"compiled and converted in {elapsed:.0f} s  ETA --:--"
        else:
            text = f"{rate_text(rate)}  ETA {tqdm.format_interval(left)}"
        text += f"  frame {result.number} {status}"
        if self._bar is not None:
            self._bar.set_description_str(text, refresh=False)
            self._bar.update(done - self._bar.n)
            if done >= self.total:
                self._bar.close()
            return
        line = tqdm.format_meter(
            done, self.total, elapsed, bar_format=self.bar_format, prefix=text, ascii=" #"
        )
        self.stream.write(line + "\n")
        self.stream.flush()


def print_summary(summary, stream=None) -> None:
    """Print a conversion's summary: frames written, skipped and failed, failures listed."""
    stream = stream or sys.stderr
    s = summary.settings
    particles = sum(f.particles for f in summary.written)
    # processes compile side by side (--jobs, workers): the longest compile held the run up
    compiling = max((f.compile_seconds for f in summary.frames), default=0.0)
    working = summary.seconds - compiling
    rate = rate_text(particles / working) if working > 0 else "no time"
    if compiling:
        rate += f" after {compiling:.0f} s compiling kernels, first run only"
    print(
        f"{len(summary.written)} frames written, {len(summary.skipped)} skipped, "
        f"{len(summary.failures)} failed in {summary.seconds:.1f} s ({rate}) -> {summary.output}",
        file=stream,
    )
    print(
        f"dp {s.dp:g} m ({s.dp_source}), voxel {s.voxel_size:g} m, h {s.smoothing_length:g} m, "
        f"surface {s.surface} (denoised {s.surface_denoise:g} voxels), kernel {s.kernel}",
        file=stream,
    )
    if summary.strays:
        print(summary.strays, file=stream)
    if summary.walls:
        print(summary.walls, file=stream)
    for failure in summary.failures:
        print(f"  failed: {failure.error}", file=stream)
    if summary.bodies:
        for line in bodies_lines(summary.bodies):
            print(line, file=stream)


def bodies_lines(result: dict) -> list[str]:
    """What :func:`sph2vdb.bodies.bodies_from_sequence` wrote and could not find, a line each."""
    lines = [
        f"{track.name}: {track.count} particles, {len(track.numbers)} frames, "
        f"worst RMS {max(track.rms):.2e} m -> {result['bodies']}"
        for track in result["tracks"]
    ]
    lines.extend(f"bodies: {note}" for note in result["notes"])
    if result["boundary"]:
        lines.append(f"static boundary ({result['boundary_source']}) -> {result['boundary']}")
    return lines
