"""Run experiments on the built FMUs through fmpy (Co-Simulation), in parallel over cases.

Each run instantiates the case's FMU variant, sets the case's and the experiment's parameters,
initialises (static or steady straight-line equilibrium), then steps on the output grid: before
each ``fmi2DoStep`` the input signals are set to their values at the step's start, with their
slope to the step's end (``fmi2SetRealInputDerivatives``: the FMU follows the linear
interpolant of the samples instead of a staircase, whose steps each set off a pressure
transient) and, on the road, the PI speed controller sets ``F_drive`` (held: a sampled
controller). Every FMU output is recorded.
Results go to ``DIR/<experiment>/<case>.csv``: a header ``time,<output names>`` and one row per
output time, SI units.
"""

from __future__ import annotations

import multiprocessing
import os
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..progress import Progress, status  # noqa: F401 - re-exported for the commands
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
    """Where the commands look for the FMUs (:func:`h2plant.fmu.find.fmu_dir`)."""
    from ..fmu.find import fmu_dir as _fmu_dir

    return _fmu_dir(root)


def ensure_fmus(variants, folder: Path, rebuild: bool = False, jobs: int | None = None
                ) -> dict[str, Path]:
    """The variants' FMUs in ``folder``, reused when up to date, built when missing or stale
    (all if ``rebuild``), as the commands report it: :func:`h2plant.fmu.find.ensure_fmus`."""
    from ..fmu.find import ensure_fmus as _ensure

    return _ensure(variants, folder, rebuild=rebuild, jobs=jobs, log=status,
                   hint=" (--rebuild builds them again)", option="--fmu-dir")


def time_grid(experiment: Experiment) -> np.ndarray:
    """Output times [s]: 0, output_interval, ..., duration (a multiple, see spec)."""
    n = int(round(experiment.duration / experiment.output_interval))
    return np.linspace(0.0, n * experiment.output_interval, n + 1)


def start_values(experiment: Experiment, case: Case, inst, base: dict | None = None
                 ) -> dict[str, float]:
    """Everything set before initialisation: ``base`` (a params file's values for this
    variant), then the case's and the experiment's parameters over it, and the inputs' values
    at t = 0; ValueError if the FMU lacks one of them."""
    values = {**(base or {}), **case.start_values(), **experiment.parameters}
    unknown = [k for k in values if k not in inst.vars]
    if unknown:
        raise ValueError(
            f"experiment {experiment.name}: {inst.model_description.modelName} has no "
            f"parameter(s) {', '.join(unknown)}"
        )
    for s in experiment.inputs:
        if s.name not in inst.inputs:
            raise ValueError(
                f"experiment {experiment.name}: input {s.name!r} is not an input of "
                f"{inst.model_description.modelName} (inputs: {', '.join(inst.inputs)})"
            )
        values[s.name] = float(s(0.0))
    return values


def check_plots(scenario: Scenario, fmus: dict[str, Path]) -> None:
    """Every plotted signal is an output of every FMU in ``fmus`` (variant -> existing .fmu)
    or a derived signal; ModelDataError naming the file and the field otherwise."""
    from fmpy import read_model_description

    from ..modeldata import ModelDataError

    for v, path in fmus.items():
        md = read_model_description(str(path))
        outputs = {m.name for m in md.modelVariables if m.causality == "output"}
        for i, p in enumerate(scenario.plots):
            if p.output not in outputs and p.output not in DERIVED_FUNCS:
                raise ModelDataError(
                    scenario.file, f"scenario.plots[{i}].output", p.output,
                    f"an output of {v} ({', '.join(sorted(outputs))}) or a derived signal "
                    f"({', '.join(DERIVED_FUNCS)})",
                )


def check_ranges(values: dict, inst) -> None:
    """Every value lies in its variable's declared range (ValueError naming it, the value as
    typed and the range, in the FMU's wording: :func:`h2plant.paramfile.outside_range`)."""
    import math

    from ..paramfile import in_range, outside_range

    for name, value in values.items():
        v = inst.vars[name]
        lo = float(v.min) if v.min is not None else -math.inf
        hi = float(v.max) if v.max is not None else math.inf
        if math.isfinite(value) and not in_range(value, lo, hi):
            raise ValueError(outside_range(name, value, lo, hi, v.unit or ""))


def check_runs(scenario: Scenario, fmus: dict[str, Path], cases, experiments,
               unzipped: dict | None = None, params=None) -> None:
    """Before any run: every plotted output exists, every FMU accepts every case's,
    experiment's and ``params``' (a :class:`h2plant.paramfile.ParamSet`) values, and
    initialises with them: once per variant and distinct set of start values (fmi2Reset
    between; milliseconds each, 16 sets for the whole paper), so that values the FMU will
    always refuse (``accumulator.p0`` above ``circuit.p_static``, say) are one usage error
    instead of as many failed runs. ValueError naming the file, the experiment, the case and
    the FMU's reason otherwise."""
    from ..fmu.sim import FmuInstance

    variants = sorted({c.variant(scenario.rig) for c in cases})
    check_plots(scenario, {v: fmus[v] for v in variants})
    for v in variants:
        inst = FmuInstance(fmus[v], name=v, unzip_dir=(unzipped or {}).get(v))
        tried: set = set()
        try:
            for e in experiments:
                for c in cases:
                    if c.variant(scenario.rig) != v:
                        continue
                    base = _base(params, v)
                    try:
                        values = start_values(e, c, inst, base)
                        check_ranges(values, inst)
                        key = tuple(sorted(values.items()))
                        if key in tried:
                            continue
                        tried.add(key)
                        inst.fmu.reset()
                        try:
                            inst.initialize(values=values)
                        except ValueError as exc:  # FmuError: the FMU's reason
                            src = (f" with the values of --params {params.file}" if base
                                   else "")
                            why = _reason(exc).removeprefix(f"{v}: ")
                            raise ValueError(f"{v} refuses to initialise{src}: {why}"
                                             ) from None
                    except ValueError as exc:
                        raise ValueError(
                            f"{scenario.file}: experiment {e.name}, case {c.name}: {exc}"
                        ) from None
        finally:
            inst.free()


def _reason(exc: Exception) -> str:
    """An FMU refusal in one line."""
    return " ".join(str(exc).split())


def check_scenarios(runs, fmus: dict[str, Path], params=None) -> None:
    """:func:`check_runs` for several scenarios before the first of them runs (``h2plant
    paper``): ``runs`` is ``[(scenario, cases, experiments)]``, the FMUs are extracted once."""
    import shutil
    import tempfile

    from fmpy import extract

    tmp = Path(tempfile.mkdtemp(prefix="h2plant_check_"))
    try:
        unzipped = {v: extract(str(p), tmp / v) for v, p in fmus.items()}
        for sc, cases, exps in runs:
            check_runs(sc, fmus, cases, exps, unzipped, params)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def run_case(
    fmu: str | Path,
    rig: str,
    experiment: Experiment,
    case: Case,
    speed: SpeedControl | None,
    unzip_dir: str | None = None,
    base: dict | None = None,
) -> RunResult:
    """One experiment for one case on one FMU (Co-Simulation); ``base``: start values under
    the case's and the experiment's (a params file's, :func:`start_values`)."""
    from fmpy.fmi1 import FMICallException

    from ..fmu.sim import FmuInstance

    inst = FmuInstance(fmu, unzip_dir=unzip_dir, name=f"{experiment.name}/{case.name}")
    try:
        t = time_grid(experiment)
        sig_names = [s.name for s in experiment.inputs]
        sig_values = np.array([s(t) for s in experiment.inputs]).T if sig_names else None
        start = start_values(experiment, case, inst, base)
        controlled = speed is not None and rig == "road"
        inst.initialize(values=start)  # FmuError with the FMU's reason if it refuses
        names = list(inst.outputs)
        out_vr = inst.vr(names)
        in_vr = inst.vr(sig_names)
        if sig_names:
            slopes = np.diff(sig_values, axis=0) / np.diff(t)[:, None]
            order = [1] * len(sig_names)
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
                inst.fmu.setRealInputDerivatives(in_vr, order, list(slopes[k]))
            if controlled:
                err = speed.target - y[k, i_vx]
                inst.fmu.setReal(drive_vr, [f_hold + speed.kp * err + speed.ki * integral])
                integral += err * (t[k + 1] - t[k])
            try:
                st = inst.fmu.doStep(float(t[k]), float(t[k + 1] - t[k]))
            except FMICallException as exc:
                st = exc.status
            if st not in (0, None):
                raise RuntimeError(
                    f"{experiment.name}/{case.name}: doStep at t = {t[k]:.4f} s "
                    f"returned status {st}: " + "; ".join(inst.log.messages(2))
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


class _Silent:
    """A stream that writes nothing (progress of a quiet run)."""

    def write(self, text: str) -> int:
        return len(text)

    def flush(self) -> None:
        pass

    def isatty(self) -> bool:
        return False


def _base(params, variant: str) -> dict:
    return params.for_variant(variant) if params else {}


@dataclass
class RunFailure:
    """A run that did not complete: which, and the FMU's (or the runner's) message."""

    experiment: str
    case: str
    message: str

    @property
    def name(self) -> str:
        return f"{self.experiment}/{self.case}"


#: What a failed run leaves beside the CSVs: ``<experiment>/<case>.failed.txt``.
FAILED_SUFFIX = ".failed.txt"


def write_failure(failure: RunFailure, folder: Path) -> Path:
    """``<folder>/<experiment>/<case>.failed.txt`` with the message, and no CSV of that case
    (an earlier run's would pass for this one's)."""
    sub = Path(folder) / failure.experiment
    sub.mkdir(parents=True, exist_ok=True)
    (sub / f"{failure.case}.csv").unlink(missing_ok=True)
    path = sub / f"{failure.case}{FAILED_SUFFIX}"
    path.write_text(f"{failure.name} failed: {failure.message}\n")
    return path


#: Exceptions of a run that are its failure (recorded, the others go on), not a bug: a step
#: or an initialisation the FMU refuses (RuntimeError, FmuError is a ValueError), a worker
#: process that died (BrokenProcessPool is a RuntimeError).
RUN_ERRORS = (RuntimeError, ValueError)


def _job(args) -> RunResult | Exception:
    """One run; a run-time failure is returned as a plain ValueError (a refused value or
    initialisation) or RuntimeError (a refused step) with its message, not raised: an
    exception crossing the process boundary must unpickle (FmuError does not), or the whole
    pool breaks."""
    fmu, rig, exp, case, speed, unzip, base = args
    try:
        return run_case(fmu, rig, exp, case, speed, unzip, base)
    except RUN_ERRORS as exc:
        kind = ValueError if isinstance(exc, ValueError) else RuntimeError
        return kind(str(exc) or type(exc).__name__)


def run_scenario(
    scenario: Scenario,
    out: str | Path,
    fmus: dict[str, Path],
    *,
    cases=None,
    experiments=None,
    jobs: int | None = None,
    params=None,
    failures: list | None = None,
    check: bool = True,
    quiet: bool = False,
) -> list[RunResult]:
    """Run all (or the chosen) experiments x cases; write CSVs; return the results.

    Every FMU is extracted once into a temporary folder (removed afterwards) shared by the
    runs; :func:`check_runs` checks every case and experiment before the first run (unless
    ``check`` is False: the caller did, :func:`check_scenarios`).

    Parameters
    ----------
    params : h2plant.paramfile.ParamSet, optional
        FMU start values under every case's and experiment's own (``--params FILE``).
    failures : list, optional
        Given: a run that fails (a step or an initialisation the FMU refuses) is appended to
        it as a :class:`RunFailure`, written as ``<experiment>/<case>.failed.txt``
        (:func:`write_failure`) and the other runs go on. Not given: the first failure raises
        (RuntimeError or ValueError with the FMU's message).
    quiet : bool
        No progress lines (a caller that reports its own progress: ``h2plant calibrate``).
    """
    import shutil
    import tempfile

    from fmpy import extract

    cases = list(cases or scenario.cases)
    names = [c.name for c in cases]
    if len(set(names)) != len(names):  # two runs would write the same CSV
        raise ValueError(f"cases {', '.join(names)}: expected each case once")
    exps = (
        [scenario.experiment(e) for e in experiments] if experiments else list(scenario.experiments)
    )
    tmp = Path(tempfile.mkdtemp(prefix="h2plant_fmus_"))
    results = []
    n_failed = len(failures) if failures is not None else 0  # the caller's earlier ones

    def done(r: RunResult) -> None:
        path = write_csv(r, out)
        path.with_name(f"{r.case}{FAILED_SUFFIX}").unlink(missing_ok=True)
        results.append(r)
        progress.step(f"{r.experiment}/{r.case} {r.seconds:.1f} s")

    def failed(task, exc: BaseException) -> None:
        exp, case = task[2], task[3]
        if failures is None:
            raise exc
        text = " ".join(str(exc).split()) or type(exc).__name__
        f = RunFailure(exp.name, case.name, text.removeprefix(f"{exp.name}/{case.name}: "))
        write_failure(f, out)
        failures.append(f)
        progress.step(f"{f.name} FAILED", ok=False)

    try:
        unzipped = {}
        for c in cases:
            v = c.variant(scenario.rig)
            if v not in unzipped:
                unzipped[v] = extract(str(fmus[v]), tmp / v)
        if check:
            check_runs(scenario, fmus, cases, exps, unzipped, params)
        tasks = [
            (
                str(fmus[c.variant(scenario.rig)]),
                scenario.rig,
                e,
                c,
                scenario.speed_control,
                str(unzipped[c.variant(scenario.rig)]),
                _base(params, c.variant(scenario.rig)),
            )
            for e in exps
            for c in cases
        ]
        jobs = min(jobs or os.cpu_count() or 1, len(tasks))
        progress = Progress(len(tasks), f"{scenario.name} runs",
                            stream=_Silent() if quiet else None)
        if jobs == 1:
            for task in tasks:
                r = _job(task)
                if isinstance(r, RunResult):
                    done(r)
                else:
                    failed(task, r)
        else:
            # spawned, not forked (as the sweep's pools, h2plant.sweep.execute): a fork of a
            # process with threads can copy a held lock into the worker, which then waits forever
            with ProcessPoolExecutor(max_workers=jobs,
                                     mp_context=multiprocessing.get_context("spawn")) as pool:
                futures = {pool.submit(_job, task): task for task in tasks}
                try:
                    for fut in as_completed(futures):
                        try:
                            r = fut.result()
                        except RUN_ERRORS as exc:  # the worker died (BrokenProcessPool)
                            r = exc
                        if isinstance(r, RunResult):
                            done(r)
                        else:
                            failed(futures[fut], r)
                except BaseException:
                    for f in futures:
                        f.cancel()
                    raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    order = {(e.name, c.name): i for i, (e, c) in enumerate((e, c) for e in exps for c in cases)}
    results.sort(key=lambda r: order[(r.experiment, r.case)])
    if failures is not None:
        failures[n_failed:] = sorted(failures[n_failed:],
                                     key=lambda f: order[(f.experiment, f.case)])
    return results
