"""Render the bundled sample at each rung of the Fig. 2 ladder.

The ladder is that of "Advanced fluid visualisation with DualSPHysics and Blender".

    python docs/make_gallery.py [--vdb DIR] [--frame N] [--size 960x540] [--samples 24]

writes ``docs/gallery/a_particles.png`` ... ``h_compositing.png``: (a) the SPH
particles, (b) the bare surface, (c) basic material and light, (d) a texture on
the floating body, (e) the water material, (f) foam, (g) motion blur and
(h) compositing. Each rung adds one feature to the one before. ``README.md`` there gets
the command, the wall and CPU seconds of each picture and the load; what follows its first
``## `` heading (notes on other cases) is kept.

Without ``--vdb`` the sample is converted first (with ``sph2vdb convert``, into
``--work`` or a temporary folder), the floating box and the tank are fitted into
``bodies.json`` and ``boundary.obj`` and, when ``sph2vdb foam`` is available, foam
is generated. The script runs itself as the
Blender child process (``--child JOB.json``), so the parent never loads Blender.
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
SAMPLE = REPO / "samples" / "dambreak_box" / "data"
GALLERY = REPO / "docs" / "gallery"

PAPER = "Advanced fluid visualisation with DualSPHysics and Blender"

#: (file stem, what the rung adds), in the order of the paper's Fig. 2.
RUNGS = (
    ("a_particles", "SPH particles as exported by the solver"),
    ("b_surface", "the level-set surface, plainly shaded"),
    ("c_basic", "basic material and sky light"),
    ("d_texture", "wood texture on the floating box"),
    ("e_water", "water material: refraction and absorption"),
    ("f_foam", "foam, spray and bubbles"),
    ("g_motion_blur", "motion blur from the velocity grid"),
    ("h_compositing", "compositing: grade, contrast, vignette"),
)
MAX_BYTES = 700_000  # a 960x540 PNG of a rung is 150-500 KB
WATER = "ocean"  # the water preset of rungs (e) on


# --------------------------------------------------------------------------- parent side


def _sph2vdb(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "sph2vdb.cli", *args], text=True, capture_output=True
    )


def _has_command(name: str) -> bool:
    return _sph2vdb(name, "--help").returncode == 0


def prepare_data(work: Path) -> list[str]:
    """Convert the sample into ``work`` with bodies (and foam when available).

    Returns
    -------
    list of str
        Notes on inputs that could not be made (a rung then shows less).
    """
    notes = []
    if not (work / "manifest.json").is_file():
        print(f"converting {SAMPLE} -> {work}")
        done = _sph2vdb("convert", str(SAMPLE), "-o", str(work))
        if done.returncode != 0:
            raise SystemExit(f"make_gallery: convert failed: {done.stderr.strip()}")
    if not (work / "bodies.json").is_file():
        notes += _fit_bodies(work)
    if not list(work.glob("diffuse_*.ply")):
        if _has_command("foam"):
            print("generating foam")
            done = _sph2vdb("foam", str(SAMPLE), "-o", str(work))
            if done.returncode != 0:
                notes.append(f"foam failed: {done.stderr.strip()}")
        else:
            notes.append("no 'sph2vdb foam' yet: (f)-(h) show no foam")
    return notes


def _fit_bodies(work: Path) -> list[str]:
    """Fit the floating box's rigid motion (and the static tank mesh) from the sample."""
    from sph2vdb.bodies import bodies_from_sequence

    try:
        bodies_from_sequence(SAMPLE, work)
    except Exception as exc:  # a sample without bodies still gets its other rungs
        return [f"no floating body fitted ({exc})"]
    return []


def particles_file(vdb_dir: Path, number: int, folder: Path) -> str:
    """Fluid and floating particles of source frame ``number`` as an ``.npz`` for the child."""
    import json

    from sph2vdb import read_particles

    manifest = json.loads((vdb_dir / "manifest.json").read_text())
    source = next(f["source"] for f in manifest["frames"] if f["number"] == number)
    fluid = read_particles(source)
    try:
        body = read_particles(source, particles="floating").positions
    except Exception:  # formats without body particles
        body = np.zeros((0, 3), np.float32)
    path = folder / "particles.npz"
    dp = float(fluid.meta.get("dp") or manifest.get("settings", {}).get("dp") or 0.02)
    np.savez(path, fluid=fluid.positions, body=body, dp=dp)
    return str(path)


def gallery_job(vdb_dir: Path, out: Path, number: int, size, samples: int, particles: str):
    """The child's job: the render job of ``sph2vdb render`` plus the rungs."""
    from sph2vdb.blender.render import render_job
    from sph2vdb.io.sequence import FrameRange

    job = render_job(
        vdb_dir,
        out,
        frames=FrameRange(number, number + 1),
        samples=samples,
        resolution=tuple(size),
        motion_blur=False,
    )
    job["gallery"] = {"rungs": [stem for stem, _ in RUNGS], "particles": particles}
    return job


def write_index(out: Path, number: int, size, samples: int, shutter: float, times: dict) -> Path:
    """``README.md`` beside the pictures: the command, one line, image and time a rung.

    ``shutter`` is the motion-blur rungs' shutter in frames (the render job's default).
    ``times`` maps a rung to (wall s, CPU s of its Blender child, load average at its end).
    Whatever follows the first ``## `` heading of an existing README is kept.
    """
    command = f"python docs/make_gallery.py --size {size[0]}x{size[1]} --samples {samples}"
    lines = [
        f'# Gallery: the Fig. 2 ladder of "{PAPER}" on the bundled sample',
        "",
        f"Frame {number} of `samples/dambreak_box` (DualSPHysics dam break with a floating box),",
        f"{size[0]}x{size[1]}, {samples} Cycles samples, made by `{command}`",
        "(one Blender child a rung; the times below are its wall and CPU seconds, start-up",
        "included, and the load average of the shared 2-core machine when it ended).",
        "Each picture adds one feature to the one before. The tank and the building come",
        "from `boundary.obj`; the tank walls between the camera and the water are cut away",
        "for every ray but shadow rays (they keep their shadows). Rungs (g) and (h) use",
        f"`sph2vdb render`'s default shutter, {shutter:g} frames.",
        "",
    ]
    path = out / "README.md"
    old = path.read_text(encoding="utf-8") if path.is_file() else ""
    for stem, what in RUNGS:
        head = f"**({stem[0]})** {what}"
        line = head
        if stem in times:
            wall, cpu, load = times[stem]
            line += f" ({wall:.0f} s wall, {cpu:.0f} CPU s, load {load:.1f})"
        else:  # a rung not rendered this time keeps its line (and time)
            line = next((t for t in old.splitlines() if t.startswith(head)), head)
        lines += [line, "", f"![{stem}]({stem}.png)", ""]
    at = old.find("\n## ")
    kept = old[at + 1 :] if at >= 0 else ""
    path.write_text("\n".join(lines) + ("\n" + kept if kept else ""), encoding="utf-8")
    return path


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--vdb", type=Path, help="converted folder (default: convert the sample)")
    parser.add_argument(
        "--work", type=Path, help="where the sample is converted (default: a temporary folder)"
    )
    parser.add_argument("--out", type=Path, default=GALLERY, help="where the PNGs go")
    parser.add_argument("--frame", type=int, help="source frame (default: the box in the flow)")
    parser.add_argument("--size", default="960x540", help="image size WxH")
    parser.add_argument("--samples", type=int, default=24, help="Cycles samples")
    parser.add_argument(
        "--rungs", default="abcdefgh", help="letters of the rungs to render (default all: abcdefgh)"
    )
    args = parser.parse_args(argv)

    from sph2vdb.blender.job import run_job
    from sph2vdb.blender.render import list_vdb_frames, parse_resolution

    with tempfile.TemporaryDirectory(prefix="sph2vdb-gallery-") as tmp:
        notes = []
        vdb_dir = args.vdb
        if vdb_dir is None:
            vdb_dir = args.work or Path(tmp) / "sample"
            notes = prepare_data(vdb_dir)
        frames = [f["number"] for f in list_vdb_frames(vdb_dir)]
        # Late in the sample the front has picked the box up: the richest picture.
        number = args.frame if args.frame is not None else frames[(3 * len(frames)) // 4]
        size = parse_resolution(args.size)["size"]
        args.out.mkdir(parents=True, exist_ok=True)
        started = time.perf_counter()
        job = gallery_job(
            vdb_dir,
            args.out,
            number,
            size,
            args.samples,
            particles_file(vdb_dir, number, Path(tmp)),
        )
        # One child a rung: every picture starts from a fresh Blender, as a user's render would.
        times = {}
        for stem, _ in RUNGS:
            if stem[0] not in args.rungs:
                continue
            job["gallery"]["rungs"] = [stem]
            wall = time.perf_counter()
            cpu = _children_cpu()
            run_job(
                __file__,
                job,
                progress=lambda line: print(line, flush=True),
                output_dirs=(str(args.out),),
            )
            times[stem] = (time.perf_counter() - wall, _children_cpu() - cpu, os.getloadavg()[0])
    write_index(args.out, number, size, args.samples, job["scene"]["shutter"], times)
    for stem, what in RUNGS:
        path = args.out / f"{stem}.png"
        if stem not in times:
            continue
        kb = path.stat().st_size / 1000
        flag = "" if path.stat().st_size <= MAX_BYTES else "  (over 200 KB!)"
        print(
            f"{path.relative_to(REPO) if path.is_relative_to(REPO) else path}: {what}, "
            f"{kb:.0f} KB{flag}"
        )
    print(
        f"frame {number}, {size[0]}x{size[1]}, {args.samples} samples, "
        f"{time.perf_counter() - started:.0f} s"
    )
    for note in notes:
        print(f"note: {note}")
    return 0


def _children_cpu() -> float:
    """CPU seconds (user + system) of the finished child processes so far."""
    used = resource.getrusage(resource.RUSAGE_CHILDREN)
    return used.ru_utime + used.ru_stime


# --------------------------------------------------------------------------- child side


def _plain_material(name: str, colour, roughness: float = 0.5):
    import bpy

    material = bpy.data.materials.new(name)
    if material.node_tree is None:
        material.use_nodes = True
    bsdf = material.node_tree.nodes["Principled BSDF"]
    bsdf.inputs["Base Color"].default_value = (*colour, 1.0)
    bsdf.inputs["Roughness"].default_value = roughness
    return material


def _grey_world(scene, level: float = 0.35):
    """A uniform grey world, as a scientific viewer shows its background."""
    import bpy

    world = bpy.data.worlds.new("SPH2VDB Grey")
    scene.world = world
    if world.node_tree is None:
        world.use_nodes = True
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (level,) * 3 + (1.0,)
    return world


def _particle_object(collection, name, points, radius, material):
    """Points rendered as spheres: mesh vertices turned into points by Geometry Nodes."""
    import bpy

    mesh = bpy.data.meshes.new(name)
    mesh.vertices.add(len(points))
    mesh.vertices.foreach_set("co", np.ascontiguousarray(points, np.float32).ravel())
    mesh.materials.append(material)
    obj = bpy.data.objects.new(name, mesh)
    collection.objects.link(obj)
    tree = bpy.data.node_groups.new(name, "GeometryNodeTree")
    tree.interface.new_socket("Geometry", in_out="INPUT", socket_type="NodeSocketGeometry")
    tree.interface.new_socket("Geometry", in_out="OUTPUT", socket_type="NodeSocketGeometry")
    source = tree.nodes.new("NodeGroupInput")
    to_points = tree.nodes.new("GeometryNodeMeshToPoints")
    to_points.inputs["Radius"].default_value = radius
    material_node = tree.nodes.new("GeometryNodeSetMaterial")
    material_node.inputs["Material"].default_value = material
    sink = tree.nodes.new("NodeGroupOutput")
    tree.links.new(source.outputs[0], to_points.inputs["Mesh"])
    tree.links.new(to_points.outputs["Points"], material_node.inputs["Geometry"])
    tree.links.new(material_node.outputs["Geometry"], sink.inputs[0])
    obj.modifiers.new("points", "NODES").node_group = tree
    return obj


def _surface_material(surface, material) -> None:
    """Replace the water material, which the importer sets inside the surface's node tree."""
    from blender_addon import importer, nodes

    nodes.set_modifier_inputs(surface.modifiers[importer.SURFACE_MODIFIER], Material=material)
    surface.data.materials[0] = material


def _rung_scene(job: dict, stem: str):
    """Import the sequence with the features of rung ``stem`` and the ones before it."""
    from blender_addon import job_scene

    order = [s for s, _ in RUNGS]
    level = order.index(stem)
    at = {s: level >= order.index(s) for s in order}
    # The importer's own camera and cut-away tank, as ``sph2vdb render`` shows them.
    job["scene"].update(
        preset=WATER,
        foam=at["f_foam"],
        motion_blur=at["g_motion_blur"],
        backdrop=at["c_basic"] or stem == "a_particles",
        bodies=at["c_basic"],
        boundary=True,
    )
    # Rung (b) brings its own grey world and viewer light instead of the sky and the sun.
    prepared = job_scene.import_sequence(
        job,
        lighting="sky" if at["c_basic"] or stem == "a_particles" else "none",
        sun=stem != "b_surface",
    )
    scene = prepared.scene
    surface = next(o for o in scene.objects if o.get("sph2vdb_role") == "SURFACE")
    if stem == "a_particles":
        surface.hide_render = True
        _add_particles(job, scene, surface.users_collection[0])
    elif stem == "b_surface":
        from blender_addon import lighting

        _grey_world(scene)
        lighting.add_sun(surface.users_collection[0], "Viewer Light", strength=2.0)
        _surface_material(surface, _plain_material("Plain", (0.8, 0.8, 0.8)))
    elif stem in ("c_basic", "d_texture"):
        _surface_material(surface, _plain_material("Basic Water", (0.15, 0.35, 0.75), 0.2))
    if stem in ("a_particles", "b_surface", "c_basic"):
        plain = _plain_material("Plain Body", (0.3, 0.3, 0.3))
        for body in prepared.bodies:
            body.data.materials[0] = plain
    if at["h_compositing"]:
        job["scene"]["compositing"] = "cinematic"
    return prepared


def _add_particles(job: dict, scene, collection):
    data = np.load(job["gallery"]["particles"])
    dp = float(data["dp"])
    water = _plain_material("Particles", (0.1, 0.3, 0.8), 0.4)
    _particle_object(collection, "Fluid Particles", data["fluid"], 0.5 * dp, water)
    if len(data["body"]):
        wood = _plain_material("Body Particles", (0.6, 0.35, 0.15), 0.5)
        _particle_object(collection, "Body Particles", data["body"], 0.5 * dp, wood)


def run_gallery(job: dict) -> None:
    """Child side: one render per rung of the job, each from a fresh import."""
    from blender_addon import render_setup
    from blender_addon.headless import check_vdb_files, progress

    check_vdb_files(job["frames"])
    out = job["output"]["dir"]
    for stem in job["gallery"]["rungs"]:
        started = time.perf_counter()
        rung = {**job, "scene": dict(job["scene"]), "output": dict(job["output"])}
        rung["output"]["still"] = os.path.join(out, f"{stem}.png")
        prepared = _rung_scene(rung, stem)
        size = render_setup.configure_render(prepared.scene, rung["render"], rung["scene"])
        render_setup.configure_png(prepared.scene)
        render_setup.apply_look(prepared.scene, rung["scene"])
        render_setup.render_frames(prepared, rung, size)
        progress(f"{stem} in {time.perf_counter() - started:.1f} s")


if __name__ == "__main__":
    if len(sys.argv) == 2 and sys.argv[1].endswith(".json"):
        sys.path.insert(0, str(REPO))
        from blender_addon.headless import exit_now, run_main

        exit_now(run_main(run_gallery))
    sys.exit(main())
