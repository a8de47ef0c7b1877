"""The walls a conversion makes the water meet (sph2vdb.pipeline.walls), on a real case.

The dam break with a floating box: GenCase's outlines are the tank (Mk 10, open at the
top), the building (Mk 11, open at its foot), a face of the building as a Mk of its own
(Mk 20, not a solid) and the floating box (Mk 60, which moves: never a wall).
"""

from __future__ import annotations

import numpy as np
import pytest

from sph2vdb import convert
from sph2vdb.io import read_particles
from sph2vdb.output_layout import read_manifest
from sph2vdb.pipeline.convert import grids_for_frame
from sph2vdb.pipeline.settings import ConvertSettings
from sph2vdb.pipeline.walls import tank_walls

CASE = "dualsphysics/dambreak_box_v54"


@pytest.fixture(scope="module")
def frame22(shared_data):
    return read_particles(shared_data / CASE / "data" / "Part_0022.bi4", particles="fluid")


def test_the_tank_and_the_building_from_either_output(shared_data, frame22):
    walls, note = tank_walls(frame22)
    assert [(w.name, w.container) for w in walls] == [
        ("boundary_mk10", True),
        ("boundary_mk11", False),
    ]
    assert "boundary_mk20" in note and "boundary_mk60" not in note
    tank = walls[0]
    # the tank's faces, on the boundary particles' outer layer as GenCase draws them
    assert sorted(np.round(np.abs(tank.offsets), 4)) == [0.01, 0.01, 0.01, 0.67, 1.61]
    vtk = read_particles(shared_data / CASE / "particles" / "PartFluid_0022.vtk")
    from_vtk, _ = tank_walls(vtk)
    assert [w.name for w in from_vtk] == [w.name for w in walls]
    assert all(np.allclose(a.offsets, b.offsets) for a, b in zip(from_vtk, walls, strict=True))
    assert tank_walls(frame22, "off") == ((), "walls: off")


def _wall_gaps(surface, voxel):
    """Per grid line across the wall y = 0.01 low in the flow (x by 0.05 m, z = 0.03 and
    0.05 m): the distance (voxels) from the wall to the water's side face, NaN for none."""
    values, lo = surface.to_dense()
    gaps = []
    for x in np.arange(0.1, 1.5, 0.05):
        for z in (0.03, 0.05):
            line = values[int(round(x / voxel)) - lo[0], :, int(round(z / voxel)) - lo[2]]
            hit = np.flatnonzero((line[:-1] > 0) & (line[1:] <= 0))
            gap = np.nan
            if len(hit):
                i = hit[0]
                gap = ((lo[1] + i + line[i] / (line[i] - line[i + 1])) * voxel - 0.01) / voxel
            gaps.append(gap)
    return np.array(gaps)


def test_the_water_meets_the_tank_wall_of_a_real_frame(frame22):
    settings = ConvertSettings().resolved(frame22)
    walls, _ = tank_walls(frame22)
    alone, _ = grids_for_frame(frame22, settings)
    met, _ = grids_for_frame(frame22, settings, tank=walls)
    voxel = settings.voxel_size
    before = _wall_gaps(next(g for g in alone if g.name == "surface"), voxel)
    after = _wall_gaps(next(g for g in met if g.name == "surface"), voxel)
    # along the wall from the dam to the building the solver held the water 0.8 to 2.9 dp
    # off the outline (higher in the fast flow); from x = 1.25 m on it has left the wall
    xs = np.repeat(np.arange(0.1, 1.5, 0.05), 2)
    along = xs < 1.12
    assert np.isnan(before[along]).sum() > 5  # alone: low down no side face at all
    assert np.nanmean(before[along]) > 1.5  # and higher up short of the glass
    assert np.abs(after[along]).max() < 1e-3  # now on it everywhere
    assert (after[xs > 1.22] > 4).all()  # water apart from the wall stays apart


def test_convert_records_the_walls_and_says_what_they_are(shared_data, tmp_path):
    data = shared_data / CASE / "data"
    summary = convert(data, tmp_path / "on", frames="22:23", bodies=False)
    assert summary.walls.startswith("walls: boundary_mk10 (tank), boundary_mk11 (obstacle)")
    assert read_manifest(str(tmp_path / "on"))["settings"]["walls"] == "auto"
    off = convert(data, tmp_path / "off", frames="22:23", bodies=False, walls="off")
    assert off.walls == "walls: off"
    with pytest.raises(Exception, match="walls"):
        convert(data, tmp_path / "on", frames="22:23", bodies=False, walls="off")


def test_the_command_line_option_and_the_config_reach_the_settings(shared_data, tmp_path, capsys):
    from sph2vdb.cli import build_parser, settings_from_args
    from sph2vdb.cli import main as cli_main

    parser = build_parser()
    off = settings_from_args(parser.parse_args(["convert", "in", "-o", "out", "--walls", "off"]))
    assert off.walls == "off"
    assert settings_from_args(parser.parse_args(["convert", "in", "-o", "out"])).walls == "auto"
    config = tmp_path / "c.toml"
    config.write_text('[convert]\nwalls = "sometimes"\n')
    # a bad value: one line naming the setting and the value, no traceback, nothing written
    out = tmp_path / "o"
    data = str(shared_data / CASE / "data")
    assert cli_main(["convert", data, "-o", str(out), "--frames", "22:23", "--config", str(config)])
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "walls" in err[0] and "sometimes" in err[0], err
    assert not out.exists()
