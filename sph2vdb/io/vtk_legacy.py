"""Legacy VTK particle files (``.vtk``): DualSPHysics PartVTK, SPlisHSPlasH, splashsurf ...

A strict parser of its own: vtk's legacy reader returns partial data with only a
warning when a file is cut short, so every section here is checked for size and
every array for its length, and any shortfall is an :class:`InputError`.

Supported: ``DATASET POLYDATA`` and ``UNSTRUCTURED_GRID``; ``ASCII`` and
``BINARY`` (big-endian, as the format prescribes); file versions 2.0-4.x
(``VERTICES n size`` / ``CELLS n size`` index lists) and 5.1 (``OFFSETS`` and
``CONNECTIVITY``); ``POINTS`` of any numeric type; ``POINT_DATA`` with
``SCALARS`` (any lookup table), ``VECTORS``, ``NORMALS``, ``TENSORS``,
``TEXTURE_COORDINATES``, ``COLOR_SCALARS`` and ``FIELD`` arrays.
``CELL_DATA`` and dataset ``FIELD`` data are checked and skipped, except a
one-value ``TIME`` field, which becomes ``frame.time``.

Particle kinds: PartVTK's ``Type`` array holds DualSPHysics' particle codes
(0 fixed, 1 moving, 2 floating, 3 fluid; DualSPHysics' ``TpParticles``, and what
the shipped PartFluid/PartBound/PartFloating files hold). ``particles=`` is
applied through it when the file has one. The default ``"fluid"`` keeps the
``Type == 3`` particles of a file that mixes fluid with other kinds, and returns
a file without fluid particles whole (a PartBound or PartFloating file is what
the user exported; asking for ``"fixed"`` etc. selects within it). Other
selections that match nothing raise :class:`InputError`.
Converters other than PartVTK may use ``Type`` differently: the piston2d
converter in the shared data marks the moving piston 3 as well.
"""

from __future__ import annotations

import os

import numpy as np

from ..errors import InputError
from ..frame import ParticleFrame
from .bi4 import type_mask

# Legacy type name -> big-endian numpy type ("long" is 8 bytes as written on Linux;
# legacy "vtkIdType" arrays are written as 32-bit ints).
_DTYPES = {
    "bit": "u1",
    "unsigned_char": "u1",
    "char": "i1",
    "signed_char": "i1",
    "short": ">i2",
    "unsigned_short": ">u2",
    "int": ">i4",
    "unsigned_int": ">u4",
    "long": ">i8",
    "unsigned_long": ">u8",
    "vtkidtype": ">i4",
    "vtktypeint8": "i1",
    "vtktypeuint8": "u1",
    "vtktypeint16": ">i2",
    "vtktypeuint16": ">u2",
    "vtktypeint32": ">i4",
    "vtktypeuint32": ">u4",
    "vtktypeint64": ">i8",
    "vtktypeuint64": ">u8",
    "float": ">f4",
    "double": ">f8",
}
VELOCITY_NAMES = ("Vel", "velocity", "Velocity", "vel", "v")
_CELL_SECTIONS = ("VERTICES", "LINES", "POLYGONS", "TRIANGLE_STRIPS", "CELLS")


class _Cursor:
    """Reads keyword lines and data blocks from an open legacy VTK file, checking bounds.

    Binary blocks are read straight from the file into their final native-order
    arrays (one copy, then an in-place byte swap), and blocks nobody keeps (cell
    lists, cell types, lookup tables) are skipped with a seek: reading the whole
    file first and converting each array after it costs twice the memory traffic.
    """

    def __init__(self, path: str, handle, size: int, binary: bool):
        self.path = path
        self.file = handle
        self.size = size
        self.binary = binary

    def fail(self, problem: str) -> InputError:
        return InputError(self.path, problem)

    def line(self) -> list[str]:
        """Return the next non-blank line split into words (empty list at the end)."""
        while True:
            text = self.file.readline()
            if not text:
                return []
            if text.strip():
                return text.decode("latin-1").split()

    def peek_word(self) -> str:
        saved = self.file.tell()
        words = self.line()
        self.file.seek(saved)
        return words[0].upper() if words else ""

    def skip_block(self) -> None:
        """Skip a METADATA block: text lines up to a blank line."""
        while True:
            text = self.file.readline()
            if not text or not text.strip():
                return

    def _dtype(self, count: int, type_name: str, what: str) -> np.dtype:
        key = type_name.lower()
        if key not in _DTYPES:
            raise self.fail(f"{what} has unsupported data type {type_name!r}")
        if count < 0:
            raise self.fail(f"corrupt: {what} declares {count} values")
        return np.dtype(_DTYPES[key])

    def _reserve(self, nbytes: int, what: str) -> None:
        left = self.size - self.file.tell()
        if nbytes > left:
            raise self.fail(f"truncated: {what} needs {nbytes} bytes, {max(left, 0)} left")

    def values(self, count: int, type_name: str, what: str) -> np.ndarray:
        """Read ``count`` numbers of a legacy type for ``what`` (a section or array name)."""
        dtype = self._dtype(count, type_name, what)
        if type_name.lower() == "bit":
            return self._bits(count, what)
        if not self.binary:
            return self._text_values(count, dtype, what)
        nbytes = count * dtype.itemsize
        self._reserve(nbytes, what)
        out = np.empty(count, dtype.newbyteorder("="))
        got = self.file.readinto(out.view(np.uint8))
        if got != nbytes:  # the file shrank since it was opened
            raise self.fail(f"truncated: {what} needs {nbytes} bytes, {got} left")
        if not dtype.isnative:
            out.byteswap(inplace=True)
        return out

    def skip(self, count: int, type_name: str, what: str) -> None:
        """Check and pass over ``count`` numbers that nobody keeps (cell lists, lookup tables)."""
        dtype = self._dtype(count, type_name, what)
        if not self.binary or type_name.lower() == "bit":
            self.values(count, type_name, what)
            return
        nbytes = count * dtype.itemsize
        self._reserve(nbytes, what)
        self.file.seek(nbytes, os.SEEK_CUR)

    def _text_values(self, count: int, dtype: np.dtype, what: str) -> np.ndarray:
        if count == 0:
            return np.zeros(0, dtype.newbyteorder("="))
        start = self.file.tell()
        rest = self.file.read()
        tokens = rest.split(None, count)
        if len(tokens) < count:
            raise self.fail(f"truncated: {what} needs {count} values, {len(tokens)} left")
        after = tokens[count] if len(tokens) > count else b""
        self.file.seek(start + len(rest) - len(after))
        tokens = tokens[:count]
        try:
            numbers = np.array(tokens, dtype=np.float64 if dtype.kind == "f" else np.int64)
        except ValueError:
            index = next(i for i, t in enumerate(tokens) if not _is_number(t))
            raise self.fail(
                f"{what} has {index} values where {count} are needed "
                f"(found {tokens[index][:20].decode('latin-1')!r})"
            ) from None
        return numbers.astype(dtype.newbyteorder("="))

    def _bits(self, count: int, what: str) -> np.ndarray:
        if not self.binary:
            return self._text_values(count, np.dtype("u1"), what)
        nbytes = (count + 7) // 8
        self._reserve(nbytes, what)
        packed = self.file.read(nbytes)
        if len(packed) != nbytes:
            raise self.fail(f"truncated: {what} needs {nbytes} bytes, {len(packed)} left")
        return np.unpackbits(np.frombuffer(packed, np.uint8))[:count]


def _is_number(token: bytes) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def _int(cursor: _Cursor, word: str, what: str) -> int:
    try:
        return int(word)
    except ValueError:
        raise cursor.fail(f"corrupt: {what} has {word!r} where a count is expected") from None


def _words(cursor: _Cursor, words: list[str], count: int, what: str) -> list[str]:
    if len(words) < count:
        raise cursor.fail(f"corrupt: {what} line {' '.join(words)!r} is incomplete")
    return words


def _header(path: str, handle) -> tuple[float, bool]:
    """Check the three header lines (read from ``handle``); return (version, binary)."""
    lines = [handle.readline() for _ in range(3)]
    if not lines[0].startswith(b"# vtk DataFile Version"):
        handle.seek(0)
        raise InputError(path, f"not a legacy VTK file (starts with {handle.read(30)!r})")
    if not lines[2].endswith(b"\n"):
        raise InputError(path, "truncated: the header ends before the data")
    try:
        version = float(lines[0].split()[-1])
    except ValueError:
        first = lines[0].rstrip(b"\n")[:40]
        raise InputError(path, f"corrupt: version line {first!r}") from None
    mode = lines[2].strip().upper()
    if mode not in (b"ASCII", b"BINARY"):
        raise InputError(path, f"corrupt: third line should be ASCII or BINARY, not {mode[:20]!r}")
    return version, mode == b"BINARY"


def _read_cells(cursor: _Cursor, words: list[str], version: float, keep: bool = False):
    """Read a cell list (VERTICES, LINES, POLYGONS, ...); return its cell count.

    With ``keep`` the list is read, not skipped, and ``(count, offsets,
    connectivity)`` is returned: cell ``c`` is ``connectivity[offsets[c]:offsets[c + 1]]``.
    """
    section = words[0].upper()
    _words(cursor, words, 3, section)
    first, second = _int(cursor, words[1], section), _int(cursor, words[2], section)
    if cursor.peek_word() == "OFFSETS" or version >= 5.0:
        # VTK 5.1: first = number of offsets, second = connectivity length.
        parts = []
        for part, count in (("OFFSETS", first), ("CONNECTIVITY", second)):
            line = _words(cursor, cursor.line(), 2, part)
            if line[0].upper() != part:
                raise cursor.fail(
                    f"corrupt: {section} should be followed by {part}, not {line[0]!r}"
                )
            if keep:
                parts.append(cursor.values(count, line[1], f"{section} {part}").astype(np.int64))
            else:
                cursor.skip(count, line[1], f"{section} {part}")
        n = max(first - 1, 0)
        if not keep:
            return n
        offsets, connectivity = parts
        if len(offsets) and (offsets[0] != 0 or offsets[-1] != len(connectivity)):
            raise cursor.fail(f"corrupt: {section} OFFSETS do not span its CONNECTIVITY")
        if np.any(np.diff(offsets) < 0):
            raise cursor.fail(f"corrupt: {section} OFFSETS decrease")
        return n, offsets if len(offsets) else np.zeros(1, np.int64), connectivity
    if not keep:
        cursor.skip(second, "int", section)
        return first
    # versions before 5: each cell is its point count followed by its point indices
    flat = cursor.values(second, "int", section).astype(np.int64)
    offsets = np.zeros(first + 1, np.int64)
    at = 0
    for c in range(first):
        if at >= len(flat) or flat[at] < 0 or at + 1 + flat[at] > len(flat):
            raise cursor.fail(f"corrupt: {section} cell {c} runs past its list of {second} values")
        offsets[c + 1] = offsets[c] + flat[at]
        at += 1 + flat[at]
    if at != len(flat):
        extra = len(flat) - at
        raise cursor.fail(f"corrupt: {section} lists {extra} values after its {first} cells")
    starts = np.repeat(np.arange(first) + offsets[:-1] + 1, np.diff(offsets))
    within = np.arange(len(starts)) - np.repeat(offsets[:-1], np.diff(offsets))
    return first, offsets, flat[starts + within]


def _read_attribute(cursor: _Cursor, words: list[str], count: int, what: str):
    """Read one attribute section of POINT_DATA/CELL_DATA; return (name, array) or None."""
    kind = words[0].upper()
    if kind == "SCALARS":
        _words(cursor, words, 3, kind)
        name, type_name = words[1], words[2]
        ncomp = _int(cursor, words[3], f"SCALARS {name}") if len(words) > 3 else 1
        if cursor.peek_word() == "LOOKUP_TABLE":
            cursor.line()
        return name, _shape(cursor.values(count * ncomp, type_name, f"array {name}"), ncomp)
    if kind in ("VECTORS", "NORMALS"):
        _words(cursor, words, 3, kind)
        return words[1], _shape(cursor.values(count * 3, words[2], f"array {words[1]}"), 3)
    if kind == "TENSORS" or kind == "TENSORS6":
        _words(cursor, words, 3, kind)
        ncomp = 9 if kind == "TENSORS" else 6
        return words[1], _shape(cursor.values(count * ncomp, words[2], f"array {words[1]}"), ncomp)
    if kind == "TEXTURE_COORDINATES":
        _words(cursor, words, 4, kind)
        ncomp = _int(cursor, words[2], kind)
        return words[1], _shape(cursor.values(count * ncomp, words[3], f"array {words[1]}"), ncomp)
    if kind == "COLOR_SCALARS":
        _words(cursor, words, 3, kind)
        ncomp = _int(cursor, words[2], kind)
        type_name = "unsigned_char" if cursor.binary else "float"
        return words[1], _shape(cursor.values(count * ncomp, type_name, f"array {words[1]}"), ncomp)
    if kind == "LOOKUP_TABLE":
        _words(cursor, words, 3, kind)
        size = _int(cursor, words[2], kind)
        type_name = "unsigned_char" if cursor.binary else "float"
        cursor.skip(size * 4, type_name, f"lookup table {words[1]}")
        return None
    if kind == "FIELD":
        return _read_field(cursor, words, count, what)
    if kind == "METADATA":
        cursor.skip_block()
        return None
    raise cursor.fail(f"corrupt: unknown section {words[0][:30]!r} in {what}")


def _read_field(cursor: _Cursor, words: list[str], count: int | None, what: str) -> list:
    """Read a FIELD block; return [(name, array)] (each array checked against count)."""
    _words(cursor, words, 3, "FIELD")
    narrays = _int(cursor, words[2], "FIELD")
    arrays = []
    for _ in range(narrays):
        line = cursor.line()
        while line and line[0].upper() == "METADATA":
            cursor.skip_block()
            line = cursor.line()
        if not line:
            raise cursor.fail(
                f"truncated: FIELD {words[1]} ends after {len(arrays)} of {narrays} arrays"
            )
        if line[0].upper() == "NULL_ARRAY":
            continue
        _words(cursor, line, 4, f"FIELD array {line[0]}")
        name = line[0]
        ncomp, ntuples = (
            _int(cursor, line[1], f"array {name}"),
            _int(cursor, line[2], f"array {name}"),
        )
        values = cursor.values(ncomp * ntuples, line[3], f"array {name}")
        if count is not None and ntuples != count:
            raise cursor.fail(f"array {name} has {ntuples} values for {count} {what}")
        arrays.append((name, _shape(values, ncomp)))
    return arrays


def _shape(values: np.ndarray, ncomp: int) -> np.ndarray:
    return values if ncomp == 1 else values.reshape(-1, ncomp)


def parse(path: str | os.PathLike, polygons: bool = False) -> dict:
    """Parse a legacy VTK file into its points, point arrays and dataset fields.

    Parameters
    ----------
    path : str or os.PathLike
        The ``.vtk`` file.
    polygons : bool
        Also keep the POLYGONS and the cell arrays (shape outlines), which a
        particle file's reading skips.

    Returns
    -------
    dict
        ``points`` (ndarray (N, 3) of the file's type), ``point_data`` (dict of
        name to ndarray with N rows, in file order), ``field_data`` (dataset
        FIELD arrays), ``version`` (float) and ``dataset`` (str); with
        ``polygons``, also ``polygons`` (offsets, connectivity, or None without a
        POLYGONS section) and ``polygon_data`` (dict of name to ndarray with a
        row per polygon).

    Raises
    ------
    InputError
        On any truncated, corrupt or unsupported content.
    """
    path = os.fspath(path)
    try:
        with open(path, "rb") as handle:
            return _parse_open(path, handle, polygons)
    except OSError as exc:
        raise InputError(path, f"cannot be read ({exc.strerror or exc})") from None


def _parse_open(path: str, handle, polygons: bool = False) -> dict:
    """:func:`parse` on an open file."""
    size = os.fstat(handle.fileno()).st_size
    version, binary = _header(path, handle)
    cursor = _Cursor(path, handle, size, binary)
    words = cursor.line()
    if len(words) < 2 or words[0].upper() != "DATASET":
        raise cursor.fail(f"corrupt: expected DATASET, found {' '.join(words)[:40]!r}")
    dataset = words[1].upper()
    if dataset not in ("POLYDATA", "UNSTRUCTURED_GRID"):
        raise cursor.fail(f"DATASET {dataset} is not supported (POLYDATA or UNSTRUCTURED_GRID)")

    points, point_data, field_data, cell_data = None, {}, {}, {}
    section, section_count = None, 0
    n_cells = None  # cells still waiting for their CELL_TYPES
    polys = None  # (offsets, connectivity) of the POLYGONS
    before_polys = 0  # polydata numbers its cells verts, lines, polygons, strips, in any file order
    while True:
        words = cursor.line()
        if not words:
            break
        key = words[0].upper()
        if key == "POINTS":
            _words(cursor, words, 3, "POINTS")
            n = _int(cursor, words[1], "POINTS")
            points = cursor.values(3 * n, words[2], "POINTS").reshape(n, 3)
        elif key == "POLYGONS" and polygons:
            count, offsets, connectivity = _read_cells(cursor, words, version, keep=True)
            polys = (offsets, connectivity)
        elif key in _CELL_SECTIONS:
            cells = _read_cells(cursor, words, version)
            before_polys += cells if key in ("VERTICES", "LINES") else 0
            if key == "CELLS":
                n_cells = cells
        elif key == "CELL_TYPES":
            _words(cursor, words, 2, key)
            n_types = _int(cursor, words[1], key)
            if n_cells is not None and n_types != n_cells:
                raise cursor.fail(f"corrupt: CELL_TYPES has {n_types} values for {n_cells} cells")
            cursor.skip(n_types, "int", key)
            n_cells = None
        elif key in ("POINT_DATA", "CELL_DATA"):
            _words(cursor, words, 2, key)
            section, section_count = key, _int(cursor, words[1], key)
            if key == "POINT_DATA" and points is not None and section_count != len(points):
                raise cursor.fail(f"POINT_DATA has {section_count} values for {len(points)} points")
        elif key == "FIELD" and section is None:
            field_data.update(_read_field(cursor, words, None, "dataset"))
        elif key == "METADATA":
            cursor.skip_block()
        elif section is not None:
            what = "particles" if section == "POINT_DATA" else "cells"
            found = _read_attribute(cursor, words, section_count, what)
            found = [found] if isinstance(found, tuple) else (found or [])
            for name, values in found:
                (point_data if section == "POINT_DATA" else cell_data).setdefault(name, values)
        else:
            raise cursor.fail(f"corrupt: unknown section {words[0][:30]!r}")
    if points is None:
        raise cursor.fail("truncated or corrupt: no POINTS section")
    if n_cells:
        raise cursor.fail(f"truncated: CELLS lists {n_cells} cells but CELL_TYPES is missing")
    parsed = {
        "points": points,
        "point_data": point_data,
        "field_data": field_data,
        "version": version,
        "dataset": dataset,
    }
    if polygons:
        parsed["polygons"] = polys
        n_polys = 0 if polys is None else len(polys[0]) - 1
        if polys is not None and not np.all((polys[1] >= 0) & (polys[1] < len(points))):
            raise cursor.fail("corrupt: polygons refer to missing points")
        parsed["polygon_data"] = {
            name: values[before_polys : before_polys + n_polys]
            for name, values in cell_data.items()
        }
    return parsed


def read(path: str | os.PathLike, particles: str = "fluid", **_) -> ParticleFrame:
    """Read a legacy VTK particle file.

    Parameters
    ----------
    path : str or os.PathLike
        A ``.vtk`` file (ASCII or BINARY, POLYDATA or UNSTRUCTURED_GRID).
    particles : {"fluid", "boundary", "fixed", "moving", "floating", "all"}
        Applied through a DualSPHysics ``Type`` array when the file has one
        (see the module notes); ignored otherwise.

    Returns
    -------
    ParticleFrame
        Points as positions; the array named ``Vel`` (or ``velocity``,
        ``Velocity``, ``vel``, ``v``) with three components as velocity; every
        other point array in ``arrays`` under its own name. ``time`` comes from
        a dataset ``TIME`` field when there is one (PartVTK files have none).

    Raises
    ------
    InputError
        When the file is truncated, corrupt, unsupported, has arrays whose
        length does not match the points, or the selection is empty.

    Examples
    --------
    >>> frame = read("dambreak_v54/particles/PartFluid_0010.vtk")  # doctest: +SKIP
    >>> len(frame), sorted(frame.arrays)  # doctest: +SKIP
    (9600, ['Idp', 'Mass', 'Press', 'Rhop', 'Type'])
    """
    path = os.fspath(path)
    parsed = parse(path)
    arrays = dict(parsed["point_data"])
    velocity = None
    for name in VELOCITY_NAMES:
        candidate = arrays.get(name)
        if candidate is not None and candidate.ndim == 2 and candidate.shape[1] == 3:
            velocity = arrays.pop(name)
            break
    time = None
    stamp = parsed["field_data"].get("TIME")
    if stamp is not None and stamp.size == 1:
        time = float(stamp.reshape(-1)[0])
    frame = ParticleFrame(
        positions=parsed["points"],
        velocity=velocity,
        arrays=arrays,
        time=time,
        source=path,
    )
    kinds = arrays.get("Type")
    if kinds is not None and kinds.ndim == 1:
        keep = type_mask(path, kinds, particles)
        if keep is not None:
            frame = frame.select(keep)
    return frame
