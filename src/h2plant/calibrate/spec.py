"""The calibration study's definition: ``model/calibration/<name>.toml``.

``[study]`` names the calibration targets (``calibrate``) and the validation targets
(``validate``), and optionally ``assumed_set``, the named parameter set of the data before the
calibration (the report's "assumed" column and the search's pull; default: the FMUs' start
values), each target a key of :data:`h2plant.calibrate.targets.TARGETS`; ``[comfort]`` the
roads, the constant currents and the tyre-load tolerance of the comfort claim;
``[[parameter]]`` each datum the study may move: its FMU parameter name, the search ``stage``,
its plausible ``range`` [SI], ``why`` a real car's value lies there, ``scale`` (``"lin"`` or
``"log"``) and optionally ``start`` (where the search begins instead of the assumed value) with
``start_why``; ``[out_of_reach]`` (optional) margin -> why no data in the ranges can meet it, as
an earlier run of the study found: the search does not chase it, the report and the claims
tables of ``h2plant paper`` still judge it ("no") and quote the reason.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from ..modeldata import ModelDataError, load_toml, model_dir

STAGES = ("car", "h2")


@dataclass(frozen=True)
class Parameter:
    name: str
    stage: str
    low: float
    high: float
    why: str
    scale: str = "lin"
    variants: tuple[str, ...] = ()  # the FMU variants it is set in; () = all that have it
    start: float | None = None  # where the search begins (None: the assumed value)
    start_why: str = ""

    def to_unit(self, value: float) -> float:
        """``value`` in the unit interval of the range (0 at low, 1 at high)."""
        if self.scale == "log":
            return (math.log(value) - math.log(self.low)) / (math.log(self.high)
                                                             - math.log(self.low))
        return (value - self.low) / (self.high - self.low)

    def from_unit(self, u: float) -> float:
        """The value at ``u`` of the unit interval, clipped to [0, 1]."""
        u = min(1.0, max(0.0, float(u)))
        if self.scale == "log":
            return math.exp(math.log(self.low) + u * (math.log(self.high) - math.log(self.low)))
        return self.low + u * (self.high - self.low)


@dataclass(frozen=True)
class Comfort:
    roads: tuple[str, ...]
    currents: tuple[float, ...]
    tyre_load_tolerance: float


@dataclass(frozen=True)
class Relation:
    """``low <= numerator / denominator <= high`` (two parameters of one stage)."""

    numerator: str
    denominator: str
    low: float
    high: float
    why: str

    @property
    def key(self) -> str:
        return f"{self.numerator} / {self.denominator}"

    def margin(self, values: dict) -> float:
        r = values[self.numerator] / values[self.denominator]
        return min(r - self.low, self.high - r) / (self.high - self.low)


@dataclass(frozen=True)
class Stage:
    name: str
    targets: tuple[str, ...]
    ref_only: bool
    budget: int


@dataclass(frozen=True)
class Study:
    file: Path
    title: str
    calibrate: tuple[str, ...]
    validate: tuple[str, ...]
    comfort: Comfort
    parameters: tuple[Parameter, ...]
    stages: tuple[Stage, ...] = ()
    out_of_reach: dict = field(default_factory=dict)  # margin key -> why
    relations: tuple[Relation, ...] = ()
    assumed_set: str = ""  # model/parameter_sets/<name>.toml: the data before calibration

    def relations_of(self, stage: str) -> tuple[Relation, ...]:
        names = {p.name for p in self.stage(stage)}
        return tuple(r for r in self.relations if {r.numerator, r.denominator} <= names)

    def stage(self, name: str) -> tuple[Parameter, ...]:
        return tuple(p for p in self.parameters if p.stage == name)

    @property
    def names(self) -> list[str]:
        return [p.name for p in self.parameters]


def load_study(name_or_path: str | Path = "paper") -> Study:
    """Load and check a study (``model/calibration/<name>.toml`` or a path): ModelDataError
    naming the file, the field, the value and what was expected."""
    from .targets import TARGETS

    path = Path(name_or_path)
    if not path.suffix:
        path = model_dir() / "calibration" / f"{name_or_path}.toml"
    if not path.is_file():
        raise ModelDataError(path, "file", str(path), "an existing calibration study (TOML)")
    doc = load_toml(path)
    st = doc.section("study")
    title = st.string("title")
    assumed_set = st.string("assumed_set", default="")
    if assumed_set:
        from ..paramfile import named_sets

        if assumed_set not in named_sets():
            raise st.error("assumed_set", assumed_set, "a set of model/parameter_sets: "
                           + ", ".join(named_sets()))
    cal = tuple(st.strings("calibrate"))
    val = tuple(st.strings("validate"))
    for key, names in (("calibrate", cal), ("validate", val)):
        for n in names:
            if n not in TARGETS:
                raise st.error(key, n, "one of the targets " + ", ".join(TARGETS))
    both = sorted(set(cal) & set(val))
    if both:
        raise st.error("validate", both[0], "a target that is not also a calibration target "
                       "(calibration and validation are kept apart)")
    st.finish()
    cs = doc.section("comfort")
    roads = tuple(cs.strings("roads"))
    currents = []
    for c in cs.data.get("currents", []):
        if isinstance(c, bool) or not isinstance(c, (int, float)) or not 0.3 <= c <= 1.6:
            raise cs.error("currents", c, "currents in the CES range [0.3, 1.6] A")
        currents.append(float(c))
    cs._get("currents")
    if not currents:
        raise cs.error("currents", [], "at least one constant current [A]")
    tol = cs.quantity("tyre_load_tolerance", "dimensionless", nonnegative=True, maximum=1.0)
    cs.finish()
    params, seen = [], set()
    for sec in doc.sections("parameter"):
        name = sec.string("name")
        if name in seen:
            raise sec.error("name", name, "each parameter once")
        seen.add(name)
        stage = sec.string("stage", STAGES)
        rng = sec._get("range")
        ok = (isinstance(rng, list) and len(rng) == 2
              and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                      and math.isfinite(v) for v in rng) and rng[0] < rng[1])
        if not ok:
            raise sec.error("range", rng, "[low, high]: two finite numbers, low < high (SI)")
        scale = sec.string("scale", ("lin", "log"), default="lin")
        variants = tuple(sec.strings("variants", default=[]))
        if scale == "log" and rng[0] <= 0:
            raise sec.error("range", rng, "a positive range for scale = \"log\"")
        why = sec.string("why")
        start, start_why = None, ""
        if sec.has("start"):
            start = sec._get("start")
            if (isinstance(start, bool) or not isinstance(start, (int, float))
                    or not rng[0] <= start <= rng[1]):
                raise sec.error("start", start, f"a number in the range [{rng[0]:g}, {rng[1]:g}]")
            start = float(start)
            start_why = sec.string("start_why")
        sec.finish()
        params.append(Parameter(name, stage, float(rng[0]), float(rng[1]), why, scale,
                                variants, start, start_why))
    if not params:
        raise ModelDataError(path, "parameter", [], "at least one [[parameter]]")
    stages = []
    for sec in doc.sections("stage"):
        name = sec.string("name", STAGES)
        tg = sec._get("targets")
        if tg == "calibrate":
            targets = cal
        elif isinstance(tg, list) and all(t in cal for t in tg) and tg:
            targets = tuple(tg)
        else:
            raise sec.error("targets", tg, "\"calibrate\" or a list of calibration targets "
                            "(of [study] calibrate)")
        cases = sec.string("cases", ("ref", "all"))
        budget = sec.integer("budget", minimum=1)
        sec.finish()
        if not any(p.stage == name for p in params):
            raise sec.error("name", name, "a stage some [[parameter]] belongs to")
        stages.append(Stage(name, targets, cases == "ref", budget))
    if not stages:
        raise ModelDataError(path, "stage", [], "at least one [[stage]]")
    rels = []
    pnames = {p.name for p in params}
    for sec in doc.sections("relation", default=[]):
        num, den = sec.string("numerator"), sec.string("denominator")
        for key, n in (("numerator", num), ("denominator", den)):
            if n not in pnames:
                raise sec.error(key, n, "a [[parameter]] of the study")
        stage_of = {p.name: p.stage for p in params}
        if stage_of[num] != stage_of[den]:
            raise sec.error("denominator", den, f"a parameter of the same stage as {num}")
        rng = sec._get("range")
        if not (isinstance(rng, list) and len(rng) == 2 and all(
                isinstance(v, (int, float)) and not isinstance(v, bool) for v in rng)
                and 0 < rng[0] < rng[1]):
            raise sec.error("range", rng, "[low, high] with 0 < low < high")
        rels.append(Relation(num, den, float(rng[0]), float(rng[1]), sec.string("why")))
        sec.finish()
    if doc.has("missed"):  # validation bands the chosen set misses, why (claims tables)
        ms = doc.section("missed")
        for k in ms.keys():
            ms.string(k)
        ms.finish()
    why = {}
    if doc.has("out_of_reach"):
        ws = doc.section("out_of_reach")
        for k in ws.keys():
            why[k] = ws.string(k)
        ws.finish()
    doc.finish()
    return Study(path, title, cal, val, Comfort(roads, tuple(currents), tol), tuple(params),
                 tuple(stages), why, tuple(rels), assumed_set)


def check_against_fmus(study: Study, fmus: dict[str, Path]) -> dict[str, tuple[str, ...]]:
    """``{parameter: variants that have it}``; ModelDataError for a parameter no variant has,
    or a range outside the FMU's declared range."""
    from ..paramfile import parameter_tables

    tables = parameter_tables(list(fmus), fmus[next(iter(fmus))].parent)
    where: dict[str, tuple[str, ...]] = {}
    for i, p in enumerate(study.parameters):
        field_ = f"parameter[{i}]"
        have = tuple(v for v, t in tables.items() if p.name in t)
        if not have:
            raise ModelDataError(study.file, f"{field_}.name", p.name,
                                 f"an FMU parameter of {', '.join(tables)}")
        if p.variants:
            bad = [v for v in p.variants if v not in have]
            if bad:
                raise ModelDataError(study.file, f"{field_}.variants", bad[0],
                                     f"a variant that has {p.name}: {', '.join(have)}")
            have = p.variants
        info = tables[have[0]][p.name]
        if (info.min is not None and p.low < info.min) or (info.max is not None
                                                           and p.high > info.max):
            raise ModelDataError(study.file, f"{field_}.range", [p.low, p.high],
                                 f"a range inside the FMU's declared range [{info.min}, "
                                 f"{info.max}]")
        where[p.name] = have
    return where
