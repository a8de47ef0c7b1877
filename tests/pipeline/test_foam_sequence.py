"""Foam over a sequence (:func:`sph2vdb.pipeline.foam.generate_foam`): output files, fog
grids, resuming, presets and bad input.  The command line's options: ``tests/cli/``."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from helpers.foam_scenes import DAMBREAK

from sph2vdb.foam import FoamSettings
from sph2vdb.foam.runtime.output import describe_diffuse_file
from sph2vdb.io.ply import read as read_ply
from sph2vdb.pipeline.foam import generate_foam


def foam(input, output, *, preset=None, frames=None, keep_going=False, fog=True, plot=None,
         **settings) -> int:  # fmt: skip
    """Run the driver with a preset and settings; 1 when frames were skipped, as the command."""
    summary = generate_foam(input, output, FoamSettings.from_preset(preset, **settings),
                            frames=frames, keep_going=keep_going, fog=fog, plot=plot)  # fmt: skip
    return 1 if summary.failures else 0


@pytest.fixture(scope="module")
def vtk_folder(shared_data, tmp_path_factory):
    """Frames 0-7 of the dam break next to their case XML (so dp, h, TimeOut are found)."""
    root = tmp_path_factory.mktemp("dambreak")
    case = shared_data / "dualsphysics" / "dambreak_v54"
    shutil.copy(case / "CaseDambreak.xml", root)
    (root / "particles").mkdir()
    for k in range(8):
        src = shared_data / DAMBREAK.format(k)
        shutil.copy(src, root / "particles" / src.name)
    return root / "particles"


@pytest.fixture(scope="module")
def straight(vtk_folder, tmp_path_factory):
    out = tmp_path_factory.mktemp("straight")
    assert foam(vtk_folder, out, seed=7, plot=out / "foam.png") == 0
    return out


def test_writes_points_spheres_grids_state_and_plot(straight):
    names = sorted(p.name for p in straight.iterdir())
    for k in range(8):
        for stem in ("diffuse_{:04d}.ply", "diffuse_merged_{:04d}.ply", "foam_{:04d}.vdb"):
            assert stem.format(k) in names
    assert (straight / "foam.png").stat().st_size > 10_000
    assert (straight / "foam_state" / "state_0007.npz").exists()
    assert (straight / "foam_state" / "history.json").exists()
    header = (straight / "diffuse_0007.ply").read_bytes().split(b"end_header")[0].decode()
    assert "format binary_little_endian 1.0" in header
    for line in ("float x", "float y", "float z", "float vx", "float vy", "float vz",
                 "uchar type", "float lifetime", "float radius", "uint id"):  # fmt: skip
        assert f"property {line}\n" in header
    p = read_ply(straight / "diffuse_0007.ply")
    assert len(p) > 100 and set(np.unique(p.arrays["type"])) <= {0, 1, 2}
    assert len(np.unique(p.arrays["id"])) == len(p)
    assert p.arrays["radius"].std() > 0 and (p.arrays["lifetime"] > 0).all()
    m = read_ply(straight / "diffuse_merged_0007.ply")
    assert 0 < len(m) <= len(p)
    assert np.sum(m.arrays["radius"].astype(float) ** 3) == pytest.approx(
        np.sum(p.arrays["radius"].astype(float) ** 3), rel=1e-4
    )
    text = describe_diffuse_file(str(straight / "diffuse_0007.ply"))
    per_type = np.bincount(p.arrays["type"], minlength=3)
    assert f"{len(p):,} diffuse particles" in text
    assert f"spray {per_type[0]:,}, foam {per_type[1]:,}, bubble {per_type[2]:,}" in text


def test_fog_grids_are_written(straight):
    from sph2vdb.vdb import read_vdb

    grids, meta = read_vdb(straight / "foam_0007.vdb")
    assert sorted(g.name for g in grids) == ["bubble", "foam", "spray"]
    assert meta["frame"] == 7
    foam_grid = next(g for g in grids if g.name == "foam")
    assert foam_grid.activeVoxelCount() > 0
    del grids, foam_grid


def test_fog_grids_go_into_the_converters_frame_file(vtk_folder, tmp_path):
    from sph2vdb.splat.grids import FOG_VOLUME, SparseGrid
    from sph2vdb.vdb import read_vdb, write_vdb

    density = SparseGrid("density", 0.01, np.zeros((1, 3), np.int64),
                         np.ones((1, 8, 8, 8), np.float32), grid_class=FOG_VOLUME)  # fmt: skip
    write_vdb(tmp_path / "fluid_0003.vdb", [density], {"frame": 3})
    assert foam(vtk_folder, tmp_path, frames="0:4") == 0
    grids, _ = read_vdb(tmp_path / "fluid_0003.vdb")
    assert sorted(g.name for g in grids) == ["bubble", "density", "foam", "spray"]
    del grids
    assert not (tmp_path / "foam_0003.vdb").exists() and (tmp_path / "foam_0002.vdb").exists()


def test_rerun_resumes_and_gives_the_same_particles(vtk_folder, straight, tmp_path, capsys):
    shutil.copytree(straight, tmp_path, dirs_exist_ok=True)
    for k in range(5, 8):  # as if the first run had been stopped after frame 4
        for path in tmp_path.glob(f"*_{k:04d}.*"):
            path.unlink()
        (tmp_path / "foam_state" / f"state_{k:04d}.npz").unlink()
    assert foam(vtk_folder, tmp_path, seed=7) == 0
    printed = capsys.readouterr().out
    assert "resuming after frame 4" in printed and "[6/8]" in printed and "[5/8]" not in printed
    assert "thresholds from" not in printed  # the saved state holds them
    for k in range(8):
        name = f"diffuse_{k:04d}.ply"
        assert (tmp_path / name).read_bytes() == (straight / name).read_bytes(), name
    assert foam(vtk_folder, tmp_path, seed=7) == 0
    assert "already done" in capsys.readouterr().out
    # Other settings, or another first pass (fewer frames): start over, never mix two runs.
    assert foam(vtk_folder, tmp_path, seed=8) == 0
    assert "resuming" not in capsys.readouterr().out
    assert foam(vtk_folder, tmp_path / "short", seed=7, frames="0:5") == 0
    assert foam(vtk_folder, tmp_path / "short", seed=7) == 0
    assert "resuming" not in capsys.readouterr().out


def test_summary_lines_and_presets(vtk_folder, tmp_path, capsys):
    assert foam(vtk_folder, tmp_path / "v", preset="violent", fog=False) == 0
    violent = capsys.readouterr().out
    assert foam(vtk_folder, tmp_path / "c", preset="calm", fog=False) == 0
    calm = capsys.readouterr().out
    assert "thresholds from 8 frames" in calm and "[8/8] frame 7" in calm

    def alive(text):
        last = [line for line in text.splitlines() if line.startswith("[8/8]")][0]
        return int(last.split("alive ")[1].split()[0].replace(",", ""))

    assert alive(violent) > 2 * alive(calm)


def test_explicit_ranges_switch_to_explicit_mode(vtk_folder, tmp_path, capsys):
    assert foam(vtk_folder, tmp_path, thresholds="explicit", kinetic=(100, 200), fog=False) == 0
    out = capsys.readouterr().out
    assert "thresholds from" not in out and "+0 generated" in out
    assert "alive 0 " in out.splitlines()[-1]


def test_bad_input(vtk_folder, tmp_path, capsys):
    from sph2vdb import InputError

    with pytest.raises(InputError):
        foam(tmp_path / "nothing_here", tmp_path / "out")
    broken = tmp_path / "broken"
    shutil.copytree(vtk_folder.parent, broken)
    victim = broken / "particles" / "PartFluid_0004.vtk"
    victim.write_bytes(victim.read_bytes()[: victim.stat().st_size // 3])
    with pytest.raises(InputError, match="PartFluid_0004"):
        foam(broken / "particles", tmp_path / "stop", fog=False)
    assert foam(broken / "particles", tmp_path / "go", fog=False, keep_going=True) == 1
    err = capsys.readouterr().err
    assert "skipping frame 4" in err
    assert (tmp_path / "go" / "diffuse_0007.ply").exists()
    assert not (tmp_path / "go" / "diffuse_0004.ply").exists()
