"""The calibration targets as signed margins: >= 0 where a target holds.

Each target of :data:`TARGETS` reads the measures of ``h2plant paper``
(:func:`h2plant.scenarios.analysis.measures`) or the comfort runs (:func:`comfort_margins`) and
returns one margin per check it stands for (a figure has two: its largest and its smallest
value; the comfort claim one per road), each a dimensionless distance to the boundary: in tick
spacings for a figure's bands, relative to the compared quantity for a claim. The sign is the
claims table's verdict (:func:`h2plant.scenarios.analysis.judge`; tests/test_calibrate.py
checks that they agree); the size tells the search how far it has to go.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

H2 = ("H2_0.3A", "H2_0.6A", "H2_1.0A", "H2_1.6A")


@dataclass(frozen=True)
class Target:
    key: str
    experiments: tuple[tuple[str, str, tuple[str, ...]], ...]  # (scenario, experiment, cases)
    comfort: bool = False


def _h2_of(d: dict) -> list[float]:
    return [v for c, v in d.items() if c.startswith("H2_")]


def _figure(fig: str):
    def margins(m: dict, _c=None) -> dict[str, float]:
        from ..scenarios.analysis import BAND_RESOLUTION

        f = m.get("figures", {}).get(fig)
        if not f or not f.get("cases"):
            return {f"{fig} max": -np.inf, f"{fig} min": -np.inf}
        lo, hi = f["axis"]
        tick = f["tick"]
        res = BAND_RESOLUTION * tick
        vmax = max(v[1] for v in f["cases"].values())
        vmin = min(v[0] for v in f["cases"].values())
        return {f"{fig} max": min(vmax - (hi - tick + res), hi - vmax) / tick,
                f"{fig} min": min(vmin - lo, (lo + tick - res) - vmin) / tick}
    return margins


def _wrap(freq: str):
    def margins(m: dict, _c=None) -> dict[str, float]:
        a = m.get("wrap", {}).get(freq, {})
        h2 = _h2_of(a)
        if "Ref_ARB" not in a or not h2:
            return {f"wrap {freq} Hz": -np.inf}
        return {f"wrap {freq} Hz": (a["Ref_ARB"] - max(h2)) / a["Ref_ARB"]}
    return margins


def _c5(m):
    return m.get("curving_5deg", {})


def _order(m, _c=None):
    roll = _c5(m).get("roll", {})
    h2 = _h2_of(roll)
    if not h2 or not {"Ref_ARB", "Ref_noARB"} <= set(roll):
        return {"curving order": -np.inf}
    arb = roll["Ref_ARB"]
    return {"curving order": min(roll["Ref_noARB"] - arb, arb - max(h2)) / arb}


def _same(m, _c=None):
    h2 = _h2_of(_c5(m).get("roll", {}))
    if len(h2) < 2:
        return {"curving same steady": -np.inf}
    return {"curving same steady": 0.05 - (max(h2) - min(h2)) / float(np.mean(h2))}


def _transient(m, _c=None):
    from ..scenarios.analysis import TRANSIENT_MIN

    c5 = _c5(m)
    h2 = _h2_of(c5.get("roll", {}))
    if len(h2) < 2 or "transient_diff" not in c5:
        return {"curving transient": -np.inf}
    return {"curving transient": c5["transient_diff"] / float(np.mean(h2)) - TRANSIENT_MIN}


def _noarb(m, _c=None):
    roll = _c5(m).get("roll", {})
    if "Ref_noARB" not in roll:
        return {"curving noARB roll": -np.inf}
    rn = roll["Ref_noARB"]
    return {"curving noARB roll": min(rn - 0.015, 0.035 - rn) / 0.01}


def _v2r(m, _c=None):
    out = {}
    for c, (ay, v, R) in _c5(m).get("ay", {}).items():
        out[f"curving v2/R {c}"] = 0.02 - abs(ay - v * v / R) / abs(ay)
    return out or {"curving v2/R": -np.inf}


def _understeer(m, _c=None):
    us = m.get("curving_15deg", {}).get("understeer", {})
    h2 = _h2_of(us)
    if "Ref_ARB" not in us or not h2:
        return {"curving understeer": -np.inf}
    return {"curving understeer": (us["Ref_ARB"] - max(h2)) / us["Ref_ARB"]}


def _bump(kind):
    def margins(m: dict, _c=None) -> dict[str, float]:
        from ..scenarios.analysis import _h2

        b = m.get("bump", {})
        names = _h2(b.get("peak_az", {}))
        if len(names) < 2:
            return {f"bump {kind}": -np.inf}
        lo, hi = names[0], names[-1]
        if kind == "oscillation":
            a, c = b["residual"][lo], b["residual"][hi]
            return {"bump oscillation": (a - c) / max(a, c, 1e-12)}
        if kind == "settling":
            a, c = b["settling"][lo], b["settling"][hi]
            return {"bump settling": (a - c) / max(a, c, 1e-12)}
        a, c = b["peak_az"][lo], b["peak_az"][hi]
        return {"bump az ordering": (c - a) / max(a, c, 1e-12)}
    return margins


def comfort_margins(comfort: dict | None, tolerance: float) -> dict[str, float]:
    """Per road: ``max`` over the H2 currents of ``min((Wk_ref - Wk_I) / Wk_ref, (1 + tol) -
    tyre_I / tyre_ref)``: >= 0 iff some constant current is at least as comfortable as the
    reference car at a dynamic tyre load within ``tol`` of its.

    ``comfort``: ``{road: {"Ref": (wk, tyre), current: (wk, tyre), ...}}``."""
    if not comfort:
        return {"comfort": -np.inf}
    out = {}
    for road, rows in comfort.items():
        ref = rows.get("Ref")
        h2 = {k: v for k, v in rows.items() if k != "Ref"}
        if ref is None or not h2:
            out[f"comfort {road}"] = -np.inf
            continue
        wk_r, ty_r = ref
        out[f"comfort {road}"] = max(
            min((wk_r - wk) / wk_r, (1.0 + tolerance) - ty / ty_r) for wk, ty in h2.values())
    return out


def best_current(rows: dict, tolerance: float):
    """``(current, wk, tyre)`` of the most comfortable H2 current whose tyre load is within
    ``tolerance`` of the reference car's, or None."""
    wk_r, ty_r = rows["Ref"]
    ok = [(wk, k, ty) for k, (wk, ty) in rows.items()
          if k != "Ref" and ty <= (1 + tolerance) * ty_r]
    if not ok:
        return None
    wk, k, ty = min(ok)
    return k, wk, ty


_ALL_H2 = H2
_WRAP_CASES = (*_ALL_H2, "Ref_ARB")
_CURVE_CASES = (*_ALL_H2, "Ref_ARB", "Ref_noARB")

#: The targets by key: what they need to run and how they are measured.
TARGETS: dict[str, tuple[Target, object]] = {
    "Fig. 10": (Target("Fig. 10", (("wrap", "wrap_1Hz", _WRAP_CASES),)), _figure("Fig. 10")),
    "Fig. 11": (Target("Fig. 11", (("curving", "curving_5deg", _CURVE_CASES),)),
                _figure("Fig. 11")),
    "Fig. 12": (Target("Fig. 12", (("curving", "curving_15deg", _WRAP_CASES),)),
                _figure("Fig. 12")),
    "Fig. 13": (Target("Fig. 13", (("bump", "bump", _WRAP_CASES),)), _figure("Fig. 13")),
    "Fig. 14": (Target("Fig. 14", (("bump", "bump", _WRAP_CASES),)), _figure("Fig. 14")),
    **{f"wrap {f} Hz": (Target(f"wrap {f} Hz", (("wrap", f"wrap_{f}Hz", _WRAP_CASES),)),
                        _wrap(f)) for f in ("1", "5", "10", "20")},
    "curving order": (Target("curving order", (("curving", "curving_5deg", _CURVE_CASES),)),
                      _order),
    "curving same steady": (Target("curving same steady",
                                   (("curving", "curving_5deg", _CURVE_CASES),)), _same),
    "curving transient": (Target("curving transient",
                                 (("curving", "curving_5deg", _CURVE_CASES),)), _transient),
    "curving noARB roll": (Target("curving noARB roll",
                                  (("curving", "curving_5deg", ("Ref_noARB",)),)), _noarb),
    "curving v2/R": (Target("curving v2/R", (("curving", "curving_5deg",
                                              ("H2_1.0A", "Ref_ARB")),)), _v2r),
    "curving understeer": (Target("curving understeer",
                                  (("curving", "curving_15deg", _WRAP_CASES),)), _understeer),
    "bump oscillation": (Target("bump oscillation", (("bump", "bump", _WRAP_CASES),)),
                         _bump("oscillation")),
    "bump settling": (Target("bump settling", (("bump", "bump", _WRAP_CASES),)),
                      _bump("settling")),
    "bump az ordering": (Target("bump az ordering", (("bump", "bump", _WRAP_CASES),)),
                         _bump("az ordering")),
    "comfort": (Target("comfort", (), comfort=True), None),
}


def margins(keys, m: dict, comfort: dict | None, tolerance: float) -> dict[str, float]:
    """Every margin of the targets ``keys``."""
    out = {}
    for k in keys:
        _, fn = TARGETS[k]
        out.update(comfort_margins(comfort, tolerance) if fn is None else fn(m))
    return out


def runs_needed(keys, cases_filter=None) -> dict[tuple[str, str], set[str]]:
    """``{(scenario, experiment): cases}`` the targets ``keys`` need; ``cases_filter(case)``
    keeps only some cases (a stage that moves the reference car alone)."""
    need: dict[tuple[str, str], set[str]] = {}
    for k in keys:
        t, _ = TARGETS[k]
        for sc, exp, cases in t.experiments:
            keep = {c for c in cases if cases_filter is None or cases_filter(c)}
            if keep:
                need.setdefault((sc, exp), set()).update(keep)
    return need
