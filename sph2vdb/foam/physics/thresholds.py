"""Threshold ranges of the potentials: explicit, or found from the sequence itself.

Each potential ``I`` is mapped to [0, 1] by the DualSPHysics-Blender paper's clamp
``Phi(I, tau_min, tau_max) = (min(I, tau_max) - min(I, tau_min)) / (tau_max - tau_min)``.

Automatic mode (the default) follows SPlisHSPlasH's FoamGenerator: the range of
each potential is ``[low, high]`` times the mean over frames of that frame's
maximum (default 10 % to 100 %).  The per-frame maximum finds the active part of
each frame however small it is, and averaging over frames keeps a single
violent frame from setting the scale for all; since the rule only compares a
sequence with itself, it works at any scale and with any kernel.

Scale-free ranges would also turn numerical noise into foam in a calm tank, so
``tau_min`` never falls below a floor built from the case's own gravity wave
speed ``u0 = sqrt(|g| dp)`` (0.44 m/s at dp = 0.02): kinetic energy
``u0^2 / 2``, trapped air ``u0 S / 4`` and wave crest ``S / 200``, where
``S = sum_j w_ij`` is the weight sum of a particle inside still water.  Water at
rest (or drifting slower than ``u0``) therefore never emits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ...splat.kernels import CUBIC_SPLINE, kernel_id
from ..settings import FoamSettings
from .potentials import Potentials

NAMES = ("trapped_air", "wave_crest", "kinetic")


@dataclass
class Thresholds:
    """``(tau_min, tau_max)`` of each potential, and how they were chosen.

    Attributes
    ----------
    trapped_air, wave_crest, kinetic : (float, float)
    source : str
        ``"explicit"``, ``"auto"`` (from a calibration pass) or ``"online"``
        (from the frames seen so far).
    """

    trapped_air: tuple[float, float]
    wave_crest: tuple[float, float]
    kinetic: tuple[float, float]
    source: str = "explicit"

    def to_dict(self) -> dict:
        return {
            "trapped_air": list(self.trapped_air),
            "wave_crest": list(self.wave_crest),
            "kinetic": list(self.kinetic),
            "source": self.source,
        }

    @classmethod
    def from_dict(cls, d: dict) -> Thresholds:
        return cls(
            tuple(d["trapped_air"]), tuple(d["wave_crest"]), tuple(d["kinetic"]), d["source"]
        )

    def __str__(self) -> str:
        return (
            f"trapped air {self.trapped_air[0]:.3g}..{self.trapped_air[1]:.3g} m/s, "
            f"wave crest {self.wave_crest[0]:.3g}..{self.wave_crest[1]:.3g}, "
            f"kinetic {self.kinetic[0]:.3g}..{self.kinetic[1]:.3g} J/kg ({self.source})"
        )


def clamp_potential(values: np.ndarray, tau_min: float, tau_max: float) -> np.ndarray:
    """The paper's clamp ``(min(I, tau_max) - min(I, tau_min)) / (tau_max - tau_min)``.

    Examples
    --------
    >>> clamp_potential(np.array([0.0, 5.0, 12.5, 30.0]), 5.0, 20.0).tolist()
    [0.0, 0.0, 0.5, 1.0]
    """
    values = np.asarray(values, np.float32)
    lo, hi = np.float32(tau_min), np.float32(tau_max)
    return (np.minimum(values, hi) - np.minimum(values, lo)) / (hi - lo)


def rest_weight_sum(h: float, dp: float, kernel_name: str = "wendland") -> float:
    """Sum of the normalised pair weights ``W / W(0)`` over still water, ``S``.

    The integral of the weight over the support divided by the particle volume:
    ``16 pi h^3 / (21 dp^3)`` for Wendland C2 and ``pi h^3 / dp^3`` for the cubic spline.
    """
    ratio = (h / dp) ** 3
    if kernel_id(kernel_name) == CUBIC_SPLINE:
        return math.pi * ratio
    return 16.0 * math.pi / 21.0 * ratio


def floors(dp: float, h: float, gravity, kernel_name: str = "wendland") -> dict:
    """Lowest ``tau_min`` of each potential in automatic mode (see the module text)."""
    u0 = math.sqrt(float(np.linalg.norm(gravity)) * dp)
    s = rest_weight_sum(h, dp, kernel_name)
    return {"trapped_air": 0.25 * u0 * s, "wave_crest": 0.005 * s, "kinetic": 0.5 * u0 * u0}


def frame_maxima(potentials: Potentials) -> dict:
    """Per-frame maximum of each potential (0 for an empty frame)."""
    return {
        name: float(np.max(getattr(potentials, name))) if len(potentials.kinetic) else 0.0
        for name in NAMES
    }


def explicit_thresholds(settings: FoamSettings) -> Thresholds:
    """The ranges given in the settings."""
    return Thresholds(settings.trapped_air, settings.wave_crest, settings.kinetic, "explicit")


def auto_thresholds(
    maxima: list[dict], settings: FoamSettings, floor: dict, source: str = "auto"
) -> Thresholds:
    """Ranges from the per-frame maxima of a sequence.

    Parameters
    ----------
    maxima : list of dict
        :func:`frame_maxima` of each calibration frame.
    settings : FoamSettings
        Gives ``auto_low`` and ``auto_high``.
    floor : dict
        :func:`floors` of the case.
    source : str
        Recorded in the result.

    Returns
    -------
    Thresholds
        ``tau_min = max(low * mean max, floor)``; ``tau_max = max(high * mean
        max, 2 tau_min)`` so the range never collapses.
    """
    ranges = {}
    for name in NAMES:
        mean_max = float(np.mean([m[name] for m in maxima])) if maxima else 0.0
        lo = max(settings.auto_low * mean_max, floor[name])
        hi = max(settings.auto_high * mean_max, 2.0 * lo)
        if hi <= lo:  # all-zero floors (no gravity) in a sequence at rest
            lo, hi = lo, lo + 1.0
        ranges[name] = (lo, hi)
    return Thresholds(ranges["trapped_air"], ranges["wave_crest"], ranges["kinetic"], source)
