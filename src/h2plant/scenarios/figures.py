"""Figures laid out like the paper's (Delannoy et al. 2005, Figs. 10-14).

One PNG per experiment and plotted signal: time axis in seconds, the signal against time for
every case, legend labels as in the paper (``0.3 A`` ... ``1.6 A``, ``Ref Car with ARB``,
``Ref Car without ARB``) beside the axes so that it hides no curve, the experiment title above.
The H2 currents differ in line style as well as colour; where their curves lie on top of each
other (less than 2 % of the plotted range apart), a panel below shows each H2 curve minus
their mean. Plus the wrap roll amplitude against frequency for every car, and each of the
paper's figures redrawn on the paper's own axes (:func:`paper_axes_figure`).
"""

from __future__ import annotations

import re
from pathlib import Path

STYLE = {  # colour, line style: colours close to the paper's MATLAB defaults
    "H2_0.3A": ("tab:blue", "-"),
    "H2_0.6A": ("tab:green", (0, (6, 2))),
    "H2_1.0A": ("tab:red", (0, (3, 1, 1, 1))),
    "H2_1.6A": ("tab:cyan", (0, (1, 1))),
    "Ref_ARB": ("tab:purple", "--"),
    "Ref_noARB": ("k", ":"),
}
_OTHER = ("tab:orange", "tab:brown", "tab:olive", "tab:pink", "tab:gray")
_OTHER_LS = ("-", (0, (6, 2)), (0, (3, 1, 1, 1)), (0, (1, 1)), (0, (8, 2, 2, 2)))
OVERLAP = 0.02  # H2 curves closer than this fraction of the plotted range: difference panel


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def pretty_units(text: str) -> str:
    """``"m/s2"`` -> ``"m/s²"``, ``"kg m2"`` -> ``"kg m²"``, ``"[sec]"`` -> ``"[s]"``."""
    text = re.sub(r"(?<=[A-Za-z])2\b", "²", text)
    return text.replace("[sec]", "[s]")


def _style(case: str, k: int):
    if case in STYLE:
        return STYLE[case]
    return _OTHER[k % len(_OTHER)], _OTHER_LS[k % len(_OTHER_LS)]


def _overlapping_h2(results, output):
    """The H2 runs and their curves if they lie on top of each other, else None."""
    import numpy as np

    h2 = [r for r in results if r.case.startswith("H2")]
    if len(h2) < 2 or any(r.t.shape != h2[0].t.shape for r in h2):
        return None
    stack = np.array([r[output] for r in h2])
    every = np.concatenate([r[output] for r in results])
    spread = float((stack.max(0) - stack.min(0)).max())
    span = float(every.max() - every.min())
    return (h2, stack) if 0 < spread < OVERLAP * span else None


def experiment_figure(results, experiment, output: str, label: str, labels: dict, path: Path):
    plt = _plt()
    overlap = _overlapping_h2(results, output)
    if overlap:
        fig, (ax, dax) = plt.subplots(
            2, 1, figsize=(7.6, 5.4), sharex=True, constrained_layout=True,
            gridspec_kw={"height_ratios": [3, 1.3]},
        )
    else:
        fig, ax = plt.subplots(figsize=(7.6, 4.2), constrained_layout=True)
    others = 0
    for r in results:
        colour, ls = _style(r.case, others)
        others += r.case not in STYLE
        ax.plot(
            r.t,
            r[output],
            color=colour,
            linestyle=ls,
            linewidth=1.4 if r.case.startswith("H2") else 1.2,
            label=labels.get(r.case, r.case),
        )
    ax.set_ylabel(pretty_units(label))
    ax.set_title(experiment.title, fontsize=10)
    ax.set_xlim(results[0].t[0], results[0].t[-1])
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    if overlap:
        _difference_panel(dax, *overlap, label)
        dax.set_xlabel("Time [s]")
    else:
        ax.set_xlabel("Time [s]")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _difference_panel(ax, h2, stack, label):
    """Each H2 curve minus the mean of the H2 curves (they overlap in the main panel)."""
    import numpy as np

    dev = stack - stack.mean(0)
    peak = float(np.abs(dev).max())
    exp3 = int(np.floor(np.log10(peak) / 3)) * 3 if peak > 0 else 0
    k = 0
    for r, d in zip(h2, dev):
        colour, ls = _style(r.case, k)
        k += r.case not in STYLE
        ax.plot(r.t, d / 10.0**exp3, color=colour, linestyle=ls, linewidth=1.2)
    unit = re.search(r"\[([^\]]*)\]\s*$", label)
    scale = (f"1e{exp3} " if exp3 else "") + (pretty_units(unit.group(1)) if unit else "")
    ax.set_ylabel(f"H2 minus H2 mean\n[{scale.strip()}]" if scale.strip() else
                  "H2 minus H2 mean", fontsize=8)
    ax.set_title("the H2 curves overlap above: their differences", fontsize=8)
    ax.grid(True, alpha=0.3)


def wrap_amplitude_figure(amps: dict, labels: dict, path: Path):
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.6, 4.2), constrained_layout=True)
    cases = sorted({c for a in amps.values() for c in a}, key=lambda c: (c.startswith("Ref"), c))
    freqs = sorted(amps)
    k = 0
    for c in cases:
        colour, ls = _style(c, k)
        k += c not in STYLE
        ax.loglog(
            freqs,
            [amps[f].get(c, float("nan")) for f in freqs],
            marker="o",
            color=colour,
            linestyle=ls,
            label=labels.get(c, c),
        )
    ax.set_xlabel("Wrap frequency [Hz]")
    ax.set_ylabel("Body roll amplitude [rad]")
    ax.set_title("Wrap excitation, amplitude 0.02 m: roll amplitude", fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def paper_axes_figure(results, experiment, fig_spec, labels: dict, path: Path):
    """The curves of one of the paper's figures (``fig_spec``, a
    :class:`~h2plant.scenarios.spec.PaperFigure`) on the paper's axes: its limits, its ticks,
    its time window. The bands where the paper's axes put the curves' largest and smallest
    values (the last tick interval at each end) are shaded; a curve that leaves the axes is
    drawn to the frame's edge (clipped), and its extreme is written in the corner."""
    import numpy as np

    plt = _plt()
    f = fig_spec
    fig, ax = plt.subplots(figsize=(7.6, 4.2), constrained_layout=True)
    ax.axhspan(f.upper - f.tick, f.upper, color="tab:green", alpha=0.10, lw=0)
    ax.axhspan(f.lower, f.lower + f.tick, color="tab:green", alpha=0.10, lw=0)
    k = 0
    rs = [r for r in results if r.case in f.cases]
    rs.sort(key=lambda r: list(f.cases).index(r.case))
    hi_v, lo_v = -np.inf, np.inf
    for r in rs:
        colour, ls = _style(r.case, k)
        k += r.case not in STYLE
        m = r.t <= f.t_end + 1e-9
        y = r[f.output][m]
        hi_v, lo_v = max(hi_v, float(y.max())), min(lo_v, float(y.min()))
        ax.plot(r.t[m], y, color=colour, linestyle=ls,
                linewidth=1.4 if r.case.startswith("H2") else 1.2,
                label=labels.get(r.case, r.case))
    ax.set_xlim(0.0, f.t_end)
    ax.set_ylim(f.lower, f.upper)
    ax.set_yticks(np.arange(f.lower, f.upper + 0.5 * f.tick, f.tick))
    ax.grid(True, alpha=0.3)
    ax.set_xlabel("Time [s]")
    ax.set_ylabel(f.output)
    ax.set_title(f"{experiment.title}: {f.output} on the axes of the paper's {f.figure}",
                 fontsize=9)
    if np.isfinite(hi_v):
        ax.text(0.99, 0.02, f"our extremes: {lo_v:.4g} .. {hi_v:.4g}; shaded: where the "
                "paper's axes put them", transform=ax.transAxes, ha="right", va="bottom",
                fontsize=7)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
