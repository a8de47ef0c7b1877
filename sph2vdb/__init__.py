"""sph2vdb: SPH particle sequences to OpenVDB volumes, foam and realistic Blender renders."""

from .errors import InputError, OutputError, Sph2VdbError
from .frame import ParticleFrame
from .io import read_particles
from .pipeline.convert import ConvertSummary, convert
from .pipeline.settings import ConvertSettings
from .version import __version__

__all__ = [
    "ConvertSettings",
    "ConvertSummary",
    "convert",
    "generate_foam",
    "InputError",
    "OutputError",
    "ParticleFrame",
    "Sph2VdbError",
    "__version__",
    "read_particles",
]


def __getattr__(name):
    # ``sph2vdb.generate_foam``, foam over a sequence beside ``convert``: loaded when first
    # used, so ``import sph2vdb`` does not load the foam generator's kernels.
    if name == "generate_foam":
        from .pipeline.foam import generate_foam

        return generate_foam
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
