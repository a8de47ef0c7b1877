"""Bodies of a whole sequence: fit them, write ``bodies.json`` and ``boundary.obj``."""

from __future__ import annotations

import os
from pathlib import Path

from ..errors import InputError
from ..frame import ParticleFrame
from ..output_layout import BODIES_FILE, BOUNDARY_FILE, frame_time
from .boundary import Mesh, boundary_meshes, write_obj
from .fit import TYPE_FIXED, fit_bodies
from .tracks import write_bodies_json


def bodies_from_sequence(
    input,
    outdir,
    frames: str | None = None,
    particles: str = "floating",
    *,
    mk=None,
    boundary: bool = True,
) -> dict:
    """Fit the bodies of a particle sequence and write ``bodies.json`` (and ``boundary.obj``).

    Parameters
    ----------
    input : str or os.PathLike
        Anything :func:`sph2vdb.io.sequence.find_frames` accepts (folder, glob, pattern).
    outdir : str or os.PathLike
        The output folder (created when missing).
    frames : str, optional
        ``START:STOP[:STEP]`` on the source frame numbers.
    particles : {"floating", "moving", "boundary"}
        Which particles make the bodies (``"boundary"``: floating and moving).
    mk : int or iterable of int, optional
        Only these bodies.
    boundary : bool
        Also write the static boundary mesh ``boundary.obj`` when one can be made
        (from GenCase's outlines, else from the first file's fixed particles).

    Returns
    -------
    dict
        ``bodies`` (path of bodies.json, or None when the input holds no body
        particles), ``tracks`` (list of BodyTrack), ``boundary`` (path or None)
        and ``boundary_source`` (``"outlines"``, ``"particles"`` or ``"none"``).

    Examples
    --------
    >>> result = bodies_from_sequence("dambreak_box_v54/data", "out")  # doctest: +SKIP
    >>> result["tracks"][0].name, result["boundary_source"]  # doctest: +SKIP
    ('floating_mk60', 'outlines')
    """
    from ..io.dualsphysics_case import find_case_xml, read_case
    from ..io.sequence import find_frames

    outdir = os.fspath(outdir)
    tasks = find_frames(input, frames)
    loaded, numbers = _body_frames(tasks, particles)
    case_xml = _case_xml_of(tasks[0].path, loaded[0] if loaded else None, find_case_xml)
    result = {"bodies": None, "tracks": [], "boundary": None, "boundary_source": "none"}
    tracks = []
    if loaded:
        interval = None
        if case_xml is not None and any(f.time is None for f in loaded):
            interval = read_case(case_xml).get("time_out")
        times = [frame_time(f.time, n, interval) for f, n in zip(loaded, numbers, strict=True)]
        tracks = fit_bodies(loaded, mk, numbers=numbers, times=times)
    extra = {}
    if boundary:
        meshes, source = _boundary_for(tasks[0].path, case_xml, [t.mk for t in tracks])
        if meshes:
            result["boundary"] = write_obj(os.path.join(outdir, BOUNDARY_FILE), meshes)
            result["boundary_source"] = source
            extra["boundary"] = {
                "file": BOUNDARY_FILE,
                "source": source,
                "objects": [m.name for m in meshes],
            }
    if tracks:
        result["bodies"] = write_bodies_json(os.path.join(outdir, BODIES_FILE), tracks, extra=extra)
        result["tracks"] = tracks
    return result


def _body_frames(tasks, particles: str) -> tuple[list[ParticleFrame], list[int]]:
    """Read the body particles of every frame; none when the files cannot tell bodies apart."""
    from ..io import read_particles

    loaded, numbers = [], []
    for task in tasks:
        try:
            frame = read_particles(task.path, particles=particles)
        except InputError as exc:
            if exc.problem.startswith(f"no {particles} particles"):
                continue  # e.g. a fluid-only file in a mixed sequence
            raise
        if "Type" not in frame.arrays and "Mk" not in frame.arrays:
            return [], []  # no particle kinds: the reader returned everything, not a body
        if particles == "boundary" and "Type" in frame.arrays:
            frame = frame.select(frame.arrays["Type"] != TYPE_FIXED)
        if len(frame):
            loaded.append(frame)
            numbers.append(task.number)
    return loaded, numbers


def _case_xml_of(path: str, frame: ParticleFrame | None, find_case_xml) -> Path | None:
    """The case XML the reader used, else one GenCase wrote beside (or above) the data."""
    if frame is not None and frame.meta.get("case_xml"):
        return Path(frame.meta["case_xml"])
    try:
        return find_case_xml(Path(path).parent)
    except InputError:
        return None


def _boundary_for(path: str, case_xml: Path | None, body_mks) -> tuple[list[Mesh], str]:
    """Outlines from the case XML, else the first file's fixed particles when it has them."""
    from ..io import read_particles

    exclude = [m for m in body_mks if m is not None]
    if case_xml is not None:
        meshes, source = boundary_meshes(case_xml=case_xml, exclude_mk=exclude)
        if meshes:
            return meshes, source
    try:
        fixed = read_particles(path, particles="fixed")
    except InputError:
        return [], "none"
    if "Type" not in fixed.arrays:
        return [], "none"  # cannot tell the boundary from the fluid
    dp = fixed.meta.get("dp")
    if not dp and case_xml is not None:
        from ..io.dualsphysics_case import read_case

        dp = read_case(case_xml).get("dp")
    if not dp:
        return [], "none"
    return boundary_meshes(fixed, spacing=dp, exclude_mk=exclude)
