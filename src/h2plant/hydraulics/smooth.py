"""Smooth, AD-safe building blocks shared by the hydraulic components.

Every function takes and returns CasADi expressions (SX or MX) or floats. None of them has a
derivative that is undefined, infinite or NaN at the points where the hydraulic model rests
(all flows exactly 0): kinks are only ever placed where the model never sits, and no branch of an
``if_else`` can produce a NaN (an inactive NaN branch still poisons the chain rule, 0 * NaN = NaN).
"""

from __future__ import annotations

import casadi as ca

__all__ = ["softplus", "smooth_floor", "smootherstep", "smooth_abs", "solve_increasing"]

NEWTON_ACCEPT_SLACK = 1e-3  # Newton steps this far (x bracket width) outside are still taken.
#: Largest |k y| whose tail ``exp(-|k y|)`` softplus evaluates. exp(-700) = 9.9e-305 is still a
#: normal double; beyond about 708 exp underflows to a subnormal or 0 through libm's slow
#: underflow path (which sets errno). The floors of the model sit there in normal operation
#: (pressures of 1e6 Pa over a 1 Pa scale, volumes of 1e-4 m3 over 1e-9 m3): that path was 3 %
#: of the FMU's CPU (glibc's ``xflow``, benchmarks/cost_breakdown.py). Beyond the clamp the
#: result is ``max(k y, 0) + 9.9e-305``: the same double for k y >= 700, and 9.9e-305 / k
#: instead of a value below it for k y <= -700.
SOFTPLUS_TAIL_MAX = 700.0


def softplus(y, k: float = 1.0):
    """``log(1 + exp(k y)) / k``, a smooth ``max(y, 0)`` of sharpness ``k``.

    Written as ``fmax(ky, 0) + log1p(exp(-|ky|))`` so that it neither overflows for large
    ``ky`` nor loses the small tail for very negative ``ky``. The ``fabs`` only matters at
    ``y = 0`` where both terms' kinks cancel (CasADi differentiates ``fmax`` at a tie as 1/2 and
    ``fabs`` as 0, which gives the exact derivative 1/2). The tail's argument is clamped at
    :data:`SOFTPLUS_TAIL_MAX`, where exp would underflow.
    """
    ky = k * y
    tail = ca.exp(-ca.fmin(ca.fabs(ky), SOFTPLUS_TAIL_MAX))
    return (ca.fmax(ky, 0) + ca.log1p(tail)) / k


def smooth_floor(x, scale: float):
    """A smooth positive floor: ``scale * softplus(x / scale)``.

    Equal to ``x`` to round-off once ``x > 40 scale``, and ``> 0`` in exact arithmetic; in
    floating point it is ``9.9e-305 scale`` once ``x < -700 scale`` (:data:`SOFTPLUS_TAIL_MAX`),
    so a quantity that divides (a volume, a pressure) adds a least value:
    ``lo + smooth_floor(x - lo, scale)``
    (:func:`.fluid.floor_pressure`, :func:`.volumes.chamber_floor`).
    """
    return scale * softplus(x / scale)


def smootherstep(s):
    """C2 step from 0 (``s <= 0``) to 1 (``s >= 1``): ``6s^5 - 15s^4 + 10s^3`` on [0, 1].

    Exactly 0 and exactly 1 outside [0, 1] with zero first and second derivative at both ends,
    so a blend weighted by it reproduces each end law *exactly* (not merely approximately).
    """
    c = ca.fmin(ca.fmax(s, 0), 1)
    return c * c * c * (10 + c * (-15 + 6 * c))


def smooth_abs(x, floor: float):
    """``sqrt(x^2 + floor^2)``: a C-infinity ``|x|`` that is never 0 (for powers of ``|Q|``)."""
    return ca.sqrt(x * x + floor * floor)


def solve_increasing(rdr, lo, hi, n_iter: int, x0=None):
    """Root of an increasing scalar function by an unrolled, safeguarded Newton iteration.

    Parameters
    ----------
    rdr : callable
        ``x -> (r(x), r'(x))``, CasADi expressions; ``r`` strictly increasing (``r' > 0``).
    lo, hi : CasADi expressions
        A bracket, ``lo <= hi`` and ``r(lo) <= 0 <= r(hi)`` (may coincide).
    n_iter : int
        Number of safeguarded iterations (fixed: the iteration is unrolled into the graph so
        that it generates plain C).
    x0 : CasADi expression, optional
        Starting point inside the bracket (default: its midpoint).

    Returns
    -------
    x : CasADi expression
        The root. Each iteration shrinks the bracket with the sign of ``r`` and takes the Newton
        step if it stays inside, the bisection point otherwise (Numerical Recipes' ``rtsafe``). The
    bracket test is widened by ``NEWTON_ACCEPT_SLACK`` of the initial width: when the root sits
    on a bracket end (a table knot, a collapsed bracket) converging Newton steps land just
    outside it, and refusing them would fall back to slow bisection. ``r`` must therefore be
    defined slightly beyond the bracket, which all hydraulic laws are (they live on the whole
    real line).

    Notes
    -----
    A last *unconditional* Newton step follows the loop. It makes the derivative of the result
    exact: differentiating ``x+ = x - r(x)/r'(x)`` gives ``dx+ = (r r''/r'^2) dx - (dr/dtheta)/r'``
    and at a converged iterate ``r = 0``, so the derivative carried by the safeguarded steps
    (with their bisections) is multiplied by 0 and only the implicit-function-theorem term
    ``-(dr/dtheta)/r'`` remains.
    """
    slack = NEWTON_ACCEPT_SLACK * (hi - lo)
    x = 0.5 * (lo + hi) if x0 is None else x0
    for _ in range(n_iter):
        r, dr = rdr(x)
        above = r > 0  # the root lies below x
        lo = ca.if_else(above, lo, x)
        hi = ca.if_else(above, x, hi)
        x_newton = x - r / dr
        inside = (x_newton - (lo - slack)) * (x_newton - (hi + slack)) <= 0
        x = ca.if_else(inside, x_newton, 0.5 * (lo + hi))
    r, dr = rdr(x)
    return x - r / dr
