"""sph2vdb: SPH particle sequences to OpenVDB volumes, foam and realistic Blender renders."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("sph2vdb")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+source"

from .errors import InputError, OutputError, Sph2VdbError
from .frame import ParticleFrame
from .io import read_particles
from .pipeline.convert import ConvertSummary, convert
from .pipeline.settings import ConvertSettings

__all__ = [
    "ConvertSettings",
    "ConvertSummary",
    "convert",
    "InputError",
    "OutputError",
    "ParticleFrame",
    "Sph2VdbError",
    "__version__",
    "read_particles",
]
