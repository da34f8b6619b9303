"""The FMU variable table: one list, from which ``modelDescription.xml`` and the C glue are written.

Every scalar the FMU exposes gets one :class:`FmuVar` row: its value reference (the row number),
FMI name, causality, variability, initial, type, unit, range, start and nominal, and where its
value lives in the C instance (``kind`` and ``index``). :mod:`h2plant.fmu.model_description`
and :mod:`h2plant.fmu.glue` both read this table and nothing else, so the XML and the C
value-reference table cannot drift apart.

Row order (= value references): ``time``, plant parameters, solver parameters, inputs,
outputs, states (``state.<name>``), state derivatives (``der(state.<name>)``).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

from ..plant_spec import PlantSpec
from ..variables import Var

__all__ = [
    "FmuVar",
    "SolverParam",
    "SOLVER_PARAMS",
    "PRESET_NAMES",
    "solver_presets",
    "LOG_CATEGORIES",
    "variable_table",
    "STATE_PREFIX",
]

STATE_PREFIX = "state."  # states are local variables, kept apart from same-named outputs


@dataclass(frozen=True)
class SolverParam:
    """A parameter of the generic Co-Simulation solver (owned by ``c_src``, not by the plant).

    ``c_enum`` names the ``H2SolverParam`` enumerator in ``c_src/h2fmu_model.h``; the order of
    :data:`SOLVER_PARAMS` is the order of that enumeration (checked when the glue compiles).
    ``spec_default`` names the :class:`PlantSpec` attribute that gives the default, if any.
    """

    name: str
    c_enum: str
    type: str  # "Real" or "Integer"
    unit: str
    description: str
    default: float
    min: float
    max: float
    spec_default: str | None = None


SOLVER_PARAMS: tuple[SolverParam, ...] = (
    SolverParam(
        "rtol", "H2_SP_RTOL", "Real", "1",
        "Co-Simulation solver: relative tolerance",
        1e-4, 1e-12, 0.1, "rtol",
    ),
    SolverParam(
        "atol", "H2_SP_ATOL", "Real", "1",
        "Co-Simulation solver: absolute tolerance, relative to each state's nominal value",
        1e-4, 1e-14, 1.0, "atol",
    ),
    SolverParam(
        "max_step", "H2_SP_MAX_STEP", "Real", "s",
        "Co-Simulation solver: largest internal step",
        0.01, 1e-9, math.inf, "max_step",
    ),
    SolverParam(
        "fixed_step", "H2_SP_FIXED_STEP", "Real", "s",
        "Co-Simulation solver: 0 = adaptive error-controlled steps; > 0 = fixed internal step "
        "(real-time use, no error control)",
        0.0, 0.0, 1.0,
    ),
    SolverParam(
        "solver", "H2_SP_METHOD", "Integer", "1",
        # "{start}" is filled in per variant with its own default (variable_table)
        "Co-Simulation integration method ({start}): 0 = ROS34PW2 (the generic layer's "
        "choice when none is given), 1 = ROS34PW2 (Rosenbrock W-method, order 3), 2 = RODAS4 "
        "(order 4), 3 = RODAS3 (order 3), 4 = DOPRI5 (explicit Runge-Kutta, order 5, non-stiff "
        "only), 5 = AUTO (DOPRI5, switching to ROS34PW2 while the system is stiff at the "
        "steps the tolerance asks for), 6 = RK4 (classical Runge-Kutta, order 4, 4 "
        "evaluations per step, fixed_step > 0 only: real time); fixed_step > 0 uses ROS34PW2 "
        "for 0 and 5",
        0, 0, 6,
    ),
    SolverParam(
        "jacobian_reuse", "H2_SP_JAC_REUSE", "Integer", "1",
        "Co-Simulation solver, W-method (ROS34PW2) only: steps one Jacobian (exact, or by "
        "coloured forward differences) may serve; 0 = default (30 adaptive, refreshed at the "
        "second rejection in a row; 1 with fixed_step > 0)",
        0, 0, 1000,
    ),
    SolverParam(
        "max_step_wall_time", "H2_SP_MAX_WALL_TIME", "Real", "s",
        "Co-Simulation solver: stall guard, the wall-clock time one fmi2DoStep may take; "
        "beyond it the step is discarded (fmi2Discard, states rolled back)",
        60.0, 1e-6, math.inf,
    ),
    SolverParam(
        "project_invariants", "H2_SP_PROJECT", "Integer", "1",
        "Co-Simulation solver: the oil mass of each hydraulic sub-circuit restored to its "
        "value at the start of the doStep by the least change of the pressures in the error "
        "norm: 1 = at the end of every doStep, 2 = after every internal step (costlier), "
        "0 = never (left to the solver's error); no effect on variants without a circuit",
        1, 0, 2,
    ),
    SolverParam(
        "solver_preset", "H2_SP_PRESET", "Integer", "1",
        # "{presets}" is filled in per variant with what each preset sets (variable_table)
        "Co-Simulation solver preset, for the solver parameters the master does not set "
        "itself: {presets}. A solver parameter set with fmi2SetReal / fmi2SetInteger keeps "
        "its value; the tolerance of fmi2SetupExperiment sets rtol unless the master chose a "
        "preset that sets it; fmi2GetReal / fmi2GetInteger return the values in effect after "
        "initialisation",
        0, 0, 1,
    ),
)

#: Names of the values of ``solver_preset`` (0, 1, ...).
PRESET_NAMES = ("trace", "task")

# (XML name, C enumerator, description); order of H2LogCategory in c_src/h2fmu_model.h.
LOG_CATEGORIES: tuple[tuple[str, str, str], ...] = (
    ("logStatusError", "H2_LOG_ERROR", "Refused calls and failures (fmi2Error); always on"),
    ("logStatusDiscard", "H2_LOG_DISCARD", "Discarded communication steps (fmi2Discard); "
     "always on"),
    ("logStatusWarning", "H2_LOG_WARNING", "Accepted calls that look suspicious (fmi2Warning)"),
    ("logSolver", "H2_LOG_SOLVER", "Solver statistics per communication step and at "
     "fmi2Terminate"),
    ("logFmiCall", "H2_LOG_CALL", "Every FMI function call"),
)

_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\[[0-9]+\])?(\.[A-Za-z_][A-Za-z0-9_]*(\[[0-9]+\])?)*$")


@dataclass(frozen=True)
class FmuVar:
    """One row of the FMU variable table.

    Attributes
    ----------
    vr : int
        Value reference, also the row number (the C table is indexed by it).
    name : str
        FMI variable name (structured naming convention).
    kind : str
        Where the value lives in the C instance: ``"time"``, ``"param"``, ``"solver"``,
        ``"input"``, ``"output"``, ``"state"``, ``"derivative"``.
    index : int
        Index within that vector (``H2SolverParam`` for solver parameters).
    type : str
        FMI base type, ``"Real"`` or ``"Integer"``.
    causality, variability : str
        FMI 2.0 attributes.
    initial : str or None
        FMI 2.0 ``initial`` attribute, ``None`` to omit it.
    unit : str
        SI unit (``"1"`` when dimensionless).
    description : str
        One line shown by FMI tools.
    start : float or None
        Start value, ``None`` where FMI forbids one (calculated variables, time).
    min, max : float
        Accepted range, ``-inf``/``inf`` when unbounded (enforced by ``fmi2Set*``).
    nominal : float or None
        Typical magnitude (states, derivatives, parameters, inputs, outputs).
    derivative_of : int or None
        For a derivative, the value reference of its state.
    c_index : str
        C expression for ``index`` (an enumerator for solver parameters, else the number).
    """

    vr: int
    name: str
    kind: str
    index: int
    type: str
    causality: str
    variability: str
    initial: str | None
    unit: str
    description: str
    start: float | None
    min: float
    max: float
    nominal: float | None
    derivative_of: int | None = None
    c_index: str = ""

    @property
    def sv_index(self) -> int:
        """1-based ScalarVariable index used by ``<ModelStructure>``."""
        return self.vr + 1


def _derivative_unit(unit: str) -> str:
    if unit in ("1", ""):
        return "1/s"
    if unit.endswith("/s"):
        return unit + "2"
    if unit.endswith("/s2"):
        return unit[:-1] + "3"
    return f"{unit}/s"


def _solver_default(sp: SolverParam, spec: PlantSpec) -> float:
    value = getattr(spec, sp.spec_default) if sp.spec_default else sp.default
    overrides = spec.extra.get("solver_defaults", {}) if isinstance(spec.extra, dict) else {}
    value = overrides.get(sp.name, value)
    if not (sp.min <= value <= sp.max):
        raise ValueError(
            f"{spec.identifier}: solver parameter {sp.name} = {value!r}: expected a value in "
            f"[{sp.min:g}, {sp.max:g}]"
        )
    return float(value)


#: Names of the values of the ``solver`` parameter (``RosMethod`` in c_src/rosenbrock.h).
SOLVER_METHODS = {0: "ROS34PW2, the generic default", 1: "ROS34PW2", 2: "RODAS4", 3: "RODAS3",
                  4: "DOPRI5", 5: "AUTO", 6: "RK4"}


def _solver_description(sp: SolverParam, start: float) -> str:
    """``sp.description`` with this variant's default filled in (the ``solver`` parameter
    names its start value: the Kinetic H2 variants start at 5, the reference cars at 1)."""
    if "{start}" not in sp.description:
        return sp.description
    return sp.description.replace(
        "{start}", f"this FMU starts at {start:g}, {SOLVER_METHODS[int(start)]}")


def solver_presets(spec: PlantSpec) -> list[dict]:
    """The solver presets of a variant, by number: ``[{}, task]``.

    Preset 0 (trace) keeps every solver parameter at its start value (``{}``); preset 1
    (task), where the spec has one (``spec.extra["solver_presets"]["task"]``, from
    :data:`h2plant.plant.SOLVER_DEFAULTS`), is ``{"values": {name: value}, "guarantee":
    text}``. Raises ``ValueError`` naming the variant for an unknown preset or parameter, a
    value outside its range or a non-integer value of an Integer parameter."""
    extra = spec.extra if isinstance(spec.extra, dict) else {}
    given = dict(extra.get("solver_presets", {}))
    unknown = [k for k in given if k not in PRESET_NAMES[1:]]
    if unknown:
        raise ValueError(f"{spec.identifier}: solver preset(s) {unknown}: expected "
                         f"{', '.join(PRESET_NAMES[1:])}")
    out: list[dict] = [{}]
    by_name = {sp.name: sp for sp in SOLVER_PARAMS if sp.c_enum != "H2_SP_PRESET"}
    for name in PRESET_NAMES[1:]:
        if name not in given:
            break
        entry = dict(given[name])
        values = dict(entry.get("values", {}))
        for k, v in values.items():
            sp = by_name.get(k)
            if sp is None:
                raise ValueError(f"{spec.identifier}: preset {name}: {k!r} is not a solver "
                                 f"parameter (expected some of {', '.join(by_name)})")
            if not (sp.min <= v <= sp.max) or (sp.type == "Integer" and v != int(v)):
                raise ValueError(f"{spec.identifier}: preset {name}: {k} = {v!r}: expected "
                                 f"{'an integer' if sp.type == 'Integer' else 'a value'} in "
                                 f"[{sp.min:g}, {sp.max:g}]")
        out.append({"values": values, "guarantee": str(entry.get("guarantee", ""))})
    return out


def _preset_description(spec: PlantSpec) -> str:
    """What each preset of the variant sets, for the ``solver_preset`` description."""
    parts = ["0 = trace (the start values of the solver parameters)"]
    for k, pre in enumerate(solver_presets(spec)[1:], start=1):
        vals = ", ".join(f"{n} = {v:g}" for n, v in pre["values"].items())
        parts.append(f"{k} = {PRESET_NAMES[k]} ({vals}" + (f"; {pre['guarantee']}"
                                                          if pre["guarantee"] else "") + ")")
    return "; ".join(parts)


def _check_name(identifier: str, name: str) -> None:
    if not _NAME.match(name):
        raise ValueError(
            f"{identifier}: variable name {name!r} is not a legal FMI structured name "
            "(letters, digits and '_', parts separated by '.')"
        )


def variable_table(spec: PlantSpec) -> list[FmuVar]:
    """Build the FMU variable table of a plant variant.

    Parameters
    ----------
    spec : PlantSpec
        The variant; ``spec.check()`` is called first.

    Returns
    -------
    list of FmuVar
        Rows in value-reference order, ``len == 1 + np + len(SOLVER_PARAMS) + nu + ny + 2 nx``.

    Raises
    ------
    ValueError
        If a name is illegal or used twice, or a start value lies outside its range.
    """
    spec.check()
    rows: list[FmuVar] = []

    def add(**kw) -> FmuVar:
        row = FmuVar(vr=len(rows), **kw)
        rows.append(row)
        return row

    add(name="time", kind="time", index=0, type="Real", causality="independent",
        variability="continuous", initial=None, unit="s", description="Simulation time",
        start=None, min=-math.inf, max=math.inf, nominal=None, c_index="0")

    def check_start(v: Var, what: str) -> None:
        if not (math.isfinite(v.start) and v.min <= v.start <= v.max):
            raise ValueError(
                f"{spec.identifier}: {what} {v.name} start = {v.start!r} {v.unit}: expected a "
                f"finite value in [{v.min:g}, {v.max:g}] {v.unit}"
            )

    for i, v in enumerate(spec.params):
        check_start(v, "parameter")
        add(name=v.name, kind="param", index=i, type="Real", causality="parameter",
            variability="fixed", initial="exact", unit=v.unit, description=v.description,
            start=float(v.start), min=v.min, max=v.max, nominal=v.nominal, c_index=str(i))
    n_presets = len(solver_presets(spec))
    for i, sp in enumerate(SOLVER_PARAMS):
        start = _solver_default(sp, spec)
        desc, hi = _solver_description(sp, start), sp.max
        if sp.c_enum == "H2_SP_PRESET":
            desc, hi = desc.replace("{presets}", _preset_description(spec)), n_presets - 1
        add(name=sp.name, kind="solver", index=i, type=sp.type, causality="parameter",
            variability="fixed", initial="exact", unit=sp.unit, description=desc,
            start=start, min=sp.min, max=float(hi), nominal=None, c_index=sp.c_enum)
    for i, v in enumerate(spec.inputs):
        check_start(v, "input")
        add(name=v.name, kind="input", index=i, type="Real", causality="input",
            variability="continuous", initial=None, unit=v.unit, description=v.description,
            start=float(v.start), min=v.min, max=v.max, nominal=v.nominal, c_index=str(i))
    for i, v in enumerate(spec.outputs):
        add(name=v.name, kind="output", index=i, type="Real", causality="output",
            variability="continuous", initial="calculated", unit=v.unit,
            description=v.description, start=None, min=v.min, max=v.max, nominal=v.nominal,
            c_index=str(i))
    state_rows = []
    for i, v in enumerate(spec.states):
        state_rows.append(add(
            name=STATE_PREFIX + v.name, kind="state", index=i, type="Real", causality="local",
            variability="continuous", initial="calculated", unit=v.unit,
            description=v.description, start=None, min=v.min, max=v.max, nominal=v.nominal,
            c_index=str(i)))
    for i, (v, srow) in enumerate(zip(spec.states, state_rows)):
        add(name=f"der({srow.name})", kind="derivative", index=i, type="Real",
            causality="local", variability="continuous", initial="calculated",
            unit=_derivative_unit(v.unit), description=f"Time derivative of {srow.name}",
            start=None, min=-math.inf, max=math.inf, nominal=v.nominal, derivative_of=srow.vr,
            c_index=str(i))

    seen: dict[str, FmuVar] = {}
    for r in rows:
        if r.kind != "derivative":
            _check_name(spec.identifier, r.name)
        if r.name in seen:
            raise ValueError(
                f"{spec.identifier}: variable name {r.name!r} is used by both a "
                f"{seen[r.name].kind} and a {r.kind}; FMI names must be unique"
            )
        seen[r.name] = r
    return rows
