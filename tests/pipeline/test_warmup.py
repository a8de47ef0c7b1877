"""The first-run warm-up: what its helpers compile; the sample's steps wait for their helpers."""

from __future__ import annotations

import importlib
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from sph2vdb.pipeline import warmup
from sph2vdb.pipeline.settings import ConvertSettings
from sph2vdb.splat import levelset


def test_the_denoising_helpers_table_is_the_level_sets():
    _, coords = warmup._sphere_tiles()
    np.testing.assert_array_equal(
        warmup._block_neighbours(coords), levelset.neighbour_table(coords)
    )


def test_helpers_by_settings():
    assert warmup._parts(ConvertSettings(surface_denoise=3.0)) == ["gather", "bandfilter"]
    assert warmup._parts(ConvertSettings(surface_denoise=0.0)) == ["gather"]


def test_helpers_are_forked_only_from_a_single_thread(monkeypatch):
    """A fork copies only its own thread: with another one alive, the helpers are new
    interpreters, and a forked helper reports its exit status as a process's would."""
    import threading

    from numba.np.ufunc import parallel

    monkeypatch.setattr(parallel, "_is_initialized", False)
    if threading.active_count() == 1:
        assert warmup._can_fork()
    release = threading.Event()
    other = threading.Thread(target=release.wait)
    other.start()
    try:
        assert not warmup._can_fork()
    finally:
        release.set()
        other.join()
    monkeypatch.setattr(parallel, "_is_initialized", True)  # Numba's thread pool is running
    assert not warmup._can_fork()
    failing = warmup._fork_helper(["no-such-part", "null"])
    assert failing.wait() == 1 and failing.wait() == 1


def test_the_binning_compiles_while_the_helpers_do_and_each_step_waits_for_its_own(monkeypatch):
    """A real splat under the warm-up: the binning runs at once; then the level set's own
    compile on made-up tiles, whose band waits for nothing; the gather after its helper, the
    level set's band after the filter's helper.

    The binning looks tiles up with the level set's neighbour table too, so a wait put in
    front of the table held everything back until the helpers were done.
    """
    import sph2vdb.splat as splat

    events = []

    class Helper:
        def __init__(self, name):
            self.name = name

        def wait(self):
            events.append(f"{self.name} done")
            return 0

    real_gather, real_layout = splat.gather, splat.layout

    def gather(*args):
        events.append("gather")
        return real_gather(*args)

    def layout(*args):
        events.append("binning")
        return real_layout(*args)

    monkeypatch.setattr(splat, "gather", gather)
    monkeypatch.setattr(splat, "layout", layout)
    g = (np.arange(6, dtype=np.float32) + 0.5) * np.float32(0.02)
    pos = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    real_band = levelset.band_domain

    def band_domain(*args):
        events.append("band")
        return real_band(*args)

    def meanwhile():
        events.append("level set here")
        warmup._compile_part("levelset", ConvertSettings(dp=0.02).resolved(None))

    monkeypatch.setattr(levelset, "band_domain", band_domain)
    helpers = {"gather": Helper("gather"), "bandfilter": Helper("bandfilter")}
    with warmup._steps_after(helpers, meanwhile):
        grids = splat.splat_frame(pos, voxel_size=0.01, h=0.02, volumes=0.02**3)
    expected = ["binning", "gather", "level set here", "band", "gather done", "band"]
    assert events[:7] == [*expected, "bandfilter done"], events
    assert (grids["surface"].values < 0).any()  # the real level set ran after the wait
    events.clear()
    splat.splat_frame(pos, voxel_size=0.01, h=0.02, volumes=0.02**3)
    assert events == ["binning", "gather", "band"]  # after the block nothing waits


@pytest.mark.parametrize(
    "settings",
    [
        ConvertSettings(dp=0.01),
        ConvertSettings(dp=0.01, kernel="cubic", surface="spheres", attributes=("Press", "Rhop")),
        ConvertSettings(dp=0.01, surface="colour-field", velocity_voxel_size=0.005),
    ],
    ids=["defaults", "cubic-spheres-attributes", "colour-field-fine-velocity"],
)
def test_the_gather_helper_compiles_the_kernel_the_converter_calls(monkeypatch, settings):
    """The helper's made-up call has the converter's argument types: the same cached kernel."""
    import numba

    gather_module = importlib.import_module("sph2vdb.splat.gather")
    from sph2vdb.pipeline.convert import grids_for_frame

    calls = []
    real = gather_module.in_parts

    def recording(kernel, n, parts, *args):
        calls.append((kernel, tuple(numba.typeof(a) for a in args)))
        return real(kernel, n, parts, *args)

    monkeypatch.setattr(gather_module, "in_parts", recording)
    frame = warmup._sample_frame(settings, None)
    settings = settings.resolved(frame)
    warmup._compile_part("gather", settings)
    for name in settings.attributes:
        frame.arrays[name] = np.ones(len(frame), np.float32)
    grids_for_frame(frame, settings)
    helper, converter = calls[0], calls[-1]
    assert helper[0] is converter[0]  # the same variant
    assert helper[1] == converter[1]  # and the same signature: loaded, not compiled again


# records the kernels this process compiles, then runs the code that follows
_LISTENING = """
import json, sys
from numba.core import event
from sph2vdb.pipeline import warmup

compiled = []

class Listener(event.Listener):
    def on_start(self, e):
        f = e.data["dispatcher"].py_func
        compiled.append(f.__module__.rsplit(".", 1)[-1] + "." + f.__name__)

    def on_end(self, e):
        pass

event.register("numba:compile", Listener())
"""
_FOAM_RUN = (
    _LISTENING
    + """
from sph2vdb.foam import FoamSettings
from sph2vdb.pipeline.foam import generate_foam

before = warmup.kernels_ready(None)
generate_foam(sys.argv[1], sys.argv[2], FoamSettings(), frames="14:17", fog=False)
print(json.dumps({"before": before, "after": warmup.kernels_ready(None), "compiled": compiled}))
"""
)
_CONVERT_RUN = (
    _LISTENING
    + """
from sph2vdb.pipeline.convert import convert
from sph2vdb.pipeline.settings import ConvertSettings

convert(sys.argv[1], sys.argv[2], settings=ConvertSettings(), frames="14:15", bodies=False)
print(json.dumps({"compiled": compiled}))
"""
)
_SAMPLE = os.path.join(os.path.dirname(__file__), "..", "..", "samples", "dambreak_box", "data")


def _first_and_second_run(script: str, tmp_path) -> tuple[dict, dict]:
    """What ``script`` (sample folder, output folder) prints, on an empty cache, then again."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    reports = []
    for out in ("out", "again"):
        argv = [sys.executable, "-c", script, _SAMPLE, str(tmp_path / out)]
        done = subprocess.run(argv, env=env, capture_output=True, check=True, text=True)
        reports.append(json.loads(done.stdout.splitlines()[-1]))
    return reports[0], reports[1]


def test_a_first_conversion_compiles_the_level_set_and_loads_what_its_helpers_compiled(tmp_path):
    """On an empty cache the converter compiles the binning and the level set's solver, once;
    the gather, the denoising filter, the walls' cut and the writer come from the helpers."""
    first, again = _first_and_second_run(_CONVERT_RUN, tmp_path)
    here = first["compiled"]
    assert here.count("levelset._sweep") == 1 and "binning._voxel_coords" in here, here
    helpers = ("gather.", "bandfilter.", "walls.", "leaves.")
    assert not [name for name in here if name.startswith(helpers)], here
    assert again["compiled"] == []


def test_a_first_foam_run_loads_the_kernels_its_helpers_compiled(tmp_path):
    """On an empty cache the helpers compile the emission, the advection and the merge while
    this process compiles the potentials; emitting and moving wait for their helpers."""
    first, again = _first_and_second_run(_FOAM_RUN, tmp_path)
    assert not first["before"] and first["after"]
    assert "potentials.colour_and_trapped_air" in first["compiled"]  # compiled here
    helpers = {"emission._dither", "emission._counts", "emission._place", "advection._sweep",
               "advection._axis", "advection._rates", "merge._clusters"}  # fmt: skip
    assert not helpers & set(first["compiled"]), first["compiled"]
    assert again == {"before": True, "after": True, "compiled": []}
