"""Rotation matrices and angular-velocity extraction for CasADi symbols.

Conventions (ISO 8855 for the car): right-handed frames, x forward, y left, z up. A rotation
matrix ``R`` maps body-frame components to parent-frame components, ``r_parent = R @ r_body``.
"""

from __future__ import annotations

import casadi as ca


def rot_x(a):
    """Rotation about x by angle ``a`` [rad] (3x3)."""
    c, s = ca.cos(a), ca.sin(a)
    return ca.vertcat(ca.horzcat(1, 0, 0), ca.horzcat(0, c, -s), ca.horzcat(0, s, c))


def rot_y(a):
    """Rotation about y by angle ``a`` [rad] (3x3)."""
    c, s = ca.cos(a), ca.sin(a)
    return ca.vertcat(ca.horzcat(c, 0, s), ca.horzcat(0, 1, 0), ca.horzcat(-s, 0, c))


def rot_z(a):
    """Rotation about z by angle ``a`` [rad] (3x3)."""
    c, s = ca.cos(a), ca.sin(a)
    return ca.vertcat(ca.horzcat(c, -s, 0), ca.horzcat(s, c, 0), ca.horzcat(0, 0, 1))


def yaw_pitch_roll(yaw, pitch, roll):
    """Chassis attitude ``Rz(yaw) Ry(pitch) Rx(roll)`` (ISO 8855 intrinsic z-y'-x'')."""
    return rot_z(yaw) @ rot_y(pitch) @ rot_x(roll)


def bryant(a, b, c):
    """Cardan/Bryant angles ``Rx(a) Ry(b) Rz(c)``: wheel-carrier attitude relative to the chassis.

    Singular only at ``b = +-pi/2``, far outside any suspension motion, while ``c`` (steer) may
    be large.
    """
    return rot_x(a) @ rot_y(b) @ rot_z(c)


def skew(v):
    """The 3x3 matrix of ``v x .``."""
    return ca.vertcat(
        ca.horzcat(0, -v[2], v[1]), ca.horzcat(v[2], 0, -v[0]), ca.horzcat(-v[1], v[0], 0)
    )


def vee(S):
    """Vector of a skew-symmetric 3x3 matrix (inverse of :func:`skew`), symmetrised."""
    return 0.5 * ca.vertcat(S[2, 1] - S[1, 2], S[0, 2] - S[2, 0], S[1, 0] - S[0, 1])


def body_angular_velocity(R, c, cd):
    """Angular velocity in body-frame components, ``omega = vee(R^T dR/dt)``.

    Parameters
    ----------
    R : SX (3x3), rotation as an expression of the coordinates ``c``.
    c : SX (n,), the coordinates ``R`` depends on.
    cd : SX (n,), symbols standing for ``dc/dt``.

    Returns
    -------
    SX (3,), linear in ``cd``.
    """
    Rdot = ca.reshape(ca.jtimes(ca.vec(R), c, cd), 3, 3)
    return vee(R.T @ Rdot)
