"""Named, unit-carrying scalar variables shared by hydraulics, vehicle, plant and FMUs.

A :class:`Var` describes one scalar of a state, input, parameter or output vector: its name, SI
unit, a description, a default/start value, the physical range and a nominal magnitude (used to
scale solver tolerances). The FMU variable table and ``modelDescription.xml`` are generated from
lists of these, so names, units and ranges are written exactly once. A :class:`Relation` is a
constraint between parameters that their ranges cannot express, also written once.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

__all__ = ["Var", "VariableSets", "names", "starts", "nominals", "index_of", "check_in_range",
           "Relation"]


@dataclass(frozen=True)
class Var:
    """One scalar variable.

    Attributes
    ----------
    name : str
        Identifier, unique within its vector (``p_reb_fl``, ``cylinder.bore``).
    unit : str
        SI unit (``"Pa"``, ``"m3/s"``, ``"rad"``, ``"1"`` for dimensionless).
    description : str
        One line for users, shown by FMI tools.
    start : float
        Default value (parameters, inputs) or typical initial value (states).
    min, max : float
        Physical range (``-inf``/``inf`` when unbounded); parameters and inputs outside it
        are refused.
    nominal : float
        Typical magnitude, > 0; scales absolute solver tolerances.
    solver_floor : (str, float) or None
        States only: ``(parameter, offset)``. The FMU's Co-Simulation solver rejects an
        adaptive step that ends with this state below ``max(min, value of parameter +
        offset)``, a bound that depends on a parameter (a pressure just above the vapour
        pressure). None: no bound is enforced (``min`` alone is not).
    """

    name: str
    unit: str
    description: str
    start: float = 0.0
    min: float = -math.inf
    max: float = math.inf
    nominal: float = 1.0
    solver_floor: tuple[str, float] | None = None

    def __post_init__(self):
        if not self.name or any(c.isspace() for c in self.name):
            raise ValueError(f"Var.name = {self.name!r}: expected a non-empty name without spaces")
        if not (self.nominal > 0 and math.isfinite(self.nominal)):
            raise ValueError(
                f"Var {self.name}: nominal = {self.nominal!r}: expected a positive number"
            )
        if self.min > self.max:
            raise ValueError(f"Var {self.name}: min = {self.min} > max = {self.max}")

    def with_start(self, start: float) -> Var:
        return replace(self, start=float(start))


def names(vs: Iterable[Var]) -> list[str]:
    return [v.name for v in vs]


def starts(vs: Iterable[Var]) -> np.ndarray:
    return np.array([v.start for v in vs], dtype=float)


def nominals(vs: Iterable[Var]) -> np.ndarray:
    return np.array([v.nominal for v in vs], dtype=float)


def index_of(vs: Sequence[Var], name: str) -> int:
    for i, v in enumerate(vs):
        if v.name == name:
            return i
    raise KeyError(f"no variable named {name!r}; known: {', '.join(names(vs))}")


def check_in_range(vs: Sequence[Var], values, what: str) -> None:
    """Raise ``ValueError`` naming the first value that is not finite or outside its range."""
    values = np.asarray(values, dtype=float).ravel()
    if values.shape != (len(vs),):
        raise ValueError(f"{what}: expected {len(vs)} values, got {values.size}")
    for v, x in zip(vs, values):
        if not math.isfinite(x):
            raise ValueError(f"{what} {v.name} = {x}: expected a finite number [{v.unit}]")
        if x < v.min or x > v.max:
            raise ValueError(
                f"{what} {v.name} = {x:g} {v.unit}: "
                f"expected a value in [{v.min:g}, {v.max:g}] {v.unit}"
            )


@dataclass(frozen=True)
class Relation:
    """A relation between parameters that their ranges cannot express, written once.

    The same :attr:`holds` expression is evaluated on floats by the model-file loaders and
    :meth:`Circuit.check_params <h2plant.hydraulics.Circuit.check_params>` (giving a bool), and
    on CasADi symbols by the plant's ``checks`` function (``h2plant.plant.plant_relations``),
    which the FMU evaluates before initialisation (giving 1 or 0). A relation holds iff the
    value is true / positive, so NaN never passes.

    Attributes
    ----------
    names : tuple of str
        The parameters it relates, in the order :attr:`holds` takes them; ``names[0]`` is the
        one a refusal blames (the field reported in a model file).
    text : str
        What must hold, written with :attr:`names`, e.g. ``"rod_diameter < bore"``.
    holds : callable
        ``holds(*values)``: a comparison (``<``, ``<=``, ...) of the values, written with
        operators that floats and CasADi symbols share.
    why : str
        The physical reason, quoted in refusals.
    """

    names: tuple[str, ...]
    text: str
    holds: Callable[..., Any]
    why: str

    def qualified(self, prefix: str) -> Relation:
        """The relation with every name written ``<prefix>.<name>`` (a component's parameters)."""
        full = {n: f"{prefix}.{n}" for n in self.names}
        text = re.sub(r"[A-Za-z_][A-Za-z_0-9.]*", lambda m: full.get(m.group(0), m.group(0)),
                      self.text)
        return Relation(tuple(full[n] for n in self.names), text, self.holds, self.why)

    def evaluate(self, values: Mapping[str, Any]):
        """:attr:`holds` of ``values[name]`` for each of :attr:`names`."""
        return self.holds(*(values[n] for n in self.names))

    def violated(self, values: Mapping[str, float]) -> bool:
        return not bool(self.evaluate(values))

    def expected(self, values: Mapping[str, float]) -> str:
        """What a refusal says was expected: the relation, its reason and the other values."""
        others = ", ".join(f"{n} = {values[n]:g}" for n in self.names[1:])
        return f"{self.text} ({self.why}{'; here ' + others if others else ''})"

    def refusal(self, values: Mapping[str, float]) -> str:
        """The error message of run-time parameter checks (names the blamed parameter)."""
        return f"parameter {self.names[0]} = {values[self.names[0]]:g}: expected " \
            + self.expected(values)


class VariableSets:
    """Mixin for models holding ``states``, ``inputs`` and ``params`` lists of :class:`Var`:
    their names and default vectors, under both spellings the package uses."""

    @property
    def state_names(self) -> list[str]:
        return names(self.states)

    @property
    def input_names(self) -> list[str]:
        return names(self.inputs)

    @property
    def param_names(self) -> list[str]:
        return names(self.params)

    x_names = state_names
    u_names = input_names
    p_names = param_names

    @property
    def p0(self) -> np.ndarray:
        """Default parameter vector."""
        return starts(self.params)

    @property
    def u0(self) -> np.ndarray:
        """Default input vector."""
        return starts(self.inputs)
