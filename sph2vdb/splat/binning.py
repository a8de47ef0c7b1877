"""Particles sorted into 8^3 tiles and half-tile sub-cells, and the tiles a frame needs.

Particles are sorted once by (tile, half-tile cell) with a stable sort, so a
tile finds the particles that can reach its voxels in a few contiguous ranges
of the sorted arrays.  Candidate tiles come from a box around every occupied
tile; those farther than the band's reach from every particle are dropped.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from . import levelset
from .grids import TILE, in_parts

# Particles are sorted by (tile, sub-cell): each tile is split into 2^3 half-tile
# sub-cells, so a tile gathers only from the sub-cells its kernels can reach
# (4^3 sub-cells spanning 16 voxels for a support of 4) while the lookups stay
# per tile.  Keys pack 20 bits a tile axis (+-2^19 tiles) and 3 sub-cell bits.
_HALF_TILE = TILE // 2
_KEY_BITS = 20
_KEY_OFFSET = 1 << (_KEY_BITS - 1)
_KEY_MASK = (1 << _KEY_BITS) - 1
# The kernels are serial and free of the GIL, run over parts of their items by in_parts: as
# parallel=True (prange) kernels they cost several times more to compile.
_PARTS = 32  # parts of a pass, handed out to the threads as they come free


def voxel_coords(positions, inv_voxel):
    """Positions in voxel units (float32, computed in float64) and (tile, sub-cell) keys."""
    n = len(positions)
    u = np.empty((n, 3), np.float32)
    keys = np.empty(n, np.int64)
    in_parts(_voxel_coords, n, _PARTS, positions, float(inv_voxel), u, keys)
    return u, keys


@njit(cache=True, nogil=True)
def _voxel_coords(p0, p1, positions, inv_voxel, u, keys):
    for p in range(p0, p1):
        key = 0
        sub = 0
        for a in range(3):
            x = positions[p, a] * inv_voxel
            u[p, a] = x
            half = np.int64(math.floor(x / _HALF_TILE))
            tile = half >> 1  # floor division by 2
            key = (key << _KEY_BITS) | (tile + _KEY_OFFSET)
            sub = (sub << 1) | (half - 2 * tile)
        keys[p] = (key << 3) | sub


_RADIX_BITS = 16


def _radix_pass(keys, order, out, shift, chunks):
    """One stable counting-sort pass of ``order`` by the 16-bit digit of ``keys`` at ``shift``.

    Each of ``chunks`` consecutive slices is counted and scattered by one
    thread; the order produced is the same for any chunking.
    """
    counts = np.zeros((chunks, 1 << _RADIX_BITS), np.int64)
    in_parts(_radix_count, chunks, chunks, keys, order, shift, counts)
    _exclusive_prefix(counts)
    in_parts(_radix_scatter, chunks, chunks, keys, order, shift, counts, out)


@njit(cache=True, nogil=True)
def _radix_count(c0, c1, keys, order, shift, counts):
    """Digit counts of chunks ``c0`` to ``c1`` of ``order``, into ``counts[chunk, digit]``."""
    n = order.shape[0]
    chunks, radix = counts.shape
    size = (n + chunks - 1) // chunks
    for c in range(c0, c1):
        for p in range(c * size, min(n, (c + 1) * size)):
            counts[c, (keys[order[p]] >> shift) & (radix - 1)] += 1


@njit(cache=True)
def _exclusive_prefix(counts):
    """Exclusive prefix over (digit, chunk): chunk c of digit d follows chunks < c of d."""
    total = 0
    for d in range(counts.shape[1]):
        for c in range(counts.shape[0]):
            here = counts[c, d]
            counts[c, d] = total
            total += here


@njit(cache=True, nogil=True)
def _radix_scatter(c0, c1, keys, order, shift, counts, out):
    """Scatter chunks ``c0`` to ``c1`` of ``order`` to the places ``counts`` holds."""
    n = order.shape[0]
    chunks, radix = counts.shape
    size = (n + chunks - 1) // chunks
    for c in range(c0, c1):
        for p in range(c * size, min(n, (c + 1) * size)):
            d = (keys[order[p]] >> shift) & (radix - 1)
            out[counts[c, d]] = order[p]
            counts[c, d] += 1


def stable_argsort(keys: np.ndarray) -> np.ndarray:
    """``np.argsort(keys, kind="stable")`` for non-negative int64 keys.

    NumPy's stable sort (timsort) is fastest when the particles come in a
    spatially coherent order, as solvers often write them; for scrambled orders
    parallel radix passes are faster (0.4 s against 0.55 s for 4 M keys here).
    Both give the same order.  Digits on which all keys agree are skipped.
    """
    n = len(keys)
    if n < 1 << 18 or np.count_nonzero(keys[1:] < keys[:-1]) < n // 8:
        return np.argsort(keys, kind="stable")
    order = np.arange(n, dtype=np.int64)
    spread = np.bitwise_or.reduce(keys ^ keys[0])  # bits on which some keys differ
    spare = np.empty_like(order)
    chunks = min(64, n >> 16)
    for shift in range(0, 64, _RADIX_BITS):
        if (spread >> shift) & ((1 << _RADIX_BITS) - 1):
            _radix_pass(keys, order, spare, shift, chunks)
            order, spare = spare, order
    return order


def take_rows(u, order):
    """``u[order]`` for a 2-D ``u``, on the threads."""
    out = np.empty((len(order), u.shape[1]), u.dtype)
    in_parts(_take_rows, len(order), _PARTS, u, order, out)
    return out


@njit(cache=True, nogil=True)
def _take_rows(p0, p1, u, order, out):
    for p in range(p0, p1):
        for a in range(u.shape[1]):
            out[p, a] = u[order[p], a]


def _sub_cells(sorted_keys):
    """Occupied tiles (coordinates) and the particle range of each of their 8 sub-cells."""
    tiles = _count_tiles(sorted_keys)
    coords = np.empty((tiles, 3), np.int64)  # allocated here: np.empty in a kernel compiles
    ranges = np.zeros((tiles, 8, 2), np.int64)  # NumPy's implementation for each shape (1 s)
    _fill_sub_cells(sorted_keys, coords, ranges)
    return coords, ranges


@njit(cache=True)
def _count_tiles(sorted_keys):
    tiles = 0
    for p in range(sorted_keys.shape[0]):
        if p == 0 or (sorted_keys[p] >> 3) != (sorted_keys[p - 1] >> 3):
            tiles += 1
    return tiles


@njit(cache=True)
def _fill_sub_cells(sorted_keys, coords, ranges):
    o = -1
    for p in range(sorted_keys.shape[0]):
        key = sorted_keys[p]
        if p == 0 or (key >> 3) != (sorted_keys[p - 1] >> 3):
            o += 1
            tile = key >> 3
            coords[o, 0] = ((tile >> (2 * _KEY_BITS)) & _KEY_MASK) - _KEY_OFFSET
            coords[o, 1] = ((tile >> _KEY_BITS) & _KEY_MASK) - _KEY_OFFSET
            coords[o, 2] = (tile & _KEY_MASK) - _KEY_OFFSET
        sub = key & 7
        if p == 0 or key != sorted_keys[p - 1]:
            ranges[o, sub, 0] = p
        ranges[o, sub, 1] = p + 1


def _sub_boxes(ranges, u):
    """Bounding box (voxel units) of the particles of every occupied sub-cell."""
    tiles = len(ranges)
    lo = np.full((tiles, 8, 3), np.inf)
    hi = np.full((tiles, 8, 3), -np.inf)
    in_parts(_sub_boxes_part, tiles, _PARTS, ranges, u, lo, hi)
    return lo, hi


@njit(cache=True, nogil=True)
def _sub_boxes_part(o0, o1, ranges, u, lo, hi):
    for o in range(o0, o1):
        for s in range(8):
            for p in range(ranges[o, s, 0], ranges[o, s, 1]):
                for a in range(3):
                    lo[o, s, a] = min(lo[o, s, a], u[p, a])
                    hi[o, s, a] = max(hi[o, s, a], u[p, a])


def _box_keys(tlo, thi):
    """Keys (levelset packing) of every tile inside the boxes [tlo, thi] of tile coordinates."""
    # allocated here: np.empty in a kernel compiles NumPy's implementation (0.3 CPU s)
    keys = np.empty(int(np.prod(np.maximum(thi - tlo + 1, 0), axis=1).sum()), np.int64)
    _fill_box_keys(tlo, thi, keys)
    return keys


@njit(cache=True)
def _fill_box_keys(tlo, thi, keys):
    at = 0
    off = levelset._OFFSET
    bits = levelset._BITS
    for n in range(tlo.shape[0]):
        for i in range(tlo[n, 0], thi[n, 0] + 1):
            for j in range(tlo[n, 1], thi[n, 1] + 1):
                for k in range(tlo[n, 2], thi[n, 2] + 1):
                    keys[at] = ((i + off) << (2 * bits)) | ((j + off) << bits) | (k + off)
                    at += 1


@njit(cache=True, inline="always")
def candidates_of(t, table, ranges, ring, first, last):
    """The particles in the sub-cells within reach of tile ``t`` (see :func:`sub_in_reach`)."""
    total = 0
    for slot in range(table.shape[1]):
        o = table[t, slot]
        if o >= 0:
            for sub in range(8):
                if sub_in_reach(slot, sub, ring, first, last):
                    total += ranges[o, sub, 1] - ranges[o, sub, 0]
    return total


@njit(cache=True, inline="always")
def sub_in_reach(slot, sub, reach_tiles, first, last):
    """Whether sub-cell ``sub`` of the tile in table ``slot`` lies in half-cells first..last.

    Half-cells are counted from the computed tile's first one; ``first`` and
    ``last`` bound the half-cells holding voxels within reach of the tile.
    """
    side = 2 * reach_tiles + 1
    d = (slot // (side * side), (slot // side) % side, slot % side)
    bits = ((sub >> 2) & 1, (sub >> 1) & 1, sub & 1)
    for a in range(3):
        half = 2 * (d[a] - reach_tiles) + bits[a]
        if half < first or half > last:
            return False
    return True


def _nearest_to_tiles(tile_coords, table, ranges, u, reach_tiles, first, last, enough):
    """Squared distance from each tile's voxel centres to the nearest particle (or inf).

    The search stops at a distance below ``enough`` (squared): callers only
    classify tiles, so a closer particle changes nothing.
    """
    out = np.full(len(tile_coords), np.inf)
    args = (tile_coords, table, ranges, u, reach_tiles, first, last, float(enough), out)
    in_parts(_nearest_part, len(tile_coords), _PARTS, *args)
    return out


@njit(cache=True, nogil=True)
def _nearest_part(t0, t1, tile_coords, table, ranges, u, reach_tiles, first, last, enough, out):
    centre = table.shape[1] // 2  # the tile itself first: its particles end most searches
    for t in range(t0, t1):
        best = np.inf
        for step in range(table.shape[1]):
            slot = (centre + step) % table.shape[1]
            o = table[t, slot]
            if o < 0 or best < enough:
                continue
            for sub in range(8):
                if not sub_in_reach(slot, sub, reach_tiles, first, last):
                    continue
                for p in range(ranges[o, sub, 0], ranges[o, sub, 1]):
                    d2 = 0.0
                    for a in range(3):
                        x = u[p, a] - tile_coords[t, a] * TILE
                        c = min(max(np.floor(x + 0.5), 0.0), TILE - 1.0)  # nearest voxel centre
                        d2 += (x - c) * (x - c)
                    best = min(best, d2)
        out[t] = best


def reach_of(distance):
    """Tile ring and half-cell range (from a tile's first half-cell) within ``distance`` voxels."""
    ring = int(distance // TILE) + 1
    first = int(math.floor(-distance / _HALF_TILE))
    last = int(math.floor((TILE - 1 + distance) / _HALF_TILE))
    return ring, first, last


def layout(positions, voxel_size, pad, support):
    """Bin particles and list the tiles to compute.

    Returns ``(order, u, ranges, tile_coords, table, ring, n_near)``: the
    particle order, sorted positions in voxel units, the particle range of each
    sub-cell of the occupied tiles, the coordinates of every tile with a voxel
    within ``pad`` of a particle, the occupied tiles within ``ring`` tiles of
    each, and the number ``n_near`` of leading tiles within ``support`` (the
    ones a kernel reaches; the rest only hold the outer part of the band).
    """
    extent = float(np.abs(positions).max()) / voxel_size / TILE
    if extent >= _KEY_OFFSET - 2:
        raise ValueError(
            f"particles lie {extent:.3g} tiles of {TILE} voxels from the origin; "
            f"the lattice holds {_KEY_OFFSET - 2} (use a larger voxel or move the scene)"
        )
    u, keys = voxel_coords(positions, 1.0 / voxel_size)
    order = stable_argsort(keys)
    sorted_keys = keys[order]
    del keys
    u = take_rows(u, order)
    occupied, ranges = _sub_cells(sorted_keys)
    del sorted_keys
    lo, hi = _sub_boxes(ranges, u)
    # one box per occupied tile (its sub-cells' boxes reach the same tiles within pad, at an
    # eighth of the keys to deduplicate); tiles beyond pad are dropped by distance below
    tlo = np.floor((lo.min(axis=1) - pad) / TILE).astype(np.int64)
    thi = np.floor((hi.max(axis=1) + pad) / TILE).astype(np.int64)
    coords = levelset.decode_keys(np.unique(_box_keys(tlo, thi)))
    ring, first, last = reach_of(max(pad, support))
    table = levelset.neighbour_table(coords, among=occupied, reach=ring)
    d2 = _nearest_to_tiles(coords, table, ranges, u, ring, first, last, support * support)
    near = d2 < support * support
    band = ~near & (d2 < pad * pad)
    # kernel-reached tiles first, so that density and velocity are a prefix of the arrays
    pick = np.concatenate((np.flatnonzero(near), np.flatnonzero(band)))
    return order, u, ranges, coords[pick], table[pick], ring, int(near.sum())
