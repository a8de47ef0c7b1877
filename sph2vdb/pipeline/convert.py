"""The frame loop: read, splat and write every frame of a sequence, locally or on Dask.

Data flows one way: :func:`convert` decides the settings once (from the first
frame), then each frame goes through :func:`convert_frame` on its own — in this
process, in a pool of local processes, or on a Dask cluster — and the results
come back as small :class:`FrameResult` records for the manifest and summary.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
import time
import warnings
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field

import numpy as np

from .. import output_layout
from ..errors import InputError, OutputError, Sph2VdbError
from ..frame import ParticleFrame
from ..io import read_particles
from ..io.sequence import FrameFile, find_frames
from ..io.spacing import particle_volumes
from ..output_layout import MANIFEST, frame_time, write_json
from ..output_layout import frame_file as frame_file_name
from ..version import __version__
from . import warmup
from .cluster import Cluster, connect
from .lock import writing_into
from .orphans import die_with_parent
from .settings import ConvertSettings
from .strays import drop_strays
from .walls import tank_walls


@dataclass
class FrameResult:
    """What converting one frame produced (or why it failed)."""

    number: int
    source: str
    file: str | None = None
    time: float | None = None
    particles: int = 0
    seconds: float = 0.0
    compile_seconds: float = 0.0  # of ``seconds``: compiling the kernels (a first run)
    skipped: bool = False
    error: str | None = None
    error_path: str | None = None  # the file at fault: the input, or the output not written
    error_in_output: bool = False
    warnings: list[str] = field(default_factory=list)
    strays: int = 0  # particles dropped far from the rest (see strays.drop_strays)
    stray_rule: str | None = None

    def raise_error(self) -> None:
        """Raise the frame's error again, naming the file at fault (for a pool's results)."""
        if self.error:
            path = self.error_path or self.source
            problem = self.error.removeprefix(f"{path}: ")
            raise (OutputError if self.error_in_output else InputError)(path, problem)


@dataclass
class ConvertSummary:
    """The outcome of a whole conversion."""

    output: str
    settings: ConvertSettings
    frames: list[FrameResult]
    seconds: float
    bodies: dict | None = None  # what bodies_from_sequence wrote and noted; None when not run
    walls: str | None = None  # the walls the water was made to meet (see walls.tank_walls)

    @property
    def failures(self) -> list[FrameResult]:
        return [f for f in self.frames if f.error]

    @property
    def written(self) -> list[FrameResult]:
        return [f for f in self.frames if f.file and not f.skipped and not f.error]

    @property
    def skipped(self) -> list[FrameResult]:
        return [f for f in self.frames if f.skipped]

    @property
    def strays(self) -> str | None:
        """One line on the stray particles dropped, or None when there were none."""
        hit = [f for f in self.frames if f.strays]
        if not hit:
            return None
        count = sum(f.strays for f in hit)
        rules = " or ".join(sorted({f.stray_rule for f in hit}))
        return (
            f"{count:,} stray particle{'s' * (count != 1)} dropped in {len(hit)} "
            f"frame{'s' * (len(hit) != 1)} ({rules})"
        )


def grids_for_frame(
    frame: ParticleFrame, settings: ConvertSettings, scratch: str | None = None, tank=()
):
    """Splat one frame into its grids (the settings must be resolved).

    ``scratch`` is where a frame converted in blocks keeps its finished tiles until they
    are written (unnamed temporary files): the output folder, on the disk that gets the file.
    ``tank`` holds the walls the water meets (:func:`sph2vdb.pipeline.walls.tank_walls`).
    """
    frame.check_finite()
    notes = []
    velocity = frame.velocity
    if settings.velocity == "off":
        velocity = None
    elif velocity is None:
        if settings.velocity == "require":
            raise InputError(
                frame.source, "has no velocity array, but a velocity grid was asked for"
            )
        notes.append(f"{frame.source}: no velocity array, so no velocity grid")
    attributes = {}
    for name in settings.attributes:
        if name not in frame.arrays:
            known = ", ".join(sorted(frame.arrays)) or "none"
            raise InputError(frame.source, f"has no array {name!r} (arrays: {known})")
        values = np.asarray(frame.arrays[name])
        if values.ndim != 1:
            raise InputError(frame.source, f"array {name!r} is not a scalar per particle")
        attributes[name] = values.astype(np.float32)
    try:
        grids = _splat(frame, settings, velocity, attributes, scratch, tank)
    except ValueError as exc:  # over the memory bound, or a stray particle beyond the lattice
        raise InputError(frame.source, _explained(exc)) from None
    except OSError as exc:  # the blocks' temporary files (a full disk)
        where = scratch or tempfile.gettempdir()
        raise OutputError(
            where, f"cannot hold the frame's blocks ({exc.strerror or exc})"
        ) from None
    return list(grids.values()), notes


#: What to change when a frame is over its memory bound.
MEMORY_HINT = "use a larger --voxel-size, a smaller --half-width or --h, or raise --max-memory"


def _explained(exc: ValueError) -> str:
    from ..splat.budget import OverBudget

    return f"{exc}; {MEMORY_HINT}" if isinstance(exc, OverBudget) else str(exc)


def _splat_options(frame: ParticleFrame, settings: ConvertSettings, velocity, attributes, tank):
    """The arguments of :func:`sph2vdb.splat.splat_frame` for one frame."""
    from ..splat.budget import default_max_memory

    return {
        "voxel_size": settings.voxel_size,
        "h": settings.smoothing_length,
        "kernel": settings.kernel,
        "volumes": particle_volumes(frame, settings.dp),
        "velocity": velocity,
        "attributes": attributes,
        "surface": settings.surface,
        "half_width": settings.half_width,
        "smoothing": settings.smoothing,
        "denoise": settings.surface_denoise,
        "fill_bubbles": settings.fill_bubbles * settings.dp**3,
        "particle_radius": settings.particle_radius,
        "velocity_voxel_size": settings.velocity_voxel_size,
        "max_memory": settings.max_memory or default_max_memory(),
        "tank": tank,
    }


def _splat(frame: ParticleFrame, settings: ConvertSettings, velocity, attributes, scratch, tank):
    from ..splat import splat_frame

    options = _splat_options(frame, settings, velocity, attributes, tank)
    return splat_frame(frame.positions, scratch=scratch, **options)


def check_memory(frame: ParticleFrame, settings: ConvertSettings, tank=()) -> None:
    """Refuse a frame whose conversion cannot fit its memory bound, before anything is allocated.

    The estimate (:func:`sph2vdb.splat.plan_frame`) counts tiles on a coarse
    lattice, so a setting that would need terabytes is refused in milliseconds.

    Raises
    ------
    InputError
        Naming the frame, the estimate, the bound and the options to change.
    """
    from ..splat import plan_frame

    frame.check_finite()
    velocity = None if settings.velocity == "off" else frame.velocity
    attributes = {name: np.zeros(1, np.float32) for name in settings.attributes}
    try:
        plan_frame(frame.positions, **_splat_options(frame, settings, velocity, attributes, tank))
    except ValueError as exc:
        raise InputError(frame.source, _explained(exc)) from None


@contextlib.contextmanager
def reported_warnings():
    """Collect the warnings raised in the block into the list it yields, instead of showing them.

    A frame's warnings travel back to the command with its result (from a pool's process or
    a Dask worker too), where each different one is shown once.
    """
    said: list[str] = []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        yield said
    said.extend(str(w.message) for w in caught)


def convert_frame(
    frame_file: FrameFile,
    settings: ConvertSettings,
    output: str,
    *,
    overwrite: bool = False,
    tank=(),
) -> FrameResult:
    """Convert one particle file into ``OUTPUT/NAME_NNNN.vdb``.

    ``tank``: the sequence's walls (:func:`sph2vdb.pipeline.walls.tank_walls`).

    Never raises for bad input: the error goes into the result, so a pool or a
    Dask worker can carry on with other frames.
    """
    from ..vdb import write_vdb
    from ..vdb.vdbfile import is_whole

    started = time.perf_counter()
    target = os.path.join(output, frame_file_name(frame_file.number, settings.name))
    result = FrameResult(frame_file.number, frame_file.path, file=target)
    if not overwrite and is_whole(target):  # a zero-byte or broken file is redone
        result.skipped = True
        return result
    try:
        with reported_warnings() as said:  # a worker's warnings go back with its result
            frame = read_particles(frame_file.path, particles=settings.particles)
        result.warnings += said
        frame, result.strays, result.stray_rule = drop_strays(frame)
        # the first frame of a process: compile on two cores
        compiling = time.perf_counter()
        if warmup.prepare(settings, grids_for_frame, frame):
            result.compile_seconds = time.perf_counter() - compiling
        result.particles = len(frame)
        result.time = frame_time(frame.time, frame_file.number, frame.meta.get("time_out"))
        grids, notes = grids_for_frame(frame, settings, output, tank)
        result.warnings += notes
        del frame  # the particles are done with: free them before the grids are copied
        metadata = {
            "frame": frame_file.number,
            "time": result.time,
            "source": os.path.basename(frame_file.path),
            "dp": settings.dp,
            "h": settings.smoothing_length,
            "units": "m",
        }
        write_vdb(
            target, grids, metadata, half=settings.half, release=True, compress=settings.compress
        )
    except Sph2VdbError as exc:
        result.error = str(exc)
        result.error_path = getattr(exc, "path", None)
        result.error_in_output = isinstance(exc, OutputError)
        result.file = None
    result.seconds = time.perf_counter() - started
    return result


# --- manifest ----------------------------------------------------------------------------------


def _settings_key(settings: ConvertSettings) -> dict:
    data = settings.to_dict()
    data.pop("dp_source", None)
    data.pop("compress", None)  # only how the file is stored: the grids are the same
    data.pop("max_memory", None)  # only how the frame is computed: the grids are the same
    return data


def read_manifest(output: str) -> dict | None:
    """The manifest of an output folder, or None when there is none."""
    return output_layout.read_manifest(output)


def write_manifest(output: str, settings: ConvertSettings, results: list[FrameResult]) -> None:
    """Write ``manifest.json`` atomically, keeping frames recorded by earlier runs."""
    previous = read_manifest(output) or {}
    frames = {f["number"]: f for f in previous.get("frames", [])}
    for r in results:
        if r.error:
            continue
        entry = frames.get(r.number, {})
        entry.update({"number": r.number, "source": r.source, "file": os.path.basename(r.file)})
        if r.time is not None or "time" not in entry:
            entry["time"] = r.time
        frames[r.number] = entry
    manifest = {
        "sph2vdb": __version__,
        "settings": settings.to_dict(),
        "frames": [frames[n] for n in sorted(frames)],
    }
    write_json(os.path.join(output, MANIFEST), manifest)


def prepare_output(output: str, settings: ConvertSettings, overwrite: bool) -> None:
    """Create the output folder; check it is writable and earlier output used these settings."""
    try:
        os.makedirs(output, exist_ok=True)
        with tempfile.TemporaryFile(dir=output):
            pass
    except OSError as exc:
        raise OutputError(output, f"cannot be written ({exc.strerror or exc})") from exc
    previous = read_manifest(output)
    if previous and not overwrite:
        try:
            # frames written before the level set was denoised (its pockets filled, the water
            # made to meet the walls) have no such setting
            earlier = {"surface_denoise": 0.0, "fill_bubbles": 0.0, "walls": "off",
                       **previous["settings"]}  # fmt: skip
            before = _settings_key(ConvertSettings.from_dict(earlier))
        except (KeyError, TypeError, ValueError):
            before = None
        now = _settings_key(settings)
        if before != now:
            changed = sorted(k for k in now if before is None or before.get(k) != now[k])
            raise OutputError(
                output,
                "holds frames converted with other settings ("
                + ", ".join(changed)
                + "); use --overwrite to replace them or choose another folder",
            )


# --- running frames ----------------------------------------------------------------------------


def _run_local(tasks, settings, output, overwrite, jobs, on_result, tank):
    if jobs <= 1:
        for task in tasks:
            on_result(convert_frame(task, settings, output, overwrite=overwrite, tank=tank))
        return
    import multiprocessing

    # Share the cores between processes: each gets its own Numba thread pool.
    threads = str(max(1, (os.cpu_count() or 1) // jobs))
    saved = os.environ.get("NUMBA_NUM_THREADS")
    os.environ["NUMBA_NUM_THREADS"] = threads
    try:
        context = multiprocessing.get_context("spawn")  # fork after OpenMP start-up can hang
        with ProcessPoolExecutor(
            max_workers=jobs,
            mp_context=context,
            initializer=die_with_parent,
            initargs=(os.getpid(),),
        ) as pool:
            futures = [
                pool.submit(convert_frame, task, settings, output, overwrite=overwrite, tank=tank)
                for task in tasks
            ]
            for future in as_completed(futures):
                on_result(future.result())
    finally:
        if saved is None:
            os.environ.pop("NUMBA_NUM_THREADS", None)
        else:
            os.environ["NUMBA_NUM_THREADS"] = saved


def _run_dask(tasks, settings, output, overwrite, cluster, on_result, tank):
    """Convert the frames on the cluster, with absolute paths; results carry the paths as given."""
    given = {task.number: task for task in tasks}
    absolute = [FrameFile(t.number, os.path.abspath(t.path)) for t in tasks]

    def as_given(result: FrameResult) -> None:
        result.source = given[result.number].path
        if result.file:
            result.file = os.path.join(output, os.path.basename(result.file))
        on_result(result)

    def lost(task: FrameFile, message: str) -> None:
        source = given[task.number].path
        on_result(FrameResult(task.number, source, error=f"{source}: {message}"))

    cluster.run_tasks(
        convert_frame, absolute, as_given, lost, settings, os.path.abspath(output),
        overwrite=overwrite, tank=tank,
    )  # fmt: skip


def convert(
    input,
    output,
    *,
    frames: str | None = None,
    settings: ConvertSettings | None = None,
    jobs: int = 1,
    scheduler: str | Cluster | None = None,
    overwrite: bool = False,
    keep_going: bool = False,
    progress: Callable[[FrameResult, int, int], None] | None = None,
    bodies: bool = True,
    **options,
) -> ConvertSummary:
    """Convert a particle sequence into one ``.vdb`` file per frame.

    Parameters
    ----------
    input : str or os.PathLike
        A particle file, a folder, a glob (``data/PartFluid_*.vtk``), a printf
        pattern (``PartFluid_%04d.vtk``) or a ``{}`` pattern.
    output : str or os.PathLike
        Output folder; created when missing.
    frames : str, optional
        ``START:STOP[:STEP]`` on the source's frame numbers (STOP excluded).
    settings : ConvertSettings, optional
        Grid settings; ``None`` fields are derived from the first frame.
    jobs : int
        Frames converted at once (local processes, or Dask workers with
        ``scheduler="local"``).
    scheduler : str or Cluster, optional
        ``"local"`` for a local Dask cluster, or a Dask scheduler address
        (``tcp://host:8786``) whose workers see the same paths (checked before the first
        frame is sent), or a :class:`~sph2vdb.pipeline.cluster.Cluster` already connected
        (left open).
    overwrite : bool
        Replace frames already written (and earlier settings).
    keep_going : bool
        Convert the other frames when one fails; failures are listed in the
        summary.  Without it the first failure raises.
    progress : callable, optional
        Called as ``progress(result, done, total)`` after every frame; its ``state(text)``
        and ``note(text)`` methods, when it has them, get what the run is doing and where
        it runs (the Dask scheduler and dashboard).
    bodies : bool
        For DualSPHysics output, also fit the floating and moving bodies' rigid
        motion into ``bodies.json`` and write the static boundary as
        ``boundary.obj`` (see :mod:`sph2vdb.bodies`): from ``.bi4`` files, or
        from the ``PartFloating``/``PartMoving``/``PartBound`` files and GenCase
        outlines beside a ``PartFluid`` sequence.  What was written, and a line
        for each body the case declares but no file holds, are in
        ``ConvertSummary.bodies``.
    **options
        ConvertSettings fields, as a shortcut for ``settings``.

    Returns
    -------
    ConvertSummary

    Raises
    ------
    InputError, OutputError
        For bad input (unless ``keep_going``) or an unusable output folder.

    Examples
    --------
    >>> import sph2vdb
    >>> summary = sph2vdb.convert("samples/dambreak_box", "out")  # doctest: +SKIP
    >>> [f.file for f in summary.written][:1]  # doctest: +SKIP
    ['out/fluid_0000.vdb']
    """
    started = time.perf_counter()
    input, output = os.fspath(input), os.fspath(output)
    settings = settings or ConvertSettings()
    if options:
        settings = ConvertSettings.from_dict({**settings.to_dict(), **options})
    try:
        settings.validate()
    except ValueError as exc:
        raise Sph2VdbError(str(exc)) from None
    if not isinstance(jobs, int) or jobs < 1:
        raise Sph2VdbError(f"jobs must be 1 or more, not {jobs!r}")
    if settings.compress:
        from ..vdb import load_openvdb

        try:
            load_openvdb()  # once, here: not once per frame, naming each input file
        except Sph2VdbError as exc:
            raise Sph2VdbError(f"--compress: {exc}") from None
    tasks = find_frames(input, frames)
    shown: set[str] = set()

    def say(notes) -> None:
        for note in notes:
            if note not in shown:
                shown.add(note)
                warnings.warn(note, stacklevel=3)

    with reported_warnings() as said:
        settings, first = _resolve_from_first_readable(tasks, settings, keep_going)
    say(said)
    tank, walls_note = tank_walls(first, settings.walls)  # once: every frame meets the same walls
    check_memory(
        first, settings, tank
    )  # a memory bomb is refused before the output folder is touched
    # reach the scheduler before anything is written: an unreachable one leaves no output
    cluster = connect(scheduler, jobs) if isinstance(scheduler, str) else scheduler

    def close_cluster() -> None:
        if cluster and cluster is not scheduler:
            cluster.close()

    held = contextlib.ExitStack()  # the output folder's lock, until the bodies are written
    held.callback(close_cluster)
    try:
        if cluster:
            cluster.check_paths(readable=[os.path.abspath(t.path) for t in tasks])
            if hasattr(progress, "note"):
                cluster.announce(progress.note)
        prepare_output(output, settings, overwrite)
        held.enter_context(writing_into(output))
        if cluster:
            cluster.check_paths(writable=[os.path.abspath(output)])
        _remove_stale_temporaries(output, settings.name)
        write_manifest(output, settings, [])
    except BaseException:
        held.close()
        raise
    with held:
        if hasattr(progress, "state") and not warmup.kernels_ready(settings):
            progress.state("compiling kernels, first run only ...")

        results: list[FrameResult] = []
        # a frame found whole that was not there when the run began was written by this run: by
        # a worker lost before it said so, whose frame was then redone and found done
        from ..vdb.vdbfile import is_whole

        whole_before = {
            t.number
            for t in tasks
            if not overwrite
            and is_whole(os.path.join(output, frame_file_name(t.number, settings.name)))
        }

        def collect(result: FrameResult) -> None:
            if result.skipped and result.number not in whole_before:
                result.skipped = False
            results.append(result)
            say(result.warnings)
            if progress:
                progress(result, len(results), len(tasks))
            if not keep_going:
                result.raise_error()

        try:
            if cluster:
                _run_dask(tasks, settings, output, overwrite, cluster, collect, tank)
            else:
                _run_local(tasks, settings, output, overwrite, jobs, collect, tank)
        finally:
            write_manifest(output, settings, results)
            if cluster:
                # a worker killed mid-frame left its temporary; its frame was redone elsewhere
                cluster.remove_stale_temporaries(output, _our_targets(settings.name))
        body_result = None
        if bodies and _from_dualsphysics(first):
            body_result = _bodies(input, output, frames, keep_going)
    results.sort(key=lambda r: r.number)
    seconds = time.perf_counter() - started
    return ConvertSummary(output, settings, results, seconds, bodies=body_result, walls=walls_note)


def _bodies(input, output, frames, keep_going) -> dict | None:
    """Fit the sequence's floating/moving bodies and write the static boundary, when it has them."""
    from ..bodies import bodies_from_sequence

    try:
        return bodies_from_sequence(input, output, frames=frames, particles="boundary")
    except Sph2VdbError as exc:
        if not keep_going:
            raise
        warnings.warn(f"floating bodies not fitted: {exc}", stacklevel=3)
        return None


def _remove_stale_temporaries(output: str, name: str) -> None:
    """Remove what a killed run left half-written: its frames' and manifest's temporaries."""
    output_layout.remove_stale_temporaries(output, _our_targets(name))


def _our_targets(name: str) -> Callable[[str], bool]:
    """Which temporaries' targets are a conversion's own: its frames and its manifest."""

    def ours(target: str) -> bool:
        return target == MANIFEST or output_layout.number_of(target, name) is not None

    return ours


def _from_dualsphysics(frame: ParticleFrame) -> bool:
    """True for DualSPHysics output (particle kinds, or a case): it may have bodies and a tank."""
    return "Type" in frame.arrays or "Mk" in frame.arrays or bool(frame.meta.get("case_xml"))


def _resolve_from_first_readable(tasks, settings, keep_going):
    """Settings with the sequence's defaults from its first frame, and that frame.

    With ``keep_going`` the first readable frame decides.
    """
    last_error = None
    for task in tasks:
        try:
            first = read_particles(task.path, particles=settings.particles)
            if len(first) == 0 and settings.dp is None:
                raise InputError(task.path, "has no particles to derive the spacing from")
            return settings.resolved(first), first
        except InputError as exc:
            if not keep_going:
                raise
            last_error = exc
    raise last_error or InputError("", "no frames")
