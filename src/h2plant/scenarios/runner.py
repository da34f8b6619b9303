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


def status(message: str) -> None:
    """A progress line on stderr (stdout keeps the results)."""
    print(message, file=sys.stderr, flush=True)


def fmu_guid(path: Path) -> str | None:
    """The GUID in an ``.fmu``'s modelDescription.xml (None if it cannot be read)."""
    import re
    import zipfile

    try:
        with zipfile.ZipFile(path) as zf:
            head = zf.read("modelDescription.xml")[:4096].decode("utf-8", "replace")
    except (OSError, KeyError, zipfile.BadZipFile):
        return None
    m = re.search(r'\bguid="([^"]+)"', head)
    return m.group(1) if m else None


def ensure_fmus(variants, folder: Path, rebuild: bool = False, jobs: int | None = None
                ) -> dict[str, Path]:
    """Paths of the variants' FMUs in ``folder``, building those that are missing or stale
    (GUID differs from the one the current model data, code and recipe give:
    :func:`h2plant.fmu.build.expected_guid`, a hash of those files) -- all if ``rebuild``."""
    from ..fmu.build import build_variants, expected_guid

    folder = Path(folder)
    paths = {v: folder / f"{v}.fmu" for v in variants}
    todo = []
    for v, p in paths.items():
        if rebuild or not p.is_file():
            todo.append(v)
        elif fmu_guid(p) != expected_guid(v):
            status(f"{p} is stale (built from other model data or code): rebuilding it")
            todo.append(v)
    if todo:
        build_variants(todo, folder, jobs=jobs, log=status)
    return paths


def time_grid(experiment: Experiment) -> np.ndarray:
    """Output times [s]: 0, output_interval, ..., duration (a multiple, see spec)."""
    n = int(round(experiment.duration / experiment.output_interval))
    return np.linspace(0.0, n * experiment.output_interval, n + 1)


def start_values(experiment: Experiment, case: Case, inst) -> dict[str, float]:
    """Everything set before initialisation: the case's and the experiment's parameters and
    the inputs' values at t = 0; ValueError if the FMU lacks one of them."""
    values = {**case.start_values(), **experiment.parameters}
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


def check_runs(scenario: Scenario, fmus: dict[str, Path], cases, experiments,
               unzipped: dict | None = None) -> None:
    """Before any run: every plotted output exists, and every FMU accepts every case's and
    experiment's values (ValueError naming the file, the experiment, the case and the FMU's
    reason otherwise)."""
    from ..fmu.sim import FmuInstance

    variants = sorted({c.variant(scenario.rig) for c in cases})
    check_plots(scenario, {v: fmus[v] for v in variants})
    for v in variants:
        inst = FmuInstance(fmus[v], name=v, unzip_dir=(unzipped or {}).get(v))
        try:
            for e in experiments:
                for c in cases:
                    if c.variant(scenario.rig) != v:
                        continue
                    try:
                        inst.set(start_values(e, c, inst))
                    except ValueError as exc:
                        raise ValueError(
                            f"{scenario.file}: experiment {e.name}, case {c.name}: {exc}"
                        ) from None
        finally:
            inst.free()


def run_case(
    fmu: str | Path,
    rig: str,
    experiment: Experiment,
    case: Case,
    speed: SpeedControl | None,
    unzip_dir: str | None = None,
) -> RunResult:
    """One experiment for one case on one FMU (Co-Simulation)."""
    from fmpy.fmi1 import FMICallException

    from ..fmu.sim import FmuInstance

    inst = FmuInstance(fmu, unzip_dir=unzip_dir, name=f"{experiment.name}/{case.name}")
    try:
        t = time_grid(experiment)
        sig_names = [s.name for s in experiment.inputs]
        sig_values = np.array([s(t) for s in experiment.inputs]).T if sig_names else None
        start = start_values(experiment, case, inst)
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


class Progress:
    """A one-line text progress bar on stderr; plain lines when stderr is not a terminal."""

    def __init__(self, total: int, label: str = "runs", width: int = 30, stream=None):
        self.total, self.done, self.label, self.width = total, 0, label, width
        self.stream = stream or sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.t0 = time.perf_counter()
        self._shown = 0
        if self.tty:
            self._draw("")
        else:
            self._line(f"{self.label}: {self.total} to do")

    def _line(self, text: str):
        self.stream.write(text + "\n")
        self.stream.flush()

    def _draw(self, note: str):
        import shutil

        frac = self.done / self.total if self.total else 1.0
        bar = "#" * int(round(frac * self.width))
        elapsed = time.perf_counter() - self.t0
        msg = (
            f"[{bar:<{self.width}}] {self.done}/{self.total} {self.label} "
            f"{elapsed:6.1f} s  {note}"
        )
        msg = msg[: max(20, shutil.get_terminal_size().columns - 1)]
        pad = max(0, self._shown - len(msg))  # blank what a longer line left
        self._shown = len(msg)
        self.stream.write("\r" + msg + " " * pad)
        self.stream.flush()

    def step(self, note: str = ""):
        self.done += 1
        if self.tty:
            self._draw(note)
            if self.done == self.total:
                self.stream.write("\n")
                self.stream.flush()
        else:
            elapsed = time.perf_counter() - self.t0
            self._line(f"[{self.done}/{self.total}] {self.label} {elapsed:.1f} s  {note}".rstrip())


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
    """Run all (or the chosen) experiments x cases; write CSVs; return the results.

    Every FMU is extracted once into a temporary folder (removed afterwards) shared by the
    runs; :func:`check_runs` checks every case and experiment before the first run."""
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
    try:
        unzipped = {}
        for c in cases:
            v = c.variant(scenario.rig)
            if v not in unzipped:
                unzipped[v] = extract(str(fmus[v]), tmp / v)
        check_runs(scenario, fmus, cases, exps, unzipped)
        tasks = [
            (
                str(fmus[c.variant(scenario.rig)]),
                scenario.rig,
                e,
                c,
                scenario.speed_control,
                str(unzipped[c.variant(scenario.rig)]),
            )
            for e in exps
            for c in cases
        ]
        jobs = min(jobs or os.cpu_count() or 1, len(tasks))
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
                try:
                    for fut in as_completed(futures):
                        r = fut.result()
                        write_csv(r, out)
                        results.append(r)
                        progress.step(f"{r.experiment}/{r.case} {r.seconds:.1f} s")
                except BaseException:
                    for f in futures:
                        f.cancel()
                    raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    order = {(e.name, c.name): i for i, (e, c) in enumerate((e, c) for e in exps for c in cases)}
    results.sort(key=lambda r: order[(r.experiment, r.case)])
    return results
