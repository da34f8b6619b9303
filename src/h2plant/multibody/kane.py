"""Equations of motion projected on independent speeds by virtual power (Kane's method).

The configuration of a sub-system is described by coordinates ``c`` (SX symbols). Its motion is
given in terms of the independent generalized speeds ``w`` by the velocity map of the loop
closure (paper eq. 29-31, coordinate partitioning)::

    dc/dt   = Gamma(c) w + gamma          (gamma: rheonomic part, e.g. the steering rack)
    d2c/dt2 = Gamma(c) dw/dt + bias       (bias = dGamma/dt w + dgamma/dt)

For every rigid body, with partial velocities ``V = d v / d w`` (world frame) and
``W = d omega / d w`` (body frame), the virtual-power balance

    sum_b  V^T (m a - f)  +  W^T (I alpha + omega x I omega - tau)  =  0

with ``a = V dw/dt + a0`` and ``alpha = W dw/dt + alpha0`` gives ``M dw/dt = Q``::

    M = sum_b  m V^T V + W^T I W
    Q = sum_b  V^T (f - m a0) + W^T (tau - I alpha0 - omega x I omega)

Constraint (rod) forces do no virtual power and never appear. Forces of elements acting along
a distance ``L(c)`` (springs, cylinders) enter as ``(dL/dc Gamma)^T F``.
"""

from __future__ import annotations

import casadi as ca

from .rotations import body_angular_velocity, skew


class Kinematics:
    """Velocity and acceleration bookkeeping for coordinates ``c`` driven by speeds ``w``.

    Parameters
    ----------
    c : SX (nc,) symbols of the configuration.
    w : SX (nw,) symbols of the independent generalized speeds.
    Gamma : SX (nc, nw), ``dc/dt = Gamma w + gamma``.
    gamma : SX (nc,) or None.
    bias : SX (nc,) or None, ``d2c/dt2 = Gamma dw/dt + bias``.
    """

    def __init__(self, c, w, Gamma, gamma=None, bias=None):
        self.c = c
        self.w = w
        nc = c.numel()
        self.Gamma = Gamma
        self.gamma = gamma if gamma is not None else ca.SX.zeros(nc)
        self.bias = bias if bias is not None else ca.SX.zeros(nc)
        self._cd = ca.SX.sym("cd", nc)
        self.cdot = Gamma @ w + self.gamma
        self.M = ca.SX.zeros(w.numel(), w.numel())
        self.Q = ca.SX.zeros(w.numel())

    # -- kinematic quantities ----------------------------------------------------------------
    def _rate_bias(self, J):
        """``dJ/dt cdot`` for a Jacobian ``J(c)`` (the 'J-dot q-dot' term)."""
        Jcd = J @ self._cd
        return ca.substitute(ca.jtimes(Jcd, self.c, self._cd), self._cd, self.cdot)

    def rate(self, expr):
        """Time derivative of an expression of ``c`` (in terms of c, w)."""
        return ca.jacobian(expr, self.c) @ self.cdot

    def partial(self, expr):
        """``d(d expr/dt)/dw``: partial velocities of an expression of ``c``."""
        return ca.jacobian(expr, self.c) @ self.Gamma

    def point(self, r):
        """Velocity, partial velocities and acceleration bias of a point ``r(c)`` (world frame)."""
        J = ca.jacobian(r, self.c)
        v = J @ self.cdot
        V = J @ self.Gamma
        a0 = J @ self.bias + self._rate_bias(J)
        return v, V, a0

    def rotation(self, R):
        """Angular velocity, partial angular velocities and bias, all in body-frame components."""
        omega_cd = body_angular_velocity(R, self.c, self._cd)
        Wc = ca.jacobian(omega_cd, self._cd)  # omega = Wc(c) cdot
        omega = Wc @ self.cdot
        W = Wc @ self.Gamma
        alpha0 = Wc @ self.bias + self._rate_bias(Wc)
        return omega, W, alpha0

    # -- contributions to M dw/dt = Q ----------------------------------------------------------
    def add_body(self, mass, inertia, r, R, force=None, torque=None):
        """Add a rigid body: CoM ``r(c)`` (world), attitude ``R(c)``, inertia (3x3, body frame).

        ``force`` (world, at the CoM) and ``torque`` (body frame) are applied loads.
        Returns ``(v, omega)`` for further use.
        """
        v, V, a0 = self.point(r)
        omega, W, alpha0 = self.rotation(R)
        I = inertia
        self.M += mass * V.T @ V + W.T @ I @ W
        f = force if force is not None else ca.SX.zeros(3)
        tau = torque if torque is not None else ca.SX.zeros(3)
        self.Q += V.T @ (f - mass * a0) + W.T @ (tau - I @ alpha0 - ca.cross(omega, I @ omega))
        return v, omega

    def add_point_force(self, V_point, force):
        """A world force acting at a point with partial velocities ``V_point`` (3 x nw)."""
        self.Q += V_point.T @ force

    def material_point(self, r_body, R_body, point):
        """Velocity and partial velocities of the material point of a body at world position
        ``point`` (an expression), treating it as fixed in the body at this instant."""
        v_o, V_o, _ = self.point(r_body)
        omega, W, _ = self.rotation(R_body)
        arm = point - r_body
        v = v_o + ca.cross(R_body @ omega, arm)
        V = V_o - skew(arm) @ R_body @ W
        return v, V

    def add_distance_force(self, L, F):
        """An axial force ``F`` (positive pushes the two ends apart) on the distance ``L(c)``."""
        self.Q += self.partial(L).T @ F
