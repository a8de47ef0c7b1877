"""Hostile settings and unlucky runs (issue 11): one line naming the option or file, exit != 0,
nothing half-written and nothing outside the output folder."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

import sph2vdb
from sph2vdb.cli import main
from sph2vdb.errors import Sph2VdbError

DP = 0.02


def block(n=(6, 5, 4), origin=(0.1, 0.2, 0.3)):
    axes = [origin[a] + DP * np.arange(n[a]) for a in range(3)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3).astype(np.float32)


@pytest.fixture()
def sequence(tmp_path):
    folder = tmp_path / "in"
    folder.mkdir()
    for number in (1, 2):
        pos = block(origin=(0.1 + 0.01 * number, 0.2, 0.3))
        np.savez(folder / f"frame_{number:04d}.npz", positions=pos, velocity=np.ones_like(pos))
    return folder


def usage_error(capsys, *argv):
    """Run the command line expecting argparse's usage error; return its error line."""
    with pytest.raises(SystemExit) as exit_:
        main(list(argv))
    assert exit_.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert lines[-1].startswith("sph2vdb") and "error:" in lines[-1]
    return lines[-1]


@pytest.mark.parametrize("name", ["../escaped", "ABS/path", "a/b", "..", ".", ""])
def test_a_name_that_is_not_a_file_prefix_is_a_usage_error(sequence, tmp_path, capsys, name):
    out = tmp_path / "deep" / "out"
    name = name.replace("ABS", str(tmp_path / "abs"))  # absolute, but inside the test's folder
    line = usage_error(
        capsys, "convert", str(sequence), "-o", str(out), "--dp", "0.02", "--name", name
    )
    assert "--name" in line
    assert not (tmp_path / "deep").exists()
    with pytest.raises(Sph2VdbError, match="name"):
        sph2vdb.convert(sequence, out, dp=DP, name=name)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in"]


@pytest.mark.parametrize("jobs", ["0", "-1", "two"])
def test_jobs_below_one_is_a_usage_error(sequence, tmp_path, capsys, jobs):
    out = tmp_path / "out"
    line = usage_error(
        capsys, "convert", str(sequence), "-o", str(out), "--dp", "0.02", "--jobs", jobs
    )
    assert "--jobs" in line and not out.exists()
    if jobs != "two":
        with pytest.raises(Sph2VdbError, match="jobs"):
            sph2vdb.convert(sequence, out, dp=DP, jobs=int(jobs))
        assert not out.exists()


def test_info_into_a_closed_pipe_ends_quietly(sequence):
    paths = [str(sequence / "frame_0001.npz")] * 50
    child = subprocess.Popen(
        [sys.executable, "-m", "sph2vdb", "info", *paths],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    child.stdout.close()  # as `| head` does once it has its lines
    _, err = child.communicate(timeout=300)
    assert child.returncode != 0
    assert b"Traceback" not in err and b"BrokenPipe" not in err, err.decode()


def dead_pid():
    """The PID of a process that has ended (a killed run's)."""
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()
    return child.pid


def test_a_rerun_redoes_frames_that_are_not_whole_and_removes_stale_temporaries(sequence, tmp_path):
    out = tmp_path / "out"
    sph2vdb.convert(sequence, out, dp=DP)
    whole = (out / "fluid_0002.vdb").read_bytes()
    (out / "fluid_0001.vdb").write_bytes(b"")  # a zero-byte frame
    broken = bytearray(whole)
    broken[:8] = b"NOTAVDB!"  # a header that does not read
    (out / "fluid_0002.vdb").write_bytes(bytes(broken))
    stale = out / f".fluid_0001.vdb.{dead_pid()}.0a1b2c3d.tmp"
    stale_manifest = out / f".manifest.json.{dead_pid()}.0a1b2c3d.tmp"
    live = out / f".fluid_0002.vdb.{os.getpid()}.0a1b2c3d.tmp"  # a writer still at work
    foreign = out / ".notes.txt.1.0a1b2c3d.tmp"  # not a file of ours
    for path in (stale, stale_manifest, live, foreign):
        path.write_bytes(b"")
    again = sph2vdb.convert(sequence, out, dp=DP)
    assert sorted(f.number for f in again.written) == [1, 2] and not again.skipped
    assert (out / "fluid_0002.vdb").read_bytes()[64:] == whole[64:]  # past the header's UUID
    assert (out / "fluid_0001.vdb").stat().st_size > 0
    assert not stale.exists() and not stale_manifest.exists()
    assert live.exists() and foreign.exists()
    third = sph2vdb.convert(sequence, out, dp=DP)
    assert len(third.skipped) == 2 and not third.written
    sph2vdb.convert(sequence, out, dp=DP, compress=True, overwrite=True)  # OpenVDB's own files
    assert len(sph2vdb.convert(sequence, out, dp=DP).skipped) == 2


def test_two_identical_runs_give_byte_identical_files(sequence, tmp_path):
    for out in ("a", "b"):
        sph2vdb.convert(sequence, tmp_path / out, dp=DP)
    for number in (1, 2):
        first = (tmp_path / "a" / f"fluid_{number:04d}.vdb").read_bytes()
        assert first == (tmp_path / "b" / f"fluid_{number:04d}.vdb").read_bytes()
    one, two = ((tmp_path / "a" / f"fluid_{n:04d}.vdb").read_bytes()[21:57] for n in (1, 2))
    assert one != two  # the UUID follows the content: other grids, another UUID


@pytest.mark.parametrize("option", ["--voxel-size", "--dp", "--smoothing-length"])
@pytest.mark.parametrize("value", ["inf", "-inf", "nan"])
def test_an_infinite_length_is_a_usage_error(sequence, tmp_path, capsys, option, value):
    out = tmp_path / "out"
    line = usage_error(capsys, "convert", str(sequence), "-o", str(out), option, value)
    assert option in line and not out.exists()
    with pytest.raises(Sph2VdbError, match="finite"):
        sph2vdb.convert(sequence, out, **{option[2:].replace("-", "_"): float(value)})
    assert not out.exists()


def run_cli(*argv):
    return subprocess.run(
        [sys.executable, "-m", "sph2vdb", *argv], capture_output=True, text=True, timeout=300
    )


@pytest.mark.parametrize("case", ["one point", "scattered"])
def test_degenerate_particles_are_one_line_naming_the_file(tmp_path, case):
    folder = tmp_path / "in"
    folder.mkdir()
    positions = block()
    if case == "one point":
        positions[:] = 0.5  # spacing 0
    else:
        positions[::10] = 1e30  # a tenth of the particles 1e30 m away: no bulk, no strays
    np.savez(folder / "f_0001.npz", positions=positions, velocity=np.zeros_like(positions))
    out = tmp_path / "out"
    done = run_cli("convert", str(folder), "-o", str(out))
    assert done.returncode == 1
    progress = ("[", "compiling kernels")
    lines = [line for line in done.stderr.splitlines() if not line.startswith(progress)]
    assert len(lines) == 1 and lines[0].startswith("sph2vdb: "), done.stderr
    assert "f_0001.npz" in done.stderr and "Traceback" not in done.stderr
    assert not list(out.glob("*.vdb")) if out.exists() else True


@pytest.fixture()
def no_bpy(monkeypatch):
    """As if Blender's bpy were not installed (sph2vdb without its [blender] extra)."""
    import importlib.util

    find_spec = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util,
        "find_spec",
        lambda name, *rest: None if name == "bpy" else find_spec(name, *rest),
    )


@pytest.mark.parametrize("command", ["render", "export-usd", "demo"])
def test_blender_commands_without_bpy_say_so_in_one_line(
    no_bpy, sequence, tmp_path, capsys, command
):
    source = sequence if command == "demo" else tmp_path / "converted"
    target = tmp_path / ("scene.usd" if command == "export-usd" else "frames")
    assert main([command, str(source), "-o", str(target)]) == 1
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "sph2vdb[blender]" in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in"]


def test_compress_without_openvdb_is_one_line_naming_the_option(
    monkeypatch, sequence, tmp_path, capsys
):
    import sph2vdb.vdb as vdb

    def missing():
        raise Sph2VdbError(vdb.INSTALL_HINT)

    monkeypatch.setattr(vdb, "load_openvdb", missing)
    out = tmp_path / "out"
    assert main(["convert", str(sequence), "-o", str(out), "--dp", "0.02", "--compress"]) == 1
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith("sph2vdb: --compress: "), err
    assert "frame_0001" not in err and not out.exists()


def test_an_unreachable_scheduler_is_one_line_soon_and_writes_nothing(sequence, tmp_path, capsys):
    import time

    out = tmp_path / "out"
    started = time.monotonic()
    status = main(
        [
            "convert",
            str(sequence),
            "-o",
            str(out),
            "--dp",
            "0.02",
            "--scheduler",
            "tcp://127.0.0.1:1",
        ]
    )
    assert status == 1 and time.monotonic() - started < 25
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith("sph2vdb: --scheduler tcp://127.0.0.1:1"), err
    assert not out.exists()


def test_foam_without_an_output_interval_fails_before_its_first_pass(sequence, tmp_path):
    out = tmp_path / "out"  # the frames have no time, no case gives TimeOut, no --dt
    done = run_cli("foam", str(sequence), "-o", str(out))
    assert done.returncode == 1
    lines = (done.stdout + done.stderr).strip().splitlines()
    assert lines == [
        f"sph2vdb: {sequence / 'frame_0001.npz'}: frame has no time and the case "
        "gives no output interval; pass dt (--dt SECONDS)"
    ]
    assert not list(out.rglob("*.npz")) and not list(out.rglob("*.json"))


def test_a_stray_particle_far_from_the_rest_is_dropped_and_counted(tmp_path):
    folder = tmp_path / "in"
    folder.mkdir()
    positions = block()
    for number, stray in ((1, 1e30), (2, -3e4)):
        moved = positions.copy()
        moved[7] = stray  # one particle 1e30 m (then 30 km) away
        np.savez(folder / f"f_{number:04d}.npz", positions=moved, velocity=np.zeros_like(moved))
    rest = np.delete(positions, 7, axis=0)  # the same frame without the stray
    np.savez(folder / "f_0003.npz", positions=rest, velocity=np.zeros_like(rest))
    out = tmp_path / "out"
    done = run_cli("convert", str(folder), "-o", str(out), "--dp", "0.02")
    assert done.returncode == 0, done.stderr
    assert (
        "2 stray particles dropped in 2 frames (more than 10 x the bulk's size away from it)"
        in done.stderr.splitlines()
    )
    reference = np.frombuffer((out / "fluid_0003.vdb").read_bytes(), np.uint8)
    for number in (1, 2):  # the grids of the other particles, as if the stray were not there:
        data = np.frombuffer((out / f"fluid_{number:04d}.vdb").read_bytes(), np.uint8)
        assert len(data) == len(reference)  # only the UUID and the frame's number differ
        assert np.count_nonzero(data != reference) < 40
