"""The foam's later kernels run once on made-up particles, so that Numba compiles and caches them.

A first foam run on an empty cache compiled every kernel in one process, one
after the other: the potentials of the thresholds' pass, the fluid grid of the
first frame, then the emission, the advection and the merge of the first frame
that moves (about 14 CPU s on the sample).  The run's warm-up
(:func:`sph2vdb.pipeline.warmup.foam_kernels`) runs :data:`PARTS` in two helper
processes meanwhile, while the generator compiles the potentials: they emit,
move, sample and merge a few made-up particles through the same public functions
the generator calls (those fix the kernels' argument types), so the generator
loads those kernels instead of compiling them.
"""

from __future__ import annotations

import numpy as np

from ..physics.advection import advance, sample
from ..physics.emission import emission_counts, emit, initial_carry
from ..physics.merge import merge_spheres
from ..search.fluidgrid import FluidGrid
from .particles import DiffuseParticles, ParticlePool


def made_up_particles(fluid: np.ndarray) -> DiffuseParticles:
    """A few foam particles beside ``fluid``, with the arrays the generator's pool holds."""
    n = 8
    positions = fluid[:n].astype(np.float64) + 0.001
    return DiffuseParticles(
        positions,
        np.zeros((n, 3)),
        np.ones(n, np.uint8),
        np.ones(n),
        np.full(n, 0.002, np.float32),
        np.arange(n, dtype=np.int64),
    )


def compile_motion() -> None:
    """Bin a made-up fluid, advance, sample and merge made-up foam particles in it."""
    axis = np.arange(4, dtype=np.float32) * np.float32(0.02)
    fluid = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3)
    grid = FluidGrid(fluid, np.zeros_like(fluid), 0.04, 0.01)
    grid.bin(0.0)
    foam = made_up_particles(fluid)
    pool = ParticlePool(foam, None)
    pos, vel, types, life, _, _ = pool.views()
    box = (np.full(3, -1.0), np.full(3, 1.0))
    advance(pos, vel, types, life, grid, 0.01, (0.0, 0.0, -9.81), 0.5, 0.5, 6, 20, box, True)
    kept = pool.take(grid.order(pool.views()[0], pool.alive_mask()))
    sample(grid, kept.positions, velocity=False)
    merge_spheres(kept.positions, kept.velocities, kept.radius, kept.types, kept.ids, 0.01)


def compile_emission() -> None:
    """Draw the emission counts of a few made-up fluid particles and place what they emit."""
    n = 8
    keys = np.arange(n, dtype=np.int64)
    carry = initial_carry(keys, 0)
    counts, _ = emission_counts(np.full(n, 100.0), 0.01, carry, seed=0, stream=1, keys=keys)
    fluid = np.zeros((n, 3), np.float32)
    emit(fluid, fluid + np.float32(1.0), np.full(n, 0.005), counts, np.full(n, 0.5), 0.01,
         seed=0, stream=1, keys=keys, spread=0.1, lifetime=(1.0, 2.0), lifetime_jitter=0.1,
         radius=0.002, radius_jitter=0.1)  # fmt: skip


#: What each helper process of the warm-up compiles.
PARTS = {"foam-motion": compile_motion, "foam-emission": compile_emission}
