"""Running a job in a Blender child process, without ever importing ``bpy`` here.

Rendering and exporting need Blender (the ``bpy`` module), which takes a
second to load, holds global state and prints to the C-level stdout. So the
parent writes the job as JSON, starts ``python -m <module> JOB.json`` in a
child, and reads the child's output line by line: lines tagged with
:data:`PROGRESS_TAG` are passed on, a line tagged with :data:`ERROR_TAG`
becomes the one-line error, and everything else (Blender's own chatter) is
kept only to explain a crash.
"""

from __future__ import annotations

import collections
import contextlib
import importlib.util
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
from collections.abc import Callable

from ..errors import Sph2VdbError
from ..output_layout import ERROR_TAG, JOB_VERSION, PARTIAL_PREFIX, PROGRESS_TAG

_TAIL_LINES = 12  # how much of Blender's own output explains a crash


class ChildError(Sph2VdbError):
    """The Blender child failed; ``status`` is the exit status to pass on (shell style)."""

    def __init__(self, message: str, status: int):
        super().__init__(message)
        self.status = status


def stderr_progress(text: str) -> None:
    """The default ``progress`` of a job: each line to stderr as it comes."""
    print(text, file=sys.stderr, flush=True)


#: What ``render``, ``export-usd`` and ``demo`` say when Blender's ``bpy`` is not installed.
BPY_HINT = "rendering needs Blender's bpy module: pip install 'sph2vdb[blender]'"


def require_bpy() -> None:
    """Raise the one-line :data:`BPY_HINT` unless ``bpy`` is installed (without importing it)."""
    if importlib.util.find_spec("bpy") is None:
        raise Sph2VdbError(BPY_HINT)


def addon_root() -> str:
    """The folder that holds the ``blender_addon`` package, for the child's ``PYTHONPATH``.

    Found with :func:`importlib.util.find_spec`, which locates the package
    without running its ``__init__`` (that would import ``bpy``).
    """
    spec = importlib.util.find_spec("blender_addon")
    if spec is None or not spec.submodule_search_locations:
        raise Sph2VdbError("the blender_addon package is not installed next to sph2vdb")
    return os.path.dirname(os.path.abspath(list(spec.submodule_search_locations)[0]))


def child_command(module: str, job_path: str) -> list[str]:
    """The command line that runs ``module`` on ``job_path`` in a fresh interpreter.

    Parameters
    ----------
    module : str
        Dotted name of the child entry point, e.g. ``"blender_addon.render_setup"``,
        or the path of a script ending in ``.py`` (the gallery runs itself).
    job_path : str
        The JSON job file.

    Returns
    -------
    list of str
        ``[sys.executable, "-m", module, job_path]`` (``[sys.executable, script,
        job_path]`` for a script).
    """
    if module.endswith(".py"):
        return [sys.executable, os.path.abspath(module), os.fspath(job_path)]
    return [sys.executable, "-m", module, os.fspath(job_path)]


def child_environment() -> dict[str, str]:
    """The parent's environment with the add-on's folder first on ``PYTHONPATH``."""
    env = dict(os.environ)
    root = addon_root()
    parts = [root] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]
    env["PYTHONPATH"] = os.pathsep.join(parts)
    env["PYTHONUNBUFFERED"] = "1"  # progress lines must arrive as they happen
    return env


def run_job(
    module: str,
    job: dict,
    *,
    progress: Callable[[str], None] | None = stderr_progress,
    verbose: bool = False,
    output_dirs: tuple[str, ...] = (),
) -> None:
    """Run ``job`` in a Blender child and wait for it.

    Parameters
    ----------
    module : str
        Dotted name of the child entry point.
    job : dict
        JSON-serialisable job description; ``version`` is added.
    progress : callable or None
        Receives each progress line of the child (without its tag).
    verbose : bool
        Pass Blender's own output on to ``progress`` as well.
    output_dirs : tuple of str
        Folders the child writes into; ``.partial-*`` entries that appear there
        during the run are removed afterwards, whatever became of the child.

    Raises
    ------
    ChildError
        With the child's one-line error, or with its exit status and the
        last lines of its output when it died without one.
    """
    require_bpy()
    job = {"version": JOB_VERSION, **job}
    before = {folder: _partials(folder) for folder in output_dirs}
    try:
        with tempfile.TemporaryDirectory(prefix="sph2vdb-job-") as tmp:
            job_path = os.path.join(tmp, "job.json")
            with open(job_path, "w", encoding="utf-8") as fh:
                json.dump(job, fh, indent=1)
            error, status, tail = _stream(child_command(module, job_path), progress, verbose)
    finally:
        # A child that crashed or was killed cannot tidy up: drop what it left half-written.
        for folder, existing in before.items():
            for name in _partials(folder) - existing:
                _remove(os.path.join(folder, name))
    # A child killed by signal N reports -N; shells say 128 + N.
    shell_status = status if status >= 0 else 128 - status
    if error is not None:
        raise ChildError(error, shell_status or 1)
    if status != 0:
        detail = " | ".join(line for line in tail if line.strip())
        how = f"exited with status {status}" if status > 0 else _signal_name(-status)
        raise ChildError(f"Blender child process {how}: {detail}", shell_status)


def _partials(folder: str) -> set[str]:
    try:
        return {n for n in os.listdir(folder) if n.startswith(PARTIAL_PREFIX)}
    except OSError:
        return set()


def _remove(path: str) -> None:
    if os.path.isdir(path) and not os.path.islink(path):
        shutil.rmtree(path, ignore_errors=True)
    else:
        with contextlib.suppress(OSError):
            os.remove(path)


def _signal_name(number: int) -> str:
    try:
        return f"was killed by {signal.Signals(number).name}"
    except ValueError:
        return f"was killed by signal {number}"


def _stream(cmd: list[str], progress, verbose: bool):
    """Run ``cmd``, sorting its merged output into progress, error and chatter."""
    tail: collections.deque[str] = collections.deque(maxlen=_TAIL_LINES)
    error = None
    proc = subprocess.Popen(
        cmd,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        env=child_environment(),
        text=True,
        errors="replace",
        bufsize=1,
    )
    try:
        for raw in proc.stdout:
            line = raw.rstrip("\n")
            if line.startswith(ERROR_TAG):
                error = line[len(ERROR_TAG) :]
            elif line.startswith(PROGRESS_TAG):
                if progress is not None:
                    progress(line[len(PROGRESS_TAG) :])
            else:
                tail.append(line)
                if verbose and progress is not None:
                    progress(line)
        status = proc.wait()
    except BaseException:
        # Ctrl-C or a failing callback: do not leave Blender rendering on its own. A Ctrl-C
        # reached the child too; give it a moment to clean up before killing it.
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        raise
    finally:
        proc.stdout.close()
    return error, status, list(tail)
