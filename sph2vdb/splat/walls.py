"""The tank's walls in the splatting: mirrored ghost particles, and the level set cut at the wall.

A fluid in a tank ends at the tank's wall, but its particles do not reach it: the
solver keeps them a fraction of ``dp`` off the boundary particles, and a kernel sum
falls off over the last particle layer as at any free surface.  Splatted as they
are, the water closes a voxel or so short of the wall and its edge with the free
surface is rounded over a couple of ``dp``: behind a cut-away glass wall it reads
as a tube lying in the tank.  Two steps make the water meet the wall as real water
does:

1. :func:`with_ghosts` mirrors the particles within ``reach`` of a wall face across
   its plane (and, at a container's edges, across both faces), so that the kernel
   sums near the wall are those of water going on through it: the free surface
   stays level up to the wall and the fog stays full;
2. :func:`clip_values` gives every voxel near a wall its signed distance beyond the
   wall (positive in the wall's material); the level set is then
   ``max(phi, clip)``, so the water's face is flat and exactly on the wall face, and
   the fog is cut there.

A wall is a convex polyhedron given by its face planes (:class:`ConvexWall`):
either a *container* (the fluid inside it: a tank, open at the top or not) or an
*obstacle* (the fluid outside it: a beach's slope, a building).  Normals point
into the fluid.  Only the part of a plane that the face's polygon covers counts,
so a slope's plane does not cut the floor beyond its toe.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numba import njit

from .grids import TILE


@dataclass(frozen=True)
class ConvexWall:
    """One convex solid the fluid meets, as planes of its faces.

    Attributes
    ----------
    normals : ndarray, shape (F, 3)
        Unit normals of the faces, pointing into the fluid.
    offsets : ndarray, shape (F,)
        ``normals[f] @ x - offsets[f]`` is the distance of ``x`` from face ``f``'s
        plane, positive on the fluid's side.
    edge_normals : ndarray, shape (F, E, 3)
        Per face, unit normals of its polygon's edges in the face's plane,
        pointing out of the polygon (rows of zeros pad faces with fewer edges).
    edge_offsets : ndarray, shape (F, E)
        ``edge_normals[f, e] @ x - edge_offsets[f, e] <= 0`` for every edge ``e``
        when ``x`` lies over face ``f``'s polygon.
    container : bool
        True for a tank (the fluid inside), False for an obstacle (the fluid outside).
    low, high : ndarray, shape (3,)
        The solid's bounding box.  An obstacle's inside is behind all its planes
        and within this box: a building open at its foot is cut by its five faces
        down to the floor, not down to infinity.
    name : str
        What the wall was made from, for the summary.
    """

    normals: np.ndarray
    offsets: np.ndarray
    edge_normals: np.ndarray
    edge_offsets: np.ndarray
    container: bool
    low: np.ndarray
    high: np.ndarray
    name: str = "wall"


def convex_wall(vertices, faces, *, container: bool, name: str = "wall",
                tolerance: float = 1e-6) -> ConvexWall | None:  # fmt: skip
    """The :class:`ConvexWall` of a polygon mesh, or None when the mesh is not convex.

    Parameters
    ----------
    vertices : array_like, shape (V, 3)
    faces : list of list of int
        Planar polygons; degenerate ones are left out.  Either kind may be open
        (a tank without a lid, a building without a floor); at least three faces
        of different planes are needed.
    container : bool
        Whether the fluid is inside the solid (see :class:`ConvexWall`).
    tolerance : float
        Share of the mesh's diagonal by which a vertex may lie beyond a face's plane.
    """
    vertices = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    if len(vertices) < 4 or not faces:
        return None
    centre = vertices.mean(axis=0)
    slack = tolerance * float(np.linalg.norm(np.ptp(vertices, axis=0)))
    planes, edges = {}, {}
    for face in faces:
        points = vertices[face]
        normal = np.cross(points, np.roll(points, -1, axis=0)).sum(axis=0)  # Newell's method
        length = np.linalg.norm(normal)
        if length == 0.0:
            continue
        normal /= length
        offset = float(normal @ points.mean(axis=0))
        if normal @ centre > offset:  # outward: away from the solid's centre
            normal, offset = -normal, -offset
        if (vertices @ normal - offset > slack).any():
            return None  # a vertex beyond this face: not convex
        key = next(
            (
                k
                for k, (n, d) in planes.items()
                if n @ normal > 1 - 1e-9 and abs(d - offset) <= slack
            ),
            len(planes),
        )  # the polygons of one plane (a face split in two) share it
        planes.setdefault(key, (normal, offset))
        edges.setdefault(key, []).append(points)
    if len(planes) < 3:
        return None
    sign = -1.0 if container else 1.0  # into the fluid: inward for a tank, outward else
    normals = np.array([sign * n for n, _ in planes.values()])
    offsets = np.array([sign * d for _, d in planes.values()])
    chosen = [_edge_planes(np.concatenate(edges[key]), planes[key][0]) for key in planes]
    width = max(len(e[0]) for e in chosen)
    edge_normals = np.zeros((len(chosen), width, 3))
    edge_offsets = np.zeros((len(chosen), width))
    for f, (m, e) in enumerate(chosen):
        edge_normals[f, : len(m)] = m
        edge_offsets[f, : len(e)] = e
    low, high = vertices.min(axis=0), vertices.max(axis=0)
    return ConvexWall(normals, offsets, edge_normals, edge_offsets, container, low, high, name)


def _edge_planes(points: np.ndarray, normal: np.ndarray):
    """Outward in-plane normals and offsets of the edges of the points' convex hull in a plane.

    A convex solid's face may come as several polygons (split in two, or in
    triangles); the hull of their corners is the face.
    """
    u = np.cross(normal, np.eye(3)[np.argmin(np.abs(normal))])
    u /= np.linalg.norm(u)
    v = np.cross(normal, u)
    flat = np.unique(np.round(np.stack([points @ u, points @ v], axis=1), 12), axis=0)
    hull = _hull(flat)
    corners = hull[:, :1] * u + hull[:, 1:] * v
    ends = np.roll(corners, -1, axis=0)
    m = np.cross(ends - corners, normal)
    m /= np.linalg.norm(m, axis=1, keepdims=True)
    offsets = np.einsum("ij,ij->i", m, corners)
    flip = m @ corners.mean(axis=0) > offsets
    m[flip] *= -1.0
    offsets[flip] *= -1.0
    return m, offsets


def _hull(points: np.ndarray) -> np.ndarray:
    """Corners of the convex hull of sorted, distinct 2-D points, counter-clockwise."""

    def half(sequence):
        chain = []
        for p in sequence:
            while len(chain) >= 2 and _turn(chain[-2], chain[-1], p) <= 0:
                chain.pop()
            chain.append(p)
        return chain[:-1]

    return np.array(half(points) + half(points[::-1]))


def _turn(a, b, c) -> float:
    """Twice the signed area of the triangle a, b, c (positive counter-clockwise)."""
    return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])


def plane_distances(wall: ConvexWall, points: np.ndarray) -> np.ndarray:
    """(N, F) distances of points from each face's plane, positive on the fluid's side."""
    return points @ wall.normals.T - wall.offsets


def over_faces(wall: ConvexWall, points: np.ndarray, margin: float = 0.0) -> np.ndarray:
    """(N, F) whether each point lies over each face's polygon (widened by ``margin``)."""
    side = np.einsum("nk,fek->nfe", points, wall.edge_normals) - wall.edge_offsets
    return (side <= margin).all(axis=2)


def inside_share(wall: ConvexWall, points: np.ndarray) -> float:
    """The share of points on the solid's side of every face's plane (inside it)."""
    if not len(points):
        return 0.0
    points = np.asarray(points, np.float64)
    distances = plane_distances(wall, points)
    if wall.container:
        return float((distances >= 0).all(axis=1).mean())
    boxed = ((points >= wall.low) & (points <= wall.high)).all(axis=1)
    return float(((distances <= 0).all(axis=1) & boxed).mean())


def _reflect(points: np.ndarray, normal: np.ndarray, distance: np.ndarray) -> np.ndarray:
    return points - 2.0 * distance[:, None] * normal


def mirror_offset(walls, positions: np.ndarray, spacing: float) -> float:
    """How far into the fluid the mirror planes lie from the wall faces.

    The solver keeps the particles next to a wall further off it than half a
    spacing (DualSPHysics' boundary particles push them to 0.8 - 1 dp of the
    face).  Mirrored across the face itself, that layer and its image would be
    almost two spacings apart, and the kernel sums between them would dip as at
    a free surface; mirrored across a plane half a spacing inside the layer, the
    images go on at the fluid's own spacing.  The layer's distance is the median
    over every face of the particles within 1.5 spacings of it (one figure for
    the frame, so that a face with few particles does not make its own), and the
    offset stays between 0 and half a spacing.
    """
    points = np.asarray(positions, np.float64)
    near = []
    for wall in walls:
        distances = plane_distances(wall, points)
        layer = (distances >= 0) & (distances < 1.5 * spacing) & over_faces(wall, points)
        near.append(distances[layer])
    near = np.concatenate(near) if near else np.zeros(0)
    if not len(near):
        return 0.0
    return float(np.clip(np.median(near) - 0.5 * spacing, 0.0, 0.5 * spacing))


def ghost_sources(walls, positions: np.ndarray, reach: float):
    """Which particles get ghosts, and the mirror planes of each.

    Returns
    -------
    source : ndarray of int64, shape (G,)
        The particle each ghost copies.
    planes : list of (normal, offset) lists, one per ghost group
    groups : list of (start, stop)
        Ghosts ``start:stop`` are ``source[start:stop]`` reflected in order across
        the planes of that group (one plane, or two at a container's edge).
    """
    points = np.asarray(positions, np.float64)
    source, planes, groups = [], [], []
    count = 0
    for wall in walls:
        distances = plane_distances(wall, points)
        over = over_faces(wall, points)
        near = (np.abs(distances) < reach) & over
        for f in range(len(wall.offsets)):
            rows = np.flatnonzero(near[:, f])
            if not len(rows):
                continue
            first = [(wall.normals[f], wall.offsets[f])]
            source.append(rows)
            planes.append(first)
            groups.append((count, count + len(rows)))
            count += len(rows)
            if not wall.container:
                continue
            # at a tank's edge the ghosts of one face are missing the other face's too
            once = _reflect(points[rows], wall.normals[f], distances[rows, f])
            second = plane_distances(wall, once)
            wide = over_faces(wall, once, margin=reach)
            for g in range(f + 1, len(wall.offsets)):  # each pair of faces once
                if abs(wall.normals[f] @ wall.normals[g]) > 0.99:
                    continue
                pick = np.flatnonzero((np.abs(second[:, g]) < reach) & wide[:, g])
                if not len(pick):
                    continue
                source.append(rows[pick])
                planes.append(first + [(wall.normals[g], wall.offsets[g])])
                groups.append((count, count + len(pick)))
                count += len(pick)
    if not source:
        return np.zeros(0, np.int64), [], []
    return np.concatenate(source).astype(np.int64), planes, groups


def with_ghosts(walls, positions, volumes, velocity, attributes, reach: float, spacing: float):
    """The particles with their mirror images across the walls added after them.

    Ghosts keep their particle's volume and attributes; their velocity is mirrored
    too (the component through the wall turns round), so the velocity grid has no
    flow through the wall.

    Parameters
    ----------
    walls : sequence of ConvexWall
    positions : ndarray, shape (N, 3)
    volumes : float or ndarray, shape (N,)
    velocity : ndarray, shape (N, 3), or None
    attributes : dict of str to ndarray, or None
    reach : float
        How far from a wall (world units) particles get a ghost: the kernel's
        support plus the band, so that every voxel up to the band's edge beyond
        the wall sees full kernel sums.
    spacing : float
        The particles' mean spacing ``dp``: the mirror planes lie
        :func:`mirror_offset` inside the faces.

    Returns
    -------
    positions, volumes, velocity, attributes
        As given, longer by the ghosts (``volumes`` stays a scalar when it was one).
    """
    offset = mirror_offset(walls, positions, spacing)
    walls = [replace(w, offsets=w.offsets + offset) for w in walls]
    source, planes, groups = ghost_sources(walls, positions, reach)
    if not len(source):
        return positions, volumes, velocity, attributes
    ghosts = positions[source].astype(np.float64)
    moved = None if velocity is None else np.asarray(velocity, np.float64)[source]
    for group, (start, stop) in zip(planes, groups, strict=True):
        for normal, offset in group:
            part = ghosts[start:stop]
            ghosts[start:stop] = _reflect(part, normal, part @ normal - offset)
            if moved is not None:
                moved[start:stop] -= 2.0 * (moved[start:stop] @ normal)[:, None] * normal
    positions = np.concatenate([positions, ghosts.astype(positions.dtype)])
    volumes = np.asarray(volumes)
    if volumes.ndim and len(volumes) > 1:
        volumes = np.concatenate([volumes, volumes[source]])
    if velocity is not None:
        velocity = np.concatenate([velocity, moved.astype(np.float32)])
    if attributes:
        attributes = {
            key: _extended(np.asarray(values), source) for key, values in attributes.items()
        }
    return positions, volumes, velocity, attributes


def _extended(values: np.ndarray, source: np.ndarray) -> np.ndarray:
    return (
        values if values.ndim == 0 or len(values) == 1 else np.concatenate([values, values[source]])
    )


def clip_values(walls, origins: np.ndarray, voxel_size: float, reach: float, margin: float):
    """Signed distances beyond the walls for the tiles near one, in voxels.

    Parameters
    ----------
    walls : sequence of ConvexWall
    origins : ndarray of int64, shape (T, 3)
        Tiles' index origins on the lattice where voxel ``(i, j, k)`` is at
        ``(i, j, k) * voxel_size``.
    reach : float
        In voxels: tiles whose every voxel is deeper in the fluid than this are
        left out (a level set's clip matters only within its band).
    margin : float
        World units: how far beyond its polygon a tank's face still counts (and
        beyond its box an obstacle), at least as far as the ghosts go, so that
        the images at a tank's edge, behind two walls, are cut too.

    Returns
    -------
    tiles : ndarray of int64, shape (S,)
        The tiles a wall is near.
    clip : ndarray of float32, shape (S, 8, 8, 8)
        Per voxel the largest distance beyond a wall (positive in the wall's
        material, negative on the fluid's side), in voxels.
    """
    if not walls or not len(origins):
        return np.zeros(0, np.int64), np.zeros((0, TILE, TILE, TILE), np.float32)
    centres = (origins + 0.5 * (TILE - 1)) * voxel_size
    slack = (reach + np.sqrt(3.0) * TILE / 2) * voxel_size
    near = np.zeros(len(origins), dtype=bool)
    for wall in walls:  # without the polygons: they only ever lower a tank's clip
        beyond = -plane_distances(wall, centres)
        near |= (beyond.max(axis=1) if wall.container else beyond.min(axis=1)) > -slack
    tiles = np.flatnonzero(near)
    clip = np.empty((len(tiles), TILE, TILE, TILE), np.float32)
    _clip_tiles(np.ascontiguousarray(origins[tiles]), voxel_size, *_packed(walls), margin, clip)
    return tiles, clip


def _packed(walls):
    """The walls' planes and edges as arrays padded to the most faces and edges."""
    faces = max(len(w.offsets) for w in walls)
    edges = max(w.edge_offsets.shape[1] for w in walls)
    normals = np.zeros((len(walls), faces, 3))
    offsets = np.zeros((len(walls), faces))
    edge_normals = np.zeros((len(walls), faces, edges, 3))
    edge_offsets = np.zeros((len(walls), faces, edges))
    counts = np.zeros(len(walls), np.int64)
    container = np.zeros(len(walls), np.bool_)
    boxes = np.zeros((len(walls), 2, 3))
    for w, wall in enumerate(walls):
        f, e = wall.edge_offsets.shape
        normals[w, :f], offsets[w, :f] = wall.normals, wall.offsets
        edge_normals[w, :f, :e], edge_offsets[w, :f, :e] = wall.edge_normals, wall.edge_offsets
        counts[w], container[w], boxes[w] = f, wall.container, (wall.low, wall.high)
    return normals, offsets, edge_normals, edge_offsets, counts, container, boxes


@njit(cache=True, nogil=True)
def _clip_tiles(origins, voxel, normals, offsets, edge_normals, edge_offsets, counts, container,
                boxes, margin, out):  # fmt: skip
    """:func:`clip_values`' voxels: a tank's largest distance beyond a face it lies over,
    an obstacle's smallest distance inside its planes (negative: the largest outside)
    within its box widened by ``margin``."""
    for t in range(origins.shape[0]):
        for i in range(TILE):
            x = (origins[t, 0] + i) * voxel
            for j in range(TILE):
                y = (origins[t, 1] + j) * voxel
                for k in range(TILE):
                    z = (origins[t, 2] + k) * voxel
                    value = -np.inf
                    for w in range(counts.shape[0]):
                        if not container[w] and not (
                            boxes[w, 0, 0] - margin <= x <= boxes[w, 1, 0] + margin
                            and boxes[w, 0, 1] - margin <= y <= boxes[w, 1, 1] + margin
                            and boxes[w, 0, 2] - margin <= z <= boxes[w, 1, 2] + margin
                        ):
                            continue
                        inner = -np.inf if container[w] else np.inf
                        for f in range(counts[w]):
                            n = normals[w, f]
                            beyond = offsets[w, f] - (n[0] * x + n[1] * y + n[2] * z)
                            if container[w]:
                                over = True
                                for e in range(edge_offsets.shape[2]):
                                    m = edge_normals[w, f, e]
                                    side = m[0] * x + m[1] * y + m[2] * z - edge_offsets[w, f, e]
                                    if side > margin:
                                        over = False
                                        break
                                if over and beyond > inner:
                                    inner = beyond
                            elif beyond < inner:
                                inner = beyond
                        if inner > value:
                            value = inner
                    out[t, i, j, k] = max(value / voxel, -1e30)
