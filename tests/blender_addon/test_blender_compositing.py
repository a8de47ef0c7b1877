"""Compositing in Blender 5.x and 4.5 LTS: presets, a plate under the render, multilayer EXR passes.

Renders are tiny (32×24, one Cycles CPU sample) and read back with the
OpenImageIO bundled in the bpy wheel.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_addon import compositing  # noqa: E402
from blender_addon.compat import set_file_format  # noqa: E402

pytestmark = pytest.mark.blender

W, H = 32, 24
LEFT = (0.8, 0.1, 0.05)  # linear colours of the plate's two halves
RIGHT = (0.05, 0.6, 0.2)


def oiio():
    bpy.utils.expose_bundled_modules()
    import OpenImageIO

    return OpenImageIO


def read_rgba(path) -> np.ndarray:
    """Pixels (H, W, 4) float, top row first."""
    io = oiio()
    buf = io.ImageBuf(os.fspath(path))
    return np.asarray(buf.get_pixels(io.FLOAT)).reshape(buf.spec().height, buf.spec().width, -1)


def exr_parts(path) -> dict:
    """Part name -> (channel names, extra header attributes) of a multi-part EXR."""
    io = oiio()
    found = {}
    image = io.ImageInput.open(os.fspath(path))
    assert image, io.geterror()
    index = 0
    while image.seek_subimage(index, 0):
        spec = image.spec()
        attributes = {a.name: a.value for a in spec.extra_attribs}
        found[spec.getattribute("name") or str(index)] = (tuple(spec.channelnames), attributes)
        index += 1
    image.close()
    return found


def exr_layer(path, layer) -> np.ndarray:
    """Pixels (H, W, C) of one layer of a multilayer EXR, top row first.

    Blender 5.x writes one EXR part per layer; 4.5 writes one part whose channels carry
    the layer names (``Depth.V``, ``Composite.R`` ...).
    """
    io = oiio()
    for index, (channels, _) in enumerate(exr_parts(path).values()):
        picked = [i for i, c in enumerate(channels) if c.rpartition(".")[0] == layer]
        if picked:
            buf = io.ImageBuf(os.fspath(path), index, 0)
            spec = buf.spec()
            pixels = np.asarray(buf.get_pixels(io.FLOAT)).reshape(spec.height, spec.width, -1)
            return pixels[..., picked]
    raise KeyError(f"{path}: no layer {layer!r}")


def world_background(world):
    """The colour socket Cycles uses for a world (5.0 worlds come with a node tree)."""
    if world.node_tree is None:
        world.use_nodes = True
    return world.node_tree.nodes["Background"].inputs["Color"]


@pytest.fixture()
def scene(tmp_path):
    """An empty scene: camera, one emissive cube in the middle, black world; tiny Cycles CPU."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    camera = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    scene.collection.objects.link(camera)
    camera.location = (0.0, 0.0, 10.0)  # looking down -Z at the origin
    scene.camera = camera
    bpy.ops.mesh.primitive_cube_add(size=2.0)
    cube = bpy.context.active_object
    cube.name = "Cube"
    material = bpy.data.materials.new("glow")
    if material.node_tree is None:  # Blender 4.5 makes the tree with use_nodes
        material.use_nodes = True
    tree = material.node_tree
    tree.nodes.clear()
    emission = tree.nodes.new("ShaderNodeEmission")
    emission.inputs["Color"].default_value = (0.2, 0.3, 1.0, 1.0)
    output = tree.nodes.new("ShaderNodeOutputMaterial")
    tree.links.new(emission.outputs[0], output.inputs["Surface"])
    cube.data.materials.append(material)
    scene.world = bpy.data.worlds.new("black")
    world_background(scene.world).default_value = (0.0, 0.0, 0.0, 1.0)
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = 1
    scene.cycles.use_denoising = False
    scene.render.resolution_x, scene.render.resolution_y = W, H
    scene.render.resolution_percentage = 100
    scene.render.use_motion_blur = False
    scene.frame_start, scene.frame_end = 1, 3
    return scene


@pytest.fixture()
def plate(tmp_path):
    """A linear EXR plate, left half LEFT and right half RIGHT (twice the render size).

    Written with OpenImageIO: ``Image.save()`` stores a float image through the
    display transform (5.x tags the file so, 4.5 reads it back as linear).
    """
    pixels = np.zeros((2 * H, 2 * W, 4), np.float32)
    pixels[:, :W, :3] = LEFT
    pixels[:, W:, :3] = RIGHT
    pixels[..., 3] = 1.0
    path = str(tmp_path / "plate.exr")
    io = oiio()
    buf = io.ImageBuf(io.ImageSpec(2 * W, 2 * H, 4, io.FLOAT))
    buf.set_pixels(io.ROI(), pixels)
    assert buf.write(path), io.geterror()
    return path


def render_exr(scene, path, frame=1) -> np.ndarray:
    """Render one frame, write the composited result as a linear EXR, return its pixels."""
    settings = scene.render.image_settings
    set_file_format(settings, "OPEN_EXR")
    settings.color_depth = "32"
    scene.render.filepath = os.fspath(path)
    scene.frame_set(frame)
    bpy.ops.render.render(write_still=True)
    return read_rgba(path)


def names(tree) -> set[str]:
    return {n.name for n in tree.nodes}


# --------------------------------------------------------------------------- presets


@pytest.mark.parametrize("preset", sorted(compositing.PRESETS))
def test_preset_nodes_are_in_place(scene, preset):
    tree = compositing.apply_compositing(scene, preset)
    assert compositing.scene_tree(scene) == tree and tree.bl_idname == "CompositorNodeTree"
    look = compositing.PRESETS[preset]
    expected = {"sph2vdb:render_layers", "sph2vdb:output"}
    if look.get("glare"):
        expected.add("sph2vdb:glare")
    if look.get("balance"):
        expected.add("sph2vdb:color_balance")
    if look.get("contrast"):
        expected.add("sph2vdb:contrast")
    if look.get("vignette"):
        expected |= {"sph2vdb:vignette_mask", "sph2vdb:vignette_blur", "sph2vdb:vignette"}
    assert expected <= names(tree)
    assert "sph2vdb:alpha_over" not in names(tree)
    output = tree.nodes["sph2vdb:output"].inputs[0]
    assert output.is_linked
    if look.get("glare"):
        glare = tree.nodes["sph2vdb:glare"]
        if compositing.has_compositing_groups():
            assert glare.inputs["Type"].default_value == look["glare"]["type"]
        else:  # Blender 4.5: a node property
            assert glare.glare_type == look["glare"]["type"].upper().replace(" ", "_")
    if look.get("contrast"):
        contrast = tree.nodes["sph2vdb:contrast"]
        power = compositing._socket(contrast.inputs, "Base Power").default_value
        slope = compositing._socket(contrast.inputs, "Base Slope").default_value
        assert power == pytest.approx(look["contrast"])
        assert (0.18 * slope) ** power == pytest.approx(0.18, rel=1e-5)  # mid grey stays
    if preset == "none":
        assert output.links[0].from_node.name == "sph2vdb:render_layers"
    # Applying again replaces the look rather than piling up nodes.
    count = len(tree.nodes)
    assert compositing.apply_compositing(scene, preset) == tree and len(tree.nodes) == count


def test_unknown_preset_and_missing_plate_are_clear_errors(scene, tmp_path):
    with pytest.raises(ValueError, match="unknown compositing preset 'sepia'"):
        compositing.apply_compositing(scene, "sepia")
    missing = tmp_path / "no_such_plate.png"
    with pytest.raises(FileNotFoundError, match="no_such_plate.png.*does not exist"):
        compositing.apply_compositing(scene, "cinematic", background=missing)
    assert compositing.scene_tree(scene) is None  # nothing was changed
    assert not scene.render.film_transparent


# --------------------------------------------------------------------------- plate


def test_render_over_plate_shows_plate_where_the_scene_is_empty(scene, plate, tmp_path):
    tree = compositing.apply_compositing(scene, "none", background=plate)
    assert scene.render.film_transparent
    assert {"sph2vdb:plate", "sph2vdb:plate_scale", "sph2vdb:alpha_over"} <= names(tree)
    pixels = render_exr(scene, tmp_path / "out.exr")
    assert pixels.shape[:2] == (H, W)
    corners = {"top left": (0, 0), "bottom left": (H - 1, 0), "top right": (0, W - 1),
               "bottom right": (H - 1, W - 1)}  # fmt: skip
    for label, (row, col) in corners.items():
        expected = LEFT if col < W // 2 else RIGHT
        np.testing.assert_allclose(pixels[row, col, :3], expected, atol=2e-3, err_msg=label)
        assert pixels[row, col, 3] == pytest.approx(1.0, abs=1e-3)
    centre = pixels[H // 2, W // 2, :3]
    assert np.abs(centre - LEFT).max() > 0.1 and np.abs(centre - RIGHT).max() > 0.1
    assert centre[2] > centre[0]  # the blue cube, not the plate

    # Removing the plate gives the film back as it was.
    compositing.apply_compositing(scene, "none")
    assert not scene.render.film_transparent
    assert "sph2vdb:plate" not in names(tree)


def test_cinematic_look_over_plate_darkens_the_corners(scene, plate, tmp_path):
    compositing.apply_compositing(scene, "cinematic", background=plate)
    pixels = render_exr(scene, tmp_path / "cine.exr")
    corner = pixels[0, 0, :3]
    edge_middle = pixels[H // 2, 1, :3]  # same plate half, nearer the centre
    assert corner.sum() < 0.9 * edge_middle.sum()


def test_movie_plate(scene, tmp_path):
    # A three-frame movie, darker to brighter grey, written by Blender itself.
    movie_scene = bpy.data.scenes.new("movie")
    movie_scene.render.resolution_x, movie_scene.render.resolution_y = W, H
    movie_scene.render.resolution_percentage = 100
    movie_scene.frame_start, movie_scene.frame_end = 1, 3
    movie_scene.render.engine = "CYCLES"
    movie_scene.cycles.samples = 1
    movie_scene.camera = scene.camera
    movie_scene.collection.objects.link(scene.camera)
    movie_scene.world = bpy.data.worlds.new("grey")
    background = world_background(movie_scene.world)
    for frame, grey in ((1, 0.1), (2, 0.4), (3, 1.0)):
        background.default_value = (grey, grey, grey, 1.0)
        background.keyframe_insert("default_value", frame=frame)
    settings = movie_scene.render.image_settings
    set_file_format(settings, "FFMPEG")
    movie_scene.render.ffmpeg.format = "MPEG4"
    movie_scene.render.ffmpeg.codec = "H264"
    movie_scene.render.filepath = str(tmp_path / "plate_")
    bpy.ops.render.render(animation=True, scene=movie_scene.name)
    movies = [p for p in os.listdir(tmp_path) if p.endswith(".mp4")]
    assert len(movies) == 1
    tree = compositing.apply_compositing(scene, "none", background=tmp_path / movies[0])
    node = tree.nodes["sph2vdb:plate"]
    assert node.image.source == "MOVIE" and node.frame_duration == 3
    first = render_exr(scene, tmp_path / "over_movie_1.exr", frame=1)
    last = render_exr(scene, tmp_path / "over_movie_3.exr", frame=3)
    for pixels in (first, last):
        assert np.ptp(pixels[0, 0, :3]) < 0.02 and pixels[0, 0, :3].mean() > 0.005  # grey
        assert pixels[H // 2, W // 2, 2] > pixels[H // 2, W // 2, 0]  # the cube on top
    assert last[0, 0, :3].mean() > 2 * first[0, 0, :3].mean()  # the plate follows the frame


# --------------------------------------------------------------------------- EXR passes


def test_multilayer_exr_holds_the_passes(scene, plate, tmp_path):
    compositing.apply_compositing(scene, "natural", background=plate)
    folder = tmp_path / "exr"
    layers = compositing.setup_exr_passes(scene, folder)
    assert layers[:6] == ["Composite", "Combined", "Depth", "Normal", "Vector", "Mist"]
    assert "CryptoObject00" in layers
    final = render_exr(scene, tmp_path / "final.exr", frame=2)
    assert os.listdir(folder) == ["passes_0002.exr"]
    parts = exr_parts(folder / "passes_0002.exr")
    channels = {c for chans, _ in parts.values() for c in chans}
    expected_channels = (
        "Composite.R", "Composite.A", "Combined.R", "Depth.V", "Normal.X", "Normal.Z",
        "Vector.X", "Vector.W", "Mist.V", "CryptoObject00.r", "CryptoObject00.a",
    )  # fmt: skip
    for expected in expected_channels:
        assert expected in channels, f"{expected} missing from {sorted(channels)}"
    header = {k: v for _, attributes in parts.values() for k, v in attributes.items()}
    manifests = [v for k, v in header.items() if k.startswith("cryptomatte/") and "manifest" in k]
    assert manifests and '"Cube"' in manifests[0]

    z = exr_layer(folder / "passes_0002.exr", "Depth")[..., 0]
    assert z[H // 2, W // 2] == pytest.approx(9.0, abs=0.05)  # camera at 10, cube top at 1
    composite = exr_layer(folder / "passes_0002.exr", "Composite")
    np.testing.assert_allclose(composite, final, atol=1e-4)  # the graded, merged image


def test_exr_passes_follow_later_looks_and_motion_blur(scene, tmp_path):
    compositing.setup_exr_passes(scene, tmp_path / "exr", passes=("Depth",))
    tree = compositing.apply_compositing(scene, "dramatic")
    exr = tree.nodes["sph2vdb:exr"]
    assert exr.inputs["Composite"].links[0].from_node.name == "sph2vdb:vignette"
    scene.render.use_motion_blur = True
    layers = compositing.setup_exr_passes(scene, tmp_path / "exr")
    assert "Vector" not in layers and "Depth" in layers
    assert len([n for n in tree.nodes if n.name.startswith("sph2vdb:exr")]) == 1
    with pytest.raises(ValueError, match="unknown passes"):
        compositing.setup_exr_passes(scene, tmp_path, passes=("Glossy",))


# --------------------------------------------------------------------------- operators


def test_operators_and_panel_register(scene, plate, tmp_path):
    compositing.register()
    try:
        assert hasattr(scene, "sph2vdb_compositing")
        assert scene.sph2vdb_compositing.preset == "cinematic"
        result = bpy.ops.sph2vdb.apply_compositing(preset="natural", background=plate)
        assert result == {"FINISHED"}
        assert compositing.scene_tree(scene).get("sph2vdb_preset") == "natural"
        with pytest.raises(RuntimeError, match="does not exist"):
            bpy.ops.sph2vdb.apply_compositing(background=str(tmp_path / "gone.jpg"))
        assert bpy.ops.sph2vdb.setup_exr_passes(directory=str(tmp_path)) == {"FINISHED"}
        assert "sph2vdb:exr" in compositing.scene_tree(scene).nodes
    finally:
        compositing.unregister()
    assert not hasattr(bpy.types.Scene, "sph2vdb_compositing")
