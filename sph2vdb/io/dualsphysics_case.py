"""Facts about a DualSPHysics case from the XML that GenCase writes (``<CaseName>.xml``).

GenCase copies the user's definition (``<casedef>``) and adds an ``<execution>``
section with what it computed: ``<constants>`` (dp, h, b, massfluid, gravity ...),
``<particles>`` (one element per mk block, with ``begin``/``count`` particle ids
and, for floating bodies, their mass, centre and inertia) and the run
``<parameters>`` (``TimeOut``, ``TimeMax`` ...). A definition file
(``*_Def.xml``) lacks the ``<execution>`` constants; it is read too, but then
only what the user wrote is known.
"""

from __future__ import annotations

import math
import os
import re
import xml.etree.ElementTree as ET
from pathlib import Path

from ..errors import InputError

_BLOCK_TAGS = ("fixed", "moving", "floating", "fluid")


def _number(element, attribute: str = "value") -> float | None:
    """The float in ``element.attribute``, or None when the element or attribute is absent."""
    if element is None or element.get(attribute) is None:
        return None
    return float(element.get(attribute))


def _vector(element) -> tuple[float, float, float] | None:
    if element is None:
        return None
    return tuple(float(element.get(axis, 0.0)) for axis in "xyz")


def _floating_facts(element) -> dict:
    """Mass, centre and inertia GenCase computed for one floating body."""
    facts = {}
    for tag, key in (("massbody", "mass_body"), ("masspart", "mass_part")):
        value = _number(element.find(tag))
        if value is not None:
            facts[key] = value
    centre = _vector(element.find("center"))
    if centre is not None:
        facts["center"] = centre
    rows = element.findall("inertia/values")
    if len(rows) == 3:
        facts["inertia"] = tuple(
            tuple(float(row.get(f"v{r}{c}", 0.0)) for c in (1, 2, 3))
            for r, row in zip((1, 2, 3), rows, strict=True)
        )
    return facts


def _mk_blocks(particles) -> list[dict]:
    blocks = []
    if particles is None:
        return blocks
    for element in particles:
        if element.tag not in _BLOCK_TAGS:
            continue
        block = {"type": element.tag, "mk": int(element.get("mk"))}
        key = "mkfluid" if element.tag == "fluid" else "mkbound"
        block[key] = int(element.get(key, 0))
        block["begin"] = int(element.get("begin"))
        block["count"] = int(element.get("count"))
        if element.tag == "floating":
            block.update(_floating_facts(element))
        blocks.append(block)
    return blocks


_DECLARATION = re.compile(rb"<\?xml\b[^>]*\?>")
_ENCODING = re.compile(rb"""encoding\s*=\s*["']([A-Za-z0-9._-]+)["']""")


def parse_case_xml(xml_path: str | os.PathLike) -> ET.Element:
    """The root element of a case XML, read as leniently as DualSPHysics reads it.

    DualSPHysics' parser (TinyXML) takes an ``<?xml ...?>`` declaration that is not at the
    very start, after a comment, as some cases have it; the standard library's parser refuses
    such a file, so the declaration is set aside (its encoding kept) and the rest parsed.

    Raises
    ------
    InputError
        When the file is missing, cannot be read or is not XML even so.
    """
    xml_path = os.fspath(xml_path)
    try:
        with open(xml_path, "rb") as handle:
            data = handle.read()
        try:
            return ET.fromstring(data)
        except ET.ParseError:
            declaration = _DECLARATION.search(data)
            if declaration is None or declaration.start() == 0:
                raise
        encoding = _ENCODING.search(declaration.group())
        rest = data[: declaration.start()] + data[declaration.end() :]
        return ET.fromstring(rest.decode(encoding.group(1).decode() if encoding else "utf-8"))
    except FileNotFoundError:
        raise InputError(xml_path, "no such file") from None
    except (ET.ParseError, OSError, UnicodeError, LookupError) as exc:
        raise InputError(xml_path, f"not a readable XML file ({exc})") from None


def read_case(xml_path: str | os.PathLike) -> dict:
    """Read the facts of a case from its GenCase XML.

    Parameters
    ----------
    xml_path : str or os.PathLike
        ``<CaseName>.xml`` as written by GenCase (or a ``_Def.xml``, with fewer facts).

    Returns
    -------
    dict
        Whatever the file states among: ``dp``, ``h``, ``coefh``, ``rho0``,
        ``mass`` (fluid particle mass), ``mass_bound``, ``gravity`` (3-tuple),
        ``b``, ``gamma``, ``cfl``, ``data2d``, ``time_out`` (output interval, s),
        ``time_max`` (s), ``np``, ``mkboundfirst``, ``mkfluidfirst``,
        ``mk_blocks`` (list of dicts: ``type`` fixed/moving/floating/fluid,
        ``mk``, ``mkbound`` or ``mkfluid``, ``begin``, ``count``; floating
        blocks add ``mass_body``, ``mass_part``, ``center``, ``inertia``) and
        ``floatings`` (the floating blocks alone). ``coefh`` is derived from
        ``h`` and ``dp`` (h = coefh * sqrt(d * dp^2), d = 2 or 3) when the file
        does not state it.

    Raises
    ------
    InputError
        When the file is missing, is not XML or is not a DualSPHysics case.

    Examples
    --------
    >>> case = read_case("dambreak_v54/CaseDambreak.xml")  # doctest: +SKIP
    >>> case["dp"], case["gravity"]  # doctest: +SKIP
    (0.02, (0.0, 0.0, -9.81))
    """
    xml_path = os.fspath(xml_path)
    root = parse_case_xml(xml_path)
    if root.tag != "case":
        raise InputError(xml_path, f"not a DualSPHysics case (root element <{root.tag}>)")
    try:
        return _facts(root)
    except (TypeError, ValueError) as exc:
        raise InputError(xml_path, f"corrupt case XML ({exc})") from None


def _facts(root) -> dict:
    facts = {}
    definition = root.find("casedef/geometry/definition")
    given = root.find("casedef/constantsdef")
    computed = root.find("execution/constants")
    dp = _number(computed.find("dp")) if computed is not None else None
    facts["dp"] = dp if dp is not None else _number(definition, "dp")

    def constant(tag: str):
        value = _number(computed.find(tag)) if computed is not None else None
        if value is None and given is not None:
            value = _number(given.find(tag))
        return value

    for tag, key in (
        ("h", "h"),
        ("rhop0", "rho0"),
        ("massfluid", "mass"),
        ("massbound", "mass_bound"),
        ("b", "b"),
        ("gamma", "gamma"),
        ("cflnumber", "cfl"),
    ):
        facts[key] = constant(tag)
    gravity = computed.find("gravity") if computed is not None else None
    if gravity is None and given is not None:
        gravity = given.find("gravity")
    facts["gravity"] = _vector(gravity)
    data2d = computed.find("data2d") if computed is not None else None
    facts["data2d"] = None if data2d is None else data2d.get("value", "").lower() == "true"

    # coefh is called "coefficient" in DualSPHysics 5.0 definitions.
    coefh = None
    if given is not None:
        coefh = _number(given.find("coefh")) or _number(given.find("coefficient"))
    if coefh is None and facts["h"] and facts["dp"]:
        dims = 2 if facts["data2d"] else 3
        coefh = facts["h"] / math.sqrt(dims * facts["dp"] ** 2)
    facts["coefh"] = coefh

    parameters = {p.get("key"): p.get("value") for p in root.iter("parameter")}
    for key, name in (("TimeOut", "time_out"), ("TimeMax", "time_max")):
        facts[name] = float(parameters[key]) if parameters.get(key) is not None else None

    particles = root.find("execution/particles")
    if particles is not None:
        for attribute, name in (
            ("np", "np"),
            ("mkboundfirst", "mkboundfirst"),
            ("mkfluidfirst", "mkfluidfirst"),
        ):
            if particles.get(attribute) is not None:
                facts[name] = int(particles.get(attribute))
    blocks = _mk_blocks(particles)
    if blocks:
        facts["mk_blocks"] = blocks
        facts["floatings"] = [b for b in blocks if b["type"] == "floating"]
    return {key: value for key, value in facts.items() if value is not None}


def _is_gencase_output(path: Path) -> bool:
    try:
        root = parse_case_xml(path)
    except InputError:
        return False
    return root.tag == "case" and root.find("execution/constants") is not None


def find_case_xml(folder_or_file: str | os.PathLike, case_name: str | None = None) -> Path | None:
    """Find the GenCase XML of a data folder.

    Parameters
    ----------
    folder_or_file : str or os.PathLike
        A data folder (``.../data``) or a file inside it.
    case_name : str, optional
        The case's name (``CaseName`` in the ``.bi4`` header). When given,
        ``<case_name>.xml`` is looked for; otherwise any GenCase output XML
        (not a ``_Def.xml``) is accepted when there is exactly one.

    Returns
    -------
    pathlib.Path or None
        The XML in the folder itself or its parent, the folder first; None when
        there is none (or, without a case name, several).

    Examples
    --------
    >>> find_case_xml("dambreak_v54/data", "CaseDambreak")  # doctest: +SKIP
    PosixPath('dambreak_v54/CaseDambreak.xml')
    """
    start = Path(folder_or_file)
    folder = start if start.is_dir() else start.parent
    for place in (folder, folder.parent):
        if case_name:
            candidate = place / f"{case_name}.xml"
            if candidate.is_file():
                return candidate
            continue
        found = [
            p
            for p in sorted(place.glob("*.xml"))
            if not p.stem.endswith("_Def") and _is_gencase_output(p)
        ]
        if len(found) == 1:
            return found[0]
    return None
