"""Figures laid out like the paper's (Delannoy et al. 2005, Figs. 10-14).

One PNG per experiment and plotted signal: time axis in seconds, the signal against time for
every case, legend labels as in the paper (``0.3 A`` ... ``1.6 A``, ``Ref Car with ARB``,
``Ref Car without ARB``), the experiment title above. Plus the wrap roll amplitude against
frequency for every car.
"""

from __future__ import annotations

from pathlib import Path

STYLE = {  # line colours/styles close to the paper's MATLAB defaults
    "H2_0.3A": ("tab:blue", "-"),
    "H2_0.6A": ("tab:green", "-"),
    "H2_1.0A": ("tab:red", "-"),
    "H2_1.6A": ("tab:cyan", "-"),
    "Ref_ARB": ("tab:purple", "--"),
    "Ref_noARB": ("k", ":"),
}


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def experiment_figure(results, experiment, output: str, label: str, labels: dict, path: Path):
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 4.2), constrained_layout=True)
    for r in results:
        colour, ls = STYLE.get(r.case, (None, "-"))
        ax.plot(
            r.t,
            r[output],
            color=colour,
            linestyle=ls,
            linewidth=1.2,
            label=labels.get(r.case, r.case),
        )
    ax.set_xlabel("Time [sec]")
    ax.set_ylabel(label)
    ax.set_title(experiment.title, fontsize=10)
    ax.set_xlim(results[0].t[0], results[0].t[-1])
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def wrap_amplitude_figure(amps: dict, labels: dict, path: Path):
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 4.2), constrained_layout=True)
    cases = sorted({c for a in amps.values() for c in a}, key=lambda c: (c.startswith("Ref"), c))
    freqs = sorted(amps)
    for c in cases:
        colour, ls = STYLE.get(c, (None, "-"))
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
    ax.legend(fontsize=8)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
