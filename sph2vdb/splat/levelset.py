"""Narrow-band redistancing and smoothing of level sets stored as sparse 8^3 tiles.

The splatter produces a raw function whose zero crossing is the free surface but
whose slope is not 1 (the Zhu-Bridson function flattens to ``-r`` inside the
fluid, the colour field is not a distance at all).  :func:`redistance` turns it
into a signed distance in the narrow band while keeping the zero crossings where
they were:

1. voxels with a neighbour of the other sign (the *interface* voxels) get the
   lesser of two distance estimates, both exact for a linear function: the
   distance to the plane through the crossings found by linear interpolation
   along each axis, ``1 / sqrt(sum_a 1 / d_a^2)``, and ``|phi0| / |grad phi0|``
   by central differences; they are then held fixed;
2. every other voxel within ``cap`` voxels is solved from them with the
   first-order Godunov upwind Eikonal update, in sweeps that are Gauss-Seidel
   inside a tile (alternating voxel orders, as in fast sweeping) and between
   the two colours of a checkerboard of tiles, until nothing changes by more
   than ``1e-4`` voxel.

Because the tiles of one colour only read tiles of the other, the result does
not depend on how tiles are split among threads.  Work is restricted to the tiles holding an
interface voxel plus the tiles within ``cap`` of them, so the cost follows the
surface area, not the fluid volume; inside them a sweep visits only the voxels
whose value can still drop: those within ``cap * sqrt(3)`` face steps of an
interface voxel (bit masks per tile) with a neighbour that has come below them
since their last visit.  The updates are a chain of dependent float32
operations, so their latency, not their count of operations, is the cost.

Values are in voxel units; inside is negative.  A voxel in a tile that is not
stored is assumed to have the sign of its stored neighbour and magnitude ``cap``:
the splatter stores every tile within reach of a particle, so the voxels next to
a missing tile are never at the interface.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .grids import TILE, Waits, in_parts

_PARTS = 32  # parts of a pass over tiles, handed out to the threads as they come free
_BITS = 21
_OFFSET = 1 << (_BITS - 1)

# slots of the six face neighbours in a 27-neighbour table, as (axis, step) pairs
_FACE_SLOTS = np.array([[4, 22], [10, 16], [12, 14]], np.int64)  # (-x, +x), (-y, +y), (-z, +z)


def tile_keys(coords: np.ndarray) -> np.ndarray:
    """Pack integer tile coordinates ``(T, 3)`` into sortable int64 keys (lexicographic order)."""
    c = np.asarray(coords, np.int64) + _OFFSET
    return (c[:, 0] << (2 * _BITS)) | (c[:, 1] << _BITS) | c[:, 2]


def decode_keys(keys: np.ndarray) -> np.ndarray:
    """Inverse of :func:`tile_keys`: int64 keys to tile coordinates ``(T, 3)``."""
    mask = (1 << _BITS) - 1
    keys = np.asarray(keys, np.int64)
    out = np.empty((len(keys), 3), np.int64)
    out[:, 0] = (keys >> (2 * _BITS)) & mask
    out[:, 1] = (keys >> _BITS) & mask
    out[:, 2] = keys & mask
    return out - _OFFSET


@njit(cache=True, inline="always")
def _first_not_below(sorted_keys, key):
    """``np.searchsorted(sorted_keys, key)``: NumPy's in a kernel compiled comparisons for
    every number type (1 CPU s of a first run)."""
    n = sorted_keys.shape[0]
    if n == 0:
        return 0
    lo = 0
    while n > 1:  # the answer lies in lo .. lo + n; halving without a branch to mispredict
        half = n >> 1
        lo += half * (sorted_keys[lo + half - 1] < key)
        n -= half
    return lo + (sorted_keys[lo] < key)


@njit(cache=True, nogil=True)
def _lookup_neighbours(t0, t1, keys, sorted_keys, sorted_index, reach, table):
    # keys are packed (i, j, k); +-1 in a field is +-1 << shift since no field wraps, so
    # the keys of one (di, dj) are consecutive: one search, then a walk along dk
    side = 2 * reach + 1
    m = sorted_keys.shape[0]
    for t in range(t0, t1):
        slot = 0
        for di in range(-reach, reach + 1):
            for dj in range(-reach, reach + 1):
                key = keys[t] + (di << (2 * _BITS)) + (dj << _BITS) - reach
                at = _first_not_below(sorted_keys, key)
                for _ in range(side):
                    while at < m and sorted_keys[at] < key:
                        at += 1
                    if at < m and sorted_keys[at] == key:
                        table[t, slot] = sorted_index[at]
                    key += 1
                    slot += 1


def neighbour_table(coords: np.ndarray, among: np.ndarray | None = None, reach: int = 1):
    """Indices of the tiles around each tile.

    Parameters
    ----------
    coords : ndarray of int, shape (T, 3)
        Tile coordinates (index-space origin / 8) to look around.
    among : ndarray of int, shape (M, 3), optional
        Tile coordinates to look for; defaults to ``coords`` itself.
    reach : int
        Neighbourhood half-width in tiles; the table has ``(2 reach + 1)^3``
        columns ordered by ``(di, dj, dk)`` with ``dk`` fastest.

    Returns
    -------
    ndarray of int64, shape (T, (2 reach + 1)^3)
        Row index into ``among`` of each neighbour, or -1 where there is none.
    """
    coords = np.asarray(coords, np.int64).reshape(-1, 3)
    among = coords if among is None else np.asarray(among, np.int64).reshape(-1, 3)
    other = tile_keys(among)
    order = np.argsort(other, kind="stable")
    table = np.full((len(coords), (2 * reach + 1) ** 3), -1, np.int64)
    args = (tile_keys(coords), other[order], order.astype(np.int64), reach, table)
    in_parts(_lookup_neighbours, len(coords), _PARTS, *args)
    return table


@njit(cache=True, inline="always")
def _at(phi, table, t, i, j, k):
    """Value at voxel (i, j, k) of tile t where one index may step one voxel outside the tile.

    Returns NaN when that tile is not stored.
    """
    di = 0
    dj = 0
    dk = 0
    if i < 0:
        di = -1
    elif i >= TILE:
        di = 1
    if j < 0:
        dj = -1
    elif j >= TILE:
        dj = 1
    if k < 0:
        dk = -1
    elif k >= TILE:
        dk = 1
    if di == 0 and dj == 0 and dk == 0:
        return phi[t, i, j, k]
    other = table[t, (di + 1) * 9 + (dj + 1) * 3 + (dk + 1)]
    if other < 0:
        return np.nan
    return phi[other, i - di * TILE, j - dj * TILE, k - dk * TILE]


@njit(cache=True, inline="always")
def _face_value(phi, other, axis, side, a, b):
    """Voxel ``(a, b)`` of the layer of tile ``other`` that touches a tile on its ``side``."""
    src = TILE - 1 if side == 0 else 0
    if axis == 0:
        return phi[other, src, a, b]
    if axis == 1:
        return phi[other, a, src, b]
    return phi[other, a, b, src]


@njit(cache=True, inline="always")
def _padded(phi, table, t, rim, out):
    """Tile t with a one-voxel rim from its face neighbours (``rim`` where there is none).

    Edges and corners of the rim are left at ``rim``: only axis neighbours are read.
    """
    out[:] = rim
    for i in range(TILE):  # loops: a slice assignment of an array compiles a shape check
        for j in range(TILE):
            for k in range(TILE):
                out[i + 1, j + 1, k + 1] = phi[t, i, j, k]
    for axis in range(3):
        for side in range(2):
            other = table[t, _FACE_SLOTS[axis, side]]
            if other < 0:
                continue
            dst = 0 if side == 0 else TILE + 1
            for a in range(TILE):
                for b in range(TILE):
                    v = _face_value(phi, other, axis, side, a, b)
                    if axis == 0:
                        out[dst, a + 1, b + 1] = v
                    elif axis == 1:
                        out[a + 1, dst, b + 1] = v
                    else:
                        out[a + 1, b + 1, dst] = v


@njit(cache=True, inline="always")
def _opposite(n, inside):
    """True when ``n`` has the other sign (NaN, a missing tile, never has)."""
    return n >= 0.0 if inside else n < 0.0


_K_FIRST = np.uint64(0x0101010101010101)  # the k = 0 bit of every row of a layer mask
_K_LAST = np.uint64(0x8080808080808080)  # the k = 7 bit
_ROW = np.uint64(0xFF)


@njit(cache=True, inline="always")
def _neighbours_of(src, faces, t, i):
    """Layer ``i`` of tile ``t``: the 6 neighbours of the voxels set in ``src`` (bit masks)."""
    w = src[t, i]
    m = ((w << np.uint64(1)) & ~_K_FIRST) | ((w >> np.uint64(1)) & ~_K_LAST)
    m |= (w << np.uint64(8)) | (w >> np.uint64(8))
    if i > 0:
        m |= src[t, i - 1]
    elif faces[t, 0] >= 0:
        m |= src[faces[t, 0], TILE - 1]
    if i < TILE - 1:
        m |= src[t, i + 1]
    elif faces[t, 1] >= 0:
        m |= src[faces[t, 1], 0]
    if faces[t, 2] >= 0:
        m |= src[faces[t, 2], i] >> np.uint64(56)
    if faces[t, 3] >= 0:
        m |= (src[faces[t, 3], i] & _ROW) << np.uint64(56)
    if faces[t, 4] >= 0:
        m |= (src[faces[t, 4], i] >> np.uint64(7)) & _K_FIRST
    if faces[t, 5] >= 0:
        m |= (src[faces[t, 5], i] & _K_FIRST) << np.uint64(7)
    return m


_SIGN_CHUNK = 1024  # tiles compared at a time: a bool per voxel of them (512 kB), not of the frame


def _sign_masks(phi0: np.ndarray) -> np.ndarray:
    """Bit masks per tile layer (bit ``8 j + k``) of the voxels below 0, shape (T, 8).

    NumPy's bit packing, not a kernel: the same bits, and one kernel fewer to compile.
    """
    out = np.empty((len(phi0), TILE * TILE), np.uint8)  # byte 8 i + j: row (i, j), bit k
    below = np.empty((min(len(phi0), _SIGN_CHUNK), TILE**3), np.bool_)
    flat = phi0.reshape(len(phi0), TILE**3)
    for c in range(0, len(phi0), _SIGN_CHUNK):
        part = flat[c : c + _SIGN_CHUNK]
        np.less(part, 0.0, out=below[: len(part)])
        out[c : c + len(part)] = np.packbits(below[: len(part)], bitorder="little").reshape(
            len(part), -1
        )
    return out.view("<u8").astype(np.uint64, copy=False)


def _interface_masks(phi0: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Bit masks per tile layer of the voxels with a face neighbour of the other sign, (T, 8).

    ``faces`` (T, 6) are the tiles' face neighbours (a missing tile has neither sign).
    A voxel's neighbours of the other sign are those of :func:`_grow` of that sign's
    mask (the two masks share no voxel).
    """
    negative = _sign_masks(phi0)
    positive = ~negative
    fixed = np.empty_like(negative)
    grown = np.empty_like(negative)
    in_parts(_grow, len(negative), _PARTS, positive, faces, grown)
    np.bitwise_and(negative, grown, out=fixed)
    in_parts(_grow, len(negative), _PARTS, negative, faces, grown)
    fixed |= positive & grown
    return fixed


@njit(cache=True, nogil=True)
def _initialise_tiles(t0, t1, phi0, table, cap, fixed, out):
    """Distance estimate at the interface voxels of tiles ``t0`` to ``t1``; +-cap elsewhere.

    ``fixed`` holds the interface voxels (:func:`_interface_masks`).
    """
    pad = np.empty((TILE + 2, TILE + 2, TILE + 2), np.float32)
    for t in range(t0, t1):
        anything = np.uint64(0)
        for i in range(TILE):
            anything |= fixed[t, i]
        for i in range(TILE):
            for j in range(TILE):
                for k in range(TILE):
                    out[t, i, j, k] = -cap if phi0[t, i, j, k] < 0.0 else cap
        if anything == 0:
            continue  # most tiles of the band domain
        _padded(phi0, table, t, np.float32(np.nan), pad)
        for i in range(TILE):
            for j in range(TILE):
                row = (fixed[t, i] >> np.uint64(8 * j)) & _ROW
                if row == 0:
                    continue
                for k in range(TILE):
                    if (row >> np.uint64(k)) & np.uint64(1) == 0:
                        continue
                    v = pad[i + 1, j + 1, k + 1]
                    inside = v < 0.0
                    inv2 = 0.0
                    grad2 = 0.0
                    zero = False
                    for axis in range(3):
                        if axis == 0:
                            below = pad[i, j + 1, k + 1]
                            above = pad[i + 2, j + 1, k + 1]
                        elif axis == 1:
                            below = pad[i + 1, j, k + 1]
                            above = pad[i + 1, j + 2, k + 1]
                        else:
                            below = pad[i + 1, j + 1, k]
                            above = pad[i + 1, j + 1, k + 2]
                        best = 2.0
                        for n in (below, above):
                            if _opposite(n, inside):
                                best = min(best, v / (v - n))  # crossing along this edge, in voxels
                        if best <= 1.0:
                            if best <= 0.0:
                                zero = True
                            else:
                                inv2 += 1.0 / (best * best)
                        if np.isnan(below):
                            slope = 0.0 if np.isnan(above) else above - v
                        elif np.isnan(above):
                            slope = v - below
                        else:
                            slope = 0.5 * (above - below)
                        grad2 += slope * slope
                    if zero:
                        d = 0.0
                    else:
                        # the plane through the axis crossings overestimates when a crossing
                        # lies beyond the next voxel, v / |grad| does at kinks: take the lesser
                        d = 1.0 / math.sqrt(inv2)
                        if grad2 > 0.0:
                            d = min(d, abs(v) / math.sqrt(grad2))
                        d = min(d, cap)
                    out[t, i, j, k] = -d if inside else d


@njit(cache=True, nogil=True)
def _grow(t0, t1, src, faces, dst):
    """``dst``: the voxels of ``src`` (layer bit masks, as ``fixed``) and their 6 neighbours."""
    for t in range(t0, t1):
        for i in range(TILE):
            dst[t, i] = src[t, i] | _neighbours_of(src, faces, t, i)


def _within_reach(fixed: np.ndarray, faces: np.ndarray, cap: float) -> np.ndarray:
    """Bit masks of the unfixed voxels whose distance can come below ``cap``.

    An update is at least its smallest neighbour plus ``1 / sqrt(3)`` and the
    fixed values are at least 0, so a voxel ``n`` face steps from every fixed
    voxel stays at or above ``n / sqrt(3)``: beyond ``cap * sqrt(3)`` steps it
    keeps ``cap``, and skipping it changes nothing.
    """
    steps = int(math.floor(cap * math.sqrt(3.0) + 1e-3))
    grown = fixed.copy()
    spare = np.empty_like(fixed)
    for _ in range(steps):
        in_parts(_grow, len(grown), _PARTS, grown, faces, spare)
        grown, spare = spare, grown
    return grown & ~fixed


@njit(cache=True, inline="always")
def _eikonal(a, b, c):
    """Godunov update with unit spacing from the three smallest axis neighbours a, b, c.

    In float32 throughout, divisions by multiplications: the sweeps are a chain
    of dependent updates, so its latency is what they cost.
    """
    # sort ascending
    if a > b:
        a, b = b, a
    if b > c:
        b, c = c, b
    if a > b:
        a, b = b, a
    u = a + np.float32(1.0)
    if u > b:
        d = a - b
        u = np.float32(0.5) * (a + b + math.sqrt(np.float32(2.0) - d * d))
        if u > c:
            s = a + b + c
            q = s * s - np.float32(3.0) * (a * a + b * b + c * c - np.float32(1.0))
            u = (s + math.sqrt(max(q, np.float32(0.0)))) * _THIRD
    return u


_THIRD = np.float32(1.0 / 3.0)
# voxels: a smaller change is not passed on to the neighbours (within about this of converged)
_PASS_ON = np.float32(1e-4)
_INV_SQRT3 = np.float32(1.0 / math.sqrt(3.0))


# lowest and highest set bit of each byte (index 0 unused)
_LOWEST = np.array([(b & -b).bit_length() - 1 for b in range(256)], np.int64)
_HIGHEST = np.array([b.bit_length() - 1 for b in range(256)], np.int64)


@njit(cache=True, inline="always")
def _mag(phi, other, i, j, k, cap):
    """|phi| at voxel (i, j, k) of tile ``other``, ``cap`` when there is no such tile."""
    return cap if other < 0 else abs(phi[other, i, j, k])


# bit j of a byte moved to bit 8 j: a +-z face's marks (bits 8 i + j) as rows of layer i
_SPREAD = np.array(
    [sum(((b >> j) & 1) << (8 * j) for j in range(TILE)) for b in range(256)], np.uint64
)


@njit(cache=True, inline="always")
def _incoming(sent, faces, t, i):
    """Layer ``i`` of the marks the face neighbours of tile ``t`` left for it (and clear them)."""
    m = np.uint64(0)
    n = faces[t, 0]  # its +x face touches our layer 0
    if i == 0 and n >= 0:
        m |= sent[n, 1]
    n = faces[t, 1]
    if i == TILE - 1 and n >= 0:
        m |= sent[n, 0]
    n = faces[t, 2]  # its +y face, bits 8 i + k, touches our row j = 0
    if n >= 0:
        m |= (sent[n, 3] >> np.uint64(8 * i)) & _ROW
    n = faces[t, 3]
    if n >= 0:
        m |= ((sent[n, 2] >> np.uint64(8 * i)) & _ROW) << np.uint64(56)
    n = faces[t, 4]  # its +z face, bits 8 i + j, touches our voxels k = 0
    if n >= 0:
        m |= _SPREAD[(sent[n, 5] >> np.uint64(8 * i)) & _ROW]
    n = faces[t, 5]
    if n >= 0:
        m |= _SPREAD[(sent[n, 4] >> np.uint64(8 * i)) & _ROW] << np.uint64(TILE - 1)
    return m


@njit(cache=True, nogil=True)
def _sweep(n0, n1, phi, live, fixed, faces, cap, tiles, fresh, pending, sent, moved, order, tol):
    """One pass of the upwind Eikonal update over the tiles of one colour, in place.

    Inside a tile the pass is Gauss-Seidel in the voxel order given by the
    three signs of ``order`` (0..7), so information crosses a tile in one
    pass.  ``tiles`` are of one colour of a checkerboard: none is a face
    neighbour of another, so each reads only neighbours and marks that no
    other thread is writing, and the result does not depend on how tiles are
    shared among threads.

    A voxel is visited only when a neighbour has come below it since its last
    visit (the update is a function of the smaller neighbours): first the
    neighbours of the fixed voxels of a ``fresh`` tile, then those marked in
    ``pending`` (the tile's own, bit masks per layer) or ``sent`` (marks left
    across each face, bit masks over the face) by a change of more than ``tol``,
    or by a change earlier in this pass.  Only ``live`` voxels are visited.
    """
    # index = step ^ flip walks 0..7 upwards (flip 0) or downwards (flip 7)
    fi = 0 if order & 4 else TILE - 1
    fj = 0 if order & 2 else TILE - 1
    si = 1 if order & 4 else -1
    sj = 1 if order & 2 else -1
    sk = 1 if order & 1 else -1
    pick = _LOWEST if order & 1 else _HIGHEST
    one = np.uint64(1)
    eight = np.uint64(8)
    # one array, allocated once: each distinct np.empty/np.zeros compiles NumPy's implementation
    scratch = np.empty((3, TILE), np.uint64)
    due = scratch[0]
    later = scratch[1]  # marks upstream in this pass: for the next visit
    out = scratch[2]  # marks across the 6 faces (2 slots spare)
    for n in range(n0, n1):
        t = tiles[n]
        for i in range(TILE):
            later[i] = 0
            out[i] = 0
            d = pending[t, i] | _incoming(sent, faces, t, i)
            if fresh[t]:
                d |= _neighbours_of(fixed, faces, t, i)
            due[i] = d & live[t, i]
        for f in range(6):
            if faces[t, f] >= 0:
                sent[faces[t, f], f ^ 1] = 0  # read: only this tile reads that face
        fresh[t] = False
        for a in range(TILE):
            i = a ^ fi
            if due[i] == 0:
                continue
            for b in range(TILE):
                j = b ^ fj
                shift = np.uint64(8 * j)
                row = (due[i] >> shift) & _ROW
                while row:
                    k = pick[row]
                    row &= ~(one << np.uint64(k))
                    xm = (
                        abs(phi[t, i - 1, j, k])
                        if i > 0
                        else _mag(phi, faces[t, 0], TILE - 1, j, k, cap)
                    )
                    xp = (
                        abs(phi[t, i + 1, j, k])
                        if i < TILE - 1
                        else _mag(phi, faces[t, 1], 0, j, k, cap)
                    )
                    ym = (
                        abs(phi[t, i, j - 1, k])
                        if j > 0
                        else _mag(phi, faces[t, 2], i, TILE - 1, k, cap)
                    )
                    yp = (
                        abs(phi[t, i, j + 1, k])
                        if j < TILE - 1
                        else _mag(phi, faces[t, 3], i, 0, k, cap)
                    )
                    zm = (
                        abs(phi[t, i, j, k - 1])
                        if k > 0
                        else _mag(phi, faces[t, 4], i, j, TILE - 1, cap)
                    )
                    zp = (
                        abs(phi[t, i, j, k + 1])
                        if k < TILE - 1
                        else _mag(phi, faces[t, 5], i, j, 0, cap)
                    )
                    ax = min(xm, xp)
                    ay = min(ym, yp)
                    az = min(zm, zp)
                    v = phi[t, i, j, k]
                    mag = abs(v)
                    if min(ax, ay, az) + _INV_SQRT3 >= mag:
                        continue  # the update is at least the nearest neighbour + 1/sqrt(3)
                    u = _eikonal(ax, ay, az)
                    if u >= mag:
                        continue
                    phi[t, i, j, k] = -u if v < 0.0 else u
                    if mag - u <= tol:
                        continue  # too small to pass on
                    # mark the neighbours above u: only they can change
                    bit = one << (shift + np.uint64(k))
                    if u < xm:
                        if i == 0:
                            out[0] |= bit
                        elif si < 0:
                            due[i - 1] |= bit & live[t, i - 1]
                        else:
                            later[i - 1] |= bit
                    if u < xp:
                        if i == TILE - 1:
                            out[1] |= bit
                        elif si > 0:
                            due[i + 1] |= bit & live[t, i + 1]
                        else:
                            later[i + 1] |= bit
                    if u < ym:
                        if j == 0:
                            out[2] |= one << np.uint64(8 * i + k)
                        elif sj < 0:
                            due[i] |= (bit >> eight) & live[t, i]
                        else:
                            later[i] |= bit >> eight
                    if u < yp:
                        if j == TILE - 1:
                            out[3] |= one << np.uint64(8 * i + k)
                        elif sj > 0:
                            due[i] |= (bit << eight) & live[t, i]
                        else:
                            later[i] |= bit << eight
                    if u < zm:
                        if k == 0:
                            out[4] |= one << np.uint64(8 * i + j)
                        elif sk < 0:
                            row |= ((live[t, i] >> (shift + np.uint64(k - 1))) & one) << np.uint64(
                                k - 1
                            )
                        else:
                            later[i] |= bit >> one
                    if u < zp:
                        if k == TILE - 1:
                            out[5] |= one << np.uint64(8 * i + j)
                        elif sk > 0:
                            row |= ((live[t, i] >> (shift + np.uint64(k + 1))) & one) << np.uint64(
                                k + 1
                            )
                        else:
                            later[i] |= bit << one
        anything = np.uint64(0)
        for i in range(TILE):
            pending[t, i] = later[i] & live[t, i]
            anything |= pending[t, i]
        for f in range(6):
            sent[t, f] = out[f]
            anything |= out[f]
        moved[t] = anything != 0


@njit(cache=True)
def _due_tiles(colour, c, fresh, moved, faces):
    """Tiles of colour ``c`` that are fresh or touch a tile that left marks in its last pass."""
    out = np.empty(colour.shape[0], np.int64)
    m = 0
    for t in range(colour.shape[0]):
        if colour[t] != c:
            continue
        due = fresh[t] or moved[t]
        for f in range(6):
            other = faces[t, f]
            if other >= 0 and moved[other]:
                due = True
        if due:
            out[m] = t
            m += 1
    return out[:m]


@njit(cache=True)
def _checkerboard(faces):
    """Colour 0 or 1 for each tile so that face neighbours differ (tiles lie on a cubic lattice).

    ``faces`` (T, 6) holds the face neighbours; each connected set of tiles
    takes colour 0 at its first tile.
    """
    n = faces.shape[0]
    colour = np.full(n, -1, np.int8)
    stack = np.empty(n, np.int64)
    for seed in range(n):
        if colour[seed] >= 0:
            continue
        colour[seed] = 0
        stack[0] = seed
        top = 1
        while top:
            top -= 1
            t = stack[top]
            for f in range(6):
                other = faces[t, f]
                if other >= 0 and colour[other] < 0:
                    colour[other] = 1 - colour[t]
                    stack[top] = other
                    top += 1
    return colour


def _dilate(seed: np.ndarray, table: np.ndarray, rings: int) -> np.ndarray:
    """Tiles within ``rings`` tile steps of a seed tile (through the 27-neighbour table)."""
    mask = seed.copy()
    for _ in range(rings):
        near = table[mask].ravel()
        mask[near[near >= 0]] = True
    return mask


def redistance(phi0: np.ndarray, table: np.ndarray, cap: float, max_sweeps: int | None = None):
    """Signed distance (in voxels) to the zero crossing of ``phi0``, within ``cap`` voxels.

    Parameters
    ----------
    phi0 : ndarray of float32, shape (T, 8, 8, 8)
        Raw level-set function, negative inside; only its sign and its zero
        crossings (by linear interpolation) are used.
    table : ndarray of int64, shape (T, 27)
        :func:`neighbour_table` of the tiles.
    cap : float
        Largest distance wanted, in voxels (the band's half width).
    max_sweeps : int, optional
        Upper bound on sweeps; by default enough for ``cap``.

    Returns
    -------
    tiles : ndarray of int64, shape (D,)
        Indices of the tiles that may hold voxels within ``cap`` of the surface.
    phi : ndarray of float32, shape (D, 8, 8, 8)
        Signed distance in those tiles, clamped to ``[-cap, cap]``.
    sub_table : ndarray of int64, shape (D, 27)
        Neighbour table restricted to those tiles (for further passes).

    Examples
    --------
    >>> import numpy as np
    >>> x = np.arange(8.0)[:, None, None] + np.zeros((1, 8, 8))
    >>> phi0 = (3.0 * (x - 3.5))[None].astype(np.float32)   # slope 3, crossing at 3.5
    >>> tiles, phi, _ = redistance(phi0, neighbour_table(np.zeros((1, 3), int)), 3.0)
    >>> np.round(phi[0, :, 0, 0], 3)
    array([-3. , -2.5, -1.5, -0.5,  0.5,  1.5,  2.5,  3. ], dtype=float32)
    """
    tiles, sub, sub_table = band_domain(phi0, table, cap)
    return tiles, solve(sub, sub_table, cap, max_sweeps), sub_table


#: What :func:`band_domain` waits for first (the warm-up's level-set helpers).
before_band = Waits()


def band_domain(phi0: np.ndarray, table: np.ndarray, cap: float):
    """The tiles that may hold voxels within ``cap`` voxels of the zero crossing of ``phi0``.

    Those holding a sign change and the tiles within ``cap`` of them.

    Returns
    -------
    tiles : ndarray of int64, shape (D,)
        Their indices.
    phi0 : ndarray of float32, shape (D, 8, 8, 8)
        A copy of their raw values.
    table : ndarray of int64, shape (D, 27)
        The neighbour table restricted to them.
    """
    before_band()
    if len(phi0) == 0:
        return np.zeros(0, np.int64), np.zeros((0,) + (TILE,) * 3, np.float32), table[:0]
    seeds = (_interface_masks(phi0, table[:, _FACE_SLOTS.ravel()]) != 0).any(axis=1)
    keep = _dilate(seeds, table, math.ceil(cap / TILE))
    tiles = np.flatnonzero(keep)
    remap = np.full(len(phi0) + 1, -1, np.int64)  # last slot maps "no tile" (-1) to -1
    remap[tiles] = np.arange(len(tiles))
    return tiles, np.ascontiguousarray(phi0[tiles]), remap[table[tiles]]


def solve(
    phi0: np.ndarray,
    table: np.ndarray,
    cap: float,
    max_sweeps: int | None = None,
    coords: np.ndarray | None = None,
):
    """Redistance tiles that already hold the whole band (see :func:`redistance`).

    Parameters are those of :func:`redistance`, with ``phi0`` and ``table`` as
    returned by :func:`band_domain`.  Returns the signed distance, shape of ``phi0``.
    With the tiles' ``coords`` (T, 3) the checkerboard's colours are those of
    the world lattice, so that any part of a level set holding a tile sweeps it
    in the same order (a frame splatted in blocks gives the same values).
    """
    phi = np.empty_like(phi0)
    faces = table[:, _FACE_SLOTS.ravel()]
    fixed = _interface_masks(phi0, faces)
    in_parts(_initialise_tiles, len(phi0), _PARTS, phi0, table, np.float32(cap), fixed, phi)
    # information moves one voxel a sweep; a diagonal path to distance cap takes cap*sqrt(3)
    limit = max_sweeps if max_sweeps is not None else int(math.ceil(cap * math.sqrt(3.0))) + 2
    live = _within_reach(fixed, faces, cap)
    colour = _checkerboard(faces) if coords is None else (coords.sum(axis=1) & 1).astype(np.int8)
    fresh = (live != 0).any(axis=1)
    pending = np.zeros_like(live)
    sent = np.zeros((len(phi), 6), np.uint64)
    moved = np.zeros(len(phi), np.bool_)
    for step in range(2 * limit):
        # each sweep is a pass over either colour; alternate opposite voxel orders,
        # cycling through all eight
        order = (7, 0, 3, 4, 5, 2, 6, 1)[(step // 2) % 8]
        tiles = _due_tiles(colour, step % 2, fresh, moved, faces)
        in_parts(
            _sweep,
            len(tiles),
            _PARTS,
            phi,
            live,
            fixed,
            faces,
            np.float32(cap),
            tiles,
            fresh,
            pending,
            sent,
            moved,
            order,
            _PASS_ON,
        )
        if step % 2 and not moved.any():
            break  # both colours done (no tile is fresh after step 1) and nothing changed
    return phi


@njit(cache=True, nogil=True)
def _laplacian_step(t0, t1, phi, table, cap, out):
    """Half a step towards the mean of the 6 neighbours, inside the band only."""
    for t in range(t0, t1):
        for i in range(TILE):
            for j in range(TILE):
                for k in range(TILE):
                    v = phi[t, i, j, k]
                    if abs(v) >= cap:
                        out[t, i, j, k] = v
                        continue
                    total = 0.0
                    for axis in range(3):
                        for step in (-1, 1):
                            a = i + step if axis == 0 else i
                            b = j + step if axis == 1 else j
                            c = k + step if axis == 2 else k
                            n = _at(phi, table, t, a, b, c)
                            total += v if np.isnan(n) else n
                    # lambda = 1/2 also damps the checkerboard mode fully
                    out[t, i, j, k] = 0.5 * v + 0.5 * (total / 6.0)


def smooth(
    phi: np.ndarray, table: np.ndarray, cap: float, passes: int, coords: np.ndarray | None = None
) -> np.ndarray:
    """Mean-curvature smoothing of a signed distance in the band, re-normalised after each pass.

    On a signed distance the Laplacian equals the mean curvature, so each pass
    moves the surface by about ``kappa / 12`` voxels (``kappa`` in 1/voxel):
    voxel-scale bumps go in a few passes while a sphere of radius 20 voxels
    shrinks by under 0.01 voxel a pass.

    Parameters
    ----------
    phi : ndarray of float32, shape (D, 8, 8, 8)
        Signed distance in voxels (from :func:`redistance`).
    table : ndarray of int64, shape (D, 27)
        Neighbour table of those tiles.
    cap : float
        Band half width in voxels.
    passes : int
        Number of smoothing passes.
    coords : ndarray of int, shape (D, 3), optional
        The tiles' coordinates, for :func:`solve`.

    Returns
    -------
    ndarray of float32, shape (D, 8, 8, 8)
    """
    out = np.empty_like(phi)
    for _ in range(passes):
        in_parts(_laplacian_step, len(phi), _PARTS, phi, table, np.float32(cap), out)
        phi = solve(out, table, cap, coords=coords)
    return phi
