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


def test_the_gather_compiles_while_the_helpers_do_and_the_level_set_waits(monkeypatch):
    """A real splat under the warm-up: its gather runs before the wait, its level set after.

    The binning looks tiles up with the level set's neighbour table too, so a wait put in
    front of the table held the gather (the largest compile) back until the helpers were done.
    """
    import sph2vdb.splat as splat

    events = []

    class Helper:
        def __init__(self, name):
            self.name = name

        def wait(self):
            events.append(f"{self.name} done")
            return 0

    real_gather = splat.gather

    def gather(*args):
        events.append("gather")
        return real_gather(*args)

    monkeypatch.setattr(splat, "gather", gather)
    g = (np.arange(6, dtype=np.float32) + 0.5) * np.float32(0.02)
    pos = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    with warmup._level_set_after([Helper("levelset"), None, Helper("bandfilter")]):
        grids = splat.splat_frame(pos, voxel_size=0.01, h=0.02, volumes=0.02**3)
    assert events[:3] == ["gather", "levelset done", "bandfilter done"], events
    assert (grids["surface"].values < 0).any()  # the real level set ran after the wait
    events.clear()
    splat.splat_frame(pos, voxel_size=0.01, h=0.02, volumes=0.02**3)
    assert events == ["gather"]  # after the block the level set waits for nothing
