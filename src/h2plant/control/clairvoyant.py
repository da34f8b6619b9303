"""The clairvoyant bound: the best comfort any semi-active controller could reach on a road.

Given a road known in advance, :func:`clairvoyant_bound` chooses the eight CES currents of the
whole run, each in [0.3, 1.6] A, held over the control steps and seen by the car through the
valves' first-order lag, to minimise the campaign's comfort metric, the Wk-weighted RMS body
acceleration, subject to

* road holding no worse than the best constant current: every corner's dynamic tyre-load RMS
  (relative to its static load) at most that constant's ``tyre_load_rms_rel`` (the largest
  over the corners, the campaign's indicator);
* the strokes inside the stop-free range (no stop contacts), where the best constant has none.

"Best constant current" is the constant of the campaign's set with the least Wk RMS on the same
plant and road. Both indicators are taken as the campaign takes them (``ride_kpis``: after the
same ``skip``, on the samples of the control steps).

The plant is the reduced semi-active plant (:mod:`h2plant.control.reduced_plant`), on which
every controller can also run (:meth:`ReducedPlant.closed_loop`), so the bound and the
controllers are compared on one plant; the optimal schedule is also replayed open loop on the
FMU (``h2plant control`` does both).

Method: direct multiple shooting with CasADi and IPOPT (MUMPS), one shooting interval per
control step: every node carries the car state, the effective currents, the valve forces, the
Wk filter states and the tyre-load running sums, and the interval equations are the reduced
plant's own step (trapezoidal car, exact lag), linear in the node variables, so they go to IPOPT
as one constant sparse matrix. The Wk weighting is carried by its filter states
(:func:`h2plant.ride.iso2631.weighting_ss`), discretised exactly for a body acceleration linear
between samples (first-order hold: 0.08 % below the campaign's FFT weighting); the only
nonlinear equations are the valve law at every node (compiled with its exact first and second
derivatives) and the tyre-load sums. Cost, measured on this 2-core machine under load: the
whole 20 s road (10000 intervals, 460k variables) 7.8 s of CPU per IPOPT iteration, 4.5 s of it
in MUMPS; so the campaign bounds a shorter stretch (``[clairvoyant] duration``).

The problem is not convex (the valve force is a product of current-set resistance and flow):
IPOPT returns a local optimum; it is started from the best constant current and from the most
comfortable feasible schedule among any given (``warm_starts``, e.g. the controllers' own);
the result is the best feasible schedule found, a start included should IPOPT stop (its
iteration limit) above it. Its gain is
a gain that a clairvoyant schedule *reaches* on this plant, a lower estimate of the true bound:
``tests/test_clairvoyant.py`` checks that every controller on the same plant and road stays
below it.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
import scipy.linalg

from ..vehicle import CORNERS
from .valve_map import I_MAX, I_MIN

#: IPOPT settings of the bound: convergence tolerance, iteration limit.
IPOPT_TOL, IPOPT_MAX_ITER = 1e-7, 300
#: Relative slack on the tyre-load constraint when a schedule's run is checked (IPOPT meets
#: its constraints to its tolerance, and the run re-integrates the schedule).
TYRE_RTOL = 1e-3
#: MUMPS' ordering in IPOPT: 2 = approximate minimum fill (2-3x faster than the automatic
#: choice on 1000 intervals, benchmarks/clairvoyant_cost.py; SCOTCH and METIS 2-3x slower).
MUMPS_ORDER = 2


@dataclass
class BoundResult:
    """A clairvoyant schedule and what it reaches (see :func:`clairvoyant_bound`).

    ``currents`` (n, 8) [A] commanded schedule, row k held over [t_k, t_k+1); ``run`` its
    trace on the reduced plant; ``kpis`` the campaign's indicators of that trace; ``constants``
    ``{current [A]: kpis}`` of the constant currents on the same plant; ``best_constant`` the
    one with the least Wk RMS and ``tyre_limit`` its tyre-load indicator (the constraint);
    ``gain`` ``1 - Wk / Wk(best constant)``; ``stats`` of the optimisation (IPOPT status,
    iterations, CPU [s], objective, starts tried).
    """

    excitation: str
    t: np.ndarray
    currents: np.ndarray
    run: object
    kpis: dict
    constants: dict
    best_constant: float
    tyre_limit: float
    gain: float
    skip: float
    stats: dict = field(default_factory=dict)


def _foh(A, B, h):
    """Exact discretisation of ``dx/dt = A x + B u`` for ``u`` linear between samples:
    ``x_{k+1} = Phi x_k + G0 u_k + G1 u_{k+1}``."""
    n, m = B.shape
    M = np.zeros((n + 2 * m, n + 2 * m))
    M[:n, :n], M[:n, n:n + m] = A * h, B * h
    M[n:n + m, n + m:] = np.eye(m)
    E = scipy.linalg.expm(M)
    Phi, Gz, Gl = E[:n, :n], E[:n, n:n + m], E[:n, n + m:]
    return Phi, Gz - Gl, Gl


def stroke_window(fmu_or_params=None) -> dict:
    """Stroke deviations [m] from the equilibrium ``corner -> (low, high)`` at which the stops
    touch, from an FMU's parameter starts (``report.stop_limits``) or the plant's defaults."""
    from ..plant import variant

    spec = variant("H2Poster").spec
    start = {v.name: float(v.start) for v in spec.params}
    if isinstance(fmu_or_params, dict):
        start.update(fmu_or_params)
    out = {}
    for c in CORNERS:
        axle = "front" if c[0] == "f" else "rear"
        out[c] = (-start[f"{axle}.bump_clearance"], start[f"{axle}.rebound_clearance"])
    return out


def _kpis(run, excitation, skip):
    from .report import kpis_of

    return kpis_of(run, None, excitation, skip)


def constant_runs(plant, excitation, currents, skip):
    """``{current: (run, kpis)}`` of constant currents on the reduced plant."""
    out = {}
    for I in currents:
        run = plant.run_schedule(excitation, float(I), case=f"{excitation.name}/H2_{I:g}A")
        out[float(I)] = (run, _kpis(run, excitation, skip))
    return out


def _compiled_law(plant):
    """The plant's corner law compiled with its Jacobian and Hessian (cached on disk), or the
    SX function itself without a C compiler."""
    from ..jit import compiled

    try:
        return compiled(plant.corner_law, hessian=True)
    except RuntimeError:
        return plant.corner_law


class _Problem:
    """The NLP of one road on one reduced plant (built once, solved from several starts).

    Nodes ``k = 0..n`` at the control steps carry ``(x, e, F, w, s, u)``: car state, the eight
    effective currents, the four valve forces, the Wk filter states, the running sums of the
    squared relative tyre loads (so that the matrices stay banded) and the commands (none after
    the last node). The steps are the reduced plant's own (trapezoidal
    car, exact lag, first-order-hold filter), so every equation between nodes is linear and goes
    to IPOPT as one constant sparse matrix; the nonlinear ones are the valve law
    ``F_k = F_valve(v_k, e_k)`` at every node (a structurally sparse Jacobian: each force on its
    stroke rate and two currents) and the sums' steps. The objective is a sum of squares
    of the filter's output. Variables and equations are scaled by their sizes in the start's
    run.
    """

    def __init__(self, plant, t, Z, skip, tyre_limit, window, hessian="gauss-newton"):
        from ..ride.iso2631 import weighting_ss

        self.plant, self.t, self.Z = plant, t, Z
        n = t.size - 1
        nx = plant.nx
        out = plant.outputs
        Aw, Bw, Cw, Dw = weighting_ss("Wk")
        nw = Aw.shape[0]
        self.Phi, self.G0, self.G1 = _foh(Aw, Bw, plant.dt)
        self.Cw, self.Dw = Cw, Dw
        i0 = int(np.searchsorted(t, t[0] + skip - 1e-9 * plant.dt))  # as ride_kpis' skip
        self.n_kpi = n + 1 - i0
        self.mask = (np.arange(n + 1) >= i0).astype(float)
        self.i_az = out.index("az_body")
        self.i_fz = [out.index(f"Fz_tyre_{c}") for c in CORNERS]
        self.i_st = [out.index(f"stroke_{c}") for c in CORNERS]
        self.n, self.nx, self.nw = n, nx, nw
        sizes = {"x": nx, "e": 8, "F": 4, "w": nw, "s": 4, "u": 8}
        self.off, o = {}, 0
        for k, m in sizes.items():
            self.off[k] = slice(o, o + m)
            o += m
        self.nv = o
        self.limit, self.window = tyre_limit, window
        if hessian not in ("exact", "gauss-newton"):
            raise ValueError(f"hessian = {hessian!r}: expected 'exact' or 'gauss-newton'")
        self.hessian = hessian
        self._solver = self._nlp = self._solver_key = None

    def _cols(self, name, k):
        """Column indices of variable block ``name`` at node(s) ``k``."""
        sl = self.off[name]
        k = np.atleast_1d(k)
        return (k[:, None] * self.nv + np.arange(sl.start, sl.stop)[None, :]).ravel()

    def _build(self, scale):
        """The scaled NLP (``scale``: the nominal size of every variable of a node)."""
        import scipy.sparse as sp

        plant, n, nx, nw = self.plant, self.n, self.nx, self.nw
        nv, N1 = self.nv, self.n + 1
        Cy, Cyr, Dy = plant.Cy, plant.Cyr, plant.Dy
        R = self.Z
        rows, cols, vals, rhs = [], [], [], []
        nrow = [0]

        def block(r_idx, name, k, M):
            """Add ``M @ var(name, k)`` to the equation rows ``r_idx``."""
            M = np.atleast_2d(M)
            c = self._cols(name, k)
            rr, cc = np.nonzero(M)
            rows.append(np.asarray(r_idx)[rr])
            cols.append(c[cc])
            vals.append(M[rr, cc])

        def new_rows(m):
            r = np.arange(nrow[0], nrow[0] + m)
            nrow[0] += m
            return r

        a = plant.a_lag
        Caz, Daz, Caz_r = Cy[[self.i_az]], Dy[[self.i_az]], Cyr[[self.i_az]]
        for k in range(n):
            r = new_rows(nx)  # x_{k+1} = P x_k + Qr (r_k + r_{k+1}) + S (F_k + F_{k+1})
            block(r, "x", k + 1, np.eye(nx))
            block(r, "x", k, -plant.P)
            block(r, "F", k, -plant.S)
            block(r, "F", k + 1, -plant.S)
            rhs.append(plant.Qr @ (R[:, k] + R[:, k + 1]))
            r = new_rows(8)  # e_{k+1} = a e_k + (1 - a) u_k
            block(r, "e", k + 1, np.eye(8))
            block(r, "e", k, -a * np.eye(8))
            block(r, "u", k, -(1 - a) * np.eye(8))
            rhs.append(np.zeros(8))
            r = new_rows(nw)  # w_{k+1} = Phi w_k + G0 az_k + G1 az_{k+1}
            block(r, "w", k + 1, np.eye(nw))
            block(r, "w", k, -self.Phi)
            for kk, G in ((k, self.G0), (k + 1, self.G1)):
                block(r, "x", kk, -G @ Caz)
                block(r, "F", kk, -G @ Daz)
            rhs.append((self.G0 @ Caz_r @ R[:, k] + self.G1 @ Caz_r @ R[:, k + 1]).ravel())

        r = new_rows(8)  # the lags start at the first command
        block(r, "e", 0, np.eye(8))
        block(r, "u", 0, -np.eye(8))
        rhs.append(np.zeros(8))
        n_eq = nrow[0]
        lo_st, hi_st = [], []
        r = new_rows(4)  # the tyre-load indicator: mean square over the kept samples
        block(r, "s", n, np.eye(4) / (self.n_kpi * self.limit ** 2))
        lo_st.append(np.full(4, -np.inf))
        hi_st.append(np.ones(4))
        if self.window is not None:
            lo = np.array([self.window[c][0] for c in CORNERS])
            hi = np.array([self.window[c][1] for c in CORNERS])
            for k in range(N1):
                r = new_rows(4)
                block(r, "x", k, Cy[self.i_st])
                block(r, "F", k, Dy[self.i_st])
                base = Cyr[self.i_st] @ R[:, k]
                lo_st.append(lo - base)
                hi_st.append(hi - base)
        A = sp.csc_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                          shape=(nrow[0], nv * N1))
        sc = np.tile(scale, N1)
        # row scale: the size of the variable each equation defines (its first block)
        A = A @ sp.diags(sc)
        row_scale = np.asarray(abs(A).max(axis=1).todense()).ravel()
        row_scale[row_scale == 0] = 1.0
        A = sp.diags(1.0 / row_scale) @ A
        # the matrix and the road enter as parameters, not as constants of the generated code
        A = sp.csc_matrix(A)
        A.sort_indices()
        A_sp = ca.Sparsity(A.shape[0], A.shape[1], A.indptr.tolist(), A.indices.tolist())
        P_A = ca.MX.sym("A", A.nnz)
        P_R = ca.MX.sym("R", 4, N1)
        self.p = np.concatenate([A.data, R.ravel(order="F")])
        V = ca.MX.sym("V", nv * N1)
        g_lin = ca.mtimes(ca.MX(A_sp, P_A), V)
        lbg = [np.concatenate(rhs) / row_scale[:n_eq]]
        ubg = [lbg[0].copy()]
        if lo_st:
            lbg.append(np.concatenate(lo_st) / row_scale[n_eq:])
            ubg.append(np.concatenate(hi_st) / row_scale[n_eq:])
        W = ca.reshape(V, nv, N1) * ca.DM(scale)
        # the valve law at every node and corner, compiled with its first and second
        # derivatives (the circuit's component laws cost 20x more in CasADi's virtual machine)
        law = _compiled_law(plant)
        Ws = W[self.off["x"], :]
        vel = ca.mtimes(ca.DM(plant.Cv), Ws)  # (4, N1) stroke rates
        E = W[self.off["e"], :]
        ir = [plant.layout[c][0] for c in CORNERS]
        ic = [plant.layout[c][1] for c in CORNERS]
        F_law = law.map(4 * N1)(ca.reshape(vel, 1, 4 * N1), ca.reshape(E[ir, :], 1, 4 * N1),
                                ca.reshape(E[ic, :], 1, 4 * N1))
        sF = float(np.max(scale[self.off["F"]]))
        g_law = (ca.reshape(W[self.off["F"], :], 1, 4 * N1) - F_law) / sF
        lbg.append(np.zeros(4 * N1))
        ubg.append(np.zeros(4 * N1))
        xq, Fq = ca.SX.sym("x", nx), ca.SX.sym("F", 4)
        # the running sums of the squared tyre loads relative to the static ones
        sq, sq1, rq, mq = (ca.SX.sym(n_, k_) for n_, k_ in (("s", 4), ("s1", 4), ("r", 4),
                                                               ("m", 1)))
        rel = ((ca.mtimes(ca.DM(Cy[self.i_fz]), xq) + ca.mtimes(ca.DM(Dy[self.i_fz]), Fq)
                + ca.mtimes(ca.DM(Cyr[self.i_fz]), rq)) / ca.DM(plant.static_tyre_load))
        s_scale = np.maximum(scale[self.off["s"]], 1e-12)
        step_sum = ca.Function("tyre_sum", [sq, sq1, xq, Fq, rq, mq],
                               [(sq1 - sq - mq * rel ** 2) / ca.DM(s_scale)])
        S = W[self.off["s"], :]
        # s_{k+1} = s_k + m_{k+1} rel_{k+1}^2: node 0 is at rest (no tyre-load deviation)
        tyre = ca.vec(step_sum.map(n)(S[:, :-1], S[:, 1:], W[self.off["x"], 1:],
                                      W[self.off["F"], 1:], P_R[:, 1:],
                                      ca.DM(self.mask[1:]).T))
        lbg.append(np.zeros(4 * n))
        ubg.append(np.zeros(4 * n))
        # objective: the mean square of the Wk-weighted acceleration over the kept samples
        aw = ca.mtimes(ca.DM(self.Cw), W[self.off["w"], :])
        if self.Dw[0, 0] != 0:  # (Wk has none: its filter is strictly proper)
            aw += float(self.Dw[0, 0]) * (ca.mtimes(ca.DM(Caz), W[self.off["x"], :])
                                          + ca.mtimes(ca.DM(Daz), W[self.off["F"], :])
                                          + ca.mtimes(ca.DM(Caz_r), P_R))
        f = ca.mtimes(aw ** 2, ca.DM(self.mask)) / self.n_kpi
        nlp = {"x": V, "p": ca.vertcat(P_A, ca.vec(P_R)), "f": f,
               "g": ca.vertcat(g_lin, ca.vec(g_law), tyre)}
        self.lbg, self.ubg = np.concatenate(lbg), np.concatenate(ubg)
        lbx = np.full((nv, N1), -np.inf)
        ubx = np.full((nv, N1), np.inf)
        # the commands' range; the effective currents stay inside it by the lag's recursion
        # (convex combinations of the first command and the later ones), so they get no bounds
        # of their own, which would only add redundant complementarity pairs
        lbx[self.off["u"], :], ubx[self.off["u"], :] = I_MIN, I_MAX
        lbx[self.off["u"], -1] = ubx[self.off["u"], -1] = I_MIN  # no command after the end
        for name in ("x", "w", "s"):  # the car, the filter and the sums start at rest
            lbx[self.off[name], 0] = ubx[self.off[name], 0] = 0.0
        self.scale = sc
        self.lbx = lbx.ravel(order="F") / sc
        self.ubx = ubx.ravel(order="F") / sc
        return nlp

    @staticmethod
    def _gauss_newton(nlp):
        """The generalised Gauss-Newton Hessian: the objective's own (a constant positive
        semi-definite matrix, the objective being a sum of squares of linear functions of the
        filter states), without the constraints' curvature."""
        x, p = nlp["x"], nlp["p"]
        lam_f = ca.MX.sym("lam_f")
        lam_g = ca.MX.sym("lam_g", nlp["g"].shape[0])
        H = ca.triu(ca.hessian(nlp["f"], x)[0])
        return ca.Function("hess_gn", [x, p, lam_f, lam_g], [lam_f * H],
                           ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])

    def initial_guess(self, currents):
        """Node values (physical units, (nv, n + 1)) of a schedule's run on the plant."""
        plant, n = self.plant, self.n
        U = np.asarray(currents, float)
        X, F, E, Y = plant.simulate(U, self.Z)
        az = Y[self.i_az]
        Wf = np.zeros((self.nw, n + 1))
        for k in range(n):
            Wf[:, k + 1] = self.Phi @ Wf[:, k] + self.G0[:, 0] * az[k] + self.G1[:, 0] * az[k + 1]
        Q = (Y[self.i_fz] / plant.static_tyre_load[:, None]) ** 2
        S = np.zeros((4, n + 1))
        S[:, 1:] = np.cumsum(self.mask[None, 1:] * Q[:, 1:], axis=1)
        Uf = np.vstack([U, np.full((1, 8), I_MIN)]).T
        return np.vstack([X, E, F, Wf, S, Uf])

    def solve(self, W0, *, max_iter=IPOPT_MAX_ITER, tol=IPOPT_TOL, verbose=False):
        """IPOPT from the node values ``W0`` ((nv, n + 1), physical units)."""
        n = self.n
        key = (max_iter, tol, verbose)
        if self._solver is None or self._solver_key != key:
            if self._nlp is None:
                # scale: the RMS of each variable over the start's run, floored at a thousandth
                # of its block's largest (a state at rest in the start keeps a sensible size)
                rms = np.sqrt(np.mean(W0 ** 2, axis=1))
                scale = np.ones(self.nv)
                for name, sl in self.off.items():
                    if name in ("e", "u"):
                        continue  # currents [A] are well scaled
                    top = max(rms[sl].max(), 1e-12)
                    scale[sl] = np.maximum(rms[sl], 1e-3 * top)
                self._nlp = self._build(scale)
            nlp = self._nlp
            self._solver_key = key
            opts = {"ipopt.tol": tol, "ipopt.max_iter": max_iter, "ipopt.linear_solver": "mumps",
                    "ipopt.print_level": 5 if verbose else 0, "print_time": False,
                    "ipopt.fixed_variable_treatment": "make_parameter",
                    "ipopt.mu_strategy": "adaptive", "ipopt.sb": "yes",
                    "ipopt.mumps_pivot_order": MUMPS_ORDER}
            if self.hessian == "gauss-newton":
                opts["hess_lag"] = self._gauss_newton(nlp)
            self._solver = ca.nlpsol("clairvoyant", "ipopt", nlp, opts)
        tic = time.process_time()
        wall = time.perf_counter()
        sol = self._solver(x0=W0.ravel(order="F") / self.scale, p=self.p, lbx=self.lbx,
                           ubx=self.ubx,
                           lbg=self.lbg, ubg=self.ubg)
        st = self._solver.stats()
        W = (np.array(sol["x"]).ravel() * self.scale).reshape(self.nv, n + 1, order="F")
        U = np.clip(W[self.off["u"], :-1].T, I_MIN, I_MAX)
        return U, {"status": st["return_status"], "iterations": int(st["iter_count"]),
                   "cpu": time.process_time() - tic, "wall": time.perf_counter() - wall,
                   "objective": float(sol["f"]), "success": bool(st["success"])}


def clairvoyant_bound(excitation, *, plant=None, currents=None, skip=None, tyre_limit=None,
                      stops: bool | dict = True, warm_starts=(), max_iter=IPOPT_MAX_ITER,
                      tol=IPOPT_TOL, multistart=False, hessian="gauss-newton",
                      verbose=False) -> BoundResult:
    """The clairvoyant bound on one road (see the module docstring).

    Parameters
    ----------
    excitation : an ISO road (:class:`~h2plant.control.manoeuvres.IsoRoad`, or any excitation
        with ``z_road_*`` inputs), known in advance over its whole duration.
    plant : a :class:`~h2plant.control.reduced_plant.ReducedPlant` (default: H2Poster at the
        campaign's control step).
    currents : the constant currents [A] to compare with (default the campaign's).
    skip : seconds dropped before the indicators (default as the campaign:
        :func:`h2plant.control.report.kpi_skip`).
    tyre_limit : the tyre-load constraint (default the best constant's indicator).
    stops : keep the strokes off the stops (True: the plant's clearances; a dict
        ``corner -> (low, high)`` of stroke deviations [m]; False: no stroke constraint).
    warm_starts : further schedules (n, 8) [A] to start from: IPOPT starts from the best
        constant and from the most comfortable feasible one of these (from every one with
        ``multistart``); the result is the best feasible schedule found.
    max_iter, tol, verbose : IPOPT's iteration limit, tolerance, and its log on stdout.
    hessian : ``"gauss-newton"`` (the objective's own Hessian, positive semi-definite and
        constant: no inertia corrections; 20x less CPU per iteration than ``"exact"`` on 2500
        intervals and a lower Wk after 40 iterations than the exact Hessian after 200) or
        ``"exact"`` (CasADi's Hessian of the Lagrangian).
    """
    from .manoeuvres import load_campaign
    from .reduced_plant import reduced_plant
    from .report import kpi_skip

    campaign = None
    if plant is None or currents is None:
        campaign = load_campaign()
    if plant is None:
        plant = reduced_plant("H2Poster", dt=campaign["dt"])
    if currents is None:
        currents = campaign["currents"]
    currents = [float(I) for I in currents]
    if not currents or any(not (I_MIN <= I <= I_MAX) for I in currents):
        raise ValueError(f"currents = {currents!r}: expected constant currents in "
                         f"[{I_MIN}, {I_MAX}] A")
    skip = kpi_skip(excitation) if skip is None else float(skip)
    t, Z = plant.road(excitation)
    consts = constant_runs(plant, excitation, currents, skip)
    best = min(consts, key=lambda I: consts[I][1]["wk_rms_az"])
    k_best = consts[best][1]
    limit = float(k_best["tyre_load_rms_rel"] if tyre_limit is None else tyre_limit)
    if not (math.isfinite(limit) and limit > 0):
        raise ValueError(f"tyre_limit = {tyre_limit!r}: expected a positive tyre-load RMS "
                         "relative to the static load")
    window = None
    if stops is not False and (stops is not True or k_best.get("stop_contacts", 0) == 0):
        window = stroke_window(plant.params) if stops is True else dict(stops)
    prob = _Problem(plant, t, Z, skip, limit, window, hessian=hessian)
    n = t.size - 1
    starts = [("constant", np.full((n, 8), best))]
    for k, ws in enumerate(warm_starts):
        ws = np.asarray(ws, float)
        if ws.shape != (n, 8):
            raise ValueError(f"warm_starts[{k}]: shape {ws.shape}: expected ({n}, 8)")
        starts.append((f"warm start {k}", np.clip(ws, I_MIN, I_MAX)))
    # every start's own run; IPOPT starts from the best constant and from the most comfortable
    # feasible start if that is another (all of them with multistart): from a controller's
    # schedule alone it can stall far above what it reaches from the constant (iso_C_20, 5 s,
    # 100 iterations: Wk 0.520 and 0.464 from mpc_wk's schedules without and with its delay
    # compensation, 0.434 from 0.6 A, benchmarks/RESULTS_mpc_gap.md; after 200 both starts
    # reached 0.433-0.434 in h2plant control): a bound must not get worse because a controller
    # got better
    evaluated = []
    for label, U0 in starts:
        run0 = plant.run_schedule(excitation, U0, case=f"{excitation.name}/{label}")
        k0 = _kpis(run0, excitation, skip)
        ok0 = k0["tyre_load_rms_rel"] <= limit * (1 + TYRE_RTOL)
        evaluated.append((label, U0, run0, k0, ok0))
    feasible0 = sorted((e for e in evaluated if e[4]), key=lambda e: e[3]["wk_rms_az"])
    chosen = evaluated if multistart else \
        [evaluated[0]] + [e for e in feasible0[:1] if e is not evaluated[0]]
    best_run = None
    tried = []
    for label, U0, run0, k0, _ in chosen:
        U, st = prob.solve(prob.initial_guess(U0), max_iter=max_iter, tol=tol, verbose=verbose)
        run = plant.run_schedule(excitation, U, case=f"{excitation.name}/clairvoyant")
        k = _kpis(run, excitation, skip)
        feasible = k["tyre_load_rms_rel"] <= limit * (1 + TYRE_RTOL)
        tried.append({"start": label, **st, "start_wk_rms_az": k0["wk_rms_az"],
                      "wk_rms_az": k["wk_rms_az"], "tyre_load_rms_rel": k["tyre_load_rms_rel"],
                      "feasible": feasible})
        # the result is the best feasible schedule known: IPOPT's, or its start should IPOPT
        # stop (iteration limit) at a worse point than a feasible start
        for U_, run_, k_, st_ in ((U, run, k, st), (U0, run0, k0, {**st, "kept_start": True})):
            ok = k_["tyre_load_rms_rel"] <= limit * (1 + TYRE_RTOL)
            if ok and (best_run is None or k_["wk_rms_az"] < best_run[2]["wk_rms_az"]):
                best_run = (U_, run_, k_, st_)
    if best_run is None:
        raise RuntimeError(f"clairvoyant bound on {excitation.name!r}: no start ended "
                           "feasible (" + "; ".join(f"{d['start']}: {d['status']}, tyre load "
                                                    f"{d['tyre_load_rms_rel']:.4f} > "
                                                    f"{limit:.4f}" for d in tried) + ")")
    U, run, k, st = best_run
    stats = {**st, "starts": tried, "variables": int(prob.lbx.size), "intervals": n,
             "candidates": [{"start": e[0], "wk_rms_az": e[3]["wk_rms_az"],
                             "tyre_load_rms_rel": e[3]["tyre_load_rms_rel"], "feasible": e[4]}
                            for e in evaluated]}
    return BoundResult(excitation=excitation.name, t=t, currents=U, run=run, kpis=k,
                       constants={I: kk for I, (_, kk) in consts.items()}, best_constant=best,
                       tyre_limit=limit, gain=1.0 - k["wk_rms_az"] / k_best["wk_rms_az"],
                       skip=skip, stats=stats)
