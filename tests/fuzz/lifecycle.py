"""Instance life cycles for the leak and thread tests (``tests/test_leaks.py``,
``tests/test_threads.py``) and ``benchmarks/reliability_fuzz.py``.

:func:`cycles` runs instantiate ... free cycles of five kinds in turn, so that
fmi2FreeInstance is also called after refused calls (fmi2Error) and discarded steps:

0. Co-Simulation: initialise, three steps over a road bump, FMU state get / serialise /
   de-serialise / set / free, terminate, free;
1. fmi2DoStep before initialisation (fmi2Error), free;
2. an out-of-range input in initialisation mode (fmi2Error), free;
3. a step the solver must discard (fmi2Discard, "step failed"), free without terminating;
4. Model Exchange: initialise, derivatives, new states, free without terminating.

:func:`drive` runs one Co-Simulation instance over an input profile and returns its outputs
(for the solo/concurrent comparison).
"""

from __future__ import annotations

import ctypes
import math
import os
from pathlib import Path

import numpy as np

KINDS = 5


def rss_kib() -> int:
    """Resident set size of this process [KiB] (Linux /proc)."""
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") // 1024


def slope_kib_per_1000(samples: list[tuple[int, int]]) -> float:
    """Least-squares slope of (cycle, RSS KiB) samples, in KiB per 1000 cycles."""
    n = np.array([s[0] for s in samples], dtype=float)
    r = np.array([s[1] for s in samples], dtype=float)
    return float(np.polyfit(n, r, 1)[0] * 1000.0)


class Cycler:
    """Life cycles of one FMU through fmpy's low-level API, library loaded once."""

    def __init__(self, fmu, unzip_dir):
        from fmpy import read_model_description
        from fmpy.fmi2 import FMU2Model, FMU2Slave

        from h2plant.fmu.sim import LogRecorder

        md = read_model_description(str(fmu))
        self.md = md
        self.log = LogRecorder()
        self.cs = FMU2Slave(guid=md.guid, unzipDirectory=str(unzip_dir),
                            modelIdentifier=md.coSimulation.modelIdentifier,
                            instanceName="cycle_cs")
        self.me = FMU2Model(guid=md.guid, unzipDirectory=str(unzip_dir),
                            modelIdentifier=md.modelExchange.modelIdentifier,
                            instanceName="cycle_me")
        self.vars = {v.name: v for v in md.modelVariables}
        self.inputs = [v for v in md.modelVariables if v.causality == "input"]
        road = [v for v in self.inputs if v.name.startswith("z_road")] or self.inputs[:1]
        self.road_vr = [v.valueReference for v in road]
        self.bad = next(v for v in self.inputs if v.max is not None and math.isfinite(float(v.max)))
        self.nx = md.numberOfContinuousStates
        self.counts = {"cycles": 0, "error": 0, "discard": 0}

    def close(self):
        self.cs.freeLibrary()
        self.me.freeLibrary()

    def _refused(self, fn, *args):
        from fmpy.fmi1 import FMICallException

        try:
            fn(*args)
        except FMICallException as exc:
            return exc.status
        raise AssertionError(f"{fn.__name__} was expected to be refused")

    def cycle(self, kind: int) -> None:
        from fmpy.fmi2 import fmi2Discard, fmi2Error

        f = self.me if kind == 4 else self.cs
        f.instantiate(callbacks=self.log.callbacks)
        if kind == 1:
            assert self._refused(f.doStep, 0.0, 0.01) == fmi2Error
            self.counts["error"] += 1
        else:
            f.setupExperiment(startTime=0.0)
            f.enterInitializationMode()
            if kind == 2:
                assert self._refused(f.setReal, [self.bad.valueReference],
                                     [float(self.bad.max) * 2.0 + 1.0]) == fmi2Error
                self.counts["error"] += 1
            else:
                f.exitInitializationMode()
                if kind == 0:
                    for k in range(3):
                        f.setReal(self.road_vr, [0.01 * (k == 1)] * len(self.road_vr))
                        f.doStep(0.01 * k, 0.01)
                    st = f.getFMUstate()
                    data = f.serializeFMUstate(st)
                    st2 = f.deSerializeFMUstate(data)
                    f.setFMUstate(st2)
                    f.freeFMUstate(st2)
                    f.freeFMUstate(st)
                    f.terminate()
                elif kind == 3:  # h_min = 1e-13 * 1e300 s: the first internal step fails
                    assert self._refused(f.doStep, 0.0, 1e300) == fmi2Discard
                    self.counts["discard"] += 1
                elif kind == 4:
                    f.enterContinuousTimeMode()
                    x, dx = (ctypes.c_double * self.nx)(), (ctypes.c_double * self.nx)()
                    f.getContinuousStates(x, self.nx)
                    f.getDerivatives(dx, self.nx)
                    f.setContinuousStates(x, self.nx)
                    f.completedIntegratorStep()
        f.fmi2FreeInstance(f.component)
        self.log.clear()
        self.counts["cycles"] += 1


def cycles(fmu, unzip_dir, n: int, *, warmup: int = 200, every: int = 100):
    """``warmup`` + ``n`` cycles (kinds in turn); returns (counts, [(cycle, RSS KiB)])."""
    c = Cycler(fmu, unzip_dir)
    for k in range(warmup):  # allocator pools, ctypes caches
        c.cycle(k % KINDS)
    samples = [(0, rss_kib())]
    for k in range(1, n + 1):
        c.cycle(k % KINDS)
        if k % every == 0:
            samples.append((k, rss_kib()))
    counts = dict(c.counts)
    c.close()
    return counts, samples


def input_profile(md, index: int, t: float) -> dict[str, float]:
    """Inputs of run ``index`` at time t: every input swept sinusoidally inside its range
    from its start value, each run at other frequencies and amplitudes."""
    vals = {}
    for j, v in enumerate(x for x in md.modelVariables if x.causality == "input"):
        start = float(v.start) if v.start is not None else 0.0
        lo = float(v.min) if v.min is not None else -math.inf
        hi = float(v.max) if v.max is not None else math.inf
        w = 2.0 * math.pi * (1.0 + 0.7 * index + 0.3 * j)
        # valve currents over much of their range; roads, forces, steer gently (a few cm,
        # a few hundred N): ordinary driving, not the violent-input matrix
        frac = 0.08 if v.name.startswith("I_") else 0.005
        span = (hi - lo) if math.isfinite(lo) and math.isfinite(hi) else 1.0
        a = frac * span * (1 + index)
        vals[v.name] = min(hi, max(lo, start + a * math.sin(w * t)))  # start at t = 0
    return vals


def drive(fmu, unzip_dir, index: int, steps: int, h: float, barrier=None, times=None):
    """Outputs (steps + 1, ny) and final states of one CS run on :func:`input_profile`."""
    import time

    from h2plant.fmu.sim import FmuInstance

    inst = FmuInstance(fmu, unzip_dir=unzip_dir, name=f"run{index}")
    md = inst.model_description
    names = list(input_profile(md, index, 0.0))
    vr_in = inst.vr(names)
    vr_out = inst.vr(inst.outputs)
    vr_x = inst.vr(inst.states)
    inst.initialize()  # the profile starts at the start values
    y = np.empty((steps + 1, len(vr_out)))
    y[0] = inst.fmu.getReal(vr_out)
    if barrier is not None:
        barrier.wait()
    t0 = time.perf_counter()
    for k in range(steps):
        u = input_profile(md, index, k * h)
        inst.fmu.setReal(vr_in, [u[n] for n in names])
        inst.fmu.doStep(k * h, h)
        y[k + 1] = inst.fmu.getReal(vr_out)
    if times is not None:
        times[index] = (t0, time.perf_counter())
    x = np.array(inst.fmu.getReal(vr_x))
    inst.free()
    return y, x


def extract(fmu) -> Path:
    """Unzip ``fmu`` once (instances of one unzip folder share one loaded library)."""
    from fmpy import extract as _extract

    return Path(_extract(str(fmu)))
