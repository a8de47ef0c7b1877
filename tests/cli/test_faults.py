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
    lines = [
        line
        for line in capsys.readouterr().err.splitlines()
        if not line.startswith(("[", "compiling kernels"))
    ]
    assert len(lines) == 1, lines
    return lines[0]


def temporaries(folder):
    return sorted(p.name for p in folder.iterdir() if p.name.endswith(".tmp"))


def test_a_full_disk_names_the_frame_that_could_not_be_written(
    sequence, tmp_path, capsys, disk_full_at
):
    out = tmp_path / "out"
    disk_full_at.add("fluid_0002.vdb")
    assert main(["convert", str(sequence), "-o", str(out), "--dp", "0.02"]) == 1
    line = one_line(capsys)
    assert line == f"sph2vdb: {out / 'fluid_0002.vdb'}: cannot be written (No space left on device)"
    assert not temporaries(out)
    with pytest.raises(sph2vdb.errors.OutputError) as error:
        sph2vdb.convert(sequence, tmp_path / "api", dp=DP)
    assert error.value.path == str(tmp_path / "api" / "fluid_0002.vdb")


def test_a_full_disk_at_the_manifest_is_one_line_and_leaves_no_temporary(
    sequence, tmp_path, capsys, disk_full_at
):
    out = tmp_path / "out"
    disk_full_at.add(MANIFEST)
    assert main(["convert", str(sequence), "-o", str(out), "--dp", "0.02"]) == 1
    assert one_line(capsys) == (
        f"sph2vdb: {out / MANIFEST}: cannot be written (No space left on device)"
    )
    assert not temporaries(out) and not (out / MANIFEST).exists()


@pytest.mark.parametrize("mask", [0o022, 0o027])
def test_the_manifest_follows_the_umask_like_the_frames(sequence, tmp_path, mask):
    saved = os.umask(mask)
    try:
        sph2vdb.convert(sequence, tmp_path / "out", dp=DP)
    finally:
        os.umask(saved)
    modes = {p.name: p.stat().st_mode & 0o777 for p in (tmp_path / "out").iterdir()}
    assert modes == {
        MANIFEST: 0o666 & ~mask,
        "fluid_0001.vdb": 0o666 & ~mask,
        "fluid_0002.vdb": 0o666 & ~mask,
    }


def hold_the_lock(folder):
    """A real process holding ``folder``'s lock, as a run that is writing into it does."""
    code = (
        "import sys, time\nfrom sph2vdb.pipeline.lock import writing_into\n"
        "with writing_into(sys.argv[1]):\n    print('holding', flush=True)\n"
        "    time.sleep(600)\n"
    )
    holder = subprocess.Popen(
        [sys.executable, "-c", code, str(folder)], stdout=subprocess.PIPE, text=True
    )
    assert holder.stdout.readline() == "holding\n"
    return holder


def test_a_second_writer_into_a_folder_is_refused_naming_the_first_and_takes_over_its_lock(
    sequence, tmp_path, capsys
):
    out = tmp_path / "out"
    out.mkdir()
    holder = hold_the_lock(out)
    try:
        assert main(["convert", str(sequence), "-o", str(out), "--dp", "0.02"]) == 1
        assert one_line(capsys) == (
            f"sph2vdb: {out}: another sph2vdb run is writing into it (pid {holder.pid}); wait "
            "for it to end or choose another folder"
        )
        assert main(["foam", str(sequence), "-o", str(out), "--dt", "0.1"]) == 1
        assert f"(pid {holder.pid})" in one_line(capsys)
        assert sorted(p.name for p in out.iterdir()) == [".sph2vdb.lock"]  # nothing written
    finally:
        holder.kill()  # as kill -9: its lock file stays behind, holding a dead PID
        holder.wait()
    assert (out / ".sph2vdb.lock").read_text().split()[0] == str(holder.pid)
    summary = sph2vdb.convert(sequence, out, dp=DP)
    assert len(summary.written) == 2
    assert not (out / ".sph2vdb.lock").exists()  # the run took the stale lock over, then let go


def children_of(pid: int) -> set[int]:
    """The live (not zombie) processes whose parent is ``pid``, from /proc."""
    found = set()
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as handle:
                fields = handle.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if fields[0] != "Z" and int(fields[1]) == pid:
            found.add(int(entry))
    return found


def alive(pids) -> set[int]:
    living = set()
    for pid in pids:
        try:
            with open(f"/proc/{pid}/stat") as handle:
                if handle.read().rsplit(")", 1)[1].split()[0] != "Z":
                    living.add(pid)
        except OSError:
            pass
    return living


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_the_workers_of_convert_jobs_die_with_it_on_kill_9(tmp_path):
    import time

    source = write_sequence(tmp_path / "in", numbers=range(1, 13), n=(20, 20, 20))
    out = tmp_path / "out"
    command = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "sph2vdb",
            "convert",
            str(source),
            "-o",
            str(out),
            "--dp",
            "0.02",
            "--jobs",
            "2",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    workers: set[int] = set()
    try:
        deadline = time.monotonic() + 300
        while not list(out.glob("fluid_*.vdb")):  # the workers are at work on the next frames
            assert command.poll() is None and time.monotonic() < deadline
            workers |= children_of(command.pid)
            time.sleep(0.05)
        workers |= children_of(command.pid)
    finally:
        command.kill()
        command.wait()
    written = sorted(p.name for p in out.glob("fluid_*.vdb"))
    assert len(workers) >= 2 and len(written) < 12
    deadline = time.monotonic() + 5
    while alive(workers) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not alive(workers)
    time.sleep(1.0)
    assert sorted(p.name for p in out.glob("fluid_*.vdb")) == written  # nothing after the kill
