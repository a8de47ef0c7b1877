"""The ``sph2vdb`` command: a thin layer over the library.

Every failure the user can fix prints one line (``sph2vdb: FILE: problem``)
and exits with status 1; usage errors exit with 2 (argparse's convention).
"""

from __future__ import annotations

import argparse
import os
import sys
import warnings

from ..errors import Sph2VdbError
from ..version import __version__
from .argtypes import (
    PAPER,
    file_prefix,
    frame_range,
    memory_size,
    positive_float,
    positive_int,
)


def add_convert_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``sph2vdb convert`` (also used by ``sph2vdb demo``)."""
    parser.add_argument(
        "input",
        help="particle file, folder, glob ('PartFluid_*.vtk'), printf ('PartFluid_%%04d.vtk') "
        "or {} pattern",
    )
    parser.add_argument("-o", "--output", required=True, help="output folder (created if missing)")
    grid = parser.add_argument_group("grids")
    grid.add_argument(
        "--dp",
        type=positive_float,
        help="particle spacing in m (default: case XML, else (Mass/rho0)^(1/3), "
        "else nearest-neighbour distance of the first frame)",
    )
    grid.add_argument("--voxel-size", type=positive_float, help="voxel edge in m (default: dp/2)")
    grid.add_argument(
        "--velocity-voxel",
        dest="velocity_voxel_size",
        type=positive_float,
        help="voxel edge of the velocity grid in m (default: 2 x the voxel size; "
        "give the voxel size for full resolution)",
    )
    grid.add_argument(
        "--smoothing-length",
        "--h",
        dest="smoothing_length",
        type=positive_float,
        help="splatting kernel h in m, support 2h (default: dp)",
    )
    grid.add_argument(
        "--radius",
        dest="particle_radius",
        type=positive_float,
        help="particle radius in m for the surface (default: the method's own, about dp)",
    )
    grid.add_argument(
        "--kernel",
        choices=("wendland", "cubic"),
        help=f"SPH kernel (default: wendland, eq. 4 of the paper {PAPER})",
    )
    grid.add_argument(
        "--surface",
        choices=("zhu-bridson", "spheres", "colour-field", "anisotropic"),
        help="level-set method; anisotropic: ellipsoidal kernels from each particle's "
        "neighbourhood (Yu & Turk 2013) (default: zhu-bridson)",
    )
    grid.add_argument(
        "--half-width",
        type=int,
        help="narrow-band half width of the level set in voxels (default: 3)",
    )
    grid.add_argument(
        "--smooth",
        dest="smoothing",
        type=int,
        help="mean-curvature smoothing passes on the level set (default: 0)",
    )
    grid.add_argument(
        "--denoise-surface",
        dest="surface_denoise",
        type=float,
        metavar="VOXELS",
        help="width (Gaussian sigma, 0-4 voxels) of the level set's denoising filter, which "
        "flattens calm water while changing no level-set value by more than half a voxel; "
        "0 turns it off (default: 3; 0 with --surface anisotropic)",
    )
    grid.add_argument(
        "--fill-bubbles",
        dest="fill_bubbles",
        type=float,
        metavar="DP3",
        help="fill air pockets enclosed by water up to this volume, in particle volumes dp^3, "
        "in the level set; 0 keeps them (default: 0)",
    )
    grid.add_argument(
        "--walls",
        choices=("auto", "off"),
        help="auto: the water meets the walls of a DualSPHysics case's tank and fixed "
        "obstacles (GenCase's outlines), flat against each face; off: the particles alone "
        "(default: auto)",
    )
    grid.add_argument(
        "--attribute",
        dest="attributes",
        action="append",
        metavar="NAME",
        help="also write particle array NAME (e.g. Press) as a float grid; repeatable",
    )
    grid.add_argument(
        "--velocity",
        choices=("auto", "require", "off"),
        help="velocity grid: auto writes it when the files have velocities (default: auto)",
    )
    grid.add_argument(
        "--particles",
        choices=("fluid", "boundary", "fixed", "moving", "floating", "all"),
        help="DualSPHysics particles to convert (default: fluid)",
    )
    grid.add_argument(
        "--half",
        action="store_true",
        default=None,
        help="store floats as 16-bit halves (smaller files)",
    )
    grid.add_argument(
        "--compress",
        action="store_true",
        default=None,
        help="let OpenVDB write Blosc-compressed files: about 20%% smaller, but the write "
        "takes several times longer (default: sph2vdb's own uncompressed writer; both read "
        "back the same)",
    )
    grid.add_argument(
        "--name", type=file_prefix, help="output file prefix: NAME_0000.vdb (default: fluid)"
    )
    run = parser.add_argument_group("run")
    run.add_argument(
        "--frames",
        metavar="START:STOP[:STEP]",
        type=frame_range,
        help="source frame numbers to convert, STOP excluded (default: all)",
    )
    run.add_argument(
        "--jobs",
        "-j",
        type=positive_int,
        default=1,
        help="frames converted at once in separate processes (default: 1)",
    )
    run.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="run frames on Dask: 'local' for a local cluster or a scheduler address "
        "such as tcp://host:8786 (default: no Dask)",
    )
    run.add_argument(
        "--max-memory",
        metavar="SIZE",
        type=memory_size,
        help="memory one frame's conversion may take, e.g. 4G: a frame estimated above it "
        "is converted in spatial blocks (same grids), one whose particles alone exceed it is "
        "refused before anything is written (default: half of the machine's memory)",
    )
    run.add_argument(
        "--overwrite",
        action="store_true",
        help="replace frames already written and earlier settings",
    )
    run.add_argument(
        "--keep-going",
        action="store_true",
        help="convert the other frames when one fails; list failures at the end",
    )
    run.add_argument(
        "--foam",
        action="store_true",
        help="then generate foam, spray and bubbles (as 'sph2vdb foam' with its "
        "defaults) into the same folder",
    )
    run.add_argument(
        "--foam-preset",
        metavar="NAME",
        help="foam look for --foam: calm, breaking (default) or violent",
    )
    run.add_argument(
        "--config",
        metavar="FILE.toml",
        help="read settings from a TOML file ([convert] table); options given here win",
    )


_SETTING_OPTIONS = (
    "dp",
    "voxel_size",
    "velocity_voxel_size",
    "smoothing_length",
    "particle_radius",
    "kernel",
    "surface",
    "half_width",
    "smoothing",
    "surface_denoise",
    "fill_bubbles",
    "attributes",
    "velocity",
    "particles",
    "half",
    "compress",
    "name",
    "max_memory",
    "walls",
)


def settings_from_args(args):
    """ConvertSettings from a TOML config (if any) overridden by the options given."""
    from ..pipeline.settings import ConvertSettings, load_config

    values = load_config(args.config) if args.config else {}
    for key in _SETTING_OPTIONS:
        value = getattr(args, key, None)
        if value is not None:
            values[key] = value
    try:
        return ConvertSettings.from_dict(values)
    except (TypeError, ValueError) as exc:
        raise Sph2VdbError(f"{args.config or 'options'}: {exc}") from None


def run_convert(args) -> int:
    from ..io.sequence import find_frames
    from ..pipeline.convert import convert
    from .progress import FrameProgress, print_summary

    settings = settings_from_args(args)
    total = len(find_frames(args.input, args.frames))
    # With --foam the cluster serves both passes: connected once, closed at the end.
    cluster = _connect(args) if args.scheduler and args.foam else args.scheduler
    try:
        summary = convert(
            args.input,
            args.output,
            frames=args.frames,
            settings=settings,
            jobs=args.jobs,
            scheduler=cluster,
            overwrite=args.overwrite,
            keep_going=args.keep_going,
            progress=FrameProgress(total),
        )
        print_summary(summary)
        status = 1 if summary.failures else 0
        if args.foam:
            status = max(status, run_foam_after_convert(args, cluster))
    finally:
        if cluster is not args.scheduler:
            cluster.close()
    return status


def _connect(args):
    from ..pipeline.cluster import connect

    return connect(args.scheduler, args.jobs)


def run_foam_after_convert(args, cluster=None) -> int:
    """``convert --foam``: the foam generator on the same frames, into the same folder."""
    from ..foam.settings import FoamSettings
    from ..pipeline.foam import generate_foam

    try:
        settings = FoamSettings.from_preset(args.foam_preset)
    except ValueError as exc:
        raise Sph2VdbError(f"--foam-preset: {exc}") from None
    summary = generate_foam(
        args.input,
        args.output,
        settings,
        frames=args.frames,
        keep_going=args.keep_going,
        cluster=cluster,
    )
    return 1 if summary.failures else 0


def run_job(args) -> int:
    """``sph2vdb job FILE.json``: a job file another program wrote (the add-on's foam)."""
    from ..pipeline.foam import run_foam_job

    return 1 if run_foam_job(args.job).failures else 0


def run_demo(args) -> int:
    """The main job: convert with foam, then render a preview of the middle frame."""
    from ..blender.job import require_bpy
    from ..blender.render import render_preview

    require_bpy()  # before the conversion, not after it
    args.foam = True
    status = run_convert(args)
    if status:
        return status
    width, height = args.preview_size
    preview = os.path.join(args.output, "preview.png")
    print(
        f"rendering {preview} ({width}x{height}, {args.preview_samples} samples) ...",
        file=sys.stderr,
    )
    render_preview(args.output, preview, resolution=(width, height), samples=args.preview_samples)
    print(f"preview -> {preview}", file=sys.stderr)
    return 0


def _size(text: str) -> tuple[int, int]:
    try:
        width, height = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT, not {text!r}") from None
    return width, height


def run_info(args) -> int:
    from .info import describe

    for path in args.paths:
        print(describe(path))
    return 0


def run_bodies(args) -> int:
    from ..bodies import bodies_from_sequence
    from .progress import bodies_lines

    result = bodies_from_sequence(
        args.input, args.output, frames=args.frames, particles=args.particles, mk=args.mk
    )
    for line in bodies_lines(result):
        print(line, file=sys.stderr)
    if not result["tracks"] and not result["notes"]:
        print(f"sph2vdb: {args.input}: no {args.particles} body particles found", file=sys.stderr)
    return 0 if result["tracks"] else 1


def _delegate(module: str):
    """A subcommand whose options and run() live in another module (imported only when used)."""
    from importlib import import_module

    def run(args) -> int:
        return import_module(module, __package__).run(args)

    return run


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="sph2vdb",
        description="SPH particle sequences to OpenVDB volumes, foam and Blender renders.",
    )
    parser.add_argument("--version", action="version", version=f"sph2vdb {__version__}")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    convert = commands.add_parser(
        "convert",
        help="particle files -> per-frame .vdb (surface, density, velocity)",
        description="Convert a particle sequence into one .vdb per frame: a narrow-band level "
        "set 'surface', a fog 'density' and a 'velocity' grid.",
    )
    add_convert_arguments(convert)
    convert.set_defaults(run=run_convert)

    info = commands.add_parser(
        "info",
        help="describe particle, diffuse or .vdb files",
        description="Print a particle file's count, arrays, bounds and spacing, or a VDB file's "
        "grids.",
    )
    info.add_argument(
        "paths", nargs="+", help="files to describe, or folders/patterns of a sequence"
    )
    info.set_defaults(run=run_info)

    demo = commands.add_parser(
        "demo",
        help="the main job: convert + foam + a rendered preview",
        description="Convert a particle sequence (default settings), generate foam into the "
        "same folder, and render OUTPUT/preview.png of its middle frame.",
    )
    add_convert_arguments(demo)
    demo.add_argument(
        "--preview-size",
        type=_size,
        default=(480, 270),
        metavar="WxH",
        help="preview image size in pixels (default: 480x270)",
    )
    demo.add_argument(
        "--preview-samples",
        type=int,
        default=16,
        help="Cycles samples for the preview (default: 16)",
    )
    demo.set_defaults(run=run_demo)

    bodies = commands.add_parser(
        "bodies",
        help="floating/moving bodies -> rigid transforms per frame (bodies.json)",
        description="Fit a rigid transform per frame to each DualSPHysics floating or moving "
        "body (Kabsch, matched by Idp) and write bodies.json, plus the static boundary as "
        "boundary.obj, for the Blender add-on.",
    )
    bodies.add_argument("input", help="Part_*.bi4 folder or PartFloating_*.vtk files")
    bodies.add_argument("-o", "--output", required=True, help="output folder")
    bodies.add_argument(
        "--frames",
        type=frame_range,
        metavar="START:STOP[:STEP]",
        help="source frame numbers (default: all)",
    )
    bodies.add_argument(
        "--particles",
        choices=("floating", "moving", "boundary"),
        default="floating",
        help="which bodies (default: floating)",
    )
    bodies.add_argument("--mk", type=int, action="append", help="only this Mk; repeatable")
    bodies.set_defaults(run=run_bodies)

    from . import export, render
    from . import foam as foam_command

    foam = commands.add_parser(
        "foam",
        help="foam, spray and bubbles generated from a particle sequence",
        description="Generate diffuse material after Ihmsen et al. 2012 (section V of the paper "
        f"{PAPER}) "
        "in post-processing: diffuse_NNNN.ply per frame and foam/spray/bubble fog grids.",
    )
    foam_command.add_arguments(foam)
    foam.set_defaults(run=_delegate(".foam"))

    render_cmd = commands.add_parser(
        "render",
        help="headless Cycles render of a converted folder (PNG/EXR frames, MP4)",
        description="Render a converted folder with Blender (bpy) in a child process.",
    )
    render.add_arguments(render_cmd)
    render_cmd.set_defaults(run=_delegate(".render"))

    usd = commands.add_parser(
        "export-usd",
        help="the imported scene as USD (and the surface as Alembic)",
        description="Write the scene the add-on builds as USD for Houdini, Maya or Nuke.",
    )
    export.add_arguments(usd)
    usd.set_defaults(run=_delegate(".export"))

    # No help: not listed.  The Blender add-on's background foam runs a job file through it.
    job = commands.add_parser("job", description="Run a JSON job file (the add-on's foam).")
    job.add_argument("job", metavar="FILE.json", help="the job file")
    job.set_defaults(run=run_job)
    return parser


def main(argv=None) -> int:
    """Entry point of the ``sph2vdb`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    warnings.simplefilter("always")
    warnings.showwarning = _show_warning
    try:
        status = args.run(args)
        sys.stdout.flush()  # a closed pipe shows here, not in the interpreter's exit
        return status
    except BrokenPipeError:
        # `sph2vdb info ... | head`: the reader has gone; end quietly, as a SIGPIPE would.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141
    except Sph2VdbError as exc:
        print(f"sph2vdb: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("sph2vdb: interrupted", file=sys.stderr)
        return 130


def _show_warning(message, category, filename, lineno, file=None, line=None):
    print(f"sph2vdb: warning: {message}", file=sys.stderr)


if __name__ == "__main__":
    sys.exit(main())
