"""Bodies and tank from PartVTK's exports give what the solver's own .bi4 output gives.

The dam break with a floating box was written both ways by one run: ``data/``
(``Part_NNNN.bi4``, every particle kind per file) and ``particles/`` (PartVTK:
``PartFluid_NNNN.vtk``, ``PartFloating_NNNN.vtk`` with the box, ``PartBound_0000.vtk``
with the fixed boundary).  PartVTK copies the solver's float32 positions, so the
rigid fits of the box agree to round-off; only the frame times differ, as PartVTK
files carry none: the VTK side takes ``TimeOut`` × number, the .bi4 side the
solver's own output time, which is at most one time step (< 2.2e-4 s, the
largest in ``RunPARTs.csv``) after it.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

import sph2vdb
from sph2vdb import bodies
from sph2vdb.cli import main

BOX_MK = 60
TIME_STEP = 2.2e-4  # the run's largest time step (DtMax in RunPARTs.csv)


@pytest.fixture(scope="module")
def box_case(shared_data) -> Path:
    return shared_data / "dualsphysics" / "dambreak_box_v54"


def _obj_vertices(path) -> dict[str, np.ndarray]:
    """Vertices of each ``o`` group of an OBJ."""
    groups: dict[str, list] = {}
    name = None
    for line in Path(path).read_text().splitlines():
        if line.startswith("o "):
            name = line[2:]
            groups[name] = []
        elif line.startswith("v "):
            groups[name].append([float(v) for v in line.split()[1:]])
    return {k: np.array(v) for k, v in groups.items()}


def _case_copy(box_case: Path, folder: Path, *, floating=True, outlines=True, numbers=range(3)):
    """The case folder with links to a few frames of both forms (and what is asked for)."""
    (folder / "particles").mkdir(parents=True)
    (folder / "data").mkdir()
    names = ["DamBreakBox.xml"]
    if outlines:
        names += [p.name for p in box_case.glob("*_Dp.vtk")]
    for name in names:
        (folder / name).symlink_to(box_case / name)
    vtk = ["PartBound_0000.vtk"] + [f"PartFluid_{n:04d}.vtk" for n in numbers]
    if floating:
        vtk += [f"PartFloating_{n:04d}.vtk" for n in numbers]
    for name in vtk:
        (folder / "particles" / name).symlink_to(box_case / "particles" / name)
    for name in [f"Part_{n:04d}.bi4" for n in numbers] + ["Part_Head.ibi4"]:
        (folder / "data" / name).symlink_to(box_case / "data" / name)
    return folder


def test_vtk_export_gives_the_bodies_and_tank_of_the_bi4_output(box_case, tmp_path):
    def fitted(form):
        return bodies.bodies_from_sequence(box_case / form, tmp_path / form, particles="boundary")

    from_bi4, from_vtk = fitted("data"), fitted("particles")
    assert from_vtk["notes"] == [] and from_bi4["notes"] == []
    a = json.loads(Path(from_bi4["bodies"]).read_text())
    b = json.loads(Path(from_vtk["bodies"]).read_text())
    assert [x["name"] for x in b["bodies"]] == ["floating_mk60"]  # named from the case XML
    (body_a,) = a["bodies"]
    (body_b,) = b["bodies"]
    for key in ("mk", "name", "kind", "count", "dp", "centroid", "bounds"):
        assert body_b[key] == body_a[key], key
    assert body_b["dp"] == 0.02  # the case's dp, not a spacing estimated from the particles
    assert [f["number"] for f in body_b["frames"]] == list(range(31))
    for key in ("rotation", "translation", "quaternion", "rms", "max_error"):
        got = np.array([f[key] for f in body_b["frames"]])
        want = np.array([f[key] for f in body_a["frames"]])
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12, err_msg=key)
    times_a = np.array([f["time"] for f in body_a["frames"]])
    times_b = np.array([f["time"] for f in body_b["frames"]])
    assert np.all(times_a - times_b >= 0) and np.all(times_a - times_b < TIME_STEP)
    assert b["boundary"] == a["boundary"]
    assert b["boundary"]["source"] == "outlines"
    tank_a, tank_b = _obj_vertices(from_bi4["boundary"]), _obj_vertices(from_vtk["boundary"])
    assert sorted(tank_b) == ["boundary_mk10", "boundary_mk11", "boundary_mk20"]
    for name, vertices in tank_a.items():
        assert len(tank_b[name]) == len(vertices), name
        np.testing.assert_array_equal(tank_b[name].min(axis=0), vertices.min(axis=0))
        np.testing.assert_array_equal(tank_b[name].max(axis=0), vertices.max(axis=0))


def test_without_outlines_the_tank_comes_from_partbound(box_case, tmp_path):
    case = _case_copy(box_case, tmp_path / "case", outlines=False)
    from_bi4 = bodies.bodies_from_sequence(case / "data", tmp_path / "bi4", particles="boundary")
    from_vtk = bodies.bodies_from_sequence(
        case / "particles", tmp_path / "vtk", particles="boundary"
    )
    assert from_vtk["boundary_source"] == from_bi4["boundary_source"] == "particles"
    tank_a, tank_b = _obj_vertices(from_bi4["boundary"]), _obj_vertices(from_vtk["boundary"])
    # The box (Mk 60, floating particles of PartBound_0000.vtk too) is no part of the tank.
    assert sorted(tank_b) == ["boundary_mk10", "boundary_mk11", "boundary_mk20"]
    for name, vertices in tank_a.items():
        np.testing.assert_array_equal(tank_b[name], vertices)
    # Voxel faces lie dp/2 outside the particle centres: the floor's particles are at z = 0.01.
    assert tank_b["boundary_mk10"][:, 2].min() == pytest.approx(0.0, abs=1e-6)


def test_a_case_without_bodies_still_gets_its_tank_from_either_form(shared_data, tmp_path):
    case = shared_data / "dualsphysics" / "dambreak_v54"  # no outlines: the tank from particles
    results = [
        bodies.bodies_from_sequence(case / form, tmp_path / form, particles="boundary")
        for form in ("data", "particles")
    ]
    for result in results:
        assert result["tracks"] == [] and result["notes"] == []
        assert result["boundary_source"] == "particles"
    assert Path(results[1]["boundary"]).read_text() == Path(results[0]["boundary"]).read_text()
    objects = ["boundary_mk10", "boundary_mk11", "boundary_mk20"]  # tank, building, its left wall
    assert sorted(_obj_vertices(results[1]["boundary"])) == objects


def test_a_body_without_its_files_is_named_in_one_line(box_case, tmp_path, capsys):
    case = _case_copy(box_case, tmp_path / "case", floating=False)
    result = bodies.bodies_from_sequence(case / "particles", tmp_path / "out", particles="boundary")
    (note,) = result["notes"]
    looked_for = os.path.join(case, "particles", "PartFloating_NNNN.vtk")
    assert note == f"floating body Mk 60 of DamBreakBox.xml not found: looked for {looked_for}"
    assert result["tracks"] == [] and not (tmp_path / "out" / "bodies.json").exists()
    assert result["boundary_source"] == "outlines"  # the tank is still there
    assert main(["bodies", str(case / "particles"), "-o", str(tmp_path / "cli")]) == 1
    err = capsys.readouterr().err.splitlines()
    assert f"bodies: {note}" in err and len([line for line in err if "Mk 60" in line]) == 1


def test_partvtk_files_without_type_and_mk_are_keyed_from_the_case(box_case, tmp_path):
    """PartVTK writes only the arrays asked for: the kind comes from the name, Mk from Idp."""
    case = _case_copy(box_case, tmp_path / "case", floating=False)
    for n in range(3):
        frame = sph2vdb.read_particles(box_case / "particles" / f"PartFloating_{n:04d}.vtk")
        rows = [" ".join(f"{v:.9g}" for v in p) for p in frame.positions]
        text = [
            "# vtk DataFile Version 3.0",
            "positions and ids only",
            "ASCII",
            "DATASET POLYDATA",
            f"POINTS {len(frame)} float",
            *rows,
            f"POINT_DATA {len(frame)}",
            "SCALARS Idp unsigned_int",
            "LOOKUP_TABLE default",
            *map(str, frame.arrays["Idp"]),
        ]
        (case / "particles" / f"PartFloating_{n:04d}.vtk").write_text("\n".join(text) + "\n")
    result = bodies.bodies_from_sequence(case / "particles", tmp_path / "out")
    (track,) = result["tracks"]
    assert (track.mk, track.name, track.kind) == (BOX_MK, "floating_mk60", "floating")
    assert track.count == 252
    reference = bodies.bodies_from_sequence(case / "data", tmp_path / "ref")
    np.testing.assert_allclose(track.translations, reference["tracks"][0].translations, atol=1e-12)


def test_convert_of_the_vtk_export_writes_bodies_and_tank(box_case, tmp_path, capsys):
    from sph2vdb.cli.progress import print_summary

    out = tmp_path / "out"
    summary = sph2vdb.convert(box_case / "particles", out, frames="21:23", voxel_size=0.04)
    assert [f.number for f in summary.written] == [21, 22]
    document = json.loads((out / "bodies.json").read_text())
    (body,) = document["bodies"]
    assert body["name"] == "floating_mk60" and [f["number"] for f in body["frames"]] == [21, 22]
    assert document["boundary"]["objects"] == ["boundary_mk10", "boundary_mk11", "boundary_mk20"]
    assert (out / "boundary.obj").is_file()
    print_summary(summary)
    err = capsys.readouterr().err
    assert "floating_mk60: 252 particles, 2 frames" in err
    assert f"static boundary (outlines) -> {out / 'boundary.obj'}" in err


@pytest.mark.blender
def test_the_addon_places_and_moves_the_box_of_the_vtk_export(box_case, tmp_path):
    """The render's scene (importer, then add_bodies) has the tank and a box following the fit."""
    bpy = pytest.importorskip("bpy")
    from helpers.blender_fixtures import make_sequence

    from blender_addon.bodies import scene_frames
    from blender_addon.importer import import_simulation
    from blender_addon.job_scene import add_bodies

    bpy.ops.wm.read_factory_settings(use_empty=True)
    result = bodies.bodies_from_sequence(box_case / "particles", tmp_path, particles="boundary")
    (track,) = result["tracks"]
    make_sequence(tmp_path, frames=track.numbers.tolist(), diffuse=False)
    scene = bpy.context.scene
    made = import_simulation(str(tmp_path), foam=False, camera=False, scene=scene)
    assert sorted(o.name for o in made["boundary"]) == [
        "boundary_mk10",
        "boundary_mk11",
        "boundary_mk20",
    ]
    (box,) = add_bodies(str(tmp_path), made.get("collection"))
    assert box["sph2vdb_body"] == "floating_mk60"
    np.testing.assert_allclose(box.dimensions, [0.12, 0.14, 0.12], atol=1e-6)
    frames = scene_frames(scene, track.numbers)
    centres = track.centres()
    for i in (0, 15, 22, 30):
        scene.frame_set(frames[i])
        world = np.array(box.matrix_world, dtype=np.float64)
        np.testing.assert_allclose(world[:3, 3], centres[i], atol=1e-5)
        np.testing.assert_allclose(world[:3, :3], track.rotations[i], atol=1e-5)
    assert np.linalg.norm(centres[22] - centres[0]) > 0.05  # the water has carried it off


def test_frames_chosen_late_in_the_run_keep_the_rest_pose_of_its_start(box_case, tmp_path):
    """By frame 20 the box has turned: its rest bounds must still be those of the upright box."""
    whole = bodies.bodies_from_sequence(box_case / "particles", tmp_path / "all")["tracks"][0]
    (late,) = bodies.bodies_from_sequence(
        box_case / "particles", tmp_path / "late", frames="20:24"
    )["tracks"]
    assert list(late.numbers) == [20, 21, 22, 23]
    np.testing.assert_array_equal(late.bounds_min, whole.bounds_min)
    np.testing.assert_array_equal(late.bounds_max, whole.bounds_max)
    np.testing.assert_allclose(late.rotations, whole.rotations[20:24], atol=1e-12)
    np.testing.assert_allclose(late.translations, whole.translations[20:24], atol=1e-12)
    turned = np.degrees(np.arccos(np.clip((np.trace(late.rotations[0]) - 1) / 2, -1, 1)))
    assert turned > 30  # so an upright box fitted at frame 20 would be a different box


@pytest.mark.blender
def test_the_addon_proxy_of_late_frames_sits_where_the_box_is(box_case, tmp_path):
    bpy = pytest.importorskip("bpy")
    from blender_addon.bodies import add_body_proxies, scene_frames

    bpy.ops.wm.read_factory_settings(use_empty=True)
    result = bodies.bodies_from_sequence(box_case / "particles", tmp_path, frames="20:24")
    (track,) = result["tracks"]
    scene = bpy.context.scene
    (box,) = add_body_proxies(str(tmp_path), scene=scene)
    np.testing.assert_allclose(box.dimensions, [0.12, 0.14, 0.12], atol=1e-6)
    centres = track.centres()
    for i, frame in enumerate(scene_frames(scene, track.numbers)):
        scene.frame_set(frame)
        world = np.array(box.matrix_world, dtype=np.float64)
        np.testing.assert_allclose(world[:3, 3], centres[i], atol=1e-5)
        np.testing.assert_allclose(world[:3, :3], track.rotations[i], atol=1e-5)
