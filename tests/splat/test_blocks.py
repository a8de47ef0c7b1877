"""A frame splatted in spatial blocks gives the grids of the frame splatted at once, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from sph2vdb.splat import plan_frame, splat_frame
from sph2vdb.splat.blocks import split
from sph2vdb.splat.budget import OverBudget

DP = 0.02


def water(seed=3):
    """A jittered dam-break block, a thin sheet and a few drops: surfaces of every kind."""
    rng = np.random.default_rng(seed)
    axes = [DP * np.arange(n) for n in (26, 10, 8)]
    bulk = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    sheet = bulk[(bulk[:, 2] < 1.5 * DP)] + np.array([0.55, 0.0, 0.02])
    drops = rng.uniform((0.1, 0.05, 0.3), (0.9, 0.15, 0.4), (12, 3))
    pos = np.concatenate((bulk, sheet, drops)) + rng.normal(0, 0.08 * DP, (1, 3))
    pos += rng.normal(0.0, 0.1 * DP, pos.shape)
    vel = np.stack((np.sin(7 * pos[:, 0]), pos[:, 1], -pos[:, 2]), -1)
    return pos.astype(np.float32), vel.astype(np.float32), rng.uniform(0, 1, len(pos))


SETTINGS = {"voxel_size": DP / 2, "h": DP, "volumes": DP**3}


def assert_same(whole, blocked):
    assert list(whole) == list(blocked)
    for name, grid in whole.items():
        other = blocked[name]
        assert np.array_equal(grid.origins, other.origins), name  # same tiles, same order
        assert grid.values.tobytes() == other.values.tobytes(), name
        assert (grid.background, grid.grid_class) == (other.background, other.grid_class)


@pytest.mark.parametrize(
    "extra",
    [
        {"velocity_voxel_size": DP},  # coarse velocity (stride 2), the convert default
        {"surface": "spheres", "smoothing": 1, "denoise": 0.0},
        {"surface": "colour-field", "velocity_voxel_size": 1.5 * DP},  # a lattice of its own
        {"fill_bubbles": 8 * DP**3},  # pockets filled after the denoising
    ],
)
def test_blocks_give_the_grids_of_the_whole_frame(extra):
    pos, vel, press = water()
    kw = {**SETTINGS, "velocity": vel, "attributes": {"Press": press}, **extra}
    whole = splat_frame(pos, **kw)
    blocks = list(split(pos, DP / 2, 2, 0, 8.0))
    assert len(blocks) > 4  # the frame spans several blocks of 2 tiles
    assert_same(whole, splat_frame(pos, block_tiles=2, **kw))


def long_channel():
    """A channel 300 dp long: many times the blocks' halo (about 9 tiles), so blocks pay off."""
    rng = np.random.default_rng(5)
    axes = [DP * np.arange(n) for n in (300, 4, 4)]
    pos = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    pos += rng.normal(0.0, 0.1 * DP, pos.shape)
    return pos.astype(np.float32), np.sin(pos).astype(np.float32)


def test_a_bound_below_the_estimate_splits_the_frame_and_keeps_the_grids():
    pos, vel = long_channel()
    kw = {**SETTINGS, "velocity": vel, "velocity_voxel_size": DP}
    whole = plan_frame(pos, **kw).whole
    bound = int(whole.working * 0.9)  # a little less than the frame at once
    plan = plan_frame(pos, max_memory=bound, **kw)
    assert plan.block_tiles is not None and all(e % 2 == 0 for e in plan.block_tiles)  # stride
    assert plan.peak <= bound
    assert_same(splat_frame(pos, **kw), splat_frame(pos, max_memory=bound, **kw))


def test_a_frame_within_one_halo_is_refused_rather_than_blocked_for_nothing():
    pos, vel, _ = water()  # 0.5 m: a block and its halo hold all of it
    kw = {**SETTINGS, "velocity": vel, "velocity_voxel_size": DP}
    whole = plan_frame(pos, **kw).whole
    with pytest.raises(OverBudget) as refused:
        plan_frame(pos, max_memory=int(whole.working * 0.9), **kw)
    assert refused.value.needed > whole.working * 0.9


def test_every_particle_lies_in_its_own_block_and_halo_only():
    pos, _, _ = water()
    voxel, tiles, halo = DP / 2, 2, 5
    seen = np.zeros(len(pos), int)
    for block, rows in split(pos, voxel, tiles, halo, 8.0):
        cells = np.floor(pos[rows] / voxel)
        lo, hi = block * tiles * 8 - halo, (block + 1) * tiles * 8 + halo
        assert ((cells >= lo) & (cells < hi)).all()
        home = np.all(np.floor_divide(cells, tiles * 8) == block, axis=1)
        seen[rows[home]] += 1
        assert np.all(np.diff(rows) > 0)  # the frame's order, which the sums follow
    assert (seen == 1).all()


def test_blocks_keep_their_finished_tiles_on_disk_not_in_memory(tmp_path):
    import tracemalloc

    pos, vel = long_channel()
    kw = {**SETTINGS, "velocity": vel, "velocity_voxel_size": DP}
    whole = splat_frame(pos, **kw)
    values = sum(grid.values.nbytes for grid in whole.values())
    tracemalloc.start()
    try:
        blocked = splat_frame(pos, block_tiles=8, scratch=str(tmp_path), **kw)
        held, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert_same(whole, blocked)
    # the values are mapped from unnamed files in the scratch folder: nothing named is left
    assert all(isinstance(grid.values, np.memmap) for grid in blocked.values())
    assert list(tmp_path.iterdir()) == []
    # what the blocks hold is their own work and the tiles' origins, not the frame's values
    assert held < 0.1 * values and peak < values, (held, peak, values)


def test_a_spill_smaller_than_its_files_buffer_reads_back_whole(tmp_path):
    """One block's single tile (2 kB) stays in the spill's write buffer until it is flushed."""
    from sph2vdb.splat.blocks import Spill
    from sph2vdb.splat.grids import FOG_VOLUME, SparseGrid

    values = np.arange(512, dtype=np.float32).reshape(1, 8, 8, 8)
    grid = SparseGrid("density", 0.01, np.zeros((1, 3), np.int64), values, 0.0, FOG_VOLUME)
    spill = Spill(str(tmp_path))
    spill.add({"density": (grid, None)}, ["density"])
    assert np.array_equal(spill.grids()["density"].values, values)
