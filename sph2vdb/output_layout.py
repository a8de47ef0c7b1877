"""The output folder's contract: the rules the converter, foam, renderer and add-on share.

One file, written once, standard library only.  The Blender add-on never imports ``sph2vdb``
(Blender's Python has no numpy-and-Numba converter in it): ``blender_addon/output_layout.py``
loads this very file, and the extension zip that ``blender_addon/build.py`` makes carries a copy
of it; ``tests/test_layout.py`` fails when the add-on's view or the packed copy differs from it.
``docs/output-layout.md`` describes the same folder for people.

What lives here:

- the file names: ``NAME_NNNN.vdb`` (the converter's frames, ``NAME`` = ``--name``, default
  ``fluid``), ``foam_NNNN.vdb``, ``diffuse_NNNN.ply``, ``diffuse_merged_NNNN.ply``,
  ``manifest.json``, ``bodies.json``, ``boundary.obj``, ``foam_state/``;
- the manifest: reading it, its frames, the settings a later tool needs from it;
- atomic writes: a temporary name beside the target, ordinary permissions (the umask's, not
  ``mkstemp``'s private 0600), nothing left behind on failure, and an ``OSError`` turned into the
  one-line :class:`OutputError`;
- ``bodies.json``: its format tag, version and the checks a reader makes;
- the frame time: the file's own, else the case's output interval times the frame number;
- the Blender job protocol: the tags of the child's lines, the job version, the prefix of
  half-written files;
- the particle file suffixes the readers know, and the foam settings the add-on exposes with
  their defaults (one table, so the command line and the add-on cannot drift apart).

The error classes of the whole project are defined here too (and re-exported by
``sph2vdb.errors``), so an atomic write raises the same :class:`OutputError` everywhere.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import uuid
from collections.abc import Callable

# --------------------------------------------------------------------------- errors


class Sph2VdbError(Exception):
    """Base class of every error sph2vdb raises on purpose."""


class InputError(Sph2VdbError):
    """A particle or VDB file that cannot be used.

    Parameters
    ----------
    path : str or os.PathLike
        The file (or pattern) at fault.
    problem : str
        What is wrong with it, as a short phrase without a trailing full stop.
    """

    def __init__(self, path: str | os.PathLike, problem: str):
        self.path = os.fspath(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


class OutputError(Sph2VdbError):
    """An output location that cannot be written, or a settings clash with earlier output."""

    def __init__(self, path: str | os.PathLike, problem: str):
        self.path = os.fspath(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


# --------------------------------------------------------------------------- file names

DEFAULT_NAME = "fluid"  # the converter's --name
FOAM_NAME = "foam"  # foam_NNNN.vdb: the foam's fog grids when the converter wrote no frame
DIFFUSE_NAME = "diffuse"
MERGED_NAME = "diffuse_merged"
MANIFEST = "manifest.json"
BODIES_FILE = "bodies.json"
BOUNDARY_FILE = "boundary.obj"
STATE_FOLDER = "foam_state"
LOCK_FILE = ".sph2vdb.lock"  # held by the run writing into the folder (its PID inside)


def name_problem(name) -> str | None:
    """Why ``name`` cannot be a file prefix (``--name``), or None when it can.

    A name is the ``NAME`` of ``NAME_NNNN.vdb`` and nothing more: not empty, not ``.`` or
    ``..``, and without a path separator (or a NUL), so every file stays in the output folder.

    Examples
    --------
    >>> name_problem("water"), name_problem("../escaped"), name_problem("")
    (None, "must be a file prefix, without '/'", 'must not be empty')
    """
    if not isinstance(name, str):
        return f"must be a text, not {type(name).__name__}"
    if not name:
        return "must not be empty"
    if name in (".", ".."):
        return f"must be a file prefix, not {name!r}"
    for separator in ("/", "\\", os.sep, os.altsep, "\0"):
        if separator and separator in name:
            return f"must be a file prefix, without {separator!r}"
    return None


def numbered(name: str, number: int, suffix: str = ".vdb") -> str:
    """``NAME_NNNN.suffix``: the number padded to 4 digits, wider when it needs it.

    Examples
    --------
    >>> numbered("fluid", 7), numbered("diffuse", 12345, ".ply")
    ('fluid_0007.vdb', 'diffuse_12345.ply')
    """
    if number < 0:
        raise ValueError(f"frame number must be >= 0, not {number}")
    return f"{name}_{number:04d}{suffix}"


def frame_file(number: int, name: str = DEFAULT_NAME) -> str:
    """The converter's file of a frame: ``fluid_0014.vdb`` (``NAME_0014.vdb`` with ``--name``)."""
    return numbered(name, number)


def foam_file(number: int) -> str:
    """``foam_NNNN.vdb``: the foam's fog grids of a frame the converter has not written."""
    return numbered(FOAM_NAME, number)


def diffuse_file(number: int, merged: bool = False) -> str:
    """``diffuse_NNNN.ply``, or ``diffuse_merged_NNNN.ply`` for the merged spheres."""
    return numbered(MERGED_NAME if merged else DIFFUSE_NAME, number, ".ply")


def number_of(filename: str, name: str = DEFAULT_NAME, suffix: str = ".vdb") -> int | None:
    """The frame number of ``NAME_NNNN.suffix``, or None for any other file name.

    Examples
    --------
    >>> number_of("fluid_0014.vdb"), number_of("foam_0014.vdb"), number_of("x.vdb", "x")
    (14, None, None)
    """
    match = re.fullmatch(re.escape(name) + r"_(\d+)" + re.escape(suffix), filename)
    return int(match.group(1)) if match else None


def numbered_files(folder: str | os.PathLike, name: str = DEFAULT_NAME, suffix: str = ".vdb"):
    """``{number: path}`` of the ``NAME_NNNN.suffix`` files in ``folder``."""
    found = {}
    for entry in os.scandir(folder):
        number = number_of(entry.name, name, suffix)
        if number is not None and entry.is_file():
            found[number] = entry.path
    return found


# --------------------------------------------------------------------------- frame time


def frame_time(file_time: float | None, number: int | None, interval: float | None):
    """A frame's simulation time: the file's own, else the output interval times its number.

    None when the file has no time and no interval (or number) is known.

    Examples
    --------
    >>> frame_time(0.25, 3, 0.1), frame_time(None, 3, 0.5), frame_time(None, 3, None)
    (0.25, 1.5, None)
    """
    if file_time is not None:
        return float(file_time)
    if not interval or number is None:
        return None
    return float(interval) * number


# --------------------------------------------------------------------------- atomic writes


#: ``.TARGET.PID.RANDOM.tmp``: the temporary file :func:`atomic_write` renames over ``TARGET``.
_TEMPORARY = re.compile(r"\.(?P<target>.+)\.(?P<pid>\d+)\.[0-9a-f]{8}\.tmp")


def temporary_path(path: str | os.PathLike) -> str:
    """A fresh temporary name beside ``path``: ``.NAME.PID.RANDOM.tmp`` in its folder."""
    folder, base = os.path.split(os.path.abspath(os.fspath(path)))
    return os.path.join(folder, f".{base}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp")


def _process_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except PermissionError:
        return True  # another user's process
    except (ProcessLookupError, OverflowError):
        return False
    return True


def remove_stale_temporaries(folder: str | os.PathLike, targets=None) -> list[str]:
    """Remove the temporaries of :func:`atomic_write` whose writer is gone (a killed run).

    A temporary is stale when no process of this machine has its PID; those of a live
    writer (another run into the same folder) are kept.  ``targets``, when given, is a
    callable saying which target names (``fluid_0006.vdb``) to consider.  Returns the
    paths removed.
    """
    removed = []
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return removed
    for entry in entries:
        match = _TEMPORARY.fullmatch(entry.name)
        if not match or not entry.is_file(follow_symlinks=False):
            continue
        if targets is not None and not targets(match.group("target")):
            continue
        if _process_alive(int(match.group("pid"))):
            continue
        with contextlib.suppress(OSError):
            os.unlink(entry.path)
            removed.append(entry.path)
    return removed


def atomic_write(path: str | os.PathLike, write: Callable[[str], object]) -> str:
    """Call ``write(temporary path)`` beside ``path``, then rename the result over ``path``.

    The folder is created when missing.  The temporary file is created empty with the
    permissions an ordinary ``open`` gives (``0o666`` less the umask), named
    ``.NAME.PID.RANDOM.tmp`` in the destination's folder so the rename is atomic; ``write``
    may reopen it by name (as OpenVDB does).  On any failure it is removed, and an
    ``OSError`` becomes an :class:`OutputError` naming ``path``.

    Returns
    -------
    str
        ``path``.
    """
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    temp = temporary_path(path)
    try:
        os.makedirs(folder, exist_ok=True)
        os.close(os.open(temp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
        try:
            write(temp)
            os.replace(temp, path)
        except BaseException:
            with contextlib.suppress(OSError):
                os.unlink(temp)
            raise
    except OSError as exc:
        raise OutputError(path, f"cannot be written ({exc.strerror or exc})") from None
    return path


def write_bytes(path: str | os.PathLike, data: bytes) -> str:
    """Write ``data`` to ``path`` atomically (see :func:`atomic_write`)."""

    def write(temp):
        with open(temp, "wb") as handle:
            handle.write(data)

    return atomic_write(path, write)


def write_text(path: str | os.PathLike, text: str) -> str:
    """Write UTF-8 ``text`` to ``path`` atomically (see :func:`atomic_write`)."""
    return write_bytes(path, text.encode("utf-8"))


def write_json(path: str | os.PathLike, document, indent: int = 2) -> str:
    """Write ``document`` as JSON to ``path`` atomically (see :func:`atomic_write`)."""
    return write_text(path, json.dumps(document, indent=indent))


# --------------------------------------------------------------------------- the manifest


def read_manifest(folder: str | os.PathLike) -> dict | None:
    """The folder's ``manifest.json``, or None when it has none.

    Raises
    ------
    InputError
        When the file exists but cannot be read or is not a JSON object.
    """
    path = os.path.join(os.fspath(folder), MANIFEST)
    if not os.path.isfile(path):
        return None
    try:
        with open(path, encoding="utf-8") as handle:
            document = json.load(handle)
    except (OSError, ValueError) as exc:
        raise InputError(path, f"cannot be read ({exc})") from None
    if not isinstance(document, dict):
        raise InputError(path, "is not a JSON object")
    return document


def manifest_frames(folder: str | os.PathLike, manifest: dict | None) -> list[dict]:
    """The frames a manifest lists: ``{"number", "file" (a path in folder), "time"}`` each.

    A frame without a ``file`` entry is the default name's; none when there is no manifest.
    """
    frames = []
    for entry in (manifest or {}).get("frames", []) or []:
        number = int(entry["number"])
        name = entry.get("file") or frame_file(number)
        path = os.path.join(os.fspath(folder), name)
        frames.append({"number": number, "file": path, "time": entry.get("time")})
    return frames


def manifest_times(manifest: dict | None) -> dict[int, float]:
    """``{number: time}`` of the manifest's frames that have a time."""
    times = {}
    for entry in (manifest or {}).get("frames", []) or []:
        try:
            times[int(entry["number"])] = float(entry["time"])
        except (KeyError, TypeError, ValueError):
            continue
    return times


def manifest_setting(manifest: dict | None, key: str):
    """One of the converter's settings recorded in a manifest (``voxel_size``, ``name`` ...)."""
    settings = (manifest or {}).get("settings")
    return settings.get(key) if isinstance(settings, dict) else None


def converter_name(folder: str | os.PathLike) -> str:
    """The ``--name`` the converter used in this folder (its manifest's), else ``fluid``."""
    try:
        name = manifest_setting(read_manifest(folder), "name")
    except InputError:
        name = None
    return DEFAULT_NAME if name_problem(name) else name


# --------------------------------------------------------------------------- bodies.json

BODIES_FORMAT = "sph2vdb-bodies"
BODIES_VERSION = 1


def read_bodies(path: str | os.PathLike) -> dict:
    """Load and check ``bodies.json`` (a file, or the output folder holding it).

    Returns
    -------
    dict
        The document, with ``path`` added: ``bodies`` is a list of dicts with ``mk``,
        ``name``, ``kind``, ``centroid``, ``bounds``, ``dp`` and ``frames`` (``number``,
        ``time``, ``rotation`` 3x3 row-major, ``translation``, ``quaternion``, ``rms``).

    Raises
    ------
    InputError
        When the file is missing, not JSON, or not a bodies file of a known version.
    """
    path = os.fspath(path)
    if os.path.isdir(path):
        path = os.path.join(path, BODIES_FILE)
    try:
        with open(path, encoding="utf-8") as stream:
            document = json.load(stream)
    except FileNotFoundError:
        raise InputError(path, "no such file") from None
    except (OSError, ValueError) as exc:
        raise InputError(path, f"cannot be read ({exc})") from None
    if (
        not isinstance(document, dict)
        or document.get("format") != BODIES_FORMAT
        or document.get("version", 0) > BODIES_VERSION
    ):
        raise InputError(path, f"not a {BODIES_FORMAT} file of version <= {BODIES_VERSION}")
    document["path"] = path
    return document


# --------------------------------------------------------------------------- Blender jobs

PROGRESS_TAG = "[sph2vdb] "  # a child's progress line
ERROR_TAG = "[sph2vdb-error] "  # a child's one-line error
JOB_VERSION = 1
PARTIAL_PREFIX = ".partial-"  # a child's half-written file, renamed when complete


def read_job(path: str | os.PathLike, task: str | None = None) -> dict:
    """Read and check a JSON job file (its ``version``, and its ``task`` when one is given).

    Raises
    ------
    InputError
        When the file cannot be read, or is of another version or task.
    """
    try:
        with open(path, encoding="utf-8") as handle:
            job = json.load(handle)
    except (OSError, ValueError) as exc:
        raise InputError(path, f"cannot read job ({exc})") from None
    if not isinstance(job, dict) or job.get("version") != JOB_VERSION:
        found = job.get("version") if isinstance(job, dict) else None
        raise InputError(path, f"job version {found!r}, expected {JOB_VERSION}")
    if task is not None and job.get("task") != task:
        raise InputError(path, f"job task {job.get('task')!r}, expected {task!r}")
    return job


def foam_job(input: str, output: str, *, preset: str | None = None, settings=None) -> dict:
    """The job that runs foam over a sequence (``sph2vdb job FILE``): what the add-on writes.

    ``settings`` holds :data:`FOAM_DEFAULTS` fields (and any other ``FoamSettings`` field)
    on top of the preset's.
    """
    return {
        "version": JOB_VERSION,
        "task": "foam",
        "input": str(input),
        "output": str(output),
        "preset": preset,
        "settings": dict(settings or {}),
    }


# --------------------------------------------------------------------------- particle files

#: Suffixes the particle readers know, longest first where they overlap (``.bgeo.gz``).
PARTICLE_SUFFIXES = (
    ".bgeo.gz", ".bgeo.sc", ".vtk", ".vtp", ".vtu", ".bi4", ".ply", ".bgeo",
    ".csv", ".asc", ".xyz", ".txt", ".npz",
)  # fmt: skip


# --------------------------------------------------------------------------- foam settings

#: The foam settings the add-on's Foam panel shows, with the generator's defaults.  The
#: generator's ``FoamSettings`` and the add-on's properties both take their defaults from here.
FOAM_DEFAULTS = {
    "thresholds": "auto",
    "trapped_air": (5.0, 20.0),  # the paper's explicit ranges (m/s, -, J/kg)
    "wave_crest": (2.0, 8.0),
    "kinetic": (5.0, 50.0),
    "k_ta": 40.0,
    "k_wc": 40.0,
    "lifetime_min": 1.0,
    "lifetime_max": 4.0,
    "k_b": 0.8,
    "k_d": 10.0,
    "spray_max": 6,
    "bubble_min": 20,
    "radius": None,
    "seed": 0,
}
