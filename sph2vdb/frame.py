"""The one in-memory form every reader returns."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import InputError


@dataclass
class ParticleFrame:
    """Particles of one output step.

    Attributes
    ----------
    positions : ndarray, float32, shape (N, 3)
        Particle centres in metres (or the solver's length unit).
    velocity : ndarray, float32, shape (N, 3), or None
        Particle velocities; None when the file has none.
    arrays : dict of str to ndarray
        Other per-particle arrays under the file's own names (``Rhop``, ``Press``,
        ``Mass``, ``Type``, ``Idp``, ``Mk`` ...), each with N rows.
    time : float or None
        Simulation time of the step in seconds, when the file or case says it.
    source : str
        The file the frame came from (used in messages and VDB metadata).
    meta : dict
        Facts about the case that came with the file (``dp``, ``h``, ``rho0``,
        ``mass``, ``gravity`` ...), when known.
    """

    positions: np.ndarray
    velocity: np.ndarray | None = None
    arrays: dict[str, np.ndarray] = field(default_factory=dict)
    time: float | None = None
    source: str = ""
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        self.positions = np.ascontiguousarray(self.positions, dtype=np.float32).reshape(-1, 3)
        n = len(self.positions)
        if self.velocity is not None:
            self.velocity = np.ascontiguousarray(self.velocity, dtype=np.float32)
            if self.velocity.shape != (n, 3):
                raise InputError(
                    self.source,
                    f"velocity has shape {self.velocity.shape}, expected ({n}, 3)",
                )
        for name, values in self.arrays.items():
            if len(values) != n:
                raise InputError(
                    self.source, f"array {name!r} has {len(values)} values for {n} particles"
                )

    def __len__(self) -> int:
        return len(self.positions)

    def select(self, mask: np.ndarray) -> ParticleFrame:
        """A new frame with only the particles where ``mask`` is true (or at given indices).

        The new frame owns its arrays (copies), whatever ``mask`` selects.
        """
        index = np.asarray(mask)
        n = len(self.positions)
        if index.dtype == np.bool_:
            if index.shape != (n,):
                raise IndexError(f"mask of shape {index.shape} for {n} particles")
            # Indices once, then one take per array: boolean indexing redoes the
            # mask for every array and is 2-3 times slower on a million particles.
            index = np.flatnonzero(index)
            if len(index) and index[-1] - index[0] + 1 == len(index):
                index = slice(int(index[0]), int(index[-1]) + 1)  # one block: plain copies
        elif index.size == 0:
            index = np.zeros(0, np.intp)

        def pick(values: np.ndarray) -> np.ndarray:
            if isinstance(index, slice):
                return values[index].copy()
            return np.take(values, index, axis=0)

        return ParticleFrame(
            positions=pick(self.positions),
            velocity=None if self.velocity is None else pick(self.velocity),
            arrays={k: pick(v) for k, v in self.arrays.items()},
            time=self.time,
            source=self.source,
            meta=dict(self.meta),
        )

    def check_finite(self) -> None:
        """Raise :class:`InputError` when any position (or velocity) is NaN or infinite."""
        if _all_finite(self.positions) and (self.velocity is None or _all_finite(self.velocity)):
            return
        bad = ~np.isfinite(self.positions).all(axis=1)
        if bad.any():
            raise InputError(
                self.source,
                f"{int(bad.sum())} particle positions are NaN or infinite "
                f"(first at index {int(np.argmax(bad))})",
            )
        if self.velocity is not None and not np.isfinite(self.velocity).all():
            raise InputError(self.source, "velocity holds NaN or infinite values")


def _all_finite(values: np.ndarray) -> bool:
    """Whether every value is finite: a NaN makes the minimum NaN, an infinity the min or max.

    Two reductions without temporaries, ten times faster on a million particles than
    ``np.isfinite(values).all()``, which builds a boolean array first.
    """
    if values.size == 0:
        return True
    return bool(np.isfinite(values.min()) and np.isfinite(values.max()))
