"""Finding sequence files by glob, pattern and folder; frame ranges; output names."""

from __future__ import annotations

import os

import pytest

from sph2vdb.errors import InputError
from sph2vdb.io.sequence import (
    FrameFile,
    FrameRange,
    find_frames,
    parse_frame_range,
)
from sph2vdb.output_layout import frame_file


def _touch(folder, *names):
    for name in names:
        (folder / name).write_bytes(b"")
    return folder


def _numbers(frames):
    return [f.number for f in frames]


def _names(frames):
    return [os.path.basename(f.path) for f in frames]


@pytest.fixture
def unpadded(tmp_path):
    """frame_1 ... frame_100 without zero padding, where lexical order is wrong."""
    return _touch(tmp_path, *(f"frame_{n}.vtk" for n in (1, 2, 9, 10, 11, 100)))


@pytest.fixture
def padded(tmp_path):
    return _touch(
        tmp_path,
        *(f"PartFluid_{n:04d}.vtk" for n in range(0, 21, 2)),
        "PartFluid_12345.vtk",
        "PartFluid_0004_old.vtk",
        "PartFluid_13.vtk",
        "notes.txt",
    )


def test_glob_sorts_numerically(unpadded):
    frames = find_frames(str(unpadded / "frame_*.vtk"))
    assert _numbers(frames) == [1, 2, 9, 10, 11, 100]
    assert all(isinstance(f, FrameFile) and os.path.isfile(f.path) for f in frames)


def test_glob_skips_unnumbered_matches(tmp_path):
    _touch(tmp_path, "Part_0000.bi4", "Part_0001.bi4", "Part_Head.ibi4")
    assert _names(find_frames(str(tmp_path / "Part_*"))) == ["Part_0000.bi4", "Part_0001.bi4"]


@pytest.mark.parametrize("pattern", ["PartFluid_%04d.vtk", "PartFluid_{:04d}.vtk"])
def test_zero_padded_patterns(padded, pattern):
    frames = find_frames(str(padded / pattern))
    # Width 4 at least: 12345 has more digits and is kept; "13" (too short) and "_old" are not.
    assert _numbers(frames) == [*range(0, 21, 2), 12345]


@pytest.mark.parametrize(
    "pattern", ["PartFluid_%d.vtk", "PartFluid_{}.vtk", "PartFluid_{0}.vtk", "PartFluid_{:d}.vtk"]
)
def test_unpadded_patterns(padded, pattern):
    frames = find_frames(str(padded / pattern))
    assert 13 in _numbers(frames) and 12345 in _numbers(frames)
    assert "PartFluid_0004_old.vtk" not in _names(frames)


def test_pattern_number_is_the_placeholder(tmp_path):
    _touch(tmp_path, "run2_step_0007_v3.vtk", "run2_step_0008_v3.vtk")
    frames = find_frames(str(tmp_path / "run2_step_%04d_v3.vtk"))
    assert _numbers(frames) == [7, 8]


def test_number_is_last_digit_run_before_suffix(tmp_path):
    _touch(tmp_path, "case2_frame_9.bi4", "case2_frame_10.bi4", "x_12.bgeo.gz")
    assert _numbers(find_frames(str(tmp_path / "case2_frame_*.bi4"))) == [9, 10]
    assert _numbers(find_frames(str(tmp_path / "x_12.bgeo.gz"))) == [12]


def test_single_file(tmp_path):
    _touch(tmp_path, "PartFluid_0042.vtk", "particles.npz")
    assert find_frames(str(tmp_path / "PartFluid_0042.vtk")) == [
        FrameFile(42, str(tmp_path / "PartFluid_0042.vtk"))
    ]
    assert _numbers(find_frames(tmp_path / "particles.npz")) == [0]


def test_folder_prefers_the_largest_family(tmp_path):
    _touch(
        tmp_path,
        *(f"PartFluid_{n:04d}.vtk" for n in range(5)),
        "PartBound_0000.vtk",
        "PartInfo.ibi4",
        "Run.out",
    )
    assert _names(find_frames(tmp_path)) == [f"PartFluid_{n:04d}.vtk" for n in range(5)]


def test_folder_tie_prefers_bi4_then_fluid(tmp_path):
    _touch(
        tmp_path,
        *(f"Part_{n:04d}.bi4" for n in range(3)),
        *(f"PartFluid_{n:04d}.vtk" for n in range(3)),
        *(f"PartFloating_{n:04d}.vtk" for n in range(3)),
        "Part_Head.ibi4",
    )
    assert _names(find_frames(tmp_path)) == [f"Part_{n:04d}.bi4" for n in range(3)]
    for n in range(3):
        os.remove(tmp_path / f"Part_{n:04d}.bi4")
    assert _names(find_frames(tmp_path)) == [f"PartFluid_{n:04d}.vtk" for n in range(3)]


def test_folder_with_one_unnumbered_file(tmp_path):
    _touch(tmp_path, "particles.ply", "readme.md")
    assert _names(find_frames(tmp_path)) == ["particles.ply"]


def test_real_dualsphysics_folders(shared_data):
    root = shared_data / "dualsphysics"
    data = find_frames(root / "dambreak_v54" / "data")
    assert _names(data) == [f"Part_{n:04d}.bi4" for n in range(21)]
    fluid = find_frames(root / "dambreak_v54" / "particles")
    assert _names(fluid) == [f"PartFluid_{n:04d}.vtk" for n in range(21)]
    # 31 PartFluid and 31 PartFloating files: the fluid wins the tie.
    box = find_frames(root / "dambreak_box_v54" / "particles")
    assert _names(box) == [f"PartFluid_{n:04d}.vtk" for n in range(31)]
    selected = find_frames(str(root / "dambreak_v54" / "data" / "Part_%04d.bi4"), frames="5:15:4")
    assert _numbers(selected) == [5, 9, 13]


def test_duplicate_numbers_raise(tmp_path):
    _touch(tmp_path, "frame_1.vtk", "frame_01.vtk", "frame_2.vtk")
    for pattern in ("frame_*.vtk", "frame_%d.vtk", "frame_{}.vtk"):
        with pytest.raises(InputError, match="frame number 1 appears twice"):
            find_frames(str(tmp_path / pattern))
    with pytest.raises(InputError, match="frame_01.vtk and frame_1.vtk"):
        find_frames(tmp_path)


@pytest.mark.parametrize(
    "pattern", ["nothing_*.vtk", "nothing_%04d.vtk", "nothing_{:04d}.vtk", "nothing_{}.vtk"]
)
def test_empty_match_names_the_pattern(tmp_path, pattern):
    _touch(tmp_path, "frame_0001.vtk")
    full = str(tmp_path / pattern)
    with pytest.raises(InputError) as info:
        find_frames(full)
    assert str(info.value).startswith(full + ":")
    assert "matches no files" in str(info.value)


def test_missing_input_and_empty_folder(tmp_path):
    with pytest.raises(InputError, match="no such file or folder"):
        find_frames(tmp_path / "absent.vtk")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="no numbered particle files"):
        find_frames(tmp_path / "empty")
    with pytest.raises(InputError, match="exactly one"):
        find_frames(str(tmp_path / "a_%d_%d.vtk"))


@pytest.mark.parametrize(
    "text, expected",
    [
        ("12", FrameRange(12, 13, 1)),
        ("0:20", FrameRange(0, 20, 1)),
        ("10:", FrameRange(10, None, 1)),
        (":5", FrameRange(None, 5, 1)),
        ("::2", FrameRange(None, None, 2)),
        ("3:30:5", FrameRange(3, 30, 5)),
        (" 4 : 8 ", FrameRange(4, 8, 1)),
        (":", FrameRange()),
    ],
)
def test_parse_frame_range(text, expected):
    assert parse_frame_range(text) == expected
    assert parse_frame_range(str(expected)) == expected


@pytest.mark.parametrize("text", ["", "a", "1:b", "1:2:3:4", "-1:5", "5:5", "9:2", "0:10:0", "1.5"])
def test_parse_frame_range_rejects(text):
    with pytest.raises(ValueError):
        parse_frame_range(text)


def test_range_applies_to_frame_numbers(unpadded):
    pattern = str(unpadded / "frame_*.vtk")  # numbers 1, 2, 9, 10, 11, 100
    assert _numbers(find_frames(pattern, "2:11")) == [2, 9, 10]
    assert _numbers(find_frames(pattern, "10:")) == [10, 11, 100]
    assert _numbers(find_frames(pattern, ":10")) == [1, 2, 9]
    assert _numbers(find_frames(pattern, "9")) == [9]
    # Open start: the step counts from the first frame number (1).
    assert _numbers(find_frames(pattern, "::2")) == [1, 9, 11]
    assert _numbers(find_frames(pattern, "0::5")) == [10, 100]
    assert _numbers(find_frames(pattern, FrameRange(stop=3))) == [1, 2]


def test_range_that_keeps_nothing_raises(unpadded):
    with pytest.raises(InputError, match="keeps none of the 6 frames"):
        find_frames(str(unpadded / "frame_*.vtk"), "3:9")
    with pytest.raises(ValueError):
        find_frames(str(unpadded / "frame_*.vtk"), "x")


def test_frame_output_name():
    assert frame_file(7) == "fluid_0007.vdb"
    assert frame_file(0, "water") == "water_0000.vdb"
    assert frame_file(12345) == "fluid_12345.vdb"
    with pytest.raises(ValueError):
        frame_file(-1)


def test_case_folder_finds_the_solver_output_in_data(sample_dir):
    from sph2vdb.io.sequence import find_frames

    frames = find_frames(sample_dir)
    assert [f.number for f in frames] == list(range(14, 22))
    assert all(f.path.endswith(".bi4") and "/data/" in f.path for f in frames)
