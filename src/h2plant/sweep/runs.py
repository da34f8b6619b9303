"""What a worker does: one run = one experiment on one design point, on an FMU that the worker
extracted and instantiated once and resets (``fmi2Reset``) between runs.

An :class:`Experiment` is everything a worker needs besides the FMU and the parameter values:
either a scenario experiment (``model/scenarios/*.toml``: input signals, the case's start
values, the road rig's PI speed controller) or a closed-loop excitation of the control campaign
(``model/control/campaign.toml``: ISO 8608 roads, the sleeping policeman, curving, step steer)
with a controller design. The FMU travels as bytes (:class:`FmuBlob`), so a remote worker
needs no shared file system; each worker process keeps one extracted copy and one instance per
FMU (one per thread running at the same time, for dask workers with several threads) for its
lifetime.

The stepping conventions are those of :func:`h2plant.scenarios.runner.run_case` (inputs at the
step's start, the PI on ``F_drive`` on the road) and :func:`h2plant.control.closed_loop.
closed_loop` (sample, controller, zero-order hold, sensor noise and delay).
"""

from __future__ import annotations

import hashlib
import math
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import kpis as kpi_mod


@dataclass(frozen=True)
class FmuBlob:
    """An FMU file's bytes, named by their SHA-256 (what a worker caches its instance under)."""

    variant: str
    sha256: str
    data: bytes = field(repr=False)

    @classmethod
    def read(cls, variant: str, path) -> FmuBlob:
        data = Path(path).read_bytes()
        return cls(variant, hashlib.sha256(data).hexdigest(), data)


@dataclass(frozen=True)
class Experiment:
    """One experiment of a sweep (picklable, sent with every run).

    ``key`` names it in the results (``"wrap/wrap_1Hz"``, ``"control/iso_C_20"``); ``kind``
    is one of :data:`h2plant.sweep.kpis.KINDS`; ``start`` holds the FMU start values of the
    case and the experiment (the design point's parameters override them).
    """

    key: str
    variant: str
    rig: str
    kind: str
    duration: float  # [s]
    dt: float  # [s] output / controller interval
    start: dict
    frequency: float | None = None  # [Hz] lowest excitation frequency (periodic kind)
    scenario_experiment: object = None  # h2plant.scenarios.spec.Experiment
    speed: object = None  # h2plant.scenarios.spec.SpeedControl (scenario, road rig)
    excitation: object = None  # h2plant.control.manoeuvres.Excitation (closed loop)
    controller: str | None = None
    controller_options: dict = field(default_factory=dict)
    noise: dict = field(default_factory=dict)
    delay: float = 0.0
    seed: int = 0
    speed_control: tuple = (2000.0, 600.0)

    def fingerprint(self) -> dict:
        """What identifies the experiment in a run's input hash (JSON-able)."""
        d = {"key": self.key, "variant": self.variant, "duration": self.duration,
             "dt": self.dt, "start": dict(sorted(self.start.items()))}
        if self.scenario_experiment is not None:
            d["experiment"] = repr(self.scenario_experiment)
            d["speed"] = repr(self.speed)
        if self.excitation is not None:
            ex = self.excitation
            d["excitation"] = {k: repr(v) for k, v in sorted(vars(ex).items()) if k != "tracks"}
            d["controller"] = [self.controller, dict(sorted(self.controller_options.items())),
                               dict(sorted(self.noise.items())), self.delay, self.seed,
                               list(self.speed_control)]
        return d


# -- per-worker FMU instances ----------------------------------------------------------------


class _Loaded:
    """One extracted FMU and its instance, kept for the worker's lifetime."""

    def __init__(self, blob: FmuBlob):
        from ..fmu.sim import FmuInstance

        self.dir = _extracted(blob)
        self.blob_sha = blob.sha256
        self.inst = FmuInstance(self.dir, name=blob.variant, unzip_dir=self.dir)
        self.pressures = [v.name for v in self.inst.model_description.modelVariables
                          if v.causality == "output" and getattr(v, "unit", None) == "Pa"]
        self.used = False
        self.instantiations = 1
        self.resets = 0

    def fresh(self):
        """The instance, reset to its instantiated state (parameters at their defaults)."""
        if self.used:
            st = self.inst.fmu.fmi2Reset(self.inst.fmu.component)
            if st > 1:  # cannot be reset: instantiate anew
                self.reinstantiate()
            else:
                self.resets += 1
        self.used = True
        self.inst.log.clear()
        return self.inst

    def reinstantiate(self):
        from ..fmu.sim import FmuInstance

        try:
            self.inst.fmu.fmi2FreeInstance(self.inst.fmu.component)
        except Exception:  # noqa: BLE001 - a broken instance is dropped either way
            pass
        self.inst = FmuInstance(self.dir, name=self.inst.name, unzip_dir=self.dir)
        self.instantiations += 1
        self.used = False


_LOCK = threading.Lock()
_DIRS: dict[str, str] = {}  # sha256 -> folder this process extracted the FMU into
_IDLE: dict[str, list] = {}  # sha256 -> instances not in use
_ALL: dict[str, list] = {}  # sha256 -> every instance this process made


def _extracted(blob: FmuBlob) -> str:
    import atexit
    import io
    import shutil
    import tempfile
    import zipfile

    with _LOCK:
        if blob.sha256 not in _DIRS:
            d = tempfile.mkdtemp(prefix=f"h2plant_sweep_{blob.variant}_")
            atexit.register(shutil.rmtree, d, True)
            with zipfile.ZipFile(io.BytesIO(blob.data)) as zf:
                zf.extractall(d)
            _DIRS[blob.sha256] = d
        return _DIRS[blob.sha256]


def acquire(blob: FmuBlob) -> _Loaded:
    """An idle instance of ``blob`` in this process (made on first use: one per thread that
    runs at the same time, kept for the process's lifetime and reused by any thread)."""
    with _LOCK:
        idle = _IDLE.setdefault(blob.sha256, [])
        if idle:
            return idle.pop()
    ld = _Loaded(blob)
    with _LOCK:
        _ALL.setdefault(blob.sha256, []).append(ld)
    return ld


def release(ld: _Loaded) -> None:
    with _LOCK:
        _IDLE.setdefault(ld.blob_sha, []).append(ld)


def worker_stats() -> dict:
    """Instances, instantiations and resets of this process's FMUs (tests, benchmark)."""
    with _LOCK:
        return {sha: {"instances": len(v), "instantiations": sum(x.instantiations for x in v),
                      "resets": sum(x.resets for x in v)} for sha, v in _ALL.items()}


# -- one run ---------------------------------------------------------------------------------


class _Raw:
    """fmi2SetReal / fmi2GetReal / fmi2DoStep on preallocated ctypes buffers."""

    def __init__(self, fmu, vrs_in, vrs_out):
        from fmpy.fmi2 import fmi2Real, fmi2ValueReference

        f = fmu._functions
        self._set, self._get, self._do = f["fmi2SetReal"], f["fmi2GetReal"], f["fmi2DoStep"]
        self._c = fmu.component
        self._vr_in = (fmi2ValueReference * max(len(vrs_in), 1))(*vrs_in)
        self._vr_out = (fmi2ValueReference * len(vrs_out))(*vrs_out)
        self._in = (fmi2Real * max(len(vrs_in), 1))()
        self._out = (fmi2Real * len(vrs_out))()
        self.u = np.ctypeslib.as_array(self._in)[: len(vrs_in)]
        self.y = np.ctypeslib.as_array(self._out)
        self._nin, self._nout = len(vrs_in), len(vrs_out)

    def set(self) -> int:
        return self._set(self._c, self._vr_in, self._nin, self._in) if self._nin else 0

    def get(self) -> int:
        return self._get(self._c, self._vr_out, self._nout, self._out)

    def step(self, t, h) -> int:
        return self._do(self._c, t, h, 1)


class RunFailed(RuntimeError):
    """An FMU call of a run returned fmi2Discard, fmi2Error or fmi2Fatal (the FMU's messages)."""


def raise_run_failed(inst, what: str, status: int):
    """Raise :class:`RunFailed` for the call ``what`` of the instance ``inst`` (fmpy's FMU2Slave
    with its ``log``), which returned ``status``, with the FMU's error messages."""
    msgs = "; ".join(dict.fromkeys(inst.log.messages(2))) or "no message logged"
    kind = {2: "fmi2Discard", 3: "fmi2Error", 4: "fmi2Fatal"}.get(status, f"status {status}")
    raise RunFailed(f"{what} returned {kind}: {msgs}")


_CONTROLLERS: dict = {}


def _controller(exp: Experiment):
    from ..control.closed_loop import _Passive
    from ..control.controllers import design

    if exp.controller == "passive":
        return _Passive(exp.dt)
    key = (exp.controller, exp.variant, exp.dt, repr(sorted(exp.controller_options.items())))
    if key not in _CONTROLLERS:
        _CONTROLLERS[key] = design(exp.controller, exp.variant, exp.dt, **exp.controller_options)
    c = _CONTROLLERS[key]
    c.reset()
    return c


def _simulate(inst, exp: Experiment, params: dict):
    """Initialise and step; returns (t, {output: array}). Raises on any refusal."""
    names = list(inst.outputs)
    n = int(round(exp.duration / exp.dt))
    t = np.arange(n + 1) * exp.dt
    road = exp.rig == "road"
    if exp.excitation is None:  # scenario experiment
        sigs = list(exp.scenario_experiment.inputs)
        in_names = [s.name for s in sigs]
        cols = [np.asarray(s(t), float) for s in sigs]
        ctrl = None
        speed = exp.speed if road else None
    else:
        ctrl = _controller(exp)
        ex_inputs = exp.excitation.inputs(t)
        in_names = list(ctrl.outputs) + list(ex_inputs)
        cols = [np.asarray(v, float) for v in ex_inputs.values()]
        speed = None
    if (ctrl is not None or speed is not None) and road:
        in_names.append("F_drive")
    for s in in_names:
        if s not in inst.inputs:
            raise RunFailed(f"{exp.key}: {s!r} is not an input of {exp.variant}")
    start = {**exp.start, **params}
    nc = 0
    if ctrl is not None:
        ctrl.reset()
        I0 = np.asarray(ctrl.step(0.0, np.zeros(len(ctrl.inputs))), float)
        ctrl.reset()
        nc = len(ctrl.outputs)
        start.update(dict(zip(ctrl.outputs, I0)))
        i_sens = np.array([names.index(s) for s in ctrl.inputs], int)
        sd = np.array([exp.noise.get(s, 0.0) for s in ctrl.inputs])
        rng = np.random.default_rng(exp.seed)
        n_delay = int(round(exp.delay / exp.dt))
    names_in_ex = in_names[nc:len(in_names) - (1 if (ctrl is not None or speed is not None)
                                                and road else 0)]
    start.update({k: float(c[0]) for k, c in zip(names_in_ex, cols)})
    try:
        inst.initialize(values=start)
    except Exception as exc:  # noqa: BLE001 - the FMU's own reason is in the message
        raise RunFailed(f"initialisation refused: {exc}") from None
    raw = _Raw(inst.fmu, inst.vr(in_names), inst.vr(names))
    Y = np.empty((n + 1, len(names)))
    raw.get()
    Y[0] = raw.y
    if road and (ctrl is not None or speed is not None):
        if speed is not None:
            kp, ki, target = speed.kp, speed.ki, speed.target
        else:
            kp, ki = exp.speed_control
            target = exp.excitation.speed or float(inst.get(["v0"])[0])
        f_hold = float(inst.get(["F_drive_eq"])[0])
        i_vx = names.index("vx")
        integral = 0.0
        pi = True
    else:
        pi = False
    if ctrl is not None:
        hist = [Y[0, i_sens].copy()] * (n_delay + 1)
    for k in range(n):
        if ctrl is not None:
            sample = Y[k, i_sens] + (sd * rng.standard_normal(sd.size) if exp.noise else 0.0)
            hist.append(sample)
            y_ctrl = hist.pop(0) if n_delay else hist.pop()
            raw.u[:nc] = ctrl.step(t[k], y_ctrl)
        for j, col in enumerate(cols):
            raw.u[nc + j] = col[k]
        if pi:
            err = target - Y[k, i_vx]
            raw.u[-1] = f_hold + kp * err + ki * integral
            integral += err * exp.dt
        st = raw.set()
        if st > 1:
            raise_run_failed(inst, f"fmi2SetReal at t = {t[k]:.4f} s", st)
        st = raw.step(t[k], t[k + 1] - t[k])
        if st > 1:
            raise_run_failed(inst, f"fmi2DoStep at t = {t[k]:.4f} s", st)
        raw.get()
        Y[k + 1] = raw.y
    return t, {nm: Y[:, i] for i, nm in enumerate(names)}


def run_one(blob: FmuBlob, exp: Experiment, params: dict, kpis: list[str]) -> dict:
    """One run on this worker's instance of ``blob``: a row ``{kpi: value, "status",
    "message", "wall_time", "sim_time", "finished"}`` (``finished``: the worker's clock, s since
    the epoch). A refused parameter, a failed initialisation or a
    discarded step gives ``status = "failed"`` and the FMU's message, never an exception."""
    tic = time.perf_counter()
    row: dict = dict.fromkeys(kpis, math.nan)
    sim = 0.0
    ld = None
    try:
        ld = acquire(blob)
        inst = ld.fresh()
        t0 = time.perf_counter()
        try:
            t, y = _simulate(inst, exp, params)
        finally:
            sim = time.perf_counter() - t0
            try:
                inst.fmu.fmi2Terminate(inst.fmu.component)
            except Exception:  # noqa: BLE001 - reset follows anyway
                pass
        row.update(kpi_mod.compute(kpis, exp.kind, t, y, frequency=exp.frequency,
                                   pressure_outputs=ld.pressures))
        bad = [k for k in kpis if not np.isfinite(row[k])]
        row.update(status="ok", message="" if not bad else "not finite: " + ", ".join(bad))
    except Exception as exc:  # noqa: BLE001 - recorded; the sweep goes on
        msg = str(exc) if isinstance(exc, RunFailed) else f"{type(exc).__name__}: {exc}"
        row.update(status="failed", message=msg[:2000])
    finally:
        if ld is not None:
            release(ld)
    row["sim_time"] = sim
    row["wall_time"] = time.perf_counter() - tic
    row["finished"] = time.time()
    return row


def warm_up() -> None:
    """Import what a run needs (for a dask worker started by spawn, before timing it)."""
    from ..fmu import sim  # noqa: F401
    from ..ride import kpi  # noqa: F401


def run_batch(blob: FmuBlob, exp: Experiment, batch: list[tuple[str, dict]],
              kpis: list[str]) -> list[tuple[str, dict]]:
    """Several runs of one experiment: ``[(input hash, params)] -> [(input hash, row)]``."""
    return [(h, run_one(blob, exp, p, kpis)) for h, p in batch]
