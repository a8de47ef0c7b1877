"""Compile the kernels a conversion needs before its first frame, on two cores at once.

Numba compiles a kernel on its first call and one kernel at a time (its
compiler holds a process-wide lock), so on an empty cache the first frame
waited for every kernel in turn on one core.  :func:`prepare` splits that work
between this process and two helper processes: they compile the gather (the
largest kernel) and the level set's denoising filter on made-up data of the
same types, while this process splats a few hundred particles of the real
first frame.  It compiles the binning, then, while it would wait for the
gather's helper, the level set's solver on made-up tiles; then it loads the
gather and the filter from what the helpers cached.  Three processes, not one
a part: on two cores a fourth only shared them further.  The last helper also
compiles the cut at the walls and the VDB writer's kernel.  The helpers are
forked where that is safe, so they start compiling with this process's imports
done.  Every process saves to Numba's on-disk cache, which every later
process, pool worker or Dask worker that sees the same cache folder loads
instead of compiling.

The foam's first steps get two helpers (:func:`foam_kernels`): they compile the
kernels that emit and move the diffuse particles while this process compiles
the potentials.

A marker file in that cache folder records that a set of kernels is there;
:func:`kernels_ready` only looks for it, so it costs microseconds and tells a
progress display whether the first frame will compile.  A lock file in the
same folder makes the processes of one machine (``--jobs``, Dask workers)
compile once between them: the others wait and then load.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import subprocess
import sys

import numpy as np

from .settings import ConvertSettings

_SAMPLE = 512  # particles of the first frame splatted to compile the splatter's kernels
_MODULES = (
    "splat/binning",
    "splat/calibration",
    "splat/gather",
    "splat/levelset",
    "splat/bandfilter",
    "splat/walls",
    "splat/__init__",
    "splat/kernels",
    "io/spacing",
)
# the foam's kernels its warm-up compiles (sph2vdb.foam.runtime.warmup), and their modules
_FOAM_MODULES = (
    "foam/search/fluidgrid",
    "foam/physics/advection",
    "foam/physics/emission",
    "foam/physics/merge",
    "foam/runtime/particles",
    "foam/runtime/warmup",
)
_done: set[str] = set()  # kernel sets this process has made ready


def _variant(settings: ConvertSettings) -> dict:
    """The settings that choose compiled code (everything else is a run-time value)."""
    return {
        "kernel": settings.kernel,
        "surface": settings.surface,
        "smoothing": bool(settings.smoothing),
        "denoise": bool(settings.surface_denoise),
        "velocity_voxel": settings.velocity_voxel_size,
        "voxel": settings.voxel_size,
        "attributes": bool(settings.attributes),  # the gather's variant with attribute sums
        "walls": settings.walls != "off",
    }


def _cache_folder() -> str:
    """The folder where Numba caches the splatter's kernels (it follows NUMBA_CACHE_DIR)."""
    from ..splat import levelset

    return levelset._sweep._cache._cache_path


def _key(settings: ConvertSettings | None) -> str:
    """Names the kernels of these settings (None: the foam's, see :func:`foam_kernels`) as
    compiled from these sources by this Numba."""
    import numba

    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))  # the package
    stamps = []
    for name in _MODULES if settings is not None else _FOAM_MODULES:
        st = os.stat(os.path.join(here, name + ".py"))
        stamps.append((name, st.st_mtime_ns, st.st_size))
    variant = _variant(settings) if settings is not None else "foam"
    text = json.dumps([numba.__version__, sys.version, stamps, variant], default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:20]


def _marker(settings: ConvertSettings | None) -> str:
    return os.path.join(_cache_folder(), f"sph2vdb-ready-{_key(settings)}")


def kernels_ready(settings: ConvertSettings | None) -> bool:
    """Whether a conversion with these (resolved) settings finds its kernels compiled.

    None asks for the foam's (:func:`foam_kernels`).

    True when this process has prepared them or the cache folder holds the
    marker :func:`prepare` leaves; False means the first frame compiles
    (tens of seconds) unless the kernels were cached by another route.
    """
    try:
        key = _key(settings)
        return key in _done or os.path.exists(_marker(settings))
    except OSError:
        return False


@contextlib.contextmanager
def foam_kernels():
    """While the block runs the foam's first steps, two helper processes compile its later kernels.

    On an empty cache the generator compiled every kernel in turn on one core.
    The helpers compile the emission and the motion (fluid grid, advection, merge;
    :data:`sph2vdb.foam.runtime.warmup.PARTS`) while this process compiles the
    potentials of the thresholds' pass; emitting and moving particles wait for
    their helper (``generator.before_emission``, ``generator.before_motion``) so
    that their kernels are loaded, not compiled twice.  Nothing happens when the
    marker says they are cached.
    """
    from ..foam.runtime import generator

    if kernels_ready(None):
        yield
        return
    helpers = {part: _start_helper(None, part) for part in ("foam-emission", "foam-motion")}

    def waiting_for(part):
        return helpers[part].wait if helpers[part] is not None else lambda: None

    try:
        with generator.before_emission.held(waiting_for("foam-emission")):
            with generator.before_motion.held(waiting_for("foam-motion")):
                yield
    finally:  # even when the run failed: no process is left behind
        compiled = all([h is not None and h.wait() == 0 for h in helpers.values()])
    try:
        if compiled:
            with open(_marker(None), "w") as handle:
                handle.write("foam kernels\n")
            _done.add(_key(None))
    except OSError:
        pass


@contextlib.contextmanager
def _machine_lock(folder: str):
    """An exclusive lock on the cache folder, shared by every process of this machine."""
    try:
        import fcntl
    except ImportError:  # not POSIX: no lock, at worst two processes compile the same kernels
        yield
        return
    os.makedirs(folder, exist_ok=True)
    with open(os.path.join(folder, "sph2vdb-compile.lock"), "a") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def prepare(settings: ConvertSettings, splat, frame=None) -> bool:
    """Compile (or load) the kernels of a conversion with these resolved settings.

    ``splat(frame, settings)`` makes a frame's grids (the converter's own, so that
    exactly its kernels compile); ``frame`` is the first frame (a few of its
    particles are splatted), without it a made-up block of particles is used.
    Returns True when kernels were compiled here, False when they were ready.
    Never raises for a failed compile: the conversion then compiles what it
    needs as it goes.
    """
    if kernels_ready(settings):
        _done.add(_key(settings))
        return False
    try:
        folder = _cache_folder()
        with _machine_lock(folder):
            if os.path.exists(_marker(settings)):
                _done.add(_key(settings))
                return False
            helpers = {part: _start_helper(settings, part) for part in _parts(settings)}
            try:
                with _steps_after(helpers, lambda: _compile_part("levelset", settings)):
                    _compile_splat(settings, splat, frame)
            finally:
                ok = all([h is not None and h.wait() == 0 for h in helpers.values()])
            if ok:
                with open(_marker(settings), "w") as handle:
                    handle.write(json.dumps(_variant(settings), default=str) + "\n")
    except OSError:
        return True
    _done.add(_key(settings))
    return True


def _parts(settings: ConvertSettings) -> list[str]:
    """What the helper processes compile: the gather, and the level set's denoising filter.

    The level set's solver is compiled by the converter itself (see :func:`_steps_after`).
    The last of them also compiles what comes after the band (:func:`_compile_last_steps`).
    """
    return ["gather"] + (["bandfilter"] if settings.surface_denoise else [])


@contextlib.contextmanager
def _steps_after(helpers: dict, meanwhile=lambda: None):
    """While splatting the sample, its gather and level set wait for their helpers.

    Numba looks in its on-disk cache when a kernel is first called: a step started
    before its helper has saved the kernels would compile them a second time, on the
    core the helpers need.  The waits go in front of the gather
    (``gather.before_gather``) and the level set's band (``levelset.before_band``):
    the binning, before both, compiles here meanwhile.  The gather's wait first runs
    ``meanwhile()`` once (the level set's solver on made-up tiles), so that this
    process compiles instead of idling; that call's own band waits for nothing.
    """
    from ..splat.gather import before_gather
    from ..splat.levelset import before_band

    ran = []  # "running", then "done": meanwhile() runs once

    def wait(part):
        if helpers.get(part) is not None:
            helpers[part].wait()

    def gather_step():
        if not ran:
            ran.append("running")
            try:
                meanwhile()
            finally:
                ran[0] = "done"
        wait("gather")

    def band_step():
        if ran != ["running"]:
            wait("bandfilter")

    with before_gather.held(gather_step):
        with before_band.held(band_step):
            yield


def _start_helper(settings: ConvertSettings | None, part: str):
    """A helper process compiling one part of the kernels (see :func:`_parts`), or None.

    Forked where that is safe (see :func:`_can_fork`): the child has this process's imports
    already, which a new interpreter spends about a CPU second on, and starts compiling at once.
    """
    argv = [part, json.dumps(settings and settings.to_dict())]
    if _can_fork():
        return _fork_helper(argv)
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH")) if p)
    env["NUMBA_NUM_THREADS"] = "1"
    # -c, not -m: running a module of an imported package as __main__ warns on stderr
    code = "import sys; from sph2vdb.pipeline import warmup; warmup.main(sys.argv[1:])"
    try:
        return subprocess.Popen(
            [sys.executable, "-c", code, *argv],
            env=env,
            stdout=subprocess.DEVNULL,
            stdin=subprocess.DEVNULL,
        )
    except OSError:
        return None


def _can_fork() -> bool:
    """Whether a forked child may compile: POSIX, one thread here, Numba's thread pool not started.

    A fork copies only the calling thread, so another thread's locks (a Dask worker's, a
    thread pool's) could stay held in the child forever; an OpenMP pool started before the
    fork can hang the child's.  Otherwise the helpers are new interpreters.
    """
    import threading

    from numba.np.ufunc import parallel

    return hasattr(os, "fork") and threading.active_count() == 1 and not parallel._is_initialized


class _ForkedHelper:
    """A forked helper's process, with the :meth:`subprocess.Popen.wait` the warm-up uses."""

    def __init__(self, pid: int):
        self.pid = pid
        self.returncode = None

    def wait(self) -> int:
        if self.returncode is None:
            _, status = os.waitpid(self.pid, 0)
            self.returncode = os.waitstatus_to_exitcode(status)
        return self.returncode


def _fork_helper(argv: list[str]) -> _ForkedHelper | None:
    """Fork a child that runs :func:`main` on ``argv`` and leaves without this process's exit
    handlers (they belong to the parent: its output, its temporary files)."""
    try:
        pid = os.fork()
    except OSError:
        return None
    if pid:
        return _ForkedHelper(pid)
    status = 1
    try:
        quiet = os.open(os.devnull, os.O_RDWR)
        os.dup2(quiet, 0)
        os.dup2(quiet, 1)
        main(argv)
        status = 0
    except BaseException:  # noqa: BLE001 (a failed compile is the parent's fallback, not a crash)
        pass
    finally:
        os._exit(status)


def _sample_frame(settings: ConvertSettings, frame):
    """A few hundred particles of ``frame`` (the same arrays and types), or a made-up block."""
    from ..frame import ParticleFrame

    if frame is not None and len(frame) >= 8:
        return frame.select(np.arange(min(len(frame), _SAMPLE)))
    g = (np.arange(8, dtype=np.float32) + 0.5) * np.float32(settings.dp)
    pos = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    return ParticleFrame(pos, velocity=np.zeros_like(pos))


def _compile_splat(settings: ConvertSettings, splat, frame) -> None:
    """Splat a small sample: compiles binning, calibration and the gather (and the level set)."""
    sample = _sample_frame(settings, frame)
    missing = [a for a in settings.attributes if a not in sample.arrays]
    for name in missing:
        sample.arrays[name] = np.zeros(len(sample), np.float32)
    splat(sample, settings)


def _sphere_tiles():
    """Made-up level-set tiles: a sphere's distance (voxels) over 4^3 tiles and their coords."""
    from ..splat.grids import TILE

    n = 4  # tiles a side
    idx = np.arange(n * TILE, dtype=np.float32)
    x, y, z = np.meshgrid(idx, idx, idx, indexing="ij")
    radius = np.float32(n * TILE / 3)
    half = n * TILE / 2
    dense = np.sqrt((x - half) ** 2 + (y - half) ** 2 + (z - half) ** 2) - radius
    tiles = dense.reshape(n, TILE, n, TILE, n, TILE).transpose(0, 2, 4, 1, 3, 5)
    phi0 = np.ascontiguousarray(tiles.reshape(-1, TILE, TILE, TILE), np.float32)
    coords = np.stack(np.meshgrid(*(np.arange(n),) * 3, indexing="ij"), -1).reshape(-1, 3)
    return phi0, coords.astype(np.int64)


def _block_neighbours(coords: np.ndarray) -> np.ndarray:
    """The neighbour table of a full block of tiles (as levelset.neighbour_table makes it)."""
    n = coords.max() + 1
    steps = np.stack(np.meshgrid(*(np.arange(-1, 2),) * 3, indexing="ij"), -1).reshape(-1, 3)
    around = coords[:, None, :] + steps[None]
    inside = ((around >= 0) & (around < n)).all(axis=2)
    flat = (around[..., 0] * n + around[..., 1]) * n + around[..., 2]
    return np.where(inside, flat, -1).astype(np.int64)


def _compile_part(part: str, settings: ConvertSettings) -> None:
    """Gather one empty tile (``"gather"``), redistance (``"levelset"``, in the converter) or
    denoise (``"bandfilter"``, in a helper) made-up tiles of a sphere."""
    from ..splat import _surface, bandfilter, compile_gather, levelset
    from ..splat.grids import TILE

    if part == "gather":
        compile_gather(
            voxel_size=settings.voxel_size, kernel=settings.kernel, surface=settings.surface,
            velocity_voxel_size=settings.velocity_voxel_size, attributes=len(settings.attributes),
        )  # fmt: skip
        return

    phi0, coords = _sphere_tiles()
    cap = float(settings.half_width)
    # the table in NumPy: levelset.neighbour_table's lookup kernel is the binning's, which the
    # converter compiles at the same time (here it was compiled a second time)
    table = _block_neighbours(coords)
    if part == "bandfilter":
        phi = np.clip(phi0, -cap, cap)
        bandfilter.denoise(phi, table, cap, settings.surface_denoise)
        return
    keep, phi, table = levelset.band_domain(phi0, table, cap)
    _surface(
        phi, table, (coords * TILE)[keep], settings.voxel_size, settings.half_width, cap, 0.5,
        settings.smoothing,
    )  # fmt: skip


def _compile_last_steps(settings: ConvertSettings) -> None:
    """The kernels a frame needs after its band: the cut at the walls, and the VDB writer's.

    The last helper compiles them (see :func:`_parts`): the converter's band waits for it.
    """
    from ..splat import walls
    from ..splat.grids import TILE
    from ..vdb import leaves

    if settings.walls != "off":  # made-up tiles cut at an open box's walls
        cap = float(settings.half_width)
        voxel = settings.voxel_size
        origins = _sphere_tiles()[1] * TILE
        tank = walls.convex_wall(*walls.box((0, 0, 0), (16 * voxel,) * 3), container=True)
        walls.clip_values((tank,), origins, voxel, cap, cap * voxel)
    leaves.compile_kernel()


def main(argv: list[str]) -> None:
    """A helper process: ``PART SETTINGS_JSON`` (see :func:`_start_helper`)."""
    if argv[0].startswith("foam-"):
        from ..foam.runtime.warmup import PARTS

        PARTS[argv[0]]()
        return
    settings = ConvertSettings.from_dict(json.loads(argv[1]))
    _compile_part(argv[0], settings)
    if argv[0] == _parts(settings)[-1]:
        _compile_last_steps(settings)
