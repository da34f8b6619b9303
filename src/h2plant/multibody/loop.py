"""Loop closure by coordinate partitioning (paper eq. 29-31).

The coordinates of a closed loop split into independent ``u`` and dependent ``v``; rheonomic
inputs ``s`` (e.g. the steering rack) move some joints. The constraints ``h(v, u, s) = 0`` are
solved for ``v(u, s)`` by Newton iterations *inside the generated code* (CasADi ``rootfinder``
with the ``fast_newton`` plugin, which generates C). Velocities and accelerations follow from the
constraint Jacobians::

    J_v dv/dt + J_u du/dt + J_s ds/dt = 0
    J_v d2v/dt2 + J_u d2u/dt2 + J_s d2s/dt2 + (dJ/dt) dq/dt = 0,   q = (v, u, s)

so ``dv/dt = B_u du/dt + B_s ds/dt`` and ``d2v/dt2 = B_u d2u/dt2 + B_s d2s/dt2 + c_v`` with
``B = -J_v^-1 J`` and ``c_v = -J_v^-1 (dJ/dt) dq/dt``.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from .linalg import gauss_solve, lu_solve, lu_unpivoted

NEWTON_ABSTOL = 1e-14  # residual tolerance [m]: constraints are scaled to length errors
NEWTON_MAX_ITER = 12  # iterations; from the fitted starting guess 2-3 suffice


def static_pivot_order(J) -> tuple[int, ...]:
    """Row order chosen by partial pivoting of the numeric square matrix ``J``: eliminating in
    that order without pivoting is Gaussian elimination with partial pivoting at ``J``."""
    a = np.array(J, dtype=float)
    n = a.shape[0]
    order = list(range(n))
    for k in range(n):
        p = k + int(np.argmax(np.abs(a[k:, k])))
        if a[p, k] == 0.0:
            raise ValueError(f"static_pivot_order: singular matrix (column {k})")
        a[[k, p]] = a[[p, k]]
        order[k], order[p] = order[p], order[k]
        a[k + 1 :, k:] -= np.outer(a[k + 1 :, k] / a[k, k], a[k, k:])
    return tuple(order)


@dataclass
class VelocityMaps:
    """Expressions (SX) of the dependent velocity/acceleration maps at a solved configuration."""

    B_u: ca.SX  # (nv, nu)
    B_s: ca.SX  # (nv, ns)
    c_v: ca.SX  # (nv,), acceleration bias
    vdot: ca.SX  # (nv,), dv/dt = B_u ud + B_s sd


class LoopClosure:
    """Constraints ``h(v, u, s; prm) = 0`` of one loop, with their Newton solver.

    Parameters
    ----------
    name : str, prefix of the generated functions.
    h : SX (nv,), constraints, scaled so that the residual is a length error [m].
    v, u, s, prm : SX symbols: dependent and independent coordinates, rheonomic inputs, numeric
        data (geometry) the constraints depend on.
    """

    def __init__(self, name, h, v, u, s, prm):
        self.name = name
        self.h, self.v, self.u, self.s, self.prm = h, v, u, s, prm
        self.nv = v.numel()
        if h.numel() != self.nv:
            raise ValueError(f"{name}: {h.numel()} constraints for {self.nv} dependent coordinates")
        args = ca.vertcat(u, s, prm)
        self.residual = ca.Function(f"{name}_h", [v, args], [h], ["v", "args"], ["h"])
        Jv = ca.jacobian(h, v)
        self.residual_jacobian = ca.Function(
            f"{name}_hJ", [v, args], [h, Jv], ["v", "args"], ["h", "Jv"]
        )
        self.solver = ca.rootfinder(
            f"{name}_newton",
            "fast_newton",
            self.residual,
            {"abstol": NEWTON_ABSTOL, "abstolStep": 1e-15, "max_iter": NEWTON_MAX_ITER},
        )

    def solve(self, guess, u, s, prm):
        """Dependent coordinates (MX or numeric) from a starting guess."""
        return self.solver(guess, ca.vertcat(u, s, prm))

    def newton_unrolled(self, guess, u, s, prm, rows, steps: int, jacobians: int = 1):
        """Newton's method from ``guess``, unrolled into one SX expression.

        The first ``jacobians`` updates evaluate ``J_v`` afresh and factor it; the remaining
        ``steps - jacobians`` reuse the last factors (simplified Newton: one residual and one
        triangular solve each). The factors are by :func:`lu_unpivoted` of ``J_v`` with its
        rows taken in the order ``rows``, a static pivot order (partial pivoting of ``J_v`` at a
        reference configuration, :func:`static_pivot_order`): the loop Jacobians stay close to
        their reference over the working range, so the pivots do too. A fixed number of updates,
        no convergence test: branch-free generated C, smooth in the inputs, where the
        ``fast_newton`` rootfinder takes a fresh Jacobian and CasADi's generic sparse QR every
        iteration. The caller chooses ``steps`` and ``jacobians`` from a measured convergence
        over the whole working range, and checks them against :meth:`solve` (the rootfinder)
        as a second formulation.
        """
        if not 1 <= jacobians <= steps:
            raise ValueError(
                f"{self.name}: newton_unrolled needs 1 <= jacobians <= steps, "
                f"got jacobians={jacobians}, steps={steps}"
            )
        if sorted(rows) != list(range(self.nv)):
            raise ValueError(f"{self.name}: rows must order 0..{self.nv - 1}, got {rows}")
        rows = list(rows)
        args = ca.vertcat(u, s, prm)
        v = guess
        for k in range(steps):
            if k < jacobians:
                h, Jv = self.residual_jacobian(v, args)
                lu = lu_unpivoted(Jv[rows, :])
            else:
                h = self.residual(v, args)
            v = v - lu_solve(lu, h[rows])
        return v

    def velocity_maps(self, ud, sd, precond=None) -> VelocityMaps:
        """Velocity/acceleration maps as SX of (v, u, s, prm, ud, sd).

        ``precond`` (nv x nv), typically the inverse of ``J_v`` at a reference configuration,
        makes ``precond @ J_v`` close to the identity so that the linear solves are unrolled
        without pivoting (:func:`~h2plant.multibody.linalg.gauss_solve`); without it CasADi's
        symbolic QR is used.
        """
        q = ca.vertcat(self.v, self.u, self.s)
        Jv = ca.jacobian(self.h, self.v)
        Ju = ca.jacobian(self.h, self.u)
        Js = ca.jacobian(self.h, self.s)
        if precond is not None:
            Jv = precond @ Jv
            Ju, Js = precond @ Ju, precond @ Js

        def solve(A, B):
            return gauss_solve(A, B) if precond is not None else ca.solve(A, B)

        rhs = ca.horzcat(Ju, Js)
        sol = -solve(Jv, rhs)
        nu = self.u.numel()
        B_u, B_s = sol[:, :nu], sol[:, nu:]
        vdot = B_u @ ud + B_s @ sd
        qd_sym = ca.SX.sym("qd", q.numel())
        hd = ca.jtimes(self.h, q, qd_sym)
        hdd_bias = ca.jtimes(hd, q, qd_sym)
        hdd_bias = ca.substitute(hdd_bias, qd_sym, ca.vertcat(vdot, ud, sd))
        if precond is not None:
            hdd_bias = precond @ hdd_bias
        c_v = -solve(Jv, hdd_bias)
        return VelocityMaps(B_u=B_u, B_s=B_s, c_v=c_v, vdot=vdot)
