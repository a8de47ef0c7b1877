"""How much memory a frame's splatting takes, estimated before anything big is allocated.

The splatter's arrays grow with two counts: the particles (positions in voxel
units, sort keys and order, the sorted copies of volumes, velocities and
attributes) and the 8^3 tiles it computes (fog, raw level set, velocity and
attribute values, the neighbour table, the level set's band copies).  The
particle count is known; the tile count is estimated here from the occupied
tiles, dilated by the band's reach, on a lattice of groups of tiles coarse
enough that the count stays cheap whatever the settings (a voxel a thousand
times too small gives a huge figure in milliseconds, not a huge allocation).

The bytes per particle and per tile are those of the arrays
:func:`sph2vdb.splat._splat` allocates, with the level set's working copies
counted for every tile (an upper bound: they hold the band only).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np

from ..boxes import bounds
from .grids import TILE

_VOXELS = TILE**3
_FLOAT = 4

#: Bytes per particle: positions and velocities as read (float32), positions in voxels,
#: sort keys, order and sorted keys, the sorted positions, volumes and velocities.
PER_PARTICLE = 12 + 12 + 12 + 8 + 8 + 8 + 12 + 8 + 12
#: Bytes per particle and attribute: as read, and sorted.
PER_ATTRIBUTE_PARTICLE = 2 * _FLOAT
#: Level-set bytes per tile: the raw values, the band's copy, the distance, the denoised
#: field and its distance, the bit masks of the sweeps and the band test.
_LEVEL_SET_TILE = 5 * _VOXELS * _FLOAT + 5 * TILE * 8 + _VOXELS
#: Bytes per tile that stay in memory while a frame runs in blocks and until its file is
#: written, its values being on disk (:class:`sph2vdb.splat.blocks.Spill`): each grid's
#: origins and order, and the writer's per-tile tables of the grid it encodes (an upper bound).
TOPOLOGY_TILE = 1024
#: The share of the machine's memory one frame may take by default.
DEFAULT_SHARE = 0.5


@dataclass(frozen=True)
class Estimate:
    """The splatting of one frame (or one block of it), in counts and bytes.

    Attributes
    ----------
    particles : int
        Particles splatted.
    tiles : float
        Tiles of 8^3 voxels computed (an estimate; float, since it may be astronomical).
    working : float
        Peak bytes of the splatter's arrays.
    output : float
        Bytes of the finished grids (what the ``.vdb`` writer is handed).
    """

    particles: int
    tiles: float
    working: float
    output: float


def tile_bytes(*, surface: bool, velocity_stride: int, attributes: int, ring: int) -> tuple:
    """``(working, output)`` bytes per computed tile.

    ``velocity_stride`` is 0 without velocity, else the coarse lattice's stride
    (a velocity on a lattice of its own counts as stride 1); ``ring`` is the
    neighbour table's reach in tiles.
    """
    fog = _VOXELS * _FLOAT
    velocity = 3 * fog // velocity_stride**3 if velocity_stride else 0
    output = fog + velocity + attributes * fog + (fog if surface else 0)
    table = (2 * ring + 1) ** 3 * 8 + 27 * 8  # the gather's table and the level set's
    working = output + table + (_LEVEL_SET_TILE if surface else 0) + 3 * 8  # + coordinates
    return working, output


@dataclass(frozen=True)
class Footprint:
    """Where a frame's tiles lie, counted before any is computed.

    Attributes
    ----------
    particles : int
    occupied : int
        Tiles holding a particle.
    tiles : float
        Tiles within the band's reach of a particle (the tiles computed).
    near : ndarray of int64, shape (T, 3) or None
        Their coordinates when the reach is a ring or two of tiles (the usual
        settings), None when they are only counted on a coarser lattice.
    held : ndarray of int64, shape (T,) or None
        The particles in each of them.
    """

    particles: int
    occupied: int
    tiles: float
    near: np.ndarray | None = None
    held: np.ndarray | None = None


def box_tiles(positions: np.ndarray, voxel_size: float, reach: float) -> float:
    """How many tiles the particles' bounding box holds, grown by ``reach`` voxels: a bound."""
    scale = 1.0 / (voxel_size * TILE)
    ring = max(1, math.ceil(reach / TILE))
    lo, hi = bounds(positions, np.float64)
    extent = (hi - lo) * scale
    return float(np.prod(extent + 2 * ring + 1))


def footprint(positions: np.ndarray, voxel_size: float, reach: float) -> Footprint:
    """Count the tiles holding a particle and those within ``reach`` voxels of one.

    The second is counted on a lattice of groups of ``g`` tiles (``g`` grows
    with ``reach`` so that a group's neighbourhood is a few groups wide): the
    groups holding a particle, dilated by the reach, times ``g^3``.  For the
    usual reach of one or two tiles (``g = 1``) these are the occupied tiles
    dilated by one or two rings, listed; for huge reaches an estimate within
    a small factor, in milliseconds.
    """
    n = len(positions)
    if n == 0:
        return Footprint(0, 0, 0.0)
    scale = 1.0 / (voxel_size * TILE)
    ring = max(1, math.ceil(reach / TILE))
    group = max(1, math.ceil(ring / 2))
    occupied, counts = _unique_cells(positions, scale)
    cells = occupied if group == 1 else _unique_cells(positions, scale / group)[0]
    rings = math.ceil(ring / group)
    # the groups within `rings` of an occupied one, found by offsetting their keys
    span = np.arange(-rings, rings + 1)
    offsets = np.stack(np.meshgrid(span, span, span, indexing="ij"), -1).reshape(-1, 3)
    box = box_tiles(positions, voxel_size, reach)  # never more than the box around everything
    if len(cells) * len(offsets) > 1 << 25 or not _packable(cells):  # count, do not list
        return Footprint(n, len(occupied), min(float(len(cells)) * len(offsets) * group**3, box))
    keys = np.unique(_pack((cells[:, None, :] + offsets).reshape(-1, 3)))
    if group > 1:
        return Footprint(n, len(occupied), min(len(keys) * group**3, box))
    held = np.zeros(len(keys), np.int64)
    held[np.searchsorted(keys, _pack(occupied))] = counts
    return Footprint(n, len(occupied), float(len(keys)), _unpack(keys), held)


_CHUNK = 1 << 20  # particles binned at once: the estimate's own memory stays a few tens of MB


def _unique_cells(positions: np.ndarray, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """The distinct cells ``floor(x * scale)`` holding a particle, and their particle counts."""
    found = []
    for start in range(0, len(positions), _CHUNK):
        cells = np.floor(positions[start : start + _CHUNK] * scale)
        if not _packable(cells):  # beyond the lattice's reach (a stray particle): counted as floats
            found.append(np.unique(cells, axis=0, return_counts=True))
            continue
        keys, counts = np.unique(_pack(cells.astype(np.int64)), return_counts=True)
        found.append((_unpack(keys), counts))
    cells = np.concatenate([c for c, _ in found])
    counts = np.concatenate([k for _, k in found])
    if len(found) == 1:
        return cells, counts
    cells, which = np.unique(cells, axis=0, return_inverse=True)
    return cells, np.bincount(which.reshape(-1), weights=counts).astype(np.int64)


# cells are packed 21 bits an axis, with room for the dilation's negative offsets
_PACK_BITS = 21
_PACK_OFFSET = 1 << 20


def _packable(cells: np.ndarray) -> bool:
    return len(cells) == 0 or bool(np.abs(cells).max() < _PACK_OFFSET - 8)


def _pack(cells: np.ndarray) -> np.ndarray:
    c = cells + _PACK_OFFSET
    return (c[:, 0] << (2 * _PACK_BITS)) | (c[:, 1] << _PACK_BITS) | c[:, 2]


def _unpack(keys: np.ndarray) -> np.ndarray:
    out = np.empty((len(keys), 3), np.int64)
    for a in range(3):
        out[:, a] = (keys >> (_PACK_BITS * (2 - a))) & ((1 << _PACK_BITS) - 1)
    return out - _PACK_OFFSET


class _Windows:
    """Sums of per-tile weights over the windows blocks read, from a summed-volume table.

    Block ``b`` of edges ``e`` (tiles) reads the tiles in ``[b e - halo, (b + 1) e + halo)``,
    axis by axis.
    """

    def __init__(self, near: np.ndarray, weights: np.ndarray, halo: int):
        self.halo = halo
        self.lo, self.hi = near.min(axis=0), near.max(axis=0)
        self.span = self.hi - self.lo + 1
        self.table = None
        if np.prod(self.span + 1) <= 1 << 26:  # else too wide to map: None below
            self.table = np.zeros(tuple(self.span + 1), np.float64)
            np.add.at(self.table, tuple((near - self.lo + 1).T), weights)
            for axis in range(3):
                np.cumsum(self.table, axis=axis, out=self.table)

    def sums(self, edges: np.ndarray) -> tuple[float, float, int] | None:
        """``(largest, total, blocks)``: the largest window's sum, all windows' and their count."""
        if self.table is None:
            return None
        # every block of the box around the tiles, axis by axis (the empty ones sum to 0)
        ends = []
        for axis in range(3):
            block = np.arange(self.lo[axis] // edges[axis], self.hi[axis] // edges[axis] + 1)
            start = block * edges[axis] - self.halo - self.lo[axis]
            stop = (block + 1) * edges[axis] + self.halo - self.lo[axis]
            ends.append((np.clip(start, 0, self.span[axis]), np.clip(stop, 0, self.span[axis])))
        total = np.zeros(tuple(len(a) for a, _ in ends))
        for corner in range(8):  # inclusion-exclusion over the window's corners
            pick = [ends[axis][corner >> axis & 1] for axis in range(3)]
            sign = (-1) ** (3 - bin(corner).count("1"))
            total += sign * self.table[np.ix_(*pick)]
        return float(total.max()), float(total.sum()), int(np.count_nonzero(total > 0))


def machine_memory() -> int:
    """Bytes of physical memory (``MemTotal`` of ``/proc/meminfo``, else ``sysconf``)."""
    try:
        with open("/proc/meminfo", encoding="ascii") as handle:
            for line in handle:
                if line.startswith("MemTotal:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (OSError, ValueError, AttributeError):
        return 8 << 30  # nothing says: assume a small workstation


def default_max_memory() -> int:
    """The default bound of one frame: :data:`DEFAULT_SHARE` of the machine's memory."""
    return int(machine_memory() * DEFAULT_SHARE)


def format_size(size: float) -> str:
    """``size`` bytes in binary units: ``"1.4 GB"``, ``"820 MB"``, ``"3.2e+06 TB"``."""
    for unit, scale in (("TB", 1 << 40), ("GB", 1 << 30), ("MB", 1 << 20)):
        if size >= scale or unit == "MB":
            value = size / scale
            return f"{value:.3g} {unit}" if value < 1e5 else f"{value:.2g} {unit}"
    raise AssertionError("unreachable")


class OverBudget(ValueError):
    """A frame whose splatting needs more memory than its bound, even in the smallest blocks.

    Attributes
    ----------
    whole : Estimate
        The frame splatted at once.
    needed : float
        Bytes needed in the smallest blocks.
    bound : int
        The memory bound, in bytes.
    """

    def __init__(self, whole: Estimate, needed: float, bound: int):
        self.whole, self.needed, self.bound = whole, needed, bound
        super().__init__(
            f"splatting needs about {format_size(min(whole.working, needed))} "
            f"({whole.tiles:.3g} tiles of {TILE}^3 voxels for {whole.particles} particles), "
            f"more than the memory bound of {format_size(bound)}"
        )


@dataclass(frozen=True)
class Plan:
    """How a frame is splatted: at once (``block_tiles`` None) or in blocks of these edges."""

    whole: Estimate
    block_tiles: tuple[int, int, int] | None
    peak: float | None = None  # bytes, in blocks: what stays plus the largest block


def plan(
    positions: np.ndarray,
    voxel_size: float,
    *,
    pad: float,
    halo: float,
    per_tile: tuple[int, int],
    attributes: int,
    bound: int,
    unit: int = 1,
    estimate: bool = True,
) -> Plan:
    """Splat at once when the estimate fits ``bound``, else in the largest blocks that fit.

    Parameters
    ----------
    positions : ndarray, shape (N, 3)
    voxel_size : float
    pad : float
        The farthest a computed tile lies from a particle, in voxels.
    halo : float
        The blocks' halo, in voxels (:func:`sph2vdb.splat.blocks.halo`).
    per_tile : (int, int, int)
        Working and output bytes per tile (:func:`tile_bytes`).
    attributes : int
        Attribute grids.
    bound : int
        Bytes the frame may take.
    unit : int
        Block edges are a multiple of this many tiles (a coarse velocity tile's span).
    estimate : bool
        Count the tiles even when the particles' bounding box fits the bound.  Without,
        such a frame (the usual case) is planned at once from its box alone, and
        ``whole`` holds the box's figures, an upper bound: a converter's every frame is
        spared the count (a tenth of a 1 M-particle frame's time).

    Raises
    ------
    OverBudget
        When even blocks of ``unit`` tiles do not fit: the frame's particles and
        tile topology alone, or a block with its halo, exceed the bound.
    """
    n = len(positions)
    per_particle = PER_PARTICLE + attributes * PER_ATTRIBUTE_PARTICLE
    working, output = per_tile
    if not estimate and n:
        box = box_tiles(positions, voxel_size, pad)
        if n * per_particle + box * working <= bound:
            return Plan(Estimate(n, box, n * per_particle + box * working, box * output), None)
    where = footprint(positions, voxel_size, pad)
    whole = Estimate(n, where.tiles, n * per_particle + where.tiles * working, where.tiles * output)
    if whole.working <= bound:
        return Plan(whole, None)
    # in blocks, the frame's particles and its tiles' topology stay (the values go to disk);
    # each block adds its own arrays for its window's tiles
    kept = n * (PER_PARTICLE // 2) + where.tiles * TOPOLOGY_TILE
    halo_tiles = math.ceil(halo / TILE) + 1
    if where.near is not None:
        weights = working + per_particle * where.held.astype(np.float64)
        windows = _Windows(where.near, weights, halo_tiles)
        if windows.table is not None:
            return _best_boxes(whole, windows, kept, bound, unit)
    # unmapped: cubes of `unit` tiles, as full of particles as the frame's tiles on average
    count = min((unit + 2 * halo_tiles) ** 3, where.tiles)
    needed = kept + count * (working + per_particle * n / max(where.occupied, 1))
    if needed > bound:
        raise OverBudget(whole, needed, bound)
    return Plan(whole, (unit,) * 3, needed)


def _best_boxes(whole: Estimate, windows: _Windows, kept: float, bound: int, unit: int) -> Plan:
    """The block edges (powers of two times ``unit``, per axis) with the least work that fit.

    The work is the sum over blocks of their windows (halos computed again); a
    long frame gets slabs across it, a big one boxes.
    """
    choices = []
    for span in windows.span:
        edges, edge = [], unit
        while True:
            edges.append(edge)
            if edge >= span + 1:  # holds the whole axis (in one or two blocks)
                break
            edge *= 2
        choices.append(edges)
    best, smallest = None, math.inf
    for ex in choices[0]:
        for ey in choices[1]:
            for ez in choices[2]:
                edges = np.array((ex, ey, ez), np.int64)
                largest, total, count = windows.sums(edges)
                smallest = min(smallest, largest)
                if kept + largest <= bound and (best is None or (total, count) < best[0]):
                    best = ((total, count), (ex, ey, ez), kept + largest)
    if best is None:
        raise OverBudget(whole, kept + smallest, bound)
    return Plan(whole, best[1], best[2])
