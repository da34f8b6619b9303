"""Experiments as data: ``model/scenarios/<name>.toml`` -> :class:`Scenario`.

A scenario file holds a ``[scenario]`` table (title, source, rig, the cases to run, the outputs
to plot), an optional ``[speed_control]`` table (a PI controller on ``F_drive`` holding a
target speed, road rig only) and one ``[[experiment]]`` per run: duration, output interval,
input signals (functions of time, see :mod:`.signals`) and parameter values.

Cases name the car: ``H2_<I>A`` (Kinetic H2, all eight valves at ``I`` ampere), ``Ref_ARB``
(reference car with anti-roll bars) and ``Ref_noARB`` (the same car with both bar rates 0).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

from ..modeldata import ModelDataError, Section, load_toml, resolve_model_file
from .signals import Signal, read_signal

RIGS = ("poster", "road")
CASE_RE = re.compile(r"^H2_(\d+(?:\.\d+)?)A$")
REF_CASES = ("Ref_ARB", "Ref_noARB")
CURRENT_RANGE = (0.3, 1.6)  # [A] CES valve operating range


@dataclass(frozen=True)
class Case:
    """One car configuration: FMU variant, start values, legend label."""

    name: str
    suspension: str  # "h2" or "ref"
    current: float | None  # [A], H2 only
    arb: bool

    def variant(self, rig: str) -> str:
        return ("H2" if self.suspension == "h2" else "Ref") + rig.capitalize()

    def start_values(self) -> dict[str, float]:
        if self.suspension == "h2":
            return {f"I_valve_{k}": self.current for k in range(1, 9)}
        if not self.arb:
            return {"front.arb_rate": 0.0, "rear.arb_rate": 0.0}
        return {}

    @property
    def label(self) -> str:
        """Legend text as in the paper's figures."""
        if self.suspension == "h2":
            return f"{self.current:.1f} A"
        return "Ref Car with ARB" if self.arb else "Ref Car without ARB"


def parse_case(name: str) -> Case:
    """``"H2_0.3A"`` / ``"Ref_ARB"`` / ``"Ref_noARB"`` -> :class:`Case` (ValueError if not)."""
    m = CASE_RE.match(name)
    if m:
        current = float(m.group(1))
        lo, hi = CURRENT_RANGE
        if not lo <= current <= hi:
            raise ValueError(
                f"case {name!r}: current {current} A outside the CES valve range [{lo}, {hi}] A"
            )
        return Case(name=name, suspension="h2", current=current, arb=False)
    if name in REF_CASES:
        return Case(name=name, suspension="ref", current=None, arb=(name == "Ref_ARB"))
    raise ValueError(
        f"case {name!r}: expected 'H2_<current>A' (e.g. H2_1.0A), 'Ref_ARB' or 'Ref_noARB'"
    )


def h2_case(current: float) -> Case:
    return parse_case(f"H2_{current:.1f}A")


@dataclass(frozen=True)
class SpeedControl:
    target: float  # [m/s]
    kp: float  # [N s/m]
    ki: float  # [N/m]


@dataclass(frozen=True)
class Plot:
    output: str  # FMU output name, or a derived signal ("understeer")
    label: str


@dataclass(frozen=True)
class Experiment:
    name: str
    title: str
    duration: float  # [s]
    output_interval: float  # [s]
    inputs: tuple[Signal, ...]
    parameters: dict = field(default_factory=dict)  # name -> SI value


@dataclass(frozen=True)
class Scenario:
    name: str
    file: Path
    title: str
    source: str
    rig: str
    cases: tuple[Case, ...]
    plots: tuple[Plot, ...]
    speed_control: SpeedControl | None
    experiments: tuple[Experiment, ...]

    def experiment(self, name: str) -> Experiment:
        for e in self.experiments:
            if e.name == name:
                return e
        raise ValueError(
            f"scenario {self.name}: no experiment {name!r}; known: "
            + ", ".join(e.name for e in self.experiments)
        )


def _experiment(sec: Section) -> Experiment:
    name = sec.string("name")
    if not re.match(r"^[A-Za-z0-9_.-]+$", name):
        raise sec.error("name", name, "a name of letters, digits, '_', '.', '-' (used as a folder)")
    dur = sec.quantity("duration", "time", positive=True, maximum=3600.0)
    dt = sec.quantity("output_interval", "time", positive=True)
    if dt > dur:
        raise sec.error("output_interval", dt, f"at most the duration {dur} s")
    sigs = tuple(read_signal(s) for s in sec.sections("inputs", default=[]))
    seen = set()
    for s in sigs:
        if s.name in seen:
            raise sec.error("inputs", s.name, "each input given once")
        seen.add(s.name)
    params = {}
    if sec.has("parameters"):
        ps = sec.section("parameters")
        dims = {
            "road.bump_height": "length",
            "road.bump_length": "length",
            "road.bump_slope_length": "length",
            "road.bump_start": "length",
            "road.bump_corner_radius": "length",
            "v0": "velocity",
        }
        for key in ps.keys():
            if key not in dims:
                raise ps.error(key, ps.data[key], "one of the parameters " + ", ".join(dims))
            params[key] = ps.quantity(key, dims[key])
        ps.finish()
    title = sec.string("title", default=name)
    sec.finish()
    return Experiment(
        name=name, title=title, duration=dur, output_interval=dt, inputs=sigs, parameters=params
    )


def load_scenario(name_or_path) -> Scenario:
    """Load and validate a scenario file (name in ``model/scenarios/`` or path)."""
    path = resolve_model_file(name_or_path, "scenarios")
    doc = load_toml(path)
    sc = doc.section("scenario")
    rig = sc.string("rig", RIGS)
    cases = []
    for c in sc.strings("cases"):
        try:
            cases.append(parse_case(c))
        except ValueError as exc:
            raise sc.error("cases", c, str(exc).split(": ", 1)[1]) from None
    plots = []
    for p in sc.sections("plots"):
        plots.append(Plot(output=p.string("output"), label=p.string("label")))
        p.finish()
    title, source = sc.string("title"), sc.string("source")
    sc.finish()
    speed = None
    if doc.has("speed_control"):
        s = doc.section("speed_control")
        if rig != "road":
            raise s.error("target", s.data.get("target"), "no speed control on the poster rig")
        speed = SpeedControl(
            target=s.quantity("target", "velocity", positive=True),
            kp=s.quantity("kp", "damping", nonnegative=True),
            ki=s.quantity("ki", "stiffness", nonnegative=True),
        )
        s.finish()
    exps = tuple(_experiment(e) for e in doc.sections("experiment"))
    if not exps:
        raise ModelDataError(path, "experiment", [], "at least one [[experiment]]")
    names = [e.name for e in exps]
    if len(set(names)) != len(names):
        raise ModelDataError(path, "experiment.name", names, "unique experiment names")
    doc.finish()
    return Scenario(
        name=path.stem,
        file=path,
        title=title,
        source=source,
        rig=rig,
        cases=tuple(cases),
        plots=tuple(plots),
        speed_control=speed,
        experiments=exps,
    )


def scenario_names() -> list[str]:
    from ..modeldata import model_dir

    return sorted(p.stem for p in (model_dir() / "scenarios").glob("*.toml"))
