"""DualSPHysics native output: ``Part_XXXX.bi4``, ``Part_Head.ibi4`` and ``PartFloatInfo.ibi4``.

All three are JBD files ("JBinaryData", DualSPHysics' own container). Layout, as
written by the solver (little-endian on every machine it runs on; the header says so):

* a 64-byte header: a 60-byte title ``"#FileJBD <code>"`` padded with spaces and
  ending in ``"\\n\\0"``, then a byte-order byte (0 little-endian, 1 big-endian;
  +10 when sizes are 64-bit), a 64-bit-size flag and two unused bytes;
* then one or more *items* one after another (list files such as
  ``PartFloatInfo.ibi4`` append an item per output). An item is a ``uint32``
  definition size, the definition (the string ``"\\nITEM\\n"``, its name, two
  ``int32`` hide flags, two format strings, the number of arrays, the number of
  sub-items and the byte size of its values block), the values block (the
  string ``"\\nVALUES"``, a ``uint32`` count, then name / ``int32`` type /
  value triples), its arrays (each a ``uint32`` definition size, the string
  ``"\\nARRAY"``, name, ``int32`` hide flag, ``int32`` type, element count and
  byte size as ``uint32`` -- ``uint64`` in 64-bit files -- and the raw data),
  and finally its sub-items, recursively.
* Strings are a ``uint32`` length followed by that many bytes; booleans are
  ``int32``.

In a ``Part_XXXX.bi4`` the root item ``JPartDataBi4`` holds the case header
(``CaseNp``, ``CaseNfixed``, ..., ``Dp``, ``H``, ``Rhop0``, ``MassFluid``) and one
sub-item ``PART_XXXX`` with ``TimeStep`` and the arrays ``Idp`` (or ``Idpd``),
``Pos`` (or ``Posd`` when the case saved double positions), ``Vel`` and ``Rhop``.

Particle kinds follow from ``Idp`` alone: GenCase numbers the particles fixed
boundary first, then moving boundary, then floating, then fluid (the head's mk
blocks must come in that type order with contiguous ranges starting at 0), and
particles created during the run (inlets) get ids past the case's particles and
are fluid.
"""

from __future__ import annotations

import os
import struct
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..frame import ParticleFrame

# Particle type codes of DualSPHysics (TpParticles); PartVTK writes the same codes in `Type`.
FIXED, MOVING, FLOATING, FLUID = 0, 1, 2, 3
_KIND_NAMES = {"Fixed": FIXED, "Moving": MOVING, "Floating": FLOATING, "Fluid": FLUID}
SELECTIONS = {
    "fluid": (FLUID,),
    "boundary": (FIXED, MOVING, FLOATING),
    "fixed": (FIXED,),
    "moving": (MOVING,),
    "floating": (FLOATING,),
    "all": (FIXED, MOVING, FLOATING, FLUID),
}


def type_mask(path: str, kinds: np.ndarray, particles: str) -> np.ndarray | None:
    """Select ``particles`` among a file's DualSPHysics type codes (PartVTK's ``Type``).

    Parameters
    ----------
    path : str
        The file, for messages.
    kinds : ndarray
        Type code of each particle (0 fixed, 1 moving, 2 floating, 3 fluid).
    particles : {"fluid", "boundary", "fixed", "moving", "floating", "all"}
        The selection. ``"fluid"``, the default everywhere, keeps the fluid of a
        file that has fluid and returns a file without fluid whole (an exported
        PartBound or PartFloating file is what the user wants to read).

    Returns
    -------
    ndarray of bool or None
        The mask, or None when every particle is kept.

    Raises
    ------
    InputError
        When an explicit selection matches no particle.
    """
    if particles == "all":
        return None
    codes = SELECTIONS[particles]
    # One comparison pass for the usual one-code selection; np.unique would sort.
    keep = kinds == codes[0] if len(codes) == 1 else np.isin(kinds, codes)
    if keep.all():
        return None
    if not keep.any():
        if particles == "fluid":
            return None
        codes = ", ".join(str(int(c)) for c in np.unique(kinds))
        raise InputError(path, f"no {particles} particles in the file (its Type codes: {codes})")
    return keep


_HEADER_SIZE = 64
_TEXT, _BOOL = 1, 2
# JBD type code -> (numpy scalar type, components).
_JBD_TYPES = {
    2: ("i4", 1),
    3: ("i1", 1),
    4: ("u1", 1),
    5: ("i2", 1),
    6: ("u2", 1),
    7: ("i4", 1),
    8: ("u4", 1),
    9: ("i8", 1),
    10: ("u8", 1),
    11: ("f4", 1),
    12: ("f8", 1),
    20: ("i4", 3),
    21: ("u4", 3),
    22: ("f4", 3),
    23: ("f8", 3),
}


@dataclass
class JbdItem:
    """One item of a JBD file: named values, named arrays and sub-items.

    Attributes
    ----------
    name : str
        The item's name (``"JPartDataBi4"``, ``"PART_0007"``, ``"MkBlock_002"`` ...).
    values : dict
        Scalar values: str, bool, int, float, or a tuple of three numbers.
    arrays : dict of str to ndarray or list of str
        Arrays; triples (``float3`` ...) have shape (N, 3).
    items : list of JbdItem
        Sub-items in file order.
    """

    name: str
    values: dict = field(default_factory=dict)
    arrays: dict = field(default_factory=dict)
    items: list = field(default_factory=list)

    def item(self, name: str) -> JbdItem | None:
        """Return the sub-item called ``name``, or None."""
        for sub in self.items:
            if sub.name == name:
                return sub
        return None


class _Reader:
    """A bounds-checked cursor over an open JBD file; every overrun is an InputError.

    The small definitions are read piece by piece through the file's buffer, and
    each array goes straight from the file into its own native-order array: one
    copy of the bytes, where reading the whole file first would make two.
    """

    def __init__(self, path: str, handle, size: int, endian: str, wide: bool):
        self.path = path
        self.file = handle
        self.pos = handle.tell()  # kept here: the file's tell() costs more than a read
        self.end = size
        self.endian = endian
        self.wide = wide

    def fail(self, problem: str) -> InputError:
        return InputError(self.path, problem)

    def reserve(self, size: int, what: str) -> None:
        """Check that ``size`` bytes for ``what`` follow, without reading them."""
        left = self.end - self.pos
        if size > left:
            raise self.fail(f"truncated: {what} needs {size} bytes, {left} left")

    def take(self, size: int, what: str) -> bytes:
        """Read the ``size`` bytes of ``what``."""
        self.reserve(size, what)
        raw = self.file.read(size)
        if len(raw) != size:  # the file shrank since it was opened
            raise self.fail(f"truncated: {what} needs {size} bytes, {len(raw)} left")
        self.pos += size
        return raw

    def array(self, count: int, dtype: np.dtype, what: str) -> np.ndarray:
        """Read ``count`` values of ``dtype`` for ``what`` into a new native-order array."""
        nbytes = count * dtype.itemsize
        self.reserve(nbytes, what)
        out = np.empty(count, dtype.newbyteorder("="))
        got = self.file.readinto(out.view(np.uint8))
        if got != nbytes:
            raise self.fail(f"truncated: {what} needs {nbytes} bytes, {got} left")
        self.pos += nbytes
        if not dtype.isnative:
            out.byteswap(inplace=True)
        return out

    def scalar(self, code: str, what: str):
        return struct.unpack(self.endian + code, self.take(struct.calcsize(code), what))[0]

    def text(self, what: str) -> str:
        length = self.scalar("I", what)
        return self.take(length, what).decode("latin-1")

    def size(self, what: str) -> int:
        return self.scalar("Q" if self.wide else "I", what)

    def expect(self, code: str, what: str) -> None:
        at = self.pos
        found = self.text(what)
        if found != code:
            raise self.fail(
                f"corrupt: expected {code.strip()!r} at byte {at}, found {found[:20]!r}"
            )


def read_jbd(path: str | os.PathLike, code: str | None = None) -> list[JbdItem]:
    """Parse a JBD file (``.bi4``, ``.ibi4``, ``.obi4``) into its top-level items.

    Parameters
    ----------
    path : str or os.PathLike
        The file.
    code : str, optional
        The file code the title must carry (``"JPartDataBi4"``,
        ``"JPartDataHead"``, ``"JPartFloatInfoBi4"``); any code when None.

    Returns
    -------
    list of JbdItem
        The root items in file order (one for most files, one per append for
        list files).

    Raises
    ------
    InputError
        When the file is not a JBD file, has another file code, or is truncated
        or corrupt anywhere.

    Examples
    --------
    >>> (root,) = read_jbd("data/Part_0000.bi4", "JPartDataBi4")  # doctest: +SKIP
    >>> root.items[0].values["TimeStep"]  # doctest: +SKIP
    0.0
    """
    path = os.fspath(path)
    try:
        with open(path, "rb") as handle:
            return _read_open(path, handle, code)
    except OSError as exc:
        raise InputError(path, f"cannot be read ({exc.strerror or exc})") from None


def _read_open(path: str, handle, code: str | None) -> list[JbdItem]:
    """:func:`read_jbd` on an open file."""
    size = os.fstat(handle.fileno()).st_size
    data = handle.read(_HEADER_SIZE)
    if not data.startswith(b"#FileJBD "):
        raise InputError(path, f"not a DualSPHysics JBD file (starts with {data[:20]!r})")
    if len(data) < _HEADER_SIZE:
        raise InputError(
            path, f"truncated: the header needs {_HEADER_SIZE} bytes, {len(data)} left"
        )
    title = data[9:58].decode("latin-1").strip()
    if code is not None and title != code:
        raise InputError(path, f"is a {title!r} file, not {code!r}")
    order, wide = data[60], data[61] != 0
    if wide:
        order -= 10
    if order not in (0, 1):
        raise InputError(path, f"corrupt: byte-order code {data[60]} in the header")
    reader = _Reader(path, handle, size, "<" if order == 0 else ">", wide)
    roots = []
    while reader.pos < size:
        roots.append(_read_item(reader))
    if not roots:
        raise InputError(path, "truncated: the file holds a header but no data")
    return roots


def _read_item(reader: _Reader) -> JbdItem:
    def_size = reader.scalar("I", "an item definition")
    begin = reader.pos
    reader.reserve(def_size, "an item definition")
    reader.expect("\nITEM\n", "an item definition")
    item = JbdItem(reader.text("an item name"))
    reader.scalar("i", "item flags")
    reader.scalar("i", "item flags")
    reader.text("item formats")
    reader.text("item formats")
    n_arrays = reader.scalar("I", "item counts")
    n_items = reader.scalar("I", "item counts")
    values_size = reader.scalar("I", "item counts")
    if reader.pos != begin + def_size:
        raise reader.fail(f"corrupt: definition of item {item.name!r} has the wrong size")
    if values_size:
        end = begin + def_size + values_size
        reader.reserve(values_size, f"the values of item {item.name!r}")
        reader.expect("\nVALUES", f"the values of item {item.name!r}")
        for _ in range(reader.scalar("I", "a value count")):
            name, value = _read_value(reader, item.name)
            item.values[name] = value
        if reader.pos != end:
            raise reader.fail(f"corrupt: values of item {item.name!r} have the wrong size")
    for _ in range(n_arrays):
        name, array = _read_array(reader, item.name)
        item.arrays[name] = array
    for _ in range(n_items):
        item.items.append(_read_item(reader))
    return item


def _read_value(reader: _Reader, owner: str):
    name = reader.text(f"a value of item {owner!r}")
    kind = reader.scalar("i", f"value {name!r}")
    if kind == _TEXT:
        return name, reader.text(f"value {name!r}")
    if kind not in _JBD_TYPES:
        raise reader.fail(f"corrupt: value {name!r} has unknown type code {kind}")
    scalar, parts = _JBD_TYPES[kind]
    dtype = np.dtype(reader.endian + scalar)
    raw = reader.take(dtype.itemsize * parts, f"value {name!r}")
    numbers = np.frombuffer(raw, dtype, parts).tolist()
    if kind == _BOOL:
        return name, numbers[0] != 0
    return name, tuple(numbers) if parts == 3 else numbers[0]


def _read_array(reader: _Reader, owner: str):
    def_size = reader.scalar("I", f"an array definition in item {owner!r}")
    begin = reader.pos
    reader.reserve(def_size, f"an array definition in item {owner!r}")
    reader.expect("\nARRAY", f"an array definition in item {owner!r}")
    name = reader.text("an array name")
    reader.scalar("i", f"array {name!r}")
    kind = reader.scalar("i", f"array {name!r}")
    count = reader.size(f"array {name!r}")
    nbytes = reader.size(f"array {name!r}")
    if reader.pos != begin + def_size:
        raise reader.fail(f"corrupt: definition of array {name!r} has the wrong size")
    if kind == _TEXT:
        end = reader.pos + nbytes
        reader.reserve(nbytes, f"array {name!r}")
        strings = [reader.text(f"array {name!r}") for _ in range(count)]
        if reader.pos != end:
            raise reader.fail(f"corrupt: array {name!r} has the wrong size")
        return name, strings
    if kind not in _JBD_TYPES:
        raise reader.fail(f"corrupt: array {name!r} has unknown type code {kind}")
    scalar, parts = _JBD_TYPES[kind]
    dtype = np.dtype(reader.endian + scalar)
    if nbytes != count * parts * dtype.itemsize:
        raise reader.fail(
            f"corrupt: array {name!r} declares {nbytes} bytes for {count} values of "
            f"{parts * dtype.itemsize} bytes"
        )
    values = reader.array(count * parts, dtype, f"array {name!r} ({count} values)")
    if kind == _BOOL:
        values = values != 0
    return name, values.reshape(count, 3) if parts == 3 else values


@dataclass
class MkBlock:
    """A block of consecutive particle ids with one Mk, as listed by GenCase.

    Attributes
    ----------
    kind : int
        0 fixed, 1 moving, 2 floating, 3 fluid.
    mk : int
        The block's Mk (what PartVTK writes in ``Mk``).
    mktype : int
        Its mkbound (boundaries) or mkfluid (fluid), as in the case definition.
    begin, count : int
        First particle id and number of particles.
    """

    kind: int
    mk: int
    mktype: int
    begin: int
    count: int

    def as_dict(self) -> dict:
        """Return the block as a plain dict (for ``frame.meta``)."""
        kind_name = {v: k.lower() for k, v in _KIND_NAMES.items()}[self.kind]
        mktype_key = "mkfluid" if self.kind == FLUID else "mkbound"
        return {
            "type": kind_name,
            "mk": self.mk,
            mktype_key: self.mktype,
            "begin": self.begin,
            "count": self.count,
        }


def read_head(path: str | os.PathLike) -> dict:
    """Read ``Part_Head.ibi4``: the case constants and its mk blocks.

    Parameters
    ----------
    path : str or os.PathLike
        The ``Part_Head.ibi4`` file (or the data folder holding it).

    Returns
    -------
    dict
        ``values`` (the head's values under their own names: ``Dp``, ``H``,
        ``RhopZero``, ``MassFluid``, ``Gravity``, ``CaseName`` ...) and
        ``mk_blocks`` (a list of :class:`MkBlock` in id order).

    Raises
    ------
    InputError
        When the file is truncated, corrupt, or its mk blocks are inconsistent.
    """
    path = Path(path)
    if path.is_dir():
        path = path / "Part_Head.ibi4"
    (root, *_) = read_jbd(path, "JPartDataHead")
    blocks = []
    listing = root.item("MkBlocks")
    if listing is not None:
        begin = 0
        for index in range(int(listing.values.get("Count", 0))):
            entry = listing.item(f"MkBlock_{index:03d}")
            if entry is None:
                raise InputError(path, f"corrupt: item MkBlock_{index:03d} is missing")
            kind = _KIND_NAMES.get(entry.values.get("Type"))
            if kind is None:
                raise InputError(
                    path, f"corrupt: MkBlock_{index:03d} has type {entry.values.get('Type')!r}"
                )
            if blocks and kind < blocks[-1].kind:
                raise InputError(path, f"corrupt: MkBlock_{index:03d} breaks the type order")
            block = MkBlock(
                kind,
                int(entry.values["Mk"]),
                int(entry.values["MkType"]),
                begin,
                int(entry.values["Count"]),
            )
            blocks.append(block)
            begin += block.count
    return {"values": dict(root.values), "mk_blocks": blocks}


def _mk_blocks_from_case(case: dict) -> list[MkBlock]:
    blocks = []
    for entry in case.get("mk_blocks", []):
        kind = _KIND_NAMES[entry["type"].capitalize()]
        mktype = entry.get("mkfluid", entry.get("mkbound", 0))
        blocks.append(MkBlock(kind, entry["mk"], mktype, entry["begin"], entry["count"]))
    return sorted(blocks, key=lambda b: b.begin)


def _kinds_from_counts(ids: np.ndarray, header: dict) -> np.ndarray:
    """Particle type code of every id from the case's particle counts (fixed, moving, floating)."""
    nfixed = int(header.get("CaseNfixed", 0))
    nmoving = int(header.get("CaseNmoving", 0))
    nfloat = int(header.get("CaseNfloat", 0))
    edges = np.array([nfixed, nfixed + nmoving, nfixed + nmoving + nfloat], dtype=np.uint64)
    return np.searchsorted(edges, ids.astype(np.uint64), side="right").astype(np.uint8)


def _mk_of_ids(ids: np.ndarray, blocks: list[MkBlock]) -> np.ndarray:
    """Mk of every id; ids past the last block (created during the run) take the last block's Mk."""
    ends = np.array([b.begin + b.count for b in blocks], dtype=np.uint64)
    index = np.searchsorted(ends, ids.astype(np.uint64), side="right")
    index = np.minimum(index, len(blocks) - 1)
    return np.array([b.mk for b in blocks], dtype=np.uint16)[index]


def case_mk_of_ids(ids: np.ndarray, case: dict) -> np.ndarray:
    """Mk of every particle id from a case XML's id blocks (``read_case(...)["mk_blocks"]``)."""
    return _mk_of_ids(ids, _mk_blocks_from_case(case))


def _header_meta(values: dict) -> dict:
    """Case facts from a Part file's (or head's) values, under frame.meta's names."""
    meta = {}
    names = {
        "Dp": "dp",
        "H": "h",
        "B": "b",
        "Gamma": "gamma",
        "Rhop0": "rho0",
        "RhopZero": "rho0",
        "MassFluid": "mass",
        "MassBound": "mass_bound",
        "CaseName": "case_name",
        "AppName": "app_name",
        "Data2d": "data2d",
        "Data2dPosY": "data2d_pos_y",
    }
    for key, name in names.items():
        if key in values:
            meta[name] = values[key]
    if "MapPosMin" in values and "MapPosMax" in values:  # the solver's domain
        meta["solver_domain"] = (tuple(values["MapPosMin"]), tuple(values["MapPosMax"]))
    if "Gravity" in values:
        meta["gravity"] = tuple(float(g) for g in values["Gravity"])
    for key, name in (
        ("CaseNp", "np"),
        ("CaseNfixed", "nfixed"),
        ("CaseNmoving", "nmoving"),
        ("CaseNfloat", "nfloating"),
        ("CaseNfluid", "nfluid"),
    ):
        if key in values:
            meta[name] = int(values[key])
    return meta


def _check_case_matches(path: str, xml, case: dict, meta: dict) -> None:
    """Refuse a case XML that describes another case than the data file."""
    for key in ("dp", "np"):
        if key in case and key in meta and not np.isclose(case[key], meta[key], rtol=1e-6):
            raise InputError(
                path, f"case XML {os.fspath(xml)} has {key} {case[key]}, the file has {meta[key]}"
            )


#: Warnings about the files beside the Part files, each said once a process (not once a frame).
_SAID: set[str] = set()


def _warn_once(message: str) -> None:
    if message not in _SAID:
        _SAID.add(message)
        warnings.warn(message, stacklevel=4)


#: What a head and the Part files of one case agree on.
_CASE_IDENTITY = ("CaseName", "CaseNp", "CaseNfixed", "CaseNmoving", "CaseNfloat", "CaseNfluid")


def _matching_head(head_path: Path, values: dict) -> dict | None:
    """``Part_Head.ibi4`` of the Part file's own case; None, with one warning, for another's.

    A head copied from another case would give the particles that case's mk blocks (so the
    bodies its names) and gravity: it is left out when its case name or particle counts
    differ from the Part file's.
    """
    head = read_head(head_path)
    theirs = head["values"]
    if all(theirs.get(key) == values[key] for key in _CASE_IDENTITY if key in values):
        return head

    def case(facts: dict) -> str:
        count = facts.get("CaseNp")
        return f"{facts.get('CaseName')!r} ({count:,} particles)" if count else "?"

    _warn_once(
        f"{head_path}: is the head of case {case(theirs)}, not of the Part files' case "
        f"{case(values)}; left out"
    )
    return None


def _found_case(xml: Path | None) -> tuple[Path | None, dict]:
    """The case XML found beside a Part file and its facts; (None, {}) with one warning if
    it cannot be read.

    The ``.bi4`` files hold what a frame needs (positions, velocities, the case's constants):
    a case XML that cannot be read costs only its extra facts (the output interval, the mk
    blocks' floating bodies), so the reading goes on without it.
    """
    from . import dualsphysics_case

    if xml is None:
        return None, {}
    try:
        return xml, dualsphysics_case.read_case(xml)
    except InputError as exc:
        _warn_once(f"{exc}; going on with what the .bi4 files hold")
        return None, {}


def read(
    path: str | os.PathLike,
    particles: str = "fluid",
    case_xml: str | os.PathLike | None = None,
    **_,
) -> ParticleFrame:
    """Read one ``Part_XXXX.bi4`` output of DualSPHysics.

    Parameters
    ----------
    path : str or os.PathLike
        The ``.bi4`` file.
    particles : {"fluid", "boundary", "fixed", "moving", "floating", "all"}
        Which particles to keep; ``boundary`` is fixed + moving + floating.
    case_xml : str or os.PathLike, optional
        The GenCase output XML of the case. When None, ``<CaseName>.xml`` is
        looked for in the data folder and its parent; its facts (``time_out``,
        ``coefh``, floating bodies ...) are added to ``frame.meta``.

    Returns
    -------
    ParticleFrame
        Positions (``Posd`` when the case saved doubles), velocity, and arrays
        ``Idp`` (from ``Idpd`` in cases with 64-bit ids), ``Rhop`` (plus
        ``Mass``/``Hvar`` when the case used splitting), ``Type`` (uint8, 0 fixed, 1 moving,
        2 floating, 3 fluid, the codes PartVTK writes) and ``Mk`` (uint16, when
        ``Part_Head.ibi4`` or the case XML lists the mk blocks). ``time`` is the
        file's ``TimeStep``; ``meta`` holds ``dp``, ``h``, ``rho0``, ``mass``,
        ``gravity`` ... from the file, ``Part_Head.ibi4`` and the case XML.

    Raises
    ------
    InputError
        When the file is not a DualSPHysics Part file, is truncated or corrupt,
        lacks ``Pos``/``Idp``, or the selection finds no particles.

    Examples
    --------
    >>> frame = read("dambreak_box_v54/data/Part_0020.bi4", particles="floating")  # doctest: +SKIP
    >>> len(frame), frame.time  # doctest: +SKIP
    (252, 0.8)
    """
    from . import dualsphysics_case

    path = os.fspath(path)
    if particles not in SELECTIONS:
        raise ValueError(f"particles must be one of {tuple(SELECTIONS)}, not {particles!r}")
    (root, *_) = read_jbd(path, "JPartDataBi4")
    parts = [item for item in root.items if item.name.startswith("PART_")]
    if not parts:
        raise InputError(path, "corrupt: no PART item in the file")
    part = parts[0]
    arrays = part.arrays
    ids = arrays.get("Idp", arrays.get("Idpd"))
    pos = next((arrays[k] for k in ("Posd", "PosDouble", "Pos") if k in arrays), None)
    if pos is None:
        raise InputError(path, f"array Pos is missing (arrays: {', '.join(arrays) or 'none'})")
    if ids is None:
        raise InputError(path, f"array Idp is missing (arrays: {', '.join(arrays) or 'none'})")
    n = len(ids)
    npok = part.values.get("Npok", n)
    for name, values in arrays.items():
        if len(values) != n:
            raise InputError(path, f"array {name} has {len(values)} values for {n} particles")
    if n != npok:
        raise InputError(path, f"corrupt: {n} particles stored but Npok says {npok}")

    folder = Path(path).parent
    head_path = folder / "Part_Head.ibi4"
    head = _matching_head(head_path, root.values) if head_path.is_file() else None
    meta = _header_meta(head["values"]) if head is not None else {}
    meta.update(_header_meta(root.values))
    if case_xml is not None:
        xml, case = Path(case_xml), dualsphysics_case.read_case(case_xml)
    else:
        xml, case = _found_case(
            dualsphysics_case.find_case_xml(folder, root.values.get("CaseName"))
        )
    _check_case_matches(path, xml, case, meta)
    # The XML prints the constants in decimal; the binary files keep some as float32.
    meta.update(case)
    if xml is not None:
        meta["case_xml"] = os.fspath(xml)

    kinds = _kinds_from_counts(ids, root.values)
    out = {"Idp": ids}
    for name, values in arrays.items():
        if name not in ("Idp", "Idpd", "Pos", "Posd", "PosDouble", "Vel"):
            out[name] = values
    out["Type"] = kinds
    blocks = head["mk_blocks"] if head and head["mk_blocks"] else _mk_blocks_from_case(case)
    if blocks:
        out["Mk"] = _mk_of_ids(ids, blocks)
        # The XML's blocks also carry the floating bodies' mass, centre and inertia.
        meta.setdefault("mk_blocks", [b.as_dict() for b in blocks])

    frame = ParticleFrame(
        positions=pos,
        velocity=arrays.get("Vel"),
        arrays=out,
        time=float(part.values["TimeStep"]) if "TimeStep" in part.values else None,
        source=path,
        meta=meta,
    )
    if particles != "all":
        codes = SELECTIONS[particles]
        keep = kinds == codes[0] if len(codes) == 1 else np.isin(kinds, codes)
        if n and not keep.any():
            raise InputError(path, f"no {particles} particles in the file")
        if not keep.all():  # a file of one kind needs no copy
            frame = frame.select(keep)
    return frame


def read_float_info(path: str | os.PathLike) -> dict:
    """Read ``PartFloatInfo.ibi4``, the solver's record of each floating body per output.

    Parameters
    ----------
    path : str or os.PathLike
        The ``PartFloatInfo.ibi4`` file (or the data folder holding it).

    Returns
    -------
    dict
        ``mkbound`` (uint16, shape (F,)), ``mk`` (``mkbound + MkBoundFirst``, the
        Mk PartVTK writes), ``begin``/``count`` (their particle id ranges),
        ``mass``, ``massp`` (particle mass) and ``radius`` per body; and per
        output ``part`` (output number, shape (T,)), ``time`` (s, shape (T,)),
        ``step``, ``center`` (float64, shape (T, F, 3)), ``velocity`` (linear,
        m/s, (T, F, 3)) and ``omega`` (angular, rad/s, (T, F, 3)), plus
        ``acceleration`` and ``angular_acceleration`` when stored.

    Raises
    ------
    InputError
        When the file is truncated, corrupt or inconsistent.

    Examples
    --------
    >>> info = read_float_info("dambreak_box_v54/data/PartFloatInfo.ibi4")  # doctest: +SKIP
    >>> info["center"].shape  # doctest: +SKIP
    (31, 1, 3)
    """
    path = Path(path)
    if path.is_dir():
        path = path / "PartFloatInfo.ibi4"
    roots = read_jbd(path, "JPartFloatInfoBi4")
    head = roots[0]
    if "FtCount" not in head.values:
        raise InputError(path, "corrupt: the head item has no FtCount")
    nbody = int(head.values["FtCount"])
    first = int(head.values.get("MkBoundFirst", 0))
    info = {}
    for key, name in (
        ("MkBound", "mkbound"),
        ("Beginp", "begin"),
        ("Countp", "count"),
        ("Mass", "mass"),
        ("Massp", "massp"),
        ("Radius", "radius"),
    ):
        if key not in head.arrays or len(head.arrays[key]) != nbody:
            raise InputError(path, f"corrupt: head array {key} is missing or not {nbody} long")
        info[name] = head.arrays[key]
    info["mk"] = (info["mkbound"].astype(np.int64) + first).astype(np.uint16)

    series = {
        k: []
        for k in (
            "part",
            "time",
            "step",
            "center",
            "velocity",
            "omega",
            "acceleration",
            "angular_acceleration",
        )
    }
    arrays = {
        "center": "center",
        "velocity": "fvel",
        "omega": "fomega",
        "acceleration": "facelin",
        "angular_acceleration": "faceang",
    }
    for item in roots[1:]:
        count = int(item.values.get("Count", 1))
        if count == 1:
            times = np.array([item.values.get("TimeStep", np.nan)], dtype=np.float64)
            steps = np.array([item.values.get("Step", 0)], dtype=np.uint32)
        else:
            times, steps = item.arrays.get("TimeStep"), item.arrays.get("Step")
            if times is None or len(times) != count:
                raise InputError(path, f"corrupt: item {item.name} lacks {count} times")
        series["part"].append(np.full(count, int(item.values.get("Cpart", -1)), dtype=np.int64))
        series["time"].append(np.asarray(times, dtype=np.float64))
        series["step"].append(np.asarray(steps, dtype=np.uint32))
        for name, key in arrays.items():
            values = item.arrays.get(key)
            if values is None:
                if name in ("center", "velocity", "omega"):
                    raise InputError(path, f"corrupt: item {item.name} has no array {key}")
                continue
            if values.shape != (count * nbody, 3):
                raise InputError(
                    path,
                    f"array {key} of item {item.name} has {len(values)} values for "
                    f"{count} outputs of {nbody} bodies",
                )
            series[name].append(values.reshape(count, nbody, 3))
    for name, chunks in series.items():
        if chunks and (len(chunks) == len(roots) - 1):
            info[name] = np.concatenate(chunks)
        elif name in ("part", "time", "step"):
            info[name] = np.zeros(0)
        elif name in ("center", "velocity", "omega"):
            info[name] = np.zeros((0, nbody, 3))
    return info
