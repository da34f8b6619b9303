"""Tight-tolerance reference solutions of a plant variant with ``scipy.integrate.solve_ivp``.

The reference follows the FMU's Co-Simulation contract exactly, so FMU results can be compared
point by point: it starts from the spec's ``init`` (static equilibrium) for the inputs of the
first interval; input row ``k`` is held constant on ``[t_k, t_{k+1})`` (the integration
restarts at every communication point, as a ``doStep`` does); outputs at ``t_0`` use
``u_0`` and outputs at ``t_{k+1}`` use ``u_k`` (what the FMU reports after ``doStep`` and
before the next inputs are set).
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np
from scipy.integrate import solve_ivp

from .plant_spec import PlantSpec
from .variables import nominals, starts

__all__ = ["ReferenceResult", "parameter_vector", "input_matrix", "simulate_reference"]


@dataclass
class ReferenceResult:
    """Reference trajectory on a communication grid.

    Attributes
    ----------
    t : ndarray, shape (nt,)
        Communication points [s].
    x : ndarray, shape (nt, nx)
        States at ``t``.
    y : ndarray, shape (nt, ny)
        Outputs at ``t`` (see the module docstring for the inputs they use).
    u : ndarray, shape (nt - 1, nu)
        Inputs held on each interval.
    p : ndarray, shape (np,)
        Parameters.
    ref : ndarray, shape (nref,)
        Reference values from the initialisation.
    init_res : float
        Residual of the initialisation solve.
    nfev, njev, nlu : int
        Right-hand side evaluations, Jacobian evaluations and LU decompositions (summed over
        all intervals).
    seconds : float
        Wall time of the integration [s].
    """

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    u: np.ndarray
    p: np.ndarray
    ref: np.ndarray
    init_res: float
    nfev: int
    njev: int
    nlu: int
    seconds: float


def parameter_vector(
    spec: PlantSpec, p: Mapping[str, float] | Sequence[float] | None
) -> np.ndarray:
    """Parameters of ``spec`` as a vector: defaults (``Var.start``) updated by ``p``.

    Parameters
    ----------
    spec : PlantSpec
    p : mapping name -> value, sequence of np values, or None

    Returns
    -------
    ndarray, shape (np,)
    """
    vec = starts(spec.params)
    if p is None:
        return vec
    if isinstance(p, Mapping):
        names = [v.name for v in spec.params]
        for k, val in p.items():
            if k not in names:
                raise KeyError(f"{spec.identifier}: no parameter {k!r}; known: {', '.join(names)}")
            vec[names.index(k)] = float(val)
        return vec
    arr = np.asarray(p, dtype=float).ravel()
    if arr.shape != vec.shape:
        raise ValueError(f"{spec.identifier}: expected {vec.size} parameters, got {arr.size}")
    return arr


def input_matrix(spec: PlantSpec, nt: int, u=None) -> np.ndarray:
    """Inputs on each of the ``nt - 1`` intervals of a grid of ``nt`` points.

    Parameters
    ----------
    spec : PlantSpec
    nt : int
        Number of communication points.
    u : None, array_like of shape (nu,), (nt - 1, nu) or (nt, nu) (last row unused), or a
        mapping name -> constant value
        ``None`` holds the inputs' start values.

    Returns
    -------
    ndarray, shape (nt - 1, nu)
    """
    nu = spec.nu
    if u is None:
        return np.tile(starts(spec.inputs), (nt - 1, 1)).reshape(nt - 1, nu)
    if isinstance(u, Mapping):
        base = starts(spec.inputs)
        names = [v.name for v in spec.inputs]
        for k, val in u.items():
            base[names.index(k)] = float(val)
        return np.tile(base, (nt - 1, 1)).reshape(nt - 1, nu)
    arr = np.asarray(u, dtype=float)
    if arr.ndim == 1:
        arr = np.tile(arr, (nt - 1, 1))
    if arr.shape == (nt, nu):
        arr = arr[:-1]
    if arr.shape != (nt - 1, nu):
        raise ValueError(f"{spec.identifier}: inputs of shape {arr.shape}, expected "
                         f"({nt - 1}, {nu}) or ({nt}, {nu})")
    return arr.reshape(nt - 1, nu)


def simulate_reference(
    spec: PlantSpec,
    t,
    u=None,
    p=None,
    *,
    method: str = "Radau",
    rtol: float = 1e-10,
    atol: float = 1e-12,
    max_step: float = np.inf,
    restart: str = "segments",
) -> ReferenceResult:
    """Integrate a plant variant with ``solve_ivp`` and its exact CasADi Jacobian.

    Parameters
    ----------
    spec : PlantSpec
        The variant.
    t : array_like, shape (nt,)
        Increasing communication points [s]; the first is the start time.
    u : see :func:`input_matrix`
        Inputs, piecewise constant between communication points.
    p : see :func:`parameter_vector`
        Parameters.
    method : {"Radau", "BDF", "LSODA", "cvodes"}
        Implicit method of ``solve_ivp``, or CasADi's CVODES (BDF with the AD Jacobian, on the
        ODE compiled to C by :func:`h2plant.jit.compiled`; ``max_step`` defaults to the
        largest communication step there, so that no input change is stepped over; the
        evaluation counters are 0).
    rtol : float
        Relative tolerance.
    atol : float
        Absolute tolerance relative to each state's nominal value (as in the FMU).
    max_step : float
        Largest step [s].
    restart : {"segments", "every"}
        ``"segments"`` restarts the integration only where the inputs change (one
        ``solve_ivp`` call per run of equal inputs, states read at the grid points in between):
        the same exact solution with far fewer restarts. ``"every"`` restarts at every
        communication point, as a ``doStep`` does.

    Returns
    -------
    ReferenceResult

    Raises
    ------
    RuntimeError
        If the initialisation residual exceeds ``spec.init_tol`` or the integration fails.
    """
    from .fmu.codegen import plant_functions

    t = np.asarray(t, dtype=float).ravel()
    if t.size < 2 or np.any(np.diff(t) <= 0):
        raise ValueError("t: expected at least two increasing communication points")
    pv = parameter_vector(spec, p)
    um = input_matrix(spec, t.size, u)
    funcs = plant_functions(spec)
    ode, jac = funcs["ode"], funcs["jac"]
    x0, ref, res = (np.asarray(v, dtype=float).ravel() for v in spec.init(um[0], pv))
    if not (float(res[0]) <= spec.init_tol) or not np.all(np.isfinite(x0)):
        raise RuntimeError(f"{spec.identifier}: initialisation residual {float(res[0]):.3g} "
                           f"exceeds init_tol = {spec.init_tol:.3g}")
    abs_tol = atol * nominals(spec.states)

    def y_of(x, uk):
        return np.asarray(spec.out(x, uk, pv, ref), dtype=float).ravel()

    xs = np.empty((t.size, spec.nx))
    ys = np.empty((t.size, spec.ny))
    xs[0] = x0
    ys[0] = y_of(x0, um[0])
    nfev = njev = nlu = 0
    tic = time.perf_counter()
    x = x0
    if restart not in ("segments", "every"):
        raise ValueError(f"restart = {restart!r}: expected 'segments' or 'every'")
    if method == "cvodes":
        _cvodes(spec, pv, t, um, xs, rtol, atol, max_step, restart)
        for k in range(1, t.size):
            ys[k] = y_of(xs[k], um[k - 1])
        return ReferenceResult(t=t, x=xs, y=ys, u=um, p=pv, ref=ref, init_res=float(res[0]),
                               nfev=0, njev=0, nlu=0, seconds=time.perf_counter() - tic)
    k = 0
    while k < t.size - 1:
        k_end = k + 1  # intervals k .. k_end-1 share the inputs of interval k
        if restart == "segments":
            while k_end < t.size - 1 and np.array_equal(um[k_end], um[k]):
                k_end += 1
        uk = um[k]

        def fun(_t, xx, uk=uk):
            return np.asarray(ode(xx, uk, pv), dtype=float).ravel()

        def jacf(_t, xx, uk=uk):
            return np.asarray(ca.densify(jac(xx, uk, pv)), dtype=float)

        sol = solve_ivp(fun, (t[k], t[k_end]), x, method=method, jac=jacf, rtol=rtol,
                        atol=abs_tol, max_step=max_step, t_eval=t[k + 1:k_end + 1])
        if not sol.success:
            raise RuntimeError(f"{spec.identifier}: solve_ivp failed on [{t[k]}, {t[k_end]}]: "
                               f"{sol.message}")
        nfev += sol.nfev
        njev += sol.njev
        nlu += sol.nlu
        for j, kk in enumerate(range(k + 1, k_end + 1)):
            xs[kk] = sol.y[:, j]
            ys[kk] = y_of(sol.y[:, j], uk)
        x = sol.y[:, -1]
        k = k_end
    return ReferenceResult(t=t, x=xs, y=ys, u=um, p=pv, ref=ref, init_res=float(res[0]),
                           nfev=nfev, njev=njev, nlu=nlu, seconds=time.perf_counter() - tic)


def _cvodes(spec, pv, t, um, xs, rtol, atol, max_step, restart) -> None:
    """States ``xs[1:]`` by CVODES from ``xs[0]``, inputs ``um[k]`` held on ``[t_k, t_{k+1})``:
    one integrator call per run of equal input rows (``restart="segments"``), on states scaled
    by their nominals (so ``atol`` is relative to them, as in the FMU)."""
    from .jit import compiled

    x = ca.MX.sym("x", spec.nx)
    u = ca.MX.sym("u", spec.nu)
    f = compiled(ca.Function(f"vref_{spec.identifier}", [x, u], [spec.ode(x, u, pv)],
                             ["x", "u"], ["xdot"], {"max_num_dir": 1}))
    scale = nominals(spec.states)
    z = ca.MX.sym("z", spec.nx)
    dae = {"x": z, "p": u, "ode": f(scale * z, u) / scale}
    h = float(np.diff(t).max()) if not np.isfinite(max_step) else float(max_step)
    opts = {"abstol": atol, "reltol": rtol, "max_num_steps": 10**7, "max_step_size": h}
    integrators = {}
    k, zk = 0, xs[0] / scale
    while k < t.size - 1:
        end = k + 1
        while restart == "segments" and end < t.size - 1 and np.array_equal(um[end], um[k]):
            end += 1
        grid = tuple(np.round(t[k + 1:end + 1] - t[k], 12))
        if grid not in integrators:
            integrators[grid] = ca.integrator("F", "cvodes", dae, 0.0, list(grid), opts)
        Z = np.asarray(integrators[grid](x0=zk, p=um[k])["xf"]).reshape(spec.nx, -1)
        xs[k + 1:end + 1] = (Z * scale[:, None]).T
        zk = Z[:, -1]
        k = end
