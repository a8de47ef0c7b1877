"""ParticleFrame.select: every kind of selection gives the same particles as numpy indexing."""

from __future__ import annotations

import numpy as np
import pytest

from sph2vdb.frame import ParticleFrame


def _frame(n=1000, velocity=True):
    rng = np.random.default_rng(3)
    return ParticleFrame(
        positions=rng.normal(size=(n, 3)),
        velocity=rng.normal(size=(n, 3)) if velocity else None,
        arrays={
            "Idp": np.arange(n, dtype=np.uint32)[::-1].copy(),
            "Type": rng.integers(0, 4, n).astype(np.uint8),
            "Ace": rng.normal(size=(n, 3)).astype(np.float32),
        },
        time=0.25,
        source="mem.vtk",
        meta={"dp": 0.01},
    )


def _selections(n):
    rng = np.random.default_rng(4)
    block = np.zeros(n, bool)
    block[200:700] = True
    return {
        "scattered mask": rng.random(n) < 0.6,
        "one block": block,
        "all": np.ones(n, bool),
        "none": np.zeros(n, bool),
        "first only": np.arange(n) == 0,
        "argsort": np.argsort(rng.random(n)),
        "list of indices": [5, 3, 3, -1],
        "empty list": [],
    }


@pytest.mark.parametrize("velocity", [True, False])
@pytest.mark.parametrize("name", list(_selections(1000)))
def test_select_matches_numpy_indexing(name, velocity):
    frame = _frame(velocity=velocity)
    chosen = _selections(len(frame))[name]
    index = np.asarray(chosen, dtype=None if len(chosen) else np.intp)
    out = frame.select(chosen)
    np.testing.assert_array_equal(out.positions, frame.positions[index])
    if velocity:
        np.testing.assert_array_equal(out.velocity, frame.velocity[index])
    else:
        assert out.velocity is None
    assert list(out.arrays) == list(frame.arrays)
    for key, values in frame.arrays.items():
        assert out.arrays[key].dtype == values.dtype
        np.testing.assert_array_equal(out.arrays[key], values[index])
    assert (out.time, out.source, out.meta) == (frame.time, frame.source, frame.meta)
    assert out.meta is not frame.meta


def test_select_returns_copies():
    """Even a single block (sliced, not gathered) must not share memory with the original."""
    frame = _frame()
    for chosen in _selections(len(frame)).values():
        out = frame.select(chosen)
        assert not np.shares_memory(out.positions, frame.positions)
        assert not np.shares_memory(out.arrays["Ace"], frame.arrays["Ace"])
        if out.velocity is not None:
            assert not np.shares_memory(out.velocity, frame.velocity)


def test_select_refuses_a_mask_of_the_wrong_length():
    frame = _frame()
    with pytest.raises(IndexError):
        frame.select(np.ones(len(frame) - 1, bool))


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("where", [(0, 0), (517, 1), (-1, 2)])
def test_check_finite_finds_one_bad_value_anywhere(bad, where):
    from sph2vdb.errors import InputError

    positions = np.random.default_rng(4).uniform(-1, 1, (1000, 3)).astype(np.float32)
    frame = ParticleFrame(positions.copy(), velocity=positions.copy(), source="f.vtk")
    frame.check_finite()  # all finite: no error
    frame.positions[where] = bad
    row = where[0] % 1000
    with pytest.raises(InputError, match=rf"1 particle positions .* \(first at index {row}\)"):
        frame.check_finite()
    frame.positions[where] = 0.0
    frame.velocity[where] = bad
    with pytest.raises(InputError, match="velocity holds NaN or infinite values"):
        frame.check_finite()
