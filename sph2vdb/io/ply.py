"""PLY point clouds: a reader for any PLY with a vertex element, and a binary writer.

The reader handles ``ascii``, ``binary_little_endian`` and ``binary_big_endian``
files with any number of elements (faces and other elements are walked over, so
the file's size can be checked, but not returned) and list properties, which are
skipped.  The writer makes vertex-only binary little-endian files with the
property types Blender's importer understands (``float``, ``uchar``, ``int``,
``uint``).
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..frame import ParticleFrame
from ..output_layout import write_bytes

# PLY type names (both the original and the sized spellings) -> numpy codes.
_TYPES = {
    "char": "i1",
    "int8": "i1",
    "uchar": "u1",
    "uint8": "u1",
    "short": "i2",
    "int16": "i2",
    "ushort": "u2",
    "uint16": "u2",
    "int": "i4",
    "int32": "i4",
    "uint": "u4",
    "uint32": "u4",
    "float": "f4",
    "float32": "f4",
    "double": "f8",
    "float64": "f8",
}
_FORMATS = {"ascii": None, "binary_little_endian": "<", "binary_big_endian": ">"}
_VELOCITY_SETS = (("vx", "vy", "vz"), ("velocity_x", "velocity_y", "velocity_z"))


@dataclass
class _Property:
    name: str
    code: str  # numpy code of the value (of the items, for a list)
    count_code: str | None = None  # numpy code of a list's length, None for scalars


@dataclass
class _Element:
    name: str
    count: int
    properties: list[_Property]

    @property
    def has_lists(self) -> bool:
        return any(p.count_code for p in self.properties)


def read(path: str | os.PathLike, particles: str = "fluid", **_) -> ParticleFrame:
    """Read the vertex element of a PLY file as particles.

    Parameters
    ----------
    path : str or os.PathLike
        The PLY file.
    particles : str
        Accepted for the common reader interface and ignored.

    Returns
    -------
    ParticleFrame
        Positions from ``x``, ``y``, ``z``; velocity from ``vx``, ``vy``, ``vz``
        (or ``velocity_x/_y/_z``) when all three exist; every other scalar
        vertex property in ``frame.arrays`` under its own name and type (normals
        ``nx``... stay there too).  ``frame.meta["comments"]`` holds the header's
        comment lines.

    Raises
    ------
    InputError
        For a malformed header, no vertex element or no x/y/z, or a body whose
        size or number of values does not match the header.
    """
    path = os.fspath(path)
    with open(path, "rb") as f:
        data = f.read()
    fmt, elements, comments, body = _parse_header(path, data)
    order = _FORMATS[fmt]
    if order is None:
        columns = _read_ascii(path, data[body:], elements)
    else:
        columns = _read_binary(path, data, body, elements, order)

    missing = [axis for axis in "xyz" if axis not in columns]
    if missing:
        raise InputError(path, f"vertex element has no {', '.join(missing)} property")
    positions = np.stack([columns.pop(axis) for axis in "xyz"], axis=1)
    velocity = None
    for names in _VELOCITY_SETS:
        if all(n in columns for n in names):
            velocity = np.stack([columns.pop(n) for n in names], axis=1)
            break
    return ParticleFrame(
        positions=positions,
        velocity=velocity,
        arrays=columns,
        source=path,
        meta={"format": f"PLY {fmt}", "comments": comments},
    )


def _parse_header(path, data):
    """Return (format, elements, comments, offset of the body)."""
    if not data.startswith(b"ply"):
        raise InputError(path, "not a PLY file (does not start with 'ply')")
    end = data.find(b"end_header")
    if end < 0:
        raise InputError(path, "PLY header has no end_header line (truncated?)")
    newline = data.find(b"\n", end)
    if newline < 0:
        raise InputError(path, "PLY header is not terminated by a newline (truncated?)")
    lines = data[:end].decode("ascii", "replace").splitlines()[1:]
    fmt = None
    elements: list[_Element] = []
    comments = []
    for number, line in enumerate(lines, start=2):
        words = line.split()
        if not words or words[0] == "obj_info":
            continue
        if words[0] == "comment":
            comments.append(line.strip()[len("comment") :].strip())
        elif words[0] == "format" and len(words) == 3:
            if words[1] not in _FORMATS:
                raise InputError(path, f"unknown PLY format {words[1]!r}")
            fmt = words[1]
        elif words[0] == "element" and len(words) == 3 and words[2].isdigit():
            elements.append(_Element(words[1], int(words[2]), []))
        elif words[0] == "property" and elements:
            prop = _parse_property(path, words, number)
            if any(p.name == prop.name for p in elements[-1].properties):
                raise InputError(path, f"PLY header line {number}: property {prop.name!r} repeats")
            elements[-1].properties.append(prop)
        else:
            raise InputError(path, f"PLY header line {number} not understood: {line.strip()!r}")
    if fmt is None:
        raise InputError(path, "PLY header has no format line")
    if not any(e.name == "vertex" for e in elements):
        raise InputError(path, "PLY file has no vertex element")
    return fmt, elements, comments, newline + 1


def _parse_property(path, words, number):
    if len(words) == 3 and words[1] in _TYPES:
        return _Property(words[2], _TYPES[words[1]])
    if len(words) == 5 and words[1] == "list" and words[2] in _TYPES and words[3] in _TYPES:
        if _TYPES[words[2]][0] == "f":
            raise InputError(path, f"PLY header line {number}: list length type must be an integer")
        return _Property(words[4], _TYPES[words[3]], _TYPES[words[2]])
    raise InputError(path, f"PLY header line {number}: bad property {' '.join(words[1:])!r}")


def _read_binary(path, data, offset, elements, order):
    """Walk every element; return the vertex element's scalar properties."""
    vertex = None
    for element in elements:
        if element.has_lists:
            values, offset = _binary_with_lists(path, data, offset, element, order)
        else:
            dtype = np.dtype([(p.name, order + p.code) for p in element.properties])
            end = offset + dtype.itemsize * element.count
            if end > len(data):
                raise _truncated(path, element, len(data) - offset, end - offset)
            values = np.frombuffer(data, dtype, element.count, offset)
            offset = end
        if element.name == "vertex" and vertex is None:
            vertex = {
                p.name: _native(values[p.name]) for p in element.properties if not p.count_code
            }
    if offset != len(data):
        raise InputError(
            path,
            f"{len(data) - offset} bytes after the last element (the header's counts "
            "do not match the data)",
        )
    return vertex


def _binary_with_lists(path, data, offset, element, order):
    """Read an element with list properties; return (record array, new offset).

    Most files (triangle or quad meshes) use one list length throughout, so the
    records are first tried with the first item's lengths as a fixed layout;
    only when that check fails are the items walked one by one.
    """
    if element.count == 0:
        return _walk_items(path, data, offset, element, order)
    lengths = []
    pos = offset
    for p in element.properties:  # lengths of the first item
        if p.count_code:
            count_dtype = np.dtype(order + p.count_code)
            if pos + count_dtype.itemsize > len(data):
                raise _truncated(path, element, len(data) - offset, None)
            n = int(np.frombuffer(data, count_dtype, 1, pos)[0])
            lengths.append(n)
            pos += count_dtype.itemsize + n * np.dtype(p.code).itemsize
        else:
            pos += np.dtype(p.code).itemsize
    fields = []
    list_lengths = iter(lengths)
    for p in element.properties:
        if p.count_code:
            fields.append((p.name + "#count", order + p.count_code))
            fields.append((p.name, order + p.code, (next(list_lengths),)))
        else:
            fields.append((p.name, order + p.code))
    dtype = np.dtype(fields)
    end = offset + dtype.itemsize * element.count
    if end <= len(data):
        records = np.frombuffer(data, dtype, element.count, offset)
        listed = [p for p in element.properties if p.count_code]
        if all(
            np.all(records[p.name + "#count"] == n) for p, n in zip(listed, lengths, strict=True)
        ):
            return records, end
    return _walk_items(path, data, offset, element, order)


def _walk_items(path, data, offset, element, order):
    """Read items of varying list lengths one at a time (slow, but rare for particles)."""
    scalars = [p for p in element.properties if not p.count_code]
    out = np.zeros(element.count, np.dtype([(p.name, p.code) for p in scalars]))
    pos = offset
    for i in range(element.count):
        for p in element.properties:
            code = p.count_code or p.code
            size = np.dtype(code).itemsize
            if pos + size > len(data):
                raise _truncated(path, element, len(data) - offset, None)
            value = np.frombuffer(data, np.dtype(order + code), 1, pos)[0]
            pos += size
            if p.count_code:
                pos += int(value) * np.dtype(p.code).itemsize
                if pos > len(data):
                    raise _truncated(path, element, len(data) - offset, None)
            else:
                out[p.name][i] = value
    return out, pos


def _read_ascii(path, body, elements):
    """Walk the whitespace-separated values; return the vertex element's scalar properties."""
    tokens = body.split()
    pos = 0
    vertex = None
    for element in elements:
        wanted = element.name == "vertex" and vertex is None
        scalars = [p for p in element.properties if not p.count_code]
        if not element.has_lists:
            end = pos + len(scalars) * element.count
            if end > len(tokens):
                raise _too_few_values(path, element)
            table = np.array(tokens[pos:end]).reshape(element.count, len(scalars))
            pos = end
        else:
            rows = []
            for _ in range(element.count):
                row = []
                for p in element.properties:
                    if pos >= len(tokens):
                        raise _too_few_values(path, element)
                    if p.count_code:
                        pos += 1 + _ascii_int(path, tokens[pos])
                    else:
                        row.append(tokens[pos])
                        pos += 1
                if wanted:
                    rows.append(row)
            if pos > len(tokens):
                raise _too_few_values(path, element)
            table = np.array(rows).reshape(len(rows), len(scalars)) if wanted else None
        if wanted:
            vertex = {p.name: _ascii_column(path, table[:, j], p) for j, p in enumerate(scalars)}
    if pos != len(tokens):
        raise InputError(
            path,
            f"{len(tokens) - pos} values after the last element (the header's counts "
            "do not match the data)",
        )
    return vertex


def _ascii_column(path, column, prop):
    """Convert one column of byte-string tokens to the property's type."""
    wide = np.float64 if prop.code[0] == "f" else np.int64
    try:
        return column.astype(wide).astype(prop.code)
    except (ValueError, OverflowError):
        raise InputError(
            path, f"property {prop.name!r} holds a value that is not a number"
        ) from None


def _ascii_int(path, token):
    try:
        return int(token)
    except ValueError:
        raise InputError(path, f"list length {token!r} is not an integer") from None


def _truncated(path, element, have, need):
    detail = f" ({have} bytes left, {need} needed)" if need is not None else ""
    return InputError(path, f"truncated in element {element.name!r}{detail}")


def _too_few_values(path, element):
    return InputError(path, f"truncated: too few values for element {element.name!r}")


def _native(values):
    return np.ascontiguousarray(values.astype(values.dtype.newbyteorder("=")))


# ---------------------------------------------------------------- writing

_WRITE_TYPES = {"f4": "float", "u1": "uchar", "i4": "int", "u4": "uint"}


def write_ply(path: str | os.PathLike, columns: dict, *, comments=()) -> str:
    """Write a vertex-only binary little-endian PLY file, atomically.

    Parameters
    ----------
    path : str or os.PathLike
        Where to write.  The data goes to a temporary file in the same folder
        that then replaces ``path``, so readers never see a half-written file.
    columns : dict of str to 1-D array
        One vertex property per entry, all the same length, written in the
        dict's order; ``x``, ``y`` and ``z`` are required.  float32 is written
        as ``float``, uint8 and bool as ``uchar``, int32 as ``int`` and uint32 as
        ``uint``.  float64 is narrowed to ``float``; other integer types become
        ``int`` (or ``uint`` if unsigned) when their values fit.
    comments : sequence of str
        Header comment lines (one line each).

    Returns
    -------
    str
        The path written.

    Raises
    ------
    ValueError
        For missing x/y/z, arrays that are not 1-D or differ in length, bad
        names or comments, or values that do not fit their PLY type.
    OutputError
        When the file cannot be written.

    Examples
    --------
    >>> write_ply("foam.ply", {"x": x, "y": y, "z": z, "type": kind})  # doctest: +SKIP
    """
    path = os.fspath(path)
    table = _vertex_table(columns)
    header = ["ply", "format binary_little_endian 1.0"]
    for comment in comments:
        if "\n" in comment or "\r" in comment:
            raise ValueError(f"PLY comment must be one line: {comment!r}")
        header.append(f"comment {comment}".rstrip())
    header.append(f"element vertex {len(table)}")
    for name in table.dtype.names:
        header.append(f"property {_WRITE_TYPES[table.dtype[name].str[1:]]} {name}")
    header.append("end_header")
    payload = ("\n".join(header) + "\n").encode("ascii") + table.tobytes()
    write_bytes(path, payload)
    return path


def _vertex_table(columns):
    """Pack the columns into one little-endian record array in PLY types."""
    missing = [axis for axis in "xyz" if axis not in columns]
    if missing:
        raise ValueError(f"write_ply needs columns x, y and z (missing {', '.join(missing)})")
    arrays = {}
    for name, values in columns.items():
        if not name or not name.isascii() or any(c.isspace() for c in name):
            raise ValueError(f"PLY property name {name!r} must be ASCII without spaces")
        values = np.asarray(values)
        if values.ndim != 1:
            raise ValueError(f"column {name!r} must be 1-D, not shape {values.shape}")
        arrays[name] = _to_ply_type(name, values)
    lengths = {len(v) for v in arrays.values()}
    if len(lengths) != 1:
        sizes = ", ".join(f"{k}={len(v)}" for k, v in arrays.items())
        raise ValueError(f"columns differ in length ({sizes})")
    table = np.empty(lengths.pop(), np.dtype([(k, v.dtype) for k, v in arrays.items()]))
    for name, values in arrays.items():
        table[name] = values
    return table


def _to_ply_type(name, values):
    kind = values.dtype.kind
    if kind == "f":
        return values.astype("<f4")
    if kind == "b" or values.dtype == np.uint8:
        return values.astype("u1")
    if kind in "iu":
        target = np.dtype("<u4") if kind == "u" else np.dtype("<i4")
        info = np.iinfo(target)
        if values.size and (values.min() < info.min or values.max() > info.max):
            raise ValueError(f"column {name!r} has values outside the range of {target}")
        return values.astype(target)
    raise ValueError(f"column {name!r} has dtype {values.dtype}, which PLY cannot hold")
