"""Shared fixtures: where the real solver data and the bundled sample are."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
SAMPLE = REPO / "samples" / "dambreak_box"


def _find_shared_data() -> Path | None:
    candidates = [
        os.environ.get("SPH2VDB_SHARED_DATA"),
        REPO.parent / "shared" / "data",
        "/work/shared/data",
    ]
    for candidate in candidates:
        if candidate and (Path(candidate) / "dualsphysics").is_dir():
            return Path(candidate)
    return None


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """The real DualSPHysics / SPlisHSPlasH output (fails, never skips, when absent)."""
    found = _find_shared_data()
    if found is None:
        pytest.fail(
            "real solver data not found: set SPH2VDB_SHARED_DATA to the shared 'data' folder",
            pytrace=False,
        )
    return found


@pytest.fixture(scope="session")
def sample_dir() -> Path:
    """The bundled sample: eight frames of the DualSPHysics dam break with a floating box."""
    return SAMPLE
