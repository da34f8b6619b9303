"""The search: move a stage's data until every margin of its targets is non-negative.

In the unit box of the stage's parameters (each range mapped to [0, 1], logarithmically for
``scale = "log"``), the objective is the squared shortfall of the margins plus a small pull
towards the assumed values::

    J(u) = sum_i max(0, -m_i(u))^2 + PULL * |u - u_assumed|^2

(a target whose runs failed counts as a shortfall of :data:`FAILED_SHORTFALL`; a margin the
study declares out of reach is left out). The search
starts from the assumed values, then a scrambled Sobol' sample of the box (the largest basin
first), then Nelder-Mead from the best point found, within the stage's budget of candidates.
It stops at the first candidate that meets every target, so the result is as close to the
assumed data as the search found one; a stage whose targets cannot all be met ends with its
least shortfall, reported as such.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field

import numpy as np

PULL = 1e-3  # weight of the pull towards the assumed values, against squared margins
FAILED_SHORTFALL = 10.0  # the shortfall of a target whose runs failed (margins are O(1))
SOBOL_POINTS = 8  # scrambled Sobol' points after the start (a power of 2)
NM_STEP = 0.15  # Nelder-Mead's initial simplex, as a fraction of each range


@dataclass
class StageResult:
    stage: str
    values: dict  # the stage's parameters, best found
    evaluation: object  # its Evaluation
    history: list = field(default_factory=list)  # (values, margins, objective, seconds)
    met: bool = False


class _Met(Exception):
    """Raised inside the optimiser at the first candidate meeting every target."""


def shortfall(margins: dict, out_of_reach=()) -> float:
    """``sum max(0, -m)^2`` over the margins, a failed target (-inf) as FAILED_SHORTFALL; the
    margins named in ``out_of_reach`` (the study's: no data in the ranges meet them) are left
    out."""
    total = 0.0
    for k, m in margins.items():
        if k in out_of_reach:
            continue
        total += FAILED_SHORTFALL**2 if not np.isfinite(m) else max(0.0, -m) ** 2
    return total


def search_stage(evaluator, params, targets, start: dict, budget: int, *, ref_only=False,
                 relations=(), out_of_reach=(), seed: int = 0, log=None,
                 progress=None) -> StageResult:
    """Search one stage (see the module docstring). ``params``: the stage's
    :class:`~h2plant.calibrate.spec.Parameter` s; ``start``: their assumed values (clipped
    into the ranges); ``log(record)``: called with every candidate's record (JSON-able)."""
    from scipy.optimize import minimize
    from scipy.stats import qmc

    d = len(params)
    u0 = np.array([min(1.0, max(0.0, p.to_unit(start[p.name]))) for p in params])
    cases_filter = (lambda c: c.startswith("Ref")) if ref_only else None
    history: list = []
    best: dict = {"J": math.inf, "ev": None, "u": u0, "values": None}

    def values_of(u):
        return {p.name: p.from_unit(ui) for p, ui in zip(params, u)}

    def objective(u) -> float:
        if len(history) >= budget:
            raise StopIteration
        u = np.clip(np.asarray(u, float), 0.0, 1.0)
        vals = values_of(u)
        tic = time.perf_counter()
        ev = evaluator.evaluate(vals, targets, cases_filter)
        for r in relations:  # the study's relations between the stage's data
            ev.margins[f"relation {r.key}"] = r.margin({**evaluator.base, **vals})
        sf = shortfall(ev.margins, out_of_reach)
        J = sf + PULL * float(np.sum((u - u0) ** 2))
        rec = {"values": vals, "margins": {k: (float(v) if np.isfinite(v) else None)
                                           for k, v in ev.margins.items()},
               "objective": J, "shortfall": sf, "seconds": time.perf_counter() - tic,
               "failures": [list(f) for f in ev.failures]}
        history.append(rec)
        if log is not None:
            log(rec)
        if progress is not None:
            progress.step(f"J {J:.4g}, shortfall {sf:.4g}")
        if J < best["J"]:
            best.update(J=J, ev=ev, u=u, values=vals)
        if sf == 0.0:
            best.update(J=J, ev=ev, u=u, values=vals)
            raise _Met
        return J

    met = False
    try:
        objective(u0)
        sob = qmc.Sobol(d, scramble=True, seed=seed).random(SOBOL_POINTS)
        for u in sob:
            objective(u)
        simplex = [best["u"]] + [np.clip(best["u"] + NM_STEP * np.eye(d)[k]
                                         * (1 if best["u"][k] < 0.5 else -1), 0, 1)
                                 for k in range(d)]
        minimize(objective, best["u"], method="Nelder-Mead",
                 bounds=[(0.0, 1.0)] * d,
                 options={"initial_simplex": np.array(simplex), "maxfev": max(0, budget),
                          "xatol": 1e-3, "fatol": 1e-6})
    except _Met:
        met = True
    except StopIteration:
        pass
    ev = best["ev"]
    return StageResult(stage=params[0].stage, values=best["values"] or values_of(u0),
                       evaluation=ev, history=history, met=met)


def write_history(path, stage: str):
    """A ``log`` callback that appends each record, with its stage, to ``path`` (JSON lines)."""
    def log(rec: dict) -> None:
        with open(path, "a") as f:
            f.write(json.dumps({"stage": stage, **rec}) + "\n")
    return log
