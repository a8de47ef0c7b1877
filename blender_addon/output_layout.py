"""The output folder's contract, shared with the converter without importing it.

The rules (file names, the manifest, ``bodies.json``, the job tags, the particle suffixes,
the foam defaults) are written once, in ``sph2vdb/output_layout.py``, which uses the
standard library only.  This module loads that file by its path and exposes its names; it
never imports the ``sph2vdb`` package (Blender's Python need not have numpy, Numba or the
converter).  Where the file is found:

- in the extension zip: ``_output_layout.py`` beside this module, the copy that
  ``blender_addon/build.py`` packs (``tests/test_layout.py`` checks it is the same file);
- in a source tree or a pip install: ``../sph2vdb/output_layout.py``, next door.
"""

from __future__ import annotations

import importlib.util
import os
import sys

PACKED = "_output_layout.py"
SOURCE = os.path.join(os.pardir, "sph2vdb", "output_layout.py")


def contract_path() -> str:
    """The file the add-on takes the contract from (the packed copy first)."""
    here = os.path.dirname(os.path.abspath(__file__))
    for candidate in (os.path.join(here, PACKED), os.path.join(here, SOURCE)):
        if os.path.isfile(candidate):
            return os.path.normpath(candidate)
    raise ImportError(f"the output-folder contract is missing: neither {PACKED} nor {SOURCE}")


def _load():
    name = __name__ + "_rules"
    spec = importlib.util.spec_from_file_location(name, contract_path())
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # before running it, as dataclasses and pickling expect
    spec.loader.exec_module(module)
    return module


rules = _load()
globals().update({k: v for k, v in vars(rules).items() if not k.startswith("_")})
