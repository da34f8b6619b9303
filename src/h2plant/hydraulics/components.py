"""Component kinds: how a table of ``model/hydraulics/components/*.toml`` becomes parameters.

Every top-level table of a component file is one *component* (one parameter set), named by its
table key and typed by its ``kind``::

    [cylinder]
    kind = "cylinder"
    bore = { value = 50.0, unit = "mm", assumed = "because ..." }

Its quantities become the model parameters ``cylinder.bore``, ... (SI values, ranges and
descriptions from the kind's :class:`ParamSpec` list), shared by every instance that refers to
the component (the four H2 cylinders share ``cylinder.*``). The physics of each kind lives in
:mod:`.fluid`, :mod:`.volumes` and :mod:`.resistances`; this module holds what they share.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..modeldata import ModelDataError, Section
from ..variables import Relation, Var

__all__ = ["ParamSpec", "Component", "KINDS", "register", "Relation"]


@dataclass(frozen=True)
class ParamSpec:
    """One parameter of a component kind.

    Attributes
    ----------
    key : str
        Field name in the TOML table; the parameter is named ``<component>.<key>``.
    dimension : str
        A dimension of :mod:`h2plant.units`; the value is stored in its SI unit.
    description : str
        One line (shown in FMI tools).
    min, max : float
        Physical range in SI, inclusive; enforced on the file and on run-time parameter vectors.
    """

    key: str
    dimension: str
    description: str
    min: float
    max: float


class Component:
    """Base class of all component kinds.

    Parameters
    ----------
    name : str
        Table key, prefix of the parameter names.
    section : Section
        The TOML table (already known to have ``kind = self.kind``).
    library : dict
        All components loaded so far, by name (for kinds that refer to others).

    Attributes
    ----------
    values : dict[str, float]
        SI value of every parameter of this component, by key.
    """

    kind: str = ""
    PARAMS: tuple[ParamSpec, ...] = ()
    has_references = False  # True for kinds that name other components (built after them)
    EXTRA_KEYS: tuple[str, ...] = ()  # non-parameter fields read by read_extra

    def __init__(self, name: str, section: Section, library: dict):
        self.name = name
        self.file = section.file
        self.path = section.path
        self.values: dict[str, float] = {}
        known = {"kind", *(sp.key for sp in self.PARAMS), *self.EXTRA_KEYS}
        for key in section.keys():  # a misspelt field is reported as such, before "missing"
            if key not in known:
                raise section.error(key, section.data[key],
                                    f"no such field in a {self.kind}; known fields: "
                                    + ", ".join(sorted(known - {"kind"})))
        for spec in self.PARAMS:
            self.values[spec.key] = section.quantity(
                spec.key, spec.dimension, minimum=spec.min, maximum=spec.max
            )
        self.read_extra(section, library)
        for rel in self.relations():
            if rel.violated(self.values):
                raise section.error(rel.names[0], section.data.get(rel.names[0]),
                                    rel.qualified(name).expected(self.own_values))
        section.finish(allowed_extra=("kind",))

    # -- hooks for subclasses ---------------------------------------------------------------
    def read_extra(self, section: Section, library: dict) -> None:
        """Read fields that are not parameters (tables, references, design data)."""

    @classmethod
    def relations(cls) -> list[Relation]:
        """Relations between the kind's own parameters (by key) that their ranges alone cannot
        express; evaluated by the loader, :meth:`Circuit.check_params` and the FMU."""
        return []

    def referenced(self) -> list[Component]:
        """Other components whose parameters this one uses (valve group -> checks, CES)."""
        return []

    # -- parameters -------------------------------------------------------------------------
    @property
    def own_param_names(self) -> list[str]:
        return [f"{self.name}.{s.key}" for s in self.PARAMS]

    @property
    def own_values(self) -> dict[str, float]:
        """SI value of every own parameter, by full name ``<component>.<key>``."""
        return {f"{self.name}.{k}": v for k, v in self.values.items()}

    def own_relations(self) -> list[Relation]:
        """:meth:`relations` on the full parameter names of this component."""
        return [rel.qualified(self.name) for rel in self.relations()]

    @property
    def theta_names(self) -> list[str]:
        """Names of the parameter vector ``theta`` the component's functions take, in order."""
        names = list(self.own_param_names)
        for other in self.referenced():
            names += other.theta_names
        return names

    def param_vars(self) -> list[Var]:
        out = []
        for s in self.PARAMS:
            value = self.values[s.key]
            out.append(
                Var(
                    f"{self.name}.{s.key}",
                    _si(s.dimension),
                    s.description,
                    start=value,
                    min=s.min,
                    max=s.max,
                    nominal=abs(value) if value != 0 else 1.0,
                )
            )
        return out

    def unpack(self, theta) -> dict:
        """Own parameters of a symbolic ``theta`` (ordered as :attr:`theta_names`), by key."""
        return {s.key: theta[i] for i, s in enumerate(self.PARAMS)}

    def split_theta(self, theta) -> list:
        """``theta`` cut into [own, referenced_1, referenced_2, ...] pieces."""
        pieces, i = [], len(self.PARAMS)
        pieces.append(theta[:i])
        for other in self.referenced():
            n = len(other.theta_names)
            pieces.append(theta[i : i + n])
            i += n
        return pieces

    def theta_sym(self) -> ca.SX:
        return ca.SX.sym("theta", len(self.theta_names))

    @property
    def function_key(self) -> str:
        """Name under which this component's CasADi functions are built and shared.

        The kind's name when the functions depend on parameters only (all components of that
        kind then call one and the same function, with their own ``theta``); a per-component
        name when they bake in table data (CES section table, tabulated characteristics).
        """
        return self.kind

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.name!r} from {self.file.name}>"


def _si(dimension: str) -> str:
    from .. import units

    return units.SI_UNIT[dimension]


KINDS: dict[str, type[Component]] = {}


def register(cls: type[Component]) -> type[Component]:
    """Class decorator: make a component kind known to the netlist loader."""
    KINDS[cls.kind] = cls
    return cls


def read_reference(section: Section, key: str, library: dict, kinds: Sequence[str]) -> Component:
    """A field naming another component of one of ``kinds`` (must be loaded already)."""
    ref = section.string(key)
    if ref not in library:
        raise section.error(
            key, ref, "the name of a component defined in the included files; known: "
            + ", ".join(sorted(library))
        )
    comp = library[ref]
    if comp.kind not in kinds:
        raise section.error(key, ref,
                            f"a component of kind {' or '.join(kinds)} (it is a {comp.kind})")
    return comp


def strictly_monotone(section: Section, key: str, table, xcol: str, ycol: str, sign: int | None):
    """Refuse a table whose ``xcol`` is not strictly increasing or ``ycol`` not strictly monotone.

    ``sign`` = +1/-1 demands increasing/decreasing ``ycol``; None accepts either.
    """
    x, y = np.asarray(table[xcol]), np.asarray(table[ycol])
    if x.size < 2:
        raise ModelDataError(table.file, f"column {xcol}", list(x), "at least 2 rows")
    dx = np.diff(x)
    if not np.all(dx > 0):
        i = int(np.argmax(~(dx > 0)))
        raise ModelDataError(
            table.file, f"column {xcol}, data row {i + 2}", float(x[i + 1]),
            f"a strictly increasing column (previous row has {x[i]:g} SI)",
        )
    dy = np.diff(y)
    want = sign if sign is not None else (1 if dy[0] > 0 else -1)
    bad = ~(dy * want > 0)
    if np.any(bad):
        i = int(np.argmax(bad))
        word = "increasing" if want > 0 else "decreasing"
        raise ModelDataError(
            table.file, f"column {ycol}, data row {i + 2}", float(y[i + 1]),
            f"a strictly {word} column, i.e. a monotonic characteristic (previous row has "
            f"{y[i]:g} SI)",
        )
