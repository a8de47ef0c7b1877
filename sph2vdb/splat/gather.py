"""The splatter's kernel: every grid of a frame from one pass over its tiles.

Tiles run in chunks that reuse their scratch arrays, the chunks shared out to
Python threads by serial, GIL-free kernels (one per kernel shape, level-set
method and set of outputs, see :func:`tiles_kernel`; a fog alone runs the
Zhu-Bridson one).  Each tile gathers the particles within the
support of its voxels, counting-sorted by voxel slab along z, and each 2 x 2
group of voxel columns sums over the slabs its support spans, four voxels to a
vectorised loop.  A tile writes only its own voxels in a fixed order, so
results are the same for any number of threads.  Arrays are float32; Numba
functions are compiled with ``cache=True``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from .binning import candidates_of, sub_in_reach
from .grids import TILE, Waits, in_parts
from .kernels import CUBIC_SPLINE, SUPPORT, WENDLAND, kernel_shape

# level-set methods, as the gather codes them
SPHERES = 0
ZHU_BRIDSON = 1
COLOUR_FIELD = 2
ANISOTROPIC = 3  # ellipsoidal kernels: a gather of its own (ellipsoid_gather), not this one
NO_SURFACE = -1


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
        a = m * kernel_shape(kind, math.sqrt(x0 + y0) * inv_h)
        b = m * kernel_shape(kind, math.sqrt(x0 + y1) * inv_h)
        c = m * kernel_shape(kind, math.sqrt(x1 + y0) * inv_h)
        d = m * kernel_shape(kind, math.sqrt(x1 + y1) * inv_h)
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
        a = m * kernel_shape(kind, math.sqrt(r0 + q0) * inv_h)
        b = m * kernel_shape(kind, math.sqrt(r0 + q1) * inv_h)
        c = m * kernel_shape(kind, math.sqrt(r1 + q0) * inv_h)
        d = m * kernel_shape(kind, math.sqrt(r1 + q1) * inv_h)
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
    surface,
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
    its lattice voxels.  Without ``surface`` the level set is not written.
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
            if method < 0 or not surface:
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


_variants: dict[tuple[int, int, bool, bool], object] = {}


def tiles_kernel(kind: int, method: int, coarse: bool, with_attrs: bool):
    """The gather's serial kernel for one kernel shape, level-set method and set of outputs.

    Each combination is its own compiled function, with all four as constants:
    only the loops it runs are compiled (a fraction of the whole; a first run
    compiles one), and those loops carry no branch on them.  ``coarse``: the
    velocity lattice is coarser than the voxels (stride > 1); ``with_attrs``:
    attribute grids are splatted.  Serial and free of the GIL, so that
    :func:`gather` runs its parts on Python threads: a ``prange`` over this
    body made Numba's parallel passes and LLVM work through it several times
    (a minute and a half of the first run's compile).
    """
    key = (kind, method, bool(coarse), bool(with_attrs))
    kernel = _variants.get(key)
    if kernel is None:
        kernel = _variants[key] = _tiles_kernel(*key)
    return kernel


def _tiles_kernel(KIND, METHOD, COARSE, ATTRS):  # noqa: N803 (constants of the closure)
    @njit(cache=True, fastmath=True, nogil=True)
    def gather_tiles(
        t0,
        t1,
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
        surface,
        radius,
        slope,
        cap,
        density,
        phi,
        vel_out,
        attr_out,
    ):
        """Tiles ``t0`` to ``t1`` (excluded) of :func:`gather`, with one set of scratch arrays."""
        support = np.float32(SUPPORT * h)
        support2 = support * support
        inv_h = np.float32(1.0 / h)
        top = np.float32(TILE - 1) + support
        far = (
            np.float32(TILE) + 2 * support
        )  # padding candidates' coordinates: out of every support
        reach = int(math.ceil(SUPPORT * h))
        buckets = TILE + 2 * reach  # floor(z) of a candidate lies in [-reach, TILE + reach)
        n_vel = 3 if velocity.shape[0] > 0 else 0
        n_val = n_vel + attrs.shape[1]
        uniform = volume.shape[0] == 1
        # scratch reused by the chunk's tiles (grown when a tile needs more)
        cap_total = 0
        cap_n = -1
        slab = np.empty(0, np.int64)
        which = np.empty(0, np.int64)
        sx = np.empty(0, np.float32)
        sy = np.empty(0, np.float32)
        sz = np.empty(0, np.float32)
        ss = np.empty(0, np.float32)
        sv = np.empty((n_val, 0), np.float32)
        gx = np.empty(0, np.float32)
        gy = np.empty(0, np.float32)
        gz = np.empty(0, np.float32)
        keep = np.empty(0, np.uint8)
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
        for t in range(t0, t1):
            ox = np.float32(tile_coords[t, 0] * TILE)
            oy = np.float32(tile_coords[t, 1] * TILE)
            oz = np.float32(tile_coords[t, 2] * TILE)
            # 1. the tile's candidates, counting-sorted by z slab
            total = candidates_of(t, table, ranges, ring, first, last)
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
                    if not sub_in_reach(slot, sub, ring, first, last):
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
                ss = np.empty(n, np.float32)
                sv = np.empty((n_val, n), np.float32)  # the tile's copy, read by every group
                # a column group's scratch: one spare slot for the branch-free compaction and
                # _LANES - 1 more so that every window can be rounded up to whole vectors
                room = n + _LANES
                gx = np.empty(room, np.float32)
                gy = np.empty(room, np.float32)
                gz = np.empty(room, np.float32)
                keep = np.empty(room, np.uint8)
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
                    # which are within reach, in a loop that vectorises; then a branch-free
                    # compaction of their indices, and the values follow in one pass
                    for q in range(n):
                        dx = max(fi0 - sx[q], _F0, sx[q] - fi1)
                        dy = max(fj0 - sy[q], _F0, sy[q] - fj1)
                        keep[q] = dx * dx + dy * dy < support2
                    for q in range(n):
                        gq[g] = q
                        g += keep[q]
                    for r in range(g):
                        q = gq[r]
                        gx[r] = sx[q]
                        gy[r] = sy[q]
                        gz[r] = sz[q]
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
                        # the slabs k - reach to k + reach - 1 (floor(z) < m is z < m for a
                        # whole m): the rest lie at least a support away in z
                        while lo < g and gz[lo] < np.float32(k - reach):
                            lo += 1
                        while hi < g and gz[hi] < np.float32(k + reach):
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
                        # KIND and METHOD are constants: only one branch is compiled
                        if METHOD == ZHU_BRIDSON and KIND == CUBIC_SPLINE:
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
                        elif METHOD == ZHU_BRIDSON:
                            s00, s01, s10, s11 = _weights4_offsets(
                                WENDLAND, fi, fj, fk, x, y, z, m, inv_h, w00, w01, w10, w11, mean
                            )
                        elif KIND == CUBIC_SPLINE:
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
                            if not COARSE:
                                _dot4x3(w00, w01, w10, w11, vx, vy, vz, sums, 0)
                            else:  # only (gi, gj, k) can be on it: stride is even
                                on_lattice = (gi % stride == 0) and (gj % stride == 0)
                                on_lattice = on_lattice and k % stride == 0
                                if on_lattice:
                                    _dot1x3(w00, vx, vy, vz, sums)
                            start = 3
                        for a in range(start, n_val if ATTRS else 0):
                            sums[0, a], sums[1, a], sums[2, a], sums[3, a] = _dot4(
                                w00, w01, w10, w11, gv[a, lo:end]
                            )
                        if METHOD == SPHERES:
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
                        METHOD,
                        surface,
                        radius,
                        slope,
                        cap,
                        density,
                        phi,
                        vel_out,
                        attr_out,
                    )

    return gather_tiles


class Lookup(NamedTuple):
    """Where each tile finds its particles (see :func:`layout` and :func:`sub_in_reach`)."""

    tile_coords: np.ndarray
    table: np.ndarray
    ranges: np.ndarray
    ring: np.ndarray
    first: np.ndarray
    last: np.ndarray


class Particles(NamedTuple):
    """The particles in sorted order: positions in voxels, volumes, velocities, attributes."""

    u: np.ndarray
    volume: np.ndarray
    velocity: np.ndarray
    attrs: np.ndarray


class Splatting(NamedTuple):
    """How to splat: kernel normalisation, velocity stride, h, kernel, level-set method."""

    norm: float
    stride: int
    h: float
    kind: int
    method: int
    radius: float
    slope: float
    cap: float


class Outputs(NamedTuple):
    """The arrays the gather fills."""

    density: np.ndarray
    phi: np.ndarray
    vel_out: np.ndarray
    attr_out: np.ndarray


#: What :func:`gather` waits for first (the warm-up's helper compiling the gather).
before_gather = Waits()


def gather(lookup: Lookup, particles: Particles, splatting: Splatting, outputs: Outputs) -> None:
    """Splat sorted particles into the given tiles (all lengths in voxel units).

    ``lookup`` locates the particles that may reach each tile (see :func:`layout`
    and :func:`sub_in_reach`).  ``particles.u`` (N, 3) holds the sorted positions
    and ``volume`` (N,) or (1,) for all, ``velocity`` (N, 3) or (0, 3) and
    ``attrs`` (N, m) the particles' values in the same order.  ``splatting.norm``
    is the kernel's ``W(0, h)`` over the voxel volume.  Writes ``density``
    (T, 8, 8, 8), ``phi`` (raw level set, or empty when ``method`` < 0), ``vel_out``
    (T, 8 / stride, 8 / stride, 8 / stride, 3) or empty, and ``attr_out``
    (m, T, 8, 8, 8).  The velocity is the Shepard average at the voxels whose
    indices are multiples of ``stride`` (1, 2, 4 or 8): the points of the coarser
    lattice of voxel ``stride`` voxels, from the weights computed anyway.

    Each tile gathers the particles within the support of its voxels, bucketed
    by voxel slab along z; each 2 x 2 group of voxel columns keeps those within
    reach of it, and each voxel then sums over the buckets its support spans.
    Every tile is written by one thread in a fixed order: runs are
    reproducible for any number of threads.  Tiles run in up to 512 chunks
    that reuse their scratch arrays (allocating them per tile cost 5 %).
    """
    before_gather()
    tile_coords, table, ranges, ring, first, last = lookup
    u, volume, velocity, attrs = particles
    norm, stride, h, kind, method, radius, slope, cap = splatting
    density, phi, vel_out, attr_out = outputs
    n_tiles = tile_coords.shape[0]
    surface = method != NO_SURFACE
    with_attrs = attrs.shape[1] > 0
    if surface:
        kernel = tiles_kernel(kind, method, stride > 1, with_attrs)
    else:
        # a fog alone (the foam's grids) runs the default conversion's variant without its
        # level set: its centre sums are wasted work, but a first foam step compiles no gather
        coarse = velocity.shape[0] == 0 or stride > 1  # without velocity either will do
        kernel = tiles_kernel(kind, ZHU_BRIDSON, coarse, with_attrs)
    args = (tile_coords, table, ranges, ring, first, last, u, volume, float(norm), velocity)
    args += (int(stride), attrs, float(h), surface, float(radius), float(slope), float(cap))
    args += (density, phi, vel_out, attr_out)
    in_parts(kernel, n_tiles, 512, *args)


def placeholder_call(
    kind: int, method: int, stride: int, n_attrs: int
) -> tuple[Lookup, Particles, Splatting, Outputs]:
    """Arguments of a :func:`gather` of one tile that no particle reaches.

    They have the types of the splatter's own call with these settings, so that a
    process that runs it compiles (and caches) the very kernel the splatter will load,
    without binning any particles first.
    """
    slots = 27  # a tile and its neighbours; every slot empty
    side = TILE // stride
    lookup = Lookup(np.zeros((1, 3), np.int64), np.full((1, slots), -1, np.int64),
                    np.zeros((0, 8, 2), np.int64), 1, -1, 2)  # fmt: skip
    particles = Particles(
        np.zeros((0, 3), np.float32),
        np.ones(1, np.float32),
        np.zeros((0, 3), np.float32),
        np.zeros((0, n_attrs), np.float32),
    )
    splatting = Splatting(1.0, stride, 2.0, kind, method, 1.0, 1.0, 3.0)
    outputs = Outputs(
        np.zeros((1, TILE, TILE, TILE), np.float32),
        np.zeros((1 if method >= 0 else 0, TILE, TILE, TILE), np.float32),
        np.zeros((1, side, side, side, 3), np.float32),
        np.zeros((n_attrs, 1, TILE, TILE, TILE), np.float32),
    )
    return lookup, particles, splatting, outputs
