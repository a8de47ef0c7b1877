"""Running ``sph2vdb`` in a background process and following its progress.

Blender must never wait on the converter: :class:`Job` starts the child with
``subprocess.Popen``, a reader thread collects its output lines, and the caller (a modal
timer operator) calls :meth:`Job.poll` now and then to update a progress bar.

The converter prints one line per finished frame, ``[ 12/31] ####----  38%  ...``
(``sph2vdb/cli/progress.py``); :func:`parse_progress` also understands a bare ``38%``.
"""

from __future__ import annotations

import importlib.util
import os
import queue
import re
import shutil
import subprocess
import sys
import threading
from collections import deque
from pathlib import Path

from .output_layout import PARTICLE_SUFFIXES, STATE_FOLDER, write_json
from .output_layout import foam_job as foam_job_document


class JobError(RuntimeError):
    """The background command cannot be started or failed; the message is one line."""


_COUNT = re.compile(r"\[\s*(\d+)\s*/\s*(\d+)\s*\]")
_PERCENT = re.compile(r"(?<![\d.])(\d{1,3}(?:\.\d+)?)\s*%")


def parse_progress(line: str) -> float | None:
    """The fraction done (0..1) a progress line reports, or None for other lines.

    >>> parse_progress("[ 3/12] #####---  25%  frame 3 ok")
    0.25
    >>> parse_progress("writing 40%")
    0.4
    >>> parse_progress("warning: frame 7 has no velocity") is None
    True
    """
    match = _COUNT.search(line)
    if match:
        done, total = int(match[1]), int(match[2])
        return min(done / total, 1.0) if total > 0 else None
    match = _PERCENT.search(line)
    if match:
        return min(float(match[1]) / 100.0, 1.0)
    return None


def sph2vdb_command(prefs=None) -> list[str]:
    """The command line that starts ``sph2vdb`` (without its arguments).

    Order: the preferences' Python (``python -m sph2vdb``), the preferences' executable,
    ``sph2vdb`` on PATH, ``sph2vdb`` next to this Python, this Python if it can import
    sph2vdb.  Raises :class:`JobError` if none is found.
    """
    python = getattr(prefs, "python", "") if prefs is not None else ""
    command = getattr(prefs, "command", "") if prefs is not None else ""
    if python:
        if not Path(python).is_file():
            raise JobError(f"Python from the add-on preferences not found: {python}")
        return [python, "-m", "sph2vdb"]
    if command:
        if not Path(command).is_file():
            raise JobError(f"sph2vdb from the add-on preferences not found: {command}")
        return [command]
    found = shutil.which("sph2vdb")
    if found:
        return [found]
    beside = Path(sys.executable).with_name("sph2vdb.exe" if os.name == "nt" else "sph2vdb")
    if beside.is_file():
        return [str(beside)]
    if importlib.util.find_spec("sph2vdb") is not None:
        return [sys.executable, "-m", "sph2vdb"]
    raise JobError("sph2vdb not found: install it or set its path in the add-on preferences")


def convert_args(
    inputs: str, output: str, *, voxel_size: float | None = None, jobs: int | None = None, extra=()
) -> list[str]:
    """Arguments of ``sph2vdb convert`` for an input (file, pattern or folder)."""
    args = ["convert", str(inputs), "-o", str(output)]
    if voxel_size:
        args += ["--voxel-size", repr(float(voxel_size))]
    if jobs:
        args += ["--jobs", str(int(jobs))]
    return args + list(extra)


#: ``FoamSettings`` field -> the ``SPH2VDB_FoamSettings`` properties that hold it (a range
#: field holds a (min, max) pair; a tuple of fields is passed whole when one of them changed).
FOAM_PROPERTIES = (
    ("trapped_air", ("trapped_air_min", "trapped_air_max")),
    ("wave_crest", ("wave_crest_min", "wave_crest_max")),
    ("kinetic", ("kinetic_min", "kinetic_max")),
    ("k_ta", ("k_ta",)),
    ("k_wc", ("k_wc",)),
    (("lifetime_min", "lifetime_max"), ("lifetime_min", "lifetime_max")),  # set together
    ("k_b", ("k_b",)),
    ("k_d", ("k_d",)),
    ("spray_max", ("spray_max",)),
    ("bubble_min", ("bubble_min",)),
    ("radius", ("radius",)),
    ("seed", ("seed",)),
)
_RANGES = ("trapped_air", "wave_crest", "kinetic")


def _changed(settings, attrs) -> bool:
    """True if any of ``attrs`` differs from its property default (or has no RNA default)."""
    rna = getattr(settings, "bl_rna", None)
    for attr in attrs:
        if rna is None or attr not in rna.properties:
            return True
        if getattr(settings, attr) != rna.properties[attr].default:
            return True
    return False


def foam_job(particles: str, folder: str, settings=None) -> dict:
    """The foam job for ``PARTICLES`` into ``FOLDER`` with the panel's settings.

    Only settings that differ from their defaults are passed, so a chosen preset supplies
    the rest; threshold ranges are passed only with automatic thresholds off.
    """
    if settings is None:
        return foam_job_document(particles, folder)
    preset = getattr(settings, "preset", "NONE")
    auto = getattr(settings, "auto_thresholds", True)
    values = {"thresholds": "auto" if auto else "explicit"}
    for name, attrs in FOAM_PROPERTIES:
        if name in _RANGES and auto:
            continue
        if name == "radius" and not getattr(settings, "radius", 0.0):
            continue
        if name in _RANGES or _changed(settings, attrs):
            chosen = [getattr(settings, a) for a in attrs]
            if isinstance(name, tuple):
                values.update(zip(name, chosen, strict=True))
            else:
                values[name] = chosen if len(chosen) > 1 else chosen[0]
    return foam_job_document(
        particles, folder, preset=None if preset == "NONE" else preset, settings=values
    )


def foam_args(particles: str, folder: str, settings=None) -> list[str]:
    """Arguments of ``sph2vdb job FILE``, with the foam job written to ``FOLDER/foam_state``."""
    path = os.path.join(str(folder), STATE_FOLDER, "job.json")
    write_json(path, foam_job(particles, folder, settings))
    return ["job", path]


def particle_source(folder: str, manifest: dict) -> str | None:
    """The particle files a converted folder came from, as a glob, from its manifest.

    Sources may be relative to where ``sph2vdb convert`` ran: they are tried against the
    folder, its parent and the current directory.  None if no source file is found.
    """
    frames = manifest.get("frames") or []
    sources = [f.get("source") for f in frames if isinstance(f, dict) and f.get("source")]
    if not sources:
        return None
    first = Path(sources[0])
    bases = [Path(), Path(folder), Path(folder).parent] if not first.is_absolute() else [Path()]
    for base in bases:
        candidate = (base / first).resolve()
        if candidate.is_file():
            return str(candidate) if len(sources) == 1 else sequence_glob(candidate)
    return None


def sequence_glob(path) -> str:
    """``Part_0003.bi4`` -> ``Part_*.bi4``: the whole sequence a chosen file belongs to."""
    path = Path(path)
    name = path.name
    suffix = next((s for s in PARTICLE_SUFFIXES if name.lower().endswith(s)), path.suffix)
    stem = name[: len(name) - len(suffix)] if suffix else name
    matches = list(re.finditer(r"\d+", stem))
    if not matches:
        return str(path)
    last = matches[-1]
    return str(path.with_name(stem[: last.start()] + "*" + stem[last.end() :] + name[len(stem) :]))


class Job:
    """One background command.  Start it, then call :meth:`poll` until it returns False.

    Attributes after polling: ``fraction`` (0..1), ``last_line``, ``returncode`` (None while
    running) and ``lines`` (the last 200 output lines).
    """

    def __init__(self, args: list[str], *, label: str = "sph2vdb", cwd: str | None = None):
        self.args = [str(a) for a in args]
        self.label = label
        self.cwd = cwd
        self.fraction = 0.0
        self.last_line = ""
        self.returncode: int | None = None
        self.lines: deque[str] = deque(maxlen=200)
        self._queue: queue.Queue[str | None] = queue.Queue()
        self._process: subprocess.Popen | None = None
        self._reader: threading.Thread | None = None
        self.cancelled = False

    def start(self) -> Job:
        """Start the child; raises :class:`JobError` if it cannot be started."""
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        flags = getattr(subprocess, "CREATE_NO_WINDOW", 0) if os.name == "nt" else 0
        try:
            self._process = subprocess.Popen(
                self.args,
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
                cwd=self.cwd,
                env=env,
                text=True,
                encoding="utf-8",
                errors="replace",
                bufsize=1,
                creationflags=flags,
            )
        except OSError as exc:
            raise JobError(f"cannot start {self.args[0]}: {exc.strerror or exc}") from None
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        return self

    def _read(self) -> None:
        # Text mode uses universal newlines, so a progress bar redrawn with "\r" arrives
        # as one line per update.
        for line in self._process.stdout:
            if line.strip():
                self._queue.put(line.rstrip())
        self._queue.put(None)

    def poll(self) -> bool:
        """Take in new output; True while the child runs or output is left to read."""
        finished_reading = False
        while True:
            try:
                line = self._queue.get_nowait()
            except queue.Empty:
                break
            if line is None:
                finished_reading = True
                break
            self.lines.append(line)
            self.last_line = line
            fraction = parse_progress(line)
            if fraction is not None:
                self.fraction = fraction
        if finished_reading or (
            self._reader is not None and not self._reader.is_alive() and self._queue.empty()
        ):
            self.returncode = self._process.wait()
            return False
        return True

    @property
    def running(self) -> bool:
        return self.returncode is None

    def cancel(self, timeout: float = 5.0) -> None:
        """Stop the child (terminate, then kill if it does not exit in ``timeout`` s)."""
        self.cancelled = True
        if self._process is None or self._process.poll() is not None:
            return
        self._process.terminate()
        try:
            self._process.wait(timeout)
        except subprocess.TimeoutExpired:
            self._process.kill()
            self._process.wait()

    def error_message(self) -> str:
        """One line explaining a failure: the child's last error-looking line."""
        for line in reversed(self.lines):
            low = line.lower()
            if parse_progress(line) is None and ("error" in low or "failed" in low):
                return line.strip()
        tail = next((ln for ln in reversed(self.lines) if parse_progress(ln) is None), "")
        code = self.returncode
        return f"{self.label} failed (exit code {code})" + (f": {tail.strip()}" if tail else "")

    def wait(self, timeout: float | None = None) -> int:
        """Block until the child ends (for scripts and tests, not for the UI)."""
        import time

        deadline = None if timeout is None else time.monotonic() + timeout
        while self.poll():
            if deadline is not None and time.monotonic() > deadline:
                self.cancel()
                raise JobError(f"{self.label} did not finish within {timeout} s")
            time.sleep(0.02)
        return self.returncode
