"""The numbers behind the paper's claims, measured on the experiment results.

Two steps, so that a claims table can be recomputed from a few committed numbers:
:func:`measures` reduces the results to the numbers the claims need (a JSON-able dict that
``h2plant paper`` writes to ``DIR/measures.json``), and :func:`judge` turns them into rows
``(claim, measured, verdict, why)``; :func:`summary_markdown` writes those as the table of
``DIR/summary.md`` and of docs/paper.md. Every claim is checked as strongly as the paper
states it; one the model misses is "no", with the reason (``why``), never a weaker claim that
passes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .runner import RunResult

H2_CURRENTS = ("H2_0.3A", "H2_0.6A", "H2_1.0A", "H2_1.6A")  # the paper's cases


@dataclass
class Check:
    """One claim: what was measured and whether it holds (None: not judged, cases missing);
    ``why``: for a claim that fails, why the model misses it and what would change that."""

    claim: str
    measured: str
    ok: bool | None
    why: str = ""

    def __post_init__(self):
        if self.ok is not None:  # a numpy bool is not ``True``
            self.ok = bool(self.ok)


def _by(results, experiment):
    return {r.case: r for r in results if r.experiment == experiment}


def _h2(cases) -> list[str]:
    """The H2 case names among ``cases``, by current."""
    from .spec import parse_case

    h2 = [c for c in cases if c.startswith("H2_")]
    return sorted(h2, key=lambda c: parse_case(c).current)


def _case_key(case: str):
    """Sort key of case names: the H2 cases by current, then the reference cars by name."""
    from .spec import parse_case

    try:
        c = parse_case(case)
    except ValueError:
        return (2, 0.0, case)
    return (0, c.current, case) if c.suspension == "h2" else (1, 0.0, case)


def _ordered(d: dict) -> dict:
    """``d`` keyed by case names, in :func:`_case_key` order: the rows read the same whether
    judged on fresh results (in the order runs finished) or on measures.json (keys sorted)."""
    return {k: d[k] for k in sorted(d, key=_case_key)}


def _lacking(ran, needed=(), h2: int = 0) -> str:
    """What of ``needed`` cases (and ``h2`` H2 currents) is not in ``ran``."""
    parts = [c for c in needed if c not in ran]
    have = len(_h2(ran))
    if have < h2:
        parts.append("an H2 case" if h2 == 1 else f"{h2 - have} more H2 current(s)")
    return " and ".join(parts)


def _runs_of(cases) -> str:
    return f"the run{'s' if len(cases) > 1 else ''} of {', '.join(cases)}"


def _missing(claim: str, ran, needed=(), h2: int = 0, failed=(), note: str = "") -> Check:
    """A claim not judged: it needs the ``needed`` cases and ``h2`` H2 currents, and ``ran``
    lacks some. Said as "which did not run", or naming the runs of them that failed
    (``failed``: the case names of the experiment's failed runs)."""
    need = _lacking(ran, needed, h2) + note
    lost = [c for c in failed if c not in ran and (c in needed or (h2 and c.startswith("H2_")))]
    if lost:
        return Check(claim, f"not judged: needs {need}; {_runs_of(lost)} failed", None)
    return Check(claim, f"not judged: needs {need}, which did not run", None)


def _failed_of(m: dict, experiment: str) -> list[str]:
    """The case names of ``experiment``'s failed runs in the measures ``m``."""
    return list(m.get("failed", {}).get(experiment, []))


def _span(values, fmt: str = ".4f", unit: str = "") -> str:
    """``"0.0126-0.0130 rad"``, or one value if they agree to the shown digits."""
    values = list(values)
    lo, hi = format(min(values), fmt), format(max(values), fmt)
    text = lo if lo == hi else f"{lo}-{hi}"
    return f"{text} {unit}".rstrip()


def _currents(h2: list[str]) -> str:
    return f"the {'four' if len(h2) == 4 else len(h2)} H2 currents"


def periodic_amplitude(r: RunResult, name: str, frequency: float, periods: int = 1) -> float:
    """Half peak-to-peak of ``name`` over the last ``periods`` periods (the settled response)."""
    t = r.t
    mask = t >= t[-1] - periods / frequency - 1e-12
    y = r[name][mask]
    return 0.5 * float(y.max() - y.min())


def wrap_amplitudes(results) -> dict[float, dict[str, float]]:
    """Roll amplitude [rad] per wrap frequency [Hz] and case."""
    out = {}
    for r in results:
        if r.experiment.startswith("wrap_") and r.experiment.endswith("Hz"):
            f = float(r.experiment[5:-2])
            out.setdefault(f, {})[r.case] = periodic_amplitude(r, "roll", f)
    return dict(sorted(out.items()))


#: Why the model misses a wrap claim, and what would change it.
WHY_WRAP = (
    "likely (not established by a parameter study): in wrap the ARB car's body rolls only by "
    "the front/rear imbalance of its roll stiffness (its bars' split, model/vehicle/), small at "
    "every frequency, while the H2 car's roll at the higher frequencies comes from the "
    "circuit's damping forces, which grow with the cylinder speeds and are not balanced front "
    "to rear. A front/rear-balanced circuit (cylinder areas and valve data: not published for "
    "the H2 system, assumed in model/hydraulics/) or the paper's more front-biased reference "
    "car would change it"
)


def _wrap_measures(results) -> dict:
    return {f"{f:g}": a for f, a in wrap_amplitudes(results).items()}


def _wrap_key(experiment: str) -> str | None:
    """``"wrap_1Hz"`` -> ``"1"`` (the key of the wrap measures), None for another one."""
    if experiment.startswith("wrap_") and experiment.endswith("Hz"):
        try:
            return f"{float(experiment[5:-2]):g}"
        except ValueError:
            return None
    return None


def _judge_wrap(m: dict, failed: dict | None = None) -> list[Check]:
    """``m``: roll amplitudes by frequency key and case; ``failed``: experiment -> the case
    names of its failed runs."""
    rows = []
    for key in sorted(m, key=float):
        a = m[key]
        claim = f"wrap {key} Hz: H2 rolls less than the reference car with ARB at every current"
        h2 = {c: a[c] for c in _h2(a)}
        if "Ref_ARB" not in a or not h2:
            lost = [c for e, cs in (failed or {}).items() if _wrap_key(e) == key for c in cs]
            rows.append(_missing(claim, a, ["Ref_ARB"], 1, lost))
            continue
        worse = [c[3:] for c, v in h2.items() if not v < a["Ref_ARB"]]
        rows.append(
            Check(
                claim,
                "roll amplitude "
                + ", ".join(f"{c[3:]} {v * 1e3:.3f}" for c, v in h2.items())
                + f" vs Ref ARB {a['Ref_ARB'] * 1e3:.3f} mrad"
                + (f"; H2 rolls more at {', '.join(worse)}" if worse else ""),
                not worse,
                WHY_WRAP if worse else "",
            )
        )
    return rows


def check_wrap(results) -> list[Check]:
    """One row per wrap frequency that ran (the paper: 1, 5, 10 and 20 Hz)."""
    return _judge_wrap(_wrap_measures(results))


def steady(r: RunResult, name: str, window: float = 1.0) -> float:
    """Mean of ``name`` over the last ``window`` seconds."""
    return float(np.mean(r[name][r.t >= r.t[-1] - window]))


def path_radius(r: RunResult, window: float = 2.0) -> float:
    """Radius [m] of the circle fitted (algebraic least squares) to the last ``window`` s of
    the CoG path."""
    m = r.t >= r.t[-1] - window
    x, y = r["x_body"][m], r["y_body"][m]
    A = np.c_[2 * x, 2 * y, np.ones_like(x)]
    cx, cy, c0 = np.linalg.lstsq(A, x**2 + y**2, rcond=None)[0]
    return float(np.sqrt(c0 + cx**2 + cy**2))


TRANSIENT_MIN = 0.05  # [1] "the currents differ in the transient": by >= 5 % of the steady roll
WHY_TRANSIENT = (
    "likely: the steering ramp (our assumption, model/scenarios/curving.toml; the paper does not "
    "give its ramp) moves the cylinders slowly (largest stroke speed {speed}), where the CES "
    "valves' force changes little with the current, and the roll is held by the accumulator "
    "gas rather than by damping. A faster steering input, or valve data with more authority "
    "at low flow (not published), would make the currents differ more"
)


def _curving_measures(results) -> dict:
    m: dict = {}
    R5 = _by(results, "curving_5deg")
    if R5:
        names = _h2(R5)
        c5: dict = {"roll": {c: steady(r, "roll") for c, r in R5.items()}}
        if len(names) > 1:
            stack = np.array([R5[c]["roll"] for c in names])
            c5["transient_diff"] = float((stack.max(0) - stack.min(0)).max())
            speeds = [float(np.abs(R5[c][f"stroke_vel_{k}"]).max()) for c in names
                      for k in ("fl", "fr", "rl", "rr") if f"stroke_vel_{k}" in R5[c].names]
            if speeds:
                c5["stroke_speed"] = max(speeds)
        c5["ay"] = {}
        for c in [c for c in ("Ref_ARB", "H2_1.0A") if c in R5] or list(R5)[:1]:
            r = R5[c]
            c5["ay"][c] = [steady(r, "ay_body"), steady(r, "vx"), path_radius(r)]
        m["curving_5deg"] = c5
    R15 = _by(results, "curving_15deg")
    if R15:
        m["curving_15deg"] = {"understeer": {c: steady(r, "understeer") for c, r in R15.items()}}
    return m


def _judge_curving(m: dict) -> list[Check]:
    rows = []
    c5 = m.get("curving_5deg")
    lost5 = _failed_of(m, "curving_5deg")
    if c5:
        roll = c5["roll"]
        names = _h2(roll)
        h2 = [roll[c] for c in names]
        claim = "curving 5 deg: steady roll ordered car without ARB > car with ARB > H2"
        if {"Ref_ARB", "Ref_noARB"} <= set(roll) and h2:
            rows.append(
                Check(
                    claim,
                    f"noARB {roll['Ref_noARB']:.4f}, ARB {roll['Ref_ARB']:.4f}, H2 "
                    + _span(h2, ".4f", "rad"),
                    roll["Ref_noARB"] > roll["Ref_ARB"] > max(h2),
                )
            )
        else:
            rows.append(_missing(claim, roll, ["Ref_noARB", "Ref_ARB"], 1, lost5))
        if len(h2) > 1:
            spread = (max(h2) - min(h2)) / np.mean(h2)
            rows.append(
                Check(
                    f"curving 5 deg: {_currents(names)} reach the same steady roll (5 %)",
                    f"spread {100 * spread:.2f} %",
                    spread < 0.05,
                )
            )
            # transient: largest difference of the H2 roll curves, against the steady roll
            diff = c5["transient_diff"]
            rel = diff / float(np.mean(h2))
            ok = rel >= TRANSIENT_MIN
            speed = c5.get("stroke_speed")
            rows.append(
                Check(
                    f"curving 5 deg: H2 currents differ in the transient (by at least "
                    f"{100 * TRANSIENT_MIN:.0f} % of the steady roll)",
                    f"largest roll difference between currents {diff * 1e3:.3f} mrad "
                    f"({100 * rel:.1f} % of steady roll)",
                    ok,
                    "" if ok else WHY_TRANSIENT.format(
                        speed="not recorded" if speed is None else f"{speed * 1e3:.0f} mm/s"),
                )
            )
        else:
            for claim in ("curving 5 deg: the H2 currents reach the same steady roll (5 %)",
                          "curving 5 deg: H2 currents differ in the transient (by at least "
                          f"{100 * TRANSIENT_MIN:.0f} % of the steady roll)"):
                rows.append(_missing(claim, roll, (), 2, lost5))
        claim = "curving 5 deg: steady roll of the car without ARB in 0.015-0.035 rad"
        if "Ref_noARB" in roll:
            rn = roll["Ref_noARB"]
            rows.append(Check(claim, f"{rn:.4f} rad", 0.015 <= rn <= 0.035))
        else:
            rows.append(_missing(claim, roll, ["Ref_noARB"], 0, lost5))
        for c, (ay, v, R) in _ordered(c5["ay"]).items():
            rows.append(
                Check(
                    f"curving 5 deg ({c}): steady lateral acceleration = v^2/R",
                    f"ay {ay:.3f} m/s², v^2/R {v * v / R:.3f} m/s² (R {R:.1f} m)",
                    abs(ay - v * v / R) < 0.02 * abs(ay),
                )
            )
    c15 = m.get("curving_15deg")
    if c15:
        claim = ("curving 15 deg: understeer mean\\|alpha_F\\| - mean\\|alpha_R\\| "
                 "lower for H2 than the car with ARB")
        us = c15["understeer"]
        h2 = {c: us[c] for c in _h2(us)}
        if "Ref_ARB" in us and h2:
            rows.append(
                Check(
                    claim,
                    "H2 "
                    + ", ".join(f"{c[3:]} {v * 1e3:.2f}" for c, v in h2.items())
                    + f" vs ARB {us['Ref_ARB'] * 1e3:.2f} mrad",
                    max(h2.values()) < us["Ref_ARB"],
                )
            )
        else:
            rows.append(_missing(claim, us, ["Ref_ARB"], 1, _failed_of(m, "curving_15deg")))
    return rows


def check_curving(results) -> list[Check]:
    return _judge_curving(_curving_measures(results))


def settling_time(r: RunResult, name: str = "z_body", band: float = 0.05) -> float:
    """Last time [s] at which ``|name|`` exceeds ``band`` times its peak."""
    y = np.abs(r[name])
    above = np.nonzero(y > band * y.max())[0]
    return float(r.t[above[-1]]) if above.size else 0.0


def residual_oscillation(r: RunResult, name: str = "z_body", after: float = 1.5) -> float:
    """Half peak-to-peak of ``name`` after ``after`` s (once both axles are over the bump);
    NaN for a run that ends before (a shortened scenario file)."""
    y = r[name][r.t >= after]
    return 0.5 * float(y.max() - y.min()) if y.size > 1 else float("nan")


def _bump_measures(results) -> dict:
    R = _by(results, "bump")
    if not R:
        return {}
    return {"bump": {
        "peak_az": {c: float(np.abs(r["az_body"]).max()) for c, r in R.items()},
        "peak_z": {c: float(r["z_body"].max()) for c, r in R.items()},
        "residual": {c: residual_oscillation(r) for c, r in R.items()},
        "settling": {c: settling_time(r) for c, r in R.items()},
    }}


def _judge_bump(m: dict) -> list[Check]:
    b = m.get("bump")
    if not b:
        return []
    lost = _failed_of(m, "bump")
    rows = []
    pk = b["peak_az"]
    names = _h2(pk)
    claims = (
        "bump: at {lo} the displacement oscillates more than at {hi}",
        "bump: at {lo} the displacement settles later than at {hi}",
        "bump: peak vertical acceleration higher at {hi} than at {lo}",
    )
    if len(names) >= 2:
        lo_c, hi_c = names[0], names[-1]
        a, bb = lo_c[3:-1] + " A", hi_c[3:-1] + " A"
        ro_lo, ro_hi = b["residual"][lo_c], b["residual"][hi_c]
        st_lo, st_hi = b["settling"][lo_c], b["settling"][hi_c]
        rows += [
            Check(
                claims[0].format(lo=a, hi=bb),
                f"residual oscillation after 1.5 s: {a} {ro_lo * 1e3:.2f} mm, "
                f"{bb} {ro_hi * 1e3:.2f} mm",
                ro_lo > ro_hi,
            ) if np.isfinite(ro_lo) and np.isfinite(ro_hi) else Check(
                claims[0].format(lo=a, hi=bb),
                "not judged: needs runs longer than 1.5 s, which did not run", None),
            Check(
                claims[1].format(lo=a, hi=bb),
                f"5 % settling time {a} {st_lo:.2f} s, {bb} {st_hi:.2f} s",
                st_lo > st_hi,
            ),
            Check(
                claims[2].format(lo=a, hi=bb),
                f"{a} {pk[lo_c]:.2f}, {bb} {pk[hi_c]:.2f} m/s²",
                pk[hi_c] > pk[lo_c],
            ),
        ]
    else:
        rows += [_missing(c.format(lo="a low current", hi="a high current"), pk, (), 2, lost,
                          " (the paper: H2_0.3A and H2_1.6A)") for c in claims]
    return rows


def check_bump(results) -> list[Check]:
    return _judge_bump(_bump_measures(results))


# -- the paper's figures read off their axes ---------------------------------------------------

#: Within this fraction of the tick spacing of an end of its band a value counts as on that
#: end: "the smallest value lies in [lower, lower + tick)" asks for a curve that really dips
#: below ``lower + tick`` (0 in Figs. 11 and 12), not one that touches it to rounding.
BAND_RESOLUTION = 1e-3

#: Why the model misses a figure's band where the calibration study does not say
#: (model/calibration/paper.toml, ``[out_of_reach]``, says it for the bands it found out of
#: reach).
WHY_BAND_DEFAULT = "see the calibration report (docs/calibration/report.md)"


def paper_figures(scenario=None) -> dict:
    """``{experiment name: (PaperFigure, ...)}`` of every scenario in ``model/scenarios``; with
    ``scenario`` (a :class:`~.spec.Scenario`, e.g. a scenario file being run), its experiments'
    figures replace the shipped ones of the same experiment."""
    from .spec import load_scenario, scenario_names

    out = {}
    for name in scenario_names():
        for e in load_scenario(name).experiments:
            if e.paper_figures:
                out[e.name] = e.paper_figures
    if scenario is not None:
        for e in scenario.experiments:
            if e.paper_figures:
                out[e.name] = e.paper_figures
    return out


def _figure_measures(results, scenario=None) -> dict:
    """``{figure: {"experiment", "output", "axis", "tick", "plotted", "cases": {case: [min,
    max]}}}``: the extremes of each plotted curve over the figure's time axis (``plotted``: the
    curves the figure shows, every one needed to judge it)."""
    figs = paper_figures(scenario)
    out = {}
    for exp, specs in figs.items():
        R = _by(results, exp)
        for f in specs:
            cases = {}
            for c in f.cases:
                if c in R:
                    r = R[c]
                    y = r[f.output][r.t <= f.t_end + 1e-9]
                    cases[c] = [float(y.min()), float(y.max())]
            if cases:
                out[f.figure] = {"experiment": exp, "output": f.output,
                                 "axis": [f.lower, f.upper], "tick": f.tick,
                                 "plotted": list(f.cases), "cases": cases}
    return out


def _judge_figures(m: dict, why: dict | None = None) -> list[Check]:
    """Two claims per figure: its largest value in ``(upper - tick, upper]`` and its smallest in
    ``[lower, lower + tick)`` (MATLAB's automatic limits; :class:`~.spec.PaperFigure`), each
    with the resolution :data:`BAND_RESOLUTION`; ``why``: figure -> why the model misses it."""
    import dataclasses

    rows = []
    figs = paper_figures()
    need = {f.figure: (exp, f) for exp, specs in figs.items() for f in specs}
    for fig, fm in m.get("figures", {}).items():  # as measured (a scenario file's own figures)
        if fig in need and "plotted" in fm:
            need[fig] = (fm["experiment"], dataclasses.replace(
                need[fig][1], output=fm["output"], lower=fm["axis"][0], upper=fm["axis"][1],
                tick=fm["tick"], cases=tuple(fm["plotted"])))
    for fig, (exp, f) in need.items():
        fm = m.get("figures", {}).get(fig)
        if not fm and exp not in (m.get("failed") or {}):
            continue  # its experiment was not run here (a scenario of other experiments)
        lo, hi = f.lower, f.upper
        res = BAND_RESOLUTION * f.tick
        label = f"{fig} ({exp}, {f.output}, axis {lo:g} to {hi:g}, tick {f.tick:g})"
        claims = (f"{label}: largest value in ({hi - f.tick:g}, {hi:g}]",
                  f"{label}: smallest value in [{lo:g}, {lo + f.tick:g})")
        have = (fm or {}).get("cases", {})
        missing = [c for c in f.cases if c not in have]
        if missing:
            for claim in claims:
                rows.append(_missing(claim, have, missing, 0, _failed_of(m, exp)))
            continue
        top = max(have, key=lambda c: have[c][1])
        bot = min(have, key=lambda c: have[c][0])
        vmax, vmin = have[top][1], have[bot][0]
        ok_max = hi - f.tick + res < vmax <= hi
        ok_min = lo <= vmin < lo + f.tick - res
        why = why or {}
        rows.append(Check(claims[0], f"largest {vmax:.4g} ({top})", ok_max,
                          "" if ok_max else why.get(f"{fig} max", WHY_BAND_DEFAULT)))
        rows.append(Check(claims[1], f"smallest {vmin:.4g} ({bot})", ok_min,
                          "" if ok_min else why.get(f"{fig} min", WHY_BAND_DEFAULT)))
    return rows


def measures(results, failures=(), scenario=None) -> dict:
    """The numbers the claims are judged on (JSON-able): wrap roll amplitudes [rad] by
    frequency [Hz] and case, curving steady values and the H2 transient difference, bump peaks,
    residual oscillations and settling times.

    ``failures`` (:class:`h2plant.scenarios.runner.RunFailure`): the runs that failed, kept as
    ``"failed": {experiment: [case, ...]}``, so that the claims that needed them say so; an
    experiment whose every run failed has its (empty) entry, and its claims their "not
    judged" rows."""
    m = {"wrap": _wrap_measures(results), **_curving_measures(results),
         **_bump_measures(results), "figures": _figure_measures(results, scenario)}
    failed: dict[str, list[str]] = {}
    for f in failures:
        failed.setdefault(f.experiment, []).append(f.case)
    if not failed:
        return m
    m["failed"] = {e: sorted(cs, key=_case_key) for e, cs in sorted(failed.items())}
    empty = {"curving_5deg": {"roll": {}, "ay": {}}, "curving_15deg": {"understeer": {}},
             "bump": {"peak_az": {}, "peak_z": {}, "residual": {}, "settling": {}}}
    for e in failed:
        if _wrap_key(e) is not None:
            m["wrap"].setdefault(_wrap_key(e), {})
        elif e in empty:
            m.setdefault(e, empty[e])
    return m


def judge(m: dict) -> list[Check]:
    """The claims' rows from :func:`measures`."""
    return (_judge_wrap(m.get("wrap", {}), m.get("failed")) + _judge_curving(m)
            + _judge_bump(m) + _judge_figures(m, why_bands()))


def why_bands() -> dict:
    """``"Fig. N max"``/``"Fig. N min"`` -> why the model misses that band, from the calibration
    study's definition (``model/calibration/paper.toml``: ``[out_of_reach]``, and ``[missed]``
    for validation bands the chosen set misses; empty without it)."""
    from ..modeldata import load_toml, model_dir

    path = model_dir() / "calibration" / "paper.toml"
    if not path.is_file():
        return {}
    doc = load_toml(path)
    return {**doc.data.get("missed", {}), **doc.data.get("out_of_reach", {})}


def all_checks(results, failures=(), scenario=None) -> list[Check]:
    """:func:`judge` of :func:`measures` (``failures``: the runs that failed; ``scenario``: the
    scenario run, whose own figure axes are judged)."""
    return judge(measures(results, failures, scenario))


def wrap_table(m: dict) -> dict[float, dict[str, float]]:
    """The wrap amplitudes of :func:`measures` keyed by frequency [Hz] (for the table; a
    frequency whose every run failed has no row)."""
    return {float(k): v for k, v in sorted(m.get("wrap", {}).items(), key=lambda kv: float(kv[0]))
            if v}


def summary_markdown(checks: list[Check], amps: dict | None = None) -> str:
    lines = ["| claim (paper section 6) | measured | holds |", "|---|---|---|"] if checks else []
    for c in checks:
        verdict = "not judged" if c.ok is None else ("yes" if c.ok else "**no**")
        lines.append(f"| {c.claim} | {c.measured} | {verdict} |")
    failed = [c for c in checks if c.ok is False]
    if failed:
        lines += ["", "Claims the model misses, and why:", ""]
        lines += [f"- {c.claim}: {c.why or 'reason not established'}." for c in failed]
    if amps:
        cases = sorted(
            {k for a in amps.values() for k in a}, key=lambda c: (c.startswith("Ref"), c)
        )
        lines += [
            *([""] if lines else []),
            "Wrap: roll amplitude [mrad] against frequency",
            "",
            "| frequency | " + " | ".join(cases) + " |",
            "|---|" + "---|" * len(cases),
        ]
        for f, a in amps.items():
            lines.append(
                f"| {f:g} Hz | "
                + " | ".join(f"{a[c] * 1e3:.3f}" if c in a else "" for c in cases)
                + " |"
            )
    return "\n".join(lines) + "\n"


# -- docs/paper.md and docs/figures, written by `h2plant paper --update-docs` ----------------

README_BEGIN = "<!-- claims: begin (written by `h2plant paper --update-docs`; do not edit) -->"
README_END = "<!-- claims: end -->"
#: The page that holds the claims block (relative to the checkout; the names README_* are
#: from when README held it).
CLAIMS_PAGE = "docs/paper.md"
#: docs/figures/<name> <- <results>/<path>: the paper's figures docs/paper.md shows.
PAPER_FIGURES = {
    "wrap_1Hz_roll.png": "wrap_1Hz/roll.png",
    "wrap_amplitude.png": "wrap_amplitude.png",
    "curving_5deg_roll.png": "curving_5deg/roll.png",
    "curving_15deg_understeer.png": "curving_15deg/understeer.png",
    "bump_z_body.png": "bump/z_body.png",
    "bump_az_body.png": "bump/az_body.png",
    **{f"paper_axes_fig{n}.png": f"paper_axes/fig{n}.png" for n in (10, 11, 12, 13, 14)},
}
MEASURES_FILE = "measures.json"  # in the results folder, and in docs/figures/


def readme_block(m: dict) -> str:
    """The section of :data:`CLAIMS_PAGE` between :data:`README_BEGIN` and :data:`README_END`:
    the claims table judged from the measures ``m``, the wrap amplitudes and the claims missed,
    why."""
    return (
        "Measured by `h2plant paper --out results --update-docs`, which writes this table "
        f"from the numbers it also commits to `docs/figures/{MEASURES_FILE}`:\n\n"
        + summary_markdown(judge(m), wrap_table(m))
    )


def replace_readme_block(readme: str, block: str) -> str:
    """``readme`` with the text between the markers replaced by ``block``."""
    i, j = readme.find(README_BEGIN), readme.find(README_END)
    if i < 0 or j < i:
        raise ValueError(f"{CLAIMS_PAGE}: expected the markers {README_BEGIN!r} ... "
                         f"{README_END!r}")
    return readme[: i + len(README_BEGIN)] + "\n" + block + readme[j:]


def readme_claims(readme: str) -> str:
    """The text between the markers of ``readme`` (as :func:`readme_block` writes it)."""
    i, j = readme.find(README_BEGIN), readme.find(README_END)
    if i < 0 or j < i:
        raise ValueError(f"{CLAIMS_PAGE}: expected the markers {README_BEGIN!r} ... "
                         f"{README_END!r}")
    return readme[i + len(README_BEGIN) + 1 : j]
