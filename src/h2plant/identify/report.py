"""What a team reads: ``estimates.csv``, ``correlation.csv``, ``identifiability.csv``,
``fitted.toml``, ``traces/<test>.csv``, ``report.md`` (a fit) or ``design.csv`` and
``design.md`` (an experiment design), and the figures (:mod:`.figures`)."""

from __future__ import annotations

import csv
import math
import os
from datetime import datetime
from pathlib import Path

import numpy as np

from .driver import CONFIRM_RTOL
from .fitted import write_fitted


def _g(x, digits=4) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "" if x is None or math.isnan(x) else ("inf" if x > 0 else "-inf")
    return f"{x:.{digits}g}"


def _pct(x) -> str:
    return "" if x is None or not math.isfinite(x) else f"{100 * x:.3g} %"


def _table(header, rows) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return out


def _write_csv(path: Path, header, rows) -> Path:
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        w.writerows(rows)
    return path


def _lag1(x: np.ndarray) -> float:
    x = x - x.mean()
    d = float(x @ x)
    return float(x[:-1] @ x[1:]) / d if d > 0 else math.nan


def residual_table(problem, r) -> list[dict]:
    """Per (test, output): RMS residual over sigma, RMS residual [SI], lag-1 correlation."""
    out = []
    for b in problem.blocks:
        seg = r[b.start:b.stop]
        out.append({"test": problem.measurements[b.test].name, "output": b.output,
                    "sigma": b.sigma, "rms_over_sigma": float(np.sqrt(np.mean(seg ** 2))),
                    "rms": float(np.sqrt(np.mean(seg ** 2)) * b.sigma),
                    "lag1": _lag1(seg), "n": int(seg.size)})
    return out


def write_estimates(out: Path, unc, scaling, *, design=False) -> Path:
    rows = []
    for i, n in enumerate(unc.names):
        rows.append([n, repr(float(unc.estimate[i])), _g(unc.std_error[i], 6),
                     repr(float(unc.ci_low[i])), repr(float(unc.ci_high[i])),
                     _g(unc.rel_std_error[i], 4), unc.status[i], unc.verdict[i]])
    name = "design.csv" if design else "estimates.csv"
    head = (["parameter", "value", "expected_std_error", "ci_low", "ci_high",
             "rel_std_error", "status", "verdict"] if design else
            ["parameter", "estimate", "std_error", "ci_low", "ci_high", "rel_std_error",
             "status", "verdict"])
    return _write_csv(out / name, head, rows)


def write_correlation(out: Path, unc) -> Path:
    rows = [[n] + [_g(c, 4) for c in unc.corr[i]] for i, n in enumerate(unc.names)]
    return _write_csv(out / "correlation.csv", ["parameter", *unc.names], rows)


def write_identifiability(out: Path, unc) -> Path:
    rows = []
    for k in range(len(unc.singular)):
        rows.append([k + 1, _g(unc.singular[k], 6), _g(unc.combo_rel_error[k], 4),
                     "yes" if unc.combo_rel_error[k] <= unc.max_rel_error and not any(
                         c.at_floor and c.singular_value == unc.singular[k] for c in unc.weak)
                     else "no"]
                    + [_g(v, 4) for v in unc.vectors[:, k]])
    return _write_csv(out / "identifiability.csv",
                      ["k", "singular_value", "rel_std_error", "identified",
                       *[f"v_{n}" for n in unc.names]], rows)


def write_traces(out: Path, prep, an) -> list[Path]:
    folder = out / "traces"
    folder.mkdir(exist_ok=True)
    paths = []
    for ti, m in enumerate(prep.measurements):
        names, y = an.traces[ti]
        cols = {}
        for o in m.outputs:
            cols[f"{o}_measured"] = m.outputs[o]
            cols[f"{o}_fitted"] = y[:, names.index(o)]
        arr = np.column_stack([m.time] + list(cols.values()))
        p = folder / f"{m.name}.csv"
        np.savetxt(p, arr, delimiter=",", fmt="%.10g", header=",".join(["time", *cols]),
                   comments="")
        paths.append(p)
    return paths


def _command(prep, out, design) -> str:
    return (f"h2plant identify {'--design ' if design else ''}{prep.spec.file} "
            f"--out {out}")


def _load() -> str:
    try:
        a, b, c = os.getloadavg()
        return f"load average {a:.2f} / {b:.2f} / {c:.2f} (1 / 5 / 15 min)"
    except OSError:  # pragma: no cover
        return "load average unknown"


def _identifiability_lines(prep, an) -> list[str]:
    unc = an.unc
    names = unc.names
    floor = ("" if unc.noise_floor is None else
             " and sigma_k is above 3 x the Jacobian's noise floor along v_k (the "
             "integration error of the runs over the finite-difference steps: a singular value "
             "near it may be mostly noise)")
    L = ["Singular values of the Jacobian with every column scaled by its parameter's "
         "magnitude (`d r / d ln p`); the combination along each right singular vector is "
         f"known to the relative standard error s / sigma_k (identified when that is at most "
         f"{_pct(unc.max_rel_error)}, `[fit] max_rel_error`{floor}).", ""]
    rows = []
    for k in range(len(unc.singular)):
        v = unc.vectors[:, k]
        order = np.argsort(-np.abs(v))
        direction = " ".join(f"{v[i]:+.2f} ln {names[i]}" for i in order if abs(v[i]) >= 0.1)
        ok = unc.combo_rel_error[k] <= unc.max_rel_error and not any(
            c.at_floor and c.singular_value == unc.singular[k] for c in unc.weak)
        rows.append([k + 1, _g(unc.singular[k], 4),
                     "" if unc.noise_floor is None else _g(unc.noise_floor[k], 3),
                     _pct(unc.combo_rel_error[k]), "yes" if ok else "**no**", direction])
    L += _table(["k", "sigma_k", "noise floor", "s / sigma_k", "identified", "direction"], rows)
    L += ["", "Per parameter:", ""]
    L += [f"- `{n}`: {unc.verdict[i]}" for i, n in enumerate(names)]
    if not unc.weak:
        L += ["", "Every parameter is identified by the given signals."]
        return L
    L += ["", "### Not identified, and what would identify it", ""]
    for k, c in enumerate(unc.weak):
        mem = ", ".join(f"`{names[i]}`" for i in c.members)
        L.append(f"**Combination {k + 1}** ({c.describe(names)}): the given signals cannot "
                 f"separate {mem}; along this direction the data fix the parameters only to "
                 f"{_pct(c.rel_std_error)}" + (f"; only `{c.determined}` is determined."
                                               if c.determined else "."))
        L.append("")
        if an.sensors and not an.sensors[k]:
            L.append("No other output of the FMU adds information on it above the "
                     "finite-difference noise floor, confirmed at the check tolerance.")
            L.append("")
        checks = an.sensor_checks[k] if k < len(an.sensor_checks) else {}
        if an.sensors and an.sensors[k]:
            conf = ""
            if an.check_rtol is not None and an.sensor_step is not None:
                conf = (f"; each confirmed by a directional difference at rtol "
                        f"{an.check_rtol:g}, step {an.sensor_step:.3g}, which its "
                        "sensitivity matches to within "
                        f"{100 * max(checks[x[0]] for x in an.sensors[k]):.2g} %")
            L.append("Adding one more sensor to the same tests (relative standard error of "
                     "this combination with it; noise as stated, or assumed where marked"
                     f"{conf}):")
            L.append("")
            for name, rel, sd, assumed in an.sensors[k]:
                L.append(f"- `{name}` at {sd}{' (assumed)' if assumed else ''}: "
                         f"{_pct(rel)}" + (" - identifies it" if rel <= unc.max_rel_error
                                           else ""))
            L.append("")
        named = {x[0] for x in an.sensors[k]} if an.sensors else set()
        refused = sorted((m, n) for n, m in checks.items()
                         if n not in named and m > CONFIRM_RTOL)
        if refused:
            L.append(f"Not named: {len(refused)} output(s) whose apparent sensitivity along "
                     f"it was not confirmed at rtol {an.check_rtol:g} (integration noise; "
                     "mismatch " + ", ".join(f"`{n}` {_pct(m)}" for m, n in refused[:5])
                     + (", ..." if len(refused) > 5 else "") + ").")
            L.append("")
        if an.candidates and an.candidates[k]:
            L.append("Adding one more 4-poster test (expected relative standard error of "
                     "this combination at the stated noise):")
            L.append("")
            for label, rel in an.candidates[k]:
                L.append(f"- {label}: " + (_pct(rel) if math.isfinite(rel) else
                                           "no information on it above the Jacobian's "
                                           "noise floor")
                         + (" - identifies it" if rel <= unc.max_rel_error else ""))
            L.append("")
        best = min([x[1] for x in (an.sensors[k] if an.sensors else [])] +
                   [x[1] for x in (an.candidates[k] if an.candidates else [])] + [math.inf])
        if not best <= unc.max_rel_error:
            hint = ""
            if "accumulator.p0" in [names[i] for i in c.members]:
                hint = (" (for `accumulator.p0`: a test that takes an accumulator's pressure "
                        "below its precharge, where the gas reaches its stop; above it the "
                        "gas acts only through p0 V0^gamma)")
            L.append("None of these brings it below the threshold: in tests of this kind "
                     "the model lets these parameters act only through that combination. "
                     "Hold one of them (`[hold]`) at a value from another source, or plan a "
                     f"test that exercises what separates them{hint}.")
            L.append("")
    return L


def write_report(out: Path, outcome, problem, *, figures=()) -> Path:
    """``report.md`` of a fit."""
    prep, an, best = outcome.prep, outcome.analysis, outcome.best
    spec, unc = prep.spec, an.unc
    L = [f"# Identification: {spec.title}", ""]
    L += [f"Written by `{_command(prep, out, False)}` on "
          f"{datetime.now().isoformat(timespec='seconds')}; FMU {spec.variant} "
          f"(`{prep.fmu.name}`, GUID {prep.md.guid}); {_load()} at the end.", ""]
    L += ["## Result", ""]
    conv = ("converged" if outcome.converged else "**did not converge**")
    L.append(f"- The fit {conv}: {outcome.message}.")
    lo, hi = 1 - 2 * unc.noise_spread, 1 + 2 * unc.noise_spread
    s2 = unc.s2
    if lo <= s2 <= hi:
        nv = "consistent with the stated noise levels"
    elif s2 > hi:
        nv = ("**above**: the residuals are larger than the stated noise (model error, or the "
              f"noise is understated); the intervals below are scaled by s = {math.sqrt(s2):.4g}")
    else:
        nv = ("**below**: the residuals are smaller than the stated noise (the noise is "
              f"overstated); the intervals below are scaled by s = {math.sqrt(s2):.4g}")
    L.append(f"- chi2 = {unc.chi2:.6g} over {unc.dof} degrees of freedom ("
             f"{problem.n_residuals} residuals, {int((an.active == 0).sum())} free "
             f"parameters): **chi2/dof = {s2:.5f}**; under the stated noise it would lie in "
             f"[{lo:.4f}, {hi:.4f}] (2 standard deviations, sqrt(2/dof) = "
             f"{unc.noise_spread:.2g}): {nv}.")
    if an.remaining is not None:
        L.append(f"- Convergence: the Gauss-Newton step still open at the final point is at "
                 f"most {np.max(np.abs(an.remaining)):.3g} standard errors.")
    L.append("")
    L += ["## Estimates", "",
          f"From the weighted Jacobian at the optimum (central differences), "
          f"Cov = s^2 (J^T J)^-1; {int(100 * unc.confidence)} % intervals (Student t, "
          f"{unc.dof} dof; symmetric in ln p for log-scaled parameters). Also in "
          "`estimates.csv`; the values in `fitted.toml`.", ""]
    rows = []
    for i, n in enumerate(unc.names):
        p = spec.parameters[i]
        rows.append([f"`{n}`", _g(p.start, 6), _g(unc.estimate[i], 6),
                     _g(unc.std_error[i], 3), _pct(unc.rel_std_error[i]),
                     f"{_g(unc.ci_low[i], 6)} .. {_g(unc.ci_high[i], 6)}",
                     f"{_g(p.low, 4)} .. {_g(p.high, 4)}{' (log)' if p.scale == 'log' else ''}",
                     unc.status[i]])
    L += _table(["parameter", "start", "estimate", "std error", "relative",
                 f"{int(100 * unc.confidence)} % interval", "bounds", "status"], rows)
    if spec.hold:
        L += ["", "Held (not estimated): " + ", ".join(f"`{k}` = {v:g}"
                                                      for k, v in spec.hold.items()) + "."]
    L += ["", "## Residuals against the noise", "",
          "RMS of (fitted - measured) / sigma per test and output (1 when the model fits to "
          "the stated noise), and the residual's lag-1 autocorrelation (0 for white noise; "
          "its spread is about 1/sqrt(n)). Correlated residuals mean model error the "
          "intervals do not cover.", ""]
    rt = residual_table(problem, an.r)
    L += _table(["test", "output", "sigma", "RMS residual", "RMS / sigma", "lag-1 corr."],
                [[x["test"], f"`{x['output']}`", _g(x["sigma"], 3), _g(x["rms"], 4),
                  f"{x['rms_over_sigma']:.4f}", f"{x['lag1']:+.3f}"] for x in rt])
    for m in prep.measurements:
        if m.unused:
            L += ["", f"{m.name}: columns not fitted (not in [outputs]): "
                  + ", ".join(f"`{u}`" for u in m.unused) + "."]
    L += ["", "## Correlation", ""]
    L += _table(["", *[f"`{n}`" for n in unc.names]],
                [[f"`{n}`", *[_g(c, 3) for c in unc.corr[i]]] for i, n in enumerate(unc.names)])
    n = len(unc.names)
    if n > 1:
        off = [(abs(unc.corr[i, j]), i, j) for i in range(n) for j in range(i + 1, n)
               if math.isfinite(unc.corr[i, j])]
        if off:
            c, i, j = max(off)
            L += ["", f"Largest |correlation|: {c:.3f} (`{unc.names[i]}`, `{unc.names[j]}`)."]
    L += ["", "## Identifiability", ""]
    L += _identifiability_lines(prep, an)
    L += ["", "## Solver settings: do they bias the estimate?", ""]
    sv = spec.solver
    L.append(f"The fit ran the FMU at rtol = {sv.rtol:g}, atol = {sv.atol:g}"
             + (f", solver = {sv.method}" if sv.method is not None else ", its default solver")
             + f", communication step {prep.tests[0].t[1] - prep.tests[0].t[0]:.6g} s ("
             + ("[solver] communication_step" if sv.communication_step else
                "the data's sample step")
             + f"), inputs {sv.inputs} between samples.")
    if an.bias is not None:
        L.append(f"One run per test at rtol = {an.check_rtol:g} at the optimum gives the "
                 "integration error of the fit's runs, and the Gauss-Newton step it would "
                 "cause, in standard errors (the optimum a fit at the tight tolerance would "
                 "find, to first order):")
        L.append("")
        L += _table(["parameter", "bias / std error", "FD step", "one-sided asymmetry",
                     "FD difference / integration error"],
                    [[f"`{nm}`", f"{an.bias[i]:+.3g}", _g(an.jac.steps[i], 3),
                      _g(an.asymmetry[i], 2), _g(an.fd_ratio[i], 3)]
                     for i, nm in enumerate(unc.names)])
        worst = float(np.max(np.abs(an.bias)))
        L.append("")
        L.append(f"Largest solver bias: {worst:.3g} standard errors: "
                 + ("negligible against the estimate's own uncertainty." if worst < 0.1 else
                    "small against the estimate's uncertainty." if worst < 0.5 else
                    "**not negligible: tighten [solver] rtol**."))
        L.append("Integration error, RMS over sigma per output: "
                 + ", ".join(f"`{k}` {v:.2g}" for k, v in an.integration_error.items()) + ".")
        fdmin = float(np.min(an.fd_ratio))
        L.append(f"Finite differences at the optimum: central, relative step {an.h:g} cut by 4 "
                 "where the one-sided differences of a column disagree by more than 5 % "
                 "(nonlinear over the step; fit iterations: "
                 f"{spec.fit.jacobian}); the smallest ratio of a difference to twice the "
                 f"integration error is {fdmin:.3g}, so the Jacobian's integration-noise error "
                 f"is below {_pct(1 / fdmin) if fdmin > 0 else 'inf'}"
                 + (" (**too noisy: raise [fit] fd_step or tighten rtol**)." if fdmin < 10
                    else "."))
    if len(outcome.starts) > 1:
        L += ["", "## Starts", "",
              f"{len(outcome.starts)} starts: the spec's start and a Latin hypercube over the "
              f"bounds (seed {spec.fit.seed}). The best is used.", ""]
        rows = []
        for s in outcome.starts:
            est = (" ".join(_g(v, 5) for v in prep.scaling.params(s.theta))
                   if s.theta is not None else "")
            rows.append([s.index + 1, " ".join(_g(v, 4) for v in prep.scaling.params(s.theta0)),
                         _g(s.chi2, 8), s.nfev, s.njev, est,
                         ("**best** " if s is best else "") + s.message[:120]])
        L += _table(["start", "from", "chi2", "evaluations", "Jacobians", "to", "status"], rows)
        ok = [s for s in outcome.starts if s.theta is not None]
        far = [s for s in ok if s.chi2 > best.chi2 + 1.0]
        if far:
            L += ["", f"{len(far)} start(s) ended at a higher chi2 (by more than 1): local "
                  "minima or unfinished starts (see their status)."]
    L += ["", "## Cost", ""]
    runs = outcome.runs
    nt = len(prep.tests)
    L.append(f"Wall time {outcome.wall:.1f} s on {outcome.where}. FMU runs: "
             + ", ".join(f"{k} {v}" for k, v in runs.items())
             + f" ({sum(runs.values())} in all, {nt} test(s) of "
             + ", ".join(f"{t.duration:g} s" for t in prep.tests) + "). Best start: "
             f"{best.nfev} residual evaluations, {best.njev} Jacobians.")
    share = outcome.run_seconds / max(outcome.wall * outcome.slots, 1e-9)
    L.append(f"The runs took {outcome.run_seconds:.1f} s of worker time: "
             f"{100 * share:.0f} % of wall time x {outcome.slots} slot(s); the rest is "
             "the optimiser, data transfer and idle workers. Times depend on the machine "
             "and its load (above).")
    if figures:
        L += ["", "## Figures", ""]
        L += [f"![{Path(f).stem}]({Path(f).name})" for f in figures]
    L += ["", "## Files", "",
          "`estimates.csv` (parameter, estimate, std_error, ci_low, ci_high, ...), "
          "`correlation.csv`, `identifiability.csv`, `fitted.toml` (for `--params FILE`), "
          "`traces/<test>.csv` (measured and fitted outputs), the figures."]
    path = out / "report.md"
    path.write_text("\n".join(L) + "\n")
    return path


def write_fitted_toml(out: Path, outcome) -> Path:
    prep, an = outcome.prep, outcome.analysis
    unc = an.unc
    header = [f"written by h2plant identify on {datetime.now().isoformat(timespec='seconds')}",
              f"spec: {prep.spec.file}; variant {prep.spec.variant} (GUID {prep.md.guid})",
              f"chi2/dof = {unc.s2:.6g} ({unc.dof} degrees of freedom); "
              + ("converged" if outcome.converged else "NOT converged")
              + f"; {int(100 * unc.confidence)} % intervals in estimates.csv"]
    comments = {}
    for i, n in enumerate(unc.names):
        if math.isfinite(unc.std_error[i]):
            comments[n] = (f"+- {_pct(unc.rel_std_error[i])} ({int(100 * unc.confidence)} %: "
                           f"{unc.ci_low[i]:.6g} .. {unc.ci_high[i]:.6g})")
        else:
            comments[n] = unc.status[i]
    return write_fitted(out / "fitted.toml", dict(zip(unc.names, map(float, unc.estimate))),
                        header=header, comments=comments, held=prep.spec.hold)


def write_design(out: Path, outcome, problem, *, figures=()) -> Path:
    """``design.md`` of an experiment design."""
    prep, an = outcome.prep, outcome.analysis
    spec, unc = prep.spec, an.unc
    L = [f"# Experiment design: {spec.title}", ""]
    L += [f"Written by `{_command(prep, out, True)}` on "
          f"{datetime.now().isoformat(timespec='seconds')}; FMU {spec.variant} "
          f"(GUID {prep.md.guid}).", ""]
    L += ["The standard errors a fit of these planned tests would give, at the parameters' "
          "start values and the stated noise (Cov = (J^T J)^-1 of the Jacobian weighted by "
          "1/sigma; no data needed). Planned tests: "
          + ", ".join(f"{m.name} ({m.duration:g} s, inputs "
                      + (", ".join(m.inputs) if m.inputs else "FMU defaults") + ")"
                      for m in prep.measurements) + "; measured outputs and noise: "
          + ", ".join(f"`{o}` {s:g}" for o, s in spec.outputs.items()) + ".", ""]
    rows = []
    for i, n in enumerate(unc.names):
        rows.append([f"`{n}`", _g(unc.estimate[i], 6), _g(unc.std_error[i], 3),
                     _pct(unc.rel_std_error[i]),
                     f"{_g(unc.ci_low[i], 6)} .. {_g(unc.ci_high[i], 6)}",
                     *([_pct(an.per_test[t][i] / abs(unc.estimate[i]))
                        for t in range(len(prep.tests))] if len(prep.tests) > 1 else []),
                     unc.verdict[i]])
    extra = [f"{m.name} alone" for m in prep.measurements] if len(prep.tests) > 1 else []
    L += _table(["parameter", "at", "expected std error", "relative",
                 f"expected {int(100 * unc.confidence)} % interval", *extra, "verdict"], rows)
    L += ["", "## Correlation", ""]
    L += _table(["", *[f"`{n}`" for n in unc.names]],
                [[f"`{n}`", *[_g(c, 3) for c in unc.corr[i]]] for i, n in enumerate(unc.names)])
    L += ["", "## Identifiability", ""]
    L += _identifiability_lines(prep, an)
    L += ["", "## Cost", "",
          f"Wall time {outcome.wall:.1f} s on {outcome.where}; FMU runs: "
          + ", ".join(f"{k} {v}" for k, v in outcome.runs.items()) + f"; {_load()}."]
    if figures:
        L += ["", "## Figures", ""]
        L += [f"![{Path(f).stem}]({Path(f).name})" for f in figures]
    path = out / "design.md"
    path.write_text("\n".join(L) + "\n")
    return path
