"""The diffuse-material generator: feed it frames in order, get diffuse particles back.

One call of :meth:`FoamGenerator.step` covers the interval from the previous
frame to this one, in sub-steps.  In each sub-step the fluid is taken at
``x(t) = x_k - (t_k - t) v_k`` (frame k's particles moved back along their own
velocity), so diffuse particles meet the fluid where it was at that instant,
not where it will be at the end of the interval:

1. every diffuse particle counts its fluid neighbours (type) and samples the
   fluid velocity, then moves by its type's rule; foam ages;
2. particles at the end of their life or outside the domain are removed;
3. fluid particles emit new particles at their sub-step positions.

After the last sub-step every particle is classified once more against frame
k, so the types returned are those at the frame's time.  The first frame only
sets the clock: there is no interval before it, so it emits nothing.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np

from ...boxes import bounds, inside
from ...errors import InputError
from ...frame import ParticleFrame
from ...io.spacing import particle_volumes
from ...output_layout import frame_time
from ...splat.grids import Waits
from ..physics.advection import advance, sample
from ..physics.case import CaseFacts, resolve_case
from ..physics.classify import classify_counts
from ..physics.emission import emission_counts, emission_rates, emit, initial_carry
from ..physics.potentials import Potentials, potentials_in_cell_order
from ..physics.thresholds import (
    Thresholds,
    auto_thresholds,
    clamp_potential,
    explicit_thresholds,
    floors,
    frame_maxima,
)
from ..search.fluidgrid import FluidGrid
from ..search.scratch import Scratch
from ..search.threads import threads_for
from ..settings import FoamSettings
from .particles import DiffuseParticles, ParticlePool

log = logging.getLogger(__name__)

_NO_INTERVAL = "frame has no time and the case gives no output interval; pass dt (--dt SECONDS)"

_ID_NAMES = ("Idp", "idp", "id", "ID", "Id", "ids")
_STREAMS_PER_STEP = 1024  # random-number streams reserved for the sub-steps of one frame


@dataclass
class FoamResult:
    """What one :meth:`FoamGenerator.step` produced.

    Attributes
    ----------
    number : int or None
        Frame number, when given.
    time : float
        Frame time (s).
    particles : DiffuseParticles
        Every diffuse particle alive at ``time``, a snapshot the generator
        will not modify.  They are stored in a spatial (cell) order, which
        keeps the searches fast; ``ids`` identify particles across frames.
    generated, expired, lost : int
        Particles born during the interval, removed at the end of their life,
        removed (or clamped, with ``boundary="clamp"``: 0) at the domain's edge.
    substeps : int
        Sub-steps of the interval (0 for the first frame).
    thresholds : Thresholds
        Ranges used for this frame.
    maxima : dict
        Largest trapped-air, wave-crest and kinetic potential of the frame
        (trapped air and crest among the particles fast enough to emit, when
        the ranges are fixed).
    fluid : int
        Fluid particles in the frame.
    """

    number: int | None
    time: float
    particles: DiffuseParticles
    generated: int
    expired: int
    lost: int
    substeps: int
    thresholds: Thresholds
    maxima: dict
    fluid: int
    capped: bool = False

    @property
    def counts(self) -> dict[str, int]:
        """Alive particles per type (``spray``, ``foam``, ``bubble``)."""
        return self.particles.counts()

    def summary(self) -> str:
        """One line: frame, time, generated, alive per type."""
        c = self.counts
        label = f"frame {self.number}" if self.number is not None else "frame"
        return (
            f"{label} t={self.time:.4g} s: +{self.generated:,} generated, "
            f"-{self.expired:,} expired, -{self.lost:,} left the domain; "
            f"alive {len(self.particles):,} "
            f"(spray {c['spray']:,}, foam {c['foam']:,}, bubble {c['bubble']:,})"
        )


@dataclass
class _Clock:
    time: float | None = None
    number: int | None = None
    steps: int = 0


@dataclass
class _State:
    """Everything that carries over from one frame to the next."""

    particles: DiffuseParticles = field(default_factory=DiffuseParticles.empty)
    clock: _Clock = field(default_factory=_Clock)
    next_id: int = 0
    carry_keys: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    carry_values: np.ndarray = field(default_factory=lambda: np.zeros(0))
    maxima: list = field(default_factory=list)
    bounds: tuple | None = None


def frame_keys(frame: ParticleFrame) -> tuple[np.ndarray, bool]:
    """Persistent fluid particle ids (``Idp`` ...) and whether the file had them."""
    for name in _ID_NAMES:
        if name in frame.arrays:
            return np.asarray(frame.arrays[name]).astype(np.int64), True
    return np.arange(len(frame), dtype=np.int64), False


#: What moving or sampling diffuse particles, and emitting them, wait for first: the warm-up's
#: helpers compiling those kernels (:mod:`sph2vdb.foam.runtime.warmup`).
before_motion = Waits()
before_emission = Waits()


class FoamGenerator:
    """Generate spray, foam and bubbles from a sequence of fluid frames.

    Parameters
    ----------
    settings : FoamSettings, optional
        Defaults to ``FoamSettings()`` (automatic thresholds).
    thresholds : Thresholds, optional
        Fixed ranges; when omitted, explicit mode uses the settings' ranges and
        automatic mode uses :meth:`calibrate` if it was called, else the mean
        of the per-frame maxima of the frames seen so far ("online").

    Examples
    --------
    >>> from sph2vdb import read_particles                      # doctest: +SKIP
    >>> frames = [read_particles(p) for p in paths]             # doctest: +SKIP
    >>> gen = FoamGenerator(FoamSettings(seed=1))               # doctest: +SKIP
    >>> gen.calibrate(frames)                                   # doctest: +SKIP
    >>> for number, frame in enumerate(frames):                 # doctest: +SKIP
    ...     result = gen.step(frame, number)
    ...     print(result.summary())
    """

    def __init__(self, settings: FoamSettings | None = None, thresholds: Thresholds | None = None):
        self.settings = settings or FoamSettings()
        self.settings.validate()
        self._thresholds = thresholds
        if thresholds is None and self.settings.thresholds == "explicit":
            self._thresholds = explicit_thresholds(self.settings)
        self.case: CaseFacts | None = None
        self._state = _State()
        self._scratch = Scratch()  # the sub-steps' working arrays, kept between frames
        # Saved with the state; a driver can fold in whatever else decides the
        # particles (the command adds the calibration frames), so a resume
        # only continues a run that would have made the same particles.
        self.run_key = self.settings.simulation_hash()

    # ------------------------------------------------------------ properties

    @property
    def particles(self) -> DiffuseParticles:
        """The diffuse particles after the last step (do not modify)."""
        return self._state.particles

    @property
    def time(self) -> float | None:
        """Time of the last frame stepped, or None before the first."""
        return self._state.clock.time

    @property
    def number(self) -> int | None:
        """Number of the last frame stepped (when numbers were given)."""
        return self._state.clock.number

    @property
    def thresholds(self) -> Thresholds | None:
        """Fixed or calibrated ranges (None while automatic mode runs online)."""
        return self._thresholds

    def inject(self, particles: DiffuseParticles) -> np.ndarray:
        """Add diffuse particles from elsewhere (a script, another tool); returns their new ids.

        Their ``ids`` are replaced by fresh ones; types are re-derived at the next step.
        """
        st = self._state
        ids = np.arange(st.next_id, st.next_id + len(particles), dtype=np.int64)
        added = particles.copy()
        added.ids = ids
        st.particles = st.particles.extend(added)
        st.next_id += len(particles)
        return ids

    # ------------------------------------------------------------ calibration

    def calibrate(self, frames, progress=None) -> Thresholds:
        """Automatic mode's first pass: set the ranges from a sequence's per-frame maxima.

        Parameters
        ----------
        frames : iterable of ParticleFrame
            The frames (or a subset of them) to look at.
        progress : callable, optional
            Called with ``(done, frame)`` after each frame.

        Returns
        -------
        Thresholds
            Also kept by the generator for every later step.
        """
        maxima = []
        for done, frame in enumerate(frames, start=1):
            self.check_frame(frame)
            if self.case is None:
                self.case = resolve_case(frame, self.settings)
            with threads_for(len(frame)):
                _, pots = self._potentials(frame)
            maxima.append(frame_maxima(pots))
            if progress is not None:
                progress(done, frame)
        if not maxima:
            raise ValueError("calibrate needs at least one frame")
        self._thresholds = auto_thresholds(maxima, self.settings, self._floors(), "auto")
        return self._thresholds

    def _floors(self) -> dict:
        c = self.case
        return floors(c.dp, c.h, c.gravity, self.settings.kernel)

    # ------------------------------------------------------------ stepping

    def check_frame(self, frame: ParticleFrame) -> None:
        """Raise :class:`InputError` for a frame the generator cannot use.

        That is a frame without particles, without velocities, or with NaN or
        infinite values.
        """
        if len(frame) == 0:
            raise InputError(frame.source or "<frame>", "frame has no fluid particles")
        if frame.velocity is None:
            raise InputError(
                frame.source or "<frame>",
                "frame has no velocity array; the foam generator needs particle velocities",
            )
        frame.check_finite()

    def check_clock(self, frame: ParticleFrame) -> None:
        """Raise :class:`InputError` when frames like ``frame`` cannot be put on a clock.

        A frame without a time of its own needs the output interval (``dt``, else the case's
        ``TimeOut``); a sequence lacking both fails at its second frame, so a caller checks
        its first frame up front, before the long first pass.
        """
        if frame.time is not None or self.settings.dt:
            return
        case = self.case or resolve_case(frame, self.settings)
        if case.time_out is None:
            raise InputError(frame.source or "<frame>", _NO_INTERVAL)

    def _frame_time(self, frame: ParticleFrame, number: int | None) -> float:
        dt = self.settings.dt or (self.case.time_out if self.case else None)
        t = frame_time(frame.time, number, dt)
        if t is not None:
            return t
        last = self._state.clock.time
        if dt is None and last is None:
            return 0.0  # the first frame only starts the clock
        if dt is None:
            raise InputError(frame.source or "<frame>", _NO_INTERVAL)
        return 0.0 if last is None else last + dt  # no frame number: one interval on

    def _potentials(self, frame: ParticleFrame, min_kinetic=None) -> tuple[np.ndarray, Potentials]:
        s = self.settings
        volumes = particle_volumes(frame, self.case.dp)
        return potentials_in_cell_order(
            frame.positions,
            frame.velocity,
            volumes,
            self.case.h,
            kernel_name=s.kernel,
            surface_threshold=s.surface_threshold,
            vn_min=s.vn_min,
            min_kinetic=min_kinetic,
        )

    def _substeps(self, dt: float, velocity: np.ndarray) -> int:
        s = self.settings
        if s.substeps:
            return s.substeps
        vmax = float(np.sqrt((velocity.astype(np.float64) ** 2).sum(axis=1).max()))
        move = s.neighbour_radius * self.case.dp
        return int(min(max(math.ceil(vmax * dt / move), 1), s.max_substeps))

    def _domain(self, state: _State, positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if self.case.domain is not None:
            lo, hi = self.case.domain
            return np.asarray(lo), np.asarray(hi)
        lo, hi = bounds(positions, np.float64)
        if state.bounds is not None:
            lo = np.minimum(lo, state.bounds[0])
            hi = np.maximum(hi, state.bounds[1])
        state.bounds = (lo, hi)
        return lo - self.case.margin, hi + self.case.margin

    def step(self, frame: ParticleFrame, number: int | None = None) -> FoamResult:
        """Advance the diffuse particles to this frame's time.

        Parameters
        ----------
        frame : ParticleFrame
            Fluid particles with velocities; frames must come in increasing time.
        number : int, optional
            Frame number (used for frames without a time, and in the result).

        Returns
        -------
        FoamResult

        Raises
        ------
        InputError
            For a frame without particles or velocities, with NaN values, or
            whose time is not after the previous frame's.  The generator's
            state is left as it was.
        """
        self.check_frame(frame)
        case_is_new = self.case is None
        if case_is_new:
            self.case = resolve_case(frame, self.settings)
        try:
            with threads_for(len(frame) + len(self._state.particles)):
                return self._step(frame, number)
        except InputError:
            if case_is_new and self._state.clock.time is None:
                self.case = None
            raise

    def _step(self, frame: ParticleFrame, number: int | None) -> FoamResult:
        s, case = self.settings, self.case
        old = self._state
        t = self._frame_time(frame, number)
        if old.clock.time is not None and not t > old.clock.time:
            raise InputError(
                frame.source or "<frame>",
                f"time {t:g} s is not after the previous frame's {old.clock.time:g} s "
                "(frames out of order or repeated)",
            )
        # Work on a new state; it replaces the old one only when the step succeeds.
        new = _State(
            clock=_Clock(t, number, old.clock.steps),
            next_id=old.next_id,
            carry_keys=old.carry_keys,
            carry_values=old.carry_values,
            maxima=list(old.maxima),
            bounds=old.bounds,
        )
        thresholds = self._thresholds
        # With known ranges, particles below tau_min of the kinetic energy cannot emit:
        # their trapped air and crest need not be computed.
        order, pots = self._potentials(frame, None if thresholds is None else thresholds.kinetic[0])
        maxima = frame_maxima(pots)
        if thresholds is None:  # automatic mode without a calibration pass
            new.maxima.append(maxima)
            thresholds = auto_thresholds(new.maxima, s, self._floors(), "online")
        positions = frame.positions[order]
        velocity = frame.velocity[order]
        keys, have_ids = frame_keys(frame)
        keys = keys[order]
        lo, hi = self._domain(new, positions)
        radius = s.neighbour_radius * case.dp
        pool = ParticlePool(old.particles, self._scratch)

        generated = expired = lost = substeps = 0
        capped = False
        if old.clock.time is None:
            grid = FluidGrid(positions, velocity, radius, scratch=self._scratch)
            grid.bin(0.0)
        else:
            dt = t - old.clock.time
            substeps = self._substeps(dt, velocity)
            rate, intensity = emission_rates(
                clamp_potential(pots.trapped_air, *thresholds.trapped_air),
                clamp_potential(pots.wave_crest, *thresholds.wave_crest),
                clamp_potential(pots.kinetic, *thresholds.kinetic),
                s.k_ta,
                s.k_wc,
            )
            before_emission()
            carry = _lookup(old.carry_keys, old.carry_values, keys, s.seed) if have_ids else None
            volumes = np.broadcast_to(particle_volumes(frame, case.dp), (len(frame),))[order]
            r_v = np.cbrt(3.0 * np.asarray(volumes, np.float64) / (4.0 * math.pi))
            h_sub = dt / substeps
            # One grid for the frame, filled anew each sub-step (the fluid moves).
            grid = FluidGrid(positions, velocity, radius, (substeps - 1) * h_sub, self._scratch)
            for k in range(1, substeps + 1):
                back = (substeps - k) * h_sub
                fluid_at = grid.bin(back)
                n_exp, n_lost = self._move(pool, grid, h_sub, lo, hi)
                expired += n_exp
                lost += n_lost
                stream = new.clock.steps * _STREAMS_PER_STEP + k
                counts, carry = emission_counts(
                    rate, h_sub, carry, seed=s.seed, stream=stream, keys=keys
                )
                if case.domain is not None:
                    # A domain the user chose limits where foam is born too, not only where
                    # it lives (such a particle would be written before its first move).
                    counts = np.where(inside(fluid_at, lo, hi), counts, 0)
                counts, hit_cap = _cap(counts, s.max_particles - pool.alive)
                capped |= hit_cap
                born = emit(
                    fluid_at,
                    velocity,
                    r_v,
                    counts,
                    intensity,
                    h_sub,
                    seed=s.seed,
                    stream=stream,
                    keys=keys,
                    spread=s.spread,
                    lifetime=(s.lifetime_min, s.lifetime_max),
                    lifetime_jitter=s.lifetime_jitter,
                    radius=s.radius or 0.2 * case.dp,
                    radius_jitter=s.radius_jitter,
                )
                m = len(born.radius)
                ids = np.arange(new.next_id, new.next_id + m, dtype=np.int64)
                new.next_id += m
                generated += m
                pool.append(born.positions, born.velocities, born.lifetime, born.radius, ids)
            if have_ids:
                sort = np.argsort(keys, kind="stable")
                new.carry_keys, new.carry_values = keys[sort], carry[sort]
            new.clock.steps += 1
        if capped:
            log.warning("foam: emission capped at max_particles=%d", s.max_particles)
        # The survivors in cell order (fast searches next frame), typed at the
        # frame's own time: the grid holds the frame's own fluid now (back = 0).
        p = pool.take(grid.order(pool.views()[0], pool.alive_mask()))
        if len(p):
            before_motion()
            counts, _ = sample(grid, p.positions, velocity=False)
            p.types = classify_counts(counts, s.spray_max, s.bubble_min)
        new.particles = p
        self._state = new
        return FoamResult(
            number,
            t,
            p.copy(),
            generated,
            expired,
            lost,
            substeps,
            thresholds,
            maxima,
            len(frame),
            capped,
        )

    def _move(self, pool: ParticlePool, grid: FluidGrid, dt: float, lo, hi) -> tuple[int, int]:
        """Classify, move and age the particles over one sub-step; flag the dead.

        Returns the numbers expired and lost.
        """
        if pool.alive == 0:
            return 0, 0
        before_motion()
        s = self.settings
        pos, vel, types, life, _, _ = pool.views()
        expired, lost, removed = advance(
            pos, vel, types, life, grid, dt, self.case.gravity, s.k_b, s.k_d,
            s.spray_max, s.bubble_min, (lo, hi), s.boundary == "clamp",
        )  # fmt: skip
        pool.removed(removed)
        return expired, lost

    # ------------------------------------------------------------ state

    def state_dict(self) -> dict:
        """Everything needed to resume: JSON-friendly ``meta`` and numpy ``arrays``."""
        st = self._state
        meta = {
            "format": 1,
            "settings_hash": self.settings.simulation_hash(),
            "run_key": self.run_key,
            "settings": self.settings.to_dict(),
            "thresholds": None if self._thresholds is None else self._thresholds.to_dict(),
            "case": None if self.case is None else self.case.to_dict(),
            "time": st.clock.time,
            "number": st.clock.number,
            "steps": st.clock.steps,
            "next_id": st.next_id,
            "maxima": st.maxima,
            "bounds": None if st.bounds is None else [list(b) for b in st.bounds],
        }
        arrays = st.particles.to_arrays("p_")
        arrays["carry_keys"] = st.carry_keys
        arrays["carry_values"] = st.carry_values
        return {"meta": meta, "arrays": arrays}

    def save(self, path) -> None:
        """Save the state to an ``.npz`` file (see :mod:`~sph2vdb.foam.runtime.state`)."""
        from .state import save_state

        save_state(path, self.state_dict())

    @classmethod
    def load(cls, path, settings: FoamSettings | None = None) -> FoamGenerator:
        """A generator that continues from a state file saved with the same settings.

        Examples
        --------
        >>> gen = FoamGenerator.load("out/foam_state/state_0041.npz", settings)  # doctest: +SKIP
        >>> result = gen.step(next_frame, 42)                                      # doctest: +SKIP
        """
        from .state import load_state

        gen = cls(settings)
        gen.load_state_dict(load_state(path))
        return gen

    def load_state_dict(self, state: dict) -> None:
        """Restore a :meth:`state_dict` (the settings must hash the same).

        Raises
        ------
        ValueError
            When the state was made with other settings.
        """
        meta, arrays = state["meta"], state["arrays"]
        if meta.get("settings_hash") != self.settings.simulation_hash():
            raise ValueError("the saved state was made with other settings")
        particles = DiffuseParticles.from_arrays(arrays, "p_")
        if meta["thresholds"] is not None:
            self._thresholds = Thresholds.from_dict(meta["thresholds"])
        self.case = None if meta["case"] is None else CaseFacts.from_dict(meta["case"])
        self.run_key = meta.get("run_key", self.run_key)
        bounds = meta.get("bounds")
        self._state = _State(
            particles=particles,
            clock=_Clock(meta["time"], meta["number"], int(meta["steps"])),
            next_id=int(meta["next_id"]),
            carry_keys=np.asarray(arrays["carry_keys"], np.int64),
            carry_values=np.asarray(arrays["carry_values"], np.float64),
            maxima=list(meta["maxima"]),
            bounds=None if bounds is None else (np.asarray(bounds[0]), np.asarray(bounds[1])),
        )


def _lookup(keys: np.ndarray, values: np.ndarray, wanted: np.ndarray, seed: int) -> np.ndarray:
    """``values`` at ``wanted`` keys (sorted ``keys``); a seeded start for keys not seen before."""
    out = initial_carry(wanted, seed)
    if len(keys) == 0:
        return out
    at = np.minimum(np.searchsorted(keys, wanted), len(keys) - 1)
    hit = keys[at] == wanted
    out[hit] = values[at[hit]]
    return out


def _cap(counts: np.ndarray, room: int) -> tuple[np.ndarray, bool]:
    """Trim emission counts (in particle order) so at most ``room`` particles are born."""
    room = max(int(room), 0)
    total = int(counts.sum())
    if total <= room:
        return counts, False
    before = np.cumsum(counts) - counts
    return np.clip(room - before, 0, counts), True
