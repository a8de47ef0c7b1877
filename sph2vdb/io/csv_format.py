"""Particle tables in text: DualSPHysics PartVTK ``.csv``/``.asc``, plain CSV, ``.xyz``/``.txt``.

Recognised layouts:

* PartVTK ``.csv``: semicolon-separated; an info block (a header line
  ``TimeStep [s];Np;Nbound;...`` and one line of values), a blank line, then the
  column header (``Pos.x [m];Pos.y [m];...;Idp;Vel.x [m/s];...;Type;``) and one
  row a particle, each ending in ``;``. ``TimeStep`` becomes ``frame.time`` and
  ``Np`` must match the number of rows.
* PartVTK ``.asc``: the same rows separated by spaces, with no header. The
  column names (and the time) are taken from the ``.csv`` of the same name
  beside it when there is one; otherwise the file is read as ``.xyz``.
* Any CSV with a header line, separated by ``;``, ``,``, tabs or spaces, with
  columns ``x, y, z`` / ``Pos.x, Pos.y, Pos.z`` / ``Points:0..2`` for
  positions and ``vx, vy, vz`` / ``Vel.x ...`` / ``velocity_x ...`` for velocity.
  Units in brackets are dropped from names (``Rhop [kg/m^3]`` is ``Rhop``);
  other x/y/z triples become (N, 3) arrays.
* ``.xyz``/``.txt`` without a header: three or more columns, the first three
  the position; further columns are kept as ``column3``, ``column4`` ...
  Lines starting with ``#`` are comments everywhere.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..frame import ParticleFrame
from .bi4 import type_mask

_POSITION_BASES = ("", "pos", "position", "positions", "point", "points", "coords", "p")
_VELOCITY_BASES = ("vel", "velocity", "v")
# PartVTK's own integer types, so a CSV frame matches the VTK frame of the same output.
_KNOWN_INTS = {"Idp": np.uint32, "Type": np.uint8, "Mk": np.uint16}
_UNIT = re.compile(r"\s*\[[^\]]*\]\s*$")
_COMPONENT = re.compile(r"^(.*?)[._:\s-]?([xyz012])$")


def _clean(name: str) -> str:
    """A column name without its unit suffix (``"Vel.x [m/s]"`` -> ``"Vel.x"``)."""
    return _UNIT.sub("", name.strip()).strip()


def _is_number(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def _split(line: str, delimiter: str | None) -> list[str]:
    fields = line.split(delimiter) if delimiter else line.split()
    if delimiter and fields and not fields[-1].strip():
        fields = fields[:-1]  # PartVTK ends every row with the delimiter.
    return [f.strip() for f in fields]


def _delimiter(line: str) -> str | None:
    for candidate in (";", ",", "\t"):
        if candidate in line:
            return candidate
    return None


def _lines(path: str) -> list[tuple[int, str]]:
    """(1-based line number, text) of every line, comments and blank lines marked by empty text."""
    try:
        with open(path, encoding="utf-8", errors="replace") as handle:
            text = handle.read()
    except OSError as exc:
        raise InputError(path, f"cannot be read ({exc.strerror})") from None
    out = []
    for number, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        out.append((number, "" if stripped.startswith("#") else stripped))
    return out


def _info_block(path: str, lines: list[tuple[int, str]]) -> tuple[dict, int]:
    """PartVTK's leading ``TimeStep;Np;...`` block, if any: (values, index of the next line)."""
    filled = [i for i, (_, text) in enumerate(lines) if text]
    if len(filled) < 3:
        return {}, 0
    first, second = filled[0], filled[1]
    names = [_clean(n) for n in _split(lines[first][1], ";")]
    if names[:1] != ["TimeStep"] or second != first + 1:
        return {}, 0
    values = _split(lines[second][1], ";")
    if len(values) != len(names) or not all(_is_number(v) for v in values):
        raise InputError(
            path, f"line {lines[second][0]}: the TimeStep line does not match its header"
        )
    return {n: float(v) for n, v in zip(names, values, strict=True)}, second + 1


def _table(path: str, rows: list[tuple[int, str]], delimiter: str | None, width: int) -> np.ndarray:
    """Parse data rows into a float64 (rows, width) table, naming the line of any fault."""
    tokens = []
    for number, text in rows:
        fields = _split(text, delimiter)
        if len(fields) != width:
            raise InputError(path, f"line {number}: {len(fields)} columns, expected {width}")
        tokens.extend(fields)
    try:
        return np.array(tokens, dtype=np.float64).reshape(len(rows), width)
    except ValueError:
        index = next(i for i, t in enumerate(tokens) if not _is_number(t))
        number = rows[index // width][0]
        raise InputError(path, f"line {number}: {tokens[index][:30]!r} is not a number") from None


def _integer_columns(rows: list[tuple[int, str]], delimiter: str | None) -> set[int]:
    """Columns whose first value is written as an integer."""
    first = _split(rows[0][1], delimiter)
    return {i for i, token in enumerate(first) if re.fullmatch(r"[-+]?\d+", token)}


def _assemble(path: str, names: list[str], table: np.ndarray, integers: set[int]):
    """Split named columns into (positions, velocity, arrays)."""
    groups: dict[str, dict[str, int]] = {}
    for index, name in enumerate(names):
        match = _COMPONENT.match(name.lower())
        if match:
            base = name[: len(match.group(1))]
            axis = "xyz"["xyz012".index(match.group(2)) % 3]
            groups.setdefault(base, {})[axis] = index
    vectors = {base: axes for base, axes in groups.items() if len(axes) == 3}
    positions = velocity = None
    used = set()
    for base, axes in vectors.items():
        columns = [axes["x"], axes["y"], axes["z"]]
        if positions is None and base.lower() in _POSITION_BASES:
            positions = table[:, columns]
            used.update(columns)
        elif velocity is None and base.lower() in _VELOCITY_BASES:
            velocity = table[:, columns]
            used.update(columns)
    if positions is None:
        raise InputError(path, f"no position columns (x, y, z or Pos.x ...) among {names}")
    arrays = {}
    for base, axes in vectors.items():
        columns = [axes["x"], axes["y"], axes["z"]]
        if not used.intersection(columns):
            arrays[base.rstrip("._:- ")] = table[:, columns].astype(np.float32)
            used.update(columns)
    for index, name in enumerate(names):
        if index in used:
            continue
        column = table[:, index]
        if name in _KNOWN_INTS and index in integers:
            arrays[name] = column.astype(_KNOWN_INTS[name])
        elif index in integers and np.all(column == np.round(column)):
            arrays[name] = column.astype(np.int64)
        else:
            arrays[name] = column.astype(np.float32)
    return positions, velocity, arrays


def _sibling_header(path: str) -> tuple[list[str] | None, dict]:
    """Column names and info block of the PartVTK ``.csv`` next to an ``.asc``."""
    sibling = Path(path).with_suffix(".csv")
    if not sibling.is_file():
        return None, {}
    lines = _lines(os.fspath(sibling))[:20]
    info, start = _info_block(os.fspath(sibling), lines)
    for _, text in lines[start:]:
        if text:
            return [_clean(n) for n in _split(text, _delimiter(text))], info
    return None, info


def read(path: str | os.PathLike, particles: str = "fluid", **_) -> ParticleFrame:
    """Read a particle table in text form.

    Parameters
    ----------
    path : str or os.PathLike
        A ``.csv``, ``.asc``, ``.xyz`` or ``.txt`` file (layouts in the module notes).
    particles : {"fluid", "boundary", "fixed", "moving", "floating", "all"}
        Applied through a DualSPHysics ``Type`` column when there is one, as for
        legacy VTK files; ignored otherwise.

    Returns
    -------
    ParticleFrame
        Positions, velocity (when there are velocity columns) and every other
        column under its name without units; ``time`` from PartVTK's
        ``TimeStep`` when the file (or the ``.csv`` beside an ``.asc``) has one.

    Raises
    ------
    InputError
        On ragged rows or non-numeric values (naming the line), missing
        position columns, or a row count that differs from PartVTK's ``Np``.

    Examples
    --------
    >>> frame = read("dambreak_v54/csv/PartFluid_0010.csv")  # doctest: +SKIP
    >>> len(frame), frame.time  # doctest: +SKIP
    (9600, 0.50019)
    """
    path = os.fspath(path)
    lines = _lines(path)
    info, start = _info_block(path, lines)
    content = [(n, t) for n, t in lines[start:] if t]
    if not content:
        raise InputError(path, "holds no particle rows")
    names = None
    first_fields = _split(content[0][1], _delimiter(content[0][1]))
    if not all(_is_number(f) for f in first_fields):
        names = [_clean(n) for n in first_fields]
        delimiter = _delimiter(content[0][1])
        rows = content[1:]
    else:
        delimiter = _delimiter(content[0][1])
        rows = content
        if path.lower().endswith(".asc"):
            names, info = _sibling_header(path)
            if names is not None and len(names) != len(first_fields):
                names, info = None, {}
    if names is not None and len(set(names)) != len(names):
        raise InputError(path, f"line {content[0][0]}: repeated column names in {names}")
    if not rows:
        table = np.zeros((0, len(names or first_fields)))
        integers = set()
    else:
        width = len(names) if names is not None else len(_split(rows[0][1], delimiter))
        if names is None and width < 3:
            raise InputError(path, f"line {rows[0][0]}: {width} columns, need x y z")
        table = _table(path, rows, delimiter, width)
        integers = _integer_columns(rows, delimiter)
    if names is None:
        names = ["x", "y", "z"] + [f"column{i}" for i in range(3, table.shape[1])]
    if "Np" in info and int(info["Np"]) != len(table):
        raise InputError(
            path, f"has {len(table)} particle rows but its header says Np {int(info['Np'])}"
        )
    positions, velocity, arrays = _assemble(path, names, table, integers)
    frame = ParticleFrame(
        positions=positions,
        velocity=velocity,
        arrays=arrays,
        time=info.get("TimeStep"),
        source=path,
    )
    kinds = arrays.get("Type")
    if kinds is not None:
        keep = type_mask(path, kinds, particles)
        if keep is not None:
            frame = frame.select(keep)
    return frame
