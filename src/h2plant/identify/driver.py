"""A whole identification: spec -> FMU -> measurements -> multi-start fit -> the analysis at
the optimum (final central-difference Jacobian, uncertainty, solver check, what would identify
the rest); and the experiment design of a planned test.

Phases and their FMU runs (``T`` tests, ``n`` parameters):

1. the fit: per start, residual evaluations (``T`` runs each) and forward (``n T``) or
   central (``2 n T``) Jacobians;
2. at the optimum, one batch: a central-difference Jacobian (``2 n T`` runs, every output
   recorded), the point itself, and the point at ``check_rtol`` (``T`` runs: the solver-bias
   and finite-difference noise checks);
3. if a combination is not identified: the unmeasured outputs that would add information on
   it, each confirmed by a directional difference at ``check_rtol`` (``2 T`` runs per
   combination, :func:`_confirm_sensors`); candidate 4-poster tests (``2 n + 2`` runs each).
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..cli import RunError
from . import estimator as est
from . import uncertainty as unc_mod
from .spec import IdentifySpec, check_fmu, fd_step_for, load_spec

# Assumed noise of a sensor the spec does not list, by unit, when ranking extra sensors
# (report.md says which were assumed): typical rig instrumentation of the class the issue
# names (0.1 m/s2 accelerometers, 0.5 mm displacement, 10 kPa pressure transducers); a post
# load cell about 50 N; an inclinometer or laser pair about 1 mrad; velocities 10 mm/s.
# An output of the same unit in [outputs] sets it instead.
SENSOR_NOISE = {"m/s2": 0.1, "m": 5e-4, "Pa": 1e4, "N": 50.0, "rad": 1e-3, "m/s": 0.01,
                "rad/s": 0.005}
# A suggested sensor's sensitivity along a weak combination must agree to this (relative)
# with a directional difference at check_rtol (_confirm_sensors): the two differ by the
# finite-difference truncation (a few per cent, docs/identify.md) when the sensitivity is the
# model's, by about all of it when it is the solver's error.
CONFIRM_RTOL = 0.25
MAX_SENSORS = 5  # sensors named per weak combination
CANDIDATE_DURATION = 4.0  # [s] length of a candidate extra test (at most the longest test)
CANDIDATE_KINDS = ("heave", "pitch", "roll", "warp", "independent")


@dataclass
class Prepared:
    spec: IdentifySpec
    fmu: Path
    md: object
    measurements: list
    tests: list
    scaling: est.Scaling
    design: bool = False


def prepare(spec_path, fmu: Path | None = None, *, fmu_dir=None, params_file=None,
            design: bool = False) -> Prepared:
    """Read and check everything before any run: the spec, the FMU (built if missing or
    stale), every measurement file and the communication grids. Raises ModelDataError /
    ValueError naming the file, key or column."""
    from fmpy import read_model_description

    from ..paramfile import check_params, load_params
    from .data import load_measurement
    from .runs import make_test
    from .spec import parameter_table

    spec = load_spec(spec_path)
    held = load_params(params_file) if params_file is not None else None
    if fmu is None:
        from ..scenarios.runner import ensure_fmus
        from ..scenarios.runner import fmu_dir as default_dir

        fmu = ensure_fmus([spec.variant], default_dir(fmu_dir))[spec.variant]
    md = read_model_description(str(fmu))
    if held is not None:  # names, Integer parameters, declared ranges: the commands' rules
        check_params(params_file, held, {spec.variant: parameter_table(md)})
    spec = check_fmu(spec, md, held, held_source=str(params_file) if params_file else "")
    meas = []
    names = set()
    for f in spec.measurements:
        name = f.stem
        k = 2
        while name in names:
            name = f"{f.stem}_{k}"
            k += 1
        names.add(name)
        m = load_measurement(f, md, spec.outputs, design=design, name=name)
        if design:
            m.outputs.update({o: np.zeros(m.time.size) for o in spec.outputs})
        meas.append(m)
    if not design:
        missing = [o for o in spec.outputs if not any(o in m.outputs for m in meas)]
        if missing:
            from ..modeldata import ModelDataError

            raise ModelDataError(spec.file, f"outputs.{missing[0]}", spec.outputs[missing[0]],
                                 "an output that at least one measurement file has as a "
                                 "column (files: " + ", ".join(str(m.file.name) for m in meas)
                                 + ")")
        empty = [m for m in meas if not m.outputs]
        if empty:
            from ..modeldata import ModelDataError

            raise ModelDataError(empty[0].file, "<header>", "no [outputs] column",
                                 "at least one column of the spec's [outputs] ("
                                 + ", ".join(spec.outputs) + ")")
    start = {**spec.hold, **spec.solver.fmu_values()}
    tests = [make_test(m, spec.solver.communication_step, list(m.outputs), start,
                       spec.solver.inputs) for m in meas]
    scaling = est.Scaling.of(spec.parameters)
    check_initialisation(spec, Path(fmu), tests, scaling.as_dict(scaling.theta(scaling.start)),
                         params_file)
    return Prepared(spec, Path(fmu), md, meas, tests, scaling, design)


def check_initialisation(spec, fmu: Path, tests, starts: dict, params_file=None) -> None:
    """Initialise the FMU once per test with the start values of the fit (the parameters'
    starts, the held values, the solver settings and the test's inputs at its first sample),
    as the first run would: values the FMU refuses together (``accumulator.p0`` above
    ``circuit.p_static``, say) are a usage error before any run (ValueError naming the spec,
    the test and the FMU's reason) instead of a fit whose every run fails. Milliseconds per
    test."""
    from ..fmu.sim import FmuInstance

    inst = FmuInstance(fmu, name=spec.variant)
    try:
        for test, m_file in zip(tests, spec.measurements):
            values = {**test.start, **starts}
            values.update({nm: float(test.u[0, i]) for i, nm in enumerate(test.input_names)})
            inst.fmu.reset()
            try:
                inst.initialize(start_time=float(test.t[0]), values=values)
            except ValueError as exc:  # FmuError: the FMU's own reason
                why = " ".join(str(exc).split()).removeprefix(f"{spec.variant}: ")
                src = ", --params " + str(params_file) if params_file is not None else ""
                raise ValueError(f"{spec.file}: test {test.name} ({m_file.name}): "
                                 f"{spec.variant} refuses to initialise with the fit's start "
                                 f"values (the parameters' starts, [hold], [solver]{src}): "
                                 f"{why}") from None
    finally:
        inst.free()


@dataclass
class Analysis:
    """The optimum (or, for a design, the planned point) and everything derived there."""

    theta: np.ndarray
    active: np.ndarray
    jac: est.Jacobian
    r: np.ndarray | None  # weighted residuals at theta (None for a design)
    traces: list  # per test: (output names, y) of every output at theta
    unc: unc_mod.Uncertainty
    h: float
    r_check: np.ndarray | None = None
    check_traces: list | None = None  # per test: (names, y) at check_rtol
    check_rtol: float | None = None
    bias: np.ndarray | None = None  # solver bias in standard errors
    fd_ratio: np.ndarray | None = None  # FD difference / (2 x integration error)
    integration_error: dict = field(default_factory=dict)  # output -> RMS (y - y_check)/sigma
    remaining: np.ndarray | None = None
    # per weak combination: [(output, rel. std error, noise, noise assumed?)]
    sensors: list = field(default_factory=list)
    # per weak combination: {output: |a - b| / |b|} of the sensors tried (_confirm_sensors)
    sensor_checks: list = field(default_factory=list)
    sensor_step: float | None = None
    candidates: list = field(default_factory=list)  # per weak combination: [(test, rel)]
    per_test: list = field(default_factory=list)  # design: expected se with each test alone
    candidate_runs: int = 0
    asymmetry: np.ndarray | None = None  # per column, see estimator.column_asymmetry


@dataclass
class Outcome:
    prep: Prepared
    starts: list
    best: est.StartResult | None
    analysis: Analysis | None
    wall: float
    runs: dict  # phase -> FMU runs
    run_seconds: float  # summed wall time of the runs on the workers
    slots: int
    where: str
    converged: bool
    message: str = ""


def _scaled_columns(scaling, theta) -> np.ndarray:
    return scaling.column_scale(theta)


def _output_jacobian(jac: est.Jacobian, base_traces, test_outputs, name) -> np.ndarray | None:
    """d y_name / d theta stacked over the tests that do not measure ``name`` (unweighted),
    from the traces of the Jacobian's runs; None if no test can add it."""
    n = len(jac.scheme)
    blocks = []
    for ti, (names, y0) in enumerate(base_traces):
        if name in test_outputs[ti] or name not in names:
            continue
        j = names.index(name)
        col = np.empty((y0.shape[0], n))
        for i in range(n):
            pl = jac.evaluations[jac.plus[i]].traces[ti][1][:, j] if jac.plus[i] is not None \
                else None
            mi = jac.evaluations[jac.minus[i]].traces[ti][1][:, j] if jac.minus[i] is not None \
                else None
            h = jac.steps[i]
            if pl is not None and mi is not None:
                col[:, i] = (pl - mi) / (2 * h)
            elif pl is not None:
                col[:, i] = (pl - y0[:, j]) / h
            else:
                col[:, i] = (y0[:, j] - mi) / h
        blocks.append(col)
    return np.vstack(blocks) if blocks else None


def _sensor_suggestions(prep, an: Analysis) -> list:
    """Per weak combination, the unmeasured outputs ranked by the relative standard error the
    combination would have with that sensor added (same tests). An output whose sensitivity
    along the combination does not clear its own finite-difference noise floor (from the
    check run) is left out: its apparent information would be integration noise."""
    if not an.unc.weak or an.check_traces is None:
        return [[] for _ in an.unc.weak]
    mv = {x.name: x for x in prep.md.modelVariables}
    given = {}
    for o, sd in prep.spec.outputs.items():
        u = getattr(mv[o], "unit", None) or ""
        given.setdefault(u, sd)
    g = _scaled_columns(prep.scaling, an.theta)
    Js = an.jac.J * g
    test_outputs = [set(m.outputs) for m in prep.measurements]
    cand = []
    for name in an.traces[0][0]:
        u = getattr(mv.get(name), "unit", None) or ""
        if name in prep.spec.outputs and all(name in t for t in test_outputs):
            continue
        if u in ("m3/s", "A") or (u not in SENSOR_NOISE and u not in given):
            continue  # line flows and effective currents: not rig sensors
        sd = given.get(u, SENSOR_NOISE.get(u))
        Jo = _output_jacobian(an.jac, an.traces, test_outputs, name)
        if Jo is None:
            continue
        delta = np.concatenate([
            (an.check_traces[ti][1][:, names.index(name)] - y[:, names.index(name)]) / sd
            for ti, (names, y) in enumerate(an.traces)
            if name not in test_outputs[ti] and name in names])
        floor = unc_mod.jacobian_noise_floor(delta, an.jac.steps, g)
        cand.append((name, Jo * g / sd, f"{sd:g} {u}".strip(), u not in given, floor, sd))
    out = []
    for c in an.unc.weak:
        rank = []
        for name, Jo, sd, assumed, floor, noise in cand:
            along = Jo @ c.vector  # d y / d s along the combination, in units of its noise
            if (np.linalg.norm(along)
                    <= unc_mod.FLOOR_FACTOR * unc_mod.combination_floor(floor, c.vector)):
                continue
            rank.append((name, unc_mod.added_information(Js, an.unc.s2, Jo, c.vector), sd,
                         assumed, along, noise))
        rank.sort(key=lambda x: x[1])
        out.append(rank)
    return out


def _stacked(traces, test_outputs, name) -> np.ndarray:
    """Output ``name`` of ``traces`` (per test: names, y) over the tests that do not measure
    it, in the order of :func:`_output_jacobian`."""
    return np.concatenate([y[:, names.index(name)] for ti, (names, y) in enumerate(traces)
                           if name not in test_outputs[ti] and name in names])


def _confirm_sensors(prep, problem, an: Analysis, ranked, *, stream) -> list:
    """Keep the suggested sensors whose sensitivity along their weak combination is confirmed
    by a directional difference at ``check_rtol``; drop the others (integration noise).

    The ranking's sensitivities come from the Jacobian's runs at the fit's tolerance. Along a
    combination the data barely see, an unmeasured output's difference can be the solver's
    error rather than the model's response. Per weak combination, two more runs per test at
    ``check_rtol`` (``theta +- h`` along the combination, ``h`` the central step for
    ``check_rtol``; one-sided from the check run at ``theta`` where a bound is nearer) give the
    directional derivative ``b`` of every output; a sensor is named only if the ranking's
    ``a`` agrees, ``|a - b| <= CONFIRM_RTOL |b|``. ``an.sensor_checks`` gets, per combination,
    ``{output: |a - b| / |b|}`` for every candidate tried (kept or not), ``an.sensor_step`` the
    step."""
    from .spec import fd_step_for

    an.sensor_checks = [{} for _ in an.unc.weak]
    out = [[] for _ in an.unc.weak]
    if an.check_traces is None:
        return out
    spec = prep.spec
    test_outputs = [set(m.outputs) for m in prep.measurements]
    g = _scaled_columns(prep.scaling, an.theta)
    lb, ub = prep.scaling.bounds
    h = fd_step_for("central", spec.solver.check_rtol)
    an.sensor_step = h
    ov = _check_overrides(spec)
    for k, (c, rank) in enumerate(zip(an.unc.weak, ranked)):
        if not rank:
            continue
        d = g * c.vector  # d theta per unit of the combination
        pts, sides = [], []
        for sign in (1.0, -1.0):
            th = an.theta + sign * h * d
            if np.all(th >= lb) and np.all(th <= ub):
                pts.append(th)
                sides.append(sign)
        if not pts:
            continue
        evs = problem.evaluate(pts, outputs=("*",), overrides=[ov] * len(pts))
        if any(e.traces is None for e in evs):
            bad = next(e for e in evs if e.traces is None)
            stream.write(f"sensor check of combination {k + 1}: {bad.message}\n")
            continue
        plus = evs[sides.index(1.0)].traces if 1.0 in sides else an.check_traces
        minus = evs[sides.index(-1.0)].traces if -1.0 in sides else an.check_traces
        width = h * len(sides)
        for name, rel, sd_text, assumed, along, sd in rank:
            b = (_stacked(plus, test_outputs, name) - _stacked(minus, test_outputs, name)) \
                / (width * sd)
            nb = float(np.linalg.norm(b))
            miss = float(np.linalg.norm(along - b)) / nb if nb > 0 else math.inf
            an.sensor_checks[k][name] = miss
            if miss <= CONFIRM_RTOL:
                out[k].append((name, rel, sd_text, assumed))
        dropped = [n for n, *_ in rank if an.sensor_checks[k].get(n, math.inf) > CONFIRM_RTOL]
        if dropped:
            stream.write(f"combination {k + 1}: {len(dropped)} suggested sensor(s) not "
                         f"confirmed at rtol {spec.solver.check_rtol:g} (integration noise): "
                         + ", ".join(dropped[:6]) + ("..." if len(dropped) > 6 else "")
                         + "\n")
        out[k] = out[k][:MAX_SENSORS]
    return out


def _candidate_suggestions(prep, an: Analysis, *, workers, dask, stream) -> list:
    """Per weak combination, candidate extra 4-poster tests ranked by the relative standard
    error the combination would have with that test added (expected, at the stated noise)."""
    from ..sweep.runs import FmuBlob
    from .data import Measurement
    from .programme import poster_programme
    from .runs import Runner, make_test

    if not an.unc.weak or "poster" not in prep.spec.variant.lower():
        return []
    h_data = float(prep.tests[0].t[1] - prep.tests[0].t[0])
    dur = min(CANDIDATE_DURATION, max(t.duration for t in prep.tests))
    ins = {x.name for x in prep.md.modelVariables if x.causality == "input"}
    cands, metas = [], []
    for k, kind in enumerate(CANDIDATE_KINDS):
        rms = 0.008 if kind == "independent" else 0.004
        t, inputs = poster_programme(dur, h_data, kind=kind, rms=rms, seed=100 + k,
                                     current_period=dur / 4)
        inputs = {n: v for n, v in inputs.items() if n in ins}
        label = (f"{kind} random posts (0.5-18 Hz, {rms * 1e3:.0f} mm RMS"
                 + (" each, independent" if kind == "independent" else "") +
                 f", currents 0.3/0.6/1.0/1.6 A), {dur:g} s")
        m = Measurement(Path(f"<candidate {kind}>"), kind, t, inputs,
                        {o: np.zeros(t.size) for o in prep.spec.outputs})
        cands.append(m)
        metas.append(label)
    start = {**prep.spec.hold, **prep.spec.solver.fmu_values()}
    tests = [make_test(m, None, list(m.outputs), start, prep.spec.solver.inputs) for m in cands]
    g = _scaled_columns(prep.scaling, an.theta)
    Js = an.jac.J * g
    out = [[] for _ in an.unc.weak]
    blob = FmuBlob.read(prep.spec.variant, prep.fmu)
    with Runner(blob, tests, workers=workers, dask=dask) as runner:
        for i, m in enumerate(cands):
            sub = est.FmuProblem(prep.scaling, _OneTest(runner, i), [m], prep.spec.outputs)
            try:
                jc = est.fd_jacobian(sub, an.theta, an.jac.steps, "central",
                                     extra=[(an.theta, None), (an.theta,
                                                               _check_overrides(prep.spec))])
            except RunError as exc:
                stream.write(f"candidate test {m.name}: {exc}\n")
                continue
            base, chk = jc.extra
            if base.r is None or chk.r is None:
                stream.write(f"candidate test {m.name}: {base.message or chk.message}\n")
                continue
            floor = unc_mod.jacobian_noise_floor(chk.r - base.r, jc.steps, g)
            for k, c in enumerate(an.unc.weak):
                Jc = jc.J * g
                reliable = (np.linalg.norm(Jc @ c.vector) > unc_mod.FLOOR_FACTOR
                            * unc_mod.combination_floor(floor, c.vector))
                rel = unc_mod.added_information(Js, an.unc.s2, Jc, c.vector)
                out[k].append((metas[i], rel if reliable else math.inf))
        runs = runner.runs
    for lst in out:
        lst.sort(key=lambda x: x[1])
    an.candidate_runs = runs
    return out


class _OneTest:
    """A Runner view that runs only test ``i`` (as if it were test 0)."""

    def __init__(self, runner, i):
        self.runner, self.i = runner, i

    @property
    def slots(self):
        return self.runner.slots

    def run(self, jobs):
        return self.runner.run([(self.i, p, o, out) for _, p, o, out in jobs])


def _check_overrides(spec) -> dict:
    ratio = spec.solver.check_rtol / spec.solver.rtol
    return {"rtol": spec.solver.check_rtol, "atol": max(spec.solver.atol * ratio, 1e-14)}


def analyse_point(prep, problem, theta, *, stream) -> Analysis:
    """Phase 2: one batch of runs at ``theta`` (a central-difference Jacobian, the point, the
    point at ``check_rtol``; every output recorded) and the analysis. A fitted parameter is
    on a bound if it lies there and the cost's gradient pushes it outward."""
    spec = prep.spec
    h = (spec.fit.fd_step if spec.fit.fd_step is not None and spec.fit.jacobian == "central"
         else fd_step_for("central", spec.solver.rtol))
    extra = [(theta, None), (theta, _check_overrides(spec))]
    jac = est.fd_jacobian(problem, theta, h, "central", outputs=("*",), extra=extra)
    base, chk = jac.extra
    if base.traces is None:
        raise RunError(f"the run at the optimum failed: {base.message}")
    r = None if prep.design else base.r
    g = _scaled_columns(prep.scaling, theta)
    nd = None
    if chk.r is None:
        stream.write(f"the check run at rtol {spec.solver.check_rtol:g} failed: "
                     f"{chk.message}\n")
    else:
        nd = float(np.linalg.norm(chk.r - base.r))
        refined = est.refine_central(problem, jac, theta, base.r, nd, outputs=("*",))
        if refined:
            stream.write(f"finite differences: {refined} column(s) run again at a smaller "
                         "step (nonlinear over the first)\n")
    lb, ub = prep.scaling.bounds
    active = (np.zeros(theta.size, int) if prep.design else
              est.active_bounds(theta, lb, ub, jac.J, r))
    noise_cols = None if nd is None else nd / jac.steps * np.abs(g)
    unc = unc_mod.analyse(jac.J, r, theta, prep.scaling, active,
                          confidence=spec.fit.confidence, max_rel_error=spec.fit.max_rel_error,
                          design=prep.design, noise_floor=noise_cols)
    an = Analysis(theta, active, jac, r, base.traces, unc, h)
    an.asymmetry = est.column_asymmetry(jac, base.r)
    if chk.r is not None:
        an.r_check, an.check_rtol, an.check_traces = chk.r, spec.solver.check_rtol, chk.traces
        delta = chk.r - base.r
        if not prep.design:
            an.bias = unc_mod.solver_bias(jac.J, base.r, chk.r, unc, active)
        an.fd_ratio = est.fd_ratio(jac, base.r, nd)
        acc = {}
        for blk in problem.blocks:
            seg = delta[blk.start:blk.stop]
            s_, n_ = acc.get(blk.output, (0.0, 0))
            acc[blk.output] = (s_ + float(seg @ seg), n_ + seg.size)
        an.integration_error = {k: math.sqrt(s_ / n_) for k, (s_, n_) in acc.items()}
    if r is not None:
        an.remaining = unc_mod.remaining_step(jac.J, r, unc, active)
    return an


def run_fit(prep: Prepared, *, workers: int, dask=None, stream=None) -> Outcome:
    """Fit (phase 1), analyse the best start (phase 2), suggest (phase 3)."""
    from ..sweep.runs import FmuBlob
    from .runs import Runner

    stream = stream or sys.stderr
    spec = prep.spec
    tic = time.perf_counter()
    blob = FmuBlob.read(spec.variant, prep.fmu)
    runs = {}
    with Runner(blob, prep.tests, workers=workers, dask=dask) as runner:
        problem = est.FmuProblem(prep.scaling, runner, prep.measurements, spec.outputs)
        dof = problem.n_residuals - len(spec.parameters)
        h = spec.fit.fd_step or fd_step_for(spec.fit.jacobian, spec.solver.rtol)
        thetas = est.start_points(prep.scaling, spec.fit.starts, spec.fit.seed)
        stream.write(f"{spec.title}: {len(spec.parameters)} parameters, "
                     f"{len(prep.tests)} test(s), {problem.n_residuals} residuals, "
                     f"{len(thetas)} start(s) on {runner.where}\n")
        bar = est.fit_progress(len(thetas) * spec.fit.max_evaluations, dof,
                               runs=lambda: runner.runs, stream=stream)
        starts = est.least_squares_fit(problem, thetas, scheme=spec.fit.jacobian, h=h,
                                       tolerance=spec.fit.tolerance,
                                       max_evaluations=spec.fit.max_evaluations,
                                       progress=bar)
        bar.finish()
        runs["fit"] = runner.runs
        good = [s for s in starts if s.theta is not None]
        if not good:
            msgs = "; ".join(dict.fromkeys(s.message for s in starts))
            return Outcome(prep, starts, None, None, time.perf_counter() - tic, runs,
                           runner.run_seconds, runner.slots, runner.where, False,
                           f"no start produced a fit: {msgs}")
        best = min(good, key=lambda s: s.chi2)
        stream.write(f"analysis at the optimum: {2 * len(spec.parameters) + 2} runs per test "
                     "(central differences, the point, the solver check)\n")
        an = analyse_point(prep, problem, best.theta, stream=stream)
        an.sensors = _confirm_sensors(prep, problem, an, _sensor_suggestions(prep, an),
                                      stream=stream)
        runs["analysis"] = runner.runs - runs["fit"]
        run_seconds = runner.run_seconds
        slots, where = runner.slots, runner.where
    if an.unc.weak and spec.fit.suggest_tests:
        stream.write(f"{len(an.unc.weak)} combination(s) not identified: ranking candidate "
                     "extra tests\n")
        an.candidates = _candidate_suggestions(prep, an, workers=workers, dask=dask,
                                               stream=stream)
        runs["suggestions"] = an.candidate_runs
    converged = best.status in (1, 2, 3, 4, 5)  # scipy's gtol/ftol/xtol, or ours (5)
    msg = best.message
    return Outcome(prep, starts, best, an, time.perf_counter() - tic, runs, run_seconds,
                   slots, where, converged, msg)


def run_design(prep: Prepared, *, workers: int, dask=None, stream=None) -> Outcome:
    """Expected uncertainty of a planned test programme at the parameters' starts."""
    from ..sweep.runs import FmuBlob
    from .runs import Runner

    stream = stream or sys.stderr
    tic = time.perf_counter()
    blob = FmuBlob.read(prep.spec.variant, prep.fmu)
    runs = {}
    theta = prep.scaling.theta(prep.scaling.start)
    with Runner(blob, prep.tests, workers=workers, dask=dask) as runner:
        problem = est.FmuProblem(prep.scaling, runner, prep.measurements, prep.spec.outputs)
        stream.write(f"{prep.spec.title}: expected uncertainty of {len(prep.spec.parameters)} "
                     f"parameters from {len(prep.tests)} planned test(s): "
                     f"{(2 * len(prep.spec.parameters) + 2) * len(prep.tests)} runs on "
                     f"{runner.where}\n")
        an = analyse_point(prep, problem, theta, stream=stream)
        an.sensors = _confirm_sensors(prep, problem, an, _sensor_suggestions(prep, an),
                                      stream=stream)
        runs["design"] = runner.runs
        run_seconds, slots, where = runner.run_seconds, runner.slots, runner.where
    # each test alone
    for b0 in range(len(prep.tests)):
        rows = np.concatenate([np.arange(b.start, b.stop) for b in problem.blocks
                               if b.test == b0])
        u = unc_mod.analyse(an.jac.J[rows], None, theta, prep.scaling, design=True,
                            confidence=prep.spec.fit.confidence,
                            max_rel_error=prep.spec.fit.max_rel_error)
        an.per_test.append(u.std_error)
    if an.unc.weak and prep.spec.fit.suggest_tests:
        stream.write(f"{len(an.unc.weak)} combination(s) not identified: ranking candidate "
                     "extra tests\n")
        an.candidates = _candidate_suggestions(prep, an, workers=workers, dask=dask,
                                               stream=stream)
        runs["suggestions"] = an.candidate_runs
    return Outcome(prep, [], None, an, time.perf_counter() - tic, runs, run_seconds, slots,
                   where, True, "")
