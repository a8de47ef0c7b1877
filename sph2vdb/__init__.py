"""sph2vdb: SPH particle sequences to OpenVDB volumes, foam and realistic Blender renders."""

import os

import numba

# Numba takes TBB for its threads when a system copy is installed; that copy then shadows the
# newer TBB of Blender's OpenVDB module, whose import fails afterwards (an undefined tbb symbol:
# no --compress, no foam grids added to a frame). OpenMP first, as where no TBB is installed;
# NUMBA_THREADING_LAYER(_PRIORITY) still decide when set.
if "NUMBA_THREADING_LAYER_PRIORITY" not in os.environ:
    numba.config.THREADING_LAYER_PRIORITY = ["omp", "workqueue", "tbb"]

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
