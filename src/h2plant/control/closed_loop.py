"""Closed-loop runs: a discrete-time controller stepping the Co-Simulation FMU through fmpy.

:func:`closed_loop` runs one controller on one excitation: the controller samples the FMU's
outputs every ``controller.dt`` (with optional sensor noise and delay), its currents are held
(zero-order hold) over the next ``fmi2DoStep``, and every recorded output is kept. The FMI calls
go straight to the shared library through fmpy's loaded ctypes functions with preallocated
buffers, so the loop costs little besides the FMU's own solver. :func:`run_cases` runs many
(controller, excitation) cases in parallel processes with a progress bar.
"""

from __future__ import annotations

import math
import multiprocessing
import os
import shutil
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

#: FMU outputs every closed-loop result records (besides the controller's sensors).
RECORD = (
    ["z_body", "roll", "pitch", "az_body", "roll_rate", "pitch_rate"]
    + [f"{k}_{c}" for k in ("az_corner", "stroke", "stroke_vel", "Fz_tyre", "F_susp")
       for c in ("fl", "fr", "rl", "rr")]
)
ROAD_RECORD = ["vx", "ay_body", "yaw_rate", "delta_fl", "delta_fr"]


@dataclass
class ClosedLoopResult:
    """Time series of one closed-loop run.

    ``t`` (nt,) [s]; ``y`` (nt, ny) outputs named ``names``; ``u`` (nt, 8) the currents the
    controller commanded (row k held over [t_k, t_k+1)); ``cpu`` [s] process time of the
    stepping loop; ``status`` ``"ok"`` or ``"failed"`` with ``message``.
    """

    case: str
    controller: str
    excitation: str
    variant: str
    t: np.ndarray
    names: list[str]
    y: np.ndarray
    u: np.ndarray
    cpu: float = 0.0
    status: str = "ok"
    message: str = ""
    info: dict = field(default_factory=dict)

    def __getitem__(self, name: str) -> np.ndarray:
        if name in self.names:
            return self.y[:, self.names.index(name)]
        if name.startswith("I_valve_"):
            return self.u[:, int(name.rsplit("_", 1)[1]) - 1]
        raise KeyError(f"{name!r}: not recorded; recorded: {', '.join(self.names)}")

    def as_dict(self) -> dict[str, np.ndarray]:
        d = {n: self.y[:, i] for i, n in enumerate(self.names)}
        d.update({f"I_valve_{k + 1}": self.u[:, k] for k in range(self.u.shape[1])})
        return d


class _Raw:
    """Preallocated ctypes buffers around fmpy's loaded FMI functions."""

    def __init__(self, fmu, vrs_in, vrs_out):
        from fmpy.fmi2 import fmi2Integer, fmi2Real, fmi2ValueReference

        f = fmu._functions
        self._set, self._get, self._do = f["fmi2SetReal"], f["fmi2GetReal"], f["fmi2DoStep"]
        self._set_der = f["fmi2SetRealInputDerivatives"]
        self._c = fmu.component
        self._vr_in = (fmi2ValueReference * len(vrs_in))(*vrs_in)
        self._order = (fmi2Integer * max(len(vrs_in), 1))(*([1] * len(vrs_in)))
        self._der = (fmi2Real * max(len(vrs_in), 1))()
        self.udot = np.ctypeslib.as_array(self._der)[: len(vrs_in)]  # slopes [unit/s]
        self._vr_out = (fmi2ValueReference * len(vrs_out))(*vrs_out)
        self._in = (fmi2Real * max(len(vrs_in), 1))()
        self._out = (fmi2Real * max(len(vrs_out), 1))()
        self.u = np.ctypeslib.as_array(self._in)[: len(vrs_in)]
        self.y = np.ctypeslib.as_array(self._out)[: len(vrs_out)]
        self._nin, self._nout = len(vrs_in), len(vrs_out)

    def set(self) -> int:
        return self._set(self._c, self._vr_in, self._nin, self._in)

    def set_derivatives(self) -> int:
        """Hand ``udot`` over as the inputs' first derivatives (FMI 2.0 interpolation)."""
        return self._set_der(self._c, self._vr_in, self._nin, self._order, self._der)

    def get(self) -> int:
        return self._get(self._c, self._vr_out, self._nout, self._out)

    def step(self, t, h) -> int:
        return self._do(self._c, t, h, 1)


def _check_noise(noise, names):
    if noise is None:
        return {}
    out = {}
    for k, v in dict(noise).items():
        if k not in names:
            raise ValueError(f"noise: {k!r} is not a sensor the controller reads "
                             f"(its inputs: {', '.join(names)})")
        if not (math.isfinite(v) and v >= 0):
            raise ValueError(f"noise[{k!r}] = {v!r}: expected a standard deviation >= 0")
        out[k] = float(v)
    return out


def _delay_steps(delay, dt):
    """``(n, f)``: a sensor delay of ``(n + f) dt`` with ``0 <= f < 1``."""
    if not (math.isfinite(delay) and 0 <= delay <= 1.0):
        raise ValueError(f"delay = {delay!r}: expected a sensor delay in [0, 1] s")
    q = delay / dt
    n = int(math.floor(q + 1e-9))
    f = q - n
    return n, (0.0 if f < 1e-9 else f)


def _delayed(hist, n, f):
    """The sample ``(n + f)`` steps old from the history list (newest last, at least
    ``n + 2`` long when ``f > 0``, ``n + 1`` otherwise; its oldest entry is dropped here).

    Indexed from the newest end: a pop from the front of the history of ``n + 1`` samples
    that ``closed_loop`` used to keep returned the sample ``n + 1`` steps old, so the
    campaign's "2 ms" delay was 4 ms."""
    y = hist[-1 - n] if f == 0.0 else (1 - f) * hist[-1 - n] + f * hist[-2 - n]
    hist.pop(0)
    return y


def closed_loop(fmu, controller, excitation, *, noise=None, delay: float = 0.0, seed: int = 0,
                record=None, start_values=None, speed_control=(2000.0, 600.0),
                unzip_dir=None, case: str | None = None) -> ClosedLoopResult:
    """Run ``controller`` on the Co-Simulation ``fmu`` under ``excitation``.

    Parameters
    ----------
    fmu : path of an H2 ``.fmu`` (or its unzipped folder).
    controller : a :class:`~h2plant.control.controllers.Controller` (``dt``, ``inputs``,
        ``outputs``, ``reset()``, ``step(t, y)``).
    excitation : a :class:`~h2plant.control.manoeuvres.Excitation`.
    noise : ``{sensor name: standard deviation}`` of white noise added to the samples.
    delay : sensor delay [s] (>= 0). A delay between two samples is read by linear
        interpolation between them (the noisy samples), as a sensor sampled faster than the
        controller would give it.
    seed : seed of the noise.
    record : extra FMU outputs to record.
    start_values : FMU parameters set before initialisation (after the excitation's).
    speed_control : ``(kp [N s/m], ki [N/m])`` of the PI on ``F_drive`` (road rig).
    """
    from ..fmu.sim import FmuInstance

    dt = float(controller.dt)
    n = int(round(excitation.duration / dt))
    if n < 1 or abs(n * dt - excitation.duration) > 1e-9 * max(1.0, excitation.duration):
        raise ValueError(f"excitation {excitation.name!r}: duration {excitation.duration} s is "
                         f"not a whole number of controller steps of {dt} s")
    if not (math.isfinite(delay) and delay >= 0):
        raise ValueError(f"delay = {delay!r}: expected a delay >= 0 s")
    n_delay, frac = _delay_steps(delay, dt)
    noise = _check_noise(noise, controller.inputs)
    inst = FmuInstance(fmu, unzip_dir=unzip_dir, name=case or "closed-loop")
    try:
        rig = "road" if "F_drive" in inst.inputs else "poster"
        variant = inst.model_description.modelName
        for name in controller.inputs:
            if name not in inst.outputs:
                raise ValueError(f"controller {controller.name!r} reads {name!r}, which is not an "
                                 f"output of {Path(fmu).name}")
        for name in controller.outputs:
            if name not in inst.inputs:
                raise ValueError(f"controller {controller.name!r} writes {name!r}, which is not an "
                                 f"input of {Path(fmu).name}")
        t = np.arange(n + 1) * dt
        ex_inputs = excitation.inputs(t)
        for name in ex_inputs:
            if name not in inst.inputs:
                raise ValueError(f"excitation {excitation.name!r} drives {name!r}, which is not "
                                 f"an input of {Path(fmu).name}")
        values = {**excitation.start_values(rig), **(start_values or {})}
        unknown = [k for k in values if k not in inst.vars]
        if unknown:
            raise ValueError(f"{Path(fmu).name} has no variable {unknown[0]!r}")
        names = list(dict.fromkeys(
            [r for r in RECORD + (ROAD_RECORD if rig == "road" else []) if r in inst.outputs]
            + list(controller.inputs) + list(record or [])))
        for r in names:
            if r not in inst.outputs:
                raise ValueError(f"record: {r!r} is not an output of {Path(fmu).name}")
        in_names = list(controller.outputs) + list(ex_inputs)
        if rig == "road":
            in_names.append("F_drive")
        if hasattr(controller, "attach_preview"):  # a controller with road preview
            controller.attach_preview(excitation)
        controller.reset()
        I0 = np.asarray(controller.step(0.0, np.zeros(len(controller.inputs))), float)
        controller.reset()
        start = dict(values)
        start.update(dict(zip(controller.outputs, I0)))
        start.update({k: float(v[0]) for k, v in ex_inputs.items()})
        inst.log.clear()
        try:
            inst.initialize(values=start)
        except Exception as exc:  # noqa: BLE001 - report the FMU's own message
            msgs = "; ".join(inst.log.messages(2)) or str(exc)
            raise ValueError(f"{Path(fmu).name} refused the start of {excitation.name!r}: "
                             f"{msgs}") from None
        raw = _Raw(inst.fmu, inst.vr(in_names), inst.vr(names))
        i_sens = np.array([names.index(s) for s in controller.inputs], int)
        sd = np.array([noise.get(s, 0.0) for s in controller.inputs])
        rng = np.random.default_rng(seed)
        ex_cols = [np.asarray(v, float) for v in ex_inputs.values()]
        nc = len(controller.outputs)
        Y = np.empty((n + 1, len(names)))
        U = np.empty((n + 1, nc))
        raw.get()
        Y[0] = raw.y
        hist = [Y[0, i_sens].copy()] * (n_delay + 1 + (frac > 0))
        if rig == "road":
            kp, ki = speed_control
            f_hold = float(inst.get(["F_drive_eq"])[0])
            i_vx = names.index("vx")
            target = excitation.speed or float(inst.get(["v0"])[0])
            integral = 0.0
        tic = time.process_time()
        for k in range(n):
            sample = Y[k, i_sens] + (sd * rng.standard_normal(sd.size) if noise else 0.0)
            hist.append(sample)
            y_ctrl = _delayed(hist, n_delay, frac)
            I = controller.step(t[k], y_ctrl)
            U[k] = I
            raw.u[:nc] = I
            for j, col in enumerate(ex_cols):  # sampled road / steer: handed over as ramps
                raw.u[nc + j] = col[k]
                raw.udot[nc + j] = (col[k + 1] - col[k]) / (t[k + 1] - t[k])
            if rig == "road":
                err = target - Y[k, i_vx]
                raw.u[-1] = f_hold + kp * err + ki * integral
                integral += err * dt
            if raw.set() > 1 or (ex_cols and raw.set_derivatives() > 1):
                raise RuntimeError(f"fmi2SetReal refused the inputs at t = {t[k]:.4f} s: "
                                   + "; ".join(inst.log.messages(2)))
            status = raw.step(t[k], t[k + 1] - t[k])  # as fmu.sim: ends exactly on t[k+1]
            if status > 1:
                raise RuntimeError(f"fmi2DoStep at t = {t[k]:.4f} s returned status {status}: "
                                   + "; ".join(inst.log.messages(2)))
            raw.get()
            Y[k + 1] = raw.y
        U[n] = U[n - 1]
        cpu = time.process_time() - tic
    finally:
        inst.free()
    return ClosedLoopResult(case=case or f"{controller.name}/{excitation.name}",
                            controller=controller.name, excitation=excitation.name,
                            variant=variant, t=t, names=names, y=Y, u=U, cpu=cpu)


@dataclass
class Case:
    """One closed-loop case: a controller recipe, a variant's FMU and an excitation."""

    name: str
    fmu: str
    excitation: object
    controller: str  # design name, or "passive" for a reference car with no valves
    variant: str = "H2Poster"
    options: dict = field(default_factory=dict)
    noise: dict | None = None
    delay: float = 0.0
    dt: float = 0.002
    seed: int = 0
    speed_control: tuple = (2000.0, 600.0)  # (kp [N s/m], ki [N/m]) of the road rig's PI
    start_values: dict = field(default_factory=dict)  # FMU parameters of this run's plant
    condition: str = "nominal"  # robustness condition the run belongs to
    label: str = ""  # name in the tables (default: the current or the controller)


class _Passive:
    """Stands in for a controller on a car without valves (the reference car)."""

    name = "passive"
    inputs: list = []
    outputs: list = []

    def __init__(self, dt):
        self.dt = dt

    def reset(self):
        pass

    def step(self, t, y):
        return np.zeros(0)


#: FMU start values every closed-loop run of the campaign sets first. Empty: the campaign runs
#: at the trace defaults, not at the task preset (``{"solver_preset": 1}``), although the preset
#: keeps every indicator of its roads within 0.27 % of trace (benchmarks/RESULTS_preset.md):
#: the targets are judged on gains with margins finer than that (the comfort target held by
#: 0.03 points of 15 % on the calibrated plant), which the preset's error could move either way.
CAMPAIGN_START_VALUES: dict = {}


class CurrentSchedule:
    """Plays a precomputed schedule of the eight currents (open loop), e.g. the clairvoyant
    bound's, through :func:`closed_loop`: row k of ``currents`` (n, 8) [A] over [t_k, t_k+1)."""

    name = "schedule"
    inputs: list = []

    def __init__(self, dt, currents):
        from .controllers import VALVES

        self.dt = float(dt)
        self.currents = np.asarray(currents, float)
        if self.currents.ndim != 2 or self.currents.shape[1] != 8:
            raise ValueError(f"currents: shape {self.currents.shape}: expected (n, 8)")
        self.outputs = list(VALVES)
        self._k = 0

    def reset(self):
        self._k = 0

    def step(self, t, y):
        k = min(int(round(t / self.dt)), self.currents.shape[0] - 1)
        return self.currents[k]


def make_controller(case: Case):
    """The controller of a case: ``passive`` (no valves), ``schedule`` (options
    ``currents``), or a design of :func:`~h2plant.control.controllers.design`."""
    from .controllers import design

    if case.controller == "passive":
        return _Passive(case.dt)
    if case.controller == "schedule":
        return CurrentSchedule(case.dt, case.options["currents"])
    return design(case.controller, case.variant, case.dt, **case.options)


def _failed(case: Case, exc: BaseException) -> ClosedLoopResult:
    return ClosedLoopResult(case=case.name, controller=case.controller,
                            excitation=case.excitation.name, variant=case.variant,
                            t=np.zeros(0), names=[], y=np.zeros((0, 0)), u=np.zeros((0, 8)),
                            status="failed", message=f"{type(exc).__name__}: {exc}")


def _run(case: Case, unzip_dir: str | None):
    try:
        ctrl = make_controller(case)
        return closed_loop(case.fmu, ctrl, case.excitation, noise=case.noise, delay=case.delay,
                           seed=case.seed, unzip_dir=unzip_dir, case=case.name,
                           speed_control=case.speed_control,
                           start_values={**CAMPAIGN_START_VALUES, **case.start_values})
    except Exception as exc:  # noqa: BLE001 - a failed case is recorded, the others go on
        return _failed(case, exc)


def _worker(args):
    case, unzip_dir = args
    return _run(case, unzip_dir)


def run_cases(cases, jobs: int | None = None, progress: bool = True) -> list[ClosedLoopResult]:
    """Run the cases (in ``jobs`` processes; default the CPU count) in the given order."""
    from fmpy import extract

    from ..progress import Progress

    cases = list(cases)
    if jobs is not None and (not isinstance(jobs, int) or jobs < 1):
        raise ValueError(f"jobs = {jobs!r}: expected a whole number >= 1")
    jobs = min(jobs or os.cpu_count() or 1, max(len(cases), 1))
    unzipped = {}
    try:
        for c in cases:  # one extraction per FMU, shared by the worker processes
            if c.fmu not in unzipped:
                unzipped[c.fmu] = extract(str(c.fmu))
        bar = Progress(len(cases), "closed-loop runs") if progress else None
        results: dict[int, ClosedLoopResult] = {}
        tasks = [(c, unzipped[c.fmu]) for c in cases]
        if jobs == 1:
            for i, task in enumerate(tasks):
                results[i] = _worker(task)
                if bar:
                    bar.step(f"{cases[i].name} {results[i].cpu:.1f} s",
                             ok=results[i].status == "ok")
        else:
            # spawned, not forked (as the sweep's and the scenario runner's pools): a fork of a
            # process with threads can copy a held lock into the worker, which then hangs
            with ProcessPoolExecutor(max_workers=jobs,
                                     mp_context=multiprocessing.get_context("spawn")) as pool:
                futs = {pool.submit(_worker, task): i for i, task in enumerate(tasks)}
                for fut in as_completed(futs):
                    i = futs[fut]
                    try:
                        results[i] = fut.result()
                    except BrokenProcessPool as exc:  # the worker died (memory, a signal)
                        results[i] = _failed(cases[i], exc)
                    if bar:
                        bar.step(f"{cases[i].name} {results[i].cpu:.1f} s",
                             ok=results[i].status == "ok")
    finally:
        for d in unzipped.values():
            shutil.rmtree(d, ignore_errors=True)
    return [results[i] for i in range(len(cases))]
