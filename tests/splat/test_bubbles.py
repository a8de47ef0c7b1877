"""Filling of small air pockets enclosed by water (sph2vdb.splat.bubbles; fill_bubbles)."""

from __future__ import annotations

import numpy as np
import pytest

from sph2vdb.splat import bubbles, levelset, splat_frame
from sph2vdb.splat.grids import TILE

DP = 0.02
VOXEL = DP / 2
COUNTS = (16, 16, 12)
OFFSET = (0.0031, 0.0017, 0.0043)  # keeps lattice and voxels out of step
CENTRE = np.array([8.0, 8.0, 6.0]) * DP + OFFSET


def pool(void_radius=1.7, shaft=False):
    """A lattice block with the particles within ``void_radius`` dp of its centre removed.

    With ``shaft`` the particles of a 2 x 2 column from the void up to the top go too, so
    that the void opens to the air above.
    """
    axes = [(np.arange(n) + 0.5) * DP + o for n, o in zip(COUNTS, OFFSET, strict=True)]
    points = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    keep = np.linalg.norm(points - CENTRE, axis=1) > void_radius * DP
    if shaft:
        column = np.abs(points[:, :2] - CENTRE[:2]).max(axis=1) < DP
        keep &= ~(column & (points[:, 2] > CENTRE[2]))
    return points[keep], int((~keep).sum())


def value_at(grid, point):
    """The level set at a world point as Blender reads it (after OpenVDB's sign flood fill)."""
    from sph2vdb.vdb import to_openvdb

    vdb = to_openvdb(grid)
    return vdb.getAccessor().getValue(tuple(int(round(c / VOXEL)) for c in point))


def surface(points, **options):
    return splat_frame(points, voxel_size=VOXEL, h=DP, volumes=DP**3, density=False, **options)[
        "surface"
    ]


def test_a_small_void_in_a_pool_is_filled():
    points, removed = pool()
    assert removed == 32  # a void of 32 dp^3 (less: the kernels reach into it)
    kept = surface(points)
    assert value_at(kept, CENTRE) > 0  # the default keeps the air pocket
    filled = surface(points, fill_bubbles=40 * DP**3)
    assert value_at(filled, CENTRE) < 0  # now water
    # nothing else moved: the pool's faces are where they were (the second redistancing
    # re-estimates the interface voxels, by up to 0.07 voxel)
    values = {tuple(o): v for o, v in zip(kept.origins.tolist(), kept.values, strict=True)}
    far = np.linalg.norm(filled.origins * VOXEL + TILE * VOXEL / 2 - CENTRE, axis=1) > 6 * DP
    edge = 0.99 * kept.background  # beyond it a voxel may be stored inactive, either sign
    for origin, tile in zip(filled.origins[far].tolist(), filled.values[far], strict=True):
        before = values[tuple(origin)]
        band = np.abs(before) < edge
        np.testing.assert_allclose(tile[band], before[band], atol=0.1 * VOXEL)
        assert np.all(np.abs(tile[~band]) > edge - 0.05 * VOXEL)


def test_a_void_above_the_threshold_is_kept():
    points, _ = pool()
    assert value_at(surface(points, fill_bubbles=2 * DP**3), CENTRE) > 0


def test_an_open_pocket_is_kept_whatever_the_threshold():
    points, _ = pool(shaft=True)
    grid = surface(points, fill_bubbles=1e6 * DP**3)  # more than all the air around
    assert value_at(grid, CENTRE) > 0
    # the shaft is still open too: air halfway up it
    assert value_at(grid, CENTRE + [0.0, 0.0, 3 * DP]) > 0
    assert value_at(grid, CENTRE + [4 * DP, 0.0, 0.0]) < 0  # and the water is still water


def test_regions_tell_enclosed_from_open_across_tiles():
    # two tiles side by side, water everywhere but one pocket straddling their face and one
    # region at the outer face of the second tile (open: no tile beyond it)
    phi = -np.ones((2, TILE, TILE, TILE), np.float32)
    phi[0, 7, 3:5, 3:5] = 1.0
    phi[1, 0, 3:5, 3:5] = 1.0  # the pocket: 8 voxels over the shared face
    phi[1, 7, 0, 0] = 1.0  # touches the missing tile at +x: open
    coords = np.array([[0, 0, 0], [1, 0, 0]])
    found = bubbles.regions(phi, levelset.neighbour_table(coords))
    assert sorted(zip(found.size.tolist(), found.enclosed.tolist(), strict=True)) == [
        (1, False),
        (8, True),
    ]
    assert bubbles.fill(phi, levelset.neighbour_table(coords), 8, -3.0) == 1
    assert phi[0, 7, 3, 3] == -3.0 and phi[1, 0, 4, 4] == -3.0 and phi[1, 7, 0, 0] == 1.0


def test_fill_bubbles_must_be_a_volume():
    with pytest.raises(ValueError, match="fill_bubbles"):
        surface(np.zeros((1, 3)), fill_bubbles=-1.0)
