"""The converter end to end: real files in, real .vdb files out, and every kind of bad input."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

import sph2vdb
from sph2vdb.errors import InputError, OutputError, Sph2VdbError
from sph2vdb.vdb import load_openvdb, read_vdb

DP = 0.02


def block(n=(8, 6, 5), origin=(0.1, 0.2, 0.3), velocity=(1.0, 0.0, 0.0)):
    axes = [origin[a] + DP * np.arange(n[a]) for a in range(3)]
    pos = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3).astype(np.float32)
    vel = np.tile(np.asarray(velocity, np.float32), (len(pos), 1))
    return pos, vel


def write_npz(path, positions, velocity=None, **arrays):
    data = {"positions": positions, **arrays}
    if velocity is not None:
        data["velocity"] = velocity
    np.savez(path, **data)
    return path


@pytest.fixture()
def npz_sequence(tmp_path):
    folder = tmp_path / "in"
    folder.mkdir()
    for number in (3, 4, 5):
        pos, vel = block(origin=(0.1 + 0.01 * number, 0.2, 0.3))
        write_npz(
            folder / f"frame_{number:04d}.npz",
            pos,
            vel,
            Press=np.full(len(pos), 100.0 * number, np.float32),
        )
    return folder


def grid_names(path):
    grids, _ = read_vdb(path)
    names = {g.name: str(g.gridClass) for g in grids}
    del grids
    return names


def test_sample_bi4_converts_to_vdb_with_three_grids(sample_dir, tmp_path):
    out = tmp_path / "out"
    summary = sph2vdb.convert(sample_dir / "data", out, frames="14:16")
    assert [f.number for f in summary.written] == [14, 15]
    assert summary.settings.dp == pytest.approx(0.02)  # from the case XML
    assert summary.settings.voxel_size == pytest.approx(0.01)
    target = out / "fluid_0014.vdb"
    names = grid_names(target)
    assert names["surface"] == "level set"
    assert names["density"] == "fog volume"
    assert "velocity" in names
    grids, meta = read_vdb(target)
    surface = next(g for g in grids if g.name == "surface")
    assert surface.metadata["frame"] == 14
    assert surface.metadata["time"] == pytest.approx(0.56, abs=1e-3)
    assert surface.metadata["creator"].startswith("sph2vdb ")
    assert surface.background == pytest.approx(3 * 0.01)
    velocity = next(g for g in grids if g.name == "velocity")
    vdb = load_openvdb()
    assert velocity.vectorType == vdb.VectorType.CONTRAVARIANT_RELATIVE
    del grids, surface, velocity
    manifest = json.loads((out / "manifest.json").read_text())
    assert [f["number"] for f in manifest["frames"]] == [14, 15]
    assert manifest["frames"][1]["time"] == pytest.approx(0.60, abs=1e-3)
    assert manifest["settings"]["dp"] == pytest.approx(0.02)
    assert not [p for p in os.listdir(out) if p.endswith(".tmp")]
    bodies = json.loads((out / "bodies.json").read_text())
    assert [b["mk"] for b in bodies["bodies"]] == [60]  # the floating box
    assert (out / "boundary.obj").exists()


def test_rerun_skips_written_frames_and_refuses_other_settings(npz_sequence, tmp_path):
    out = tmp_path / "out"
    sph2vdb.convert(npz_sequence, out, dp=DP)
    stamp = os.stat(out / "fluid_0003.vdb").st_mtime_ns
    again = sph2vdb.convert(npz_sequence, out, dp=DP)
    assert len(again.skipped) == 3 and not again.written
    assert os.stat(out / "fluid_0003.vdb").st_mtime_ns == stamp
    with pytest.raises(OutputError, match="voxel_size"):
        sph2vdb.convert(npz_sequence, out, dp=DP, voxel_size=0.005)
    redone = sph2vdb.convert(npz_sequence, out, dp=DP, voxel_size=0.005, overwrite=True)
    assert len(redone.written) == 3


def test_frames_from_before_the_denoising_are_not_mixed_with_denoised_ones(npz_sequence, tmp_path):
    out = tmp_path / "out"
    sph2vdb.convert(npz_sequence, out, dp=DP)
    manifest = json.loads((out / "manifest.json").read_text())
    del manifest["settings"]["surface_denoise"]  # as written by earlier versions
    (out / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(OutputError, match="surface_denoise"):
        sph2vdb.convert(npz_sequence, out, dp=DP)
    again = sph2vdb.convert(npz_sequence, out, dp=DP, surface_denoise=0.0)
    assert len(again.skipped) == 3


def test_attribute_grid_and_frame_range(npz_sequence, tmp_path):
    out = tmp_path / "out"
    summary = sph2vdb.convert(npz_sequence, out, dp=DP, attributes=("Press",), frames="4:")
    assert [f.number for f in summary.written] == [4, 5]
    grids, _ = read_vdb(out / "fluid_0005.vdb")
    press = next(g for g in grids if g.name == "Press")
    lo, hi = press.evalMinMax()
    del grids, press
    assert lo == pytest.approx(500.0, rel=1e-4) and hi == pytest.approx(500.0, rel=1e-4)


def test_missing_attribute_is_an_error_naming_the_file(npz_sequence, tmp_path):
    with pytest.raises(InputError, match=r"frame_0003\.npz: has no array 'Rhop'"):
        sph2vdb.convert(npz_sequence, tmp_path / "out", dp=DP, attributes=("Rhop",))


def test_missing_velocity_warns_and_skips_the_grid_unless_required(tmp_path):
    folder = tmp_path / "in"
    folder.mkdir()
    write_npz(folder / "still_0000.npz", block()[0])
    with pytest.warns(UserWarning, match="no velocity"):
        sph2vdb.convert(folder, tmp_path / "a", dp=DP)
    assert "velocity" not in grid_names(tmp_path / "a" / "fluid_0000.vdb")
    with pytest.raises(InputError, match="velocity"):
        sph2vdb.convert(folder, tmp_path / "b", dp=DP, velocity="require")
    assert not (tmp_path / "b" / "fluid_0000.vdb").exists()


def test_empty_frame_writes_a_valid_empty_vdb(tmp_path):
    folder = tmp_path / "in"
    folder.mkdir()
    pos, vel = block()
    write_npz(folder / "f_0000.npz", pos, vel)
    write_npz(folder / "f_0001.npz", np.zeros((0, 3), np.float32), np.zeros((0, 3), np.float32))
    sph2vdb.convert(folder, tmp_path / "out")
    grids, _ = read_vdb(tmp_path / "out" / "fluid_0001.vdb")
    assert {g.name for g in grids} >= {"surface", "density"}
    assert all(g.activeVoxelCount() == 0 for g in grids)
    del grids


@pytest.mark.parametrize("problem", ["nan", "truncated", "mismatch"])
def test_keep_going_converts_the_rest_and_lists_the_failure(npz_sequence, tmp_path, problem):
    bad = npz_sequence / "frame_0004.npz"
    pos, vel = block()
    if problem == "nan":
        pos[7] = np.nan
        write_npz(bad, pos, vel)
    elif problem == "truncated":
        bad.write_bytes(bad.read_bytes()[:300])
    else:
        write_npz(bad, pos, vel[:-3])
    out = tmp_path / "out"
    with pytest.raises(InputError, match="frame_0004.npz"):
        sph2vdb.convert(npz_sequence, out, dp=DP, frames="4:5")
    assert not list(out.glob("*.vdb"))
    summary = sph2vdb.convert(npz_sequence, out, dp=DP, keep_going=True)
    assert [f.number for f in summary.written] == [3, 5]
    assert len(summary.failures) == 1 and "frame_0004.npz" in summary.failures[0].error
    assert not (out / "fluid_0004.vdb").exists()
    assert not [p for p in os.listdir(out) if p.endswith(".tmp")]


def test_cli_errors_are_one_line_with_nonzero_status(tmp_path, npz_sequence):
    def run(*args):
        return subprocess.run(
            [sys.executable, "-m", "sph2vdb", *args], capture_output=True, text=True, timeout=300
        )

    nothing = run("convert", str(tmp_path / "nope_*.vtk"), "-o", str(tmp_path / "o"))
    assert nothing.returncode != 0
    assert nothing.stderr.strip().count("\n") == 0 and "nope_*.vtk" in nothing.stderr
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    unwritable = run("convert", str(npz_sequence), "-o", str(blocker / "sub"), "--dp", "0.02")
    assert unwritable.returncode != 0 and "a_file" in unwritable.stderr
    assert unwritable.stderr.strip().count("\n") == 0
    (npz_sequence / "frame_0005.npz").write_bytes(b"not a zip")
    bad = run(
        "convert", str(npz_sequence), "-o", str(tmp_path / "k"), "--dp", "0.02", "--keep-going"
    )
    assert bad.returncode == 1
    assert "frame_0005.npz" in bad.stderr and "2 frames written" in bad.stderr


def test_parallel_jobs_and_dask_give_identical_grids(npz_sequence, tmp_path):
    one = sph2vdb.convert(npz_sequence, tmp_path / "one", dp=DP)
    two = sph2vdb.convert(npz_sequence, tmp_path / "two", dp=DP, jobs=2)
    dask = sph2vdb.convert(npz_sequence, tmp_path / "dask", dp=DP, jobs=2, scheduler="local")
    assert len(one.written) == len(two.written) == len(dask.written) == 3
    for name in ("fluid_0003.vdb", "fluid_0005.vdb"):
        reference = dense_grids(tmp_path / "one" / name)
        for other in ("two", "dask"):
            grids = dense_grids(tmp_path / other / name)
            assert reference.keys() == grids.keys()
            for key, values in reference.items():
                np.testing.assert_array_equal(values, grids[key])


def dense_grids(path):
    grids, _ = read_vdb(path)
    out = {}
    for g in grids:
        (lo, hi) = g.evalActiveVoxelBoundingBox()
        shape = tuple(int(h - l + 1) for l, h in zip(lo, hi, strict=True))
        tail = (3,) if "vec3" in g.valueTypeName else ()
        array = np.zeros(shape + tail, np.float32)
        g.copyToArray(array, ijk=lo)
        out[g.name] = (lo, array)
    del grids
    return {k: v[1] for k, v in out.items()} | {k + "_lo": np.array(v[0]) for k, v in out.items()}


def test_config_file_sets_options_and_command_line_wins(npz_sequence, tmp_path):
    from sph2vdb.cli import main

    config = tmp_path / "c.toml"
    config.write_text('[convert]\ndp = 0.02\nvoxel-size = 0.005\nname = "water"\n')
    assert (
        main(
            [
                "convert",
                str(npz_sequence),
                "-o",
                str(tmp_path / "o"),
                "--config",
                str(config),
                "--voxel-size",
                "0.008",
            ]
        )
        == 0
    )
    manifest = json.loads((tmp_path / "o" / "manifest.json").read_text())
    assert manifest["settings"]["voxel_size"] == pytest.approx(0.008)
    assert (tmp_path / "o" / "water_0003.vdb").exists()
    config.write_text("[convert]\nvoxel_sise = 1\n")
    with pytest.raises(Sph2VdbError, match="voxel_sise"):
        from sph2vdb.cli import build_parser, settings_from_args

        settings_from_args(
            build_parser().parse_args(["convert", "x", "-o", "y", "--config", str(config)])
        )


def test_info_describes_vdb_and_particle_files(sample_dir, tmp_path, capsys):
    from sph2vdb.cli import main

    sph2vdb.convert(sample_dir / "data", tmp_path / "o", frames="14")
    assert (
        main(
            [
                "info",
                str(tmp_path / "o" / "fluid_0014.vdb"),
                str(sample_dir / "data" / "Part_0014.bi4"),
            ]
        )
        == 0
    )
    text = capsys.readouterr().out
    assert "surface" in text and "level set" in text and "velocity" in text
    assert "active voxels" in text and "voxel 0.01" in text
    assert "17,698 particles" in text  # bi4 with every particle kind: 9,600 + 7,846 + 252


def test_info_describes_a_folder_as_its_sequence(sample_dir, tmp_path, capsys):
    from sph2vdb.cli import main

    sph2vdb.convert(sample_dir / "data", tmp_path / "o", frames="14:16")
    assert main(["info", str(sample_dir / "data"), str(tmp_path / "o")]) == 0
    particles, grids = capsys.readouterr().out.split(f"{tmp_path / 'o'}: ")
    assert "8 frames, numbers 14 to 21" in particles
    assert "Part_0014.bi4: 17,698 particles" in particles
    assert grids.startswith("2 frames, numbers 14 to 15") and "fluid_0014.vdb" in grids
    assert "surface" in grids and "level set" in grids


def test_info_says_a_grid_is_empty(tmp_path, capsys):
    from sph2vdb.cli import main
    from sph2vdb.splat.grids import FOG_VOLUME, SparseGrid
    from sph2vdb.vdb import write_vdb

    empty = SparseGrid(
        "spray",
        0.01,
        np.zeros((0, 3), np.int64),
        np.zeros((0, 8, 8, 8), np.float32),
        0.0,
        FOG_VOLUME,
    )
    write_vdb(tmp_path / "f.vdb", [empty], {"frame": 3})
    assert main(["info", str(tmp_path / "f.vdb")]) == 0
    line = next(x for x in capsys.readouterr().out.splitlines() if "spray" in x)
    assert "0 active voxels  empty" in line and "2147483647" not in line


def test_blender_loads_the_converted_volume(sample_dir, tmp_path):
    sph2vdb.convert(sample_dir / "data", tmp_path / "o", frames="15")
    script = (
        "import bpy, sys\n"
        "bpy.ops.object.volume_import(filepath=sys.argv[1])\n"
        "v = bpy.context.active_object.data\n"
        "v.grids.load()\n"
        "print(sorted((g.name, g.data_type) for g in v.grids))\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", script, str(tmp_path / "o" / "fluid_0015.vdb")],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert "('surface', 'FLOAT')" in done.stdout, done.stderr
    assert "('density', 'FLOAT')" in done.stdout
    assert "('velocity', 'VECTOR_FLOAT')" in done.stdout
