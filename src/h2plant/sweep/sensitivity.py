"""Sensitivity of each KPI to each parameter, from the stored results.

Sobol' designs (Saltelli's ``A``, ``B``, ``AB_i`` blocks, :func:`h2plant.sweep.design.saltelli`):

* first-order index ``S_i = mean(f_B (f_ABi - f_A)) / V``: the estimator of Saltelli et al.
  (2010), "Variance based sensitivity analysis of model output", Comput. Phys. Commun. 181,
  Table 2 (b);
* total index ``ST_i = mean((f_A - f_ABi)^2) / (2 V)``: Jansen's (1999) estimator, the same
  paper's Table 2 (f);
* ``V`` the variance of ``f_A`` and ``f_B`` together; 95 % intervals by bootstrap over the
  ``N`` base samples (1000 resamples, fixed seed). A base sample whose ``A``, ``B`` or any
  ``AB_i`` run failed is left out of every index (``n`` says how many were used).

Other designs (grid, Latin hypercube): standardised regression coefficients
``SRC_i = b_i sd(x_i) / sd(y)`` of the least-squares fit ``y ~ b_0 + sum b_i x_i`` over the
successful runs, with its ``R^2``: ``SRC_i^2`` is the share of the variance explained by
parameter ``i`` when the model is near linear (``R^2`` close to 1) and the design uncorrelated.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

SOBOL_METHOD = "Sobol' indices: S1 Saltelli (2010), ST Jansen (1999)"
SRC_METHOD = "standardised regression coefficients (least squares)"


def sobol_indices(fA, fB, fAB, *, bootstrap: int = 1000, seed: int = 0) -> dict:
    """First-order and total Sobol' indices from Saltelli blocks.

    ``fA``, ``fB``: (N,) model values on ``A`` and ``B``; ``fAB``: (d, N) on each ``AB_i``.
    Returns ``S1``, ``ST`` (d,), their 95 % bootstrap intervals ``S1_ci``, ``ST_ci`` (d, 2)
    and the variance ``V``."""
    fA, fB, fAB = (np.asarray(a, float) for a in (fA, fB, fAB))
    fAB = np.atleast_2d(fAB)
    n = fA.size

    def est(idx):
        a, b, ab = fA[idx], fB[idx], fAB[:, idx]
        V = np.var(np.concatenate([a, b]))
        if not V > 0:
            return np.full(len(ab), np.nan), np.full(len(ab), np.nan), V
        s1 = np.mean(b * (ab - a), axis=1) / V
        st = 0.5 * np.mean((a - ab) ** 2, axis=1) / V
        return s1, st, V

    s1, st, V = est(np.arange(n))
    rng = np.random.default_rng(seed)
    boots = [est(rng.integers(0, n, n))[:2] for _ in range(bootstrap)] if n > 1 else []
    if boots:
        b1 = np.array([b[0] for b in boots])
        bt = np.array([b[1] for b in boots])
        ci1 = np.nanpercentile(b1, [2.5, 97.5], axis=0).T
        cit = np.nanpercentile(bt, [2.5, 97.5], axis=0).T
    else:
        ci1 = cit = np.full((len(s1), 2), np.nan)
    return {"S1": s1, "ST": st, "S1_ci": ci1, "ST_ci": cit, "V": float(V)}


def src(X, y) -> tuple[np.ndarray, float]:
    """Standardised regression coefficients (d,) of ``y`` (n,) on ``X`` (n, d), and R^2.
    A parameter that does not vary gets NaN."""
    X, y = np.asarray(X, float), np.asarray(y, float)
    sx, sy = X.std(axis=0), y.std()
    out = np.full(X.shape[1], np.nan)
    use = sx > 0
    if not sy > 0 or not use.any() or len(y) <= use.sum() + 1:
        return out, math.nan
    Z = (X[:, use] - X[:, use].mean(0)) / sx[use]
    A = np.c_[np.ones(len(y)), Z]
    coef, *_ = np.linalg.lstsq(A, (y - y.mean()) / sy, rcond=None)
    out[use] = coef[1:]
    resid = (y - y.mean()) / sy - A @ coef
    return out, float(1.0 - np.mean(resid**2))


@dataclass
class Row:
    experiment: str
    kpi: str
    parameter: str
    method: str
    n: int
    S1: float = math.nan
    S1_lo: float = math.nan
    S1_hi: float = math.nan
    ST: float = math.nan
    ST_lo: float = math.nan
    ST_hi: float = math.nan
    SRC: float = math.nan
    R2: float = math.nan
    note: str = ""  # why the indices are NaN (too few runs, a constant KPI), empty otherwise

    @property
    def importance(self) -> float:
        """What the tornado plot shows: ST for Sobol', |SRC| otherwise."""
        return self.ST if self.method == "sobol" else abs(self.SRC)


def analyse(spec, table) -> list[Row]:
    """Rows per (experiment, KPI, parameter) from the results table of ``spec``'s runs."""
    cols = table.column_names
    data = {c: table.column(c).to_pylist() for c in cols}
    names = [p.name for p in spec.parameters]
    out: list[Row] = []
    for exp in spec.experiments:
        idx = [k for k, e in enumerate(data["experiment"]) if e == exp.key]
        for kpi in spec.kpis_of(exp):
            if kpi not in data:
                continue

            def val(k, kpi=kpi):
                v = data[kpi][k]
                ok = data["status"][k] == "ok" and v is not None and math.isfinite(v)
                return v if ok else None

            if spec.method == "sobol":
                blocks: dict[str, dict[int, float]] = {}
                for k in idx:
                    blocks.setdefault(data["block"][k], {})[data["sample"][k]] = val(k)
                need = ["A", "B"] + [f"AB{i + 1}" for i in range(len(names))]
                samples = sorted(set.intersection(*[
                    {j for j, v in blocks.get(b, {}).items() if v is not None} for b in need]))
                if len(samples) < 2:
                    note = (f"too few complete base samples: {len(samples)} of "
                            f"{spec.samples} (A, B and every AB_i run successful); the "
                            "estimators need at least 2")
                    for p in names:
                        out.append(Row(exp.key, kpi, p, "sobol", len(samples), note=note))
                    continue
                fA = [blocks["A"][j] for j in samples]
                fB = [blocks["B"][j] for j in samples]
                fAB = [[blocks[f"AB{i + 1}"][j] for j in samples] for i in range(len(names))]
                r = sobol_indices(fA, fB, fAB, seed=spec.seed)
                note = "" if r["V"] > 0 else (f"the KPI does not vary over the "
                                              f"{2 * len(samples)} A and B runs")
                for i, p in enumerate(names):
                    out.append(Row(exp.key, kpi, p, "sobol", len(samples), r["S1"][i],
                                   *r["S1_ci"][i], r["ST"][i], *r["ST_ci"][i], note=note))
            else:
                good = [k for k in idx if val(k) is not None]
                X = np.array([[data[p][k] for p in names] for k in good], float).reshape(
                    len(good), len(names))
                y = np.array([val(k) for k in good], float)
                coef, r2 = src(X, y) if len(good) else (np.full(len(names), np.nan), math.nan)
                notes = _src_notes(X, y, names)
                for i, p in enumerate(names):
                    out.append(Row(exp.key, kpi, p, "src", len(good), SRC=coef[i], R2=r2,
                                   note=notes[i]))
    return out


def _src_notes(X, y, names) -> list[str]:
    """Why :func:`src` gives NaN for each parameter (as it decides), empty where it does not."""
    n, d = X.shape
    sx = X.std(axis=0) if n else np.zeros(d)
    varying = int((sx > 0).sum())
    if n <= varying + 1 or not varying:
        if n < d + 2:
            return [f"too few successful runs: {n}; the linear fit of {d} parameter(s) needs "
                    f"at least {d + 2}"] * d
        return [f"no parameter varies over the {n} successful runs"] * d
    if not y.std() > 0:
        return [f"the KPI does not vary over the {n} successful runs"] * d
    return ["" if sx[i] > 0 else f"{names[i]} does not vary over the {n} successful runs"
            for i in range(d)]


FIELDS = ["experiment", "kpi", "parameter", "method", "n", "S1", "S1_lo", "S1_hi", "ST",
          "ST_lo", "ST_hi", "SRC", "R2", "note"]


def _not_estimated(rows: list[Row]) -> list[str]:
    """Markdown lines saying which indices could not be estimated and why (one per KPI when
    every parameter shares the reason)."""
    groups: dict[tuple, list[Row]] = {}
    for r in rows:
        if r.note:
            groups.setdefault((r.experiment, r.kpi), []).append(r)
    lines = []
    for (exp, kpi), rs in groups.items():
        every = len({r.note for r in rs}) == 1 and len(rs) == len(
            [r for r in rows if (r.experiment, r.kpi) == (exp, kpi)])
        if every:
            lines.append(f"- {exp}, {kpi}: {rs[0].note}.")
        else:
            lines += [f"- {exp}, {kpi}, {r.parameter}: {r.note}." for r in rs]
    return lines


def write(rows: list[Row], spec, out, header: str = "") -> list[Path]:
    """``sensitivity.csv`` (every row, NaN where not estimated, with the reason in ``note``) and
    ``sensitivity.md`` (the estimated rows; the others listed with the reason)."""
    out = Path(out)
    p_csv, p_md = out / "sensitivity.csv", out / "sensitivity.md"
    with open(p_csv, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(FIELDS)
        for r in rows:
            w.writerow([getattr(r, f) if not isinstance(getattr(r, f), float)
                        else f"{getattr(r, f):.6g}" for f in FIELDS])
    sobol = spec.method == "sobol"
    lines = [f"# Sensitivity: {spec.title}", ""]
    if header:
        lines += [header, ""]
    lines += [f"Design: {spec.method}, {spec.n_points} points x {len(spec.experiments)} "
              f"experiment(s); method: {SOBOL_METHOD if sobol else SRC_METHOD}.", ""]
    shown = [r for r in rows if not r.note]
    if shown and sobol:
        lines += ["| experiment | KPI | parameter | S1 [95 % CI] | ST [95 % CI] | n |",
                  "|---|---|---|---|---|---|"]
        for r in shown:
            lines.append(f"| {r.experiment} | {r.kpi} | {r.parameter} | {r.S1:.3f} "
                         f"[{r.S1_lo:.3f}, {r.S1_hi:.3f}] | {r.ST:.3f} [{r.ST_lo:.3f}, "
                         f"{r.ST_hi:.3f}] | {r.n} |")
    elif shown:
        lines += ["| experiment | KPI | parameter | SRC | R² of the linear fit | n |",
                  "|---|---|---|---|---|---|"]
        for r in shown:
            lines.append(f"| {r.experiment} | {r.kpi} | {r.parameter} | {r.SRC:+.3f} | "
                         f"{r.R2:.3f} | {r.n} |")
    missing = _not_estimated(rows)
    if missing:
        lines += [*([""] if shown else []),
                  "Not estimated (run more design points, or see the failed runs in "
                  "results.csv):" if shown else "No index could be estimated:", "", *missing]
    p_md.write_text("\n".join(lines) + "\n")
    return [p_csv, p_md]
