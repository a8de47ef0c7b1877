"""``sph2vdb export-usd``: the imported scene as USD and the surface as Alembic, for other tools.

The parent side: it checks the inputs, builds a JSON job and runs
``blender_addon.export_scene`` in a Blender child process, where Blender's own
USD and Alembic exporters write the files. The USD holds the surface mesh with
per-vertex ``velocities``, the fluid Volume as OpenVDB asset prims that
reference the ``.vdb`` files (no copy), foam points and the floating bodies;
the Alembic holds the surface mesh sequence alone.
"""

from __future__ import annotations

import os
from pathlib import Path

from ..errors import InputError, OutputError, Sph2VdbError
from .job import require_bpy, run_job
from .render import PRESETS, list_vdb_frames, select_frames

CHILD_MODULE = "blender_addon.export_scene"
USD_SUFFIXES = (".usd", ".usda", ".usdc")


def export_job(
    vdb_dir,
    usd_path=None,
    *,
    alembic=None,
    frames=None,
    preset: str = "clear",
    foam: bool = True,
    blend=None,
) -> dict:
    """Check the inputs and build the child's JSON job (see :func:`export_usd`)."""
    if usd_path is None and alembic is None:
        raise Sph2VdbError("nothing to export: give a USD path, an Alembic path or both")
    if usd_path is not None and Path(usd_path).suffix.lower() not in USD_SUFFIXES:
        raise OutputError(usd_path, f"a USD file must end in {', '.join(USD_SUFFIXES)}")
    if alembic is not None and Path(alembic).suffix.lower() != ".abc":
        raise OutputError(alembic, "an Alembic file must end in .abc")
    if preset not in PRESETS:
        raise Sph2VdbError(f"unknown preset {preset!r}; choose one of {', '.join(PRESETS)}")
    if blend is not None and not os.path.isfile(blend):
        raise InputError(blend, "blend file not found")
    all_frames = list_vdb_frames(vdb_dir)
    chosen = select_frames(all_frames, frames)
    if not chosen:
        raise InputError(vdb_dir, f"no frame in {frames!r}")
    return {
        "task": "export",
        "frames": chosen,
        "sequence": [f["number"] for f in all_frames],
        "first_file": all_frames[0]["file"],
        "vdb_dir": str(Path(vdb_dir).absolute()),
        "output": {
            "usd": str(Path(usd_path).absolute()) if usd_path else None,
            "alembic": str(Path(alembic).absolute()) if alembic else None,
        },
        "scene": {
            "preset": preset,
            "foam": bool(foam),
            "blend": str(Path(blend).absolute()) if blend else None,
            "camera": None,
            "hdri": None,
        },
    }


def export_usd(vdb_dir, usd_path=None, *, progress=None, verbose=False, **options) -> list[Path]:
    """Export a converted VDB folder, as Blender imports it, to USD and/or Alembic.

    Parameters
    ----------
    vdb_dir : str or os.PathLike
        Output folder of ``sph2vdb convert``.
    usd_path : str or os.PathLike, optional
        ``.usd``, ``.usda`` or ``.usdc`` file for the whole scene.
    alembic : str or os.PathLike, optional
        ``.abc`` file for the surface mesh sequence.
    frames : str, optional
        ``"START:STOP"`` of source frame numbers, STOP exclusive as in
        ``sph2vdb convert``; every frame in between is exported (a step is
        ignored: the exporters write a contiguous range).
    preset : {"clear", "ocean", "murky"}
        Water material (exported as a USD preview surface).
    foam : bool
        Include the diffuse particles.
    blend : path, optional
        Export this ``.blend`` scene with its fluid volume pointed at ``vdb_dir``.
    progress : callable, optional
        Receives progress lines; default prints them to stderr.
    verbose : bool
        Also pass Blender's own output to ``progress``.

    Returns
    -------
    list of pathlib.Path
        The files written.

    Examples
    --------
    >>> export_usd("out", "scene.usd", alembic="surface.abc")  # doctest: +SKIP
    """
    require_bpy()  # before any checks of the input: without bpy none of it can be used
    job = export_job(vdb_dir, usd_path, **options)
    kwargs = {} if progress is None else {"progress": progress}
    written = [Path(p) for p in (job["output"]["usd"], job["output"]["alembic"]) if p]
    folders = tuple(sorted({str(p.parent) for p in written}))
    run_job(CHILD_MODULE, job, verbose=verbose, output_dirs=folders, **kwargs)
    return written
