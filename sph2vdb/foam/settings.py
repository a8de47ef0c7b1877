"""Every parameter of the diffuse-material generator, with named presets.

Units are SI throughout: metres, seconds, m/s.  ``None`` means "decide from
the data" (the case XML, the frame's metadata or the first frame), and the
decision then holds for the whole sequence.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass

from ..output_layout import FOAM_DEFAULTS as _D

THRESHOLD_MODES = ("auto", "explicit")
BOUNDARY_MODES = ("kill", "clamp")

# The paper's (and VisualSPHysics') explicit threshold ranges, from the table of defaults the
# add-on shares; kinetic energy is taken per unit mass here (J/kg), see potentials.py.
SEED_TRAPPED_AIR = _D["trapped_air"]
SEED_WAVE_CREST = _D["wave_crest"]
SEED_KINETIC = _D["kinetic"]


@dataclass
class FoamSettings:
    """Parameters of :class:`~sph2vdb.foam.runtime.generator.FoamGenerator`.

    Attributes
    ----------
    thresholds : {"auto", "explicit"}
        ``auto`` (default) sets every potential's range from the sequence
        itself: ``[auto_low, auto_high]`` times the mean over frames of each
        frame's maximum (SPlisHSPlasH's rule), never below a floor that water
        at rest cannot reach.  ``explicit`` uses the ranges below.
    trapped_air, wave_crest, kinetic : (float, float)
        Explicit ``(tau_min, tau_max)`` of the trapped-air potential (m/s),
        the wave-crest potential (dimensionless) and the kinetic energy per
        unit mass (J/kg).  Defaults are the DualSPHysics-Blender paper's 5/20, 2/8 and 5/50.
    auto_low, auto_high : float
        Fractions of the mean per-frame maximum that give ``tau_min`` and
        ``tau_max`` in automatic mode.
    calibration_frames : int
        Frames (evenly spaced) the automatic first pass looks at; 0 = all.
    k_ta, k_wc : float
        Diffuse particles emitted per fluid particle per second at full
        trapped-air / wave-crest potential (and full kinetic energy).
    spread : float
        Sideways speed of a new particle at the rim of its emission cylinder,
        as a fraction of the fluid particle's speed.
    spray_max, bubble_min : int
        A diffuse particle with fewer than ``spray_max`` fluid neighbours is
        spray, one with more than ``bubble_min`` is a bubble, foam otherwise.
    neighbour_radius : float
        Radius of the neighbour count and of the fluid-velocity average, in
        particle spacings dp.
    k_b : float
        Buoyancy of bubbles as a fraction of gravity (acceleration ``-k_b g``).
    k_d : float
        Drag rate of bubbles toward the fluid velocity (1/s).
    lifetime_min, lifetime_max : float
        Foam lifetime (s) of particles from the weakest and the strongest
        sources; it grows linearly with the source's emission rate.
    lifetime_jitter : float
        Random relative spread of lifetimes (0.2 = +-20 %).
    gravity : (float, float, float) or None
        m/s^2; default the case's (frame metadata or case XML), else -Y for
        SPlisHSPlasH files, else -Z (DualSPHysics).
    dp : float or None
        Particle spacing (m); default from the case, mass/density or the first frame.
    h : float or None
        Smoothing length of the potentials (m); default the case's, else sqrt(3) dp.
    kernel : {"wendland", "cubic"}
        Kernel of the potentials (the DualSPHysics-Blender paper uses Wendland C2).
    surface_threshold : float
        Fluid particles with a colour field below this are surface particles.
    vn_min : float
        Minimum cosine between velocity and outward normal for a wave crest (eq. 10).
    radius : float or None
        Mean radius of a diffuse particle (m); default 0.2 dp.
    radius_jitter : float
        Random relative spread of radii (0.5 = +-50 %).
    domain : ((x, y, z), (x, y, z)) or None
        Box outside which particles are removed (or clamped); default the case
        XML's simulation domain, else the fluid's bounds so far plus a margin.
    domain_margin : float or None
        Margin (m) around the fluid's bounds when no domain is known; default
        max(10 dp, 0.25 x the first frame's largest extent).
    boundary : {"kill", "clamp"}
        What happens to particles leaving the domain.
    dt : float or None
        Time between frames (s) when the frames and the case carry no time.
    substeps : int
        Sub-steps between two frames; 0 (default) picks enough for the fastest
        fluid particle to move at most ``neighbour_radius`` dp per sub-step.
    max_substeps : int
        Upper bound of the automatic choice.
    seed : int
        Seed of the counter-based random numbers: same seed, same particles,
        whatever the thread count.
    max_particles : int
        Emission stops (with a warning) when this many particles are alive.
    merge_distance : float or None
        Output spheres closer than this (m) are merged; default 2 x radius; 0 disables.
    voxel_size : float or None
        Voxel of the fog grids (m); default dp / 2 (the converter's default).
    splat_h : float or None
        Smoothing length of the fog grids (m); default dp.
    preset : str or None
        Name of the preset the settings started from (recorded only).
    """

    thresholds: str = _D["thresholds"]
    trapped_air: tuple[float, float] = SEED_TRAPPED_AIR
    wave_crest: tuple[float, float] = SEED_WAVE_CREST
    kinetic: tuple[float, float] = SEED_KINETIC
    auto_low: float = 0.1
    auto_high: float = 1.0
    calibration_frames: int = 0
    k_ta: float = _D["k_ta"]
    k_wc: float = _D["k_wc"]
    spread: float = 0.1
    spray_max: int = _D["spray_max"]
    bubble_min: int = _D["bubble_min"]
    neighbour_radius: float = 2.0
    k_b: float = _D["k_b"]
    k_d: float = _D["k_d"]
    lifetime_min: float = _D["lifetime_min"]
    lifetime_max: float = _D["lifetime_max"]
    lifetime_jitter: float = 0.2
    gravity: tuple[float, float, float] | None = None
    dp: float | None = None
    h: float | None = None
    kernel: str = "wendland"
    surface_threshold: float = 0.75
    vn_min: float = 0.6
    radius: float | None = _D["radius"]
    radius_jitter: float = 0.5
    domain: tuple | None = None
    domain_margin: float | None = None
    boundary: str = "kill"
    dt: float | None = None
    substeps: int = 0
    max_substeps: int = 16
    seed: int = _D["seed"]
    max_particles: int = 20_000_000
    merge_distance: float | None = None
    voxel_size: float | None = None
    splat_h: float | None = None
    preset: str | None = None

    def __post_init__(self):
        self.validate()

    def validate(self) -> None:
        """Raise ValueError for a setting outside its range."""
        if self.thresholds not in THRESHOLD_MODES:
            raise ValueError(
                f"thresholds must be one of {THRESHOLD_MODES}, not {self.thresholds!r}"
            )
        if self.boundary not in BOUNDARY_MODES:
            raise ValueError(f"boundary must be one of {BOUNDARY_MODES}, not {self.boundary!r}")
        for name in ("trapped_air", "wave_crest", "kinetic"):
            lo, hi = getattr(self, name)
            if not 0 <= lo < hi:
                raise ValueError(f"{name} range must satisfy 0 <= min < max, not {lo}, {hi}")
            setattr(self, name, (float(lo), float(hi)))
        if not 0 <= self.auto_low < self.auto_high:
            raise ValueError("auto_low and auto_high must satisfy 0 <= low < high")
        if not 0 <= self.spray_max <= self.bubble_min:
            raise ValueError("spray_max and bubble_min must satisfy 0 <= spray_max <= bubble_min")
        for name in ("k_ta", "k_wc", "spread", "k_b", "k_d", "lifetime_jitter", "radius_jitter"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must not be negative")
        if not 0 <= self.lifetime_min <= self.lifetime_max:
            raise ValueError("lifetimes must satisfy 0 <= lifetime_min <= lifetime_max")
        if self.lifetime_jitter >= 1 or self.radius_jitter >= 1:
            raise ValueError("jitters must be below 1")
        if self.neighbour_radius <= 0:
            raise ValueError("neighbour_radius must be positive")
        for name in ("dp", "h", "radius", "dt", "voxel_size", "splat_h"):
            value = getattr(self, name)
            if value is not None and not value > 0:
                raise ValueError(f"{name} must be positive")
        if self.substeps < 0 or self.max_substeps < 1 or self.substeps > 1024:
            raise ValueError("substeps must be in 0..1024 and max_substeps at least 1")
        if self.gravity is not None:
            self.gravity = tuple(float(g) for g in self.gravity)
            if len(self.gravity) != 3:
                raise ValueError("gravity needs three components")
        if self.domain is not None:
            lo, hi = (tuple(float(v) for v in corner) for corner in self.domain)
            if len(lo) != 3 or len(hi) != 3 or not all(a < b for a, b in zip(lo, hi, strict=True)):
                raise ValueError(
                    "domain must be ((xmin, ymin, zmin), (xmax, ymax, zmax)) with min < max"
                )
            self.domain = (lo, hi)

    # Output-only settings do not change the simulated particles, so they stay
    # out of the state hash: a rerun with another voxel size still resumes.
    _OUTPUT_ONLY = ("merge_distance", "voxel_size", "splat_h", "preset", "calibration_frames")

    def to_dict(self) -> dict:
        """All settings as plain JSON-friendly values."""
        values = dataclasses.asdict(self)
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in values.items()}

    def simulation_hash(self) -> str:
        """Short hash of the settings that decide the particles (for resuming)."""
        chosen = {k: v for k, v in self.to_dict().items() if k not in self._OUTPUT_ONLY}
        text = json.dumps(chosen, sort_keys=True, default=list)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    @classmethod
    def from_preset(cls, name: str | None, **overrides) -> FoamSettings:
        """Settings of a named preset, with keyword overrides on top.

        Parameters
        ----------
        name : str or None
            One of :data:`PRESETS` (``calm``, ``breaking``, ``violent``; the
            aliases ``breaking-waves`` and ``violent-impact`` work too), or
            None for the defaults (= ``breaking``).
        **overrides
            Any attribute of :class:`FoamSettings`; None values are ignored.

        Examples
        --------
        >>> FoamSettings.from_preset("calm").k_ta
        15.0
        """
        values = {}
        if name is not None:
            key = PRESET_ALIASES.get(name, name)
            if key not in PRESETS:
                raise ValueError(f"unknown preset {name!r}; choose one of {sorted(PRESETS)}")
            values.update(PRESETS[key])
            values["preset"] = key
        values.update({k: v for k, v in overrides.items() if v is not None})
        return cls(**values)


# Presets change rates, automatic fractions and lifetimes, never absolute
# thresholds, so each one works at any scale.
PRESETS = {
    "calm": {
        "auto_low": 0.3,
        "k_ta": 15.0,
        "k_wc": 25.0,
        "lifetime_min": 0.5,
        "lifetime_max": 2.0,
    },
    "breaking": {},
    "violent": {
        "auto_low": 0.05,
        "k_ta": 100.0,
        "k_wc": 60.0,
        "lifetime_min": 1.5,
        "lifetime_max": 6.0,
        "k_b": 1.0,
    },
}
PRESET_ALIASES = {"breaking-waves": "breaking", "violent-impact": "violent", "default": "breaking"}
