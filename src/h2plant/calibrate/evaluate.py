"""Run one candidate data set on the FMUs and measure the targets.

The paper's experiments run through the scenario runner (:func:`h2plant.scenarios.runner.
run_scenario`, the candidate's values as FMU start values under each case's and experiment's
own: a params set) and are reduced to the measures of ``h2plant paper``
(:func:`h2plant.scenarios.analysis.measures`); the comfort roads run through the sweep's
workers (:func:`h2plant.sweep.execute.run_local`, or a dask cluster), the H2 car at each
constant current of the study and the reference car with bars, each reduced to its Wk-weighted
RMS acceleration and its dynamic tyre load. A run the FMU refuses or discards is recorded with
its message; the targets it was needed for get the margin -inf.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .spec import Study
from .targets import margins, runs_needed


def values_hash(values: dict) -> str:
    """A short digest of a candidate (its values to 12 significant digits)."""
    text = json.dumps({k: float(f"{v:.12g}") for k, v in sorted(values.items())})
    return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclass
class Evaluation:
    values: dict
    margins: dict
    measures: dict
    comfort: dict
    failures: list = field(default_factory=list)  # (what, message)
    seconds: float = 0.0
    runs: int = 0

    @property
    def ok(self) -> bool:
        return all(v >= 0 for v in self.margins.values())

    def to_json(self) -> dict:
        return {"values": self.values, "margins": {k: _finite(v) for k, v in self.margins.items()},
                "measures": self.measures, "comfort": self.comfort,
                "failures": [list(f) for f in self.failures], "seconds": self.seconds,
                "runs": self.runs}


def _finite(v: float):
    return float(v) if np.isfinite(v) else None


class Evaluator:
    """Runs candidates of ``study`` on the FMUs ``fmus`` (``{variant: path}``).

    ``where``: ``{parameter: variants that have it}`` (:func:`.spec.check_against_fmus`);
    ``base``: values every candidate starts from (the earlier stages' result); ``workers``:
    local processes; ``client``: a dask.distributed Client instead (the comfort runs)."""

    def __init__(self, study: Study, fmus: dict, where: dict, *, workers: int = 2,
                 client=None, base: dict | None = None, keep: Path | None = None):
        self.study, self.fmus, self.where = study, fmus, where
        self.workers, self.client = workers, client
        self.base = dict(base or {})
        self.keep = keep  # folder for the CSVs of the last evaluation (the chosen set's)
        self.cache: dict[str, Evaluation] = {}
        self._road_cache: dict[tuple, dict] = {}  # (road, variant, values) -> its KPI row

    # -- the paper's experiments --------------------------------------------------------------
    def _paper(self, values: dict, need: dict, out: Path, failures: list):
        from ..paramfile import ParamSet
        from ..scenarios.analysis import measures
        from ..scenarios.runner import RunFailure, run_scenario
        from ..scenarios.spec import load_scenario, parse_case

        params = ParamSet(file=Path("calibration candidate"), values=dict(values),
                          where={k: self.where[k] for k in values if k in self.where},
                          variants=tuple(self.fmus))
        results, fails = [], []
        by_sc: dict[str, dict[str, set]] = {}
        for (sc, exp), cases in need.items():
            by_sc.setdefault(sc, {})[exp] = cases
        for sc_name, exps in by_sc.items():
            sc = load_scenario(sc_name)
            cases = sorted({c for cs in exps.values() for c in cs})
            objs = [parse_case(c) for c in cases]
            fmus = {c.variant(sc.rig): self.fmus[c.variant(sc.rig)] for c in objs}
            try:
                results += run_scenario(sc, out / sc_name, fmus, cases=objs,
                                        experiments=sorted(exps), jobs=self.workers,
                                        params=params, failures=fails, quiet=True)
            except (ValueError, RuntimeError) as exc:  # refused before any run
                failures.append((f"scenario {sc_name}", " ".join(str(exc).split())))
        for f in fails:
            if isinstance(f, RunFailure):
                failures.append((f"{f.experiment}/{f.case}", f.message))
        return measures(results, fails), len(results) + len(fails)

    # -- the comfort roads ----------------------------------------------------------------------
    def _comfort(self, values: dict, failures: list):
        from ..sweep.execute import run_dask, run_local
        from ..sweep.runs import FmuBlob
        from ..sweep.spec import scenario_experiments

        cf = self.study.comfort
        exps, labels = [], []
        for road in cf.roads:
            for cur in cf.currents:
                exps += scenario_experiments(f"control/{road}", "H2Poster", cur, "constant")
                labels.append((road, float(cur)))
            exps += scenario_experiments(f"control/{road}", "RefPoster", 1.0, None)
            labels.append((road, "Ref"))
        kpis = ["wk_rms_az", "tyre_load_rms_rel"]
        blobs = {v: FmuBlob.read(v, self.fmus[v]) for v in ("H2Poster", "RefPoster")}
        tasks, rows, keys = [], {}, {}
        for i, e in enumerate(exps):
            p = {k: v for k, v in values.items() if e.variant in self.where.get(k, ())}
            keys[i] = (labels[i], e.variant, values_hash(p))  # road and current: the key
            if keys[i] in self._road_cache:  # the same car on the same road (the reference
                rows[f"{i}"] = self._road_cache[keys[i]]  # car while the H2 stage searches)
                continue
            tasks.append((f"{i}", i, p))

        def on_result(h, row):
            rows[h] = row

        kp = [kpis] * len(exps)
        if not tasks:
            pass
        elif self.client is not None:
            run_dask(tasks, blobs, exps, kp, on_result, client=self.client)
        else:
            run_local(tasks, blobs, exps, kp, on_result, workers=self.workers)
        for i, k in keys.items():
            if rows.get(f"{i}", {}).get("status") == "ok":
                self._road_cache[k] = rows[f"{i}"]
        out: dict = {}
        for i, (road, key) in enumerate(labels):
            r = rows.get(f"{i}", {})
            if r.get("status") != "ok":
                failures.append((f"comfort {road} {key}", r.get("message", "no result")))
                continue
            out.setdefault(road, {})[key if key == "Ref" else f"{key:g}"] = (
                float(r["wk_rms_az"]), float(r["tyre_load_rms_rel"]))
        return out, len(tasks)

    # -- one candidate --------------------------------------------------------------------------
    def evaluate(self, values: dict, keys, cases_filter=None) -> Evaluation:
        """The margins of the targets ``keys`` for ``values`` (over :attr:`base`)."""
        from .targets import TARGETS

        full = {**self.base, **values}
        h = values_hash(full) + ":" + ",".join(sorted(keys)) + (":ref" if cases_filter else "")
        if h in self.cache:
            return self.cache[h]
        tic = time.perf_counter()
        failures: list = []
        need = runs_needed(keys, cases_filter)
        tmp = Path(tempfile.mkdtemp(prefix="h2plant_calibrate_"))
        try:
            m, n = self._paper(full, need, tmp, failures) if need else ({}, 0)
            comfort, nc = ({}, 0)
            if any(TARGETS[k][0].comfort for k in keys):
                comfort, nc = self._comfort(full, failures)
            if self.keep is not None:
                shutil.rmtree(self.keep, ignore_errors=True)
                shutil.copytree(tmp, self.keep)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        mg = margins(keys, m, comfort, self.study.comfort.tyre_load_tolerance)
        ev = Evaluation(full, mg, m, comfort, failures, time.perf_counter() - tic, n + nc)
        self.cache[h] = ev
        return ev
