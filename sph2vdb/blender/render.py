"""``sph2vdb render``: headless Cycles renders of a converted VDB folder.

This is the parent side. It checks the inputs it can check without Blender,
turns the options into a JSON job and runs ``blender_addon.render_setup`` in
a child process (see :mod:`sph2vdb.blender.job`); the child sets the scene
up, renders and moves each finished frame into place.

Output: ``FRAMES_DIR/frame_NNNN.png`` (or ``.exr``, multilayer with passes),
numbered with the source frame numbers, and optionally an MP4.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

from ..errors import InputError, OutputError, Sph2VdbError
from ..io.sequence import FrameFile, FrameRange, parse_frame_range
from ..output_layout import (
    DEFAULT_NAME,
    MANIFEST,
    manifest_frames,
    manifest_setting,
    numbered_files,
    read_manifest,
)
from ..pipeline.lock import writing_into
from .farm import CHILD_MODULE, frame_path, output_dirs, render_on_cluster
from .job import require_bpy, run_job, stderr_progress

PRESETS = ("clear", "ocean", "murky")
FRAME_NAME = "frame_{number:04d}"
_DEFAULT_FPS = 24.0
#: Render qualities: Cycles samples, light bounces (total, through glass and off glossy
#: surfaces) and the share of the whitewater points (``foam_points.DIFFUSE_LOOKS``) that are
#: drawn.  Water needs as many glossy as transmission bounces: light inside a wavy body of
#: water is totally reflected at its surface again and again, each time a glossy bounce, and
#: at Blender's default of 4 those paths ended black, as dark wavy streaks over the water.
#: ``final`` is the default look; ``preview`` is a fast check of framing and timing with the
#: same scene.
QUALITIES: dict[str, dict] = {
    "preview": {
        "samples": 8,
        "bounces": 10,
        "transmission_bounces": 10,
        "glossy_bounces": 10,
        "foam_density": 0.34,
    },
    "final": {
        "samples": 32,
        "bounces": 12,
        "transmission_bounces": 12,
        "glossy_bounces": 12,
        "foam_density": 1.0,
    },
}
DEFAULT_QUALITY = "final"


def list_vdb_frames(vdb_dir: str | os.PathLike) -> list[dict]:
    """The fluid frames of a converted folder, in frame order.

    Parameters
    ----------
    vdb_dir : str or os.PathLike
        A folder written by ``sph2vdb convert`` (see ``docs/output-layout.md``).

    Returns
    -------
    list of dict
        One ``{"number": int, "file": str, "time": float or None}`` per frame,
        ``file`` an absolute path. Taken from ``manifest.json`` when it lists
        frames, otherwise from the ``fluid_NNNN.vdb`` names.

    Raises
    ------
    InputError
        If the folder does not exist or holds no fluid ``.vdb`` file.

    Examples
    --------
    >>> [f["number"] for f in list_vdb_frames("out")]  # doctest: +SKIP
    [0, 1, 2]
    """
    folder = Path(vdb_dir)
    if not folder.is_dir():
        raise InputError(folder, "not a folder")
    manifest = read_manifest(folder)
    frames = manifest_frames(folder, manifest)
    if not frames:
        name = manifest_setting(manifest, "name") or DEFAULT_NAME
        found = numbered_files(folder, name)
        frames = [{"number": n, "file": found[n], "time": None} for n in sorted(found)]
    if not frames:
        if any(folder.glob("*.vdb")):
            expected = f"{DEFAULT_NAME}_NNNN.vdb"
            raise InputError(folder, f"no {expected} files (is this a sph2vdb convert output?)")
        raise InputError(folder, "no .vdb files")
    missing = [f["file"] for f in frames if not os.path.isfile(f["file"])]
    if missing:
        raise InputError(missing[0], f"listed in {MANIFEST} but missing")
    return frames


def select_frames(frames: list[dict], spec: str | FrameRange | None) -> list[dict]:
    """The frames whose numbers fall in ``spec``.

    Parameters
    ----------
    frames : list of dict
        As returned by :func:`list_vdb_frames`.
    spec : str, FrameRange or None
        ``"START:STOP[:STEP]"`` with the converter's meaning (STOP exclusive,
        the step counted in frame numbers from START), see
        :func:`sph2vdb.io.sequence.parse_frame_range`; None keeps every frame.

    Examples
    --------
    >>> frames = [{"number": n, "file": "", "time": None} for n in range(0, 50, 10)]
    >>> [f["number"] for f in select_frames(frames, "10:40")]
    [10, 20, 30]
    """
    if spec is None:
        return list(frames)
    chosen = parse_frame_range(spec) if isinstance(spec, str) else spec
    kept = {f.number for f in chosen.select([FrameFile(d["number"], d["file"]) for d in frames])}
    return [d for d in frames if d["number"] in kept]


def parse_resolution(text: str) -> dict:
    """Parse ``WxH`` (pixels) or ``N%`` (of the scene's own resolution).

    Returns
    -------
    dict
        ``{"size": [w, h]}`` or ``{"percentage": n}``.

    Examples
    --------
    >>> parse_resolution("64x48")
    {'size': [64, 48]}
    >>> parse_resolution("50%")
    {'percentage': 50}
    """
    text = text.strip().lower()
    if text.endswith("%"):
        value = int(text[:-1])
        if not 1 <= value <= 1000:
            raise ValueError(f"percentage must be 1-1000, got {value}")
        return {"percentage": value}
    match = re.fullmatch(r"(\d+)\s*[x×]\s*(\d+)", text)
    if not match:
        raise ValueError(f"resolution must be WxH or N%, got {text!r}")
    width, height = int(match.group(1)), int(match.group(2))
    if width < 4 or height < 4:
        raise ValueError(f"resolution too small: {width}x{height}")
    return {"size": [width, height]}


def frames_per_second(frames: list[dict]) -> float:
    """Real-time playback rate from the frames' simulation times, else 24.

    The median spacing is used so one irregular output step does not skew it.
    """
    times = [f["time"] for f in frames if f.get("time") is not None]
    steps = sorted(b - a for a, b in zip(times, times[1:], strict=False) if b > a)
    if not steps:
        return _DEFAULT_FPS
    fps = 1.0 / steps[len(steps) // 2]
    return min(max(fps, 1.0), 240.0)


def _existing_file(path, what: str) -> str | None:
    if path is None:
        return None
    if not os.path.isfile(path):
        raise InputError(path, f"{what} not found")
    return os.path.abspath(path)


def render_job(
    vdb_dir: str | os.PathLike,
    out_dir: str | os.PathLike,
    *,
    frames: str | FrameRange | None = None,
    preset: str = "clear",
    quality: str = DEFAULT_QUALITY,
    samples: int | None = None,
    resolution: str | tuple | None = None,
    blend: str | os.PathLike | None = None,
    exr: bool = False,
    video: bool | str | os.PathLike = False,
    fps: float | None = None,
    camera: str | None = None,
    hdri: str | os.PathLike | None = None,
    foam: bool = True,
    backdrop: bool = True,
    boundary: bool = True,
    cutaway: bool = True,
    foam_scale: float | None = None,
    smoothing: int | None = None,
    transparent: bool = False,
    motion_blur: bool = True,
    shutter: float = 0.3,
    compositing: str | None = None,
    background: str | os.PathLike | None = None,
    denoise: bool = True,
    save_blend: str | os.PathLike | None = None,
) -> dict:
    """Check the inputs and build the child's JSON job (see :func:`render` for parameters)."""
    all_frames = list_vdb_frames(vdb_dir)
    chosen = select_frames(all_frames, frames)
    if not chosen:
        raise InputError(vdb_dir, f"no frame in {frames!r}")
    if preset not in PRESETS:
        raise Sph2VdbError(f"unknown preset {preset!r}; choose one of {', '.join(PRESETS)}")
    if quality not in QUALITIES:
        choices = ", ".join(QUALITIES)
        raise Sph2VdbError(f"unknown quality {quality!r}; choose one of {choices}")
    settings = QUALITIES[quality]
    samples = settings["samples"] if samples is None else samples
    if samples < 1:
        raise Sph2VdbError(f"samples must be at least 1, got {samples}")
    if foam_scale is not None and not foam_scale > 0:
        raise Sph2VdbError(f"foam scale must be positive, got {foam_scale}")
    if smoothing is not None and not 0 <= smoothing <= 20:
        raise Sph2VdbError(f"smoothing must be 0-20 passes, got {smoothing}")
    if isinstance(resolution, str):
        resolution = parse_resolution(resolution)
    elif resolution is not None:
        resolution = {"size": [int(resolution[0]), int(resolution[1])]}
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise OutputError(out, "exists and is not a folder")
    video_path = None
    if video:
        video_path = out / "animation.mp4" if video is True else Path(video)
        video_path = str(video_path.absolute())
    return {
        "task": "render",
        "frames": chosen,
        "sequence": [f["number"] for f in all_frames],
        "first_file": all_frames[0]["file"],
        "vdb_dir": str(Path(vdb_dir).absolute()),
        "output": {
            "dir": str(out.absolute()),
            "name": FRAME_NAME,
            "exr": bool(exr),
            "video": video_path,
            "fps": float(fps) if fps else frames_per_second(all_frames),
        },
        "scene": {
            "preset": preset,
            "blend": _existing_file(blend, "blend file"),
            "hdri": _existing_file(hdri, "HDRI"),
            "camera": camera,
            "foam": bool(foam),
            "backdrop": bool(backdrop),
            "boundary": bool(boundary),
            "cutaway": bool(cutaway),
            "foam_scale": None if foam_scale is None else float(foam_scale),
            "foam_density": float(settings["foam_density"]),
            "smoothing": None if smoothing is None else int(smoothing),
            "transparent": bool(transparent),
            "motion_blur": bool(motion_blur),
            "shutter": float(shutter),
            "compositing": compositing,
            "background": _existing_file(background, "background plate"),
        },
        "render": {
            "quality": quality,
            "samples": int(samples),
            "bounces": int(settings["bounces"]),
            "transmission_bounces": int(settings["transmission_bounces"]),
            "glossy_bounces": int(settings["glossy_bounces"]),
            "resolution": resolution,
            "denoise": bool(denoise),
        },
        "save_blend": str(Path(save_blend).absolute()) if save_blend else None,
    }


def render(
    vdb_dir,
    out_dir,
    *,
    progress=None,
    verbose=False,
    scheduler=None,
    chunk=None,
    jobs=1,
    **options,
) -> list[Path]:
    """Render a converted VDB folder with Cycles in a Blender child process.

    Parameters
    ----------
    vdb_dir : str or os.PathLike
        Output folder of ``sph2vdb convert``.
    out_dir : str or os.PathLike
        Where ``frame_NNNN.png`` (or ``.exr``) go; created when missing.
    frames : str, optional
        ``"START:STOP[:STEP]"`` of source frame numbers, STOP exclusive as in
        ``sph2vdb convert`` (``"12"`` is frame 12 alone).
    preset : {"clear", "ocean", "murky"}
        Water material.
    quality : {"final", "preview"}
        Samples, light bounces and whitewater points of :data:`QUALITIES`: ``final`` (the
        default) for the finished look, ``preview`` for a fast check of the same scene.
    samples : int, optional
        Cycles samples a pixel (denoised with OpenImageDenoise when available); default
        the quality's.
    resolution : str or (int, int), optional
        ``"WxH"``, ``"N%"`` or a pair; default: the scene's own.
    blend : path, optional
        A ``.blend`` scene to render instead of the default set-up; its
        volume sequence is pointed at ``vdb_dir``.
    exr : bool
        Multilayer EXR with render passes instead of PNG.
    video : bool or path
        Also write an H.264 MP4 (``True``: ``out_dir/animation.mp4``).
    fps : float, optional
        Video frame rate; default real time from the frames' times, else 24.
    camera : str, optional
        Name of a camera object in the scene, or a framing the importer knows.
    hdri : path, optional
        Environment image for the lighting.
    foam, backdrop, motion_blur : bool
        Show diffuse particles; put a floor plane under the fluid; blur along
        the velocity grid.
    boundary : bool
        Show the static tank and obstacles of ``boundary.obj`` (written by
        ``sph2vdb bodies`` and ``convert`` of DualSPHysics cases), when the
        folder has one; on by default.
    cutaway : bool
        Make the tank's walls between the camera and the water invisible to
        the camera (they still cast shadows); ``False`` shows every wall.
    foam_scale : float, optional
        Render radius of the foam, spray and bubble points relative to the
        radius in the files; default the add-on's (1: physical size, each
        particle drawn as a cloud of such points).
    smoothing : int, optional
        Mean-filter passes on the level set before meshing; default the
        add-on's (2; 0 with motion blur before Blender 5.3, whose SDF filter
        nodes could crash motion-blurred renders), 0 for the raw surface.
    transparent : bool
        Render the background transparent (RGBA PNG), for compositing elsewhere.
    shutter : float
        Shutter time in frames (default 0.3: fast water and spray streak
        without smearing into a haze).
    compositing : str, optional
        Compositing look: ``none``, ``natural``, ``cinematic`` or ``dramatic``.
    background : path, optional
        Image or movie composited under the render (a background plate).
    denoise : bool
        Denoise when Cycles has OpenImageDenoise.
    save_blend : path, optional
        Also save the prepared scene as a ``.blend`` (for inspection).
    progress : callable, optional
        Receives progress lines; default prints them to stderr.
    verbose : bool
        Also pass Blender's own output to ``progress`` (not on a cluster).
    scheduler : str or Cluster, optional
        Render on Dask: ``"local"`` or a scheduler address whose workers have Blender's
        ``bpy`` and see the same paths (see :mod:`sph2vdb.blender.farm`).  Frames already
        rendered in ``out_dir`` are kept, so a rerun renders only the missing ones.
    chunk : int, optional
        Frames per Blender child on a cluster (default: about two chunks per worker).
    jobs : int
        Workers of a local cluster (``scheduler="local"``).

    Returns
    -------
    list of pathlib.Path
        The frame images written, in frame order (the video is not included).

    Raises
    ------
    Sph2VdbError
        On bad input or a failed render, with a one-line message.

    Examples
    --------
    >>> render("out", "frames", frames="0:30:10", resolution="320x180")  # doctest: +SKIP
    """
    require_bpy()  # before any checks of the input: without bpy none of it can be used
    job = render_job(vdb_dir, out_dir, **options)
    # One render at a time in a frames folder: each removes the half-written frames it finds
    # there at its end, which would be another render's frames in progress.
    os.makedirs(job["output"]["dir"], exist_ok=True)
    with writing_into(job["output"]["dir"]):
        if scheduler is not None:
            _render_on_cluster(job, scheduler, chunk, jobs, progress or stderr_progress)
        else:
            kwargs = {} if progress is None else {"progress": progress}
            run_job(CHILD_MODULE, job, verbose=verbose, output_dirs=output_dirs(job), **kwargs)
    return [Path(frame_path(job, f["number"])) for f in job["frames"]]


def _render_on_cluster(job: dict, scheduler, chunk, jobs, progress) -> None:
    from ..pipeline.cluster import connect

    if job.get("save_blend"):
        raise Sph2VdbError("--save-blend: not with --scheduler (save the scene from a local run)")
    cluster = connect(scheduler, jobs) if isinstance(scheduler, str) else scheduler
    try:
        render_on_cluster(job, cluster, chunk=chunk, progress=progress)
    finally:
        if cluster is not scheduler:
            cluster.close()


def render_preview(vdb_dir, png_path, frame=None, resolution=(320, 180), samples=None) -> Path:
    """Render one frame of a converted folder to a PNG, for a quick look.

    Parameters
    ----------
    vdb_dir : str or os.PathLike
        Output folder of ``sph2vdb convert``.
    png_path : str or os.PathLike
        The image to write (its folder is created).
    frame : int, optional
        Source frame number; default the middle frame of the sequence.
    resolution : (int, int)
        Width and height in pixels.
    samples : int, optional
        Cycles samples a pixel; default the preview quality's.

    Returns
    -------
    pathlib.Path
        ``png_path``.

    Examples
    --------
    >>> render_preview("out", "preview.png")  # doctest: +SKIP
    PosixPath('preview.png')
    """
    target = Path(png_path)
    target.parent.mkdir(parents=True, exist_ok=True)
    require_bpy()  # before any checks of the input: without bpy none of it can be used
    job = preview_job(vdb_dir, target, frame, resolution, samples)
    run_job(CHILD_MODULE, job, progress=None, output_dirs=output_dirs(job))
    return target


def preview_job(vdb_dir, png_path, frame=None, resolution=(320, 180), samples=None) -> dict:
    """The job :func:`render_preview` runs (parameters as there), for callers that time it."""
    frames = list_vdb_frames(vdb_dir)
    number = frames[len(frames) // 2]["number"] if frame is None else int(frame)
    target = Path(png_path)
    job = render_job(
        vdb_dir,
        target.parent,
        frames=FrameRange(number, number + 1),
        quality="preview",
        samples=samples,
        resolution=tuple(resolution),
        # A still for a quick look: no motion blur, so the surface can be smoothed (the
        # add-on's default smoothing is off with motion blur, see ``smoothing`` above).
        motion_blur=False,
    )
    # The child writes the still under its temporary name and renames it to this one.
    job["output"]["still"] = str(target.absolute())
    return job
