"""Finding the frames of an sph2vdb output folder (no Blender scene changes here).

A folder holds ``fluid_NNNN.vdb`` files (``docs/output-layout.md``), usually with a
``manifest.json``.  :func:`scan` returns a :class:`FluidSequence` with the file numbers, the
manifest, the simulation time step and any gaps.  Blender shows a Volume sequence by file
number, so gaps would show empty frames: :func:`contiguous_first_file` fills them with links to
the previous file in a side folder, so each missing frame holds the last one before it;
:func:`contiguous_diffuse_folder` does the same for the foam's ``diffuse_NNNN.ply`` files.
"""

from __future__ import annotations

import itertools
import os
import re
import shutil
from dataclasses import dataclass, field
from pathlib import Path

from .output_layout import (
    DEFAULT_NAME,
    DIFFUSE_NAME,
    MERGED_NAME,
    InputError,
    manifest_setting,
    manifest_times,
    numbered_files,
)
from .output_layout import read_manifest as layout_manifest


class SimulationImportError(ValueError):
    """Raised for input the importer cannot use; the message is one line for the user."""


class MissingFileError(SimulationImportError, FileNotFoundError):
    """A file the import needs (an HDRI, a texture) does not exist."""


HOLD_FOLDER = ".sph2vdb_hold"
#: The most links a side folder of held frames may get (one per number from the first file to
#: the last).  A sparser folder (frames 4 and 1000000) is shown as it is: a missing frame then
#: shows nothing, and a render of its files (which only renders the files' own frames) is right.
HOLD_LIMIT = 20_000
_NUMBERED = re.compile(r"^(?P<prefix>.*?)(?P<digits>\d+)\.vdb$", re.IGNORECASE)


@dataclass
class FluidSequence:
    """The ``.vdb`` frames of one folder."""

    folder: Path
    prefix: str
    files: dict[int, Path]
    manifest: dict = field(default_factory=dict)
    times: dict[int, float] = field(default_factory=dict)

    @property
    def numbers(self) -> list[int]:
        return sorted(self.files)

    @property
    def first(self) -> int:
        return self.numbers[0]

    @property
    def last(self) -> int:
        return self.numbers[-1]

    @property
    def gap_count(self) -> int:
        """How many file numbers are missing between the first and the last."""
        return self.last - self.first + 1 - len(self.files)

    def gaps(self, limit: int | None = None) -> list[int]:
        """The file numbers missing between the first and the last (the first ``limit``).

        Found from the files, not by counting through the range, so a sparse folder (frames
        4 and 1000000) costs no more than its files.
        """
        missing: list[int] = []
        numbers = self.numbers
        for before, after in zip(numbers, numbers[1:], strict=False):
            room = None if limit is None else limit - len(missing)
            missing.extend(itertools.islice(range(before + 1, after), room))
            if limit is not None and len(missing) >= limit:
                break
        return missing

    @property
    def holds_gaps(self) -> bool:
        """True when a missing frame shows the file before it (:func:`contiguous_first_file`)."""
        return 0 < self.gap_count and self.last - self.first + 1 <= HOLD_LIMIT

    @property
    def time_step(self) -> float | None:
        """Simulation seconds per file number (median of the manifest's times), or None."""
        nums = [n for n in self.numbers if n in self.times]
        steps = []
        for a, b in zip(nums, nums[1:], strict=False):
            dt = (self.times[b] - self.times[a]) / (b - a)
            if dt > 0:
                steps.append(dt)
        if not steps:
            return None
        steps.sort()
        return steps[len(steps) // 2]

    def diffuse_files(self, merged: bool = False) -> dict[int, Path]:
        """``diffuse_NNNN.ply`` (or ``diffuse_merged_NNNN.ply``) files by number."""
        return diffuse_files(self.folder, merged)


def diffuse_files(folder: Path, merged: bool = False) -> dict[int, Path]:
    """``diffuse_NNNN.ply`` (or ``diffuse_merged_NNNN.ply``) files of ``folder`` by number."""
    name = MERGED_NAME if merged else DIFFUSE_NAME
    return {n: Path(p) for n, p in numbered_files(folder, name, ".ply").items()}


def read_manifest(folder: Path) -> dict:
    """The folder's ``manifest.json`` as a dict ({} if there is none)."""
    try:
        return layout_manifest(folder) or {}
    except InputError as exc:
        raise SimulationImportError(str(exc)) from None


def scan(path) -> FluidSequence:
    """Find the fluid frames of an output folder (or of the folder of a file in it).

    Raises :class:`SimulationImportError` if the folder does not exist or holds no numbered
    ``.vdb`` files.
    """
    path = Path(bpy_abspath(str(path)))
    folder = path if path.is_dir() else path.parent
    if not folder.is_dir():
        raise SimulationImportError(f"folder not found: {folder}")
    manifest = read_manifest(folder)

    by_prefix: dict[str, dict[int, Path]] = {}
    for entry in os.scandir(folder):
        match = _NUMBERED.match(entry.name)
        if match and entry.is_file():
            by_prefix.setdefault(match["prefix"], {})[int(match["digits"])] = Path(entry.path)
    if not by_prefix:
        raise SimulationImportError(f"no numbered .vdb files in {folder}")
    converter_name = manifest_setting(manifest, "name") or DEFAULT_NAME
    # A chosen file's prefix, else the converter's (its --name, from the manifest), else the
    # prefix with the most files.
    if path.is_file() and _NUMBERED.match(path.name):
        prefix = _NUMBERED.match(path.name)["prefix"]
    elif f"{converter_name}_" in by_prefix:
        prefix = f"{converter_name}_"
    else:
        prefix = max(by_prefix, key=lambda p: len(by_prefix[p]))
    files = by_prefix[prefix]

    return FluidSequence(folder, prefix, files, manifest, manifest_times(manifest))


def bpy_abspath(path: str) -> str:
    """Resolve Blender's ``//`` relative paths when running inside Blender."""
    if path.startswith("//"):
        try:
            import bpy

            return bpy.path.abspath(path)
        except ImportError:
            pass
    return os.path.expanduser(path)


def _place(target: Path, source: Path) -> None:
    """Make ``target`` show ``source``: a relative symlink, else a hard link, else a copy."""
    if target.is_symlink() or target.exists():
        target.unlink()
    try:
        os.symlink(os.path.relpath(source, target.parent), target)
        return
    except (OSError, NotImplementedError):
        pass
    try:
        os.link(source, target)
    except OSError:
        shutil.copyfile(source, target)


def contiguous_first_file(seq: FluidSequence) -> Path:
    """The file to give Blender so every number from first to last exists.

    Without gaps this is the first file itself.  With gaps, a side folder ``.sph2vdb_hold``
    gets one link per number; a missing number links to the file before it (the frame holds).
    The side folder never adds files next to the real frames, so other tools reading the
    output folder are not confused.  A range longer than :data:`HOLD_LIMIT` numbers is not
    held (the first file itself again; see :attr:`FluidSequence.holds_gaps`).
    """
    first = seq.files[seq.first]
    if not seq.holds_gaps:
        return first
    digits = len(_NUMBERED.match(first.name)["digits"])
    hold = _hold_folder(
        seq.folder, lambda folder: _fill(folder, seq.files, seq.prefix, ".vdb", digits)
    )
    return hold / f"{seq.prefix}{seq.first:0{digits}d}.vdb"


def contiguous_diffuse_folder(folder, merged: bool = False) -> Path:
    """The folder to read ``diffuse_NNNN.ply`` from so that no number in their range is missing.

    Without gaps this is ``folder`` itself; with gaps, the side folder of
    :func:`contiguous_first_file`, where a missing number links to the file before it, so the
    foam holds across a missing frame as the fluid does.
    """
    folder = Path(bpy_abspath(str(folder)))
    plys = diffuse_files(folder, merged)
    span = max(plys) - min(plys) + 1 if plys else 0
    if span == len(plys) or span > HOLD_LIMIT:  # no gap, or too sparse to hold (see above)
        return folder
    stem = "diffuse_merged_" if merged else "diffuse_"
    return _hold_folder(folder, lambda hold: _fill(hold, plys, stem, ".ply", 4))


def _hold_folder(folder: Path, fill) -> Path:
    """Run ``fill`` on the side folder, or on one in the temporary folder if that is read-only."""
    try:
        return fill(folder / HOLD_FOLDER)
    except OSError:
        # A read-only output folder: keep the links in the temporary folder instead.
        import hashlib
        import tempfile

        key = hashlib.sha1(str(folder.resolve()).encode()).hexdigest()[:12]
        return fill(Path(tempfile.gettempdir()) / "sph2vdb_hold" / key)


def _fill(hold: Path, files: dict[int, Path], prefix: str, suffix: str, digits: int) -> Path:
    """Write one link per number from the first to the last of ``files`` into ``hold``."""
    hold.mkdir(parents=True, exist_ok=True)
    first, last = min(files), max(files)
    current = files[first]
    for n in range(first, last + 1):
        current = files.get(n, current)
        _place(hold / f"{prefix}{n:0{digits}d}{suffix}", current.resolve())
    return hold
