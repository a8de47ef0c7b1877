"""Reader for XML VTK particle files: ``.vtp`` (PolyData) and ``.vtu`` (UnstructuredGrid).

The XML layout is parsed here directly rather than through VTK's readers, because
those print errors and carry on, returning empty or partial data for truncated
files.  Decoding every array ourselves lets each size and byte range be checked,
so a damaged file raises :class:`~sph2vdb.errors.InputError` instead.

Supported: ``ascii``, inline ``binary`` (base64) and ``appended`` (raw or base64)
arrays; ``UInt32``/``UInt64`` block headers; little and big endian; zlib and
LZMA compression; all integer and float array types.  Only the points and the
point data are used; cells are ignored, since particles need none.
"""

from __future__ import annotations

import base64
import binascii
import lzma
import os
import re
import xml.etree.ElementTree as ET
import zlib

import numpy as np

from ..errors import InputError
from ..frame import ParticleFrame

VELOCITY_NAMES = ("velocity", "Velocity", "vel", "Vel", "v")
TIME_NAMES = ("TimeValue", "TIME", "Time", "time")

_TYPES = {
    "Int8": "i1",
    "UInt8": "u1",
    "Int16": "i2",
    "UInt16": "u2",
    "Int32": "i4",
    "UInt32": "u4",
    "Int64": "i8",
    "UInt64": "u8",
    "Float32": "f4",
    "Float64": "f8",
}

_DECOMPRESSORS = {
    "vtkZLibDataCompressor": zlib.decompress,
    "vtkLZMADataCompressor": lzma.decompress,
}

# What may follow the appended block; anything else means the file was cut short.
_APPENDED_TAIL = re.compile(rb"</AppendedData>\s*</VTKFile>\s*$")


def read(path: str | os.PathLike, particles: str = "fluid", **_) -> ParticleFrame:
    """Read the points and point data of a ``.vtp`` or ``.vtu`` file.

    Parameters
    ----------
    path : str or os.PathLike
        The XML VTK file.
    particles : str
        Accepted for the common reader interface and ignored (these files hold
        one kind of particle).

    Returns
    -------
    ParticleFrame
        Positions as float32; a 3-component array named ``velocity``,
        ``Velocity``, ``vel``, ``Vel`` or ``v`` becomes ``frame.velocity``; every
        other point array goes to ``frame.arrays`` under its own name, in the
        file's dtype, shape (N,) or (N, components).  A one-value field array
        named ``TimeValue`` (or ``TIME``/``Time``/``time``) sets ``frame.time``.

    Raises
    ------
    InputError
        When the file is truncated, its XML is malformed, a compressed block does
        not decompress, or any array holds other than one value per point.
    """
    path = os.fspath(path)
    with open(path, "rb") as f:
        data = f.read()
    xml_text, appended = _split_appended(path, data)
    try:
        root = ET.fromstring(xml_text)
    except ET.ParseError as exc:
        raise InputError(path, f"malformed or truncated XML ({exc})") from None
    if root.tag != "VTKFile":
        raise InputError(path, f"not a VTK XML file (root element <{root.tag}>)")
    kind = root.get("type")
    if kind not in ("PolyData", "UnstructuredGrid"):
        raise InputError(
            path, f"VTK XML type {kind!r} is not supported (PolyData or UnstructuredGrid)"
        )
    dataset = root.find(kind)
    if dataset is None:
        raise InputError(path, f"no <{kind}> element")
    decoder = _Decoder(path, root, appended)
    pieces = dataset.findall("Piece")
    if not pieces:
        raise InputError(path, "no <Piece> element")

    positions, columns = _read_pieces(path, decoder, pieces)
    velocity = None
    for name in VELOCITY_NAMES:
        values = columns.get(name)
        if values is not None and values.ndim == 2 and values.shape[1] == 3:
            velocity = columns.pop(name)
            break
    return ParticleFrame(
        positions=positions,
        velocity=velocity,
        arrays=columns,
        time=_read_time(decoder, dataset),
        source=path,
        meta={"format": f"VTK XML {kind}"},
    )


def _read_pieces(path, decoder, pieces):
    """Decode points and point data of every piece and join the pieces."""
    all_points = []
    all_columns = []
    for piece in pieces:
        n = _int_attribute(path, piece, "NumberOfPoints")
        points = piece.find("Points/DataArray")
        if points is None:
            if n:
                raise InputError(path, "a piece has points but no <Points> array")
            all_points.append(np.zeros((0, 3), np.float32))
        else:
            all_points.append(decoder.decode(points, n, expected_components=3))
        columns = {}
        point_data = piece.find("PointData")
        for element in [] if point_data is None else point_data.findall("DataArray"):
            name = element.get("Name")
            if not name:
                raise InputError(path, "a point data array has no Name")
            if element.get("type") not in _TYPES:
                continue  # string or bit arrays carry nothing a volume can use
            columns[name] = decoder.decode(element, n)
        all_columns.append(columns)

    names = list(all_columns[0])
    if any(list(c) != names for c in all_columns[1:]):
        raise InputError(path, "the pieces hold different point arrays")
    if len(pieces) == 1:
        return all_points[0], all_columns[0]
    joined = {name: np.concatenate([c[name] for c in all_columns]) for name in names}
    return np.concatenate(all_points), joined


def _read_time(decoder, dataset):
    """Return the time stored as a one-value field array, if there is one."""
    field_data = dataset.find("FieldData")
    if field_data is None:
        return None
    for element in field_data.findall("DataArray"):
        if element.get("Name") in TIME_NAMES and element.get("type", "").startswith("Float"):
            tuples = _int_attribute(decoder.path, element, "NumberOfTuples", default=1)
            if tuples == 1:
                return float(decoder.decode(element, 1).reshape(-1)[0])
    return None


def _split_appended(path, data):
    """Split a file into parseable XML text and its appended block (or None).

    Raw appended data is not valid XML, so the XML part is cut just before the
    ``<AppendedData>`` element and closed by hand.
    """
    start = data.find(b"<AppendedData")
    if start < 0:
        return data, None
    tag_end = data.find(b">", start)
    if tag_end < 0:
        raise InputError(path, "truncated inside the <AppendedData> tag")
    tag = data[start : tag_end + 1].decode("latin-1")
    match = re.search(r'encoding\s*=\s*"([^"]*)"', tag)
    encoding = match.group(1) if match else "raw"
    if encoding not in ("raw", "base64"):
        raise InputError(path, f"appended data encoding {encoding!r} is not supported")
    marker = data.find(b"_", tag_end)
    if marker < 0 or data[tag_end + 1 : marker].strip():
        raise InputError(path, "appended data does not start with '_'")
    tail = _APPENDED_TAIL.search(data, marker + 1)
    if tail is None:
        raise InputError(path, "truncated: no closing </AppendedData></VTKFile> after the data")
    xml_text = data[:start] + b"</VTKFile>"
    return xml_text, _Appended(encoding, data[marker + 1 : tail.start()])


class _Appended:
    """The bytes after ``_`` in ``<AppendedData>``, with their encoding."""

    def __init__(self, encoding: str, block: bytes):
        self.encoding = encoding
        self.block = block


class _Decoder:
    """Decode ``<DataArray>`` elements with the file's byte order, header type and compressor."""

    def __init__(self, path: str, root: ET.Element, appended: _Appended | None):
        self.path = path
        self.appended = appended
        order = root.get("byte_order", "LittleEndian")
        if order not in ("LittleEndian", "BigEndian"):
            raise InputError(path, f"unknown byte_order {order!r}")
        self.order = "<" if order == "LittleEndian" else ">"
        header_type = root.get("header_type", "UInt32")
        if header_type not in ("UInt32", "UInt64"):
            raise InputError(path, f"unknown header_type {header_type!r}")
        self.header_dtype = np.dtype(self.order + ("u4" if header_type == "UInt32" else "u8"))
        compressor = root.get("compressor")
        if compressor and compressor not in _DECOMPRESSORS:
            raise InputError(path, f"compressor {compressor!r} is not supported (zlib or LZMA)")
        self.decompress = _DECOMPRESSORS.get(compressor) if compressor else None

    def decode(self, element: ET.Element, n: int, expected_components: int | None = None):
        """Return an array's values, shape (n,) or (n, components), in native byte order."""
        name = element.get("Name", "?")
        type_name = element.get("type")
        if type_name not in _TYPES:
            raise InputError(self.path, f"array {name!r} has unsupported type {type_name!r}")
        dtype = np.dtype(self.order + _TYPES[type_name])
        components = _int_attribute(self.path, element, "NumberOfComponents", default=1)
        if expected_components is not None and components != expected_components:
            raise InputError(
                self.path,
                f"array {name!r} has {components} components, expected {expected_components}",
            )
        if components < 1:
            raise InputError(self.path, f"array {name!r} has {components} components")
        fmt = element.get("format", "ascii")
        if fmt == "ascii":
            values = self._ascii(element, name, dtype)
        elif fmt == "binary":
            text = re.sub(rb"\s+", b"", (element.text or "").encode("ascii", "replace"))
            values = self._binary(text, 0, name, dtype, base64_encoded=True)
        elif fmt == "appended":
            values = self._appended(element, name, dtype)
        else:
            raise InputError(self.path, f"array {name!r} has unknown format {fmt!r}")
        count = n * components
        if values.size != count:
            raise InputError(
                self.path,
                f"array {name!r} holds {values.size} values, expected {count} "
                f"({n} points x {components})",
            )
        values = values.astype(dtype.newbyteorder("="), copy=False)
        return values.reshape(n, components) if components > 1 else values

    def _ascii(self, element, name, dtype):
        tokens = (element.text or "").split()
        try:
            wide = np.float64 if dtype.kind == "f" else np.int64
            return np.array(tokens, dtype=wide).astype(dtype)
        except (ValueError, OverflowError):
            raise InputError(self.path, f"array {name!r} holds text that is not a number") from None

    def _appended(self, element, name, dtype):
        if self.appended is None:
            raise InputError(
                self.path, f"array {name!r} is appended but there is no <AppendedData>"
            )
        offset = _int_attribute(self.path, element, "offset")
        encoded = self.appended.encoding == "base64"
        return self._binary(self.appended.block, offset, name, dtype, base64_encoded=encoded)

    def _binary(self, stream: bytes, offset: int, name: str, dtype, *, base64_encoded: bool):
        """Decode one block (size header, then data) that starts at ``offset`` of ``stream``."""
        take = self._base64_take if base64_encoded else self._raw_take
        word = self.header_dtype.itemsize
        if self.decompress is None:
            # [nbytes] then the data; base64 encodes both as one run, so decode them together.
            nbytes = int(np.frombuffer(take(stream, offset, word, name)[0], self.header_dtype)[0])
            raw = take(stream, offset, word + nbytes, name)[0][word:]
        else:
            # [nblocks, block size, last block size, compressed sizes...], then the
            # blocks; base64 encodes the header and the blocks as separate runs.
            first = np.frombuffer(take(stream, offset, 3 * word, name)[0], self.header_dtype)
            nblocks, block_size, last_size = (int(x) for x in first)
            head, used = take(stream, offset, (3 + nblocks) * word, name)
            sizes = np.frombuffer(head, self.header_dtype)[3:].astype(np.int64)
            packed = take(stream, offset + used, int(sizes.sum()), name)[0]
            raw = self._inflate(packed, sizes, nblocks, block_size, last_size, name)
        if len(raw) % dtype.itemsize:
            raise InputError(self.path, f"array {name!r} has {len(raw)} bytes, not whole values")
        return np.frombuffer(raw, dtype)

    def _raw_take(self, stream, start, nbytes, name):
        """Return ``nbytes`` raw bytes at ``start`` and the length of stream they used."""
        if start + nbytes > len(stream):
            raise InputError(self.path, f"array {name!r} runs past the end of the data (truncated)")
        return stream[start : start + nbytes], nbytes

    def _base64_take(self, stream, start, nbytes, name):
        """Return the first ``nbytes`` decoded from the base64 text at ``start``, and its length."""
        nchars = 4 * -(-nbytes // 3)
        text = stream[start : start + nchars]
        if len(text) < nchars:
            raise InputError(self.path, f"array {name!r} runs past the end of the data (truncated)")
        try:
            raw = base64.b64decode(text, validate=True)
        except (binascii.Error, ValueError) as exc:
            raise InputError(self.path, f"array {name!r}: invalid base64 ({exc})") from None
        if len(raw) < nbytes:
            raise InputError(self.path, f"array {name!r}: base64 data is cut short")
        return raw[:nbytes], nchars

    def _inflate(self, packed, sizes, nblocks, block_size, last_size, name):
        """Decompress the blocks of one array and check each one's size."""
        out = []
        pos = 0
        for i, size in enumerate(sizes):
            want = last_size if (i == nblocks - 1 and last_size) else block_size
            try:
                block = self.decompress(packed[pos : pos + size])
            except (zlib.error, lzma.LZMAError) as exc:
                raise InputError(
                    self.path, f"array {name!r}: corrupt compressed block ({exc})"
                ) from None
            if len(block) != want:
                raise InputError(
                    self.path,
                    f"array {name!r}: block {i} inflates to {len(block)} bytes, not {want}",
                )
            out.append(block)
            pos += size
        return b"".join(out)


def _int_attribute(path, element, name, default=None):
    text = element.get(name)
    if text is None:
        if default is None:
            raise InputError(path, f"<{element.tag}> has no {name}")
        return default
    try:
        value = int(text)
    except ValueError:
        raise InputError(path, f"<{element.tag}> has {name}={text!r}, not an integer") from None
    if value < 0:
        raise InputError(path, f"<{element.tag}> has negative {name}={value}")
    return value
