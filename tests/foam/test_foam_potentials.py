"""Potentials (seed eq. 1-10) against plain-Python sums over hand-built neighbourhoods."""

from __future__ import annotations

import math

import numpy as np
import pytest
from helpers.foam_scenes import DP, H, bump, lattice, wendland, wendland_dw

from sph2vdb.foam.physics.potentials import compute_potentials
from sph2vdb.foam.physics.shapes import shape
from sph2vdb.foam.physics.thresholds import floors, rest_weight_sum
from sph2vdb.splat import kernels

VOLUME = DP**3


def trapped_air_by_hand(x, v, h):
    """Eq. (1) with the normalised Wendland weight W / W(0), pair by pair."""
    w0 = wendland(0.0, h)
    out = []
    for i in range(len(x)):
        total = 0.0
        for j in range(len(x)):
            if i == j:
                continue
            xij = [x[i][a] - x[j][a] for a in range(3)]
            vij = [v[i][a] - v[j][a] for a in range(3)]
            r = math.sqrt(sum(c * c for c in xij))
            speed = math.sqrt(sum(c * c for c in vij))
            if r >= 2 * h or speed == 0.0:  # v^_ij undefined: the pair adds nothing
                continue
            cos = sum(vij[a] / speed * xij[a] / r for a in range(3))
            total += speed * (1.0 - cos) * wendland(r, h) / w0
        out.append(total)
    return np.array(out)


def crest_by_hand(x, v, vol, h, threshold=0.75, vn_min=0.6):
    """Eq. (5)-(10): colour field, outward normal, convex curvature, velocity factor."""
    n = len(x)
    colour = np.zeros(n)
    normal = np.zeros((n, 3))
    for i in range(n):
        grad = np.zeros(3)
        for j in range(n):
            d = x[i] - x[j]
            r = float(np.linalg.norm(d))
            colour[i] += vol * wendland(r, h)
            if r > 0:
                grad += vol * wendland_dw(r, h) * d / r
        g = np.linalg.norm(grad)
        normal[i] = -grad / g if g > 0 else 0.0
    surface = (colour < threshold) & (np.linalg.norm(normal, axis=1) > 0)
    w0 = wendland(0.0, h)
    convex = np.zeros(n)
    total = np.zeros(n)
    crest = np.zeros(n)
    for i in np.flatnonzero(surface):
        for j in np.flatnonzero(surface):
            if i == j:
                continue
            d = x[j] - x[i]
            r = float(np.linalg.norm(d))
            kij = (1.0 - normal[i] @ normal[j]) * wendland(r, h) / w0
            total[i] += kij
            if d @ normal[i] < 0:  # x^_ji . n^_i < 0: neighbour below the tangent plane
                convex[i] += kij
        speed = np.linalg.norm(v[i])
        if speed > 0 and v[i] @ normal[i] / speed >= vn_min:
            crest[i] = convex[i]
    return colour, normal, surface, convex, total, crest


def test_shapes_match_the_shared_kernels():
    for kind in (kernels.WENDLAND, kernels.CUBIC_SPLINE):
        w0 = kernels.kernel(kind, 0.0, H)
        for q in np.linspace(0, 2.5, 26):
            s, ds = shape(kind, np.float32(q))
            assert s == pytest.approx(kernels.kernel(kind, q * H, H) / w0, abs=1e-6)
            assert ds / H == pytest.approx(kernels.kernel_dw(kind, q * H, H) / w0, abs=1e-4 / H)


def test_two_particles_meeting_head_on():
    # r = h, so W/W(0) = (1/2)^4 * 3 = 0.1875; |v_ij| = 2 and 1 - v^.x^ = 2: 4 * 0.1875 = 0.75.
    x = np.array([[0.0, 0.0, 0.0], [H, 0.0, 0.0]])
    v = np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]])
    p = compute_potentials(x, v, VOLUME, H)
    assert p.trapped_air == pytest.approx([0.75, 0.75], rel=1e-5)
    # Moving apart traps nothing: 1 - v^.x^ = 0.
    p = compute_potentials(x, -v, VOLUME, H)
    assert p.trapped_air == pytest.approx([0.0, 0.0], abs=1e-6)
    assert p.kinetic == pytest.approx([0.5, 0.5])


def test_trapped_air_matches_eq1_by_hand():
    x = np.array(
        [[0.0, 0.0, 0.0], [0.02, 0.0, 0.0], [0.0, 0.025, 0.01], [0.03, 0.03, -0.02],
         [0.5, 0.5, 0.5], [0.01, 0.0, 0.0]]
    )  # fmt: skip
    v = np.array(
        [[1.0, 0.0, 0.0], [-0.5, 0.2, 0.0], [0.0, -1.0, 0.3], [1.0, 0.0, 0.0],
         [3.0, 3.0, 3.0], [1.0, 0.0, 0.0]]
    )  # fmt: skip
    # Particles 0, 3 and 5 move alike: those pairs have v_ij = 0 and must add 0, not NaN.
    got = compute_potentials(x, v, VOLUME, H).trapped_air
    want = trapped_air_by_hand(x.tolist(), v.tolist(), H)
    assert np.all(np.isfinite(got))
    assert got == pytest.approx(want, rel=1e-5, abs=1e-6)
    assert got[4] == 0.0  # alone: no neighbour within 2h


@pytest.mark.parametrize("convex", [True, False])
def test_wave_crest_matches_eq5_to_eq10_by_hand(convex):
    x, _ = bump(convex, n=11, depth=3, radius=3.0)
    rng = np.random.default_rng(3)
    x = x + rng.uniform(-0.1, 0.1, x.shape) * DP  # no pair exactly on a tangent plane
    v = rng.normal(size=x.shape) + [0, 0, 1.5]  # mostly upward, some fail eq. (10)
    got = compute_potentials(x, v, VOLUME, H)
    colour, normal, surface, curvature, _, crest = crest_by_hand(x, v, VOLUME, H)
    assert got.colour == pytest.approx(colour, rel=1e-4)
    assert np.array_equal(got.surface, surface)
    on = surface
    assert got.normals[on] == pytest.approx(normal[on], abs=1e-4)
    assert got.curvature == pytest.approx(curvature, rel=1e-3, abs=1e-4)
    assert got.wave_crest == pytest.approx(crest, rel=1e-3, abs=1e-4)
    assert (crest > 0).sum() > 5 and ((crest == 0) & surface).sum() > 5  # both branches seen


def test_normals_point_out_of_the_water():
    x = lattice(12, 12, 6)
    p = compute_potentials(x, np.zeros_like(x), VOLUME, H)
    top = x[:, 2] == x[:, 2].max()
    middle = top & (np.abs(x[:, 0] - 0.11) < 0.03) & (np.abs(x[:, 1] - 0.11) < 0.03)
    assert p.surface[middle].all()
    assert p.normals[middle] == pytest.approx(np.tile([0, 0, 1.0], (middle.sum(), 1)), abs=1e-5)
    centre = (np.abs(x - 0.11) < 0.02).all(axis=1) & (np.abs(x[:, 2] - 0.05) < 0.011)
    assert not p.surface[centre].any()
    assert p.colour[centre] == pytest.approx(1.0, abs=0.05)


def test_convex_sign_bump_counts_dent_does_not():
    """Eq. (8)-(9): pairs below the tangent plane count, so a crest is convex, a trough is not.

    With the opposite sign (the DualSPHysics-Blender paper's x^_ij with an outward normal) the dent
    would light up and the bump would not.
    """
    up = np.array([0.0, 0.0, 1.0])
    got = {}
    for convex in (True, False):
        x, tip = bump(convex, depth=8, radius=4.0)
        p = compute_potentials(x, np.tile(up, (len(x), 1)), VOLUME, H)
        cap = (np.linalg.norm(x[:, :2] - x[tip, :2], axis=1) < 2.4 * DP) & p.surface
        assert cap.sum() > 20
        total = sum(_all_pairs_curvature(x, p, i) for i in np.flatnonzero(cap))
        got[convex] = (p.curvature[cap].mean(), p.curvature[cap].sum() / total)
        if convex:
            assert p.surface[tip] and p.normals[tip] == pytest.approx(up, abs=1e-4)
            assert p.curvature[tip] > 0.1 and p.wave_crest[tip] == pytest.approx(p.curvature[tip])
    (bump_mean, bump_share), (dent_mean, dent_share) = got[True], got[False]
    # Share of eq. (7)'s curvature that passes the convexity test of eq. (9): about
    # 0.8 on the bump and 0.06 in the dent (the other way round with the sign flipped).
    assert bump_share > 0.6 and dent_share < 0.2
    assert dent_mean < 0.1 * bump_mean


def _all_pairs_curvature(x, p, i):
    """Eq. (7) without the convexity test, over surface neighbours, from the module's normals."""
    d = x - x[i]
    r = np.linalg.norm(d, axis=1)
    m = (r < 2 * H) & (r > 0) & p.surface
    w = np.array([wendland(rr, H) for rr in r[m]]) / wendland(0.0, H)
    return float(((1.0 - p.normals[m] @ p.normals[i]) * w).sum())


def test_flat_surface_has_no_crest_but_a_convex_moving_crest_does():
    s = rest_weight_sum(H, DP)
    flat = lattice(21, 21, 8)
    up = np.tile([0.0, 0.0, 1.0], (len(flat), 1))
    p = compute_potentials(flat, up, VOLUME, H)
    top = flat[:, 2] == flat[:, 2].max()
    interior = top & (np.abs(flat[:, :2] - 0.2).max(axis=1) < 0.2 - 2.5 * H)
    assert interior.sum() > 9
    assert p.wave_crest[interior].max() < 1e-5 * s
    x, tip = bump(True, depth=8, radius=4.0)
    p = compute_potentials(x, np.tile([0.0, 0.0, 1.0], (len(x), 1)), VOLUME, H)
    assert p.wave_crest[tip] > floors(DP, H, (0, 0, -9.81))["wave_crest"]
    sideways = compute_potentials(x, np.tile([1.0, 0.0, 0.0], (len(x), 1)), VOLUME, H)
    assert sideways.wave_crest[tip] == 0.0  # eq. (10): moving along the surface is no crest


def test_still_water_and_zero_velocities_give_no_nan():
    x = lattice(10, 10, 10)
    p = compute_potentials(x, np.zeros_like(x), VOLUME, H)
    for values in p:
        assert np.all(np.isfinite(values))
    assert p.trapped_air.max() == 0.0 and p.wave_crest.max() == 0.0 and p.kinetic.max() == 0.0


def test_coincident_particles_stay_finite():
    x = np.array([[0.0, 0, 0], [0.0, 0, 0], [0.01, 0, 0]])
    v = np.array([[1.0, 0, 0], [0.0, 0, 0], [0.0, 1, 0]])
    p = compute_potentials(x, v, VOLUME, H)
    for values in p:
        assert np.all(np.isfinite(values))


def test_translation_leaves_potentials_unchanged():
    x, _ = bump(True, n=15)
    rng = np.random.default_rng(0)
    x = x + rng.uniform(-0.1, 0.1, x.shape) * DP  # no pair exactly on a tangent plane
    v = rng.normal(size=x.shape)
    a = compute_potentials(x, v, VOLUME, H)
    b = compute_potentials(x + 0.3217 * H + 1.0, v, VOLUME, H)
    assert b.trapped_air == pytest.approx(a.trapped_air, rel=1e-3, abs=1e-4)
    assert b.curvature == pytest.approx(a.curvature, rel=1e-3, abs=1e-3)
