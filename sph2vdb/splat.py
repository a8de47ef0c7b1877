"""Sparse block splatting of SPH particles: level set, fog density, velocity and attribute grids.

Public API
----------
``splat_frame(positions, *, voxel_size, h, volumes, kernel="wendland", velocity=None,
attributes=None, surface="zhu-bridson", half_width=3, smoothing=0, particle_radius=None,
density=True) -> dict[str, SparseGrid]``
    All grids of one frame from one gather pass: ``"surface"`` (level set;
    none when ``surface=None``), ``"density"`` (fog; none when
    ``density=False``), ``"velocity"`` (vector, when ``velocity`` is given) and
    one float grid per entry of ``attributes``, under its own name.
``splat_fog(positions, weights, *, voxel_size, h, kernel="wendland", name="density")
-> SparseGrid``
    One fog grid ``sum_j w_j W(x - x_j, h)`` (foam, spray and bubbles).

Every grid lies on the world lattice where voxel ``(i, j, k)`` is at
``(i, j, k) * voxel_size``, in 8^3 tiles (OpenVDB leaves).  Only tiles near a
particle are stored, so time and memory follow the particles and the surface,
never the bounding box: a stray particle far away adds a handful of tiles.

What the grids hold
-------------------
With weights ``w_j(x) = V_j W(x - x_j, h)`` (``V_j`` the particle volume,
``m / rho`` or ``dp^3``; support ``2 h``):

- ``density``: the colour field ``c = sum_j w_j``, about 1 inside the fluid and
  0 beyond the support (background 0);
- ``velocity`` and attributes: Shepard averages ``sum_j w_j v_j / sum_j w_j``
  wherever ``c > 0`` (the fluid and the band around it), 0 elsewhere;
- ``surface``: a narrow-band signed distance in world units, negative inside,
  with background ``half_width * voxel_size``.  Voxels at or beyond the
  background are stored as ``+background`` (inactive) and the tiles cover the
  whole band, so the writer's ``signedFloodFill`` makes the interior negative.

The level set is built from a raw function whose zero crossing is the surface;
:func:`sph2vdb.levelset.redistance` then makes it a distance (slope 1) across
the band without moving the crossing, and ``smoothing`` passes of
mean-curvature flow (:func:`sph2vdb.levelset.smooth`) can soften particle-scale
bumps.  Each method is calibrated so that a flat face of a cubic particle
lattice lands half a spacing beyond its outermost centres (the boundary of the
continuum the particles sample; ``dp`` is the cube root of the mean volume):

``"zhu-bridson"`` (default)
    ``phi = |x - xbar| - rbar`` with ``xbar`` the kernel-averaged position
    (Zhu & Bridson 2005).  In the bulk ``xbar`` tends to ``x``, so ``phi`` tends
    to ``-rbar``: negative, though no distance until redistanced.  ``rbar`` is
    the mean ``|x - xbar|`` on the continuum boundary of a semi-infinite
    lattice (:func:`flat_face_calibration`; 0.514 dp for Wendland C2 at
    h = dp, 0.525 dp for the cubic spline).  Where particles clump (solver
    output pairs them up), ``xbar`` can stray from ``x`` in the gaps although
    the colour field is full: where ``phi > 0`` but ``c > 1/2`` the
    colour field's estimate ``(1/2 - c) / slope`` (:func:`face_slope`, negative
    there) is used instead, which removed 80-98 % of the bubbles inside the
    DualSPHysics dam break.  Isolated particles stay visible as droplets of
    radius ``rbar``.
``"colour-field"``
    The ``c = 1/2`` iso-surface, which is the continuum boundary by symmetry.
    Needs correct volumes; isolated particles (``c < 1/2``) vanish.
``"spheres"``
    Union of spheres of radius ``particle_radius`` (default ``dp``, which
    leaves no voids between lattice neighbours), moved inwards by the mean
    height of that union above a flat lattice face (0.411 dp for radius dp) as
    an OpenVDB user would with an offset filter.  Bumpy at the particle scale.

Measured on the project's tests (voxel = dp/2, h = dp): flat faces within
0.03 voxel (0.2 for spheres), a lattice-filled sphere within 0.15 voxel on
average; the three methods cost about the same.  On real solver output whose
particles clump, h = dp leaves small bubbles inside the fluid with every
method; h = 1.25 dp removes them at about 1.9 times the cost.

How it runs
-----------
Particles are sorted once by (tile, half-tile cell).  Tiles run in a
``prange`` loop; each gathers the particles within the support of its
voxels, counting-sorted by voxel slab along z, and each 2 x 2 group of voxel
columns sums over the slabs its support spans, four voxels to a vectorised
loop.  A tile writes only its own voxels in a fixed order, so results are the
same for any number of threads.  Arrays are float32; Numba functions are
compiled with ``cache=True``.
"""

from __future__ import annotations

import math
from functools import cache, lru_cache

import numpy as np
from numba import njit, prange

from . import levelset
from .grids import FOG_VOLUME, LEVEL_SET, TILE, UNKNOWN, SparseGrid
from .kernels import CUBIC_SPLINE, SUPPORT, WENDLAND, kernel, kernel_id

SPHERES = 0
ZHU_BRIDSON = 1
COLOUR_FIELD = 2
_NO_SURFACE = -1
SURFACES = {"spheres": SPHERES, "zhu-bridson": ZHU_BRIDSON, "colour-field": COLOUR_FIELD}


# --------------------------------------------------------------------------- binning

# Particles are sorted by (tile, sub-cell): each tile is split into 2^3 half-tile
# sub-cells, so a tile gathers only from the sub-cells its kernels can reach
# (4^3 sub-cells spanning 16 voxels for a support of 4) while the lookups stay
# per tile.  Keys pack 20 bits a tile axis (+-2^19 tiles) and 3 sub-cell bits.
_HALF_TILE = TILE // 2
_KEY_BITS = 20
_KEY_OFFSET = 1 << (_KEY_BITS - 1)
_KEY_MASK = (1 << _KEY_BITS) - 1


@njit(cache=True, parallel=True)
def _voxel_coords(positions, inv_voxel):
    """Positions in voxel units (float32, computed in float64) and (tile, sub-cell) keys."""
    n = positions.shape[0]
    u = np.empty((n, 3), np.float32)
    keys = np.empty(n, np.int64)
    for p in prange(n):
        key = 0
        sub = 0
        for a in range(3):
            x = positions[p, a] * inv_voxel
            u[p, a] = x
            half = np.int64(math.floor(x / _HALF_TILE))
            tile = half >> 1  # floor division by 2
            key = (key << _KEY_BITS) | (tile + _KEY_OFFSET)
            sub = (sub << 1) | (half - 2 * tile)
        keys[p] = (key << 3) | sub
    return u, keys


_RADIX_BITS = 16


@njit(cache=True, parallel=True)
def _radix_pass(keys, order, out, shift, chunks):
    """One stable counting-sort pass of ``order`` by the 16-bit digit of ``keys`` at ``shift``.

    Each of ``chunks`` consecutive slices is counted and scattered by one
    thread; the order produced is the same for any chunking.
    """
    n = order.shape[0]
    radix = 1 << _RADIX_BITS
    mask = radix - 1
    size = (n + chunks - 1) // chunks
    counts = np.zeros((chunks, radix), np.int64)
    for c in prange(chunks):
        for p in range(c * size, min(n, (c + 1) * size)):
            counts[c, (keys[order[p]] >> shift) & mask] += 1
    # exclusive prefix over (digit, chunk): chunk c of digit d follows chunks < c of d
    total = 0
    for d in range(radix):
        for c in range(chunks):
            here = counts[c, d]
            counts[c, d] = total
            total += here
    for c in prange(chunks):
        for p in range(c * size, min(n, (c + 1) * size)):
            d = (keys[order[p]] >> shift) & mask
            out[counts[c, d]] = order[p]
            counts[c, d] += 1


def _stable_argsort(keys: np.ndarray) -> np.ndarray:
    """``np.argsort(keys, kind="stable")`` for non-negative int64 keys.

    NumPy's stable sort (timsort) is fastest when the particles come in a
    spatially coherent order, as solvers often write them; for scrambled orders
    parallel radix passes are faster (0.4 s against 0.55 s for 4 M keys here).
    Both give the same order.  Digits on which all keys agree are skipped.
    """
    n = len(keys)
    if n < 1 << 18 or np.count_nonzero(keys[1:] < keys[:-1]) < n // 8:
        return np.argsort(keys, kind="stable")
    order = np.arange(n, dtype=np.int64)
    spread = np.bitwise_or.reduce(keys ^ keys[0])  # bits on which some keys differ
    spare = np.empty_like(order)
    chunks = min(64, n >> 16)
    for shift in range(0, 64, _RADIX_BITS):
        if (spread >> shift) & ((1 << _RADIX_BITS) - 1):
            _radix_pass(keys, order, spare, shift, chunks)
            order, spare = spare, order
    return order


@njit(cache=True, parallel=True)
def _take_rows(u, order):
    out = np.empty((order.shape[0], u.shape[1]), u.dtype)
    for p in prange(order.shape[0]):
        for a in range(u.shape[1]):
            out[p, a] = u[order[p], a]
    return out


@njit(cache=True)
def _sub_cells(sorted_keys):
    """Occupied tiles (coordinates) and the particle range of each of their 8 sub-cells."""
    n = sorted_keys.shape[0]
    tiles = 0
    for p in range(n):
        if p == 0 or (sorted_keys[p] >> 3) != (sorted_keys[p - 1] >> 3):
            tiles += 1
    coords = np.empty((tiles, 3), np.int64)
    ranges = np.zeros((tiles, 8, 2), np.int64)
    o = -1
    for p in range(n):
        key = sorted_keys[p]
        if p == 0 or (key >> 3) != (sorted_keys[p - 1] >> 3):
            o += 1
            tile = key >> 3
            coords[o, 0] = ((tile >> (2 * _KEY_BITS)) & _KEY_MASK) - _KEY_OFFSET
            coords[o, 1] = ((tile >> _KEY_BITS) & _KEY_MASK) - _KEY_OFFSET
            coords[o, 2] = (tile & _KEY_MASK) - _KEY_OFFSET
        sub = key & 7
        if p == 0 or key != sorted_keys[p - 1]:
            ranges[o, sub, 0] = p
        ranges[o, sub, 1] = p + 1
    return coords, ranges


@njit(cache=True, parallel=True)
def _sub_boxes(ranges, u):
    """Bounding box (voxel units) of the particles of every occupied sub-cell."""
    tiles = ranges.shape[0]
    lo = np.full((tiles, 8, 3), np.inf)
    hi = np.full((tiles, 8, 3), -np.inf)
    for o in prange(tiles):
        for s in range(8):
            for p in range(ranges[o, s, 0], ranges[o, s, 1]):
                for a in range(3):
                    lo[o, s, a] = min(lo[o, s, a], u[p, a])
                    hi[o, s, a] = max(hi[o, s, a], u[p, a])
    return lo, hi


@njit(cache=True)
def _box_keys(tlo, thi):
    """Keys (levelset packing) of every tile inside the boxes [tlo, thi] of tile coordinates."""
    total = 0
    for n in range(tlo.shape[0]):
        count = 1
        for a in range(3):
            count *= max(thi[n, a] - tlo[n, a] + 1, 0)
        total += count
    keys = np.empty(total, np.int64)
    at = 0
    off = levelset._OFFSET
    bits = levelset._BITS
    for n in range(tlo.shape[0]):
        for i in range(tlo[n, 0], thi[n, 0] + 1):
            for j in range(tlo[n, 1], thi[n, 1] + 1):
                for k in range(tlo[n, 2], thi[n, 2] + 1):
                    keys[at] = ((i + off) << (2 * bits)) | ((j + off) << bits) | (k + off)
                    at += 1
    return keys


@njit(cache=True, inline="always")
def _sub_in_reach(slot, sub, reach_tiles, first, last):
    """Whether sub-cell ``sub`` of the tile in table ``slot`` lies in half-cells first..last.

    Half-cells are counted from the computed tile's first one; ``first`` and
    ``last`` bound the half-cells holding voxels within reach of the tile.
    """
    side = 2 * reach_tiles + 1
    d = (slot // (side * side), (slot // side) % side, slot % side)
    bits = ((sub >> 2) & 1, (sub >> 1) & 1, sub & 1)
    for a in range(3):
        half = 2 * (d[a] - reach_tiles) + bits[a]
        if half < first or half > last:
            return False
    return True


@njit(cache=True, parallel=True)
def _nearest_to_tiles(tile_coords, table, ranges, u, reach_tiles, first, last, enough):
    """Squared distance from each tile's voxel centres to the nearest particle (or inf).

    The search stops at a distance below ``enough`` (squared): callers only
    classify tiles, so a closer particle changes nothing.
    """
    n = tile_coords.shape[0]
    out = np.full(n, np.inf)
    centre = table.shape[1] // 2  # the tile itself first: its particles end most searches
    for t in prange(n):
        best = np.inf
        for step in range(table.shape[1]):
            slot = (centre + step) % table.shape[1]
            o = table[t, slot]
            if o < 0 or best < enough:
                continue
            for sub in range(8):
                if not _sub_in_reach(slot, sub, reach_tiles, first, last):
                    continue
                for p in range(ranges[o, sub, 0], ranges[o, sub, 1]):
                    d2 = 0.0
                    for a in range(3):
                        x = u[p, a] - tile_coords[t, a] * TILE
                        c = min(max(np.floor(x + 0.5), 0.0), TILE - 1.0)  # nearest voxel centre
                        d2 += (x - c) * (x - c)
                    best = min(best, d2)
        out[t] = best
    return out


def _reach(distance):
    """Tile ring and half-cell range (from a tile's first half-cell) within ``distance`` voxels."""
    ring = int(distance // TILE) + 1
    first = int(math.floor(-distance / _HALF_TILE))
    last = int(math.floor((TILE - 1 + distance) / _HALF_TILE))
    return ring, first, last


def _layout(positions, voxel_size, pad, support):
    """Bin particles and list the tiles to compute.

    Returns ``(order, u, ranges, tile_coords, table, ring, n_near)``: the
    particle order, sorted positions in voxel units, the particle range of each
    sub-cell of the occupied tiles, the coordinates of every tile with a voxel
    within ``pad`` of a particle, the occupied tiles within ``ring`` tiles of
    each, and the number ``n_near`` of leading tiles within ``support`` (the
    ones a kernel reaches; the rest only hold the outer part of the band).
    """
    extent = float(np.abs(positions).max()) / voxel_size / TILE
    if extent >= _KEY_OFFSET - 2:
        raise ValueError(
            f"particles lie {extent:.3g} tiles of {TILE} voxels from the origin; "
            f"the lattice holds {_KEY_OFFSET - 2} (use a larger voxel or move the scene)"
        )
    u, keys = _voxel_coords(positions, 1.0 / voxel_size)
    order = _stable_argsort(keys)
    sorted_keys = keys[order]
    del keys
    u = _take_rows(u, order)
    occupied, ranges = _sub_cells(sorted_keys)
    del sorted_keys
    lo, hi = _sub_boxes(ranges, u)
    # one box per occupied tile (its sub-cells' boxes reach the same tiles within pad, at an
    # eighth of the keys to deduplicate); tiles beyond pad are dropped by distance below
    tlo = np.floor((lo.min(axis=1) - pad) / TILE).astype(np.int64)
    thi = np.floor((hi.max(axis=1) + pad) / TILE).astype(np.int64)
    coords = levelset.decode_keys(np.unique(_box_keys(tlo, thi)))
    ring, first, last = _reach(max(pad, support))
    table = levelset.neighbour_table(coords, among=occupied, reach=ring)
    d2 = _nearest_to_tiles(coords, table, ranges, u, ring, first, last, support * support)
    near = d2 < support * support
    band = ~near & (d2 < pad * pad)
    # kernel-reached tiles first, so that density and velocity are a prefix of the arrays
    pick = np.concatenate((np.flatnonzero(near), np.flatnonzero(band)))
    return order, u, ranges, coords[pick], table[pick], ring, int(near.sum())


# --------------------------------------------------------------------------- gather

# float32 constants: a float64 literal would promote the vector loops to float64
_F0 = np.float32(0.0)
_F1 = np.float32(1.0)
_F2 = np.float32(2.0)
_HALF = np.float32(0.5)
_QUARTER = np.float32(0.25)
_BULK = _HALF  # colour field above which a Zhu-Bridson "outside" is a gap
_LANES = 8  # float32 lanes of a 256-bit vector
_GROUP = 2  # 2 x 2 voxel columns share a candidate list; the *4 loops below assume 2


# The loops below run from 0 over slices: with a runtime start index Numba's
# negative-index wraparound makes LLVM emit gathers and scatters instead of
# contiguous vector loads.


@njit(cache=True, fastmath=True, inline="always")
def _shape(kind, q):
    """Kernel shape at q = r / h, branch-free so that loops over it vectorise.

    Wendland C2 is ``(1 - q/2)^4 (2 q + 1)``; the cubic spline is
    ``(2 - q)^3 / 4 - (1 - q)^3`` with each cube clamped at 0, which equals its
    two-piece form.  ``max(x, 0)`` is written ``(x + |x|) / 2``.  Both are 1 at 0.
    """
    if kind == CUBIC_SPLINE:
        a = _F2 - q
        a = _HALF * (a + abs(a))
        b = _F1 - q
        b = _HALF * (b + abs(b))
        return _QUARTER * a * a * a - b * b * b
    t = _F1 - _HALF * q
    t = _HALF * (t + abs(t))
    t2 = t * t
    return t2 * t2 * (q + q + _F1)


@njit(cache=True, fastmath=True, inline="always")
def _weights4(kind, fi, fj, fk, gx, gy, gz, gs, inv_h, w00, w01, w10, w11):
    """Weights of the candidates at the 2 x 2 voxels (fi + a, fj + b, fk); returns their sums.

    One loop serves four voxels so that the loads and the loop overhead are shared.
    """
    s00 = _F0
    s01 = _F0
    s10 = _F0
    s11 = _F0
    for p in range(gx.shape[0]):
        dx0 = fi - gx[p]
        dx1 = dx0 + _F1
        dy0 = fj - gy[p]
        dy1 = dy0 + _F1
        dz = fk - gz[p]
        dz2 = dz * dz
        x0 = dx0 * dx0 + dz2
        x1 = dx1 * dx1 + dz2
        y0 = dy0 * dy0
        y1 = dy1 * dy1
        m = gs[p]
        a = m * _shape(kind, math.sqrt(x0 + y0) * inv_h)
        b = m * _shape(kind, math.sqrt(x0 + y1) * inv_h)
        c = m * _shape(kind, math.sqrt(x1 + y0) * inv_h)
        d = m * _shape(kind, math.sqrt(x1 + y1) * inv_h)
        w00[p] = a
        w01[p] = b
        w10[p] = c
        w11[p] = d
        s00 += a
        s01 += b
        s10 += c
        s11 += d
    return s00, s01, s10, s11


@njit(cache=True, fastmath=True, inline="always")
def _weights4_offsets(kind, fi, fj, fk, gx, gy, gz, gs, inv_h, w00, w01, w10, w11, mean):
    """:func:`_weights4` that also sums the weighted positions into ``mean[voxel, axis]``.

    Fused because the positions are loaded for the weights anyway.
    """
    s00 = _F0
    s01 = _F0
    s10 = _F0
    s11 = _F0
    x00 = y00 = z00 = _F0
    x01 = y01 = z01 = _F0
    x10 = y10 = z10 = _F0
    x11 = y11 = z11 = _F0
    for p in range(gx.shape[0]):
        px = gx[p]
        py = gy[p]
        pz = gz[p]
        dx0 = fi - px
        dx1 = dx0 + _F1
        dy0 = fj - py
        dy1 = dy0 + _F1
        dz = fk - pz
        dz2 = dz * dz
        r0 = dx0 * dx0 + dz2
        r1 = dx1 * dx1 + dz2
        q0 = dy0 * dy0
        q1 = dy1 * dy1
        m = gs[p]
        a = m * _shape(kind, math.sqrt(r0 + q0) * inv_h)
        b = m * _shape(kind, math.sqrt(r0 + q1) * inv_h)
        c = m * _shape(kind, math.sqrt(r1 + q0) * inv_h)
        d = m * _shape(kind, math.sqrt(r1 + q1) * inv_h)
        w00[p] = a
        w01[p] = b
        w10[p] = c
        w11[p] = d
        s00 += a
        s01 += b
        s10 += c
        s11 += d
        x00 += a * px
        y00 += a * py
        z00 += a * pz
        x01 += b * px
        y01 += b * py
        z01 += b * pz
        x10 += c * px
        y10 += c * py
        z10 += c * pz
        x11 += d * px
        y11 += d * py
        z11 += d * pz
    mean[0, 0], mean[0, 1], mean[0, 2] = x00, y00, z00
    mean[1, 0], mean[1, 1], mean[1, 2] = x01, y01, z01
    mean[2, 0], mean[2, 1], mean[2, 2] = x10, y10, z10
    mean[3, 0], mean[3, 1], mean[3, 2] = x11, y11, z11
    return s00, s01, s10, s11


@njit(cache=True, fastmath=True, inline="always")
def _dot4(w00, w01, w10, w11, v):
    """Four weighted sums of one per-candidate quantity."""
    a = _F0
    b = _F0
    c = _F0
    d = _F0
    for p in range(v.shape[0]):
        x = v[p]
        a += w00[p] * x
        b += w01[p] * x
        c += w10[p] * x
        d += w11[p] * x
    return a, b, c, d


@njit(cache=True, fastmath=True, inline="always")
def _dot4x3(w00, w01, w10, w11, u, v, w, a, col):
    """Four weighted sums of each of three per-candidate quantities, in one pass.

    Writes ``a[voxel, col + quantity]``.
    """
    s0 = _F0
    s1 = _F0
    s2 = _F0
    s3 = _F0
    s4 = _F0
    s5 = _F0
    s6 = _F0
    s7 = _F0
    s8 = _F0
    s9 = _F0
    s10 = _F0
    s11 = _F0
    for p in range(u.shape[0]):
        x = u[p]
        y = v[p]
        z = w[p]
        s0 += w00[p] * x
        s1 += w00[p] * y
        s2 += w00[p] * z
        s3 += w01[p] * x
        s4 += w01[p] * y
        s5 += w01[p] * z
        s6 += w10[p] * x
        s7 += w10[p] * y
        s8 += w10[p] * z
        s9 += w11[p] * x
        s10 += w11[p] * y
        s11 += w11[p] * z
    a[0, col] = s0
    a[0, col + 1] = s1
    a[0, col + 2] = s2
    a[1, col] = s3
    a[1, col + 1] = s4
    a[1, col + 2] = s5
    a[2, col] = s6
    a[2, col + 1] = s7
    a[2, col + 2] = s8
    a[3, col] = s9
    a[3, col + 1] = s10
    a[3, col + 2] = s11


@njit(cache=True, fastmath=True, inline="always")
def _dot1x3(w, u, v, x, a):
    """One voxel's weighted sums of three per-candidate quantities, into ``a[0, 0:3]``."""
    s0 = _F0
    s1 = _F0
    s2 = _F0
    for p in range(u.shape[0]):
        s0 += w[p] * u[p]
        s1 += w[p] * v[p]
        s2 += w[p] * x[p]
    a[0, 0] = s0
    a[0, 1] = s1
    a[0, 2] = s2


@njit(cache=True, fastmath=True, inline="always")
def _nearest4(fi, fj, fk, gx, gy, gz):
    """Squared distance from each of the 2 x 2 voxels to its nearest candidate."""
    inf = np.float32(np.inf)
    a = inf
    b = inf
    c = inf
    d = inf
    for p in range(gx.shape[0]):
        dx0 = fi - gx[p]
        dx1 = dx0 + _F1
        dy0 = fj - gy[p]
        dy1 = dy0 + _F1
        dz = fk - gz[p]
        x0 = dx0 * dx0 + dz * dz
        x1 = dx1 * dx1 + dz * dz
        a = min(a, x0 + dy0 * dy0)
        b = min(b, x0 + dy1 * dy1)
        c = min(c, x1 + dy0 * dy0)
        d = min(d, x1 + dy1 * dy1)
    return a, b, c, d


@njit(cache=True, inline="always")
def _finish_group(
    t,
    gi,
    gj,
    weight,
    centre,
    values,
    nearest2,
    n_vel,
    stride,
    method,
    radius,
    slope,
    cap,
    density,
    phi,
    vel_out,
    attr_out,
):
    """Write the 4 x 8 voxels of the column group at ``(gi, gj)`` of tile ``t``.

    ``weight[v, k]`` is voxel ``(gi + v // 2, gj + v % 2, k)``'s weight sum,
    ``centre[v, :, k]`` and ``values[v, :, k]`` its weighted sums of the
    positions and quantities, ``nearest2[v, k]`` its squared distance to the
    nearest particle.  Done for a whole group at once, so that the loops run
    along k over contiguous voxels.  Tiles beyond the fog arrays
    (``t >= len(density)``) lie outside every support and only carry level-set
    values.  A coarser velocity lattice (``stride`` > 1) is written at the
    group's first column only, where ``values[0, :n_vel]`` holds the sums of
    its lattice voxels.
    """
    fog = t < density.shape[0]
    for v in range(4):
        i = gi + v // 2
        j = gj + v % 2
        for k in range(TILE):
            s = weight[v, k]
            inv = _F1 / s if s > _F0 else _F0
            if fog:
                density[t, i, j, k] = s
                for a in range(n_vel if stride == 1 else 0):
                    vel_out[t, i, j, k, a] = values[v, a, k] * inv
                for a in range(n_vel, values.shape[1]):
                    attr_out[a - n_vel, t, i, j, k] = values[v, a, k] * inv
                if stride > 1 and v == 0 and n_vel and i % stride == 0 and j % stride == 0:
                    if k % stride == 0:
                        for a in range(n_vel):
                            vel_out[t, i // stride, j // stride, k // stride, a] = (
                                values[v, a, k] * inv
                            )
            if method < 0:
                continue
            if method == COLOUR_FIELD:
                phi[t, i, j, k] = _HALF - s
            elif s <= _F0:
                phi[t, i, j, k] = cap
            elif method == ZHU_BRIDSON:
                ax = i - centre[v, 0, k] * inv
                ay = j - centre[v, 1, k] * inv
                az = k - centre[v, 2, k] * inv
                averaged = math.sqrt(ax * ax + ay * ay + az * az) - radius
                if averaged > _F0 and s > _BULK:
                    # a gap between clumped particles, where the averaged position strays
                    # from x although the colour field is well inside: inside, as the
                    # colour field says
                    averaged = (_HALF - s) / slope
                phi[t, i, j, k] = averaged
            else:
                phi[t, i, j, k] = math.sqrt(nearest2[v, k]) - radius


@njit(cache=True, parallel=True, fastmath=True)
def _gather(
    tile_coords,
    table,
    ranges,
    ring,
    first,
    last,
    u,
    volume,
    norm,
    velocity,
    stride,
    attrs,
    h,
    kind,
    method,
    radius,
    slope,
    cap,
    density,
    phi,
    vel_out,
    attr_out,
):
    """Splat sorted particles into the given tiles (all lengths in voxel units).

    ``table``, ``ranges``, ``ring``, ``first`` and ``last`` locate the particles
    that may reach each tile (see :func:`_layout` and :func:`_sub_in_reach`).
    ``u`` (N, 3) holds the sorted positions and ``volume`` (N,) or (1,) for all,
    ``velocity`` (N, 3) or (0, 3) and ``attrs`` (N, m) the particles' values in
    the same order.  ``norm`` is the kernel's ``W(0, h)`` over the
    voxel volume.  Writes ``density`` (T, 8, 8, 8), ``phi`` (raw level set, or
    empty when ``method`` < 0), ``vel_out`` (T, 8 / stride, 8 / stride,
    8 / stride, 3) or empty, and ``attr_out`` (m, T, 8, 8, 8).  The velocity
    is the Shepard average at the voxels whose indices are multiples of
    ``stride`` (1, 2, 4 or 8): the points of the coarser lattice of voxel
    ``stride`` voxels, from the weights computed anyway.

    Each tile gathers the particles within the support of its voxels, bucketed
    by voxel slab along z; each 2 x 2 group of voxel columns keeps those within
    reach of it, and each voxel then sums over the buckets its support spans.
    Every tile is written by one thread in a fixed order: runs are
    reproducible for any number of threads.  Tiles run in up to 512 chunks
    that reuse their scratch arrays (allocating them per tile cost 5 %).
    """
    support = np.float32(SUPPORT * h)
    support2 = support * support
    inv_h = np.float32(1.0 / h)
    top = np.float32(TILE - 1) + support
    far = np.float32(TILE) + 2 * support  # padding candidates' coordinates: out of every support
    reach = int(math.ceil(SUPPORT * h))
    buckets = TILE + 2 * reach  # floor(z) of a candidate lies in [-reach, TILE + reach)
    n_vel = 3 if velocity.shape[0] > 0 else 0
    n_val = n_vel + attrs.shape[1]
    uniform = volume.shape[0] == 1
    offsets = method == ZHU_BRIDSON
    nearest = method == SPHERES
    n_tiles = tile_coords.shape[0]
    n_chunks = min(n_tiles, 512)
    for chunk in prange(n_chunks):
        # scratch reused by the chunk's tiles (grown when a tile needs more)
        cap_total = 0
        cap_n = -1
        slab = np.empty(0, np.int64)
        which = np.empty(0, np.int64)
        sx = np.empty(0, np.float32)
        sy = np.empty(0, np.float32)
        sz = np.empty(0, np.float32)
        sb = np.empty(0, np.int64)
        ss = np.empty(0, np.float32)
        sv = np.empty((n_val, 0), np.float32)
        gx = np.empty(0, np.float32)
        gy = np.empty(0, np.float32)
        gz = np.empty(0, np.float32)
        gb = np.empty(0, np.int64)
        gq = np.empty(0, np.int64)
        gs = np.empty(0, np.float32)
        gv = np.empty((n_val, 0), np.float32)
        wt = np.empty((4, 0), np.float32)
        counts = np.zeros(buckets + 1, np.int64)
        fill = np.zeros(buckets, np.int64)
        sums = np.empty((4, n_val), np.float32)
        mean = np.zeros((4, 3), np.float32)
        weight = np.empty((4, TILE), np.float32)
        centre = np.empty((4, 3, TILE), np.float32)
        values = np.zeros((4, n_val, TILE), np.float32)
        nearest2 = np.empty((4, TILE), np.float32)
        for t in range(chunk * n_tiles // n_chunks, (chunk + 1) * n_tiles // n_chunks):
            ox = np.float32(tile_coords[t, 0] * TILE)
            oy = np.float32(tile_coords[t, 1] * TILE)
            oz = np.float32(tile_coords[t, 2] * TILE)
            # 1. the tile's candidates, counting-sorted by z slab
            total = 0
            for slot in range(table.shape[1]):
                o = table[t, slot]
                if o >= 0:
                    for sub in range(8):
                        if _sub_in_reach(slot, sub, ring, first, last):
                            total += ranges[o, sub, 1] - ranges[o, sub, 0]
            if total > cap_total:
                cap_total = total
                slab = np.empty(total, np.int64)
                which = np.empty(total, np.int64)
            counts[:] = 0
            seen = 0
            for slot in range(table.shape[1]):
                o = table[t, slot]
                if o < 0:
                    continue
                for sub in range(8):
                    if not _sub_in_reach(slot, sub, ring, first, last):
                        continue
                    for p in range(ranges[o, sub, 0], ranges[o, sub, 1]):
                        x = u[p, 0] - ox
                        y = u[p, 1] - oy
                        z = u[p, 2] - oz
                        near = -support < x < top and -support < y < top and -support < z < top
                        b = int(math.floor(z)) + reach if near else buckets
                        slab[seen] = b
                        which[seen] = p
                        counts[b] += 1
                        seen += 1
            n = seen - counts[buckets]
            fill[0] = 0
            for b in range(1, buckets):
                fill[b] = fill[b - 1] + counts[b - 1]
            if n > cap_n:
                cap_n = n
                sx = np.empty(n, np.float32)
                sy = np.empty(n, np.float32)
                sz = np.empty(n, np.float32)
                sb = np.empty(n, np.int64)
                ss = np.empty(n, np.float32)
                sv = np.empty((n_val, n), np.float32)  # the tile's copy, read by every group
                # a column group's scratch: one spare slot for the branch-free compaction and
                # _LANES - 1 more so that every window can be rounded up to whole vectors
                room = n + _LANES
                gx = np.empty(room, np.float32)
                gy = np.empty(room, np.float32)
                gz = np.empty(room, np.float32)
                gb = np.empty(room, np.int64)
                gq = np.empty(room, np.int64)
                gs = np.empty(room, np.float32)
                gv = np.empty((n_val, room), np.float32)
                wt = np.empty((4, room), np.float32)
            for q in range(seen):
                b = slab[q]
                if b < buckets:
                    p = which[q]
                    at = fill[b]
                    fill[b] += 1
                    sx[at] = u[p, 0] - ox
                    sy[at] = u[p, 1] - oy
                    sz[at] = u[p, 2] - oz
                    sb[at] = b
                    ss[at] = (volume[0] if uniform else volume[p]) * norm
                    for a in range(n_vel):
                        sv[a, at] = velocity[p, a]
                    for a in range(n_vel, n_val):
                        sv[a, at] = attrs[p, a - n_vel]
            # scratch for one column group: one spare slot for the branch-free compaction and
            # _LANES - 1 more so that every window can be rounded up to whole vectors
            # one column group's sums for all its 4 x 8 voxels, finished together after the k loop
            for gi in range(0, TILE, _GROUP):
                for gj in range(0, TILE, _GROUP):
                    # 2. candidates within the support of these columns, still in slab order
                    g = 0
                    fi0 = np.float32(gi)
                    fi1 = np.float32(gi + _GROUP - 1)
                    fj0 = np.float32(gj)
                    fj1 = np.float32(gj + _GROUP - 1)
                    # branch-free compaction of the indices only; the values follow in one pass
                    for q in range(n):
                        dx = max(fi0 - sx[q], _F0, sx[q] - fi1)
                        dy = max(fj0 - sy[q], _F0, sy[q] - fj1)
                        gq[g] = q
                        g += 1 if dx * dx + dy * dy < support2 else 0
                    for r in range(g):
                        q = gq[r]
                        gx[r] = sx[q]
                        gy[r] = sy[q]
                        gz[r] = sz[q]
                        gb[r] = sb[q]
                        gs[r] = ss[q]
                        for a in range(n_val):
                            gv[a, r] = sv[a, q]
                    for r in range(g, g + _LANES):  # weightless padding beyond the support
                        gx[r] = gy[r] = gz[r] = far
                        gs[r] = _F0
                        gv[:, r] = _F0
                    # 3. each 2 x 2 block of voxels sums over the slabs its support spans
                    lo = 0
                    hi = 0
                    fi = np.float32(gi)
                    fj = np.float32(gj)
                    for k in range(TILE):
                        fk = np.float32(k)
                        while lo < g and gb[lo] < k:  # slab k - reach and below: z <= k - support
                            lo += 1
                        while hi < g and gb[hi] < k + 2 * reach:
                            hi += 1
                        # candidates beyond the window are at least a support away in z and
                        # weigh exactly 0, so rounding the window up to whole vectors leaves
                        # the sums as they are and spares the scalar remainder loop
                        end = lo + (hi - lo + _LANES - 1) // _LANES * _LANES
                        x = gx[lo:end]
                        y = gy[lo:end]
                        z = gz[lo:end]
                        w00 = wt[0, lo:end]
                        w01 = wt[1, lo:end]
                        w10 = wt[2, lo:end]
                        w11 = wt[3, lo:end]
                        m = gs[lo:end]
                        # the kernel as a constant, so that the inlined loops carry no branch on it
                        if offsets and kind == CUBIC_SPLINE:
                            s00, s01, s10, s11 = _weights4_offsets(
                                CUBIC_SPLINE,
                                fi,
                                fj,
                                fk,
                                x,
                                y,
                                z,
                                m,
                                inv_h,
                                w00,
                                w01,
                                w10,
                                w11,
                                mean,
                            )
                        elif offsets:
                            s00, s01, s10, s11 = _weights4_offsets(
                                WENDLAND, fi, fj, fk, x, y, z, m, inv_h, w00, w01, w10, w11, mean
                            )
                        elif kind == CUBIC_SPLINE:
                            s00, s01, s10, s11 = _weights4(
                                CUBIC_SPLINE, fi, fj, fk, x, y, z, m, inv_h, w00, w01, w10, w11
                            )
                        else:
                            s00, s01, s10, s11 = _weights4(
                                WENDLAND, fi, fj, fk, x, y, z, m, inv_h, w00, w01, w10, w11
                            )
                        start = 0
                        on_lattice = True  # voxel (gi, gj, k) lies on the velocity lattice
                        if n_vel == 3:
                            vx, vy, vz = gv[0, lo:end], gv[1, lo:end], gv[2, lo:end]
                            if stride == 1:
                                _dot4x3(w00, w01, w10, w11, vx, vy, vz, sums, 0)
                            else:  # only (gi, gj, k) can be on it: stride is even
                                on_lattice = (gi % stride == 0) and (gj % stride == 0)
                                on_lattice = on_lattice and k % stride == 0
                                if on_lattice:
                                    _dot1x3(w00, vx, vy, vz, sums)
                            start = 3
                        for a in range(start, n_val):
                            sums[0, a], sums[1, a], sums[2, a], sums[3, a] = _dot4(
                                w00, w01, w10, w11, gv[a, lo:end]
                            )
                        if nearest:
                            n00, n01, n10, n11 = _nearest4(
                                fi, fj, fk, gx[lo:hi], gy[lo:hi], gz[lo:hi]
                            )
                        else:
                            n00 = n01 = n10 = n11 = _F0
                        weight[0, k], weight[1, k], weight[2, k], weight[3, k] = s00, s01, s10, s11
                        nearest2[0, k], nearest2[1, k] = n00, n01
                        nearest2[2, k], nearest2[3, k] = n10, n11
                        for v in range(4):
                            for c in range(3):
                                centre[v, c, k] = mean[v, c]
                            for c in range(start if stride > 1 else 0, n_val):
                                values[v, c, k] = sums[v, c]
                        if on_lattice and stride > 1:
                            for c in range(n_vel):
                                values[0, c, k] = sums[0, c]
                    _finish_group(
                        t,
                        gi,
                        gj,
                        weight,
                        centre,
                        values,
                        nearest2,
                        n_vel,
                        stride,
                        method,
                        radius,
                        slope,
                        cap,
                        density,
                        phi,
                        vel_out,
                        attr_out,
                    )


# --------------------------------------------------------------------------- calibration


@njit(cache=True)
def _flat_face(kind, h, radius, samples):
    """Mean Zhu-Bridson offset and mean union-of-spheres height over a flat lattice face.

    The lattice is cubic with unit spacing and its top layer at z = -1/2, so the
    continuum it samples ends at z = 0.  Returns ``(offset, height)`` averaged
    over ``samples^2`` points of one lattice cell: ``offset`` is ``|x - xbar|`` at
    z = 0 (kernel ``kind``, smoothing length ``h``), ``height`` the top of the
    union of spheres of radius ``radius``.
    """
    reach = int(math.ceil(max(SUPPORT * h, radius))) + 1
    offset = 0.0
    height = 0.0
    for a in range(samples):
        for b in range(samples):
            x = (a + 0.5) / samples
            y = (b + 0.5) / samples
            total = 0.0
            ox = 0.0
            oy = 0.0
            oz = 0.0
            top = -np.inf
            for i in range(-reach, reach + 1):
                for j in range(-reach, reach + 1):
                    for layer in range(reach + 1):
                        dx = x - i
                        dy = y - j
                        dz = layer + 0.5
                        w = kernel(kind, math.sqrt(dx * dx + dy * dy + dz * dz), h)
                        total += w
                        ox += w * dx
                        oy += w * dy
                        oz += w * dz
                        lateral = radius * radius - dx * dx - dy * dy
                        if lateral >= 0.0:
                            top = max(top, math.sqrt(lateral) - dz)
            offset += math.sqrt(ox * ox + oy * oy + oz * oz) / total
            height += top
    n = samples * samples
    return offset / n, height / n


@njit(cache=True)
def _centre_value(kind, h):
    """``W(0, h)``, the kernel's normalisation: both shapes in :func:`_weights` are 1 at q = 0."""
    return kernel(kind, 0.0, h)


def face_slope(kernel_name: str, h: float) -> float:
    """Slope of the colour field across a flat face of a uniform fluid, per unit of length.

    It is the kernel integrated over the plane through its centre,
    ``2 pi int_0^2h W(r) r dr``, so ``(1/2 - c) / slope`` approximates the
    signed distance near the surface.  ``h`` is in the unit of the result's
    reciprocal (voxels in the splatter).

    Examples
    --------
    >>> round(face_slope("wendland", 1.0), 4), round(face_slope("cubic", 1.0), 4)
    (0.75, 0.7)
    """
    return _unit_face_slope(kernel_id(kernel_name)) / h


@cache
def _unit_face_slope(kind: int) -> float:
    r = np.linspace(0.0, SUPPORT, 4001)
    w = np.array([_centre_value(kind, 1.0) * _shape(kind, np.float32(x)) for x in r])
    return float(2.0 * math.pi * np.trapz(w * r, r))


@lru_cache(maxsize=64)
def flat_face_calibration(kernel_name: str, h_over_dp: float, radius_over_dp: float = 1.0):
    """Constants that put a flat face of a particle lattice half a spacing beyond its centres.

    A cubic lattice of spacing ``dp`` samples a continuum that ends ``dp / 2``
    beyond its outermost centres.  Returns, in units of ``dp``:

    ``zb_radius``
        The Zhu-Bridson radius ``rbar``: the mean ``|x - xbar|`` on that plane.
    ``sphere_height``
        The mean height of the union of spheres of radius ``radius_over_dp``
        above that plane (the inward shift that puts the face on it on average).

    Examples
    --------
    >>> zb, top = flat_face_calibration("wendland", 1.0, 1.0)
    >>> round(zb, 3), round(top, 3)
    (0.514, 0.411)
    """
    kind = kernel_id(kernel_name)
    return _flat_face(kind, float(h_over_dp), float(radius_over_dp), 16)


# --------------------------------------------------------------------------- public API


def _as_positions(positions):
    positions = np.ascontiguousarray(positions, dtype=np.float32).reshape(-1, 3)
    if not np.isfinite(positions).all():
        raise ValueError("positions hold NaN or infinite values; drop those particles first")
    return positions


def _per_particle(values, n, name):
    """A scalar as a 1-element float32 array, or an (N,) array checked and made float32."""
    arr = np.asarray(values, dtype=np.float32)
    if arr.ndim == 0:
        return arr.reshape(1)
    arr = np.ascontiguousarray(arr.reshape(-1))
    if len(arr) != n:
        raise ValueError(f"{name} has {len(arr)} values for {n} particles")
    return arr


def _check_common(voxel_size, h):
    if not voxel_size > 0:
        raise ValueError("voxel_size must be positive")
    if not h > 0:
        raise ValueError("h must be positive")


def splat_fog(
    positions: np.ndarray,
    weights,
    *,
    voxel_size: float,
    h: float,
    kernel: str = "wendland",
    name: str = "density",
) -> SparseGrid:
    """Splat particles into one fog grid ``f(x) = sum_j w_j W(x - x_j, h)``.

    Parameters
    ----------
    positions : ndarray, shape (N, 3)
        Particle centres (world units).
    weights : float or ndarray, shape (N,)
        Per-particle weights; volumes (``m / rho``) give a colour field that is
        about 1 inside a fluid.  ``W`` is in 1 / length^3, so the result has the
        units of ``weights`` / length^3.
    voxel_size : float
        Voxel edge (world units).
    h : float
        Smoothing length; the support is ``2 h``.
    kernel : {"wendland", "cubic"}
        SPH kernel.
    name : str
        Grid name.

    Returns
    -------
    SparseGrid
        Fog volume, background 0; only tiles with a non-zero voxel are stored.

    Examples
    --------
    >>> import numpy as np
    >>> grid = splat_fog(np.zeros((1, 3)), 1e-6, voxel_size=0.01, h=0.02, name="foam")
    >>> grid.name, grid.grid_class, len(grid) > 0
    ('foam', 'fog_volume', True)
    """
    grids = _splat(
        _as_positions(positions),
        weights,
        voxel_size=voxel_size,
        h=h,
        kernel=kernel,
        velocity=None,
        attributes=None,
        surface=None,
        half_width=0,
        smoothing=0,
        particle_radius=None,
        density=True,
    )
    fog = grids["density"]
    fog.name = name
    return fog


def splat_frame(
    positions: np.ndarray,
    *,
    voxel_size: float,
    h: float,
    volumes,
    kernel: str = "wendland",
    velocity: np.ndarray | None = None,
    attributes: dict[str, np.ndarray] | None = None,
    surface: str | None = "zhu-bridson",
    half_width: int = 3,
    smoothing: int = 0,
    particle_radius: float | None = None,
    density: bool = True,
    velocity_voxel_size: float | None = None,
) -> dict[str, SparseGrid]:
    """Splat one particle frame into surface, density, velocity and attribute grids.

    Parameters
    ----------
    positions : ndarray, shape (N, 3)
        Finite particle centres (world units).
    voxel_size : float
        Voxel edge; half the particle spacing ``dp`` resolves the surface well.
    h : float
        Splatting smoothing length (support ``2 h``).  This is a rendering
        choice, not the solver's ``h``: ``h = dp`` keeps the density ripple of a
        particle lattice under 4 % (Wendland) and the footprint at 4 voxels when
        ``voxel_size = dp / 2``; 1.25 dp smooths the clumps of real solver
        output (no bubbles inside the fluid).  Cost grows as ``(h / voxel_size)^3``.
    volumes : float or ndarray, shape (N,)
        Particle volumes ``m / rho`` (or ``dp^3`` when mass or density are
        missing).
    kernel : {"wendland", "cubic"}
        SPH kernel; both have support ``2 h``.
    velocity : ndarray, shape (N, 3), optional
        Particle velocities; gives a ``velocity`` grid (Shepard average).
    attributes : dict of str to ndarray, optional
        Named per-particle scalars (``Press`` ...), each giving a float grid of
        its Shepard average under the same name.
    surface : {"zhu-bridson", "colour-field", "spheres"} or None
        Level-set method (see the module docstring); None skips the surface.
    half_width : int
        Narrow-band half width in voxels; the level set's background is
        ``half_width * voxel_size``.
    smoothing : int
        Passes of mean-curvature smoothing of the level set.
    particle_radius : float, optional
        ``"spheres"``: the sphere radius (default ``dp``; it must be below
        ``2 h``).  ``"zhu-bridson"``: the radius ``rbar`` (default from
        :func:`flat_face_calibration`).  Ignored by ``"colour-field"``.
    density : bool
        Also return the ``density`` fog grid.
    velocity_voxel_size : float, optional
        Voxel edge of the ``velocity`` grid (default ``voxel_size``), on its own
        world-anchored lattice: voxel ``(i, j, k)`` at ``(i, j, k) *
        velocity_voxel_size``.  At 2, 4 or 8 times ``voxel_size`` it is the
        Shepard average at every 2nd (4th, 8th) voxel of the gather, at almost
        no cost (a coarse velocity grid is 8 times smaller to store and
        write); other sizes take a gather of their own.

    Returns
    -------
    dict of str to SparseGrid
        ``"surface"``, ``"density"``, ``"velocity"`` and attribute grids, as asked.

    Examples
    --------
    >>> import numpy as np
    >>> g = np.arange(10) * 0.01
    >>> pos = np.stack(np.meshgrid(g, g, g), -1).reshape(-1, 3)
    >>> grids = splat_frame(pos, voxel_size=0.005, h=0.01, volumes=1e-6,
    ...                     velocity=np.zeros_like(pos))
    >>> sorted(grids)
    ['density', 'surface', 'velocity']
    """
    return _splat(
        _as_positions(positions),
        volumes,
        voxel_size=voxel_size,
        h=h,
        kernel=kernel,
        velocity=velocity,
        attributes=attributes,
        surface=surface,
        half_width=half_width,
        smoothing=smoothing,
        particle_radius=particle_radius,
        density=density,
        velocity_voxel_size=velocity_voxel_size,
    )


def _splat(
    positions,
    volumes,
    *,
    voxel_size,
    h,
    kernel,
    velocity,
    attributes,
    surface,
    half_width,
    smoothing,
    particle_radius,
    density,
    velocity_voxel_size=None,
):
    _check_common(voxel_size, h)
    n = len(positions)
    kind = kernel_id(kernel)
    if surface is not None and surface not in SURFACES:
        raise ValueError(f"unknown surface method {surface!r}; choose one of {sorted(SURFACES)}")
    method = _NO_SURFACE if surface is None else SURFACES[surface]
    if method != _NO_SURFACE and half_width < 1:
        raise ValueError("half_width must be at least 1 voxel")
    vol = _per_particle(volumes, n, "volumes")
    if (vol <= 0).any() or not np.isfinite(vol).all():
        raise ValueError("volumes must be positive and finite")
    attributes = dict(attributes or {})
    h_vox = h / voxel_size
    support = SUPPORT * h_vox
    spacing = float(np.cbrt(vol.mean(dtype=np.float64))) / voxel_size if n else 1.0

    # raw radius and how far the band reaches beyond the particles, in voxels
    shift = 0.0
    if method == ZHU_BRIDSON:
        if particle_radius:
            radius = particle_radius / voxel_size
        else:
            radius = flat_face_calibration(kernel, round(h_vox / spacing, 6))[0] * spacing
        reach = max(radius, 0.5 * spacing) + half_width
    elif method == SPHERES:
        radius = particle_radius / voxel_size if particle_radius else spacing
        if radius >= support:
            raise ValueError("particle_radius must be below the kernel support 2 h")
        shift = flat_face_calibration(kernel, 1.0, round(radius / spacing, 6))[1] * spacing
        reach = radius + half_width
    else:
        radius = 0.0
        reach = 0.5 * spacing + half_width
    pad = max(support, reach + 1.0)
    cap = float(half_width) + max(shift, 0.0)

    velocity = None if velocity is None else np.asarray(velocity, np.float32).reshape(n, 3)
    stride, velocity_voxel = _velocity_lattice(voxel_size, velocity_voxel_size)
    if n == 0:
        with_velocity = velocity is not None
        return _empty(
            voxel_size, method, half_width, with_velocity, attributes, density, velocity_voxel
        )
    apart = None
    if velocity is not None and stride == 0:  # not a lattice of this gather: a gather of its own
        apart = _splat(
            positions,
            volumes,
            voxel_size=velocity_voxel,
            h=h,
            kernel=kernel,
            velocity=velocity,
            attributes=None,
            surface=None,
            half_width=0,
            smoothing=0,
            particle_radius=None,
            density=False,
        )["velocity"]
        velocity = None
        stride = 1

    order, u, ranges, coords, table, ring, n_near = _layout(positions, voxel_size, pad, support)
    t = len(coords)
    _, first, last = _reach(support)
    # per-particle inputs in the sorted order, so that tiles read them in runs, not at random
    names = list(attributes)
    attrs = np.empty((n, len(names)), np.float32)
    for a, key in enumerate(names):
        values = _per_particle(attributes[key], n, key)
        attrs[:, a] = values[order] if len(values) > 1 else values
    vel_in = np.zeros((0, 3), np.float32) if velocity is None else _take_rows(velocity, order)
    if len(vol) > 1:
        vol = vol[order]
    # the kernel's normalisation over the voxel volume (both shapes are 1 at q = 0)
    norm = _centre_value(kind, h_vox) / voxel_size**3
    # fog arrays hold the kernel-reached tiles only; the level set holds them all
    dens = np.empty((n_near, TILE, TILE, TILE), np.float32)
    phi = np.empty((t if method >= 0 else 0, TILE, TILE, TILE), np.float32)
    side = TILE // stride
    vel_out = np.empty((n_near if velocity is not None else 0, side, side, side, 3), np.float32)
    attr_out = np.empty((len(names), n_near, TILE, TILE, TILE), np.float32)
    _gather(
        coords,
        table,
        ranges,
        ring,
        first,
        last,
        u,
        vol,
        norm,
        vel_in,
        stride,
        attrs,
        h_vox,
        kind,
        method,
        radius,
        face_slope(kernel, h_vox),
        cap,
        dens,
        phi,
        vel_out,
        attr_out,
    )
    del u, order, attrs, vel_in

    origins = coords * TILE
    grids = {}
    if method >= 0:
        table = levelset.neighbour_table(coords)
        tiles, phi, table = levelset.band_domain(phi, table, cap)  # drops the full raw array
        grids["surface"] = _surface(
            phi, table, origins[tiles], voxel_size, half_width, cap, shift, smoothing
        )
    del phi
    near = origins[:n_near]  # the leading tiles are those a kernel reaches
    if density:
        grids["density"] = SparseGrid("density", voxel_size, near, dens, 0.0, FOG_VOLUME)
    if velocity is not None:
        vel_origins = near
        if stride > 1:
            vel_origins, vel_out = _coarse_tiles(near, vel_out, stride)
        grids["velocity"] = SparseGrid(
            "velocity", velocity_voxel, vel_origins, vel_out, 0.0, UNKNOWN
        )
    elif apart is not None:
        grids["velocity"] = apart
    for a, key in enumerate(names):
        grids[key] = SparseGrid(key, voxel_size, near, attr_out[a])
    return grids


def _velocity_lattice(voxel_size, velocity_voxel_size):
    """``(stride, voxel)`` of the velocity lattice.

    ``stride`` is 1, 2, 4 or 8 when the velocity voxel is that many gather
    voxels (within 1e-6), and 0 when it needs a gather of its own.
    """
    if velocity_voxel_size is None:
        return 1, voxel_size
    if not velocity_voxel_size > 0:
        raise ValueError("velocity_voxel_size must be positive")
    ratio = velocity_voxel_size / voxel_size
    stride = int(round(ratio))
    if stride in (1, 2, 4, 8) and abs(ratio - stride) < 1e-6 * stride:
        return stride, voxel_size * stride
    return 0, float(velocity_voxel_size)


def _coarse_tiles(origins, blocks, stride):
    """Tiles of the coarse lattice from the ``(8 / stride)^3`` blocks of the fine tiles.

    ``origins`` are the fine tiles' index origins; each fine tile's block holds
    the coarse voxels ``origin / stride + (0 .. 8 / stride - 1)``, so ``stride^3``
    fine tiles make one coarse tile.  Voxels no block covers are 0 (background).
    """
    side = TILE // stride
    start = origins // stride  # coarse index of each block's first voxel
    tile = (start // TILE) * TILE
    keys, which = np.unique(levelset.tile_keys(tile // TILE), return_inverse=True)
    slot = (start - tile) // side  # the block's place in its coarse tile, 0 .. stride - 1
    values = np.zeros((len(keys), stride, side, stride, side, stride, side, 3), np.float32)
    values[which.reshape(-1), slot[:, 0], :, slot[:, 1], :, slot[:, 2]] = blocks
    coarse = levelset.decode_keys(keys) * TILE
    return coarse, values.reshape(len(keys), TILE, TILE, TILE, 3)


def _surface(phi0, table, origins, voxel_size, half_width, cap, shift, smoothing):
    """Redistance the raw level set of the band's tiles, keep those holding band voxels.

    ``phi0`` and ``table`` come from :func:`sph2vdb.levelset.band_domain`; values
    are returned in world units with everything beyond the band at the background.
    """
    phi = levelset.solve(phi0, table, cap)
    del phi0
    if smoothing:
        phi = levelset.smooth(phi, table, cap, smoothing)
    if shift:
        phi += np.float32(shift)
    band = np.abs(phi) < half_width
    keep = band.any(axis=(1, 2, 3))
    phi = phi[keep]
    phi *= np.float32(voxel_size)
    background = half_width * voxel_size
    phi[~band[keep]] = background  # beyond the band: exactly the background, so inactive
    return SparseGrid("surface", voxel_size, origins[keep], phi, background, LEVEL_SET, 0.0)


def _empty(voxel_size, method, half_width, with_velocity, attributes, density, velocity_voxel):
    """Grids of an empty frame: the same names, no tiles."""
    origins = np.zeros((0, 3), np.int64)
    scalar = np.zeros((0, TILE, TILE, TILE), np.float32)
    grids = {}
    if method >= 0:
        background = half_width * voxel_size
        grids["surface"] = SparseGrid("surface", voxel_size, origins, scalar, background, LEVEL_SET)
    if density:
        fog = scalar.copy()
        grids["density"] = SparseGrid("density", voxel_size, origins, fog, 0.0, FOG_VOLUME)
    if with_velocity:
        vector = np.zeros((0, TILE, TILE, TILE, 3), np.float32)
        grids["velocity"] = SparseGrid("velocity", velocity_voxel, origins, vector)
    for key in attributes:
        grids[key] = SparseGrid(key, voxel_size, origins, scalar.copy())
    return grids
