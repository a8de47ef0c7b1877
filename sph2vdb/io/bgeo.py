"""Reader for Houdini's classic binary geometry, BGEO version 5, as SPlisHSPlasH writes it.

Layout (all big endian), as used by the files read here:

- magic ``Bgeo``, the character ``V``, int32 version (5);
- int32 counts: points, primitives, point groups, primitive groups, point
  attributes, vertex attributes, primitive attributes, detail attributes;
- the point attribute dictionary: for each attribute a uint16 name length and
  the name, a uint16 size (values per point), an int32 type (0 float, 1 int,
  5 vector) and then ``size`` default values;
- one record per point: x, y, z, w as float32, then each attribute's values
  in dictionary order (4 bytes each);
- (primitives and detail attributes, which point clouds do not have;)
- the end marker bytes ``00 ff``.

Only what the real SPlisHSPlasH files show is supported: point clouds with
float, int and vector point attributes.  Files with primitives, groups, vertex,
primitive or detail attributes (e.g. Houdini particle-system primitives), or
with string/index attributes, raise :class:`~sph2vdb.errors.InputError`, as do
the newer JSON-based ``.bgeo`` (binary or ascii JSON) and Blosc-compressed
``.bgeo.sc`` files.  The file may be gzip-compressed (SPlisHSPlasH always does)
or plain.
"""

from __future__ import annotations

import gzip
import os
import zlib

import numpy as np

from ..errors import InputError
from ..frame import ParticleFrame

VELOCITY_NAMES = ("velocity", "Velocity", "v", "vel", "Vel")

_FLOAT, _INT, _VECTOR = 0, 1, 5
_VALUE_DTYPE = {_FLOAT: ">f4", _INT: ">i4", _VECTOR: ">f4"}
_UNSUPPORTED_TYPES = {2: "string", 4: "index (string table)"}
_END = b"\x00\xff"


def read(path: str | os.PathLike, particles: str = "fluid", **_) -> ParticleFrame:
    """Read the points and point attributes of a classic BGEO (V5) file.

    Parameters
    ----------
    path : str or os.PathLike
        A ``.bgeo`` or ``.bgeo.gz`` file (gzip'd or not).
    particles : str
        Accepted for the common reader interface and ignored.

    Returns
    -------
    ParticleFrame
        Positions are the points' x, y, z (the homogeneous w is kept as array
        ``Pw`` only when it is not 1 everywhere).  A 3-value float attribute
        named ``velocity``/``v``/``vel`` becomes ``frame.velocity``; other
        attributes go to ``frame.arrays`` (float32 or int32, shape (N,) or
        (N, size)).

    Raises
    ------
    InputError
        For another BGEO flavour, a damaged gzip stream, or a file whose size
        does not match its header (truncated or with trailing bytes).
    """
    path = os.fspath(path)
    data = _load(path)
    parser = _Parser(path, data)
    (
        n_points,
        n_prims,
        n_point_groups,
        n_prim_groups,
        n_point_attrs,
        n_vertex_attrs,
        n_prim_attrs,
        n_detail_attrs,
    ) = parser.header()
    extras = {
        "primitives": n_prims,
        "groups": n_point_groups + n_prim_groups,
        "vertex attributes": n_vertex_attrs,
        "primitive attributes": n_prim_attrs,
        "detail attributes": n_detail_attrs,
    }
    present = ", ".join(f"{count} {what}" for what, count in extras.items() if count)
    if present:
        raise InputError(path, f"BGEO with {present} is not supported (only point clouds)")
    point_attrs = parser.dictionary(n_point_attrs)
    fields = [("P", ">f4", (4,))] + [(a.name, _VALUE_DTYPE[a.kind], (a.size,)) for a in point_attrs]
    points = parser.records(np.dtype(fields), n_points, "point data")
    parser.finish()

    positions = points["P"][:, :3]
    arrays = {}
    w = points["P"][:, 3]
    if not np.all(w == 1.0):
        arrays["Pw"] = w.astype(np.float32)
    velocity = None
    for attr in point_attrs:
        values = _native(points[attr.name])
        if velocity is None and attr.name in VELOCITY_NAMES and attr.size == 3 and attr.is_float:
            velocity = values
        else:
            arrays[attr.name] = values[:, 0] if attr.size == 1 else values
    meta = {"format": "BGEO V5"}
    return ParticleFrame(
        positions=positions, velocity=velocity, arrays=arrays, source=path, meta=meta
    )


def _load(path):
    """Return the uncompressed bytes, telling the other BGEO flavours apart by their first bytes."""
    with open(path, "rb") as f:
        data = f.read()
    if data[:2] == b"\x1f\x8b":
        try:
            data = gzip.decompress(data)
        except (OSError, EOFError, zlib.error) as exc:
            raise InputError(path, f"damaged or truncated gzip stream ({exc})") from None
    if data[:4] == b"Bgeo":
        return data
    if data[:4] == b"\x7fNSJ":
        problem = "a binary-JSON BGEO (Houdini 12+ format); only classic BGEO V5 is supported"
    elif data.lstrip()[:1] == b"[":
        problem = "a JSON (ascii) Houdini geometry file; only classic BGEO V5 is supported"
    elif data[:9] == b"PGEOMETRY":
        problem = "an ascii classic Houdini .geo file; only binary BGEO V5 is supported"
    else:
        problem = (
            "not a classic BGEO file (no 'Bgeo' magic; Blosc-compressed .bgeo.sc is not supported)"
        )
    raise InputError(path, problem)


class _Attribute:
    """One entry of an attribute dictionary."""

    def __init__(self, name: str, size: int, kind: int):
        self.name = name
        self.size = size
        self.kind = kind

    @property
    def is_float(self) -> bool:
        return self.kind in (_FLOAT, _VECTOR)


class _Parser:
    """Sequential big-endian reads over the uncompressed file, with bounds checks."""

    def __init__(self, path: str, data: bytes):
        self.path = path
        self.data = data
        self.pos = 0

    def _take(self, nbytes: int, what: str) -> bytes:
        end = self.pos + nbytes
        if end > len(self.data):
            raise InputError(
                self.path,
                f"truncated in the {what} (needs {end} bytes, file has {len(self.data)})",
            )
        chunk = self.data[self.pos : end]
        self.pos = end
        return chunk

    def _ints(self, count: int, dtype: str, what: str) -> list[int]:
        raw = self._take(count * np.dtype(dtype).itemsize, what)
        return [int(x) for x in np.frombuffer(raw, dtype)]

    def _string(self, what: str) -> str:
        (length,) = self._ints(1, ">u2", what)
        return self._take(length, what).decode("utf-8", "replace")

    def header(self) -> list[int]:
        """Check magic and version; return the eight counts."""
        self._take(4, "header")  # 'Bgeo', already checked
        if self._take(1, "header") != b"V":
            raise InputError(self.path, "BGEO header lacks the 'V' version marker")
        (version,) = self._ints(1, ">i4", "header")
        if version != 5:
            raise InputError(self.path, f"BGEO version {version} is not supported (only 5)")
        counts = self._ints(8, ">i4", "header")
        if min(counts) < 0:
            raise InputError(self.path, f"BGEO header has negative counts {counts}")
        return counts

    def dictionary(self, count: int) -> list[_Attribute]:
        """Read ``count`` attribute definitions."""
        attrs = []
        for _ in range(count):
            name = self._string("attribute dictionary")
            (size,) = self._ints(1, ">u2", "attribute dictionary")
            (kind,) = self._ints(1, ">i4", "attribute dictionary")
            if kind in _UNSUPPORTED_TYPES:
                raise InputError(
                    self.path,
                    f"attribute {name!r} has unsupported type {_UNSUPPORTED_TYPES[kind]}",
                )
            if kind not in _VALUE_DTYPE:
                raise InputError(self.path, f"attribute {name!r} has unknown BGEO type {kind}")
            self._take(4 * size, "attribute defaults")
            if size < 1:
                raise InputError(self.path, f"attribute {name!r} has size {size}")
            if name == "P" or any(a.name == name for a in attrs):
                raise InputError(self.path, f"attribute name {name!r} repeats")
            attrs.append(_Attribute(name, size, kind))
        return attrs

    def records(self, dtype: np.dtype, count: int, what: str) -> np.ndarray:
        """Read ``count`` fixed-size records."""
        return np.frombuffer(self._take(dtype.itemsize * count, what), dtype, count)

    def finish(self) -> None:
        """Require the end marker and nothing after it."""
        rest = self.data[self.pos :]
        if rest != _END:
            if len(rest) < len(_END):
                raise InputError(self.path, "truncated: the BGEO end marker is missing")
            raise InputError(
                self.path,
                f"{len(rest)} bytes after the point data where the 2-byte end marker "
                "should be (header counts do not match the data)",
            )


def _native(values: np.ndarray) -> np.ndarray:
    """Return a contiguous copy in native byte order."""
    return np.ascontiguousarray(values.astype(values.dtype.newbyteorder("=")))
