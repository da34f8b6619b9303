"""The five-link kinematics of one corner, tabulated once at build time with exact derivatives.

The loop closure of a corner (:class:`~h2plant.vehicle.corner.CornerKinematics`: five rod-length
constraints, Newton inside the model) depends on the corner's travel ``t`` and, at a steered
front corner, the rack travel ``s`` only: the chassis does not enter it. So instead of a Newton
solve and the velocity maps (two 5x5 solves and the constraint Hessians) in every right-hand
side, the model evaluates polynomial pieces of what the dynamics need, fitted once here to the
exact closure:

* ``rho_x, rho_y`` [m]: the wheel centre in the chassis frame (``rho_z = z_design + t``
  exactly);
* ``a, b, c`` [rad]: the carrier's Bryant angles relative to the chassis (its attitude,
  ``R_rel = Rx(a) Ry(b) Rz(c)``);

each with its first and second partial derivatives in ``t`` (and ``s`` where the rack moves: a
steered corner on the road rig). From the angles and their derivatives the table's function
also returns the carrier's angular velocity relative to the chassis per unit rate, chassis
components, ``Omega_rel = Om_t dt/dt + Om_s ds/dt`` with ``Om = E(a, b) d(a, b, c)``, and the
partial derivatives of ``Om_t``, ``Om_s`` (the angular acceleration bias). Every derivative is
the exact derivative of the fitted polynomials, so the tabulated kinematics are a holonomic
motion in their own right: velocities are the time derivatives of the positions, and the
car's energy is conserved by its equations to rounding (tests/test_vehicle.py).

The pieces are tensor-product polynomials on a uniform grid of the box
``TRAVEL_RANGE x RACK_RANGE``. In each direction a piece interpolates the exact value and
first derivative at both of its ends and the exact values at interior Chebyshev points of the
second kind (Hermite-Birkhoff interpolation; near-Chebyshev points make it converge
geometrically with the degree for a function analytic near the piece, and its derivatives too:
Trefethen, *Approximation Theory and Approximation Practice*, SIAM 2013, ch. 2, 8 and 21), so
that neighbouring pieces share value and slope where they meet (:class:`_PieceBasis`). Each is
stored as monomial coefficients in the piece's scaled coordinates ``xi, eta`` in [0, 1] from its
lower corner. Beyond the box a value is continued linearly from the box edge (value and first
derivative continuous, second derivative 0): the stops hold the travel within about +-0.1 m,
so that only a solver's trial states get there.

:func:`table_accuracy` measures the tables against the exact closure and the exact velocity
maps (the reference formulation), and the tests hold them to it.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from .data import CornerGeometry

#: Tabulated box [m]: travel (beyond every stop: the bump and rebound stops engage within
#: about -0.09..+0.08 m of travel at the default data, model/vehicle/audi_a6.toml) and rack
#: travel. The rack follows the steer command (at most +-max_rack_travel = 0.08 m) through a
#: second-order lag whose damping ratio steering.rack_zeta is at least 0.7 (its declared
#: range): a lock-to-lock step overshoots by at most 4.6 % of its 0.16 m, to 0.087 m, inside
#: the box. Beyond the box the tables continue linearly (first derivatives exact, second
#: derivatives those of the edge), a far cruder kinematics than inside.
TRAVEL_RANGE = (-0.2, 0.2)
RACK_RANGE = (-0.1, 0.1)
#: Piece widths [m] and polynomial degrees per direction. Chosen by measurement
#: (:func:`table_accuracy`; tests/test_kinematics_table.py holds the bounds): over the travel a
#: degree-9 piece of 4 cm reproduces the exact closure to about 1e-13 m and its velocity map to
#: 1e-11 over |travel| <= 0.12 m, 1e-11 m and 1e-9 over the whole box; over travel and rack (the
#: steered corners on the road rig) degree 7 x 7 on 4 x 2 cm pieces to about 3e-9 m and rad,
#: 1e-7 (velocity maps) and 1e-6 rad/m (angular velocity per rack rate) over |travel| <= 0.12
#: m and |rack| <= 0.08 m, and to a few 1e-6 m (1e-3 rad/m) in the box's corners of full
#: rebound and lock, beyond the stops, where the tie rod turns the carrier fastest.
PIECE_TRAVEL = 0.04
PIECE_RACK = 0.02
DEGREE_TRAVEL_1D = 9
DEGREE_TRAVEL_2D = 7
DEGREE_RACK = 7
#: Largest loop-closure residual [m] accepted at a fitting node.
FIT_RESIDUAL = 1e-12

#: Tabulated functions of (t, s), in order: the dependent coordinates of the loop closure
#: (``v`` of :class:`~h2plant.vehicle.corner.CornerKinematics`), each with its partial
#: derivatives up to the second order.
FIELDS = ("rho_x", "rho_y", "a", "b", "c")


#: Layout of the packed output ``k`` of :meth:`KinematicsTable.function` (the ``kin`` input of
#: the corner functions): name -> (offset, length). Chassis components throughout.
KIN_LAYOUT = {}
for _name, _len in (
    ("rho", 3), ("rho_t", 3), ("rho_s", 3), ("rho_tt", 3), ("rho_ts", 3), ("rho_ss", 3),
    ("ang", 3), ("R", 9), ("Om_t", 3), ("Om_t_t", 3), ("Om_t_s", 3), ("Om_s", 3), ("Om_s_t", 3),
    ("Om_s_s", 3),
):
    KIN_LAYOUT[_name] = (sum(v[1] for v in KIN_LAYOUT.values()), _len)
KIN_SIZE = sum(v[1] for v in KIN_LAYOUT.values())


def unpack_kin(k) -> dict:
    """Split a packed kinematics vector (:data:`KIN_LAYOUT`) into named 3-vectors and the
    3 x 3 rotation ``R`` (the carrier's attitude relative to the chassis)."""
    out = {name: k[o : o + n] for name, (o, n) in KIN_LAYOUT.items()}
    out["R"] = ca.reshape(out["R"], 3, 3)
    return out


def _cheb_nodes(n: int) -> np.ndarray:
    """The n + 1 Chebyshev points of the second kind on [-1, 1], increasing."""
    return -np.cos(np.pi * np.arange(n + 1) / n) if n > 0 else np.zeros(1)


class _PieceBasis:
    """The interpolation basis of a degree-n piece on [0, 1] (the piece's scaled coordinate,
    0 at its lower end): the cubic Hermite basis ``h0, h1, h2, h3`` (value and slope at 0, value
    and slope at 1) and the bubbles ``x^2 (1 - x)^2 x^k``, k = 0 .. n - 4, which vanish with
    their slopes at both ends. The interpolation conditions are value and slope at both ends
    and the values at the n - 3 interior Chebyshev points of the second kind of degree n - 2.

    In this basis the end conditions are the Hermite coefficients themselves (exactly), so two
    neighbouring pieces, which share the data of their common end, share the value and slope
    there to rounding: the table is C1 from piece to piece. The monomial coefficients of the
    basis functions are small integers (exact in floating point)."""

    def __init__(self, n: int):
        if n < 3:
            raise ValueError(f"kinematics table: degree {n} < 3 cannot match value and slope "
                             "at both ends of a piece")
        self.n = n
        self.interior = 0.5 * (1.0 + _cheb_nodes(n - 2)[1:-1])
        # functionals as (point, order), in the order of the basis: ends first
        self.functionals = [(0.0, 0), (0.0, 1), (1.0, 0), (1.0, 1),
                            *[(float(x), 0) for x in self.interior]]
        P = np.polynomial.polynomial
        herm = [[1, 0, -3, 2], [0, 1, -2, 1], [0, 0, 3, -2], [0, 0, -1, 1]]
        bubble = [P.polymul([0, 0, 1, -2, 1], [0] * k + [1]) for k in range(n - 3)]
        phi = np.zeros((n + 1, n + 1))  # row a: monomial coefficients of basis function a
        for a_, c in enumerate(herm + bubble):
            phi[a_, : len(c)] = c
        self.phi = phi
        # values of the basis at the interior points (rows), the end rows being the identity
        k = np.arange(n + 1)
        A = np.array([x ** k for x in self.interior]) @ phi.T  # (n - 3, n + 1)
        self.A_ih, self.A_ib = A[:, :4], A[:, 4:]

    def solve(self, data: np.ndarray) -> np.ndarray:
        """Basis coefficients along axis 0 of ``data`` (the functionals' values, in order):
        the four end values are copied (exactly), the bubbles solve the interior conditions."""
        ends, inner = data[:4], data[4:]
        rest = inner - np.tensordot(self.A_ih, ends, axes=(1, 0))
        return np.concatenate([ends, np.linalg.solve(self.A_ib, rest.reshape(len(inner), -1))
                               .reshape(rest.shape)], axis=0)


def _relative_angular_velocity(ang: np.ndarray, ang_rate: np.ndarray) -> np.ndarray:
    """``Omega_rel = e_x a' + Rx(a) e_y b' + Rx(a) Ry(b) e_z c'`` for ``R_rel = Rx(a) Ry(b)
    Rz(c)``, chassis components, at N points: ``ang``, ``ang_rate`` (N, 3) -> (N, 3)."""
    ca_, sa = np.cos(ang[:, 0]), np.sin(ang[:, 0])
    cb, sb = np.cos(ang[:, 1]), np.sin(ang[:, 1])
    da, db, dc = ang_rate[:, 0], ang_rate[:, 1], ang_rate[:, 2]
    return np.column_stack([da + sb * dc, ca_ * db - sa * cb * dc, sa * db + ca_ * cb * dc])


class _ExactKinematics:
    """The exact closure of one corner at many points: dependent coordinates by the
    rootfinder (Newton to 1e-14 m from the fitted guess), velocity maps by the implicit
    function theorem (:meth:`~h2plant.multibody.loop.LoopClosure.velocity_maps`)."""

    def __init__(self, kin, corner: CornerGeometry, guess_C: np.ndarray):
        self.kin, self.corner = kin, corner
        self.geom = corner.flat()
        self.guess_C = np.asarray(guess_C, float)
        m10 = kin.loop.velocity_maps(ca.DM.ones(1), ca.DM.zeros(1))
        m11 = kin.loop.velocity_maps(ca.DM.ones(1), ca.DM.ones(1))
        m01 = kin.loop.velocity_maps(ca.DM.zeros(1), ca.DM.ones(1))
        # the acceleration bias c_v at unit rates (dt/dt, ds/dt) = (1, 1), (1, 0), (0, 1) is
        # v_tt + 2 v_ts + v_ss, v_tt, v_ss: so v_ts = (c_11 - c_10 - c_01) / 2
        self._maps = ca.Function("maps", [kin.v, kin.z, kin.s, kin.geom],
                                 [m10.B_u, m10.B_s, 0.5 * (m11.c_v - m10.c_v - m01.c_v)])

    def solve(self, t: np.ndarray, s: np.ndarray, mixed: bool = False):
        """``(v, B_u, B_s, residual)`` at the points ``(t_i, s_i)``: (N, 5), (N, 5), (N, 5),
        (N,) [m and rad; residual in m], and with ``mixed`` the mixed second derivative
        ``v_ts`` (N, 5) too."""
        t = np.asarray(t, float).ravel()
        s = np.asarray(s, float).ravel()
        N = t.size
        G = np.tile(self.geom[:, None], (1, N))
        guess = np.array(self.kin.guess.map(N)(t[None, :], s[None, :],
                                                ca.repmat(ca.DM(self.guess_C), 1, N)))
        z = self.geom[2] + t
        v = np.array(self.kin.loop.solver.map(N)(guess, np.vstack([z, s, G])))
        res = np.abs(np.array(self.kin.loop.residual.map(N)(v, np.vstack([z, s, G])))).max(0)
        Bu, Bs, v_ts = (np.array(a).T for a in self._maps.map(N)(v, z[None, :], s[None, :], G))
        if mixed:
            return v.T, Bu, Bs, v_ts, res
        return v.T, Bu, Bs, res

    def angular_velocities(self, t, s):
        """``(Om_t, Om_s)`` at the points, (N, 3) each [rad/m]: the relative angular velocity
        of the carrier per unit travel and rack rate, exact."""
        v, Bu, Bs, _ = self.solve(t, s)
        return (_relative_angular_velocity(v[:, 2:5], Bu[:, 2:5]),
                _relative_angular_velocity(v[:, 2:5], Bs[:, 2:5]))


@dataclass(frozen=True)
class _Axis:
    """A uniform grid of pieces along one coordinate."""

    lo: float
    hi: float
    pieces: int
    degree: int

    @property
    def width(self) -> float:
        return (self.hi - self.lo) / self.pieces


def _axis(rng, width, degree) -> _Axis:
    lo, hi = rng
    pieces = int(round((hi - lo) / width))
    if pieces < 1 or abs(pieces * width - (hi - lo)) > 1e-12:
        raise ValueError(f"kinematics table: range {rng} is not a whole number of {width} m "
                         "pieces")
    return _Axis(float(lo), float(hi), pieces, degree)


class KinematicsTable:
    """Polynomial pieces of one corner's exact kinematics over travel (and rack travel).

    Parameters
    ----------
    kin : :class:`~h2plant.vehicle.corner.CornerKinematics`, the exact closure.
    corner : the corner's geometry.
    guess_C : (5, GUESS_TERMS) the closure's fitted starting guess for this corner.
    rack : tabulate over the rack travel too (a steered corner on the road rig); otherwise the
        table is of the travel alone, at rack travel 0.
    """

    def __init__(self, kin, corner: CornerGeometry, guess_C, rack: bool):
        self.corner = corner
        self.rack = bool(rack)
        self.t_axis = _axis(TRAVEL_RANGE, PIECE_TRAVEL,
                            DEGREE_TRAVEL_2D if self.rack else DEGREE_TRAVEL_1D)
        self.s_axis = _axis(RACK_RANGE, PIECE_RACK, DEGREE_RACK) if self.rack else None
        self.exact = _ExactKinematics(kin, corner, guess_C)
        self.coef = self._fit()  # (pieces, nfields, nt + 1, ns + 1)
        self._fn = None

    # -- fitting -------------------------------------------------------------------------------
    def _fit(self) -> np.ndarray:
        """Monomial coefficients (pieces, fields, nt + 1, ns + 1) of every piece in its scaled
        coordinates ``xi, eta`` in [0, 1] from its lower corner: the tensor product of
        :class:`_PieceBasis` in each direction, so that the value, the first partial
        derivatives and the mixed one take the exact data at the piece's corners and along its
        edges, and neighbouring pieces share them: values and first derivatives are continuous
        from piece to piece to rounding (the equilibrium solve at rest needs the forces, which
        hold the first derivatives, to be continuous where it converges)."""
        ta, sa = self.t_axis, self.s_axis
        Bt = _PieceBasis(ta.degree)
        Bs = _PieceBasis(sa.degree) if sa else None
        Ft = Bt.functionals
        Fs = Bs.functionals if sa else [(0.0, 0)]
        n_s_pieces = sa.pieces if sa else 1
        # every point of every piece in one batch
        pts_t, pts_s = [], []
        for i in range(ta.pieces):
            for j in range(n_s_pieces):
                for xi, _ in Ft:
                    for eta, _ in Fs:
                        pts_t.append(ta.lo + (i + xi) * ta.width)
                        pts_s.append(sa.lo + (j + eta) * sa.width if sa else 0.0)
        v, Bu, Bs_, v_ts, res = self.exact.solve(np.array(pts_t), np.array(pts_s), mixed=True)
        res = float(res.max())
        if not res <= FIT_RESIDUAL:
            raise RuntimeError(
                f"kinematics table of corner {self.corner.name}: the loop closure does not "
                f"converge on the tabulated box (residual {res:.1e} m > {FIT_RESIDUAL:.0e} m); "
                "narrow TRAVEL_RANGE/RACK_RANGE or check the geometry in model/vehicle/")
        # the data of each functional pair: derivatives in the scaled coordinates
        wt = ta.width
        ws = sa.width if sa else 0.0
        data = {(0, 0): v, (1, 0): Bu * wt, (0, 1): Bs_ * ws, (1, 1): v_ts * wt * ws}
        per = len(Ft) * len(Fs)
        order = np.array([(dt, ds) for _, dt in Ft for _, ds in Fs])
        nf = len(FIELDS)
        coef = np.empty((ta.pieces * n_s_pieces, nf, ta.degree + 1, (sa.degree if sa else 0) + 1))
        for p in range(ta.pieces * n_s_pieces):
            rows = slice(p * per, (p + 1) * per)
            Y = np.empty((per, nf))
            for key, arr in data.items():
                sel = np.all(order == key, axis=1)
                Y[sel] = arr[rows][sel]
            D = Bt.solve(Y.reshape(len(Ft), len(Fs), nf))  # along t
            if sa:
                D = np.moveaxis(Bs.solve(np.moveaxis(D, 1, 0)), 0, 1)  # along s
                coef[p] = np.einsum("ai,bj,abf->fij", Bt.phi, Bs.phi, D)
            else:
                coef[p] = np.einsum("ai,abf->fib", Bt.phi, D)
        return coef

    # -- numeric evaluation (tests, diagnostics) -----------------------------------------------
    def evaluate(self, t: float, s: float = 0.0) -> dict:
        """The packed kinematics (:data:`KIN_LAYOUT`) at one point, numpy (``R`` 3 x 3, the
        rest vectors), by CasADi's evaluation of :meth:`function` (the generated C of the same
        graph gives the same numbers to rounding)."""
        return {k: np.array(v) if k == "R" else np.array(v).ravel()
                for k, v in unpack_kin(self.function()(t, s)).items()}

    # -- symbolic evaluation -------------------------------------------------------------------
    def function(self) -> ca.Function:
        """``(t, s) -> kin``: MX Function of the packed kinematics (:data:`KIN_LAYOUT`),
        named ``corner_kinematics_<corner>_<digest of the coefficients>``. The piece is found
        by ``floor`` and its coefficients are a slice of the table at that piece's offset (a
        pointer in the generated C: no copy); :func:`_evaluation_function` (SX, one per table
        shape, shared by the corners) does the rest."""
        if self._fn is not None:
            return self._fn
        import hashlib

        ta, sa = self.t_axis, self.s_axis
        t, s = ca.MX.sym("t"), ca.MX.sym("s")
        kt = _piece_index(t, ta)
        ks = _piece_index(s, sa) if sa else ca.MX(0.0)
        npieces, nf, nt1, ns1 = self.coef.shape
        per_piece = nf * nt1 * ns1
        piece = kt * sa.pieces + ks if sa else kt
        # the piece's coefficients: a contiguous slice of the table at a parametric offset
        # (CasADi's GetNonzerosSliceParam: a pointer offset in the generated C, no copy and no
        # bounds check, so the offset is kept inside the table for any input, NaN included:
        # _piece_index clamps with fmin/fmax, which return the non-NaN operand)
        table = ca.MX(ca.DM(self.coef.reshape(-1)))
        c = table.get_nz(False, ca.Slice(0, per_piece), piece * per_piece)
        ev = _evaluation_function(ta, sa, nf)
        k = ev(t, s, kt, ks, c, float(self.corner.wheel_centre[2]))
        digest = hashlib.sha1(self.coef.tobytes()).hexdigest()[:8]
        self._fn = ca.Function(f"corner_kinematics_{self.corner.name}_{digest}", [t, s], [k],
                               ["t", "s"], ["kin"], {"never_inline": True})
        return self._fn


def _piece_index(x, axis: _Axis):
    """The piece of ``axis`` that holds the MX scalar ``x`` clamped to the axis: the number of
    inner piece boundaries at or below ``x``, a sum of comparisons. Each comparison is 0 or 1
    whatever the compiler makes of NaN (C99 ``fmin``/``fmax``, CasADi's pre-C99 fallbacks,
    ``-ffast-math``): the index is an integer in ``0 .. pieces - 1`` for any ``x``, NaN and
    infinities included, so the table slice it selects (a raw pointer offset in the generated
    C) never leaves the table (tests/test_kinematics_table.py compiles and calls it)."""
    k = ca.MX(0.0)
    for j in range(1, axis.pieces):
        k = k + (x >= axis.lo + j * axis.width)
    return k


_EVAL: dict = {}


def _evaluation_function(ta: _Axis, sa: _Axis | None, nfields: int) -> ca.Function:
    """``(t, s, kt, ks, c, z_wc) -> kin``, SX: the tensor polynomials of the piece ``(kt, ks)``
    (coefficients ``c``) and their partial derivatives up to the second order at ``(t, s)``
    (nested Horner in the piece's scaled coordinates), continued linearly beyond the box; the
    carrier's rotation matrix and relative angular velocities from the angles
    (:func:`_angular_velocity_terms`); packed as :data:`KIN_LAYOUT`. One function per shape."""
    key = (ta, sa, nfields)
    if key in _EVAL:
        return _EVAL[key]
    nt, ns = ta.degree, sa.degree if sa else 0
    per = (nt + 1) * (ns + 1)
    t, s, kt, ks, z_wc = (ca.SX.sym(n) for n in ("t", "s", "kt", "ks", "z_wc"))
    c = ca.SX.sym("c", nfields * per)

    def local(x, k, axis):
        """(clamped x, scaled coordinate in the piece from its lower end, 1 inside the box
        else 0, d xi/dx)"""
        xc = ca.fmin(ca.fmax(x, axis.lo), axis.hi)
        xi = (xc - axis.lo) * (1.0 / axis.width) - k
        return xc, xi, (x >= axis.lo) * (x <= axis.hi), 1.0 / axis.width

    tc, xi, in_t, gt = local(t, kt, ta)
    if sa:
        sc, eta, in_s, gs = local(s, ks, sa)
    else:
        sc, eta, in_s, gs = ca.SX(0), ca.SX(0), ca.SX(1), 0.0
    dt, ds = t - tc, s - sc

    def horner(coefs, x, order):
        """``[p, p', p''/2]`` of ``sum_k coefs[k] x^k``, the orders above ``order`` left 0, in
        one pass (Horner's scheme with repeated synthetic division: one multiply-add per
        coefficient and order; SX folds the products of the leading zeros)."""
        b = [coefs[-1], ca.SX(0), ca.SX(0)]
        for ck in reversed(coefs[:-1]):
            for r in range(order, 0, -1):
                b[r] = b[r] * x + b[r - 1]
            b[0] = b[0] * x + ck
        return b

    D = []  # per field: f, f_t, f_s, f_tt, f_ts, f_ss
    for f_i in range(nfields):
        C = [[c[f_i * per + i * (ns + 1) + j] for j in range(ns + 1)] for i in range(nt + 1)]
        # inner polynomials in eta with their eta-derivatives, then outer ones in xi
        rows = [horner(C[i], eta, min(2, ns)) for i in range(nt + 1)]
        f, fx, fxx2 = horner([r[0] for r in rows], xi, 2)
        fe, fxe, _ = horner([r[1] for r in rows], xi, 1)
        fee2, _, _ = horner([r[2] for r in rows], xi, 0)
        ft, fs, fts = gt * fx, gs * fe, gt * gs * fxe
        # beyond the box, the first-order continuation from its edge in each coordinate out:
        # F = f + f_t dt + f_s ds + f_ts dt ds (dt, ds: the distance out of the box, 0 inside);
        # its first derivatives are exact, the second ones those of the edge (0 across it)
        D.append((f + ft * dt + fs * ds + fts * dt * ds,
                  ft + fts * ds, fs + fts * dt, in_t * (2 * gt * gt) * fxx2, fts,
                  in_s * (2 * gs * gs) * fee2))

    def field(r, idx):
        return ca.vertcat(*[D[i][r] for i in idx])

    ang = field(0, (2, 3, 4))
    trig = [(ca.sin(ang[i]), ca.cos(ang[i])) for i in range(3)]
    Om = _angular_velocity_terms(trig, {r: field(r, (2, 3, 4)) for r in range(1, 6)})
    (sa_, ca_), (sb, cb), (sc_, cc) = trig
    # R_rel = Rx(a) Ry(b) Rz(c), column-major
    R = ca.vertcat(cb * cc, ca_ * sc_ + sa_ * sb * cc, sa_ * sc_ - ca_ * sb * cc,
                   -cb * sc_, ca_ * cc - sa_ * sb * sc_, sa_ * cc + ca_ * sb * sc_,
                   sb, -sa_ * cb, ca_ * cb)
    zero = ca.SX(0)
    out = {
        "rho": ca.vertcat(D[0][0], D[1][0], z_wc + t),
        "rho_t": ca.vertcat(D[0][1], D[1][1], 1.0),
        "rho_s": ca.vertcat(D[0][2], D[1][2], zero),
        "rho_tt": ca.vertcat(D[0][3], D[1][3], zero),
        "rho_ts": ca.vertcat(D[0][4], D[1][4], zero),
        "rho_ss": ca.vertcat(D[0][5], D[1][5], zero),
        "ang": ang,
        "R": R,
        **Om,
    }
    k = ca.vertcat(*[out[name] for name in KIN_LAYOUT])
    fn = ca.Function(f"kinematics_eval_{nfields}_{nt}_{ns}", [t, s, kt, ks, c, z_wc],
                     ca.cse([ca.sparsify(k)]), ["t", "s", "kt", "ks", "c", "z_wc"], ["kin"])
    _EVAL[key] = fn
    return fn


def _angular_velocity_terms(trig, d):
    """The carrier's relative angular velocity per unit travel and rack rate and their
    partials from the sines and cosines ``trig`` of the Bryant angles and the angles'
    derivatives ``d[r]`` (r = 1..5: t, s, tt, ts, ss): ``Om = E(a, b) ang'`` with
    ``E = [e_x, Rx(a) e_y, Rx(a) Ry(b) e_z]``, so ``Om_t = E ang_t``,
    ``Om_t_s = E ang_ts + (E_a a_s + E_b b_s) ang_t``, ..."""
    (sa, cA), (sb, cb) = trig[0], trig[1]

    def E(w):
        return ca.vertcat(w[0] + sb * w[2], cA * w[1] - sa * cb * w[2], sa * w[1] + cA * cb * w[2])

    def dE(da, db, w):  # (E_a da + E_b db) w
        return ca.vertcat(cb * db * w[2],
                          -sa * da * w[1] + (-cA * cb * da + sa * sb * db) * w[2],
                          cA * da * w[1] + (-sa * cb * da - cA * sb * db) * w[2])

    at, as_, att, ats, ass = (d[r] for r in range(1, 6))
    return {
        "Om_t": E(at),
        "Om_t_t": E(att) + dE(at[0], at[1], at),
        "Om_t_s": E(ats) + dE(as_[0], as_[1], at),
        "Om_s": E(as_),
        "Om_s_t": E(ats) + dE(at[0], at[1], as_),
        "Om_s_s": E(ass) + dE(as_[0], as_[1], as_),
    }


_TABLES: dict = {}


def kinematics_table(kin, corner: CornerGeometry, guess_C, rack: bool) -> KinematicsTable:
    """The :class:`KinematicsTable` of a corner, fitted once per process for each geometry
    (the two road variants share the tables of their common car)."""
    key = (corner.name, corner.flat().tobytes(), np.asarray(guess_C, float).tobytes(),
           bool(rack))
    if key not in _TABLES:
        _TABLES[key] = KinematicsTable(kin, corner, guess_C, rack)
    return _TABLES[key]


def table_accuracy(table: KinematicsTable, points: int = 200, seed: int = 0,
                   travel=(-0.12, 0.12), rack=None) -> dict:
    """Largest differences between ``table`` and the exact closure at random points of the box
    ``travel x rack`` [m]: ``{"v": m or rad, "B_u": ..., "B_s": ..., "Om_t": rad/m, ...}``,
    the first derivatives against the exact velocity maps (implicit function theorem)."""
    rng = np.random.default_rng(seed)
    if rack is None:
        rack = (0.0, 0.0) if not table.rack else (-0.08, 0.08)
    t = rng.uniform(*travel, points)
    s = rng.uniform(*rack, points)
    v, Bu, Bs, _ = table.exact.solve(t, s)
    Om_t, Om_s = table.exact.angular_velocities(t, s)
    worst = {"v": 0.0, "B_u": 0.0, "B_s": 0.0, "Om_t": 0.0, "Om_s": 0.0}
    for i in range(points):
        k = table.evaluate(t[i], s[i])
        v_tab = np.r_[k["rho"][:2], k["ang"]]
        worst["v"] = max(worst["v"], np.abs(v_tab - v[i]).max())
        worst["B_u"] = max(worst["B_u"], np.abs(k["rho_t"][:2] - Bu[i, :2]).max())
        worst["Om_t"] = max(worst["Om_t"], np.abs(k["Om_t"] - Om_t[i]).max())
        if table.rack:
            worst["B_s"] = max(worst["B_s"], np.abs(k["rho_s"][:2] - Bs[i, :2]).max())
            worst["Om_s"] = max(worst["Om_s"], np.abs(k["Om_s"] - Om_s[i]).max())
    return worst
