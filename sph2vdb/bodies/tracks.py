"""``bodies.json``: body tracks written and read back (format in ``docs/output-layout.md``)."""

from __future__ import annotations

import json
import math
import os
from collections.abc import Sequence

import numpy as np

from ..errors import InputError
from ..output_layout import BODIES_FILE, BODIES_FORMAT, BODIES_VERSION, read_bodies, write_text
from .fit import BodyTrack


def _finite_or_none(value: float):
    return None if value is None or not math.isfinite(value) else float(value)


def _track_to_dict(track: BodyTrack) -> dict:
    frames = []
    quaternions = track.quaternions()
    for i in range(len(track)):
        frames.append(
            {
                "number": int(track.numbers[i]),
                "time": _finite_or_none(track.times[i]),
                "rotation": [[float(v) for v in row] for row in track.rotations[i]],
                "translation": [float(v) for v in track.translations[i]],
                "quaternion": [float(v) for v in quaternions[i]],
                "rms": float(track.rms[i]),
                "max_error": float(track.max_error[i]),
            }
        )
    return {
        "mk": track.mk,
        "name": track.name,
        "kind": track.kind,
        "count": int(track.count),
        "dp": _finite_or_none(track.dp),
        "centroid": [float(v) for v in track.centroid],
        "bounds": {
            "min": [float(v) for v in track.bounds_min],
            "max": [float(v) for v in track.bounds_max],
        },
        "frames": frames,
    }


def write_bodies_json(
    path: str | os.PathLike, tracks: Sequence[BodyTrack], *, extra: dict | None = None
) -> str:
    """Write tracks to ``bodies.json`` (format in ``docs/output-layout.md``), atomically.

    Parameters
    ----------
    path : str or os.PathLike
        The file, or an output folder (then ``bodies.json`` in it).
    tracks : sequence of BodyTrack
    extra : dict, optional
        More top-level entries (``boundary`` from :func:`bodies_from_sequence`).

    Returns
    -------
    str
        The path written.
    """
    from ..version import CREATOR

    path = os.fspath(path)
    if os.path.isdir(path):
        path = os.path.join(path, BODIES_FILE)
    document = {
        "format": BODIES_FORMAT,
        "version": BODIES_VERSION,
        "creator": CREATOR,
        "units": "m",
        "bodies": [_track_to_dict(t) for t in tracks],
    }
    document.update(extra or {})
    # One line a frame: long sequences stay readable and diffable.
    lines = {}
    for body in document["bodies"]:
        for i, frame in enumerate(body["frames"]):
            tag = f"@frame-{len(lines)}@"
            lines[f'"{tag}"'] = json.dumps(frame, separators=(", ", ": "))
            body["frames"][i] = tag
    text = json.dumps(document, indent=1)
    for tag, line in lines.items():
        text = text.replace(tag, line, 1)
    write_text(path, text + "\n")
    return path


def read_bodies_json(path: str | os.PathLike) -> list[BodyTrack]:
    """Read ``bodies.json`` back into :class:`BodyTrack` objects (without particle ids/positions).

    Raises
    ------
    InputError
        When the file is missing, not JSON, or not a bodies file of a known version.
    """
    document = read_bodies(path)
    path = document["path"]
    tracks = []
    try:
        for body in document["bodies"]:
            frames = body["frames"]
            tracks.append(
                BodyTrack(
                    mk=body.get("mk"),
                    name=body["name"],
                    kind=body.get("kind", "body"),
                    count=int(body.get("count", 0)),
                    centroid=np.array(body["centroid"], dtype=np.float64),
                    bounds_min=np.array(body["bounds"]["min"], dtype=np.float64),
                    bounds_max=np.array(body["bounds"]["max"], dtype=np.float64),
                    numbers=np.array([f["number"] for f in frames], dtype=np.int64),
                    times=np.array(
                        [np.nan if f.get("time") is None else f["time"] for f in frames],
                        dtype=np.float64,
                    ),
                    rotations=np.array([f["rotation"] for f in frames], dtype=np.float64).reshape(
                        -1, 3, 3
                    ),
                    translations=np.array(
                        [f["translation"] for f in frames], dtype=np.float64
                    ).reshape(-1, 3),
                    rms=np.array([f.get("rms", np.nan) for f in frames], dtype=np.float64),
                    max_error=np.array(
                        [f.get("max_error", np.nan) for f in frames], dtype=np.float64
                    ),
                    dp=body.get("dp"),
                )
            )
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(path, f"corrupt body entry ({exc})") from exc
    return tracks
