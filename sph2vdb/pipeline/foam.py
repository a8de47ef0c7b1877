"""Foam over a whole sequence: resume, the automatic-threshold pass, the frame loop, history.

:func:`generate_foam` is to foam what :func:`sph2vdb.convert` is to the grids: the command
line (``sph2vdb foam``), ``sph2vdb convert --foam``, the Blender add-on's background job and
the tests all call it with a :class:`~sph2vdb.foam.FoamSettings`.

A run resumes from the last saved generator state in ``OUTDIR/foam_state`` when the settings
are the same, so an interrupted sequence continues where it stopped and a rerun reproduces the
same particles.
"""

from __future__ import annotations

import collections
import hashlib
import os
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from .. import output_layout
from ..errors import InputError, OutputError
from ..foam.settings import FoamSettings
from ..output_layout import STATE_FOLDER, write_json
from .lock import writing_into
from .warmup import foam_kernels


@dataclass
class FoamSummary:
    """The outcome of :func:`generate_foam`.

    Attributes
    ----------
    frames : int
        Frames in the run.
    done : list of int
        Frame numbers stepped by this call (not those resumed from).
    failures : list of (int, str)
        Frames skipped with ``keep_going``, and why.
    resumed_after : int or None
        The frame whose saved state the run continued from.
    """

    frames: int
    done: list[int] = field(default_factory=list)
    failures: list[tuple[int, str]] = field(default_factory=list)
    resumed_after: int | None = None


def _evenly(items: list, count: int) -> list:
    if not count or count >= len(items):
        return items
    picks = np.unique(np.linspace(0, len(items) - 1, count).round().astype(int))
    return [items[i] for i in picks]


def _converter_voxel(outdir: str) -> float | None:
    """The voxel size the converter used in ``outdir`` (its manifest's), or None."""
    try:
        manifest = output_layout.read_manifest(outdir)
        return float(output_layout.manifest_setting(manifest, "voxel_size"))
    except (InputError, TypeError, ValueError):
        return None


def _history_path(outdir: str) -> str:
    return os.path.join(outdir, STATE_FOLDER, "history.json")


def _load_history(outdir: str, up_to: int | None) -> list[dict]:
    import json

    if up_to is None:
        return []
    try:
        with open(_history_path(outdir)) as f:
            rows = json.load(f)["frames"]
    except (OSError, ValueError, KeyError):
        return []
    return [r for r in rows if r.get("number") is not None and r["number"] <= up_to]


def _save_history(outdir: str, gen, rows: list[dict]) -> None:
    doc = {
        "settings": gen.settings.to_dict(),
        "case": None if gen.case is None else gen.case.to_dict(),
        "thresholds": None if gen.thresholds is None else gen.thresholds.to_dict(),
        "frames": rows,
    }
    write_json(_history_path(outdir), doc, indent=1)


def generate_foam(
    input,
    output,
    settings: FoamSettings | None = None,
    *,
    frames: str | None = None,
    keep_going: bool = False,
    restart: bool = False,
    fog: bool = True,
    plot: str | os.PathLike | None = None,
    stream=None,
    cluster=None,
) -> FoamSummary:
    """Generate diffuse particles for every frame of a particle sequence into ``output``.

    Parameters
    ----------
    input : str or os.PathLike
        Fluid particle files with velocities (anything :func:`sph2vdb.io.find_frames` takes).
    output : str or os.PathLike
        The output folder; the converter's folder to add fog grids to its frame files.
    settings : FoamSettings, optional
        Default: ``FoamSettings()`` (the ``breaking`` preset).
    frames : str, optional
        ``START:STOP[:STEP]`` on the source frame numbers.
    keep_going : bool
        Skip a frame that cannot be read or used (the next frame then covers both
        intervals) instead of raising.
    restart : bool
        Ignore saved generator states and start from the first frame.
    fog : bool
        Write the ``foam``/``spray``/``bubble`` fog grids.
    plot : path, optional
        Save a plot of particle counts and potentials over time.
    stream : file, optional
        Where the per-frame lines go (default ``sys.stdout``); notes go to ``sys.stderr``.
    cluster : sph2vdb.pipeline.cluster.Cluster, optional
        Write each frame's files (merged spheres, fog grids) on this Dask cluster while the
        next frame is stepped here: the generator itself is sequential, in time order.
        A frame's saved state follows its files, so a resumed run finds them whole.

    Returns
    -------
    FoamSummary

    Raises
    ------
    InputError, OutputError
        For bad input (unless ``keep_going``) or an unusable output folder.
    """
    from ..io.sequence import find_frames

    out = stream or sys.stdout
    err = sys.stderr
    settings = settings or FoamSettings()
    input, outdir = os.fspath(input), os.fspath(output)
    frame_files = find_frames(input, frames)
    try:
        os.makedirs(outdir, exist_ok=True)  # foam_state/ comes with its first file, once locked
    except OSError as exc:
        raise OutputError(outdir, f"cannot create the output folder ({exc.strerror})") from None

    # one writer at a time in the folder; on an empty cache helpers compile the later kernels
    with writing_into(outdir), foam_kernels():
        return _foam_sequence(
            input,
            outdir,
            frame_files,
            settings,
            keep_going,
            restart,
            fog,
            plot,
            out,
            err,
            cluster,
        )


def _foam_sequence(
    input, outdir, frame_files, settings, keep_going, restart, fog, plot, out, err, cluster
):
    """The body of :func:`generate_foam`, the output folder ready and locked."""
    from ..foam.runtime.generator import FoamGenerator
    from ..foam.runtime.output import OutputOptions, write_frame
    from ..foam.runtime.plot import history_row, plot_history
    from ..foam.runtime.state import resume_point, save_state, state_path
    from ..io import read_particles

    gen = FoamGenerator(settings)
    numbers = [f.number for f in frame_files]
    chosen = _evenly(frame_files, settings.calibration_frames)
    if settings.thresholds == "auto":
        # Automatic ranges depend on the frames of the first pass: resume only a run with the same.
        calibration = ",".join(str(f.number) for f in chosen)
        gen.run_key = hashlib.sha256(f"{gen.run_key}|{calibration}".encode()).hexdigest()[:16]
    summary = FoamSummary(len(frame_files))
    start, rows = 0, []
    resumed = None if restart else resume_point(outdir, numbers, gen.run_key)
    if resumed is not None:
        index, state = resumed
        gen.load_state_dict(state)
        start = index + 1
        rows = _load_history(outdir, numbers[index])
        summary.resumed_after = numbers[index]
        print(
            f"foam: resuming after frame {numbers[index]} ({len(gen.particles):,} particles)",
            file=out,
        )

    def skip(number, exc):
        if not keep_going:
            raise exc
        summary.failures.append((number, str(exc)))
        print(f"foam: skipping frame {number}: {exc}", file=err)

    def read(ff):
        try:
            return read_particles(ff.path)
        except InputError as exc:
            skip(ff.number, exc)
            return None

    if start + 1 < len(frame_files):  # frames to step after the first: they need a clock
        first = read(frame_files[start])
        if first is not None:
            gen.check_clock(first)  # before the first pass, not after it
    if settings.thresholds == "auto" and gen.thresholds is None and start < len(frame_files):
        began = time.perf_counter()

        def calibration_frames():
            for ff in chosen:
                frame = read(ff)
                if frame is None:
                    continue
                try:
                    gen.check_frame(frame)
                except InputError as exc:
                    # The stepping loop reports (or stops at) this frame; the first
                    # pass only leaves it out.
                    if not keep_going:
                        raise
                    print(f"foam: first pass leaves out frame {ff.number}: {exc}", file=err)
                    continue
                yield frame

        every = max(len(chosen) // 4, 1)

        def progress(done, _frame):
            if done % every == 0 or done == len(chosen):
                print(f"foam: first pass (automatic thresholds) {done}/{len(chosen)}", file=err)

        try:
            thresholds = gen.calibrate(calibration_frames(), progress)
        except ValueError:
            raise InputError(input, "no usable frame for the automatic thresholds") from None
        print(
            f"foam: thresholds from {len(chosen)} frames in "
            f"{time.perf_counter() - began:.1f} s: {thresholds}",
            file=out,
        )

    options = None
    width = len(str(len(frame_files)))
    writes = _FrameWrites(cluster)

    def finish(pending: _PendingFrame) -> None:
        """The frame's files are whole: save its state and history, and say so."""
        pending.write.result()  # a failed write raises here, before its state is saved
        save_state(state_path(outdir, pending.number), pending.state)
        rows.append(pending.row)
        _save_history(outdir, gen, rows)
        summary.done.append(pending.number)
        seconds = time.perf_counter() - pending.began
        print(f"{pending.line} [{pending.substeps} sub-steps, {seconds:.2f} s]", file=out)

    try:
        for done, ff in enumerate(frame_files[start:], start=start + 1):
            began = time.perf_counter()
            frame = read(ff)
            if frame is None:
                continue
            try:
                result = gen.step(frame, ff.number)
            except InputError as exc:
                skip(ff.number, exc)
                continue
            if options is None:
                options = _output_options(settings, gen.case.dp, outdir, fog, OutputOptions)
            writes.add(
                _PendingFrame(
                    number=ff.number,
                    write=writes.submit(write_frame, outdir, ff.number, result, options),
                    state=_copied(gen.state_dict()),  # the next step changes the generator
                    row=history_row(result),
                    line=f"[{done:>{width}}/{len(frame_files)}] {result.summary()}",
                    substeps=result.substeps,
                    began=began,
                ),
                finish,
            )
        writes.drain(finish)
    finally:
        writes.cancel()  # an error or Ctrl-C: no write left queued
    if start >= len(frame_files):
        print(
            f"foam: all {len(frame_files)} frames already done (use --restart to redo them)",
            file=out,
        )
    if plot and rows:
        plot_history(rows, plot, title=f"sph2vdb foam: {input}")
        print(f"foam: plot written to {plot}", file=out)
    if summary.failures:
        print(
            f"foam: {len(summary.failures)} frame(s) skipped: "
            + ", ".join(str(n) for n, _ in summary.failures),
            file=err,
        )
    return summary


@dataclass
class _PendingFrame:
    """A stepped frame whose files are being written; its state is saved once they are."""

    number: int
    write: object  # a future: ``result()`` returns when the files are whole
    state: dict
    row: dict
    line: str
    substeps: int
    began: float


class _Done:
    """The future of a write made here, at once."""

    def __init__(self, value):
        self.value = value

    def result(self):
        return self.value


class _FrameWrites:
    """Frame writes here (each done at once) or on a Dask cluster (as many in flight as it
    has workers), finished strictly in frame order so saved states never run ahead."""

    def __init__(self, cluster=None):
        self.cluster = cluster
        self.pending: collections.deque[_PendingFrame] = collections.deque()
        self.window = 0
        if cluster is not None:
            self.window = max(1, len(cluster.client.scheduler_info().get("workers", {})))

    def submit(self, function, outdir, *args):
        if self.cluster is None:
            return _Done(function(outdir, *args))
        return self.cluster.client.submit(function, os.path.abspath(outdir), *args, pure=False)

    def add(self, pending: _PendingFrame, finish) -> None:
        self.pending.append(pending)
        while len(self.pending) > self.window:
            finish(self.pending.popleft())

    def drain(self, finish) -> None:
        while self.pending:
            finish(self.pending.popleft())

    def cancel(self) -> None:
        if self.cluster is not None and self.pending:
            self.cluster.client.cancel([p.write for p in self.pending])


def _copied(state: dict) -> dict:
    """A generator state whose arrays no later step can change."""
    return {"meta": state["meta"], "arrays": {k: np.array(v) for k, v in state["arrays"].items()}}


def _output_options(settings: FoamSettings, dp: float, outdir: str, fog: bool, OutputOptions):
    """How to write each frame: sizes from the settings, else the converter's, else from dp."""
    radius = settings.radius or 0.2 * dp
    return OutputOptions(
        dp=dp,
        merge_distance=2 * radius if settings.merge_distance is None else settings.merge_distance,
        voxel_size=settings.voxel_size or _converter_voxel(outdir) or dp / 2,
        splat_h=settings.splat_h or dp,
        kernel=settings.kernel,
        fog=fog,
        name=output_layout.converter_name(outdir),
    )


def run_foam_job(path: str | os.PathLike) -> FoamSummary:
    """Run the foam job file the Blender add-on writes (see :func:`output_layout.read_job`)."""
    job = output_layout.read_job(path, task="foam")
    settings = FoamSettings.from_preset(job.get("preset"), **_job_settings(job.get("settings")))
    return generate_foam(
        job["input"],
        job["output"],
        settings,
        frames=job.get("frames"),
        keep_going=bool(job.get("keep_going")),
    )


def _job_settings(values) -> dict:
    """A job's settings as FoamSettings keywords (JSON lists back to tuples)."""
    return {k: tuple(v) if isinstance(v, list) else v for k, v in (values or {}).items()}
