"""Diffuse material (spray, foam, bubbles) generated from SPH frames after the fact.

The method is section V of "Advanced fluid visualisation with DualSPHysics and Blender"
(after Ihmsen et al. 2012): per fluid
particle potentials for trapped air, wave crests and kinetic energy, emission
in a cylinder along the velocity, classification by fluid neighbour count, and
type-specific motion and lifetime.

Typical use::

    from sph2vdb import read_particles
    from sph2vdb.foam import FoamGenerator, FoamSettings

    gen = FoamGenerator(FoamSettings.from_preset("breaking", seed=1))
    gen.calibrate(read_particles(p) for p in paths)   # automatic thresholds
    for number, path in enumerate(paths):
        result = gen.step(read_particles(path), number)
        print(result.summary())
"""

from .physics.potentials import Potentials, compute_potentials
from .physics.thresholds import Thresholds, clamp_potential
from .runtime.generator import FoamGenerator, FoamResult
from .runtime.output import describe_diffuse_file, write_frame
from .runtime.particles import DiffuseParticles
from .settings import PRESETS, FoamSettings

__all__ = [
    "PRESETS",
    "DiffuseParticles",
    "FoamGenerator",
    "FoamResult",
    "FoamSettings",
    "Potentials",
    "Thresholds",
    "clamp_potential",
    "compute_potentials",
    "describe_diffuse_file",
    "write_frame",
]
