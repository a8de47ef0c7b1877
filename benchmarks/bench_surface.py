"""Benchmark: sph2vdb's surface quality beside splashsurf's and Blender's, on the same particles.

Scenes (dp = 0.01 m, voxel = dp / 2 for every grid tool, h = dp):

- **still pool**: a cubic lattice of 60 x 60 x 15 particles (0.6 x 0.6 x 0.15 m),
  every position jittered by a normal deviate of 0.1 dp along each axis (SPH
  particles at rest are disordered);
- **sheet**: one layer of 50 x 50 particles, jittered the same way;
- **lattice sphere**: the lattice points within R = 0.1 m (10 dp) of a centre
  (their count times dp^3 is the ball's volume within 0.5 %);
- **flicker**: a jittered 20 x 20 x 10 block translated by (0.3, 0.2, 0.1) voxel
  a frame for 6 frames.

sph2vdb's rows include ``--surface anisotropic`` (Yu & Turk's ellipsoidal kernels, with and
without the denoising, and with the centres' smoothing off).

Every tool's surface is meshed and measured the same way.  Grid tools are
meshed by OpenVDB's ``volumeToMesh`` at iso 0 with no adaptivity (the
``convertToQuads`` of OpenVDB's Python module for sph2vdb; Blender's own
Grid to Mesh node, the same OpenVDB function, for Points to SDF Grid);
splashsurf's marching-cubes mesh is taken as it comes out.  Quads are split
into two triangles.  Then:

``tilt``
    The angle between each triangle's normal and +Z over the pool's top
    surface: triangles whose centroid lies above half the depth and at least
    5 dp from every side wall; RMS and 95th percentile weighted by area.
``sheet``
    The area the sheet keeps: the sum over triangles of |n_z| x area whose
    centroid lies at least 3 dp inside the sheet's rim, over twice that
    interior's area (a whole sheet has two sides; a hole loses both).
``radius``
    The lattice sphere's radius error, from the mesh's enclosed volume:
    ``(3 V / 4 pi)^(1/3) - R``, in voxels (positive: too big).
``flicker``
    Each frame's mesh moved back by its translation, then the RMS distance of
    its vertices to frame 0's mesh (VTK's point-to-cell distance), averaged
    over the frames, in voxels: what changes beyond the translation.
``cost``
    Seconds per frame on the still pool, median and min-max of ``--repeat``
    runs (sph2vdb: ``splat_frame`` making surface, density and velocity as
    the converter does; peers: the reconstruction alone).  ``--million``
    adds the same timing on a 1 M-particle block (bench_convert's particles).

Not a test: it prints a Markdown table.

Usage::

    python benchmarks/bench_surface.py [--repeat 3] [--million] [--no-peers] [--tools a,b]
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

DP = 0.01
VOXEL = DP / 2
JITTER = 0.1
SHIFT = np.array([0.3, 0.2, 0.1]) * VOXEL  # flicker: the block's step a frame
FRAMES = 6
WALL = 5 * DP
RIM = 3 * DP
RADIUS = 0.1


# --------------------------------------------------------------------------- particles


def _lattice(counts, seed):
    axes = [(np.arange(n) + 0.5) * DP for n in counts]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    rng = np.random.default_rng(seed)
    return grid + rng.normal(0.0, JITTER * DP, grid.shape)


def still_pool(counts=(60, 60, 15), seed=0):
    """The pool's particles and its extent (x, y, z sizes)."""
    return _lattice(counts, seed).astype(np.float32), np.array(counts) * DP


def sheet(counts=(50, 50), seed=1):
    return _lattice((counts[0], counts[1], 1), seed).astype(np.float32), np.array(counts) * DP


def lattice_sphere(radius=RADIUS):
    n = int(np.ceil(radius / DP)) + 1
    axis = (np.arange(-n, n) + 0.5) * DP
    pts = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3)
    centre = np.array([0.3, 0.3, 0.3]) + np.array([0.0031, 0.0017, 0.0043])
    return (pts[np.linalg.norm(pts, axis=1) < radius] + centre).astype(np.float32), centre


def flicker_frames(counts=(20, 20, 10), seed=2):
    base = _lattice(counts, seed) + 0.1
    return [(base + f * SHIFT).astype(np.float32) for f in range(FRAMES)]


def scenes():
    pool, extent = still_pool()
    layer, size = sheet()
    ball, centre = lattice_sphere()
    return {
        "pool": [pool],
        "sheet": [layer],
        "sphere": [ball],
        "flicker": flicker_frames(),
    }, {"extent": extent, "sheet": size, "centre": centre}


# --------------------------------------------------------------------------- metrics


def triangles(faces):
    """Triangles from an (F, 3) or (F, 4) index array (quads split along one diagonal)."""
    faces = np.asarray(faces, np.int64)
    if faces.shape[1] == 3:
        return faces
    return np.concatenate([faces[:, [0, 1, 2]], faces[:, [0, 2, 3]]])


def face_geometry(verts, tris):
    a, b, c = (verts[tris[:, i]] for i in range(3))
    cross = np.cross(b - a, c - a)
    area2 = np.linalg.norm(cross, axis=1)
    keep = area2 > 0
    normal = cross[keep] / area2[keep, None]
    return (a + b + c)[keep] / 3, normal, 0.5 * area2[keep]


def _weighted_percentile(values, weights, q):
    order = np.argsort(values)
    cum = np.cumsum(weights[order])
    return float(values[order][np.searchsorted(cum, q / 100 * cum[-1])])


def tilt(mesh, extent):
    """Area-weighted RMS and P95 of the normals' angle from +Z on the pool's top (degrees)."""
    centre, normal, area = face_geometry(*mesh)
    x, y, z = centre.T
    top = (
        (z > extent[2] / 2)
        & (x > WALL)
        & (x < extent[0] - WALL)
        & (y > WALL)
        & (y < extent[1] - WALL)
    )
    if not top.any():
        return float("nan"), float("nan")
    # a face's orientation does not matter to the tilt: meshers differ in winding
    angle = np.degrees(np.arccos(np.clip(np.abs(normal[top, 2]), 0, 1)))
    w = area[top]
    return float(np.sqrt(np.sum(w * angle**2) / w.sum())), _weighted_percentile(angle, w, 95)


def sheet_area(mesh, size):
    centre, normal, area = face_geometry(*mesh)
    x, y = centre[:, 0], centre[:, 1]
    inner = (x > RIM) & (x < size[0] - RIM) & (y > RIM) & (y < size[1] - RIM)
    interior = (size[0] - 2 * RIM) * (size[1] - 2 * RIM)
    return float(np.sum(np.abs(normal[inner, 2]) * area[inner]) / (2 * interior))


def enclosed_volume(mesh):
    verts, tris = mesh
    a, b, c = (verts[tris[:, i]].astype(np.float64) for i in range(3))
    return abs(float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum()) / 6.0)


def sphere_error(mesh):
    r = (3 * enclosed_volume(mesh) / (4 * np.pi)) ** (1 / 3)
    return (r - RADIUS) / VOXEL


def _polydata(mesh):
    import vtk
    from vtk.util.numpy_support import numpy_to_vtk, numpy_to_vtkIdTypeArray

    verts, tris = mesh
    points = vtk.vtkPoints()
    points.SetData(numpy_to_vtk(np.ascontiguousarray(verts, np.float64), deep=True))
    cells = vtk.vtkCellArray()
    offsets = np.arange(0, 3 * len(tris) + 1, 3, dtype=np.int64)
    cells.SetData(
        numpy_to_vtkIdTypeArray(offsets, deep=True),
        numpy_to_vtkIdTypeArray(np.ascontiguousarray(tris.ravel(), np.int64), deep=True),
    )
    poly = vtk.vtkPolyData()
    poly.SetPoints(points)
    poly.SetPolys(cells)
    return poly


def flicker(meshes):
    """Mean over frames of the RMS distance (voxels) of its vertices, moved back, to frame 0."""
    import vtk

    reference = vtk.vtkImplicitPolyDataDistance()
    reference.SetInput(_polydata(meshes[0]))
    out = []
    for f, (verts, _) in enumerate(meshes[1:], start=1):
        moved = verts - f * SHIFT
        d = np.array([reference.EvaluateFunction(p) for p in moved.astype(np.float64)])
        out.append(np.sqrt(np.mean(d**2)) / VOXEL)
    return float(np.mean(out))


def measure(meshes, info):
    rms, p95 = tilt(meshes["pool"][0], info["extent"])
    return {
        "tilt_rms": rms,
        "tilt_p95": p95,
        "sheet": sheet_area(meshes["sheet"][0], info["sheet"]),
        "radius": sphere_error(meshes["sphere"][0]),
        "flicker": flicker(meshes["flicker"]),
    }


# --------------------------------------------------------------------------- tools

# sph2vdb variants: name -> keyword arguments of splat_frame beyond the common ones
OURS = {
    "sph2vdb old default (no denoising)": {"denoise": 0.0},
    "sph2vdb --smooth 2 (old: 2 curvature-flow passes)": {"denoise": 0.0, "smoothing": 2},
    "sph2vdb new default (--denoise-surface 3)": {},
    "sph2vdb --denoise-surface 2": {"denoise": 2.0},
    "sph2vdb --denoise-surface 4": {"denoise": 4.0},
    "sph2vdb denoise 3, correction 1": {"denoise": 3.0, "_correction": 1.0},
    "sph2vdb denoise 3, no correction": {"denoise": 3.0, "_correction": 0.0},
    "sph2vdb denoise 3, bound 1 voxel": {"denoise": 3.0, "_bound": 1.0},
    "sph2vdb --surface anisotropic --denoise-surface 0": {
        "surface": "anisotropic",
        "denoise": 0.0,
    },
    "sph2vdb --surface anisotropic (denoise 3)": {"surface": "anisotropic"},
    "sph2vdb anisotropic, lambda 0 (centres kept), denoise 0": {
        "surface": "anisotropic",
        "denoise": 0.0,
        "_lambda": 0.0,
    },
}


def _ours_grids(pos, options):
    from sph2vdb.splat import anisotropy, bandfilter, splat_frame

    options = dict(options)
    anisotropy.LAMBDA = options.pop("_lambda", 0.9)
    # the filter's inner constants, for the candidates that change them
    bandfilter.CORRECTION = options.pop("_correction", 1.5)
    bandfilter.BOUND = options.pop("_bound", 0.5)
    return splat_frame(
        pos,
        voxel_size=VOXEL,
        h=DP,
        volumes=DP**3,
        velocity=np.zeros_like(pos),
        velocity_voxel_size=2 * VOXEL,
        **options,
    )


def grid_mesh(grid):
    from sph2vdb.vdb import to_openvdb

    vdb = to_openvdb(grid)
    points, quads = vdb.convertToQuads(0.0)
    return np.asarray(points, np.float64), triangles(quads)


def _timings(call, particles, repeat):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        call(particles)
        times.append(time.perf_counter() - t0)
    return times


def run_in_process(mesh_of, call, frames_of, repeat, big=None):
    """Meshes of every scene's frames, then ``repeat`` timed ``call``s on the pool (and ``big``)."""
    meshes = {name: [mesh_of(p) for p in frames] for name, frames in frames_of.items()}
    times = _timings(call, frames_of["pool"][0], repeat)
    big_times = [] if big is None else _timings(call, big, repeat)
    return meshes, times, big_times


SPLASHSURF = {
    "splashsurf (no smoothing)": {},
    "splashsurf (smoothing 25 it, barnacles)": {
        "mesh_cleanup": True,
        "decimate_barnacles": True,
        "mesh_smoothing_iters": 25,
        "mesh_smoothing_weights": True,
    },
}


def _splashsurf_mesh(pos, options):
    import pysplashsurf

    mesh, _ = pysplashsurf.reconstruction_pipeline(
        np.asarray(pos, np.float64),
        particle_radius=DP / 2,
        smoothing_length=2.0,
        cube_size=1.0,
        **options,
    )
    m = mesh.mesh
    return np.asarray(m.vertices, np.float64), triangles(np.asarray(m.triangles))


def _blender_child(data_path, out_path, repeat):
    """In a subprocess: Points to SDF Grid (radius dp, voxel dp/2), Grid to Mesh, for each set."""
    import bpy

    data = np.load(data_path)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    tree = bpy.data.node_groups.new("surface", "GeometryNodeTree")
    tree.interface.new_socket("Geometry", in_out="INPUT", socket_type="NodeSocketGeometry")
    tree.interface.new_socket("Geometry", in_out="OUTPUT", socket_type="NodeSocketGeometry")
    nodes, links = tree.nodes, tree.links
    source, sink = nodes.new("NodeGroupInput"), nodes.new("NodeGroupOutput")
    points = nodes.new("GeometryNodeMeshToPoints")
    sdf = nodes.new("GeometryNodePointsToSDFGrid")
    sdf.inputs["Radius"].default_value = DP
    sdf.inputs["Voxel Size"].default_value = VOXEL
    to_mesh = nodes.new("GeometryNodeGridToMesh")
    to_mesh.inputs["Threshold"].default_value = 0.0
    to_mesh.inputs["Adaptivity"].default_value = 0.0
    links.new(source.outputs[0], points.inputs["Mesh"])
    links.new(points.outputs["Points"], sdf.inputs["Points"])
    links.new(sdf.outputs["SDF Grid"], to_mesh.inputs["Grid"])
    links.new(to_mesh.outputs["Mesh"], sink.inputs[0])

    def evaluate(pos):
        mesh = bpy.data.meshes.new("points")
        mesh.vertices.add(len(pos))
        mesh.vertices.foreach_set("co", np.ascontiguousarray(pos, np.float32).ravel())
        obj = bpy.data.objects.new("points", mesh)
        bpy.context.scene.collection.objects.link(obj)
        bpy.context.evaluated_depsgraph_get()
        modifier = obj.modifiers.new("surface", "NODES")
        modifier.node_group = tree
        t0 = time.perf_counter()
        evaluated = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
        elapsed = time.perf_counter() - t0
        result = evaluated.data
        verts = np.empty(len(result.vertices) * 3, np.float32)
        result.vertices.foreach_get("co", verts)
        sizes = np.empty(len(result.polygons), np.int32)
        result.polygons.foreach_get("loop_total", sizes)
        loops = np.empty(len(result.loops), np.int32)
        result.loops.foreach_get("vertex_index", loops)
        bpy.data.objects.remove(obj)
        bpy.data.meshes.remove(mesh)
        assert (sizes == 4).all() or (sizes == 3).all()
        return verts.reshape(-1, 3), loops.reshape(len(sizes), -1), elapsed

    out = {}
    for key in data.files:
        verts, faces, _ = evaluate(data[key])
        out[key + "/v"] = verts
        out[key + "/f"] = faces
    times = [evaluate(data["pool/0"])[2] for _ in range(repeat)]
    big = [evaluate(data["big"])[2] for _ in range(repeat)] if "big" in data.files else []
    out["times"] = np.array(times)
    out["big_times"] = np.array(big)
    np.savez(out_path, **out)


def run_blender(frames_of, repeat, big=None):
    with tempfile.TemporaryDirectory(prefix="bench_surface_") as tmp:
        data = {
            f"{name}/{i}": p for name, frames in frames_of.items() for i, p in enumerate(frames)
        }
        if big is not None:
            data["big"] = big
        data_path = os.path.join(tmp, "in.npz")
        out_path = os.path.join(tmp, "out.npz")
        np.savez(data_path, **data)
        cmd = [
            sys.executable,
            os.path.abspath(__file__),
            "--blender-child",
            data_path,
            out_path,
            str(repeat),
        ]
        done = subprocess.run(cmd, capture_output=True, text=True, check=False)
        if done.returncode:
            raise RuntimeError(done.stderr.strip().splitlines()[-1])
        got = np.load(out_path)
        meshes = {
            name: [
                (got[f"{name}/{i}/v"].astype(np.float64), triangles(got[f"{name}/{i}/f"]))
                for i in range(len(frames))
            ]
            for name, frames in frames_of.items()
        }
        return meshes, list(got["times"]), list(got["big_times"])


# --------------------------------------------------------------------------- driver


def _spread(times):
    if not times:
        return "—"
    t = np.array(times)
    return f"{np.median(t):.3f} ({t.min():.3f}–{t.max():.3f})"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeat", type=int, default=3, help="timed runs per tool")
    parser.add_argument("--million", action="store_true", help="also time a 1 M-particle block")
    parser.add_argument("--no-peers", action="store_true", help="only sph2vdb")
    parser.add_argument("--tools", help="comma-separated substrings of the rows to run")
    parser.add_argument("--json", help="also write the figures to this file")
    parser.add_argument("--blender-child", nargs=3, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.blender_child:
        _blender_child(args.blender_child[0], args.blender_child[1], int(args.blender_child[2]))
        return 0
    frames_of, info = scenes()
    big = None
    if args.million:
        sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
        from bench_convert import dam_break_block

        big = dam_break_block(1_000_000)[0]

    rows = [(name, "ours", opts) for name, opts in OURS.items()]
    if not args.no_peers:
        rows += [(name, "splashsurf", opts) for name, opts in SPLASHSURF.items()]
        rows.append(("Blender Points to SDF Grid (radius dp)", "blender", None))
    if args.tools:
        wanted = [w.strip() for w in args.tools.split(",")]
        rows = [r for r in rows if any(w in r[0] for w in wanted)]
    print(
        f"dp = {DP} m, voxel = {VOXEL} m, h = dp, jitter {JITTER} dp; {os.cpu_count()} cores; "
        f"load average {os.getloadavg()[0]:.2f}; {args.repeat} timed runs: median (min–max)"
    )
    header = (
        "| tool | tilt RMS ° | tilt P95 ° | sheet area kept | sphere radius error (voxels) "
        "| flicker RMS (voxels) | s / pool frame (54 k) |"
    )
    if big is not None:
        header += " s / 1 M frame |"
    print(header)
    print("|---" * (header.count("|") - 1) + "|")
    figures = {}
    for name, kind, opts in rows:
        if kind == "ours":
            meshes, times, big_times = run_in_process(
                lambda p, o=opts: grid_mesh(_ours_grids(p, o)["surface"]),
                lambda p, o=opts: _ours_grids(p, o),
                frames_of,
                args.repeat,
                big,
            )
        elif kind == "splashsurf":
            mesh_of = functools.partial(_splashsurf_mesh, options=opts)
            meshes, times, big_times = run_in_process(mesh_of, mesh_of, frames_of, args.repeat, big)
        else:
            meshes, times, big_times = run_blender(frames_of, args.repeat, big)
        m = measure(meshes, info)
        m["times"], m["big_times"] = list(map(float, times)), list(map(float, big_times))
        figures[name] = m
        line = (
            f"| {name} | {m['tilt_rms']:.2f} | {m['tilt_p95']:.2f} | {100 * m['sheet']:.1f} % | "
            f"{m['radius']:+.2f} | {m['flicker']:.3f} | {_spread(times)} |"
        )
        if big is not None:
            line += f" {_spread(big_times)} |"
        print(line, flush=True)
    print(f"load average after the run: {os.getloadavg()[0]:.2f}")
    if args.json:
        with open(args.json, "w") as handle:
            json.dump(figures, handle, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
