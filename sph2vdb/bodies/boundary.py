"""The static boundary (tank, obstacles) as meshes: GenCase outlines, else a voxel surface."""

from __future__ import annotations

import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..frame import ParticleFrame
from ..io import vtk_legacy
from ..io.dualsphysics_case import parse_case_xml
from ..output_layout import write_text
from .fit import TYPE_FIXED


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
    parsed = vtk_legacy.parse(path, polygons=True)
    if parsed["polygons"] is None or len(parsed["polygons"][0]) < 2:
        raise InputError(path, "holds no polygons")
    offsets, connectivity = parsed["polygons"]
    faces = [connectivity[a:b].tolist() for a, b in zip(offsets[:-1], offsets[1:], strict=True)]
    mks = parsed["polygon_data"].get("Mk")
    if mks is not None:
        mks = np.asarray(mks, np.int64).reshape(-1)
    return np.asarray(parsed["points"], np.float64), faces, mks


def _outline_files(case_xml: Path) -> list[tuple[Path, set[int]]]:
    """GenCase's ``<vtkout>`` list: (outline file, its Mk values) beside the case XML."""
    try:
        root = parse_case_xml(case_xml)
    except InputError:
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


#: How far a face lying on another mesh's face is moved off it, as a share of the larger
#: mesh's diagonal: far above float32 rounding (1e-7), far below a pixel.
COINCIDENT_GAP = 1e-4


def _planes(mesh: Mesh) -> list[tuple[np.ndarray, float, np.ndarray]]:
    """(unit normal, offset, corner points) of each face; normals by Newell's method."""
    planes = []
    for face in mesh.faces:
        points = mesh.vertices[face]
        normal = np.cross(points, np.roll(points, -1, axis=0)).sum(axis=0)
        length = np.linalg.norm(normal)
        if length == 0.0:
            planes.append((normal, 0.0, points))
            continue
        normal = normal / length
        # One orientation per plane, so opposite-facing faces of one plane compare equal.
        if normal[np.argmax(np.abs(normal))] < 0:
            normal = -normal
        planes.append((normal, float(normal @ points.mean(axis=0)), points))
    return planes


def _overlap(a: np.ndarray, b: np.ndarray, normal: np.ndarray, tolerance: float) -> bool:
    """Whether two polygons of one plane share an area (their boxes in the plane do)."""
    axes = [i for i in range(3) if i != int(np.argmax(np.abs(normal)))]
    for i in axes:
        if min(a[:, i].max(), b[:, i].max()) - max(a[:, i].min(), b[:, i].min()) <= tolerance:
            return False
    return True


def separate_coincident_faces(meshes: Sequence[Mesh]) -> list[Mesh]:
    """Move faces that lie on another mesh's face just off it, away from that mesh.

    GenCase outlines of touching solids share planes: a beach's side faces lie in the
    flume's walls, its bottom on the flume's floor.  Drawn as they are, the two faces fight
    for every pixel (a black or flickering patch where the tank's wall is cut away).  The
    face of the smaller mesh moves by :data:`COINCIDENT_GAP` of the larger one's diagonal,
    to the far side from the larger mesh's centre: outside the tank's wall, so the solid is
    closed where the cut-away tank shows its section, and lit from outside as any wall is.
    """
    boxes = [
        (m.vertices.min(axis=0), m.vertices.max(axis=0)) if len(m.vertices) else None
        for m in meshes
    ]
    sizes = [0.0 if b is None else float(np.linalg.norm(b[1] - b[0])) for b in boxes]
    planes = [_planes(m) for m in meshes]
    shifts = [np.zeros_like(m.vertices) for m in meshes]
    for a, mesh in enumerate(meshes):
        for b in range(len(meshes)):
            if a == b or not sizes[b] or (sizes[a], a) > (sizes[b], b):
                continue  # only the smaller of two meshes moves
            tolerance = 1e-6 * sizes[b]
            gap = COINCIDENT_GAP * sizes[b]
            centre = 0.5 * (boxes[b][0] + boxes[b][1])
            for face, (normal, offset, points) in zip(mesh.faces, planes[a], strict=True):
                for other_normal, other_offset, other_points in planes[b]:
                    if (
                        abs(offset - other_offset) > tolerance
                        or np.abs(normal - other_normal).max() > 1e-6
                        or not _overlap(points, other_points, normal, tolerance)
                    ):
                        continue
                    away = 1.0 if normal @ (points.mean(axis=0) - centre) >= 0 else -1.0
                    shifts[a][face] += away * gap * normal
                    break
    return [
        Mesh(m.name, m.vertices + shift, m.faces, m.mk)
        for m, shift in zip(meshes, shifts, strict=True)
    ]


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

    Faces two meshes share are moved apart (:func:`separate_coincident_faces`).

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
            return separate_coincident_faces(meshes), "outlines"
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
    return separate_coincident_faces(meshes), "particles" if meshes else "none"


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
