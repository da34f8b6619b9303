"""Numeric helpers on an assembled circuit: rest and steady states, static force, drops, fast ODE.

:class:`CircuitNumerics` is the part of :class:`~.circuit.Circuit` that evaluates the assembled
CasADi functions with numbers (it uses the circuit's variables and functions, builds no model
equation); :class:`NumericODE` is a buffered evaluator of the ODE and its Jacobian.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from .fluid import FLUID_NAMES, FLUID_PARAM_KEYS
from .netlist import BranchDecl

__all__ = ["CircuitNumerics", "NumericODE"]


class CircuitNumerics:
    """Numeric methods of :class:`~.circuit.Circuit` (mixed in; see there for the attributes)."""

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


class NumericODE:
    """Buffered numeric ``ode`` / Jacobian of a :class:`Circuit` at fixed parameters."""

    def __init__(self, circuit, params):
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
