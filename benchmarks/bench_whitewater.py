"""Measure the ways of drawing whitewater: look (images) and cost (CPU seconds a frame).

    python benchmarks/bench_whitewater.py VDB_DIR --frame 22 [--size 480x270] [--samples 16]
        [--out DIR]

``VDB_DIR`` is a ``sph2vdb convert --foam`` output (diffuse PLYs and, for the volume option,
the ``foam``/``spray``/``bubble`` fog grids).  Each option renders the same frame with the
add-on's default scene, in this process (``bpy``), and the table gives

* ``points`` — diffuse points drawn (0 for the volume);
* ``cpu s`` — CPU seconds of the render (all of Cycles' threads: a figure that the machine's
  load does not inflate as it does wall time), and ``wall s`` next to it;
* ``image`` — the PNG written into ``--out``, to judge the look.

Options: ``balls`` (the add-on's size before: one sphere per particle at 2.5x its radius,
with today's materials),
``points`` (one point per particle at its physical size), ``clouds`` (the default: a cloud of
small points per particle, ``foam_points.DIFFUSE_LOOKS``), ``clouds-preview`` (the preview
quality's share of them) and ``fog-volume`` (the foam fog grids as a scattering volume, no
points).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from sph2vdb.blender.render import QUALITIES  # noqa: E402

#: option -> (keyword arguments of ``import_simulation``, inputs set on each diffuse modifier)
OPTIONS = {
    "balls": ({}, {"Points_per_Particle": 1, "Spread": 0.0, "Radius_Scale": 2.5}),
    "points": ({}, {"Points_per_Particle": 1, "Spread": 0.0, "Radius_Scale": 1.0}),
    "clouds": ({}, {}),
    "clouds-preview": ({"foam_density": QUALITIES["preview"]["foam_density"]}, {}),
    "fog-volume": ({"foam": False, "foam_volume": True}, {}),
}


def _count_points(made, frame) -> int:
    import bpy

    total = 0
    deps = bpy.context.evaluated_depsgraph_get()
    for kind in ("foam", "spray", "bubbles"):
        obj = made.get(kind)
        if obj is None:
            continue
        # the modifier makes a point cloud; the object's own mesh stays empty
        geometry = obj.evaluated_get(deps).evaluated_geometry()  # keeps the cloud alive
        cloud = geometry.pointcloud
        total += 0 if cloud is None else len(cloud.points)
    return total


def run(vdb: Path, frame: int, size: tuple[int, int], samples: int, out: Path) -> list[tuple]:
    import bpy

    import blender_addon
    from blender_addon import foam_points, importer, nodes

    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for name, (options, inputs) in OPTIONS.items():
        bpy.ops.wm.read_factory_settings(use_empty=True)
        blender_addon.register()
        made = importer.import_simulation(str(vdb), **options)
        scene = bpy.context.scene
        scene.render.resolution_x, scene.render.resolution_y = size
        scene.render.resolution_percentage = 100
        scene.cycles.samples = samples
        scene.cycles.device = "CPU"
        scene.frame_set(importer.frame_of_file(made["volume"], frame))
        for kind in ("foam", "spray", "bubbles") if inputs else ():
            if made.get(kind) is not None:
                nodes.set_modifier_inputs(made[kind].modifiers[foam_points.MODIFIER], **inputs)
        points = _count_points(made, frame)
        scene.render.filepath = str(out / f"{name}.png")
        cpu, wall = time.process_time(), time.perf_counter()
        bpy.ops.render.render(write_still=True)
        rows.append(
            (
                name,
                points,
                time.process_time() - cpu,
                time.perf_counter() - wall,
                scene.render.filepath,
            )
        )
        blender_addon.unregister()
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("vdb", type=Path)
    parser.add_argument("--frame", type=int, default=22)
    parser.add_argument("--size", default="480x270")
    parser.add_argument("--samples", type=int, default=16)
    parser.add_argument("--out", type=Path, default=Path("whitewater_bench"))
    args = parser.parse_args(argv)
    width, height = (int(v) for v in args.size.lower().split("x"))
    rows = run(args.vdb, args.frame, (width, height), args.samples, args.out)
    print(
        f"frame {args.frame}, {width}x{height}, {args.samples} samples, "
        f"load {os.getloadavg()[0]:.1f}"
    )
    print("| option | points | cpu s | wall s | image |\n|---|---:|---:|---:|---|")
    for name, points, cpu, wall, image in rows:
        print(f"| {name} | {points} | {cpu:.1f} | {wall:.1f} | {image} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
