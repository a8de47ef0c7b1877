"""Ellipsoidal kernels after Yu & Turk 2013 (sph2vdb.splat.anisotropy, ``surface="anisotropic"``).

Particles are cubic lattices of spacing dp (jittered by 0.1 dp where said), whose
continuum ends half a spacing beyond the outermost centres; voxel = dp / 2, h = dp.
"""

from __future__ import annotations

import numpy as np
import pytest

from sph2vdb.splat import anisotropy, splat_frame
from sph2vdb.splat.anisotropy import eigen_symmetric, ellipsoids

DP = 0.02
VOXEL = DP / 2
OFFSET = np.array([0.0031, 0.0017, 0.0043])  # keeps lattice and voxels out of step


def lattice(counts, jitter=0.0, seed=0):
    axes = [(np.arange(n) + 0.5) * DP for n in counts]
    points = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3) + OFFSET
    return points + np.random.default_rng(seed).normal(0.0, jitter * DP, points.shape)


def surface(points, **options):
    options = {"denoise": 0.0, **options}
    return splat_frame(points, voxel_size=VOXEL, h=DP, volumes=DP**3, density=False,
                       surface="anisotropic", **options)["surface"]  # fmt: skip


def column_crossings(grid):
    """Per (i, j) column of voxels: the world z of its crossings, by linear interpolation."""
    values, lo = grid.to_dense()
    out = {}
    for i in range(values.shape[0]):
        for j in range(values.shape[1]):
            col = values[i, j]
            k = np.flatnonzero((col[:-1] < 0) != (col[1:] < 0))
            z = (k + col[k] / (col[k] - col[k + 1]) + lo[2]) * VOXEL
            out[(i + lo[0], j + lo[1])] = z
    return out


def test_eigen_symmetric_matches_numpy():
    rng = np.random.default_rng(1)
    for _ in range(20):
        a = rng.normal(size=(3, 3))
        a = a @ a.T
        values, vectors = eigen_symmetric(a)
        np.testing.assert_allclose(values, np.linalg.eigvalsh(a)[::-1], rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(vectors @ np.diag(values) @ vectors.T, a, atol=1e-10)
    values, _ = eigen_symmetric(np.diag([1.0, 3.0, 2.0]))  # already diagonal: sorted only
    assert values.tolist() == [3.0, 2.0, 1.0]


def test_a_lattice_gets_round_kernels_inside_and_flat_ones_on_top():
    points = lattice((20, 20, 12))
    kernels = ellipsoids(points, DP, DP)
    middle = np.argmin(np.linalg.norm(points - points.mean(axis=0), axis=1))
    # k_s: inside, the round kernel of h = BASE splatting h
    np.testing.assert_allclose(kernels.inverse[middle], np.eye(3) / anisotropy.BASE, atol=1e-3)
    assert kernels.scale[middle] == pytest.approx(anisotropy.BASE**-3, rel=3e-3)
    top = np.argmin(np.linalg.norm(points - [0.2, 0.2, 0.24] - OFFSET, axis=1))
    inverse = kernels.inverse[top] * anisotropy.BASE
    assert inverse[2, 2] > 2.0 and abs(inverse[0, 0] - 1) < 0.1  # short along the normal only
    assert np.abs(inverse - np.diag(np.diag(inverse))).max() < 1e-4  # axes along x, y, z
    # pulled into the water by lam times its neighbours' mean's offset
    assert -1.0 * DP < kernels.centres[top, 2] - points[top, 2] < -0.8 * DP


def test_a_lone_particle_gets_the_small_round_kernel():
    points = np.concatenate((lattice((12, 12, 6)), [[1.0, 1.0, 1.0]]))
    kernels = ellipsoids(points, DP, DP)
    small = anisotropy.BASE * anisotropy.K_N
    np.testing.assert_allclose(kernels.inverse[-1], np.eye(3) / small, rtol=1e-6)
    np.testing.assert_allclose(kernels.centres[-1], points[-1])  # no neighbours to move to
    assert kernels.scale[-1] == pytest.approx(small**-3)


@pytest.mark.parametrize("kernel_name", ["wendland", "cubic"])
@pytest.mark.parametrize("lift", [0.0, 0.6])  # voxels: the face's place between voxel centres
def test_a_flat_slab_top_lies_half_a_spacing_above_its_top_centres(kernel_name, lift):
    counts = (24, 24, 8)
    top = OFFSET[2] + counts[2] * DP + lift * VOXEL  # the continuum's top
    points = lattice(counts) + [0.0, 0.0, lift * VOXEL]
    heights = column_crossings(surface(points, kernel=kernel_name))
    inner = [z.max() for (i, j), z in heights.items() if len(z)
             and 6 * DP < i * VOXEL - OFFSET[0] < 18 * DP
             and 6 * DP < j * VOXEL - OFFSET[1] < 18 * DP]  # fmt: skip
    assert len(inner) > 500
    # kernels of the splatter's own h (flatter than a voxel) put it 0.3 voxel off at lift 0.6
    error = (np.array(inner) - top) / VOXEL
    assert np.abs(error).max() < 0.05


def crossings(grid):
    """World points of the zero crossings along every grid line with both ends in the band."""
    values, lo = grid.to_dense()
    band = np.abs(values) < 0.999 * grid.background  # tiles not stored read as background
    found = []
    for axis in range(3):
        a, inside = np.moveaxis(values, axis, 0), np.moveaxis(band, axis, 0)
        hit = ((a[:-1] < 0) != (a[1:] < 0)) & inside[:-1] & inside[1:]
        index = np.argwhere(hit).astype(float)
        index[:, 0] += a[:-1][hit] / (a[:-1][hit] - a[1:][hit])
        order = [axis] + [x for x in range(3) if x != axis]
        found.append((index[:, np.argsort(order)] + lo) * grid.voxel_size)
    return np.concatenate(found)


def test_a_lattice_ball_keeps_its_radius():
    n, radius = 12, 9.6 * DP
    axis = (np.arange(-n, n) + 0.5) * DP
    points = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3)
    ball = points[np.linalg.norm(points, axis=1) < radius] + OFFSET
    error = (np.linalg.norm(crossings(surface(ball)) - OFFSET, axis=1) - radius) / VOXEL
    assert len(error) > 3000
    assert abs(error.mean()) < 0.15  # as the other methods (the staircase of the lattice)
    assert np.abs(error).max() < 1.0


def test_a_sheet_one_particle_thick_is_kept_whole():
    counts = (30, 30, 1)
    heights = column_crossings(surface(lattice(counts, jitter=0.1, seed=4)))
    rim = 3 * DP
    inner = [(i, j) for (i, j) in heights
             if rim < i * VOXEL - OFFSET[0] < counts[0] * DP - rim
             and rim < j * VOXEL - OFFSET[1] < counts[1] * DP - rim]  # fmt: skip
    assert len(inner) > 2000
    # every column through the sheet crosses it twice: water between, no hole
    assert all(len(heights[key]) == 2 for key in inner)
    # thicker than the particle it samples (1 dp): the outward shift calibrated on a bulk's
    # face (0.8 dp) applies on both sides, where the sheet's centres did not move in
    thickness = np.array([np.ptp(heights[key]) for key in inner]) / DP
    assert 2.0 < thickness.min() and thickness.max() < 3.0


def test_the_converter_does_not_denoise_anisotropic_surfaces_by_default():
    from sph2vdb.frame import ParticleFrame
    from sph2vdb.pipeline.settings import ConvertSettings

    frame = ParticleFrame(positions=lattice((4, 4, 4)).astype(np.float32), source="lattice")
    anisotropic = ConvertSettings(dp=DP, surface="anisotropic").resolved(frame)
    assert anisotropic.surface_denoise == 0.0  # the filter would open its sheets
    assert ConvertSettings(dp=DP).resolved(frame).surface_denoise == 3.0
    chosen = ConvertSettings(dp=DP, surface="anisotropic", surface_denoise=2.0).resolved(frame)
    assert chosen.surface_denoise == 2.0


def test_blocks_give_the_surface_of_the_whole_frame():
    # each block's halo holds its kernels' whole neighbourhoods (4 h beyond the band's reach);
    # blocks of 8 tiles: with smaller ones every block splats about the whole of so small a frame
    points = np.concatenate((lattice((40, 6, 6), jitter=0.1, seed=2), [[0.5, 0.06, 0.3]]))
    from sph2vdb.splat.blocks import split

    assert len(list(split(points, VOXEL, 8, 0, 8.0))) > 1  # the frame spans several blocks
    whole = surface(points, fill_bubbles=8 * DP**3)
    blocked = surface(points, fill_bubbles=8 * DP**3, block_tiles=8)
    assert np.array_equal(whole.origins, blocked.origins)
    assert whole.values.tobytes() == blocked.values.tobytes()
