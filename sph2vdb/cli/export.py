"""``sph2vdb export-usd``: its options, handed to :func:`sph2vdb.blender.export.export_usd`."""

from __future__ import annotations

from ..blender.export import export_usd
from ..blender.render import PRESETS
from .argtypes import frame_range
from .blender import run_blender


def add_arguments(parser) -> None:
    """Add ``sph2vdb export-usd`` options to an :class:`argparse.ArgumentParser`."""
    parser.add_argument("vdb_dir", help="folder written by 'sph2vdb convert'")
    parser.add_argument(
        "-o",
        "--output",
        metavar="SCENE.usd",
        help="USD file (.usd, .usda, .usdc) for the whole scene",
    )
    parser.add_argument(
        "--alembic", metavar="SURFACE.abc", help="also write the surface mesh sequence as Alembic"
    )
    parser.add_argument(
        "--frames",
        metavar="START:STOP[:STEP]",
        type=frame_range,
        help="source frame numbers to export, STOP excluded (N: one frame)",
    )
    parser.add_argument("--preset", choices=PRESETS, default="clear", help="water material")
    parser.add_argument(
        "--no-foam", dest="foam", action="store_false", help="leave the diffuse particles out"
    )
    parser.add_argument(
        "--blend",
        metavar="SCENE.blend",
        help="export this scene, its fluid volume pointed at VDB_DIR",
    )
    parser.add_argument("--verbose", action="store_true", help="show Blender's own output")


#: The parsed options passed on as keyword arguments of the same names.
OPTIONS = (
    "alembic",
    "frames",
    "preset",
    "foam",
    "blend",
    "verbose",
)


def run(args) -> int:
    """Carry out ``sph2vdb export-usd`` from parsed arguments; returns the exit status."""
    options = {key: getattr(args, key) for key in OPTIONS}
    status, written = run_blender(
        "export-usd", lambda: export_usd(args.vdb_dir, args.output, **options)
    )
    if status:
        return status
    for path in written:
        print(f"wrote {path}")
    return 0
