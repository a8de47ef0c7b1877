"""Hand-built particle scenes shared by the foam tests (no tests of its own).

Kept in the tests' helpers package, beside the foam tests that use it.
"""

from __future__ import annotations

import math

import numpy as np

from sph2vdb.frame import ParticleFrame

DP = 0.02
H = math.sqrt(3.0) * DP  # DualSPHysics' h with coefh = 1
G = (0.0, 0.0, -9.81)
DAMBREAK = "dualsphysics/dambreak_v54/particles/PartFluid_{:04d}.vtk"


def lattice(nx: int, ny: int, nz: int, dp: float = DP, origin=(0.0, 0.0, 0.0)) -> np.ndarray:
    """Cubic lattice of nx * ny * nz points with spacing dp (float64)."""
    i, j, k = np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij")
    return np.stack([i, j, k], axis=-1).reshape(-1, 3) * dp + np.asarray(origin, float)


def frame(positions, velocity=None, time=None, dp=DP, h=H, gravity=G, **arrays) -> ParticleFrame:
    """A ParticleFrame with the case facts the generator reads from metadata."""
    positions = np.asarray(positions, np.float64)
    if velocity is None:
        velocity = np.zeros_like(positions)
    return ParticleFrame(
        positions=positions,
        velocity=np.broadcast_to(np.asarray(velocity, np.float64), positions.shape).copy(),
        arrays=arrays,
        time=time,
        meta={"dp": dp, "h": h, "gravity": gravity},
    )


def bump(convex: bool, n: int = 21, depth: int = 6, radius: float = 6.0, dp: float = DP):
    """A block with a spherical cap on top (convex) or a spherical dent in it (concave).

    The top of the block is at z = 0; the sphere of ``radius`` dp is centred at
    z = -radius/2 dp (bump) or +radius/2 dp (dent) over the block's centre.
    Returns positions and the index of the particle at the top of the bump or
    the bottom of the dent.
    """
    pts = lattice(n, n, depth + 8, dp, origin=(0.0, 0.0, -(depth - 1) * dp))
    centre = np.array([(n - 1) / 2 * dp, (n - 1) / 2 * dp, 0.0])
    offset = pts - centre
    d = np.linalg.norm(offset - [0, 0, (-0.5 if convex else 0.5) * radius * dp], axis=1)
    inside_block = pts[:, 2] <= 1e-9
    if convex:
        keep = inside_block | (d <= radius * dp + 1e-9)
    else:
        keep = inside_block & (d > radius * dp + 1e-9)
    pts = pts[keep]
    column = np.linalg.norm(pts[:, :2] - centre[:2], axis=1) < 0.5 * dp
    index = np.flatnonzero(column)[np.argmax(pts[column, 2])]
    return pts, int(index)


def wendland(r: float, h: float) -> float:
    """Eq. (4) written out again, independently of the package."""
    q = r / h
    if q >= 2.0:
        return 0.0
    return 21.0 / (16.0 * math.pi * h**3) * (1.0 - q / 2.0) ** 4 * (2.0 * q + 1.0)


def wendland_dw(r: float, h: float) -> float:
    """dW/dr of eq. (4), by hand: 21/(16 pi h^4) * (-5 q (1 - q/2)^3)."""
    q = r / h
    if q >= 2.0:
        return 0.0
    return 21.0 / (16.0 * math.pi * h**4) * (-5.0 * q * (1.0 - q / 2.0) ** 3)
