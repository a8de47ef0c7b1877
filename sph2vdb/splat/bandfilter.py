"""Denoising a narrow-band signed distance: a Gaussian at half resolution, held within a bound.

Particles at rest are disordered, so a level set splatted from them carries a
particle-scale ripple: a still pool's top tilts by about 5.7 degrees RMS.  A
Gaussian of width ``sigma`` applied to a signed distance leaves a plane
exactly where it was (a symmetric kernel reproduces linear functions) and damps
a ripple of wavelength ``L`` by ``exp(-2 pi^2 sigma^2 / L^2)``.  On a curved
surface it also moves the surface inwards by ``sigma^2 / 2`` times the mean
curvature sum ``kappa`` (the Laplacian of a distance at its surface), so:

1. the band's values are averaged over 2 x 2 x 2 blocks (a lattice of twice the
   voxel, 8 times fewer values: the filtered field has no detail at the voxel
   scale anyway) and filtered there by a separable Gaussian (truncated at 2.5
   sigma, at most one tile away);
2. the curvature shrinkage is put back: ``v - c sigma^2 / 2 * lap(G v)``, with
   the Laplacian taken of the field filtered once more so that the correction
   carries no ripple of its own (``c`` is the correction factor);
3. the result is interpolated back (trilinear) and held within ``bound`` voxels
   of the input, so that no part of the surface moves further than that: a
   one-particle-thick sheet, whose half thickness is about one voxel, keeps
   its two sides, and a drop shrinks by at most ``bound``.

The caller redistances the result (its zero crossing is what matters).  Values
are in voxels, negative inside, clamped to ``[-cap, cap]`` as the redistancing
leaves them; tiles are those of :func:`sph2vdb.levelset.band_domain` with their
27-neighbour table.  A voxel of a tile that is not stored reads the nearest
voxel of the tile being filtered (such tiles lie a tile beyond the surface).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .grids import TILE, in_parts

HALF = TILE // 2  # a tile's side on the half-resolution lattice
BOUND = 0.5  # voxels: the default largest change
CORRECTION = 1.5  # the default factor of the curvature correction
MAX_SIGMA = 4.0  # voxels: a truncation radius of 2.5 sigma on the coarse lattice reaches one tile


# Serial kernels free of the GIL, each over tiles t0 to t1, run in parts on threads by
# in_parts: as parallel=True (prange) kernels these four took 20 CPU s of a cold first
# frame's compile.
PARTS = 32  # parts of a pass over the tiles, handed out to the threads as they come free


@njit(cache=True, nogil=True)
def _coarsen(t0, t1, phi, out):
    """2 x 2 x 2 block means of tiles ``t0`` to ``t1``."""
    for t in range(t0, t1):
        for a in range(HALF):
            for b in range(HALF):
                for c in range(HALF):
                    s = np.float32(0.0)
                    for i in range(2):
                        for j in range(2):
                            for k in range(2):
                                s += phi[t, 2 * a + i, 2 * b + j, 2 * c + k]
                    out[t, a, b, c] = s * np.float32(0.125)


@njit(cache=True)
def _gather(c, table, t, pad):
    """Coarse tile ``t`` amid its 26 neighbours, ``pad`` (12, 12, 12).

    A neighbour that is not stored reads the nearest voxel of tile ``t``.
    """
    for di in range(3):
        for dj in range(3):
            for dk in range(3):
                other = table[t, di * 9 + dj * 3 + dk]
                for a in range(HALF):
                    x = di * HALF + a
                    for b in range(HALF):
                        y = dj * HALF + b
                        if other >= 0:
                            for d in range(HALF):
                                pad[x, y, dk * HALF + d] = c[other, a, b, d]
                        else:
                            ia = 0 if di == 0 else (HALF - 1 if di == 2 else a)
                            jb = 0 if dj == 0 else (HALF - 1 if dj == 2 else b)
                            for d in range(HALF):
                                kd = 0 if dk == 0 else (HALF - 1 if dk == 2 else d)
                                pad[x, y, dk * HALF + d] = c[t, ia, jb, kd]


@njit(cache=True, nogil=True)
def _gaussian(t0, t1, c, table, weights, out):
    """Separable filter of coarse tiles ``t0`` to ``t1`` with the symmetric ``weights``.

    ``weights`` has 2 r + 1 taps.
    """
    r = (weights.shape[0] - 1) // 2
    lo = HALF - r  # the padded block's first voxel a tap reaches
    pad = np.empty((3 * HALF, 3 * HALF, 3 * HALF), np.float32)
    xs = np.empty((HALF, 3 * HALF, 3 * HALF), np.float32)
    ys = np.empty((HALF, HALF, 3 * HALF), np.float32)
    for t in range(t0, t1):
        _gather(c, table, t, pad)
        xs[:] = 0.0
        for a in range(HALF):
            for s in range(2 * r + 1):
                w = weights[s]
                for b in range(lo, 2 * HALF + r):
                    for d in range(lo, 2 * HALF + r):
                        xs[a, b, d] += w * pad[lo + a + s, b, d]
        ys[:] = 0.0
        for a in range(HALF):
            for b in range(HALF):
                for s in range(2 * r + 1):
                    w = weights[s]
                    for d in range(lo, 2 * HALF + r):
                        ys[a, b, d] += w * xs[a, lo + b + s, d]
        for a in range(HALF):
            for b in range(HALF):
                for d in range(HALF):
                    total = np.float32(0.0)
                    for s in range(2 * r + 1):
                        total += weights[s] * ys[a, b, lo + d + s]
                    out[t, a, b, d] = total


@njit(cache=True, nogil=True)
def _corrected(t0, t1, v, w, table, scale, out):
    """``v - scale * lap(w)`` on coarse tiles ``t0`` to ``t1`` (7-point Laplacian)."""
    pad = np.empty((3 * HALF, 3 * HALF, 3 * HALF), np.float32)
    for t in range(t0, t1):
        _gather(w, table, t, pad)
        for a in range(HALF, 2 * HALF):
            for b in range(HALF, 2 * HALF):
                for d in range(HALF, 2 * HALF):
                    lap = (
                        pad[a - 1, b, d]
                        + pad[a + 1, b, d]
                        + pad[a, b - 1, d]
                        + pad[a, b + 1, d]
                        + pad[a, b, d - 1]
                        + pad[a, b, d + 1]
                        - np.float32(6.0) * pad[a, b, d]
                    )
                    out[t, a - HALF, b - HALF, d - HALF] = v[t, a - HALF, b - HALF, d - HALF] - (
                        scale * lap
                    )


@njit(cache=True)
def _lerp_index(i):
    """Padded coarse index below voxel ``i`` of a tile and the weight of the one above it.

    Coarse voxel ``a`` of a tile is the mean of voxels ``2 a`` and ``2 a + 1``, so it
    sits at voxel coordinate ``2 a + 1/2``; voxel ``i`` reads coarse ``(i - 1/2) / 2``.
    """
    return HALF - 1 + (i + 1) // 2, np.float32(0.25) if i % 2 else np.float32(0.75)


@njit(cache=True, nogil=True)
def _refine(t0, t1, c, table, phi, bound, cap, out):
    """Trilinear interpolation back to the voxels, held within ``bound`` of ``phi`` and ``cap``."""
    pad = np.empty((3 * HALF, 3 * HALF, 3 * HALF), np.float32)
    xs = np.empty((TILE, HALF + 2, HALF + 2), np.float32)
    ys = np.empty((TILE, TILE, HALF + 2), np.float32)
    for t in range(t0, t1):
        _gather(c, table, t, pad)
        for i in range(TILE):
            a, f = _lerp_index(i)
            for b in range(HALF + 2):
                for d in range(HALF + 2):
                    y = HALF - 1 + b
                    z = HALF - 1 + d
                    xs[i, b, d] = (np.float32(1.0) - f) * pad[a, y, z] + f * pad[a + 1, y, z]
        for i in range(TILE):
            for j in range(TILE):
                b, f = _lerp_index(j)
                b -= HALF - 1
                for d in range(HALF + 2):
                    ys[i, j, d] = (np.float32(1.0) - f) * xs[i, b, d] + f * xs[i, b + 1, d]
        for i in range(TILE):
            for j in range(TILE):
                for k in range(TILE):
                    d, f = _lerp_index(k)
                    d -= HALF - 1
                    v = (np.float32(1.0) - f) * ys[i, j, d] + f * ys[i, j, d + 1]
                    p = phi[t, i, j, k]
                    v = min(max(v, p - bound), p + bound)
                    out[t, i, j, k] = min(max(v, -cap), cap)


def _weights(sigma_coarse: float) -> np.ndarray:
    r = min(HALF, max(1, math.ceil(2.5 * sigma_coarse)))
    x = np.arange(-r, r + 1, dtype=np.float64)
    w = np.exp(-(x**2) / (2 * sigma_coarse**2))
    return (w / w.sum()).astype(np.float32)


def denoise(
    phi: np.ndarray,
    table: np.ndarray,
    cap: float,
    sigma: float,
    bound: float | None = None,
    correction: float | None = None,
) -> np.ndarray:
    """Filter a narrow-band signed distance (see the module docstring); not redistanced.

    Parameters
    ----------
    phi : ndarray of float32, shape (D, 8, 8, 8)
        Signed distance in voxels, within ``[-cap, cap]``.
    table : ndarray of int64, shape (D, 27)
        Neighbour table of those tiles.
    cap : float
        Band half width in voxels.
    sigma : float
        Gaussian width in voxels, at most :data:`MAX_SIGMA`; 0 returns ``phi``.
    bound : float, optional
        Largest change of any value, in voxels (default :data:`BOUND`).
    correction : float, optional
        Factor of the curvature correction (0: none; 1: the first-order
        shrinkage of an unbounded distance; more makes up for the band's
        clamp; default :data:`CORRECTION`).

    Returns
    -------
    ndarray of float32, shape (D, 8, 8, 8)
    """
    if not 0 <= sigma <= MAX_SIGMA:
        raise ValueError(f"the denoising width must be between 0 and {MAX_SIGMA} voxels")
    if sigma == 0 or len(phi) == 0:
        return phi
    bound = BOUND if bound is None else bound
    correction = CORRECTION if correction is None else correction
    sc = sigma / 2.0  # on the half-resolution lattice
    weights = _weights(sc)
    coarse = np.empty((len(phi), HALF, HALF, HALF), np.float32)
    n = len(phi)
    in_parts(_coarsen, n, PARTS, phi, coarse)
    v = np.empty_like(coarse)
    in_parts(_gaussian, n, PARTS, coarse, table, weights, v)
    if correction:
        w = np.empty_like(coarse)
        in_parts(_gaussian, n, PARTS, v, table, weights, w)
        # the block means are no longer needed: their array takes the result
        scale = np.float32(correction * sc * sc / 2.0)
        in_parts(_corrected, n, PARTS, v, w, table, scale, coarse)
        v = coarse
    out = np.empty_like(phi)
    in_parts(_refine, n, PARTS, v, table, phi, np.float32(bound), np.float32(cap), out)
    return out
