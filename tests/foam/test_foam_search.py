"""The diffuse particles' fluid search: the sub-step grid, the fused sub-step, the thread split."""

from __future__ import annotations

import numba
import numpy as np
import pytest
from helpers.foam_reference import advect, fluid_neighbourhood
from helpers.foam_scenes import DP, lattice

import sph2vdb.foam.search.threads as threads
from sph2vdb.foam.physics.advection import advance, sample
from sph2vdb.foam.physics.classify import DEAD, classify_counts
from sph2vdb.foam.search.fluidgrid import FluidGrid

R = 2 * DP
G = (0.0, 0.0, -9.81)


def brute_counts(queries, fluid):
    d2 = ((queries[:, None, :] - fluid[None, :, :].astype(np.float32)) ** 2).sum(-1)
    return (d2 < R * R).sum(1)


def moving_fluid(seed=0):
    """A block of water with a swirl in it, float32 as frames are."""
    rng = np.random.default_rng(seed)
    pos = (lattice(12, 10, 8) + rng.normal(scale=0.1 * DP, size=(960, 3))).astype(np.float32)
    vel = np.stack([np.sin(9 * pos[:, 2]), np.cos(7 * pos[:, 0]), 0.3 * pos[:, 1]], axis=1)
    return pos, vel.astype(np.float32)


def queries_around(pos, m, seed=1):
    rng = np.random.default_rng(seed)
    return pos[rng.integers(0, len(pos), m)] + rng.uniform(-3 * DP, 3 * DP, (m, 3))


def test_strays_far_points_and_nan_are_searched_exactly():
    fluid = lattice(14, 14, 10) + 0.3217 * DP
    # Stray fluid particles far off in every direction: the grid's box becomes
    # huge, so its cells are coarsened, and points beyond it sit in border cells.
    strays = np.array([[400.0, -350.0, 220.0], [-300.0, 500.0, -410.0], [400.0, -350.0, 220.01]])
    fluid = np.vstack([fluid, strays])
    rng = np.random.default_rng(2)
    queries = np.vstack([
        rng.uniform(fluid[:-3].min(0) - 3 * DP, fluid[:-3].max(0) + 3 * DP, size=(2000, 3)),
        strays + [0.01, 0.0, 0.0],  # beside the strays
        [[400.0, -350.0, 220.005], [1e7, 1e7, 1e7], [-5.0, 0.1, 0.1]],  # far beyond the box
    ])  # fmt: skip
    grid = FluidGrid(fluid, np.zeros_like(fluid), R)
    assert grid.inv[0] < 1.0 / (2 * R)  # coarsened
    grid.bin(0.0)
    counts, _ = sample(grid, queries)
    want = brute_counts(queries, fluid)
    assert np.mean(counts != want) < 1e-3  # float32 ties only
    assert counts[-6:].tolist() == [2, 1, 2, 2, 0, 0]
    nan, _ = sample(grid, np.array([[np.nan, 0.1, 0.1], [0.1, np.inf, 0.1]]))
    assert nan.tolist() == [0, 0]
    empty = FluidGrid(np.zeros((0, 3)), np.zeros((0, 3)), R)
    empty.bin(0.0)
    assert sample(empty, queries[:5])[0].tolist() == [0] * 5


def test_binning_at_a_substep_is_binning_the_moved_fluid():
    pos, vel = moving_fluid()
    queries = queries_around(pos, 3000)
    back = 0.0137
    grid = FluidGrid(pos, vel, R, back_max=0.02)
    moved = grid.bin(back)
    # The emission's positions, as the generator computed them before.
    assert np.array_equal(moved, pos - np.float32(back) * vel)
    counts, mean = sample(grid, queries)
    direct_counts, direct_mean = fluid_neighbourhood(queries, moved.copy(), vel, R)
    assert np.array_equal(counts, direct_counts)
    assert np.array_equal(counts, brute_counts(queries, moved)) or (
        np.mean(counts != brute_counts(queries, moved)) < 1e-3
    )
    assert np.abs(mean - direct_mean).max() < 1e-5  # same sums, other lanes
    only, none = sample(grid, queries, velocity=False)
    assert np.array_equal(only, counts) and not none.any()


@pytest.mark.parametrize("clamp", [False, True])
def test_fused_substep_is_search_classify_then_advect(clamp):
    pos, vel = moving_fluid(3)
    grid = FluidGrid(pos, vel, R, back_max=0.01)
    grid.bin(0.004)
    rng = np.random.default_rng(4)
    m = 4000
    x = queries_around(pos, m, 5)
    x[:50] += [0.0, 0.0, 0.3]  # spray high above
    v = rng.normal(size=(m, 3))
    life = rng.uniform(-0.01, 0.05, m)  # some expire now
    types = np.zeros(m, np.uint8)
    types[::97] = DEAD  # removed in an earlier sub-step: left alone
    box = (pos.min(0) - 0.01, pos.max(0) + 0.01)  # some leave it
    dt = 0.01

    counts, mean = sample(grid, x)
    want_types = classify_counts(counts, 6, 20)
    wx, wv, wl = x.copy(), v.copy(), life.copy()
    advect(wx, wv, want_types, mean, wl, dt, G, 0.8, 10.0)
    inside = ((wx >= box[0]) & (wx <= box[1])).all(axis=1)
    if clamp:
        wv[(wx < box[0]) & (wv < 0)] = 0.0
        wv[(wx > box[1]) & (wv > 0)] = 0.0
        np.clip(wx, box[0], box[1], out=wx)
        keep = wl > 0
    else:
        keep = (wl > 0) & inside
    live = types != DEAD

    got_x, got_v, got_l, got_t = x.copy(), v.copy(), life.copy(), types.copy()
    expired, lost, removed = advance(got_x, got_v, got_t, got_l, grid, dt, G, 0.8, 10.0, 6, 20,
                                     box, clamp)  # fmt: skip
    assert np.array_equal(got_x[live], wx[live]) and np.array_equal(got_v[live], wv[live])
    assert np.array_equal(got_l[live], wl[live])
    assert np.array_equal(got_x[~live], x[~live]) and np.array_equal(got_l[~live], life[~live])
    assert np.array_equal(got_t[live & keep], want_types[live & keep])
    assert np.all(got_t[~(live & keep)] == DEAD)
    assert expired == np.count_nonzero(live & (wl <= 0)) > 0
    assert lost == (0 if clamp else np.count_nonzero(live & (wl > 0) & ~inside))
    assert removed == np.count_nonzero(live & ~keep)
    assert clamp or lost > 0


def test_parts_and_thread_counts_give_the_same_bits(monkeypatch):
    pos, vel = moving_fluid(6)
    grid = FluidGrid(pos, vel, R, back_max=0.01)
    grid.bin(0.01)
    x0 = queries_around(pos, 20_000, 7)
    out = []
    monkeypatch.setattr(threads, "MIN_PART", 100)  # many parts even for this small case
    before = numba.get_num_threads()
    for n_threads in sorted({1, before}):
        numba.set_num_threads(n_threads)
        try:
            x, v, life = x0.copy(), np.zeros_like(x0), np.full(len(x0), 1.0)
            types = np.zeros(len(x0), np.uint8)
            advance(x, v, types, life, grid, 0.01, G, 0.8, 10.0, 6, 20, (x0.min(0), x0.max(0)),
                    False)  # fmt: skip
            counts, mean = sample(grid, x)
            out.append((x, v, types, life, counts, mean))
        finally:
            numba.set_num_threads(before)
    for a, b in zip(out[0], out[-1], strict=True):
        assert np.array_equal(a, b)


def reference_cells(points, grid):
    """Each point's grid cell (clamped into the grid), in NumPy."""
    f = np.floor((points.astype(np.float64) - grid.lo) * grid.inv)
    ijk = np.clip(f, 0, grid.dims - 1).astype(np.int64)
    return (ijk[:, 0] * grid.dims[1] + ijk[:, 1]) * grid.dims[2] + ijk[:, 2]


@pytest.mark.parametrize("parts", [1, 3])
def test_counting_sorts_are_the_stable_cell_order_for_any_parts(parts):
    pos, vel = moving_fluid(3)
    back = 0.009
    grid = FluidGrid(pos, vel, R, back_max=0.02)
    ncell = int(np.prod(grid.dims))
    grid._counts = np.empty((parts, ncell), np.int32)  # the parts the threads would take
    moved = grid.bin(back)
    cells = reference_cells(moved, grid)
    order = np.argsort(cells, kind="stable")
    assert np.array_equal(grid.soa[:3, : len(pos)], moved[order].T)
    assert np.array_equal(grid.soa[3:, : len(pos)], vel[order].T)
    assert np.array_equal(grid.start, np.searchsorted(cells[order], np.arange(ncell + 1)))
    queries = queries_around(pos, 2000, 4)
    keep = np.random.default_rng(5).random(len(queries)) < 0.6
    kept = np.flatnonzero(keep)
    expected = kept[np.argsort(reference_cells(queries[kept], grid), kind="stable")]
    assert np.array_equal(grid.order(queries, keep), expected)
