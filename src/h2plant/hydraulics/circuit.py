"""Generic assembly: a validated netlist becomes a CasADi ODE ``(x, u, p) -> xdot``.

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
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..variables import Var, VariableSets, check_in_range
from .fluid import FLUID_NAMES
from .netlist import BranchDecl, Netlist, cross_relations, load_netlist
from .resistances import CES_CURRENT_RANGE, Line
from .smooth import solve_increasing
from .volumes import Accumulator, volume_mass_function, volume_node_function

__all__ = ["Circuit", "load_circuit", "CylinderPorts"]

ALG_NEWTON_ITER = 6  # Safeguarded Newton steps, algebraic series branch (round-off after 4).
PRESSURE_NOMINAL = 1e6  # [Pa] typical pressure magnitude (solver tolerance scaling).
FLOW_NOMINAL = 1e-4  # [m3/s] typical flow magnitude.
STROKE_RATE_LIMIT = 10.0  # [m/s] physical bound of |Zdot| (suspension strokes stay below ~3 m/s).
FLUID_PARAM_KEYS = ("density", "bulk_modulus", "air_fraction", "vapour_pressure", "viscosity")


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


class Circuit(VariableSets):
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
        states = [Var(f"p_{n}", "Pa", f"absolute pressure in the {descr[n]}", net.p_static, 0.0,
                      math.inf, PRESSURE_NOMINAL) for n in self.volume_nodes]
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

    def check_params(self, p) -> None:
        """Refuse (ValueError naming the parameter) values outside their range or violating a
        relation (rod < bore, precharge below p_static, ...)."""
        check_in_range(self.params, p, "parameter")
        vals = dict(zip(self.param_names, np.asarray(p, dtype=float), strict=True))
        comps = [self.netlist.fluid, self.netlist.ambient] + list(self.netlist.components.values())
        for comp in comps:
            if not all(f"{comp.name}.{s.key}" in vals for s in comp.PARAMS):
                continue
            own = {s.key: vals[f"{comp.name}.{s.key}"] for s in comp.PARAMS}
            for rel in comp.relations(own):
                raise ValueError(f"parameter {comp.name}.{rel.key} = {rel.value:g}: expected "
                                 f"{rel.expected}")
        for rel, comp in cross_relations(self.netlist, {**_file_values(self.netlist), **vals}):
            where = "circuit" if comp is None else comp.name
            raise ValueError(f"parameter {where}.{rel.key} = {rel.value:g}: "
                             f"expected {rel.expected}")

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
        P.update(self._junction_pressures(P, drops, L))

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

    def _junction_pressures(self, P, drops, L) -> dict:
        """Junction pressures from ``N_J Lambda N_J^T p_J = -N_J Lambda (N_V^T p_V + dp)``.

        Solved for the deviation from a reference pressure ``p_ref`` (a volume next to the
        junction cluster): since every branch column of ``N`` sums to zero the system is the same
        with all pressures shifted, and the shifted form is exact at rest (uniform pressure gives
        ``p_J = p_ref`` bit for bit) and free of the cancellation of 1e6 Pa magnitudes.
        """
        J = self.junction_names
        if not J:
            return {}
        jidx = {j: i for i, j in enumerate(J)}
        nJ = len(J)
        # Cluster of each junction (junctions linked directly) and its reference pressure.
        cluster = list(range(nJ))

        def root(i):
            while cluster[i] != i:
                i = cluster[i]
            return i

        for b in self.inertial:
            if b.a in jidx and b.c in jidx:
                cluster[root(jidx[b.a])] = root(jidx[b.c])
        p_ref: dict[int, ca.MX] = {}
        for b in self.inertial:
            for n, other in ((b.a, b.c), (b.c, b.a)):
                if n in jidx and other not in jidx:
                    p_ref.setdefault(root(jidx[n]), P[other])
        ref = [p_ref[root(i)] for i in range(nJ)]

        M = [[0] * nJ for _ in range(nJ)]
        rhs = [0] * nJ
        for b in self.inertial:
            ends = [(b.a, -1), (b.c, +1)]  # incidence N[n, b]
            inv_L = 1 / L[b.name]
            jends = [(jidx[n], N) for n, N in ends if n in jidx]
            if not jends:
                continue
            shift = ref[jends[0][0]]  # one cluster per branch
            known = 0  # sum of N[n, b] (p_n - p_ref) over the branch's volume ends
            for n, N in ends:
                if n not in jidx:
                    known = known + N * (P[n] - shift)
            for j, N in jends:
                rhs[j] = rhs[j] - N * inv_L * (known + drops[b.name])
                for m, Nm in jends:
                    M[j][m] = M[j][m] + N * Nm * inv_L
        diagonal = all(isinstance(M[i][k], int) and M[i][k] == 0
                       for i in range(nJ) for k in range(nJ) if i != k)
        if diagonal:
            # eq. (26) for N lines: p_n = [sum (p_i + dp_i)/L_i] / [sum 1/L_i]
            return {j: ref[i] + rhs[i] / M[i][i] for i, j in enumerate(J)}
        Mmx = ca.vertcat(*[ca.horzcat(*[ca.MX(v) if isinstance(v, int) else v for v in row])
                           for row in M])
        solve = self._fn(f"junction_solve_{nJ}", lambda: _spd_solve_function(nJ))
        dpJ = solve(Mmx, ca.vertcat(*rhs))
        return {j: ref[i] + dpJ[i] for i, j in enumerate(J)}

    def _algebraic_flow(self, b: BranchDecl, dp, current_of, p, fluid):
        """Flow of a branch without inertance: inverse of its folded characteristic."""
        key = "flow_" + "_".join(e.component.function_key for e in b.elements)
        elements = b.elements

        def build():
            dps = ca.SX.sym("dp")
            Is = ca.SX.sym("I", len(elements))
            ths = [e.component.theta_sym() for e in elements]
            fl = ca.SX.sym("fluid", len(FLUID_NAMES))
            atoms = []
            for k, e in enumerate(elements):
                atoms += e.component.atoms(Is[k], ths[k], fl)
            if len(atoms) == 1:
                Qsol = atoms[0].flow(dps)
            else:
                q = ca.SX.sym("q")
                r = sum((a.drop(q) for a in atoms), ca.SX(0)) - dps
                inputs = [q, dps, Is, *ths, fl]
                frdr = ca.Function("residual", inputs, [r, ca.jacobian(r, q)])

                def rdr(Qk):
                    return frdr(Qk, dps, Is, *ths, fl)

                n = len(atoms)
                near = [a.flow(dps / n) for a in atoms]
                far = [a.flow(dps) for a in atoms]

                def nearest_zero(vals):
                    lo_ = hi_ = vals[0]
                    for v in vals[1:]:
                        lo_, hi_ = ca.fmin(lo_, v), ca.fmax(hi_, v)
                    return ca.if_else(dps >= 0, lo_, hi_)

                e1, e2 = nearest_zero(near), nearest_zero(far)
                Qsol = solve_increasing(rdr, ca.fmin(e1, e2), ca.fmax(e1, e2), ALG_NEWTON_ITER)
            names = ["dp", "I"] + [f"theta_{k}" for k in range(len(elements))] + ["fluid"]
            return ca.Function(key, [dps, Is, *ths, fl], [Qsol], names, ["Q"])

        f = self._fn(key, build)
        Is = ca.vertcat(*[current_of(e) for e in elements])
        return f(dp, Is, *[self._theta(p, e.component) for e in elements], fluid)

    # ------------------------------------------------------------------------------------------
    # Numeric helpers
    # ------------------------------------------------------------------------------------------
    @property
    def ode_expanded(self) -> ca.Function:
        """``ode.expand()`` (SX, fast numeric evaluation), built once."""
        if self._ode_num is None:
            self._ode_num = self.ode.expand()
        return self._ode_num

    @property
    def ode_jacobian(self) -> ca.Function:
        """``(x, u, p) -> dxdot/dx`` (nx, nx), exact (AD of the expanded ODE), built once."""
        if self._jac_num is None:
            f = self.ode_expanded
            x, u, p = (ca.SX.sym(n, f.size1_in(i)) for i, n in enumerate("xup"))
            self._jac_num = ca.Function("ode_jac_x", [x, u, p], [ca.jacobian(f(x, u, p), x)],
                                        ["x", "u", "p"], ["dxdot_dx"])
        return self._jac_num

    def component_drop(self, component: str, Q, I=0.0, params=None) -> np.ndarray:
        """Pressure drop [Pa] of one resistive component at flows ``Q`` [m3/s] (array).

        Parameters
        ----------
        component : name of a component used in a branch (``"valve_group"``, ``"chamber_line"``).
        Q : array_like of flows [m3/s]; I : current [A] for current-driven components.
        params : parameter vector (default ``p0``).
        """
        comps = {e.component.name: e.component for b in self.netlist.branches for e in b.elements}
        if component not in comps:
            raise KeyError(f"no component {component!r} in a branch; known: {', '.join(comps)}")
        comp = comps[component]
        params = self.p0 if params is None else np.asarray(params, dtype=float)
        f = self._fn(f"{comp.function_key}_drop", comp.drop_function)
        theta = [params[self._pidx[n]] for n in comp.theta_names]
        fluid = [params[self._pidx[f"{self.netlist.fluid.name}.{k}"]] for k in FLUID_PARAM_KEYS]
        fluid.append(params[self._pidx[f"{self.netlist.ambient.name}.p_atm"]])
        Q = np.atleast_1d(np.asarray(Q, dtype=float))
        fm = f.map(Q.size)
        return np.asarray(fm(Q[None, :], I, theta, fluid)).ravel()

    def numeric(self, params=None) -> NumericODE:
        """A fast numeric evaluator of ``ode`` and its Jacobian for fixed parameters.

        For scipy-style integration: ``rhs(x, u)`` and ``jac(x, u)`` return new numpy arrays and
        cost a few microseconds (CasADi function buffers on the expanded ODE, instead of about
        50 us per call through CasADi's generic Python interface).
        """
        return NumericODE(self, self.p0 if params is None else params)

    def _circuit_list(self, value, what: str) -> list[float]:
        names = list(self.circuits)
        if isinstance(value, dict):
            unknown = set(value) - set(names)
            if unknown:
                raise ValueError(f"{what}: unknown sub-circuit(s) {sorted(unknown)}; known {names}")
            return [value.get(n) for n in names]
        arr = np.broadcast_to(np.asarray(value, dtype=float), (len(names),))
        return [float(v) for v in arr]

    def _uniform_state(self, pressures: list[float]) -> np.ndarray:
        x = np.zeros(self.nx)
        node_p = {}
        for nodes, pc in zip(self.circuits.values(), pressures, strict=True):
            for n in nodes:
                node_p[n] = pc
        for i, n in enumerate(self.volume_nodes):
            x[i] = node_p[n]
        return x

    def rest_state(self, *, Z=None, p=None, mass=None, same_mass: bool = False,
                   params=None) -> np.ndarray:
        """A consistent state at rest: every flow exactly 0, each sub-circuit at one pressure.

        Parameters
        ----------
        Z : strokes [m] (scalar, sequence over :attr:`cylinders` or dict); default design.
        p : rest pressure(s) [Pa] per sub-circuit (scalar, sequence over :attr:`circuits` or
            dict); default ``circuit.p_static``.
        mass : oil mass(es) [kg] per sub-circuit: solve each sub-circuit's pressure so that it
            holds this oil mass (at strokes ``Z``).
        same_mass : if True, ``mass`` is the oil of the design rest state (design strokes,
            ``circuit.p_static``): the circuit as filled, moved to strokes ``Z``.
        params : parameter vector (default ``p0``).

        Returns
        -------
        x : (nx,) ndarray. With zero rates ``ode(x, u, p) = 0`` to round-off.
        """
        params = self.p0 if params is None else np.asarray(params, dtype=float)
        u = self.make_u(Z=Z, Zdot=0.0)
        p_static = params[self._pidx["circuit.p_static"]]
        if same_mass:
            if mass is not None:
                raise ValueError("rest_state: give either mass or same_mass, not both")
            design = self._uniform_state([p_static] * len(self.circuits))
            mass = np.asarray(self.oil_mass(design, self.u0, params)).ravel()
        if mass is None:
            pressures = self._circuit_list(p_static if p is None else p, "p")
            pressures = [p_static if v is None else v for v in pressures]
            return self._uniform_state(pressures)
        if p is not None:
            raise ValueError("rest_state: give either p or mass, not both")
        from scipy.optimize import brentq

        targets = self._circuit_list(mass, "mass")
        pressures = [p_static] * len(self.circuits)
        p_vap = params[self._pidx[f"{self.netlist.fluid.name}.vapour_pressure"]]
        for k, m_target in enumerate(targets):
            if m_target is None:
                continue

            def defect(pc, k=k, m_target=m_target):
                trial = list(pressures)
                trial[k] = pc
                m = np.asarray(self.oil_mass(self._uniform_state(trial), u, params)).ravel()
                return m[k] / m_target - 1.0

            # Oil mass grows strictly with pressure (compressible oil, gas spring).
            pressures[k] = brentq(defect, p_vap + 10.0, 1e9, xtol=1e-9, rtol=1e-15, maxiter=200)
        return self._uniform_state(pressures)

    def static_force(self, p_static=None, params=None, Z=None) -> np.ndarray:
        """Cylinder forces [N] at rest with every chamber at ``p_static`` (default parameter).

        Equals the static rod force ``A_rod (p_static - p_atm)`` per cylinder (eq. 8): with both
        chambers at one pressure the piston areas cancel except for the rod's.
        """
        params = self.p0 if params is None else np.asarray(params, dtype=float)
        x = self.rest_state(Z=Z, p=p_static, params=params)
        return np.asarray(self.force(x, self.make_u(Z=Z, Zdot=0.0), params)).ravel()

    def steady_state(self, Zdot, *, I=None, Z=None, params=None, p=None, n_density_iter: int = 5):
        """The steady-flow state at constant stroke rates (force-velocity curves).

        Chambers keep their pressure (their volume change is fed through the branches), the
        accumulators absorb the net flow at the rest pressure ``p`` (default ``circuit.p_static``):
        every chamber pressure derivative and every flow derivative of :attr:`ode` vanish, only
        the accumulator pressures drift. Needs every sub-circuit to be a tree with exactly one
        accumulator (true for the H2 circuit and the reference dampers).

        Returns
        -------
        x : (nx,) ndarray -- the state. F : (ncyl,) ndarray -- cylinder forces [N].
        """
        params = self.p0 if params is None else np.asarray(params, dtype=float)
        u = self.make_u(Z=Z, Zdot=Zdot, I=I)
        net = self.netlist
        rest = self.rest_state(Z=Z, p=p, params=params)
        nodes_p = {n: rest[i] for i, n in enumerate(self.volume_nodes)}
        incident: dict[str, list[tuple[int, BranchDecl]]] = {n: [] for n in self.node_names}
        for i, b in enumerate(net.branches):
            incident[b.a].append((i, b))
            incident[b.c].append((i, b))
        roots = {}
        for cname, nodes in self.circuits.items():
            acc = [n for n in nodes if n in self.accumulators]
            nb = sum(1 for b in net.branches if b.a in nodes)
            if len(acc) != 1 or nb != len(nodes) - 1:
                raise ValueError(f"steady_state: sub-circuit {cname} must be a tree with exactly "
                                 "one "
                                 f"accumulator (has {len(acc)} accumulators, {nb} branches, "
                                 f"{len(nodes)} nodes)")
            roots[cname] = acc[0]
        fvol = ca.Function("vols", list(self._sym), [self._node_volume_rates()])
        pressures = dict(nodes_p)
        Qb = np.zeros(len(net.branches))
        for _ in range(n_density_iter):
            x = self._state_from(pressures, Qb)
            demand = dict(zip(self.volume_nodes, np.asarray(fvol(x, u, params)).ravel(),
                              strict=True))
            for root in roots.values():
                order, parent = [root], {root: None}
                for n in order:  # breadth-first from the accumulator
                    for i, b in incident[n]:
                        other = b.c if b.a == n else b.a
                        if other not in parent:
                            parent[other] = (n, i, b)
                            order.append(other)
                sub = {n: demand.get(n, 0.0) if n != root else 0.0 for n in order}
                for n in reversed(order[1:]):  # flow toward n through its parent branch
                    par, i, b = parent[n]
                    Qb[i] = sub[n] if b.c == n else -sub[n]
                    sub[par] += sub[n]
                dps = np.asarray(self.branch_drops(Qb, u, params)).ravel()
                pressures[root] = nodes_p[root]
                for n in order[1:]:
                    par, i, b = parent[n]
                    # steady branch: p_from - p_to = dp(Q)
                    pressures[n] = (pressures[par] - dps[i] if b.a == par
                                    else pressures[par] + dps[i])
        x = self._state_from(pressures, Qb)
        return x, np.asarray(self.force(x, u, params)).ravel()

    def _state_from(self, pressures: dict, Qb: np.ndarray) -> np.ndarray:
        x = np.zeros(self.nx)
        for i, n in enumerate(self.volume_nodes):
            x[i] = pressures[n]
        pos = {b.name: i for i, b in enumerate(self.netlist.branches)}
        for k, b in enumerate(self.inertial):
            x[self._nv + k] = Qb[pos[b.name]]
        return x

    def _node_volume_rates(self):
        """Net inflow each volume node needs to hold its pressure, symbolic (nv,).

        From (1'): ``dp/dt = 0`` iff ``Q_in = rho(p)/rho_ref dV/dt``; zero for rigid volumes and
        for the accumulators (they absorb the rest).
        """
        from .fluid import fluid_state_function

        x, u, p = self._sym
        fl = self._fluid_mx(p)
        fstate = fluid_state_function()
        net = self.netlist
        ncyl = len(net.cylinders)
        vec = [ca.MX(0)] * self._nv
        for i, cyl in enumerate(net.cylinders):
            geom = self._funcs[f"{cyl.component.function_key}_volumes"]
            _, dV_reb, _, dV_comp = geom(u[i], u[ncyl + i], self._theta(p, cyl.component))
            for k, dV in ((i, dV_reb), (ncyl + i, dV_comp)):
                rho, _ = fstate(x[k], fl)
                vec[k] = rho / fl[FLUID_NAMES.index("rho_0")] * dV
        return ca.vertcat(*vec)

    def _fluid_mx(self, p):
        net = self.netlist
        return ca.vertcat(*[p[self._pidx[f"{net.fluid.name}.{k}"]] for k in FLUID_PARAM_KEYS],
                          p[self._pidx[f"{net.ambient.name}.p_atm"]])

    def __repr__(self) -> str:
        return (f"<Circuit {self.name!r}: {self.nx} states, {len(self.inputs)} inputs, "
                f"{len(self.params)} parameters>")


class NumericODE:
    """Buffered numeric ``ode`` / Jacobian of a :class:`Circuit` at fixed parameters."""

    def __init__(self, circuit: Circuit, params):
        self.circuit = circuit
        self.nx = circuit.nx
        self._x = np.zeros(circuit.nx)
        self._u = np.zeros(len(circuit.inputs))
        self._p = np.array(params, dtype=float)
        self._xdot = np.zeros(circuit.nx)
        f = circuit.ode_expanded
        jf = circuit.ode_jacobian
        sp = jf.sparsity_out(0)
        self._jnz = np.zeros(sp.nnz())
        self._jrow = np.array(sp.row())
        self._jcol = np.repeat(np.arange(sp.size2()), np.diff(sp.colind()))
        self._fbuf, self._feval = f.buffer()
        self._jbuf, self._jeval = jf.buffer()
        for buf, out in ((self._fbuf, self._xdot), (self._jbuf, self._jnz)):
            buf.set_arg(0, memoryview(self._x))
            buf.set_arg(1, memoryview(self._u))
            buf.set_arg(2, memoryview(self._p))
            buf.set_res(0, memoryview(out))

    def rhs(self, x, u) -> np.ndarray:
        """xdot (nx,) for state ``x`` and input ``u``."""
        self._x[:] = x
        self._u[:] = u
        self._feval()
        return self._xdot.copy()

    def jac(self, x, u) -> np.ndarray:
        """Dense dxdot/dx (nx, nx)."""
        self._x[:] = x
        self._u[:] = u
        self._jeval()
        J = np.zeros((self.nx, self.nx))
        J[self._jrow, self._jcol] = self._jnz
        return J


def _file_values(net: Netlist) -> dict[str, float]:
    vals = {"circuit.p_static": net.p_static}
    for comp in net.components.values():
        for k, v in comp.values.items():
            vals[f"{comp.name}.{k}"] = v
    return vals


def _spd_solve_function(n: int) -> ca.Function:
    """``junction_solve(M, b) -> x`` solving ``M x = b`` for SPD ``M`` (n x n) by an unrolled
    Cholesky factorisation (plain SX: expands and generates C; no pivoting needed for SPD)."""
    M = ca.SX.sym("M", n, n)
    b = ca.SX.sym("b", n)
    Lc = [[None] * n for _ in range(n)]
    for i in range(n):
        for j in range(i + 1):
            s = M[i, j] - sum((Lc[i][k] * Lc[j][k] for k in range(j)), ca.SX(0))
            Lc[i][j] = ca.sqrt(s) if i == j else s / Lc[j][j]
    y = [None] * n
    for i in range(n):
        y[i] = (b[i] - sum((Lc[i][k] * y[k] for k in range(i)), ca.SX(0))) / Lc[i][i]
    xs = [None] * n
    for i in reversed(range(n)):
        xs[i] = (y[i] - sum((Lc[k][i] * xs[k] for k in range(i + 1, n)), ca.SX(0))) / Lc[i][i]
    return ca.Function(f"junction_solve_{n}", [M, b], [ca.vertcat(*xs)], ["M", "b"], ["p_J"])

