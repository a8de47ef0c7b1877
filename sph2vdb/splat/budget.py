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


def count_tiles(positions: np.ndarray, voxel_size: float, reach: float) -> tuple[int, float]:
    """``(occupied, near)``: tiles holding a particle, and tiles within ``reach`` voxels of one.

    The second is counted on a lattice of groups of ``g`` tiles (``g`` grows
    with ``reach`` so that a group's neighbourhood is a few groups wide): the
    groups holding a particle, dilated by the reach, times ``g^3``.  For the
    usual reach of one tile this is the occupied tiles dilated by one ring; for
    huge reaches it stays an estimate within a small factor.
    """
    n = len(positions)
    if n == 0:
        return 0, 0.0
    scaled = np.asarray(positions, np.float64) / (voxel_size * TILE)
    ring = max(1, math.ceil(reach / TILE))
    group = max(1, math.ceil(ring / 2))
    occupied = len(_unique_cells(scaled, 1.0))
    cells = _unique_cells(scaled, float(group))
    rings = math.ceil(ring / group)
    # the groups within `rings` of an occupied one, found by offsetting their keys
    span = np.arange(-rings, rings + 1)
    offsets = np.stack(np.meshgrid(span, span, span, indexing="ij"), -1).reshape(-1, 3)
    if len(cells) * len(offsets) > 1 << 25:  # too many to list: every group's box, no overlap
        near = float(len(cells)) * len(offsets)
    else:
        near = float(len(np.unique(_pack((cells[:, None, :] + offsets).reshape(-1, 3)))))
    # never more than the box around everything, dilated
    box = np.ptp(scaled, axis=0) + 2 * ring + 1
    return occupied, min(near * group**3, float(np.prod(box)))


def _unique_cells(scaled: np.ndarray, size: float) -> np.ndarray:
    """The distinct cells of edge ``size`` (in tiles) holding a point, as integer coordinates."""
    cells = np.floor(scaled / size)
    cells -= cells.min(axis=0)
    if cells.max() >= 1 << 20:  # a scene too wide for the packing: it is refused anyway
        return np.unique(cells.astype(np.int64), axis=0)
    keys = np.unique(_pack(cells.astype(np.int64)))
    out = np.empty((len(keys), 3), np.int64)
    for a in range(3):
        out[:, a] = (keys >> (21 * (2 - a))) & ((1 << 21) - 1)
    return out - (1 << 10)


def _pack(cells: np.ndarray) -> np.ndarray:
    c = cells + (1 << 10)  # room for the dilation's negative offsets
    return (c[:, 0] << 42) | (c[:, 1] << 21) | c[:, 2]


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
    """How a frame is splatted: at once (``block_tiles`` None) or in blocks of that many tiles."""

    whole: Estimate
    block_tiles: int | None
    block: Estimate | None = None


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
    per_tile : (int, int)
        Working and output bytes per tile (:func:`tile_bytes`).
    attributes : int
        Attribute grids.
    bound : int
        Bytes the frame may take.
    unit : int
        Block edges are a multiple of this many tiles (a coarse velocity tile's span).

    Raises
    ------
    OverBudget
        When even blocks of ``unit`` tiles do not fit: the frame's grids alone,
        or a block with its halo, exceed the bound.
    """
    n = len(positions)
    per_particle = PER_PARTICLE + attributes * PER_ATTRIBUTE_PARTICLE
    occupied, tiles = count_tiles(positions, voxel_size, pad)
    working, output = per_tile
    whole = Estimate(n, tiles, n * per_particle + tiles * working, tiles * output)
    if whole.working <= bound:
        return Plan(whole, None)
    # in blocks, the frame's particles and the finished grids stay; each block adds its own
    # arrays, for at most a cube of (edge + 2 halo) tiles as full of particles as the frame
    kept = n * (PER_PARTICLE // 2) + 2 * whole.output
    density = n / max(occupied, 1)
    halo_tiles = halo / TILE

    def block(edge: int) -> Estimate:
        count = min((edge + 2 * halo_tiles) ** 3, tiles)
        inside = min(count * density, n)
        return Estimate(int(inside), count, inside * per_particle + count * working, 0.0)

    edge = unit
    if kept + block(edge).working > bound:
        raise OverBudget(whole, kept + block(edge).working, bound)
    while kept + block(2 * edge).working <= bound and (2 * edge) ** 3 < tiles:
        edge *= 2
    return Plan(whole, edge, block(edge))
