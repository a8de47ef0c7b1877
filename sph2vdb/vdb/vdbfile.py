"""A writer of OpenVDB's ``.vdb`` file format (file version 224, as OpenVDB 12.0 writes it).

OpenVDB's own writer (through its Python bindings) first builds a tree from our
tiles, flood-fills and prunes it, then writes it single-threaded with Blosc
compression.  This module serialises :class:`~sph2vdb.splat.grids.SparseGrid` tiles
straight into the file layout instead: the node hierarchy, masks, per-node
metadata bytes and value packing are built by whole-array NumPy operations
(:mod:`.leaves`, :mod:`.nodes`: nothing to compile on a first run) into a few large
byte strings, written with a handful of ``write`` calls.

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

from ..splat.grids import FOG_VOLUME, LEVEL_SET, SparseGrid
from .leaves import LEAF, TileScan, leaf_buffers, scan_tiles
from .nodes import N4, N5, hierarchy, nodes4, nodes5, root_tiles, topology_bytes

FILE_VERSION = 224
LIBRARY_VERSION = (12, 0)
MAGIC = 0x56444220  # "VDB " read as a little-endian integer
COMPRESS_ACTIVE_MASK = 0x2
HALF_FLOAT_SUFFIX = "_HalfFloat"
_SUFFIX_SEP = "\x1e"  # OpenVDB's separator of a duplicate grid name and its number

# OpenVDB's Tree::memUsage() of a 5-4-3 tree (file_mem_bytes), in bytes: a fixed part plus
# each node's table (a union of child pointer and value: 8 bytes for float, 16 for Vec3s),
# its masks and origin, and each leaf's node plus values; checked against OpenVDB 12 output.
_MEM_BASE = {1: 1304, 3: 1320}
_MEM_UNION = {1: 8, 3: 16}


# --- encoding one grid ------------------------------------------------------------------------


# Work units of the threads: tiles per scan task, and bytes of leaf buffers per write (a
# chunk stays in the core's cache from packing to writing).
_SCAN_TILES = 2048
_CHUNK = 1 << 20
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
        start = leaves[3]
        self.buffer_size = int(start[-1])
        cuts = np.searchsorted(start, np.arange(1, self.buffer_size // _CHUNK + 1) * _CHUNK)
        self.bounds = np.unique(np.r_[0, cuts, len(start) - 1]).tolist()

    @property
    def chunks(self) -> int:
        return len(self.bounds) - 1

    def pack(self, i: int) -> bytes:
        """The bytes of chunk ``i`` of the leaf buffers."""
        return leaf_buffers(*self._leaves, self.bounds[i], self.bounds[i + 1])

    def buffers(self) -> bytes:
        """All the leaf buffers at once (for tests)."""
        return leaf_buffers(*self._leaves, 0, len(self._leaves[1]))


def _check_index_range(origins: np.ndarray) -> None:
    if len(origins) and (origins.min() < -(2**31) or origins.max() > 2**31 - 8):
        raise ValueError("tile origins beyond OpenVDB's 32-bit index space")


def truncate_to_half(values) -> np.ndarray:
    """Float32 values rounded through 16-bit halves (what OpenVDB stores for the background)."""
    return np.asarray(values, np.float32).astype(np.float16).astype(np.float32)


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
    values = np.ascontiguousarray(grid.values, np.float32).reshape(len(origins), LEAF, nc)
    bg = np.full(nc, grid.background, np.float32)
    if np.isnan(bg).any():
        raise ValueError("the background must be a number")
    tol = np.float32(grid.tolerance)
    level_set = grid.grid_class == LEVEL_SET and nc == 1
    outside = np.float32(abs(bg[0]))
    inside = np.float32(-outside)

    # every tile scanned in the order given (slices, no copy), in ranges on the threads
    m = len(origins)
    scan = TileScan(m)
    workers = workers or _Workers(1)
    scratch = [
        np.empty(min(m, _SCAN_TILES) * LEAF * nc, np.float32) for _ in range(workers.threads)
    ]

    def scan_range(i, slot):
        r0, r1 = i * _SCAN_TILES, min(m, (i + 1) * _SCAN_TILES)
        scan_tiles(values, origins, bg, tol, level_set, half, r0, r1, scan, scratch[slot])

    workers.run(-(-m // _SCAN_TILES), scan_range)
    # depth-first order (root table by origin, then node offsets): the order OpenVDB writes in
    root_key = (((origins >> 12) + (1 << 19)) * np.array([1 << 40, 1 << 20, 1], np.int64)).sum(1)
    inner = ((origins & 4095) >> 7) @ np.array([1 << 22, 1 << 17, 1 << 12], np.int64)
    inner += ((origins & 127) >> 3) @ np.array([1 << 8, 1 << 4, 1], np.int64)
    tiles = np.lexsort((inner, root_key)).astype(np.int64)
    tiles = tiles[scan.kind[tiles] != 0]  # tiles without an active voxel are dropped
    scan = scan.take(tiles)
    o = origins[tiles]

    n4_origin, n4_start, n5_origin, n5_start = hierarchy(o)
    n4 = nodes4(values, tiles, scan.kind, o, n4_start, scan.first, scan.last, bg, level_set,
                inside, outside)  # fmt: skip
    n5 = nodes5(n4_origin, n5_start, n4, bg, level_set, inside, outside)
    at_root = root_tiles(n5_origin, n5.first, n5.last) if level_set else np.zeros((0, 3), np.int64)
    # a level set's flood fill sets the background to +|background|; OpenVDB writes it
    # rounded through a half when saving halves
    bgw = np.full(nc, outside, np.float32) if level_set else bg
    bg_file = truncate_to_half(bgw) if half else bgw
    tile_value = np.full(nc, inside, np.float32)
    is_leaf = scan.kind == 1
    leaf = scan.take(np.flatnonzero(is_leaf))
    topology = topology_bytes(bg_file, at_root, tile_value, n5_origin, n5_start, n4_start,
                              scan.kind, n5, n4, leaf.masks, bgw, half)  # fmt: skip

    start = np.zeros(len(leaf.kind) + 1, np.int64)
    np.cumsum(leaf.size, out=start[1:])
    leaves = (values, tiles[is_leaf], leaf, start, half)

    if len(tiles):
        bbox_min = tuple(int(v) for v in scan.lo.min(axis=0))
        bbox_max = tuple(int(v) for v in scan.hi.max(axis=0))
    else:  # OpenVDB's empty bounding box
        bbox_min, bbox_max = (2**31 - 1,) * 3, (-(2**31),) * 3
    union = _MEM_UNION[nc]
    mem = _MEM_BASE[nc]
    mem += len(n5_origin) * (N5 * union + 2 * N5 // 8 + 12)
    mem += len(n4_origin) * (N4 * union + 2 * N4 // 8 + 12)
    mem += len(leaf.kind) * (96 + LEAF * 4 * nc)
    return EncodedGrid(topology, leaves, bbox_min, bbox_max, int(scan.n_on.sum()), mem)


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
        # each chunk packed by one thread, written in order as soon as ready
        workers.run(encoded.chunks, lambda i, slot, p=encoded.pack: p(i), handle.write)
        if release:
            grid.origins = grid.origins[:0].copy()
            grid.values = grid.values[:0].copy()
        pos = end_pos
        del encoded
