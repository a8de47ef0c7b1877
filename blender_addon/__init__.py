"""sph2vdb for Blender: import SPH simulations converted to OpenVDB, with realistic water.

Works as a Blender extension (``blender_manifest.toml``) and as the plain package
``blender_addon`` (``import blender_addon; blender_addon.register()``).  The Python API is
:func:`blender_addon.importer.import_simulation`.
"""

from __future__ import annotations

import importlib

# Registered in this order, unregistered in reverse.  render_setup, export_scene and
# job_scene drive headless jobs and register nothing, so they are not listed.
_MODULES = (
    "properties",
    "operators",
    "panels",
    "bodies",
    "compositing",
)

_registered: list = []


def _modules():
    return [importlib.import_module(f".{name}", __package__) for name in _MODULES]


def register():
    """Register every module; safe to call again after :func:`unregister`."""
    if _registered:
        return
    try:
        for module in _modules():
            module.register()
            _registered.append(module)
    except Exception:
        # Leave Blender as it was if one module fails, so a retry starts clean.
        unregister()
        raise


def unregister():
    """Unregister what :func:`register` registered, in reverse order."""
    while _registered:
        _registered.pop().unregister()
