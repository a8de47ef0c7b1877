"""The tank's walls in the splatting: mirrored ghost particles, and the level set cut at the wall.

A fluid in a tank ends at the tank's wall, but its particles do not reach it: the
solver keeps them a fraction of ``dp`` off the boundary particles, and a kernel sum
falls off over the last particle layer as at any free surface.  Splatted as they
are, the water closes a voxel or so short of the wall and its edge with the free
surface is rounded over a couple of ``dp``: behind a cut-away glass wall it reads
as a tube lying in the tank.  Two steps make the water meet the wall as real water
does:

1. :func:`with_ghosts` mirrors the particles near a wall face across a plane half a
   spacing inside their first layer (one plane per patch of the face, see
   :func:`mirror_planes`; at a container's edges across both faces), so that the
   kernel sums near the wall are those of water going on through it: the free
   surface stays level up to the wall and the fog stays full;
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

from dataclasses import dataclass

import numpy as np
from numba import njit

from .grids import TILE, in_parts

PARTS = 64  # tiles near the walls are cut in this many parts, on the Numba thread count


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


def box(low, high, *, lid: bool = False):
    """Vertices and quads of an axis-aligned box, open at the top unless ``lid``.

    For :func:`convex_wall`: a tank given by its inner corners, e.g. for particles
    from a solver that writes no outlines.
    """
    low, high = np.asarray(low, float), np.asarray(high, float)
    corners = np.array([[(high if (c >> a) & 1 else low)[a] for a in range(3)] for c in range(8)])
    faces = [[0, 2, 3, 1], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2], [1, 3, 7, 5]]
    if lid:
        faces.append([4, 5, 7, 6])
    return corners, faces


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


def over_face(wall: ConvexWall, f: int, points: np.ndarray, margin: float = 0.0) -> np.ndarray:
    """(N,) whether each point lies over face ``f``'s polygon (widened by ``margin``)."""
    side = points @ wall.edge_normals[f].T - wall.edge_offsets[f]
    return (side <= margin).all(axis=1)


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


#: The farthest (in dp) a wall's first fluid layer may lie from the face and still be taken
#: for water touching the wall: DualSPHysics' boundary particles hold it 1 dp off the
#: outline at rest and up to about 2.5 dp where the flow is fast; water further off is
#: water apart from the wall, left as it is.
TOUCHING = 3.0

#: Tangential size (in dp) of the patches of a face that each get their own mirror plane.
PATCH = 2.0


def _face_basis(normal: np.ndarray) -> np.ndarray:
    """(2, 3) two unit vectors spanning the plane with this normal."""
    u = np.cross(normal, np.eye(3)[np.argmin(np.abs(normal))])
    u /= np.linalg.norm(u)
    return np.stack([u, np.cross(normal, u)])


def _patch_keys(points: np.ndarray, normal: np.ndarray, spacing: float) -> np.ndarray:
    """One integer per patch of ``PATCH`` dp of the plane, for the points' feet on it."""
    cells = np.floor(points @ _face_basis(normal).T / (PATCH * spacing)).astype(np.int64)
    return (cells[:, 0] + (1 << 31)) * (1 << 32) + (cells[:, 1] + (1 << 31))


def mirror_planes(distance: np.ndarray, keys: np.ndarray, spacing: float):
    """Per patch, how far into the fluid its mirror plane lies from the face.

    A particle layer ends half a spacing beyond its centres, so a plane half a
    spacing inside a patch's first layer (its nearest particle) mirrors that layer
    into images that go on at the fluid's own spacing: the water then reaches the
    wall however far the solver held it off (0.8 - 2.5 dp).  Patches whose first
    layer is more than :data:`TOUCHING` dp off the face mirror across the face
    itself (their images lie too deep in the wall to matter).

    Returns
    -------
    patches : ndarray of int64
        The patch keys, sorted.
    offsets : ndarray of float64
        Their mirror planes' distances from the face (world units, >= 0).
    """
    patches, which = np.unique(keys, return_inverse=True)
    nearest = np.full(len(patches), np.inf)
    np.minimum.at(nearest, which.reshape(-1), distance)
    touching = nearest <= TOUCHING * spacing
    offsets = np.where(touching, np.maximum(nearest - 0.5 * spacing, 0.0), 0.0)
    return patches, offsets


def _offsets_at(patches, offsets, keys) -> np.ndarray:
    """The mirror-plane offsets of the patches ``keys`` fall in (0 for patches not listed)."""
    if not len(patches):
        return np.zeros(len(keys))
    at = np.minimum(np.searchsorted(patches, keys), len(patches) - 1)
    return np.where(patches[at] == keys, offsets[at], 0.0)


class Ghosts:
    """Images of particles across the walls: each copies a particle, reflected once or twice.

    Attributes
    ----------
    source : ndarray of int64, shape (G,)
        The particle each image copies.
    normals : ndarray, shape (G, 2, 3)
        The one or two mirror planes' unit normals (zero rows: no second reflection).
    offsets : ndarray, shape (G, 2)
        The planes' offsets: ``normal @ x = offset`` on the plane.
    """

    def __init__(self, source, normals, offsets):
        self.source, self.normals, self.offsets = source, normals, offsets

    def __len__(self) -> int:
        return len(self.source)

    def positions(self, points: np.ndarray) -> np.ndarray:
        x = np.asarray(points, np.float64)[self.source]
        for r in range(2):
            n, d = self.normals[:, r], self.offsets[:, r]
            x = x - 2.0 * (np.einsum("ij,ij->i", x, n) - d)[:, None] * n
        return x

    def velocities(self, velocity: np.ndarray) -> np.ndarray:
        v = np.asarray(velocity, np.float64)[self.source]
        for r in range(2):
            n = self.normals[:, r]
            v = v - 2.0 * np.einsum("ij,ij->i", v, n)[:, None] * n
        return v


def ghost_sources(walls, positions: np.ndarray, reach: float, spacing: float) -> Ghosts:
    """The images the particles near the walls get (see :func:`mirror_planes`).

    A particle over a face gets an image across the face's mirror plane when the
    image lands less than ``reach`` beyond the face; at a tank's edge the images of
    one face are mirrored again across the other.
    """
    points = np.asarray(positions, np.float64)
    found = []
    deepest = 2.0 * (TOUCHING - 0.5) * spacing + reach  # the farthest a plane's images reach
    for wall in walls:
        distances = plane_distances(wall, points)
        planes, firsts = [], []
        for f, normal in enumerate(wall.normals):
            d = distances[:, f]
            rows = np.flatnonzero((d > -reach) & (d < deepest))
            rows = rows[over_face(wall, f, points[rows])]
            keys = _patch_keys(points[rows], normal, spacing)
            patches, shift = mirror_planes(np.maximum(d[rows], 0.0), keys, spacing)
            planes.append((patches, shift))
            inward = _offsets_at(patches, shift, keys)
            pick = d[rows] < 2.0 * inward + reach  # the image 2 o - d within reach beyond
            firsts.append(_images(rows[pick], [normal], [wall.offsets[f] + inward[pick]]))
        found += firsts
        if not wall.container:
            continue
        # at a tank's edge the images of one face are missing the other face's too
        for f, first in enumerate(firsts):
            once = first.positions(points)
            second = plane_distances(wall, once)
            for g in range(f + 1, len(wall.offsets)):  # each pair of faces once
                if abs(wall.normals[f] @ wall.normals[g]) > 0.99:
                    continue
                # the particle's own patch of face g: its image lies in the wall of face f
                keys = _patch_keys(points[first.source], wall.normals[g], spacing)
                inward = _offsets_at(*planes[g], keys)
                d = second[:, g]
                pick = (d > -reach) & (d < 2.0 * inward + reach)
                pick[pick] = over_face(wall, g, once[pick], margin=reach)
                both = [first.offsets[pick, 0], wall.offsets[g] + inward[pick]]
                found.append(_images(first.source[pick], wall.normals[[f, g]], both))
    if not found:
        return Ghosts(np.zeros(0, np.int64), np.zeros((0, 2, 3)), np.zeros((0, 2)))
    return Ghosts(np.concatenate([g.source for g in found]),
                  np.concatenate([g.normals for g in found]),
                  np.concatenate([g.offsets for g in found]))  # fmt: skip


def _images(rows, normals, offsets) -> Ghosts:
    """Ghosts of ``rows`` across one or two planes (a normal each, offsets per row)."""
    count = len(rows)
    planes = np.zeros((count, 2, 3))
    shifts = np.zeros((count, 2))
    for r, (normal, offset) in enumerate(zip(normals, offsets, strict=True)):
        planes[:, r] = normal
        shifts[:, r] = offset
    return Ghosts(rows.astype(np.int64), planes, shifts)


def with_ghosts(walls, positions, volumes, velocity, attributes, reach: float, spacing: float):
    """The particles with their mirror images across the walls added after them.

    Images keep their particle's volume and attributes; their velocity is mirrored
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
        How far beyond a wall's face (world units) the images go: the kernel's
        support, so that every voxel on the water's side sees full kernel sums.
    spacing : float
        The particles' mean spacing ``dp`` (the patches and mirror planes of
        :func:`mirror_planes`).

    Returns
    -------
    positions, volumes, velocity, attributes
        As given, longer by the images (``volumes`` stays a scalar when it was one).
    """
    ghosts = ghost_sources(walls, positions, reach, spacing)
    if not len(ghosts):
        return positions, volumes, velocity, attributes
    source = ghosts.source
    positions = np.concatenate([positions, ghosts.positions(positions).astype(positions.dtype)])
    volumes = np.asarray(volumes)
    if volumes.ndim and len(volumes) > 1:
        volumes = np.concatenate([volumes, volumes[source]])
    if velocity is not None:
        velocity = np.concatenate([velocity, ghosts.velocities(velocity).astype(np.float32)])
    if attributes:
        attributes = {
            key: _extended(np.asarray(values), source) for key, values in attributes.items()
        }
    return positions, volumes, velocity, attributes


def _extended(values: np.ndarray, source: np.ndarray) -> np.ndarray:
    if values.ndim == 0 or len(values) == 1:
        return values
    return np.concatenate([values, values[source]])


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
    near = np.zeros(len(origins), dtype=bool)
    for wall in walls:  # without the polygons: they only ever lower a tank's clip
        # the tile's farthest voxel beyond each plane: its centre's, plus the box's reach
        spread = 0.5 * (TILE - 1) * voxel_size * np.abs(wall.normals).sum(axis=1)
        beyond = spread - plane_distances(wall, centres)
        near |= (beyond.max(axis=1) if wall.container else beyond.min(axis=1)) > -reach * voxel_size
    tiles = np.flatnonzero(near)
    clip = np.empty((len(tiles), TILE, TILE, TILE), np.float32)
    chosen = np.ascontiguousarray(origins[tiles])
    in_parts(_clip_tiles, len(tiles), PARTS, chosen, voxel_size, *_packed(walls), margin, clip)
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
def _clip_tiles(start, stop, origins, voxel, normals, offsets, edge_normals, edge_offsets, counts,
                container, boxes, margin, out):  # fmt: skip
    """:func:`clip_values`' voxels: a tank's largest distance beyond a face it lies over,
    an obstacle's smallest distance inside its planes (negative: the largest outside)
    within its box widened by ``margin``."""
    for t in range(start, stop):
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
                            # scalars, not a row's view: a view compiles its own array code
                            beyond = offsets[w, f] - (
                                normals[w, f, 0] * x + normals[w, f, 1] * y + normals[w, f, 2] * z
                            )
                            if container[w]:
                                over = True
                                for e in range(edge_offsets.shape[2]):
                                    side = (
                                        edge_normals[w, f, e, 0] * x
                                        + edge_normals[w, f, e, 1] * y
                                        + edge_normals[w, f, e, 2] * z
                                        - edge_offsets[w, f, e]
                                    )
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
