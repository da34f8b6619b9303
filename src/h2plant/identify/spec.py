"""An identification spec (TOML) -> :class:`IdentifySpec`, checked key by key.

::

    title = "H2Poster on the 4-poster rig"   # optional
    variant = "H2Poster"                      # H2Poster, H2Road, RefPoster, RefRoad
    measurements = ["rig/run_01.csv", "rig/run_02.csv"]   # relative to this file; one test each

    [parameters]          # FMU parameters to fit, SI units as in the modelDescription
    "accumulator.V0" = [4.0e-4, 1.6e-3]                       # bounds [low, high]
    "chamber_line.bore" = { bounds = [0.010, 0.025], start = 0.015, scale = "log" }

    [outputs]             # measured FMU output = its noise standard deviation [SI]
    "az_corner_fl" = 0.1
    "p_acc_a" = 1.0e4

    [hold]                # optional: parameters held at other values than the FMU's defaults
    "ces.time_constant" = 0.012   # (rtol, atol, solver here are the fit's solver settings:
                                  # not in [solver] as well; see check_fmu)

    [fit]                 # optional: the estimator (defaults below)
    starts = 1            # multi-start: the start point + (starts - 1) Latin hypercube points
    seed = 0
    max_evaluations = 40  # residual evaluations (trial points) per start
    jacobian = "forward"  # finite differences during the iterations: "forward" or "central"
    fd_step = 1e-3        # relative step (default: sqrt(rtol) forward, rtol^(1/3) central)
    tolerance = 0.01      # stop when a step lowers chi2 by less than this (chi2 units)
    confidence = 0.95     # of the intervals
    max_rel_error = 0.1   # a combination known worse than this (relative): not identified
    suggest_tests = true  # if something is not identified: rank candidate 4-poster tests

    [solver]              # optional: the FMU's Co-Simulation solver during the fit
    rtol = 1e-6
    atol = 1e-6
    method = 5            # the FMU parameter `solver`
    communication_step = 1e-3   # default: the data's sample step
    inputs = "linear"     # between samples: "linear" (FMI input derivatives) or "hold"
    check_rtol = 1e-8     # one run per test at the optimum: solver bias and FD noise check

``start`` defaults to the FMU's default value if it lies inside the bounds, else the middle of
the bounds (geometric middle for ``scale = "log"``). ``scale = "log"`` fits ``ln p`` (a relative
scale for parameters spanning decades); ``"linear"`` (default) fits ``p / |start|``.

Errors are :class:`~h2plant.modeldata.ModelDataError`: file, key, value and what was expected.
Names, ranges and types are checked against the FMU's modelDescription by :func:`check_fmu`
before anything runs.
"""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass, field, replace
from pathlib import Path

from ..modeldata import ModelDataError, load_toml

VARIANTS = ("H2Poster", "H2Road", "RefPoster", "RefRoad")
KEYS = ("title", "variant", "measurements", "parameters", "outputs", "hold", "fit", "solver")
FIT_KEYS = ("starts", "seed", "max_evaluations", "jacobian", "fd_step", "tolerance",
            "confidence", "max_rel_error", "suggest_tests")
SOLVER_KEYS = ("rtol", "atol", "method", "communication_step", "inputs", "check_rtol")
PARAM_KEYS = ("bounds", "start", "scale")
SCALES = ("linear", "log")
JACOBIANS = ("forward", "central")
INPUT_MODES = ("linear", "hold")
MAX_STARTS = 1000


@dataclass(frozen=True)
class FitParameter:
    """One fitted parameter: its bounds, start and scale (SI units)."""

    name: str
    low: float
    high: float
    start: float | None = None  # None: the FMU default (or the middle), set by check_fmu
    scale: str = "linear"


@dataclass(frozen=True)
class FitOptions:
    starts: int = 1
    seed: int = 0
    max_evaluations: int = 40
    jacobian: str = "forward"
    fd_step: float | None = None  # None: from the solver tolerance (fd_step_for)
    tolerance: float = 0.01  # [chi2]
    confidence: float = 0.95
    max_rel_error: float = 0.1
    suggest_tests: bool = True


@dataclass(frozen=True)
class SolverOptions:
    rtol: float | None = None  # None: the FMU's default
    atol: float | None = None
    method: int | None = None  # the FMU parameter `solver`
    communication_step: float | None = None  # [s] None: each file's sample step
    inputs: str = "linear"
    check_rtol: float | None = None  # None: rtol / 100

    def fmu_values(self) -> dict:
        """Start values of the FMU's solver parameters that the spec sets."""
        out = {}
        if self.rtol is not None:
            out["rtol"] = self.rtol
        if self.atol is not None:
            out["atol"] = self.atol
        if self.method is not None:
            out["solver"] = self.method
        # No task preset here (solver_preset stays 0, trace): the preset's bound (indicators
        # within 0.5 % of trace, benchmarks/RESULTS_preset.md) is far above the standard
        # errors of a fit (0.06-0.12 % in RESULTS_identify.md), and rtol 1e-4 moves the bore
        # by 0.57 standard errors there (13 on the former data, assumed_2026_12); the trace
        # tolerance 1e-6 moves the estimates by at most 0.012 of them (the bias check of
        # every fit, report.md).
        return out


@dataclass(frozen=True)
class IdentifySpec:
    file: Path
    title: str
    variant: str
    measurements: tuple[Path, ...]
    parameters: tuple[FitParameter, ...]
    outputs: dict  # output name -> noise standard deviation [SI]
    hold: dict = field(default_factory=dict)  # parameter name -> value [SI]
    fit: FitOptions = FitOptions()
    solver: SolverOptions = SolverOptions()
    notes: tuple = ()  # lines for stderr: values of --params FILE the spec replaces

    @property
    def names(self) -> list[str]:
        return [p.name for p in self.parameters]


def fd_step_for(scheme: str, rtol: float) -> float:
    """Default relative finite-difference step for a solver at ``rtol``.

    The outputs carry an integration error of the order of ``rtol`` that does not vary
    smoothly with the parameters; the step balances it against the truncation error:
    ``sqrt(rtol)`` for forward differences, ``rtol^(1/3)`` for central ones (the classic
    optimum steps for a function known to a relative accuracy ``rtol``). At the FMU default
    1e-6 that is 1e-3 and 1e-2; measured on H2Poster (docs/identify.md) central differences at
    1e-2 came within 1.5-6 % of a tight reference Jacobian.
    """
    rtol = max(float(rtol), 1e-14)
    return float(rtol ** 0.5 if scheme == "forward" else rtol ** (1.0 / 3.0))


def _number(x) -> bool:
    return not isinstance(x, bool) and isinstance(x, (int, float)) and math.isfinite(x)


def _parameter(sec, name: str) -> FitParameter:
    raw = sec.data[name]
    field_ = f"parameters.{name}"
    form = ('bounds [low, high], or { bounds = [low, high], start = ..., scale = "linear" | '
            '"log" }')
    start = None
    scale = "linear"
    if isinstance(raw, list):
        bounds = raw
    elif isinstance(raw, dict):
        unknown = sorted(set(raw) - set(PARAM_KEYS))
        if unknown:
            raise ModelDataError(sec.file, f"{field_}.{unknown[0]}", raw[unknown[0]],
                                 "no such key here; known keys: " + ", ".join(PARAM_KEYS))
        if "bounds" not in raw:
            raise ModelDataError(sec.file, field_, raw, "a 'bounds = [low, high]' key")
        bounds = raw["bounds"]
        if "start" in raw:
            start = raw["start"]
            if not _number(start):
                raise ModelDataError(sec.file, f"{field_}.start", start, "a finite number")
            start = float(start)
        if "scale" in raw:
            scale = raw["scale"]
            if scale not in SCALES:
                raise ModelDataError(sec.file, f"{field_}.scale", scale,
                                     "one of " + ", ".join(repr(s) for s in SCALES))
    else:
        raise ModelDataError(sec.file, field_, raw, form)
    if not isinstance(bounds, list) or len(bounds) != 2 or not all(_number(v) for v in bounds):
        raise ModelDataError(sec.file, field_, raw, form + " with two finite numbers")
    lo, hi = float(bounds[0]), float(bounds[1])
    if not lo < hi:
        raise ModelDataError(sec.file, field_, bounds, "low < high")
    if scale == "log" and not lo > 0:
        raise ModelDataError(sec.file, field_, bounds, "positive bounds for scale = \"log\"")
    if start is not None and not lo <= start <= hi:
        raise ModelDataError(sec.file, f"{field_}.start", start,
                             f"a start inside the bounds [{lo:g}, {hi:g}]")
    return FitParameter(name, lo, hi, start, scale)


def _positive(sec, key, default, *, maximum=None):
    if not sec.has(key):
        return default
    v = sec._get(key)
    if not _number(v) or not v > 0 or (maximum is not None and v > maximum):
        raise sec.error(key, v, "a positive number" + (f" <= {maximum:g}" if maximum else ""))
    return float(v)


def _fit_options(doc) -> FitOptions:
    sec = doc.section("fit", default={})
    d = FitOptions()
    starts = sec.integer("starts", minimum=1, default=d.starts)
    if starts > MAX_STARTS:
        raise sec.error("starts", starts, f"at most {MAX_STARTS} starts")
    seed = sec.integer("seed", minimum=0, default=d.seed)
    nfev = sec.integer("max_evaluations", minimum=2, default=d.max_evaluations)
    jac = sec.string("jacobian", JACOBIANS, default=d.jacobian)
    fd = _positive(sec, "fd_step", None, maximum=0.5)
    tol = _positive(sec, "tolerance", d.tolerance)
    conf = d.confidence
    if sec.has("confidence"):
        conf = sec._get("confidence")
        if not _number(conf) or not 0.5 <= conf < 1:
            raise sec.error("confidence", conf, "a probability in [0.5, 1), e.g. 0.95")
        conf = float(conf)
    mre = _positive(sec, "max_rel_error", d.max_rel_error)
    sug = sec.boolean("suggest_tests", default=d.suggest_tests)
    sec.finish()
    return FitOptions(starts, seed, nfev, jac, fd, tol, conf, mre, sug)


def _solver_options(doc) -> SolverOptions:
    sec = doc.section("solver", default={})
    rtol = _positive(sec, "rtol", None)
    atol = _positive(sec, "atol", None)
    method = sec.integer("method", minimum=0, default=None) if sec.has("method") else None
    h = _positive(sec, "communication_step", None)
    mode = sec.string("inputs", INPUT_MODES, default="linear")
    check = _positive(sec, "check_rtol", None)
    sec.finish()
    return SolverOptions(rtol, atol, method, h, mode, check)


def load_spec(path) -> IdentifySpec:
    """Read and check a spec (everything that needs no FMU; :func:`check_fmu` does the rest)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no such identification spec: {path}")
    doc = load_toml(path)
    title = doc.string("title", default=path.stem)
    variant = doc.string("variant", VARIANTS)
    raw = doc._get("measurements")
    files = [raw] if isinstance(raw, str) else raw
    if (not isinstance(files, list) or not files
            or not all(isinstance(f, str) and f for f in files)):
        raise doc.error("measurements", raw, "a file name or a non-empty list of file names "
                        "(CSV or Parquet, relative to the spec)")
    paths = []
    for i, f in enumerate(files):
        p = (path.parent / f).resolve()
        where = "measurements" if isinstance(raw, str) else f"measurements[{i}]"
        if not p.is_file():
            raise doc.error(where, f, f"an existing file (looked for {p})")
        if p.suffix.lower() not in (".csv", ".parquet"):
            raise doc.error(where, f, "a .csv or .parquet file")
        if p in paths:
            raise doc.error(where, f, "each file once")
        paths.append(p)
    ps = doc.section("parameters")
    params = tuple(_parameter(ps, k) for k in ps.keys())
    if not params:
        raise doc.error("parameters", {}, "at least one FMU parameter to fit")
    ps._read.update(p.name for p in params)
    outs = doc.section("outputs")
    outputs = {}
    for k in outs.keys():
        v = outs._get(k)
        if not _number(v) or not v > 0:
            raise outs.error(k, v, "the output's noise standard deviation, a positive number "
                             "in SI units")
        outputs[k] = float(v)
    if not outputs:
        raise doc.error("outputs", {}, "at least one measured output = its noise standard "
                        "deviation")
    hold = {}
    if doc.has("hold"):
        hs = doc.section("hold")
        for k in hs.keys():
            v = hs._get(k)
            if not _number(v):
                raise hs.error(k, v, "a finite number (the held value, SI units)")
            if k in [p.name for p in params]:
                raise hs.error(k, v, "a parameter that is not fitted (it is in [parameters])")
            hold[k] = float(v)
    fit = _fit_options(doc)
    solver = _solver_options(doc)
    doc._read.update(KEYS)
    doc.finish()
    return IdentifySpec(path, title, variant, tuple(paths), params, outputs, hold, fit, solver)


def _close(name, names) -> str:
    close = difflib.get_close_matches(name, names, n=5, cutoff=0.6)
    return f" (similar: {', '.join(close)})" if close else ""


def _range(x) -> tuple[float, float]:
    lo = float(x.min) if x.min is not None else -math.inf
    hi = float(x.max) if x.max is not None else math.inf
    return lo, hi


#: FMU solver parameters -> their [solver] key.
SOLVER_PARAMETERS = {"rtol": "rtol", "atol": "atol", "solver": "method"}


def parameter_table(md) -> dict:
    """``{name: h2plant.paramfile.ParamInfo}`` of the parameters of an fmpy
    modelDescription (what :func:`h2plant.paramfile.check_params` checks a file against)."""
    from ..paramfile import ParamInfo

    out = {}
    for x in md.modelVariables:
        if x.causality == "parameter":
            lo, hi = _range(x)
            out[x.name] = ParamInfo(x.name, x.type, getattr(x, "unit", None) or "", lo, hi)
    return out


def _solver_from_hold(spec: IdentifySpec, held_file: dict, held_source: str):
    """The FMU's solver parameters given as held values: a ``[hold]`` one that ``[solver]``
    also sets is refused (which would win is not obvious); else it becomes the [solver]
    setting, so that the check run, the step rules and the report use it. A ``--params FILE``
    one becomes the [solver] setting unless the spec sets it ([solver] or [hold]), which wins
    over the file as [hold] does for parameters (noted on stderr).

    Returns the solver options, ``[hold]`` and the file's values without them, and notes."""
    sv = spec.solver
    hold = dict(spec.hold)
    held_file = dict(held_file)
    notes = []
    for name, key in SOLVER_PARAMETERS.items():
        if name in hold:
            v = hold.pop(name)
            if getattr(sv, key) is not None:
                raise ModelDataError(spec.file, f"hold.{name}", v,
                                     f"the solver setting once: [solver] {key} = "
                                     f"{getattr(sv, key)!r} sets it too; keep one of them "
                                     "(the fit's solver settings belong in [solver])")
            if name == "solver" and not float(v).is_integer():
                raise ModelDataError(spec.file, f"hold.{name}", v,
                                     "an integer: solver is an Integer parameter")
            sv = replace(sv, **{key: int(v) if name == "solver" else float(v)})
        if name in held_file:
            v = held_file.pop(name)
            if getattr(sv, key) is not None:
                if getattr(sv, key) != v:
                    notes.append(f"--params {held_source}: {name} = {v:g} is replaced by "
                                 f"the spec's {name} = {getattr(sv, key)!r}")
                continue
            sv = replace(sv, **{key: int(v) if name == "solver" else float(v)})
    return sv, hold, held_file, tuple(notes)


def check_fmu(spec: IdentifySpec, md, held_file: dict | None = None,
              held_source: str = "--params") -> IdentifySpec:
    """Check every name and value of ``spec`` against the FMU's modelDescription ``md``
    (fmpy's), and fill in the defaults that need it (starts, solver tolerances).

    ``held_file``: parameter values of a params file (``--params FILE``, read by
    :func:`h2plant.paramfile.load_params`): those of fitted parameters become their starts
    (unless the spec gives one), the others are held (the spec's ``[hold]`` wins over the
    file). The FMU's solver parameters (``rtol``, ``atol``, ``solver``) are the fit's solver
    settings wherever they are given: in ``[hold]`` they may not repeat a ``[solver]`` key
    (refused), from the file they yield to the spec (:attr:`IdentifySpec.notes` says so).

    Returns
    -------
    IdentifySpec
        With every ``start`` set and ``hold`` merged.
    """
    sv, own_hold, held_file, notes = _solver_from_hold(spec, held_file or {}, held_source)
    spec = replace(spec, solver=sv, hold=own_hold, notes=notes)
    mv = {x.name: x for x in md.modelVariables}
    params = sorted(x.name for x in md.modelVariables if x.causality == "parameter")
    outputs = sorted(x.name for x in md.modelVariables if x.causality == "output")
    listing = f"`h2plant sweep --list-parameters {spec.variant}` lists them"
    fitted = []
    for p in spec.parameters:
        key = f"parameters.{p.name}"
        x = mv.get(p.name)
        if x is None or x.causality != "parameter":
            raise ModelDataError(spec.file, key, [p.low, p.high],
                                 f"a parameter of the FMU {spec.variant}"
                                 f"{_close(p.name, params)}; {listing}")
        if x.type != "Real":
            raise ModelDataError(spec.file, key, [p.low, p.high],
                                 f"a Real parameter ({p.name} is {x.type} in {spec.variant})")
        lo, hi = _range(x)
        for v in (p.low, p.high):
            if not lo <= v <= hi:
                unit = f" {x.unit}" if getattr(x, "unit", None) else ""
                raise ModelDataError(spec.file, key, [p.low, p.high],
                                     f"bounds inside the range of {p.name} in {spec.variant}: "
                                     f"[{lo:g}, {hi:g}]{unit} ({v:g} is outside)")
        start = p.start
        if start is None and p.name in held_file:
            start = held_file[p.name]
            if not p.low <= start <= p.high:
                raise ModelDataError(held_source, p.name, start,
                                     f"a value inside the bounds [{p.low:g}, {p.high:g}] of "
                                     f"{spec.file}: parameters.{p.name}")
        if start is None:
            default = float(x.start) if x.start is not None else math.nan
            if p.low <= default <= p.high:
                start = default
            else:
                start = (math.sqrt(p.low * p.high) if p.scale == "log"
                         else 0.5 * (p.low + p.high))
        fitted.append(replace(p, start=float(start)))
    for k, v in {**{k: v for k, v in held_file.items()
                    if k not in spec.names}, **spec.hold}.items():
        where = (spec.file, f"hold.{k}") if k in spec.hold else (held_source, k)
        x = mv.get(k)
        if x is None or x.causality != "parameter":
            raise ModelDataError(*where, v, f"a parameter of the FMU {spec.variant}"
                                 f"{_close(k, params)}; {listing}")
        if x.type == "Integer" and not float(v).is_integer():
            raise ModelDataError(*where, v, f"an integer: {k} is an Integer parameter of "
                                 f"{spec.variant}")
        lo, hi = _range(x)
        if not lo <= v <= hi:
            raise ModelDataError(*where, v, f"a value in the range of {k} in {spec.variant}: "
                                 f"[{lo:g}, {hi:g}]")
    for k in spec.outputs:
        x = mv.get(k)
        if x is None or x.causality != "output":
            raise ModelDataError(spec.file, f"outputs.{k}", spec.outputs[k],
                                 f"an output of the FMU {spec.variant}{_close(k, outputs)}")
    sv = spec.solver
    for key, name in (("rtol", "rtol"), ("atol", "atol"), ("method", "solver"),
                      ("check_rtol", "rtol")):
        val = getattr(sv, key)
        if val is None:
            continue
        x = mv.get(name)
        lo, hi = _range(x)
        if not lo <= val <= hi:
            raise ModelDataError(spec.file, f"solver.{key}", val,
                                 f"a value in the range of the FMU parameter {name}: "
                                 f"[{lo:g}, {hi:g}]")
    rtol = sv.rtol if sv.rtol is not None else float(mv["rtol"].start)
    check = sv.check_rtol if sv.check_rtol is not None else max(rtol / 100.0,
                                                                 float(mv["rtol"].min or 0))
    hold = {**{k: v for k, v in held_file.items() if k not in spec.names}, **spec.hold}
    return replace(spec, parameters=tuple(fitted), hold=hold,
                   solver=replace(sv, check_rtol=check, rtol=rtol,
                                  atol=sv.atol if sv.atol is not None else
                                  float(mv["atol"].start)))
