"""Benchmark: one particle frame to OpenVDB grids, beside Blender's and splashsurf's own tools.

For each size a dam-break-like block (a jittered cubic lattice, dp = 0.01 m, twice
as long as it is wide and high) is written once as a DualSPHysics-style legacy
VTK file.  Then, each in its own subprocess so that peak memory is per tool:

- ``sph2vdb``: read the file, splat ``surface`` (level set) and ``density`` at
  voxel = dp/2 and ``velocity`` at voxel = dp (the converter's default) with
  h = dp, release the particles, write the ``.vdb`` with
  :func:`sph2vdb.vdb.write_vdb` (releasing each grid's tiles once copied, as
  the converter does);
- ``sph2vdb-fullvel``: the same with ``velocity`` at voxel = dp/2 too
  (``--velocity-voxel`` equal to the voxel size);
- ``sph2vdb-convert``: the whole process, start-up included: ``sph2vdb convert``
  of ``--frames`` copies of the file at the converter's defaults, timed from
  launch to exit and divided by the frames (the read/splat/write columns stay
  empty);
- ``blender-sdf``: Blender's Geometry Nodes "Points to SDF Grid" (radius dp,
  voxel dp/2) alone, stored as a grid of a volume, run headless through ``bpy``
  (the issue's yardstick);
- ``blender-sdf-mesh``: the same followed by "Grid to Mesh" (what a user who
  wants to see the surface evaluates);
- Blender's Geometry Nodes "Points to Volume" (radius dp, voxel dp/2);
- pysplashsurf ``reconstruct_surface`` (particle radius dp/2, smoothing length
  2 and cube size 1 in particle radii: h = dp, cubes of dp/2).

For the peers only the evaluation is timed (not building the mesh or loading
Blender).  With ``--repeat N`` the tools run N times, interleaved; each cell is
the median and, below it in brackets, the min-max of the runs, and each run's
total and load average (1 min, sampled as the run starts) are listed after the
table.  The ratios to Blender's Points to SDF Grid are taken per round (the
runs of one round are minutes apart, so a load spell hits both) and given as
median (min-max) over the rounds.  Not a test: it prints tables.

Usage::

    python benchmarks/bench_convert.py [--sizes 100k,1M,4M] [--quick] [--no-peers] [--repeat N]
        [--tools sph2vdb,sph2vdb-convert,blender-sdf] [--frames 3]
        [--baseline DIR]   # also the sph2vdb rows with checkout DIR's package, as a before/after

With ``sph2vdb-convert`` and ``sph2vdb`` both run, the whole process's time over the
in-process frame's is also given per round (issue 10 asks it within 10 % of 1); with
``--baseline`` the same for the baseline's rows.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

DP = 0.01
VOXEL = DP / 2
PEERS = ("blender-sdf", "blender-sdf-mesh", "blender-volume", "splashsurf")
OURS = ("sph2vdb", "sph2vdb-fullvel", "sph2vdb-convert")
YARDSTICK = "blender-sdf"


# --------------------------------------------------------------------------- data


def dam_break_block(n: int, seed: int = 0):
    """About ``n`` particles in a 2:1:1 block, jittered by 5 % of dp, with a swirling velocity."""
    side = max(int(round((n / 2) ** (1 / 3))), 1)
    grid = np.stack(
        np.meshgrid(np.arange(2 * side), np.arange(side), np.arange(side), indexing="ij"), -1
    ).reshape(-1, 3)
    rng = np.random.default_rng(seed)
    pos = (grid + 0.5) * DP + rng.uniform(-0.05 * DP, 0.05 * DP, grid.shape)
    centre = pos.mean(axis=0)
    vel = np.cross(pos - centre, [0.0, 0.0, 1.0]) + [0.5, 0.0, -0.2]
    return pos.astype(np.float32), vel.astype(np.float32)


def write_partvtk(path: str, pos: np.ndarray, vel: np.ndarray, rhop=None, dp: float = DP) -> None:
    """Write a legacy binary VTK file laid out like DualSPHysics' PartVTK output
    (density ``rhop``, 1000 where not given; mass that of a particle of spacing ``dp``)."""
    n = len(pos)
    big = ">f4"
    with open(path, "wb") as f:
        f.write(b"# vtk DataFile Version 3.0\nvtk output\nBINARY\nDATASET POLYDATA\n")
        f.write(f"POINTS {n} float\n".encode())
        f.write(pos.astype(big).tobytes())
        f.write(f"\nVERTICES {n} {2 * n}\n".encode())
        cells = np.empty((n, 2), ">i4")
        cells[:, 0] = 1
        cells[:, 1] = np.arange(n)
        f.write(cells.tobytes())
        f.write(f"\nPOINT_DATA {n}\nSCALARS Idp unsigned_int\nLOOKUP_TABLE default\n".encode())
        f.write(np.arange(n, dtype=">u4").tobytes())
        f.write(b"\nFIELD FieldData 5\n")
        arrays = [
            ("Vel", vel, "float"),
            ("Rhop", np.full(n, 1000.0) if rhop is None else rhop, "float"),
            ("Mass", np.full(n, 1000.0 * dp**3), "float"),
            ("Press", np.zeros(n), "float"),
            ("Type", np.full(n, 3), "unsigned_char"),
        ]
        for name, values, kind in arrays:
            comps = 3 if values.ndim == 2 else 1
            f.write(f"{name} {comps} {n} {kind}\n".encode())
            f.write(values.astype(big if kind == "float" else "u1").tobytes())
            f.write(b"\n")


# --------------------------------------------------------------------------- children


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # kB on Linux


def run_sph2vdb(path: str, out: str, velocity_voxel: float = 2 * VOXEL) -> dict:
    from sph2vdb.io import read_particles
    from sph2vdb.io.spacing import particle_volumes
    from sph2vdb.splat import splat_frame
    from sph2vdb.vdb import load_openvdb, write_vdb

    load_openvdb()
    # load the compiled kernels of the splatter and the writer from Numba's cache before timing
    warm = np.random.default_rng(1).uniform(0, 0.1, (2000, 3)).astype(np.float32)
    grids = splat_frame(
        warm,
        voxel_size=VOXEL,
        h=DP,
        volumes=DP**3,
        velocity=warm,
        velocity_voxel_size=velocity_voxel,
    )
    write_vdb(out, list(grids.values()), {"frame": 0})

    c0 = time.process_time()
    t0 = time.perf_counter()
    frame = read_particles(path)
    t1 = time.perf_counter()
    grids = splat_frame(
        frame.positions,
        voxel_size=VOXEL,
        h=DP,
        volumes=particle_volumes(frame, DP),
        velocity=frame.velocity,
        velocity_voxel_size=velocity_voxel,
    )
    t2 = time.perf_counter()
    c2 = time.process_time()
    particles = len(frame)
    del frame  # a frame loop has no use for the particles once splatted
    active = {name: _active_voxels(g) for name, g in grids.items()}
    t3 = time.perf_counter()
    c3 = time.process_time()
    write_vdb(out, list(grids.values()), {"frame": 0}, release=True)
    t4 = time.perf_counter()
    c4 = time.process_time()
    return {
        "cpu": (c2 - c0) + (c4 - c3),  # process CPU seconds of the timed steps (all threads)
        "read": t1 - t0,
        "splat": t2 - t1,
        "write": t4 - t3,
        "particles": particles,
        "active": sum(active.values()),
        "detail": active,
        "file_mb": os.path.getsize(out) / 1e6,
    }


def _active_voxels(grid) -> int:
    """Voxels the writer will keep active: those differing from the background."""
    values = grid.values
    if grid.is_vector:
        return int(np.count_nonzero(np.any(values != grid.background, axis=-1)))
    return int(np.count_nonzero(values != np.float32(grid.background)))


def run_blender(path: str, which: str) -> dict:
    import bpy

    from sph2vdb.io import read_particles

    pos = read_particles(path).positions
    bpy.ops.wm.read_factory_settings(use_empty=True)
    mesh = bpy.data.meshes.new("points")
    mesh.vertices.add(len(pos))
    mesh.vertices.foreach_set("co", pos.ravel())
    obj = bpy.data.objects.new("points", mesh)
    bpy.context.scene.collection.objects.link(obj)
    bpy.context.evaluated_depsgraph_get()  # evaluate the bare mesh outside the timing

    tree = bpy.data.node_groups.new("bench", "GeometryNodeTree")
    tree.interface.new_socket("Geometry", in_out="INPUT", socket_type="NodeSocketGeometry")
    tree.interface.new_socket("Geometry", in_out="OUTPUT", socket_type="NodeSocketGeometry")
    nodes, links = tree.nodes, tree.links
    source = nodes.new("NodeGroupInput")
    sink = nodes.new("NodeGroupOutput")
    points = nodes.new("GeometryNodeMeshToPoints")
    links.new(source.outputs[0], points.inputs["Mesh"])
    if which.startswith("blender-sdf"):
        grid = nodes.new("GeometryNodePointsToSDFGrid")
        grid.inputs["Radius"].default_value = DP
        grid.inputs["Voxel Size"].default_value = VOXEL
        links.new(points.outputs["Points"], grid.inputs["Points"])
        if which == "blender-sdf-mesh":
            to_mesh = nodes.new("GeometryNodeGridToMesh")
            to_mesh.inputs["Threshold"].default_value = 0.0
            links.new(grid.outputs["SDF Grid"], to_mesh.inputs["Grid"])
            links.new(to_mesh.outputs["Mesh"], sink.inputs[0])
        else:  # the grid alone: stored on a one-voxel volume so that it is evaluated
            cube = nodes.new("GeometryNodeVolumeCube")
            for axis in "XYZ":
                cube.inputs[f"Resolution {axis}"].default_value = 2
            store = nodes.new("GeometryNodeStoreNamedGrid")
            store.data_type = "FLOAT"
            store.inputs["Name"].default_value = "surface"
            links.new(cube.outputs["Volume"], store.inputs["Volume"])
            links.new(grid.outputs["SDF Grid"], store.inputs["Grid"])
            links.new(store.outputs["Volume"], sink.inputs[0])
    else:
        volume = nodes.new("GeometryNodePointsToVolume")
        volume.inputs["Resolution Mode"].default_value = "Size"
        volume.inputs["Voxel Size"].default_value = VOXEL
        volume.inputs["Radius"].default_value = DP
        links.new(points.outputs["Points"], volume.inputs["Points"])
        links.new(volume.outputs["Volume"], sink.inputs[0])
    modifier = obj.modifiers.new("bench", "NODES")
    modifier.node_group = tree

    t0 = time.perf_counter()
    depsgraph = bpy.context.evaluated_depsgraph_get()
    evaluated = obj.evaluated_get(depsgraph)
    result = {"splat": time.perf_counter() - t0, "particles": len(pos)}
    if which == "blender-sdf-mesh":
        result["mesh_vertices"] = len(evaluated.data.vertices)
    elif which == "blender-sdf":  # make sure the grid was made, not skipped
        geometry = evaluated.evaluated_geometry()  # held: the volume lives as long as it does
        names = [g.name for g in geometry.volume.grids]
        assert "surface" in names, f"no SDF grid was evaluated (grids {names})"
    return result


def run_splashsurf(path: str) -> dict:
    import pysplashsurf

    from sph2vdb.io import read_particles

    pos = read_particles(path).positions
    t0 = time.perf_counter()
    # 0.14.1 takes smoothing length and cube size in particle radii, whatever its docstring
    # says (absolute values gave a surface around every particle): h = dp, cube = dp / 2
    surface = pysplashsurf.reconstruct_surface(
        pos, particle_radius=DP / 2, smoothing_length=2.0, cube_size=1.0
    )
    elapsed = time.perf_counter() - t0
    vertices = len(surface.mesh.vertices) if hasattr(surface, "mesh") else None
    return {"splat": elapsed, "particles": len(pos), "mesh_vertices": vertices}


def child(tool: str, path: str, out: str) -> None:
    if tool == "sph2vdb":
        result = run_sph2vdb(path, out)
    elif tool == "sph2vdb-fullvel":
        result = run_sph2vdb(path, out, velocity_voxel=VOXEL)
    elif tool == "splashsurf":
        result = run_splashsurf(path)
    else:
        result = run_blender(path, tool)
    result["rss_mb"] = _peak_rss_mb()
    print("RESULT " + json.dumps(result))


# --------------------------------------------------------------------------- driver


def parse_size(text: str) -> int:
    text = text.strip().lower()
    scale = {"k": 1_000, "m": 1_000_000}.get(text[-1], 1)
    return int(float(text[:-1] if text[-1] in "km" else text) * scale)


def run_convert(path: str, out: str, frames: int, env: dict | None = None) -> dict:
    """``sph2vdb convert`` of ``frames`` links to ``path`` in a fresh process, per frame."""
    folder = out + ".in"
    os.makedirs(folder, exist_ok=True)
    for f in range(frames):
        link = os.path.join(folder, f"PartFluid_{f:04d}.vtk")
        if not os.path.exists(link):
            os.link(path, link)
    cmd = [sys.executable, "-m", "sph2vdb.cli", "convert", folder, "-o", out, "--dp", str(DP),
           "--overwrite"]  # fmt: skip
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env)
    _, status, usage = os.wait4(proc.pid, 0)  # this child's own rusage, not all children's
    elapsed = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    err = proc.stderr.read().decode(errors="replace")
    proc.stderr.close()
    if proc.returncode:
        return {"error": " / ".join(err.strip().splitlines()[-3:]) or f"exit {proc.returncode}"}
    cpu = usage.ru_utime + usage.ru_stime  # the command's own and its waited-for helpers'
    return {"whole": elapsed / frames, "cpu": cpu / frames, "rss_mb": usage.ru_maxrss / 1024.0}


BASELINE = "@baseline"  # the suffix of a row run with another checkout's package


def run_child(tool: str, path: str, out: str, frames: int = 3, baseline: str | None = None) -> dict:
    env = None
    if tool.endswith(BASELINE):  # a row with another checkout's package, for a before/after
        tool = tool.removesuffix(BASELINE)
        env = dict(os.environ, PYTHONPATH=os.path.abspath(baseline))
    if tool == "sph2vdb-convert":
        return run_convert(path, out, frames, env)
    cmd = [sys.executable, os.path.abspath(__file__), "--child", tool, path, out]
    done = subprocess.run(cmd, capture_output=True, text=True, check=False, env=env)
    for line in done.stdout.splitlines():
        if line.startswith("RESULT "):
            return json.loads(line[7:])
    tail = (done.stderr or done.stdout).strip().splitlines()[-3:]
    return {"error": " / ".join(tail) or f"exit {done.returncode}"}


def _total(r: dict) -> float:
    if "error" in r:
        return float("inf")
    if "whole" in r:
        return r["whole"]
    return sum(r.get(k, 0.0) for k in ("read", "splat", "write"))


def _spread(values: list[float], fmt: str = "{:.2f}") -> str:
    """``median (min–max)``, or the one value."""
    if not values:
        return "—"
    text = fmt.format(statistics.median(values))
    if len(values) > 1:
        text += f" ({fmt.format(min(values))}–{fmt.format(max(values))})"
    return text


def row(tool: str, n: int, runs: list[dict]) -> str:
    """One table row: every cell the median (min–max) of the successful runs."""
    good = [r for r in runs if "error" not in r]
    if not good:
        return f"| {tool} | {n:,} | failed: {runs[-1]['error'][:80]} |||||||"

    def cell(key, fmt="{:.2f}"):
        return _spread([r[key] for r in good if r.get(key) is not None], fmt)

    totals = [_total(r) for r in good]
    rates = [n / t / 1e6 for t in totals if t]
    last = good[-1]
    active = (
        f"{last['active']:,}"
        if "active" in last
        else (f"({last['mesh_vertices']:,} mesh verts)" if last.get("mesh_vertices") else "—")
    )
    return (
        f"| {tool} | {n:,} | {cell('read')} | {cell('splat')} | {cell('write')} | "
        f"{_spread(totals)} | {_spread(rates)} M | {cell('rss_mb', '{:.0f}')} | {active} | "
        f"{cell('file_mb', '{:.0f}')} |"
    )


def ratios(runs: dict[str, list[dict]], tools) -> list[str]:
    """Each tool's time over Blender's Points to SDF Grid in the same round, median (min–max)."""
    lines = []
    stick = runs.get(YARDSTICK, [])
    for tool in tools:
        if tool == YARDSTICK or tool not in runs:
            continue
        pairs = zip(runs[tool], stick, strict=False)
        per_round = [
            _total(a) / _total(b) for a, b in pairs if "error" not in a and "error" not in b
        ]
        if per_round:
            lines.append(_per_round_line(f"{tool} / {YARDSTICK}", per_round))
    return lines


def _per_round_line(label: str, per_round: list[float]) -> str:
    """``label: median (min–max) (rounds: a, b, c)``."""
    rounds = ", ".join(f"{x:.2f}" for x in per_round)
    return f"{label}: {_spread(per_round)} (rounds: {rounds})"


def whole_over_frame(runs: dict[str, list[dict]]) -> list[str]:
    """The whole process's time a frame over the in-process frame's, per round."""
    lines = []
    for suffix in ("", BASELINE):
        whole, frame = runs.get("sph2vdb-convert" + suffix), runs.get("sph2vdb" + suffix)
        if not whole or not frame:
            continue
        per_round = [
            _total(a) / _total(b)
            for a, b in zip(whole, frame, strict=False)
            if "error" not in a and "error" not in b
        ]
        pair = f"sph2vdb-convert{suffix} / sph2vdb{suffix}"
        if per_round:
            lines.append(_per_round_line(pair, per_round))
        cpu = [
            a["cpu"] / b["cpu"]
            for a, b in zip(whole, frame, strict=False)
            if "cpu" in a and "cpu" in b
        ]
        if cpu:
            lines.append(_per_round_line(f"{pair}, CPU seconds a frame", cpu))
    return lines


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", default="100k,1M,4M", help="comma-separated particle counts")
    parser.add_argument("--quick", action="store_true", help="only 100k particles")
    parser.add_argument("--no-peers", action="store_true", help="only sph2vdb")
    parser.add_argument("--tools", help=f"comma-separated, of {', '.join(OURS + PEERS)}")
    parser.add_argument("--frames", type=int, default=3, help="frames of sph2vdb-convert's run")
    parser.add_argument("--repeat", type=int, default=1, help="runs per tool, interleaved")
    parser.add_argument(
        "--baseline",
        metavar="DIR",
        help=f"also run the sph2vdb rows (as NAME{BASELINE}) with the package of checkout DIR",
    )
    parser.add_argument("--child", nargs=3, metavar=("TOOL", "FILE", "OUT"), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        child(*args.child)
        return 0
    sizes = [100_000] if args.quick else [parse_size(s) for s in args.sizes.split(",")]
    tools = OURS if args.no_peers else OURS + PEERS
    if args.tools:
        tools = tuple(t for t in args.tools.split(",") if t)
        unknown = sorted(set(tools) - set(OURS + PEERS + tuple(t + BASELINE for t in OURS)))
        if unknown:
            parser.error(f"unknown tools {unknown}; choose from {list(OURS + PEERS)}")
    if args.baseline:  # before each of our rows, the same with the baseline's package
        tools = tuple(
            dict.fromkeys(
                t for tool in tools for t in ((tool + BASELINE, tool) if tool in OURS else (tool,))
            )
        )
    repeat = max(args.repeat, 1)
    print(
        f"dp = {DP} m, voxel = {VOXEL} m, h = dp; {os.cpu_count()} cores; seconds per frame; "
        f"load average {os.getloadavg()[0]:.2f}; median (min–max) of {repeat}"
    )
    log = []
    with tempfile.TemporaryDirectory(prefix="bench_convert_") as tmp:
        for n in sizes:
            path = os.path.join(tmp, f"block_{n}.vtk")
            pos, vel = dam_break_block(n)
            write_partvtk(path, pos, vel)
            particles = len(pos)
            del pos, vel
            runs = {tool: [] for tool in tools}
            for round_ in range(repeat):  # interleaved, so load spells hit every tool
                for tool in tools:
                    out = os.path.join(
                        tmp, f"{tool}_{n}" + ("" if tool.startswith("sph2vdb-convert") else ".vdb")
                    )
                    load = os.getloadavg()[0]
                    result = run_child(tool, path, out, args.frames, args.baseline)
                    runs[tool].append(result)
                    cpu = f" (CPU {result['cpu']:.2f} s)" if "cpu" in result else ""
                    log.append(f"{particles:,} {tool} round {round_ + 1}: "
                               f"{_total(result):.2f} s{cpu}, load {load:.1f}")  # fmt: skip
            print(
                "| tool | particles | read s | splat s | write s | total s | particles/s "
                "| peak RSS MB | active voxels | file MB |"
            )
            print("|---|---|---|---|---|---|---|---|---|---|")
            for tool in tools:
                print(row(tool, particles, runs[tool]), flush=True)
            for line in ratios(runs, tools) + whole_over_frame(runs):
                print(line)
            print()
            os.remove(path)
    print("runs:")
    for line in log:
        print("  " + line)
    print(f"load average after the run: {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
