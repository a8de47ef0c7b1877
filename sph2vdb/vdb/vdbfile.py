"""A writer of OpenVDB's ``.vdb`` file format (file version 224, as OpenVDB 12.0 writes it).

OpenVDB's own writer (through its Python bindings) first builds a tree from our
tiles, flood-fills and prunes it, then writes it single-threaded with Blosc
compression.  This module serialises :class:`~sph2vdb.splat.grids.SparseGrid` tiles
straight into the file layout instead: the node hierarchy, masks, per-node
metadata bytes and value packing are built by Numba kernels into a few large byte
buffers, written with a handful of ``write`` calls.

The file holds what OpenVDB would hold after ``to_openvdb`` (copy from dense with
a tolerance, ``signedFloodFill`` for level sets, ``prune``): every voxel reads back
with the same value and active state.  Data are not Blosc-compressed; only the
"active mask" scheme (``COMPRESS_ACTIVE_MASK``: inactive values left out and
rebuilt from the background on reading) is used, which every OpenVDB reader
understands.  Differences from OpenVDB's own files, none visible in the values:

* leaves whose 512 voxels are all active and equal (within the tolerance) are
  stored as active tiles, as OpenVDB's copy does, but internal nodes made only of
  equal tiles are not collapsed further (OpenVDB's prune would);
* no ``file_delayed_load`` metadata (an optional hint for partial reading: files
  of OpenVDB before 6.1 and streamed files have none either).

Layout of one grid (all little-endian): descriptor (unique name, tree type,
instance parent, three int64 stream offsets), compression flags, metadata,
transform, topology (buffer count, root: background, tiles and children; each
internal node: child mask, value mask, its tile values mask-compressed; each
leaf: value mask) then the leaf buffers (value mask and mask-compressed values).
"""

from __future__ import annotations

import hashlib
import os
import struct
import threading
import uuid

import numpy as np
from numba import njit

from ..splat.grids import FOG_VOLUME, LEVEL_SET, SparseGrid

FILE_VERSION = 224
LIBRARY_VERSION = (12, 0)
MAGIC = 0x56444220  # "VDB " read as a little-endian integer
COMPRESS_ACTIVE_MASK = 0x2
HALF_FLOAT_SUFFIX = "_HalfFloat"
_SUFFIX_SEP = "\x1e"  # OpenVDB's separator of a duplicate grid name and its number

# The per-node metadata byte that says how inactive values are stored (io/Compression.h).
NO_MASK_OR_INACTIVE_VALS = 0  # none, or all +background
NO_MASK_AND_MINUS_BG = 1  # all -background
NO_MASK_AND_ONE_INACTIVE_VAL = 2  # all one other value (stored)
MASK_AND_NO_INACTIVE_VALS = 3  # a mask selects -background / +background
MASK_AND_ONE_INACTIVE_VAL = 4  # a mask selects background / one stored value
MASK_AND_TWO_INACTIVE_VALS = 5  # a mask selects between two stored values
NO_MASK_AND_ALL_VALS = 6  # more than two: every value stored

# Node sizes of the 5-4-3 tree: entries of a node, and log2 of its edge in entries.
_N5, _N4, _LEAF = 32768, 4096, 512

# OpenVDB's Tree::memUsage() of a 5-4-3 tree (file_mem_bytes), in bytes: a fixed part plus
# each node's table (a union of child pointer and value: 8 bytes for float, 16 for Vec3s),
# its masks and origin, and each leaf's node plus values; checked against OpenVDB 12 output.
_MEM_BASE = {1: 1304, 3: 1320}
_MEM_UNION = {1: 8, 3: 16}


# --- float bits and half floats -------------------------------------------------------------


@njit(cache=True, inline="always")
def _half_bits(f):
    """IEEE half bits of the float32 with bits ``f``, rounded to nearest even (as OpenVDB)."""
    f = np.uint32(f)
    sign = np.uint32((f >> 16) & 0x8000)
    e = np.int64((f >> 23) & 0xFF) - 127 + 15
    m = np.int64(f & 0x7FFFFF)
    if e <= 0:
        if e < -10:
            return np.uint16(sign)  # too small: signed zero
        m = m | 0x800000
        t = 14 - e
        a = (np.int64(1) << (t - 1)) - 1
        b = (m >> t) & 1
        m = (m + a + b) >> t
        return np.uint16(sign | m)
    if e == 0xFF - (127 - 15):
        if m == 0:
            return np.uint16(sign | 0x7C00)  # infinity
        m >>= 13
        return np.uint16(sign | 0x7C00 | m | (1 if m == 0 else 0))  # NaN stays NaN
    m = m + 0xFFF + ((m >> 13) & 1)
    if m & 0x800000:
        m = 0
        e += 1
    if e > 30:
        return np.uint16(sign | 0x7C00)  # overflow: infinity
    return np.uint16(sign | (e << 10) | (m >> 13))


@njit(cache=True)
def _half_to_float_bits(h):
    """Float32 bits of the half with bits ``h``."""
    h = np.uint32(h)
    sign = (h & 0x8000) << 16
    e = np.int64((h >> 10) & 0x1F)
    m = np.int64(h & 0x3FF)
    if e == 0:
        if m == 0:
            return np.uint32(sign)
        ee = 113
        while (m & 0x400) == 0:
            m <<= 1
            ee -= 1
        return np.uint32(sign | (ee << 23) | ((m & 0x3FF) << 13))
    if e == 31:
        return np.uint32(sign | 0x7F800000 | (m << 13))
    return np.uint32(sign | ((e + 112) << 23) | (m << 13))


@njit(cache=True)
def _f32_bits(x):
    a = np.empty(1, np.float32)
    a[0] = x
    return a.view(np.uint32)[0]


def truncate_to_half(values) -> np.ndarray:
    """Float32 values rounded through 16-bit halves (what OpenVDB stores for the background)."""
    return np.asarray(values, np.float32).astype(np.float16).astype(np.float32)


# --- byte writers (Numba) -------------------------------------------------------------------


@njit(cache=True)
def _put_u32(out, pos, v):
    v = np.uint32(v)
    out[pos] = v & 0xFF
    out[pos + 1] = (v >> 8) & 0xFF
    out[pos + 2] = (v >> 16) & 0xFF
    out[pos + 3] = (v >> 24) & 0xFF
    return pos + 4


@njit(cache=True)
def _put_value(out, pos, bits, half):
    """Write one float (its float32 ``bits``) as 4 bytes, or as a 2-byte half."""
    if half:
        h = _half_bits(bits)
        out[pos] = h & 0xFF
        out[pos + 1] = (h >> 8) & 0xFF
        return pos + 2
    return _put_u32(out, pos, bits)


@njit(cache=True)
def _put_mask(out, pos, on):
    """A node mask as OpenVDB saves it: bit n of the mask is bit n % 8 of byte n // 8."""
    for b in range(on.shape[0] // 8):
        byte = 0
        for i in range(8):
            if on[8 * b + i]:
                byte |= 1 << i
        out[pos + b] = byte
    return pos + on.shape[0] // 8


@njit(cache=True)
def _exactly_equal(vals, i, ref):
    for c in range(vals.shape[1]):
        if not vals[i, c] == ref[c]:
            return False
    return True


@njit(cache=True)
def _rows_equal(a, b):
    for c in range(a.shape[0]):
        if not a[c] == b[c]:
            return False
    return True


@njit(cache=True)
def _mask_compress(vals, active, child, bg, inactive):
    """The metadata byte of a node (OpenVDB's MaskCompress) and its inactive values.

    ``vals`` (N, C) are the node's values, ``active`` its value mask, ``child``
    its child mask (skipped); ``inactive`` (2, C) receives the one or two
    inactive values to store.  Equality is exact, as OpenVDB's.
    """
    nc = vals.shape[1]
    for c in range(nc):
        inactive[0, c] = bg[c]
        inactive[1, c] = bg[c]
    unique = 0
    for i in range(vals.shape[0]):
        if unique >= 3:
            break
        if active[i] or child[i]:
            continue
        seen = (unique > 0 and _exactly_equal(vals, i, inactive[0])) or (
            unique > 1 and _exactly_equal(vals, i, inactive[1])
        )
        if not seen:
            if unique < 2:
                for c in range(nc):
                    inactive[unique, c] = vals[i, c]
            unique += 1
    minus = -bg
    if unique == 1:
        if _rows_equal(inactive[0], bg):
            return NO_MASK_OR_INACTIVE_VALS
        if _rows_equal(inactive[0], minus):
            return NO_MASK_AND_MINUS_BG
        return NO_MASK_AND_ONE_INACTIVE_VAL
    if unique == 2:
        first_bg = _rows_equal(inactive[0], bg)
        second_bg = _rows_equal(inactive[1], bg)
        if not first_bg and not second_bg:
            return MASK_AND_TWO_INACTIVE_VALS
        if second_bg:
            if _rows_equal(inactive[0], minus):
                return MASK_AND_NO_INACTIVE_VALS
            return MASK_AND_ONE_INACTIVE_VAL
        # the first is the background: swap, so that inactive[1] is the background
        for c in range(nc):
            t = inactive[0, c]
            inactive[0, c] = inactive[1, c]
            inactive[1, c] = t
        if _rows_equal(inactive[0], minus):
            return MASK_AND_NO_INACTIVE_VALS
        return MASK_AND_ONE_INACTIVE_VAL
    if unique > 2:
        return NO_MASK_AND_ALL_VALS
    return NO_MASK_OR_INACTIVE_VALS


@njit(cache=True)
def _compressed_size(meta, n_active, n, nc, half):
    """Bytes of a node's mask-compressed values (after its masks)."""
    size = 1
    if meta == NO_MASK_AND_ONE_INACTIVE_VAL or meta == MASK_AND_ONE_INACTIVE_VAL:
        size += 4 * nc  # inactive values are stored as full floats, even for halves
    elif meta == MASK_AND_TWO_INACTIVE_VALS:
        size += 8 * nc
    if meta == MASK_AND_NO_INACTIVE_VALS or meta >= MASK_AND_ONE_INACTIVE_VAL:
        if meta != NO_MASK_AND_ALL_VALS:
            size += n // 8
    count = n if meta == NO_MASK_AND_ALL_VALS else n_active
    return size + count * nc * (2 if half else 4)


@njit(cache=True)
def _truncated_bits(bits, half):
    return _half_to_float_bits(_half_bits(bits)) if half else bits


@njit(cache=True)
def _put_compressed(out, pos, vals, active, child, meta, inactive, half):
    """Write a node's values as OpenVDB's writeCompressedValues does (no Blosc/zip).

    Child entries of internal nodes hold zero, as OpenVDB writes them.
    """
    n, nc = vals.shape
    bits = vals.view(np.uint32)
    out[pos] = meta
    pos += 1
    if meta == NO_MASK_AND_ONE_INACTIVE_VAL or meta >= MASK_AND_ONE_INACTIVE_VAL:
        if meta != NO_MASK_AND_ALL_VALS:
            for c in range(nc):
                pos = _put_u32(out, pos, _truncated_bits(_f32_bits(inactive[0, c]), half))
            if meta == MASK_AND_TWO_INACTIVE_VALS:
                for c in range(nc):
                    pos = _put_u32(out, pos, _truncated_bits(_f32_bits(inactive[1, c]), half))
    if (
        meta == MASK_AND_NO_INACTIVE_VALS
        or meta == MASK_AND_ONE_INACTIVE_VAL
        or (meta == MASK_AND_TWO_INACTIVE_VALS)
    ):
        for b in range(n // 8):
            byte = 0
            for i in range(8):
                k = 8 * b + i
                if not active[k]:
                    same = True
                    for c in range(nc):
                        v = np.float32(0.0) if child[k] else vals[k, c]
                        if not v == inactive[1, c]:
                            same = False
                    if same:
                        byte |= 1 << i
            out[pos + b] = byte
        pos += n // 8
    all_values = meta == NO_MASK_AND_ALL_VALS
    for i in range(n):
        if all_values or active[i]:
            for c in range(nc):
                pos = _put_value(out, pos, 0 if child[i] else bits[i, c], half)
    return pos


# --- the kernels ------------------------------------------------------------------------------


@njit(cache=True)
def _hierarchy(origins):
    """Internal nodes of tiles sorted depth-first.

    Returns ``(n4_origin, n4_start, n5_origin, n5_start)``: node 4 ``i`` holds
    tiles ``n4_start[i]:n4_start[i + 1]``, node 5 ``j`` holds nodes 4
    ``n5_start[j]:n5_start[j + 1]``.
    """
    m = origins.shape[0]
    n4_origin = np.empty((m, 3), np.int64)
    n4_start = np.empty(m + 1, np.int64)
    n5_origin = np.empty((m, 3), np.int64)
    n5_start = np.empty(m + 1, np.int64)
    n4 = -1
    n5 = -1
    for e in range(m):
        x, y, z = origins[e, 0], origins[e, 1], origins[e, 2]
        x5, y5, z5 = x & ~4095, y & ~4095, z & ~4095
        x4, y4, z4 = x & ~127, y & ~127, z & ~127
        if n5 < 0 or x5 != n5_origin[n5, 0] or y5 != n5_origin[n5, 1] or z5 != n5_origin[n5, 2]:
            n5 += 1
            n5_origin[n5, 0], n5_origin[n5, 1], n5_origin[n5, 2] = x5, y5, z5
            n5_start[n5] = n4 + 1
        if n4 < 0 or x4 != n4_origin[n4, 0] or y4 != n4_origin[n4, 1] or z4 != n4_origin[n4, 2]:
            n4 += 1
            n4_origin[n4, 0], n4_origin[n4, 1], n4_origin[n4, 2] = x4, y4, z4
            n4_start[n4] = e
    n4_start[n4 + 1] = m
    n5_start[n5 + 1] = n4 + 1
    return (
        n4_origin[: n4 + 1].copy(),
        n4_start[: n4 + 2].copy(),
        n5_origin[: n5 + 1].copy(),
        n5_start[: n5 + 2].copy(),
    )


@njit(cache=True, nogil=True)
def _masks1(values, tiles, bg, tol, masks, n_on, e0, e1):
    """Value masks of the tiles (``scalar`` values) and their active counts.

    Written out voxel by voxel: unrolled, branch-free, unsigned indices (no
    negative-index check) and scalar backgrounds vectorise; a loop over voxels
    and components calling a helper ran 50 times slower.  Fills tiles
    ``e0:e1`` of ``masks`` and ``n_on``.
    """
    flat = values.reshape(-1)
    bg0 = bg[0]
    for e in range(e0, e1):
        base = np.uint64(tiles[e] * _LEAF * 1)
        on = 0
        for b in range(64):
            i = base + np.uint64(8 * 1 * b)
            a0 = np.int64(abs(flat[i + np.uint64(0)] - bg0) > tol)
            a1 = np.int64(abs(flat[i + np.uint64(1)] - bg0) > tol)
            a2 = np.int64(abs(flat[i + np.uint64(2)] - bg0) > tol)
            a3 = np.int64(abs(flat[i + np.uint64(3)] - bg0) > tol)
            a4 = np.int64(abs(flat[i + np.uint64(4)] - bg0) > tol)
            a5 = np.int64(abs(flat[i + np.uint64(5)] - bg0) > tol)
            a6 = np.int64(abs(flat[i + np.uint64(6)] - bg0) > tol)
            a7 = np.int64(abs(flat[i + np.uint64(7)] - bg0) > tol)
            byte = a0 | (a1 << 1) | (a2 << 2) | (a3 << 3) | (a4 << 4) | (a5 << 5) | (a6 << 6)
            masks[e, b] = byte | (a7 << 7)
            on += a0 + a1 + a2 + a3 + a4 + a5 + a6 + a7
        n_on[e] = on


@njit(cache=True, nogil=True)
def _masks3(values, tiles, bg, tol, masks, n_on, e0, e1):
    """Value masks of the tiles (``vector`` values) and their active counts.

    Written out voxel by voxel: unrolled, branch-free, unsigned indices (no
    negative-index check) and scalar backgrounds vectorise; a loop over voxels
    and components calling a helper ran 50 times slower.  Fills tiles
    ``e0:e1`` of ``masks`` and ``n_on``.
    """
    flat = values.reshape(-1)
    bg0 = bg[0]
    bg1 = bg[1]
    bg2 = bg[2]
    for e in range(e0, e1):
        base = np.uint64(tiles[e] * _LEAF * 3)
        on = 0
        for b in range(64):
            i = base + np.uint64(8 * 3 * b)
            a0 = np.int64(
                (abs(flat[i + np.uint64(0)] - bg0) > tol)
                | (abs(flat[i + np.uint64(1)] - bg1) > tol)
                | (abs(flat[i + np.uint64(2)] - bg2) > tol)
            )
            a1 = np.int64(
                (abs(flat[i + np.uint64(3)] - bg0) > tol)
                | (abs(flat[i + np.uint64(4)] - bg1) > tol)
                | (abs(flat[i + np.uint64(5)] - bg2) > tol)
            )
            a2 = np.int64(
                (abs(flat[i + np.uint64(6)] - bg0) > tol)
                | (abs(flat[i + np.uint64(7)] - bg1) > tol)
                | (abs(flat[i + np.uint64(8)] - bg2) > tol)
            )
            a3 = np.int64(
                (abs(flat[i + np.uint64(9)] - bg0) > tol)
                | (abs(flat[i + np.uint64(10)] - bg1) > tol)
                | (abs(flat[i + np.uint64(11)] - bg2) > tol)
            )
            a4 = np.int64(
                (abs(flat[i + np.uint64(12)] - bg0) > tol)
                | (abs(flat[i + np.uint64(13)] - bg1) > tol)
                | (abs(flat[i + np.uint64(14)] - bg2) > tol)
            )
            a5 = np.int64(
                (abs(flat[i + np.uint64(15)] - bg0) > tol)
                | (abs(flat[i + np.uint64(16)] - bg1) > tol)
                | (abs(flat[i + np.uint64(17)] - bg2) > tol)
            )
            a6 = np.int64(
                (abs(flat[i + np.uint64(18)] - bg0) > tol)
                | (abs(flat[i + np.uint64(19)] - bg1) > tol)
                | (abs(flat[i + np.uint64(20)] - bg2) > tol)
            )
            a7 = np.int64(
                (abs(flat[i + np.uint64(21)] - bg0) > tol)
                | (abs(flat[i + np.uint64(22)] - bg1) > tol)
                | (abs(flat[i + np.uint64(23)] - bg2) > tol)
            )
            byte = a0 | (a1 << 1) | (a2 << 2) | (a3 << 3) | (a4 << 4) | (a5 << 5) | (a6 << 6)
            masks[e, b] = byte | (a7 << 7)
            on += a0 + a1 + a2 + a3 + a4 + a5 + a6 + a7
        n_on[e] = on


@njit(cache=True, inline="always")
def _on(masks, e, n):
    return (masks[e, n >> 3] >> (n & 7)) & 1


@njit(cache=True, inline="always")
def _low_bit(bits):
    i = 0
    while not (bits >> i) & 1:
        i += 1
    return i


@njit(cache=True, inline="always")
def _high_bit(bits):
    i = 7
    while not (bits >> i) & 1:
        i -= 1
    return i


# The kernels are serial (no parallel=True: on the 2-core benchmark machine waking Numba's
# threads cost up to 40 ms, more than the kernels take).  The two leaf kernels instead work on
# a range of tiles and release the GIL, so that Python threads (see _Workers) run ranges side
# by side; each range fills its own entries or bytes, so the file is the same with any number
# of threads.  They index their 2-D arrays rather than take views in the loops (a view costs a
# reference count, an atomic operation), and use unsigned indices where a loop should vectorise.


@njit(cache=True, nogil=True)
def _leaf_scan(
    values, tiles, origins, bg, tol, level_set, half, e0, e1,
    kind, n_on, masks, outside_masks, meta, size, first, last, lo, hi,
):  # fmt: skip
    """One pass over every tile (in depth-first order): what OpenVDB makes of it.

    Per tile: ``kind`` 0 no active voxel (dropped, as OpenVDB's copy from dense
    drops it), 1 a leaf, 2 all voxels active and equal to the first (within the
    tolerance: a constant active tile, as OpenVDB makes it); the value mask;
    for level sets the signed flood fill (OpenVDB's signedFloodFill of a leaf:
    an inactive voxel takes the sign of the last active voxel met in the x, y,
    z scan), kept as the mask of inactive voxels outside, and the first and
    last values after it; the metadata byte, the buffer size and the active
    bounding box.  Active means ``|value - background| > tolerance``, as
    OpenVDB's isApproxEqual (a NaN voxel is inactive).

    Fills tiles ``e0:e1`` of the output arrays (zeroed by the caller, except
    ``masks`` and ``n_on``): ranges run on separate threads write apart.
    """
    nc = values.shape[2]
    if nc == 1:
        _masks1(values, tiles, bg, tol, masks, n_on, e0, e1)
    else:
        _masks3(values, tiles, bg, tol, masks, n_on, e0, e1)
    inside = -abs(bg[0])
    outside = abs(bg[0])
    vbytes = nc * (2 if half else 4)
    for e in range(e0, e1):
        t = tiles[e]
        xs = ys = zs = 0
        on = n_on[e]
        for b in range(64):
            byte = masks[e, b]
            if byte:
                xs |= 1 << (b >> 3)
                ys |= 1 << (b & 7)
                zs |= byte
        if on == 0:
            continue
        kind[e] = 1
        lo[e, 0] = origins[e, 0] + _low_bit(xs)
        lo[e, 1] = origins[e, 1] + _low_bit(ys)
        lo[e, 2] = origins[e, 2] + _low_bit(zs)
        hi[e, 0] = origins[e, 0] + _high_bit(xs)
        hi[e, 1] = origins[e, 1] + _high_bit(ys)
        hi[e, 2] = origins[e, 2] + _high_bit(zs)
        if on == _LEAF:
            constant = True
            for n in range(1, _LEAF):
                for c in range(nc):
                    if abs(values[t, n, c] - values[t, 0, c]) > tol:
                        constant = False
                if not constant:
                    break
            if constant:
                kind[e] = 2
                first[e] = last[e] = values[t, 0, 0]
                continue
        first[e] = last[e] = bg[0]  # other grids: inactive voxels hold the background, byte 0
        if level_set:
            n = 0
            while not _on(masks, e, n):
                n += 1
            x_in = values[t, n, 0] < 0
            any_in = any_out = False
            for x in range(8):
                x00 = x << 6
                if _on(masks, e, x00):
                    x_in = values[t, x00, 0] < 0
                y_in = x_in
                for y in range(8):
                    xy0 = x00 + (y << 3)
                    if _on(masks, e, xy0):
                        y_in = values[t, xy0, 0] < 0
                    z_in = y_in
                    for z in range(8):
                        i = xy0 + z
                        if _on(masks, e, i):
                            z_in = values[t, i, 0] < 0
                        elif z_in:
                            any_in = True
                        else:
                            any_out = True
                            outside_masks[e, i >> 3] |= 1 << (i & 7)
            for at in (0, _LEAF - 1):
                if _on(masks, e, at):
                    v = values[t, at, 0]
                else:
                    v = outside if _on(outside_masks, e, at) else inside
                if at == 0:
                    first[e] = v
                else:
                    last[e] = v
            # inactive values are only +-background: OpenVDB's metadata byte is 0, 1 or 3
            if any_in and any_out and inside != outside:
                meta[e] = MASK_AND_NO_INACTIVE_VALS
            elif any_in and inside != outside:
                meta[e] = NO_MASK_AND_MINUS_BG
        size[e] = 64 + 1 + (64 if meta[e] == MASK_AND_NO_INACTIVE_VALS else 0) + on * vbytes


@njit(cache=True, nogil=True)
def _leaf_buffers(out, raw, bits, tiles, masks, outside_masks, meta, start, e0, e1, nc, half):
    """Write the buffers of leaves ``e0:e1`` into ``out``, leaf ``e`` at ``start[e] - start[e0]``:
    value mask, metadata byte, the mask of inactive voxels at +background when both signs
    occur, then the active values.  Returns the bytes written.
    """
    vbytes = 4 * nc
    for e in range(e0, e1):
        t = tiles[e]
        pos = start[e] - start[e0]
        for b in range(64):
            out[pos + b] = masks[e, b]
        pos += 64
        out[pos] = meta[e]
        pos += 1
        if meta[e] == MASK_AND_NO_INACTIVE_VALS:
            for b in range(64):
                out[pos + b] = outside_masks[e, b]
            pos += 64
        if half:
            for n in range(_LEAF):
                if _on(masks, e, n):
                    for c in range(nc):
                        h = _half_bits(bits[t, n * nc + c])
                        out[pos] = h & 0xFF
                        out[pos + 1] = h >> 8
                        pos += 2
            continue
        # copy the runs of active voxels, found a mask byte (8 voxels) at a time
        run = -1
        for b in range(64):
            byte = masks[e, b]
            if byte == 0xFF:
                if run < 0:
                    run = 8 * b
                continue
            for k in range(8):
                n = 8 * b + k
                if (byte >> k) & 1:
                    if run < 0:
                        run = n
                elif run >= 0:
                    pos = _copy_run(out, pos, raw, t * _LEAF * vbytes, run, n, vbytes)
                    run = -1
        if run >= 0:
            pos = _copy_run(out, pos, raw, t * _LEAF * vbytes, run, _LEAF, vbytes)
    return start[e1] - start[e0]


@njit(cache=True, inline="always")
def _copy_run(out, pos, raw, tile_start, a, b, vbytes):
    """Copy voxels ``a:b`` of a tile; unsigned indices (no negative-index check) vectorise."""
    dst = np.uint64(pos)
    src = np.uint64(tile_start + a * vbytes)
    for i in range(np.uint64((b - a) * vbytes)):
        out[dst + i] = raw[src + i]
    return pos + (b - a) * vbytes


@njit(cache=True)
def _fill_node(vals, child, child_first, child_last, log2dim, inside, outside):
    """OpenVDB's signedFloodFill of an internal node's tile values from its children's signs."""
    n = vals.shape[0]
    first = 0
    while first < n and not child[first]:
        first += 1
    if first == n:
        v = inside if vals[0, 0] < 0 else outside
        vals[:, 0] = v
        return
    dim = 1 << log2dim
    x_in = child_first[first] < 0
    for x in range(dim):
        x00 = x << (2 * log2dim)
        if child[x00]:
            x_in = child_last[x00] < 0
        y_in = x_in
        for y in range(dim):
            xy0 = x00 + (y << log2dim)
            if child[xy0]:
                y_in = child_last[xy0] < 0
            z_in = y_in
            for z in range(dim):
                i = xy0 + z
                if child[i]:
                    z_in = child_last[i] < 0
                else:
                    vals[i, 0] = inside if z_in else outside


@njit(cache=True)
def _offset4(x, y, z):
    return (((x & 127) >> 3) << 8) | (((y & 127) >> 3) << 4) | ((z & 127) >> 3)


@njit(cache=True)
def _offset5(x, y, z):
    return (((x & 4095) >> 7) << 10) | (((y & 4095) >> 7) << 5) | ((z & 4095) >> 7)


@njit(cache=True)
def _nodes4(values, tiles, kind, origins, n4_start, first, last, bg, level_set, inside, outside):
    """Tables of the nodes 4 (values, value mask, child mask) and their first/last values.

    Serial: there are few nodes 4 (tens for a million particles), and a parallel
    region costs more than it saves on a busy machine.
    """
    n4 = n4_start.shape[0] - 1
    nc = values.shape[2]
    vals = np.empty((n4, _N4, nc), np.float32)
    active = np.zeros((n4, _N4), np.bool_)
    child = np.zeros((n4, _N4), np.bool_)
    node_first = np.zeros(n4, np.float32)
    node_last = np.zeros(n4, np.float32)
    for i in range(n4):
        for c in range(nc):
            vals[i, :, c] = bg[c]
        child_first = np.zeros(_N4, np.float32)
        child_last = np.zeros(_N4, np.float32)
        for e in range(n4_start[i], n4_start[i + 1]):
            o = _offset4(origins[e, 0], origins[e, 1], origins[e, 2])
            if kind[e] == 1:
                child[i, o] = True
                child_first[o] = first[e]
                child_last[o] = last[e]
            else:  # a constant active tile
                active[i, o] = True
                for c in range(nc):
                    vals[i, o, c] = values[tiles[e], 0, c]
        if level_set:
            _fill_node(vals[i], child[i], child_first, child_last, 4, inside, outside)
        node_first[i] = child_first[0] if child[i, 0] else vals[i, 0, 0]
        node_last[i] = child_last[_N4 - 1] if child[i, _N4 - 1] else vals[i, _N4 - 1, 0]
    return vals, active, child, node_first, node_last


@njit(cache=True)
def _nodes5(n4_origin, n5_start, n4_first, n4_last, nc, bg, level_set, inside, outside):
    """Tables of the nodes 5 (no tiles of their own: our tiles are leaves or leaf-sized)."""
    n5 = n5_start.shape[0] - 1
    vals = np.empty((n5, _N5, nc), np.float32)
    active = np.zeros((n5, _N5), np.bool_)
    child = np.zeros((n5, _N5), np.bool_)
    node_first = np.zeros(n5, np.float32)
    node_last = np.zeros(n5, np.float32)
    child_first = np.zeros(_N5, np.float32)
    child_last = np.zeros(_N5, np.float32)
    for j in range(n5):
        for c in range(nc):
            vals[j, :, c] = bg[c]
        for i in range(n5_start[j], n5_start[j + 1]):
            o = _offset5(n4_origin[i, 0], n4_origin[i, 1], n4_origin[i, 2])
            child[j, o] = True
            child_first[o] = n4_first[i]
            child_last[o] = n4_last[i]
        if level_set:
            _fill_node(vals[j], child[j], child_first, child_last, 5, inside, outside)
        node_first[j] = child_first[0] if child[j, 0] else vals[j, 0, 0]
        node_last[j] = child_last[_N5 - 1] if child[j, _N5 - 1] else vals[j, _N5 - 1, 0]
    return vals, active, child, node_first, node_last


@njit(cache=True)
def _topology(
    bg_bits, root_tiles, tile_bits, n5_origin, n5_start, n4_start, kind,
    v5, a5, c5, v4, a4, c4, masks, bg, half,
):  # fmt: skip
    """The topology bytes: buffer count, root, then nodes 5 and 4 and leaf masks depth-first."""
    nc = v4.shape[2]
    n5 = n5_origin.shape[0]
    n4 = n4_start.shape[0] - 1
    meta5 = np.empty(n5, np.int8)
    meta4 = np.empty(n4, np.int8)
    # each node's inactive values, kept from the sizing pass for the writing pass
    inactive5 = np.empty((n5, 2, nc), np.float32)
    inactive4 = np.empty((n4, 2, nc), np.float32)
    size = 4 + 4 * nc + 8 + root_tiles.shape[0] * (12 + 4 * nc + 1)
    for j in range(n5):
        meta5[j] = _mask_compress(v5[j], a5[j], c5[j], bg, inactive5[j])
        size += 12 + 2 * (_N5 // 8)
        size += _compressed_size(meta5[j], a5[j].sum(), _N5, nc, half)
    for i in range(n4):
        meta4[i] = _mask_compress(v4[i], a4[i], c4[i], bg, inactive4[i])
        size += 2 * (_N4 // 8) + _compressed_size(meta4[i], a4[i].sum(), _N4, nc, half)
    for e in range(kind.shape[0]):
        if kind[e] == 1:
            size += 64
    out = np.empty(size, np.uint8)
    pos = _put_u32(out, 0, 1)  # one buffer per leaf
    for c in range(nc):
        pos = _put_u32(out, pos, bg_bits[c])
    pos = _put_u32(out, pos, root_tiles.shape[0])
    pos = _put_u32(out, pos, n5)
    for r in range(root_tiles.shape[0]):
        for a in range(3):
            pos = _put_u32(out, pos, np.int32(root_tiles[r, a]))
        for c in range(nc):
            pos = _put_u32(out, pos, tile_bits[c])  # root tiles keep full floats
        out[pos] = 0  # inactive
        pos += 1
    for j in range(n5):
        for a in range(3):
            pos = _put_u32(out, pos, np.int32(n5_origin[j, a]))
        pos = _put_mask(out, pos, c5[j])
        pos = _put_mask(out, pos, a5[j])
        pos = _put_compressed(out, pos, v5[j], a5[j], c5[j], meta5[j], inactive5[j], half)
        for i in range(n5_start[j], n5_start[j + 1]):
            pos = _put_mask(out, pos, c4[i])
            pos = _put_mask(out, pos, a4[i])
            pos = _put_compressed(out, pos, v4[i], a4[i], c4[i], meta4[i], inactive4[i], half)
            for e in range(n4_start[i], n4_start[i + 1]):
                if kind[e] == 1:
                    for b in range(64):  # a loop: a slice assignment compiles a shape check
                        out[pos + b] = masks[e, b]
                    pos += 64
    return out


# --- encoding one grid ------------------------------------------------------------------------


# Work units of the threads: tiles per scan task, and bytes of leaf buffers per write (a
# chunk stays in the core's cache from packing to writing, and each thread reuses one chunk
# buffer instead of the whole grid's bytes).
_SCAN_TILES = 2048
_CHUNK = 1 << 20
_MAX_LEAF_BYTES = 64 + 1 + 64 + _LEAF * 12
THREADS = min(2, os.cpu_count() or 1)


class _Workers:
    """A few threads (the caller's among them) that run numbered tasks.

    ``run(tasks, work, emit)`` calls ``work(i, slot)`` for every ``i`` (``slot``
    numbers the thread, for per-thread buffers) and ``emit(result)`` in order of
    ``i``; a thread emits its result before it takes the next task.  The first
    error stops every thread after its current task and is raised once all have
    stopped (so nothing touches the file after a failure).
    """

    def __init__(self, threads: int):
        self.threads = max(1, int(threads))

    def run(self, tasks, work, emit=None):
        if self.threads == 1 or tasks <= 1:
            for i in range(tasks):
                result = work(i, 0)
                if emit is not None:
                    emit(result)
            return
        cond = threading.Condition()
        state = {"next": 0, "emitted": 0, "error": None}

        def loop(slot):
            try:
                while True:
                    with cond:
                        if state["error"] is not None or state["next"] >= tasks:
                            return
                        i = state["next"]
                        state["next"] += 1
                    result = work(i, slot)
                    if emit is None:
                        continue
                    with cond:
                        while state["emitted"] != i and state["error"] is None:
                            cond.wait()
                        if state["error"] is not None:
                            return
                    emit(result)
                    with cond:
                        state["emitted"] += 1
                        cond.notify_all()
            except BaseException as exc:  # noqa: BLE001 - handed to the caller below
                with cond:
                    if state["error"] is None:
                        state["error"] = exc
                    cond.notify_all()

        helpers = [threading.Thread(target=loop, args=(s,), daemon=True)
                   for s in range(1, self.threads)]  # fmt: skip
        for helper in helpers:
            helper.start()
        loop(0)
        for helper in helpers:
            helper.join()
        if state["error"] is not None:
            raise state["error"]


class EncodedGrid:
    """The topology bytes of one grid, what its leaf buffers are made of, and OpenVDB's stats.

    The leaf buffers (``buffer_size`` bytes) are packed a chunk at a time by
    :meth:`pack` (``chunks + 1`` leaf boundaries), straight before being written.
    """

    def __init__(self, topology, leaves, bbox_min, bbox_max, voxel_count, mem_bytes):
        self.topology = topology
        self._leaves = leaves
        self.bbox_min = bbox_min
        self.bbox_max = bbox_max
        self.voxel_count = voxel_count
        self.mem_bytes = mem_bytes
        start = leaves[-3]
        self.buffer_size = int(start[-1])
        cuts = np.searchsorted(start, np.arange(1, self.buffer_size // _CHUNK + 1) * _CHUNK)
        self.bounds = np.unique(np.r_[0, cuts, len(start) - 1]).tolist()

    @property
    def chunks(self) -> int:
        return len(self.bounds) - 1

    def pack(self, i: int, out: np.ndarray) -> memoryview:
        """The bytes of chunk ``i`` of the leaf buffers, packed into ``out``."""
        raw, bits, tiles, masks, outside, meta, start, nc, half = self._leaves
        e0, e1 = self.bounds[i], self.bounds[i + 1]
        n = _leaf_buffers(out, raw, bits, tiles, masks, outside, meta, start, e0, e1, nc, half)
        return memoryview(out)[:n]

    def buffers(self) -> np.ndarray:
        """All the leaf buffers at once (for tests)."""
        out = np.empty(self.buffer_size, np.uint8)
        raw, bits, tiles, masks, outside, meta, start, nc, half = self._leaves
        _leaf_buffers(out, raw, bits, tiles, masks, outside, meta, start, 0, len(tiles), nc, half)
        return out


def _check_index_range(origins: np.ndarray) -> None:
    if len(origins) and (origins.min() < -(2**31) or origins.max() > 2**31 - 8):
        raise ValueError("tile origins beyond OpenVDB's 32-bit index space")


def _root_tiles(n5_origin, n5_first, n5_last, inside):
    """Inside tiles of OpenVDB's root flood fill: gaps along z between two inside nodes 5."""
    tiles = []
    for a in range(len(n5_origin) - 1):
        d = n5_origin[a + 1] - n5_origin[a]
        if d[0] != 0 or d[1] != 0 or d[2] == 4096:
            continue
        if not (n5_last[a] < 0 and n5_first[a + 1] < 0):
            continue
        for z in range(int(n5_origin[a, 2]) + 4096, int(n5_origin[a + 1, 2]), 4096):
            tiles.append((n5_origin[a, 0], n5_origin[a, 1], z))
    return np.array(tiles, np.int64).reshape(-1, 3)


def encode_grid(grid: SparseGrid, *, half: bool = False, workers=None) -> EncodedGrid:
    """Serialise the tree of ``grid`` (topology, and leaf buffers to pack) as OpenVDB lays it out.

    Parameters
    ----------
    grid : SparseGrid
    half : bool
        Store values as 16-bit halves (the ``_HalfFloat`` tree types).
    workers : _Workers, optional
        Threads that scan the tiles (one thread by default).
    """
    nc = 3 if grid.is_vector else 1
    origins = np.ascontiguousarray(grid.origins, np.int64).reshape(-1, 3)
    _check_index_range(origins)
    if len(grid.values) != len(origins):
        raise ValueError(
            f"grid {grid.name!r}: {len(origins)} tile origins for {len(grid.values)} tiles"
        )
    values = np.ascontiguousarray(grid.values, np.float32).reshape(len(origins), _LEAF, nc)
    bg = np.full(nc, grid.background, np.float32)
    if np.isnan(bg).any():
        raise ValueError("the background must be a number")
    tol = np.float32(grid.tolerance)
    level_set = grid.grid_class == LEVEL_SET and nc == 1
    outside = np.float32(abs(bg[0]))
    inside = np.float32(-outside)

    # depth-first order (root table by origin, then node offsets): the order OpenVDB writes in
    root_key = (((origins >> 12) + (1 << 19)) * np.array([1 << 40, 1 << 20, 1], np.int64)).sum(1)
    inner = ((origins & 4095) >> 7) @ np.array([1 << 22, 1 << 17, 1 << 12], np.int64)
    inner += ((origins & 127) >> 3) @ np.array([1 << 8, 1 << 4, 1], np.int64)
    tiles = np.lexsort((inner, root_key)).astype(np.int64)
    o = np.ascontiguousarray(origins[tiles])
    m = len(tiles)
    masks, n_on = np.empty((m, 64), np.uint8), np.empty(m, np.int64)
    kind, meta, size = np.zeros(m, np.int8), np.zeros(m, np.int8), np.zeros(m, np.int64)
    outside_masks = np.zeros((m, 64), np.uint8)
    first, last = np.zeros(m, np.float32), np.zeros(m, np.float32)
    lo, hi = np.zeros((m, 3), np.int64), np.zeros((m, 3), np.int64)
    scanned = (kind, n_on, masks, outside_masks, meta, size, first, last, lo, hi)

    def scan(i, slot):
        e0, e1 = i * _SCAN_TILES, min(m, (i + 1) * _SCAN_TILES)
        _leaf_scan(values, tiles, o, bg, tol, level_set, half, e0, e1, *scanned)

    (workers or _Workers(1)).run(-(-m // _SCAN_TILES), scan)
    keep = np.flatnonzero(kind)
    if len(keep) < len(tiles):
        tiles, o, kind, masks = tiles[keep], o[keep], kind[keep], masks[keep]
        n_on, outside_masks, meta, size = n_on[keep], outside_masks[keep], meta[keep], size[keep]
        first, last, lo, hi = first[keep], last[keep], lo[keep], hi[keep]

    n4_origin, n4_start, n5_origin, n5_start = _hierarchy(o)
    v4, a4, c4, f4, l4 = _nodes4(
        values, tiles, kind, o, n4_start, first, last, bg, level_set, inside, outside
    )
    v5, a5, c5, f5, l5 = _nodes5(n4_origin, n5_start, f4, l4, nc, bg, level_set, inside, outside)
    root_tiles = _root_tiles(n5_origin, f5, l5, inside) if level_set else np.zeros((0, 3), np.int64)
    # a level set's flood fill sets the background to +|background|; OpenVDB writes it
    # rounded through a half when saving halves
    bgw = np.full(nc, outside, np.float32) if level_set else bg
    bg_file = truncate_to_half(bgw) if half else bgw
    tile_value = np.full(nc, inside, np.float32)
    topology = _topology(
        bg_file.view(np.uint32), root_tiles, tile_value.view(np.uint32), n5_origin, n5_start,
        n4_start, kind, v5, a5, c5, v4, a4, c4, masks, bgw, half,
    )  # fmt: skip

    leaf = np.flatnonzero(kind == 1)
    start = np.zeros(len(leaf) + 1, np.int64)
    np.cumsum(size[leaf], out=start[1:])
    raw = values.view(np.uint8).reshape(-1)
    bits = values.view(np.uint32).reshape(len(origins), _LEAF * nc)
    leaves = (raw, bits, tiles[leaf], masks[leaf], outside_masks[leaf], meta[leaf], start, nc, half)

    if len(tiles):
        bbox_min = tuple(int(v) for v in lo.min(axis=0))
        bbox_max = tuple(int(v) for v in hi.max(axis=0))
    else:  # OpenVDB's empty bounding box
        bbox_min, bbox_max = (2**31 - 1,) * 3, (-(2**31),) * 3
    union = _MEM_UNION[nc]
    mem = _MEM_BASE[nc]
    mem += len(n5_origin) * (_N5 * union + 2 * _N5 // 8 + 12)
    mem += len(n4_origin) * (_N4 * union + 2 * _N4 // 8 + 12)
    mem += len(leaf) * (96 + _LEAF * 4 * nc)
    return EncodedGrid(topology, leaves, bbox_min, bbox_max, int(n_on.sum()), mem)


# --- metadata, transform, file ----------------------------------------------------------------


def _string(text: str) -> bytes:
    data = text.encode("utf-8")
    return struct.pack("<I", len(data)) + data


class _Int64(int):
    """An int that OpenVDB stores as int64 whatever its size (the stats counts)."""


def _typed_value(value) -> tuple[str, bytes]:
    """OpenVDB's metadata type name and value bytes for a Python value.

    Follows the Python bindings: bool, int32 (int64 when it does not fit),
    double, string, vec3d for 3-tuples; anything else as its string.
    """
    if isinstance(value, _Int64):
        return "int64", struct.pack("<q", int(value))
    if isinstance(value, (bool, np.bool_)):
        return "bool", struct.pack("<?", bool(value))
    if isinstance(value, (int, np.integer)):
        value = int(value)
        if -(2**31) <= value < 2**31:
            return "int32", struct.pack("<i", value)
        if -(2**63) <= value < 2**63:
            return "int64", struct.pack("<q", value)
        return "string", str(value).encode("utf-8")
    if isinstance(value, (float, np.floating)):
        return "double", struct.pack("<d", float(value))
    if isinstance(value, str):
        return "string", value.encode("utf-8")
    if isinstance(value, tuple) and len(value) == 3:
        if all(isinstance(v, (int, np.integer)) and not isinstance(v, bool) for v in value):
            return "vec3i", struct.pack("<3i", *value)
        return "vec3d", struct.pack("<3d", *(float(v) for v in value))
    return "string", str(value).encode("utf-8")


def metadata_bytes(metadata: dict) -> bytes:
    """A MetaMap as OpenVDB writes it: count, then name, type name, size and value, by name."""
    items = sorted(metadata.items(), key=lambda kv: kv[0].encode("utf-8"))
    parts = [struct.pack("<I", len(items))]
    for key, value in items:
        type_name, data = _typed_value(value)
        parts += [_string(key), _string(type_name), struct.pack("<I", len(data)), data]
    return b"".join(parts)


def transform_bytes(voxel_size: float) -> bytes:
    """The linear transform of ``createLinearTransform(voxelSize=...)``: a UniformScaleMap."""
    s = float(voxel_size)
    if not s > 0:
        raise ValueError("voxel size must be positive")
    inverse = 1.0 / s
    fields = [s] * 3 + [abs(s)] * 3 + [inverse] * 3 + [inverse * inverse] * 3 + [inverse / 2] * 3
    return _string("UniformScaleMap") + struct.pack("<15d", *fields)


HEADER_SIZE = struct.calcsize("<qIIIB") + 36  # ... and the UUID's 36 characters
OLDEST_FILE_VERSION = 213  # the oldest file version OpenVDB 12 still reads


def is_whole(path) -> bool:
    """Whether ``path`` looks like a whole ``.vdb`` file, from its size and header alone.

    False for a missing or empty file, a wrong magic number, a file version older than
    OpenVDB 12 reads, or a file that ends with its header.  A cheap check (one small read) for a
    rerun deciding which frames are done; it does not read the grids.
    """
    try:
        with open(path, "rb") as handle:
            head = handle.read(HEADER_SIZE + 1)
    except OSError:
        return False
    if len(head) <= HEADER_SIZE:
        return False
    magic, version, _, _, _ = struct.unpack_from("<qIIIB", head)
    if magic != MAGIC or version < OLDEST_FILE_VERSION:  # OpenVDB 12 itself writes 225
        return False
    text = head[struct.calcsize("<qIIIB") : HEADER_SIZE]
    return text.isascii() and text.count(b"-") == 4


def file_uuid(grids, file_metadata: bytes, metadata, half: bool) -> str:
    """The file's UUID, derived from what the file holds, so identical runs give identical files.

    A hash (BLAKE2b) of the format and library versions, the half setting, the file's metadata
    and, per grid, its name, class, voxel size, background, tolerance, metadata and the bytes of
    its tiles' origins and values: everything the file's bytes follow from.  Farm caches and
    checksums can then compare files; two files with other content still get other UUIDs.
    """
    digest = hashlib.blake2b(digest_size=16)
    digest.update(struct.pack("<III?", FILE_VERSION, *LIBRARY_VERSION[:2], bool(half)))
    digest.update(file_metadata)
    for grid, extra in zip(grids, metadata, strict=True):
        head = (grid.name, grid.grid_class, float(grid.voxel_size), float(grid.background),
                float(grid.tolerance))  # fmt: skip
        digest.update(repr(head).encode("utf-8"))
        digest.update(metadata_bytes(extra))
        for array in (grid.origins, grid.values):
            array = np.ascontiguousarray(array)
            digest.update(repr((array.dtype.str, array.shape)).encode("ascii"))
            digest.update(array.reshape(-1).view(np.uint8))
    return str(uuid.UUID(bytes=digest.digest(), version=4))


def header_bytes(file_id: str | None = None) -> bytes:
    """Magic, file and library versions, "has grid offsets", and the UUID (random if not given)."""
    head = struct.pack("<qIIIB", MAGIC, FILE_VERSION, *LIBRARY_VERSION, 1)
    return head + (file_id or str(uuid.uuid4())).upper().encode("ascii")


def tree_type(grid: SparseGrid, half: bool) -> str:
    name = "Tree_vec3s_5_4_3" if grid.is_vector else "Tree_float_5_4_3"
    return name + HALF_FLOAT_SUFFIX if half else name


def unique_names(names: list[str]) -> list[str]:
    """Grid names as OpenVDB's writer makes them unique (``name\\x1eN`` for repeats)."""
    counts: dict[str, int] = {}
    for name in names:
        counts[name] = counts.get(name, 0) + 1
    taken: set[str] = set()
    out = []
    for name in names:
        unique = name + _SUFFIX_SEP + "0" if not name or counts[name] > 1 else name
        n = 1
        while unique in taken:
            unique = name + _SUFFIX_SEP + str(n)
            n += 1
        taken.add(unique)
        out.append(unique)
    return out


def grid_metadata(grid: SparseGrid, half: bool, extra: dict, encoded: EncodedGrid) -> dict:
    """The grid's metadata as the OpenVDB path leaves it, with the writer's stats added."""
    meta = {"name": grid.name}
    if grid.grid_class == LEVEL_SET:
        meta["class"] = "level set"
    elif grid.grid_class == FOG_VOLUME:
        meta["class"] = "fog volume"
    if grid.is_vector:
        meta["vector_type"] = "contravariant relative"
    meta["is_saved_as_half_float"] = bool(half)
    meta.update(extra)
    meta.update(
        {
            "file_bbox_min": encoded.bbox_min,
            "file_bbox_max": encoded.bbox_max,
            "file_compression": "active values",
            "file_mem_bytes": _Int64(encoded.mem_bytes),
            "file_voxel_count": _Int64(encoded.voxel_count),
        }
    )
    return meta


def write_grids(
    handle, grids, file_metadata: dict, *, half=False, metadata=None, release=False, threads=None
):
    """Write a whole ``.vdb`` file to the open binary ``handle``.

    Parameters
    ----------
    handle : binary file
        Written from its start, sequentially (no seeking), from up to
        ``threads`` threads but one write at a time.
    grids : list of SparseGrid
    file_metadata : dict
        File-level metadata (already OpenVDB-typed Python values).
    half : bool
        Store floats as 16-bit halves.
    metadata : list of dict, optional
        Per grid, its metadata besides name, class, vector type and half
        storage (creator, frame, ...), already OpenVDB-typed Python values.
    release : bool
        Empty each SparseGrid once it is written, so its arrays can be freed.
    threads : int, optional
        Threads that scan tiles and pack leaf buffers (default :data:`THREADS`);
        the bytes are the same with any number.
    """
    workers = _Workers(THREADS if threads is None else threads)
    metadata = metadata or [{} for _ in grids]
    file_meta = metadata_bytes(file_metadata)
    file_id = file_uuid(grids, file_meta, metadata, half)
    head = header_bytes(file_id) + file_meta + struct.pack("<i", len(grids))
    handle.write(head)
    pos = len(head)
    names = unique_names([g.name for g in grids])
    chunk_buffers = [np.empty(_CHUNK + _MAX_LEAF_BYTES, np.uint8) for _ in range(workers.threads)]
    for grid, name, extra in zip(grids, names, metadata, strict=True):
        encoded = encode_grid(grid, half=half, workers=workers)
        meta = grid_metadata(grid, half, extra, encoded)
        descriptor = _string(name) + _string(tree_type(grid, half)) + _string("")
        body = (
            struct.pack("<I", COMPRESS_ACTIVE_MASK)
            + metadata_bytes(meta)
            + transform_bytes(grid.voxel_size)
        )
        grid_pos = pos + len(descriptor) + 24
        block_pos = grid_pos + len(body) + len(encoded.topology)
        end_pos = block_pos + encoded.buffer_size
        handle.write(descriptor + struct.pack("<qqq", grid_pos, block_pos, end_pos) + body)
        handle.write(memoryview(encoded.topology))
        # each chunk packed by one thread into its buffer, written in order as soon as ready
        pack = encoded.pack
        workers.run(encoded.chunks, lambda i, slot, p=pack: p(i, chunk_buffers[slot]), handle.write)
        if release:
            grid.origins = grid.origins[:0].copy()
            grid.values = grid.values[:0].copy()
        pos = end_pos
        del encoded
