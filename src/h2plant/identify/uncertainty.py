"""Honest uncertainty from the weighted Jacobian at the optimum (SPEC section 9).

With ``J = d r / d theta`` of the weighted residuals ``r = (y - y_meas) / sigma``:

- ``Cov(theta) = s^2 (J^T J)^-1`` with ``s^2 = chi2 / dof`` (``dof`` = residuals - free
  parameters), close to 1 when the stated noise levels are right and the model fits; the
  report compares it with its spread under the noise model, ``sqrt(2 / dof)``;
- a parameter at a bound is held there: the others' covariance is conditional on it, and it
  gets a one-sided interval from the bound inwards (``t`` quantile at ``confidence``) from its
  marginal standard error, never a symmetric one;
- log-scaled parameters get intervals symmetric in ``ln p``; linear ones symmetric in ``p``;
  an interval that crosses a bound is cut there (and says so);
- identifiability: the singular values ``sigma_k`` of ``J`` with each column scaled by its
  parameter's natural size (``d r / d ln p``; for a linear parameter ``max(|p|, |start|)``, or
  the bounds' width when both are 0, so that a parameter whose value is near zero is not
  judged unidentifiable for that alone); the combination along the right singular vector
  ``v_k`` is known to the relative standard error ``s / sigma_k``. A combination known worse
  than ``max_rel_error`` is not identified by the given signals; its parameters are named, and
  for two of them the product that *is* determined is given (``p_a p_b^c``).

Everything here is plain linear algebra on arrays, tested against analytic models.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

RCOND = 1e-12  # singular values below this times the largest count as zero (no information)
# A finite-difference Jacobian carries the integration error of the runs it differences: its
# columns are uncertain by about |delta| / h (delta: the weighted difference between a run at
# the fit's tolerance and one at check_rtol; h: the step). A singular value within FLOOR_FACTOR
# of that floor may be mostly noise: the combination is then not called identified whatever
# s / sigma_k says (its true standard error can be far larger).
FLOOR_FACTOR = 3.0
PARTICIPATION = 0.9  # a weak combination names the parameters carrying 90 % of its v_k^2


@dataclass
class Combination:
    """A parameter combination the data determine only poorly (or not at all)."""

    singular_value: float
    rel_std_error: float  # s / sigma_k (inf if sigma_k = 0)
    at_floor: bool = False  # sigma_k within FLOOR_FACTOR of the Jacobian's noise floor
    vector: np.ndarray = None  # v_k over all parameters (d ln p)
    members: list = field(default_factory=list)  # indices of the parameters that carry it
    determined: str = ""  # for two members: the product the data do determine

    def describe(self, names) -> str:
        terms = " ".join(f"{self.vector[i]:+.2f} ln {names[i]}" for i in self.members)
        return terms


@dataclass
class Uncertainty:
    """Estimates, intervals, correlation and identifiability at one point."""

    names: list
    estimate: np.ndarray  # [SI]
    theta: np.ndarray
    std_error: np.ndarray  # [SI], NaN for a parameter at a bound
    ci_low: np.ndarray
    ci_high: np.ndarray
    status: list  # "free", "at lower bound", "at upper bound"; "+ interval cut at ..." notes
    cov_theta: np.ndarray  # (n, n) conditional on the parameters at bounds (NaN rows there)
    corr: np.ndarray  # (n, n) from the full information matrix
    chi2: float
    dof: int
    s2: float  # chi2 / dof (1 for a design)
    confidence: float
    singular: np.ndarray  # singular values of the magnitude-scaled J, descending
    vectors: np.ndarray  # (n, n) right singular vectors as columns
    combo_rel_error: np.ndarray  # s / sigma_k
    weak: list = field(default_factory=list)  # Combination s worse than max_rel_error
    verdict: list = field(default_factory=list)  # one line per parameter
    identifiable: list = field(default_factory=list)  # bool per parameter
    max_rel_error: float = 0.1
    marginal_se: np.ndarray | None = None  # [SI] from the full inverse, for bound parameters
    noise_floor: np.ndarray | None = None  # per singular value: the Jacobian's noise along it
    natural: np.ndarray | None = None  # [SI] the size relative errors refer to (Scaling.natural)

    @property
    def rel_std_error(self) -> np.ndarray:
        """Standard error over the parameter's natural size (|estimate|; for a linear
        parameter near zero, its start's magnitude or the bounds' width)."""
        ref = np.abs(self.estimate) if self.natural is None else self.natural
        with np.errstate(divide="ignore", invalid="ignore"):
            return self.std_error / ref

    @property
    def noise_spread(self) -> float:
        """Standard deviation of s^2 under the noise model: sqrt(2 / dof)."""
        return math.sqrt(2.0 / max(self.dof, 1))


def _inv_psd(A: np.ndarray) -> np.ndarray:
    """Inverse of a symmetric positive semi-definite matrix; directions with no information
    get infinite variance."""
    w, V = np.linalg.eigh(A)
    top = max(float(w.max()), 0.0) if w.size else 0.0
    ok = w > RCOND * top
    out = (V[:, ok] / w[ok]) @ V[:, ok].T
    # a direction with no information: infinite variance for every parameter it touches
    if not ok.all():
        touch = np.abs(V[:, ~ok]).max(axis=1) > 1e-8
        out[touch, :] = np.inf
        out[:, touch] = np.inf
    return out


def _t(q: float, dof: int) -> float:
    from scipy.stats import t

    return float(t.ppf(q, max(dof, 1)))


def analyse(J, r, theta, scaling, active=None, *, confidence=0.95, max_rel_error=0.1,
            design: bool = False, noise_floor: float | None = None) -> Uncertainty:
    """Covariance, intervals, correlation and identifiability.

    Parameters
    ----------
    J : ndarray, shape (m, n)
        ``d r / d theta`` at ``theta``.
    r : ndarray, shape (m,) or None
        Weighted residuals at ``theta`` (None for a design: ``s^2 = 1``).
    theta : ndarray, shape (n,)
    scaling : h2plant.identify.estimator.Scaling
    active : ndarray of int, shape (n,), optional
        -1 / +1 for a parameter at its lower / upper bound, 0 free.
    confidence : float
    max_rel_error : float
        Identifiability threshold on a combination's relative standard error.
    design : bool
        Expected uncertainty of a planned test: ``s^2 = 1`` (the stated noise), no data.
    noise_floor : ndarray, shape (n,), optional
        The finite-difference Jacobian's noise per column of ``d r / d ln p``
        (:func:`jacobian_noise_floor`); a singular value within ``FLOOR_FACTOR`` of the floor
        along its singular vector is not trusted (see :data:`FLOOR_FACTOR`).
    """
    J = np.asarray(J, float)
    m, n = J.shape
    theta = np.asarray(theta, float)
    active = np.zeros(n, int) if active is None else np.asarray(active, int)
    free = active == 0
    p = scaling.params(theta)
    dp = scaling.dp_dtheta(theta)
    if design or r is None:
        chi2, dof, s2 = math.nan, m, 1.0
    else:
        r = np.asarray(r, float)
        chi2 = float(r @ r)
        dof = max(m - int(free.sum()), 1)
        s2 = chi2 / dof
    F = J.T @ J
    cov_full = s2 * _inv_psd(F)
    cov = np.full((n, n), np.nan)
    if free.any():
        cov[np.ix_(free, free)] = s2 * _inv_psd(F[np.ix_(free, free)])
    z2 = _t(0.5 + 0.5 * confidence, dof)
    z1 = _t(confidence, dof)
    se = np.full(n, np.nan)
    lo, hi = np.empty(n), np.empty(n)
    status = []
    marginal = np.sqrt(np.clip(np.diag(cov_full), 0, None)) * dp
    for i in range(n):
        log = bool(scaling.log[i])
        if active[i] != 0:
            se_th = math.sqrt(max(cov_full[i, i], 0.0))
            if active[i] < 0:
                lo[i] = scaling.low[i]
                hi[i] = (p[i] * math.exp(z1 * se_th) if log else p[i] + z1 * se_th * dp[i])
                status.append("at lower bound")
            else:
                hi[i] = scaling.high[i]
                lo[i] = (p[i] * math.exp(-z1 * se_th) if log else p[i] - z1 * se_th * dp[i])
                status.append("at upper bound")
            lo[i], hi[i] = max(lo[i], scaling.low[i]), min(hi[i], scaling.high[i])
            continue
        se_th = math.sqrt(max(cov[i, i], 0.0))
        se[i] = se_th * dp[i]
        if log:
            a = p[i] * math.exp(-z2 * se_th) if math.isfinite(se_th) else 0.0
            b = p[i] * math.exp(z2 * se_th) if math.isfinite(se_th) else math.inf
        else:
            a, b = p[i] - z2 * se[i], p[i] + z2 * se[i]
        note = []
        if a < scaling.low[i]:
            a = scaling.low[i]
            note.append("cut at the lower bound")
        if b > scaling.high[i]:
            b = scaling.high[i]
            note.append("cut at the upper bound")
        lo[i], hi[i] = a, b
        status.append("free" + (" (interval " + ", ".join(note) + ")" if note else ""))
    d = np.sqrt(np.diag(cov_full))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov_full / np.outer(d, d)
    corr[~np.isfinite(corr)] = np.nan
    np.fill_diagonal(corr, 1.0)
    # identifiability: columns scaled to d r / d ln p
    g = scaling.column_scale(theta)
    Js = J * g
    _, sv, Vt = np.linalg.svd(Js, full_matrices=False)
    V = Vt.T
    s = math.sqrt(s2)
    with np.errstate(divide="ignore"):
        rel = np.where(sv > RCOND * (sv.max() if sv.size else 0), s / sv, np.inf)
    weak = []
    floors = np.array([FLOOR_FACTOR * combination_floor(noise_floor, V[:, k])
                       if noise_floor is not None else 0.0 for k in range(n)])
    for k in range(n):
        if rel[k] <= max_rel_error and sv[k] > floors[k]:
            continue
        v = V[:, k] * (1 if V[np.argmax(np.abs(V[:, k])), k] > 0 else -1)
        order = np.argsort(-v ** 2)
        members, acc = [], 0.0
        for i in order:
            members.append(int(i))
            acc += v[i] ** 2
            if acc >= PARTICIPATION:
                break
        c = Combination(float(sv[k]), float(rel[k]), bool(sv[k] <= floors[k]), v, members)
        if len(members) == 2:
            a, b = members
            # invariant along v: ln p_a + (-v_a / v_b) ln p_b is what the data determine
            expo = -v[a] / v[b]
            c.determined = f"{scaling.names[a]} * {scaling.names[b]}^{expo:.3g}"
        weak.append(c)
    verdict, ident = [], []
    natural = scaling.natural(p)
    with np.errstate(divide="ignore", invalid="ignore"):
        rel_se = se / natural
    for i in range(n):
        mine = [c for c in weak if i in c.members]
        if active[i] != 0:
            verdict.append(f"{status[i]} (the data push it beyond; one-sided interval)")
            ident.append(False)
        elif mine:
            c = mine[0]
            others = [scaling.names[j] for j in c.members if j != i]
            known = (f"at the Jacobian's noise floor, so known to {_pct(c.rel_std_error)} "
                     "or worse" if c.at_floor else f"known to {_pct(c.rel_std_error)}")
            if not others:
                verdict.append(f"not identifiable: no measurable effect on the given outputs "
                               f"({known})")
            else:
                txt = (f"not identifiable: trades off against {', '.join(others)}"
                       f" (that combination {known})")
                if c.determined:
                    txt += f"; only {c.determined} is determined"
                verdict.append(txt)
            ident.append(False)
        elif not rel_se[i] <= max_rel_error:
            verdict.append(f"poorly identified: relative standard error {_pct(rel_se[i])}")
            ident.append(False)
        else:
            verdict.append(f"identified to {_pct(rel_se[i])}")
            ident.append(True)
    return Uncertainty(list(scaling.names), p, theta, se, lo, hi, status, cov, corr, chi2, dof,
                       s2, confidence, sv, V, rel, weak, verdict, ident, max_rel_error, marginal,
                       floors / FLOOR_FACTOR if noise_floor is not None else None, natural)


def _pct(x: float) -> str:
    if not math.isfinite(x):
        return "infinite"
    return f"{100 * x:.3g} %"


def solver_bias(J, r_fit, r_check, unc: Uncertainty, active=None) -> np.ndarray:
    """How far the optimum would move with the check run's (tighter) solver, in standard
    errors: the Gauss-Newton step ``-(J^T J)^-1 J^T (r_check - r_fit)`` over the free
    parameters, divided by their standard errors (0 for parameters at bounds)."""
    J = np.asarray(J, float)
    n = J.shape[1]
    active = np.zeros(n, int) if active is None else np.asarray(active, int)
    free = active == 0
    out = np.zeros(n)
    if not free.any():
        return out
    delta = np.asarray(r_check, float) - np.asarray(r_fit, float)
    step = -np.linalg.lstsq(J[:, free], delta, rcond=None)[0]
    se_th = np.sqrt(np.diag(unc.cov_theta)[free])
    out[free] = step / se_th
    return out


def remaining_step(J, r, unc: Uncertainty, active=None) -> np.ndarray:
    """The Gauss-Newton step still open at the final point, in standard errors (a measure of
    how well the optimiser converged; 0 for parameters at bounds)."""
    J = np.asarray(J, float)
    n = J.shape[1]
    active = np.zeros(n, int) if active is None else np.asarray(active, int)
    free = active == 0
    out = np.zeros(n)
    if free.any():
        step = -np.linalg.lstsq(J[:, free], np.asarray(r, float), rcond=None)[0]
        out[free] = step / np.sqrt(np.diag(unc.cov_theta)[free])
    return out


def jacobian_noise_floor(delta: np.ndarray, steps, g: np.ndarray) -> np.ndarray:
    """Noise of each column of a central-difference Jacobian scaled to ``d r / d ln p``: the
    weighted integration error ``|delta|`` of one run over the column's step, times its scale
    ``g`` (``d theta / d ln p``)."""
    return float(np.linalg.norm(delta)) / np.asarray(steps, float) * np.abs(g)


def combination_floor(noise_cols, v) -> float:
    """The noise floor of ``J_s v`` from per-column floors (independent columns)."""
    return float(np.sqrt(np.sum((np.asarray(noise_cols) * np.asarray(v)) ** 2)))


def added_information(Js, s2, extra_Js, v) -> float:
    """Relative standard error of the combination ``v`` (unit vector in ``d ln p``) when the
    scaled Jacobian ``extra_Js`` (rows in units of its own noise) joins ``Js`` (whose noise is
    scaled by ``s2``)."""
    F = Js.T @ Js / s2 + extra_Js.T @ extra_Js
    C = _inv_psd(F)
    val = float(v @ C @ v)
    return math.sqrt(val) if val >= 0 and math.isfinite(val) else math.inf
