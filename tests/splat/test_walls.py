"""Water against a tank's walls (sph2vdb.splat.walls): flat on the wall face, level up to it.

The particles are a cubic lattice of spacing dp whose outer layers lie 0.9 dp off
the walls, as DualSPHysics' boundary particles leave them (a wall face is half a
dp beyond its boundary particles; the fluid's first layer settles 0.8 - 1 dp from
it).  Splatted alone, such a block ends about 0.4 dp short of each wall and its
edge with the free surface is rounded over a couple of dp; with the walls its
faces must lie on the wall planes and its top run level up to them.
"""

from __future__ import annotations

import numpy as np
import pytest

from sph2vdb.splat import splat_frame
from sph2vdb.splat.walls import (
    box,
    clip_values,
    convex_wall,
    ghost_sources,
    inside_share,
    with_ghosts,
)

DP = 0.01
VOXEL = DP / 2
GAP = 0.9 * DP  # the first fluid layer's distance from a wall face
TANK = np.array([0.15, 0.11, 0.2]) + 2 * GAP  # inner size: the lattice fits it with GAP each side
DEPTH = 0.08
SETTINGS = {"voxel_size": VOXEL, "h": DP, "volumes": DP**3}


def tank_wall():
    vertices, faces = box((0, 0, 0), TANK, lid=False)
    return convex_wall(vertices, faces, container=True, name="tank")


def block(lo, hi):
    """Lattice points from ``lo + GAP`` to at most ``hi - GAP`` (z: up to ``hi`` exactly)."""
    axes = [np.arange(lo[a] + GAP, hi[a] - GAP + 1e-9, DP) for a in range(3)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)


def pool():
    """The block in the tank and its top's height (half a spacing above the top layer)."""
    points = block((0, 0, 0), (TANK[0], TANK[1], DEPTH))
    return points, points[:, 2].max() + 0.5 * DP


def crossings_along(values, lo, axis, at):
    """World positions along ``axis`` where the level set crosses zero, on the line ``at``."""
    index = [int(round(c / VOXEL)) - lo[i] for i, c in enumerate(at)]
    index[axis] = slice(None)
    line = values[tuple(index)]
    found = []
    for i in range(len(line) - 1):
        a, b = float(line[i]), float(line[i + 1])
        if (a < 0) != (b < 0):
            found.append((lo[axis] + i + a / (a - b)) * VOXEL)
    return np.array(found)


def surface_of(points, tank):
    grids = splat_frame(points, tank=tank, **SETTINGS)
    return grids["surface"].to_dense()


def test_side_faces_lie_on_the_wall_planes_and_are_flat():
    points, _ = pool()
    values, lo = surface_of(points, (tank_wall(),))
    found = []
    for x in np.arange(0.03, 0.131, 0.01):
        for z in np.arange(0.01, 0.061, 0.01):  # below the top's edge
            hits = crossings_along(values, lo, 1, (x, 0.06, z))
            found.append((hits.min(), TANK[1] - hits.max()))
    error = np.abs(np.array(found)) / VOXEL
    # alone the faces sit 0.4 dp = 0.8 voxel short of the walls
    assert error.max() < 0.05, error.max()


def test_free_surface_stays_level_up_to_the_wall():
    points, height = pool()
    values, lo = surface_of(points, (tank_wall(),))
    mid = crossings_along(values, lo, 2, (0.08, 0.06, 0.0)).max()
    assert abs(mid - height) < 0.25 * VOXEL
    for x, y in [(0.08, VOXEL), (0.08, TANK[1] - VOXEL), (VOXEL, 0.06), (VOXEL, VOXEL)]:
        # a voxel off a wall, and in the corner of two: alone the edge is rounded 2-3 voxels down
        near = crossings_along(values, lo, 2, (x, y, 0.0)).max()
        assert abs(near - mid) < 0.5 * VOXEL, (x, y, (near - mid) / VOXEL)


def test_without_walls_the_block_ends_short_of_them_and_rounded():
    """The failure the walls fix, measured on the same block (guards the tests above)."""
    points, height = pool()
    values, lo = surface_of(points, ())
    short = crossings_along(values, lo, 1, (0.08, 0.06, 0.04)).min() / VOXEL
    assert 0.3 < short < 1.0
    mid = crossings_along(values, lo, 2, (0.08, 0.06, 0.0)).max()
    near = crossings_along(values, lo, 2, (0.08, VOXEL, 0.0)).max()
    assert (mid - near) / VOXEL > 1.5


def test_no_water_beyond_the_walls():
    """The ghosts' own surface, behind one wall or two (the tank's edges), is cut away."""
    points, _ = pool()
    surface = splat_frame(points, tank=(tank_wall(),), **SETTINGS)["surface"]
    values, lo = surface.to_dense()
    inside = np.argwhere(values < 0) + lo
    assert (inside * VOXEL >= -1e-9).all() and (inside * VOXEL <= TANK + 1e-9).all()
    # the level set reaches no further beyond a wall than its band, in whole tiles
    low = surface.origins.min(axis=0) * VOXEL
    high = (surface.origins.max(axis=0) + 8) * VOXEL
    assert (low >= -8 * VOXEL).all() and (high[:2] <= TANK[:2] + 16 * VOXEL).all()


def test_the_fog_is_full_up_to_the_wall_and_empty_beyond():
    points, _ = pool()
    grids = splat_frame(points, tank=(tank_wall(),), **SETTINGS)
    values, lo = grids["density"].to_dense()
    j = int(round(0.04 / VOXEL)) - lo[2]
    row = values[int(round(0.08 / VOXEL)) - lo[0], :, j]
    ys = (np.arange(len(row)) + lo[1]) * VOXEL
    inside = row[(ys > 0) & (ys < TANK[1])]
    assert inside.min() > 0.9  # alone the colour field falls to 0.5 at the block's edge
    assert (row[ys < 0] == 0).all() and (row[ys > TANK[1]] == 0).all()


def test_ghosts_mirror_the_velocity_through_the_wall():
    points, _ = pool()
    velocity = np.tile(np.float32([[1.0, 0.5, 0.25]]), (len(points), 1))
    moved, _, moved_velocity, _ = with_ghosts(
        (tank_wall(),), points, DP**3, velocity, None, 2 * DP, DP
    )
    ghosts, images = moved[len(points) :], moved_velocity[len(points) :]
    behind = [(ghosts[:, a] < 0) | (ghosts[:, a] > TANK[a]) for a in range(3)]
    for axis, mask in enumerate(behind):
        alone = mask & ~np.any([m for a, m in enumerate(behind) if a != axis], axis=0)
        expected = velocity[0].copy()
        expected[axis] *= -1  # the component through the wall turns round, the rest stays
        assert alone.any() and np.allclose(images[alone], expected)
    corner = behind[0] & behind[1]  # across two walls at the tank's edge: both turn round
    assert corner.any() and np.allclose(images[corner], [-1.0, -0.5, 0.25])


def slope():
    """A closed wedge on the floor of the tank: its slope rises from x = 0.08 to the far wall."""
    x0, x1, top = 0.08, TANK[0], 0.06
    vertices = np.array([[x0, 0, 0], [x1, 0, 0], [x1, 0, top],
                         [x0, TANK[1], 0], [x1, TANK[1], 0], [x1, TANK[1], top]])  # fmt: skip
    faces = [[0, 2, 1], [3, 4, 5], [0, 1, 4, 3], [1, 2, 5, 4], [0, 3, 5, 2]]
    return convex_wall(vertices, faces, container=False, name="beach"), (x0, x1, top)


def test_water_lies_on_a_slope_and_the_slope_does_not_cut_the_floor_beyond_its_toe():
    wedge, (x0, x1, top) = slope()
    normal = np.array([-top, 0.0, x1 - x0]) / np.hypot(top, x1 - x0)  # out of the slope, up
    points, _ = pool()
    height = points @ normal - normal @ [x0, 0, 0]
    points = points[height >= GAP]  # the solver's gap above the slope too
    assert wedge is not None and not wedge.container
    assert inside_share(wedge, points) == 0.0
    values, lo = surface_of(points, (tank_wall(), wedge))
    for x in (0.11, 0.13):  # over the slope, below the water's top
        hit = crossings_along(values, lo, 2, (x, 0.06, 0.0)).min()
        expected = top * (x - x0) / (x1 - x0)
        assert abs(hit - expected) < 0.1 * VOXEL / normal[2], (x, hit, expected)
    # beyond the toe the water goes down to the floor as it does without the slope
    floor = crossings_along(values, lo, 2, (0.05, 0.06, 0.0)).min()
    assert abs(floor) < 0.05 * VOXEL
    # and its particles there, near the slope's plane but not over the slope, get no image
    source = ghost_sources((wedge,), points, 3 * DP, DP).source
    slope_rows = source[np.abs(height[height >= GAP][source]) < 3 * DP]
    feet = points[slope_rows] - np.outer(points[slope_rows] @ normal - normal[0] * x0, normal)
    assert len(feet) and feet[:, 0].min() >= x0 - 1e-9


def test_convex_wall_refuses_what_is_not_a_convex_solid():
    vertices, faces = box((0, 0, 0), (1, 1, 1), lid=False)
    assert convex_wall(vertices, faces, container=True) is not None  # a tank without a lid
    assert convex_wall(vertices, faces[1:2], container=False) is None  # one face: no solid
    # an L-shaped prism: one of its corners lies beyond a face's plane
    outline = [(0, 0), (2, 0), (2, 1), (1, 1), (1, 2), (0, 2)]
    vertices = np.array([(x, y, z) for z in (0, 1) for x, y in outline], float)
    faces = [list(range(6))[::-1], list(range(6, 12))]
    faces += [[i, (i + 1) % 6, 6 + (i + 1) % 6, 6 + i] for i in range(6)]
    assert convex_wall(vertices, faces, container=False) is None


def test_ghosts_stay_near_the_walls_and_clip_covers_only_near_tiles():
    points, _ = pool()
    reach = 2 * DP
    moved, volumes, _, _ = with_ghosts((tank_wall(),), points, DP**3, None, None, reach, DP)
    ghosts = moved[len(points) :]
    assert len(ghosts) and np.ndim(volumes) == 0
    # every ghost is behind a wall (or two), within reach of it
    outside = np.maximum(-ghosts, ghosts - TANK).max(axis=1)
    assert (outside > 0).all() and (outside < reach).all()
    # a tile at the tank's corner, one deep inside, one above the open top
    origins = np.array([[0, 0, 0], [8, 8, 8], [0, 8, 80]])
    tiles, clip = clip_values((tank_wall(),), origins, VOXEL, 3.0, 3 * VOXEL)
    assert list(tiles) == [0, 2]  # deeper inside than the band: left out
    assert clip[0, 0, 0, 0] == pytest.approx(0.0) and clip[0, 7, 7, 7] == pytest.approx(-7.0)
    # above the open top only the floor counts, not the side walls' planes
    assert clip[1].max() == pytest.approx(-80.0) and clip[1, 0, 0, 7] == pytest.approx(-87.0)


def test_blocks_give_the_grids_of_the_whole_frame_with_walls():
    points, _ = pool()
    velocity = np.tile(np.float32([[0.3, 0.1, 0.0]]), (len(points), 1))
    kw = {**SETTINGS, "velocity": velocity, "velocity_voxel_size": DP, "tank": (tank_wall(),),
          "attributes": {"Press": np.linspace(0, 1, len(points), dtype=np.float32)}}  # fmt: skip
    whole = splat_frame(points, **kw)
    blocked = splat_frame(points, block_tiles=2, **kw)
    assert list(whole) == list(blocked)
    for name, grid in whole.items():
        assert np.array_equal(grid.origins, blocked[name].origins), name
        assert grid.values.tobytes() == blocked[name].values.tobytes(), name
