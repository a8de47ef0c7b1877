"""The gather against a direct sum over every particle, for each of its compiled variants.

A restructured or faster gather must give the grids of the definition: at every voxel of
every tile, the kernel-weighted sums over all particles (not only the candidates the
binning hands it), computed here in float64 with NumPy.  The gather sums in float32 in
an order its vector loops choose (which depends on the CPU), so the comparison allows
float32 rounding; a candidate missed or counted twice is a change far beyond it.  Where
the level set's rules switch (no weight at all, a colour field of exactly 1/2, a
distance of 0) a rounding may tip the rule, and those few voxels are left out.
"""

from __future__ import annotations

import importlib

import numpy as np
import pytest

import sph2vdb.splat as splat
from sph2vdb.splat import splat_frame
from sph2vdb.splat.gather import COLOUR_FIELD, SPHERES, ZHU_BRIDSON
from sph2vdb.splat.grids import TILE
from sph2vdb.splat.kernels import CUBIC_SPLINE, SUPPORT

# (kernel, surface, velocity voxel / voxel, attribute): the default, and the other branches
CASES = [
    ("wendland", "zhu-bridson", 2, False),
    ("cubic", "zhu-bridson", 1, True),
    ("wendland", "spheres", 1, False),
    ("cubic", "colour-field", 4, True),
]


def particles():
    """A jittered block with a sparse spray above it: full, partial and empty supports."""
    rng = np.random.default_rng(3)
    axes = [np.arange(n) * 0.01 + 0.005 for n in (14, 10, 9)]
    block = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    block += rng.uniform(-5e-4, 5e-4, block.shape)
    spray = rng.uniform([0, 0, 0.1], [0.14, 0.1, 0.16], (150, 3))
    points = np.vstack([block, spray])
    velocity = np.cross(points - points.mean(0), [0.0, 0.0, 1.0]) + [0.5, 0.0, -0.2]
    return points, velocity


def recorded_gather(monkeypatch, run):
    """The arguments of the one gather call ``run()`` makes, after the call filled them."""
    seen = []
    real = splat.gather

    def recording(*args):
        real(*args)
        seen.append(args)

    monkeypatch.setattr(splat, "gather", recording)
    run()
    (args,) = seen
    return args


def _shape(kind, q):
    if kind == CUBIC_SPLINE:
        return 0.25 * np.maximum(2 - q, 0) ** 3 - np.maximum(1 - q, 0) ** 3
    return np.maximum(1 - q / 2, 0) ** 4 * (2 * q + 1)


def direct_sums(lookup, particles, splatting):
    """Per tile: its voxels' weight sums, weighted averages of the values, offsets from the
    weighted mean position and distances to the nearest particle, over every particle."""
    u = particles.u.astype(np.float64)
    mass = np.broadcast_to(particles.volume.astype(np.float64), len(u)) * splatting.norm
    columns = [particles.velocity] if len(particles.velocity) else []
    values = np.hstack([*columns, particles.attrs]).astype(np.float64)
    offsets = np.stack(np.meshgrid(*(np.arange(TILE),) * 3, indexing="ij"), -1).reshape(-1, 3)
    reach = SUPPORT * splatting.h
    for t, corner in enumerate(lookup.tile_coords * TILE):
        near = np.all((u > corner - reach) & (u < corner + TILE - 1 + reach), axis=1)
        x = (corner + offsets).astype(np.float64)
        d = x[:, None, :] - u[near][None]
        r2 = (d * d).sum(axis=2)
        w = mass[near] * _shape(splatting.kind, np.sqrt(r2) / splatting.h)
        s = w.sum(axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = (w @ u[near]) / s[:, None]
            average = np.where(s[:, None] > 0, (w @ values[near]) / s[:, None], 0.0)
        nearest = np.sqrt(r2.min(axis=1)) if near.any() else np.full(len(x), np.inf)
        yield t, s, average, x - mean, nearest


def check_against_direct_sums(args, with_phi: bool):
    """The gather's outputs (``args``, as it was called) against :func:`direct_sums`."""
    lookup, particles, splatting, outputs = args
    density, phi, vel_out, attr_out = outputs
    n_vel = particles.velocity.shape[1] if len(particles.velocity) else 0
    stride = splatting.stride
    scale = max(1.0, float(np.abs(particles.velocity).max(initial=0)))
    checked = left_out = 0
    for t, s, average, offset, nearest in direct_sums(lookup, particles, splatting):
        if t < len(density):
            np.testing.assert_allclose(density[t].ravel(), s, rtol=1e-5, atol=2e-6)
            if n_vel:
                lattice = vel_out[t].reshape(-1, 3)
                pick = np.arange(TILE**3).reshape((TILE,) * 3)[::stride, ::stride, ::stride]
                np.testing.assert_allclose(
                    lattice, average[pick.ravel(), :n_vel], rtol=1e-4, atol=2e-5 * scale
                )
            for a in range(attr_out.shape[0]):
                np.testing.assert_allclose(
                    attr_out[a, t].ravel(), average[:, n_vel + a], rtol=1e-4, atol=1e-5
                )
        if not with_phi:
            continue
        got = phi[t].ravel()
        if splatting.method == COLOUR_FIELD:
            np.testing.assert_allclose(got, 0.5 - s, rtol=1e-5, atol=2e-6)
            checked += len(s)
            continue
        # no particle within the support, in float32 either
        empty = nearest > SUPPORT * splatting.h * (1 + 1e-5)
        np.testing.assert_array_equal(got[empty], np.float32(splatting.cap))
        if splatting.method == SPHERES:
            want = nearest - splatting.radius
            steady = s > 1e-6
        else:
            assert splatting.method == ZHU_BRIDSON
            averaged = np.linalg.norm(offset, axis=1) - splatting.radius
            gap = (averaged > 0) & (s > 0.5)
            want = np.where(gap, (0.5 - s) / splatting.slope, averaged)
            steady = (s > 1e-6) & (np.abs(averaged) > 1e-4) & (np.abs(s - 0.5) > 1e-4)
        np.testing.assert_allclose(got[steady], want[steady], rtol=1e-4, atol=1e-4)
        checked += steady.sum()
        left_out += len(s) - steady.sum() - empty.sum()
    if with_phi:
        # left out: mostly the outer shell of the supports, where a weight below 1e-6 is
        # all a voxel has and float32 holds its kernel's last digits only
        assert checked > 10_000 and left_out < 0.03 * checked, (checked, left_out)


@pytest.mark.parametrize("case", CASES, ids=lambda c: "-".join(map(str, c)))
def test_gather_gives_the_direct_sums_over_every_particle(monkeypatch, case):
    kernel, surface, stride, attribute = case
    points, velocity = particles()

    def run():
        splat_frame(
            points, voxel_size=0.005, h=0.01, volumes=1e-6, kernel=kernel, surface=surface,
            velocity=velocity, velocity_voxel_size=0.005 * stride,
            attributes={"x": points[:, 0]} if attribute else None,
        )  # fmt: skip

    check_against_direct_sums(recorded_gather(monkeypatch, run), with_phi=True)


@pytest.mark.parametrize("which", ["splat_fog", "frame_without_surface"])
def test_fog_alone_gives_the_direct_sums(monkeypatch, which):
    """Fog without a level set (the foam's grids; ``surface=None``): the default surface's
    compiled variant, its level set left unwritten."""
    points, velocity = particles()

    def run():
        if which == "splat_fog":
            splat.splat_fog(points, 1e-6, voxel_size=0.005, h=0.01, kernel="cubic")
        else:
            splat_frame(
                points, voxel_size=0.005, h=0.01, volumes=1e-6, surface=None, velocity=velocity,
                velocity_voxel_size=0.01, attributes={"x": points[:, 0]},
            )  # fmt: skip

    check_against_direct_sums(recorded_gather(monkeypatch, run), with_phi=False)


def test_the_foams_fog_compiles_no_gather_of_its_own():
    """After a default conversion's frame, the foam's fog grids run the same compiled kernel."""
    gather = importlib.import_module("sph2vdb.splat.gather")  # the module, not its function
    points, velocity = particles()
    splat_frame(points, voxel_size=0.005, h=0.01, volumes=1e-6, velocity=velocity,
                velocity_voxel_size=0.01)  # fmt: skip
    before = {key: len(kernel.signatures) for key, kernel in gather._variants.items()}
    fog = splat.splat_fog(points[:300], 1e-6, voxel_size=0.005, h=0.01)
    assert fog.values.sum() > 0
    after = {key: len(kernel.signatures) for key, kernel in gather._variants.items()}
    assert after == before
