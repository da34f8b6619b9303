"""Assembly: a validated netlist becomes a Circuit, its variables and its CasADi ODE.

``(x, u, p) -> xdot``, generic over netlists.

No virtual volume is ever inserted (paper sec. 3.2):

- **Volumes** (cylinder chambers, accumulators, fixed volumes) carry a pressure state and obey
  the mass balance (1') of :mod:`.volumes`.
- A **branch** is a list of elements in series between two nodes. Its atoms fold into one global
  characteristic: drops add at equal flow (eq. 18-20), inertances add.
- A branch **with inertance** carries its flow as a state (eq. 16, 23):
  ``dQ/dt = (p_from - p_to - dp_branch(Q)) / L_branch``.
- A branch **without inertance** between two volumes has an *algebraic* flow, the exact inverse
  of its folded characteristic: explicit for a single atom, otherwise an unrolled safeguarded
  Newton iteration bracketed by the atoms' own inverses (if ``dp = sum_i f_i^-1(Q)`` then
  ``min_i f_i(dp/n) <= Q <= min_i f_i(dp)`` for ``dp > 0``), ending with an unconditional Newton
  step that makes its derivative the implicit-function-theorem one. Plain SX: it expands and
  generates C (the ``newton`` rootfinder plugin would not).
- **Junctions** are massless: the flows meeting there obey ``sum Q = 0`` (eq. 25) at all times
  and their pressures follow from the derivative of those constraints (eq. 26). For junctions
  ``J`` linked to volumes ``V`` by inertial branches with incidence ``N`` (``+1`` where a branch
  enters a node, ``-1`` where it leaves) and ``Lambda = diag(1/L_b)``:

      N_J Lambda N_J^T p_J = -N_J Lambda (N_V^T p_V + dp(Q))

  a weighted graph Laplacian, symmetric positive definite as soon as every cluster of junctions
  reaches a volume (checked by the netlist loader). When no branch links two junctions (the H2
  circuit) it is diagonal and each row is eq. (26) for N lines,
  ``p_n = [sum (p_i + dp_i)/L_i] / [sum 1/L_i]``; otherwise it is solved by an unrolled symbolic
  Cholesky factorisation (small, plain SX).

Every component function is a ``casadi.Function`` built once per kind (or per table) and *called*
once per instance (the 8 H2 valve groups share one, the 12 lines one, the 10 volumes one), so the
generated C stays small; ``ode.expand()`` inlines them for fast numeric evaluation.

This module holds the variables and the assembly; the junction solve and the algebraic
inversion are in :mod:`.algebraic`, the numeric helpers (rest and steady states, static force,
buffered ODE) in :mod:`.numeric` (methods of :class:`Circuit` all the same).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..variables import Var, VariableSets, check_in_range
from .algebraic import algebraic_flow_function, junction_pressures
from .components import Relation
from .fluid import FLUID_NAMES, FLUID_PARAM_KEYS
from .netlist import BranchDecl, Netlist, load_netlist
from .netlist import relations as netlist_relations
from .numeric import CircuitNumerics, NumericODE
from .resistances import CES_CURRENT_RANGE, Line
from .volumes import CAVITY_S_MIN, Accumulator, volume_mass_function, volume_node_function

__all__ = ["Circuit", "load_circuit", "CylinderPorts", "NumericODE"]

PRESSURE_NOMINAL = 1e6  # [Pa] typical pressure magnitude (solver tolerance scaling).
FLOW_NOMINAL = 1e-4  # [m3/s] typical flow magnitude.
STROKE_RATE_LIMIT = 10.0  # [m/s] physical bound of |Zdot| (suspension strokes stay below ~3 m/s).


@dataclass(frozen=True)
class CylinderPorts:
    """Where cylinder ``name`` sits in the vectors: its inputs, force and chamber states."""

    name: str
    i_Z: int  # index of Z_<name> in u
    i_Zdot: int  # index of Zdot_<name> in u
    i_force: int  # index in the output of ``force``
    i_reb: int  # index of p_reb_<name> in x
    i_comp: int  # index of p_comp_<name> in x


def load_circuit(name_or_path) -> Circuit:
    """Load a netlist (name in ``model/hydraulics/`` or path) and assemble its ODE.

    Examples
    --------
    >>> c = load_circuit("kinetic_h2")
    >>> c.ode(c.rest_state(), c.u0, c.p0)   # xdot = 0 at rest
    """
    return Circuit(load_netlist(name_or_path))


def _natural_key(s: str):
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", s)]


class Circuit(CircuitNumerics, VariableSets):
    """A hydraulic circuit as a CasADi ODE, with its variables and output functions.

    Attributes
    ----------
    states, inputs, params : list of Var
        SI units, one-line descriptions, physical ranges, nominal magnitudes.
    state_names, input_names, param_names : list of str
    p0 : (np,) ndarray -- default parameter values.
    u0 : (nu,) ndarray -- design static strokes, zero rates, 1.0 A on every valve.
    ode : casadi.Function -- ``(x, u, p) -> xdot``.
    force : casadi.Function -- ``(x, u, p) -> F`` (ncyl,), [N], positive pushes the cylinder apart.
    oil_mass : casadi.Function -- ``(x, u, p) -> m`` (ncirc,), [kg], total oil per sub-circuit
        (volume nodes plus the constant mass of the incompressible lines).
    junction_pressures : casadi.Function -- ``(x, u, p) -> p_J`` (nJ,), [Pa].
    branch_flows : casadi.Function -- ``(x, u, p) -> Q`` (nbranch,), [m3/s], all branches
        (flow states and algebraic flows), order of :attr:`branch_names`.
    node_pressures : casadi.Function -- ``(x, u, p) -> p`` of :attr:`node_names`.
    gas_volumes : casadi.Function -- ``(x, u, p) -> V_gas`` of :attr:`accumulators`, [m3].
    branch_drops : casadi.Function -- ``(Q, u, p) -> dp`` folded characteristic of every branch.
    circuits : dict[str, list[str]] -- sub-circuit name -> its nodes.
    cylinders : list of str -- cylinder names, in the order of Z/Zdot inputs and forces.
    cylinder_ports : list of CylinderPorts
    junction_names, branch_names, node_names, accumulators : list of str
    """

    def __init__(self, net: Netlist):
        self.netlist = net
        self.name = net.name
        self.file = net.file
        self.description = net.description
        self._funcs: dict[str, ca.Function] = {}
        self._build_variables()
        self._build_functions()

    # ------------------------------------------------------------------------------------------
    # Variables
    # ------------------------------------------------------------------------------------------
    def _build_variables(self):
        net = self.netlist
        params: list[Var] = []
        seen: dict[str, int] = {}

        def add_component(comp):
            for v in comp.param_vars():
                if v.name not in seen:
                    seen[v.name] = len(params)
                    params.append(v)
            for other in comp.referenced():
                add_component(other)

        add_component(net.fluid)
        add_component(net.ambient)
        seen["circuit.p_static"] = len(params)
        params.append(Var("circuit.p_static", "Pa",
                          "absolute static (rest) pressure of every sub-circuit",
                          net.p_static, 1e4, 1e8, net.p_static))
        for cyl in net.cylinders:
            add_component(cyl.component)
        for vol in net.volumes:
            add_component(vol.component)
        for b in net.branches:
            for e in b.elements:
                add_component(e.component)
        self.params = params
        self._pidx = seen

        self.cylinders = [c.name for c in net.cylinders]
        currents = sorted({e.current for b in net.branches for e in b.elements if e.current},
                          key=_natural_key)
        inputs = []
        for c in net.cylinders:
            inputs.append(Var(f"Z_{c.name}", "m",
                              f"stroke (extension) of cylinder {c.name}: Zmax fully rebounded, 0 "
                              "fully compressed", c.component.design_static_stroke, 0.0,
                              c.component.values["stroke"], c.component.values["stroke"] / 2))
        for c in net.cylinders:
            inputs.append(Var(f"Zdot_{c.name}", "m/s", f"stroke rate dZ/dt of cylinder {c.name} "
                              "(> 0 extending)", 0.0, -STROKE_RATE_LIMIT, STROKE_RATE_LIMIT, 1.0))
        for name in currents:
            inputs.append(Var(name, "A", f"CES electro-valve current {name}", 1.0,
                              CES_CURRENT_RANGE[0], CES_CURRENT_RANGE[1], 1.0))
        self.inputs = inputs
        self.currents = currents

        self.volume_nodes = net.volume_nodes
        self.junction_names = list(net.junctions)
        self.node_names = self.volume_nodes + self.junction_names
        self.inertial = [b for b in net.branches if b.inertial]
        self.algebraic = [b for b in net.branches if not b.inertial]
        self.branch_names = [b.name for b in net.branches]
        descr = {}
        for c in net.cylinders:
            descr[c.reb_node] = f"rebound chamber of cylinder {c.name}"
            descr[c.comp_node] = f"compression chamber of cylinder {c.name}"
        for v in net.volumes:
            descr[v.name] = f"{v.component.kind.replace('_', ' ')} {v.name}"
        # below p_vap + CAVITY_S_MIN the cavity law is its linear tail (a cavity of 97 m3 and
        # more, volumes.py "Cavitation"): no solution gets there, so the FMU's solver rejects
        # steps that do (a W-method step with a reused Jacobian did, issue 12)
        floor = (f"{net.fluid.name}.vapour_pressure", CAVITY_S_MIN)
        states = [Var(f"p_{n}", "Pa", f"absolute pressure in the {descr[n]}", net.p_static, 0.0,
                      math.inf, PRESSURE_NOMINAL, solver_floor=floor) for n in self.volume_nodes]
        states += [Var(f"Q_{b.name}", "m3/s",
                       f"volume flow (mass flow / rho_ref) in branch {b.name}, "
                       f"> 0 from {b.a} to {b.c}",
                       0.0, -math.inf, math.inf, FLOW_NOMINAL) for b in self.inertial]
        self.states = states
        self.circuits = dict(net.circuits)
        self.accumulators = [v.name for v in net.volumes if isinstance(v.component, Accumulator)]
        nv = len(self.volume_nodes)
        self.cylinder_ports = [
            CylinderPorts(c.name, i, len(net.cylinders) + i, i, i, len(net.cylinders) + i)
            for i, c in enumerate(net.cylinders)
        ]
        self._nv = nv

    @property
    def nx(self) -> int:
        return len(self.states)

    @property
    def nv(self) -> int:
        """Number of pressure states (one per volume node); they come first in ``x``."""
        return self._nv

    def default(self, name: str) -> float:
        """Default (file) value of parameter ``name`` [SI]."""
        return float(self.p0[self.param_index(name)])

    def param_index(self, name: str) -> int:
        """Index of parameter ``name`` in ``p``."""
        try:
            return self._pidx[name]
        except KeyError:
            raise KeyError(f"no parameter {name!r}; known: {', '.join(self.param_names)}") from None

    def params_with(self, base=None, **changes) -> np.ndarray:
        """A parameter vector: ``base`` (default ``p0``) with changes given as
        ``{"cylinder.bore": 0.05}``-style keyword pairs (dots written as ``__``)."""
        p = np.array(self.p0 if base is None else base, dtype=float)
        for key, value in changes.items():
            p[self.param_index(key.replace("__", "."))] = value
        return p

    def relations(self) -> list[Relation]:
        """The relations between this circuit's parameters (full names), each once: those of
        the components it uses and those between them (:func:`.netlist.relations`). The plant
        evaluates the same expressions symbolically for the FMU's initialisation check."""
        names, out, seen = set(self.param_names), [], set()
        for rel in netlist_relations(self.netlist):
            if set(rel.names) <= names and rel.text not in seen:
                seen.add(rel.text)
                out.append(rel)
        return out

    def check_params(self, p) -> None:
        """Refuse (ValueError naming the parameter) values outside their range or violating a
        relation (:meth:`relations`: rod < bore, precharge below p_static, ...)."""
        check_in_range(self.params, p, "parameter")
        vals = dict(zip(self.param_names, np.asarray(p, dtype=float), strict=True))
        for rel in self.relations():
            if rel.violated(vals):
                raise ValueError(rel.refusal(vals))

    def make_u(self, Z=None, Zdot=None, I=None) -> np.ndarray:
        """An input vector from strokes, rates (per cylinder: scalar, sequence or dict) and
        currents (scalar for all valves, sequence or dict)."""
        u = self.u0.copy()
        n = len(self.cylinders)
        for offset, value, names in ((0, Z, self.cylinders), (n, Zdot, self.cylinders),
                                     (2 * n, I, self.currents)):
            if value is None:
                continue
            if isinstance(value, dict):
                for k, v in value.items():
                    u[offset + names.index(k)] = v
            else:
                u[offset: offset + len(names)] = np.broadcast_to(np.asarray(value, float),
                                                                 (len(names),))
        return u

    # ------------------------------------------------------------------------------------------
    # CasADi functions
    # ------------------------------------------------------------------------------------------
    def _fn(self, key: str, build):
        if key not in self._funcs:
            self._funcs[key] = build()
        return self._funcs[key]

    def _theta(self, p, comp):
        idx = [self._pidx[n] for n in comp.theta_names]
        return p[idx] if idx else ca.MX(0, 1)

    def _build_functions(self):
        net = self.netlist
        x = ca.MX.sym("x", self.nx)
        u = ca.MX.sym("u", len(self.inputs))
        p = ca.MX.sym("p", len(self.params))
        self._sym = (x, u, p)
        fluid = self._fluid_mx(p)
        ncyl = len(net.cylinders)
        uidx = {n: i for i, n in enumerate(self.input_names)}

        P: dict[str, ca.MX] = {n: x[i] for i, n in enumerate(self.volume_nodes)}
        V: dict[str, tuple] = {}  # node -> (V, dV_dp, dV_dt)
        forces = []
        for i, cyl in enumerate(net.cylinders):
            comp = cyl.component
            geom = self._fn(f"{comp.function_key}_volumes", comp.geometry_function)
            fforce = self._fn(f"{comp.function_key}_force", comp.force_function)
            th = self._theta(p, comp)
            V_reb, dV_reb, V_comp, dV_comp = geom(u[i], u[ncyl + i], th)
            V[cyl.reb_node] = (V_reb, 0, dV_reb)
            V[cyl.comp_node] = (V_comp, 0, dV_comp)
            forces.append(fforce(P[cyl.reb_node], P[cyl.comp_node], th, fluid))
        gas = []
        for vol in net.volumes:
            comp = vol.component
            fvol = self._fn(f"{comp.function_key}_volume", comp.volume_function)
            Vn, dVdp = fvol(P[vol.name], self._theta(p, comp))
            V[vol.name] = (Vn, dVdp, 0)
            if isinstance(comp, Accumulator):
                fgas = self._fn(f"{comp.function_key}_gas", comp.gas_function)
                gas.append(fgas(P[vol.name], self._theta(p, comp)))

        def current_of(e):
            return u[uidx[e.current]] if e.current else ca.MX(0)

        # Inertial branches: folded drop and inertance (eq. 23).
        Q: dict[str, ca.MX] = {}
        drops: dict[str, ca.MX] = {}
        L: dict[str, ca.MX] = {}
        for k, b in enumerate(self.inertial):
            Qb = x[self._nv + k]
            Q[b.name] = Qb
            drops[b.name] = self._branch_drop(b, Qb, current_of, p, fluid)
            Lb = 0  # inertances in series add (eq. 23)
            for e in b.elements:
                if e.component.has_inertance:
                    fL = self._fn(f"{e.component.function_key}_inertance",
                                  e.component.inertance_function)
                    Lb = Lb + fL(self._theta(p, e.component), fluid)
            L[b.name] = Lb

        # Junction pressures from the derivative of the flow constraints (eq. 26, generalised).
        P.update(junction_pressures(self.junction_names, self.inertial, P, drops, L,
                                    self._fn))

        # Algebraic branches: exact inverse of the folded characteristic.
        for b in self.algebraic:
            Q[b.name] = self._algebraic_flow(b, P[b.a] - P[b.c], current_of, p, fluid)

        Q_in = {n: 0 for n in self.volume_nodes}
        for b in net.branches:
            if b.a in Q_in:
                Q_in[b.a] = Q_in[b.a] - Q[b.name]
            if b.c in Q_in:
                Q_in[b.c] = Q_in[b.c] + Q[b.name]
        fnode = self._fn("volume_node", volume_node_function)
        pdot = [fnode(P[n], Q_in[n], V[n][0], V[n][1], V[n][2], fluid) for n in self.volume_nodes]
        Qdot = [(P[b.a] - P[b.c] - drops[b.name]) / L[b.name] for b in self.inertial]
        xdot = ca.vertcat(*pdot, *Qdot)

        # Oil mass per sub-circuit: volume nodes + constant line contents (incompressible).
        fmass = self._fn("volume_mass", volume_mass_function)
        rho_ref = fluid[FLUID_NAMES.index("rho_0")]
        mass = []
        for nodes in self.circuits.values():
            m = 0
            for n in nodes:
                if n in V:
                    m = m + fmass(P[n], V[n][0], fluid)
            for b in net.branches:
                if b.a in nodes:
                    for e in b.elements:
                        if isinstance(e.component, Line):
                            t = e.component.unpack(self._theta(p, e.component))
                            m = m + rho_ref * math.pi * t["bore"] ** 2 / 4 * t["length"]
            mass.append(m)

        names = (["x", "u", "p"],)  # input names of every output function
        self.ode = ca.Function("ode", [x, u, p], [xdot], *names, ["xdot"])
        self.force = ca.Function("force", [x, u, p], [ca.vertcat(*forces)], *names, ["F"])
        self.oil_mass = ca.Function("oil_mass", [x, u, p], [ca.vertcat(*mass)], *names, ["m"])
        self.junction_pressures = ca.Function(
            "junction_pressures", [x, u, p],
            [ca.vertcat(*[P[j] for j in self.junction_names]) if self.junction_names
             else ca.MX(0, 1)], *names, ["p_J"])
        self.branch_flows = ca.Function(
            "branch_flows", [x, u, p], [ca.vertcat(*[Q[n] for n in self.branch_names])],
            *names, ["Q"])
        self.node_pressures = ca.Function(
            "node_pressures", [x, u, p], [ca.vertcat(*[P[n] for n in self.node_names])],
            *names, ["p_nodes"])
        self.gas_volumes = ca.Function("gas_volumes", [x, u, p],
                                       [ca.vertcat(*gas) if gas else ca.MX(0, 1)], *names,
                                       ["V_gas"])
        Qs = ca.MX.sym("Q", len(net.branches))
        self.branch_drops = ca.Function(
            "branch_drops", [Qs, u, p],
            [ca.vertcat(*[self._branch_drop(b, Qs[i], current_of, p, fluid)
                          for i, b in enumerate(net.branches)])],
            ["Q", "u", "p"], ["dp"])
        self._ode_num = None
        self._jac_num = None

    def _branch_drop(self, b: BranchDecl, Qb, current_of, p, fluid):
        """Folded drop of a branch: element drops added at equal flow (eq. 18-19, 23)."""
        dp = 0
        for e in b.elements:
            fdrop = self._fn(f"{e.component.function_key}_drop", e.component.drop_function)
            dp = dp + fdrop(Qb, current_of(e), self._theta(p, e.component), fluid)
        return dp

    def _algebraic_flow(self, b: BranchDecl, dp, current_of, p, fluid):
        """Flow of a branch without inertance: inverse of its folded characteristic."""
        key = "flow_" + "_".join(e.component.function_key for e in b.elements)
        f = self._fn(key, lambda: algebraic_flow_function(key, b.elements))
        Is = ca.vertcat(*[current_of(e) for e in b.elements])
        return f(dp, Is, *[self._theta(p, e.component) for e in b.elements], fluid)

    def _fluid_mx(self, p):
        net = self.netlist
        return ca.vertcat(*[p[self._pidx[f"{net.fluid.name}.{k}"]] for k in FLUID_PARAM_KEYS],
                          p[self._pidx[f"{net.ambient.name}.p_atm"]])

    def __repr__(self) -> str:
        return (f"<Circuit {self.name!r}: {self.nx} states, {len(self.inputs)} inputs, "
                f"{len(self.params)} parameters>")


