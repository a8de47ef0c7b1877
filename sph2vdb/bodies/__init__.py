"""Rigid bodies of an SPH run: per-frame rigid transforms, ``bodies.json``, the static boundary.

DualSPHysics moves floating and moving bodies as rigid sets of boundary particles.
Rendering wants a mesh that keeps its texture while it moves, so instead of
re-meshing the particles every frame we fit one rigid transform per frame
(least squares, Kabsch with a guard against reflections) that maps the body's
particles at the first frame (its *rest pose*) onto their positions at that
frame.  Particles are matched across frames by ``Idp``, because the solver
reorders them between outputs.

The fixed boundary (tank, obstacles) does not move; :func:`boundary_meshes`
turns it into a static mesh, preferring GenCase's own shape outlines
(``<Case>_<Shape>_Dp.vtk``, real polygons) and falling back to a voxel surface of
the boundary particles when there are none.

Examples
--------
>>> import sph2vdb.bodies as bodies
>>> info = bodies.bodies_from_sequence("dambreak_box_v54/data", "out")  # doctest: +SKIP
>>> tracks = bodies.read_bodies_json("out/bodies.json")  # doctest: +SKIP
>>> tracks[0].mk, tracks[0].rms.max() < 1e-4  # doctest: +SKIP
(60, True)
"""

from __future__ import annotations

import json
import math
import os
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..frame import ParticleFrame
from ..output_layout import (
    BODIES_FILE,
    BODIES_FORMAT,
    BODIES_VERSION,
    BOUNDARY_FILE,
    frame_time,
    read_bodies,
    write_text,
)

# DualSPHysics' particle type codes, as PartVTK and the bi4 reader write them in ``Type``.
TYPE_FIXED, TYPE_MOVING, TYPE_FLOATING = 0, 1, 2
_KIND_OF_TYPE = {TYPE_MOVING: "moving", TYPE_FLOATING: "floating"}


# --------------------------------------------------------------------------- fitting


def fit_rigid(rest: np.ndarray, current: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Least-squares rigid transform from one point set onto another (Kabsch).

    Parameters
    ----------
    rest, current : ndarray, shape (N, 3)
        Corresponding points (row i of one is row i of the other).

    Returns
    -------
    rotation : ndarray, float64, shape (3, 3)
        A proper rotation (determinant +1, never a reflection).
    translation : ndarray, float64, shape (3,)
        So that ``current ≈ rest @ rotation.T + translation``.
    rms : float
        Root-mean-square distance between the transformed ``rest`` and ``current``.

    Notes
    -----
    With fewer than three non-collinear points the rotation about their line is
    undetermined; the one returned is still a proper rotation that fits them.

    Examples
    --------
    >>> import numpy as np
    >>> p = np.random.default_rng(0).normal(size=(10, 3))
    >>> r, t, rms = fit_rigid(p, p + [1.0, 0.0, 0.0])
    >>> np.allclose(r, np.eye(3)), np.allclose(t, [1, 0, 0]), rms < 1e-12
    (True, True, True)
    """
    p = np.asarray(rest, dtype=np.float64).reshape(-1, 3)
    q = np.asarray(current, dtype=np.float64).reshape(-1, 3)
    if len(p) != len(q) or len(p) == 0:
        raise ValueError(f"need two equally long, non-empty point sets, got {len(p)} and {len(q)}")
    cp, cq = p.mean(axis=0), q.mean(axis=0)
    u, _, vt = np.linalg.svd((p - cp).T @ (q - cq))
    # Flip the weakest axis when the best orthogonal fit is a mirror image.
    d = 1.0 if np.linalg.det(vt.T @ u.T) >= 0.0 else -1.0
    rotation = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    translation = cq - rotation @ cp
    residual = p @ rotation.T + translation - q
    rms = float(np.sqrt(np.mean(np.einsum("ij,ij->i", residual, residual))))
    return rotation, translation, rms


def rotation_to_quaternion(rotation: np.ndarray) -> np.ndarray:
    """Unit quaternion ``(w, x, y, z)`` of a rotation matrix, with ``w >= 0``.

    Uses the largest of the four diagonal combinations as pivot so it stays
    accurate for rotations near 180 degrees.
    """
    m = np.asarray(rotation, dtype=np.float64)
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    candidates = (trace, m[0, 0], m[1, 1], m[2, 2])
    pivot = int(np.argmax(candidates))
    if pivot == 0:
        s = 2.0 * math.sqrt(max(1.0 + trace, 0.0))
        q = (0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s)
    elif pivot == 1:
        s = 2.0 * math.sqrt(max(1.0 + m[0, 0] - m[1, 1] - m[2, 2], 0.0))
        q = ((m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s)
    elif pivot == 2:
        s = 2.0 * math.sqrt(max(1.0 + m[1, 1] - m[0, 0] - m[2, 2], 0.0))
        q = ((m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s)
    else:
        s = 2.0 * math.sqrt(max(1.0 + m[2, 2] - m[0, 0] - m[1, 1], 0.0))
        q = ((m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s)
    q = np.array(q) / np.linalg.norm(q)
    return -q if q[0] < 0 else q


def continuous_quaternions(quaternions: np.ndarray) -> np.ndarray:
    """Flip signs so consecutive quaternions lie in the same hemisphere.

    ``q`` and ``-q`` are the same rotation, but interpolating between keys of
    opposite sign swings the long way round; choosing each sign against the
    previous key keeps the interpolation on the short arc.
    """
    q = np.array(quaternions, dtype=np.float64).reshape(-1, 4)
    for i in range(1, len(q)):
        if np.dot(q[i - 1], q[i]) < 0.0:
            q[i] = -q[i]
    return q


@dataclass
class BodyTrack:
    """One rigid body's motion over a sequence.

    Frame ``i`` maps a rest position ``p`` to ``rotations[i] @ p + translations[i]``.

    Attributes
    ----------
    mk : int or None
        The body's Mk (as PartVTK writes it); None when the input had no ``Mk``.
    name : str
        ``"floating_mk60"``-style label used for objects in Blender.
    kind : str
        ``"floating"``, ``"moving"`` or ``"body"`` (unknown).
    ids : ndarray of uint32 or None
        The particles' ``Idp``, sorted (None after :func:`read_bodies_json`).
    rest_positions : ndarray (N, 3) or None
        Positions at the first frame, in ``ids`` order (None after reading JSON).
    count : int
        Number of particles in the body.
    centroid : ndarray (3,)
        Mean rest position (the centre of mass for DualSPHysics' equal-mass particles).
    bounds_min, bounds_max : ndarray (3,)
        Axis-aligned bounds of the rest particle centres.
    dp : float or None
        Particle spacing: the body's surface lies about ``dp / 2`` beyond its particle centres.
    numbers, times, rotations, translations, rms, max_error : ndarray
        Per frame: source frame number, time in s (NaN when unknown), (3, 3)
        rotation, (3,) translation, RMS and largest residual of the fit in metres.
    """

    mk: int | None
    name: str
    kind: str
    count: int
    centroid: np.ndarray
    bounds_min: np.ndarray
    bounds_max: np.ndarray
    numbers: np.ndarray
    times: np.ndarray
    rotations: np.ndarray
    translations: np.ndarray
    rms: np.ndarray
    max_error: np.ndarray
    dp: float | None = None
    ids: np.ndarray | None = None
    rest_positions: np.ndarray | None = field(default=None, repr=False)

    def __len__(self) -> int:
        return len(self.numbers)

    def transform(self, points: np.ndarray, index: int) -> np.ndarray:
        """Move rest-pose ``points`` (N, 3) to where they are at frame ``index``."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        return p @ self.rotations[index].T + self.translations[index]

    def centres(self) -> np.ndarray:
        """The rest centroid carried along the motion: shape (F, 3)."""
        return np.einsum("fij,j->fi", self.rotations, self.centroid) + self.translations

    def quaternions(self) -> np.ndarray:
        """Per-frame rotations as sign-continuous unit quaternions ``(w, x, y, z)``: (F, 4)."""
        return continuous_quaternions([rotation_to_quaternion(r) for r in self.rotations])


def _body_keys(frame: ParticleFrame, mk) -> np.ndarray:
    """Body key of every particle: its Mk, else its Type, else one body for all."""
    if "Mk" in frame.arrays:
        return frame.arrays["Mk"].astype(np.int64)
    if "Type" in frame.arrays:
        return -1 - frame.arrays["Type"].astype(np.int64)  # negative: a type, not an Mk
    if mk is not None:
        raise InputError(frame.source, "has no Mk array to select bodies by Mk")
    return np.full(len(frame), -100, dtype=np.int64)


def _describe_key(key: int, frame: ParticleFrame) -> tuple[int | None, str, str]:
    """(mk, name, kind) for a body key from :func:`_body_keys`."""
    if key >= 0:
        kind = "body"
        if "Type" in frame.arrays:
            types = frame.arrays["Type"][frame.arrays["Mk"] == key]
            kind = _KIND_OF_TYPE.get(int(types[0]), "body") if len(types) else "body"
        for entry in frame.meta.get("floatings", []) or []:
            if entry.get("mk") == key:
                kind = entry.get("type", kind) or kind
        return key, f"{kind}_mk{key}", kind
    if key == -100:
        return None, "body", "body"
    kind = _KIND_OF_TYPE.get(-1 - key, "body")
    return None, kind, kind


def _selected(keys: np.ndarray, mk) -> list[int]:
    found = [int(k) for k in np.unique(keys)]
    if mk is None:
        return found
    wanted = {int(m) for m in (mk if isinstance(mk, Iterable) else [mk])}
    return [k for k in found if k in wanted]


def _spacing(points: np.ndarray, frame: ParticleFrame) -> float | None:
    """The case's dp, else the rest body's median nearest-neighbour distance (a rigid lattice)."""
    dp = frame.meta.get("dp")
    if dp:
        return float(dp)
    if len(points) < 2:
        return None
    # A few sample particles against all of them: O(N) memory, enough for a lattice's spacing.
    nearest = []
    for p in points[:: max(1, len(points) // 64)]:
        d = np.linalg.norm(points - p, axis=1)
        d = d[d > 0]
        if len(d):
            nearest.append(d.min())
    return float(np.median(nearest)) if nearest else None


def fit_bodies(
    frames: Sequence[ParticleFrame],
    mk=None,
    *,
    numbers: Sequence[int] | None = None,
    times: Sequence[float | None] | None = None,
) -> list[BodyTrack]:
    """Fit each rigid body's transform at every frame relative to the first frame.

    Parameters
    ----------
    frames : sequence of ParticleFrame
        The body particles of each frame (e.g. ``read_particles(path,
        particles="floating")``), each with an ``Idp`` array.  Bodies are told
        apart by ``Mk``; without it, by ``Type``; without both the frame is one body.
    mk : int or iterable of int, optional
        Fit only these Mk values.
    numbers : sequence of int, optional
        The frames' source numbers (default 0, 1, 2, ...).
    times : sequence of float, optional
        The frames' times in s (default ``frame.time``).

    Returns
    -------
    list of BodyTrack
        One per body, ordered by Mk.

    Raises
    ------
    InputError
        When a frame lacks ``Idp``, a body loses too many particles to be
        fitted, or ``mk`` selects nothing.
    """
    if not frames:
        raise ValueError("no frames to fit")
    numbers = list(range(len(frames))) if numbers is None else [int(n) for n in numbers]
    if len(numbers) != len(frames):
        raise ValueError(f"{len(numbers)} frame numbers for {len(frames)} frames")
    if times is None:
        times = [f.time for f in frames]
    times = np.array([np.nan if t is None else float(t) for t in times], dtype=np.float64)
    for frame in frames:
        if "Idp" not in frame.arrays:
            raise InputError(frame.source, "has no Idp array: body particles cannot be matched")
    first = frames[0]
    first_keys = _body_keys(first, mk)
    keys = _selected(first_keys, mk)
    if not keys:
        raise InputError(first.source, f"holds no body particles with Mk {mk}")

    tracks = []
    for key in keys:
        rest_mask = first_keys == key
        order = np.argsort(first.arrays["Idp"][rest_mask], kind="stable")
        ids = first.arrays["Idp"][rest_mask][order]
        rest = first.positions[rest_mask][order].astype(np.float64)
        need = min(3, len(ids))
        rotations = np.empty((len(frames), 3, 3))
        translations = np.empty((len(frames), 3))
        rms = np.empty(len(frames))
        worst = np.empty(len(frames))
        for i, frame in enumerate(frames):
            mask = _body_keys(frame, mk) == key
            frame_ids = frame.arrays["Idp"][mask]
            at = np.searchsorted(ids, frame_ids)
            at = np.minimum(at, len(ids) - 1)
            known = ids[at] == frame_ids  # particles created or renumbered later are ignored
            if known.sum() < need:
                raise InputError(
                    frame.source,
                    f"body {key} keeps {int(known.sum())} of {len(ids)} particles: too few to fit",
                )
            p = rest[at[known]]
            q = frame.positions[mask][known].astype(np.float64)
            rotations[i], translations[i], rms[i] = fit_rigid(p, q)
            residual = p @ rotations[i].T + translations[i] - q
            worst[i] = float(np.sqrt(np.einsum("ij,ij->i", residual, residual).max()))
        mk_value, name, kind = _describe_key(key, first)
        tracks.append(
            BodyTrack(
                mk=mk_value,
                name=name,
                kind=kind,
                count=len(ids),
                centroid=rest.mean(axis=0),
                bounds_min=rest.min(axis=0),
                bounds_max=rest.max(axis=0),
                numbers=np.array(numbers, dtype=np.int64),
                times=times.copy(),
                rotations=rotations,
                translations=translations,
                rms=rms,
                max_error=worst,
                dp=_spacing(rest, first),
                ids=ids,
                rest_positions=rest,
            )
        )
    return tracks


# --------------------------------------------------------------------------- bodies.json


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


# --------------------------------------------------------------------------- static boundary


@dataclass
class Mesh:
    """A polygon mesh in world space: ``faces`` are lists of vertex indices."""

    name: str
    vertices: np.ndarray
    faces: list[list[int]]
    mk: int | None = None


def boundary_points(frame: ParticleFrame, mk=None) -> np.ndarray:
    """Positions (N, 3, float64) of a frame's fixed boundary particles.

    Parameters
    ----------
    frame : ParticleFrame
        Any frame; with a ``Type`` array only fixed particles (type 0) are kept,
        without one every particle counts (e.g. ``read_particles(path, particles="fixed")``).
    mk : int or iterable of int, optional
        Keep only these Mk values (needs ``Mk``).
    """
    keep = np.ones(len(frame), dtype=bool)
    if "Type" in frame.arrays:
        keep &= frame.arrays["Type"] == TYPE_FIXED
    if mk is not None:
        if "Mk" not in frame.arrays:
            raise InputError(frame.source, "has no Mk array to select boundary particles by Mk")
        wanted = list(mk) if isinstance(mk, Iterable) else [mk]
        keep &= np.isin(frame.arrays["Mk"], wanted)
    return frame.positions[keep].astype(np.float64)


def voxel_surface(points: np.ndarray, spacing: float, name: str = "boundary") -> Mesh:
    """A closed, blocky surface around the cubes of side ``spacing`` centred on ``points``.

    Boundary particles sit on a lattice of spacing dp, so cubes of side dp around
    them tile the walls exactly: flat, axis-aligned walls come out exact (their
    faces dp/2 outside the particle centres, where the solid's surface is), and
    curved ones as a dp-sized staircase.  Only the faces between a filled and an
    empty cell are emitted.
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(points) == 0:
        return Mesh(name, np.zeros((0, 3)), [])
    origin = points.min(axis=0)
    cells = np.unique(np.rint((points - origin) / spacing).astype(np.int64), axis=0)
    span = cells.max(axis=0) + 3

    def key(c):
        c = c + 1  # shifted so neighbours at -1 stay non-negative in the key
        return (c[:, 0] * span[1] + c[:, 1]) * span[2] + c[:, 2]

    filled = np.sort(key(cells))
    corners_of_face = {
        # axis, side -> the four corner offsets (in half-cell units) of that face, counter-clockwise
        (0, 1): [(1, -1, -1), (1, 1, -1), (1, 1, 1), (1, -1, 1)],
        (0, -1): [(-1, -1, -1), (-1, -1, 1), (-1, 1, 1), (-1, 1, -1)],
        (1, 1): [(-1, 1, -1), (-1, 1, 1), (1, 1, 1), (1, 1, -1)],
        (1, -1): [(-1, -1, -1), (1, -1, -1), (1, -1, 1), (-1, -1, 1)],
        (2, 1): [(-1, -1, 1), (1, -1, 1), (1, 1, 1), (-1, 1, 1)],
        (2, -1): [(-1, -1, -1), (-1, 1, -1), (1, 1, -1), (1, -1, -1)],
    }
    corner_lists = []
    for (axis, side), corners in corners_of_face.items():
        step = np.zeros(3, dtype=np.int64)
        step[axis] = side
        neighbour = key(cells + step)
        at = np.minimum(np.searchsorted(filled, neighbour), len(filled) - 1)
        open_cells = cells[filled[at] != neighbour]
        for corner in corners:
            corner_lists.append(2 * open_cells + np.array(corner))
    # corner_lists holds, per face direction, 4 arrays; stack into (faces, 4, 3) in doubled units.
    quads = []
    for start in range(0, len(corner_lists), 4):
        quads.append(np.stack(corner_lists[start : start + 4], axis=1))
    quads = np.concatenate(quads, axis=0)
    unique, inverse = np.unique(quads.reshape(-1, 3), axis=0, return_inverse=True)
    vertices = origin + unique * (spacing / 2.0)
    faces = inverse.reshape(-1, 4).tolist()
    return Mesh(name, vertices, faces)


def _read_outline(path: Path) -> tuple[np.ndarray, list[list[int]], np.ndarray | None]:
    """Points, polygons and per-polygon Mk of a GenCase shape outline (legacy VTK polydata)."""
    import vtk
    from vtk.util.numpy_support import vtk_to_numpy

    reader = vtk.vtkPolyDataReader()
    reader.SetFileName(os.fspath(path))
    reader.Update()
    data = reader.GetOutput()
    if data is None or data.GetPoints() is None or data.GetNumberOfPolys() == 0:
        raise InputError(path, "holds no polygons")
    points = vtk_to_numpy(data.GetPoints().GetData()).astype(np.float64)
    polys = data.GetPolys()
    offsets = vtk_to_numpy(polys.GetOffsetsArray()).astype(np.int64)
    connectivity = vtk_to_numpy(polys.GetConnectivityArray()).astype(np.int64)
    if connectivity.size and (connectivity.max() >= len(points) or connectivity.min() < 0):
        raise InputError(path, "corrupt: polygons refer to missing points")
    faces = [connectivity[a:b].tolist() for a, b in zip(offsets[:-1], offsets[1:], strict=True)]
    mk_array = data.GetCellData().GetArray("Mk")
    mks = vtk_to_numpy(mk_array).astype(np.int64) if mk_array is not None else None
    if mks is not None and len(mks) != len(faces):
        raise InputError(path, f"corrupt: {len(mks)} Mk values for {len(faces)} polygons")
    return points, faces, mks


def _outline_files(case_xml: Path) -> list[tuple[Path, set[int]]]:
    """GenCase's ``<vtkout>`` list: (outline file, its Mk values) beside the case XML."""
    try:
        root = ET.parse(case_xml).getroot()
    except (OSError, ET.ParseError):
        return []
    found = []
    for entry in root.iter("vtkfile"):
        name = entry.get("name")
        if not name:
            continue
        path = case_xml.parent / name
        mks = {int(m) for m in (entry.get("mk") or "").split(",") if m.strip().isdigit()}
        if path.is_file():
            found.append((path, mks))
    return found


def outline_meshes(case_xml: str | os.PathLike, exclude_mk: Iterable[int] = ()) -> list[Mesh]:
    """Static meshes from GenCase's shape outlines listed in a case XML.

    GenCase writes one ``<Case>_<Shape>_Dp.vtk`` per ``<shapeout>`` of the case,
    with the shapes' polygons on the outer particle layer and an ``Mk`` per
    polygon.  One :class:`Mesh` is returned per Mk, leaving out ``exclude_mk``
    (the bodies, which move).
    """
    case_xml = Path(case_xml)
    excluded = {int(m) for m in exclude_mk}
    by_mk: dict[int | None, tuple[list, list]] = {}
    for path, file_mks in _outline_files(case_xml):
        if file_mks and file_mks <= excluded:
            continue
        points, faces, mks = _read_outline(path)
        for i, face in enumerate(faces):
            mk = int(mks[i]) if mks is not None else None
            if mk in excluded:
                continue
            verts, polys = by_mk.setdefault(mk, ([], []))
            base = sum(len(v) for v in verts)
            verts.append(points[face])
            polys.append(list(range(base, base + len(face))))
    meshes = []
    for mk, (verts, polys) in sorted(by_mk.items(), key=lambda kv: (kv[0] is None, kv[0] or 0)):
        vertices = np.concatenate(verts)
        # Share corners between the polygons of one Mk so the mesh is connected.
        unique, inverse = np.unique(np.round(vertices, 7), axis=0, return_inverse=True)
        faces = [[int(inverse[i]) for i in poly] for poly in polys]
        meshes.append(Mesh(f"boundary_mk{mk}" if mk is not None else "boundary", unique, faces, mk))
    return meshes


def boundary_meshes(
    frame: ParticleFrame | None = None,
    *,
    case_xml: str | os.PathLike | None = None,
    spacing: float | None = None,
    exclude_mk: Iterable[int] = (),
) -> tuple[list[Mesh], str]:
    """The static boundary as meshes, by the simplest route that works.

    1. GenCase's shape outlines, when ``case_xml`` (or ``frame.meta["case_xml"]``)
       lists them: exact polygons, one mesh per Mk.
    2. Otherwise a voxel surface of the frame's fixed particles
       (:func:`voxel_surface`, cell = ``spacing`` or the case's dp), one mesh per Mk.

    Returns
    -------
    meshes : list of Mesh
    source : str
        ``"outlines"``, ``"particles"`` or ``"none"``.
    """
    exclude = set(exclude_mk)
    if case_xml is None and frame is not None:
        case_xml = frame.meta.get("case_xml")
    if case_xml is not None and Path(case_xml).is_file():
        meshes = outline_meshes(case_xml, exclude)
        if meshes:
            return meshes, "outlines"
    if frame is None:
        return [], "none"
    spacing = spacing or frame.meta.get("dp")
    if not spacing:
        raise InputError(frame.source, "the boundary spacing is unknown: pass spacing=dp")
    meshes = []
    groups = np.unique(frame.arrays["Mk"]) if "Mk" in frame.arrays else [None]
    for mk in groups:
        if mk is not None and int(mk) in exclude:
            continue
        points = boundary_points(frame, None if mk is None else int(mk))
        if len(points):
            name = "boundary" if mk is None else f"boundary_mk{int(mk)}"
            mesh = voxel_surface(points, float(spacing), name)
            mesh.mk = None if mk is None else int(mk)
            meshes.append(mesh)
    return meshes, "particles" if meshes else "none"


def write_obj(path: str | os.PathLike, meshes: Sequence[Mesh]) -> str:
    """Write meshes as one Wavefront OBJ (an ``o`` group per mesh), atomically."""
    path = os.fspath(path)
    lines = ["# sph2vdb static boundary (world space, metres, Z up)"]
    base = 1
    for mesh in meshes:
        lines.append(f"o {mesh.name}")
        lines.extend(f"v {x:.7g} {y:.7g} {z:.7g}" for x, y, z in mesh.vertices)
        lines.extend("f " + " ".join(str(base + i) for i in face) for face in mesh.faces)
        base += len(mesh.vertices)
    write_text(path, "\n".join(lines) + "\n")
    return path


# --------------------------------------------------------------------------- the CLI's entry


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
