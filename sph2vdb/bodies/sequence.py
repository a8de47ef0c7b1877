"""Bodies of a whole sequence: fit them, write ``bodies.json`` and ``boundary.obj``."""

from __future__ import annotations

import os
from pathlib import Path

from ..errors import InputError
from ..output_layout import BODIES_FILE, BOUNDARY_FILE, frame_time
from .boundary import Mesh, boundary_meshes, write_obj
from .fit import fit_bodies
from .sources import BodySources, bound_bodies, declared_bodies, find_sources, read_body_frame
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
        Anything :func:`sph2vdb.io.sequence.find_frames` accepts (folder, glob,
        pattern).  For PartVTK's ``PartFluid`` files the bodies are read from
        their ``PartFloating``/``PartMoving`` siblings (see :mod:`.sources`).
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
        (from GenCase's outlines, else from the fixed particles of the first
        file, or of the first ``PartBound`` file beside a ``PartFluid`` sequence).

    Returns
    -------
    dict
        ``bodies`` (path of bodies.json, or None when the input holds no body
        particles), ``tracks`` (list of BodyTrack), ``boundary`` (path or None)
        ``boundary_source`` (``"outlines"``, ``"particles"`` or ``"none"``) and
        ``notes``: one line for the bodies the case declares (its XML, or a
        ``PartBound`` file) that no file holds, naming the files looked for.

    Examples
    --------
    >>> result = bodies_from_sequence("dambreak_box_v54/data", "out")  # doctest: +SKIP
    >>> result["tracks"][0].name, result["boundary_source"]  # doctest: +SKIP
    ('floating_mk60', 'outlines')
    """
    from ..io.sequence import find_frames

    outdir = os.fspath(outdir)
    tasks = find_frames(input, frames)
    sources = find_sources(tasks, particles)
    case_xml = _case_xml_beside(tasks[0].path)
    case = _read_case(case_xml)
    rest = None
    if mk is None and case.get("mk_blocks") and not declared_bodies(case, particles):
        loaded, numbers = [], []  # the case has none: no need to read every frame
    else:
        loaded, numbers = _body_frames(sources, particles, case)
        rest = _rest_frame(input, frames, numbers, particles, case) if loaded else None
    if loaded and loaded[0].meta.get("case_xml"):
        case_xml = Path(loaded[0].meta["case_xml"])  # the one the reader matched by case name
        case = _read_case(case_xml)
    result = {
        "bodies": None,
        "tracks": [],
        "boundary": None,
        "boundary_source": "none",
        "notes": [],
    }
    tracks = []
    if loaded:
        interval = case.get("time_out")
        if rest is not None:
            loaded, numbers = [rest[1], *loaded], [rest[0], *numbers]
        times = [frame_time(f.time, n, interval) for f, n in zip(loaded, numbers, strict=True)]
        tracks = fit_bodies(loaded, mk, numbers=numbers, times=times)
        if rest is not None:
            tracks = [t.frames_from(1) for t in tracks]
    note = _missing_bodies_note(sources, case, case_xml, particles, mk, tracks)
    if note:
        result["notes"].append(note)
    extra = {}
    if boundary:
        meshes, source = _boundary_for(sources.bound_file, case_xml, case, [t.mk for t in tracks])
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


def _body_frames(sources: BodySources, particles: str, case: dict):
    """Read the body particles of every frame; none when the files cannot tell bodies apart."""
    loaded, numbers = [], []
    for number in sorted(sources.body_files):
        frame = read_body_frame(sources.body_files[number], particles, case)
        if frame is None:
            return [], []  # no particle kinds: the reader returned everything, not a body
        if len(frame):
            loaded.append(frame)
            numbers.append(number)
    return loaded, numbers


def _rest_frame(input, frames, numbers, particles, case):
    """``(number, frame)`` of the whole sequence's first body frame when ``frames`` starts later.

    The rest pose is the body as the run starts, whatever frames are chosen: a box
    that has turned by the first chosen frame still gets its own shape as proxy.
    """
    from ..io.sequence import find_frames

    if frames is None:
        return None
    whole = find_sources(find_frames(input), particles)
    first = min(whole.body_files, default=None)
    if first is None or first >= numbers[0]:
        return None
    frame = read_body_frame(whole.body_files[first], particles, case)
    return (first, frame) if frame is not None and len(frame) else None


def _case_xml_beside(path: str) -> Path | None:
    """The GenCase XML beside the data or in the case folder above it."""
    from ..io.dualsphysics_case import find_case_xml

    return find_case_xml(Path(path).parent)


def _read_case(case_xml: Path | None) -> dict:
    from ..io.dualsphysics_case import read_case

    return read_case(case_xml) if case_xml is not None else {}


def _missing_bodies_note(sources, case, case_xml, particles, mk, tracks) -> str | None:
    """One line naming the bodies the case declares but no file holds, and the files looked for."""
    expected = {b["mk"]: b["type"] for b in declared_bodies(case, particles, mk)}
    declared_by = case_xml.name if case_xml is not None else None
    if sources.exported:
        in_bound = bound_bodies(sources.bound_file, particles, mk)
        for body_mk, kind in in_bound.items():
            expected.setdefault(body_mk, kind)
        if in_bound and declared_by is None:
            declared_by = os.path.basename(sources.bound_file)
    missing = sorted(set(expected) - {t.mk for t in tracks})
    if not missing:
        return None
    kinds = sorted({expected[m] for m in missing})
    bodies = "body" if len(missing) == 1 else "bodies"
    return (
        f"{'/'.join(kinds)} {bodies} Mk {', '.join(map(str, missing))} of {declared_by} "
        f"not found: looked for {' and '.join(sources.looked_for[k] for k in kinds)}"
    )


def _boundary_for(
    bound_file: str | None, case_xml: Path | None, case: dict, body_mks
) -> tuple[list[Mesh], str]:
    """Outlines from the case XML, else the fixed particles of ``bound_file`` when it has them."""
    from ..io import read_particles

    exclude = [m for m in body_mks if m is not None]
    if case_xml is not None:
        meshes, source = boundary_meshes(case_xml=case_xml, exclude_mk=exclude)
        if meshes:
            return meshes, source
    if bound_file is None:
        return [], "none"
    try:
        fixed = read_particles(bound_file, particles="fixed")
    except InputError:
        return [], "none"
    if "Type" not in fixed.arrays:
        return [], "none"  # cannot tell the boundary from the fluid
    dp = fixed.meta.get("dp") or case.get("dp")
    if not dp:
        return [], "none"
    return boundary_meshes(fixed, spacing=dp, exclude_mk=exclude)
