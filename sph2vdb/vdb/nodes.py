"""The internal nodes of the VDB writer's 5-4-3 tree and the topology bytes that hold them.

Plain NumPy: a tree has few internal nodes (tens for a million particles), so each
node's table is built and compressed by whole-array operations, one node at a time
where the format is per node.
"""

from __future__ import annotations

import numpy as np

from .leaves import (
    MASK_AND_NO_INACTIVE_VALS,
    MASK_AND_ONE_INACTIVE_VAL,
    MASK_AND_TWO_INACTIVE_VALS,
    NO_MASK_AND_ALL_VALS,
    NO_MASK_AND_MINUS_BG,
    NO_MASK_AND_ONE_INACTIVE_VAL,
    NO_MASK_OR_INACTIVE_VALS,
    half_bits,
    pack_bits,
    sign_fill,
    through_half,
)

N5, N4 = 32768, 4096  # entries of a node 5 and a node 4


class Nodes:
    """Tables of internal nodes of one level: values (n, N, C), value and child masks (n, N),
    and each node's first and last value after the flood fill (what its parent's fill reads)."""

    def __init__(self, n: int, size: int, bg: np.ndarray):
        self.values = np.empty((n, size, len(bg)), np.float32)
        self.values[:] = bg
        self.active = np.zeros((n, size), bool)
        self.child = np.zeros((n, size), bool)
        self.first = np.zeros(n, np.float32)
        self.last = np.zeros(n, np.float32)

    def finish(self, child_first, child_last, level_set, inside, outside) -> None:
        """Flood-fill a level set's tables, then note each node's first and last value."""
        if level_set:
            fill_nodes(self.values[..., 0], self.child, child_first, child_last, inside, outside)
        end = self.values.shape[1] - 1
        self.first = np.where(self.child[:, 0], child_first[:, 0], self.values[:, 0, 0])
        self.last = np.where(self.child[:, end], child_last[:, end], self.values[:, end, 0])


def hierarchy(origins: np.ndarray):
    """Internal nodes of tiles sorted depth-first.

    Returns ``(n4_origin, n4_start, n5_origin, n5_start)``: node 4 ``i`` holds tiles
    ``n4_start[i]:n4_start[i + 1]``, node 5 ``j`` holds nodes 4 ``n5_start[j]:n5_start[j + 1]``.
    """
    m = len(origins)
    o4, o5 = origins & ~127, origins & ~4095
    new4 = np.ones(m, bool)
    new5 = np.ones(m, bool)
    new4[1:] = (o4[1:] != o4[:-1]).any(axis=1)
    new5[1:] = (o5[1:] != o5[:-1]).any(axis=1)
    at4 = np.flatnonzero(new4)
    n4_start = np.append(at4, m)
    n5_start = np.append(np.flatnonzero(new5[at4]), len(at4))
    return o4[at4], n4_start, o5[at4][n5_start[:-1]], n5_start


def _offsets(origins, shift: int, bits: int):
    """Each origin's entry in its parent node (of 2^bits entries a side, children 2^shift wide)."""
    local = (origins & ((1 << (shift + bits)) - 1)) >> shift
    return (local[:, 0] << (2 * bits)) | (local[:, 1] << bits) | local[:, 2]


def fill_nodes(values, child, child_first, child_last, inside, outside) -> None:
    """OpenVDB's signedFloodFill of internal nodes' tile values ``values`` (n, N) in place.

    A node with children: every entry that is not a child takes the sign met last in
    the x, y, z scan (children pass on the sign of their last value, the scan starts
    with the first child's first value).  A node without: the sign of its first value
    everywhere.
    """
    n = len(values)
    has_child = child.any(axis=1)
    first_child = child.argmax(axis=1)
    first_negative = child_first[np.arange(n), first_child] < 0
    filled_in = sign_fill(child, child_last < 0, first_negative)
    filled_in[~has_child] = (values[~has_child, 0] < 0)[:, None]
    fill = np.where(filled_in, inside, outside).astype(np.float32)
    keep = child & has_child[:, None]
    values[...] = np.where(keep, values, fill)


def nodes4(values, tiles, kind, origins, n4_start, first, last, bg, level_set, inside, outside):
    """The nodes 4: leaves as children, constant tiles as active tile values."""
    n4 = len(n4_start) - 1
    nodes = Nodes(n4, N4, bg)
    node = np.repeat(np.arange(n4), np.diff(n4_start))
    at = _offsets(origins, 3, 4)
    leaf, tile = kind == 1, kind == 2
    child_first = np.zeros((n4, N4), np.float32)
    child_last = np.zeros((n4, N4), np.float32)
    nodes.child[node[leaf], at[leaf]] = True
    child_first[node[leaf], at[leaf]] = first[leaf]
    child_last[node[leaf], at[leaf]] = last[leaf]
    nodes.active[node[tile], at[tile]] = True
    nodes.values[node[tile], at[tile]] = values[tiles[tile], 0]
    nodes.finish(child_first, child_last, level_set, inside, outside)
    return nodes


def nodes5(n4_origin, n5_start, n4: Nodes, bg, level_set, inside, outside):
    """The nodes 5: nodes 4 as children (they have no tiles of their own)."""
    n5 = len(n5_start) - 1
    nodes = Nodes(n5, N5, bg)
    node = np.repeat(np.arange(n5), np.diff(n5_start))
    at = _offsets(n4_origin, 7, 5)
    child_first = np.zeros((n5, N5), np.float32)
    child_last = np.zeros((n5, N5), np.float32)
    nodes.child[node, at] = True
    child_first[node, at] = n4.first
    child_last[node, at] = n4.last
    nodes.finish(child_first, child_last, level_set, inside, outside)
    return nodes


def root_tiles(n5_origin, n5_first, n5_last):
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


def _inactive_values(values, active, child, bg):
    """OpenVDB's MaskCompress of a node: its metadata byte and the inactive values to store.

    ``values`` (N, C); the inactive entries are those neither active nor children.
    Returns ``(meta, inactive)`` with ``inactive`` (2, C).  Equality is exact, as OpenVDB's.
    """
    inactive = np.stack([bg, bg])
    rows = values[~(active | child)]
    unique = 0
    if len(rows):
        unique = 1
        inactive[0] = rows[0]
        other = ~(rows == rows[0]).all(axis=1)
        other[0] = False  # a NaN is not equal to itself, but it is the value already taken
        second = np.flatnonzero(other)
        if len(second):
            unique = 2
            inactive[1] = rows[second[0]]
            other &= ~(rows == rows[second[0]]).all(axis=1)
            other[second[0]] = False
            unique += bool(other.any())
    minus = -bg
    if unique == 1:
        if (inactive[0] == bg).all():
            return NO_MASK_OR_INACTIVE_VALS, inactive
        if (inactive[0] == minus).all():
            return NO_MASK_AND_MINUS_BG, inactive
        return NO_MASK_AND_ONE_INACTIVE_VAL, inactive
    if unique == 2:
        first_bg, second_bg = (inactive[0] == bg).all(), (inactive[1] == bg).all()
        if not first_bg and not second_bg:
            return MASK_AND_TWO_INACTIVE_VALS, inactive
        if not second_bg:  # the first is the background: it goes second
            inactive = inactive[::-1].copy()
        if (inactive[0] == minus).all():
            return MASK_AND_NO_INACTIVE_VALS, inactive
        return MASK_AND_ONE_INACTIVE_VAL, inactive
    if unique > 2:
        return NO_MASK_AND_ALL_VALS, inactive
    return NO_MASK_OR_INACTIVE_VALS, inactive


def compressed_values(values, active, child, bg, half) -> list:
    """A node's values as OpenVDB's writeCompressedValues writes them (no Blosc or zip).

    Metadata byte, the one or two inactive values (full floats, rounded through halves
    when saving halves), the mask selecting the second of them (compared before
    rounding), then every value or only the active ones; child entries hold zero, as
    OpenVDB writes them.  Returns the pieces, to be joined.
    """
    meta, inactive = _inactive_values(values, active, child, bg)
    kept = through_half(inactive) if half else inactive
    parts = [bytes([meta])]
    if meta in (NO_MASK_AND_ONE_INACTIVE_VAL, MASK_AND_ONE_INACTIVE_VAL):
        parts.append(kept[0].tobytes())
    elif meta == MASK_AND_TWO_INACTIVE_VALS:
        parts.append(kept.tobytes())
    stored = np.where(child[:, None], np.float32(0), values)
    if meta in (MASK_AND_NO_INACTIVE_VALS, MASK_AND_ONE_INACTIVE_VAL, MASK_AND_TWO_INACTIVE_VALS):
        parts.append(pack_bits(~active & (stored == inactive[1]).all(axis=1)).tobytes())
    written = stored if meta == NO_MASK_AND_ALL_VALS else stored[active]
    parts.append((half_bits(written) if half else written).tobytes())
    return parts


def topology_bytes(bg_file, tiles_at_root, tile_value, n5_origin, n5_start, n4_start, kind,
                   n5: Nodes, n4: Nodes, masks, bg, half) -> bytes:  # fmt: skip
    """The topology: buffer count, root (background, tiles, children), then each node 5,
    its nodes 4 and their leaves' value masks, depth-first."""
    parts = [np.array([1], "<u4").tobytes(), bg_file.astype("<f4").tobytes()]
    parts.append(np.array([len(tiles_at_root), len(n5_origin)], "<u4").tobytes())
    for origin in tiles_at_root:  # root tiles keep full floats, inactive
        parts += [origin.astype("<i4").tobytes(), tile_value.astype("<f4").tobytes(), b"\0"]
    leaf_masks = masks.tobytes()
    row = masks.shape[1]
    leaf_end = np.cumsum(kind == 1)  # leaves before each tile's end, for the leaf masks
    for j in range(len(n5_origin)):
        parts += [n5_origin[j].astype("<i4").tobytes(), pack_bits(n5.child[j]).tobytes(),
                  pack_bits(n5.active[j]).tobytes()]  # fmt: skip
        parts += compressed_values(n5.values[j], n5.active[j], n5.child[j], bg, half)
        for i in range(n5_start[j], n5_start[j + 1]):
            parts += [pack_bits(n4.child[i]).tobytes(), pack_bits(n4.active[i]).tobytes()]
            parts += compressed_values(n4.values[i], n4.active[i], n4.child[i], bg, half)
            a = leaf_end[n4_start[i] - 1] if n4_start[i] else 0
            b = leaf_end[n4_start[i + 1] - 1]
            parts.append(leaf_masks[a * row : b * row])
    return b"".join(parts)
