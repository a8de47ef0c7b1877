"""Materials and lighting of the Blender add-on, headless through bpy.

Water presets and the refraction switch (a render shows an object inside the water at its
true size only with refraction off), diffuse materials, caustics flags, the physical sky,
HDRI worlds, the texture-and-bump operator and the camera framing.
"""

from __future__ import annotations

from pathlib import Path

import pytest

bpy = pytest.importorskip("bpy")

from helpers.blender_fixtures import make_sequence, projected_mask, render  # noqa: E402

from blender_addon import importer, lighting, materials, whitewater_materials  # noqa: E402

pytestmark = pytest.mark.blender


@pytest.fixture(scope="module")
def seq(tmp_path_factory):
    """Files 1..5: a 0.5 m sphere moving +0.1 m a frame."""
    return make_sequence(tmp_path_factory.mktemp("seq"), frames=range(1, 6), diffuse=False)


def _emissive(name, colour):
    mat = bpy.data.materials.new(name)
    if mat.node_tree is None:  # Blender 4.5 makes the tree with use_nodes
        mat.use_nodes = True
    tree = mat.node_tree
    tree.nodes.clear()
    emit = tree.nodes.new("ShaderNodeEmission")
    emit.inputs["Color"].default_value = colour
    emit.inputs["Strength"].default_value = 5.0
    out = tree.nodes.new("ShaderNodeOutputMaterial")
    tree.links.new(emit.outputs[0], out.inputs["Surface"])
    return mat


def test_presets_and_refraction_switch_through_properties(addon, seq):
    made = importer.import_simulation(seq.folder, camera=False, backdrop=False, foam=False)
    root, water = made["volume"], made["materials"]["water"]
    body = water.node_tree.nodes["Water Volume"].inputs
    presets = materials.WATER_PRESETS
    assert body["Density"].default_value == pytest.approx(presets["clear"]["density"])
    root.sph2vdb.water_preset = "murky"
    assert body["Density"].default_value == pytest.approx(presets["murky"]["density"])
    assert water["sph2vdb_preset"] == "murky"
    switch = water.node_tree.nodes["Refraction"].outputs[0]
    assert switch.default_value == 1.0
    made["surface"].sph2vdb.root.sph2vdb.refraction = False
    assert switch.default_value == 0.0
    with bpy.context.temp_override(object=made["surface"]):
        bpy.ops.sph2vdb.apply_water_preset(preset="ocean")
    assert root.sph2vdb.water_preset == "ocean"
    assert water.node_tree.nodes["Water Volume"].inputs["Density"].default_value == pytest.approx(
        materials.WATER_PRESETS["ocean"]["density"]
    )


def test_diffuse_materials_differ_per_type():
    foam = whitewater_materials.diffuse_material("foam", "t foam")
    bubbles = whitewater_materials.diffuse_material("bubbles", "t bubbles")
    ior = bubbles.node_tree.nodes["Bubble BSDF"].inputs["IOR"].default_value
    assert ior == pytest.approx(1 / 1.333, rel=1e-3)
    assert "Foam Layer Normal" in foam.node_tree.nodes
    with pytest.raises(ValueError):
        whitewater_materials.diffuse_material("steam")


def test_caustics_flags(addon, seq):
    made = importer.import_simulation(seq.folder, caustics=True, foam=False)
    assert made["surface"].cycles.is_caustics_caster
    assert made["backdrop"].cycles.is_caustics_receiver
    assert made["sun"].data.cycles.is_caustics_light
    assert made["world"].cycles.is_caustics_light


def test_hdri_world_from_file(addon, seq, tmp_path):
    image = bpy.data.images.new("env", 8, 4, float_buffer=True)
    image.pixels[:] = [0.5] * (8 * 4 * 4)
    path = tmp_path / "env.hdr"
    image.filepath_raw = str(path)
    image.file_format = "HDR"
    image.save()
    made = importer.import_simulation(seq.folder, hdri=str(path), foam=False, camera=False)
    world = made["world"]
    assert world.name == "SPH2VDB HDRI" and bpy.context.scene.world == world
    env = world.node_tree.nodes["HDRI"]
    assert Path(bpy.path.abspath(env.image.filepath)) == path


def test_add_texture_with_bump_on_active_object(addon, tmp_path):
    bpy.ops.mesh.primitive_cube_add()
    cube = bpy.context.object
    image = bpy.data.images.new("wood", 4, 4)
    path = tmp_path / "wood.png"
    image.filepath_raw = str(path)
    image.file_format = "PNG"
    image.save()
    bpy.ops.sph2vdb.add_texture(filepath=str(path), bump_strength=0.5)
    tree = cube.active_material.node_tree
    tex = tree.nodes["Texture"]
    assert Path(tex.image.filepath).name == "wood.png"
    bsdf = next(n for n in tree.nodes if n.bl_idname == "ShaderNodeBsdfPrincipled")
    assert bsdf.inputs["Normal"].links[0].from_node.name == "Texture Bump"
    assert bsdf.inputs["Base Color"].links[0].from_node == tex
    with pytest.raises(RuntimeError, match="texture image not found"):
        bpy.ops.sph2vdb.add_texture(filepath=str(tmp_path / "missing.png"))


def test_presets_keep_user_edits_to_the_tree(addon, seq):
    made = importer.import_simulation(seq.folder, camera=False, backdrop=False)
    water = made["materials"]["water"]
    assert water.node_tree.bl_idname == "ShaderNodeTree"
    extra = water.node_tree.nodes.new("ShaderNodeTexNoise")
    extra.name = "my noise"
    made["volume"].sph2vdb.water_preset = "ocean"
    assert "my noise" in water.node_tree.nodes


def test_unknown_preset_is_refused():
    with pytest.raises(ValueError, match="unknown water preset"):
        materials.water_material("x", "lava")


def test_refraction_off_shows_an_object_inside_at_its_true_size(addon, seq, tmp_path):
    made = importer.import_simulation(seq.folder, backdrop=False, foam=False)
    scene = bpy.context.scene
    scene.render.use_motion_blur = False
    scene.frame_set(3)
    bpy.ops.mesh.primitive_cube_add(size=0.35, location=tuple(seq.center(3)))
    cube = bpy.context.object
    cube.data.materials.append(_emissive("red", (1.0, 0.0, 0.0, 1.0)))
    scene.render.resolution_x, scene.render.resolution_y = 64, 48
    mask = projected_mask(cube, 3)
    overlap = {}
    for refraction in (True, False):
        made["volume"].sph2vdb.refraction = refraction
        px = render(tmp_path, f"refraction_{refraction}")
        red = px[..., 0] > 2 * (px[..., 1] + px[..., 2]) + 0.05
        overlap[refraction] = (red & mask).sum() / (red | mask).sum()
    # The water sphere acts as a lens with refraction on and magnifies the cube.
    assert overlap[False] > 0.8
    assert overlap[False] > overlap[True] + 0.08


def test_sky_needs_no_file_and_uses_a_physical_model(addon):
    world = lighting.sky_world(bpy.context.scene)
    sky = world.node_tree.nodes["Sky"]
    assert sky.sky_type in ("MULTIPLE_SCATTERING", "NISHITA", "SINGLE_SCATTERING")
    assert bpy.context.scene.world == world
    assert not [img for img in bpy.data.images if img.source == "FILE"]


def test_missing_hdri_raises_before_touching_the_world(addon, tmp_path):
    with pytest.raises(FileNotFoundError, match="HDRI file not found"):
        lighting.hdri_world(bpy.context.scene, str(tmp_path / "nope.hdr"))
    assert bpy.context.scene.world is None


def test_camera_frames_the_fluid_bounds(addon, seq):
    from bpy_extras.object_utils import world_to_camera_view
    from mathutils import Vector

    made = importer.import_simulation(seq.folder)
    scene = bpy.context.scene
    bpy.context.view_layer.update()  # matrix_world of the new camera
    cam = made["camera"]
    assert scene.camera == cam
    lo = seq.center(seq.numbers[0]) - seq.radius
    hi = seq.center(seq.numbers[-1]) + seq.radius
    corners = [
        Vector((x, y, z)) for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])
    ]
    for corner in corners:
        u, v, depth = world_to_camera_view(scene, cam, corner)
        assert 0.0 <= u <= 1.0 and 0.0 <= v <= 1.0 and depth > 0
    # The backdrop lies just under the fluid.
    assert made["backdrop"].location.z == pytest.approx(lo[2], abs=0.2)


def test_unreadable_hdri_is_refused_before_any_object_exists(addon, seq, tmp_path):
    bad = tmp_path / "broken.hdr"
    bad.write_bytes(b"not an image")
    with pytest.raises(importer.SimulationImportError, match="cannot read HDRI"):
        importer.import_simulation(seq.folder, hdri=str(bad))
    assert not bpy.data.objects
