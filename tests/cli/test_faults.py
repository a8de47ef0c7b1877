"""Faults of the machine and of other processes (issue 11): a full disk, a umask, a second
writer into the same folder, a killed parent.  One line naming the file at fault, nothing left
behind, and no process that outlives its command."""

from __future__ import annotations

import errno
import os
import subprocess
import sys

import numpy as np
import pytest

import sph2vdb
from sph2vdb.cli import main
from sph2vdb.output_layout import MANIFEST

DP = 0.02


def block(n=(6, 5, 4), origin=(0.1, 0.2, 0.3)):
    axes = [origin[a] + DP * np.arange(n[a]) for a in range(3)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3).astype(np.float32)


def write_sequence(folder, numbers=(1, 2), n=(6, 5, 4)):
    folder.mkdir(parents=True, exist_ok=True)
    for number in numbers:
        pos = block(n, origin=(0.1 + 0.01 * number, 0.2, 0.3))
        np.savez(folder / f"frame_{number:04d}.npz", positions=pos, velocity=np.ones_like(pos))
    return folder


@pytest.fixture()
def sequence(tmp_path):
    return write_sequence(tmp_path / "in")


@pytest.fixture()
def disk_full_at(monkeypatch):
    """Make the rename onto one output file fail as a full disk does (ENOSPC)."""
    real = os.replace
    full = set()

    def replace(source, target, **kwargs):
        if os.path.basename(os.fspath(target)) in full:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(source, target, **kwargs)

    monkeypatch.setattr(os, "replace", replace)
    return full


def one_line(capsys) -> str:
    lines = [line for line in capsys.readouterr().err.splitlines()
             if not line.startswith(("[", "compiling kernels"))]
    assert len(lines) == 1, lines
    return lines[0]


def temporaries(folder):
    return sorted(p.name for p in folder.iterdir() if p.name.endswith(".tmp"))


def test_a_full_disk_names_the_frame_that_could_not_be_written(sequence, tmp_path, capsys,
                                                               disk_full_at):
    out = tmp_path / "out"
    disk_full_at.add("fluid_0002.vdb")
    assert main(["convert", str(sequence), "-o", str(out), "--dp", "0.02"]) == 1
    line = one_line(capsys)
    assert line == f"sph2vdb: {out / 'fluid_0002.vdb'}: cannot be written (No space left on device)"
    assert not temporaries(out)
    with pytest.raises(sph2vdb.errors.OutputError) as error:
        sph2vdb.convert(sequence, tmp_path / "api", dp=DP)
    assert error.value.path == str(tmp_path / "api" / "fluid_0002.vdb")


def test_a_full_disk_at_the_manifest_is_one_line_and_leaves_no_temporary(sequence, tmp_path,
                                                                         capsys, disk_full_at):
    out = tmp_path / "out"
    disk_full_at.add(MANIFEST)
    assert main(["convert", str(sequence), "-o", str(out), "--dp", "0.02"]) == 1
    assert one_line(capsys) == (f"sph2vdb: {out / MANIFEST}: cannot be written "
                                "(No space left on device)")
    assert not temporaries(out) and not (out / MANIFEST).exists()


@pytest.mark.parametrize("mask", [0o022, 0o027])
def test_the_manifest_follows_the_umask_like_the_frames(sequence, tmp_path, mask):
    saved = os.umask(mask)
    try:
        sph2vdb.convert(sequence, tmp_path / "out", dp=DP)
    finally:
        os.umask(saved)
    modes = {p.name: p.stat().st_mode & 0o777 for p in (tmp_path / "out").iterdir()}
    assert modes == {MANIFEST: 0o666 & ~mask, "fluid_0001.vdb": 0o666 & ~mask,
                     "fluid_0002.vdb": 0o666 & ~mask}
