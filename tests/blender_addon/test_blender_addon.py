"""The Blender add-on core, headless through bpy: registration, import, frames, surface,
foam, renders, motion blur, bad input, background jobs and the extension zip.

Sequences are built by ``tests/helpers/blender_fixtures.py`` (a level-set sphere moving 0.1 m a
frame at 24 fps, so 2.4 m/s); one test also converts the bundled DualSPHysics sample with the
real ``sph2vdb convert``.  Renders are 64×48 with a few Cycles samples.
"""

from __future__ import annotations

import json
import sys
import textwrap
import time
import warnings
import zipfile
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from helpers.blender_fixtures import (  # noqa: E402
    diffuse_points,
    evaluated_mesh,
    grow,
    make_sequence,
    points_of,
    projected_mask,
    render,
    shown_file,
)

import blender_addon  # noqa: E402
from blender_addon import foam_points, importer, jobs, materials, nodes, operators  # noqa: E402
from blender_addon.sequence import MissingFileError, SimulationImportError  # noqa: E402

pytestmark = pytest.mark.blender

#: Blender 4.x meshes the surface with the Volume to Mesh modifier: no velocity, one warning.
LEGACY = not nodes.has_grid_nodes()
VERSION_WARNINGS = [importer.LEGACY_SURFACE_WARNING] if LEGACY else []

REPO = Path(__file__).resolve().parents[2]


# --------------------------------------------------------------------------------------------
# fixtures and helpers


@pytest.fixture(scope="module")
def seq(tmp_path_factory):
    """Files 1..5: a 0.5 m sphere moving +0.1 m a frame, with foam PLYs."""
    return make_sequence(tmp_path_factory.mktemp("seq"), frames=range(1, 6))


def one_point_per_particle(made):
    """Draw each diffuse particle as one point at its own position and size (no cloud), so a
    test can compare the points with the particles of the file; the clouds and their point
    sizes have their own tests in ``test_blender_whitewater.py``."""
    for kind in ("foam", "spray", "bubbles"):
        if made.get(kind) is not None:
            mod = made[kind].modifiers[foam_points.MODIFIER]
            scale = nodes.get_modifier_input(mod, "Radius Scale")
            nodes.set_modifier_inputs(
                mod,
                Points_per_Particle=1,
                Spread=0.0,
                Radius_Scale=scale / foam_points.DIFFUSE_LOOKS[kind]["size"],
            )
    return made


# --------------------------------------------------------------------------------------------
# registration and the extension


def test_register_unregister_three_times():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    handlers_before = len(bpy.app.handlers.frame_change_pre) + len(
        bpy.app.handlers.frame_change_post
    )
    for _ in range(3):
        blender_addon.register()
        assert hasattr(bpy.types.Object, "sph2vdb")
        assert hasattr(bpy.types.WindowManager, "sph2vdb_job")
        assert (
            bpy.ops.sph2vdb.import_simulation.get_rna_type().identifier
            == "SPH2VDB_OT_import_simulation"
        )
        assert hasattr(bpy.types, "SPH2VDB_PT_fluid")
        blender_addon.unregister()
        assert not hasattr(bpy.types.Object, "sph2vdb")
        assert not hasattr(bpy.types, "SPH2VDB_PT_fluid")
    menu = bpy.types.TOPBAR_MT_file_import
    assert operators.menu_import not in getattr(menu, "_dyn_ui_initialize", lambda: [])()
    after = len(bpy.app.handlers.frame_change_pre) + len(bpy.app.handlers.frame_change_post)
    assert after == handlers_before


def test_build_zip_is_an_installable_pure_python_extension(tmp_path):
    from blender_addon import build

    target = build.build(tmp_path / "dist")
    with zipfile.ZipFile(target) as archive:
        names = archive.namelist()
        archive.extractall(tmp_path / "unpacked" / "sph2vdb_ext")
    assert "blender_manifest.toml" in names and "__init__.py" in names
    assert not [n for n in names if n.endswith((".pyc", ".so", ".pyd")) or "__pycache__" in n]
    assert "build.py" not in names
    manifest = build.read_manifest(tmp_path / "unpacked" / "sph2vdb_ext")
    assert manifest["id"] == "sph2vdb" and manifest["schema_version"] == "1.0.0"
    assert manifest["blender_version_min"] == "4.2.0" and "files" in manifest["permissions"]
    # Importable under another package name: only relative imports inside.
    sys.path.insert(0, str(tmp_path / "unpacked"))
    try:
        import importlib

        ext = importlib.import_module("sph2vdb_ext")
        bpy.ops.wm.read_factory_settings(use_empty=True)
        ext.register()
        assert hasattr(bpy.ops.sph2vdb, "import_simulation")
        ext.unregister()
    finally:
        sys.path.remove(str(tmp_path / "unpacked"))
        for key in [k for k in sys.modules if k.split(".")[0] == "sph2vdb_ext"]:
            del sys.modules[key]


def test_build_command_line(tmp_path):
    import subprocess

    out = subprocess.run(
        [sys.executable, "-m", "blender_addon.build", "-o", str(tmp_path)],
        cwd=REPO,
        capture_output=True,
        text=True,
        check=True,
    )
    assert Path(out.stdout.strip()).is_file()


# --------------------------------------------------------------------------------------------
# import


def test_import_creates_volume_surface_foam_nodes_and_materials(addon, seq):
    handlers = len(bpy.app.handlers.frame_change_pre) + len(bpy.app.handlers.frame_change_post)
    made = importer.import_simulation(seq.folder, name="Sim")
    assert set(made) == set(importer.RESULT_KEYS)
    vol_obj = made["volume"]
    vol = vol_obj.data
    assert vol_obj.name == "Sim Volume" and vol_obj.type == "VOLUME" and vol_obj.hide_render
    assert vol.is_sequence and vol.frame_duration == 5
    assert (vol.frame_start, vol.frame_offset) == (1, 0)
    assert vol.sequence_mode == "CLIP"
    assert vol.velocity_grid == "velocity" and vol.velocity_unit == "SECOND"
    assert vol.render.precision == "FULL"
    assert made["frames"] == [1, 2, 3, 4, 5] and made["warnings"] == VERSION_WARNINGS

    surface = made["surface"]
    assert surface.name == "Sim Surface" and surface.parent == vol_obj
    mod = surface.modifiers[importer.SURFACE_MODIFIER]
    if LEGACY:
        assert mod.type == "VOLUME_TO_MESH" and mod.object == vol_obj
    else:
        assert mod.node_group.name == nodes.SURFACE_GROUP
        kinds = {n.bl_idname for n in mod.node_group.nodes}
        assert {
            "GeometryNodeGetNamedGrid",
            "GeometryNodeGridToMesh",
            "GeometryNodeSampleGrid",
            "GeometryNodeStoreNamedAttribute",
        } <= kinds
    assert surface.active_material.name == "Sim Water"
    assert made["materials"]["water"].node_tree.nodes["Water BSDF"].inputs[
        "IOR"
    ].default_value == pytest.approx(1.333)
    for kind in ("foam", "spray", "bubbles"):
        obj = made[kind]
        assert obj.name == f"Sim {kind.capitalize()}"
        assert obj.modifiers["SPH2VDB Diffuse"].node_group.name == nodes.DIFFUSE_GROUP
        assert obj.active_material.name == f"Sim {kind.capitalize()}"
        assert obj.sph2vdb.role == kind.upper() and obj.sph2vdb.root == vol_obj
    assert made["camera"] is bpy.context.scene.camera
    assert made["backdrop"].active_material is not None
    assert bpy.context.scene.world.name == "SPH2VDB Sky"
    assert bpy.context.scene.world.node_tree.nodes["Sky"].bl_idname == "ShaderNodeTexSky"
    scene = bpy.context.scene
    assert (scene.frame_start, scene.frame_end) == (1, 5)
    assert scene.render.use_motion_blur
    assert scene.render.motion_blur_shutter == pytest.approx(importer.SHUTTER)
    assert scene.render.engine == "CYCLES"
    # light totally reflected inside the water is a glossy bounce: as many as through glass
    assert scene.cycles.glossy_bounces >= scene.cycles.transmission_bounces
    # Grids of the shown file.
    bpy.context.scene.frame_set(2)
    data = vol_obj.evaluated_get(bpy.context.evaluated_depsgraph_get()).data
    data.grids.load()
    assert {"surface", "density", "velocity", "pressure"} <= {g.name for g in data.grids}
    # Native sequences: no frame-change handler was added.
    after = len(bpy.app.handlers.frame_change_pre) + len(bpy.app.handlers.frame_change_post)
    assert after == handlers


def test_scene_frame_n_shows_file_n(addon, seq):
    made = importer.import_simulation(seq.folder, camera=False, backdrop=False, foam=False)
    vol = made["volume"]
    for frame in (1, 3, 5):
        assert shown_file(vol, frame) == f"fluid_{frame:04d}.vdb"
        assert importer.file_of_frame(vol, frame) == frame
        assert importer.frame_of_file(vol, frame) == frame
        # The surface is file N's sphere: its centre moves with N.
        pos, _, _ = evaluated_mesh(made["surface"], frame)
        centre = 0.5 * (pos.min(axis=0) + pos.max(axis=0))
        assert centre == pytest.approx(seq.center(frame), abs=seq.voxel)
    assert shown_file(vol, 0) == "" and shown_file(vol, 6) == ""


def test_frame_offset_shifts_the_sequence(addon, seq):
    made = importer.import_simulation(seq.folder, frame_offset=10, camera=False, foam=False)
    vol = made["volume"]
    assert shown_file(vol, 13) == "fluid_0003.vdb"
    assert shown_file(vol, 3) == ""
    assert (bpy.context.scene.frame_start, bpy.context.scene.frame_end) == (11, 15)


def test_surface_matches_level_set_and_carries_velocity(addon, seq):
    made = importer.import_simulation(seq.folder, camera=False, backdrop=False, foam=False)
    for frame in (2, 4):
        pos, attrs, _ = evaluated_mesh(made["surface"], frame)
        assert len(pos) > 100
        centre, r = seq.center(frame), seq.radius
        assert pos.min(axis=0) == pytest.approx(centre - r, abs=seq.voxel)
        assert pos.max(axis=0) == pytest.approx(centre + r, abs=seq.voxel)
        if LEGACY:  # Volume to Mesh writes no velocity
            assert "velocity" not in attrs and made["warnings"] == VERSION_WARNINGS
            continue
        vel = attrs["velocity"]
        assert np.all(np.linalg.norm(vel, axis=1) > 0)
        assert vel.mean(axis=0) == pytest.approx(seq.velocity, abs=0.05)


def test_foam_spray_bubbles_are_separate_points_with_radius_and_velocity(addon, seq):
    from helpers.blender_fixtures import diffuse_points as expected_points

    made = one_point_per_particle(
        importer.import_simulation(seq.folder, camera=False, backdrop=False, foam_scale=1.0)
    )
    for kind, type_value in (("spray", 0), ("foam", 1), ("bubbles", 2)):
        for frame in (2, 5):
            pos, attrs = points_of(made[kind], frame)
            want = expected_points(seq.center(frame), seq.radius, seq.velocity, seed=frame)
            want = want[want["type"] == type_value]
            assert len(pos) == len(want)
            assert np.all(attrs["type"] == type_value)
            assert attrs["radius"] == pytest.approx(want["radius"], rel=1e-5)
            assert attrs["velocity"] == pytest.approx(
                np.tile(seq.velocity, (len(want), 1)), abs=1e-4
            )
            assert np.sort(pos[:, 0]) == pytest.approx(np.sort(want["x"]), abs=1e-5)


def test_an_empty_foam_frame_gives_no_points_and_spares_the_others(addon, tmp_path):
    """A diffuse file without vertices (Blender 4.5's Import PLY reports an error) is no foam."""
    from helpers.blender_fixtures import PLY_DTYPE, write_ply

    info = make_sequence(tmp_path / "quiet", frames=range(1, 4))
    write_ply(info.folder / "diffuse_0002.ply", np.zeros(0, dtype=PLY_DTYPE))
    made = one_point_per_particle(
        importer.import_simulation(info.folder, camera=False, backdrop=False)
    )
    for frame, count in ((1, 10), (2, 0), (3, 10)):
        pos, _ = points_of(made["foam"], frame)
        assert len(pos) == count


def test_foam_scale_sets_the_render_radius(addon, seq):
    from helpers.blender_fixtures import diffuse_points as expected_points

    made = one_point_per_particle(
        importer.import_simulation(seq.folder, camera=False, backdrop=False)
    )
    pos, attrs = points_of(made["foam"], 2)
    want = expected_points(seq.center(2), seq.radius, seq.velocity, seed=2)
    want = want[want["type"] == 1]
    assert np.sort(attrs["radius"]) == pytest.approx(
        np.sort(want["radius"]) * importer.FOAM_SCALE, rel=1e-5
    )
    with pytest.raises(importer.SimulationImportError, match="foam_scale"):
        importer.import_simulation(seq.folder, foam_scale=0.0)


def test_foam_follows_the_volume_sequence_settings(addon, seq):
    made = one_point_per_particle(
        importer.import_simulation(seq.folder, camera=False, backdrop=False)
    )
    vol, foam = made["volume"], made["foam"]
    # Hold (EXTEND) the last file after the end, shifted by 2 frames.
    vol.data.frame_start = 3
    vol.data.sequence_mode = "EXTEND"
    for frame in (1, 4, 9):
        number = importer.file_of_frame(vol, frame)
        assert shown_file(vol, frame) == f"fluid_{number:04d}.vdb"
        pos, _ = points_of(foam, frame)
        want = diffuse_points(seq.center(number), seq.radius, seq.velocity, seed=number)
        want = want[want["type"] == 1]
        assert np.sort(pos[:, 0]) == pytest.approx(np.sort(want["x"]), abs=1e-5)
    vol.data.sequence_mode = "PING_PONG"
    vol.data.frame_start = 1
    for frame in (6, 8, 10):
        number = importer.file_of_frame(vol, frame)
        assert shown_file(vol, frame) == f"fluid_{number:04d}.vdb"
        pos, _ = points_of(foam, frame)
        want = diffuse_points(seq.center(number), seq.radius, seq.velocity, seed=number)
        assert np.sort(pos[:, 0]) == pytest.approx(np.sort(want[want["type"] == 1]["x"]), abs=1e-5)


def test_science_and_foam_volumes_share_the_sequence(addon, tmp_path):
    info = make_sequence(tmp_path / "foamy", frames=range(1, 4), foam_grids=True, diffuse=False)
    made = importer.import_simulation(
        info.folder, science_grid="pressure", foam_volume=True, camera=False, backdrop=False
    )
    sci, fog, vol = made["science"], made["foam_volume"], made["volume"]
    assert sci.data == vol.data and fog.data == vol.data
    assert not sci.hide_render and sci.material_slots[0].link == "OBJECT"
    sci_mat = made["materials"]["science"]
    assert sci_mat.node_tree.nodes["Value"].attribute_name == "pressure"
    lo, hi = (
        sci_mat.node_tree.nodes["Value Range"].inputs[k].default_value
        for k in ("From Min", "From Max")
    )
    assert 0.0 <= lo < hi and hi > info.radius  # the fixture's pressure rises with height
    fog_mat = made["materials"]["foam_volume"]
    names = {
        n.attribute_name for n in fog_mat.node_tree.nodes if n.bl_idname == "ShaderNodeAttribute"
    }
    assert names == {"foam", "spray", "bubble"}
    assert made["foam"] is None  # no diffuse PLY files in this folder


def test_speed_sets_fps_and_velocity_scale(addon, seq):
    made = importer.import_simulation(seq.folder, speed=0.5, camera=False, foam=False)
    render = bpy.context.scene.render
    assert render.fps / render.fps_base == pytest.approx(12.0)
    # One file per frame at half speed: blur covers the motion of half a file step per frame.
    assert made["volume"].data.velocity_scale == pytest.approx(0.5)


def test_surface_mesher_of_this_blender(addon, seq):
    """Grid nodes from 5.0 (with velocity); the Volume to Mesh modifier on 4.x, with a warning."""
    assert LEGACY == (bpy.app.version < (5, 0, 0))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        made = importer.import_simulation(seq.folder, camera=False, backdrop=False, foam=False)
    warned = [str(w.message) for w in caught if issubclass(w.category, importer.SequenceWarning)]
    assert warned == made["warnings"] == VERSION_WARNINGS
    mod = made["surface"].modifiers[importer.SURFACE_MODIFIER]
    if LEGACY:
        assert mod.type == "VOLUME_TO_MESH" and mod.object == made["volume"]
        assert mod.grid_name == "surface"
    else:
        assert mod.type == "NODES" and mod.node_group.name == nodes.SURFACE_GROUP
    pos, attrs, _ = evaluated_mesh(made["surface"], 3)
    assert len(pos) > 100
    assert pos.min(axis=0) == pytest.approx(seq.center(3) - seq.radius, abs=seq.voxel)
    assert pos.max(axis=0) == pytest.approx(seq.center(3) + seq.radius, abs=seq.voxel)
    assert ("velocity" in attrs) == (not LEGACY)


# --------------------------------------------------------------------------------------------
# renders


def test_render_shows_water_where_the_fluid_projects(addon, seq, tmp_path):
    # Murky water: clear water refracting the horizon can look like the sky behind it.
    made = importer.import_simulation(seq.folder, backdrop=False, foam=False, material="murky")
    bpy.context.scene.render.use_motion_blur = False
    bpy.context.scene.frame_set(3)
    with_fluid = render(tmp_path, "fluid")
    made["surface"].hide_render = True
    background = render(tmp_path, "background")
    made["surface"].hide_render = False
    diff = np.abs(with_fluid - background)[..., :3].sum(axis=-1)
    mask = projected_mask(made["surface"], 3)
    inner = mask & ~grow(~mask, 1)
    outer = ~grow(mask, 2)
    assert inner.sum() > 50 and outer.sum() > 1000
    assert np.mean(diff[inner] > 0.02) > 0.9
    assert np.mean(diff[outer] < 0.01) > 0.99


def test_motion_blur_changes_the_render(addon, tmp_path):
    info = make_sequence(tmp_path / "fast", frames=range(1, 4), step=(0.3, 0.0, 0.0), diffuse=False)
    made = importer.import_simulation(info.folder, backdrop=False, foam=False, shutter=1.0)
    scene = bpy.context.scene
    scene.frame_set(2)
    scene.render.use_motion_blur = False
    sharp = render(tmp_path, "sharp")
    scene.render.use_motion_blur = True
    blurred = render(tmp_path, "blurred")
    diff = np.abs(sharp - blurred)[..., :3].sum(axis=-1)
    if LEGACY:  # Blender 4.x: a Volume to Mesh surface has no velocity, so it is not blurred
        assert made["warnings"] == VERSION_WARNINGS and diff.max() < 0.05
        return
    assert (diff > 0.05).sum() > 20
    # The blur is along the motion (x): the blurred silhouette is wider than the mask.
    mask = projected_mask(made["surface"], 2)
    assert diff[grow(mask, 3) & ~mask].sum() > 0.5


# --------------------------------------------------------------------------------------------
# bad input


def test_folder_without_vdb_files_is_refused(addon, tmp_path):
    with pytest.raises(SimulationImportError, match="no numbered .vdb files") as err:
        importer.import_simulation(tmp_path)
    assert "\n" not in str(err.value)
    with pytest.raises(RuntimeError, match="no numbered .vdb files"):
        bpy.ops.sph2vdb.import_simulation(filepath=str(tmp_path) + "/", directory=str(tmp_path))
    assert not bpy.data.objects


def test_vdb_without_surface_grid_is_refused(addon, tmp_path):
    info = make_sequence(tmp_path / "nosurf", frames=[1, 2], surface=False, diffuse=False)
    with pytest.raises(SimulationImportError, match="no 'surface' grid"):
        importer.import_simulation(info.folder)
    assert not bpy.data.objects


def test_gaps_warn_and_hold_the_previous_file(addon, tmp_path):
    info = make_sequence(tmp_path / "gappy", frames=[1, 2, 4, 5], diffuse=False)
    with pytest.warns(importer.SequenceWarning, match="missing frame"):
        made = importer.import_simulation(info.folder, camera=False, backdrop=False)
    assert any("1 missing frame(s) (3)" in w for w in made["warnings"])
    vol = made["volume"]
    # Frame 3 holds file 2; frames 4 and 5 still show their own files.
    for frame, number in ((2, 2), (3, 2), (4, 4), (5, 5)):
        pos, _, _ = evaluated_mesh(made["surface"], frame)
        centre = 0.5 * (pos.min(axis=0) + pos.max(axis=0))
        assert centre == pytest.approx(info.center(number), abs=info.voxel), frame
    assert shown_file(vol, 4) == "fluid_0004.vdb"
    # The real files' folder gained no fake frames.
    assert sorted(p.name for p in info.folder.glob("fluid_*.vdb")) == [
        "fluid_0001.vdb",
        "fluid_0002.vdb",
        "fluid_0004.vdb",
        "fluid_0005.vdb",
    ]


def test_foam_holds_the_previous_file_across_a_gap(addon, tmp_path):
    info = make_sequence(tmp_path / "gappy", frames=[1, 2, 4, 5])
    with pytest.warns(importer.SequenceWarning, match="missing frame"):
        made = one_point_per_particle(
            importer.import_simulation(info.folder, camera=False, backdrop=False)
        )
    # Frame 3 shows file 2's foam, as the fluid does; frames 4 and 5 their own.
    for frame, number in ((2, 2), (3, 2), (4, 4), (5, 5)):
        pos, _ = points_of(made["foam"], frame)
        want = diffuse_points(info.center(number), info.radius, info.velocity, seed=number)
        want = want[want["type"] == 1]
        assert len(pos) == len(want), frame
        assert np.sort(pos[:, 0]) == pytest.approx(np.sort(want["x"]), abs=1e-5), frame
    # The real files' folder gained no fake foam files.
    assert sorted(p.name for p in info.folder.glob("diffuse_*.ply")) == [
        "diffuse_0001.ply",
        "diffuse_0002.ply",
        "diffuse_0004.ply",
        "diffuse_0005.ply",
    ]


def test_a_sparse_folder_is_not_held_link_by_link_and_shows_its_own_files(addon, tmp_path):
    info = make_sequence(tmp_path / "sparse", frames=[4, 100_000], step=(1e-5, 0.0, 0.0))
    with pytest.warns(importer.SequenceWarning, match="not held"):
        made = one_point_per_particle(
            importer.import_simulation(info.folder, camera=False, backdrop=False)
        )
    assert (
        "99,995 missing frame(s) (5, 6, 7, 8, 9 ...): more than 20,000 frames from the first "
        "file to the last, so they are not held and show no water" in made["warnings"]
    )
    assert not (info.folder / ".sph2vdb_hold").exists()  # not 99,997 links
    for number in (4, 100_000):  # each file's own frame shows that file, fluid and foam
        pos, _, _ = evaluated_mesh(made["surface"], number)
        centre = 0.5 * (pos.min(axis=0) + pos.max(axis=0))
        assert centre == pytest.approx(info.center(number), abs=info.voxel), number
        pos, _ = points_of(made["foam"], number)
        want = diffuse_points(info.center(number), info.radius, info.velocity, seed=number)
        assert np.sort(pos[:, 0]) == pytest.approx(
            np.sort(want[want["type"] == 1]["x"]), abs=1e-5
        ), number
    assert sorted(p.name for p in info.folder.iterdir() if p.name.startswith(".")) == []


def test_missing_hdri_is_a_clear_error_and_changes_nothing(addon, seq, tmp_path):
    with pytest.raises(MissingFileError, match="HDRI file not found"):
        importer.import_simulation(seq.folder, hdri=str(tmp_path / "nope.exr"))
    assert not bpy.data.objects
    assert bpy.context.scene.world is None or "SPH2VDB" not in bpy.context.scene.world.name
    with pytest.raises(RuntimeError, match="HDRI file not found"):
        bpy.ops.sph2vdb.import_simulation(
            filepath=str(seq.files[0]), lighting="hdri", hdri=str(tmp_path / "nope.exr")
        )


def test_bad_options_are_refused(addon, seq):
    with pytest.raises(SimulationImportError, match="unknown material"):
        importer.import_simulation(seq.folder, material="lava")
    with pytest.raises(SimulationImportError, match="no grid 'temperature'"):
        importer.import_simulation(seq.folder, science_grid="temperature")


# --------------------------------------------------------------------------------------------
# background jobs


def _script(tmp_path, body):
    path = tmp_path / "child.py"
    path.write_text(textwrap.dedent(body))
    return [sys.executable, str(path)]


def test_progress_parser():
    assert jobs.parse_progress("[ 3/12] #####--  25%  frame 3 ok") == pytest.approx(0.25)
    assert jobs.parse_progress("[12/12] ####### 100%") == 1.0
    assert jobs.parse_progress("meshing 40%") == pytest.approx(0.4)
    assert jobs.parse_progress("dp 0.02 m (case file), voxel 0.01 m") is None


def test_job_runs_a_child_and_reads_its_progress(tmp_path):
    args = _script(
        tmp_path,
        """
        import sys, time
        for i in range(1, 6):
            print(f"[{i}/5] {'#' * i}  {i * 20}%  frame {i} ok", file=sys.stderr, flush=True)
            time.sleep(0.02)
        print("5 frames written")
    """,
    )
    job = jobs.Job(args, label="fake").start()
    seen = []
    while job.poll():
        seen.append(job.fraction)
    assert job.returncode == 0 and job.fraction == 1.0
    assert job.last_line == "5 frames written"
    assert seen == sorted(seen)


def test_job_failure_and_cancel(tmp_path):
    failing = _script(
        tmp_path,
        """
        import sys
        print("[1/3] ok")
        print("sph2vdb: error: frame 2 is truncated", file=sys.stderr)
        sys.exit(2)
    """,
    )
    job = jobs.Job(failing, label="convert").start()
    job.wait(timeout=30)
    assert job.returncode == 2
    assert job.error_message() == "sph2vdb: error: frame 2 is truncated"
    sleeper = jobs.Job([sys.executable, "-c", "import time; time.sleep(60)"]).start()
    sleeper.cancel(timeout=5)
    sleeper.wait(timeout=10)
    assert sleeper.cancelled and sleeper.returncode != 0
    with pytest.raises(jobs.JobError, match="cannot start"):
        jobs.Job([str(tmp_path / "no-such-program")]).start()


def test_command_discovery_and_arguments(tmp_path):
    class Prefs:
        python = ""
        command = str(tmp_path / "missing")

    with pytest.raises(jobs.JobError, match="not found"):
        jobs.sph2vdb_command(Prefs())
    Prefs.command, Prefs.python = "", sys.executable
    assert jobs.sph2vdb_command(Prefs()) == [sys.executable, "-m", "sph2vdb"]
    assert jobs.sph2vdb_command(None)  # found on PATH, beside this Python, or importable
    assert jobs.convert_args("d/Part_*.bi4", "out", voxel_size=0.01) == [
        "convert",
        "d/Part_*.bi4",
        "-o",
        "out",
        "--voxel-size",
        "0.01",
    ]
    assert jobs.sequence_glob(Path("/d/Part_0014.bi4")) == str(Path("/d/Part_*.bi4"))
    assert jobs.sequence_glob("/d/run2_0007.bgeo.gz") == str(Path("/d/run2_*.bgeo.gz"))


def test_foam_job_follows_the_panel_settings(addon, tmp_path):
    from sph2vdb.foam import FoamSettings
    from sph2vdb.pipeline.foam import _job_settings

    def settings_of(job):  # what the converter's side makes of the job
        return FoamSettings.from_preset(job["preset"], **_job_settings(job["settings"]))

    bpy.ops.mesh.primitive_cube_add()
    foam = bpy.context.object.sph2vdb.foam
    job = jobs.foam_job("p/*.bi4", "out", foam)
    assert (job["task"], job["input"], job["output"]) == ("foam", "p/*.bi4", "out")
    assert job["preset"] is None and job["settings"] == {"thresholds": "auto"}
    assert settings_of(job) == FoamSettings()
    foam.auto_thresholds = False
    foam.preset = "violent"
    foam.k_ta = 80.0
    foam.lifetime_max = 6.0
    job = jobs.foam_job("p/*.bi4", "out", foam)
    assert job["preset"] == "violent"
    assert settings_of(job) == FoamSettings.from_preset(
        "violent", thresholds="explicit", trapped_air=(5, 20), wave_crest=(2, 8),
        kinetic=(5, 50), k_ta=80, lifetime_min=1, lifetime_max=6)  # fmt: skip
    assert "k_wc" not in job["settings"]
    args = jobs.foam_args("p/*.bi4", str(tmp_path / "out"), foam)
    assert args[0] == "job" and json.loads(Path(args[1]).read_text()) == job | {
        "output": str(tmp_path / "out")
    }
    # The particle files a converted folder came from, from its manifest's sources.
    (tmp_path / "data").mkdir()
    for n in (3, 4):
        (tmp_path / "data" / f"Part_{n:04d}.bi4").write_bytes(b"")
    manifest = {
        "frames": [
            {"number": 3, "source": "data/Part_0003.bi4"},
            {"number": 4, "source": "data/Part_0004.bi4"},
        ]
    }
    found = jobs.particle_source(str(tmp_path / "out"), manifest)
    assert found == str((tmp_path / "data" / "Part_*.bi4").resolve())
    assert jobs.particle_source(str(tmp_path), {"frames": [{"source": "gone.vtk"}]}) is None


def test_generate_foam_operator_runs_a_child_and_loads_the_points(addon, tmp_path, monkeypatch):
    info = make_sequence(tmp_path / "nofoam", frames=range(1, 4), diffuse=False)
    made = importer.import_simulation(info.folder, camera=False, backdrop=False)
    assert made["foam"] is None
    # A stand-in for ``sph2vdb job``: reads the foam job, writes diffuse PLYs, reports progress.
    child = tmp_path / "fake_foam.py"
    child.write_text(
        textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {str(REPO / "tests")!r})
        from pathlib import Path
        from helpers.blender_fixtures import diffuse_points, write_ply
        import numpy as np
        import json
        assert sys.argv[1] == "job", sys.argv
        job = json.loads(Path(sys.argv[2]).read_text())
        assert job["task"] == "foam" and job["input"] == "particles_*.vtk", job
        folder = Path(job["output"])
        for i, n in enumerate((1, 2, 3), 1):
            centre = np.array({list(info.start)}) + np.array({list(info.step)}) * n
            write_ply(folder / f"diffuse_{{n:04d}}.ply",
                      diffuse_points(centre, {info.radius}, {list(info.velocity)}, seed=n))
            print(f"[{{i}}/3] frame {{n}} ok", flush=True)
    """)
    )
    monkeypatch.setattr(jobs, "sph2vdb_command", lambda prefs=None: [sys.executable, str(child)])
    made["volume"].sph2vdb.foam.particles = "particles_*.vtk"
    with bpy.context.temp_override(object=made["surface"]):
        assert bpy.ops.sph2vdb.generate_foam() == {"FINISHED"}
    foam = next(c for c in made["volume"].children if c.sph2vdb.role == "FOAM")
    pos, attrs = points_of(foam, 2)
    per_particle = foam_points.points_per_particle("foam")
    assert len(pos) == 10 * per_particle and np.all(attrs["type"] == 1)
    status = bpy.context.window_manager.sph2vdb_job
    assert not status.running and status.progress == 1.0


def test_import_operator_converts_particle_files_with_the_real_converter(addon, tmp_path):
    data = REPO / "samples" / "dambreak_box" / "data"
    particle_file = sorted(data.glob("Part_*.bi4"))[0]
    out = tmp_path / "converted"
    result = bpy.ops.sph2vdb.import_simulation(
        filepath=str(particle_file), output=str(out), voxel_size=0.02, generate_foam=True
    )
    assert result == {"FINISHED"}
    assert (out / "manifest.json").is_file()
    assert len(list(out.glob("diffuse_0*.ply"))) == len(list(data.glob("Part_*.bi4")))
    surface = bpy.context.view_layer.objects.active
    assert surface.sph2vdb.role == "SURFACE"
    root = surface.sph2vdb.root
    first = int(sorted(out.glob("fluid_*.vdb"))[0].stem.split("_")[1])
    assert shown_file(root, first) == f"fluid_{first:04d}.vdb"
    pos, attrs, _ = evaluated_mesh(surface, first)
    assert len(pos) > 100
    assert LEGACY or np.abs(attrs["velocity"]).max() > 0.1  # no velocity from Volume to Mesh
    # The manifest's 0.04 s steps at 24 fps: blur scaled to the motion between frames.
    assert root.data.velocity_scale == pytest.approx(0.04 * 24, rel=0.01)
    # Convert, then foam, then import: the foam objects came with it.
    roles = {c.sph2vdb.role for c in root.children}
    assert {"FOAM", "SPRAY", "BUBBLES"} <= roles


def test_modal_job_updates_progress_and_finishes(addon, tmp_path, monkeypatch):
    """The interactive path: timer events poll the child and update the status bar."""
    child = _script(
        tmp_path,
        """
        import time
        for i in range(1, 4):
            print(f"[{i}/3] frame {i} ok", flush=True)
            time.sleep(0.05)
    """,
    )
    monkeypatch.setattr(jobs, "sph2vdb_command", lambda prefs=None: child[:1])

    class Runner(operators._JobRunner):
        reports = []
        finished = False

        def report(self, kind, message):
            self.reports.append((kind, message))

        @staticmethod
        def can_run_modal(context):
            return True

        def add_modal_handler(self, context):
            pass

        def job_finished(self, context, job):
            self.finished = True
            return {"FINISHED"}

    class Event:
        def __init__(self, kind):
            self.type = kind

    runner = Runner()
    context = bpy.context
    assert runner.start_job(context, child[1:], "fake convert") == {"RUNNING_MODAL"}
    seen = []
    state = {"PASS_THROUGH"}
    for _ in range(500):
        state = runner.modal(context, Event("TIMER"))
        seen.append(context.window_manager.sph2vdb_job.progress)
        if state != {"PASS_THROUGH"}:
            break
        time.sleep(0.01)
    assert state == {"FINISHED"} and runner.finished
    assert seen == sorted(seen) and seen[-1] == 1.0
    assert operators._active["job"] is None
    # The status bar's cancel button stops a running child.
    sleeper = _script(tmp_path, "import time; time.sleep(30)\n")
    runner = Runner()
    assert runner.start_job(context, sleeper[1:], "sleeper") == {"RUNNING_MODAL"}
    from blender_addon import panels

    drawn = []
    panels.draw_status(SimpleNamespace(layout=_Layout(drawn)), context)
    assert drawn == ["progress", "sph2vdb.cancel_job"]
    assert bpy.ops.sph2vdb.cancel_job() == {"FINISHED"}
    for _ in range(500):
        state = runner.modal(context, Event("TIMER"))
        if state != {"PASS_THROUGH"}:
            break
        time.sleep(0.01)
    assert state == {"CANCELLED"}
    assert ("WARNING", "sleeper cancelled") in [(next(iter(k)), m) for k, m in runner.reports]


# --------------------------------------------------------------------------------------------
# panels (drawn into a recording layout: there is no UI headless)


class _Layout:
    """Accepts the UILayout calls the panels make and checks every property they name."""

    def __init__(self, log):
        self.log = log
        self.use_property_split = False
        self.active = self.enabled = True

    def prop(self, data, name, **kwargs):
        if name.startswith('["'):
            assert name[2:-2] in data.keys(), name
        else:
            assert name in data.bl_rna.properties, name
        self.log.append(name)

    def operator(self, idname, **kwargs):
        module, name = idname.split(".")
        assert hasattr(getattr(bpy.ops, module), name), idname
        self.log.append(idname)
        return type("Props", (), {})()

    def label(self, **kwargs):
        self.log.append(kwargs.get("text", ""))

    def progress(self, **kwargs):
        self.log.append("progress")

    def row(self, **kwargs):
        return self

    column = box = row


def test_fluid_panels_draw_the_sequence_water_motion_and_foam_settings(addon, seq):
    from blender_addon import panels

    made = importer.import_simulation(seq.folder, camera=False, backdrop=False)
    context = SimpleNamespace(
        object=made["surface"], scene=bpy.context.scene, window_manager=bpy.context.window_manager
    )
    assert panels.SPH2VDB_PT_fluid.poll(context)
    assert not panels.SPH2VDB_PT_fluid.poll(SimpleNamespace(object=None))
    drawn = []
    for panel in panels.CLASSES[:-1]:
        holder = SimpleNamespace(layout=_Layout(drawn))
        panel.draw(holder, context)
        if hasattr(panel, "draw_header"):
            panel.draw_header(holder, context)
    for name in (
        "frame_start",
        "frame_offset",
        "sequence_mode",
        "water_preset",
        "refraction",
        "default_value",  # the water material's Sun Glint
        "motion_blur_shutter",
        "auto_thresholds",
        "sph2vdb.generate_foam",
    ):
        assert name in drawn
    assert "Frame 1 shows file 1" in drawn


def test_foam_paths_are_formatted_on_4_5_and_5_x(addon, seq):
    """Blender 4.5 and 5.x build the file name with Format String (4.3-4.4 pad and join)."""
    assert nodes.has_format_string() == (bpy.app.version >= (4, 5, 0))
    made = one_point_per_particle(
        importer.import_simulation(seq.folder, camera=False, backdrop=False)
    )
    tree = made["foam"].modifiers["SPH2VDB Diffuse"].node_group
    kinds = {n.bl_idname for n in tree.nodes}
    assert "FunctionNodeFormatString" in kinds and "GeometryNodeStringJoin" not in kinds
    for frame in (1, 4):
        pos, _ = points_of(made["foam"], frame)
        want = diffuse_points(seq.center(frame), seq.radius, seq.velocity, seed=frame)
        assert np.sort(pos[:, 0]) == pytest.approx(np.sort(want[want["type"] == 1]["x"]), abs=1e-5)


def test_generate_foam_with_the_real_generator_on_the_sample(addon, tmp_path):
    data = REPO / "samples" / "dambreak_box" / "data"
    out = tmp_path / "dam"
    job = jobs.Job(
        jobs.sph2vdb_command(None) + jobs.convert_args(str(data), str(out), voxel_size=0.02)
    )
    assert job.start().wait(timeout=300) == 0, job.error_message()
    made = importer.import_simulation(out, camera=False, backdrop=False)
    assert made["foam"] is None
    # The real ``sph2vdb foam``; with Particle Files left empty the particle files are
    # found from the manifest's sources.
    with bpy.context.temp_override(object=made["surface"]):
        assert bpy.ops.sph2vdb.generate_foam() == {"FINISHED"}
    assert sorted(p.name for p in out.glob("diffuse_0*.ply"))[-1] == "diffuse_0021.ply"
    parts = {c.sph2vdb.role: c for c in made["volume"].children}
    counts = sum(len(points_of(parts[k], 18)[0]) for k in ("FOAM", "SPRAY", "BUBBLES"))
    assert counts > 10
    # The rewritten files now hold the foam fog grids, and Blender re-read them.
    bpy.context.scene.frame_set(18)
    data_eval = made["volume"].evaluated_get(bpy.context.evaluated_depsgraph_get()).data
    data_eval.grids.load()
    assert "foam" in {g.name for g in data_eval.grids}


def test_importing_twice_keeps_the_two_fluids_apart(addon, seq):
    first = importer.import_simulation(seq.folder, name="Sim", camera=False, backdrop=False)
    second = importer.import_simulation(seq.folder, name="Sim", camera=False, backdrop=False)
    assert first["volume"] != second["volume"] and first["surface"] != second["surface"]
    assert first["materials"]["water"] != second["materials"]["water"]
    second["volume"].sph2vdb.water_preset = "murky"
    density = first["materials"]["water"].node_tree.nodes["Water Volume"].inputs["Density"]
    assert density.default_value == pytest.approx(materials.WATER_PRESETS["clear"]["density"])
    # Both still mesh their own volume.
    for made in (first, second):
        pos, _, _ = evaluated_mesh(made["surface"], 2)
        assert len(pos) > 100


def test_gaps_in_a_read_only_folder_hold_through_a_temporary_folder(addon, tmp_path, monkeypatch):
    from blender_addon import sequence

    info = make_sequence(tmp_path / "locked", frames=[1, 3], diffuse=False, manifest=False)
    real_fill = sequence._fill

    def refuse_the_output_folder(hold, *args):
        if hold.parent == info.folder:
            raise PermissionError(13, "Permission denied")
        return real_fill(hold, *args)

    monkeypatch.setattr(sequence, "_fill", refuse_the_output_folder)
    with pytest.warns(importer.SequenceWarning):
        made = importer.import_simulation(info.folder, camera=False, backdrop=False)
    assert not (info.folder / sequence.HOLD_FOLDER).exists()
    assert not made["volume"].data.filepath.startswith(str(info.folder))
    pos, _, _ = evaluated_mesh(made["surface"], 2)
    centre = 0.5 * (pos.min(axis=0) + pos.max(axis=0))
    assert centre == pytest.approx(info.center(1), abs=info.voxel)


def _write_tank(folder: Path, lo, hi, obstacle_lo, obstacle_hi) -> Path:
    """``boundary.obj`` with an open-topped tank (5 faces, normals out) and a closed box."""
    lines = ["# test boundary"]
    count = 0
    for name, (a, b), faces in (
        ("tank", (lo, hi), [(1, 3, 7, 5), (1, 5, 6, 2), (7, 3, 4, 8), (5, 7, 8, 6), (1, 2, 4, 3)]),
        (
            "obstacle",
            (obstacle_lo, obstacle_hi),
            [(1, 3, 7, 5), (1, 5, 6, 2), (7, 3, 4, 8), (5, 7, 8, 6), (1, 2, 4, 3), (2, 6, 8, 4)],
        ),
    ):
        lines.append(f"o {name}")
        for x in (a[0], b[0]):
            for y in (a[1], b[1]):
                for z in (a[2], b[2]):
                    lines.append(f"v {x} {y} {z}")
        lines += ["f " + " ".join(str(count + i) for i in face) for face in faces]
        count += 8
    path = folder / "boundary.obj"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def test_boundary_is_imported_with_the_near_walls_cut_away(addon, tmp_path):
    info = make_sequence(tmp_path / "tank", frames=range(1, 3), diffuse=False)
    # Walls twice as high as the water: from the default camera they hide it entirely.
    _write_tank(info.folder, (-0.8, -0.7, 0.0), (1.3, 0.7, 2.4), (-0.7, 0.4, 0.0), (-0.5, 0.6, 0.4))
    scene = bpy.context.scene
    scene.render.resolution_x, scene.render.resolution_y = 64, 48  # the renders' size
    scene.render.resolution_percentage = 100
    made = importer.import_simulation(info.folder, backdrop=False, foam=False, material="murky")
    roles = {obj.name: obj["sph2vdb_role"] for obj in made["boundary"]}
    assert roles == {"tank": "TANK", "obstacle": "BOUNDARY"}
    tank = bpy.data.objects["tank"]
    assert tank.active_material.get("sph2vdb_cutaway")
    assert not bpy.data.objects["obstacle"].active_material.get("sph2vdb_cutaway")
    scene.render.use_motion_blur = False
    scene.frame_set(1)
    mask = projected_mask(made["surface"], 1)
    inner = mask & ~grow(~mask, 1)
    assert inner.sum() > 50

    def water_seen():
        with_fluid = render(tmp_path, "fluid")
        made["surface"].hide_render = True
        without = render(tmp_path, "dry")
        made["surface"].hide_render = False
        return np.mean(np.abs(with_fluid - without)[..., :3].sum(axis=-1)[inner] > 0.02)

    assert water_seen() > 0.6  # through the cut-away near walls (4 samples: noisy)
    assert made["boundary"][0].visible_camera
    full = importer.import_simulation(
        info.folder, name="Full", backdrop=False, foam=False, camera=False, cutaway=False
    )
    assert not any(o.active_material.get("sph2vdb_cutaway") for o in full["boundary"])
    for obj in made["boundary"]:
        obj.hide_render = True
    full["surface"].hide_render = True
    assert water_seen() < 0.2  # the whole tank hides the water


def _glossy_only_world(scene, seen_in_mirrors, lighting):
    """A world that glossy rays see as ``seen_in_mirrors`` and every other ray as ``lighting``."""
    world = bpy.data.worlds.new("Mirror Test World")
    if world.node_tree is None:  # Blender 4.x
        world.use_nodes = True
    tree = world.node_tree
    tree.nodes.clear()
    path = tree.nodes.new("ShaderNodeLightPath")
    mix = tree.nodes.new("ShaderNodeMix")
    mix.data_type = "RGBA"
    sockets = {s.identifier: s for s in mix.inputs}
    sockets["A_Color"].default_value = (*lighting, 1.0)
    sockets["B_Color"].default_value = (*seen_in_mirrors, 1.0)
    tree.links.new(path.outputs["Is Glossy Ray"], sockets["Factor_Float"])
    background = tree.nodes.new("ShaderNodeBackground")
    tree.links.new(
        next(o for o in mix.outputs if o.identifier == "Result_Color"), background.inputs["Color"]
    )
    out = tree.nodes.new("ShaderNodeOutputWorld")
    tree.links.new(background.outputs[0], out.inputs["Surface"])
    scene.world = world


def test_reflections_see_through_the_cut_away_walls_too(addon, tmp_path):
    """A mirror in the tank, facing the camera, shows what lies beyond the cut-away near
    walls, not their inner face: rays reflected (or refracted) inside the tank must not meet
    a wall the camera does not see (its unlit inside darkened the water along it)."""
    from mathutils import Vector

    info = make_sequence(tmp_path / "mirror", frames=range(1, 3), diffuse=False)
    _write_tank(info.folder, (-0.8, -0.7, 0.0), (1.3, 0.7, 2.4), (-0.7, 0.4, 0.0), (-0.5, 0.6, 0.4))
    scene = bpy.context.scene
    scene.render.resolution_x, scene.render.resolution_y = 64, 48
    scene.render.resolution_percentage = 100
    made = importer.import_simulation(info.folder, backdrop=False, foam=False)
    scene.render.use_motion_blur = False
    scene.frame_set(1)
    made["surface"].hide_render = True
    for obj in scene.objects:
        if obj.type == "LIGHT":
            obj.hide_render = True
    # Green only in mirrors, dim grey light otherwise: a wall lit by it is never green.
    _glossy_only_world(scene, (0.0, 1.0, 0.0), (0.2, 0.2, 0.2))
    # A mirror square at the fluid's centre, square to the camera's line of sight, so it
    # sends the camera's rays straight back through the cut-away near wall.
    mesh = bpy.data.meshes.new("Mirror")
    mesh.from_pydata(
        [(-0.3, -0.3, 0), (0.3, -0.3, 0), (0.3, 0.3, 0), (-0.3, 0.3, 0)], [], [(0, 1, 2, 3)]
    )
    mirror = bpy.data.objects.new("Mirror", mesh)
    scene.collection.objects.link(mirror)
    camera = scene.camera.matrix_world.translation
    centre = Vector(info.center(1))
    mirror.location = centre
    mirror.rotation_euler = (camera - centre).to_track_quat("Z", "Y").to_euler()
    glossy = bpy.data.materials.new("Mirror")
    if glossy.node_tree is None:  # Blender 4.x
        glossy.use_nodes = True
    tree = glossy.node_tree
    tree.nodes.clear()
    shader = tree.nodes.new("ShaderNodeBsdfGlossy")
    shader.inputs["Roughness"].default_value = 0.0
    tree.links.new(shader.outputs[0], tree.nodes.new("ShaderNodeOutputMaterial").inputs[0])
    mesh.materials.append(glossy)
    mask = projected_mask(mirror, 1)
    inner = mask & ~grow(~mask, 1)
    assert inner.sum() > 30, inner.sum()
    seen = render(tmp_path, "mirror")[..., :3][inner].mean(axis=0)
    assert seen[1] > 0.5 and seen[1] > 3 * max(seen[0], seen[2]), seen


def test_boundary_can_be_left_out(addon, tmp_path):
    info = make_sequence(tmp_path / "tank", frames=range(1, 2), diffuse=False)
    _write_tank(info.folder, (-0.8, -0.7, 0.0), (1.3, 0.7, 2.4), (-0.7, 0.4, 0.0), (-0.5, 0.6, 0.4))
    made = importer.import_simulation(info.folder, boundary=False, camera=False)
    assert made["boundary"] == [] and "tank" not in bpy.data.objects


def test_motion_blur_keeps_the_smoothing_where_blender_is_safe(addon, seq):
    # 5.0.1 crashed under blur with SDF smoothing, so earlier 5.x imports without it; 5.3 does not.
    assert importer.default_smoothing(False) == importer.SMOOTHING == 2
    assert importer.default_smoothing(True) == (2 if bpy.app.version >= (5, 3, 0) else 0)
    if nodes.has_grid_nodes():
        made = importer.import_simulation(
            seq.folder, camera=False, backdrop=False, foam=False, motion_blur=True
        )
        mod = made["surface"].modifiers[importer.SURFACE_MODIFIER]
        assert nodes.get_modifier_input(mod, "Mean Iterations") == importer.default_smoothing(True)


def test_a_narrow_flume_is_the_tank_once_the_band_is_allowed_for():
    # the wave flume of samples/wave_floating: 0.22 m wide inside its outline, while the
    # fluid's grids reach (3 + 1) voxels of 0.01 m beyond the water on each side: 0.26 m
    from blender_addon import bodies

    flume = ((0.0, 0.0, 0.0), (1.9, 0.22, 0.3))
    fluid = ((0.0, -0.02, 0.0), (1.9, 0.24, 0.2))
    assert not bodies.is_container(*flume, fluid)  # 10 % slack alone: 0.242 m
    assert bodies.is_container(*flume, fluid, band=0.04)
    # the band does not make a post in the water a tank
    post = ((0.9, 0.08, 0.0), (1.0, 0.14, 0.3))
    assert not bodies.is_container(*post, fluid, band=0.04)
