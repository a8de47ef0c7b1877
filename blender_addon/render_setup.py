"""Child side of ``sph2vdb render``: set the scene up, render frames, cut the video.

Run as ``python -m blender_addon.render_setup JOB.json`` by
:func:`sph2vdb.blender.render.render`; the job format is built by
:func:`sph2vdb.blender.render.render_job`. Every frame is rendered under a
``.partial-`` name and renamed when complete, so an interrupted or failed run
never leaves a half-written ``frame_NNNN`` behind.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time

import bpy

from . import job_scene
from .compat import set_file_format
from .headless import JobError, check_vdb_files, exit_now, progress, run_main


def denoiser_available() -> bool:
    """Whether this Cycles build has OpenImageDenoise (it runs on the CPU, headless)."""
    try:
        import _cycles
    except ImportError:
        return False
    return bool(getattr(_cycles, "with_openimagedenoise", False))


def configure_render(scene: bpy.types.Scene, render: dict, look: dict) -> tuple[int, int]:
    """Cycles on the CPU with the job's samples, size, denoising and motion blur.

    Returns
    -------
    (int, int)
        The output size in pixels (after the percentage).
    """
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = int(render["samples"])
    if "bounces" in render:
        scene.cycles.max_bounces = int(render["bounces"])
        scene.cycles.transmission_bounces = int(render["transmission_bounces"])
        # Total internal reflection inside the water is a glossy bounce (see the qualities).
        scene.cycles.glossy_bounces = int(
            render.get("glossy_bounces", render["transmission_bounces"])
        )
    denoise = bool(render.get("denoise", True)) and denoiser_available()
    scene.cycles.use_denoising = denoise
    if denoise:
        scene.cycles.denoiser = "OPENIMAGEDENOISE"
    job_scene.apply_resolution(scene, render.get("resolution"))
    # Transparent film: the background renders with alpha 0, for compositing elsewhere.
    scene.render.film_transparent = bool(look.get("transparent", False))
    scene.render.use_motion_blur = bool(look.get("motion_blur", True))
    if "shutter" in look:
        scene.render.motion_blur_shutter = float(look["shutter"])
    scale = scene.render.resolution_percentage / 100.0
    return int(scene.render.resolution_x * scale), int(scene.render.resolution_y * scale)


def configure_png(scene: bpy.types.Scene) -> None:
    """8-bit PNG (RGBA on a transparent film), for previews, galleries and the video."""
    settings = scene.render.image_settings
    set_file_format(settings, "PNG")
    settings.color_mode = "RGBA" if scene.render.film_transparent else "RGB"
    settings.color_depth = "8"
    settings.compression = 90
    scene.render.use_file_extension = True


def apply_look(scene: bpy.types.Scene, look: dict) -> None:
    """The job's compositing preset and background plate, through the compositing module."""
    preset, plate = look.get("compositing"), look.get("background")
    if not preset and not plate:
        return
    try:
        from .compositing import apply_compositing
    except ImportError:
        raise JobError("compositing needs blender_addon.compositing") from None
    try:
        apply_compositing(scene, preset or "none", background=plate)
    except (ValueError, FileNotFoundError) as exc:
        raise JobError(str(exc)) from None


def exr_route(scene: bpy.types.Scene, folder: str):
    """Route the render passes to multilayer EXR files in ``folder``.

    Blender's ``write_still`` stores only the Combined pass in a multilayer
    EXR, so the passes go through the compositing module's File Output set-up.

    Returns
    -------
    callable
        ``find(scene_frame) -> path`` of the EXR written for that frame.
    """
    try:
        from .compositing import setup_exr_passes
    except ImportError:
        raise JobError("multilayer EXR output needs blender_addon.compositing") from None
    setup_exr_passes(scene, folder)

    def find(frame: int) -> str:
        names = [n for n in os.listdir(folder) if n.endswith(".exr") and f"{frame:04d}" in n]
        if len(names) != 1:
            raise JobError(f"{folder}: expected one EXR for frame {frame}, found {names}")
        return os.path.join(folder, names[0])

    return find


def render_frames(prepared, job: dict, size: tuple[int, int]) -> list[str]:
    """Render the job's frames and move each into place when complete.

    Returns
    -------
    list of str
        PNG frames for the video (in a scratch folder when the output is EXR),
        empty when no video was asked for.
    """
    scene = prepared.scene
    output = job["output"]
    out_dir = output["dir"]
    os.makedirs(out_dir, exist_ok=True)
    want_png = not output["exr"]
    want_video = bool(output.get("video"))
    # A render farm's chunk keeps the PNGs of EXR frames here for the video cut at the end.
    keep_png = output.get("video_frames_dir") if output["exr"] else None
    if keep_png:
        os.makedirs(keep_png, exist_ok=True)
    scratch = tempfile.mkdtemp(prefix=".partial-", dir=out_dir)
    find_exr = exr_route(scene, os.path.join(scratch, "exr")) if output["exr"] else None
    video_frames = []
    try:
        for index, frame in enumerate(job["frames"], start=1):
            number = frame["number"]
            name = output["name"].format(number=number)
            started = time.perf_counter()
            scene.frame_set(prepared.scene_frame(number))
            png = os.path.join(scratch, name + ".png")
            scene.render.filepath = png
            bpy.ops.render.render(write_still=want_png or want_video or bool(keep_png))
            video_source = png
            if want_png:
                video_source = output.get("still") or os.path.join(out_dir, name + ".png")
                os.replace(png, video_source)
            elif keep_png:
                os.replace(png, os.path.join(keep_png, name + ".png"))
            if find_exr is not None:
                exr = find_exr(scene.frame_current)
                os.replace(exr, os.path.join(out_dir, name + ".exr"))
            if want_video:
                video_frames.append(video_source)
            seconds = time.perf_counter() - started
            progress(f"frame {number} ({index}/{len(job['frames'])}) rendered in {seconds:.2f} s")
        if want_video:
            from .video import write_video

            write_video(video_frames, output["video"], fps=output["fps"], size=size)
            progress(f"video {output['video']} ({len(video_frames)} frames)")
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    return video_frames


def run_video(job: dict) -> None:
    """Cut ``job["video"]`` from ``job["images"]`` (frames rendered on a farm, see
    :func:`sph2vdb.blender.farm.write_video`)."""
    from .video import write_video

    images = job["images"]
    missing = [path for path in images if not os.path.isfile(path)]
    if missing:
        raise JobError(f"{missing[0]}: frame missing, no video cut")
    first = bpy.data.images.load(images[0])
    try:
        size = tuple(first.size)
    finally:
        bpy.data.images.remove(first)
    write_video(images, job["video"], fps=job["fps"], size=size)
    progress(f"video {job['video']} ({len(images)} frames)")


def run_render(job: dict) -> None:
    """Carry out a render job (see :func:`sph2vdb.blender.render.render_job`), or a video
    job of frames rendered elsewhere."""
    if job.get("task") == "video":
        run_video(job)
        return
    check_vdb_files(job["frames"])
    prepared = job_scene.prepare(job)
    if prepared.scene.camera is None:
        raise JobError("the scene has no camera to render with")
    size = configure_render(prepared.scene, job["render"], job["scene"])
    if job["output"].get("video"):
        from .video import check_video_size

        check_video_size(*size)
    configure_png(prepared.scene)
    apply_look(prepared.scene, job["scene"])
    if job.get("save_blend"):
        bpy.ops.wm.save_as_mainfile(filepath=job["save_blend"], copy=True)
    progress(
        f"rendering {len(job['frames'])} frame(s) at {size[0]}x{size[1]}, "
        f"{prepared.scene.cycles.samples} samples"
    )
    render_frames(prepared, job, size)


if __name__ == "__main__":
    exit_now(run_main(run_render))
