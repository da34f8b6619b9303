"""A sweep spec (TOML) -> :class:`SweepSpec`, checked key by key.

::

    title = "Roll stiffness against wrap softness"    # optional
    variant = "H2"        # "H2" / "Ref": the rig's variant of each experiment, or H2Poster, ...
    scenario = ["wrap/wrap_1Hz", "curving/curving_5deg"]   # or one string
    current = 1.0         # [A] the H2 valves in scenario experiments (default 1.0)
    duration = 2.0        # [s] optional: run only the first 2 s of every experiment
    controller = "constant"   # closed-loop excitations (control/<name>): a controller design
    method = "sobol"      # "grid", "lhs" or "sobol"
    samples = 16          # grid: levels of each range; lhs: points; sobol: N (a power of 2)
    seed = 1
    kpis = ["roll_amplitude", "roll_steady"]
    tradeoff = ["wrap_1Hz:roll_amplitude", "curving_5deg:roll_steady"]   # optional figure

    [parameters]          # FMU parameters, SI units as in the modelDescription
    "front.accumulator.V0" = [3.0e-4, 6.0e-4]         # a range [low, high]
    "cylinder.bore" = { values = [0.04, 0.045, 0.05] } # a list of values

``scenario`` entries: a scenario of ``model/scenarios`` (all its experiments: ``"wrap"``), one
experiment (``"wrap/wrap_1Hz"`` or ``"wrap_1Hz"``), or an excitation of the closed-loop
campaign ``model/control/campaign.toml`` (``"control/iso_C_20"``, ``"control/step_steer"``).

Errors are :class:`~h2plant.modeldata.ModelDataError`: file, key, value and what was expected.
Parameters are checked against the FMUs' modelDescription (name, causality, type, range) by
:func:`check_parameters` once the FMUs exist.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from ..modeldata import ModelDataError, load_toml
from . import kpis as kpi_mod
from .design import Parameter, n_points
from .runs import Experiment

METHODS = ("grid", "lhs", "sobol")
FAMILIES = {"H2": ("H2Poster", "H2Road"), "Ref": ("RefPoster", "RefRoad")}
VARIANTS = ("H2Poster", "H2Road", "RefPoster", "RefRoad")
MAX_RUNS = 1_000_000
KEYS = ("title", "variant", "scenario", "current", "duration", "controller", "method",
        "samples", "seed", "parameters", "kpis", "tradeoff")


@dataclass(frozen=True)
class SweepSpec:
    file: Path
    title: str
    variant: str
    experiments: tuple[Experiment, ...]
    parameters: tuple[Parameter, ...]
    method: str
    samples: int
    seed: int
    kpis: tuple[str, ...]
    current: float
    tradeoff: tuple | None = None  # ((experiment, kpi), (experiment, kpi))

    @property
    def variants(self) -> list[str]:
        return sorted({e.variant for e in self.experiments})

    @property
    def n_points(self) -> int:
        return n_points(self.method, list(self.parameters), self.samples)

    def kpis_of(self, exp: Experiment) -> list[str]:
        """The spec's KPIs that apply to ``exp`` (in the spec's order)."""
        ok = set(kpi_mod.kpis_for(exp.kind, exp.rig))
        return [k for k in self.kpis if k in ok]


def _variant_for(family_or_name: str, rig: str, where: str, file, field="variant") -> str:
    if family_or_name in FAMILIES:
        return FAMILIES[family_or_name][0 if rig in ("poster", "any") else 1]
    want = "Poster" if rig == "poster" else "Road"
    if rig != "any" and not family_or_name.endswith(want):
        raise ModelDataError(file, field, family_or_name,
                             f"a {rig}-rig variant for {where} (H2{want}, Ref{want}, or H2/Ref)")
    return family_or_name


def scenario_experiments(entry: str, variant: str = "H2", current: float = 1.0,
                         controller: str | None = None, file="<spec>",
                         field: str = "scenario") -> list[Experiment]:
    """The :class:`Experiment` s one ``scenario`` entry names (see the module docstring)."""
    from ..scenarios.spec import h2_case, load_scenario, parse_case, scenario_names

    if entry.startswith("control/"):
        return [_closed_loop(entry[len("control/"):], variant, current, controller, file, field)]
    names = scenario_names()
    scen, _, exp_name = entry.partition("/")
    if scen not in names:  # a bare experiment name?
        hits = [(s, e.name) for s in names for e in load_scenario(s).experiments
                if e.name == entry]
        if not hits:
            excs = campaign_names()
            raise ModelDataError(
                file, field, entry,
                f"a scenario ({', '.join(names)}), scenario/experiment (e.g. wrap/wrap_1Hz), an "
                f"experiment name, or control/<excitation> ({', '.join(excs)})")
        scen, exp_name = hits[0]
    sc = load_scenario(scen)
    if exp_name:
        try:
            exps = [sc.experiment(exp_name)]
        except ValueError:
            raise ModelDataError(file, field, entry, f"an experiment of {scen}: "
                                 + ", ".join(e.name for e in sc.experiments)) from None
    else:
        exps = list(sc.experiments)
    v = _variant_for(variant, sc.rig, f"scenario {scen} (rig {sc.rig})", file)
    case = h2_case(current) if v.startswith("H2") else parse_case("Ref_ARB")
    out = []
    for e in exps:
        sines = [s.frequency for s in e.inputs if s.kind == "sine" and s.frequency > 0]
        ramps = [s for s in e.inputs if s.kind == "ramp"]
        kind = "periodic" if sines else ("steady" if ramps else "transient")
        out.append(Experiment(
            key=f"{scen}/{e.name}", variant=v, rig=sc.rig, kind=kind, duration=e.duration,
            dt=e.output_interval, start={**case.start_values(), **e.parameters},
            frequency=min(sines) if sines else None, scenario_experiment=e,
            speed=sc.speed_control if sc.rig == "road" else None))
    return out


def campaign_names() -> list[str]:
    """Names of the closed-loop campaign's excitations (read without building the roads)."""
    from ..modeldata import model_dir

    doc = load_toml(model_dir() / "control" / "campaign.toml").data
    return ([r["name"] for r in doc.get("road", [])]
            + [doc[k]["name"] for k in ("bump", "curving", "step_steer") if k in doc])


def _closed_loop(name, variant, current, controller, file, field) -> Experiment:
    from ..control.controllers import MODEL_BASED, NAMES
    from ..control.manoeuvres import IsoRoad, SteerRamp, design_delay, load_campaign
    from ..vehicle import CORNERS

    if name not in campaign_names():
        raise ModelDataError(file, field, f"control/{name}",
                             "control/<excitation>, one of " + ", ".join(campaign_names()))
    campaign = load_campaign()
    excs = campaign["excitations"]
    ex = excs[name]
    v = _variant_for(variant, ex.rig, f"excitation {name} (rig {ex.rig})", file)
    rig = ex.rig if ex.rig != "any" else ("road" if v.endswith("Road") else "poster")
    if v.startswith("Ref"):
        if controller not in (None, "passive"):
            raise ModelDataError(file, "controller", controller,
                                 f"'passive' (or nothing) for the reference car {v}")
        ctrl, opts = "passive", {}
    else:
        ctrl = controller or "constant"
        if ctrl not in NAMES:
            raise ModelDataError(file, "controller", ctrl, "one of " + ", ".join(NAMES))
        opts = {"current": current} if ctrl == "constant" else {}
        if ctrl in MODEL_BASED and isinstance(ex, IsoRoad):  # their Kalman filter's road
            opts = {"road_class": ex.road_class, "speed": ex.speed}
        elif ctrl in MODEL_BASED and ex.speed is not None:  # and the MPC's wheelbase preview
            opts = {"speed": ex.speed}
        if ctrl in MODEL_BASED:  # and the sensor delay it compensates, as h2plant control
            opts["sensor_delay"] = design_delay(campaign)
    closed = ctrl not in ("constant", "passive")
    noise = ({**{f"az_corner_{c}": campaign["noise"]["accel"] for c in CORNERS},
              **{f"stroke_vel_{c}": campaign["noise"]["vel"] for c in CORNERS}}
             if closed else {})
    kind = ("random" if isinstance(ex, IsoRoad) else
            "steady" if isinstance(ex, SteerRamp) else "transient")
    dt = campaign["dt"]
    return Experiment(
        key=f"control/{name}", variant=v, rig=rig, kind=kind, duration=ex.duration, dt=dt,
        start=ex.start_values(rig), excitation=ex, controller=ctrl, controller_options=opts,
        noise=noise, delay=campaign["delay"] if closed else 0.0,
        seed=100 + list(excs).index(name), speed_control=campaign["speed_control"])


def _number(x) -> bool:
    return not isinstance(x, bool) and isinstance(x, (int, float)) and math.isfinite(x)


def _parameter(sec, name: str) -> Parameter:
    raw = sec.data[name]
    field = f"parameters.{name}"
    if isinstance(raw, list):
        if len(raw) != 2 or not all(_number(v) for v in raw):
            raise ModelDataError(sec.file, field, raw, "a range [low, high] of two finite "
                                 "numbers, or { values = [v1, v2, ...] }")
        lo, hi = float(raw[0]), float(raw[1])
        if not lo < hi:
            raise ModelDataError(sec.file, field, raw, "low < high")
        return Parameter(name, low=lo, high=hi)
    if isinstance(raw, dict):
        if set(raw) != {"values"}:
            raise ModelDataError(sec.file, field, raw, "{ values = [v1, v2, ...] } (the only "
                                 "key), or a range [low, high]")
        vals = raw["values"]
        if (not isinstance(vals, list) or not vals or not all(_number(v) for v in vals)):
            raise ModelDataError(sec.file, field + ".values", vals,
                                 "a non-empty list of finite numbers")
        if len(set(vals)) != len(vals):
            raise ModelDataError(sec.file, field + ".values", vals, "each value once")
        return Parameter(name, values=tuple(float(v) for v in vals),
                         integer=all(isinstance(v, int) for v in vals))
    raise ModelDataError(sec.file, field, raw, "a range [low, high] or { values = [...] }")


def load_spec(path) -> SweepSpec:
    """Read and check a sweep spec (everything but the parameters' FMU ranges)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no such sweep spec: {path}")
    doc = load_toml(path)
    title = doc.string("title", default=path.stem)
    variant = doc.string("variant", (*FAMILIES, *VARIANTS))
    raw_sc = doc._get("scenario")
    entries = [raw_sc] if isinstance(raw_sc, str) else raw_sc
    if (not isinstance(entries, list) or not entries
            or not all(isinstance(e, str) for e in entries)):
        raise doc.error("scenario", raw_sc, "a scenario name or a non-empty list of them")
    if len(set(entries)) != len(entries):
        raise doc.error("scenario", raw_sc, "each entry once")
    from ..scenarios.spec import CaseError, check_current

    raw_current = doc._get("current", 1.0)
    try:
        current = check_current(raw_current)
    except CaseError as exc:
        raise doc.error("current", raw_current, exc.expected) from None
    controller = doc.string("controller", default=None) if doc.has("controller") else None
    exps: list[Experiment] = []
    for i, e in enumerate(entries):
        where = "scenario" if isinstance(raw_sc, str) else f"scenario[{i}]"
        for x in scenario_experiments(e, variant, current, controller, path, where):
            if x.key in [y.key for y in exps]:
                raise doc.error(where, e, f"experiments not already named ({x.key} is)")
            exps.append(x)
    if doc.has("duration"):
        from dataclasses import replace

        dur = doc._get("duration")
        longest = min(x.duration for x in exps)
        if not _number(dur) or not 0 < dur <= longest:
            raise doc.error("duration", dur, f"a time in (0, {longest:g}] s (the shortest "
                            "experiment's duration)")
        for k, x in enumerate(exps):
            n = round(dur / x.dt)
            if n < 4 or abs(n * x.dt - dur) > 1e-9 * max(1.0, dur):
                raise doc.error("duration", dur, f"a multiple of {x.key}'s output interval "
                                f"{x.dt:g} s, at least 4 of them")
            if x.kind == "periodic" and dur < 1.0 / x.frequency:
                raise doc.error("duration", dur, f"at least one period of {x.key} "
                                f"({1.0 / x.frequency:g} s)")
            exps[k] = replace(x, duration=float(dur))
    if controller is not None and not any(x.excitation is not None for x in exps):
        raise doc.error("controller", controller,
                        "no controller: it applies to control/<excitation> entries only")
    method = doc.string("method", METHODS)
    samples = doc.integer("samples", minimum=1)
    if method == "sobol" and (samples < 2 or samples & (samples - 1)):
        raise doc.error("samples", samples, "a power of 2 (>= 2) for the Sobol' design "
                        "(its balance properties hold for 2^m points)")
    if method == "grid" and samples < 2 and doc.has("parameters") and any(
            isinstance(v, list) for v in doc.data["parameters"].values()):
        raise doc.error("samples", samples, "at least 2 levels per range on a grid")
    seed = doc.integer("seed", minimum=0, default=0)
    ps = doc.section("parameters")
    params = tuple(_parameter(ps, k) for k in ps.keys())
    if not params:
        raise doc.error("parameters", {}, "at least one FMU parameter")
    for p in params:
        ps._read.add(p.name)
    if method == "sobol" and any(p.values is not None for p in params):
        bad = next(p for p in params if p.values is not None)
        raise ps.error(bad.name, {"values": list(bad.values)},
                       "a range [low, high]: Sobol' indices need continuous parameters")
    kp = doc.strings("kpis")
    if not kp:
        raise doc.error("kpis", kp, "at least one KPI")
    for i, k in enumerate(kp):
        if k not in kpi_mod.KPIS:
            raise doc.error(f"kpis[{i}]", k, "one of " + ", ".join(kpi_mod.KPIS))
        usable = [x.key for x in exps if k in kpi_mod.kpis_for(x.kind, x.rig)]
        if not usable:
            raise doc.error(f"kpis[{i}]", k, "a KPI of " + ", ".join(x.key for x in exps)
                            + ": " + ", ".join(sorted({n for x in exps
                                                      for n in kpi_mod.kpis_for(x.kind, x.rig)})))
    if len(set(kp)) != len(kp):
        raise doc.error("kpis", kp, "each KPI once")
    tradeoff = None
    if doc.has("tradeoff"):
        raw = doc.strings("tradeoff")
        pairs = []
        for i, item in enumerate(raw):
            e, _, k = item.rpartition(":")
            x = next((x for x in exps if x.key == e or x.key.endswith("/" + e)), None)
            if x is None or k not in kp or k not in kpi_mod.kpis_for(x.kind, x.rig):
                raise doc.error(f"tradeoff[{i}]", item, "'<experiment>:<kpi>' with an "
                                "experiment of the spec (" + ", ".join(y.key for y in exps)
                                + ") and one of its KPIs in kpis")
            pairs.append((x.key, k))
        if len(pairs) != 2:
            raise doc.error("tradeoff", raw, "two entries '<experiment>:<kpi>'")
        tradeoff = tuple(pairs)
    doc._read.update(KEYS)  # so that a misspelt key's message lists every known one
    doc.finish()
    spec = SweepSpec(file=path, title=title, variant=variant, experiments=tuple(exps),
                     parameters=params, method=method, samples=samples, seed=seed,
                     kpis=tuple(kp), current=current, tradeoff=tradeoff)
    n = spec.n_points * len(exps)
    if n > MAX_RUNS:
        raise doc.error("samples", samples, f"a design of at most {MAX_RUNS} runs ({n} asked)")
    return spec


def model_description(path):
    """fmpy's modelDescription of an FMU file, read once per (path, size, mtime)."""
    import os

    st = os.stat(path)
    key = (str(path), st.st_size, st.st_mtime_ns)
    if key not in _MD:
        from fmpy import read_model_description

        _MD[key] = read_model_description(str(path))
    return _MD[key]


_MD: dict = {}


def check_parameters(spec: SweepSpec, fmus: dict) -> None:
    """Every swept parameter is a parameter of every FMU the spec runs, of the right type,
    and every value lies in its range (ModelDataError naming the file, key and value)."""
    for v in spec.variants:
        md = model_description(fmus[v])
        mv = {x.name: x for x in md.modelVariables}
        params = sorted(x.name for x in md.modelVariables if x.causality == "parameter")
        for p in spec.parameters:
            field = f"parameters.{p.name}"
            shown = [p.low, p.high] if p.values is None else {"values": list(p.values)}
            x = mv.get(p.name)
            if x is None or x.causality != "parameter":
                import difflib

                close = difflib.get_close_matches(p.name, params, n=5, cutoff=0.6)
                hint = f" (similar: {', '.join(close)})" if close else ""
                raise ModelDataError(spec.file, field, shown,
                                     f"a parameter of the FMU {v}{hint}; `h2plant sweep "
                                     f"--list-parameters {v}` lists them")
            if x.type == "Integer" and (p.values is None or not p.integer):
                raise ModelDataError(spec.file, field, shown, f"{{ values = [...] }} of "
                                     f"integers: {p.name} is an Integer parameter of {v}")
            lo = float(x.min) if x.min is not None else -math.inf
            hi = float(x.max) if x.max is not None else math.inf
            vals = [p.low, p.high] if p.values is None else list(p.values)
            out = [w for w in vals if not lo <= w <= hi]
            if out:
                unit = f" {x.unit}" if getattr(x, "unit", None) else ""
                raise ModelDataError(spec.file, field, shown,
                                     f"values in the range of {p.name} in {v}: [{lo:g}, "
                                     f"{hi:g}]{unit} ({out[0]:g} is outside)")
