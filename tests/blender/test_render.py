"""``sph2vdb render``: options, bad input, and small Cycles renders through the child process.

Renders are 64x48 with a few samples; each child process loads Blender, so the
Blender tests share module-scoped renders where they can.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest
from helpers.blender_fixtures import grow, make_sequence

from sph2vdb.blender import render as rn
from sph2vdb.blender.job import ERROR_TAG, PROGRESS_TAG, ChildError, run_job
from sph2vdb.cli import render as render_cli
from sph2vdb.errors import InputError, Sph2VdbError

pytestmark = pytest.mark.blender

SIZE = (64, 48)
TINY = ["--resolution", "64x48", "--samples", "1"]  # the cheapest render that runs every step
ALPHA_ONLY = [
    "--frames",
    "3",
    "--resolution",
    "64x48",
    "--samples",
    "4",
    "--transparent",
    "--no-backdrop",
    "--no-foam",
]


def read_png(path) -> np.ndarray:
    """An RGB(A) PNG as floats in 0..1, row 0 at the top."""
    from matplotlib.image import imread

    return np.asarray(imread(str(path)), dtype=np.float64)


def cli(argv: list[str]) -> int:
    """Run ``sph2vdb render`` through its own argument parser and ``run``."""
    parser = argparse.ArgumentParser(prog="sph2vdb render")
    render_cli.add_arguments(parser)
    return render_cli.run(parser.parse_args(argv))


def error_text(capsys) -> str:
    """What the run wrote to stderr, less ``warning:`` lines (Blender 4.x warns of its mesher)."""
    lines = capsys.readouterr().err.strip().splitlines()
    return "\n".join(line for line in lines if not line.startswith("warning:"))


def legacy_blender() -> bool:
    """True on Blender 4.x: the surface comes from Volume to Mesh, without velocity."""
    from blender_addon.nodes import has_grid_nodes

    return not has_grid_nodes()


def exr_layers(path) -> dict:
    """Layer name -> (channel names, pixels (H, W, C)) of a multilayer EXR.

    Blender 5.x writes one part per layer; 4.5 one part whose channels carry the layer names.
    """
    import bpy

    bpy.utils.expose_bundled_modules()
    import OpenImageIO as oiio

    image = oiio.ImageInput.open(str(path))
    assert image is not None, oiio.geterror()
    layers, index = {}, 0
    try:
        while image.seek_subimage(index, 0):
            spec = image.spec()
            assert (spec.width, spec.height) == SIZE
            pixels = np.asarray(image.read_image("float"))
            for layer in dict.fromkeys(c.rpartition(".")[0] for c in spec.channelnames):
                picked = [
                    i for i, c in enumerate(spec.channelnames) if c.rpartition(".")[0] == layer
                ]
                layers[layer] = (tuple(spec.channelnames[i] for i in picked), pixels[..., picked])
            index += 1
    finally:
        image.close()
    return layers


def leftovers(folder: Path) -> list[str]:
    """Temporary files a run may have left: none are allowed."""
    return sorted(p.name for p in folder.rglob("*") if p.name.startswith(".partial-"))


@pytest.fixture(scope="module")
def sphere_seq(tmp_path_factory):
    """A sphere moving 0.5 m a frame in +x at 24 fps (12 m/s), frames 1..5."""
    folder = tmp_path_factory.mktemp("sphere")
    return make_sequence(
        folder, frames=range(1, 6), radius=0.5, step=(0.5, 0.0, 0.0), start=(-1.5, 0.0, 0.6)
    )


@pytest.fixture(scope="module")
def sharp(sphere_seq, tmp_path_factory):
    """Frame 3 without motion blur, its scene saved for the mask test.

    Transparent film, no floor and no foam: alpha is then the fluid's coverage alone.
    """
    out = tmp_path_factory.mktemp("sharp")
    blend = out / "scene.blend"
    assert (
        cli(
            [
                str(sphere_seq.folder),
                "-o",
                str(out),
                *ALPHA_ONLY,
                "--no-motion-blur",
                "--save-blend",
                str(blend),
            ]
        )
        == 0
    )
    return out, blend


# --- options, without Blender ------------------------------------------------------------------


def test_select_frames_keeps_source_numbers():
    # The converter's meaning of --frames: STOP exclusive, step counted in numbers.
    frames = [{"number": n, "file": f"f{n}", "time": None} for n in (0, 10, 20, 30, 40)]
    assert [f["number"] for f in rn.select_frames(frames, "10:40")] == [10, 20, 30]
    assert [f["number"] for f in rn.select_frames(frames, "0:41:20")] == [0, 20, 40]
    assert [f["number"] for f in rn.select_frames(frames, "::20")] == [0, 20, 40]
    assert [f["number"] for f in rn.select_frames(frames, "30")] == [30]
    assert rn.select_frames(frames, "41:50") == []
    with pytest.raises(ValueError):
        rn.select_frames(frames, "1:2:0")


def test_parse_resolution():
    assert rn.parse_resolution("64x48") == {"size": [64, 48]}
    assert rn.parse_resolution("1920X1080") == {"size": [1920, 1080]}
    assert rn.parse_resolution("25%") == {"percentage": 25}
    for bad in ("64", "x48", "0%", "2x2"):
        with pytest.raises(ValueError):
            rn.parse_resolution(bad)


def test_fps_follows_simulation_time():
    frames = [{"number": n, "file": "", "time": 0.04 * n} for n in range(5)]
    assert rn.frames_per_second(frames) == pytest.approx(25.0)
    assert rn.frames_per_second([{"number": 0, "file": "", "time": None}]) == 24.0


def test_frames_from_manifest_and_names(tmp_path):
    info = make_sequence(tmp_path / "m", frames=[3, 5, 9], radius=0.2, diffuse=False)
    listed = rn.list_vdb_frames(info.folder)
    assert [f["number"] for f in listed] == [3, 5, 9]
    assert listed[0]["time"] == pytest.approx(3 / 24)
    (info.folder / "manifest.json").unlink()
    assert [f["number"] for f in rn.list_vdb_frames(info.folder)] == [3, 5, 9]


def test_job_holds_what_the_child_needs(sphere_seq, tmp_path):
    job = rn.render_job(sphere_seq.folder, tmp_path, frames="2:5", resolution="50%", video=True)
    assert [f["number"] for f in job["frames"]] == [2, 3, 4]
    assert job["sequence"] == [1, 2, 3, 4, 5]
    assert job["render"]["resolution"] == {"percentage": 50}
    assert job["output"]["video"].endswith("animation.mp4")
    assert job["output"]["fps"] == pytest.approx(24.0)
    # The tank and obstacles come in by default, the near walls cut away; add-on defaults.
    assert job["scene"]["boundary"] and job["scene"]["cutaway"]
    assert job["scene"]["foam_scale"] is None and job["scene"]["smoothing"] is None
    job = rn.render_job(
        sphere_seq.folder, tmp_path, boundary=False, cutaway=False, foam_scale=4.0, smoothing=0
    )
    assert not job["scene"]["boundary"] and not job["scene"]["cutaway"]
    assert (job["scene"]["foam_scale"], job["scene"]["smoothing"]) == (4.0, 0)
    with pytest.raises(rn.Sph2VdbError, match="foam scale"):
        rn.render_job(sphere_seq.folder, tmp_path, foam_scale=0.0)


def test_quality_sets_samples_bounces_and_whitewater_points(sphere_seq, tmp_path, capsys):
    final = rn.render_job(sphere_seq.folder, tmp_path)
    preview = rn.render_job(sphere_seq.folder, tmp_path, quality="preview")
    assert final["render"]["quality"] == rn.DEFAULT_QUALITY == "final"
    for job, name in ((final, "final"), (preview, "preview")):
        want = rn.QUALITIES[name]
        assert job["render"]["samples"] == want["samples"]
        assert job["render"]["bounces"] == want["bounces"]
        # total internal reflection in the water is a glossy bounce: as many as through glass
        assert job["render"]["glossy_bounces"] == job["render"]["transmission_bounces"]
        assert job["scene"]["foam_density"] == want["foam_density"]
    # the preview is the cheaper one on every count
    assert preview["render"]["samples"] < final["render"]["samples"]
    assert preview["render"]["bounces"] < final["render"]["bounces"]
    assert preview["scene"]["foam_density"] < final["scene"]["foam_density"]
    # explicit samples win over the quality's
    assert (
        rn.render_job(sphere_seq.folder, tmp_path, quality="preview", samples=5)["render"][
            "samples"
        ]
        == 5
    )
    with pytest.raises(rn.Sph2VdbError, match="unknown quality 'draft'"):
        rn.render_job(sphere_seq.folder, tmp_path, quality="draft")
    out = tmp_path / "frames"
    with pytest.raises(SystemExit) as exit_info:
        cli([str(sphere_seq.folder), "-o", str(out), "--quality", "draft"])
    assert exit_info.value.code == 2 and "--quality" in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.parametrize(
    "case",
    [
        "empty folder",
        "missing folder",
        "missing blend",
        "missing hdri",
        "missing plate",
        "no frame in range",
    ],
)
def test_bad_input_fails_before_blender(case, sphere_seq, tmp_path, capsys):
    folder, extra = str(sphere_seq.folder), []
    if case == "empty folder":
        folder = str(tmp_path)
    elif case == "missing folder":
        folder = str(tmp_path / "nowhere")
    elif case == "missing blend":
        extra = ["--blend", str(tmp_path / "scene.blend")]
    elif case == "missing hdri":
        extra = ["--hdri", str(tmp_path / "sky.hdr")]
    elif case == "missing plate":
        extra = ["--background", str(tmp_path / "harbour.jpg")]
    else:
        extra = ["--frames", "100:200"]
    out = tmp_path / "frames"
    assert cli([folder, "-o", str(out), *extra]) != 0
    err = capsys.readouterr().err.strip()
    assert err.startswith("sph2vdb: ") and "\n" not in err
    assert not out.exists()


def test_a_second_render_into_a_folder_being_written_is_refused(sphere_seq, tmp_path, capsys):
    from sph2vdb.output_layout import PARTIAL_PREFIX
    from sph2vdb.pipeline.lock import writing_into

    out = tmp_path / "frames"
    out.mkdir()
    in_progress = out / f"{PARTIAL_PREFIX}frame_0003.png"  # the other render's frame being written
    in_progress.write_bytes(b"half")
    with writing_into(out):
        assert cli([str(sphere_seq.folder), "-o", str(out), "--frames", "3"]) != 0
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and str(out) in err and f"pid {os.getpid()}" in err
    assert in_progress.read_bytes() == b"half"
    assert sorted(p.name for p in out.iterdir()) == [in_progress.name]


def test_folder_with_other_vdb_names_is_refused(tmp_path):
    (tmp_path / "something.vdb").write_bytes(b"")
    with pytest.raises(InputError, match="no fluid_NNNN.vdb"):
        rn.list_vdb_frames(tmp_path)


# --- renders through the child process ---------------------------------------------------------


def test_fluid_pixels_match_projected_geometry(sphere_seq, sharp):
    """Water where the sphere projects through the scene camera, background elsewhere."""
    import bpy
    from bpy_extras.object_utils import world_to_camera_view
    from mathutils import Vector

    out, blend = sharp
    image = read_png(out / "frame_0003.png")
    assert image.shape == (SIZE[1], SIZE[0], 4)
    bpy.ops.wm.open_mainfile(filepath=str(blend), load_ui=False)
    try:
        scene = bpy.context.scene
        # Points over the sphere's silhouette: its surface, sampled densely.
        rng = np.random.default_rng(1)
        dirs = rng.normal(size=(20000, 3))
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        points = sphere_seq.center(3) + dirs * sphere_seq.radius
        hits = np.zeros(SIZE[::-1], dtype=bool)
        for p in points:
            ndc = world_to_camera_view(scene, scene.camera, Vector(p))
            col, row = int(ndc.x * SIZE[0]), int((1.0 - ndc.y) * SIZE[1])
            if 0 <= col < SIZE[0] and 0 <= row < SIZE[1] and ndc.z > 0:
                hits[row, col] = True
    finally:
        bpy.ops.wm.read_factory_settings(use_empty=True)
    mask = _fill_rows(hits)
    core = ~grow(~mask, 2)  # antialiasing and denoising soften the edge by a pixel or two
    background = ~grow(mask, 3)
    assert core.sum() > 40 and background.sum() > 400
    alpha, rgb = image[..., 3], image[..., :3]
    assert np.mean(alpha[core] > 0.9) > 0.95, "no water where the fluid projects"
    assert np.mean(alpha[background] < 0.05) > 0.98, "water where the fluid does not project"
    assert rgb[core].mean() > 0.05, "the water renders black"


def _fill_rows(hits: np.ndarray) -> np.ndarray:
    """Fill each row between its first and last hit (the silhouette of a convex body)."""
    mask = np.zeros_like(hits)
    for row in range(hits.shape[0]):
        cols = np.flatnonzero(hits[row])
        if len(cols):
            mask[row, cols[0] : cols[-1] + 1] = True
    return mask


def test_motion_blur_changes_the_image(sphere_seq, sharp, tmp_path, capsys):
    out = tmp_path / "blurred"
    assert cli([str(sphere_seq.folder), "-o", str(out), *ALPHA_ONLY, "--shutter", "2"]) == 0
    still = read_png(sharp[0] / "frame_0003.png")[..., 3] > 0.02
    blur = read_png(out / "frame_0003.png")[..., 3] > 0.02
    if legacy_blender():  # no velocity on the surface: Blender 4.x cannot blur it, and says so
        assert "warning: Blender before 5.0" in capsys.readouterr().err
        assert np.array_equal(blur, still)
        return
    # 12 m/s over a two-frame shutter at 24 fps smears the sphere by 1 m, its own diameter,
    # along x (the faint ends of the smear add some 8 pixels to its 14) and not at all along z.
    assert blur.sum(axis=1).max() >= still.sum(axis=1).max() + 4  # widest row
    assert abs(blur.sum(axis=0).max() - still.sum(axis=0).max()) <= 1  # tallest column


def test_frames_option_renders_only_those_and_video(sphere_seq, tmp_path):
    out = tmp_path / "frames"
    assert (
        cli(
            [
                str(sphere_seq.folder),
                "-o",
                str(out),
                "--frames",
                "1:6:2",
                *TINY,
                "--no-denoise",
                "--video",
            ]
        )
        == 0
    )
    names = sorted(p.name for p in out.iterdir())
    assert names == ["animation.mp4", "frame_0001.png", "frame_0003.png", "frame_0005.png"]
    assert leftovers(out) == []
    video = out / "animation.mp4"
    assert video.stat().st_size > 0
    import bpy

    clip = bpy.data.movieclips.load(str(video))
    try:
        assert clip.frame_duration == 3
        assert tuple(clip.size) == SIZE
    finally:
        bpy.data.movieclips.remove(clip)


def test_exr_holds_the_passes(sphere_seq, tmp_path):
    out = tmp_path / "exr"
    assert (
        cli(
            [
                str(sphere_seq.folder),
                "-o",
                str(out),
                "--frames",
                "2:4",
                *TINY,
                "--exr",
                "--no-denoise",
            ]
        )
        == 0
    )
    assert sorted(p.name for p in out.iterdir()) == ["frame_0002.exr", "frame_0003.exr"]
    parts = exr_layers(out / "frame_0003.exr")
    assert {"Composite", "Combined", "Depth", "Normal", "Mist", "CryptoObject00"} <= set(parts)
    assert parts["Normal"][0] == ("Normal.X", "Normal.Y", "Normal.Z")
    depth = np.asarray(parts["Depth"][1])
    # Near the sphere and the floor, far at the sky: depth must vary across the frame.
    assert np.isfinite(depth).any() and np.nanmin(depth) < 0.9 * np.nanmax(depth)


def test_unknown_look_is_one_line(sphere_seq, tmp_path, capsys):
    out = tmp_path / "look"
    assert (
        cli(
            [
                str(sphere_seq.folder),
                "-o",
                str(out),
                "--frames",
                "1",
                *TINY,
                "--compositing",
                "sepia",
            ]
        )
        == 2
    )
    err = error_text(capsys)
    assert "\n" not in err and "sepia" in err
    assert not out.exists() or not list(out.glob("frame_*"))


def test_unknown_camera_lists_the_cameras(sphere_seq, tmp_path, capsys):
    out = tmp_path / "cam"
    assert (
        cli(
            [
                str(sphere_seq.folder),
                "-o",
                str(out),
                "--frames",
                "1",
                *TINY,
                "--camera",
                "Nowhere",
            ]
        )
        == 2
    )
    err = error_text(capsys)
    assert "\n" not in err and "'Nowhere'" in err and "Camera" in err
    assert not out.exists() or not list(out.glob("frame_*"))


def test_video_refuses_odd_size(sphere_seq, tmp_path, capsys):
    out = tmp_path / "odd"
    assert (
        cli(
            [
                str(sphere_seq.folder),
                "-o",
                str(out),
                "--frames",
                "1",
                "--resolution",
                "65x48",
                "--samples",
                "1",
                "--video",
            ]
        )
        != 0
    )
    assert "even width and height" in capsys.readouterr().err
    assert not list(out.glob("frame_*")) and leftovers(out) == []


def test_vdb_without_surface_fails_in_one_line(tmp_path):
    """Through the real ``sph2vdb`` command: one line, the child's status, nothing written."""
    info = make_sequence(
        tmp_path / "nosurf", frames=[1, 2], radius=0.2, surface=False, diffuse=False
    )
    out = tmp_path / "frames"
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "sph2vdb.cli",
            "render",
            str(info.folder),
            "-o",
            str(out),
            *TINY,
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 2  # the child's own status for bad input
    err = done.stderr.strip()
    assert "\n" not in err and "no 'surface' grid" in err and "fluid_0001.vdb" in err
    assert done.stdout == ""
    assert not out.exists() or not list(out.iterdir())


def test_blend_scene_gets_the_new_sequence(sphere_seq, sharp, tmp_path):
    """A saved scene renders another run: its Volume is pointed at the new folder."""
    other = make_sequence(tmp_path / "other", frames=range(1, 6), radius=0.3, diffuse=False)
    out, resaved = tmp_path / "frames", tmp_path / "again.blend"
    assert (
        cli(
            [
                str(other.folder),
                "-o",
                str(out),
                "--blend",
                str(sharp[1]),
                "--frames",
                "2",
                *TINY,
                "--save-blend",
                str(resaved),
            ]
        )
        == 0
    )
    assert (out / "frame_0002.png").is_file()
    import bpy

    bpy.ops.wm.open_mainfile(filepath=str(resaved), load_ui=False)
    try:
        paths = {Path(bpy.path.abspath(v.filepath)).parent for v in bpy.data.volumes}
    finally:
        bpy.ops.wm.read_factory_settings(use_empty=True)
    assert paths == {other.folder.resolve()}


def test_preview_and_quiet_child(sphere_seq, tmp_path):
    png = rn.render_preview(
        sphere_seq.folder, tmp_path / "p" / "preview.png", resolution=SIZE, samples=1
    )
    assert read_png(png).shape[:2] == (SIZE[1], SIZE[0])
    assert sorted(p.name for p in png.parent.iterdir()) == ["preview.png"]


def test_child_output_has_no_leak_warnings(sphere_seq, tmp_path):
    lines = []
    job = rn.render_job(sphere_seq.folder, tmp_path, frames="1", resolution=SIZE, samples=1)
    run_job(rn.CHILD_MODULE, job, progress=lines.append, verbose=True)
    text = "\n".join(lines).lower()
    assert "leaked" not in text and "nanobind" not in text
    assert not any(line.startswith((PROGRESS_TAG, ERROR_TAG)) for line in lines)


def test_child_crash_reports_status(tmp_path, monkeypatch):
    # A job the child cannot read: it must exit non-zero with its one-line reason, and the
    # folder of the job file (made in the temporary folder, here tmp_path) must be gone.
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    made, mkdtemp = [], tempfile.mkdtemp

    def recorded(*args, **kwargs):
        made.append(mkdtemp(*args, **kwargs))
        return made[-1]

    monkeypatch.setattr(tempfile, "mkdtemp", recorded)
    with pytest.raises(Sph2VdbError, match="job version"):
        run_job(rn.CHILD_MODULE, {"version": None, "task": "render"}, progress=None)
    assert made and all(Path(m).parent == tmp_path for m in made)  # the job used tmp_path
    assert os.listdir(tmp_path) == []


def test_killed_child_leaves_no_partial_files(tmp_path):
    """A child that dies mid-frame: its status is named and its half-written files go."""
    out = tmp_path / "frames"
    out.mkdir()
    (out / "frame_0001.png").write_bytes(b"done earlier")
    script = tmp_path / "dies.py"
    script.write_text(
        "import os, signal, sys\n"
        f"open(os.path.join({str(out)!r}, '.partial-frame_0002.png'), 'w').write('half')\n"
        f"os.mkdir(os.path.join({str(out)!r}, '.partial-scratch'))\n"
        "os.kill(os.getpid(), signal.SIGKILL)\n"
    )
    with pytest.raises(ChildError, match="killed by SIGKILL") as caught:
        run_job(str(script), {"task": "none"}, progress=None, output_dirs=(str(out),))
    assert caught.value.status == 128 + 9
    assert sorted(p.name for p in out.iterdir()) == ["frame_0001.png"]


@pytest.mark.parametrize("command", ["render", "export-usd"])
def test_malformed_frames_is_a_usage_error(command, sphere_seq, tmp_path, capsys):
    from sph2vdb.cli import main

    with pytest.raises(SystemExit) as stop:
        main([command, str(sphere_seq.folder), "-o", str(tmp_path / "out.usd"), "--frames", "5:2"])
    assert stop.value.code == 2
    err = capsys.readouterr().err
    assert "--frames" in err and "holds no frames" in err
    assert not (tmp_path / "out.usd").exists()


def test_a_sparse_folder_renders_its_own_frames_without_a_link_per_number(tmp_path):
    """Frames 4 and 1000000 (issue 11, item 3): two images, each with its file's water."""
    info = make_sequence(
        tmp_path / "sparse",
        frames=[4, 1_000_000],
        radius=0.5,
        step=(1e-6, 0.0, 0.0),
        start=(-0.5, 0.0, 0.6),
        diffuse=False,
    )
    out = tmp_path / "frames"
    assert cli([str(info.folder), "-o", str(out), *ALPHA_ONLY[2:], "--no-motion-blur"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["frame_0004.png", "frame_1000000.png"]
    assert not (info.folder / ".sph2vdb_hold").exists()
    columns = []
    for name in ("frame_0004.png", "frame_1000000.png"):
        alpha = read_png(out / name)[..., 3]
        assert (alpha > 0.9).sum() > 40, name  # the water is there
        columns.append(np.nonzero(alpha > 0.9)[1].mean())
    assert columns[1] > columns[0] + 2  # and it is each file's: the sphere moved 1 m in +x
