"""``sph2vdb render --scheduler``: chunks of frames rendered on Dask workers, the video at the end.

The job is built once, on this machine (:func:`sph2vdb.blender.render.render_job`), with
absolute paths.  The frames not yet rendered are cut into chunks; each chunk is one Blender
child process on a worker (:func:`render_chunk`), which writes every frame under a
``.partial-`` name and renames it when complete.  So a rerun, after a lost worker, a Ctrl-C or
a killed client, renders only the frames whose files are missing.  When every chunk is done,
the video is cut here from the frames on the shared folder.
"""

from __future__ import annotations

import math
import os
import shutil
import time
from dataclasses import dataclass

from ..errors import Sph2VdbError
from ..output_layout import PARTIAL_PREFIX
from .job import run_job

#: The child entry point of render jobs (the local render's too, see :mod:`.render`).
CHILD_MODULE = "blender_addon.render_setup"


@dataclass
class ChunkResult:
    """What one worker's Blender child did with a chunk of frames."""

    numbers: list[int]
    worker: str = ""
    seconds: float = 0.0
    error: str | None = None


def frame_path(job: dict, number: int) -> str:
    """The image a job writes for source frame ``number``."""
    output = job["output"]
    ext = ".exr" if output["exr"] else ".png"
    return os.path.join(output["dir"], output["name"].format(number=number) + ext)


def video_frames_dir(job: dict) -> str:
    """Where the video's PNGs are kept when the frames themselves are EXRs."""
    return os.path.join(job["output"]["dir"], ".video_frames")


def video_frame_path(job: dict, number: int) -> str:
    """The PNG the video is cut from for source frame ``number``."""
    if not job["output"]["exr"]:
        return frame_path(job, number)
    name = job["output"]["name"].format(number=number) + ".png"
    return os.path.join(video_frames_dir(job), name)


def missing_frames(job: dict) -> list[dict]:
    """The job's frames not rendered yet (a frame is there only once complete: renamed)."""
    wanted = []
    for frame in job["frames"]:
        paths = [frame_path(job, frame["number"])]
        if job["output"].get("video"):
            paths.append(video_frame_path(job, frame["number"]))
        if not all(os.path.isfile(p) for p in paths):
            wanted.append(frame)
    return wanted


def chunk_jobs(job: dict, frames: list[dict], workers: int, chunk: int | None) -> list[dict]:
    """One child job per chunk of ``frames``: no video, no saved scene, each its own frames.

    The default chunk gives every worker about two chunks, so a lost worker costs little and
    the Blender start-up (seconds) is paid a few times, not once per frame.
    """
    if chunk is None:
        chunk = max(1, math.ceil(len(frames) / max(2 * workers, 1)))
    output = dict(job["output"], video=None)
    if job["output"].get("video") and job["output"]["exr"]:
        output["video_frames_dir"] = video_frames_dir(job)
    jobs = []
    for start in range(0, len(frames), chunk):
        jobs.append(dict(job, frames=frames[start : start + chunk], output=output, save_blend=None))
    return jobs


def render_chunk(job: dict) -> ChunkResult:
    """Render one chunk in a Blender child (runs on a worker).

    A bad input or a failed render is the chunk's one-line error, returned rather than raised
    so Dask does not run it again; a worker that dies is another matter (Dask retries).
    """
    from dask.distributed import get_worker

    numbers = [f["number"] for f in job["frames"]]
    try:
        worker = get_worker().address
    except ValueError:
        worker = "this process"
    started = time.perf_counter()
    result = ChunkResult(numbers, worker)
    try:
        # No tidying here: other chunks write into the same folder at the same time, and
        # their .partial- files are not this chunk's to remove; the client tidies at the end.
        run_job(CHILD_MODULE, job, progress=None)
    except Sph2VdbError as exc:
        result.error = str(exc)
    result.seconds = time.perf_counter() - started
    return result


def output_dirs(job: dict) -> tuple[str, ...]:
    """Folders a render job writes into (frames, the video's, and the video's PNGs)."""
    folders = {job["output"]["dir"]}
    if job["output"].get("video"):
        folders.add(os.path.dirname(job["output"]["video"]))
    if job["output"].get("video_frames_dir"):
        folders.add(job["output"]["video_frames_dir"])
    return tuple(sorted(folders))


def remove_partials(folders) -> None:
    """Remove the ``.partial-`` files and folders a killed child left (none of ours is alive)."""
    for folder in folders:
        try:
            names = [n for n in os.listdir(folder) if n.startswith(PARTIAL_PREFIX)]
        except OSError:
            continue
        for name in names:
            path = os.path.join(folder, name)
            if os.path.isdir(path) and not os.path.islink(path):
                shutil.rmtree(path, ignore_errors=True)
            else:
                try:
                    os.remove(path)
                except OSError:
                    pass


def render_on_cluster(job: dict, cluster, *, chunk: int | None = None, progress=None) -> dict:
    """Render ``job``'s missing frames on ``cluster``, then its video here.

    Parameters
    ----------
    job : dict
        From :func:`sph2vdb.blender.render.render_job`.
    cluster : sph2vdb.pipeline.cluster.Cluster
        Where the chunks go.
    chunk : int, optional
        Frames per Blender child; default about two chunks per worker.
    progress : callable, optional
        Receives one line per chunk done, and where the run goes.

    Returns
    -------
    dict
        ``{"rendered": [numbers], "skipped": [numbers]}``.

    Raises
    ------
    Sph2VdbError
        One line naming the first chunk's frames that failed, after the others are done.
    """
    say = progress or (lambda text: None)
    os.makedirs(job["output"]["dir"], exist_ok=True)
    if job["output"].get("video"):
        os.makedirs(os.path.dirname(job["output"]["video"]), exist_ok=True)
    folders = output_dirs(dict(job, output=dict(job["output"], video_frames_dir=None)))
    remove_partials(folders)  # a killed client's children left these
    wanted = missing_frames(job)
    skipped = sorted({f["number"] for f in job["frames"]} - {f["number"] for f in wanted})
    readable = [f["file"] for f in job["frames"]] + [
        p for p in (job["scene"]["blend"], job["scene"]["hdri"], job["scene"]["background"]) if p
    ]
    cluster.check_paths(readable=readable, writable=folders)
    cluster.announce(say)
    workers = len(cluster.client.scheduler_info().get("workers", {}))
    jobs = chunk_jobs(job, wanted, workers, chunk)
    if skipped:
        say(f"{len(skipped)} frame(s) already rendered, {len(wanted)} to render "
            f"in {len(jobs)} chunk(s)")  # fmt: skip
    done, failures = [], []
    rendered = []

    def collect(result: ChunkResult) -> None:
        done.extend(result.numbers)
        if result.error:
            failures.append(result)
            state = f"failed: {result.error}"
        else:
            rendered.extend(result.numbers)
            state = f"rendered on {result.worker} in {result.seconds:.1f} s"
        say(f"[{len(done)}/{len(wanted)}] frames {_numbers(result.numbers)} {state}")

    def lost(chunk_job: dict, message: str) -> None:
        numbers = [f["number"] for f in chunk_job["frames"]]
        collect(ChunkResult(numbers, error=message))

    try:
        cluster.run_tasks(render_chunk, jobs, collect, lost)
    finally:
        remove_partials(folders)  # a worker killed mid-chunk could not tidy up
    if failures:
        first = failures[0]
        raise Sph2VdbError(f"frames {_numbers(first.numbers)}: {first.error}")
    if job["output"].get("video"):
        write_video(job, say)
    return {"rendered": sorted(rendered), "skipped": skipped}


def write_video(job: dict, say) -> None:
    """Cut the video from every frame of the job (rendered now or before), in a Blender child."""
    images = [video_frame_path(job, f["number"]) for f in job["frames"]]
    video = job["output"]["video"]
    video_job = {"task": "video", "images": images, "video": video, "fps": job["output"]["fps"]}
    run_job(CHILD_MODULE, video_job, progress=say, output_dirs=(os.path.dirname(video),))


def _numbers(numbers: list[int]) -> str:
    """``3-5`` for a run of numbers, else ``1, 4, 9``."""
    if len(numbers) > 2 and numbers == list(range(numbers[0], numbers[-1] + 1)):
        return f"{numbers[0]}-{numbers[-1]}"
    return ", ".join(str(n) for n in numbers)
