"""Experiments as data: ``model/scenarios/<name>.toml`` -> :class:`Scenario`.

A scenario file holds a ``[scenario]`` table (title, source, rig, the cases to run, the outputs
to plot), an optional ``[speed_control]`` table (a PI controller on ``F_drive`` holding a
target speed, road rig only) and one ``[[experiment]]`` per run: duration, output interval,
input signals (functions of time, see :mod:`.signals`) and parameter values.

Cases name the car: ``H2_<I>A`` (Kinetic H2, all eight valves at ``I`` ampere), ``Ref_ARB``
(reference car with anti-roll bars) and ``Ref_noARB`` (the same car with both bar rates 0).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

from ..modeldata import ModelDataError, Section, load_toml, resolve_model_file
from .signals import Signal, read_signal

RIGS = ("poster", "road")
CASE_RE = re.compile(r"^H2_(\d+(?:\.\d+)?)A$")
REF_CASES = ("Ref_ARB", "Ref_noARB")
CURRENT_RANGE = (0.3, 1.6)  # [A] CES valve operating range
MAX_OUTPUT_POINTS = 1_000_000  # per run: 1e6 points x ~100 outputs x 8 bytes = 0.8 GB at most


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
            return f"{current_text(self.current)} A"
        return "Ref Car with ARB" if self.arb else "Ref Car without ARB"


class CaseError(ValueError):
    """A case name or current that is not valid; ``expected`` says what would be."""

    def __init__(self, what: str, value, expected: str):
        self.what, self.value, self.expected = what, value, expected
        super().__init__(f"{what} {value!r}: expected {expected}")


def check_current(current: float, what: str = "current") -> float:
    """``current`` [A] if it is a valve current the CES valves accept (finite, in
    :data:`CURRENT_RANGE`, in steps of 1 mA so that its case name is exact); else CaseError."""
    lo, hi = CURRENT_RANGE
    if isinstance(current, bool) or not isinstance(current, (int, float)):
        raise CaseError(what, current, "a number [A]")
    if not math.isfinite(current) or not lo <= current <= hi:
        raise CaseError(what, current, f"a current in the CES valve range [{lo}, {hi}] A")
    if abs(current * 1000 - round(current * 1000)) > 1e-6:
        raise CaseError(what, current, "a current in steps of 0.001 A (e.g. 0.35)")
    return float(current)


def current_text(current: float) -> str:
    """``1.0`` -> ``"1.0"``, ``0.35`` -> ``"0.35"``: the current as in case names and legends."""
    one = f"{current:.1f}"
    if abs(float(one) - current) < 1e-9:
        return one
    return f"{current:.3f}".rstrip("0")


def parse_case(name: str) -> Case:
    """``"H2_0.3A"`` / ``"Ref_ARB"`` / ``"Ref_noARB"`` -> :class:`Case` (CaseError if not).

    H2 names are normalised (``"H2_1A"`` -> ``"H2_1.0A"``)."""
    m = CASE_RE.match(name) if isinstance(name, str) else None
    if m:
        current = float(m.group(1))
        try:
            check_current(current)
        except CaseError as exc:
            lo, hi = CURRENT_RANGE
            where = "is outside" if not lo <= current <= hi else "is not one"
            raise CaseError("case", name, f"{exc.expected} ({current:g} A {where})") from None
        return h2_case(current)
    if name in REF_CASES:
        return Case(name=name, suspension="ref", current=None, arb=(name == "Ref_ARB"))
    raise CaseError(
        "case", name, "'H2_<current>A' (e.g. H2_1.0A, current in A), 'Ref_ARB' or 'Ref_noARB'"
    )


def h2_case(current: float) -> Case:
    """The Kinetic H2 case at ``current`` [A] (checked with :func:`check_current`)."""
    current = check_current(current)
    return Case(name=f"H2_{current_text(current)}A", suspension="h2", current=current, arb=False)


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
class PaperFigure:
    """One of the paper's figures of an experiment, read off its axes.

    The paper's plots use MATLAB's automatic axis limits: the nearest multiples of the tick
    spacing that enclose every plotted curve. So the largest value of the curves lies in
    ``(upper - tick, upper]`` and the smallest in ``[lower, lower + tick)``: two claims per
    figure (:func:`h2plant.scenarios.analysis.judge`)."""

    figure: str  # "Fig. 10"
    output: str  # the plotted signal (an FMU output or a derived signal)
    cases: tuple[str, ...]  # the curves the figure plots
    lower: float  # axis limits [unit of output]
    upper: float
    tick: float  # tick spacing of the axis
    t_end: float  # [s] the figure's time axis ends here (it starts at 0)

    @property
    def max_band(self) -> tuple[float, float]:
        """``(lo, hi)``: the largest value lies in ``(lo, hi]``."""
        return (self.upper - self.tick, self.upper)

    @property
    def min_band(self) -> tuple[float, float]:
        """``(lo, hi)``: the smallest value lies in ``[lo, hi)``."""
        return (self.lower, self.lower + self.tick)


@dataclass(frozen=True)
class Experiment:
    name: str
    title: str
    duration: float  # [s]
    output_interval: float  # [s]
    inputs: tuple[Signal, ...]
    parameters: dict = field(default_factory=dict)  # name -> SI value
    paper_figures: tuple[PaperFigure, ...] = ()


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
        raise sec.error("output_interval", dt, f"at most the duration {dur:g} s")
    n = dur / dt
    if n > MAX_OUTPUT_POINTS:
        raise sec.error(
            "output_interval", dt,
            f"at least {dur / MAX_OUTPUT_POINTS:.3g} s: {dt:g} s gives {n:.3g} output points "
            f"over the duration {dur:g} s, more than {MAX_OUTPUT_POINTS}",
        )
    if abs(n - round(n)) > 1e-6 * max(1.0, n):
        k = max(1, int(n))
        raise sec.error(
            "output_interval", dt,
            f"a divisor of the duration {dur:g} s (e.g. {dur / k:.6g} or {dur / (k + 1):.6g} s)"
            f" so that the run ends at the duration",
        )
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
    figures = []
    for f in sec.sections("paper_figure", default=[]):
        figures.append(_paper_figure(f, dur))
    title = sec.string("title", default=name)
    sec.finish()
    return Experiment(
        name=name, title=title, duration=dur, output_interval=dt, inputs=sigs, parameters=params,
        paper_figures=tuple(figures),
    )


def _paper_figure(sec: Section, duration: float) -> PaperFigure:
    """``[[experiment.paper_figure]]``: ``figure``, ``output``, ``cases``, ``axis = [lower,
    upper]``, ``tick`` and ``t_end`` (in the output's and the time's units as given, SI)."""
    figure = sec.string("figure")
    output = sec.string("output")
    cases = []
    for c in sec.strings("cases"):
        try:
            cases.append(parse_case(c).name)
        except CaseError as exc:
            raise sec.error("cases", c, exc.expected) from None
    if not cases:
        raise sec.error("cases", [], "the cases the figure plots")
    axis = sec._get("axis")
    ok = (isinstance(axis, list) and len(axis) == 2
          and all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                  for v in axis) and axis[0] < axis[1])
    if not ok:
        raise sec.error("axis", axis, "[lower, upper]: two finite numbers, lower < upper")
    tick = sec._get("tick")
    if (not isinstance(tick, (int, float)) or isinstance(tick, bool) or not math.isfinite(tick)
            or not 0 < tick <= axis[1] - axis[0]):
        raise sec.error("tick", tick, f"a positive tick spacing at most the axis span "
                        f"{axis[1] - axis[0]:g}")
    # the figure's time axis; a shortened experiment (a scenario file with a shorter duration)
    # is read over what it runs
    t_end = min(sec.quantity("t_end", "time", positive=True), duration)
    if not sec.source:
        raise sec.error("source", None, "where the axis is read (e.g. \"Delannoy et al. 2005, "
                        "Fig. 10\")")
    sec.finish()
    return PaperFigure(figure, output, tuple(cases), float(axis[0]), float(axis[1]),
                       float(tick), t_end)


def load_scenario(name_or_path) -> Scenario:
    """Load and validate a scenario file (name in ``model/scenarios/`` or path)."""
    path = resolve_model_file(name_or_path, "scenarios")
    doc = load_toml(path)
    sc = doc.section("scenario")
    rig = sc.string("rig", RIGS)
    cases = []
    for c in sc.strings("cases"):
        try:
            case = parse_case(c)
        except CaseError as exc:
            raise sc.error("cases", c, exc.expected) from None
        if case in cases:
            raise sc.error("cases", c, "each case once")
        cases.append(case)
    if not cases:
        raise sc.error("cases", [], "at least one case (H2_<current>A, Ref_ARB, Ref_noARB)")
    plots = []
    for p in sc.sections("plots"):
        plots.append(Plot(output=p.string("output"), label=p.string("label")))
        p.finish()
    if not plots:
        raise sc.error("plots", [], "at least one { output = ..., label = ... }")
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
