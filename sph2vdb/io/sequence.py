"""Finding the files of a particle sequence and choosing frames from it.

A sequence is given as one of:

- a glob: ``data/PartFluid_*.vtk``;
- a printf pattern: ``data/PartFluid_%04d.vtk`` (``%d``, ``%4d``, ``%04d``);
- a format pattern: ``data/PartFluid_{}.vtk`` (``{}``, ``{0}``, ``{:d}``, ``{:04d}``);
- a folder, whose particle files are picked as described in :func:`find_frames`;
- a single file.

Frame numbers come from the file names and are kept as they are (so output
names and ranges refer to the solver's own numbering).
"""

from __future__ import annotations

import glob
import os
import re
from dataclasses import dataclass

from ..errors import InputError
from ..output_layout import PARTICLE_SUFFIXES

_PRINTF = re.compile(r"%(0?)(\d*)d")
_BRACES = re.compile(r"\{0?(?::(0?)(\d*)d)?\}")
_DIGITS = re.compile(r"\d+")


@dataclass(frozen=True)
class FrameFile:
    """One file of a sequence.

    Attributes
    ----------
    number : int
        The frame number taken from the file name.
    path : str
        The file.
    """

    number: int
    path: str


@dataclass(frozen=True)
class FrameRange:
    """Frames chosen by number, like a Python slice: ``start <= number < stop``.

    Attributes
    ----------
    start, stop : int or None
        First frame number kept and the first one no longer kept; None leaves
        that end open.
    step : int
        Keep every ``step``-th number, counted from ``start`` (or, when
        ``start`` is open, from the sequence's first frame number).
    """

    start: int | None = None
    stop: int | None = None
    step: int = 1

    def select(self, frames: list[FrameFile]) -> list[FrameFile]:
        """Return the frames whose numbers are in the range, in their given order."""
        if not frames:
            return []
        base = self.start if self.start is not None else min(f.number for f in frames)
        return [
            f
            for f in frames
            if (self.start is None or f.number >= self.start)
            and (self.stop is None or f.number < self.stop)
            and (f.number - base) % self.step == 0
        ]

    def __str__(self) -> str:
        if self.stop is not None and self.start is not None and self.stop == self.start + 1:
            return str(self.start)
        text = (
            f"{'' if self.start is None else self.start}:{'' if self.stop is None else self.stop}"
        )
        return text if self.step == 1 else f"{text}:{self.step}"


def parse_frame_range(text: str) -> FrameRange:
    """Parse ``"START:STOP[:STEP]"`` (either end optional) or a single frame number.

    Parameters
    ----------
    text : str
        ``"12"`` is frame 12 only; ``"10:20"`` is 10 ... 19; ``"10:"`` is 10 and
        later; ``":5"`` is up to 4; ``"::2"`` every second frame number.

    Returns
    -------
    FrameRange

    Raises
    ------
    ValueError
        For text that is not of that form, negative numbers, a step below 1,
        or a range that can hold no frame (STOP <= START).

    Examples
    --------
    >>> parse_frame_range("0:20:5")
    FrameRange(start=0, stop=20, step=5)
    >>> parse_frame_range("7")
    FrameRange(start=7, stop=8, step=1)
    """
    parts = text.strip().split(":")
    if len(parts) > 3 or not all(p.strip() == "" or p.strip().isdigit() for p in parts):
        raise ValueError(
            f"frame range {text!r} is not START:STOP[:STEP] or one frame number "
            "(whole numbers >= 0, either end may be left out)"
        )
    values = [int(p) if p.strip() else None for p in parts]
    if len(values) == 1:
        if values[0] is None:
            raise ValueError("frame range is empty")
        return FrameRange(values[0], values[0] + 1, 1)
    start, stop = values[0], values[1]
    step = values[2] if len(values) == 3 and values[2] is not None else 1
    if step < 1:
        raise ValueError(f"frame range {text!r}: the step must be at least 1")
    if start is not None and stop is not None and stop <= start:
        raise ValueError(f"frame range {text!r} holds no frames (STOP is exclusive)")
    return FrameRange(start, stop, step)


def find_frames(
    input: str | os.PathLike, frames: str | FrameRange | None = None
) -> list[FrameFile]:
    """Return the files of a sequence, sorted by frame number.

    Parameters
    ----------
    input : str or os.PathLike
        A single file, a folder, a glob, a printf pattern (``%04d``) or a format
        pattern (``{}``, ``{:04d}``).  With a printf or format pattern the
        number is what stands in for the placeholder; otherwise it is the last
        run of digits in the file name (suffix excluded), or 0 for a lone file
        without digits.  A glob's matches without digits (``Part_Head.ibi4``)
        are left out when others have them.

        A folder holds several kinds of file in practice (DualSPHysics writes
        ``Part_0000.bi4 ...`` beside ``Part_Head.ibi4``, PartVTK writes
        ``PartFluid_*.vtk`` beside ``PartBound_0000.vtk``).  Its files with a
        particle suffix and a number are grouped into families by the name
        around the number; the family with the most members is used, since the
        per-frame output outnumbers one-off files, and on a tie ``Part_*.bi4``
        (the solver's complete output) and then ``PartFluid_*`` (the fluid is
        what gets meshed) win, then the alphabetically first.  A folder with
        no numbered files of its own is taken for a DualSPHysics case folder:
        its ``data/`` (bi4) and then ``particles/`` (PartVTK) subfolders are
        searched; no other subfolders are.
    frames : str or FrameRange, optional
        Keep only these frame numbers (see :func:`parse_frame_range`).

    Returns
    -------
    list of FrameFile
        Sorted numerically (``frame_9`` before ``frame_10``).

    Raises
    ------
    InputError
        When nothing matches, two files have the same frame number, or the
        range keeps none of the frames found.
    ValueError
        When ``frames`` is not a valid range.
    """
    text = os.path.expanduser(os.fspath(input))
    if os.path.isfile(text):
        found = [FrameFile(name_number(text, default=0), text)]
    elif os.path.isdir(text):
        found = _from_folder(text)
    elif _PRINTF.search(text) or _BRACES.search(text):
        found = _from_placeholder(text)
    elif glob.has_magic(text):
        found = _from_glob(text)
    else:
        raise InputError(text, "no such file or folder")
    found = _sorted_unique(text, found)
    if frames is None:
        return found
    chosen = parse_frame_range(frames) if isinstance(frames, str) else frames
    selected = chosen.select(found)
    if not selected:
        raise InputError(
            text,
            f"frame range {chosen} keeps none of the {len(found)} frames found "
            f"(numbers {found[0].number} to {found[-1].number})",
        )
    return selected


def _strip_suffix(name: str) -> str:
    """The file name without its suffix (both parts of ``.bgeo.gz``/``.bgeo.sc``)."""
    lower = name.lower()
    for compound in (".bgeo.gz", ".bgeo.sc"):
        if lower.endswith(compound):
            return name[: -len(compound)]
    return os.path.splitext(name)[0]


def last_digits(name: str) -> re.Match | None:
    """The last run of digits in a file name's stem, or None."""
    matches = list(_DIGITS.finditer(_strip_suffix(name)))
    return matches[-1] if matches else None


def name_number(path: str, default: int | None = None) -> int | None:
    """The frame number in a file's name (its last run of digits), else ``default``."""
    match = last_digits(os.path.basename(path))
    return int(match.group()) if match else default


CASE_SUBFOLDERS = ("data", "particles")


def _is_particle_file(name: str) -> bool:
    return name.lower().endswith(PARTICLE_SUFFIXES)


def _from_folder(folder: str) -> list[FrameFile]:
    names = sorted(n for n in os.listdir(folder) if _is_particle_file(n))
    names = [n for n in names if os.path.isfile(os.path.join(folder, n))]
    families: dict[tuple[str, str], list[FrameFile]] = {}
    for name in names:
        match = last_digits(name)
        if match is None:
            continue
        key = (name[: match.start()], name[match.end() :])
        families.setdefault(key, []).append(
            FrameFile(int(match.group()), os.path.join(folder, name))
        )
    if not families:
        if len(names) == 1:
            return [FrameFile(0, os.path.join(folder, names[0]))]
        # A DualSPHysics case folder keeps its output in data/ (bi4) and particles/ (PartVTK).
        for sub in CASE_SUBFOLDERS:
            inner = os.path.join(folder, sub)
            if os.path.isdir(inner):
                try:
                    return _from_folder(inner)
                except InputError:
                    pass
        raise InputError(folder, "holds no numbered particle files")

    def rank(key):
        prefix, suffix = key
        if (prefix, suffix.lower()) == ("Part_", ".bi4"):
            preferred = 0
        elif prefix.startswith("PartFluid"):
            preferred = 1
        else:
            preferred = 2
        return (-len(families[key]), preferred, prefix, suffix)

    return families[min(families, key=rank)]


def _from_glob(pattern: str) -> list[FrameFile]:
    paths = sorted(p for p in glob.glob(pattern) if os.path.isfile(p))
    if not paths:
        raise InputError(pattern, "matches no files")
    numbered = [FrameFile(n, p) for p in paths if (n := name_number(p)) is not None]
    if numbered:
        return numbered
    if len(paths) == 1:
        return [FrameFile(0, paths[0])]
    raise InputError(pattern, f"matches {len(paths)} files but none has a frame number")


def _from_placeholder(pattern: str) -> list[FrameFile]:
    """Files of a printf (``%04d``) or format (``{:04d}``) pattern, numbered by the placeholder."""
    placeholders = list(_PRINTF.finditer(pattern)) + list(_BRACES.finditer(pattern))
    if len(placeholders) != 1:
        raise InputError(pattern, "a sequence pattern needs exactly one frame-number placeholder")
    match = placeholders[0]
    before, after = pattern[: match.start()], pattern[match.end() :]
    zero_padded, width = match.group(1), match.group(2)
    digits = rf"\d{{{int(width)},}}" if zero_padded and width else r"\d+"
    regex = re.compile(re.escape(before) + f"({digits})" + re.escape(after) + r"\Z")
    found = []
    for path in glob.glob(glob.escape(before) + "*" + glob.escape(after)):
        hit = regex.match(path)
        if hit and os.path.isfile(path):
            found.append(FrameFile(int(hit.group(1)), path))
    if not found:
        raise InputError(pattern, "matches no files")
    return found


def _sorted_unique(source: str, found: list[FrameFile]) -> list[FrameFile]:
    """Sort by number; refuse two files with the same number."""
    found = sorted(found, key=lambda f: (f.number, f.path))
    for first, second in zip(found, found[1:], strict=False):
        if first.number == second.number:
            raise InputError(
                source,
                f"frame number {first.number} appears twice "
                f"({os.path.basename(first.path)} and {os.path.basename(second.path)})",
            )
    return found
