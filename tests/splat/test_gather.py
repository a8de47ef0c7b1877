"""The gather's output bit for bit: a restructured or faster gather must give the same grids.

The digests were recorded with the gather of main at 0f0d498, before this round's
speed-ups.  They hold for the vector width this machine's Numba targets (256-bit float32
lanes): the sums' order follows the vector loops, so another instruction set may give other
low bits, never other values beyond rounding.
"""

from __future__ import annotations

import hashlib
import importlib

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


# Fog without a level set (the foam's grids; ``surface=None``), recorded when it began to run
# the default surface's compiled variant: equal to the grids before within one float32 ulp
# (the sums are ordered by that variant's vector loops).
FOG_CASES = {"splat_fog": "a50bca97cdc29b4c", "frame_without_surface": "40a4d25317fa40ed"}


def _fog_outputs(monkeypatch, which):
    seen = []
    real = splat.gather
    monkeypatch.setattr(splat, "gather", lambda *a: (real(*a), seen.append(a[3])))
    points, velocity = particles()
    if which == "splat_fog":
        splat.splat_fog(points, 1e-6, voxel_size=0.005, h=0.01, kernel="cubic")
    else:
        splat_frame(
            points, voxel_size=0.005, h=0.01, volumes=1e-6, surface=None, velocity=velocity,
            velocity_voxel_size=0.01, attributes={"x": points[:, 0]},
        )  # fmt: skip
    (outputs,) = seen
    return outputs


@pytest.mark.parametrize("which", list(FOG_CASES))
def test_fog_alone_is_unchanged_bit_for_bit(monkeypatch, which):
    h = hashlib.sha256()
    for array in _fog_outputs(monkeypatch, which):
        h.update(str(array.shape).encode())
        h.update(np.ascontiguousarray(array).tobytes())
    assert h.hexdigest()[:16] == FOG_CASES[which]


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
