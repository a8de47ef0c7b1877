"""``sph2vdb foam INPUT -o OUTDIR``: the options of diffuse material for a particle sequence.

Parsing only: :func:`settings_from_args` turns the options into a
:class:`~sph2vdb.foam.FoamSettings` and :func:`run` hands it to
:func:`sph2vdb.pipeline.foam.generate_foam`, which does the work (resume, the
automatic-threshold pass, the frame loop).
"""

from __future__ import annotations

import argparse

from ..errors import Sph2VdbError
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
        "fog grids to its NAME_NNNN.vdb (NAME: its --name, fluid by default)",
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
        f"{_D.trapped_air[1]:g}, the paper's)",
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


def run(args, stream=None) -> int:
    """Run ``sph2vdb foam`` with parsed ``args``; returns the exit status."""
    from ..pipeline.foam import generate_foam

    summary = generate_foam(
        args.input,
        args.output,
        settings_from_args(args),
        frames=args.frames,
        keep_going=args.keep_going,
        restart=args.restart,
        fog=not args.no_fog,
        plot=args.plot,
        stream=stream,
    )
    return 1 if summary.failures else 0
