"""Readers for XML VTK, BGEO, PLY and NPZ: real solver files, round trips, damaged input."""

from __future__ import annotations

import gzip
import json
import os
import re
import struct
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import vtk
from vtk.util.numpy_support import numpy_to_vtk, vtk_to_numpy

from sph2vdb.errors import InputError
from sph2vdb.frame import ParticleFrame
from sph2vdb.io import bgeo, npz, ply, read_particles, vtk_xml
from sph2vdb.io.npz import write_npz
from sph2vdb.io.ply import write_ply


def _count_in_name(path) -> int:
    """The particle count splashsurf's test files carry in their names."""
    return int(re.search(r"_(\d+)_particles", os.path.basename(path)).group(1))


def _expect_error(path, reader):
    """Reading must raise InputError naming the file (never return partial data)."""
    with pytest.raises(InputError) as info:
        reader(path)
    assert str(info.value).startswith(str(path))
    return info.value


# ------------------------------------------------------------------ XML VTK


@pytest.fixture(scope="module")
def splashsurf(shared_data):
    return shared_data / "splashsurf"


@pytest.mark.parametrize("name", ["cube_8_particles.vtu", "fluid_250_particles.vtu"])
def test_real_vtu_matches_vtk_reader(splashsurf, name):
    path = splashsurf / name
    frame = read_particles(path)
    n = _count_in_name(path)
    assert len(frame) == n
    assert frame.velocity.shape == (n, 3) and frame.velocity.dtype == np.float32
    assert frame.arrays["pressure"].dtype == np.float64
    assert frame.arrays["density"].dtype == np.float64
    assert frame.arrays["index"].dtype == np.int64

    # VTK's own reader is the independent check of every decoded value.
    reader = vtk.vtkXMLUnstructuredGridReader()
    reader.SetFileName(str(path))
    reader.Update()
    grid = reader.GetOutput()
    data = grid.GetPointData()
    points = vtk_to_numpy(grid.GetPoints().GetData())
    np.testing.assert_array_equal(frame.positions, points.astype(np.float32))
    velocity = vtk_to_numpy(data.GetArray("velocity"))
    np.testing.assert_array_equal(frame.velocity, velocity.astype(np.float32))
    for key in ("pressure", "density", "index"):
        np.testing.assert_array_equal(frame.arrays[key], vtk_to_numpy(data.GetArray(key)))


def _vtk_dataset(kind, n, velocity_name="Vel"):
    rng = np.random.default_rng(7)
    dataset = vtk.vtkPolyData() if kind == "vtp" else vtk.vtkUnstructuredGrid()
    points = vtk.vtkPoints()
    points.SetData(numpy_to_vtk(rng.random((n, 3))))
    dataset.SetPoints(points)
    columns = {
        velocity_name: rng.standard_normal((n, 3)).astype(np.float32),
        "Idp": np.arange(n, dtype=np.uint32)[::-1].copy(),
        "Type": (np.arange(n) % 3).astype(np.uint8),
        "Press": rng.random(n),
        "Mk": np.full(n, -5, dtype=np.int16),
    }
    for name, values in columns.items():
        array = numpy_to_vtk(values, deep=True)
        array.SetName(name)
        dataset.GetPointData().AddArray(array)
    time = numpy_to_vtk(np.array([0.35]), deep=True)
    time.SetName("TimeValue")
    dataset.GetFieldData().AddArray(time)
    return dataset, columns


def _write_vtk_xml(path, dataset, mode, compressor="none", encode=True, header64=False):
    writer = (
        vtk.vtkXMLPolyDataWriter() if path.suffix == ".vtp" else vtk.vtkXMLUnstructuredGridWriter()
    )
    writer.SetFileName(str(path))
    writer.SetInputData(dataset)
    getattr(writer, "SetDataModeTo" + mode.title())()
    getattr(
        writer, "SetCompressorTypeTo" + {"none": "None", "zlib": "ZLib", "lzma": "LZMA"}[compressor]
    )()
    writer.SetEncodeAppendedData(encode)
    if header64:
        writer.SetHeaderTypeToUInt64()
    writer.SetBlockSize(1024)  # several compressed blocks per array
    assert writer.Write() == 1
    return path


XML_VARIANTS = [
    # (suffix, data mode, compressor, base64 for appended, 64-bit headers)
    ("vtp", "ascii", "none", True, False),
    ("vtp", "binary", "none", True, False),  # inline base64
    ("vtp", "binary", "zlib", True, True),
    ("vtp", "appended", "none", False, False),  # raw appended
    ("vtp", "appended", "zlib", False, True),
    ("vtp", "appended", "none", True, True),  # base64 appended
    ("vtp", "appended", "zlib", True, False),
    ("vtu", "appended", "lzma", False, False),
    ("vtu", "binary", "none", True, True),
    ("vtu", "appended", "zlib", True, True),
]


@pytest.mark.parametrize("suffix, mode, compressor, encode, header64", XML_VARIANTS)
def test_vtk_xml_variants_round_trip(tmp_path, suffix, mode, compressor, encode, header64):
    dataset, columns = _vtk_dataset(suffix, 700)
    path = _write_vtk_xml(tmp_path / f"p.{suffix}", dataset, mode, compressor, encode, header64)
    frame = vtk_xml.read(path)
    assert len(frame) == 700
    np.testing.assert_array_equal(
        frame.positions, vtk_to_numpy(dataset.GetPoints().GetData()).astype(np.float32)
    )
    np.testing.assert_array_equal(frame.velocity, columns["Vel"])
    assert "Vel" not in frame.arrays
    for name in ("Idp", "Type", "Press", "Mk"):
        assert frame.arrays[name].dtype == columns[name].dtype
        np.testing.assert_array_equal(frame.arrays[name], columns[name])
    assert frame.time == pytest.approx(0.35)


@pytest.mark.parametrize("name", ["velocity", "Velocity", "vel", "v"])
def test_vtk_xml_velocity_names(tmp_path, name):
    dataset, columns = _vtk_dataset("vtp", 20, velocity_name=name)
    frame = vtk_xml.read(_write_vtk_xml(tmp_path / "p.vtp", dataset, "appended", "zlib"))
    np.testing.assert_array_equal(frame.velocity, columns[name])
    assert name not in frame.arrays


def test_vtk_xml_several_pieces_join_like_vtk(tmp_path):
    dataset, columns = _vtk_dataset("vtp", 90)
    verts = vtk.vtkCellArray()
    for i in range(90):
        verts.InsertNextCell(1)
        verts.InsertCellPoint(i)
    dataset.SetVerts(verts)
    path = tmp_path / "pieces.vtp"
    writer = vtk.vtkXMLPolyDataWriter()
    writer.SetFileName(str(path))
    writer.SetInputData(dataset)
    writer.SetNumberOfPieces(3)
    writer.Write()
    reader = vtk.vtkXMLPolyDataReader()
    reader.SetFileName(str(path))
    reader.Update()
    expected = reader.GetOutput()
    frame = vtk_xml.read(path)
    assert len(frame) == expected.GetNumberOfPoints()
    np.testing.assert_array_equal(
        frame.arrays["Idp"], vtk_to_numpy(expected.GetPointData().GetArray("Idp"))
    )


def _damaged_copies(data: bytes, points: int):
    """Truncations at many places, and header counts off by one either way."""
    for cut in np.linspace(60, len(data) - 5, 25).astype(int):
        yield f"cut at {cut}", data[:cut]
    for other in (points - 1, points + 1):
        yield (
            f"{other} points",
            data.replace(
                f'NumberOfPoints="{points}"'.encode(), f'NumberOfPoints="{other}"'.encode()
            ),
        )


@pytest.mark.parametrize(
    "variant", [v for v in XML_VARIANTS if v[1] != "ascii"] + [XML_VARIANTS[0]]
)
def test_vtk_xml_damaged_files_raise(tmp_path, variant):
    suffix, mode, compressor, encode, header64 = variant
    dataset, _ = _vtk_dataset(suffix, 300)
    good = _write_vtk_xml(tmp_path / f"good.{suffix}", dataset, mode, compressor, encode, header64)
    bad = tmp_path / f"bad.{suffix}"
    for label, data in _damaged_copies(good.read_bytes(), 300):
        bad.write_bytes(data)
        with pytest.raises(InputError):
            vtk_xml.read(bad)
            pytest.fail(f"no error for {label}")


def test_real_vtu_damaged_raises(splashsurf, tmp_path):
    data = (splashsurf / "fluid_250_particles.vtu").read_bytes()
    bad = tmp_path / "bad.vtu"
    for label, damaged in _damaged_copies(data, 250):
        bad.write_bytes(damaged)
        with pytest.raises(InputError):
            read_particles(bad)
            pytest.fail(f"no error for {label}")
    # Overwrite bytes inside the zlib stream of the velocity array.
    start = data.index(b"_", data.index(b"<AppendedData")) + 1
    offset = int(re.search(rb'Name="velocity"[^>]*offset="(\d+)"', data).group(1))
    corrupt = bytearray(data)
    corrupt[start + offset + 60 : start + offset + 90] = b"\x55" * 30
    bad.write_bytes(bytes(corrupt))
    assert "velocity" in str(_expect_error(bad, read_particles))


def test_vtk_xml_not_vtk(tmp_path):
    path = tmp_path / "x.vtu"
    path.write_text("<?xml version='1.0'?><Other/>")
    _expect_error(path, vtk_xml.read)
    path.write_bytes(b"\x00\x01garbage")
    _expect_error(path, vtk_xml.read)


# ------------------------------------------------------------------ BGEO

BGEO_FILES = {
    "dam_break_frame_9_6859_particles.bgeo": {"id", "density", "velocity"},
    "dam_break_frame_23_24389_particles.bgeo": set(),
    "ParticleData_Fluid_50.bgeo": {"id", "velocity"},
}


@pytest.mark.parametrize("name", sorted(BGEO_FILES))
def test_real_bgeo(splashsurf, name):
    frame = read_particles(splashsurf / name)
    n = 4732 if name == "ParticleData_Fluid_50.bgeo" else _count_in_name(name)
    assert len(frame) == n
    attributes = set(frame.arrays) | ({"velocity"} if frame.velocity is not None else set())
    assert attributes == BGEO_FILES[name]  # and no "Pw": every w is 1, so records line up
    assert np.isfinite(frame.positions).all()
    if "id" in frame.arrays:
        np.testing.assert_array_equal(np.sort(frame.arrays["id"]), np.arange(n))
    if "density" in frame.arrays:
        # SPlisHSPlasH water: rest density 1000, lower only at the free surface.
        density = frame.arrays["density"]
        assert 800 < np.median(density) < 1050
        assert density.max() < 1100 and density.min() > 0
    if frame.velocity is not None:
        assert np.abs(frame.velocity).max() < 20  # m/s, a plausible dam-break speed


def test_bgeo_positions_match_the_same_scene_in_vtk(splashsurf):
    """ParticleData_Fluid_50 is a later frame of the double dam break also stored as legacy VTK.

    Same particle count and ids, and its positions lie in the same tank as
    frame 1's (read with VTK's reader, independently of this code), resting on
    the floor with about the initial spacing.
    """
    late = bgeo.read(splashsurf / "ParticleData_Fluid_50.bgeo")
    reader = vtk.vtkUnstructuredGridReader()
    reader.SetFileName(str(splashsurf / "double_dam_break_frame_01_4732_particles.vtk"))
    reader.Update()
    early = reader.GetOutput()
    start = vtk_to_numpy(early.GetPoints().GetData())
    ids = vtk_to_numpy(early.GetPointData().GetArray("id"))
    assert len(late) == len(start) == 4732
    np.testing.assert_array_equal(np.sort(late.arrays["id"]), np.sort(ids))
    # Frame 1 starts 0.05 inside a +-1.5 tank; the water has spread over its floor.
    margin = 0.06
    assert (late.positions[:, [0, 2]] > -1.5 - margin).all()
    assert (late.positions[:, [0, 2]] < 1.5 + margin).all()
    assert late.positions[:, 1].min() > start[:, 1].min() - margin
    assert late.positions[:, 1].max() < start[:, 1].max()
    # 4732 particles of 0.05 spacing over the 3 x 3 floor make a layer ~0.07 deep.
    assert np.ptp(late.positions[:, 0]) > 2.5 and np.ptp(late.positions[:, 2]) > 2.5


def _plain_bgeo(splashsurf):
    return gzip.decompress((splashsurf / "ParticleData_Fluid_50.bgeo").read_bytes())


def test_bgeo_plain_and_gz_suffix(splashsurf, tmp_path):
    plain = tmp_path / "fluid_0050.bgeo"
    plain.write_bytes(_plain_bgeo(splashsurf))
    gz = tmp_path / "fluid_0050.bgeo.gz"
    gz.write_bytes(gzip.compress(plain.read_bytes()))
    a, b = read_particles(plain), read_particles(gz)
    reference = bgeo.read(splashsurf / "ParticleData_Fluid_50.bgeo")
    for frame in (a, b):
        np.testing.assert_array_equal(frame.positions, reference.positions)
        np.testing.assert_array_equal(frame.velocity, reference.velocity)


def test_bgeo_damaged_raises(splashsurf, tmp_path):
    data = _plain_bgeo(splashsurf)
    path = tmp_path / "bad.bgeo"
    packed = (splashsurf / "ParticleData_Fluid_50.bgeo").read_bytes()
    cases = {
        "truncated gzip": packed[: len(packed) // 2],
        "truncated data": gzip.compress(data[:-100]),
        "end marker missing": data[:-2],
        "trailing bytes": data + b"\x00" * 8,
        "point count + 1": data[:9] + struct.pack(">i", 4733) + data[13:],
        "point count - 1": data[:9] + struct.pack(">i", 4731) + data[13:],
        "version 4": data[:5] + struct.pack(">i", 4) + data[9:],
        "primitives": data[:13] + struct.pack(">i", 1) + data[17:],
        "unknown attribute type": data.replace(
            b"id\x00\x01\x00\x00\x00\x01", b"id\x00\x01\x00\x00\x00\x09"
        ),
        "index attribute": data.replace(
            b"id\x00\x01\x00\x00\x00\x01", b"id\x00\x01\x00\x00\x00\x04"
        ),
        "detail attributes": data[:37] + struct.pack(">i", 1) + data[41:],
        "json bgeo": b"\x7fNSJ" + data[4:],
        "ascii json": b'[ "fileversion", "19.0" ]',
        "blosc or other": b"\x02\x01\x21\x08" + data[4:200],
    }
    for label, damaged in cases.items():
        path.write_bytes(damaged)
        with pytest.raises(InputError):
            bgeo.read(path)
            pytest.fail(f"no error for {label}")
    path.write_bytes(b"\x7fNSJ" + data[4:])
    assert "JSON" in str(_expect_error(path, bgeo.read))


def test_bgeo_sc_suffix_is_refused_clearly(tmp_path):
    path = tmp_path / "frame_0001.bgeo.sc"
    path.write_bytes(b"\x02\x01\x13\x08" + bytes(64))
    assert ".sc" in str(_expect_error(path, read_particles))


# ------------------------------------------------------------------ PLY


def _ply_columns(n=500):
    rng = np.random.default_rng(3)
    return {
        "x": rng.random(n).astype(np.float32),
        "y": rng.random(n),  # float64, narrowed to float
        "z": rng.random(n).astype(np.float32),
        "vx": rng.standard_normal(n).astype(np.float32),
        "vy": rng.standard_normal(n).astype(np.float32),
        "vz": rng.standard_normal(n).astype(np.float32),
        "type": rng.integers(0, 3, n).astype(np.uint8),
        "lifetime": rng.random(n).astype(np.float32),
        "radius": np.full(n, 0.01, np.float32),
        "id": np.arange(n, dtype=np.uint32),
        "group": rng.integers(-5, 5, n).astype(np.int32),
    }


def test_ply_round_trip(tmp_path):
    columns = _ply_columns()
    path = tmp_path / "diffuse_0001.ply"
    assert write_ply(path, columns, comments=["sph2vdb diffuse particles", "frame 1"]) == str(path)
    header = path.read_bytes()[:400]
    assert header.startswith(b"ply\nformat binary_little_endian 1.0\ncomment sph2vdb")
    assert b"property uchar type\n" in header and b"property uint id\n" in header
    assert b"property int group\n" in header and b"property float y\n" in header
    frame = ply.read(path)
    assert len(frame) == 500
    np.testing.assert_array_equal(frame.positions[:, 1], columns["y"].astype(np.float32))
    np.testing.assert_array_equal(frame.velocity[:, 2], columns["vz"])
    for name in ("type", "lifetime", "radius", "id", "group"):
        assert frame.arrays[name].dtype == columns[name].dtype
        np.testing.assert_array_equal(frame.arrays[name], columns[name])
    assert frame.meta["comments"] == ["sph2vdb diffuse particles", "frame 1"]
    assert [p.name for p in tmp_path.iterdir()] == ["diffuse_0001.ply"]  # no temp left


def test_ply_write_replaces_and_checks(tmp_path):
    path = tmp_path / "a.ply"
    path.write_bytes(b"old")
    write_ply(path, {"x": [0.0], "y": [1.0], "z": [2.0]})
    np.testing.assert_array_equal(ply.read(path).positions, [[0, 1, 2]])
    bad_inputs = [
        {"x": [0.0], "y": [1.0]},
        {"x": [0.0], "y": [1.0], "z": [2.0, 3.0]},
        {"x": np.zeros((1, 3)), "y": [1.0], "z": [2.0]},
        {"x": [0.0], "y": [1.0], "z": [2.0], "bad name": [1]},
        {"x": [0.0], "y": [1.0], "z": [2.0], "big": np.array([2**40])},
    ]
    for columns in bad_inputs:
        with pytest.raises(ValueError):
            write_ply(path, columns)
    with pytest.raises(ValueError):
        write_ply(path, {"x": [0.0], "y": [1.0], "z": [2.0]}, comments=["two\nlines"])
    np.testing.assert_array_equal(ply.read(path).positions, [[0, 1, 2]])  # left as it was


def _ascii_ply(vertex_lines, count=None, extra=""):
    lines = len(vertex_lines) if count is None else count
    return (
        "ply\r\nformat ascii 1.0\r\ncomment hand made\r\n"
        f"element vertex {lines}\r\n"
        "property float x\r\nproperty float y\r\nproperty double z\r\n"
        "property list uchar int neighbours\r\n"
        "property float velocity_x\r\nproperty float velocity_y\r\nproperty float velocity_z\r\n"
        "property int flag\r\n"
        f"{extra}end_header\r\n" + "\n".join(vertex_lines) + "\n"
    ).encode()


ASCII_ROWS = ["0 0 0 2 1 2 1 0 0 7", "1 0 0 0 0 1 0 -8", "0.5 1 0 3 0 1 2 0 0 1 9"]


def test_ply_ascii_with_list_property(tmp_path):
    path = tmp_path / "a.ply"
    path.write_bytes(
        _ascii_ply(ASCII_ROWS, extra="element face 1\r\nproperty list uchar int v\r\n")
        + b"3 0 1 2\n"
    )
    frame = ply.read(path)
    np.testing.assert_array_equal(frame.positions, [[0, 0, 0], [1, 0, 0], [0.5, 1, 0]])
    np.testing.assert_array_equal(frame.velocity, [[1, 0, 0], [0, 1, 0], [0, 0, 1]])
    np.testing.assert_array_equal(frame.arrays["flag"], [7, -8, 9])
    assert "neighbours" not in frame.arrays


def _binary_ply(order, rows, count=None):
    """Big/little endian file: x y z (float), a list of ushort, a double; then 2 faces."""
    fmt = "binary_big_endian" if order == ">" else "binary_little_endian"
    header = (
        f"ply\nformat {fmt} 1.0\nelement vertex {len(rows) if count is None else count}\n"
        "property float x\nproperty float y\nproperty float z\n"
        "property list uchar ushort ring\nproperty double rho\n"
        "element face 2\nproperty list uchar uint vertex_indices\nend_header\n"
    ).encode()
    body = b""
    for x, y, z, ring, rho in rows:
        body += struct.pack(f"{order}3fB{len(ring)}Hd", x, y, z, len(ring), *ring, rho)
    body += struct.pack(f"{order}B3I", 3, 0, 1, 2) + struct.pack(f"{order}B4I", 4, 0, 1, 2, 3)
    return header + body


BINARY_ROWS = [
    (0, 1, 2, [], 1000.0),
    (3, 4, 5, [1, 2, 3], 999.5),
    (6, 7, 8, [9], 1001.25),
    (9, 9, 9, [], 1.0),
]


@pytest.mark.parametrize("order", ["<", ">"])
def test_ply_binary_with_varying_lists(tmp_path, order):
    path = tmp_path / "b.ply"
    path.write_bytes(_binary_ply(order, BINARY_ROWS))
    frame = ply.read(path)
    np.testing.assert_array_equal(frame.positions, [r[:3] for r in BINARY_ROWS])
    np.testing.assert_array_equal(frame.arrays["rho"], [r[4] for r in BINARY_ROWS])
    assert frame.arrays["rho"].dtype == np.float64 and frame.velocity is None


def test_ply_damaged_raises(tmp_path):
    path = tmp_path / "bad.ply"
    good_binary = _binary_ply(">", BINARY_ROWS)
    written = tmp_path / "w.ply"
    write_ply(written, _ply_columns(50))
    good_written = written.read_bytes()
    cases = {
        "binary cut": good_binary[:-3],
        "binary cut in vertices": good_binary[: good_binary.index(b"end_header") + 40],
        "binary count too high": _binary_ply(">", BINARY_ROWS, count=5),
        "binary count too low": _binary_ply(">", BINARY_ROWS, count=3),
        "written cut": good_written[:-1],
        "written extra": good_written + b"\x00" * 4,
        "ascii too few": _ascii_ply(ASCII_ROWS[:2], count=3),
        "ascii too many": _ascii_ply(ASCII_ROWS, count=2),
        "ascii not a number": _ascii_ply(["0 0 zero 0 0 0 0 1"]),
        "no header end": good_written[:60],
        "not ply": b"PLY?\n" + good_written[4:],
        "bad type": good_written.replace(b"property uchar type", b"property byte8 type"),
        "no x": good_written.replace(b"property float x\n", b"property float q\n"),
    }
    for label, damaged in cases.items():
        path.write_bytes(damaged)
        with pytest.raises(InputError):
            ply.read(path)
            pytest.fail(f"no error for {label}")


BLENDER_SCRIPT = textwrap.dedent(
    """
    import json, sys
    import bpy
    ours, out = sys.argv[1], sys.argv[2]
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.wm.ply_import(filepath=ours)
    mesh = bpy.context.selected_objects[0].data
    result = {
        "vertices": len(mesh.vertices),
        "first": list(mesh.vertices[0].co),
        "attributes": {a.name: a.data_type for a in mesh.attributes if not a.name.startswith(".")},
        "lifetime": [d.value for d in mesh.attributes["lifetime"].data][:5],
    }
    bpy.ops.object.select_all(action="DESELECT")
    bpy.ops.mesh.primitive_cone_add(vertices=7)  # a 7-gon cap and triangles: mixed list lengths
    cone = bpy.context.active_object
    result["cone"] = [len(cone.data.vertices), len(cone.data.polygons)]
    for ascii in (False, True):
        bpy.ops.wm.ply_export(filepath=f"{out}_{int(ascii)}.ply", export_selected_objects=True,
                              ascii_format=ascii, export_uv=False, export_normals=True)
    print("RESULT" + json.dumps(result))
    """
)


@pytest.fixture(scope="module")
def blender_round(tmp_path_factory):
    """Blender imports our PLY and exports a cone as binary and ascii PLY (in a child process)."""
    folder = tmp_path_factory.mktemp("blender")
    columns = _ply_columns(321)
    ours = folder / "diffuse_0007.ply"
    write_ply(ours, columns)
    done = subprocess.run(
        [sys.executable, "-c", BLENDER_SCRIPT, str(ours), str(folder / "cone")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    line = next(x for x in done.stdout.splitlines() if x.startswith("RESULT"))
    return columns, json.loads(line[len("RESULT") :]), folder


def test_blender_imports_written_ply(blender_round):
    columns, result, _ = blender_round
    assert result["vertices"] == 321
    first = [columns[a][0] for a in "xyz"]
    np.testing.assert_allclose(result["first"], first, rtol=1e-6)
    assert result["attributes"]["lifetime"] == "FLOAT"
    np.testing.assert_allclose(result["lifetime"], columns["lifetime"][:5], rtol=1e-6)


@pytest.mark.parametrize("ascii", [0, 1])
def test_read_ply_written_by_blender(blender_round, ascii):
    _, result, folder = blender_round
    frame = ply.read(folder / f"cone_{ascii}.ply")
    assert frame.meta["comments"][0].startswith("Created in Blender")
    # Normals split the shared vertices per face, so there are at least as many as the mesh's.
    assert len(frame) >= result["cone"][0]
    assert {"nx", "ny", "nz"} <= set(frame.arrays)
    np.testing.assert_allclose(
        np.linalg.norm(np.stack([frame.arrays[k] for k in ("nx", "ny", "nz")], 1), axis=1),
        1,
        atol=1e-5,
    )
    # primitive_cone_add: radius 1, depth 2, centred on the origin.
    assert np.abs(frame.positions).max() == pytest.approx(1.0, abs=1e-5)


# ------------------------------------------------------------------ NPZ


def test_npz_round_trip(tmp_path):
    rng = np.random.default_rng(5)
    frame = ParticleFrame(
        positions=rng.random((40, 3)),
        velocity=rng.random((40, 3)),
        arrays={"Rhop": rng.random(40).astype(np.float32), "Idp": np.arange(40, dtype=np.uint32)},
        time=1.25,
        meta={"dp": 0.02, "case": "dambreak", "gravity": [0, 0, -9.81]},
    )
    path = write_npz(tmp_path / "f", frame)
    assert path.endswith("f.npz") and os.listdir(tmp_path) == ["f.npz"]
    back = read_particles(path)
    np.testing.assert_array_equal(back.positions, frame.positions)
    np.testing.assert_array_equal(back.velocity, frame.velocity)
    assert back.time == 1.25 and back.meta == {"dp": 0.02, "case": "dambreak"}
    for name, values in frame.arrays.items():
        assert back.arrays[name].dtype == values.dtype
        np.testing.assert_array_equal(back.arrays[name], values)
    with pytest.raises(ValueError):
        write_npz(tmp_path / "g.npz", ParticleFrame(np.zeros((1, 3)), arrays={"v": np.zeros(1)}))


@pytest.mark.parametrize(
    "pos_key, vel_key", [("pos", "vel"), ("x", "v"), ("positions", "velocity")]
)
def test_npz_aliases(tmp_path, pos_key, vel_key):
    path = tmp_path / "a.npz"
    np.savez(
        path,
        **{pos_key: np.ones((3, 3)), vel_key: np.zeros((3, 3)), "time": 2.0, "mass": np.ones(3)},
    )
    frame = npz.read(path)
    assert len(frame) == 3 and frame.velocity.shape == (3, 3) and frame.time == 2.0
    assert list(frame.arrays) == ["mass"]


def test_npz_separate_xyz(tmp_path):
    path = tmp_path / "a.npz"
    np.savez(path, x=np.arange(4.0), y=np.zeros(4), z=np.ones(4))
    np.testing.assert_array_equal(npz.read(path).positions[:, 0], np.arange(4))


def test_npz_bad_input(tmp_path):
    good = tmp_path / "good.npz"
    np.savez_compressed(good, positions=np.random.rand(500, 3))
    data = good.read_bytes()
    path = tmp_path / "bad.npz"
    cases = {
        "truncated": data[: len(data) // 2],
        "corrupt": data[:100] + b"\xff" * 40 + data[140:],
    }
    for label, damaged in cases.items():
        path.write_bytes(damaged)
        with pytest.raises(InputError):
            npz.read(path)
            pytest.fail(f"no error for {label}")
    for entries in (
        {"positions": np.zeros((5, 3)), "Rhop": np.zeros(4)},
        {"positions": np.zeros((5, 3)), "velocity": np.zeros((4, 3))},
        {"positions": np.zeros((5, 2))},
        {"points": np.zeros((5, 3))},
        {"positions": np.zeros((5, 3)), "time": np.zeros(2)},
    ):
        np.savez(path, **entries)
        _expect_error(path, npz.read)
    np.savez(path, positions=np.zeros((1, 3)), o=np.array([{}], dtype=object))
    _expect_error(path, npz.read)
