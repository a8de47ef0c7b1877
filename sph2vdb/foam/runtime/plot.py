"""``--plot FILE.png``: the diffuse particles of a run over time, and what drove them."""

from __future__ import annotations

import os

import numpy as np

from ..physics.classify import TYPE_NAMES
from ..physics.thresholds import NAMES

_COLOURS = {"spray": "#4c9be8", "foam": "#9aa0a6", "bubble": "#2e7d5b"}
_LABELS = {
    "trapped_air": "trapped air (m/s)",
    "wave_crest": "wave crest (-)",
    "kinetic": "kinetic energy (J/kg)",
}


def history_row(result) -> dict:
    """The plotted (and summarised) facts of one :class:`~.generator.FoamResult`."""
    return {
        "number": result.number,
        "time": result.time,
        "generated": result.generated,
        "expired": result.expired,
        "lost": result.lost,
        "substeps": result.substeps,
        "fluid": result.fluid,
        **{f"alive_{k}": v for k, v in result.counts.items()},
        **{f"max_{k}": v for k, v in result.maxima.items()},
        "thresholds": result.thresholds.to_dict(),
    }


def plot_history(rows: list[dict], path: str | os.PathLike, title: str = "") -> str:
    """Save a figure: alive particles per type and births per frame (top), and
    each potential's per-frame maximum against its threshold range (bottom).

    Parameters
    ----------
    rows : list of dict
        :func:`history_row` of each frame, in order.
    path : str or os.PathLike
        PNG (or any format matplotlib knows by the suffix).
    title : str
        Figure title.

    Returns
    -------
    str
        The path written.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    time = np.array([r["time"] for r in rows], float)
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(8, 6.5), sharex=True)
    stacked = [np.array([r[f"alive_{n}"] for r in rows]) for n in TYPE_NAMES]
    top.stackplot(time, stacked, labels=TYPE_NAMES, colors=[_COLOURS[n] for n in TYPE_NAMES])
    width = 0.8 * float(np.min(np.diff(time))) if len(time) > 1 else 0.01
    top.bar(
        time,
        [r["generated"] for r in rows],
        width=width,
        color="#d9822b",
        alpha=0.8,
        label="generated this frame",
    )
    top.set_ylabel("diffuse particles")
    top.legend(loc="upper left", fontsize=8)
    for k, name in enumerate(NAMES):
        values = np.array([r[f"max_{name}"] for r in rows], float)
        lo = np.array([r["thresholds"][name][0] for r in rows], float)
        hi = np.array([r["thresholds"][name][1] for r in rows], float)
        scale = np.where(hi > 0, hi, 1.0)  # one axis for all three: relative to tau_max
        colour = f"C{k}"
        bottom.plot(time, values / scale, color=colour, label=f"max {_LABELS[name]}")
        bottom.plot(time, lo / scale, color=colour, linestyle=":", linewidth=1)
    bottom.axhline(1.0, color="k", linewidth=0.8, linestyle="--")
    bottom.set_ylabel("per-frame maximum / tau_max\n(dotted: tau_min)")
    bottom.set_xlabel("time (s)")
    bottom.legend(loc="upper left", fontsize=8)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    path = os.fspath(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
