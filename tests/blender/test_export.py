"""``sph2vdb export-usd``: the USD and Alembic hand-off, read back with pxr and Blender.

One export of a small growing-sphere sequence (foam points, a floating body) is shared by
the checks; the USD is read with the ``pxr`` module bundled in bpy, the Alembic with
Blender's own Alembic importer.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pytest
from helpers.blender_fixtures import make_sequence

from sph2vdb.blender import export as ex
from sph2vdb.cli import export as export_cli
from sph2vdb.errors import InputError, OutputError, Sph2VdbError

pytestmark = pytest.mark.blender

NUMBERS = (1, 2, 3, 4)
EXPORTED = (1, 2, 3)  # --frames 1:4, STOP excluded
BODY_STEP = (0.05, 0.0, 0.0)  # the floating body's translation per frame number


def cli(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="sph2vdb export-usd")
    export_cli.add_arguments(parser)
    return export_cli.run(parser.parse_args(argv))


def write_bodies(folder: Path, numbers) -> None:
    """A ``bodies.json`` with one box sliding along +x, in the layout of docs/output-layout.md."""
    frames = [
        {
            "number": n,
            "time": n / 24,
            "rotation": np.eye(3).tolist(),
            "translation": (np.asarray(BODY_STEP) * n).tolist(),
        }
        for n in numbers
    ]
    body = {
        "mk": 60,
        "name": "box",
        "centroid": [1.0, 0.0, 0.2],
        "dp": 0.02,
        "bounds": {"min": [0.95, -0.05, 0.15], "max": [1.05, 0.05, 0.25]},
        "frames": frames,
        "rms": 0.0,
    }
    doc = {"format": "sph2vdb-bodies", "version": 1, "bodies": [body]}
    (folder / "bodies.json").write_text(json.dumps(doc))


@pytest.fixture(scope="module")
def growing(tmp_path_factory):
    """Frames 1..4 of a sphere whose radius grows, so the surface's vertex count changes."""
    folder = tmp_path_factory.mktemp("growing")
    for n in NUMBERS:
        make_sequence(folder, frames=[n], radius=0.25 + 0.08 * n, manifest=False)
    write_bodies(folder, NUMBERS)
    return folder


@pytest.fixture(scope="module")
def exported(growing, tmp_path_factory):
    out = tmp_path_factory.mktemp("export")
    usd, abc = out / "scene.usd", out / "surface.abc"
    assert cli([str(growing), "-o", str(usd), "--alembic", str(abc), "--frames", "1:4"]) == 0
    return usd, abc


@pytest.fixture(scope="module")
def stage(exported):
    import bpy

    bpy.utils.expose_bundled_modules()
    from pxr import Usd

    return Usd.Stage.Open(str(exported[0]))


def prims_of(stage, schema):
    return [p for p in stage.Traverse() if p.IsA(schema)]


def test_files_written_whole(exported):
    usd, abc = exported
    assert usd.stat().st_size > 0 and abc.stat().st_size > 0
    assert not [p for p in usd.parent.rglob("*") if p.name.startswith(".partial-")]


def test_usd_time_range_is_the_frames_asked_for(stage):
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (EXPORTED[0], EXPORTED[-1])


def test_usd_surface_mesh_has_velocities(stage):
    from pxr import UsdGeom

    from blender_addon.nodes import has_grid_nodes

    # Blender 5.3 names a Geometry Nodes mesh prim "Mesh", under the object's Xform.
    surfaces = [p for p in prims_of(stage, UsdGeom.Mesh) if "Surface" in str(p.GetPath())]
    assert len(surfaces) == 1
    mesh = UsdGeom.Mesh(surfaces[0])
    counts = []
    for t in EXPORTED:
        points = mesh.GetPointsAttr().Get(t)
        velocities = mesh.GetVelocitiesAttr().Get(t)
        if not has_grid_nodes():  # Blender 4.x: Volume to Mesh gives the surface no velocity
            assert len(points) > 100 and velocities is None
            counts.append(len(points))
            continue
        assert len(points) > 100 and len(velocities) == len(points)
        # The fixture's velocity grid is 0.1 m a frame at 24 fps along +x.
        assert np.allclose(np.asarray(velocities), [2.4, 0.0, 0.0], atol=1e-4)
        counts.append(len(points))
    assert len(set(counts)) == len(counts), "the growing surface kept its vertex count"


def test_usd_volume_references_the_vdb_files(stage, growing):
    from pxr import UsdVol

    assets = {
        UsdVol.OpenVDBAsset(p).GetFieldNameAttr().Get(): UsdVol.OpenVDBAsset(p)
        for p in prims_of(stage, UsdVol.OpenVDBAsset)
    }
    assert {"surface", "density", "velocity"} <= set(assets)
    path_attr = assets["surface"].GetFilePathAttr()
    for t in EXPORTED:
        resolved = Path(path_attr.Get(t).resolvedPath)
        assert resolved == (growing / f"fluid_{t:04d}.vdb").resolve()


def test_usd_foam_points(stage, growing):
    from pxr import UsdGeom

    points = prims_of(stage, UsdGeom.Points)
    assert len(points) == 3, "foam, spray and bubbles each as a Points prim"
    from blender_addon.foam_points import points_per_particle

    # The fixture writes 30 diffuse particles a frame, type = index % 3: 10 of each, and
    # each is exported as the cloud of points Blender renders for its type.
    kinds = set()
    for prim in points:
        geom = UsdGeom.Points(prim)
        kind = next(k for k in ("foam", "spray", "bubbles") if k in str(prim.GetPath()).lower())
        kinds.add(kind)
        expected = 10 * points_per_particle(kind)
        for t in EXPORTED:
            assert len(geom.GetPointsAttr().Get(t)) == expected
            assert len(geom.GetWidthsAttr().Get(t)) == expected
            assert len(geom.GetVelocitiesAttr().Get(t)) == expected
    assert kinds == {"foam", "spray", "bubbles"}


def test_usd_floating_body_moves(stage):
    from pxr import UsdGeom

    bodies = [p for p in stage.Traverse() if p.GetName() == "box" and p.IsA(UsdGeom.Xformable)]
    assert bodies, "the floating body is not in the USD"
    xform = UsdGeom.Xformable(bodies[0])
    where = [
        np.asarray(xform.ComputeLocalToWorldTransform(t).ExtractTranslation()) for t in EXPORTED
    ]
    steps = np.diff(where, axis=0)
    assert np.allclose(steps, BODY_STEP, atol=1e-4)


def test_alembic_surface_sequence(exported, stage):
    """Blender's Alembic importer sees the frames and the changing vertex count."""
    import bpy
    from pxr import UsdGeom

    surface = next(p for p in prims_of(stage, UsdGeom.Mesh) if "Surface" in str(p.GetPath()))
    usd_counts = [len(UsdGeom.Mesh(surface).GetPointsAttr().Get(t)) for t in EXPORTED]
    bpy.ops.wm.read_factory_settings(use_empty=True)
    try:
        bpy.ops.wm.alembic_import(filepath=str(exported[1]), set_frame_range=True)
        scene = bpy.context.scene
        objects = [o for o in scene.objects if o.type == "MESH"]
        assert len(objects) == 1, "only the surface goes into the Alembic"
        assert (scene.frame_start, scene.frame_end) == (EXPORTED[0], EXPORTED[-1])
        counts = []
        for t in EXPORTED:
            scene.frame_set(t)
            evaluated = objects[0].evaluated_get(bpy.context.evaluated_depsgraph_get())
            counts.append(len(evaluated.data.vertices))
    finally:
        bpy.ops.wm.read_factory_settings(use_empty=True)
    assert counts == usd_counts


def test_bad_paths_and_options(growing, tmp_path):
    with pytest.raises(OutputError, match="must end in"):
        ex.export_job(growing, tmp_path / "scene.fbx")
    with pytest.raises(OutputError, match=".abc"):
        ex.export_job(growing, None, alembic=tmp_path / "surface.obj")
    with pytest.raises(Sph2VdbError, match="nothing to export"):
        ex.export_job(growing, None)
    with pytest.raises(InputError, match="no .vdb"):
        ex.export_job(tmp_path, tmp_path / "scene.usd")
    with pytest.raises(InputError, match="blend file not found"):
        ex.export_job(growing, tmp_path / "scene.usd", blend=tmp_path / "none.blend")


def test_vdb_without_surface_fails_cleanly(tmp_path, capsys):
    folder = tmp_path / "nosurf"
    make_sequence(folder, frames=[1, 2], radius=0.2, surface=False, diffuse=False)
    usd = tmp_path / "out" / "scene.usd"
    assert cli([str(folder), "-o", str(usd)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "no 'surface' grid" in err
    assert not usd.exists()
    assert not (usd.parent.exists() and list(usd.parent.iterdir()))
