"""Our VDB writer (sph2vdb.vdb.vdbfile) against OpenVDB's: every voxel must read back the same.

Each case writes the same grids twice, with ``write_vdb`` (our writer) and with
``write_vdb(compress=True)`` (OpenVDB builds the tree, flood-fills, prunes and writes it),
reads both back with OpenVDB and compares values and active states voxel by voxel, the
metadata and the transform; Blender must load the file as it loads OpenVDB's.
"""

from __future__ import annotations

import hashlib
import io
import os
import subprocess
import sys
import threading

import numpy as np
import pytest

from sph2vdb.errors import OutputError
from sph2vdb.splat.grids import FOG_VOLUME, LEVEL_SET, TILE, SparseGrid
from sph2vdb.vdb import leaves, load_openvdb, vdbfile, write_vdb

VOXEL = 0.1
HALF_WIDTH = 3
BG = HALF_WIDTH * VOXEL
META = {"frame": 7, "time": 0.25, "source": "Part_0007.bi4", "units": "m", "dp": 0.2}


def band_level_set(sdf, lo, hi, name="surface"):
    """Level-set tiles of the narrow band of ``sdf`` (index space, in voxels) over [lo, hi).

    Built like the splatter's surface: tiles that hold a band voxel, world units,
    every voxel beyond the band at +background.
    """
    axes = [np.arange(lo[a], hi[a], TILE) for a in range(3)]
    tiles = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    centre = tiles + 3.5
    tiles = tiles[np.abs(sdf(*centre.T)) < HALF_WIDTH + 7]
    offsets = np.stack(np.meshgrid(*[np.arange(TILE)] * 3, indexing="ij"), -1)
    voxels = tiles[:, None, None, None, :] + offsets[None]
    phi = sdf(voxels[..., 0], voxels[..., 1], voxels[..., 2])
    band = np.abs(phi) < HALF_WIDTH
    keep = band.reshape(len(tiles), -1).any(axis=1)
    phi = (phi[keep] * VOXEL).astype(np.float32)
    phi[~band[keep]] = BG
    return SparseGrid(name, VOXEL, tiles[keep].astype(np.int64), phi, BG, LEVEL_SET, 0.0)


def sphere():
    """A sphere of radius 13 voxels across the origin: several root children (negative too)."""
    return band_level_set(lambda x, y, z: np.sqrt((x + 2) ** 2 + (y - 3) ** 2 + z**2) - 13.3,
                          (-24,) * 3, (24,) * 3)  # fmt: skip


def block():
    """A cube from -8 to 136: the 128^3 node [0, 128)^3 lies inside with no leaf at all."""

    def box(x, y, z):
        return np.maximum(np.maximum(np.abs(x - 64), np.abs(y - 64)), np.abs(z - 64)) - 72.0

    return band_level_set(box, (-16,) * 3, (152,) * 3)


def root_gap():
    """Inside leaves at the far corner of one 4096^3 node and the start of the node two further
    along z: OpenVDB's root flood fill puts an inside tile in the node between."""
    rng = np.random.default_rng(3)
    origins = np.array([[4088, 4088, 4088], [0, 0, 8192], [0, 0, -8], [-4096, 0, 8]])
    values = -rng.uniform(0.01, 0.2, (4, 8, 8, 8)).astype(np.float32)
    values[2] = BG
    values[2, 0, 0, 0] = -0.1
    values[3, :4] = BG
    return SparseGrid("surface", VOXEL, origins, values, BG, LEVEL_SET)


def fog():
    """Fog tiles with inactive zeros, a constant tile (an active tile in OpenVDB), an all-zero
    tile (dropped), negative coordinates and a far stray tile."""
    rng = np.random.default_rng(1)
    origins = np.array([[0, 0, 0], [8, 0, 0], [-16, 120, 4096], [-40000, 8, 16000], [64, 64, 64]])
    values = rng.random((5, 8, 8, 8)).astype(np.float32)
    values[values < 0.4] = 0
    values[1] = 0.7
    values[4] = 0
    return SparseGrid("density", VOXEL, origins, values, 0.0, FOG_VOLUME)


def velocity():
    rng = np.random.default_rng(2)
    origins = np.array([[0, 0, 0], [-8, -8, -8], [120, 4000, -4104], [-9000, 0, 24]])
    values = rng.normal(size=(4, 8, 8, 8, 3)).astype(np.float32)
    values[rng.random((4, 8, 8, 8)) < 0.3] = 0
    values[3] = (1.0, -2.0, 0.5)
    return SparseGrid("velocity", 2 * VOXEL, origins, values)


def odd_tiles():
    """Level-set tiles with what the flood fill and mask compression must get right: a leaf of
    one active voxel, an all-inside constant tile, a subnormal, NaN rows (inactive) and a
    tolerance, across two 4096^3 nodes."""
    rng = np.random.default_rng(7)
    origins = rng.integers(-3, 3, (60, 3)) * 8 + rng.integers(-2, 2, (60, 3)) * 4096
    origins = np.unique(origins, axis=0)
    values = rng.normal(0, BG, (len(origins), 8, 8, 8)).astype(np.float32)
    values[(np.abs(values) > 0.25) | (rng.random(values.shape) < 0.2)] = BG
    values[0] = BG
    values[0, 3, 4, 5] = -0.1
    values[1] = -0.05
    values[2] = BG
    values[2, 0, 0, 0], values[2, 7, 7, 7] = 1e-40, -0.2
    values[3, 1] = np.nan
    return SparseGrid("surface", VOXEL, origins, values, BG, LEVEL_SET, 0.01)


def odd_vectors():
    """Vector tiles: constant ones, empty ones and a NaN component beside active ones."""
    grid = odd_tiles()
    rng = np.random.default_rng(8)
    values = rng.normal(size=grid.values.shape + (3,)).astype(np.float32)
    values[rng.random(grid.values.shape) < 0.5] = 0
    values[5] = (1.0, 2.0, -3.0)
    values[6] = 0
    values[7, 2, 2, 2, 1] = np.nan
    return SparseGrid("velocity", 2 * VOXEL, grid.origins, values)


def write_both(tmp_path, grids_fn, half=False):
    """The same grids written by our writer and by OpenVDB's: ``(ours, openvdb's)`` paths."""
    ours, theirs = tmp_path / f"ours_{half}.vdb", tmp_path / f"openvdb_{half}.vdb"
    write_vdb(ours, grids_fn(), META, half=half)
    write_vdb(theirs, grids_fn(), META, half=half, compress=True)
    return ours, theirs


def active_voxels(grid) -> set:
    """Every active voxel (tiles expanded) as index triples."""
    out = set()
    for item in grid.citerOnValues():
        lo, hi = item["min"], item["max"]
        for i in range(lo[0], hi[0] + 1):
            for j in range(lo[1], hi[1] + 1):
                for k in range(lo[2], hi[2] + 1):
                    out.add((i, j, k))
    return out


def dense(grid, lo, hi):
    shape = tuple(int(v) for v in np.asarray(hi) - lo + 1)
    if grid.valueTypeName == "vec3s":
        shape += (3,)
    out = np.full(shape, np.nan, np.float32)
    grid.copyToArray(out, ijk=tuple(int(v) for v in lo))
    return out


def assert_same_grids(ours, theirs, regions=None, samples=(), voxels=True):
    """Read both files with OpenVDB; compare metadata, stats, values and active states."""
    vdb = load_openvdb()
    mine, file_meta = vdb.readAll(str(ours))
    ref, ref_file_meta = vdb.readAll(str(theirs))
    assert file_meta == ref_file_meta
    assert [g.name for g in mine] == [g.name for g in ref]
    for a, b in zip(mine, ref, strict=True):
        meta_a, meta_b = dict(a.metadata), dict(b.metadata)
        assert meta_a.pop("file_compression") == "active values"
        assert meta_b.pop("file_compression") == "blosc + active values"
        # class, creator, vector type, half, bbox, voxel and memory counts; OpenVDB's bindings
        # round a grid's float metadata through float32, ours keeps the double
        approx = {k: pytest.approx(v, rel=1e-7) if isinstance(v, float) else v
                  for k, v in meta_b.items()}  # fmt: skip
        assert meta_a == approx
        assert a.valueTypeName == b.valueTypeName and a.gridClass == b.gridClass
        assert a.vectorType == b.vectorType
        assert a.transform.voxelSize() == b.transform.voxelSize()
        assert a.background == b.background
        assert a.activeVoxelCount() == b.activeVoxelCount()
        assert a.evalActiveVoxelBoundingBox() == b.evalActiveVoxelBoundingBox()
        assert a.leafCount() == b.leafCount()
        if a.activeVoxelCount() == 0:
            continue
        lo, hi = (np.array(c) for c in a.evalActiveVoxelBoundingBox())
        for r_lo, r_hi in regions or [(lo - 12, hi + 12)]:
            np.testing.assert_array_equal(dense(a, r_lo, r_hi), dense(b, r_lo, r_hi))
        if voxels:
            assert active_voxels(a) == active_voxels(b)
        acc_a, acc_b = a.getConstAccessor(), b.getConstAccessor()
        for ijk in samples:
            assert acc_a.probeValue(ijk) == acc_b.probeValue(ijk), ijk
            assert acc_a.isValueOn(ijk) == acc_b.isValueOn(ijk)


def tile_regions(grid):
    """Each tile with a margin: the far tiles would make one bounding box huge."""
    return [(o - 8, o + 15) for o in grid.origins]


FAR = [(0, 0, 0), (10**6, -(10**6), 5), (-(2**30), 2**30, 0)]


@pytest.mark.parametrize("half", [False, True])
def test_level_set_sphere_reads_back_as_openvdb_writes_it(tmp_path, half):
    ours, theirs = write_both(tmp_path, lambda: [sphere()], half)
    inside = [(-2, 3, 0), (-2, 3, 8), (3, 3, 0), (-2, -5, -3)]
    assert_same_grids(ours, theirs, samples=inside + FAR)
    acc = load_openvdb().read(str(ours), "surface").getConstAccessor()
    value, active = acc.probeValue((-2, 3, 0))
    assert value < 0 and not active  # the centre: inside, beyond the band
    assert acc.probeValue((40, 40, 40))[0] > 0


@pytest.mark.parametrize("half", [False, True])
def test_block_interior_without_leaves_reads_inside(tmp_path, half):
    ours, theirs = write_both(tmp_path, lambda: [block()], half)
    deep = [(64, 64, 64), (1, 1, 1), (127, 127, 127), (64, 64, 130), (-4, 64, 64)]
    assert_same_grids(ours, theirs, samples=deep + FAR, voxels=False)
    surface = load_openvdb().read(str(ours), "surface")
    acc = surface.getConstAccessor()
    assert acc.probeValue((64, 64, 64))[0] == pytest.approx(-BG, rel=1e-3)
    assert acc.getValueDepth((64, 64, 64)) < 3  # a tile above the leaf level: no leaf there
    assert acc.probeValue((200, 64, 64))[0] == pytest.approx(BG, rel=1e-3)


def test_root_level_inside_tile_between_4096_nodes(tmp_path):
    ours, theirs = write_both(tmp_path, lambda: [root_gap()])
    gap = [(0, 0, 4096), (100, 200, 6000), (0, 0, 12300), (4095, 4095, 4095), (-1, 0, 0)]
    assert_same_grids(ours, theirs, regions=tile_regions(root_gap()), samples=gap + FAR)
    acc = load_openvdb().read(str(ours), "surface").getConstAccessor()
    assert acc.probeValue((100, 200, 6000)) == (pytest.approx(-BG), False)
    assert acc.getValueDepth((100, 200, 6000)) == 0  # a root tile


@pytest.mark.parametrize("half", [False, True])
def test_fog_and_vector_grids_with_far_tiles(tmp_path, half):
    ours, theirs = write_both(tmp_path, lambda: [fog(), velocity()], half)
    regions = tile_regions(fog()) + tile_regions(velocity())
    samples = [(3, 3, 3), (9, 1, 1), (-40000, 8, 16000), (-8995, 3, 30)] + FAR
    assert_same_grids(ours, theirs, regions=regions, samples=samples)
    density, vel = load_openvdb().readAll(str(ours))[0]
    constant = density.getConstAccessor().probeValue((9, 1, 1))  # an active tile
    assert constant == (pytest.approx(0.7, rel=1e-3 if half else 1e-7), True)
    assert vel.vectorType == load_openvdb().VectorType.CONTRAVARIANT_RELATIVE
    assert vel.transform.voxelSize()[0] == pytest.approx(2 * VOXEL)
    assert dict(vel.metadata)["is_saved_as_half_float"] is half


def test_empty_grids(tmp_path):
    def empty():
        scalar = np.zeros((0, 8, 8, 8), np.float32)
        origins = np.zeros((0, 3), np.int64)
        return [
            SparseGrid("surface", VOXEL, origins, scalar, BG, LEVEL_SET),
            SparseGrid("density", VOXEL, origins, scalar.copy(), 0.0, FOG_VOLUME),
            SparseGrid("velocity", VOXEL, origins, np.zeros((0, 8, 8, 8, 3), np.float32)),
        ]

    ours, theirs = write_both(tmp_path, empty)
    assert_same_grids(ours, theirs, samples=FAR)


def test_info_blender_and_file_layout(tmp_path, capsys):
    from sph2vdb.cli import main

    ours, theirs = write_both(tmp_path, lambda: [sphere(), fog(), velocity()])
    assert main(["info", str(ours)]) == 0
    text = capsys.readouterr().out
    assert "surface" in text and "level set" in text and "velocity" in text
    assert f"{sphere_active():,}" in text or str(sphere_active()) in text
    # the UUID follows the content: a second write of the same grids is the same file
    again = tmp_path / "again.vdb"
    write_vdb(again, [sphere(), fog(), velocity()], META)
    a, b = ours.read_bytes(), again.read_bytes()
    assert a == b
    assert a[:8] == b" BDV\0\0\0\0" and int.from_bytes(a[8:12], "little") == 224
    assert os.stat(ours).st_mode & 0o777 == 0o666 & ~_umask()

    script = (
        "import bpy, sys\n"
        "for path in sys.argv[1:]:\n"
        "    bpy.ops.object.volume_import(filepath=path)\n"
        "    obj = bpy.context.active_object\n"
        "    obj.data.grids.load()\n"
        "    print(sorted((g.name, g.data_type) for g in obj.data.grids))\n"
        "    holder = bpy.data.objects.new('mesh', bpy.data.meshes.new('mesh'))\n"
        "    bpy.context.collection.objects.link(holder)\n"
        "    mod = holder.modifiers.new('mesh', 'VOLUME_TO_MESH')\n"
        "    mod.object, mod.grid_name, mod.threshold = obj, 'surface', 0.0\n"
        "    graph = bpy.context.evaluated_depsgraph_get()\n"
        "    mesh = holder.evaluated_get(graph).to_mesh()\n"
        "    print('verts', len(mesh.vertices), round(sum(v.co.x for v in mesh.vertices), 3))\n"
    )
    done = subprocess.run([sys.executable, "-c", script, str(ours), str(theirs)],
                          capture_output=True, text=True, timeout=300)  # fmt: skip
    lines = [line for line in done.stdout.splitlines() if line.startswith(("[", "verts"))]
    assert len(lines) == 4, done.stderr
    grids = "[('density', 'FLOAT'), ('surface', 'FLOAT'), ('velocity', 'VECTOR_FLOAT')]"
    assert lines[0] == lines[2] == grids
    assert lines[1] == lines[3] and int(lines[1].split()[1]) > 100  # the same surface mesh


def sphere_active():
    grid = sphere()
    return int((np.abs(grid.values - BG) > 0).sum())


def _umask():
    mask = os.umask(0)
    os.umask(mask)
    return mask


def test_write_failures_leave_no_partial_file(tmp_path, monkeypatch):
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    with pytest.raises(OutputError, match="a_file") as info:
        write_vdb(blocker / "out.vdb", [fog()], META)
    assert "\n" not in str(info.value)

    def broken(handle, *args, **kwargs):
        handle.write(b"partial")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(vdbfile, "write_grids", broken)
    with pytest.raises(OutputError, match="No space left on device"):
        write_vdb(tmp_path / "full.vdb", [fog()], META)
    assert os.listdir(tmp_path) == ["a_file"]  # neither the file nor its temporary


def test_release_and_duplicate_names(tmp_path):
    grids = [fog(), fog()]
    write_vdb(tmp_path / "dup.vdb", grids, META, release=True)
    assert all(len(g) == 0 for g in grids)  # emptied once written
    write_vdb(tmp_path / "dup_ref.vdb", [fog(), fog()], META, compress=True)
    vdb = load_openvdb()
    names = [g.name for g in vdb.readAll(str(tmp_path / "dup.vdb"))[0]]
    assert names == [g.name for g in vdb.readAll(str(tmp_path / "dup_ref.vdb"))[0]]
    assert vdbfile.unique_names(["a", "a", "b", ""]) == ["a\x1e0", "a\x1e1", "b", "\x1e0"]


def test_half_conversion_rounds_as_openvdb():
    values = np.array([0.0, -0.0, 1e-8, 6e-8, 65504.0, 65520.0, 1e9, -np.inf], np.float32)
    # zero, -zero, below half the smallest subnormal, the smallest subnormal, the largest
    # half, rounding up to infinity, overflow, -infinity
    expected = [0x0000, 0x8000, 0x0000, 0x0001, 0x7BFF, 0x7C00, 0x7C00, 0xFC00]
    np.testing.assert_array_equal(leaves.half_bits(values), np.array(expected, np.uint16))
    # NaNs keep their top ten payload bits and stay NaN, as OpenVDB's conversion makes them
    nans = np.array([0x7F800001, 0x7FC00000, 0xFF802000, 0x7F812345], np.uint32).view(np.float32)
    np.testing.assert_array_equal(leaves.half_bits(nans), [0x7C01, 0x7E00, 0xFC01, 0x7C09])
    assert np.isnan(leaves.through_half(nans)).all()


#: SHA-256 of the fixtures written by the Numba-compiled writer this NumPy one replaced (its
#: files are read back as OpenVDB's by the tests above): the bytes must not change.
NUMBA_WRITER_SHA256 = {
    False: "32ff1440c54a4395eb95d2ea27134bac6cabf5c468eb04396da8e9a05ce82768",
    True: "cae74ed995473b8f3f41e2263cb2d6322eb92daa67d2b50051b91d31f0d2f43b",
}


@pytest.mark.parametrize("half", [False, True])
def test_bytes_as_the_compiled_writer_wrote_them(half):
    grids = [sphere(), block(), root_gap(), fog(), velocity(), odd_tiles(), odd_vectors()]
    out = io.BytesIO()
    vdbfile.write_grids(out, grids, META, half=half)
    assert hashlib.sha256(out.getvalue()).hexdigest() == NUMBA_WRITER_SHA256[half]


@pytest.mark.parametrize("half", [False, True])
def test_odd_tiles_read_back_as_openvdb_writes_them(tmp_path, half):
    ours, theirs = write_both(tmp_path, lambda: [odd_tiles(), odd_vectors()], half)
    assert_same_grids(ours, theirs, regions=tile_regions(odd_tiles()), samples=FAR)


def test_compress_option_reaches_the_writer_and_allows_mixing(tmp_path):
    from sph2vdb.cli import build_parser, settings_from_args
    from sph2vdb.pipeline.convert import _settings_key

    args = build_parser().parse_args(["convert", "x", "-o", "y", "--compress"])
    settings = settings_from_args(args)
    assert settings.compress is True
    plain = settings_from_args(build_parser().parse_args(["convert", "x", "-o", "y"]))
    assert plain.compress is False and _settings_key(plain) == _settings_key(settings)


def test_bytes_independent_of_threads(tmp_path, monkeypatch):
    # small work units so that both threads take several scan tasks and chunks of every grid
    monkeypatch.setattr(vdbfile, "_SCAN_TILES", 3)
    monkeypatch.setattr(vdbfile, "_CHUNK", 5000)
    files = []
    for threads in (1, 2, 3):
        monkeypatch.setattr(vdbfile, "THREADS", threads)
        for half in (False, True):
            path = tmp_path / f"t{threads}_{half}.vdb"
            write_vdb(path, [sphere(), block(), fog(), velocity()], META, half=half)
            files.append(path.read_bytes())
    assert files[0] != files[1]
    assert files[0::2] == [files[0]] * 3 and files[1::2] == [files[1]] * 3


@pytest.mark.parametrize("where", ["write", "pack"])
def test_failure_in_a_worker_leaves_no_file(tmp_path, monkeypatch, where):
    """A chunk's packing or writing fails in the helper thread: one-line error, no file."""
    monkeypatch.setattr(vdbfile, "_CHUNK", 5000)
    monkeypatch.setattr(vdbfile, "THREADS", 2)
    failed = []

    def in_helper():
        return threading.current_thread() is not threading.main_thread() and not failed

    original_pack = vdbfile.EncodedGrid.pack

    def pack(self, i):
        if where == "pack" and in_helper():
            failed.append(i)
            raise MemoryError("no memory for the chunk")
        return original_pack(self, i)

    real_open = open

    class Handle:  # the output file, whose write fails as on a full disk
        def __init__(self, handle):
            self.handle = handle

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.handle.close()

        def write(self, data):
            if where == "write" and in_helper():
                failed.append(len(data))
                raise OSError(28, "No space left on device")
            return self.handle.write(data)

    def fake_open(path, mode="r", *args, **kwargs):
        handle = real_open(path, mode, *args, **kwargs)
        return Handle(handle) if "w" in mode else handle

    monkeypatch.setattr(vdbfile.EncodedGrid, "pack", pack)
    monkeypatch.setattr("builtins.open", fake_open)
    error = OutputError if where == "write" else MemoryError
    with pytest.raises(error) as info:
        write_vdb(tmp_path / "out.vdb", [sphere(), fog(), velocity()], META)
    assert failed  # the helper thread did fail
    assert "\n" not in str(info.value)
    if where == "write":
        assert "No space left on device" in str(info.value)
    assert os.listdir(tmp_path) == []
