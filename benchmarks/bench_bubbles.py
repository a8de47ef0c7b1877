"""Benchmark: how many small air pockets real solver frames leave inside the water.

Each frame is converted as the converter does (its own dp, voxel dp / 2, h = dp,
the default surface and denoising; ``--fill-bubbles`` as given), the level set is
read back through OpenVDB (signed flood fill, as Blender sees it) and its
outside regions are labelled (:mod:`sph2vdb.splat.bubbles`): a region that
touches no open air is a pocket.  Prints, per frame, the count of pockets and
their sizes in particle volumes (dp^3), and the share of the water's volume
they take.

Not a test: it prints a Markdown table.

Usage::

    python benchmarks/bench_bubbles.py [--fill-bubbles DP3] [--surface METHOD]
        [--denoise-surface VOXELS] [FILE ...]
"""

from __future__ import annotations

import argparse
import glob
import os
import sys

import numpy as np

DAM_BREAK = "/work/shared/data/dualsphysics/dambreak_box_v54/data"
WAVE = "/work/cases/wave_floating/data"
DEFAULT_FRAMES = [f"{DAM_BREAK}/Part_{i:04d}.bi4" for i in range(18, 24)] + sorted(
    glob.glob(f"{WAVE}/Part_00[0-9][05].bi4")
)


def signed_tiles(grid):
    """The level set's tiles with the sign OpenVDB gives every voxel, one open tile around."""
    from sph2vdb.splat import levelset
    from sph2vdb.splat.grids import TILE
    from sph2vdb.vdb import to_openvdb

    vdb = to_openvdb(grid)
    lo = grid.origins.min(axis=0) - TILE
    hi = grid.origins.max(axis=0) + 2 * TILE
    dense = np.empty(tuple(int(v) for v in hi - lo), np.float32)
    vdb.copyToArray(dense, ijk=tuple(int(v) for v in lo))
    n = np.array(dense.shape) // TILE
    tiles = dense.reshape(n[0], TILE, n[1], TILE, n[2], TILE).transpose(0, 2, 4, 1, 3, 5)
    coords = np.stack(np.meshgrid(*[np.arange(m) for m in n], indexing="ij"), -1).reshape(-1, 3)
    return np.ascontiguousarray(tiles.reshape(-1, TILE, TILE, TILE)), levelset.neighbour_table(
        coords
    )


def pockets(path, settings_overrides):
    """``(dp, voxel, pocket sizes in voxels, water voxels)`` of one converted frame."""
    from sph2vdb.io import read_particles
    from sph2vdb.io.spacing import particle_volumes
    from sph2vdb.pipeline.settings import ConvertSettings
    from sph2vdb.splat import bubbles, splat_frame

    frame = read_particles(path)
    settings = ConvertSettings(**settings_overrides).resolved(frame)
    grids = splat_frame(
        frame.positions,
        voxel_size=settings.voxel_size,
        h=settings.smoothing_length,
        volumes=particle_volumes(frame, settings.dp),
        surface=settings.surface,
        denoise=settings.surface_denoise,
        density=False,
        fill_bubbles=settings.fill_bubbles * settings.dp**3,
    )
    phi, table = signed_tiles(grids["surface"])
    found = bubbles.regions(phi, table)
    sizes = np.sort(found.size[found.enclosed])[::-1]
    return settings.dp, settings.voxel_size, sizes, int((phi < 0).sum())


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("files", nargs="*", default=DEFAULT_FRAMES)
    parser.add_argument("--fill-bubbles", type=float, default=0.0, metavar="DP3")
    parser.add_argument("--surface", default="zhu-bridson")
    parser.add_argument("--denoise-surface", type=float, metavar="VOXELS")
    args = parser.parse_args(argv)
    overrides = {"fill_bubbles": args.fill_bubbles, "surface": args.surface,
                 "surface_denoise": args.denoise_surface}  # fmt: skip
    print(f"surface {args.surface}, --denoise-surface {args.denoise_surface} (None: default), "
          f"--fill-bubbles {args.fill_bubbles:g}; "
          f"load average {os.getloadavg()[0]:.2f}")  # fmt: skip
    print("| frame | dp (m) | pockets | largest (dp³) | sizes (dp³) | share of the water |")
    print("|---|---|---|---|---|---|")
    for path in args.files:
        dp, voxel, sizes, water = pockets(path, overrides)
        per_dp3 = (voxel / dp) ** 3
        shown = ", ".join(f"{s * per_dp3:.2g}" for s in sizes[:12]) + (
            " …" if len(sizes) > 12 else ""
        )
        largest = f"{sizes[0] * per_dp3:.3g}" if len(sizes) else "—"
        share = sizes.sum() / max(water, 1)
        name = os.path.join(os.path.basename(os.path.dirname(os.path.dirname(path))),
                            os.path.basename(path))  # fmt: skip
        cells = f"| {name} | {dp:g} | {len(sizes)} | {largest} | {shown or '—'} |"
        print(f"{cells} {100 * share:.3f} % |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
