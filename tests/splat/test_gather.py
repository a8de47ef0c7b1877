"""The gather's output bit for bit: a restructured or faster gather must give the same grids.

The digests were recorded with the gather of main at 0f0d498, before this round's
speed-ups.  They hold for the vector width this machine's Numba targets (256-bit float32
lanes): the sums' order follows the vector loops, so another instruction set may give other
low bits, never other values beyond rounding.
"""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

import sph2vdb.splat as splat
from sph2vdb.splat import splat_frame

# (kernel, surface, velocity voxel / voxel, attribute): the default, and the other branches
CASES = {
    ("wendland", "zhu-bridson", 2, False): "634b0b07c56a0836",
    ("cubic", "zhu-bridson", 1, True): "8e33af4521f28fc9",
    ("wendland", "spheres", 1, False): "638779425387df44",
    ("cubic", "colour-field", 4, True): "9bd635624b0fe57b",
}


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


def gather_digest(monkeypatch, kernel, surface, stride, attribute):
    """Digest of the arrays the gather fills for one frame (its inputs are the splatter's)."""
    seen = []
    real = splat.gather

    def recording(lookup, particles, splatting, outputs):
        real(lookup, particles, splatting, outputs)
        seen.append(outputs)

    monkeypatch.setattr(splat, "gather", recording)
    points, velocity = particles()
    splat_frame(
        points, voxel_size=0.005, h=0.01, volumes=1e-6, kernel=kernel, surface=surface,
        velocity=velocity, velocity_voxel_size=0.005 * stride,
        attributes={"x": points[:, 0]} if attribute else None,
    )  # fmt: skip
    (outputs,) = seen
    h = hashlib.sha256()
    for array in outputs:
        h.update(str(array.shape).encode())
        h.update(np.ascontiguousarray(array).tobytes())
    return h.hexdigest()[:16]


@pytest.mark.parametrize("case", list(CASES), ids=lambda c: "-".join(map(str, c)))
def test_gather_output_is_unchanged_bit_for_bit(monkeypatch, case):
    assert gather_digest(monkeypatch, *case) == CASES[case]
