"""Surface quality of the default level set (sph2vdb.bandfilter's denoising in the splatter).

Small versions of benchmarks/bench_surface.py's scenes, measured the same way:
the level set is meshed by OpenVDB (``convertToQuads`` at iso 0) and the
figures come from the mesh's triangles.  Particles are cubic lattices of
spacing dp jittered by a normal deviate of 0.1 dp per axis; voxel = dp / 2,
h = dp.
"""

from __future__ import annotations

import numpy as np
import pytest

from sph2vdb.splat import DENOISE, bandfilter, levelset, splat_frame
from sph2vdb.splat.grids import TILE

DP = 0.02
VOXEL = DP / 2


def jittered(counts, seed):
    axes = [(np.arange(n) + 0.5) * DP for n in counts]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    return grid + np.random.default_rng(seed).normal(0.0, 0.1 * DP, grid.shape)


def surface_of(points, **options):
    return splat_frame(points, voxel_size=VOXEL, h=DP, volumes=DP**3, density=False, **options)[
        "surface"
    ]


def mesh(grid):
    """Triangles ``(a, b, c)`` of OpenVDB's mesh of the level set, each (F, 3)."""
    from sph2vdb.vdb import to_openvdb

    points, quads = to_openvdb(grid).convertToQuads(0.0)
    points = np.asarray(points, np.float64)
    quads = np.asarray(quads, np.int64)
    tris = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
    return tuple(points[tris[:, i]] for i in range(3))


def faces(grid):
    a, b, c = mesh(grid)
    cross = np.cross(b - a, c - a)
    area2 = np.linalg.norm(cross, axis=1)
    keep = area2 > 0
    return (a + b + c)[keep] / 3, cross[keep] / area2[keep, None], 0.5 * area2[keep]


def top_tilt(grid, size, depth, wall=5 * DP):
    """Area-weighted RMS angle (degrees) of the normals from +Z on the top, away from the walls."""
    centre, normal, area = faces(grid)
    x, y, z = centre.T
    top = (z > depth / 2) & (np.minimum(x, y) > wall) & (np.maximum(x, y) < size - wall)
    angle = np.degrees(np.arccos(np.clip(np.abs(normal[top, 2]), 0.0, 1.0)))
    return float(np.sqrt(np.sum(area[top] * angle**2) / area[top].sum()))


def volume(grid):
    a, b, c = mesh(grid)
    return abs(float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum()) / 6.0)


def test_still_pool_top_tilts_under_a_degree_and_a_half():
    """The bench's 0.6 m pool gives 0.94 degrees (5.7 raw); this 0.48 m one a little more."""
    counts = (24, 24, 6)
    points = jittered(counts, seed=3)
    size, depth = counts[0] * DP, counts[2] * DP
    raw = top_tilt(surface_of(points, denoise=0.0), size, depth)
    default = top_tilt(surface_of(points), size, depth)
    assert raw > 4.0  # the ripple the denoising is there for
    assert default < 1.2


def test_one_particle_thick_sheet_keeps_its_area():
    counts = (30, 30, 1)
    points = jittered(counts, seed=4)
    centre, normal, area = faces(surface_of(points))
    rim = 3 * DP
    size = counts[0] * DP
    inner = (np.minimum(centre[:, 0], centre[:, 1]) > rim) & (
        np.maximum(centre[:, 0], centre[:, 1]) < size - rim
    )
    # both sides, projected on the sheet's plane: a hole loses both, a ripple adds nothing
    kept = np.sum(np.abs(normal[inner, 2]) * area[inner]) / (2 * (size - 2 * rim) ** 2)
    assert kept > 0.99


def test_ball_and_drop_keep_their_volume():
    # the lattice ball of radius 8 dp (16 voxels): its count of particles times dp^3 is its volume
    n, radius = 10, 8 * DP
    axis = (np.arange(-n, n) + 0.5) * DP
    grid = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3)
    ball = grid[np.linalg.norm(grid, axis=1) < radius] + [0.0031, 0.0017, 0.0043]
    raw, default = volume(surface_of(ball, denoise=0.0)), volume(surface_of(ball))
    true = len(ball) * DP**3
    assert abs(raw / true - 1) < 0.025
    # the Gaussian shrinks a ball by sigma^2 / R: 0.56 voxel (10 % of the volume) here without
    # the curvature correction, which puts back most of it
    assert abs(default / true - 1) < 0.035
    # a drop of 2 x 2 x 2 particles: the bound keeps it (the Gaussian alone would erase it),
    # though smaller: its values move by half a voxel, its crossings further (the field of so
    # small a drop is flatter than a distance)
    drop = grid[(np.abs(grid) < DP).all(axis=1)] + 0.5
    raw, default = volume(surface_of(drop, denoise=0.0)), volume(surface_of(drop))
    assert 0.25 * raw < default < raw


def top_heights(grid):
    """The highest crossing (world z) of each (i, j) column of voxels, by interpolation."""
    values, lo = grid.to_dense()
    columns = {}
    for i in range(values.shape[0]):
        for j in range(values.shape[1]):
            col = values[i, j]
            hits = np.flatnonzero((col[:-1] < 0) & (col[1:] >= 0))
            if len(hits):
                k = hits[-1]
                z = k + col[k] / (col[k] - col[k + 1])
                columns[(i + lo[0], j + lo[1])] = (z + lo[2]) * grid.voxel_size
    return columns


def test_a_thin_sheet_is_thinned_by_the_bound_not_opened():
    # the Gaussian alone would close this sheet (its half thickness is about one voxel)
    points = jittered((16, 16, 1), seed=5)
    raw = top_heights(surface_of(points, denoise=0.0))
    default = top_heights(surface_of(points))
    inner = [key for key in raw if min(key) * VOXEL > 3 * DP and max(key) * VOXEL < 13 * DP]
    assert len(inner) > 300
    assert all(key in default for key in inner)  # no hole
    change = np.abs([default[key] - raw[key] for key in inner]) / VOXEL
    # values move by at most the bound; a crossing moves further where the field is flatter
    # than a distance, as inside a sheet this thin
    assert np.median(change) < bandfilter.BOUND + 0.05
    assert change.max() < 2 * bandfilter.BOUND
    assert change.mean() > 0.1  # it does move: the sheet is thinned, not left alone


def test_translation_by_part_of_a_voxel_barely_changes_the_denoised_surface():
    points = jittered((16, 16, 6), seed=6) + 0.1
    step = np.array([0.3, 0.2, 0.1]) * VOXEL
    base = top_heights(surface_of(points))
    moved = top_heights(surface_of(points + step))
    lo, hi = 0.1 + 5 * DP, 0.1 + 11 * DP
    diff = [
        moved[key] - base[key] - step[2]
        for key in base
        if key in moved and lo < key[0] * VOXEL < hi and lo < key[1] * VOXEL < hi
    ]
    assert len(diff) > 100
    # heights at the same columns: the translation's lateral part samples a tilt of under a
    # degree, 0.3 voxel across, so almost all of what is left is the surface changing
    assert np.sqrt(np.mean(np.square(diff))) / VOXEL < 0.06


def test_a_tilted_plane_stays_where_it_was():
    # a signed distance to a tilted plane over 6 x 6 x 6 tiles
    coords = np.stack(np.meshgrid(*[np.arange(6)] * 3, indexing="ij"), -1).reshape(-1, 3)
    local = np.stack(np.meshgrid(*[np.arange(TILE)] * 3, indexing="ij"), -1)
    where = coords[:, None, None, None, :] * TILE + local[None]
    normal = np.array([0.3, 0.2, 0.93])
    normal /= np.linalg.norm(normal)
    raw = (where @ normal - (24.0 * normal.sum() + 0.3)).astype(np.float32)
    table = levelset.neighbour_table(coords)
    tiles, phi, sub = levelset.redistance(raw, table, 3.0)
    out = levelset.solve(bandfilter.denoise(phi, sub, 3.0, DENOISE), sub, 3.0)
    inner = (where[tiles] >= 16).all(axis=-1) & (where[tiles] < 32).all(axis=-1)
    near = inner & (np.abs(phi) < 1.0)
    assert near.sum() > 500
    assert np.abs(out - phi)[near].max() < 0.05


def test_bad_widths_are_refused():
    points = jittered((4, 4, 4), seed=0)
    with pytest.raises(ValueError, match="denoise"):
        surface_of(points, denoise=5.0)
    with pytest.raises(ValueError, match="denoise"):
        surface_of(points, denoise=-1.0)
