"""Tests of the splatter (sph2vdb.splat) and the narrow-band level-set tools (splat.levelset).

The particle sets are cubic lattices of spacing dp, whose continuum ends half a
spacing beyond the outermost centres.  "True surfaces" used below:

- box: the lattice's extent plus half a spacing on every side;
- ball: the lattice points with ``|x| < R`` fill the ball of radius ``R`` (their
  count times dp^3 matches its volume to 0.5 %), so the true surface is that
  sphere.  Its lattice boundary is a staircase of dp steps, which a kernel of
  h = dp cannot fully smooth: crossings are checked one by one at voxel = dp
  and on average at voxel = dp/2.

Zero crossings are found by linear interpolation along every grid line.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from sph2vdb.splat import (
    DENOISE,
    SURFACES,
    levelset,
    splat_fog,
    splat_frame,
)
from sph2vdb.splat.binning import stable_argsort, voxel_coords
from sph2vdb.splat.calibration import flat_face_calibration
from sph2vdb.splat.grids import FOG_VOLUME, LEVEL_SET, TILE, SparseGrid
from sph2vdb.splat.kernels import CUBIC_SPLINE, WENDLAND, kernel, kernel_shape

DP = 0.02
# anisotropic kernels reach 4 dp, so a face this small is all near an edge: they are tested
# in test_anisotropy.py on wider scenes
METHODS = sorted(set(SURFACES) - {"anisotropic"})
KERNELS = ["wendland", "cubic"]
OFFSET = np.array([0.0031, 0.0017, 0.0043])  # keeps lattice and voxels out of step


# --------------------------------------------------------------------------- helpers


def box_lattice(counts=(16, 12, 10), offset=OFFSET):
    axes = [(np.arange(n) + 0.5) * DP for n in counts]
    points = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    return points + offset, offset, offset + np.array(counts) * DP


def ball_lattice(n=16, fraction=0.8, offset=OFFSET):
    axis = (np.arange(-n, n) + 0.5) * DP
    points = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3)
    radius = n * DP * fraction
    return points[np.linalg.norm(points, axis=1) < radius] + offset, offset, radius


def crossings(grid: SparseGrid) -> np.ndarray:
    """World positions of the zero crossings along every grid line with both ends in the band."""
    values, lo = grid.to_dense()
    band = np.abs(values) < 0.999 * grid.background
    found = []
    for axis in range(3):
        a = np.moveaxis(values, axis, 0)
        inside = np.moveaxis(band, axis, 0)
        v0, v1 = a[:-1], a[1:]
        hit = ((v0 < 0) != (v1 < 0)) & inside[:-1] & inside[1:]
        index = np.argwhere(hit).astype(float)
        index[:, 0] += v0[hit] / (v0[hit] - v1[hit])
        others = [x for x in range(3) if x != axis]
        points = np.empty_like(index)
        points[:, axis] = index[:, 0]
        points[:, others[0]] = index[:, 1]
        points[:, others[1]] = index[:, 2]
        found.append((points + lo) * grid.voxel_size)
    return np.concatenate(found)


def gradient_norms(grid: SparseGrid) -> np.ndarray:
    """|grad phi| by central differences at voxels whose six neighbours are all in the band."""
    values, _ = grid.to_dense()
    band = np.abs(values) < 0.999 * grid.background
    inner = (slice(1, -1),) * 3
    ok = band[inner].copy()
    squared = np.zeros(ok.shape)
    for axis in range(3):
        plus = [slice(1, -1)] * 3
        minus = [slice(1, -1)] * 3
        plus[axis] = slice(2, None)
        minus[axis] = slice(None, -2)
        ok &= band[tuple(plus)] & band[tuple(minus)]
        squared += ((values[tuple(plus)] - values[tuple(minus)]) / (2 * grid.voxel_size)) ** 2
    return np.sqrt(squared[ok])


def voxel_centres(grid: SparseGrid):
    values, lo = grid.to_dense()
    axes = [(np.arange(n) + lo[a]) * grid.voxel_size for a, n in enumerate(values.shape[:3])]
    return values, np.stack(np.meshgrid(*axes, indexing="ij"), -1)


def box_depth(points, lo, hi):
    """Distance inside the box (negative outside, for points beyond a face)."""
    return np.minimum(points - lo, hi - points).min(axis=-1)


def digest(grids: dict) -> str:
    h = hashlib.sha256()
    for name in sorted(grids):
        g = grids[name]
        h.update(name.encode())
        h.update(np.ascontiguousarray(g.origins).tobytes())
        h.update(np.ascontiguousarray(g.values).tobytes())
    return h.hexdigest()


# --------------------------------------------------------------------------- kernels


@pytest.mark.parametrize("kind", [WENDLAND, CUBIC_SPLINE])
def test_vectorised_kernel_shapes_match_the_kernels_module(kind):
    h = 1.7
    for r in np.linspace(0.0, 2.2 * h, 57):
        expected = kernel(kind, r, h) / kernel(kind, 0.0, h)
        assert kernel_shape(kind, np.float32(r / h)) == pytest.approx(expected, abs=2e-6)


def test_flat_face_calibration_values():
    zb, height = flat_face_calibration("wendland", 1.0, 1.0)
    assert zb == pytest.approx(0.514, abs=2e-3)
    assert height == pytest.approx(0.411, abs=2e-3)
    # a wider kernel reaches deeper layers: the averaged position sinks
    assert flat_face_calibration("cubic", 2.0)[0] > flat_face_calibration("cubic", 1.0)[0]


# --------------------------------------------------------------------------- level set geometry


def _box_errors(surface, lo, hi):
    """Signed distance of every crossing to the box, and which lie on a face (> 2 dp from edges)."""
    x = crossings(surface)
    q = np.maximum(lo - x, x - hi)
    signed = np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(axis=1), 0)
    return signed, np.sort(q, axis=1)[:, 1] < -2 * DP


@pytest.mark.parametrize("kernel_name", KERNELS)
@pytest.mark.parametrize("method", METHODS)
def test_box_faces_sit_half_a_spacing_beyond_the_lattice(method, kernel_name):
    points, lo, hi = box_lattice()
    voxel = DP / 2
    common = dict(voxel_size=voxel, h=DP, volumes=DP**3, kernel=kernel_name, surface=method)
    # the raw level set (no denoising): the calibration itself
    surface = splat_frame(points, denoise=0.0, **common)["surface"]
    assert surface.grid_class == LEVEL_SET
    assert surface.background == pytest.approx(3 * voxel)
    signed, on_face = _box_errors(surface, lo, hi)
    error = signed[on_face] / voxel
    assert on_face.sum() > 500
    # the smooth methods land within 0.05 voxel, the bumpy union of spheres within 0.2
    assert np.abs(error).max() < (0.2 if method == "spheres" else 0.05)
    assert np.abs(signed / voxel).max() < 0.75  # edges and corners are rounded, not lost
    # the default denoising moves no face by more than its bound (half a voxel); on this
    # small box every face lies within 5 dp of an edge, whose rounding reaches that far
    signed, on_face = _box_errors(splat_frame(points, **common)["surface"], lo, hi)
    assert np.abs(signed[on_face] / voxel).max() < (0.6 if method == "spheres" else 0.4)
    # corners are rounded further: the colour field's by 1.2 voxel
    assert np.abs(signed / voxel).max() < (1.25 if method == "colour-field" else 1.0)


@pytest.mark.parametrize("denoise", [0.0, DENOISE])
@pytest.mark.parametrize("kernel_name", KERNELS)
@pytest.mark.parametrize("method", METHODS)
def test_ball_surface_sign_and_slope(method, kernel_name, denoise):
    points, centre, radius = ball_lattice()
    voxel = DP / 2
    grids = splat_frame(
        points,
        voxel_size=voxel,
        h=DP,
        volumes=DP**3,
        kernel=kernel_name,
        surface=method,
        denoise=denoise,
    )
    surface = grids["surface"]
    error = (np.linalg.norm(crossings(surface) - centre, axis=1) - radius) / voxel
    assert len(error) > 3000
    # on average; the staircase makes single crossings wander.  The denoising shrinks this
    # ball by about 0.15 voxel: the colour field's raw -0.08 voxel becomes -0.23
    mean_tolerance = 0.25 if denoise and method == "colour-field" else 0.15
    assert abs(error.mean()) < mean_tolerance
    assert np.abs(error).max() < (1.5 if method == "spheres" else 1.0)

    # stored voxels: negative inside the sphere, positive outside, background beyond the band
    values, where = voxel_centres(surface)
    distance = np.linalg.norm(where - centre, axis=-1) - radius
    band = values < 0.999 * surface.background
    assert np.all(values[band & (distance > 1.5 * voxel)] > 0)
    assert np.all(values[band & (distance < -1.5 * voxel)] < 0)
    assert np.all(np.abs(values) <= surface.background * (1 + 1e-6))

    slope = gradient_norms(surface)
    within = np.abs(slope - 1) <= 0.1
    if method == "spheres":
        # a union of spheres has creases, where a distance's central differences drop below 1
        assert np.median(slope) == pytest.approx(1.0, abs=0.05)
        assert slope.max() < 1.15 and within.mean() > 0.8
    else:
        assert within.mean() > 0.95 and slope.max() < 1.25


@pytest.mark.parametrize("method", METHODS)
def test_ball_crossings_within_half_a_voxel_at_voxel_dp(method):
    points, centre, radius = ball_lattice()
    grids = splat_frame(points, voxel_size=DP, h=DP, volumes=DP**3, surface=method)
    error = (np.linalg.norm(crossings(grids["surface"]) - centre, axis=1) - radius) / DP
    assert np.abs(error).max() < 0.5


@pytest.mark.parametrize("method", ["zhu-bridson", "colour-field"])
def test_smoothing_makes_the_band_a_distance_without_moving_the_ball(method):
    points, centre, radius = ball_lattice()
    voxel = DP / 2
    # the curvature-flow passes alone (the denoising's own effect on the ball is tested above)
    grids = splat_frame(
        points, voxel_size=voxel, h=DP, volumes=DP**3, surface=method, smoothing=2, denoise=0.0
    )
    surface = grids["surface"]
    slope = gradient_norms(surface)
    assert np.mean(np.abs(slope - 1) <= 0.1) > 0.995
    assert slope.min() > 0.8 and slope.max() < 1.1
    error = (np.linalg.norm(crossings(surface) - centre, axis=1) - radius) / voxel
    assert abs(error.mean()) < 0.2


def test_flood_fill_through_openvdb_makes_the_centre_negative():
    from sph2vdb.vdb import to_openvdb

    points, centre, radius = ball_lattice()
    voxel = DP / 2
    grids = splat_frame(points, voxel_size=voxel, h=DP, volumes=DP**3)
    surface = grids["surface"]
    vdb = to_openvdb(surface)  # signedFloodFill happens here
    accessor = vdb.getAccessor()
    inside = tuple(int(round(c / voxel)) for c in centre)
    outside = tuple(int(round((c + 3 * radius) / voxel)) for c in centre)
    assert accessor.getValue(inside) == pytest.approx(-surface.background)
    assert accessor.getValue(outside) == pytest.approx(surface.background)
    low, high = vdb.evalMinMax()
    assert -surface.background <= low < 0 < high <= surface.background
    stored = np.count_nonzero(surface.values != np.float32(surface.background))
    assert vdb.activeVoxelCount() == stored
    del accessor, vdb


def enclosed_positive_voxels(grid: SparseGrid) -> int:
    """Band voxels outside the surface but cut off from the outside: bubbles inside the fluid."""
    values, _ = grid.to_dense()
    open_ = np.pad(values > 0, 1, constant_values=True)  # stored background counts as open
    reached = np.zeros_like(open_)
    reached[[0, -1]] = reached[:, [0, -1]] = reached[:, :, [0, -1]] = True
    while True:
        grown = reached.copy()
        for axis in range(3):
            grown |= np.roll(reached, 1, axis) | np.roll(reached, -1, axis)
        grown &= open_
        if grown.sum() == reached.sum():
            break
        reached = grown
    band = np.pad((values > 0) & (values < 0.999 * grid.background), 1)
    return int(np.count_nonzero(band & ~reached))


def test_real_dam_break_has_no_gaps_inside_where_the_colour_field_is_full(shared_data):
    """DualSPHysics output pairs particles up (nearest neighbours at 0.56 dp by frame 12)."""
    from sph2vdb.io import read_particles

    frame = read_particles(shared_data / "dualsphysics/dambreak_v54/particles/PartFluid_0012.vtk")
    dp = 0.02  # from the case XML
    common = dict(voxel_size=dp / 2, volumes=frame.arrays["Mass"] / frame.arrays["Rhop"])
    # the raw level set's guard (the denoising may move the surface by half a voxel, into
    # voxels whose colour field exceeds 0.6)
    grids = splat_frame(frame.positions, h=dp, denoise=0.0, **common)
    level, fog = grids["surface"], grids["density"]
    phi_of = {tuple(o): v for o, v in zip(level.origins.tolist(), level.values, strict=True)}
    outside_in_full = 0
    for origin, colour in zip(fog.origins.tolist(), fog.values, strict=True):
        phi = phi_of.get(tuple(origin))
        if phi is not None:
            band = (phi > 0) & (phi < 0.999 * level.background)
            outside_in_full += np.count_nonzero(band & (colour > 0.6))
    assert outside_in_full == 0  # without the colour-field guard: about 6,800 voxels
    # bubbles left where even the colour field dips below 1/2 (about 750 voxels without the
    # guard); a splatting h of 1.25 dp smooths the clumps away
    assert enclosed_positive_voxels(level) < 300
    # the default denoising fills bubbles rather than opening them
    denoised = splat_frame(frame.positions, h=dp, density=False, **common)["surface"]
    assert enclosed_positive_voxels(denoised) <= enclosed_positive_voxels(level)
    wider = splat_frame(
        frame.positions, h=1.25 * dp, surface="zhu-bridson", density=False, **common
    )
    assert enclosed_positive_voxels(wider["surface"]) == 0


# --------------------------------------------------------------------------- fog and averages


@pytest.mark.parametrize("kernel_name,ripple", [("wendland", 0.04), ("cubic", 0.01)])
def test_density_is_one_in_the_bulk_and_zero_outside(kernel_name, ripple):
    points, lo, hi = box_lattice()
    grids = splat_frame(
        points, voxel_size=DP / 2, h=DP, volumes=DP**3, kernel=kernel_name, surface=None
    )
    assert set(grids) == {"density"}
    fog = grids["density"]
    assert fog.grid_class == FOG_VOLUME and fog.background == 0.0
    values, where = voxel_centres(fog)
    depth = box_depth(where, lo, hi)
    bulk = values[depth > 2 * DP]
    assert np.abs(bulk - 1).max() < ripple
    assert np.all(values[depth < -(2 * DP + DP / 2)] == 0)  # beyond the support: nothing
    assert np.all(values >= 0)
    # stored tiles reach no further than the support (plus the tile's rounding)
    reach = np.max(np.maximum(lo - fog.origins * fog.voxel_size, 0))
    assert reach < 2 * DP + TILE * fog.voxel_size


def test_fog_integrates_to_the_weights():
    rng = np.random.default_rng(3)
    points = rng.uniform(0, 0.3, (40, 3))
    weights = rng.uniform(0.5, 2.0, 40)
    voxel = 0.01
    fog = splat_fog(points, weights, voxel_size=voxel, h=0.02, kernel="cubic", name="foam")
    assert fog.name == "foam"
    # W integrates to 1, so the fog's integral is the sum of the weights
    assert fog.values.sum() * voxel**3 == pytest.approx(weights.sum(), rel=0.01)


@pytest.mark.parametrize("kernel_name", KERNELS)
def test_velocity_and_attributes_reproduce_uniform_rotating_and_linear_fields(kernel_name):
    points, lo, hi = box_lattice()
    centre = points.mean(axis=0)
    omega = np.array([0.3, -0.5, 2.0])
    spin = np.cross(omega, points - centre)
    press = 1000 + 50 * points[:, 2] - 20 * points[:, 0]
    uniform = np.tile([1.5, -0.25, 0.75], (len(points), 1))
    common = dict(voxel_size=DP / 2, h=DP, volumes=DP**3, kernel=kernel_name)

    grids = splat_frame(points, velocity=spin, attributes={"Press": press}, **common)
    assert {"surface", "density", "velocity", "Press"} <= set(grids)
    velocity, where = voxel_centres(grids["velocity"])
    assert velocity.shape[-1] == 3 and grids["velocity"].is_vector
    inner = box_depth(where, lo, hi) > 2 * DP + DP / 2
    assert inner.sum() > 1000
    exact = np.cross(omega, where - centre)
    speed = np.linalg.norm(exact[inner], axis=-1).max()
    assert np.linalg.norm(velocity - exact, axis=-1)[inner].max() < 0.005 * speed
    pressure, _ = voxel_centres(grids["Press"])
    exact_p = 1000 + 50 * where[..., 2] - 20 * where[..., 0]
    assert np.abs(pressure - exact_p)[inner].max() < 0.02

    grids = splat_frame(points, velocity=uniform, **common)
    velocity, _ = voxel_centres(grids["velocity"])
    density, _ = voxel_centres(grids["density"])
    covered = density > 0
    assert np.abs(velocity[covered] - uniform[0]).max() < 1e-5  # everywhere the fluid reaches
    assert np.all(velocity[~covered] == 0)


def trilinear(grid: SparseGrid, points: np.ndarray):
    """Trilinear samples of a vector grid at world points, and whether all 8 corners are stored."""
    values, lo = grid.to_dense()
    u = points / grid.voxel_size - lo
    base = np.floor(u).astype(int)
    f = u - base
    out = np.zeros((len(points), 3))
    covered = np.ones(len(points), bool)
    for corner in np.ndindex(2, 2, 2):
        weight = np.prod(np.where(corner, f, 1 - f), axis=1)
        v = values[tuple((base + corner).T)]
        covered &= np.any(v != 0, axis=-1)
        out += weight[:, None] * v
    return out, covered


@pytest.mark.parametrize("kernel_name", KERNELS)
def test_velocity_on_a_coarser_lattice_reproduces_a_rotation_and_has_its_own_voxel(
    kernel_name, tmp_path
):
    from sph2vdb.vdb import load_openvdb, write_vdb

    points, lo, hi = box_lattice()
    centre = points.mean(axis=0)
    omega = np.array([0.3, -0.5, 2.0])
    spin = np.cross(omega, points - centre)
    voxel = DP / 2
    common = dict(voxel_size=voxel, h=DP, volumes=DP**3, kernel=kernel_name, velocity=spin)
    x = points[:, 0]
    grids = splat_frame(points, velocity_voxel_size=2 * voxel, attributes={"x": x}, **common)
    coarse = grids["velocity"]
    assert coarse.is_vector and coarse.voxel_size == pytest.approx(2 * voxel)
    assert np.all(coarse.origins % TILE == 0)
    assert grids["density"].voxel_size == pytest.approx(voxel)
    # attributes stay on the fine lattice, tile for tile with the density
    assert np.array_equal(grids["x"].origins, grids["density"].origins)
    assert len(grids["x"].values) == len(grids["x"].origins)

    # inside: the rigid rotation within 0.5 % of the top speed, as on the full lattice
    velocity, where = voxel_centres(coarse)  # voxel (i, j, k) at (i, j, k) * 2 voxel
    inner = box_depth(where, lo, hi) > 2 * DP + DP / 2
    assert inner.sum() > 300
    exact = np.cross(omega, where - centre)
    speed = np.linalg.norm(exact[inner], axis=-1).max()
    assert np.linalg.norm(velocity - exact, axis=-1)[inner].max() < 0.005 * speed
    # the same Shepard averages as the full lattice at the points the two share
    fine, fine_lo = splat_frame(points, **common)["velocity"].to_dense()
    stored = np.argwhere(np.any(velocity != 0, axis=-1))
    same = fine[tuple((2 * (stored + coarse.to_dense()[1]) - fine_lo).T)]
    assert np.abs(velocity[tuple(stored.T)] - same).max() < 1e-5 * speed
    # it covers the band: sampled at the surface as Blender's Sample Grid does, every crossing
    # has all 8 corners stored; the error there is the Shepard average's own bias at a free
    # surface (5 % of the top speed there on the full lattice, 6 % here)
    on_surface = crossings(grids["surface"])
    sampled, covered = trilinear(coarse, on_surface)
    assert len(on_surface) > 3000 and covered.all()
    there = np.cross(omega, on_surface - centre)
    error = np.linalg.norm(sampled - there, axis=1)
    assert error.max() < 0.07 * np.linalg.norm(there, axis=1).max()

    # written and read back, the grid keeps its voxel size, lattice and values
    path = tmp_path / "coarse.vdb"
    write_vdb(path, list(grids.values()), {"frame": 1})
    vdb = load_openvdb()
    read = {g.name: g for g in vdb.readAll(str(path))[0]}
    assert read["x"].activeVoxelCount() == read["density"].activeVoxelCount()
    assert read["velocity"].transform.voxelSize()[0] == pytest.approx(2 * voxel)
    assert read["density"].transform.voxelSize()[0] == pytest.approx(voxel)
    assert read["velocity"].transform.indexToWorld((3, 0, 0))[0] == pytest.approx(6 * voxel)
    assert read["velocity"].activeVoxelCount() == len(stored)
    accessor = read["velocity"].getAccessor()
    for index in stored[:: max(len(stored) // 50, 1)]:
        ijk = tuple(int(v) for v in index + coarse.to_dense()[1])
        assert accessor.getValue(ijk) == pytest.approx(tuple(velocity[tuple(index)]), abs=1e-6)
    del accessor, read


# --------------------------------------------------------------------------- lattice, determinism


def test_shift_by_one_voxel_shifts_every_grid_by_one_index():
    # dyadic spacing and offsets: the shifted positions are exact in float32
    dp = 2.0**-6
    voxel = dp / 2
    axes = [(np.arange(n) + 0.5) * dp + 3 * 2.0**-11 for n in (12, 9, 7)]
    points = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    rng = np.random.default_rng(5)
    points[::7] += rng.integers(-50, 50, (len(points[::7]), 3)) * 2.0**-12
    velocity = rng.normal(size=points.shape)
    shift = np.array([voxel, 0.0, 0.0])
    # exact for the splatter and the redistancing; the default denoising works on 2^3 blocks,
    # so a one-voxel shift moves its surface by a little (checked below)
    common = dict(voxel_size=voxel, h=dp, volumes=dp**3, velocity=velocity, denoise=0.0)
    a = splat_frame(points, **common)
    b = splat_frame(points + shift, **common)
    for name in a:
        da, lo_a = a[name].to_dense()
        db, lo_b = b[name].to_dense()
        # compare over the union of the two dense boxes
        lo = np.minimum(lo_a, lo_b - [1, 0, 0])
        hi = np.maximum(lo_a + da.shape[:3], lo_b - [1, 0, 0] + db.shape[:3])
        tail = da.shape[3:]
        fa = np.full(tuple(hi - lo) + tail, a[name].background, np.float32)
        fb = np.full(tuple(hi - lo) + tail, b[name].background, np.float32)
        sa = tuple(slice(o, o + n) for o, n in zip(lo_a - lo, da.shape[:3], strict=True))
        sb = tuple(
            slice(o, o + n) for o, n in zip(lo_b - [1, 0, 0] - lo, db.shape[:3], strict=True)
        )
        fa[sa] = da
        fb[sb] = db
        tolerance = 2e-3 * voxel if name == "surface" else 1e-5
        assert np.abs(fa - fb).max() < tolerance, name


def test_runs_are_identical_and_do_not_depend_on_the_thread_count():
    script = textwrap.dedent(
        """
        import numpy as np
        from sph2vdb.splat import splat_frame
        import hashlib, sys
        sys.path.insert(0, {here!r})
        from test_splat import digest, ball_lattice
        points, _, _ = ball_lattice(n=10)
        rng = np.random.default_rng(7)
        points = np.vstack([points, rng.normal(0.3, 0.05, (500, 3))])
        vel = rng.normal(size=points.shape)
        out = []
        for method in ("zhu-bridson", "colour-field", "spheres"):
            g = splat_frame(points, voxel_size=0.01, h=0.02, volumes=8e-6, velocity=vel,
                            attributes={{"a": points[:, 0]}}, surface=method, smoothing=1)
            out.append(digest(g))
        print("DIGEST", " ".join(out))
        """
    ).format(here=os.path.dirname(os.path.abspath(__file__)))

    def run(threads):
        env = dict(os.environ, NUMBA_NUM_THREADS=str(threads))
        done = subprocess.run(
            [sys.executable, "-c", script],
            env=env,
            capture_output=True,
            text=True,
            timeout=300,
            check=True,
        )
        return [line for line in done.stdout.splitlines() if line.startswith("DIGEST")][0]

    serial = run(1)
    parallel = run(2)
    assert serial == parallel
    assert serial == run(2)  # and a second run is bit-identical too


@pytest.mark.parametrize("scrambled", [False, True])
def test_binning_sort_is_numpys_stable_sort(scrambled):
    points, _, _ = box_lattice((80, 70, 60))  # 336,000 particles: the radix path when scrambled
    rng = np.random.default_rng(11)
    points = np.vstack([points, [[750.0, -320.0, 90.0]]])
    if scrambled:
        points = points[rng.permutation(len(points))]
    _, keys = voxel_coords(points.astype(np.float32), 1.0 / (DP / 2))
    np.testing.assert_array_equal(stable_argsort(keys), np.argsort(keys, kind="stable"))


def test_a_stray_particle_far_away_adds_only_a_few_tiles():
    points, _, _ = box_lattice()
    common = dict(voxel_size=DP / 2, h=DP, volumes=DP**3)
    alone = splat_frame(points, velocity=np.ones_like(points), **common)
    stray = np.vstack([points, [[750.0, -320.0, 90.0]]])  # 75,000 voxels away
    both = splat_frame(stray, velocity=np.ones_like(stray), **common)
    for name in ("surface", "density", "velocity"):
        assert 0 < len(both[name]) - len(alone[name]) <= 8, name
    # the stray particle is a droplet: a closed band of its own
    far = both["surface"].origins * both["surface"].voxel_size
    assert np.any(np.linalg.norm(far - [750.0, -320.0, 90.0], axis=1) < 0.2)


def test_empty_input_gives_empty_grids():
    empty = np.zeros((0, 3))
    grids = splat_frame(
        empty,
        voxel_size=0.01,
        h=0.02,
        volumes=1e-6,
        velocity=empty,
        attributes={"Press": np.zeros(0)},
    )
    assert set(grids) == {"surface", "density", "velocity", "Press"}
    for grid in grids.values():
        assert len(grid) == 0 and grid.values.shape[0] == 0
    assert grids["surface"].background == pytest.approx(0.03)
    assert grids["velocity"].is_vector
    assert len(splat_fog(empty, 1.0, voxel_size=0.01, h=0.02, name="spray")) == 0


def test_bad_input_is_refused():
    points = np.zeros((3, 3))
    with pytest.raises(ValueError, match="NaN"):
        splat_frame(np.full((2, 3), np.nan), voxel_size=0.01, h=0.02, volumes=1e-6)
    with pytest.raises(ValueError, match="volumes"):
        splat_frame(points, voxel_size=0.01, h=0.02, volumes=np.ones(2))
    with pytest.raises(ValueError, match="surface"):
        splat_frame(points, voxel_size=0.01, h=0.02, volumes=1e-6, surface="metaballs")
    with pytest.raises(ValueError, match="kernel"):
        splat_frame(points, voxel_size=0.01, h=0.02, volumes=1e-6, kernel="gauss")
    with pytest.raises(ValueError, match="particle_radius"):
        splat_frame(
            points, voxel_size=0.01, h=0.02, volumes=1e-6, surface="spheres", particle_radius=0.05
        )


# --------------------------------------------------------------------------- redistancing


def analytic_ball(raw):
    """A sphere of radius 20.3 voxels in tiles covering [-32, 32)^3, through a raw function."""
    centre = np.array([0.31, 0.17, 0.42])
    coords = np.stack(np.meshgrid(*[np.arange(-4, 4)] * 3, indexing="ij"), -1).reshape(-1, 3)
    i = np.arange(TILE)
    x = coords[:, 0, None, None, None] * TILE + i[:, None, None] - centre[0]
    y = coords[:, 1, None, None, None] * TILE + i[None, :, None] - centre[1]
    z = coords[:, 2, None, None, None] * TILE + i[None, None, :] - centre[2]
    r = np.sqrt(x * x + y * y + z * z)
    return coords, raw(r - 20.3).astype(np.float32), r - 20.3, centre


@pytest.mark.parametrize(
    "raw,tolerance",
    [(lambda d: 3 * d, 0.02), (lambda d: np.tanh(d / 3), 0.02), (lambda d: d + 0.05 * d**3, 0.02)],
)
def test_redistance_gives_slope_one_and_keeps_the_crossings(raw, tolerance):
    coords, phi0, exact, centre = analytic_ball(raw)
    table = levelset.neighbour_table(coords)
    tiles, phi, _ = levelset.redistance(phi0, table, 3.0)
    grid = SparseGrid("s", 1.0, coords[tiles] * TILE, phi, 3.0)
    error = np.linalg.norm(crossings(grid) - centre, axis=1) - 20.3
    assert np.abs(error).max() < tolerance
    slope = gradient_norms(grid)
    assert np.abs(slope - 1).max() < 0.1
    inside = np.abs(phi) < 2.999
    assert np.abs(phi - exact[tiles])[inside].max() < 0.15  # first-order upwind: a little long
    assert np.all(np.abs(phi) <= 3.0)


def test_smoothing_flattens_bumps_and_keeps_a_plane():
    coords = np.stack(np.meshgrid(*[np.arange(-2, 2)] * 3, indexing="ij"), -1).reshape(-1, 3)
    i = np.arange(TILE)
    x = coords[:, 0, None, None, None] * TILE + i[:, None, None] + 0.3 + 0 * i[None, :, None]
    y = coords[:, 1, None, None, None] * TILE + i[None, :, None] + 0 * i[:, None, None]
    bumpy = (x + 0.4 * np.sin(2 * np.pi * y / 4) + 0 * i[None, None, :]).astype(np.float32)
    table = levelset.neighbour_table(coords)
    tiles, phi, sub = levelset.redistance(bumpy, table, 3.0)
    smooth = levelset.smooth(phi, sub, 3.0, 8)

    def wiggle(values):
        grid = SparseGrid("s", 1.0, coords[tiles] * TILE, values, 3.0)
        points = crossings(grid)
        return np.ptp(points[:, 0])

    assert wiggle(smooth) < 0.5 * wiggle(phi)
    plane = (x + 0 * i[None, None, :]).astype(np.float32)
    tiles, phi, sub = levelset.redistance(plane, table, 3.0)
    assert np.abs(levelset.smooth(phi, sub, 3.0, 3) - phi).max() < 1e-5


def test_redistance_is_a_fixed_point_of_the_upwind_update():
    # the sweeps skip voxels no smaller neighbour has reached: check that every voxel they
    # left alone would not move under one more Godunov update (the discrete Eikonal solution)
    coords, phi0, _, _ = analytic_ball(lambda d: np.tanh(d / 3))
    table = levelset.neighbour_table(coords)
    tiles, phi, _ = levelset.redistance(phi0, table, 3.0)

    def dense(where, values, fill):
        out = np.full((64,) * 3, fill, np.float64)
        for c, v in zip(where, values, strict=True):
            i, j, k = (c + 4) * TILE
            out[i : i + TILE, j : j + TILE, k : k + TILE] = v
        return out

    mag = np.abs(dense(coords[tiles], phi, 3.0))
    raw = dense(coords, phi0, 1.0) < 0
    pad_raw = np.pad(raw, 1, mode="edge")
    pad_mag = np.pad(mag, 1, mode="edge")
    interface = np.zeros_like(raw)
    axes = []
    for axis in range(3):
        below = np.take(pad_mag, range(0, 64), axis=axis)
        above = np.take(pad_mag, range(2, 66), axis=axis)
        sl = [slice(1, 65)] * 3
        sl[axis] = slice(None)
        axes.append(np.minimum(below, above)[tuple(sl)])
        for step in (range(0, 64), range(2, 66)):
            interface |= np.take(pad_raw, step, axis=axis)[tuple(sl)] != raw
    a, b, c = np.sort(np.stack(axes), axis=0)
    u = a + 1.0
    two = 0.5 * (a + b + np.sqrt(np.maximum(2.0 - (a - b) ** 2, 0.0)))
    u = np.where(u > b, two, u)
    s = a + b + c
    three = (s + np.sqrt(np.maximum(s * s - 3.0 * (a * a + b * b + c * c - 1.0), 0.0))) / 3.0
    u = np.where(u > c, three, u)
    solved = ~interface
    assert solved.sum() > 10_000
    assert np.abs(mag - np.minimum(u, 3.0))[solved].max() < 1e-3


def test_neighbour_table_matches_a_dictionary_lookup():
    rng = np.random.default_rng(3)
    among = np.unique(rng.integers(-6, 6, (400, 3)), axis=0)
    coords = rng.integers(-7, 7, (300, 3))
    where = {tuple(c): n for n, c in enumerate(among)}
    for reach in (1, 2):
        table = levelset.neighbour_table(coords, among=among, reach=reach)
        steps = range(-reach, reach + 1)
        offsets = [(di, dj, dk) for di in steps for dj in steps for dk in steps]
        expected = [
            [where.get((c[0] + di, c[1] + dj, c[2] + dk), -1) for di, dj, dk in offsets]
            for c in coords
        ]
        assert np.array_equal(table, np.array(expected))


def sparse_block_with_a_plane():
    """Tiles of a 4^3 block, a quarter missing, holding ``x - 15.5`` (a sign change on a tile
    face: the tiles either side are of one sign); one row of tiles with noise, NaN and -0.0."""
    rng = np.random.default_rng(5)
    coords = np.stack(np.meshgrid(*[np.arange(4)] * 3, indexing="ij"), -1).reshape(-1, 3)
    coords = coords[rng.random(len(coords)) > 0.25]
    x = coords[:, 0, None, None, None] * TILE + np.arange(TILE)[:, None, None] + np.zeros((8, 8))
    phi0 = (x - 15.5).astype(np.float32)
    noisy = coords[:, 1] == 3  # a row of tiles with a ragged surface of their own
    ragged = phi0[noisy] + rng.normal(0, 6, phi0[noisy].shape).astype(np.float32)
    ragged[rng.random(ragged.shape) < 0.01] = np.nan
    ragged[rng.random(ragged.shape) < 0.01] = -0.0
    phi0[noisy] = ragged
    return coords, phi0


def test_interface_voxels_and_band_domain_match_a_dense_search():
    coords, phi0 = sparse_block_with_a_plane()
    table = levelset.neighbour_table(coords)
    negative = np.zeros((32,) * 3, bool)
    present = np.zeros((32,) * 3, bool)
    for c, v in zip(coords * TILE, phi0, strict=True):
        negative[c[0] : c[0] + 8, c[1] : c[1] + 8, c[2] : c[2] + 8] = v < 0  # NaN: not below
        present[c[0] : c[0] + 8, c[1] : c[1] + 8, c[2] : c[2] + 8] = True
    interface = np.zeros_like(negative)
    for axis in range(3):
        for step in (-1, 1):
            other = np.roll(negative, -step, axis=axis)
            there = np.roll(present, -step, axis=axis)
            edge = [slice(None)] * 3
            edge[axis] = -1 if step == 1 else 0  # np.roll wraps: no neighbour past the block
            there[tuple(edge)] = False
            interface |= there & (other != negative)
    expected = np.stack([interface[c[0] : c[0] + 8, c[1] : c[1] + 8, c[2] : c[2] + 8]
                         for c in coords * TILE])  # fmt: skip
    faces = table[:, levelset._FACE_SLOTS.ravel()]
    masks = levelset._interface_masks(phi0, faces)
    bits = (masks[:, :, None] >> np.arange(64, dtype=np.uint64)) & np.uint64(1)
    assert np.array_equal(bits.reshape(expected.shape).astype(bool), expected)
    seeds = expected.any(axis=(1, 2, 3))
    one_sign = (phi0 < 0).all(axis=(1, 2, 3)) | (phi0 >= 0).all(axis=(1, 2, 3))
    assert 0 < seeds.sum() < len(coords) and (seeds & one_sign).sum() > 4  # the face case
    near = table[seeds].ravel()  # a cap of 3 voxels reaches one ring of tiles
    tiles, sub, _ = levelset.band_domain(phi0, table, 3.0)
    assert np.array_equal(tiles, np.unique(near[near >= 0]))
    assert np.array_equal(sub, phi0[tiles], equal_nan=True)
