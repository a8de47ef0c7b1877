"""OpenVDB's bindings load after Numba has run a parallel kernel, whatever TBB the system has."""

import os
import subprocess
import sys

import pytest

pytestmark = pytest.mark.blender

SCRIPT = """
import numpy as np
import sph2vdb
from numba import njit, prange, threading_layer

@njit(parallel=True)
def total(a):
    s = 0.0
    for i in prange(a.size):
        s += a[i]
    return s

assert total(np.ones(1000)) == 1000.0
from sph2vdb.vdb import load_openvdb
openvdb = load_openvdb()
grid = openvdb.FloatGrid()
print(threading_layer(), type(grid).__name__)
"""


def test_openvdb_loads_after_a_parallel_numba_kernel():
    # a system libtbb (e.g. libtbb-dev) picked by Numba used to shadow bpy's own TBB, and
    # ``import openvdb`` then failed on an undefined tbb symbol
    env = {
        k: v for k, v in os.environ.items() if not k.startswith("NUMBA_THREADING_LAYER")
    }
    run = subprocess.run(
        [sys.executable, "-c", SCRIPT], capture_output=True, text=True, env=env, timeout=300
    )
    assert run.returncode == 0, run.stderr.strip().splitlines()[-1:]
    layer, grid_type = run.stdout.split()
    assert grid_type == "FloatGrid"
    assert layer != "tbb"
