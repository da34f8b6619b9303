"""Figures of a sweep (matplotlib, PNG in the results folder):

* ``tornado_<experiment>.png``: per KPI, the parameters sorted by importance (total Sobol'
  index with its 95 % interval for Sobol' designs, |SRC| with its sign in the colour otherwise);
  only KPIs with an estimate (:func:`figure_name` names the experiment);
* ``scatter_<experiment>.png``: every KPI against every parameter (failed runs as red marks
  on the axis);
* ``tradeoff.png`` (spec key ``tradeoff``): one experiment's KPI against another's, each
  design point once, coloured by the parameter that matters most to the first KPI.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np


def _safe(key: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", key)


def figure_name(spec, key: str) -> str:
    """The ``<experiment>`` of a figure's file name: the experiment's own name (``wrap_1Hz``
    for ``wrap/wrap_1Hz``, ``iso_C_20`` for ``control/iso_C_20``), or the whole key with
    ``_`` for ``/`` (``control_bump``) where two experiments of the spec share that name."""
    name = key.rpartition("/")[2]
    same = [e.key for e in spec.experiments if e.key.rpartition("/")[2] == name]
    return _safe(name if len(same) <= 1 else key)


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def tornado(rows, exp_key: str, kpis, path: Path, method: str) -> Path:
    plt = _plt()
    n = len(kpis)
    fig, axes = plt.subplots(1, n, figsize=(4.2 * n, 0.5 + 0.45 * max(
        len({r.parameter for r in rows}), 2)), squeeze=False)
    for ax, kpi in zip(axes[0], kpis):
        rs = [r for r in rows if r.experiment == exp_key and r.kpi == kpi]
        rs.sort(key=lambda r: (-1 if math.isnan(r.importance) else r.importance))
        y = np.arange(len(rs))
        if method == "sobol":
            st = np.array([r.ST for r in rs])
            s1 = np.array([r.S1 for r in rs])
            err = np.array([[r.ST - r.ST_lo, r.ST_hi - r.ST] for r in rs]).T
            ax.barh(y, st, color="tab:blue", alpha=0.5, label="total ST", xerr=err,
                    error_kw={"lw": 0.8})
            ax.barh(y, s1, height=0.4, color="tab:blue", label="first order S1")
            ax.set_xlabel("Sobol' index")
            ax.legend(fontsize=7, loc="lower right")
        else:
            v = np.array([r.SRC for r in rs])
            ax.barh(y, v, color=["tab:red" if x < 0 else "tab:blue" for x in v])
            ax.axvline(0, color="k", lw=0.6)
            r2 = rs[0].R2 if rs else math.nan
            ax.set_xlabel(f"SRC (R² = {r2:.2f})")
        ax.set_yticks(y, [r.parameter for r in rs], fontsize=8)
        ax.set_title(kpi, fontsize=9)
        ax.grid(axis="x", alpha=0.3)
    fig.suptitle(exp_key, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def scatter(data, exp_key: str, params, kpis, path: Path) -> Path:
    plt = _plt()
    idx = [k for k, e in enumerate(data["experiment"]) if e == exp_key]
    ok = [k for k in idx if data["status"][k] == "ok"]
    bad = [k for k in idx if data["status"][k] != "ok"]
    fig, axes = plt.subplots(len(kpis), len(params), figsize=(2.8 * len(params) + 0.6,
                                                              2.3 * len(kpis) + 0.6),
                             squeeze=False)
    for i, kpi in enumerate(kpis):
        for j, p in enumerate(params):
            ax = axes[i, j]
            x = np.array([data[p][k] for k in ok], float)
            y = np.array([np.nan if data[kpi][k] is None else data[kpi][k] for k in ok], float)
            ax.plot(x, y, ".", ms=4, alpha=0.7)
            if bad:
                lo = np.nanmin(y) if np.isfinite(y).any() else 0.0
                ax.plot([data[p][k] for k in bad], [lo] * len(bad), "x", color="tab:red",
                        ms=5, label="failed")
            if i == len(kpis) - 1:
                ax.set_xlabel(p, fontsize=8)
            if j == 0:
                ax.set_ylabel(kpi, fontsize=8)
            ax.tick_params(labelsize=7)
            ax.grid(alpha=0.3)
    fig.suptitle(f"{exp_key}: {len(ok)} runs ok, {len(bad)} failed", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def tradeoff(data, spec, path: Path, colour: str | None = None):
    """Colour: ``colour``, a parameter name (default the first parameter)."""
    (ea, ka), (eb, kb) = spec.tradeoff
    colour = colour or spec.parameters[0].name
    plt = _plt()
    pts = {}
    for k, e in enumerate(data["experiment"]):
        if data["status"][k] != "ok" or e not in (ea, eb):
            continue
        key = (data["block"][k], data["sample"][k])
        pts.setdefault(key, {})[e] = data[ka if e == ea else kb][k]
        pts[key]["_c"] = data[colour][k]
    both = [v for v in pts.values() if ea in v and eb in v
            and v[ea] is not None and v[eb] is not None]
    if not both:
        return None
    x = np.array([v[ea] for v in both])
    y = np.array([v[eb] for v in both])
    c = np.array([v["_c"] for v in both])
    fig, ax = plt.subplots(figsize=(5.5, 4.2))
    sc = ax.scatter(x, y, c=c, s=14, cmap="viridis")
    fig.colorbar(sc, ax=ax, label=colour)
    ax.set_xlabel(f"{ka} ({ea})")
    ax.set_ylabel(f"{kb} ({eb})")
    ax.set_title(f"trade-off: {len(both)} design points", fontsize=9)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def draw(spec, table, rows, out) -> list[Path]:
    out = Path(out)
    data = {c: table.column(c).to_pylist() for c in table.column_names}
    params = [p.name for p in spec.parameters]
    written = []
    for exp in spec.experiments:
        kp = [k for k in spec.kpis_of(exp) if k in data]
        if not kp:
            continue
        name = figure_name(spec, exp.key)
        est = [k for k in kp if any(r.experiment == exp.key and r.kpi == k and not r.note
                                    for r in rows)]
        if est:  # a tornado of NaN says nothing: sensitivity.md says why there is none
            written.append(tornado(rows, exp.key, est, out / f"tornado_{name}.png",
                                   spec.method))
        written.append(scatter(data, exp.key, params, kp, out / f"scatter_{name}.png"))
    if spec.tradeoff:
        (ea, ka), _ = spec.tradeoff  # colour by the parameter that matters most to the first
        rs = [r for r in rows if r.experiment == ea and r.kpi == ka
              and not math.isnan(r.importance)]
        top = max(rs, key=lambda r: r.importance).parameter if rs else None
        p = tradeoff(data, spec, out / "tradeoff.png", top)
        if p:
            written.append(p)
    return written
