"""Figures of a fit (matplotlib, PNG in the results folder):

* ``fit_<test>.png``: per measured output, measured (grey) against fitted (colour) over the
  whole test, and a zoom on a window in its middle where the samples can be told apart;
* ``residual_spectra.png``: Welch spectra of the weighted residuals (fitted - measured) /
  sigma per output, against the flat level of white noise at the stated sigma; peaks above
  it are model error at those frequencies;
* ``correlation.png``: the parameters' correlation matrix as a heat map.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

ZOOM = 0.5  # [s] width of the zoomed window of fit_<test>.png


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _safe(key: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", key)


def fit_traces(out: Path, prep, an) -> list[Path]:
    plt = _plt()
    paths = []
    for ti, m in enumerate(prep.measurements):
        names, y = an.traces[ti]
        outs = list(m.outputs)
        fig, axes = plt.subplots(len(outs), 2, figsize=(12, 1.6 * len(outs) + 0.8),
                                 squeeze=False, gridspec_kw={"width_ratios": [3, 1]})
        t = m.time
        mid = 0.5 * (t[0] + t[-1])
        win = (t >= mid - ZOOM / 2) & (t <= mid + ZOOM / 2)
        for k, o in enumerate(outs):
            fitted = y[:, names.index(o)]
            for ax, sel in ((axes[k, 0], slice(None)), (axes[k, 1], win)):
                ax.plot(t[sel], m.outputs[o][sel], color="0.6", lw=0.5, label="measured")
                ax.plot(t[sel], fitted[sel], color="C0", lw=0.8, label="fitted")
                ax.grid(alpha=0.3)
                ax.tick_params(labelsize=7)
            axes[k, 0].set_ylabel(o, fontsize=8)
        axes[0, 0].legend(fontsize=7, loc="upper right")
        axes[0, 0].set_title(f"{m.name}: measured against fitted", fontsize=9)
        axes[0, 1].set_title(f"zoom {mid - ZOOM / 2:.2f}-{mid + ZOOM / 2:.2f} s", fontsize=9)
        axes[-1, 0].set_xlabel("time [s]", fontsize=8)
        axes[-1, 1].set_xlabel("time [s]", fontsize=8)
        fig.tight_layout()
        p = out / f"fit_{_safe(m.name)}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    return paths


def residual_spectra(out: Path, problem, r) -> Path:
    from scipy.signal import welch

    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 4.5))
    fs_all = []
    for k, b in enumerate(problem.blocks):
        m = problem.measurements[b.test]
        seg = r[b.start:b.stop]
        dt = float(np.median(np.diff(m.time)))
        fs = 1.0 / dt
        fs_all.append(fs)
        # segments of at most 1024 samples, at least 16 of them where the test allows
        nper = int(max(64, min(1024, seg.size // 16)))
        f, pxx = welch(seg, fs=fs, nperseg=min(nper, seg.size), detrend="constant")
        label = b.output if len(problem.measurements) == 1 else f"{m.name}: {b.output}"
        ax.loglog(f[1:], pxx[1:], lw=0.8, color=f"C{k % 10}", label=label)
    fs = float(np.median(fs_all))
    ax.axhline(2.0 / fs, color="k", ls="--", lw=1,
               label="white noise at the stated sigma (2 / fs)")
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("PSD of (fitted - measured) / sigma [1/Hz]")
    ax.set_title("Residual spectra: flat at the dashed line when only sensor noise is left",
                 fontsize=9)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=6, ncol=2)
    fig.tight_layout()
    p = out / "residual_spectra.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    return p


def correlation(out: Path, unc) -> Path:
    plt = _plt()
    n = len(unc.names)
    fig, ax = plt.subplots(figsize=(2.2 + 1.1 * n, 1.6 + 0.9 * n))
    C = np.nan_to_num(unc.corr, nan=0.0)
    im = ax.imshow(C, vmin=-1, vmax=1, cmap="RdBu_r")
    for i in range(n):
        for j in range(n):
            txt = "" if not np.isfinite(unc.corr[i, j]) else f"{unc.corr[i, j]:.2f}"
            ax.text(j, i, txt, ha="center", va="center", fontsize=8,
                    color="w" if abs(C[i, j]) > 0.6 else "k")
    ax.set_xticks(range(n), unc.names, rotation=35, ha="right", fontsize=8)
    ax.set_yticks(range(n), unc.names, fontsize=8)
    fig.colorbar(im, ax=ax, shrink=0.8, label="correlation")
    ax.set_title("Parameter correlation at the optimum", fontsize=9)
    fig.tight_layout()
    p = out / "correlation.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    return p
