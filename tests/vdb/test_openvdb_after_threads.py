"""OpenVDB's module still imports once Numba's threads have started (a system TBB must not win)."""

import subprocess
import sys

# A fresh interpreter: the splat starts Numba's threads before OpenVDB is first imported, as
# `sph2vdb convert --compress` and the foam generator (adding grids to a frame) do.
SCRIPT = """
import numpy as np
from sph2vdb.splat import splat_frame
from sph2vdb.vdb import load_openvdb, to_openvdb

points = np.random.default_rng(0).uniform(0.0, 0.05, (400, 3)).astype(np.float32)
grids = splat_frame(points, voxel_size=0.005, h=0.01, volumes=1e-6)
grid = to_openvdb(grids["surface"])
print(grid.name, grid.activeVoxelCount() > 0)
"""


def test_openvdb_imports_after_the_splatters_threads_started():
    done = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr.strip().splitlines()[-1:]
    assert done.stdout.split() == ["surface", "True"]
