"""The facts of a case the generator needs, decided once from the first frame.

In order of trust: the user's settings, the frame's metadata (readers fill it
from the solver's header or the case XML), a DualSPHysics case XML found next
to the files, and estimates from the first frame.
"""

from __future__ import annotations

import logging
import math
import os
import re
from dataclasses import asdict, dataclass

import numpy as np

from ...frame import ParticleFrame
from ...io.spacing import particle_spacing
from ..settings import FoamSettings

log = logging.getLogger(__name__)

_DOMAIN_TERM = re.compile(r"^\s*default\s*(?:([+-])\s*([0-9.eE+-]+)\s*(%?))?\s*$")


@dataclass
class CaseFacts:
    """Scale, gravity and domain of a sequence.

    Attributes
    ----------
    dp, h : float
        Particle spacing and smoothing length (m).
    gravity : (float, float, float)
        m/s^2.
    domain : ((x, y, z), (x, y, z)) or None
        Fixed box, or None to follow the fluid's bounds plus ``margin``.
    margin : float
        Margin around the fluid's bounds (m) when there is no fixed box.
    time_out : float or None
        Time between outputs from the case, for frames without a time.
    sources : dict
        Where each fact came from (for messages and the summary).
    """

    dp: float
    h: float
    gravity: tuple
    domain: tuple | None
    margin: float
    time_out: float | None
    sources: dict

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> CaseFacts:
        domain = d.get("domain")
        if domain is not None:
            domain = (tuple(domain[0]), tuple(domain[1]))
        return cls(
            float(d["dp"]),
            float(d["h"]),
            tuple(d["gravity"]),
            domain,
            float(d["margin"]),
            d.get("time_out"),
            dict(d.get("sources", {})),
        )


def _case_xml_facts(frame: ParticleFrame) -> tuple[dict, str | None]:
    """Facts of the DualSPHysics case XML beside (or above) the frame's file."""
    xml = frame.meta.get("case_xml")
    try:
        from ...io.dualsphysics_case import find_case_xml, read_case
    except ImportError:  # pragma: no cover - the reader is part of the package
        return {}, None
    if not xml and frame.source and os.path.exists(frame.source):
        found = find_case_xml(frame.source, frame.meta.get("case_name"))
        xml = os.fspath(found) if found else None
    if not xml:
        return {}, None
    try:
        return read_case(xml), xml
    except Exception as exc:  # a broken XML must not stop the foam: fall back to estimates
        log.warning("ignoring case XML %s (%s)", xml, exc)
        return {}, None


def _apply_term(text: str | None, default: float, low: float, high: float) -> float:
    """DualSPHysics' ``default``, ``default + 50%``, ``default - 0.1`` or a plain number."""
    if text is None:
        return default
    match = _DOMAIN_TERM.match(text)
    if not match:
        return float(text)
    sign, amount, percent = match.groups()
    if sign is None:
        return default
    value = float(amount) * ((high - low) / 100.0 if percent else 1.0)
    return default + value if sign == "+" else default - value


def simulation_domain(xml_path: str) -> tuple | None:
    """The simulation domain of a GenCase XML: particle bounds with the case's adjustments.

    GenCase records the bounds of all particles (``_summary/positions``) and
    the user's ``simulationdomain`` terms (``default + 50%`` ...), which
    DualSPHysics applies to them; particles outside are lost by the solver too.
    """
    from ...errors import InputError
    from ...io.dualsphysics_case import parse_case_xml

    try:
        root = parse_case_xml(xml_path)
    except InputError:
        return None
    box = root.find("execution/particles/_summary/positions")
    if box is None or box.find("posmin") is None or box.find("posmax") is None:
        return None
    lo = [float(box.find("posmin").get(a)) for a in "xyz"]
    hi = [float(box.find("posmax").get(a)) for a in "xyz"]
    spec = root.find("execution/parameters/simulationdomain")
    if spec is not None:
        smin, smax = spec.find("posmin"), spec.find("posmax")
        new_lo = [
            _apply_term(None if smin is None else smin.get(a), lo[k], lo[k], hi[k])
            for k, a in enumerate("xyz")
        ]
        new_hi = [
            _apply_term(None if smax is None else smax.get(a), hi[k], lo[k], hi[k])
            for k, a in enumerate("xyz")
        ]
        lo, hi = new_lo, new_hi
    return tuple(lo), tuple(hi)


def _guess_gravity(frame: ParticleFrame) -> tuple[tuple, str]:
    name = os.path.basename(frame.source or "")
    if name.startswith("ParticleData"):
        return (0.0, -9.81, 0.0), "SPlisHSPlasH file name (-Y)"
    return (0.0, 0.0, -9.81), "default (-Z, DualSPHysics)"


def resolve_case(frame: ParticleFrame, settings: FoamSettings) -> CaseFacts:
    """Decide dp, h, gravity, domain and output interval from the first frame.

    Parameters
    ----------
    frame : ParticleFrame
        First frame of the sequence.
    settings : FoamSettings

    Returns
    -------
    CaseFacts
    """
    xml_facts, xml_path = _case_xml_facts(frame)
    meta = {**xml_facts, **{k: v for k, v in frame.meta.items() if v is not None}}
    sources = {}

    if settings.dp:
        dp, sources["dp"] = settings.dp, "settings"
    elif meta.get("dp"):
        dp, sources["dp"] = float(meta["dp"]), "case"
    else:
        dp, sources["dp"] = particle_spacing(frame)

    if settings.h:
        h, sources["h"] = settings.h, "settings"
    elif meta.get("h"):
        h, sources["h"] = float(meta["h"]), "case"
    else:
        # DualSPHysics' default coefh = 1: h = sqrt(3) dp in 3-D.
        h, sources["h"] = math.sqrt(3.0) * dp, "sqrt(3) dp"

    if settings.gravity is not None:
        gravity, sources["gravity"] = tuple(settings.gravity), "settings"
    elif meta.get("gravity") is not None:
        gravity, sources["gravity"] = tuple(float(g) for g in meta["gravity"]), "case"
    else:
        gravity, sources["gravity"] = _guess_gravity(frame)

    domain = settings.domain
    sources["domain"] = "settings" if domain else None
    if domain is None and meta.get("domain") is not None:
        domain, sources["domain"] = meta["domain"], "frame metadata"
    if domain is None and xml_path:
        box = simulation_domain(xml_path)
        if box is not None:
            # The particle bounds run through the wall particles' centres; allow h beyond.
            domain = (tuple(v - h for v in box[0]), tuple(v + h for v in box[1]))
            sources["domain"] = "case XML"
    if domain is not None:
        domain = (tuple(float(v) for v in domain[0]), tuple(float(v) for v in domain[1]))
    else:
        sources["domain"] = "fluid bounds so far + margin"

    if settings.domain_margin is not None:
        margin = settings.domain_margin
    else:
        extent = float(np.ptp(frame.positions, axis=0).max()) if len(frame) else 0.0
        margin = max(10.0 * dp, 0.25 * extent)

    time_out = meta.get("time_out")
    return CaseFacts(
        float(dp),
        float(h),
        tuple(float(g) for g in gravity),
        domain,
        float(margin),
        None if time_out is None else float(time_out),
        sources,
    )
