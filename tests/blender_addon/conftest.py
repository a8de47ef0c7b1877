"""The add-on's shared fixture: an empty Blender scene with the add-on registered."""

from __future__ import annotations

import pytest


@pytest.fixture()
def addon():
    """An empty scene with the add-on registered (unregistered afterwards)."""
    bpy = pytest.importorskip("bpy")
    import blender_addon

    bpy.ops.wm.read_factory_settings(use_empty=True)
    blender_addon.register()
    yield blender_addon
    blender_addon.unregister()
