"""Run experiments on the built FMUs through fmpy (Co-Simulation), in parallel over cases.

Each run instantiates the case's FMU variant, sets the case's and the experiment's parameters,
initialises (static or steady straight-line equilibrium), then steps on the output grid: before
each ``fmi2DoStep`` the input signals are set to their values at the step's start and, on the
road, the PI speed controller sets ``F_drive``. Every FMU output is recorded.
Results go to ``DIR/<experiment>/<case>.csv``: a header ``time,<output names>`` and one row per
output time, SI units.
"""

from __future__ import annotations

import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .spec import Case, Experiment, Scenario, SpeedControl

VARIANTS = ("H2Poster", "H2Road", "RefPoster", "RefRoad")


@dataclass
class RunResult:
    experiment: str
    case: str
    t: np.ndarray  # (nt,)
    names: list[str]  # output names
    y: np.ndarray  # (nt, ny)
    seconds: float  # wall time of the stepping loop

    def __getitem__(self, name: str) -> np.ndarray:
        if name == "time":
            return self.t
        if name in DERIVED_FUNCS:
            return DERIVED_FUNCS[name](self)
        return self.y[:, self.names.index(name)]


def _understeer(r: RunResult) -> np.ndarray:
    """``mean|alpha_front| - mean|alpha_rear|`` [rad] (paper Fig. 12)."""
    a = {c: np.abs(r[f"alpha_{c}"]) for c in ("fl", "fr", "rl", "rr")}
    return 0.5 * (a["fl"] + a["fr"]) - 0.5 * (a["rl"] + a["rr"])


DERIVED_FUNCS = {"understeer": _understeer}


def fmu_dir(root: str | Path | None = None) -> Path:
    """Where ``h2plant build-fmu`` puts the FMUs: ``build/fmu`` of the checkout by default."""
    from ..modeldata import checkout_root

    if root is not None:
        return Path(root)
    return (checkout_root() or Path.cwd()) / "build" / "fmu"


def ensure_fmus(variants, folder: Path, rebuild: bool = False) -> dict[str, Path]:
    """Paths of the variants' FMUs in ``folder``, building those that are missing or stale
    (GUID differs from what the current model data and code give) -- all if ``rebuild``."""
    from fmpy import read_model_description

    from ..fmu.build import build_fmus, expected_guid
    from ..plant import VARIANTS as SPECS

    folder = Path(folder)
    paths = {v: folder / f"{v}.fmu" for v in variants}
    todo = []
    for v, p in paths.items():
        if rebuild or not p.is_file():
            todo.append(v)
        elif read_model_description(str(p)).guid != expected_guid(SPECS[v]()):
            print(f"{p} is stale (built from other model data or code)", flush=True)
            todo.append(v)
    if todo:
        print(f"building {', '.join(todo)} into {folder} ...", flush=True)
        t0 = time.perf_counter()
        build_fmus([SPECS[v]() for v in todo], folder)
        print(f"built {len(todo)} FMU(s) in {time.perf_counter() - t0:.1f} s", flush=True)
    return paths


def run_case(
    fmu: str | Path,
    rig: str,
    experiment: Experiment,
    case: Case,
    speed: SpeedControl | None,
    unzip_dir: str | None = None,
) -> RunResult:
    """One experiment for one case on one FMU (Co-Simulation)."""
    from ..fmu.sim import FmuInstance

    inst = FmuInstance(fmu, unzip_dir=unzip_dir, name=f"{experiment.name}-{case.name}")
    try:
        values = {**case.start_values(), **experiment.parameters}
        unknown = [k for k in values if k not in inst.vars]
        if unknown:
            raise ValueError(f"{Path(fmu).name} has no variable(s) {unknown}")
        n = int(round(experiment.duration / experiment.output_interval))
        t = np.linspace(0.0, n * experiment.output_interval, n + 1)
        sig_names = [s.name for s in experiment.inputs]
        for s in sig_names:
            if s not in inst.inputs:
                raise ValueError(
                    f"experiment {experiment.name}: input {s!r} is not an input of "
                    f"{Path(fmu).name} (inputs: {', '.join(inst.inputs)})"
                )
        sig_values = np.array([s(t) for s in experiment.inputs]).T if sig_names else None
        start = dict(values)
        if sig_names:
            start.update(dict(zip(sig_names, sig_values[0])))
        controlled = speed is not None and rig == "road"
        inst.initialize(values=start)
        names = list(inst.outputs)
        out_vr = inst.vr(names)
        in_vr = inst.vr(sig_names)
        if controlled:
            f_hold = float(inst.get(["F_drive_eq"])[0])
            i_vx = names.index("vx")
            drive_vr = inst.vr(["F_drive"])
            integral = 0.0
        y = np.empty((t.size, len(names)))
        y[0] = inst.fmu.getReal(out_vr)
        tic = time.perf_counter()
        for k in range(t.size - 1):
            if sig_names:
                inst.fmu.setReal(in_vr, list(sig_values[k]))
            if controlled:
                err = speed.target - y[k, i_vx]
                inst.fmu.setReal(drive_vr, [f_hold + speed.kp * err + speed.ki * integral])
                integral += err * (t[k + 1] - t[k])
            status = inst.fmu.doStep(float(t[k]), float(t[k + 1] - t[k]))
            if status not in (0, None):
                raise RuntimeError(
                    f"{experiment.name}/{case.name}: doStep at t = {t[k]:.4f} s "
                    f"returned status {status}: " + "; ".join(inst.log.messages(2))
                )
            y[k + 1] = inst.fmu.getReal(out_vr)
        seconds = time.perf_counter() - tic
    finally:
        inst.free()
    return RunResult(experiment.name, case.name, t, names, y, seconds)


def write_csv(result: RunResult, folder: Path) -> Path:
    folder = Path(folder) / result.experiment
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{result.case}.csv"
    np.savetxt(
        path,
        np.c_[result.t, result.y],
        delimiter=",",
        fmt="%.10g",
        header=",".join(["time", *result.names]),
        comments="",
    )
    return path


def read_csv(path: str | Path, experiment: str | None = None) -> RunResult:
    path = Path(path)
    with open(path) as fh:
        header = fh.readline().strip().split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return RunResult(
        experiment or path.parent.name, path.stem, data[:, 0], header[1:], data[:, 1:], 0.0
    )


class Progress:
    """A one-line text progress bar on stderr."""

    def __init__(self, total: int, label: str = "runs", width: int = 30):
        self.total, self.done, self.label, self.width = total, 0, label, width
        self.t0 = time.perf_counter()
        self._draw("")

    def _draw(self, note: str):
        frac = self.done / self.total if self.total else 1.0
        bar = "#" * int(round(frac * self.width))
        elapsed = time.perf_counter() - self.t0
        msg = (
            f"\r[{bar:<{self.width}}] {self.done}/{self.total} {self.label} "
            f"{elapsed:6.1f} s  {note}"
        )
        sys.stderr.write(msg[:120].ljust(120))
        sys.stderr.flush()

    def step(self, note: str = ""):
        self.done += 1
        self._draw(note)
        if self.done == self.total:
            sys.stderr.write("\n")


def _job(args):
    fmu, rig, exp, case, speed, unzip = args
    return run_case(fmu, rig, exp, case, speed, unzip)


def run_scenario(
    scenario: Scenario,
    out: str | Path,
    fmus: dict[str, Path],
    *,
    cases=None,
    experiments=None,
    jobs: int | None = None,
) -> list[RunResult]:
    """Run all (or the chosen) experiments x cases; write CSVs; return the results."""
    from fmpy import extract

    cases = list(cases or scenario.cases)
    exps = (
        [scenario.experiment(e) for e in experiments] if experiments else list(scenario.experiments)
    )
    unzipped = {}
    for c in cases:
        v = c.variant(scenario.rig)
        if v not in unzipped:
            unzipped[v] = extract(str(fmus[v]))
    tasks = [
        (
            str(fmus[c.variant(scenario.rig)]),
            scenario.rig,
            e,
            c,
            scenario.speed_control,
            unzipped[c.variant(scenario.rig)],
        )
        for e in exps
        for c in cases
    ]
    jobs = jobs or os.cpu_count() or 1
    progress = Progress(len(tasks), f"{scenario.name} runs")
    results = []
    if jobs == 1:
        for task in tasks:
            r = _job(task)
            write_csv(r, out)
            results.append(r)
            progress.step(f"{r.experiment}/{r.case} {r.seconds:.1f} s")
    else:
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            futures = [pool.submit(_job, task) for task in tasks]
            for fut in as_completed(futures):
                r = fut.result()
                write_csv(r, out)
                results.append(r)
                progress.step(f"{r.experiment}/{r.case} {r.seconds:.1f} s")
    order = {(e.name, c.name): i for i, (e, c) in enumerate((e, c) for e in exps for c in cases)}
    results.sort(key=lambda r: order[(r.experiment, r.case)])
    return results
