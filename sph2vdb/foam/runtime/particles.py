"""The diffuse particles themselves: a struct of arrays with a persistent id each.

:class:`ParticlePool` holds them through one frame's sub-steps: arrays with
room for the newborn, where particles that die are only flagged, so a
sub-step neither copies nor reallocates the particles; the frame's end
gathers the survivors once.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..physics.classify import DEAD, TYPE_NAMES
from ..search.scratch import fresh
from ..search.threads import take_all


@dataclass
class DiffuseParticles:
    """Diffuse particles at one instant.

    Attributes
    ----------
    positions, velocities : ndarray of float64, shape (M, 3)
        m and m/s (double precision so long ballistic flights stay exact).
    types : ndarray of uint8, shape (M,)
        0 spray, 1 foam, 2 bubble.
    lifetime : ndarray of float64, shape (M,)
        Seconds of foam life left.
    radius : ndarray of float32, shape (M,)
        Sphere radius (m).
    ids : ndarray of int64, shape (M,)
        Unique, increasing in order of birth.
    """

    positions: np.ndarray
    velocities: np.ndarray
    types: np.ndarray
    lifetime: np.ndarray
    radius: np.ndarray
    ids: np.ndarray

    @classmethod
    def empty(cls) -> DiffuseParticles:
        return cls(
            np.zeros((0, 3)),
            np.zeros((0, 3)),
            np.zeros(0, np.uint8),
            np.zeros(0),
            np.zeros(0, np.float32),
            np.zeros(0, np.int64),
        )

    def __len__(self) -> int:
        return len(self.ids)

    def copy(self) -> DiffuseParticles:
        return DiffuseParticles(*(np.array(a, copy=True) for a in self._arrays()))

    def _arrays(self):
        return (self.positions, self.velocities, self.types, self.lifetime, self.radius, self.ids)

    def select(self, mask: np.ndarray) -> DiffuseParticles:
        """The particles where ``mask`` is true, or at the indices ``mask`` holds, in that order."""
        mask = np.asarray(mask)
        index = np.flatnonzero(mask) if mask.dtype == bool else mask.astype(np.int64)
        return DiffuseParticles(*take_all(self._arrays(), index))

    def extend(self, other: DiffuseParticles) -> DiffuseParticles:
        """These particles followed by ``other``'s."""
        return DiffuseParticles(
            *(np.concatenate([a, b]) for a, b in zip(self._arrays(), other._arrays(), strict=True))
        )

    def counts(self) -> dict[str, int]:
        """Number of particles of each type, by name."""
        per_type = np.bincount(self.types, minlength=3)
        return {name: int(per_type[k]) for k, name in enumerate(TYPE_NAMES)}

    def to_arrays(self, prefix: str = "") -> dict[str, np.ndarray]:
        """The arrays under fixed names, for ``np.savez``."""
        names = ("positions", "velocities", "types", "lifetime", "radius", "ids")
        return {prefix + n: a for n, a in zip(names, self._arrays(), strict=True)}

    @classmethod
    def from_arrays(cls, arrays, prefix: str = "") -> DiffuseParticles:
        """Inverse of :meth:`to_arrays` (checks that the lengths agree)."""
        p = cls(
            np.asarray(arrays[prefix + "positions"], np.float64).reshape(-1, 3),
            np.asarray(arrays[prefix + "velocities"], np.float64).reshape(-1, 3),
            np.asarray(arrays[prefix + "types"], np.uint8),
            np.asarray(arrays[prefix + "lifetime"], np.float64),
            np.asarray(arrays[prefix + "radius"], np.float32),
            np.asarray(arrays[prefix + "ids"], np.int64),
        )
        if len({len(a) for a in p._arrays()}) != 1:
            raise ValueError("diffuse particle arrays differ in length")
        return p


class ParticlePool:
    """Working copy of the diffuse particles during one frame's sub-steps.

    Parameters
    ----------
    particles : DiffuseParticles
        Copied (the originals stay untouched, so a failed step changes nothing).
    scratch : Scratch, optional
        Where to take the arrays from (an earlier frame's, no longer used).

    Attributes
    ----------
    n : int
        Slots in use (alive or dead).
    alive : int
        Particles not removed.
    """

    def __init__(self, particles: DiffuseParticles, scratch=None):
        n = len(particles)
        self._take = fresh if scratch is None else scratch.take
        # Room for the newborn from the start: growing copies every particle.
        self._grow_to(n + n // 2, None)
        self.n = self.alive = n
        for mine, theirs in zip(self._arrays, particles._arrays(), strict=True):
            mine[:n] = theirs
        self._arrays[2][:n] = 0  # any type but DEAD: every sub-step classifies afresh

    def _grow_to(self, capacity: int, old) -> None:
        capacity = max(capacity, 4096)
        take = self._take if old is None else fresh  # growing: the old arrays are still read
        arrays = (
            take("pool positions", 3 * capacity, np.float64).reshape(capacity, 3),
            take("pool velocities", 3 * capacity, np.float64).reshape(capacity, 3),
            take("pool types", capacity, np.uint8),
            take("pool lifetime", capacity, np.float64),
            take("pool radius", capacity, np.float32),
            take("pool ids", capacity, np.int64),
        )
        if old is not None:
            for new, a in zip(arrays, old, strict=True):
                new[: self.n] = a[: self.n]
        self._arrays = arrays

    def views(self) -> tuple:
        """Positions, velocities, types, lifetime, radius and ids of the used slots."""
        return tuple(a[: self.n] for a in self._arrays)

    def append(self, positions, velocities, lifetime, radius, ids) -> None:
        """Add newborn particles (type foam) after the used slots."""
        m = len(ids)
        if m == 0:
            return
        if self.n + m > len(self._arrays[5]):
            self._grow_to((self.n + m) * 3 // 2, self._arrays)
        end = self.n + m
        pos, vel, types, life, rad, ident = self._arrays
        pos[self.n : end] = positions
        vel[self.n : end] = velocities
        types[self.n : end] = 1
        life[self.n : end] = lifetime
        rad[self.n : end] = radius
        ident[self.n : end] = ids
        self.n = end
        self.alive += m

    def removed(self, count: int) -> None:
        """Note ``count`` more particles flagged dead."""
        self.alive -= count

    def alive_mask(self) -> np.ndarray:
        """Which used slots hold live particles."""
        return self._arrays[2][: self.n] != DEAD

    def take(self, index: np.ndarray) -> DiffuseParticles:
        """The particles at ``index`` (slot numbers), as new arrays."""
        return DiffuseParticles(*take_all(self.views(), np.asarray(index, np.int64)))
