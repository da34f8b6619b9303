"""Accuracy of the FMU's own Co-Simulation solver against an independent tight reference.

For each scenario the FMU (Co-Simulation, its default solver settings unless ``--set`` says
otherwise) runs at one or more communication steps, and a reference computed on the CasADi
model itself (CVODES, BDF with the exact Jacobian of the compiled ODE, states scaled by their
nominal values, rtol = atol = 1e-10 by default) sees **the same inputs**:

* ``--inputs hold`` (default): input row ``k`` is held on ``[t_k, t_{k+1})``, as a master that
  only calls ``fmi2SetReal`` hands it over; the reference restarts at every input change.
* ``--inputs ramp``: the inputs are also given first derivatives
  (``fmi2SetRealInputDerivatives``, only if the FMU declares ``canInterpolateInputs``), so the
  FMU sees ``u_k + (t - t_k) du_k`` with ``du_k = (u_{k+1} - u_k) / h``; the reference
  integrates the same ramps, restarted at every communication point (where the slope changes).

Outputs are compared at the communication points, each with the input that the FMU holds at
that instant (after ``doStep`` from ``t_k``: ``u_k`` held, or the ramp's end value ``u_{k+1}``),
so that feedthrough outputs (``az_body`` depends on the input forces) are aligned.

Metrics (issue 9, item 1):

* body outputs (z_body, roll, pitch, the four strokes):
  ``max |y - y_ref| / max(max |y_ref|, nominal)``, worst signal; bound 1e-3;
* pressures and az_body: ``max |y - y_ref| / (max y_ref - min y_ref)`` (their swing), worst
  signal; bound 1e-2.

``--sweep`` also runs the FMU over rtol = atol = 1e-3 ... 1e-8 and fits the slope of
log10(error) against log10(rtol).

The scenarios (``--case``) are those of issue 9, on slices short enough to run in minutes:
wrap 1 Hz and 5 Hz on H2Poster (``model/scenarios/wrap.toml``), the sleeping policeman and entry
curving at 5 deg on H2Road (``model/scenarios/bump.toml``, ``curving.toml``; the drive force held
at its start value, open loop, so that the reference sees exactly the FMU's inputs), and the
ISO 8608 class C road at 20 m/s of ``model/control/campaign.toml`` on H2Poster and H2Road.

Example::

    python benchmarks/accuracy.py --fmu-dir build/fmu --case wrap_1Hz --case bump --dt 0.001 0.01
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import os
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

# CPU inside fmi2DoStep is measured with time.process_time, which counts every thread of this
# process: NumPy's OpenBLAS worker threads spin after each BLAS call (4.7 % of the samples
# of a perf profile of solver_profile.py on 2 cores), so they are kept to the main thread.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

CORNERS = ("fl", "fr", "rl", "rr")
BODY = ("z_body", "roll", "pitch", *(f"stroke_{c}" for c in CORNERS))
PRESSURE_PREFIXES = ("p_reb_", "p_comp_", "p_acc_", "p_res_")
BODY_BOUND = 1e-3   # issue 9, item 1: body outputs, scaled by max(max|y_ref|, nominal)
SWING_BOUND = 1e-2  # issue 9, item 1: pressures and az_body, of their swing
REF_RTOL = 1e-10
SWEEP_RTOLS = (1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8)


# ---- scenarios -------------------------------------------------------------------------------

@dataclass(frozen=True)
class Case:
    """One accuracy scenario.

    Attributes
    ----------
    name : str
    variant : str
        Plant variant (a key of ``h2plant.plant.VARIANTS``), the FMU ``<variant>.fmu``.
    duration : float
        Simulated time [s] (a slice of the scenario's own duration).
    values : dict
        Parameters set before initialisation (the scenario's).
    signals : callable ``t -> {input name: values}``
        Inputs that change with time (the others stay at their start values).
    source : str
        Where the scenario comes from.
    """

    name: str
    variant: str
    duration: float
    values: Mapping[str, float] = field(default_factory=dict)
    signals: Callable | None = None
    source: str = ""

    def sliced(self, duration: float) -> Case:
        return dataclasses.replace(self, duration=float(duration))


def _scenario_signals(scenario: str, experiment: str):
    from h2plant.scenarios.spec import load_scenario

    exp = load_scenario(scenario).experiment(experiment)
    sigs = list(exp.inputs)

    def signals(t):
        return {s.name: s(t) for s in sigs}

    return exp, signals


def _iso_case(name: str, variant: str, duration: float) -> Case:
    from h2plant.control.manoeuvres import load_campaign

    ex = load_campaign()["excitations"]["iso_C_20"]
    rig = "road" if variant.endswith("Road") else "poster"
    return Case(name, variant, duration, ex.start_values(rig), ex.inputs,
                f"model/control/campaign.toml iso_C_20 (class C, {ex.speed:g} m/s, seed "
                f"{ex.seed}, {ex.taper:g} s fade-in), {rig} rig")


def cases() -> dict[str, Case]:
    """The scenarios of issue 9, by name, with their default slice lengths."""
    out = {}
    for hz, dur in (("1Hz", 2.0), ("5Hz", 1.0)):
        exp, sig = _scenario_signals("wrap", f"wrap_{hz}")
        out[f"wrap_{hz}"] = Case(f"wrap_{hz}", "H2Poster", dur, dict(exp.parameters), sig,
                                 f"model/scenarios/wrap.toml wrap_{hz} (0.02 m), first "
                                 f"{dur:g} s of {exp.duration:g} s")
    exp, sig = _scenario_signals("bump", "bump")
    out["bump"] = Case("bump", "H2Road", 1.5, dict(exp.parameters), sig,
                       "model/scenarios/bump.toml (0.1 m, 10 m/s), F_drive held at its start "
                       f"value, first 1.5 s of {exp.duration:g} s")
    exp, sig = _scenario_signals("curving", "curving_5deg")
    out["curving_5deg"] = Case("curving_5deg", "H2Road", 3.0, dict(exp.parameters), sig,
                               "model/scenarios/curving.toml curving_5deg (ramp 1-2 s), F_drive "
                               f"held at its start value, first 3 s of {exp.duration:g} s")
    out["iso_C_poster"] = _iso_case("iso_C_poster", "H2Poster", 2.0)
    out["iso_C_road"] = _iso_case("iso_C_road", "H2Road", 2.0)
    return out


# ---- inputs ----------------------------------------------------------------------------------

def fmu_starts(fmu, names: Sequence[str]) -> np.ndarray:
    """Start values of ``names`` in the FMU's modelDescription.xml (what the FMU runs with)."""
    from fmpy import read_model_description

    mv = {v.name: v for v in read_model_description(str(fmu)).modelVariables}
    missing = [n for n in names if n not in mv]
    if missing:
        raise ValueError(f"{fmu}: no variable(s) {', '.join(missing)}")
    return np.array([float(mv[n].start) for n in names])


def input_samples(case: Case, spec, fmu, t: np.ndarray) -> np.ndarray:
    """Inputs (nt, nu) in the spec's order at the grid points ``t``: start values, with the
    case's signals sampled at each point."""
    names = [v.name for v in spec.inputs]
    u = np.tile(fmu_starts(fmu, names), (t.size, 1))
    if case.signals is not None:
        for name, val in case.signals(t).items():
            if name not in names:
                raise ValueError(f"case {case.name}: {name!r} is not an input of "
                                 f"{spec.identifier} ({', '.join(names)})")
            u[:, names.index(name)] = np.broadcast_to(val, t.shape)
    return u


def held_and_slopes(u: np.ndarray, t: np.ndarray, mode: str) -> tuple[np.ndarray, np.ndarray]:
    """``(u_k, du_k)`` of each interval: the left samples, and zero slopes (``hold``) or the
    chords to the next sample (``ramp``)."""
    if mode == "hold":
        return u[:-1], np.zeros_like(u[:-1])
    if mode == "ramp":
        return u[:-1], np.diff(u, axis=0) / np.diff(t)[:, None]
    raise ValueError(f"inputs = {mode!r}: expected 'hold' or 'ramp'")


# ---- reference -------------------------------------------------------------------------------

@dataclass
class Reference:
    t: np.ndarray
    x: np.ndarray
    y: np.ndarray         # outputs at t with the input the FMU holds there
    seconds: float
    stats: dict


_FUNCS: dict = {}
# parameters left as inputs of the compiled reference ODE (the others are compiled in as
# numbers): those the cases change, so that one compilation serves every case of a variant
FREE_PARAMS = ("road.bump_height", "road.bump_length", "road.bump_slope_length",
               "road.bump_start", "v0")


def _compiled_functions(spec, p: np.ndarray):
    """ODE f(x, u, q) with its exact Jacobian (q: the FREE_PARAMS of the variant, the other
    parameters fixed at ``p``) and outputs g(x, u, p, ref), compiled to C (cached by
    h2plant.jit). Fixing most parameters keeps the Jacobian to the states and inputs, which is
    what CVODES needs (a Jacobian also over all parameters costs it several times more)."""
    import casadi as ca

    from h2plant.jit import compiled

    names = [v.name for v in spec.params]
    free = [names.index(n) for n in FREE_PARAMS if n in names]
    key = (spec.identifier, tuple(np.delete(p, free)))
    if key in _FUNCS:
        return _FUNCS[key], free
    x = ca.MX.sym("x", spec.nx)
    u = ca.MX.sym("u", spec.nu)
    if not free:
        # the same function, name and code as tests/test_fmu_variants.py's reference, so that
        # h2plant.jit's cache (keyed by the generated code) compiles it once for both
        f0 = compiled(ca.Function(f"vref_{spec.identifier}", [x, u], [spec.ode(x, u, p)],
                                  ["x", "u"], ["xdot"], {"max_num_dir": 1}))
        q = ca.MX.sym("q", 0)
        f = ca.Function(f"accref_ode_{spec.identifier}", [x, u, q], [f0(x, u)])
    else:
        q = ca.MX.sym("q", len(free))
        pp = [ca.MX(float(v)) for v in p]
        for j, i in enumerate(free):
            pp[i] = q[j]
        pv = ca.vertcat(*pp)
        tag = hashlib.sha1(np.delete(p, free).tobytes()).hexdigest()[:10]
        f = compiled(ca.Function(f"accref_ode_{spec.identifier}_{tag}", [x, u, q],
                                 [ca.densify(spec.ode(x, u, pv))], ["x", "u", "q"], ["xdot"],
                                 {"max_num_dir": 1}))
    pa = ca.MX.sym("p", spec.np)
    r = ca.MX.sym("ref", spec.nref)
    g = compiled(ca.Function(f"accref_out_{spec.identifier}", [x, u, pa, r],
                             [ca.densify(spec.out(x, u, pa, r))]), jacobian=False)
    _FUNCS[key] = (f, g)
    return (f, g), free


def reference(spec, p: np.ndarray, t: np.ndarray, u: np.ndarray, mode: str = "hold",
              rtol: float = REF_RTOL) -> Reference:
    """CVODES (BDF, exact Jacobian) on the CasADi model, the FMU's inputs (see module doc).

    Parameters
    ----------
    spec : PlantSpec
    p : ndarray (np,)
        Parameters.
    t : ndarray (nt,)
        Communication points [s].
    u : ndarray (nt, nu)
        Input samples at ``t`` (see :func:`held_and_slopes` for how they are applied).
    mode : ``"hold"`` or ``"ramp"``
    rtol : float
        rtol = atol of CVODES on the states scaled by their nominal values.
    """
    import casadi as ca

    from h2plant.variables import nominals

    (f, g), free = _compiled_functions(spec, p)
    uk, duk = held_and_slopes(u, t, mode)
    scale = nominals(spec.states)
    z = ca.MX.sym("z", spec.nx)
    pu = ca.MX.sym("u", spec.nu)
    pdu = ca.MX.sym("du", spec.nu)
    tau = ca.MX.sym("tau")
    dae = {"x": z, "p": ca.vertcat(pu, pdu), "t": tau,
           "ode": f(scale * z, pu + tau * pdu, p[free]) / scale}
    opts = {"abstol": rtol, "reltol": rtol, "max_num_steps": 10**7,
            "max_step_size": float(np.diff(t).max())}
    x0, ref, res = (np.asarray(v, dtype=float).ravel() for v in spec.init(uk[0], p))
    if not float(res[0]) <= spec.init_tol:
        raise RuntimeError(f"{spec.identifier}: initialisation residual {float(res[0]):.3g}")
    X = np.empty((t.size, spec.nx))
    X[0] = x0
    integrators: dict = {}
    tic = time.perf_counter()
    k, zk, restarts, nsteps = 0, x0 / scale, 0, 0
    while k < t.size - 1:
        end = k + 1
        if mode == "hold":
            while end < t.size - 1 and np.array_equal(uk[end], uk[k]):
                end += 1
        grid = tuple(np.round(t[k + 1:end + 1] - t[k], 12))
        if grid not in integrators:
            integrators[grid] = ca.integrator("F", "cvodes", dae, 0.0, list(grid), opts)
        F = integrators[grid]
        Z = np.asarray(F(x0=zk, p=np.r_[uk[k], duk[k]])["xf"])
        nsteps += int(F.stats()["nsteps"])
        Z = Z.reshape(spec.nx, -1)
        X[k + 1:end + 1] = (Z * scale[:, None]).T
        zk = Z[:, -1]
        restarts += 1
        k = end
    seconds = time.perf_counter() - tic
    # the input the FMU holds at t_j after the step from t_{j-1}: u_{j-1} (+ h du_{j-1})
    u_at = np.vstack([uk[:1], uk + duk * np.diff(t)[:, None]])
    Y = np.array(g.map(t.size)(X.T, u_at.T, p, ref)).T
    return Reference(t, X, Y, seconds, {"restarts": restarts, "rtol": rtol, "steps": nsteps})


def _model_key(spec) -> str:
    """Hash of what the reference depends on: the variant's ODE, output and initialisation
    functions (CasADi's serialisation, deterministic) and its state nominal values -- not the
    FMU's own solver or its defaults."""
    from h2plant.variables import nominals

    h = hashlib.sha256(f"accuracy reference v2 {spec.identifier}".encode())
    for f in (spec.ode, spec.out, spec.init):
        h.update(f.serialize().encode())
    h.update(np.asarray(nominals(spec.states), dtype=float).tobytes())
    return h.hexdigest()


def cached_reference(spec, p: np.ndarray, t: np.ndarray, u: np.ndarray, mode: str,
                     rtol: float, cache_dir: Path | None) -> Reference:
    """:func:`reference`, read from ``cache_dir`` if an identical one (same model functions,
    parameters, grid, inputs, mode and rtol) was computed before; ``None``: no cache."""
    if cache_dir is None:
        return reference(spec, p, t, u, mode, rtol)
    h = hashlib.sha256(_model_key(spec).encode())
    for a in (p, t, u):
        h.update(np.ascontiguousarray(a, dtype=float).tobytes())
    h.update(f"{mode} {rtol!r}".encode())
    path = Path(cache_dir) / f"{spec.identifier}_{h.hexdigest()[:24]}.npz"
    if path.is_file():
        with np.load(path, allow_pickle=False) as z:
            stats = {"restarts": int(z["restarts"]), "rtol": float(z["rtol"]),
                     "steps": int(z["steps"]), "cached": True}
            return Reference(z["t"], z["x"], z["y"], float(z["seconds"]), stats)
    ref = reference(spec, p, t, u, mode, rtol)
    tmp = path.with_suffix(".tmp.npz")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez(tmp, t=ref.t, x=ref.x, y=ref.y, seconds=ref.seconds,
                 restarts=ref.stats["restarts"], rtol=ref.stats["rtol"], steps=ref.stats["steps"])
        tmp.replace(path)
    except OSError as e:  # a read-only or full folder: the reference is still good, just not kept
        print(f"accuracy: --ref-cache {cache_dir}: cannot keep the reference ({e}); going on "
              "without the cache", file=sys.stderr)
    return ref


# ---- FMU -------------------------------------------------------------------------------------

@dataclass
class FmuRun:
    y: np.ndarray
    outputs: list[str]
    seconds: float  # CPU time of this process inside fmi2DoStep [s]
    stats: dict
    step_seconds: np.ndarray | None = None  # wall time of each doStep [s], if asked for


def run_fmu(fmu, spec, t: np.ndarray, u: np.ndarray, values: Mapping[str, float],
            mode: str = "hold", outputs: Sequence[str] | None = None,
            unzip_dir=None, step_times: bool = False) -> FmuRun:
    """The FMU's Co-Simulation on ``t`` with the inputs of :func:`reference`; CPU time
    (``time.process_time``, robust to other load on the machine) inside ``fmi2DoStep`` only,
    and with ``step_times`` the wall time of every doStep; solver counters from the
    ``logSolver`` message."""
    from h2plant.fmu.sim import FmuInstance, parse_solver_stats

    inst = FmuInstance(fmu, unzip_dir=unzip_dir)
    try:
        inst.fmu.setDebugLogging(True, ["logSolver"])
        names_in = [v.name for v in spec.inputs]
        if sorted(names_in) != sorted(inst.inputs):
            raise ValueError(f"{fmu}: inputs {inst.inputs} differ from {spec.identifier}'s")
        uk, duk = held_and_slopes(u, t, mode)
        if mode == "ramp":
            caps = inst.model_description.coSimulation
            if not getattr(caps, "canInterpolateInputs", False):
                raise ValueError(f"{fmu}: inputs = 'ramp' needs canInterpolateInputs = true; "
                                 "this FMU only takes held inputs")
        names = list(outputs) if outputs is not None else inst.outputs
        start = dict(values)
        start.update(dict(zip(names_in, uk[0])))
        inst.initialize(start_time=float(t[0]), values=start)
        vr_in, vr_out = inst.vr(names_in), inst.vr(names)
        order = [1] * len(vr_in)
        comp, do_step = inst.fmu.component, inst.fmu.fmi2DoStep
        y = np.empty((t.size, len(names)))
        y[0] = inst.fmu.getReal(vr_out)
        inside = 0.0
        each = np.empty(t.size - 1) if step_times else None
        for k in range(t.size - 1):
            inst.fmu.setReal(vr_in, list(uk[k]))
            if mode == "ramp":
                inst.fmu.setRealInputDerivatives(vr_in, order, list(duk[k]))
            tic, cpu = time.perf_counter(), time.process_time()
            status = do_step(comp, float(t[k]), float(t[k + 1] - t[k]), 1)
            spent = time.perf_counter() - tic
            inside += time.process_time() - cpu
            if each is not None:
                each[k] = spent
            if status not in (0, None):
                raise RuntimeError(f"{fmu}: doStep at t = {t[k]:.4f} s returned {status}: "
                                   + "; ".join(inst.log.messages(2)))
            y[k + 1] = inst.fmu.getReal(vr_out)
        inst.fmu.terminate()
        stats = parse_solver_stats(inst.log)
    finally:
        inst.fmu.freeInstance()
    return FmuRun(y, names, inside, stats, each)


# ---- metrics ---------------------------------------------------------------------------------

def signal_groups(spec) -> tuple[list[str], list[str]]:
    """(body outputs, swing-scaled outputs: the pressures and az_body) of a variant."""
    names = [v.name for v in spec.outputs]
    body = [n for n in BODY if n in names]
    swing = [n for n in names if n.startswith(PRESSURE_PREFIXES)] + ["az_body"]
    return body, swing


def errors(spec, y: np.ndarray, outputs: Sequence[str], y_ref_all: np.ndarray,
           skip_first: bool = False) -> dict:
    """Per-signal errors and the two worst: ``{"body": (err, name), "swing": (err, name),
    "signals": {name: err}}`` (see the module docstring)."""
    names = [v.name for v in spec.outputs]
    nominal = {v.name: float(v.nominal) for v in spec.outputs}
    body, swing = signal_groups(spec)
    sl = slice(1, None) if skip_first else slice(None)
    per = {}
    for n in body:
        r, v = y_ref_all[sl, names.index(n)], y[sl, list(outputs).index(n)]
        per[n] = float(np.abs(v - r).max() / max(np.abs(r).max(), nominal[n]))
    for n in swing:
        r, v = y_ref_all[sl, names.index(n)], y[sl, list(outputs).index(n)]
        sw = float(r.max() - r.min())
        per[n] = float(np.abs(v - r).max() / max(sw, 1e-9 * nominal[n]))
    worst_b = max(body, key=per.get)
    worst_s = max(swing, key=per.get)
    return {"body": (per[worst_b], worst_b), "swing": (per[worst_s], worst_s), "signals": per}


@dataclass
class CaseResult:
    case: Case
    dt: float
    mode: str
    values: dict
    body: tuple
    swing: tuple
    seconds: float
    stats: dict
    ref_seconds: float
    ref_stats: dict
    sweep: list = field(default_factory=list)  # (rtol, body error, swing error, seconds, stats)
    slopes: dict = field(default_factory=dict)
    reference: Reference | None = None

    @property
    def ok(self) -> bool:
        return self.body[0] <= BODY_BOUND and self.swing[0] <= SWING_BOUND


def fit_slope(rtols, errs) -> float:
    """Least-squares slope of log10(err) against log10(rtol)."""
    x, yv = np.log10(np.asarray(rtols, float)), np.log10(np.maximum(errs, 1e-300))
    return float(np.polyfit(x, yv, 1)[0])


def setup(case: Case, fmu, dt: float):
    """``(spec, t, u, p)`` of a case at communication step ``dt``: the variant, the grid, the
    input samples on it and the parameters the FMU runs with (its start values and the case's).
    """
    from h2plant.plant import VARIANTS

    spec = VARIANTS[case.variant]()
    n = int(round(case.duration / dt))
    if n < 1 or abs(n * dt - case.duration) > 1e-9 * max(1.0, case.duration):
        raise ValueError(f"dt = {dt}: expected a divisor of the duration {case.duration} s")
    t = np.round(np.linspace(0.0, n * dt, n + 1), 12)
    u = input_samples(case, spec, fmu, t)
    pnames = [v.name for v in spec.params]
    unknown = [k for k in case.values if k not in pnames]
    if unknown:
        raise ValueError(f"case {case.name}: {spec.identifier} has no parameter(s) {unknown}")
    p = fmu_starts(fmu, pnames)
    for k, v in case.values.items():
        p[pnames.index(k)] = float(v)
    return spec, t, u, p


def check_case(case: Case, fmu, dt: float, *, mode: str = "hold",
               values: Mapping[str, float] | None = None, ref_rtol: float = REF_RTOL,
               sweep: Sequence[float] = (), ref: Reference | None = None,
               unzip_dir=None, ref_cache: Path | None = None) -> CaseResult:
    """FMU against the reference on one case at communication step ``dt``.

    ``values`` are extra FMU settings (e.g. ``rtol``); nothing set = the FMU's defaults.
    ``sweep``: also run at these rtol = atol values. ``ref``: reuse a reference on the same grid.
    ``ref_cache``: folder of cached references (see :func:`cached_reference`).
    """
    spec, t, u, p = setup(case, fmu, dt)
    if ref is None:
        ref = cached_reference(spec, p, t, u, mode, ref_rtol, ref_cache)
    body, swing = signal_groups(spec)
    outs = body + swing
    fmu_values = {**case.values, **(values or {})}
    run = run_fmu(fmu, spec, t, u, fmu_values, mode, outs, unzip_dir)
    e = errors(spec, run.y, outs, ref.y)
    res = CaseResult(case, dt, mode, dict(values or {}), e["body"], e["swing"], run.seconds,
                     run.stats, ref.seconds, ref.stats, reference=ref)
    for rtol in sweep:
        r = run_fmu(fmu, spec, t, u, {**fmu_values, "rtol": rtol, "atol": rtol}, mode, outs,
                    unzip_dir)
        es = errors(spec, r.y, outs, ref.y)
        res.sweep.append((rtol, es["body"][0], es["swing"][0], r.seconds, r.stats))
    if len(res.sweep) >= 2:
        rt = [s[0] for s in res.sweep]
        res.slopes = {"body": fit_slope(rt, [s[1] for s in res.sweep]),
                      "swing": fit_slope(rt, [s[2] for s in res.sweep])}
    return res


# ---- report ----------------------------------------------------------------------------------

def _stats_text(stats: dict) -> str:
    return ", ".join(f"{k} {v}" for k, v in stats.items())


def table(results: Sequence[CaseResult]) -> str:
    """Markdown table of the results."""
    lines = ["| case | variant | dt [ms] | inputs | body error (worst) | pressures/az error "
             "(worst) | bounds | doStep [s] | x real time | FMU work | reference |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        ok = "met" if r.ok else "**missed**"
        lines.append(
            f"| {r.case.name} | {r.case.variant} | {r.dt * 1e3:g} | {r.mode} | "
            f"{r.body[0]:.2e} ({r.body[1]}) | {r.swing[0]:.2e} ({r.swing[1]}) | {ok} | "
            f"{r.seconds:.3f} | {r.case.duration / r.seconds:.1f} | {_stats_text(r.stats)} | "
            f"CVODES rtol {r.ref_stats['rtol']:g}, {r.ref_stats['restarts']} restarts, "
            f"{r.ref_seconds:.1f} s |")
    return "\n".join(lines)


def sweep_table(results: Sequence[CaseResult]) -> str:
    lines = ["| case | dt [ms] | rtol | body error | pressures/az error | doStep [s] | "
             "steps | f |", "|---|---|---|---|---|---|---|---|"]
    for r in results:
        for rtol, eb, es, sec, st in r.sweep:
            lines.append(f"| {r.case.name} | {r.dt * 1e3:g} | {rtol:.0e} | {eb:.2e} | {es:.2e} |"
                         f" {sec:.3f} | {st.get('steps', '')} | {st.get('f', '')} |")
        if r.slopes:
            lines.append(f"| {r.case.name} | {r.dt * 1e3:g} | **slope** | "
                         f"**{r.slopes['body']:.2f}** | **{r.slopes['swing']:.2f}** | | | |")
    return "\n".join(lines)


def on_variant(case: Case, variant: str, error=None) -> Case:
    """``case`` on another plant variant of the same rig (the inputs are the rig's).
    ``error(msg)`` is called (default: ``ValueError``) for an unknown variant or another rig."""
    from h2plant.plant import VARIANTS

    def fail(msg):
        if error is None:
            raise ValueError(msg)
        error(msg)

    rig = "Road" if case.variant.endswith("Road") else "Poster"
    if variant not in VARIANTS:
        fail(f"--variant {variant!r}: expected one of {', '.join(VARIANTS)}")
    elif not variant.endswith(rig):
        fail(f"--variant {variant}: case {case.name} runs on the {rig.lower()} rig "
             f"({case.variant}); expected a *{rig} variant")
    return dataclasses.replace(case, variant=variant)


def main(argv=None) -> int:
    all_cases = cases()
    ap = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        epilog="cases: " + "; ".join(f"{c.name}: {c.variant}, {c.duration:g} s, {c.source}"
                                     for c in all_cases.values()))
    ap.add_argument("--fmu-dir", type=Path, required=True,
                    help="folder with the built <variant>.fmu files (h2plant build-fmu --out)")
    ap.add_argument("--case", action="append", choices=list(all_cases),
                    help="scenario (repeat; default all)")
    ap.add_argument("--dt", type=float, nargs="+", default=[1e-3, 1e-2],
                    help="communication steps [s] (default 0.001 0.01)")
    ap.add_argument("--variant", help="run the cases on this plant variant of the same rig "
                    "instead of their own (e.g. RefPoster for the wrap cases, RefRoad for bump "
                    "and curving)")
    ap.add_argument("--duration", type=float, help="slice length [s] of every case "
                    "(default: each case's own, see below)")
    ap.add_argument("--inputs", choices=("hold", "ramp"), default="hold",
                    help="held inputs, or ramps via fmi2SetRealInputDerivatives (default hold)")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                    help="FMU setting for the main runs (e.g. rtol=1e-5); default: none, the "
                         "FMU's defaults")
    ap.add_argument("--ref-rtol", type=float, default=REF_RTOL,
                    help=f"rtol = atol of the CVODES reference (default {REF_RTOL:g})")
    ap.add_argument("--sweep", action="store_true",
                    help="also sweep rtol = atol over " + ", ".join(f"{r:g}" for r in SWEEP_RTOLS)
                    + " and fit the slope")
    ap.add_argument("--ref-cache", type=Path, metavar="DIR",
                    help="keep the references in DIR and reuse them while the model sources, "
                         "parameters, grid, inputs and rtol are the same (default: no cache)")
    args = ap.parse_args(argv)
    values = {}
    for s in args.set:
        k, sep, v = s.partition("=")
        try:
            values[k] = float(v)
        except ValueError:
            sep = ""
        if not sep:
            ap.error(f"--set {s!r}: expected NAME=NUMBER")
    results = []
    for name in args.case or list(all_cases):
        case = all_cases[name]
        if args.duration:
            case = case.sliced(args.duration)
        if args.variant:
            case = on_variant(case, args.variant, ap.error)
        fmu = args.fmu_dir / f"{case.variant}.fmu"
        if not fmu.is_file():
            ap.error(f"--fmu-dir {args.fmu_dir}: no {fmu.name} (build it with "
                     f"`h2plant build-fmu --out {args.fmu_dir}`)")
        for dt in args.dt:
            print(f"# {name} on {case.variant}, {case.duration:g} s, dt {dt * 1e3:g} ms ...",
                  file=sys.stderr, flush=True)
            results.append(check_case(case, fmu, dt, mode=args.inputs, values=values,
                                      ref_rtol=args.ref_rtol, ref_cache=args.ref_cache,
                                      sweep=SWEEP_RTOLS if args.sweep else ()))
    print(table(results))
    if args.sweep:
        print()
        print(sweep_table(results))
    print(f"\nbounds: body <= {BODY_BOUND:g} of max(max|y_ref|, nominal); pressures and az_body "
          f"<= {SWING_BOUND:g} of their swing")
    return 0 if all(r.ok for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
