"""Benchmark: how time and peak memory per frame grow with the particle count.

For each size (default 100 k to 10 M particles) the dam-break-like block of
:mod:`bench_convert` is written once, then each tool runs in its own process
``--repeat`` times, interleaved so that a load spike hits every tool:

- ``sph2vdb``: a whole frame at the converter's defaults (read, surface with its
  denoising, density and velocity, write), as :func:`bench_convert.run_sph2vdb`;
- ``blender-sdf``: Blender's Geometry Nodes "Points to SDF Grid" alone;
- ``splashsurf``: pysplashsurf's ``reconstruct_surface``.

A peer that fails at a size (out of memory, missing) gets a dash in the table
and no point in the plot.  Prints a Markdown table of the median and the
min-max of the runs; ``--png`` saves a log-log plot of time and peak memory
against particles, with a line of slope 1 (time in proportion to particles).
Not a test.

Usage::

    python benchmarks/bench_scaling.py [--sizes 100k,300k,1M,3M,10M] [--repeat 3]
        [--tools sph2vdb,blender-sdf,splashsurf] [--png docs/scaling.png] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import bench_convert  # noqa: E402 (the benchmark folder is not a package)

TOOLS = ("sph2vdb", "blender-sdf", "splashsurf")
LABELS = {
    "sph2vdb": "sph2vdb (surface + density + velocity, read + write)",
    "blender-sdf": "Blender Points to SDF Grid alone",
    "splashsurf": "pysplashsurf reconstruct_surface",
}


def measure(sizes: list[int], tools: list[str], repeat: int) -> dict:
    """``{tool: {n: {"particles", "seconds", "rss_mb", "load": [...]}}}``; failures are skipped."""
    results = {tool: {} for tool in tools}
    with tempfile.TemporaryDirectory(prefix="bench_scaling_") as tmp:
        for n in sizes:
            path = os.path.join(tmp, f"block_{n}.vtk")
            bench_convert.write_partvtk(path, *bench_convert.dam_break_block(n))
            for _ in range(repeat):
                for tool in tools:
                    out = os.path.join(tmp, f"{tool}_{n}.vdb")
                    load = os.getloadavg()[0]
                    r = bench_convert.run_child(tool, path, out)
                    if "error" in r:
                        print(f"{tool} at {n:,}: {r['error'][:120]}", file=sys.stderr)
                        continue
                    entry = results[tool].setdefault(
                        n, {"particles": r["particles"], "seconds": [], "rss_mb": [], "load": []}
                    )
                    entry["seconds"].append(bench_convert._total(r))
                    entry["rss_mb"].append(r["rss_mb"])
                    entry["load"].append(load)  # the 1-minute load average as the run started
            os.remove(path)
    return results


def table(results: dict, sizes: list[int]) -> str:
    """Markdown: per size and tool, median (min–max) seconds and peak RSS, and sph2vdb's ratio."""
    tools = list(results)
    head = ["particles"] + [f"{t} s" for t in tools] + [f"{t} peak MB" for t in tools]
    if "sph2vdb" in results and "blender-sdf" in results:
        head.append("sph2vdb / Blender SDF (median)")
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for n in sizes:
        cells = [f"{n:,}"]
        cells += [
            bench_convert._spread(results[t].get(n, {}).get("seconds", []), "{:.2f}") for t in tools
        ]
        cells += [
            bench_convert._spread(results[t].get(n, {}).get("rss_mb", []), "{:.0f}") for t in tools
        ]
        if "sph2vdb" in results and "blender-sdf" in results:
            ours = results["sph2vdb"].get(n, {}).get("seconds")
            theirs = results["blender-sdf"].get(n, {}).get("seconds")
            ratio = statistics.median(ours) / statistics.median(theirs) if ours and theirs else None
            cells.append(f"{ratio:.2f}" if ratio else "—")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def plot(results: dict, path: str, note: str) -> None:
    """Log-log time and peak memory against particles, medians with min-max bars."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_t, ax_m) = plt.subplots(1, 2, figsize=(9.6, 4.2), dpi=100)
    for tool, by_size in results.items():
        sizes = sorted(by_size)
        if not sizes:
            continue
        for ax, key in ((ax_t, "seconds"), (ax_m, "rss_mb")):
            mid = [statistics.median(by_size[n][key]) for n in sizes]
            low = [m - min(by_size[n][key]) for n, m in zip(sizes, mid, strict=True)]
            high = [max(by_size[n][key]) - m for n, m in zip(sizes, mid, strict=True)]
            ax.errorbar(sizes, mid, yerr=[low, high], marker="o", capsize=3, label=LABELS[tool])
    ours = results.get("sph2vdb", {})
    if ours:  # time in proportion to particles, through sph2vdb's largest size
        n_max = max(ours)
        t_max = statistics.median(ours[n_max]["seconds"])
        n_min = min(ours)
        ax_t.plot([n_min, n_max], [t_max * n_min / n_max, t_max], "k:", label="∝ particles")
    for ax, label in ((ax_t, "seconds per frame"), (ax_m, "peak memory per process, MB")):
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("particles")
        ax.set_ylabel(label)
        ax.grid(True, which="both", alpha=0.3)
    ax_t.legend(fontsize=7)
    fig.suptitle(note, fontsize=8)
    fig.tight_layout()
    fig.savefig(path)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", default="100k,300k,1M,3M,10M")
    parser.add_argument("--repeat", type=int, default=3, help="runs per tool and size")
    parser.add_argument("--tools", default=",".join(TOOLS))
    parser.add_argument("--png", help="save the log-log plot here")
    parser.add_argument("--json", help="save the raw figures here")
    args = parser.parse_args(argv)
    sizes = [bench_convert.parse_size(s) for s in args.sizes.split(",")]
    tools = [t for t in args.tools.split(",") if t]
    unknown = sorted(set(tools) - set(TOOLS))
    if unknown:
        parser.error(f"unknown tools {unknown}; choose from {list(TOOLS)}")
    before = os.getloadavg()[0]
    results = measure(sizes, tools, max(args.repeat, 1))
    after = os.getloadavg()[0]
    note = (
        f"{os.cpu_count()} cores, load average {before:.1f} before and {after:.1f} after; "
        f"median (min–max) of {max(args.repeat, 1)} runs"
    )
    print(note)
    print(table(results, sizes))
    print("runs (seconds, load average as each started):")
    for tool, by_size in results.items():
        for n, entry in sorted(by_size.items()):
            runs = ", ".join(
                f"{t:.2f} s at {x:.1f}"
                for t, x in zip(entry["seconds"], entry["load"], strict=True)
            )
            print(f"  {tool} {n:,}: {runs}")
    if args.png:
        plot(results, args.png, note)
    if args.json:
        with open(args.json, "w") as handle:
            json.dump({"note": note, "results": results}, handle, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
