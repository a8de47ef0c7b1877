"""The default look of water in a tank, seen in a small Cycles render.

A still pool (``make_pool``: 1 x 1 x 0.2 m of water) stands at one end of an open tank
2 m long, so the tank's floor is seen both through the water and dry beside it.  The
render is a 128 x 72 linear EXR of the importer's default scene (camera, sun, sky, ground,
the tank with its near walls cut away): what a user gets without options, but for the sun's
glint on the water, which lands over the floor compared here (``test_blender_glint``).
"""

from __future__ import annotations

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from helpers.blender_fixtures import (  # noqa: E402
    LUMA,
    grow,
    make_pool,
    projected_mask,
    render,
    write_tank,
)

import blender_addon  # noqa: E402
from blender_addon import bodies, importer  # noqa: E402

pytestmark = pytest.mark.blender

SIZE = (128, 72)
SAMPLES = 8
DEPTH = 0.2
#: The tank: x from the pool's far end to 1 m beyond its near end, y as wide as the pool
#: (the dry floor compared lies outside the near end wall's shadow).
TANK = ((-0.5, -0.5, 0.0), (1.5, 0.5, 0.45))


def _floor_pixels(scene, x_range, y_range, z=0.0):
    """Pixels that see the floor rectangle ``x_range`` x ``y_range`` at height ``z``.

    Returns the mask and, per pixel, the tile parity of the tank's checker at the floor
    points it sees (0 or 1; -1 where a pixel sees both parities or none).
    """
    from bpy_extras.object_utils import world_to_camera_view
    from mathutils import Vector

    w, h = SIZE
    tile = bodies.tank_tile(*TANK)
    gx, gy = np.meshgrid(np.linspace(*x_range, 120), np.linspace(*y_range, 120))
    seen = np.zeros((h, w, 2), int)
    for x, y in zip(gx.ravel(), gy.ravel(), strict=True):
        u, v, _ = world_to_camera_view(scene, scene.camera, Vector((x, y, z)))
        col, row = int(u * w), int((1.0 - v) * h)
        if 0 <= col < w and 0 <= row < h:
            # the tank material's checker: a quarter tile off the grid (bodies.cutaway_material)
            cells = np.floor((np.array([x, y, z]) + 0.25 * tile) / tile).astype(int)
            seen[row, col, cells.sum() % 2] += 1
    mask = seen.sum(axis=-1) > 0
    parity = np.where(seen[..., 1] == 0, 0, np.where(seen[..., 0] == 0, 1, -1))
    parity[~mask] = -1
    edge = grow(~mask, 1)  # not the rectangle's ragged edge
    return mask & ~edge, np.where(edge, -1, parity)


@pytest.fixture(scope="module")
def tank_render(tmp_path_factory):
    """The linear pixels and the regions they are compared in."""
    root = tmp_path_factory.mktemp("tank")
    folder = make_pool(root / "pool", depth=DEPTH)
    write_tank(folder, TANK)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    blender_addon.register()
    try:
        # The sun's glint lands on the pool's centre, over the floor compared here: it is a
        # reflection, not the floor (test_blender_glint looks at it).
        made = importer.import_simulation(folder, glint=False)
        scene = bpy.context.scene
        scene.frame_set(1)
        pixels = render(root, "tank", *SIZE, samples=SAMPLES)[..., :3]
        water = projected_mask(made["surface"], 1)
        wet, _ = _floor_pixels(scene, (-0.35, 0.35), (-0.35, 0.35))
        dry, parity = _floor_pixels(scene, (0.6, 1.0), (-0.4, 0.4))
        dry &= ~grow(water, 2)
        return {
            "pixels": pixels,
            "water": water,
            # the floor under the middle of the pool, seen through its top
            "wet": wet & water,
            # the dry floor beyond the pool, in the sun, and its tiles of either colour
            "dry": dry,
            "tiles": [dry & (parity == 0), dry & (parity == 1)],
        }
    finally:
        blender_addon.unregister()


def _mean(region, r):
    return r["pixels"][r[region]].mean(axis=0)


def test_regions_are_large_enough(tank_render):
    r = tank_render
    assert r["wet"].sum() > 150 and r["dry"].sum() > 80, (r["wet"].sum(), r["dry"].sum())


def test_sun_reaches_the_floor_under_the_water(tank_render):
    """The floor seen through 0.2 m of clear water is lit by the sun, as the dry floor is.

    A refracting surface is opaque to Cycles' shadow rays: unless the water lets them
    through, the floor under it gets sky light only and the water reads as near-black.
    """
    r = tank_render
    wet, dry = _mean("wet", r) @ LUMA, _mean("dry", r) @ LUMA
    assert dry > 0.15, dry  # the dry floor is sunlit, not in a wall's shadow
    assert wet > 0.35 * dry, (wet, dry)


def test_depth_tints_the_floor_blue_green(tank_render):
    """Through the water the tiles keep their pattern but lose red to absorption."""
    r = tank_render
    wet, dry = _mean("wet", r), _mean("dry", r)
    tint_wet = (wet[1] + wet[2]) / (2 * wet[0])
    tint_dry = (dry[1] + dry[2]) / (2 * dry[0])
    assert tint_wet > 1.25 * tint_dry, (wet, dry)
    # and the water is no darker blue glass: its red is still a good part of the dry floor's
    assert wet[0] > 0.3 * dry[0], (wet, dry)


def test_tank_floor_is_tiled(tank_render):
    """The tank's floor has tiles of two shades (which the water tints and bends)."""
    r = tank_render
    luma = r["pixels"] @ LUMA
    first, second = (luma[tiles] for tiles in r["tiles"])
    assert len(first) > 20 and len(second) > 20, (len(first), len(second))
    darker, lighter = sorted((first.mean(), second.mean()))
    assert darker < 0.92 * lighter, (first.mean(), second.mean())


def test_water_mirrors_a_bright_sky_at_a_grazing_angle(tank_render):
    """The far half of the pool's top, seen at a grazing angle, is brighter than the floor
    seen straight down through its near half: it mirrors the sky, and the sky is pale blue."""
    r = tank_render
    rows = np.nonzero(r["wet"].any(axis=1))[0]
    middle = (rows.min() + rows.max()) // 2
    far, near = r["wet"].copy(), r["wet"].copy()
    far[middle:] = False
    near[:middle] = False
    far_mean, near_mean = r["pixels"][far].mean(axis=0), r["pixels"][near].mean(axis=0)
    assert far_mean @ LUMA > near_mean @ LUMA, (far_mean, near_mean)
    assert far_mean[2] > far_mean[0], far_mean
