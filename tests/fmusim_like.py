"""A Model Exchange master that behaves like Reference-FMUs' ``fmusim`` 0.0.39 with CVODE.

CI cannot download ``fmusim``, so this driver re-enacts what its ME loop does
(``fmusim/FMI2MESimulation.c`` and ``fmusim/FMICVode.c`` of modelica/Reference-FMUs v0.0.39),
with fmpy's own SUNDIALS CVODE (``fmpy.sundials.CVodeSolver``, the same BDF + dense solver
+ root-finding set-up as fmusim's):

- CVODE BDF, dense linear solver, rtol 1e-4 by default, atol = nominal x rtol, root finding on
  all event indicators, **no** step bound (fmusim never calls ``CVodeSetMaxStep``), CVODE's
  default of 500 steps per call;
- ``CVode(..., CV_NORMAL)`` to each output point (or the next time event), which may step past
  it and interpolate back;
- after a root, a time event or a step event: ``fmi2EnterEventMode``, ``fmi2NewDiscreteStates``
  until no new discrete states are needed, ``fmi2EnterContinuousTimeMode``, and **only if**
  one of those calls reported ``valuesOfContinuousStatesChanged`` or
  ``nominalsOfContinuousStatesChanged``: ``CVodeReInit`` from the FMU's states. Otherwise CVODE
  goes on with the step it has already taken.

fmpy's ``simulate_fmu`` resets CVODE at every event, which is why it cannot show an FMU whose
events fail to restart a master that waits to be told.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

__all__ = ["FmusimResult", "simulate_me_fmusim"]


@dataclass
class FmusimResult:
    """Outputs at the recorded times (fmusim records before and after every event)."""

    time: np.ndarray                      # [s], (n,)
    values: dict[str, np.ndarray]         # name -> (n,)
    events: int = 0                       # event iterations handled after the start
    resets: int = 0                       # of them, those where the FMU asked for a restart
    event_times: list[float] = field(default_factory=list)  # [s]

    def __getitem__(self, name: str) -> np.ndarray:
        return self.values[name]


def simulate_me_fmusim(fmu, *, stop_time: float, output_interval: float,
                       start_values: Mapping[str, float] | None = None,
                       output: Sequence[str] = ("z_body",), tolerance: float = 1e-4,
                       max_num_steps: int = 500,
                       honour_restart_flags: bool = True) -> FmusimResult:
    """Run ``fmu`` through Model Exchange the way ``fmusim --interface-type me --solver cvode``
    does.

    Parameters
    ----------
    fmu : str or Path
        The ``.fmu`` file.
    stop_time : float
        End of the run [s] (the run starts at 0).
    output_interval : float
        Spacing of the regular output points [s] (fmusim ``--output-interval``).
    start_values : mapping, optional
        Parameter values set before initialisation (fmusim ``--start-value``).
    output : sequence of str
        Real variables to record.
    tolerance : float
        CVODE's relative tolerance (fmusim ``--tolerance``; it also goes to
        ``fmi2SetupExperiment``, as fmusim passes it when given).
    max_num_steps : int
        CVODE's internal steps per call (fmusim keeps CVODE's default, 500).
    honour_restart_flags : bool
        False: never re-initialise CVODE, whatever the FMU reports (a control: what fmusim
        did with an FMU that never asked for a restart).

    Returns
    -------
    FmusimResult
    """
    import fmpy.sundials as sundials
    from fmpy import read_model_description
    from fmpy.simulation import Input

    from h2plant.fmu.sim import FmuInstance

    md = read_model_description(str(fmu))
    inst = FmuInstance(fmu, interface="ModelExchange", name="fmusim_like")
    f = inst.fmu
    nx = md.numberOfContinuousStates
    nz = md.numberOfEventIndicators
    vr_out = inst.vr(list(output))
    times: list[float] = []
    rows: list[list[float]] = []
    res = FmusimResult(np.empty(0), {})

    def sample(t: float) -> None:
        times.append(t)
        rows.append(list(f.getReal(vr_out)))

    try:
        inst._call(f.setupExperiment, tolerance, 0.0, stop_time)
        if start_values:
            inst.set(dict(start_values))
        inst._call(f.enterInitializationMode)
        inst._call(f.exitInitializationMode)
        info = f.newDiscreteStates()          # the initial event iteration
        while info[0]:                        # newDiscreteStatesNeeded
            info = f.newDiscreteStates()
        f.enterContinuousTimeMode()
        next_event = info[5] if info[4] else math.inf  # nextEventTime if defined

        solver = sundials.CVodeSolver(
            nx=nx, nz=nz, get_x=f.getContinuousStates, set_x=f.setContinuousStates,
            get_dx=f.getDerivatives, get_z=f.getEventIndicators,
            get_nominals=f.getNominalsOfContinuousStates, set_time=f.setTime,
            input=Input(None, md, None), startTime=0.0, maxStep=math.inf,
            relativeTolerance=tolerance, maxNumSteps=max_num_steps)

        t, n_steps = 0.0, 0
        sample(t)
        while True:
            sample(t)
            if t > stop_time or math.isclose(t, stop_time, rel_tol=0, abs_tol=1e-12):
                break
            regular = (n_steps + 1) * output_interval
            target = min(regular, next_event, stop_time)
            time_event = math.isclose(target, next_event, rel_tol=0, abs_tol=1e-12)
            state_event, _, t = solver.step(t, target)
            f.setTime(t)
            if math.isclose(t, regular, rel_tol=0, abs_tol=1e-12):
                n_steps += 1
            step_event, terminate = f.completedIntegratorStep(True)
            if terminate:
                break
            if state_event or time_event or step_event:
                sample(t)                     # the values before the event
                f.enterEventMode()
                reset = False
                while True:
                    info = f.newDiscreteStates()
                    # (newDiscreteStatesNeeded, terminateSimulation, nominalsChanged,
                    #  valuesChanged, nextEventTimeDefined, nextEventTime)
                    reset |= bool(info[2]) or bool(info[3])
                    if info[1] or not info[0]:
                        break
                f.enterContinuousTimeMode()
                next_event = info[5] if info[4] else math.inf
                res.events += 1
                res.event_times.append(t)
                if reset:
                    res.resets += 1
                    if honour_restart_flags:
                        solver.reset(t)
                if info[1]:
                    break
        del solver
    finally:
        inst.free()
    res.time = np.array(times)
    data = np.array(rows, dtype=float).reshape(len(times), len(vr_out))
    res.values = {name: data[:, k] for k, name in enumerate(output)}
    return res
