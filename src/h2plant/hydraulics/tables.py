"""Monotone cubic Hermite interpolation (Fritsch-Carlson) of measured tables, and its inverse.

Valve characteristics (pressure drop against flow) and the CES section-against-current table are
measured at a few points. They are interpolated by a piecewise cubic Hermite polynomial whose knot
slopes follow Fritsch & Carlson (1980), *Monotone piecewise cubic interpolation*, SIAM J. Numer.
Anal. 17(2): the interpolant is monotone wherever the data are, and C1 (value and slope continuous
at every knot). Beyond the table it is extended linearly with the end slopes, so it stays C1 and
strictly monotone on the whole real line, and a characteristic stored as ``dp = f^-1(Q)`` has an
exact inverse ``Q = f(dp)`` everywhere.

Both directions are calls of generated CasADi functions, one per table and direction:
:meth:`MonotoneCubic.eval` finds the piece by counting the knots passed and looks its polynomial
coefficients up by that index (one polynomial evaluation, no NaN branch),
:meth:`MonotoneCubic.inverse` finds the piece the same way from the ordinates and solves its
cubic on the interval by an unrolled safeguarded Newton iteration (exact derivative, see
:func:`h2plant.hydraulics.smooth.solve_increasing`). Tables with the same data share their
functions.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from .smooth import solve_increasing

__all__ = ["MonotoneCubic", "fritsch_carlson_slopes"]

def _piece(q, knots, sign, arrays):
    """The entries of ``arrays`` (one per piece, piece 0 below the first knot) for the piece
    that holds the MX scalar ``q``: the number of ``knots`` passed (``q >= knot`` for ``sign``
    > 0, ``q <= knot`` else; ``numpy.searchsorted`` side right), then a lookup by that index
    (CasADi's parametric index: an array lookup in the generated C). Scalar compares and adds:
    a vector compare and ``sum1`` generate a dense matrix product."""
    passed = [q >= float(v) if sign > 0 else q <= float(v) for v in knots]
    k = sum(passed[1:], passed[0])
    return [ca.MX(ca.DM(arr))[k] for arr in arrays]


#: Generated evaluation and inverse functions by name (the name holds a digest of the table's
#: data, which fixes every coefficient): tables with the same data share one function.
_FUNCTIONS: dict = {}
INVERSE_NEWTON_ITER = 8  # Safeguarded Newton steps on one cubic piece; 1e-15 in t after ~6.


def fritsch_carlson_slopes(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Knot slopes of the monotone cubic Hermite interpolant of strictly monotone data.

    Parameters
    ----------
    x : (n,) array, strictly increasing.
    y : (n,) array, strictly monotone.

    Returns
    -------
    m : (n,) array of slopes dy/dx at the knots.

    Notes
    -----
    Fritsch & Carlson (1980): start from the mean of the adjacent secants (one-sided secant at
    the ends), then, on every interval where ``alpha^2 + beta^2 > 9`` with ``alpha = m_k/delta_k``,
    ``beta = m_k+1/delta_k``, scale both slopes by ``3/sqrt(alpha^2 + beta^2)``. That keeps the
    cubic monotone on each interval; for strictly monotone data every slope keeps the sign of the
    data, so the interpolant is *strictly* monotone.
    """
    h = np.diff(x)
    delta = np.diff(y) / h
    m = np.empty_like(y)
    m[0], m[-1] = delta[0], delta[-1]
    m[1:-1] = 0.5 * (delta[:-1] + delta[1:])
    for k in range(len(delta)):
        a, b = m[k] / delta[k], m[k + 1] / delta[k]
        s = a * a + b * b
        if s > 9.0:
            tau = 3.0 / np.sqrt(s)
            m[k] = tau * a * delta[k]
            m[k + 1] = tau * b * delta[k]
    return m


class MonotoneCubic:
    """A strictly monotone C1 interpolant of a table, linear beyond its ends.

    Parameters
    ----------
    x : (n,) array_like, strictly increasing knot abscissae (n >= 2), SI units.
    y : (n,) array_like, strictly monotone (increasing or decreasing) ordinates, SI units.

    The caller validates the table (and reports errors with file and column); this class only
    asserts it.
    """

    def __init__(self, x, y):
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        if x.ndim != 1 or x.shape != y.shape or x.size < 2:
            raise ValueError("MonotoneCubic: x and y must be 1-D of equal length >= 2")
        if not np.all(np.diff(x) > 0):
            raise ValueError("MonotoneCubic: x must be strictly increasing")
        dy = np.diff(y)
        if not (np.all(dy > 0) or np.all(dy < 0)):
            raise ValueError("MonotoneCubic: y must be strictly monotone")
        self.x, self.y = x, y
        self.sign = 1.0 if dy[0] > 0 else -1.0
        self.m = fritsch_carlson_slopes(x, y)
        # Power-basis pieces y = a + b s + c s^2 + d s^3, s = x - origin. Piece 0 is the linear
        # extension below x[0], pieces 1..n-1 the cubics, piece n the extension above x[-1].
        h = np.diff(x)
        delta = dy / h
        m0, m1 = self.m[:-1], self.m[1:]
        self._origin = np.concatenate([[x[0]], x[:-1], [x[-1]]])
        self._a = np.concatenate([[y[0]], y[:-1], [y[-1]]])
        self._b = np.concatenate([[self.m[0]], m0, [self.m[-1]]])
        self._c = np.concatenate([[0.0], (3 * delta - 2 * m0 - m1) / h, [0.0]])
        self._d = np.concatenate([[0.0], (m0 + m1 - 2 * delta) / h**2, [0.0]])
        self._width = np.concatenate([[0.0], h, [0.0]])  # 0 marks a linear extension
        self._rise = np.concatenate([[1.0], dy, [1.0]])  # y change over a cubic piece

    # -- numeric (numpy) --------------------------------------------------------------------
    def __call__(self, xq) -> np.ndarray:
        """Evaluate at ``xq`` (array), numpy."""
        xq = np.asarray(xq, dtype=float)
        k = np.searchsorted(self.x, xq, side="right")  # 0 below, n above, else piece index
        s = xq - self._origin[k]
        return self._a[k] + s * (self._b[k] + s * (self._c[k] + s * self._d[k]))

    def derivative(self, xq) -> np.ndarray:
        """dy/dx at ``xq`` (array), numpy."""
        xq = np.asarray(xq, dtype=float)
        k = np.searchsorted(self.x, xq, side="right")
        s = xq - self._origin[k]
        return self._b[k] + s * (2 * self._c[k] + 3 * s * self._d[k])

    # -- symbolic (CasADi) ------------------------------------------------------------------
    def eval(self, xq):
        """The interpolant at a CasADi scalar ``xq`` (one cubic evaluated, C1, no NaN branch).

        A call of one generated function per table (``monotone_table_<digest>``, not inlined):
        the piece index is the number of knots at or below ``xq`` (``numpy.searchsorted``,
        side right) and its coefficients are looked up by that index (CasADi's parametric
        index: an array lookup in the generated C) instead of a chain of one ``if_else`` per
        knot and coefficient (205 SX instructions for 8 knots; the three tables of the CES
        valve were 80 % of the valve group's drop law)."""
        return self._eval_function()(xq)

    def _digest(self) -> str:
        import hashlib

        data = self.x.tobytes() + b"|" + self.y.tobytes()  # equal lengths, checked in __init__
        return hashlib.sha1(data).hexdigest()[:12]

    def _eval_function(self) -> ca.Function:
        name = f"monotone_table_{self._digest()}"
        if name not in _FUNCTIONS:
            xq = ca.MX.sym("x")
            o, a, b, c, d = _piece(xq, self.x, 1.0, (self._origin, self._a, self._b, self._c,
                                                     self._d))
            s = xq - o
            y = a + s * (b + s * (c + s * d))
            _FUNCTIONS[name] = ca.Function(name, [xq], [y], ["x"], ["y"], {"never_inline": True})
        return _FUNCTIONS[name]

    def inverse(self, yq):
        """The ``x`` with ``eval(x) = yq``, a CasADi scalar; exact to round-off, C1.

        The piece is selected by comparing ``yq`` with the knot ordinates; on a linear extension
        the root is explicit, on a cubic piece it is bracketed by the interval and found by
        :func:`solve_increasing` from the chord's root (the cubic is strictly monotone there).
        """
        return self._inverse_function()(yq)

    def _inverse_function(self) -> ca.Function:
        """One generated function per table, as :meth:`eval`: the piece by counting the knot
        ordinates passed, its coefficients looked up by index."""
        name = f"monotone_table_inverse_{self._digest()}"
        if name in _FUNCTIONS:
            return _FUNCTIONS[name]
        yq = ca.MX.sym("y")
        o, a, b, c, d, w, rise = _piece(yq, self.y, self.sign, (
            self._origin, self._a, self._b, self._c, self._d, self._width, self._rise))
        sgn = self.sign
        is_linear = w == 0
        s_lin = (yq - a) / b  # exact on a linear extension; never used on a cubic piece

        def rdr(s):
            r = sgn * (a + s * (b + s * (c + s * d)) - yq)
            dr = sgn * (b + s * (2 * c + 3 * s * d))
            return r, dr

        lo = ca.if_else(is_linear, s_lin, 0)
        hi = ca.if_else(is_linear, s_lin, w)
        # Start from the chord of the piece (exact at its knots and on linear extensions).
        s0 = ca.if_else(is_linear, s_lin, w * (yq - a) / rise)
        s = solve_increasing(rdr, lo, hi, INVERSE_NEWTON_ITER, s0)
        _FUNCTIONS[name] = ca.Function(name, [yq], [o + s], ["y"], ["x"], {"never_inline": True})
        return _FUNCTIONS[name]
