"""The child side of sph2vdb's Blender jobs: message protocol, job loading, input checks.

``sph2vdb render`` and ``sph2vdb export-usd`` start ``python -m
blender_addon.render_setup JOB.json`` (or ``export_scene``); this module holds
what both entry points share. Messages to the parent are single lines tagged
as :mod:`sph2vdb.blender.job` expects; the tags come from the output folder's
contract (:mod:`blender_addon.output_layout`), so the child does not import the
converter package.
"""

from __future__ import annotations

import os
import sys
import threading
import time
import traceback
from collections.abc import Callable

from .output_layout import ERROR_TAG, PROGRESS_TAG, InputError, read_job

REQUIRED_GRID = "surface"


class JobError(Exception):
    """A problem with the job's input, reported to the parent as one line."""


def progress(text: str) -> None:
    """Send one progress line to the parent."""
    sys.stdout.write(PROGRESS_TAG + text.replace("\n", " ") + "\n")
    sys.stdout.flush()


def report_error(text: str) -> None:
    """Send the one-line error to the parent."""
    sys.stdout.write(ERROR_TAG + " ".join(str(text).split()) + "\n")
    sys.stdout.flush()


def load_job(path: str) -> dict:
    """Read and version-check a JSON job file."""
    try:
        return read_job(path)
    except InputError as exc:
        raise JobError(str(exc)) from None


def openvdb_module():
    """OpenVDB's bindings bundled with Blender."""
    import bpy

    bpy.utils.expose_bundled_modules()
    import openvdb

    return openvdb


def check_vdb_files(frames: list[dict]) -> None:
    """Fail before any rendering when a frame file lacks the ``surface`` grid.

    Only grid metadata is read, so this costs milliseconds a file; the
    ``openvdb`` objects are dropped at once so nanobind has nothing to warn
    about at exit.
    """
    vdb = openvdb_module()
    for frame in frames:
        path = frame["file"]
        try:
            names = [grid.name for grid in vdb.readAllGridMetadata(path)]
        except Exception as exc:  # openvdb raises plain RuntimeError/IOError
            raise JobError(f"{path}: not a readable VDB file ({exc})") from None
        if REQUIRED_GRID not in names:
            found = ", ".join(n for n in names if n) or "none"
            raise JobError(f"{path}: no '{REQUIRED_GRID}' grid (grids: {found})")


def run_main(task: Callable[[dict], None], argv: list[str] | None = None) -> int:
    """Run ``task(job)`` for the job file named in ``argv`` and return the exit status.

    0 on success; 2 for a :class:`JobError` (bad input, reported as one line);
    1 for anything unexpected (reported as one line, traceback to stderr).
    """
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1:
        report_error("usage: python -m blender_addon.render_setup JOB.json")
        return 2
    die_with_parent()
    try:
        task(load_job(argv[0]))
    except JobError as exc:
        report_error(str(exc))
        return 2
    except Exception as exc:
        traceback.print_exc()
        report_error(f"{type(exc).__name__}: {exc}")
        return 1
    return 0


def die_with_parent(interval: float = 1.0) -> None:
    """End this child when the process that started it is gone (kill -9 of the parent).

    A Dask worker or a ``sph2vdb`` killed outright cannot stop its Blender child, which
    would go on rendering frames nobody waits for; the orphan notices its new parent.
    """
    parent = os.getppid()

    def watch():
        while os.getppid() == parent:
            time.sleep(interval)
        os._exit(128 + 9)

    threading.Thread(target=watch, name="sph2vdb-parent-watch", daemon=True).start()


def exit_now(status: int) -> None:
    """Leave without the interpreter's teardown.

    Tearing down ``bpy`` and the nanobind modules bundled with it can print
    reference-leak warnings and takes time; all output files are closed by
    now, so flush and exit directly.
    """
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(status)
