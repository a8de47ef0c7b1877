"""Generator state files ``foam_state/state_NNNN.npz``: save, load, and find where to resume."""

from __future__ import annotations

import json
import os
import re

import numpy as np

from ...errors import InputError
from ...output_layout import STATE_FOLDER, atomic_write

_NAME = re.compile(r"^state_(\d+)\.npz$")


def state_path(outdir: str | os.PathLike, number: int) -> str:
    """``OUTDIR/foam_state/state_NNNN.npz``."""
    return os.path.join(os.fspath(outdir), STATE_FOLDER, f"state_{number:04d}.npz")


def save_state(path: str | os.PathLike, state: dict) -> None:
    """Write a generator :meth:`~.FoamGenerator.state_dict` atomically.

    Raises
    ------
    OutputError
        When the file cannot be written.
    """
    meta = np.frombuffer(json.dumps(state["meta"]).encode(), np.uint8)

    def write(temp):
        with open(temp, "wb") as f:
            np.savez(f, meta_json=meta, **state["arrays"])

    atomic_write(path, write)


def load_state(path: str | os.PathLike) -> dict:
    """Read a state file back into ``{"meta": ..., "arrays": ...}``.

    Raises
    ------
    InputError
        When the file is missing or is not a foam state.
    """
    path = os.fspath(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files if k != "meta_json"}
            meta = json.loads(bytes(data["meta_json"]).decode())
    except (OSError, ValueError, KeyError) as exc:
        raise InputError(path, f"not a readable foam state ({exc})") from None
    return {"meta": meta, "arrays": arrays}


def saved_numbers(outdir: str | os.PathLike) -> list[int]:
    """Frame numbers with a state file in ``OUTDIR/foam_state``, ascending."""
    folder = os.path.join(os.fspath(outdir), STATE_FOLDER)
    if not os.path.isdir(folder):
        return []
    found = (_NAME.match(name) for name in os.listdir(folder))
    return sorted(int(m.group(1)) for m in found if m)


def resume_point(outdir, numbers: list[int], run_key: str) -> tuple[int, dict] | None:
    """The latest usable state for a run over frame ``numbers``.

    A state is usable when it was saved with the same run key (settings hash
    and calibration frames) after one of the run's frames, and every earlier
    frame of the run has a state too (so it belongs to this sequence, not to a
    run over other frames).

    Returns
    -------
    (int, dict) or None
        Index into ``numbers`` of the frame the state follows, and the state.
    """
    have = set(saved_numbers(outdir))
    best = None
    for index, number in enumerate(numbers):
        if number not in have:
            break
        best = index
    while best is not None and best >= 0:
        try:
            state = load_state(state_path(outdir, numbers[best]))
        except InputError:
            best -= 1
            continue
        meta = state["meta"]
        if meta.get("run_key") == run_key and meta.get("number") == numbers[best]:
            return best, state
        return None
    return None
