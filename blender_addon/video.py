"""Assembling rendered frames into an H.264 MP4 with Blender's own FFmpeg.

The frames are rendered once, as images; the video is then cut from those
images in the sequencer of a scratch scene, which costs a fraction of a
second instead of a second render pass.
"""

from __future__ import annotations

import os

import bpy

from .compat import set_file_format
from .headless import JobError


def check_video_size(width: int, height: int) -> None:
    """H.264 (yuv420p) needs an even width and height: refuse odd ones before rendering."""
    if width % 2 or height % 2:
        raise JobError(f"an H.264 video needs an even width and height, got {width}x{height}")


def write_video(images: list[str], path: str, *, fps: float, size: tuple[int, int]) -> str:
    """Write ``images`` (in order, one video frame each) as an MP4.

    Parameters
    ----------
    images : list of str
        Image files of equal size, all in one folder.
    path : str
        The ``.mp4`` to write; written under a temporary name, then renamed.
    fps : float
        Frames per second (a fractional rate is kept via ``fps_base``).
    size : (int, int)
        Width and height of the images.

    Returns
    -------
    str
        ``path``.
    """
    if not images:
        raise JobError("no frames to put in a video")
    check_video_size(*size)
    folder = os.path.dirname(images[0])
    scene = bpy.data.scenes.new("sph2vdb_video")
    try:
        strips = scene.sequence_editor_create().strips
        strip = strips.new_image(name="frames", filepath=images[0], channel=1, frame_start=1)
        for image in images[1:]:
            if os.path.dirname(image) != folder:
                raise JobError("video frames must share one folder")
            strip.elements.append(os.path.basename(image))
        scene.frame_start, scene.frame_end = 1, len(images)
        render = scene.render
        render.resolution_x, render.resolution_y = size
        render.resolution_percentage = 100
        render.fps = max(1, round(fps))
        render.fps_base = render.fps / fps
        render.use_sequencer = True
        set_file_format(render.image_settings, "FFMPEG")
        render.ffmpeg.format = "MPEG4"
        render.ffmpeg.codec = "H264"
        render.ffmpeg.constant_rate_factor = "HIGH"
        partial = os.path.join(os.path.dirname(path) or ".", ".partial-" + os.path.basename(path))
        render.filepath = partial
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        try:
            bpy.ops.render.render(animation=True, scene=scene.name)
            if not os.path.isfile(partial) or os.path.getsize(partial) == 0:
                raise JobError(f"{path}: Blender's FFmpeg wrote no video")
            os.replace(partial, path)
        finally:
            if os.path.exists(partial):
                os.remove(partial)
    finally:
        bpy.data.scenes.remove(scene)
    return path
