"""Compositing: looks (grading, contrast, vignette, glare), background plates, multilayer EXR.

The last step (IV.F) of "Advanced fluid visualisation with DualSPHysics and Blender":
adjust the final image, and merge the simulation with real footage.  Everything here lives
in one compositor node tree that this module owns.  On Blender 5.x that is the node group
``SPH2VDB Compositing``, assigned to ``scene.compositing_node_group`` (5.0 made
the compositing tree a data block of its own; its result leaves through a Group
Output socket "Image").  Blender 4.5 has one compositor tree per scene,
``scene.node_tree`` once ``scene.use_nodes`` is on, and its result leaves
through a Composite node; sph2vdb adds its nodes to that tree (the scene's own
Composite nodes are removed, since only one can be the output).
:func:`scene_tree` gives the tree a scene composites with on either version.

Chain, left to right::

    Render Layers ─► [Alpha Over onto the plate] ─► [Glare] ─► [Color Balance]
                  ─► [contrast] ─► [vignette: Ellipse Mask ► Blur ► Multiply] ─► Group Output
                                                              └────► File Output (EXR)

The plate goes *under* the render: the film is made transparent, so wherever
the scene is empty the plate shows.  Grading comes after the merge so plate and
render get the same look.  Nodes are named ``sph2vdb:<role>``; re-applying a
preset replaces them and keeps the EXR node.

Multilayer EXR: ``render(write_still=True)`` stores only the Combined pass in
5.0.1, so :func:`setup_exr_passes` adds a File Output node with one input per
pass (one EXR part each, with Blender's cryptomatte manifest in the header).

Blender 4.5 takes many node settings as node properties where 5.x has menu
inputs (Glare type and quality, Color Balance method, Scale type, Blur type);
:func:`_choose` sets whichever the node has, so each look is the same on both.
"""

from __future__ import annotations

import os

import bpy
from bpy.props import EnumProperty, PointerProperty, StringProperty

from .compat import set_file_format

TREE_NAME = "SPH2VDB Compositing"
PREFIX = "sph2vdb:"
EXR_NODE = PREFIX + "exr"
MOVIE_SUFFIXES = (".mp4", ".mov", ".avi", ".mkv", ".webm", ".m4v", ".mpg", ".mpeg", ".ogv")

# Each preset: colour balance as (gamma, gain) RGB factors (lift stays neutral: in scene-linear
# light a lift pushes dark values below zero), contrast as a power about mid grey, vignette
# strength (0 = none) and glare (None or its settings).
PRESETS: dict[str, dict] = {
    "none": {},
    "natural": {
        "balance": ((1.0, 1.0, 1.0), (1.02, 1.01, 1.0)),
        "contrast": 1.05,
        "vignette": 0.15,
    },
    "cinematic": {
        # Cool shadows and mid-tones, warm highlights: the usual teal-and-orange split.
        "balance": ((0.98, 1.0, 1.04), (1.05, 1.0, 0.93)),
        "contrast": 1.12,
        "vignette": 0.3,
        "glare": {"type": "Bloom", "threshold": 0.9, "strength": 0.3, "size": 0.6},
    },
    "dramatic": {
        "balance": ((0.96, 1.0, 1.06), (1.08, 1.0, 0.9)),
        "contrast": 1.25,
        "vignette": 0.45,
        "glare": {"type": "Fog Glow", "threshold": 0.8, "strength": 0.45, "size": 0.7},
    },
}
MID_GREY = 0.18  # scene-linear pivot of the contrast

# Pass name in the EXR -> (view-layer switch, Render Layers output, File Output socket type).
PASSES = {
    "Depth": ("use_pass_z", "Depth", "FLOAT"),
    "Normal": ("use_pass_normal", "Normal", "VECTOR"),
    "Vector": ("use_pass_vector", "Vector", "VECTOR"),
    "Mist": ("use_pass_mist", "Mist", "FLOAT"),
    "CryptoObject": ("use_pass_cryptomatte_object", "CryptoObject", "RGBA"),
}
DEFAULT_PASSES = ("Combined", "Depth", "Normal", "Vector", "Mist", "CryptoObject")


# --------------------------------------------------------------------------- the node group


def _socket(sockets, identifier):
    """A socket by identifier (5.0 nodes have several sockets sharing one name)."""
    for socket in sockets:
        if socket.identifier == identifier:
            return socket
    raise KeyError(identifier)


def _node(tree, kind: str, role: str, x: float, y: float = 0.0, **inputs):
    node = tree.nodes.new(kind)
    node.name = node.label = PREFIX + role
    node.location = (x, y)
    for name, value in inputs.items():
        node.inputs[name].default_value = value
    return node


def _choose(node, menu: str, value: str, prop: str, item: str) -> None:
    """Set a choice: the menu input ``menu`` (5.x) or the property ``prop`` (4.5)."""
    if menu in node.inputs and node.inputs[menu].type == "MENU":
        node.inputs[menu].default_value = value
    else:
        setattr(node, prop, item)


def has_compositing_groups() -> bool:
    """True when scenes composite with a node group of their own (Blender 5.0 and later)."""
    return "compositing_node_group" in bpy.types.Scene.bl_rna.properties


def scene_tree(scene):
    """The compositor node tree ``scene`` renders with, or None when it composites nothing.

    ``scene.compositing_node_group`` on Blender 5.x; on 4.5 ``scene.node_tree``
    while ``scene.use_nodes`` is on.
    """
    if has_compositing_groups():
        return scene.compositing_node_group
    return scene.node_tree if scene.use_nodes else None


def _legacy_scene_tree(scene):
    """Blender 4.5: the scene's own compositor tree, taken over for sph2vdb.

    A tree made here loses the nodes Blender puts in a new one; a tree the user
    had keeps its nodes except Composite ones (sph2vdb's becomes the only output).
    """
    made = scene.node_tree is None
    scene.use_nodes = True
    tree = scene.node_tree
    if not tree.get("sph2vdb"):
        for node in list(tree.nodes):
            if made or node.bl_idname == "CompositorNodeComposite":
                tree.nodes.remove(node)
        tree["sph2vdb"] = True
    return tree


def compositing_tree(scene):
    """The scene's sph2vdb compositor tree; made (Render Layers -> output) when missing.

    On Blender 5.x a compositing group of the user's own that the scene used is
    left in ``bpy.data`` untouched; the scene is switched to the sph2vdb group.
    On 4.5 the scene's one compositor tree is used (see :func:`_legacy_scene_tree`).
    """
    if not has_compositing_groups():
        tree = _legacy_scene_tree(scene)
    elif scene.compositing_node_group is None or not scene.compositing_node_group.get("sph2vdb"):
        tree = bpy.data.node_groups.new(TREE_NAME, "CompositorNodeTree")
        tree["sph2vdb"] = True
        tree.interface.new_socket("Image", in_out="OUTPUT", socket_type="NodeSocketColor")
        scene.compositing_node_group = tree
    else:
        tree = scene.compositing_node_group
    if PREFIX + "render_layers" not in tree.nodes:
        _node(tree, "CompositorNodeRLayers", "render_layers", -600, 0).scene = scene
    if PREFIX + "output" not in tree.nodes:
        output = "NodeGroupOutput" if has_compositing_groups() else "CompositorNodeComposite"
        _node(tree, output, "output", 1400, 0)
    if not tree.nodes[PREFIX + "output"].inputs[0].is_linked:
        tree.links.new(
            tree.nodes[PREFIX + "render_layers"].outputs["Image"],
            tree.nodes[PREFIX + "output"].inputs[0],
        )
    return tree


def _clear_look(tree) -> None:
    keep = {PREFIX + "render_layers", PREFIX + "output", EXR_NODE}
    for node in list(tree.nodes):
        if node.name.startswith(PREFIX) and node.name not in keep:
            tree.nodes.remove(node)


def _final_socket(tree):
    """The socket feeding the output node (the composited image)."""
    links = tree.nodes[PREFIX + "output"].inputs[0].links
    return links[0].from_socket if links else tree.nodes[PREFIX + "render_layers"].outputs["Image"]


# --------------------------------------------------------------------------- pieces of a look


def _plate(tree, scene, path: str):
    """The plate (image or movie) scaled to fill the frame: cropped, not stretched."""
    image = bpy.data.images.load(path, check_existing=True)
    node = _node(tree, "CompositorNodeImage", "plate", -600, -350)
    node.image = image
    if path.lower().endswith(MOVIE_SUFFIXES) or image.source == "MOVIE":
        image.source = "MOVIE"
        node.frame_duration = max(1, image.frame_duration)
        node.frame_start = scene.frame_start
        node.use_auto_refresh = True  # follow the scene frame during animation renders
    scale = _node(tree, "CompositorNodeScale", "plate_scale", -350, -350)
    _choose(scale, "Type", "Render Size", "space", "RENDER_SIZE")
    _choose(scale, "Frame Type", "Crop", "frame_method", "CROP")
    tree.links.new(node.outputs["Image"], scale.inputs["Image"])
    return scale.outputs["Image"]


def _item(menu_value: str) -> str:
    """The 4.5 enum item of a 5.x menu value: ``"Fog Glow"`` -> ``"FOG_GLOW"``."""
    return menu_value.upper().replace(" ", "_")


def _glare(tree, source, settings: dict, x: float):
    node = _node(tree, "CompositorNodeGlare", "glare", x, 0)
    kind, quality = settings.get("type", "Bloom"), settings.get("quality", "Medium")
    _choose(node, "Type", kind, "glare_type", _item(kind))
    _choose(node, "Quality", quality, "quality", _item(quality))
    node.inputs["Threshold"].default_value = settings.get("threshold", 1.0)
    node.inputs["Strength"].default_value = settings.get("strength", 0.3)
    node.inputs["Size"].default_value = settings.get("size", 0.5)
    tree.links.new(source, node.inputs["Image"])
    return node.outputs["Image"]


def _balance(tree, source, balance, x: float):
    """Tint by gamma (mid-tones) and gain (highlights), Lift/Gamma/Gain mode."""
    gamma, gain = balance
    node = _node(tree, "CompositorNodeColorBalance", "color_balance", x, 0)
    _choose(node, "Type", "Lift/Gamma/Gain", "correction_method", "LIFT_GAMMA_GAIN")
    _socket(node.inputs, "Color Gamma").default_value = (*gamma, 1.0)
    _socket(node.inputs, "Color Gain").default_value = (*gain, 1.0)
    tree.links.new(source, node.inputs["Image"])
    return node.outputs["Image"]


def _contrast(tree, source, power: float, x: float):
    """Contrast that suits scene-linear light: ``(slope * v) ** power`` keeping mid grey in place.

    A straight-line contrast about 0.5 (Bright/Contrast) clips the dark half of
    a linear render to black; a power about 0.18 steepens the mid-tones and
    leaves shadows dark but readable.  Done with Color Balance in ASC-CDL mode.
    """
    node = _node(tree, "CompositorNodeColorBalance", "contrast", x, 0)
    _choose(node, "Type", "Offset/Power/Slope (ASC-CDL)", "correction_method", "OFFSET_POWER_SLOPE")
    _socket(node.inputs, "Base Power").default_value = power
    _socket(node.inputs, "Base Slope").default_value = MID_GREY ** (1.0 / power - 1.0)
    tree.links.new(source, node.inputs["Image"])
    return node.outputs["Image"]


def _vignette(tree, source, strength: float, x: float):
    """Darken the corners: a soft ellipse (blur relative to the image size) multiplied in."""
    mask = _node(tree, "CompositorNodeEllipseMask", "vignette_mask", x, -250)
    mask.inputs["Size"].default_value = (0.95, 0.95)
    size = _node(tree, "CompositorNodeRelativeToPixel", "vignette_size", x, -450)
    size.data_type = "VECTOR"
    size.reference_dimension = "PER_DIMENSION"
    _socket(size.inputs, "Vector Value").default_value = (0.15, 0.15)
    tree.links.new(source, size.inputs["Image"])
    blur = _node(tree, "CompositorNodeBlur", "vignette_blur", x + 200, -250)
    _choose(blur, "Type", "Gaussian", "filter_type", "GAUSS")
    tree.links.new(_socket(size.outputs, "Vector Value"), blur.inputs["Size"])
    tree.links.new(mask.outputs["Mask"], blur.inputs["Image"])
    if hasattr(bpy.types, "CompositorNodeMixRGB"):  # Blender 4.5's compositor Mix node
        mix = _node(tree, "CompositorNodeMixRGB", "vignette", x + 400, 0)
        mix.blend_type = "MULTIPLY"
        ins = {"Factor_Float": "Fac", "A_Color": "Image", "B_Color": "Image_001"}
        out = "Image"
    else:
        mix = _node(tree, "ShaderNodeMix", "vignette", x + 400, 0)
        mix.data_type = "RGBA"
        mix.blend_type = "MULTIPLY"
        ins = {"Factor_Float": "Factor_Float", "A_Color": "A_Color", "B_Color": "B_Color"}
        out = "Result_Color"
    _socket(mix.inputs, ins["Factor_Float"]).default_value = strength
    tree.links.new(source, _socket(mix.inputs, ins["A_Color"]))
    tree.links.new(blur.outputs["Image"], _socket(mix.inputs, ins["B_Color"]))
    return _socket(mix.outputs, out)


def _check_plate(background) -> str | None:
    if background is None or background == "":
        return None
    path = bpy.path.abspath(os.fspath(background))
    if not os.path.isfile(path):
        raise FileNotFoundError(f"background plate {path!r} does not exist")
    return path


def apply_compositing(scene, preset: str = "cinematic", background=None):
    """Set the scene's compositor to a look, optionally over a background plate.

    Parameters
    ----------
    scene : bpy.types.Scene
    preset : {"none", "natural", "cinematic", "dramatic"}
        ``none`` passes the render through (still merged over ``background``).
    background : str or os.PathLike, optional
        An image or movie file placed under the render.  Turns on
        ``render.film_transparent`` so empty parts of the scene show it (the
        world still lights the scene).  Scaled to fill the frame, cropping the excess.

    Returns
    -------
    bpy.types.CompositorNodeTree
        The ``SPH2VDB Compositing`` group now assigned to the scene (on
        Blender 4.5 the scene's own compositor tree).

    Raises
    ------
    ValueError
        For an unknown preset.
    FileNotFoundError
        When ``background`` does not exist (nothing is changed then).

    Examples
    --------
    >>> scene = bpy.context.scene
    >>> apply_compositing(scene, "cinematic", background="//harbour.jpg")  # doctest: +SKIP
    """
    if preset not in PRESETS:
        raise ValueError(f"unknown compositing preset {preset!r}; choose from {tuple(PRESETS)}")
    plate = _check_plate(background)
    look = PRESETS[preset]
    tree = compositing_tree(scene)
    _clear_look(tree)
    source = tree.nodes[PREFIX + "render_layers"].outputs["Image"]
    x = -100
    if plate is not None:
        if "sph2vdb_film_was" not in tree:
            tree["sph2vdb_film_was"] = bool(scene.render.film_transparent)
        scene.render.film_transparent = True
        over = _node(tree, "CompositorNodeAlphaOver", "alpha_over", x, 0)
        # Background then foreground; both are called "Image" on Blender 4.5.
        background, foreground = (
            ("Background", "Foreground") if "Background" in over.inputs else ("Image", "Image_001")
        )
        tree.links.new(_plate(tree, scene, plate), _socket(over.inputs, background))
        tree.links.new(source, _socket(over.inputs, foreground))
        source, x = over.outputs["Image"], x + 250
    elif "sph2vdb_film_was" in tree:
        scene.render.film_transparent = bool(tree["sph2vdb_film_was"])  # undo our change
        del tree["sph2vdb_film_was"]
    if look.get("glare"):
        source, x = _glare(tree, source, look["glare"], x), x + 250
    if look.get("balance"):
        source, x = _balance(tree, source, look["balance"], x), x + 250
    if look.get("contrast"):
        source, x = _contrast(tree, source, look["contrast"], x), x + 250
    if look.get("vignette"):
        source, x = _vignette(tree, source, look["vignette"], x), x + 650
    tree.links.new(source, tree.nodes[PREFIX + "output"].inputs[0])
    if EXR_NODE in tree.nodes and "Composite" in tree.nodes[EXR_NODE].inputs:
        tree.links.new(source, tree.nodes[EXR_NODE].inputs["Composite"])
    tree["sph2vdb_preset"] = preset
    tree["sph2vdb_background"] = plate or ""
    return tree


# --------------------------------------------------------------------------- EXR passes


def setup_exr_passes(scene, folder, passes=DEFAULT_PASSES, *, name: str = "passes_"):
    """Write the render passes to one multilayer EXR per frame through a File Output node.

    Parameters
    ----------
    scene : bpy.types.Scene
    folder : str or os.PathLike
        Where ``<name><frame:04d>.exr`` files go (created when rendering).
    passes : sequence of str
        From ``Combined`` (the raw render), ``Depth``, ``Normal``, ``Vector``,
        ``Mist``, ``CryptoObject``; the composited image is always stored as
        ``Composite``.  The view layer's passes are switched on as needed.
        ``Vector`` is left out while motion blur is on: Cycles writes no motion
        vectors when it blurs the image itself.

    Returns
    -------
    list of str
        The EXR parts (layer names) each file will hold, e.g. ``Composite``,
        ``Depth``, ``CryptoObject00`` ...; their channels read back as
        ``Depth.V``, ``Normal.X``, ``Vector.W``, ``CryptoObject00.r`` ...

    Examples
    --------
    >>> setup_exr_passes(bpy.context.scene, "//exr")  # doctest: +SKIP
    ['Composite', 'Combined', 'Depth', 'Normal', 'Vector', 'Mist', 'CryptoObject00', ...]
    """
    unknown = [p for p in passes if p != "Combined" and p not in PASSES]
    if unknown:
        raise ValueError(f"unknown passes {unknown}; choose from Combined, {', '.join(PASSES)}")
    view_layer = scene.view_layers[0]
    wanted = [p for p in passes if not (p == "Vector" and scene.render.use_motion_blur)]
    for key in wanted:
        if key in PASSES:
            setattr(view_layer, PASSES[key][0], True)
    tree = compositing_tree(scene)
    if EXR_NODE in tree.nodes:
        tree.nodes.remove(tree.nodes[EXR_NODE])
    node = _node(tree, "CompositorNodeOutputFile", "exr", 1400, -400)
    directory = bpy.path.abspath(os.fspath(folder)).rstrip(os.sep) + os.sep
    if hasattr(node, "file_output_items"):
        node.directory, node.file_name = directory, name + "####"
    else:  # Blender 4.5: one base path; a multilayer file's layers are the node's layer slots
        node.base_path = directory + name + "####"
        node.layer_slots.clear()
    set_file_format(node.format, "OPEN_EXR_MULTILAYER")
    node.format.color_depth = "32"  # depth and vectors need full floats
    node.format.exr_codec = "ZIP"
    layers = tree.nodes[PREFIX + "render_layers"]
    routes = [("Composite", _final_socket(tree), "RGBA")]
    for key in wanted:
        if key == "Combined":
            routes.append(("Combined", layers.outputs["Image"], "RGBA"))
        elif key == "CryptoObject":
            levels = (view_layer.pass_cryptomatte_depth + 1) // 2  # two ids per RGBA layer
            for level in range(levels):
                layer = f"CryptoObject{level:02d}"
                routes.append((layer, layers.outputs[layer], "RGBA"))
        else:
            routes.append((key, layers.outputs[PASSES[key][1]], PASSES[key][2]))
    for layer, socket, kind in routes:
        if hasattr(node, "file_output_items"):
            item = node.file_output_items.new(kind, layer)
            if layer == "Vector":
                item.vector_socket_dimensions = 4  # previous xy and next xy motion
        else:  # 4.5 writes each layer with the channels of the socket linked to it
            node.layer_slots.new(layer)
        tree.links.new(socket, node.inputs[layer])
    return [layer for layer, _, _ in routes]


# --------------------------------------------------------------------------- UI


def _preset_items():
    return [(key, key.capitalize(), f"The {key} look") for key in PRESETS]


class SPH2VDB_CompositingSettings(bpy.types.PropertyGroup):
    """Per-scene choices shown in the Render properties."""

    preset: EnumProperty(name="Look", items=_preset_items(), default="cinematic")
    background: StringProperty(name="Background Plate", subtype="FILE_PATH")
    exr_folder: StringProperty(name="EXR Folder", subtype="DIR_PATH", default="//exr/")


class SPH2VDB_OT_apply_compositing(bpy.types.Operator):
    """Set the compositor to an sph2vdb look, over the background plate if one is chosen"""

    bl_idname = "sph2vdb.apply_compositing"
    bl_label = "Apply Look"
    bl_options = {"REGISTER", "UNDO"}

    preset: EnumProperty(name="Look", items=_preset_items(), default="cinematic")
    background: StringProperty(name="Background Plate", subtype="FILE_PATH")

    def execute(self, context):
        try:
            apply_compositing(context.scene, self.preset, self.background or None)
        except (FileNotFoundError, ValueError, RuntimeError) as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        self.report({"INFO"}, f"compositing look {self.preset!r} applied")
        return {"FINISHED"}


class SPH2VDB_OT_setup_exr_passes(bpy.types.Operator):
    """Write combined, depth, normal, vector, mist and cryptomatte to multilayer EXR files"""

    bl_idname = "sph2vdb.setup_exr_passes"
    bl_label = "Multilayer EXR Passes"
    bl_options = {"REGISTER", "UNDO"}

    directory: StringProperty(name="Folder", subtype="DIR_PATH", default="//exr/")

    def execute(self, context):
        layers = setup_exr_passes(context.scene, self.directory)
        self.report({"INFO"}, f"EXR layers: {', '.join(layers)}")
        return {"FINISHED"}


class SPH2VDB_PT_compositing(bpy.types.Panel):
    """Render properties section: looks, background plate, EXR passes."""

    bl_label = "sph2vdb Compositing"
    bl_idname = "SPH2VDB_PT_compositing"
    bl_space_type = "PROPERTIES"
    bl_region_type = "WINDOW"
    bl_context = "render"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        settings = context.scene.sph2vdb_compositing
        layout = self.layout
        layout.prop(settings, "preset")
        layout.prop(settings, "background")
        op = layout.operator(SPH2VDB_OT_apply_compositing.bl_idname, icon="NODE_COMPOSITING")
        op.preset, op.background = settings.preset, settings.background
        layout.separator()
        layout.prop(settings, "exr_folder")
        op = layout.operator(SPH2VDB_OT_setup_exr_passes.bl_idname, icon="RENDERLAYERS")
        op.directory = settings.exr_folder
        tree = scene_tree(context.scene)
        if tree is not None and tree.get("sph2vdb"):
            layout.label(text=f"Current look: {tree.get('sph2vdb_preset', '?')}")


classes = (
    SPH2VDB_CompositingSettings,
    SPH2VDB_OT_apply_compositing,
    SPH2VDB_OT_setup_exr_passes,
    SPH2VDB_PT_compositing,
)


def register():
    """Register the classes and the per-scene settings."""
    for cls in classes:
        bpy.utils.register_class(cls)
    bpy.types.Scene.sph2vdb_compositing = PointerProperty(type=SPH2VDB_CompositingSettings)


def unregister():
    """Remove the per-scene settings and unregister in reverse order."""
    del bpy.types.Scene.sph2vdb_compositing
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
