"""DualSPHysics readers (bi4, legacy VTK, PartVTK csv/asc, case XML) on the real shared data.

Every case in ``shared/data/dualsphysics`` was written by DualSPHysics itself (see its
README); the synthetic files built here only serve the corners the real files do
not reach (other numeric types, ASCII, VTK 5.1 binary, double positions,
inconsistent arrays) and the many ways a file can be cut short or damaged.
"""

from __future__ import annotations

import re
import struct

import numpy as np
import pytest

from sph2vdb.errors import InputError
from sph2vdb.io import read_particles
from sph2vdb.io.bi4 import read_float_info, read_head, read_jbd
from sph2vdb.io.dualsphysics_case import find_case_xml, read_case
from sph2vdb.io.vtk_legacy import parse

N_FLUID, N_FIXED, N_FLOAT, N_PISTON = 9600, 7846, 252, 3186


@pytest.fixture(scope="module")
def ds(shared_data):
    return shared_data / "dualsphysics"


def by_idp(frame):
    return frame.select(np.argsort(frame.arrays["Idp"], kind="stable"))


def assert_same_particles(a, b, arrays=("Rhop",)):
    a, b = by_idp(a), by_idp(b)
    np.testing.assert_array_equal(a.arrays["Idp"], b.arrays["Idp"])
    np.testing.assert_allclose(a.positions, b.positions, rtol=0, atol=1e-6)
    if a.velocity is not None or b.velocity is not None:
        np.testing.assert_allclose(a.velocity, b.velocity, rtol=0, atol=1e-6)
    for name in arrays:
        np.testing.assert_allclose(a.arrays[name], b.arrays[name], rtol=1e-6)


# --------------------------------------------------------------------------- real files


@pytest.mark.parametrize(
    "case, pattern, count",
    [
        ("dambreak_v54", "PartFluid_*.vtk", 21),
        ("dambreak_box_v54", "PartFluid_*.vtk", 31),
        ("dambreak_box_v54", "PartFloating_*.vtk", 31),
    ],
)
def test_every_partvtk_file_reads_with_its_count(ds, case, pattern, count):
    files = sorted((ds / case / "particles").glob(pattern))
    assert len(files) == count
    expected = N_FLOAT if "Floating" in pattern else N_FLUID
    for path in files:
        frame = read_particles(path)
        assert len(frame) == expected, path
        assert frame.velocity.shape == (expected, 3)
        assert frame.time is None  # PartVTK files carry no time
        assert "Vel" not in frame.arrays
        assert np.isfinite(frame.positions).all()
    if "Fluid" in pattern:
        assert sorted(frame.arrays) == ["Idp", "Mass", "Press", "Rhop", "Type"]
        assert (frame.arrays["Type"] == 3).all()
    else:
        assert (frame.arrays["Mk"] == 60).all()
        assert (frame.arrays["Type"] == 2).all()


def test_partbound_files_and_type_selection(ds):
    plain = read_particles(ds / "dambreak_v54/particles/PartBound_0000.vtk")
    assert len(plain) == N_FIXED and plain.velocity is None
    assert set(np.unique(plain.arrays["Mk"])) == {10, 11, 20}
    # The box case's PartBound holds fixed and floating particles (Type 0 and 2).
    path = ds / "dambreak_box_v54/particles/PartBound_0000.vtk"
    assert len(read_particles(path)) == N_FIXED + N_FLOAT  # no fluid in it: read whole
    assert len(read_particles(path, particles="fixed")) == N_FIXED
    floating = read_particles(path, particles="floating")
    assert len(floating) == N_FLOAT and (floating.arrays["Mk"] == 60).all()
    with pytest.raises(InputError, match="no moving particles"):
        read_particles(path, particles="moving")
    with pytest.raises(InputError, match="PartFluid_0003.vtk: no floating"):
        read_particles(ds / "dambreak_v54/particles/PartFluid_0003.vtk", particles="floating")


def test_piston2d_third_party_vtk(ds):
    files = sorted((ds / "piston2d_v50/vtk").glob("parts_*.vtk"))
    assert len(files) == 10
    for path in files:
        frame = read_particles(path, particles="all")
        assert len(frame) == N_PISTON
        assert np.all(frame.positions[:, 1] == 1.0)  # 2-D case at y = 1
    # That converter marks the moving piston (Mk 21) as Type 3 like the fluid.
    assert len(read_particles(files[0])) == 2592 + 245
    assert len(read_particles(files[0], particles="fixed")) == 349


@pytest.mark.parametrize(
    "case, frames, kinds",
    [
        ("dambreak_v54", 21, {"fluid": N_FLUID, "fixed": N_FIXED, "boundary": N_FIXED}),
        (
            "dambreak_box_v54",
            31,
            {"fluid": N_FLUID, "fixed": N_FIXED, "floating": N_FLOAT, "boundary": 8098},
        ),
        ("piston2d_v50", 11, {"fluid": 2592, "fixed": 349, "moving": 245, "all": N_PISTON}),
    ],
)
def test_every_bi4_reads_with_its_counts(ds, case, frames, kinds):
    files = sorted((ds / case / "data").glob("Part_????.bi4"))
    assert len(files) == frames
    total = sum(v for k, v in kinds.items() if k not in ("boundary", "all"))
    for path in files:
        everything = read_particles(path, particles="all")
        assert len(everything) == total
        assert np.isfinite(everything.positions).all()
        types = everything.arrays["Type"]
        for kind, count in kinds.items():
            frame = read_particles(path, particles=kind)
            assert len(frame) == count, (path, kind)
        assert (types[everything.arrays["Idp"] >= total - kinds["fluid"]] == 3).all()


def test_bi4_kinds_and_mk_follow_idp(ds):
    frame = read_particles(ds / "dambreak_box_v54/data/Part_0020.bi4", particles="all")
    idp, mk, kind = frame.arrays["Idp"], frame.arrays["Mk"], frame.arrays["Type"]
    # GenCase order: fixed ids 0-7845 (Mk 10, 11, 20), floating 7846-8097 (Mk 60), fluid after.
    assert (kind[idp < 7846] == 0).all() and (kind[(idp >= 7846) & (idp < 8098)] == 2).all()
    assert (kind[idp >= 8098] == 3).all()
    assert (mk[idp < 7218] == 10).all() and (mk[(idp >= 7662) & (idp < 7846)] == 20).all()
    assert (mk[(idp >= 7846) & (idp < 8098)] == 60).all() and (mk[idp >= 8098] == 1).all()
    assert frame.meta["mk_blocks"][3] == {
        "type": "floating", "mk": 60, "mkbound": 50, "begin": 7846, "count": 252,
        "mass_body": 1.008, "mass_part": 0.008, "center": (1.26, 0.47, 0.1),
        "inertia": frame.meta["mk_blocks"][3]["inertia"],
    }  # fmt: skip
    head = read_head(ds / "dambreak_box_v54/data")
    assert [(b.kind, b.mk, b.begin, b.count) for b in head["mk_blocks"]] == [
        (0, 10, 0, 7218), (0, 11, 7218, 444), (0, 20, 7662, 184), (2, 60, 7846, 252),
        (3, 1, 8098, 9600),
    ]  # fmt: skip
    piston = read_particles(ds / "piston2d_v50/data/Part_0005.bi4", particles="moving")
    assert (piston.arrays["Mk"] == 21).all() and (piston.arrays["Type"] == 1).all()


@pytest.mark.parametrize("number", [0, 10, 20])
def test_bi4_and_vtk_of_one_frame_hold_the_same_fluid(ds, number):
    bi4 = read_particles(ds / f"dambreak_v54/data/Part_{number:04d}.bi4")
    vtk = read_particles(ds / f"dambreak_v54/particles/PartFluid_{number:04d}.vtk")
    assert_same_particles(bi4, vtk)
    np.testing.assert_array_equal(by_idp(bi4).arrays["Type"], by_idp(vtk).arrays["Type"])


@pytest.mark.parametrize("number", [0, 17, 30])
def test_bi4_and_vtk_agree_in_the_floating_box_case(ds, number):
    case = ds / "dambreak_box_v54"
    fluid = read_particles(case / f"data/Part_{number:04d}.bi4")
    assert_same_particles(fluid, read_particles(case / f"particles/PartFluid_{number:04d}.vtk"))
    box = read_particles(case / f"data/Part_{number:04d}.bi4", particles="floating")
    vtk_box = read_particles(case / f"particles/PartFloating_{number:04d}.vtk")
    assert_same_particles(box, vtk_box, arrays=("Mk", "Type"))


def test_bi4_boundary_matches_partbound(ds):
    bi4 = read_particles(ds / "dambreak_box_v54/data/Part_0000.bi4", particles="boundary")
    vtk = read_particles(ds / "dambreak_box_v54/particles/PartBound_0000.vtk", particles="all")
    a, b = by_idp(bi4), by_idp(vtk)
    np.testing.assert_array_equal(a.arrays["Idp"], b.arrays["Idp"])
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.arrays["Mk"], b.arrays["Mk"])
    np.testing.assert_array_equal(a.arrays["Type"], b.arrays["Type"])


def test_csv_and_asc_of_frame_10_equal_the_vtk(ds):
    folder = ds / "dambreak_v54"
    vtk = read_particles(folder / "particles/PartFluid_0010.vtk")
    csv = read_particles(folder / "csv/PartFluid_0010.csv")
    asc = read_particles(folder / "csv/PartFluid_0010.asc")
    assert len(csv) == len(asc) == N_FLUID
    assert csv.time == pytest.approx(0.50019)
    assert csv.time == pytest.approx(read_particles(folder / "data/Part_0010.bi4").time, abs=1e-5)
    for frame in (csv, asc):
        assert sorted(frame.arrays) == ["Idp", "Press", "Rhop", "Type"]
        assert frame.arrays["Idp"].dtype == np.uint32
        a, b = by_idp(frame), by_idp(vtk)
        np.testing.assert_array_equal(a.arrays["Idp"], b.arrays["Idp"])
        np.testing.assert_allclose(a.positions, b.positions, rtol=1e-7, atol=1e-8)
        np.testing.assert_allclose(a.velocity, b.velocity, rtol=1e-7, atol=1e-8)
        np.testing.assert_allclose(a.arrays["Rhop"], b.arrays["Rhop"], rtol=1e-7)
        np.testing.assert_allclose(a.arrays["Press"], b.arrays["Press"], rtol=1e-6, atol=1e-3)


def test_splashsurf_vtk_files(shared_data):
    folder = shared_data / "splashsurf"
    counts = {"cube_2366_particles.vtk": 2366, "hilbert2_7954_particles.vtk": 7954,
              "free_particles_1000_particles.vtk": 1000, "cube_8_particles.vtk": 8}  # fmt: skip
    for name, count in counts.items():
        assert len(read_particles(folder / name)) == count
    sph = read_particles(folder / "double_dam_break_frame_26_4732_particles.vtk")
    assert len(sph) == 4732 and sph.velocity.shape == (4732, 3)
    assert sorted(sph.arrays) == ["id"]
    cube = parse(folder / "cube_8_particles.vtk")  # VTK 5.1 ASCII, double points
    assert cube["version"] == 5.1 and cube["points"].dtype == np.float64
    np.testing.assert_array_equal(cube["points"][1], [0.5, 0.4995095, 1.0])


def test_vtk_agrees_with_the_vtk_library_on_complete_files(ds, shared_data):
    vtk = pytest.importorskip("vtk")
    from vtk.util.numpy_support import vtk_to_numpy

    paths = [
        ds / "dambreak_box_v54/particles/PartFluid_0012.vtk",
        ds / "dambreak_box_v54/particles/PartBound_0000.vtk",
        ds / "piston2d_v50/vtk/parts_0004.vtk",
        shared_data / "splashsurf/double_dam_break_frame_01_4732_particles.vtk",
        shared_data / "splashsurf/cube_8_particles.vtk",
    ]
    for path in paths:
        reader = vtk.vtkGenericDataObjectReader()
        reader.SetFileName(str(path))
        reader.Update()
        data = reader.GetOutput()
        ours = parse(path)
        np.testing.assert_array_equal(vtk_to_numpy(data.GetPoints().GetData()), ours["points"])
        point_data = data.GetPointData()
        names = [point_data.GetArrayName(i) for i in range(point_data.GetNumberOfArrays())]
        assert sorted(names) == sorted(ours["point_data"]), path
        for name in names:
            theirs = vtk_to_numpy(point_data.GetArray(name))
            np.testing.assert_array_equal(theirs, ours["point_data"][name])


def _legacy_vtk_files(shared_data):
    ds = shared_data / "dualsphysics"
    found = sorted(ds.glob("*/particles/*.vtk")) + sorted(ds.glob("piston2d_v50/vtk/*.vtk"))
    return found + sorted((shared_data / "splashsurf").glob("*.vtk"))


def test_every_real_vtk_file_agrees_with_the_vtk_library(shared_data):
    """The direct-to-array reads and skipped cell blocks give vtk's values on every real file."""
    vtk = pytest.importorskip("vtk")
    from vtk.util.numpy_support import vtk_to_numpy

    paths = _legacy_vtk_files(shared_data)
    assert len(paths) > 90
    for path in paths:
        reader = vtk.vtkGenericDataObjectReader()
        reader.SetFileName(str(path))
        reader.Update()
        data = reader.GetOutput()
        ours = parse(path)
        theirs = vtk_to_numpy(data.GetPoints().GetData())
        assert ours["points"].dtype == theirs.dtype and ours["points"].dtype.isnative, path
        np.testing.assert_array_equal(theirs, ours["points"])
        point_data = data.GetPointData()
        for i in range(point_data.GetNumberOfArrays()):
            name = point_data.GetArrayName(i)
            theirs = vtk_to_numpy(point_data.GetArray(name))
            assert ours["point_data"][name].dtype == theirs.dtype, (path, name)
            np.testing.assert_array_equal(theirs, ours["point_data"][name])
        assert len(ours["point_data"]) == point_data.GetNumberOfArrays(), path


def _partvtk_bytes(pos, vel, kinds, ids, rhop, mk) -> bytes:
    """A binary PartVTK-style file (POINTS, VERTICES, Idp, then a FIELD block) in big-endian."""
    n = len(pos)
    cells = np.empty((n, 2), ">i4")
    cells[:, 0], cells[:, 1] = 1, np.arange(n)
    out = [b"# vtk DataFile Version 3.0\nvtk output\nBINARY\nDATASET POLYDATA\n"]
    out += [f"POINTS {n} float\n".encode(), pos.astype(">f4").tobytes()]
    out += [f"\nVERTICES {n} {2 * n}\n".encode(), cells.tobytes()]
    out += [f"\nPOINT_DATA {n}\nSCALARS Idp unsigned_int\nLOOKUP_TABLE default\n".encode()]
    out += [ids.astype(">u4").tobytes(), b"\nFIELD FieldData 4\n"]
    for name, values, type_name, dtype in [
        ("Vel", vel, "float", ">f4"),
        ("Rhop", rhop, "float", ">f4"),
        ("Type", kinds, "unsigned_char", "u1"),
        ("Mk", mk, "unsigned_short", ">u2"),
    ]:
        comps = 3 if values.ndim == 2 else 1
        out += [f"{name} {comps} {n} {type_name}\n".encode(), values.astype(dtype).tobytes(), b"\n"]
    return b"".join(out)


@pytest.mark.parametrize("layout", ["scattered", "blocks", "fluid only", "no fluid"])
def test_partvtk_type_mix_selects_exactly_the_reference(tmp_path, layout):
    rng = np.random.default_rng(7)
    n = 5000
    kinds = {
        "scattered": rng.choice(np.array([0, 1, 2, 3], np.uint8), n, p=[0.2, 0.05, 0.05, 0.7]),
        "blocks": np.repeat(np.array([0, 2, 3], np.uint8), [1200, 300, n - 1500]),
        "fluid only": np.full(n, 3, np.uint8),
        "no fluid": np.repeat(np.array([0, 2], np.uint8), [n - 100, 100]),
    }[layout]
    pos = rng.normal(size=(n, 3)).astype(np.float32)
    vel = rng.normal(size=(n, 3)).astype(np.float32)
    ids = rng.permutation(n).astype(np.uint32)
    rhop = rng.uniform(990, 1010, n).astype(np.float32)
    mk = rng.integers(0, 70, n).astype(np.uint16)
    path = tmp_path / "PartMixed_0001.vtk"
    path.write_bytes(_partvtk_bytes(pos, vel, kinds, ids, rhop, mk))
    reference = {"Idp": ids, "Rhop": rhop, "Type": kinds, "Mk": mk}
    for particles, codes in [("fluid", (3,)), ("all", (0, 1, 2, 3)), ("boundary", (0, 1, 2)),
                             ("floating", (2,))]:  # fmt: skip
        keep = np.isin(kinds, codes)
        if particles == "fluid" and not keep.any():
            keep[:] = True  # a file without fluid is read whole
        if not keep.any():
            with pytest.raises(InputError, match=f"no {particles} particles"):
                read_particles(path, particles=particles)
            continue
        frame = read_particles(path, particles=particles)
        np.testing.assert_array_equal(frame.positions, pos[keep])
        np.testing.assert_array_equal(frame.velocity, vel[keep])
        assert sorted(frame.arrays) == sorted(reference)
        for name, values in reference.items():
            got = frame.arrays[name]
            assert got.dtype == values.dtype and got.dtype.isnative, name
            np.testing.assert_array_equal(got, values[keep])
        assert frame.positions.flags.writeable and frame.positions.flags.c_contiguous


def test_truncated_inside_arrays_and_skipped_blocks(ds, tmp_path):
    """Cuts inside a skipped cell block or a FIELD array report the section and the shortfall."""
    data = (ds / "dambreak_v54/particles/PartFluid_0000.vtk").read_bytes()
    broken = tmp_path / "cut.vtk"
    for section, header, needed in [
        ("VERTICES", b"VERTICES 9600 19200\n", 76800),
        ("array Idp", b"LOOKUP_TABLE default\n", 38400),
        ("array Vel", b"Vel 3 9600 float\n", 115200),
        ("array Type", b"Type 1 9600 unsigned_char\n", 9600),
    ]:
        start = data.index(header) + len(header)
        left = min(999, needed - 1)
        broken.write_bytes(data[: start + left])
        message = f"truncated: {section} needs {needed} bytes, {left} left"
        with pytest.raises(InputError, match=message):
            read_particles(broken)
    bi4 = (ds / "dambreak_v54/data/Part_0007.bi4").read_bytes()
    cut = tmp_path / "data" / "Part_0007.bi4"
    cut.parent.mkdir()
    start = bi4.index(b"\x03\x00\x00\x00Pos") + 4 + 3 + 4 + 4 + 4 + 4  # name, hide, type, sizes
    cut.write_bytes(bi4[: start + 5000])
    message = r"truncated: array 'Pos' \(\d+ values\) needs \d+ bytes, 5000 left"
    with pytest.raises(InputError, match=message):
        read_particles(cut)


def test_section_headers_found_only_where_the_counts_put_them(ds, tmp_path):
    """A wrong count moves the next header off its place; that is an error, not a rescan."""
    data = (ds / "dambreak_v54/particles/PartFluid_0000.vtk").read_bytes()
    broken = tmp_path / "bad.vtk"
    for old, new in [
        (b"VERTICES 9600 19200", b"VERTICES 9600 19000"),  # block shorter than written
        (b"VERTICES 9600 19200", b"VERTICES 9600 19400"),  # longer
        (b"POINTS 9600 float", b"POINTS 9599 float"),
    ]:
        broken.write_bytes(data.replace(old, new))
        with pytest.raises(InputError, match="corrupt: unknown section") as caught:
            read_particles(broken)
        assert "\n" not in str(caught.value)
    # Header text inside a binary block is data, not a header.
    n = 4
    pos = np.frombuffer(b"\nPOINT_DATA 4\nSCALARS x float\n".ljust(48, b" "), ">f4").reshape(n, 3)
    path = tmp_path / "tricky.vtk"
    path.write_bytes(
        b"# vtk DataFile Version 3.0\nx\nBINARY\nDATASET POLYDATA\nPOINTS 4 float\n"
        + pos.tobytes()
        + b"\nPOINT_DATA 4\nSCALARS Rhop float\nLOOKUP_TABLE default\n"
        + np.arange(4, dtype=">f4").tobytes()
        + b"\n"
    )
    frame = read_particles(path)
    np.testing.assert_array_equal(frame.positions, pos.astype(np.float32))
    assert frame.arrays["Rhop"].tolist() == [0, 1, 2, 3]


# --------------------------------------------------------------------------- case facts


def test_case_xml_facts(ds):
    dam = read_case(ds / "dambreak_v54/CaseDambreak.xml")
    assert dam["dp"] == 0.02 and dam["gravity"] == (0.0, 0.0, -9.81)
    assert dam["h"] == pytest.approx(0.034641016151) and dam["coefh"] == 1.0
    assert dam["rho0"] == 1000.0 and dam["mass"] == pytest.approx(0.008)
    assert dam["time_out"] == 0.05 and dam["time_max"] == 1.0
    assert [b["mk"] for b in dam["mk_blocks"]] == [10, 11, 20, 1] and dam["floatings"] == []
    box = read_case(ds / "dambreak_box_v54/DamBreakBox.xml")
    assert box["time_out"] == 0.04 and box["time_max"] == 1.2
    (body,) = box["floatings"]
    assert (body["mkbound"], body["mk"], body["begin"], body["count"]) == (50, 60, 7846, 252)
    assert body["center"] == (1.26, 0.47, 0.1) and body["mass_body"] == 1.008
    piston = read_case(ds / "piston2d_v50/Piston2D.xml")
    assert piston["dp"] == 0.05 and piston["data2d"] is True
    assert piston["coefh"] == pytest.approx(0.866025)  # DualSPHysics 5.0 calls it "coefficient"
    assert piston["h"] == pytest.approx(0.866025 * np.sqrt(2 * 0.05**2), rel=1e-6)
    assert [b["type"] for b in piston["mk_blocks"]] == ["fixed", "moving", "fluid"]
    definition = read_case(ds / "dambreak_box_v54/DamBreakBox_Def.xml")
    assert definition["dp"] == 0.02 and "h" not in definition and "mk_blocks" not in definition


def test_find_case_xml(ds, tmp_path):
    assert (
        find_case_xml(ds / "dambreak_v54/data", "CaseDambreak")
        == ds / "dambreak_v54/CaseDambreak.xml"
    )
    assert (
        find_case_xml(ds / "dambreak_box_v54/data/Part_0003.bi4")
        == ds / "dambreak_box_v54/DamBreakBox.xml"
    )
    assert find_case_xml(ds / "piston2d_v50/data", "Piston2D") == ds / "piston2d_v50/Piston2D.xml"
    assert find_case_xml(tmp_path) is None


def test_bi4_meta_and_times(ds):
    for case, time_out, frames in (("dambreak_v54", 0.05, 21), ("dambreak_box_v54", 0.04, 31),
                                   ("piston2d_v50", 0.1, 11)):  # fmt: skip
        times = []
        for number in range(frames):
            frame = read_particles(ds / case / f"data/Part_{number:04d}.bi4")
            times.append(frame.time)
        # The solver writes at the first step past each output time (steps ~2e-4 s here).
        late = np.array(times) - time_out * np.arange(frames)
        assert late[0] == 0.0 and np.all(late >= -1e-12) and np.all(late < 0.01 * time_out), case
        assert frame.meta["time_out"] == time_out
    meta = read_particles(ds / "dambreak_v54/data/Part_0004.bi4").meta
    assert meta["dp"] == 0.02 and meta["gravity"] == (0.0, 0.0, -9.81)
    assert meta["h"] == pytest.approx(0.034641016151) and meta["rho0"] == 1000.0
    assert meta["mass"] == pytest.approx(0.008) and meta["case_name"] == "CaseDambreak"
    assert meta["case_xml"].endswith("CaseDambreak.xml")
    assert (meta["nfixed"], meta["nfluid"]) == (N_FIXED, N_FLUID)


def test_bi4_without_case_xml_keeps_the_file_facts(ds, tmp_path):
    folder = tmp_path / "data"
    folder.mkdir()
    (folder / "Part_0002.bi4").write_bytes((ds / "dambreak_v54/data/Part_0002.bi4").read_bytes())
    frame = read_particles(folder / "Part_0002.bi4")
    assert len(frame) == N_FLUID and "case_xml" not in frame.meta and "Mk" not in frame.arrays
    assert frame.meta["dp"] == 0.02 and frame.meta["rho0"] == 1000.0
    # An explicit XML of the right case supplies the rest.
    frame = read_particles(folder / "Part_0002.bi4", case_xml=ds / "dambreak_v54/CaseDambreak.xml")
    assert frame.meta["time_out"] == 0.05 and set(np.unique(frame.arrays["Mk"])) == {1}


def test_bi4_refuses_the_xml_of_another_case(ds):
    with pytest.raises(InputError, match="case XML .*DamBreakBox.xml has np 17698"):
        read_particles(ds / "dambreak_v54/data/Part_0001.bi4",
                       case_xml=ds / "dambreak_box_v54/DamBreakBox.xml")  # fmt: skip


def test_float_info_matches_the_floating_particles(ds):
    folder = ds / "dambreak_box_v54/data"
    info = read_float_info(folder / "PartFloatInfo.ibi4")
    assert list(info["mk"]) == [60] and list(info["mkbound"]) == [50]
    assert (int(info["begin"][0]), int(info["count"][0])) == (7846, 252)
    assert info["center"].shape == info["velocity"].shape == info["omega"].shape == (31, 1, 3)
    np.testing.assert_allclose(info["center"][0, 0], (1.26, 0.47, 0.1))
    for number in (0, 12, 24, 30):
        box = read_particles(folder / f"Part_{number:04d}.bi4", particles="floating")
        assert info["time"][number] == box.time and info["part"][number] == number
        # Equal particle masses: the centre is the particles' mean, and a rigid body's
        # mean particle velocity is the centre's velocity.
        np.testing.assert_allclose(box.positions.mean(0), info["center"][number, 0], atol=2e-5)
        np.testing.assert_allclose(box.velocity.mean(0), info["velocity"][number, 0], atol=2e-3)
    assert np.abs(info["omega"][20:]).max() > 0.1  # the box turns once the wave takes it


# --------------------------------------------------------------------------- bad input


def _cuts(size):
    return sorted({30, 70, 200, 1000, size // 4, size // 2, (3 * size) // 4, size - 2})


@pytest.mark.parametrize(
    "relative",
    [
        "dambreak_v54/particles/PartFluid_0007.vtk",
        "dambreak_box_v54/particles/PartFloating_0009.vtk",
        "dambreak_v54/data/Part_0007.bi4",
        "dambreak_box_v54/data/PartFloatInfo.ibi4",
    ],
)
def test_truncated_files_raise_naming_the_file(ds, tmp_path, relative):
    source = ds / relative
    data = source.read_bytes()
    for cut in _cuts(len(data)):
        broken = tmp_path / f"cut{cut}_{source.name}"
        broken.write_bytes(data[:cut])
        with pytest.raises(InputError) as caught:
            if source.suffix == ".ibi4":
                read_float_info(broken)
            else:
                read_particles(broken)
        message = str(caught.value)
        assert message.startswith(f"{broken}: ") and "\n" not in message, message
        assert "truncated" in message or "corrupt" in message, message


def test_truncated_vtk_says_how_much_was_missing(ds, tmp_path):
    data = (ds / "dambreak_v54/particles/PartFluid_0000.vtk").read_bytes()
    broken = tmp_path / "half.vtk"
    broken.write_bytes(data[: 62 + 18 + 57600])  # POINTS header + half the coordinates
    with pytest.raises(InputError, match="truncated: POINTS needs 115200 bytes, 57600 left"):
        read_particles(broken)


def test_truncated_ascii_vtk_and_csv(shared_data, ds, tmp_path):
    text = (shared_data / "splashsurf/cube_8_particles.vtk").read_bytes()
    for cut in (20, 60, 120, 200, 240, 290, len(text) - 6):
        broken = tmp_path / f"cube{cut}.vtk"
        broken.write_bytes(text[:cut])
        with pytest.raises(InputError, match=re.escape(str(broken))):
            read_particles(broken)
    broken = tmp_path / "nocelltypes.vtk"
    broken.write_bytes(text[: text.index(b"CELL_TYPES")])
    with pytest.raises(InputError, match="CELLS lists 8 cells but CELL_TYPES is missing"):
        read_particles(broken)
    broken.write_bytes(text.replace(b"CELL_TYPES 8", b"CELL_TYPES 7"))
    with pytest.raises(InputError, match="CELL_TYPES has 7 values for 8 cells"):
        read_particles(broken)
    rows = (ds / "dambreak_v54/csv/PartFluid_0010.csv").read_bytes()
    broken = tmp_path / "cut.csv"
    broken.write_bytes(rows[: len(rows) // 2])  # mid-row
    with pytest.raises(InputError, match=r"cut\.csv: line \d+: \d columns, expected 10"):
        read_particles(broken)
    lines = rows.split(b"\n")
    broken.write_bytes(b"\n".join(lines[:500]) + b"\n")  # at a row boundary
    with pytest.raises(InputError, match="has 496 particle rows but its header says Np 9600"):
        read_particles(broken)


def test_corrupt_vtk_headers_and_array_lengths(ds, tmp_path):
    data = (ds / "dambreak_v54/particles/PartFluid_0000.vtk").read_bytes()
    cases = {
        b"POINTS 9600 float": (b"POINTS 9600 flaot", "unsupported data type 'flaot'"),
        b"# vtk DataFile": (b"# vtx DataFile", "not a legacy VTK file"),
        b"BINARY": (b"BINORY", "ASCII or BINARY"),
        b"DATASET POLYDATA": (b"DATASET STRUCTURED_POINTS", "STRUCTURED_POINTS is not supported"),
        b"Rhop 1 9600 float": (b"Rhop 1 100 float", "array Rhop has 100 values for 9600 particles"),
        b"POINT_DATA 9600": (b"POINT_DATA 9599", "POINT_DATA has 9599 values for 9600 points"),
        b"FIELD FieldData 5": (b"FIELD FieldData 6", "FIELD FieldData ends after 5 of 6 arrays"),
        b"Press 1 9600 float": (b"Press 3 9600 float", "truncated"),
        b"SCALARS Idp": (b"SCOLARS Idp", "unknown section 'SCOLARS'"),
    }
    for old, (new, message) in cases.items():
        assert data.count(old) == 1
        broken = tmp_path / "bad.vtk"
        broken.write_bytes(data.replace(old, new))
        with pytest.raises(InputError, match=message):
            read_particles(broken)


def test_corrupt_csv_rows_name_the_line(tmp_path):
    path = tmp_path / "p.csv"
    path.write_text("x,y,z,vx,vy,vz\n0,0,0,1,2,3\n1,1,1,1,2\n")
    with pytest.raises(InputError, match=r"p\.csv: line 3: 5 columns, expected 6"):
        read_particles(path)
    path.write_text("x,y,z\n0,0,0\n1,abc,1\n")
    with pytest.raises(InputError, match=r"line 3: 'abc' is not a number"):
        read_particles(path)
    path.write_text("a,b,c\n0,0,0\n")
    with pytest.raises(InputError, match="no position columns"):
        read_particles(path)
    xyz = tmp_path / "p.xyz"
    xyz.write_text("0 0\n")
    with pytest.raises(InputError, match="line 1: 2 columns, need x y z"):
        read_particles(xyz)


def test_plain_csv_and_xyz_layouts(tmp_path):
    path = tmp_path / "paraview.csv"
    path.write_text('"Points:0","Points:1","Points:2","velocity:0","velocity:1","velocity:2","rho"\n'
                    "1,2,3,0.5,0,0,1000\n4,5,6,0,0.5,0,999.5\n".replace('"', ""))  # fmt: skip
    frame = read_particles(path)
    np.testing.assert_array_equal(frame.positions, [[1, 2, 3], [4, 5, 6]])
    np.testing.assert_array_equal(frame.velocity[1], [0, 0.5, 0])
    assert list(frame.arrays) == ["rho"]
    path.write_text("X Y Z Vel.x Vel.y Vel.z Ace.x Ace.y Ace.z Mk\n0 0 0 1 1 1 2 2 2 5\n")
    frame = read_particles(path)
    assert frame.velocity.tolist() == [[1, 1, 1]] and frame.arrays["Ace"].shape == (1, 3)
    assert frame.arrays["Mk"].dtype == np.uint16
    xyz = tmp_path / "cloud.xyz"
    xyz.write_text("# a comment\n0 0 0 7\n1 0 0 8\n\n0 1 0 9\n")
    frame = read_particles(xyz)
    assert (
        len(frame) == 3 and frame.velocity is None and frame.arrays["column3"].tolist() == [7, 8, 9]
    )
    txt = tmp_path / "cloud.txt"
    txt.write_text("x\ty\tz\n0\t0\t1\n")
    assert read_particles(txt).positions.tolist() == [[0, 0, 1]]


def test_asc_without_its_csv_reads_as_columns(ds, tmp_path):
    lonely = tmp_path / "PartFluid_0010.asc"
    lonely.write_bytes((ds / "dambreak_v54/csv/PartFluid_0010.asc").read_bytes())
    frame = read_particles(lonely)
    assert len(frame) == N_FLUID and frame.velocity is None and frame.time is None
    assert sorted(frame.arrays) == [f"column{i}" for i in range(3, 10)]


# --------------------------------------------------------------------------- synthetic VTK


_SCALARS = {
    "c": ("char", np.array([-3, 0, 7], np.int8)),
    "uc": ("unsigned_char", np.array([0, 200, 255], np.uint8)),
    "s": ("short", np.array([-300, 1, 30000], np.int16)),
    "us": ("unsigned_short", np.array([0, 1, 65535], np.uint16)),
    "i": ("int", np.array([-70000, 0, 2**31 - 1], np.int32)),
    "ui": ("unsigned_int", np.array([0, 1, 2**32 - 1], np.uint32)),
    "l": ("long", np.array([-(2**40), 0, 2**40], np.int64)),
    "i64": ("vtktypeint64", np.array([-5, 6, 2**50], np.int64)),
    "f": ("float", np.array([0.5, -1.25, 3e-7], np.float32)),
    "d": ("double", np.array([1e-300, -2.5, np.pi], np.float64)),
}
_POINTS = np.array([[0, 0, 0], [1, 0.5, 0.25], [-1, 2, 3]], np.float64)
_VEL = np.array([[1, 2, 3], [4, 5, 6], [7, 8, 9]], np.float32)


def _vtk_bytes(binary: bool, version: str = "4.2", dataset: str = "UNSTRUCTURED_GRID") -> bytes:
    """A small legacy file with every numeric type, written in the format's own rules."""

    def block(values, dtype):
        values = np.asarray(values, dtype)
        if binary:
            return values.astype(values.dtype.newbyteorder(">")).tobytes() + b"\n"
        return (" ".join(repr(v) for v in values.reshape(-1).tolist()) + "\n").encode()

    out = [f"# vtk DataFile Version {version}\nsynthetic\n{'BINARY' if binary else 'ASCII'}\n"]
    out.append(f"DATASET {dataset}\nFIELD FieldData 1\nTIME 1 1 double\n")
    out = [b"".join(s.encode() for s in out), block([2.5], np.float64)]
    out += [b"POINTS 3 double\n", block(_POINTS, np.float64)]
    cells = "CELLS" if dataset == "UNSTRUCTURED_GRID" else "VERTICES"
    if version == "5.1":
        out += [f"{cells} 4 3\nOFFSETS vtktypeint64\n".encode(), block([0, 1, 2, 3], np.int64)]
        out += [b"CONNECTIVITY vtktypeint64\n", block([0, 1, 2], np.int64)]
    else:
        out += [f"{cells} 3 6\n".encode(), block([1, 0, 1, 1, 1, 2], np.int32)]
    if dataset == "UNSTRUCTURED_GRID":
        out += [b"CELL_TYPES 3\n", block([1, 1, 1], np.int32)]
    out += [b"CELL_DATA 3\nSCALARS cellid int\nLOOKUP_TABLE default\n", block([7, 8, 9], np.int32)]
    out.append(b"POINT_DATA 3\n")
    for name, (type_name, values) in _SCALARS.items():
        out += [
            f"SCALARS {name} {type_name} 1\nLOOKUP_TABLE default\n".encode(),
            block(values, values.dtype),
        ]
    out += [b"LOOKUP_TABLE mine 2\n", block([0, 0, 0, 255, 255, 255, 255, 255], np.uint8)
            if binary else block([0, 0, 0, 1, 1, 1, 1, 1], np.float32)]  # fmt: skip
    out += [b"SCALARS two float 2\nLOOKUP_TABLE mine\n", block([1, 2, 3, 4, 5, 6], np.float32)]
    out += [b"VECTORS velocity float\n", block(_VEL, np.float32)]
    out += [b"METADATA\nINFORMATION 0\n\n"]
    out += [b"FIELD FieldData 2\nnormal 3 3 double\n", block(-_POINTS, np.float64)]
    out += [b"METADATA\nINFORMATION 1\nNAME L KEY x\nDATA 0\n\n"]
    out += [b"Rho 1 3 float\n", block([1000, 1001, 999], np.float32)]
    return b"".join(out)


@pytest.mark.parametrize("binary", [False, True])
@pytest.mark.parametrize(
    "version, dataset",
    [
        ("4.2", "UNSTRUCTURED_GRID"),
        ("5.1", "POLYDATA"),
        ("3.0", "POLYDATA"),
        ("5.1", "UNSTRUCTURED_GRID"),
    ],
)
def test_synthetic_vtk_every_type(tmp_path, binary, version, dataset):
    path = tmp_path / "synthetic.vtk"
    path.write_bytes(_vtk_bytes(binary, version, dataset))
    frame = read_particles(path)
    assert frame.time == 2.5
    np.testing.assert_allclose(frame.positions, _POINTS)
    np.testing.assert_array_equal(frame.velocity, _VEL)
    for name, (_, values) in _SCALARS.items():
        assert frame.arrays[name].dtype == values.dtype, name
        np.testing.assert_array_equal(frame.arrays[name], values)
    assert frame.arrays["two"].shape == (3, 2) and frame.arrays["two"][2, 1] == 6
    np.testing.assert_array_equal(frame.arrays["normal"], -_POINTS)
    assert list(frame.arrays["Rho"]) == [1000, 1001, 999]
    assert "cellid" not in frame.arrays and "velocity" not in frame.arrays
    data = path.read_bytes()
    cuts = [len(data) // 3, len(data) // 2, len(data) - 3]
    if not binary:  # a cut inside the last ASCII number would leave a shorter number
        cuts = [data.rfind(b" ", 0, cut) for cut in cuts]
    for cut in cuts:
        broken = tmp_path / f"cut{cut}.vtk"
        broken.write_bytes(data[:cut])
        with pytest.raises(InputError, match=re.escape(str(broken))):
            read_particles(broken)


# --------------------------------------------------------------------------- synthetic bi4


def _jbd_string(text: str) -> bytes:
    raw = text.encode()
    return struct.pack("<I", len(raw)) + raw


def _jbd_item(name, values=(), arrays=(), items=()) -> bytes:
    """A JBD item as DualSPHysics writes it (32-bit sizes, little-endian)."""
    codes = {"u4": 8, "u8": 10, "f8": 12, "f4x3": 22, "f8x3": 23, "f4": 11, "text": 1}
    body = b""
    if values:
        body = _jbd_string("\nVALUES") + struct.pack("<I", len(values))
        for key, kind, value in values:
            body += _jbd_string(key) + struct.pack("<i", codes[kind])
            body += _jbd_string(value) if kind == "text" else np.asarray(value, kind[:2]).tobytes()
    definition = _jbd_string("\nITEM\n") + _jbd_string(name) + struct.pack("<ii", 0, 0)
    definition += _jbd_string("%.7E") + _jbd_string("%.15E")
    definition += struct.pack("<III", len(arrays), len(items), len(body))
    out = struct.pack("<I", len(definition)) + definition + body
    for key, kind, data in arrays:
        raw = np.ascontiguousarray(data, kind[:2]).tobytes()
        count = len(data)
        head = _jbd_string("\nARRAY") + _jbd_string(key) + struct.pack("<ii", 0, codes[kind])
        head += struct.pack("<II", count, len(raw))
        out += struct.pack("<I", len(head)) + head + raw
    return out + b"".join(items)


def _bi4(arrays, counts=(2, 0, 1, 3), time=1.5) -> bytes:
    title = b"#FileJBD JPartDataBi4".ljust(58) + b"\n\x00"
    header = title + bytes([0, 0, 0, 0])
    fixed, moving, floating, fluid = counts
    values = [
        ("CaseName", "text", "Synthetic"),
        ("CaseNp", "u8", sum(counts)),
        ("CaseNfixed", "u8", fixed),
        ("CaseNmoving", "u8", moving),
        ("CaseNfloat", "u8", floating),
        ("CaseNfluid", "u8", fluid),
        ("Dp", "f8", 0.1),
    ]
    npok = len(arrays[0][2])
    part = _jbd_item("PART_0003", [("TimeStep", "f8", time), ("Npok", "u4", npok)], arrays)
    return header + _jbd_item("JPartDataBi4", values, items=[part])


def test_synthetic_bi4_with_double_positions(tmp_path):
    ids = np.array([5, 0, 3, 1, 2, 4], np.uint32)
    posd = np.arange(18, dtype=np.float64).reshape(6, 3) * 0.1
    vel = np.ones((6, 3), np.float32)
    path = tmp_path / "Part_0003.bi4"
    path.write_bytes(_bi4([("Idp", "u4", ids), ("Posd", "f8x3", posd), ("Vel", "f4x3", vel),
                           ("Rhop", "f4", np.full(6, 1000, np.float32))]))  # fmt: skip
    frame = read_particles(path, particles="all")
    assert frame.time == 1.5 and frame.meta["dp"] == 0.1 and frame.meta["case_name"] == "Synthetic"
    np.testing.assert_allclose(frame.positions, posd, rtol=1e-7)
    assert frame.arrays["Type"].tolist() == [3, 0, 3, 0, 2, 3]
    assert read_particles(path).arrays["Idp"].tolist() == [5, 3, 4]
    assert read_particles(path, particles="floating").arrays["Idp"].tolist() == [2]
    assert len(read_particles(path, particles="boundary")) == 3
    with pytest.raises(InputError, match="no moving particles"):
        read_particles(path, particles="moving")


def test_bad_bi4_files(ds, tmp_path):
    ids = np.arange(6, dtype=np.uint32)
    pos = np.zeros((6, 3), np.float32)
    path = tmp_path / "Part_0003.bi4"
    path.write_bytes(_bi4([("Idp", "u4", ids), ("Pos", "f4x3", pos), ("Rhop", "f4", np.ones(5))]))
    with pytest.raises(InputError, match="array Rhop has 5 values for 6 particles"):
        read_particles(path)
    path.write_bytes(_bi4([("Idp", "u4", ids), ("Vel", "f4x3", pos)]))
    with pytest.raises(InputError, match=r"Part_0003\.bi4: array Pos is missing"):
        read_particles(path)
    path.write_text("Part 3 of a case, but written by hand\n")
    with pytest.raises(InputError, match="not a DualSPHysics JBD file"):
        read_particles(path)
    path.write_bytes((ds / "dambreak_v54/data/Part_Head.ibi4").read_bytes())
    with pytest.raises(InputError, match="is a 'JPartDataHead' file, not 'JPartDataBi4'"):
        read_particles(path)
    data = (ds / "dambreak_v54/data/Part_0005.bi4").read_bytes()
    for old, new, message in [
        (b"\nARRAY", b"\nARRAX", "corrupt: expected 'ARRAY'"),
        (b"\x03\x00\x00\x00Pos\x00", b"\x03\x00\x00\x00Qos\x00", "array Pos is missing"),
        (b"\nITEM\n\t", b"\nITEX\n\t", "corrupt: expected 'ITEM'"),
    ]:
        assert old in data, old
        path.write_bytes(data.replace(old, new, 1))
        with pytest.raises(InputError, match=message):
            read_particles(path)
    assert len(read_jbd(ds / "dambreak_box_v54/data/PartInfo.ibi4")) == 32  # list file


# --------------------------------------------------------------------------- odd case files


def case_copy(ds, tmp_path, xml_text: bytes):
    """Two frames of the dam break with its head, beside a case XML holding ``xml_text``."""
    data = tmp_path / "data"
    data.mkdir()
    for name in ("Part_0000.bi4", "Part_0001.bi4", "Part_Head.ibi4"):
        (data / name).write_bytes((ds / "dambreak_v54" / "data" / name).read_bytes())
    (tmp_path / "CaseDambreak.xml").write_bytes(xml_text)
    return data


def test_a_case_xml_with_a_comment_before_its_declaration_reads_as_dualsphysics_reads_it(
    ds, tmp_path
):
    original = ds / "dambreak_v54" / "CaseDambreak.xml"
    data = case_copy(ds, tmp_path, b"<!-- made by a case generator -->\n" + original.read_bytes())
    assert read_case(tmp_path / "CaseDambreak.xml") == read_case(original)
    frame = read_particles(data / "Part_0001.bi4")
    assert frame.meta["time_out"] == 0.05 and len(frame) == N_FLUID  # facts of the XML


def test_an_unreadable_case_xml_is_one_warning_and_the_bi4_files_are_read(ds, tmp_path, capsys):
    from sph2vdb.cli import main

    data = case_copy(ds, tmp_path, b"<case><execution> cut short")
    files = [str(data / "Part_0000.bi4"), str(data / "Part_0001.bi4")]
    assert main(["info", *files]) == 0
    err = capsys.readouterr().err.splitlines()
    assert err == [
        f"sph2vdb: warning: {tmp_path / 'CaseDambreak.xml'}: not a readable XML file "
        "(no element found: line 1, column 27); going on with what the .bi4 files hold"
    ]
    frame = read_particles(files[1])
    assert len(frame) == N_FLUID and frame.time == pytest.approx(0.05, abs=1e-3)
    assert frame.meta["dp"] == pytest.approx(0.02) and "time_out" not in frame.meta


def test_a_head_of_another_case_is_one_warning_and_left_out(ds, tmp_path):
    import warnings

    data = tmp_path / "data"
    data.mkdir()
    for number in (0, 1):
        name = f"Part_000{number}.bi4"
        (data / name).write_bytes((ds / "dambreak_v54" / "data" / name).read_bytes())
    (data / "Part_Head.ibi4").write_bytes(  # the floating box case's head
        (ds / "dambreak_box_v54" / "data" / "Part_Head.ibi4").read_bytes()
    )
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        frames = [read_particles(data / f"Part_000{n}.bi4", particles="all") for n in (0, 1)]
    assert [str(w.message) for w in caught] == [
        f"{data / 'Part_Head.ibi4'}: is the head of case 'DamBreakBox' (17,698 particles), not "
        "of the Part files' case 'CaseDambreak' (17,446 particles); left out"
    ]
    for frame in frames:  # no Mk from the other case's blocks (the box's 252 would show)
        assert "Mk" not in frame.arrays and len(frame) == N_FLUID + N_FIXED
        assert frame.meta["case_name"] == "CaseDambreak" and "gravity" not in frame.meta


def _vtk_polygons(vtk, polygons):
    """The polygons of a reader's polydata as lists of point indices, and its cell Mk."""
    from vtk.util.numpy_support import vtk_to_numpy

    offsets = vtk_to_numpy(polygons.GetOffsetsArray())
    connectivity = vtk_to_numpy(polygons.GetConnectivityArray())
    return [connectivity[a:b].tolist() for a, b in zip(offsets[:-1], offsets[1:], strict=True)]


def _outline_polydata(vtk):
    """Points with vertices, a line and polygons of 3 and 4 corners, and an Mk per cell."""
    data = vtk.vtkPolyData()
    points = vtk.vtkPoints()
    for p in [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0), (0.5, 0.5, 1), (2, 2, 2)]:
        points.InsertNextPoint(*p)
    data.SetPoints(points)
    cells = {"verts": [[5]], "lines": [[0, 5]], "polys": [[0, 1, 2, 3], [0, 1, 4], [2, 3, 4]]}
    for kind, lists in cells.items():
        array = vtk.vtkCellArray()
        for ids in lists:
            array.InsertNextCell(len(ids), ids)
        getattr(data, "Set" + kind.capitalize())(array)
    mk = vtk.vtkIntArray()
    mk.SetName("Mk")
    for value in (7, 8, 11, 12, 13):  # verts, lines, then polygons: VTK's cell numbering
        mk.InsertNextValue(value)
    data.GetCellData().AddArray(mk)
    return data


@pytest.mark.parametrize("version", [42, 51])
@pytest.mark.parametrize("binary", [False, True])
def test_polygons_and_their_cell_data_agree_with_the_vtk_library(tmp_path, version, binary):
    """Shape outlines are read without VTK: each polygon and its own Mk, in every layout."""
    vtk = pytest.importorskip("vtk")
    path = tmp_path / "outline.vtk"
    writer = vtk.vtkPolyDataWriter()
    writer.SetInputData(_outline_polydata(vtk))
    writer.SetFileName(str(path))
    writer.SetFileVersion(version)
    writer.SetFileTypeToBinary() if binary else writer.SetFileTypeToASCII()
    writer.Write()
    reader = vtk.vtkPolyDataReader()
    reader.SetFileName(str(path))
    reader.Update()
    theirs = _vtk_polygons(vtk, reader.GetOutput().GetPolys())
    ours = parse(path, polygons=True)
    offsets, connectivity = ours["polygons"]
    faces = [connectivity[a:b].tolist() for a, b in zip(offsets[:-1], offsets[1:], strict=True)]
    assert faces == theirs == [[0, 1, 2, 3], [0, 1, 4], [2, 3, 4]]
    np.testing.assert_array_equal(ours["polygon_data"]["Mk"], [11, 12, 13])


def test_gencase_outlines_agree_with_the_vtk_library(ds):
    vtk = pytest.importorskip("vtk")
    from vtk.util.numpy_support import vtk_to_numpy

    paths = sorted((ds / "dambreak_box_v54").glob("*_Dp.vtk"))
    assert len(paths) == 3
    for path in paths:
        reader = vtk.vtkPolyDataReader()
        reader.SetFileName(str(path))
        reader.Update()
        data = reader.GetOutput()
        ours = parse(path, polygons=True)
        np.testing.assert_array_equal(vtk_to_numpy(data.GetPoints().GetData()), ours["points"])
        offsets, connectivity = ours["polygons"]
        faces = [connectivity[a:b].tolist() for a, b in zip(offsets[:-1], offsets[1:], strict=True)]
        assert faces == _vtk_polygons(vtk, data.GetPolys()), path
        mk = vtk_to_numpy(data.GetCellData().GetArray("Mk"))
        np.testing.assert_array_equal(mk, ours["polygon_data"]["Mk"])


@pytest.mark.parametrize(
    "old, new, problem",
    [
        (b"3 0 1 4\n3 2 3 4", b"3 0 1 4\n5 2 3 4", "runs past"),
        (b"3 2 3 4\n", b"3 2 3 9\n", "missing points"),
    ],
)  # fmt: skip
def test_damaged_polygons_raise(tmp_path, old, new, problem):
    text = (
        b"# vtk DataFile Version 3.0\nx\nASCII\nDATASET POLYDATA\n"
        b"POINTS 5 float\n0 0 0 1 0 0 1 1 0 0 1 0 0.5 0.5 1\n"
        b"POLYGONS 3 13\n4 0 1 2 3\n3 0 1 4\n3 2 3 4\n"
    )
    assert old in text
    path = tmp_path / "bad.vtk"
    path.write_bytes(text.replace(old, new))
    with pytest.raises(InputError, match=problem):
        parse(path, polygons=True)
