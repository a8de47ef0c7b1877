"""The memory bound of a frame (issues 11.12 and 12.3): memory bombs refused up front in one
line, frames over the bound converted in blocks into the same file as at once."""

from __future__ import annotations

import numpy as np
import pytest

import sph2vdb
from sph2vdb.cli import main
from sph2vdb.pipeline.convert import MEMORY_HINT, check_memory
from sph2vdb.splat import plan_frame

DP = 0.02


@pytest.mark.parametrize(
    "options, figure",
    [
        (["--voxel-size", "1e-3", "--max-memory", "1G"], "GB"),  # dp/20: 1.9 GB of grids
        (["--voxel-size", "1e-5"], "TB"),
        (["--voxel-size", "1e-7"], "TB"),
        (["--half-width", "100000"], "TB"),
    ],
)
def test_a_memory_bomb_is_one_line_with_the_estimate_and_writes_nothing(
    sample_dir, tmp_path, capsys, options, figure
):
    out = tmp_path / "out"
    assert main(["convert", str(sample_dir), "-o", str(out), *options]) == 1
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0, err
    assert err.startswith("sph2vdb: ") and "Part_0014.bi4" in err  # the frame that was estimated
    assert f" {figure} (" in err and "more than the memory bound of" in err
    assert err.endswith(MEMORY_HINT) and "--max-memory" in err and "--voxel-size" in err
    assert not out.exists()


def dam_break(seed=0, shape=(30, 12, 10)):
    rng = np.random.default_rng(seed)
    axes = [DP * np.arange(n) for n in shape]
    pos = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    pos += rng.normal(0.0, 0.1 * DP, pos.shape)
    vel = np.stack((np.cos(5 * pos[:, 2]), np.zeros(len(pos)), -pos[:, 0]), -1)
    return pos.astype(np.float32), vel.astype(np.float32)


def test_a_frame_over_the_bound_is_converted_in_blocks_into_the_same_file(tmp_path, monkeypatch):
    import tempfile
    from types import SimpleNamespace

    from sph2vdb.splat import blocks

    scratch = []  # where the blocks put their finished tiles
    unnamed = tempfile.TemporaryFile

    def temporary_file(dir=None):
        scratch.append(dir)
        return unnamed(dir=dir)

    monkeypatch.setattr(blocks, "tempfile", SimpleNamespace(TemporaryFile=temporary_file))
    folder = tmp_path / "in"
    folder.mkdir()
    pos, vel = dam_break(shape=(400, 4, 4))  # 100 tiles long: blocks smaller than the frame
    np.savez(folder / "frame_0003.npz", positions=pos, velocity=vel)
    whole = sph2vdb.convert(folder, tmp_path / "whole", dp=DP)
    settings = whole.settings
    kw = {
        "voxel_size": settings.voxel_size,
        "h": settings.smoothing_length,
        "volumes": DP**3,
        "velocity": vel,
        "velocity_voxel_size": settings.velocity_voxel_size,
    }
    estimate = plan_frame(pos, **kw).whole.working
    bound = int(0.95 * estimate)
    assert plan_frame(pos, max_memory=bound, **kw).block_tiles is not None
    blocked = sph2vdb.convert(folder, tmp_path / "blocked", dp=DP, max_memory=bound)
    a = (tmp_path / "whole" / "fluid_0003.vdb").read_bytes()
    b = (tmp_path / "blocked" / "fluid_0003.vdb").read_bytes()
    assert len(blocked.written) == 1 and a == b  # byte for byte, the UUID too
    # the tiles waited on the output's disk, in unnamed files: nothing is left there
    assert scratch and set(scratch) == {str(tmp_path / "blocked")}
    assert sorted(p.name for p in (tmp_path / "blocked").iterdir()) == [
        "fluid_0003.vdb", "manifest.json"]  # fmt: skip


def test_the_bound_is_how_a_frame_is_computed_not_a_setting_a_rerun_must_match(tmp_path):
    folder = tmp_path / "in"
    folder.mkdir()
    pos, vel = dam_break()
    np.savez(folder / "frame_0000.npz", positions=pos[:400], velocity=vel[:400])
    sph2vdb.convert(folder, tmp_path / "out", dp=DP)
    again = sph2vdb.convert(folder, tmp_path / "out", dp=DP, max_memory=1 << 30)
    assert len(again.skipped) == 1  # not refused as "other settings"


def test_a_frame_checked_alone_names_itself(tmp_path):
    from sph2vdb.errors import InputError
    from sph2vdb.frame import ParticleFrame
    from sph2vdb.pipeline.settings import ConvertSettings

    pos, _ = dam_break()
    frame = ParticleFrame(pos, source="big.npz")
    settings = ConvertSettings(dp=DP, voxel_size=DP / 100, max_memory=8 << 30).resolved(frame)
    with pytest.raises(InputError, match=r"^big\.npz: splatting needs about .* GB .* of 8 GB"):
        check_memory(frame, settings)
