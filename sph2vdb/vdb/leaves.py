"""The leaf level of the VDB writer: which tiles become leaves, their masks and their buffers.

Plain NumPy, no compiled kernels: a first run writes its first file without waiting for
a compiler, and whole arrays of tiles go through each operation at once.  The
operations that touch every voxel (the activity test, the bit packing, the copy of
the active values) release the GIL, so the writer's threads still share them.
"""

from __future__ import annotations

import functools

import numpy as np
from numba import njit

LEAF = 512  # voxels of a leaf (8^3)
MASK_BYTES = LEAF // 8

# The per-node metadata byte that says how inactive values are stored (io/Compression.h).
NO_MASK_OR_INACTIVE_VALS = 0  # none, or all +background
NO_MASK_AND_MINUS_BG = 1  # all -background
NO_MASK_AND_ONE_INACTIVE_VAL = 2  # all one other value (stored)
MASK_AND_NO_INACTIVE_VALS = 3  # a mask selects -background / +background
MASK_AND_ONE_INACTIVE_VAL = 4  # a mask selects background / one stored value
MASK_AND_TWO_INACTIVE_VALS = 5  # a mask selects between two stored values
NO_MASK_AND_ALL_VALS = 6  # more than two: every value stored

# lowest and highest set bit of every byte (entry 0 unused)
_LOW_BIT = np.array([(b & -b).bit_length() - 1 for b in range(256)], np.int64)
_HIGH_BIT = np.array([b.bit_length() - 1 for b in range(256)], np.int64)
_BITS_SET = np.array([b.bit_count() for b in range(256)], np.int16)


def half_bits(values: np.ndarray) -> np.ndarray:
    """IEEE half bits of float32 ``values``, rounded to nearest even, as OpenVDB stores halves.

    NumPy's conversion rounds as OpenVDB's does; only a NaN's payload may differ (hardware
    conversion quiets it), so NaNs are made as OpenVDB makes them: the top ten payload
    bits, at least one of them set.
    """
    values = np.asarray(values, np.float32)
    with np.errstate(over="ignore", invalid="ignore"):
        out = values.astype(np.float16).view(np.uint16)
    nan = np.isnan(values)
    if nan.any():
        bits = values[nan].view(np.uint32)
        payload = (bits & 0x7FFFFF) >> 13
        out[nan] = ((bits >> 16) & 0x8000) | 0x7C00 | payload | (payload == 0)
    return out


def through_half(values: np.ndarray) -> np.ndarray:
    """Float32 ``values`` rounded through halves (a NaN keeps its float32 bits)."""
    values = np.asarray(values, np.float32)
    with np.errstate(over="ignore", invalid="ignore"):
        rounded = values.astype(np.float16).astype(np.float32)
    return np.where(np.isnan(values), values, rounded)


def forward_fill(known: np.ndarray, value: np.ndarray, start: np.ndarray) -> np.ndarray:
    """Along the last axis, the boolean ``value`` at the last ``known`` entry up to each entry.

    ``start`` (the shape without the last axis) stands before the first entry.  The scan of
    OpenVDB's signed flood fill, one axis at a time.  Each known entry is coded as twice
    its index plus its value, so a running maximum carries both, with no gather.
    """
    n = known.shape[-1]
    code = np.arange(0, 2 * n, 2, dtype=np.int32) + value
    code = np.where(known, code, np.int32(-1))
    np.maximum.accumulate(code, axis=-1, out=code)
    return np.where(code >= 0, (code & 1).astype(bool), start[..., None])


def sign_fill(known: np.ndarray, negative: np.ndarray, first_negative: np.ndarray) -> np.ndarray:
    """Inside (True) or outside for every entry of nodes of ``dim``^3 entries, shape (n, dim^3).

    OpenVDB's signedFloodFill scan: along x, then y, then z, an entry that is not
    ``known`` takes the sign of the last known entry met (``negative`` is the sign a
    known entry passes on), starting from ``first_negative``, the sign of the node's
    first known entry.
    """
    n, size = known.shape
    dim = round(size ** (1 / 3))
    known = known.reshape(n, dim, dim, dim)
    negative = negative.reshape(n, dim, dim, dim)
    along_x = forward_fill(known[:, :, 0, 0], negative[:, :, 0, 0], first_negative)
    along_y = forward_fill(known[:, :, :, 0], negative[:, :, :, 0], along_x)
    return forward_fill(known, negative, along_y).reshape(n, size)


def pack_bits(on: np.ndarray) -> np.ndarray:
    """Node masks as OpenVDB saves them: bit n of a mask is bit n % 8 of byte n // 8."""
    return np.packbits(on, axis=-1, bitorder="little")


class TileScan:
    """What OpenVDB makes of each tile, tile by tile (see :func:`scan_tiles`).

    Attributes (one entry per tile): ``kind`` 0 no active voxel (dropped, as OpenVDB's
    copy from dense drops it), 1 a leaf, 2 all voxels active and equal to the first
    within the tolerance (a constant active tile, as OpenVDB makes it); ``masks`` the
    value masks; ``n_on`` active voxels; ``outside_masks`` for level sets the inactive
    voxels that the flood fill puts outside; ``meta`` the leaf's metadata byte;
    ``size`` its buffer's bytes; ``first``/``last`` its first and last values after
    the flood fill; ``lo``/``hi`` its active bounding box (index space).
    """

    def __init__(self, m: int):
        self.kind = np.zeros(m, np.int8)
        self.masks = np.zeros((m, MASK_BYTES), np.uint8)
        self.n_on = np.zeros(m, np.int64)
        self.outside_masks = np.zeros((m, MASK_BYTES), np.uint8)
        self.meta = np.zeros(m, np.int8)
        self.size = np.zeros(m, np.int64)
        self.first = np.zeros(m, np.float32)
        self.last = np.zeros(m, np.float32)
        self.lo = np.zeros((m, 3), np.int64)
        self.hi = np.zeros((m, 3), np.int64)

    def take(self, order: np.ndarray) -> TileScan:
        """The same entries for the tiles ``order`` (a permutation or a selection)."""
        out = TileScan.__new__(TileScan)
        for name, array in vars(self).items():
            setattr(out, name, array[order])
        return out


def scan_tiles(values, origins, bg, tol, level_set, half, r0, r1, scan: TileScan,
               scratch: np.ndarray | None = None) -> None:  # fmt: skip
    """Fill entries ``r0:r1`` of ``scan`` from tiles ``r0:r1`` of ``values`` (T, 512, C).

    Active means ``|value - background| > tolerance`` in some component, as OpenVDB's
    isApproxEqual (a NaN component is never active).  For level sets the signed flood
    fill of a leaf: an inactive voxel takes the sign of the last active voxel met in
    the x, y, z scan.  Ranges run on separate threads write apart; ``scratch`` (float32,
    at least the range's values) is reused between ranges of a thread.
    """
    v = values[r0:r1]
    k = r1 - r0
    if k == 0:
        return
    distance = (
        np.empty(v.shape, np.float32) if scratch is None else scratch[: v.size].reshape(v.shape)
    )
    np.subtract(v, bg, out=distance)
    np.abs(distance, out=distance)
    active = distance[..., 0] > tol
    for c in range(1, v.shape[2]):
        active |= distance[..., c] > tol
    del distance
    masks = pack_bits(active)
    n_on = _BITS_SET[masks].sum(axis=1, dtype=np.int64)
    kind = (n_on > 0).astype(np.int8)
    first = np.full(k, bg[0], np.float32)  # other grids: inactive voxels hold the background
    last = first.copy()
    full = np.flatnonzero(n_on == LEAF)
    if len(full):
        constant = full[_constant(v[full], tol)]
        kind[constant] = 2
        first[constant] = last[constant] = v[constant, 0, 0]
    meta = np.zeros(k, np.int8)
    outside_masks = np.zeros((k, MASK_BYTES), np.uint8)
    leaves = np.flatnonzero(kind == 1)
    if level_set and len(leaves):
        _fill_leaves(v[leaves, :, 0], masks[leaves], abs(bg[0]), leaves, first, last, meta,
                     outside_masks)  # fmt: skip
    vbytes = v.shape[2] * (2 if half else 4)
    size = MASK_BYTES + 1 + MASK_BYTES * (meta == MASK_AND_NO_INACTIVE_VALS) + n_on * vbytes
    rows = masks.reshape(k, 8, 8) != 0  # [x, y]: a voxel of the row (x, y) is active
    xs, ys = rows.any(axis=2), rows.any(axis=1)
    zs = np.bitwise_or.reduce(masks, axis=1)
    o = origins[r0:r1]
    scan.lo[r0:r1] = o + np.stack([xs.argmax(1), ys.argmax(1), _LOW_BIT[zs]], axis=1)
    top = np.stack([7 - xs[:, ::-1].argmax(1), 7 - ys[:, ::-1].argmax(1), _HIGH_BIT[zs]], 1)
    scan.hi[r0:r1] = o + top
    scan.kind[r0:r1] = kind
    scan.masks[r0:r1] = masks
    scan.n_on[r0:r1] = n_on
    scan.outside_masks[r0:r1] = outside_masks
    scan.meta[r0:r1] = meta
    scan.size[r0:r1] = np.where(kind == 1, size, 0)
    scan.first[r0:r1] = first
    scan.last[r0:r1] = last


def _constant(tiles: np.ndarray, tol) -> np.ndarray:
    """Whether every voxel of each tile (n, 512, C) is within ``tol`` of its first voxel.

    From each component's extremes: rounding a difference is monotonic, so the largest
    ``|v - v0|`` is that of the maximum or the minimum.  A NaN never differs (a NaN
    component is never beyond the tolerance); the tiles with one take the voxel-by-voxel
    test, as their extremes would be NaN.
    """
    constant = np.ones(len(tiles), bool)
    for c in range(tiles.shape[2]):
        component = tiles[:, :, c]
        v0 = component[:, 0]
        high, low = component.max(axis=1), component.min(axis=1)
        constant &= ~((high - v0 > tol) | (v0 - low > tol))
        odd = np.flatnonzero(np.isnan(high))
        if len(odd):
            constant[odd] &= ~(np.abs(component[odd] - v0[odd, None]) > tol).any(axis=1)
    return constant


@functools.cache
def _scan_table() -> np.ndarray:
    """The flood fill's scan along 8 entries, a byte at a time.

    Entry ``(known << 9) | (negative << 1) | start``: bit ``i`` of the result is the
    sign (1 inside) after entry ``i``, which a known entry sets from its bit of
    ``negative`` and an unknown one keeps; ``start`` is the sign before the first.
    """
    known = np.arange(256)[:, None, None]
    negative = np.arange(256)[None, :, None]
    state = np.broadcast_to(np.arange(2)[None, None, :], (256, 256, 2))
    out = np.zeros((256, 256, 2), np.uint8)
    for i in range(8):
        state = np.where((known >> i) & 1, (negative >> i) & 1, state)
        out |= (state << i).astype(np.uint8)
    return out.reshape(-1)


def _scan_bytes(known, negative, start):
    """The scan of :func:`_scan_table` for bytes ``known`` and ``negative`` and bits ``start``."""
    index = (known.astype(np.intp) << 9) | (negative.astype(np.intp) << 1) | start
    return _scan_table()[index]


def _fill_leaves(phi, masks, outside, rows, first, last, meta, outside_masks) -> None:
    """The signed flood fill of level-set leaves ``phi`` (n, 512) with value masks ``masks``.

    Fills entries ``rows`` of the other arrays.  Mask byte ``8 x + y`` holds the row
    (x, y) along z, so the scan along z takes one table look-up per row; the scans
    along x and y run over the rows' first voxels the same way.
    """
    n = len(phi)
    inside = np.float32(-outside)
    negative = pack_bits(phi < 0)  # bytes like the masks'
    first_byte = (masks != 0).argmax(axis=1)
    first_bits = masks[np.arange(n), first_byte]
    first_negative = (negative[np.arange(n), first_byte] >> _LOW_BIT[first_bits]) & 1
    # the first voxel of each row (z = 0) carries the scans along x and along y
    known0 = (masks & 1).reshape(n, 8, 8)
    negative0 = (negative & 1).reshape(n, 8, 8)
    weights = (1 << np.arange(8)).astype(np.uint8)
    x_known = (known0[:, :, 0] * weights).sum(axis=1)
    x_negative = (negative0[:, :, 0] * weights).sum(axis=1)
    along_x = _scan_bytes(x_known, x_negative, first_negative)  # bit x: the sign row x starts with
    x_start = (along_x[:, None] >> np.arange(8)) & 1
    y_known = (known0 * weights).sum(axis=2)
    y_negative = (negative0 * weights).sum(axis=2)
    along_y = _scan_bytes(y_known, y_negative, x_start)  # (n, 8): bit y of row x
    y_start = ((along_y[:, :, None] >> np.arange(8)) & 1).reshape(n, 64)
    state = _scan_bytes(masks, negative, y_start)  # (n, 64): bit z of row (x, y) inside
    is_in = state & ~masks
    is_out = ~state & ~masks
    outside_masks[rows] = is_out
    for byte, bit, target in ((0, 0, first), (63, 7, last)):
        on = (masks[:, byte] >> bit) & 1
        out = (is_out[:, byte] >> bit) & 1
        target[rows] = np.where(on, phi[:, 8 * byte + bit], np.where(out, outside, inside))
    # inactive values are only +-background: OpenVDB's metadata byte is 0, 1 or 3
    if inside != outside:
        any_in, any_out = is_in.any(axis=1), is_out.any(axis=1)
        meta[rows] = np.where(
            any_in & any_out,
            MASK_AND_NO_INACTIVE_VALS,
            np.where(any_in, NO_MASK_AND_MINUS_BG, NO_MASK_OR_INACTIVE_VALS),
        )


def leaf_buffers(values, tiles, scan: TileScan, start, half: bool, e0: int, e1: int):
    """The buffers of leaves ``e0:e1`` (``scan`` holds the leaves only, ``tiles`` their tiles).

    Per leaf: value mask, metadata byte, the mask of inactive voxels at +background when
    both signs occur, then the active values (as halves if ``half``); leaf ``e`` starts at
    ``start[e]`` in the grid's buffers.  Returns a uint8 array.
    """
    if e1 <= e0:
        return np.zeros(0, np.uint8)
    masks = scan.masks[e0:e1]
    active = np.unpackbits(masks, axis=1, bitorder="little").view(bool).reshape(-1)
    # voxels and tiles as opaque records: NumPy then moves them as blocks of bytes
    nc = values.shape[-1]
    tile_rows = values.reshape(len(values), -1).view(f"V{4 * nc * LEAF}").reshape(-1)
    chosen = tiles[e0:e1]
    if chosen[-1] - chosen[0] == e1 - e0 - 1 and (np.diff(chosen) == 1).all():
        block = tile_rows[chosen[0] : chosen[-1] + 1]  # consecutive tiles: no copy
    else:
        block = tile_rows[chosen]
    picked = block.view(f"V{4 * nc}")[active]  # the active voxels of the leaves, in order
    if half:
        picked = half_bits(picked.view(np.float32))
    head = np.concatenate([masks, scan.meta[e0:e1, None].view(np.uint8), scan.outside_masks[e0:e1]],
                          axis=1)  # fmt: skip
    two_masks = scan.meta[e0:e1] == MASK_AND_NO_INACTIVE_VALS
    head_size = np.where(two_masks, 2 * MASK_BYTES + 1, MASK_BYTES + 1)
    out = np.empty(start[e1] - start[e0], np.uint8)
    _interleave(out, head, head_size, picked.view(np.uint8).reshape(-1), start[e0 : e1 + 1])
    return out


def compile_kernel() -> None:
    """Compile (or load) :func:`_interleave` for the writer's argument types, on made-up leaves.

    The first run's warm-up (:mod:`sph2vdb.pipeline.warmup`) calls this in a helper process, so
    that the converter's first write loads the kernel instead of compiling it at the end.
    """
    _interleave(np.empty(3, np.uint8), np.zeros((1, 2), np.uint8), np.array([2], np.int64),
                np.zeros(1, np.uint8), np.array([0, 3], np.int64))  # fmt: skip


@njit(cache=True, nogil=True)
def _interleave(out, head, head_size, data, start):
    """Each leaf's head (its first ``head_size`` bytes of ``head``) then its values from ``data``.

    The one compiled kernel of the writer (a fraction of a second to compile): NumPy can
    only place the variable-length pieces byte by byte through masks, at ten times the cost.
    Unsigned indices: the copy loop vectorises.
    """
    a = np.uint64(0)
    for e in range(head.shape[0]):
        pos = np.uint64(start[e] - start[0])
        size = np.uint64(head_size[e])
        for b in range(size):
            out[pos + b] = head[e, b]
        pos += size
        n = np.uint64(start[e + 1] - start[e]) - size
        for i in range(n):
            out[pos + i] = data[a + i]
        a += n
