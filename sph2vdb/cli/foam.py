"""``sph2vdb foam INPUT -o OUTDIR``: diffuse material for a particle sequence.

``sph2vdb/cli.py`` wires :func:`add_arguments` and :func:`run` in.
A run resumes from the last saved generator state in ``OUTDIR/foam_state``
when the settings are the same, so an interrupted sequence continues where it
stopped and a rerun reproduces the same particles.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import time

import numpy as np

from ..errors import InputError, OutputError, Sph2VdbError
from ..foam.settings import PRESET_ALIASES, PRESETS, FoamSettings
from .argtypes import frame_range, non_negative_float, positive_float

_D = FoamSettings()  # defaults, quoted in the help texts so they never drift


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the options of ``sph2vdb foam`` to ``parser``."""
    parser.add_argument(
        "input",
        help="fluid particle files with velocities: file, folder, glob ('PartFluid_*.vtk'), "
        "printf ('PartFluid_%%04d.vtk') or {} pattern",
    )
    parser.add_argument(
        "-o",
        "--output",
        required=True,
        help="output folder (created if missing); the converter's folder to add "
        "fog grids to its fluid_NNNN.vdb",
    )
    presets = sorted(PRESETS) + sorted(PRESET_ALIASES)
    parser.add_argument(
        "--preset",
        choices=presets,
        help="starting point for the settings below: calm, breaking (the "
        "defaults) or violent; options given here win",
    )

    th = parser.add_argument_group("thresholds (each potential is clamped to [tau_min, tau_max])")
    th.add_argument(
        "--thresholds",
        choices=("auto", "explicit"),
        help="auto: ranges from a first pass over the sequence; explicit: the ranges "
        f"below (default: {_D.thresholds}; giving a range implies explicit)",
    )
    th.add_argument(
        "--trapped-air",
        nargs=2,
        type=non_negative_float,
        metavar=("MIN", "MAX"),
        help=f"trapped-air range in m/s (default explicit: {_D.trapped_air[0]:g} "
        f"{_D.trapped_air[1]:g}, the seed's)",
    )
    th.add_argument(
        "--wave-crest",
        nargs=2,
        type=non_negative_float,
        metavar=("MIN", "MAX"),
        help=f"wave-crest range, dimensionless (default explicit: "
        f"{_D.wave_crest[0]:g} {_D.wave_crest[1]:g})",
    )
    th.add_argument(
        "--kinetic",
        nargs=2,
        type=non_negative_float,
        metavar=("MIN", "MAX"),
        help=f"kinetic-energy range in J/kg, i.e. |v|^2/2 (default explicit: "
        f"{_D.kinetic[0]:g} {_D.kinetic[1]:g})",
    )
    th.add_argument(
        "--auto-range",
        nargs=2,
        type=non_negative_float,
        metavar=("LOW", "HIGH"),
        help="auto mode: tau_min, tau_max as fractions of the mean per-frame maximum "
        f"(default: {_D.auto_low:g} {_D.auto_high:g})",
    )
    th.add_argument(
        "--calibration-frames",
        type=int,
        metavar="N",
        help="auto mode: frames of the first pass, evenly spaced (default: all)",
    )

    em = parser.add_argument_group("emission")
    em.add_argument(
        "--k-ta",
        type=non_negative_float,
        help=f"particles per fluid particle per second at full trapped air (default: {_D.k_ta:g})",
    )
    em.add_argument(
        "--k-wc",
        type=non_negative_float,
        help=f"particles per fluid particle per second at a full wave crest (default: {_D.k_wc:g})",
    )
    em.add_argument(
        "--spread",
        type=non_negative_float,
        help="sideways speed at the emission cylinder's rim, fraction of the fluid "
        f"speed (default: {_D.spread:g})",
    )
    em.add_argument(
        "--radius", type=positive_float, help="mean diffuse particle radius in m (default: 0.2 dp)"
    )
    em.add_argument(
        "--radius-jitter",
        type=non_negative_float,
        help=f"relative random spread of radii (default: {_D.radius_jitter:g})",
    )
    em.add_argument("--seed", type=int, help=f"random seed (default: {_D.seed})")
    em.add_argument(
        "--max-particles",
        type=int,
        help=f"stop emitting at this many alive particles (default: {_D.max_particles:,})",
    )

    mo = parser.add_argument_group("types, motion and life")
    mo.add_argument(
        "--spray-max",
        type=int,
        help=f"fewer fluid neighbours than this: spray (default: {_D.spray_max})",
    )
    mo.add_argument(
        "--bubble-min",
        type=int,
        help=f"more fluid neighbours than this: bubble (default: {_D.bubble_min})",
    )
    mo.add_argument(
        "--neighbour-radius",
        type=positive_float,
        help="radius of the neighbour count and fluid-velocity average, in particle "
        f"spacings dp (default: {_D.neighbour_radius:g})",
    )
    mo.add_argument(
        "--k-b",
        type=non_negative_float,
        help=f"bubble buoyancy, fraction of gravity (default: {_D.k_b:g})",
    )
    mo.add_argument(
        "--k-d",
        type=non_negative_float,
        help=f"bubble drag rate toward the fluid velocity in 1/s (default: {_D.k_d:g})",
    )
    mo.add_argument(
        "--lifetime",
        nargs=2,
        type=non_negative_float,
        metavar=("MIN", "MAX"),
        help="foam lifetime in s of particles from the weakest and strongest sources "
        f"(default: {_D.lifetime_min:g} {_D.lifetime_max:g})",
    )
    mo.add_argument(
        "--lifetime-jitter",
        type=non_negative_float,
        help=f"relative random spread of lifetimes (default: {_D.lifetime_jitter:g})",
    )
    mo.add_argument(
        "--gravity",
        nargs=3,
        type=float,
        metavar=("X", "Y", "Z"),
        help="gravity in m/s^2 (default: the case's; else -Y for SPlisHSPlasH "
        "ParticleData files, else 0 0 -9.81)",
    )
    mo.add_argument(
        "--domain",
        nargs=6,
        type=float,
        metavar=("XMIN", "YMIN", "ZMIN", "XMAX", "YMAX", "ZMAX"),
        help="box in m outside which particles are removed (default: the case XML's "
        "simulation domain, else the fluid's bounds so far plus --margin)",
    )
    mo.add_argument(
        "--margin",
        type=non_negative_float,
        help="margin in m around the fluid's bounds when no domain is known "
        "(default: max(10 dp, 0.25 x first frame's extent))",
    )
    mo.add_argument(
        "--boundary",
        choices=("kill", "clamp"),
        help=f"particles leaving the domain (default: {_D.boundary})",
    )

    sc = parser.add_argument_group("scale and time")
    sc.add_argument(
        "--dp",
        type=positive_float,
        help="particle spacing in m (default: case XML, else (Mass/rho0)^(1/3), else "
        "nearest-neighbour distance of the first frame)",
    )
    sc.add_argument(
        "--h",
        type=positive_float,
        help="smoothing length of the potentials in m, support 2h (default: the "
        "case's, else sqrt(3) dp)",
    )
    sc.add_argument(
        "--kernel",
        choices=("wendland", "cubic"),
        help=f"kernel of the potentials (default: {_D.kernel})",
    )
    sc.add_argument(
        "--dt",
        type=positive_float,
        help="time between frames in s, for files without time (default: the case's TimeOut)",
    )
    sc.add_argument(
        "--substeps",
        type=int,
        help="sub-steps between frames (default: 0 = enough that the fastest fluid "
        f"moves at most neighbour-radius dp per sub-step, up to {_D.max_substeps})",
    )

    out = parser.add_argument_group("output")
    out.add_argument(
        "--merge-distance",
        type=non_negative_float,
        help="merge spheres closer than this in m; 0 writes no merged file (default: 2 x radius)",
    )
    out.add_argument(
        "--voxel-size",
        type=positive_float,
        help="fog grid voxel in m (default: the converter's in OUTDIR/manifest.json, else dp/2)",
    )
    out.add_argument(
        "--splat-h",
        type=positive_float,
        help="fog grid smoothing length in m, support 2h (default: dp)",
    )
    out.add_argument("--no-fog", action="store_true", help="write no foam/spray/bubble grids")
    out.add_argument(
        "--plot", metavar="FILE.png", help="save a plot of particle counts and potentials over time"
    )

    run = parser.add_argument_group("run")
    run.add_argument(
        "--frames",
        metavar="START:STOP[:STEP]",
        type=frame_range,
        help="source frame numbers, STOP excluded (default: all)",
    )
    run.add_argument(
        "--keep-going",
        action="store_true",
        help="skip a frame that cannot be read or used (the next frame then covers "
        "both intervals) instead of stopping",
    )
    run.add_argument(
        "--restart",
        action="store_true",
        help="ignore saved generator states and start from the first frame",
    )


_DIRECT = (
    "k_ta",
    "k_wc",
    "spread",
    "radius",
    "radius_jitter",
    "seed",
    "max_particles",
    "spray_max",
    "bubble_min",
    "neighbour_radius",
    "k_b",
    "k_d",
    "lifetime_jitter",
    "margin",
    "boundary",
    "dp",
    "h",
    "kernel",
    "dt",
    "substeps",
    "merge_distance",
    "voxel_size",
    "splat_h",
    "calibration_frames",
    "thresholds",
)


def settings_from_args(args) -> FoamSettings:
    """FoamSettings from the preset (if any) and the options given."""
    values = {}
    for name in _DIRECT:
        value = getattr(args, name, None)
        if value is not None:
            values["domain_margin" if name == "margin" else name] = value
    ranges = {n: getattr(args, n, None) for n in ("trapped_air", "wave_crest", "kinetic")}
    for name, value in ranges.items():
        if value is not None:
            values[name] = tuple(value)
    if any(v is not None for v in ranges.values()) and args.thresholds is None:
        values["thresholds"] = "explicit"
    if args.auto_range is not None:
        values["auto_low"], values["auto_high"] = args.auto_range
    if args.lifetime is not None:
        values["lifetime_min"], values["lifetime_max"] = args.lifetime
    if args.gravity is not None:
        values["gravity"] = tuple(args.gravity)
    if args.domain is not None:
        values["domain"] = (tuple(args.domain[:3]), tuple(args.domain[3:]))
    try:
        return FoamSettings.from_preset(args.preset, **values)
    except (TypeError, ValueError) as exc:
        raise Sph2VdbError(f"options: {exc}") from None


def _converter_voxel(outdir: str) -> float | None:
    try:
        with open(os.path.join(outdir, "manifest.json")) as f:
            return float(json.load(f)["settings"]["voxel_size"])
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _evenly(items: list, count: int) -> list:
    if not count or count >= len(items):
        return items
    picks = np.unique(np.linspace(0, len(items) - 1, count).round().astype(int))
    return [items[i] for i in picks]


def _history_path(outdir: str) -> str:
    from ..foam.runtime.state import STATE_FOLDER

    return os.path.join(outdir, STATE_FOLDER, "history.json")


def _load_history(outdir: str, up_to: int | None) -> list[dict]:
    if up_to is None:
        return []
    try:
        with open(_history_path(outdir)) as f:
            rows = json.load(f)["frames"]
    except (OSError, ValueError, KeyError):
        return []
    return [r for r in rows if r.get("number") is not None and r["number"] <= up_to]


def _save_history(outdir: str, gen, rows: list[dict]) -> None:
    path = _history_path(outdir)
    doc = {
        "settings": gen.settings.to_dict(),
        "case": None if gen.case is None else gen.case.to_dict(),
        "thresholds": None if gen.thresholds is None else gen.thresholds.to_dict(),
        "frames": rows,
    }
    temp = path + ".tmp"
    try:
        with open(temp, "w") as f:
            json.dump(doc, f, indent=1)
        os.replace(temp, path)
    except OSError as exc:
        raise OutputError(path, f"cannot write ({exc.strerror or exc})") from None


def run(args, stream=None) -> int:
    """Run ``sph2vdb foam`` with parsed ``args``; returns the exit status."""
    from .. import read_particles
    from ..foam.runtime.generator import FoamGenerator
    from ..foam.runtime.output import OutputOptions, write_frame
    from ..foam.runtime.plot import history_row, plot_history
    from ..foam.runtime.state import resume_point, save_state, state_path
    from ..io.sequence import find_frames

    out = stream or sys.stdout
    err = sys.stderr
    settings = settings_from_args(args)
    frames = find_frames(args.input, args.frames)
    outdir = args.output
    try:
        os.makedirs(os.path.join(outdir, "foam_state"), exist_ok=True)
    except OSError as exc:
        raise OutputError(outdir, f"cannot create the output folder ({exc.strerror})") from None

    gen = FoamGenerator(settings)
    numbers = [f.number for f in frames]
    chosen = _evenly(frames, settings.calibration_frames)
    if settings.thresholds == "auto":
        # Automatic ranges depend on the frames of the first pass: resume only a run with the same.
        calibration = ",".join(str(f.number) for f in chosen)
        gen.run_key = hashlib.sha256(f"{gen.run_key}|{calibration}".encode()).hexdigest()[:16]
    start, rows = 0, []
    resumed = None if args.restart else resume_point(outdir, numbers, gen.run_key)
    if resumed is not None:
        index, state = resumed
        gen.load_state_dict(state)
        start = index + 1
        rows = _load_history(outdir, numbers[index])
        print(
            f"foam: resuming after frame {numbers[index]} ({len(gen.particles):,} particles)",
            file=out,
        )

    failures = []

    def read(ff):
        try:
            return read_particles(ff.path)
        except InputError as exc:
            if not args.keep_going:
                raise
            failures.append((ff.number, str(exc)))
            print(f"foam: skipping frame {ff.number}: {exc}", file=err)
            return None

    if settings.thresholds == "auto" and gen.thresholds is None and start < len(frames):
        began = time.perf_counter()

        def calibration_frames():
            for ff in chosen:
                frame = read(ff)
                if frame is None:
                    continue
                try:
                    gen.check_frame(frame)
                except InputError as exc:
                    # The stepping loop reports (or stops at) this frame; the first
                    # pass only leaves it out.
                    if not args.keep_going:
                        raise
                    print(f"foam: first pass leaves out frame {ff.number}: {exc}", file=err)
                    continue
                yield frame

        every = max(len(chosen) // 4, 1)

        def progress(done, _frame):
            if done % every == 0 or done == len(chosen):
                print(f"foam: first pass (automatic thresholds) {done}/{len(chosen)}", file=err)

        try:
            thresholds = gen.calibrate(calibration_frames(), progress)
        except ValueError:
            raise InputError(args.input, "no usable frame for the automatic thresholds") from None
        print(
            f"foam: thresholds from {len(chosen)} frames in "
            f"{time.perf_counter() - began:.1f} s: {thresholds}",
            file=out,
        )

    options = None
    for done, ff in enumerate(frames[start:], start=start + 1):
        began = time.perf_counter()
        frame = read(ff)
        if frame is None:
            continue
        try:
            result = gen.step(frame, ff.number)
        except InputError as exc:
            if not args.keep_going:
                raise
            failures.append((ff.number, str(exc)))
            print(f"foam: skipping frame {ff.number}: {exc}", file=err)
            continue
        if options is None:
            dp = gen.case.dp
            radius = settings.radius or 0.2 * dp
            options = OutputOptions(
                dp=dp,
                merge_distance=2 * radius
                if settings.merge_distance is None
                else settings.merge_distance,
                voxel_size=settings.voxel_size or _converter_voxel(outdir) or dp / 2,
                splat_h=settings.splat_h or dp,
                kernel=settings.kernel,
                fog=not args.no_fog,
            )
        write_frame(outdir, ff.number, result, options)
        save_state(state_path(outdir, ff.number), gen.state_dict())
        rows.append(history_row(result))
        _save_history(outdir, gen, rows)
        seconds = time.perf_counter() - began
        print(
            f"[{done:>{len(str(len(frames)))}}/{len(frames)}] {result.summary()} "
            f"[{result.substeps} sub-steps, {seconds:.2f} s]",
            file=out,
        )
    if start >= len(frames):
        print(f"foam: all {len(frames)} frames already done (use --restart to redo them)", file=out)
    if args.plot and rows:
        plot_history(rows, args.plot, title=f"sph2vdb foam: {args.input}")
        print(f"foam: plot written to {args.plot}", file=out)
    if failures:
        print(
            f"foam: {len(failures)} frame(s) skipped: " + ", ".join(str(n) for n, _ in failures),
            file=err,
        )
        return 1
    return 0


def main(argv=None) -> int:
    """Run the command on its own (``python -m sph2vdb.cli.foam``)."""
    parser = argparse.ArgumentParser(prog="sph2vdb foam", description=__doc__.splitlines()[0])
    add_arguments(parser)
    args = parser.parse_args(argv)
    try:
        return run(args)
    except Sph2VdbError as exc:
        print(f"sph2vdb: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
