"""The memory estimate of a frame: counts that follow the lattice, bombs refused before any
big allocation."""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

from sph2vdb.splat import plan_frame
from sph2vdb.splat.budget import OverBudget, default_max_memory, footprint, machine_memory


def count_tiles(positions, voxel, reach):
    where = footprint(positions, voxel, reach)
    return where.occupied, where.tiles


DP = 0.02


def test_one_particle_occupies_one_tile_and_reaches_its_ring():
    voxel = DP / 2
    one = np.array([[4.5, 4.5, 4.5]]) * voxel  # the middle of tile (0, 0, 0)
    assert count_tiles(one, voxel, 5.0) == (1, 27)
    assert count_tiles(one, voxel, 12.0) == (1, 125)  # two rings of tiles
    # two particles 10 tiles apart: two rings that do not overlap
    two = np.concatenate((one, one + 80 * voxel))
    assert count_tiles(two, voxel, 5.0) == (2, 54)


def test_a_lattice_block_counts_its_tiles_and_their_ring():
    voxel = DP / 2
    axes = [DP * (0.25 + np.arange(n)) for n in (16, 8, 4)]  # 32 x 16 x 8 voxels: 4 x 2 x 1 tiles
    pos = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    occupied, near = count_tiles(pos, voxel, 5.0)
    assert (occupied, near) == (8, 6 * 4 * 3)


def test_the_estimate_grows_with_the_lattice_it_needs():
    axes = [DP * (0.5 + np.arange(40))] * 3  # 80^3 voxels at dp/2: 10^3 tiles, and a ring
    pos = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3).astype(np.float32)
    coarse = plan_frame(pos, voxel_size=DP / 2, h=DP, volumes=DP**3).whole
    fine = plan_frame(pos, voxel_size=DP / 4, h=DP, volumes=DP**3).whole
    assert coarse.tiles == 12**3 and fine.tiles == 22**3  # the tiles and one ring around them
    assert fine.working > 5 * coarse.working


@pytest.mark.parametrize(
    "settings", [{"voxel_size": 1e-5}, {"voxel_size": 1e-7}, {"half_width": 100000}]
)
def test_a_memory_bomb_is_refused_before_anything_big_is_allocated(settings):
    rng = np.random.default_rng(2)
    pos = rng.uniform(0, 1.0, (5000, 3)).astype(np.float32)
    kw = {"voxel_size": DP / 2, "h": DP, "volumes": DP**3, **settings}
    tracemalloc.start()
    try:
        with pytest.raises(OverBudget) as refused:
            plan_frame(pos, max_memory=8 << 30, **kw)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 64 << 20  # the estimate itself: megabytes, not the terabytes it refuses
    assert refused.value.needed > 1 << 40 and refused.value.bound == 8 << 30
    assert "8 GB" in str(refused.value) and "TB" in str(refused.value)


def test_the_default_bound_is_half_the_machine():
    with open("/proc/meminfo") as handle:
        total = int(handle.readline().split()[1]) * 1024
    assert machine_memory() == total
    assert default_max_memory() == total // 2


def test_a_converters_frame_whose_box_fits_is_not_counted(monkeypatch):
    """Converting (estimate=False): a frame whose bounding box fits goes at once uncounted;
    one whose box does not fit is counted, and goes at once when its tiles fit."""
    import sph2vdb.splat.budget as budget

    voxel = DP / 2
    one = np.array([[4.5, 4.5, 4.5]]) * voxel
    two = np.concatenate((one, one + 800 * voxel))  # 100 tiles apart: a box of a million tiles
    kw = dict(pad=5.0, halo=5.0, per_tile=(10_000, 2_000), attributes=0, unit=1)
    counted = budget.plan(two, voxel, bound=1 << 40, **kw)
    assert counted.whole.tiles == 54 and counted.block_tiles is None
    calls = []
    real = budget.footprint
    monkeypatch.setattr(budget, "footprint", lambda *a: calls.append(a) or real(*a))
    # a bound the box fits: at once, the box's figures, nothing counted
    quick = budget.plan(two, voxel, bound=1 << 40, estimate=False, **kw)
    assert quick.block_tiles is None and not calls
    assert quick.whole.tiles >= 100**3 and quick.whole.working >= counted.whole.working
    # a bound the box does not fit but the 54 tiles do: counted, then at once
    tight = budget.plan(two, voxel, bound=10**7, estimate=False, **kw)
    assert tight.block_tiles is None and len(calls) == 1 and tight.whole.tiles == 54
