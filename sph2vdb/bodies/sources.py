"""Where a sequence's bodies and fixed boundary particles are kept, and what the case declares.

DualSPHysics' own output (``Part_NNNN.bi4``) holds every kind of particle in
each file, so a ``.bi4`` sequence is its own source of bodies.  PartVTK exports
the kinds apart, beside each other in one folder: ``PartFluid_NNNN.vtk`` (what
gets meshed), ``PartFloating_NNNN.vtk`` and ``PartMoving_NNNN.vtk`` (the bodies'
particles, a file a frame) and ``PartBound_NNNN.vtk`` (the fixed boundary,
usually of frame 0 only, as it does not move).  For a ``PartFluid`` sequence the
bodies are read from its ``PartFloating``/``PartMoving`` siblings of the same
frame numbers, and the fixed boundary from the first ``PartBound`` file.

PartVTK writes only the arrays it is asked for.  A body file's kind is known from
its name, so a missing ``Type`` is filled in from it, and a missing ``Mk`` is
recovered from ``Idp`` and the case XML's id blocks (GenCase numbers particles
block by block, one block an Mk).
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..frame import ParticleFrame
from .fit import TYPE_FLOATING, TYPE_MOVING

#: PartVTK's file-name prefixes (its documented ``-savevtk`` names).
FLUID_PREFIX = "PartFluid"
BOUND_PREFIX = "PartBound"
BODY_PREFIXES = {"PartFloating": TYPE_FLOATING, "PartMoving": TYPE_MOVING}

#: Which body files serve each ``particles=`` choice of :func:`bodies_from_sequence`.
_PREFIXES_OF = {
    "floating": ("PartFloating",),
    "moving": ("PartMoving",),
    "boundary": ("PartFloating", "PartMoving"),
}
_KIND_OF_BLOCK = {"floating": TYPE_FLOATING, "moving": TYPE_MOVING}
_KIND_NAMES = {code: name for name, code in _KIND_OF_BLOCK.items()}
_KINDS_OF = {
    "floating": (TYPE_FLOATING,),
    "moving": (TYPE_MOVING,),
    "boundary": (TYPE_FLOATING, TYPE_MOVING),
}


@dataclass
class BodySources:
    """The files that hold a sequence's bodies and fixed boundary.

    Attributes
    ----------
    body_files : dict of int to list of str
        Per frame number, the files holding that frame's body particles (for a
        ``.bi4`` sequence the frame's own file).
    exported : bool
        True when the bodies come from PartVTK's per-kind exports.
    looked_for : dict of str to str
        Per kind (``"floating"``, ``"moving"``), where its bodies were looked for
        (``.../PartFloating_NNNN.vtk``), for messages.
    bound_file : str or None
        The file whose fixed particles make the boundary when there are no outlines.
    """

    body_files: dict[int, list[str]] = field(default_factory=dict)
    exported: bool = False
    looked_for: dict[str, str] = field(default_factory=dict)
    bound_file: str | None = None


def find_sources(tasks, particles: str) -> BodySources:
    """The body and boundary files of a sequence (see the module notes).

    Parameters
    ----------
    tasks : list of FrameFile
        The sequence, as :func:`sph2vdb.io.sequence.find_frames` returns it.
    particles : {"floating", "moving", "boundary"}
        Which bodies are wanted.
    """
    first = Path(tasks[0].path)
    if not first.name.startswith(FLUID_PREFIX):
        return BodySources(
            body_files={t.number: [t.path] for t in tasks},
            looked_for=dict.fromkeys(_KIND_OF_BLOCK, str(first.parent / _pattern(first.name))),
            bound_file=tasks[0].path,
        )
    sources = BodySources(exported=True, bound_file=_first_bound_file(first))
    for prefix in _PREFIXES_OF[particles]:
        kind = _KIND_NAMES[BODY_PREFIXES[prefix]]
        sources.looked_for[kind] = str(first.parent / _pattern(_sibling(first.name, prefix)))
        for task in tasks:
            path = Path(task.path)
            sibling = path.parent / _sibling(path.name, prefix)
            if sibling.is_file():
                sources.body_files.setdefault(task.number, []).append(os.fspath(sibling))
    return sources


def _sibling(name: str, prefix: str) -> str:
    return prefix + name[len(FLUID_PREFIX) :]


def _pattern(name: str) -> str:
    """``PartFloating_0007.vtk`` -> ``PartFloating_NNNN.vtk``: a file name as a sequence."""
    from ..io.sequence import last_digits

    match = last_digits(name)
    if match is None:
        return name
    return name[: match.start()] + "N" * len(match.group()) + name[match.end() :]


def _first_bound_file(fluid_file: Path) -> str | None:
    """The lowest-numbered ``PartBound`` file beside a ``PartFluid`` one, with its suffix."""
    from ..io.sequence import name_number

    suffix = fluid_file.suffix
    found = sorted(
        (name_number(os.fspath(p), default=-1), os.fspath(p))
        for p in fluid_file.parent.glob(f"{BOUND_PREFIX}*{suffix}")
        if p.is_file()
    )
    return found[0][1] if found else None


def read_body_frame(paths: list[str], particles: str, case: dict) -> ParticleFrame | None:
    """The body particles of one frame, from its files, with the case's facts in ``meta``.

    The frame is empty when the files hold no bodies of the kinds wanted; None
    when they cannot tell bodies from other particles (no ``Type`` or ``Mk``, not
    an export).
    """
    from ..io import read_particles
    from ..io.bi4 import case_mk_of_ids

    parts = []
    for path in paths:
        frame = read_particles(path, particles="all")
        prefix = next((p for p in BODY_PREFIXES if Path(path).name.startswith(p)), None)
        if "Type" not in frame.arrays and prefix is not None:
            frame.arrays["Type"] = np.full(len(frame), BODY_PREFIXES[prefix], dtype=np.uint8)
        if "Type" not in frame.arrays and "Mk" not in frame.arrays:
            return None  # no particle kinds: the file is not a body's
        if "Type" in frame.arrays:
            frame = frame.select(np.isin(frame.arrays["Type"], _KINDS_OF[particles]))
        if "Mk" not in frame.arrays and "Idp" in frame.arrays and case.get("mk_blocks"):
            frame.arrays["Mk"] = case_mk_of_ids(frame.arrays["Idp"], case)
        parts.append(frame)
    frame = _joined(parts)
    for key, value in case.items():
        frame.meta.setdefault(key, value)
    return frame


def _joined(parts: list[ParticleFrame]) -> ParticleFrame:
    """One frame of several files' particles (positions and the arrays all of them have)."""
    if len(parts) == 1:
        return parts[0]
    names = set.intersection(*(set(p.arrays) for p in parts))
    return ParticleFrame(
        positions=np.concatenate([p.positions for p in parts]),
        arrays={n: np.concatenate([p.arrays[n] for p in parts]) for n in sorted(names)},
        time=parts[0].time,
        source=parts[0].source,
        meta=dict(parts[0].meta),
    )


def declared_bodies(case: dict, particles: str, mk=None) -> list[dict]:
    """The case XML's floating/moving blocks of the kinds wanted (and Mk, when given)."""
    wanted = _KINDS_OF[particles]
    blocks = [b for b in case.get("mk_blocks", []) if _KIND_OF_BLOCK.get(b["type"]) in wanted]
    return [b for b in blocks if _chosen(b["mk"], mk)]


def _chosen(body_mk: int, mk) -> bool:
    """Whether a body's Mk is among ``mk`` (an Mk, several, or None for all)."""
    if mk is None:
        return True
    return int(body_mk) in {int(m) for m in (mk if isinstance(mk, Iterable) else [mk])}


def bound_bodies(path: str | None, particles: str, mk=None) -> dict[int, str]:
    """Body Mk -> kind of the non-fixed particles a ``PartBound`` file holds (frame 0)."""
    from ..io import read_particles

    if path is None:
        return {}
    try:
        frame = read_particles(path, particles="all")
    except InputError:
        return {}
    kinds, mks = frame.arrays.get("Type"), frame.arrays.get("Mk")
    if kinds is None or mks is None:
        return {}
    keep = np.isin(kinds, _KINDS_OF[particles])
    pairs = {(int(m), int(t)) for m, t in zip(mks[keep], kinds[keep], strict=True)}
    return {m: _KIND_NAMES[t] for m, t in pairs if _chosen(m, mk)}
