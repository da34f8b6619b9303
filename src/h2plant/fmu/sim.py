"""Drive an h2plant FMU through fmpy's low-level FMI 2.0 API.

The same input convention as :func:`h2plant.reference.simulate_reference`: input row ``k`` is
set before ``fmi2DoStep(t_k, t_{k+1} - t_k)``; outputs are read after initialisation and after
each step. Log messages are captured (:class:`LogRecorder`) so that callers can check them.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["LogRecorder", "FmuInstance", "FmuError", "simulate_cs", "CsResult",
           "parse_solver_stats"]

from fmpy.fmi1 import FMICallException

_EXTRACTED: list[Path] = []  # FMU folders this process extracted itself, removed at exit


def _remove_extracted() -> None:
    import shutil

    while _EXTRACTED:
        shutil.rmtree(_EXTRACTED.pop(), ignore_errors=True)


class FmuError(FMICallException, ValueError):
    """A refused FMI call, with the FMU's own explanation (its logged error messages).

    Still an ``FMICallException`` (``function``, ``status``); also a ``ValueError`` so that the
    command line reports it in one line."""

    def __init__(self, exc: FMICallException, messages: Sequence[str], where: str = ""):
        super().__init__(exc.function, exc.status)
        detail = "; ".join(dict.fromkeys(m for m in messages if m)) or str(exc)
        self.args = (f"{where}: {detail}" if where else detail,)


class LogRecorder:
    """Collects the FMU's log messages; ``callbacks`` is passed to ``fmi2Instantiate``."""

    def __init__(self, echo: bool = False):
        from fmpy.fmi2 import calloc as _calloc
        from fmpy.fmi2 import (
            fmi2CallbackAllocateMemoryTYPE,
            fmi2CallbackFreeMemoryTYPE,
            fmi2CallbackFunctions,
            fmi2CallbackLoggerTYPE,
        )
        from fmpy.fmi2 import free as _free

        self.records: list[tuple[int, str, str]] = []  # (status, category, message)
        self.echo = echo

        def _log(env, name, status, category, message):
            msg = message.decode("utf-8", "replace") if message else ""
            cat = category.decode("utf-8", "replace") if category else ""
            self.records.append((int(status), cat, msg))
            if self.echo:
                print(f"[{cat}] {msg}")

        self._logger = fmi2CallbackLoggerTYPE(_log)  # keep a reference: C holds the pointer
        self.callbacks = fmi2CallbackFunctions()
        self.callbacks.logger = self._logger
        self.callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(_calloc)
        self.callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(_free)

    def messages(self, min_status: int = 0, category: str | None = None) -> list[str]:
        """Messages with status >= ``min_status`` (0 OK, 2 Discard, 3 Error), optionally of one
        category."""
        return [m for s, c, m in self.records
                if s >= min_status and (category is None or c == category)]

    def clear(self) -> None:
        self.records.clear()


class FmuInstance:
    """One instance of an FMU (Co-Simulation or Model Exchange) with named access.

    Parameters
    ----------
    fmu : str or Path
        ``.fmu`` file or unzipped FMU folder.
    interface : {"CoSimulation", "ModelExchange"}
    name : str
        Instance name.
    logging : bool
        ``loggingOn`` of ``fmi2Instantiate`` (all categories on).
    recorder : LogRecorder, optional
        Where log messages go; a new one by default (``self.log``).
    unzip_dir : str or Path, optional
        Folder of an already extracted ``fmu`` (several instances can share it).
    """

    def __init__(self, fmu, *, interface: str = "CoSimulation", name: str = "h2plant",
                 logging: bool = False, recorder: LogRecorder | None = None, unzip_dir=None):
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Model, FMU2Slave

        fmu = Path(fmu)
        self.model_description = md = read_model_description(str(fmu))
        if unzip_dir is None:
            if fmu.is_dir():
                unzip_dir = fmu
            else:
                import atexit

                unzip_dir = extract(str(fmu))
                if not _EXTRACTED:
                    atexit.register(_remove_extracted)
                _EXTRACTED.append(Path(unzip_dir))
        self.unzip_dir = Path(unzip_dir)
        self.log = recorder or LogRecorder()
        self.interface = interface
        ident = (md.coSimulation if interface == "CoSimulation" else md.modelExchange)
        cls = FMU2Slave if interface == "CoSimulation" else FMU2Model
        self.fmu = cls(guid=md.guid, unzipDirectory=str(self.unzip_dir),
                       modelIdentifier=ident.modelIdentifier, instanceName=name)
        self.name = name
        self.fmu.instantiate(callbacks=self.log.callbacks, loggingOn=logging)
        self.vars = {v.name: v for v in md.modelVariables}
        self.inputs = [v.name for v in md.modelVariables if v.causality == "input"]
        self.outputs = [v.name for v in md.modelVariables if v.causality == "output"]
        self.states = [v.name for v in md.modelVariables if v.derivative is None
                       and v.causality == "local" and v.name.startswith("state.")]

    def vr(self, names: Sequence[str]) -> list[int]:
        return [self.vars[n].valueReference for n in names]

    def _call(self, fn, *args):
        """``fn(*args)``; a refusal raises :class:`FmuError` with the FMU's logged reason."""
        n = len(self.log.records)
        try:
            return fn(*args)
        except FMICallException as exc:
            msgs = [m for st, _, m in self.log.records[n:] if st >= 2]
            raise FmuError(exc, msgs, self.name) from None

    def set(self, values: Mapping[str, float]) -> None:
        """Set Real and Integer variables by name (one fmi2SetReal/Integer call each)."""
        unknown = [n for n in values if n not in self.vars]
        if unknown:
            raise ValueError(f"{self.name}: no variable(s) {', '.join(unknown)} in "
                             f"{self.model_description.modelName}")
        reals = {n: v for n, v in values.items() if self.vars[n].type == "Real"}
        ints = {n: v for n, v in values.items() if self.vars[n].type == "Integer"}
        if reals:
            self._call(self.fmu.setReal, self.vr(list(reals)), [float(v) for v in reals.values()])
        if ints:
            self._call(self.fmu.setInteger, self.vr(list(ints)),
                       [int(v) for v in ints.values()])

    def get(self, names: Sequence[str]) -> np.ndarray:
        """Values of Real variables by name."""
        return np.array(self.fmu.getReal(self.vr(names)), dtype=float)

    def initialize(self, start_time: float = 0.0, values: Mapping[str, float] | None = None,
                   tolerance: float | None = None) -> None:
        """setupExperiment, set ``values``, enter and exit initialisation mode."""
        self._call(self.fmu.setupExperiment, tolerance, start_time)
        if values:
            self.set(values)
        self._call(self.fmu.enterInitializationMode)
        self._call(self.fmu.exitInitializationMode)
        if self.interface == "ModelExchange":
            self._call(self.fmu.enterContinuousTimeMode)

    def free(self, unload: bool = True) -> None:
        """Terminate (if possible) and free the instance; ``unload`` also closes the library."""
        try:
            self.fmu.terminate()
        except Exception:  # noqa: BLE001 - already terminated or never initialised
            pass
        if unload:
            self.fmu.freeInstance()
        else:
            self.fmu.fmi2FreeInstance(self.fmu.component)


@dataclass
class CsResult:
    """Co-Simulation run on a communication grid.

    Attributes
    ----------
    t : ndarray, shape (nt,)
    y : ndarray, shape (nt, ny)
        Outputs (names in ``outputs``).
    outputs : list of str
    seconds : float
        Wall time of the stepping loop (initialisation excluded) [s].
    stats : dict
        Solver work counters parsed from the FMU's ``logSolver`` message at termination
        (``steps``, ``rejected``, ``f``, ``J``, ``LU``), empty if logging was off.
    log : LogRecorder
    """

    t: np.ndarray
    y: np.ndarray
    outputs: list[str]
    seconds: float
    stats: dict = field(default_factory=dict)
    log: LogRecorder | None = None


def parse_solver_stats(log: LogRecorder) -> dict:
    """The FMU solver's counters (``steps``, ``rejected``, ``f``, ``J``, ``LU``) from its last
    ``logSolver`` statistics message in ``log``; empty if there is none."""
    import re

    for msg in reversed(log.messages(category="logSolver")):
        if msg.startswith("solver statistics"):
            return {k: int(v) for v, k in re.findall(r"(\d+) (steps|rejected|f|J|LU)", msg)}
    return {}


def simulate_cs(fmu, t, u=None, values: Mapping[str, float] | None = None, *,
                outputs: Sequence[str] | None = None, solver_stats: bool = True,
                unzip_dir=None, interpolate: bool = False) -> CsResult:
    """Run the FMU's Co-Simulation interface on the grid ``t``.

    Parameters
    ----------
    fmu : str or Path
        ``.fmu`` file or unzipped folder.
    t : array_like, shape (nt,)
        Communication points [s].
    u : array_like, shape (nu,), (nt - 1, nu) or (nt, nu), optional
        Inputs in the FMU's input order; row ``k`` is held on ``[t_k, t_{k+1})`` (or, with
        ``interpolate``, the value at ``t_k``).
    values : mapping, optional
        Parameters (and solver parameters) set before initialisation.
    outputs : sequence of str, optional
        Variables to record (default: all outputs).
    solver_stats : bool
        Enable the ``logSolver`` category to collect work counters.
    interpolate : bool
        Hand the inputs over as ramps (FMI 2.0 input interpolation): before each step the slope
        to the next row is set with ``fmi2SetRealInputDerivatives``, so the FMU sees the
        piecewise-linear interpolant of the rows (zero slope on the last step of an
        ``(nt - 1, nu)`` input). Default: held (zero-order hold).

    Returns
    -------
    CsResult
    """
    t = np.asarray(t, dtype=float).ravel()
    inst = FmuInstance(fmu, unzip_dir=unzip_dir)
    if solver_stats:
        inst.fmu.setDebugLogging(True, ["logSolver"])
    names = list(outputs) if outputs is not None else inst.outputs
    nu = len(inst.inputs)
    if u is None:
        um = None
    else:
        um = np.asarray(u, dtype=float)
        if um.ndim == 1:
            um = np.tile(um, (t.size - 1, 1))
        um = um.reshape(-1, nu)
    in_vr = inst.vr(inst.inputs)
    out_vr = inst.vr(names)
    start = dict(values or {})
    if um is not None and nu:
        start.update(dict(zip(inst.inputs, um[0])))
    inst.initialize(start_time=float(t[0]), values=start)
    y = np.empty((t.size, len(names)))
    y[0] = inst.fmu.getReal(out_vr)
    slopes = None
    if interpolate and um is not None and nu:
        nxt = np.vstack([um[1:], um[-1:]]) if um.shape[0] == t.size - 1 else um[1:]
        slopes = (nxt[: t.size - 1] - um[: t.size - 1]) / np.diff(t)[:, None]
    order = [1] * nu
    tic = time.perf_counter()
    for k in range(t.size - 1):
        if um is not None and nu:
            inst.fmu.setReal(in_vr, list(um[k]))
            if slopes is not None:
                inst.fmu.setRealInputDerivatives(in_vr, order, list(slopes[k]))
        inst.fmu.doStep(float(t[k]), float(t[k + 1] - t[k]))
        y[k + 1] = inst.fmu.getReal(out_vr)
    seconds = time.perf_counter() - tic
    inst.fmu.terminate()
    stats = parse_solver_stats(inst.log)
    inst.fmu.freeInstance()
    return CsResult(t=t, y=y, outputs=names, seconds=seconds, stats=stats, log=inst.log)
