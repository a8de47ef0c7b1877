"""``sph2vdb render``: its options, handed to :func:`sph2vdb.blender.render.render`."""

from __future__ import annotations

import argparse

from ..blender.render import DEFAULT_QUALITY, PRESETS, QUALITIES, render
from .argtypes import frame_range, positive_int
from .blender import run_blender


def add_arguments(parser) -> None:
    """Add ``sph2vdb render`` options to an :class:`argparse.ArgumentParser`."""
    parser.add_argument("vdb_dir", help="folder written by 'sph2vdb convert'")
    parser.add_argument(
        "-o",
        "--output",
        required=True,
        metavar="FRAMES_DIR",
        help="folder for frame_NNNN.png / .exr",
    )
    parser.add_argument(
        "--frames",
        metavar="START:STOP[:STEP]",
        type=frame_range,
        help="source frame numbers to render, STOP excluded (N: one frame)",
    )
    parser.add_argument("--preset", choices=PRESETS, default="clear", help="water material")
    parser.add_argument(
        "--quality",
        choices=tuple(QUALITIES),
        default=DEFAULT_QUALITY,
        help="final (default): the finished look; preview: fewer samples, bounces "
        "and whitewater points, for a fast check",
    )
    parser.add_argument(
        "--samples",
        type=int,
        help="Cycles samples (default: the quality's, final "
        f"{QUALITIES['final']['samples']}, preview {QUALITIES['preview']['samples']})",
    )
    parser.add_argument(
        "--resolution",
        metavar="WxH|N%",
        help="image size in pixels, or a percentage of the scene's",
    )
    parser.add_argument(
        "--blend",
        metavar="SCENE.blend",
        help="render this scene, its fluid volume pointed at VDB_DIR",
    )
    parser.add_argument("--camera", help="camera object name, or a framing of the importer")
    parser.add_argument("--hdri", metavar="IMAGE", help="environment image for lighting")
    parser.add_argument("--exr", action="store_true", help="multilayer EXR with passes")
    parser.add_argument(
        "--video",
        nargs="?",
        const=True,
        default=False,
        metavar="FILE.mp4",
        help="also write an H.264 MP4 (default FRAMES_DIR/animation.mp4)",
    )
    parser.add_argument("--fps", type=float, help="video frame rate (default: real time)")
    parser.add_argument(
        "--compositing", metavar="LOOK", help="compositing look: none, natural, cinematic, dramatic"
    )
    parser.add_argument(
        "--background", metavar="PLATE", help="image or movie composited under the render"
    )
    parser.add_argument(
        "--shutter", type=float, default=0.3, help="shutter in frames (default 0.3)"
    )
    parser.add_argument(
        "--no-motion-blur", dest="motion_blur", action="store_false", help="switch motion blur off"
    )
    parser.add_argument(
        "--no-foam", dest="foam", action="store_false", help="leave the diffuse particles out"
    )
    parser.add_argument(
        "--no-backdrop",
        dest="backdrop",
        action="store_false",
        help="no floor plane under the fluid",
    )
    parser.add_argument(
        "--boundary",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="show the static tank and obstacles of boundary.obj when the "
        "folder has one (default); --no-boundary leaves them out",
    )
    parser.add_argument(
        "--no-cutaway",
        dest="cutaway",
        action="store_false",
        help="show every tank wall (default: the walls between the camera "
        "and the water are invisible to the camera, floor and far walls "
        "stay)",
    )
    parser.add_argument(
        "--foam-scale",
        type=float,
        metavar="FACTOR",
        help="render radius of the foam/spray/bubble points relative to the "
        "radius in the files (default 1: physical size)",
    )
    parser.add_argument(
        "--smoothing",
        type=int,
        metavar="PASSES",
        help="mean-filter passes on the level set before meshing "
        "(default 2; 0 with motion blur before Blender 5.3; 0: raw surface)",
    )
    parser.add_argument(
        "--transparent", action="store_true", help="transparent background (RGBA PNG)"
    )
    parser.add_argument("--no-denoise", dest="denoise", action="store_false", help="do not denoise")
    parser.add_argument("--save-blend", metavar="FILE.blend", help="also save the prepared scene")
    parser.add_argument("--verbose", action="store_true", help="show Blender's own output")
    farm = parser.add_argument_group("render farm")
    farm.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="render chunks of frames on Dask workers: 'local' for a local cluster of --jobs "
        "workers, or a scheduler address such as tcp://host:8786 (workers need bpy and the "
        "same paths); frames already in FRAMES_DIR are kept, so a rerun renders the missing",
    )
    farm.add_argument(
        "--chunk",
        type=positive_int,
        metavar="N",
        help="frames per Blender process on a worker (default: about two chunks per worker)",
    )
    farm.add_argument(
        "--jobs",
        "-j",
        type=positive_int,
        default=1,
        help="workers of --scheduler local (default: 1)",
    )


#: The parsed options passed on as keyword arguments of the same names.
OPTIONS = (
    "frames",
    "preset",
    "quality",
    "samples",
    "resolution",
    "blend",
    "exr",
    "video",
    "fps",
    "camera",
    "hdri",
    "foam",
    "backdrop",
    "boundary",
    "cutaway",
    "foam_scale",
    "smoothing",
    "transparent",
    "motion_blur",
    "shutter",
    "compositing",
    "background",
    "denoise",
    "save_blend",
    "verbose",
    "scheduler",
    "chunk",
    "jobs",
)


def run(args) -> int:
    """Carry out ``sph2vdb render`` from parsed arguments; returns the exit status."""
    options = {key: getattr(args, key) for key in OPTIONS}
    status, written = run_blender("render", lambda: render(args.vdb_dir, args.output, **options))
    if status:
        return status
    print(f"rendered {len(written)} frame(s) to {args.output}")
    return 0
