"""Test-only plant specs for the FMU machinery (not product models).

Each is a small :class:`~h2plant.plant_spec.PlantSpec` with a known truth, chosen to exercise one
feature of the generic FMU layer:

- :func:`oscillator_spec`: damped linear oscillator with an analytic step response
  (:func:`oscillator_exact`); equilibrium initialisation in closed form.
- :func:`robertson_spec`: Robertson's stiff chemical kinetics (Hairer & Wanner II, sec. IV.1),
  no inputs, no reference values.
- :func:`vanderpol_spec`: stiff van der Pol oscillator in singular-perturbation form.
- :func:`quarter_car_spec`: a quarter car whose spring force needs a ``fast_newton`` rootfinder
  inside the ODE (like the multibody loop closure), a stiff first-order damper lag (eigenvalue
  ~ -1e4 1/s, like the hydraulics' leakage branch), a valve-current input with a range, and an
  initialisation that is itself a ``fast_newton`` static-equilibrium solve.
- :func:`coupled_cars_spec`: n quarter cars sharing one generated corner function, for code
  size, compile time and timing measurements at the real plant's size.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from h2plant.plant_spec import PlantSpec
from h2plant.variables import Var

G = 9.81  # gravitational acceleration [m/s2]


# ---- damped linear oscillator ----------------------------------------------------------------

def oscillator_spec() -> PlantSpec:
    """m q'' + c q' + k q = F; states (q, v); input F; equilibrium q0 = F/k."""
    x = ca.SX.sym("x", 2)
    u = ca.SX.sym("u", 1)
    p = ca.SX.sym("p", 3)
    ref = ca.SX.sym("ref", 1)
    m, c, k = p[0], p[1], p[2]
    q, v = x[0], x[1]
    a = (u[0] - c * v - k * q) / m
    ode = ca.Function("osc_ode", [x, u, p], [ca.vertcat(v, a)], ["x", "u", "p"], ["xdot"])
    out = ca.Function(
        "osc_out", [x, u, p, ref], [ca.vertcat(q, v, a, k * q, q - ref[0])],
        ["x", "u", "p", "ref"], ["y"],
    )
    q0 = u[0] / k
    x0 = ca.vertcat(q0, 0)
    res = ca.norm_inf(ode(x0, u, p))
    init = ca.Function("osc_init", [u, p], [x0, q0, res], ["u", "p"], ["x0", "ref", "res"])
    return PlantSpec(
        identifier="TestOscillator",
        description="Test fixture: damped linear oscillator (analytic solution)",
        states=[Var("q", "m", "position", nominal=0.1), Var("v", "m/s", "velocity", nominal=1.0)],
        inputs=[Var("F", "N", "applied force", start=1.0, min=-100.0, max=100.0, nominal=1.0)],
        params=[
            Var("m", "kg", "mass", start=1.0, min=1e-3, max=1e3),
            Var("c", "N s/m", "damping coefficient", start=0.4, min=0.0, max=1e3),
            Var("k", "N/m", "stiffness", start=40.0, min=1e-3, max=1e6, nominal=10.0),
        ],
        outputs=[
            Var("q_out", "m", "position"),
            Var("v_out", "m/s", "velocity"),
            Var("a_out", "m/s2", "acceleration"),
            Var("F_spring", "N", "spring force k q"),
            Var("q_rel", "m", "displacement from the initial equilibrium"),
        ],
        ref_names=["q_eq"],
        ode=ode, out=out, init=init,
        init_tol=1e-12, rtol=1e-6, atol=1e-8, max_step=0.05,
        extra={"stop_time": 5.0, "step_size": 1e-2},
    )


def oscillator_exact(t, F0: float, F1: float, m: float = 1.0, c: float = 0.4, k: float = 40.0):
    """Analytic (q, v) from rest at q = F0/k with the force stepped to F1 at t = 0.

    Parameters
    ----------
    t : array_like
        Times [s].

    Returns
    -------
    q, v : ndarray
        Position [m] and velocity [m/s] at ``t``.
    """
    t = np.asarray(t, dtype=float)
    wn = math.sqrt(k / m)
    zeta = c / (2.0 * math.sqrt(k * m))
    wd = wn * math.sqrt(1.0 - zeta**2)
    a0 = F0 / k - F1 / k  # initial offset from the new equilibrium
    sig = zeta * wn
    e = np.exp(-sig * t)
    q = F1 / k + a0 * e * (np.cos(wd * t) + sig / wd * np.sin(wd * t))
    v = a0 * e * (-(sig**2 / wd + wd) * np.sin(wd * t))
    return q, v


# ---- Robertson ------------------------------------------------------------------------------

def robertson_spec() -> PlantSpec:
    """Robertson's kinetics: y1' = -k1 y1 + k3 y2 y3, y2' = k1 y1 - k2 y2^2 - k3 y2 y3."""
    x = ca.SX.sym("x", 3)
    u = ca.SX.sym("u", 0)
    p = ca.SX.sym("p", 3)
    ref = ca.SX.sym("ref", 0)
    k1, k2, k3 = p[0], p[1], p[2]
    y1, y2, y3 = x[0], x[1], x[2]
    xdot = ca.vertcat(
        -k1 * y1 + k3 * y2 * y3,
        k1 * y1 - k2 * y2**2 - k3 * y2 * y3,
        k2 * y2**2,
    )
    ode = ca.Function("rob_ode", [x, u, p], [xdot], ["x", "u", "p"], ["xdot"])
    out = ca.Function(
        "rob_out", [x, u, p, ref], [ca.vertcat(y1, 1e4 * y2, y3, y1 + y2 + y3)],
        ["x", "u", "p", "ref"], ["y"],
    )
    init = ca.Function(
        "rob_init", [u, p], [ca.DM([1.0, 0.0, 0.0]), ca.DM.zeros(0, 1), ca.DM(0.0)],
        ["u", "p"], ["x0", "ref", "res"],
    )
    return PlantSpec(
        identifier="TestRobertson",
        description="Test fixture: Robertson's stiff chemical kinetics",
        states=[
            Var("y1", "1", "concentration of A", nominal=1.0),
            Var("y2", "1", "concentration of B", nominal=1e-5),
            Var("y3", "1", "concentration of C", nominal=1.0),
        ],
        inputs=[],
        params=[
            Var("k1", "1/s", "rate constant 1", start=0.04, min=0.0, max=1e3),
            Var("k2", "1/s", "rate constant 2", start=3e7, min=0.0, max=1e10),
            Var("k3", "1/s", "rate constant 3", start=1e4, min=0.0, max=1e8),
        ],
        outputs=[
            Var("A", "1", "y1"), Var("B_1e4", "1", "1e4 y2"), Var("C", "1", "y3"),
            Var("total", "1", "y1 + y2 + y3 (conserved)"),
        ],
        ref_names=[],
        ode=ode, out=out, init=init,
        rtol=1e-6, atol=1e-6, max_step=100.0,
        extra={"stop_time": 40.0, "step_size": 1.0},
    )


# ---- van der Pol --------------------------------------------------------------------------

def vanderpol_spec(eps: float = 1e-6) -> PlantSpec:
    """y1' = y2, eps y2' = (1 - y1^2) y2 - y1 + f (Hairer & Wanner II, eq. IV.1.5')."""
    x = ca.SX.sym("x", 2)
    u = ca.SX.sym("u", 1)
    p = ca.SX.sym("p", 3)
    ref = ca.SX.sym("ref", 0)
    e, y10, y20 = p[0], p[1], p[2]
    y1, y2 = x[0], x[1]
    xdot = ca.vertcat(y2, ((1 - y1**2) * y2 - y1 + u[0]) / e)
    ode = ca.Function("vdp_ode", [x, u, p], [xdot], ["x", "u", "p"], ["xdot"])
    out = ca.Function("vdp_out", [x, u, p, ref], [ca.vertcat(y1, y2)], ["x", "u", "p", "ref"],
                      ["y"])
    init = ca.Function("vdp_init", [u, p], [ca.vertcat(y10, y20), ca.DM.zeros(0, 1), 0],
                       ["u", "p"], ["x0", "ref", "res"])
    return PlantSpec(
        identifier="TestVanDerPol",
        description="Test fixture: stiff van der Pol oscillator",
        states=[Var("y1", "1", "position", nominal=1.0), Var("y2", "1/s", "velocity",
                                                               nominal=1.0)],
        inputs=[Var("f", "1", "forcing", start=0.0, min=-10.0, max=10.0)],
        params=[
            Var("eps", "s", "stiffness parameter", start=eps, min=1e-9, max=1.0),
            Var("y1_0", "1", "initial y1", start=2.0, min=-10.0, max=10.0),
            Var("y2_0", "1/s", "initial y2", start=-0.66, min=-1e3, max=1e3),
        ],
        outputs=[Var("y1_out", "1", "y1"), Var("y2_out", "1/s", "y2")],
        ref_names=[],
        ode=ode, out=out, init=init,
        rtol=1e-5, atol=1e-5, max_step=0.1,
        extra={"stop_time": 2.0, "step_size": 1e-2},
    )


# ---- quarter car with a Newton solve inside ---------------------------------------------------

def _corner_functions():
    """The quarter-car corner: implicit series spring (fast_newton) and force balance."""
    # spring: k_a (e - d) = k_b d + k_c d^3 decides the inner deflection d of the hardening part
    d = ca.SX.sym("d")
    sp = ca.SX.sym("sp", 4)  # e [m], k_a, k_b [N/m], k_c [N/m3]
    e, ka, kb, kc = sp[0], sp[1], sp[2], sp[3]
    g = ca.Function("spring_residual", [d, sp], [ka * (e - d) - kb * d - kc * d**3])
    newton = ca.rootfinder("spring_newton", "fast_newton", g,
                           {"abstol": 1e-12, "abstolStep": 1e-14, "max_iter": 30})
    e_m = ca.MX.sym("e")
    k_m = ca.MX.sym("k", 3)
    guess = e_m * k_m[0] / (k_m[0] + k_m[1])  # linear estimate
    d_sol = newton(guess, ca.vertcat(e_m, k_m))
    spring = ca.Function("spring_force", [e_m, k_m], [-k_m[0] * (e_m - d_sol)], ["e", "k"],
                         ["F"])
    return spring


_QC_PARAMS = [
    Var("m_s", "kg", "sprung mass", start=400.0, min=10.0, max=5e3, nominal=100.0),
    Var("m_u", "kg", "unsprung mass", start=40.0, min=1.0, max=500.0, nominal=10.0),
    Var("k_a", "N/m", "series spring, linear part", start=4e4, min=1e2, max=1e7, nominal=1e4),
    Var("k_b", "N/m", "series spring, hardening part, linear rate", start=4e4, min=1e2, max=1e7,
        nominal=1e4),
    Var("k_c", "N/m3", "series spring, hardening part, cubic rate", start=4e7, min=0.0,
        max=1e12, nominal=1e7),
    Var("c_0", "N s/m", "damping at 1 A", start=1500.0, min=0.0, max=1e5, nominal=1e3),
    Var("tau", "s", "damper force lag (stiff)", start=1e-4, min=1e-6, max=1.0, nominal=1e-4),
    Var("k_t", "N/m", "tyre stiffness", start=2e5, min=1e3, max=1e7, nominal=1e5),
]


def _corner_rhs(spring, xc, z_road, I_valve, p):
    """d/dt of one corner (z_s, v_s, z_u, v_u, F_h) and its outputs."""
    m_s, m_u, ka, kb, kc, c0, tau, kt = (p[i] for i in range(8))
    z_s, v_s, z_u, v_u, F_h = (xc[i] for i in range(5))
    F_sp = spring(z_s - z_u, ca.vertcat(ka, kb, kc))
    c = c0 * I_valve  # more current, smaller valve section, more damping
    F_t = kt * (z_road - z_u)
    a_s = (F_sp + F_h) / m_s - G
    a_u = (-F_sp - F_h + F_t) / m_u - G
    dF = (-c * (v_s - v_u) - F_h) / tau
    return ca.vertcat(v_s, a_s, v_u, a_u, dF), a_s, F_sp + F_h, F_t


def quarter_car_spec() -> PlantSpec:
    """Quarter car: implicit spring (Newton inside the ODE), stiff damper lag, Newton init."""
    spring = _corner_functions()
    x = ca.MX.sym("x", 5)
    u = ca.MX.sym("u", 2)
    p = ca.MX.sym("p", 8)
    ref = ca.MX.sym("ref", 2)
    xdot, a_s, F_susp, F_t = _corner_rhs(spring, x, u[0], u[1], p)
    ode = ca.Function("qc_ode", [x, u, p], [xdot], ["x", "u", "p"], ["xdot"])
    out = ca.Function(
        "qc_out", [x, u, p, ref],
        [ca.vertcat(x[0] - ref[0], a_s, x[0] - x[2] - ref[1], x[1] - x[3], F_susp, F_t)],
        ["x", "u", "p", "ref"], ["y"],
    )
    # static equilibrium: unknowns (z_s, z_u) with v = 0, F_h = 0 solve a_s = a_u = 0
    zq = ca.MX.sym("zq", 2)
    up = ca.MX.sym("up", 2 + 8)
    xd_eq = ode(ca.vertcat(zq[0], 0, zq[1], 0, 0), up[:2], up[2:])
    # scale the accelerations to forces so the Newton tolerance is in newtons
    eq_res = ca.Function("qc_eq_residual", [zq, up], [ca.vertcat(xd_eq[1] * up[2],
                                                                 xd_eq[3] * up[3])])
    eq_newton = ca.rootfinder("qc_equilibrium", "fast_newton", eq_res,
                              {"abstol": 1e-9, "abstolStep": 1e-15, "max_iter": 50})
    m_s, m_u, kt = p[0], p[1], p[7]
    z_u_guess = u[0] - (m_s + m_u) * G / kt
    z_s_guess = z_u_guess - m_s * G / (p[2] * p[3] / (p[2] + p[3]))
    zq_sol = eq_newton(ca.vertcat(z_s_guess, z_u_guess), ca.vertcat(u, p))
    x0 = ca.vertcat(zq_sol[0], 0, zq_sol[1], 0, 0)
    xd0 = ode(x0, u, p)
    res = ca.norm_inf(ca.vertcat(xd0[1] * m_s, xd0[3] * m_u)) / ((m_s + m_u) * G)
    init = ca.Function("qc_init", [u, p], [x0, ca.vertcat(zq_sol[0], zq_sol[0] - zq_sol[1]), res],
                       ["u", "p"], ["x0", "ref", "res"])
    return PlantSpec(
        identifier="TestQuarterCar",
        description="Test fixture: quarter car with an implicit spring (Newton in the ODE)",
        states=[
            Var("z_s", "m", "sprung mass height", nominal=0.1),
            Var("v_s", "m/s", "sprung mass velocity", nominal=0.1),
            Var("z_u", "m", "unsprung mass height", nominal=0.01),
            Var("v_u", "m/s", "unsprung mass velocity", nominal=0.1),
            Var("F_h", "N", "damper force", nominal=100.0),
        ],
        inputs=[
            Var("z_road", "m", "road height under the wheel", start=0.0, min=-0.2, max=0.2,
                nominal=0.01),
            Var("I_valve", "A", "valve current", start=1.0, min=0.3, max=1.6),
        ],
        params=list(_QC_PARAMS),
        outputs=[
            Var("z_body", "m", "sprung mass displacement from static equilibrium"),
            Var("az_body", "m/s2", "sprung mass vertical acceleration"),
            Var("stroke", "m", "suspension stroke from static equilibrium"),
            Var("stroke_vel", "m/s", "suspension stroke velocity"),
            Var("F_susp", "N", "suspension force on the body"),
            Var("Fz_tyre", "N", "tyre vertical force"),
        ],
        ref_names=["z_s_eq", "stroke_eq"],
        ode=ode, out=out, init=init,
        init_tol=1e-9, rtol=1e-4, atol=1e-4, max_step=0.01,
        # a task preset, for the tests of the preset mechanism (tests/test_fmu_api.py)
        extra={"stop_time": 1.0, "step_size": 1e-3, "solver_presets": QC_PRESETS},
    )


#: the quarter car's solver presets (h2plant.fmu.table.solver_presets): a task preset that sets
#: four solver parameters and leaves the others
QC_PRESETS = {"task": {"values": {"solver": 1, "rtol": 1e-3, "atol": 2e-3, "jacobian_reuse": 7},
                       "guarantee": "test fixture"}}


def coupled_cars_spec(n: int = 10) -> PlantSpec:
    """n quarter cars (5 states each) sharing one generated corner function.

    Consecutive unsprung masses are tied by a weak spring so that the Jacobian is not block
    diagonal. Inputs: one road height and one valve current per corner.
    """
    spring = _corner_functions()
    xc = ca.MX.sym("xc", 5)
    uc = ca.MX.sym("uc", 2)
    pc = ca.MX.sym("pc", 8)
    xdc, a_s, F_susp, F_t = _corner_rhs(spring, xc, uc[0], uc[1], pc)
    corner = ca.Function("corner", [xc, uc, pc], [xdc, ca.vertcat(a_s, F_susp, F_t)])
    x = ca.MX.sym("x", 5 * n)
    u = ca.MX.sym("u", 2 * n)
    p = ca.MX.sym("p", 9)
    ref = ca.MX.sym("ref", n)
    k_link = p[8]
    parts, outs = [], []
    for i in range(n):
        xd_i, y_i = corner(x[5 * i:5 * i + 5], u[2 * i:2 * i + 2], p[:8])
        link = 0
        if i > 0:
            link += k_link * (x[5 * (i - 1) + 2] - x[5 * i + 2])
        if i < n - 1:
            link += k_link * (x[5 * (i + 1) + 2] - x[5 * i + 2])
        parts.append(xd_i + ca.vertcat(0, 0, 0, link / p[1], 0))
        outs.append(ca.vertcat(x[5 * i] - ref[i], y_i))
    ode = ca.Function("cc_ode", [x, u, p], [ca.vertcat(*parts)], ["x", "u", "p"], ["xdot"])
    out = ca.Function("cc_out", [x, u, p, ref], [ca.vertcat(*outs)], ["x", "u", "p", "ref"],
                      ["y"])
    # equilibrium for flat road (all corners alike): closed-form guess refined by Newton
    q = ca.MX.sym("q", 2 * n)
    up = ca.MX.sym("up", 2 * n + 9)
    xq = ca.vertcat(*[ca.vertcat(q[2 * i], 0, q[2 * i + 1], 0, 0) for i in range(n)])
    xdq = ode(xq, up[:2 * n], up[2 * n:])
    rq = ca.vertcat(*[ca.vertcat(xdq[5 * i + 1], xdq[5 * i + 3]) for i in range(n)])
    newton = ca.rootfinder("cc_equilibrium", "fast_newton",
                           ca.Function("cc_eq", [q, up], [rq * 100.0]),
                           {"abstol": 1e-9, "abstolStep": 1e-15, "max_iter": 50})
    m_s, m_u, kt = p[0], p[1], p[7]
    guess = []
    for i in range(n):
        zu = u[2 * i] - (m_s + m_u) * G / kt
        guess += [zu - m_s * G / (p[2] * p[3] / (p[2] + p[3])), zu]
    qs = newton(ca.vertcat(*guess), ca.vertcat(u, p))
    x0 = ca.vertcat(*[ca.vertcat(qs[2 * i], 0, qs[2 * i + 1], 0, 0) for i in range(n)])
    xd0 = ode(x0, u, p)
    res = ca.norm_inf(ca.vertcat(*[ca.vertcat(xd0[5 * i + 1], xd0[5 * i + 3])
                                   for i in range(n)])) / G
    init = ca.Function("cc_init", [u, p], [x0, ca.vertcat(*[qs[2 * i] for i in range(n)]), res],
                       ["u", "p"], ["x0", "ref", "res"])
    states, inputs, outputs = [], [], []
    for i in range(n):
        states += [Var(f"z_s_{i}", "m", "sprung height", nominal=0.1),
                   Var(f"v_s_{i}", "m/s", "sprung velocity", nominal=0.1),
                   Var(f"z_u_{i}", "m", "unsprung height", nominal=0.01),
                   Var(f"v_u_{i}", "m/s", "unsprung velocity", nominal=0.1),
                   Var(f"F_h_{i}", "N", "damper force", nominal=100.0)]
        inputs += [Var(f"z_road_{i}", "m", "road height", min=-0.2, max=0.2, nominal=0.01),
                   Var(f"I_valve_{i}", "A", "valve current", start=1.0, min=0.3, max=1.6)]
        outputs += [Var(f"z_body_{i}", "m", "sprung displacement"),
                    Var(f"az_body_{i}", "m/s2", "sprung acceleration"),
                    Var(f"F_susp_{i}", "N", "suspension force"),
                    Var(f"Fz_tyre_{i}", "N", "tyre force")]
    return PlantSpec(
        identifier=f"TestCoupledCars{n}",
        description=f"Test fixture: {n} coupled quarter cars ({5 * n} states)",
        states=states, inputs=inputs,
        params=list(_QC_PARAMS) + [Var("k_link", "N/m", "link between neighbours", start=5e3,
                                       min=0.0, max=1e7, nominal=1e3)],
        outputs=outputs, ref_names=[f"z_s_eq_{i}" for i in range(n)],
        ode=ode, out=out, init=init,
        init_tol=1e-8, rtol=1e-4, atol=1e-4, max_step=0.01,
        extra={"stop_time": 1.0, "step_size": 1e-3},
    )


# ---- failure paths ---------------------------------------------------------------------------

def blowup_spec() -> PlantSpec:
    """x' = x^2 from x(0) = a: blows up at t = 1/a, so a long enough step must be discarded.

    The initialisation solves x0^3 = a^3 with a Newton method capped at 4 iterations from the
    guess 1, so a large ``a`` gives an unconverged equilibrium that must be refused.
    """
    x = ca.SX.sym("x", 1)
    u = ca.SX.sym("u", 1)
    p = ca.SX.sym("p", 1)
    ref = ca.SX.sym("ref", 0)
    ode = ca.Function("bu_ode", [x, u, p], [x[0] ** 2 + u[0]], ["x", "u", "p"], ["xdot"])
    out = ca.Function("bu_out", [x, u, p, ref], [x[0]], ["x", "u", "p", "ref"], ["y"])
    z = ca.SX.sym("z")
    a = ca.SX.sym("a")
    newton = ca.rootfinder("bu_cube_root", "fast_newton", ca.Function("g", [z, a],
                                                                      [z**3 - a**3]),
                           {"abstol": 1e-14, "abstolStep": 0.0, "max_iter": 4,
                            "error_on_fail": False})
    um = ca.MX.sym("u", 1)
    pm = ca.MX.sym("p", 1)
    x0 = newton(1.0, pm[0])
    res = ca.fabs(x0**3 - pm[0] ** 3) / ca.fmax(1.0, pm[0] ** 3)
    init = ca.Function("bu_init", [um, pm], [x0, ca.DM.zeros(0, 1), res], ["u", "p"],
                       ["x0", "ref", "res"])
    return PlantSpec(
        identifier="TestBlowup",
        description="Test fixture: x' = x^2 (finite-time blow-up), Newton-capped init",
        states=[Var("x", "1", "state", nominal=1.0)],
        inputs=[Var("w", "1/s", "additive forcing", start=0.0, min=-1.0, max=1.0)],
        params=[Var("a", "1", "initial value", start=1.0, min=0.0, max=1e3)],
        outputs=[Var("x_out", "1", "x")],
        ref_names=[],
        ode=ode, out=out, init=init,
        init_tol=1e-10, rtol=1e-6, atol=1e-6, max_step=0.1,
        extra={"stop_time": 0.5, "step_size": 0.01},
    )


ALL_SPECS = {
    "oscillator": oscillator_spec,
    "robertson": robertson_spec,
    "vanderpol": vanderpol_spec,
    "quarter_car": quarter_car_spec,
    "blowup": blowup_spec,
}


# ---- building the test FMUs once per test session ----------------------------------------------

_BUILT: dict[str, object] = {}


def built_fmus() -> dict[str, object]:
    """Build the four fixture FMUs once per process (parallel compile) into a temporary folder.

    Returns
    -------
    dict
        key of :data:`ALL_SPECS` -> :class:`h2plant.fmu.build.BuildResult`.
    """
    if not _BUILT:
        import atexit
        import shutil
        import tempfile

        from h2plant.fmu.build import build_fmus

        root = tempfile.mkdtemp(prefix="h2plant_test_fmus_")
        atexit.register(shutil.rmtree, root, ignore_errors=True)
        keys = list(ALL_SPECS)
        results = build_fmus([ALL_SPECS[k]() for k in keys], root)
        _BUILT.update(zip(keys, results))
    return _BUILT


def refused(inst, call, *args, status=None) -> str:
    """Run an FMI call that must be refused with ``status`` (default fmi2Error); return its
    logged message (the last one at that status or worse)."""
    import pytest
    from fmpy.fmi1 import FMICallException
    from fmpy.fmi2 import fmi2Error

    status = fmi2Error if status is None else status
    inst.log.clear()
    with pytest.raises(FMICallException) as exc:
        call(*args)
    assert exc.value.status == status
    msgs = inst.log.messages(min_status=status)
    assert msgs, "a refused call must log why"
    return msgs[-1]


def rss_kib() -> int:
    """Resident set size of this process [KiB] (Linux ``/proc/self/statm``)."""
    import os

    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") // 1024
