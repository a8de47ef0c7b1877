"""The sun's glint on calm water in the default look, seen in small Cycles renders.

A still pool (``make_pool``: 1 x 1 x 0.2 m of water, a flat top) imported with the default
look, rendered with its glint and without (``glint=False``).  Where the camera's line of
sight to the water's centre meets the water's top, calm water mirrors the glint's sun.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from helpers.blender_fixtures import LUMA, grow, make_pool, projected_mask, render  # noqa: E402

import blender_addon  # noqa: E402
from blender_addon import glint, importer, lighting  # noqa: E402

pytestmark = pytest.mark.blender

SIZE = (160, 90)
DEPTH = 0.2


def _pixel_of(scene, point):
    """(row, column) of the pixel that sees the world ``point``, top row first."""
    from bpy_extras.object_utils import world_to_camera_view

    u, v, _ = world_to_camera_view(scene, scene.camera, point)
    return int((1.0 - v) * SIZE[1]), int(u * SIZE[0])


def _mirror_point(scene, bounds):
    """Where the camera's line of sight to the water's centre meets the water's top."""
    from mathutils import Vector

    camera = scene.camera.matrix_world.translation
    centre = 0.5 * (Vector(bounds[0]) + Vector(bounds[1]))
    t = (camera.z - DEPTH) / (camera.z - centre.z)
    return camera + t * (centre - camera)


@pytest.fixture(scope="module")
def pool_renders(tmp_path_factory):
    """Linear pixels of the pool with and without its glint, and where it should land."""
    root = tmp_path_factory.mktemp("glint")
    folder = make_pool(root / "pool", depth=DEPTH)
    shots = {}
    for on in (True, False):
        bpy.ops.wm.read_factory_settings(use_empty=True)
        blender_addon.register()
        try:
            made = importer.import_simulation(folder, glint=on)
            scene = bpy.context.scene
            scene.frame_set(1)
            shots[on] = render(root, f"pool_{on}", *SIZE, samples=8)[..., :3] @ LUMA
            water = projected_mask(made["surface"], 1)
            bounds = ((-0.5, -0.5, 0.0), (0.5, 0.5, DEPTH))
            spot = _pixel_of(scene, _mirror_point(scene, bounds))
            # the camera's angle spans the image's longer side
            pixels_per_degree = SIZE[0] / math.degrees(scene.camera.data.angle)
        finally:
            blender_addon.unregister()
    return {
        "luma": shots,
        "water": water,
        "spot": spot,
        "pixels_per_degree": pixels_per_degree,
    }


def _window(luma, spot, radius=2):
    row, col = spot
    return luma[row - radius : row + radius + 1, col - radius : col + radius + 1]


def test_glint_lands_in_the_water(pool_renders):
    r = pool_renders
    row, col = r["spot"]
    assert 0 <= row < SIZE[1] and 0 <= col < SIZE[0], r["spot"]
    # far from the water's edge, so what is compared there is the water's top
    assert _window(r["water"], r["spot"], 4).all(), r["spot"]


def test_calm_water_shows_the_glint_where_it_mirrors_the_sun(pool_renders):
    """Markedly brighter than the water around it with the glint, and not without it.

    Medians: at 8 samples the sun's light through the water leaves bright speckles.
    """
    r = pool_renders
    around = r["water"] & ~grow(_spot_mask(r), 8)
    ratio = {}
    for on in (True, False):
        luma = r["luma"][on]
        ratio[on] = np.median(_window(luma, r["spot"])) / np.median(luma[around])
    assert ratio[True] > 3.0 and ratio[False] < 1.5, ratio


def _spot_mask(r):
    mask = np.zeros(r["water"].shape, bool)
    row, col = r["spot"]
    mask[row, col] = True
    return mask


def _median5(luma):
    padded = np.pad(luma, 2, mode="edge")
    return np.median(np.lib.stride_tricks.sliding_window_view(padded, (5, 5)), axis=(-2, -1))


def _within(r, degrees):
    """Pixels less than ``degrees`` of view angle from the glint's spot."""
    rows, cols = np.indices(r["water"].shape)
    row, col = r["spot"]
    return np.hypot(rows - row, cols - col) < degrees * r["pixels_per_degree"]


def test_glint_is_a_highlight_not_a_sheet(pool_renders):
    """Its white core is the sun's disc, its soft edge the halo, and the rest is unchanged.

    Outside the water the two renders differ only by the path tracer's noise: the glint
    adds no light to anything else.
    """
    r = pool_renders
    on, off = r["luma"][True], r["luma"][False]
    # far past white through the default look's exposure
    blown = on > 20.0
    assert blown.any() and not (blown & ~_within(r, glint.GLINT_OUTER + 1.0)).any()
    # medians of 5 x 5 pixels: the glint's own nodes change the path tracer's noise there
    brighter = _median5(on) > 1.5 * _median5(off) + 0.02
    assert brighter.any() and not (brighter & ~_within(r, glint.GLINT_HALO + 1.0)).any()
    dry = ~grow(r["water"], 2)
    assert abs(on[dry].mean() / off[dry].mean() - 1.0) < 0.005, (on[dry].mean(), off[dry].mean())


def test_glint_direction_mirrors_the_line_of_sight():
    """Towards the sun at the camera's elevation, on the far side of the water."""
    camera = (3.0, -4.0, 2.5)
    bounds = ((-1.0, -1.0, 0.0), (1.0, 1.0, 1.0))
    towards = lighting.glint_direction(camera, bounds)
    sight = np.array([0.0, 0.0, 0.5]) - np.array(camera)
    assert math.isclose(towards.length, 1.0, abs_tol=1e-6)  # mathutils: float32
    assert np.allclose(towards[:2], sight[:2] / np.linalg.norm(sight), atol=1e-6)
    assert math.isclose(towards.z, -sight[2] / np.linalg.norm(sight), abs_tol=1e-6)
    # a camera level with the water sees no highlight
    assert lighting.glint_direction((5.0, 0.0, 0.5), bounds) is None


def test_set_glint_off_and_on(addon):
    from blender_addon import materials

    mat = materials.water_material("W")
    glint.set_glint(mat, (0.0, 0.6, 0.8), 4.0)
    assert mat.node_tree.nodes[glint.STRENGTH_NODE].outputs[0].default_value == 4.0
    glint.set_glint(mat, None, 4.0)
    assert mat.node_tree.nodes[glint.STRENGTH_NODE].outputs[0].default_value == 0.0
