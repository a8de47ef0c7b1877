"""Time importing a long VDB sequence into Blender, and what a frame change costs.

    python benchmarks/bench_blender_import.py [--frames 200] [--repeat 5]

Makes ``--frames`` files (links to one small file, so the disk holds one), then times

* ``import_simulation`` (sky world, camera, backdrop, no foam files present);
* Blender's own ``object.volume_import`` of the same files as a baseline, in the same run;
* single frame changes after the import, with the bytes the process read from disk
  (``/proc/self/io`` on Linux) compared with one file's size: a frame change should read
  about one file, never the sequence.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tests"))

import bpy  # noqa: E402
from helpers.blender_fixtures import make_many_frames  # noqa: E402

import blender_addon  # noqa: E402
from blender_addon import importer  # noqa: E402


def bytes_read() -> int | None:
    """Bytes this process has read so far (Linux only)."""
    try:
        for line in Path("/proc/self/io").read_text().splitlines():
            if line.startswith("rchar:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def time_import(folder: Path, repeat: int) -> list[float]:
    times = []
    for _ in range(repeat):
        bpy.ops.wm.read_factory_settings(use_empty=True)
        blender_addon.register()
        start = time.perf_counter()
        importer.import_simulation(folder)
        times.append(time.perf_counter() - start)
        blender_addon.unregister()
    return times


def time_native(folder: Path, count: int, repeat: int) -> list[float]:
    files = [{"name": f"fluid_{n:04d}.vdb"} for n in range(count)]
    times = []
    for _ in range(repeat):
        bpy.ops.wm.read_factory_settings(use_empty=True)
        start = time.perf_counter()
        bpy.ops.object.volume_import(
            filepath=str(folder / files[0]["name"]), directory=str(folder), files=files
        )
        times.append(time.perf_counter() - start)
    return times


def frame_changes(folder: Path, frames) -> list[tuple[int, float, int | None]]:
    bpy.ops.wm.read_factory_settings(use_empty=True)
    blender_addon.register()
    importer.import_simulation(folder, camera=False, backdrop=False)
    scene = bpy.context.scene
    out = []
    for frame in frames:
        before = bytes_read()
        start = time.perf_counter()
        scene.frame_set(frame)
        elapsed = time.perf_counter() - start
        after = bytes_read()
        out.append((frame, elapsed, None if before is None else after - before))
    blender_addon.unregister()
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=200)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument(
        "--copies",
        action="store_true",
        help="real copies instead of symbolic links (same bytes per file)",
    )
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        folder = make_many_frames(Path(tmp) / "seq", args.frames, link=not args.copies)
        size = (folder / "fluid_0000.vdb").stat().st_size
        ours = time_import(folder, args.repeat)
        native = time_native(folder, args.frames, args.repeat)
        changes = frame_changes(folder, [0, 1, 57, 123, args.frames - 1])
    kind = "copies" if args.copies else "links to one file"
    print(f"{args.frames} frames ({kind}), one file {size / 1024:.0f} KiB, {args.repeat} runs each")
    print(
        f"import_simulation      median {statistics.median(ours) * 1e3:7.1f} ms"
        f"  (min {min(ours) * 1e3:.1f}, max {max(ours) * 1e3:.1f})"
    )
    print(
        f"object.volume_import   median {statistics.median(native) * 1e3:7.1f} ms"
        f"  (Blender's own importer, same files)"
    )
    for frame, elapsed, read in changes:
        detail = "" if read is None else f", read {read / 1024:.0f} KiB ({read / size:.2f} files)"
        print(f"frame change to {frame:4d}: {elapsed * 1e3:6.1f} ms{detail}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
