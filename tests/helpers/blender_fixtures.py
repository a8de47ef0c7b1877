"""Synthetic sph2vdb output folders for Blender tests.

The builders here write the folder layout of ``docs/output-layout.md`` without running the
converter: a level-set sphere that moves a fixed distance per frame, a fog ``density`` grid whose
value encodes the file number (so a test can tell which file Blender shows), a constant
``velocity`` grid, optional attribute and foam fog grids, ``diffuse_NNNN.ply`` files and a
``manifest.json``.  They use the ``openvdb`` module bundled in the ``bpy`` wheel.

Example
-------
>>> info = make_sequence(tmp_path, frames=range(1, 6))      # doctest: +SKIP
>>> info.center(3), info.velocity                          # doctest: +SKIP

The second half has helpers to inspect Blender's results: evaluated meshes and point clouds,
the file a Volume shows, small Cycles renders and the projected silhouette of an object.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

PLY_DTYPE = np.dtype(
    [
        ("x", "<f4"),
        ("y", "<f4"),
        ("z", "<f4"),
        ("vx", "<f4"),
        ("vy", "<f4"),
        ("vz", "<f4"),
        ("type", "u1"),
        ("lifetime", "<f4"),
        ("radius", "<f4"),
        ("id", "<u4"),
    ]
)


def openvdb_module():
    """Return the ``openvdb`` module shipped inside the ``bpy`` wheel."""
    import bpy

    bpy.utils.expose_bundled_modules()
    import openvdb

    return openvdb


@dataclass
class SequenceInfo:
    """What :func:`make_sequence` wrote, for assertions."""

    folder: Path
    numbers: list[int]
    radius: float
    voxel: float
    start: tuple[float, float, float]
    step: tuple[float, float, float]
    fps: float
    files: list[Path] = field(default_factory=list)
    ply_files: list[Path] = field(default_factory=list)

    @property
    def velocity(self) -> np.ndarray:
        """Velocity of the sphere in m/s (step per frame times frames per second)."""
        return np.asarray(self.step) * self.fps

    def center(self, number: int) -> np.ndarray:
        """Centre of the sphere in file ``number``."""
        return np.asarray(self.start) + np.asarray(self.step) * number

    @staticmethod
    def density_value(number: int) -> float:
        """The density inside the sphere in file ``number`` (identifies the file)."""
        return 1.0 + number


def _index_box(center, radius, voxel, margin):
    lo = np.floor((np.asarray(center) - radius) / voxel).astype(int) - margin
    hi = np.ceil((np.asarray(center) + radius) / voxel).astype(int) + margin
    return lo, hi


def _sphere_grids(vdb, number, center, radius, voxel, velocity, attribute, foam_grids):
    """Build the grids of one file as a list."""
    xform = vdb.createLinearTransform(voxelSize=voxel)
    surface = vdb.createLevelSetSphere(radius, tuple(map(float, center)), voxel, 3.0)
    surface.name = "surface"
    grids = [surface]

    lo, hi = _index_box(center, radius, voxel, margin=2)
    idx = np.stack(
        np.meshgrid(*[np.arange(a, b + 1) for a, b in zip(lo, hi, strict=True)], indexing="ij"),
        axis=-1,
    )
    pos = (idx + 0.0) * voxel
    inside = np.linalg.norm(pos - np.asarray(center), axis=-1) <= radius

    density = vdb.FloatGrid()
    density.name = "density"
    density.transform = xform
    density.gridClass = vdb.GridClass.FOG_VOLUME
    values = np.where(inside, SequenceInfo.density_value(number), 0.0).astype(np.float32)
    density.copyFromArray(np.ascontiguousarray(values), ijk=tuple(int(v) for v in lo))
    grids.append(density)

    vel = vdb.Vec3SGrid()
    vel.name = "velocity"
    vel.transform = vdb.createLinearTransform(voxelSize=voxel)
    vel.vectorType = vdb.VectorType.CONTRAVARIANT_RELATIVE
    # A velocity band a few voxels around the sphere, so the surface samples it everywhere.
    vlo, vhi = _index_box(center, radius, voxel, margin=4)
    shape = tuple(int(b - a + 1) for a, b in zip(vlo, vhi, strict=True)) + (3,)
    vvals = np.empty(shape, dtype=np.float32)
    vvals[...] = np.asarray(velocity, dtype=np.float32)
    vel.copyFromArray(np.ascontiguousarray(vvals), ijk=tuple(int(v) for v in vlo))
    grids.append(vel)

    if attribute:
        attr = vdb.FloatGrid()
        attr.name = attribute
        attr.transform = vdb.createLinearTransform(voxelSize=voxel)
        ramp = (pos[..., 2] - pos[..., 2].min()).astype(np.float32)
        attr.copyFromArray(
            np.ascontiguousarray(np.where(inside, ramp, 0.0).astype(np.float32)),
            ijk=tuple(int(v) for v in lo),
        )
        grids.append(attr)

    if foam_grids:
        for name, scale in (("foam", 1.0), ("spray", 0.5), ("bubble", 0.25)):
            g = vdb.FloatGrid()
            g.name = name
            g.transform = vdb.createLinearTransform(voxelSize=voxel)
            g.gridClass = vdb.GridClass.FOG_VOLUME
            g.copyFromArray(
                np.ascontiguousarray((values > 0).astype(np.float32) * scale),
                ijk=tuple(int(v) for v in lo),
            )
            grids.append(g)

    for g in grids:
        # Item assignment adds metadata; assigning ``metadata`` would drop name and class.
        g["frame"] = int(number)
        g["units"] = "m/s" if g.name == "velocity" else "m"
        g.creator = "sph2vdb test-fixture"
    return grids


def write_ply(path: Path, points: np.ndarray) -> None:
    """Write a ``diffuse_NNNN.ply`` from a structured array of :data:`PLY_DTYPE`."""
    header = ["ply", "format binary_little_endian 1.0", f"element vertex {len(points)}"]
    for name in PLY_DTYPE.names:
        kind = {"u1": "uchar", "<u4": "uint"}.get(PLY_DTYPE[name].str.replace("|", ""), "float")
        header.append(f"property {kind} {name}")
    header.append("end_header")
    data = ("\n".join(header) + "\n").encode("ascii") + points.astype(PLY_DTYPE).tobytes()
    path.write_bytes(data)


def diffuse_points(center, radius, velocity, count=30, seed=0) -> np.ndarray:
    """Foam, spray and bubble points around a sphere: type = index % 3."""
    rng = np.random.default_rng(seed)
    pts = np.zeros(count, dtype=PLY_DTYPE)
    direction = rng.normal(size=(count, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    pos = np.asarray(center) + direction * radius * 1.05
    pts["x"], pts["y"], pts["z"] = pos.T
    pts["vx"], pts["vy"], pts["vz"] = np.asarray(velocity, dtype=np.float32)[:, None]
    pts["type"] = np.arange(count) % 3
    pts["lifetime"] = 1.0
    pts["radius"] = radius * 0.05 * (1 + np.arange(count) % 3)
    pts["id"] = np.arange(count)
    return pts


def make_sequence(
    folder,
    frames=range(1, 6),
    *,
    radius: float = 0.5,
    voxel: float = 0.05,
    start=(0.0, 0.0, 0.6),
    step=(0.1, 0.0, 0.0),
    fps: float = 24.0,
    surface: bool = True,
    attribute: str | None = "pressure",
    foam_grids: bool = False,
    diffuse: bool = True,
    manifest: bool = True,
) -> SequenceInfo:
    """Write a synthetic sph2vdb output folder and describe it.

    Parameters
    ----------
    folder : path
        Created if missing.
    frames : iterable of int
        File numbers to write (gaps are allowed, to test them).
    radius, voxel : float
        Sphere radius and voxel size in metres.
    start, step : 3-tuples
        Centre at file number 0 and the displacement per file number.
    fps : float
        Frames per second; the velocity grid holds ``step * fps`` (m/s).
    surface : bool
        Drop the ``surface`` grid when False (a bad-input case).
    attribute : str or None
        Name of an extra float attribute grid.
    foam_grids : bool
        Also write ``foam``/``spray``/``bubble`` fog grids.
    diffuse : bool
        Write ``diffuse_NNNN.ply`` files.
    manifest : bool
        Write ``manifest.json``.
    """
    vdb = openvdb_module()
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    numbers = [int(n) for n in frames]
    info = SequenceInfo(folder, numbers, radius, voxel, tuple(start), tuple(step), fps)
    entries = []
    for n in numbers:
        grids = _sphere_grids(
            vdb, n, info.center(n), radius, voxel, info.velocity, attribute, foam_grids
        )
        if not surface:
            grids = grids[1:]
        path = folder / f"fluid_{n:04d}.vdb"
        vdb.write(str(path), grids=grids)
        del grids
        info.files.append(path)
        if diffuse:
            ply = folder / f"diffuse_{n:04d}.ply"
            write_ply(ply, diffuse_points(info.center(n), radius, info.velocity, seed=n))
            info.ply_files.append(ply)
        entries.append(
            {"number": n, "time": n / fps, "source": f"part_{n:04d}.vtk", "file": path.name}
        )
    if manifest:
        centers = np.array([info.center(n) for n in numbers])
        lo, hi = centers.min(axis=0) - radius, centers.max(axis=0) + radius
        doc = {
            "sph2vdb": "test-fixture",
            "settings": {"voxel_size": voxel, "dp": voxel * 2, "h": voxel * 4},
            "bounds": {"min": lo.tolist(), "max": hi.tolist()},
            "frames": entries,
        }
        (folder / "manifest.json").write_text(json.dumps(doc, indent=1))
    return info


def make_many_frames(folder, count: int = 200, *, link: bool = True) -> Path:
    """A ``count``-frame sequence made of links (or copies) of one small file, for timing."""
    folder = Path(folder)
    info = make_sequence(
        folder, frames=[0], radius=0.2, voxel=0.05, attribute=None, diffuse=False, manifest=False
    )
    first = info.files[0]
    for n in range(1, count):
        target = folder / f"fluid_{n:04d}.vdb"
        if target.exists():
            continue
        if link:
            try:
                os.symlink(first.name, target)
                continue
            except OSError:
                pass
        target.write_bytes(first.read_bytes())
    return folder


# --------------------------------------------------------------------------------------------
# inspecting what Blender made (call with bpy loaded and the scene set up)


def evaluated_mesh(obj, frame):
    """World positions, point vector attributes and triangles of ``obj``'s evaluated mesh."""
    import bpy

    bpy.context.scene.frame_set(frame)
    deps = bpy.context.evaluated_depsgraph_get()
    ev = obj.evaluated_get(deps)
    mesh = ev.to_mesh()
    co = np.zeros(len(mesh.vertices) * 3)
    mesh.vertices.foreach_get("co", co)
    attrs = {}
    for attr in mesh.attributes:
        if attr.domain == "POINT" and attr.data_type == "FLOAT_VECTOR" and attr.name != "position":
            values = np.zeros(len(mesh.vertices) * 3)
            attr.data.foreach_get("vector", values)
            attrs[attr.name] = values.reshape(-1, 3)
    mesh.calc_loop_triangles()
    tris = np.zeros(len(mesh.loop_triangles) * 3, dtype=np.int64)
    mesh.loop_triangles.foreach_get("vertices", tris)
    world = np.array(obj.matrix_world)
    pos = co.reshape(-1, 3) @ world[:3, :3].T + world[:3, 3]
    ev.to_mesh_clear()
    return pos, attrs, tris.reshape(-1, 3)


def points_of(obj, frame):
    """Point positions and attributes of a Geometry Nodes point cloud object at ``frame``."""
    import bpy

    bpy.context.scene.frame_set(frame)
    deps = bpy.context.evaluated_depsgraph_get()
    geometry = obj.evaluated_get(deps).evaluated_geometry()  # keeps the cloud alive
    cloud = geometry.pointcloud
    if cloud is None:
        return np.zeros((0, 3)), {}
    n = len(cloud.points)
    attrs = {}
    for attr in cloud.attributes:
        if attr.data_type == "FLOAT_VECTOR":
            values = np.zeros(n * 3)
            attr.data.foreach_get("vector", values)
            attrs[attr.name] = values.reshape(-1, 3)
        elif attr.data_type == "FLOAT":
            values = np.zeros(n)
            attr.data.foreach_get("value", values)
            attrs[attr.name] = values
    return attrs["position"], attrs


def shown_file(volume_obj, frame):
    """Name of the file the evaluated Volume shows at ``frame`` ('' if none)."""
    import bpy

    bpy.context.scene.frame_set(frame)
    deps = bpy.context.evaluated_depsgraph_get()
    data = volume_obj.evaluated_get(deps).data
    data.grids.load()
    return Path(data.grids.frame_filepath).name if data.grids.frame_filepath else ""


def render(tmp_path, name, width=64, height=48, samples=4):
    """Render the scene with Cycles to an EXR; its pixels (height, width, 4), top row first."""
    import bpy

    scene = bpy.context.scene
    scene.render.resolution_x, scene.render.resolution_y = width, height
    scene.render.resolution_percentage = 100
    scene.cycles.samples = samples
    scene.cycles.use_denoising = False
    scene.cycles.device = "CPU"
    scene.render.image_settings.file_format = "OPEN_EXR"
    path = tmp_path / f"{name}.exr"
    scene.render.filepath = str(path)
    bpy.ops.render.render(write_still=True)
    image = bpy.data.images.load(str(path))
    pixels = np.array(image.pixels[:]).reshape(height, width, 4)[::-1]
    bpy.data.images.remove(image)
    return pixels


def projected_mask(obj, frame):
    """Pixels whose centre ``obj``'s evaluated mesh covers, seen from the scene camera.

    Triangles are projected with ``world_to_camera_view`` and rasterised at the scene's
    resolution; returns a (height, width) bool array, top row first.
    """
    import bpy
    from bpy_extras.object_utils import world_to_camera_view
    from mathutils import Vector

    pos, _, tris = evaluated_mesh(obj, frame)
    scene = bpy.context.scene
    W, H = scene.render.resolution_x, scene.render.resolution_y  # noqa: N806
    cam = scene.camera
    ndc = np.array([tuple(world_to_camera_view(scene, cam, Vector(p)))[:2] for p in pos])
    px = ndc * [W, H]
    ys, xs = np.mgrid[0:H, 0:W]
    cx, cy = xs + 0.5, (H - 1 - ys) + 0.5  # row 0 is the top of the image
    mask = np.zeros((H, W), bool)
    for a, b, c in px[tris]:
        lo = np.floor(np.minimum(np.minimum(a, b), c)).astype(int)
        hi = np.ceil(np.maximum(np.maximum(a, b), c)).astype(int)
        sel = (cx >= lo[0]) & (cx <= hi[0]) & (cy >= lo[1]) & (cy <= hi[1])
        if not sel.any():
            continue
        den = (b[1] - c[1]) * (a[0] - c[0]) + (c[0] - b[0]) * (a[1] - c[1])
        if abs(den) < 1e-12:
            continue
        px_, py_ = cx[sel], cy[sel]
        l1 = ((b[1] - c[1]) * (px_ - c[0]) + (c[0] - b[0]) * (py_ - c[1])) / den
        l2 = ((c[1] - a[1]) * (px_ - c[0]) + (a[0] - c[0]) * (py_ - c[1])) / den
        inside = (l1 >= 0) & (l2 >= 0) & (l1 + l2 <= 1)
        mask[sel] |= inside
    return mask


def grow(mask, steps):
    """Binary dilation by ``steps`` pixels (4-neighbourhood)."""
    out = mask.copy()
    for _ in range(steps):
        nxt = out.copy()
        nxt[1:] |= out[:-1]
        nxt[:-1] |= out[1:]
        nxt[:, 1:] |= out[:, :-1]
        nxt[:, :-1] |= out[:, 1:]
        out = nxt
    return out


#: Rec. 709 luminance weights of linear RGB, for comparing rendered pixels.
LUMA = np.array([0.2126, 0.7152, 0.0722])


def write_tank(folder, box) -> None:
    """An open-topped box ``((x0, y0, z0), (x1, y1, z1))`` as ``boundary.obj``: floor, 4 walls."""
    (x0, y0, z0), (x1, y1, z1) = box
    corners = [(x, y, z) for x in (x0, x1) for y in (y0, y1) for z in (z0, z1)]
    faces = [(1, 3, 7, 5), (1, 5, 6, 2), (3, 4, 8, 7), (1, 2, 4, 3), (5, 7, 8, 6)]
    lines = ["o boundary_mk10"] + [f"v {x} {y} {z}" for x, y, z in corners]
    lines += ["f " + " ".join(map(str, face)) for face in faces]
    (Path(folder) / "boundary.obj").write_text("\n".join(lines) + "\n")


def make_pool(folder, diffuse=None, *, half=(0.5, 0.5), depth=0.2, voxel=0.02) -> Path:
    """A still pool: one file holding the level set of a box of water on z = 0.

    The box spans ``±half`` in x and y and ``0..depth`` in z; ``diffuse`` (a :data:`PLY_DTYPE`
    array) is written as the frame's ``diffuse_0001.ply`` (an empty file when None).
    """
    vdb = openvdb_module()
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    band = 3.0 * voxel
    lo_w = np.array([-half[0], -half[1], 0.0])
    hi_w = np.array([half[0], half[1], depth])
    lo = np.floor(lo_w / voxel).astype(int) - 4
    hi = np.ceil(hi_w / voxel).astype(int) + 4
    idx = np.stack(
        np.meshgrid(*[np.arange(a, b + 1) for a, b in zip(lo, hi, strict=True)], indexing="ij"),
        axis=-1,
    )
    pos = idx * voxel
    # Signed distance to the box: positive outside, negative inside.
    q = np.abs(pos - 0.5 * (lo_w + hi_w)) - 0.5 * (hi_w - lo_w)
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=-1)
    inside = np.minimum(q.max(axis=-1), 0.0)
    sdf = np.clip(outside + inside, -band, band).astype(np.float32)
    surface = vdb.FloatGrid(background=band)
    surface.name = "surface"
    surface.transform = vdb.createLinearTransform(voxelSize=voxel)
    surface.gridClass = vdb.GridClass.LEVEL_SET
    surface.copyFromArray(np.ascontiguousarray(sdf), ijk=tuple(int(v) for v in lo))
    surface["frame"] = 1
    vdb.write(str(folder / "fluid_0001.vdb"), grids=[surface])
    del surface
    write_ply(
        folder / "diffuse_0001.ply", np.zeros(0, dtype=PLY_DTYPE) if diffuse is None else diffuse
    )
    doc = {
        "sph2vdb": "test-fixture",
        "settings": {"voxel_size": voxel, "dp": 2 * voxel, "h": 2 * voxel},
        "bounds": {"min": lo_w.tolist(), "max": hi_w.tolist()},
        "frames": [{"number": 1, "time": 0.0, "source": "pool.vtk", "file": "fluid_0001.vdb"}],
    }
    (folder / "manifest.json").write_text(json.dumps(doc, indent=1))
    return folder


def diffuse_patch(kind: int, centre, size, z, count=400, radius=0.004, seed=0) -> np.ndarray:
    """``count`` diffuse particles of type ``kind`` at random in a square patch at height ``z``.

    ``z`` is a number or a (low, high) range.
    """
    rng = np.random.default_rng(seed)
    pts = np.zeros(count, dtype=PLY_DTYPE)
    pts["x"] = centre[0] + rng.uniform(-0.5, 0.5, count) * size
    pts["y"] = centre[1] + rng.uniform(-0.5, 0.5, count) * size
    zlo, zhi = (z, z) if np.isscalar(z) else z
    pts["z"] = rng.uniform(zlo, zhi, count)
    pts["type"] = kind
    pts["lifetime"] = 1.0
    pts["radius"] = radius
    pts["id"] = np.arange(count)
    return pts
