"""The first-run warm-up: what its helpers compile; the sample's level set waits for them."""

from __future__ import annotations

import numpy as np

from sph2vdb.pipeline import warmup
from sph2vdb.pipeline.settings import ConvertSettings
from sph2vdb.splat import levelset


def test_the_denoising_helpers_table_is_the_level_sets():
    _, coords = warmup._sphere_tiles()
    np.testing.assert_array_equal(
        warmup._block_neighbours(coords), levelset.neighbour_table(coords)
    )


def test_helpers_by_settings():
    assert warmup._parts(ConvertSettings(surface_denoise=3.0)) == ["levelset", "bandfilter"]
    assert warmup._parts(ConvertSettings(surface_denoise=0.0)) == ["levelset"]


def test_the_level_set_starts_once_the_helpers_are_done():
    events = []

    class Helper:
        def __init__(self, name):
            self.name = name

        def wait(self):
            events.append(f"{self.name} done")
            return 0

    def splat():
        events.append("binning and gather")
        table = levelset.neighbour_table(np.zeros((1, 3), np.int64))
        events.append("level set")
        return table

    original = levelset.neighbour_table
    with warmup._level_set_after([Helper("levelset"), None, Helper("bandfilter")]):
        table = splat()
    assert events == ["binning and gather", "levelset done", "bandfilter done", "level set"]
    assert table.shape == (1, 27) and (table[0] == -1).sum() == 26  # the real lookup ran
    assert levelset.neighbour_table is original  # put back afterwards
