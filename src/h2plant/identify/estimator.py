"""Weighted nonlinear least squares with bounds, on residuals computed by parallel FMU runs.

The cost is SPEC section 9's ``chi2 = sum((y - y_meas)^2 / sigma^2)`` over every test, output
and sample. It is minimised by scipy's trust-region reflective ``least_squares`` (bounds
handled by reflection, Coleman-Li scaling) in scaled coordinates ``theta`` (``ln p`` for
``scale = "log"``, ``p / |start|`` otherwise), so that a unit step is a relative change of
order one for every parameter and the finite-difference step is relative.

The residual Jacobian is finite differences on the FMU: all the perturbed runs of one
Jacobian go to the workers at once (forward: ``n`` runs per test, reusing the residual at the
point; central: ``2 n``). Why finite differences on the FMU rather than CasADi's forward
sensitivities of the plant ODE is measured in docs/identify.md: they differentiate the model
the residuals come from (the FMU's own solver and invariant projection), run in parallel, and
came closer to a tight reference than fixed-step sensitivities at equal cost, whose order
drops at the valve laws' C1 joints.

:class:`Problem` is the interface the estimator needs (a batch of parameter vectors ->
residual vectors); :class:`FmuProblem` implements it on a :class:`~h2plant.identify.runs.
Runner`. Tests use analytic problems with known covariance.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from ..cli import RunError

FAIL_FACTOR = 1e3  # a trial point the FMU refuses costs this times the best cost so far
# Near the optimum the cost carries the integration error of the FMU's adaptive solver, and a
# forward-difference Jacobian a few per cent of error: Gauss-Newton then predicts decreases of
# order 0.01-0.1 in chi2 that trial steps do not find. A start whose last Jacobian predicted
# less than NOISE_FLOOR_CHI2 and whose REJECTIONS_TO_STOP trial steps in a row found no lower
# cost has converged to that floor (it is within sqrt(NOISE_FLOOR_CHI2) = 1 standard error in
# the worst direction, and in practice far closer: report.md gives the remaining step).
NOISE_FLOOR_CHI2 = 1.0
REJECTIONS_TO_STOP = 3


# -- scaling -------------------------------------------------------------------------------


@dataclass(frozen=True)
class Scaling:
    """Parameters <-> scaled coordinates ``theta``."""

    names: tuple
    low: np.ndarray
    high: np.ndarray
    start: np.ndarray
    log: np.ndarray  # bool per parameter

    @classmethod
    def of(cls, params) -> Scaling:
        return cls(tuple(p.name for p in params), np.array([p.low for p in params], float),
                   np.array([p.high for p in params], float),
                   np.array([p.start for p in params], float),
                   np.array([p.scale == "log" for p in params], bool))

    @property
    def unit(self) -> np.ndarray:
        """Value of one linear theta unit [SI]: |start|, or the bounds' width if start = 0."""
        return np.where(self.start != 0, np.abs(self.start), self.high - self.low)

    def theta(self, p) -> np.ndarray:
        p = np.asarray(p, float)
        return np.where(self.log, np.log(np.where(self.log, p, 1.0)), p / self.unit)

    def params(self, theta) -> np.ndarray:
        theta = np.asarray(theta, float)
        p = np.where(self.log, np.exp(np.where(self.log, theta, 0.0)), theta * self.unit)
        return np.clip(p, self.low, self.high)  # exp/ln round-off must not leave the bounds

    def natural(self, p) -> np.ndarray:
        """The magnitude each parameter is judged against [SI], for relative errors and the
        identifiability's column scaling: ``|p|`` for a log-scaled one; for a linear one
        ``max(|p|, |start|)``, or the bounds' width if it starts at 0 (an offset centred on
        zero). A parameter whose value is near zero is not unidentifiable for that alone:
        its error is judged against its natural size, not against ``|p|``."""
        p = np.asarray(p, float)
        lin = np.where(self.start != 0, np.maximum(np.abs(p), np.abs(self.start)),
                       self.high - self.low)
        return np.where(self.log, np.abs(p), lin)

    def column_scale(self, theta) -> np.ndarray:
        """``d theta`` per relative unit of each parameter's natural size (:meth:`natural`):
        the scale that turns ``d r / d theta`` into ``d r / d (p / p_natural)`` (``d r / d ln
        p`` for log-scaled parameters)."""
        return np.where(self.log, 1.0, self.natural(self.params(theta)) / self.unit)

    def dp_dtheta(self, theta) -> np.ndarray:
        return np.where(self.log, self.params(theta), self.unit)

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self.theta(self.low), self.theta(self.high)

    def as_dict(self, theta) -> dict:
        return dict(zip(self.names, map(float, self.params(theta))))


# -- problems ------------------------------------------------------------------------------


@dataclass
class Evaluation:
    """Residuals at one parameter vector (None and a message if a run failed)."""

    r: np.ndarray | None
    message: str = ""
    traces: list | None = None  # per test: (output names, y (n_samples, n_out))


class Problem:
    """Residuals ``r(theta) = (y(theta) - y_meas) / sigma`` for batches of ``theta``."""

    scaling: Scaling
    n_residuals: int

    def evaluate(self, thetas, *, outputs=None, overrides=None) -> list[Evaluation]:
        """One :class:`Evaluation` per theta, evaluated together (in parallel).

        ``outputs``: which model outputs the traces keep (None: the measured ones; ``("*",)``:
        all). ``overrides``: FMU start values (solver settings) for every point, or a list
        with one dict (or None) per point."""
        raise NotImplementedError

    @property
    def slots(self) -> int:
        return 1


@dataclass(frozen=True)
class Block:
    """Where one (test, output) lies in the residual vector."""

    test: int
    output: str
    sigma: float
    start: int
    stop: int


class FmuProblem(Problem):
    """Residuals of the measured tests, by runs on a :class:`~h2plant.identify.runs.Runner`."""

    def __init__(self, scaling: Scaling, runner, measurements, sigmas: dict):
        self.scaling, self.runner = scaling, runner
        self.measurements = list(measurements)
        self.sigmas = dict(sigmas)
        self.blocks: list[Block] = []
        k = 0
        for i, m in enumerate(self.measurements):
            for o in m.outputs:
                n = m.time.size
                self.blocks.append(Block(i, o, self.sigmas[o], k, k + n))
                k += n
        self.n_residuals = k
        self.y_meas = np.concatenate([self.measurements[b.test].outputs[b.output]
                                      for b in self.blocks])
        self.sigma_vec = np.concatenate([np.full(b.stop - b.start, b.sigma)
                                         for b in self.blocks])

    @property
    def slots(self) -> int:
        return self.runner.slots

    def model_vector(self, traces) -> np.ndarray:
        """The measured outputs of ``traces`` (per test: names, y) in residual order."""
        parts = []
        for b in self.blocks:
            names, y = traces[b.test]
            parts.append(y[:, names.index(b.output)])
        return np.concatenate(parts)

    def evaluate(self, thetas, *, outputs=None, overrides=None) -> list[Evaluation]:
        thetas = [np.asarray(t, float) for t in thetas]
        ovs = overrides if isinstance(overrides, list) else [overrides] * len(thetas)
        nt = len(self.measurements)
        jobs = [(i, self.scaling.as_dict(th), ov, outputs)
                for th, ov in zip(thetas, ovs) for i in range(nt)]
        res = self.runner.run(jobs)
        out = []
        for j in range(len(thetas)):
            mine = res[j * nt:(j + 1) * nt]
            bad = [r for r in mine if r["status"] != "ok"]
            if bad:
                out.append(Evaluation(None, bad[0]["message"]))
                continue
            traces = [(list(r["outputs"]), r["y"]) for r in mine]
            r = (self.model_vector(traces) - self.y_meas) / self.sigma_vec
            if not np.all(np.isfinite(r)):
                out.append(Evaluation(None, "the FMU returned non-finite outputs"))
                continue
            out.append(Evaluation(r, "", traces))
        return out


# -- finite-difference Jacobian ------------------------------------------------------------


@dataclass
class Jacobian:
    J: np.ndarray  # (m, n) d r / d theta
    scheme: str  # per column: "central", "forward", "backward"
    steps: np.ndarray  # (n,) theta step of each column
    evaluations: list = field(default_factory=list)  # the perturbed Evaluations, in order
    extra: list = field(default_factory=list)  # Evaluations of the ``extra`` points
    plus: list = field(default_factory=list)  # index into evaluations of +h (or None)
    minus: list = field(default_factory=list)


def fd_jacobian(problem: Problem, theta, h, scheme: str, r0: np.ndarray | None = None,
                *, outputs=None, extra=(), columns=None) -> Jacobian:
    """``d r / d theta`` by finite differences with the relative step ``h`` (theta units; one
    for all columns or one per column).

    ``central`` uses ``theta +- h`` (one-sided, first order, for a parameter within ``h`` of a
    bound); ``forward`` uses ``theta + h`` and ``r0`` (``theta - h`` at an upper bound). All
    perturbed points are evaluated in one batch (in parallel), with the ``extra`` points
    ``[(theta, overrides)]`` if any (their Evaluations in ``Jacobian.extra``). A perturbed run
    the FMU refuses is retried on the other side; RunError if both fail. ``columns``: the
    parameters to differentiate (default all); the result has one column per entry.
    """
    theta = np.asarray(theta, float)
    lb, ub = problem.scaling.bounds
    cols = list(range(theta.size)) if columns is None else list(columns)
    hs = np.broadcast_to(np.asarray(h, float), theta.shape)
    n = len(cols)
    pts, plus, minus, kinds = [], [], [], []
    need_r0 = False
    for c in cols:
        hc = hs[c]
        up_ok = theta[c] + hc <= ub[c]
        dn_ok = theta[c] - hc >= lb[c]
        if scheme == "central" and up_ok and dn_ok:
            kinds.append("central")
        elif up_ok and (scheme == "forward" or not dn_ok):
            kinds.append("forward")
            need_r0 = True
        else:
            kinds.append("backward")
            need_r0 = True
        p_i = m_i = None
        if kinds[-1] in ("central", "forward"):
            e = theta.copy()
            e[c] += hc
            p_i = len(pts)
            pts.append(e)
        if kinds[-1] in ("central", "backward"):
            e = theta.copy()
            e[c] -= hc
            m_i = len(pts)
            pts.append(e)
        plus.append(p_i)
        minus.append(m_i)
    base_needed = need_r0 and r0 is None
    extra = list(extra)
    batch = pts + ([theta] if base_needed else []) + [e[0] for e in extra]
    ovs = [None] * (len(batch) - len(extra)) + [e[1] for e in extra]
    evs = problem.evaluate(batch, outputs=outputs, overrides=ovs)
    extra_evs = evs[len(evs) - len(extra):] if extra else []
    evs = evs[:len(evs) - len(extra)] if extra else evs
    if base_needed:
        base = evs.pop()
        if base.r is None:
            raise RunError(f"the run at the Jacobian's base point failed: {base.message}")
        r0 = base.r
    # a refused perturbed point: one-sided on the other side (first order), running that
    # side if it is not there yet (forward/backward) and the base point if needed
    failed = [i for i in range(n) if any(idx is not None and evs[idx].r is None
                                         for idx in (plus[i], minus[i]))]
    if failed:
        again, where = [], []
        for i in failed:
            p_bad = plus[i] is not None and evs[plus[i]].r is None
            m_bad = minus[i] is not None and evs[minus[i]].r is None
            msg = evs[plus[i] if p_bad else minus[i]].message
            if p_bad and m_bad:
                raise RunError(f"finite differences of {problem.scaling.names[cols[i]]}: "
                                   f"runs on both sides failed ({msg})")
            if kinds[i] == "central":  # keep the good side
                kinds[i] = "backward" if p_bad else "forward"
                plus[i] = None if p_bad else plus[i]
                minus[i] = minus[i] if p_bad else None
                continue
            e = theta.copy()
            e[cols[i]] += -hs[cols[i]] if p_bad else hs[cols[i]]
            again.append(e)
            where.append((i, p_bad, msg))
        if r0 is None:
            again.append(theta)
        evs2 = problem.evaluate(again, outputs=outputs) if again else []
        if r0 is None:
            b = evs2.pop()
            if b.r is None:
                raise RunError(f"the run at the Jacobian's base point failed: {b.message}")
            r0 = b.r
        for (i, p_bad, msg), ev in zip(where, evs2):
            if ev.r is None:
                raise RunError(f"finite differences of {problem.scaling.names[cols[i]]}: "
                                   f"runs on both sides failed ({msg}; {ev.message})")
            evs.append(ev)
            if p_bad:
                plus[i], minus[i], kinds[i] = None, len(evs) - 1, "backward"
            else:
                plus[i], minus[i], kinds[i] = len(evs) - 1, None, "forward"
    m = problem.n_residuals
    J = np.empty((m, n))
    for i in range(n):
        hc = hs[cols[i]]
        if kinds[i] == "central":
            J[:, i] = (evs[plus[i]].r - evs[minus[i]].r) / (2 * hc)
        elif kinds[i] == "forward":
            J[:, i] = (evs[plus[i]].r - r0) / hc
        else:
            J[:, i] = (r0 - evs[minus[i]].r) / hc
    return Jacobian(J, kinds, np.array([hs[c] for c in cols]), evaluations=evs,
                    extra=extra_evs, plus=plus, minus=minus)


def replace_columns(jac: Jacobian, sub: Jacobian, columns) -> None:
    """Put the columns of ``sub`` (computed for ``columns``) into ``jac`` in place, with
    their runs (for the traces) and steps."""
    off = len(jac.evaluations)
    jac.evaluations.extend(sub.evaluations)
    for k, c in enumerate(columns):
        jac.J[:, c] = sub.J[:, k]
        jac.scheme[c] = sub.scheme[k]
        jac.steps[c] = sub.steps[k]
        jac.plus[c] = None if sub.plus[k] is None else off + sub.plus[k]
        jac.minus[c] = None if sub.minus[k] is None else off + sub.minus[k]


# Central differences at one relative step for every parameter can be far outside the linear
# range of a parameter the data fix to 0.01 %: measured on H2Poster (docs/identify.md), the
# chamber-line bore's column at h = 1e-2 was 31 % off a tight reference and its standard error
# 13 % too large. The one-sided differences of the same runs, (r+ - r0)/h and (r0 - r-)/h,
# disagree by h r'': where they differ by more than ASYMMETRY_MAX of the column, the step is cut
# by REFINE and the column run again, as long as the difference stays FD_RATIO_MIN times above
# twice the integration error (the check run's).
ASYMMETRY_MAX = 0.05
REFINE = 4.0
FD_RATIO_MIN = 10.0
MAX_REFINEMENTS = 2


def column_asymmetry(jac: Jacobian, r0) -> np.ndarray:
    """Per central column: |(r+ - r0) - (r0 - r-)| / |r+ - r-| (0 for one-sided columns)."""
    out = np.zeros(len(jac.scheme))
    for i, kind in enumerate(jac.scheme):
        if kind != "central":
            continue
        rp, rm = jac.evaluations[jac.plus[i]].r, jac.evaluations[jac.minus[i]].r
        d = float(np.linalg.norm(rp - rm))
        out[i] = float(np.linalg.norm(rp - 2 * r0 + rm)) / d if d > 0 else 0.0
    return out


def fd_ratio(jac: Jacobian, r0, noise: float) -> np.ndarray:
    """Per column: the norm of the difference it is made of over twice the integration
    error ``noise`` (the norm of one run's weighted error)."""
    out = np.empty(len(jac.scheme))
    for i in range(len(jac.scheme)):
        a = jac.evaluations[jac.plus[i]].r if jac.plus[i] is not None else r0
        b = jac.evaluations[jac.minus[i]].r if jac.minus[i] is not None else r0
        out[i] = float(np.linalg.norm(a - b)) / (2 * noise) if noise > 0 else math.inf
    return out


def refine_central(problem: Problem, jac: Jacobian, theta, r0, noise: float, *,
                   outputs=None) -> int:
    """Cut the step of the central columns whose one-sided differences disagree (nonlinear
    over +-h) while the integration noise allows (module constants); ``jac`` is updated in
    place. Returns the number of columns run again."""
    done = 0
    for _ in range(MAX_REFINEMENTS):
        asym = column_asymmetry(jac, r0)
        ratio = fd_ratio(jac, r0, noise)
        todo = [i for i in range(len(jac.scheme)) if jac.scheme[i] == "central"
                and asym[i] > ASYMMETRY_MAX and ratio[i] / REFINE >= FD_RATIO_MIN]
        if not todo:
            break
        steps = jac.steps.copy()
        steps[todo] /= REFINE
        sub = fd_jacobian(problem, theta, steps, "central", outputs=outputs, columns=todo)
        replace_columns(jac, sub, todo)
        done += len(todo)
    return done


# -- the fit -------------------------------------------------------------------------------

BOUND_RTOL = 1e-6  # a theta this close to a bound (relative to the bounds' width) is on it


def active_bounds(theta, lb, ub, J=None, r=None) -> np.ndarray:
    """-1 / +1 for a parameter on its lower / upper bound, 0 otherwise. With ``J`` and
    ``r`` only those the cost's gradient pushes outward count (a minimum that happens to sit
    at a bound with zero slope is free)."""
    theta = np.asarray(theta, float)
    tol = BOUND_RTOL * (ub - lb)
    a = np.where(theta - lb <= tol, -1, np.where(ub - theta <= tol, 1, 0))
    if J is not None and r is not None:
        grad = np.asarray(J).T @ np.asarray(r)  # d(chi2/2)/d theta
        a = np.where((a == -1) & (grad > 0), -1, np.where((a == 1) & (grad < 0), 1, 0))
    return a.astype(int)


def fit_progress(total: int, dof: int, runs=lambda: 0, stream=None):
    """A progress bar (:class:`h2plant.progress.Progress`) counting residual evaluations
    (trial points, at most ``total``), with the best chi2/dof so far and the FMU runs done
    (``runs()``) as its note; thread-safe (the starts of a multi-start call it from their
    threads). :meth:`FitProgress.finish` writes the last line with the evaluations done (a
    fit usually stops before its budget ``total``)."""
    from ..progress import Progress

    class FitProgress:
        def __init__(self):
            self.best = math.inf
            self.evaluations = 0
            self.lock = threading.Lock()
            # no ETA: the budget is an upper bound, the fit usually stops well before it
            self.bar = Progress(total, "evaluations", stream=stream, every=10.0, eta=False)

        def note(self) -> str:
            cost = (f"chi2/dof {self.best / max(dof, 1):.5g}" if math.isfinite(self.best)
                    else "chi2/dof ?")
            return f"{cost}, {runs()} FMU runs"

        def step(self, best=math.inf):
            with self.lock:
                self.best = min(self.best, best)
                self.evaluations += 1
                if self.bar.done < self.bar.total - 1:  # the last step is finish()'s
                    self.bar.step(self.note())

        def finish(self):
            with self.lock:
                self.bar.total = self.evaluations
                self.bar.done = self.evaluations - 1
                self.bar.step(self.note())

    return FitProgress()


@dataclass
class StartResult:
    index: int
    theta0: np.ndarray
    theta: np.ndarray | None
    chi2: float
    nfev: int
    njev: int
    status: int
    message: str
    active: np.ndarray | None = None  # -1 at the lower bound, +1 at the upper, 0 free
    seconds: float = 0.0

    @property
    def ok(self) -> bool:
        return self.theta is not None and self.status > 0


class FitFailed(RunError):
    """No start produced a fit (its first run failed, or every start failed)."""


class _Converged(Exception):  # noqa: N818 - a signal, not an error
    """Raised from the Jacobian when the Gauss-Newton step predicts less than the tolerance."""

    def __init__(self, theta, predicted, why):
        super().__init__(why)
        self.theta, self.predicted, self.why = theta, predicted, why


def gauss_newton_decrease(J, r, theta, lb, ub) -> float:
    """The chi2 decrease that the Gauss-Newton step from ``theta`` predicts, the step cut
    back into the bounds (the linear model ``|r + J d|^2``)."""
    d = -np.linalg.lstsq(J, r, rcond=None)[0]
    t = 1.0
    for i in range(d.size):  # the largest fraction of the step that stays inside the box
        if d[i] > 0 and theta[i] + d[i] > ub[i]:
            t = min(t, (ub[i] - theta[i]) / d[i])
        elif d[i] < 0 and theta[i] + d[i] < lb[i]:
            t = min(t, (lb[i] - theta[i]) / d[i])
    d = max(t, 0.0) * d
    # parameters pinned at a bound, pushed outward: solve again without them
    pinned = ((theta <= lb) & (d <= 0)) | ((theta >= ub) & (d >= 0))
    if pinned.any() and not pinned.all():
        free = ~pinned
        d = np.zeros_like(d)
        d[free] = -np.linalg.lstsq(J[:, free], r, rcond=None)[0]
        d = np.clip(theta + d, lb, ub) - theta
    rn = r + J @ d
    return float(r @ r - rn @ rn)


class _Objective:
    """fun/jac for scipy with a cache, failure handling and counters (one per start)."""

    def __init__(self, problem, scheme, h, progress, shared, tolerance=0.0):
        self.problem, self.scheme, self.h, self.tolerance = problem, scheme, h, tolerance
        self.progress, self.shared = progress, shared
        self.cache: dict[bytes, np.ndarray] = {}
        self.best = math.inf
        self.best_theta = None
        self.last_pred = math.inf  # chi2 decrease predicted at the last Jacobian
        self.rejected = 0  # trial points in a row that did not lower the cost
        self.nfev = self.njev = 0
        self.failures: list[str] = []

    def fun(self, theta):
        key = np.asarray(theta, float).tobytes()
        if key in self.cache:
            return self.cache[key]
        ev = self.problem.evaluate([theta])[0]
        self.nfev += 1
        if ev.r is None:
            if not math.isfinite(self.best):
                raise FitFailed(f"the run at the start point failed: {ev.message}")
            self.failures.append(ev.message)
            # a refused trial point is a rejected step: a cost far above the best so far
            val = math.sqrt(FAIL_FACTOR * 2 * self.best / self.problem.n_residuals)
            r = np.full(self.problem.n_residuals, val)
        else:
            r = ev.r
            chi2 = float(r @ r)
            if chi2 < self.best:
                self.best, self.best_theta, self.rejected = chi2, np.asarray(theta, float), 0
            else:
                self.rejected += 1
            self.shared.note(chi2)
        self.cache[key] = r
        if self.progress is not None:
            self.progress.step(self.shared.best)
        if (self.rejected >= REJECTIONS_TO_STOP and self.last_pred < NOISE_FLOOR_CHI2
                and self.best_theta is not None):
            raise _Converged(self.best_theta.copy(), self.last_pred,
                             f"converged to the cost's noise floor: the Gauss-Newton step "
                             f"predicted a chi2 decrease of {self.last_pred:.3g} and "
                             f"{self.rejected} trial steps in a row found none")
        return r

    def jac(self, theta):
        key = np.asarray(theta, float).tobytes()
        r0 = self.cache.get(key)
        jac = fd_jacobian(self.problem, theta, self.h, self.scheme, r0)
        self.njev += 1
        if r0 is not None and self.tolerance > 0:
            lb, ub = self.problem.scaling.bounds
            pred = gauss_newton_decrease(jac.J, r0, np.asarray(theta, float), lb, ub)
            self.last_pred = pred
            if pred < self.tolerance:
                raise _Converged(np.asarray(theta, float).copy(), pred,
                                 f"converged: the Gauss-Newton step predicts a chi2 decrease "
                                 f"of {pred:.3g} < tolerance {self.tolerance:g}")
        return jac.J


class _Shared:
    def __init__(self):
        self.lock = threading.Lock()
        self.best = math.inf

    def note(self, chi2):
        with self.lock:
            self.best = min(self.best, chi2)


def start_points(scaling: Scaling, starts: int, seed: int) -> list[np.ndarray]:
    """The spec's start and ``starts - 1`` Latin hypercube points over the bounds (uniform in
    theta: log-uniform for log-scaled parameters)."""
    th0 = scaling.theta(scaling.start)
    pts = [th0]
    if starts > 1:
        from scipy.stats import qmc

        lb, ub = scaling.bounds
        u = qmc.LatinHypercube(d=th0.size, seed=seed).random(starts - 1)
        # keep the draws off the bounds by 1 % of the width: a start on a bound has no
        # central differences and trf needs strictly feasible points
        pts += [lb + (0.01 + 0.98 * row) * (ub - lb) for row in u]
    return pts


def least_squares_fit(problem: Problem, theta0s, *, scheme="forward", h=1e-3,
                      tolerance=0.01, max_evaluations=40, progress=None,
                      on_start_done=None) -> list[StartResult]:
    """Run scipy's trust-region reflective least squares from every start in ``theta0s``
    (several starts at once, up to the problem's parallel slots, each batching its own
    Jacobian runs). Returns one :class:`StartResult` per start, in order.

    ``tolerance`` [chi2 units]: a start stops when the Gauss-Newton step from its current
    point predicts a chi2 decrease below it (checked at every new Jacobian), or when a step
    lowers chi2 by less (scipy's ``ftol``, relative to the cost at the optimum, about
    ``n_residuals / 2``). Status 5 is the first, scipy's own statuses the others.
    """
    from concurrent.futures import ThreadPoolExecutor

    from scipy.optimize import least_squares

    lb, ub = problem.scaling.bounds
    m = max(problem.n_residuals, 1)
    ftol = max(tolerance / m, 1e-15)
    shared = _Shared()

    def one(k, th0):
        tic = time.perf_counter()
        obj = _Objective(problem, scheme, h, progress, shared, tolerance)
        th0 = np.clip(np.asarray(th0, float), lb, ub)
        # trf needs a strictly feasible start: move one off a bound by a tenth of the step
        th0 = np.where(th0 <= lb, lb + np.minimum(0.1 * h, 0.5 * (ub - lb)), th0)
        th0 = np.where(th0 >= ub, ub - np.minimum(0.1 * h, 0.5 * (ub - lb)), th0)
        try:
            sol = least_squares(obj.fun, th0, jac=obj.jac, bounds=(lb, ub), method="trf",
                                x_scale=1.0, ftol=ftol, xtol=1e-10, gtol=1e-12,
                                max_nfev=max_evaluations)
        except _Converged as conv:
            r = obj.cache[conv.theta.tobytes()]
            active = active_bounds(conv.theta, lb, ub)
            res = StartResult(k, th0, conv.theta, float(r @ r), obj.nfev, obj.njev, 5,
                              conv.why, active, time.perf_counter() - tic)
        except FitFailed as exc:
            res = StartResult(k, th0, None, math.inf, obj.nfev, obj.njev, -10, str(exc),
                              seconds=time.perf_counter() - tic)
        except RunError as exc:  # finite differences: both sides refused, dead workers
            res = StartResult(k, th0, None, math.inf, obj.nfev, obj.njev, -11, str(exc),
                              seconds=time.perf_counter() - tic)
        else:
            chi2 = float(2 * sol.cost)
            msg = sol.message
            if obj.failures:
                msg += (f"; {len(obj.failures)} trial point(s) refused by the FMU, e.g. "
                        f"{obj.failures[0]}")
            res = StartResult(k, th0, np.asarray(sol.x), chi2, obj.nfev, obj.njev,
                              int(sol.status), msg, np.asarray(sol.active_mask),
                              time.perf_counter() - tic)
        if on_start_done is not None:
            on_start_done(res)
        return res

    theta0s = list(theta0s)
    threads = max(1, min(len(theta0s), problem.slots))
    if threads == 1:
        return [one(k, th) for k, th in enumerate(theta0s)]
    with ThreadPoolExecutor(max_workers=threads) as pool:
        return list(pool.map(lambda a: one(*a), enumerate(theta0s)))
