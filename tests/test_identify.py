"""``h2plant identify``: the estimator and its uncertainty against analytic models (linear
least squares, interval coverage over noise seeds, a parameter at a bound, an exact product),
spec and measurement errors naming file, key/column and value, ``fitted.toml``, and fits on
the FMU against the truth the synthetic data were made with: four parameters (three
hydraulic, one mechanical) recovered, interval coverage over seeds, the accumulator's
volume/precharge pair reported as not identifiable, the experiment design agreeing with the
fit, the dask back end giving the local runs' traces."""

from __future__ import annotations

import math
import textwrap

import numpy as np
import pytest

from h2plant.identify import estimator as est
from h2plant.identify import uncertainty as unc_mod
from h2plant.identify.spec import FitParameter
from h2plant.modeldata import ModelDataError

CORNERS = ("fl", "fr", "rl", "rr")
NOISE = {**{f"az_corner_{c}": 0.1 for c in CORNERS}, **{f"stroke_{c}": 5e-4 for c in CORNERS},
         "p_acc_a": 1e4, "p_acc_b": 1e4}
TRUTH = {"accumulator.V0": 8.5e-4 * 1.05, "chamber_line.bore": 0.016 * 0.97,
         "ces.area_scale": 1.06, "front.spring_rate": 5e4 * 0.95}
BOUNDS = {"accumulator.V0": (4e-4, 1.6e-3), "chamber_line.bore": (0.010, 0.025),
          "ces.area_scale": (0.5, 2.0), "front.spring_rate": (3e4, 8e4)}


# -- analytic problems ---------------------------------------------------------------------


class Analytic(est.Problem):
    """r(theta) = (model(p(theta)) - y) / sigma for a numpy model ``f(p) -> y``."""

    slots = 1  # parallel evaluations the estimator may use (starts run in threads if > 1)

    def __init__(self, params, f, y, sigma):
        self.scaling = est.Scaling.of(params)
        self.f, self.y, self.sigma = f, np.asarray(y, float), sigma
        self.n_residuals = self.y.size
        self.calls = 0

    def evaluate(self, thetas, *, outputs=None, overrides=None):
        self.calls += len(thetas)
        return [est.Evaluation((self.f(self.scaling.params(t)) - self.y) / self.sigma)
                for t in thetas]


def _fit_analytic(prob, h=1e-6, scheme="central"):
    th0 = prob.scaling.theta(prob.scaling.start)
    (res,) = est.least_squares_fit(prob, [th0], scheme=scheme, h=h, tolerance=1e-8,
                                   max_evaluations=100)
    jac = est.fd_jacobian(prob, res.theta, h, "central")
    r = prob.evaluate([res.theta])[0].r
    lb, ub = prob.scaling.bounds
    active = est.active_bounds(res.theta, lb, ub, jac.J, r)
    return res, unc_mod.analyse(jac.J, r, res.theta, prob.scaling, active)


def test_linear_model_gives_the_exact_least_squares_solution_and_covariance():
    rng = np.random.default_rng(4)
    A = np.column_stack([np.ones(200), np.linspace(0, 1, 200), np.sin(np.arange(200))])
    truth = np.array([2.0, -1.0, 0.5])
    sigma = 0.3
    y = A @ truth + sigma * rng.standard_normal(200)
    params = [FitParameter(n, -10.0, 10.0, s) for n, s in zip("abc", (1.0, 1.0, 1.0))]
    res, u = _fit_analytic(Analytic(params, lambda p: A @ p, y, sigma))
    exact = np.linalg.lstsq(A, y, rcond=None)[0]
    assert res.ok
    np.testing.assert_allclose(u.estimate, exact, rtol=0, atol=1e-7)
    rss = float(np.sum((A @ exact - y) ** 2))
    cov = rss / (200 - 3) * np.linalg.inv(A.T @ A)  # the textbook s^2 (A^T A)^-1
    np.testing.assert_allclose(u.std_error, np.sqrt(np.diag(cov)), rtol=1e-5)
    np.testing.assert_allclose(u.corr, cov / np.sqrt(np.outer(np.diag(cov), np.diag(cov))),
                               atol=1e-5)
    from scipy.stats import t

    q = t.ppf(0.975, 197)
    np.testing.assert_allclose(u.ci_high - u.ci_low, 2 * q * np.sqrt(np.diag(cov)), rtol=1e-5)
    assert u.s2 == pytest.approx(rss / sigma ** 2 / 197, rel=1e-9)
    assert all(u.identifiable)


def test_interval_coverage_over_noise_seeds_of_a_nonlinear_model():
    """y = a exp(-b t) + c with white noise: 95 % intervals hold the truth in 95 % of 300
    noise draws (binomial spread of the rate over 900 intervals: 0.7 %)."""
    t = np.linspace(0, 4, 80)
    truth = np.array([2.0, 1.3, 0.4])
    sigma = 0.05
    params = [FitParameter("a", 0.1, 10.0, 1.5, "log"), FitParameter("b", 0.1, 10.0, 1.0, "log"),
              FitParameter("c", -2.0, 2.0, 0.0)]

    def f(p):
        return p[0] * np.exp(-p[1] * t) + p[2]

    rng = np.random.default_rng(7)
    hits = n = 0
    s2, z = [], []
    for _ in range(300):
        y = f(truth) + sigma * rng.standard_normal(t.size)
        res, u = _fit_analytic(Analytic(params, f, y, sigma))
        assert res.ok
        hits += int(np.sum((u.ci_low <= truth) & (truth <= u.ci_high)))
        n += 3
        s2.append(u.s2)
        z.append((u.estimate - truth) / u.std_error)
    rate = hits / n
    assert 0.93 <= rate <= 0.97, rate
    assert np.mean(s2) == pytest.approx(1.0, abs=0.03)  # the noise scale checks out
    # the errors in standard errors: N(0, 1) per parameter (300 draws: mean +- 0.06 and
    # std +- 0.04 at one sigma; the tolerances are about 3 sigma)
    z = np.array(z)
    np.testing.assert_allclose(z.mean(axis=0), 0.0, atol=0.2)
    np.testing.assert_allclose(z.std(axis=0, ddof=1), 1.0, atol=0.13)


def test_a_parameter_pushed_beyond_its_bound_gets_a_one_sided_interval():
    t = np.linspace(0, 1, 50)
    rng = np.random.default_rng(1)
    y = 3.0 * t + 1.0 + 0.01 * rng.standard_normal(50)  # slope 3 lies beyond the bound 2.5
    params = [FitParameter("slope", 0.5, 2.5, 1.0), FitParameter("offset", -5.0, 5.0, 0.5)]
    res, u = _fit_analytic(Analytic(params, lambda p: p[0] * t + p[1], y, 0.01))
    assert u.estimate[0] == pytest.approx(2.5)
    assert u.status[0] == "at upper bound" and math.isnan(u.std_error[0])
    assert u.ci_high[0] == 2.5 and u.ci_low[0] < 2.5  # from the bound inwards only
    assert "at upper bound" in u.verdict[0]
    assert u.status[1] == "free" and math.isfinite(u.std_error[1])


@pytest.mark.parametrize("start", [0.0, 0.3])
def test_a_linear_parameter_whose_value_is_near_zero_is_identified(start):
    """y = a t + b with b = 0 in truth, known to about 1e-3: identified, its relative error
    taken against its natural size (max(|b|, |start|), or the bounds' width [-1, 1] when it
    starts at 0), not against |b| ~ 1e-4 (which called it not identifiable)."""
    t = np.linspace(0, 1, 100)
    rng = np.random.default_rng(8)
    y = 2.0 * t + 0.0 + 0.005 * rng.standard_normal(t.size)
    params = [FitParameter("a", 0.5, 5.0, 1.0), FitParameter("b", -1.0, 1.0, start)]
    res, u = _fit_analytic(Analytic(params, lambda p: p[0] * t + p[1], y, 0.005))
    assert res.ok and abs(u.estimate[1]) < 3 * u.std_error[1] < 0.01
    assert not u.weak and all(u.identifiable), u.verdict
    natural = start if start else 2.0
    assert u.rel_std_error[1] == pytest.approx(u.std_error[1] / natural, rel=1e-12)
    assert u.verdict[1].startswith("identified")


def test_parameters_that_enter_only_as_a_product_are_named_not_identifiable():
    t = np.linspace(0, 1, 60)
    rng = np.random.default_rng(2)
    y = 6.0 * t + 0.5 * t ** 2 + 0.01 * rng.standard_normal(60)
    params = [FitParameter("k1", 0.5, 10.0, 2.5, "log"), FitParameter("k2", 0.5, 10.0, 2.0, "log"),
              FitParameter("q", -5.0, 5.0, 0.3)]
    res, u = _fit_analytic(Analytic(params, lambda p: p[0] * p[1] * t + p[2] * t ** 2, y, 0.01))
    assert res.ok and u.estimate[0] * u.estimate[1] == pytest.approx(6.0, rel=1e-2)
    assert len(u.weak) == 1 and sorted(u.weak[0].members) == [0, 1]
    assert u.weak[0].determined in ("k1 * k2^1", "k2 * k1^1")
    assert not u.identifiable[0] and not u.identifiable[1] and u.identifiable[2]
    assert "trades off against k2" in u.verdict[0] and "only" in u.verdict[0]


def test_multi_start_finds_the_global_minimum_a_single_start_misses():
    """y = sin(w t), t in [0, 2]: from w = 1.2 the fit falls into a local minimum; starts = 8
    over [0.5, 8] find w = 5."""
    t = np.linspace(0, 2, 200)
    rng = np.random.default_rng(5)
    y = np.sin(5.0 * t) + 0.05 * rng.standard_normal(t.size)
    prob = Analytic([FitParameter("w", 0.5, 8.0, 1.2)], lambda p: np.sin(p[0] * t), y, 0.05)
    prob.slots = 3  # starts in parallel threads, as on a pool of workers
    pts = est.start_points(prob.scaling, 8, seed=3)
    assert len(pts) == 8 and pts[0] == pytest.approx(1.0)  # the start first (theta = p/|start|)
    res = est.least_squares_fit(prob, pts, scheme="central", h=1e-6, tolerance=1e-6,
                                max_evaluations=60)
    single = res[0]
    best = min((r for r in res if r.ok), key=lambda r: r.chi2)
    assert abs(prob.scaling.params(single.theta)[0] - 5.0) > 1.0  # a local minimum
    assert prob.scaling.params(best.theta)[0] == pytest.approx(5.0, abs=1e-3)
    assert best.chi2 < 0.1 * single.chi2


def test_fit_progress_counts_evaluations_with_the_cost_and_runs():
    """The fit's bar (h2plant.progress.Progress) in a log: at most a line every 10 s (so only
    the last one here), with the best chi2/dof so far and the FMU runs; finish() closes it at
    the evaluations done (the budget, 40, is an upper bound)."""
    import io

    buf = io.StringIO()
    runs = iter(range(0, 100, 3))
    bar = est.fit_progress(40, dof=100, runs=lambda: next(runs), stream=buf)
    for chi2 in (500.0, 150.0, 200.0, 101.0, 120.0):
        bar.step(chi2)
    bar.finish()
    lines = buf.getvalue().splitlines()
    assert lines[0] == "evaluations: 40 to do"
    assert len(lines) == 2, lines
    assert lines[1].startswith("[5/5] evaluations") and "chi2/dof 1.01, 15 FMU runs" in lines[1]


def test_solver_bias_is_the_gauss_newton_step_in_standard_errors():
    rng = np.random.default_rng(3)
    J = rng.standard_normal((500, 2))
    r = rng.standard_normal(500)
    r -= J @ np.linalg.lstsq(J, r, rcond=None)[0]  # an optimum: J^T r = 0
    sc = est.Scaling.of([FitParameter("a", -1, 1, 0.5), FitParameter("b", -1, 1, 0.5)])
    u = unc_mod.analyse(J, r, np.zeros(2), sc)
    shift = np.array([0.3, -0.1])  # the tight solver's optimum sits here
    r_check = r - J @ shift
    bias = unc_mod.solver_bias(J, r, r_check, u)
    se_th = np.sqrt(np.diag(u.cov_theta))
    np.testing.assert_allclose(bias, shift / se_th, rtol=1e-10)


# -- spec, measurements, fitted.toml --------------------------------------------------------


def _measurement(path, n=201, dt=1e-3, extra=None, time=None):
    t = np.arange(n) * dt if time is None else time
    cols = {"time": t, "z_road_fl": 1e-3 * np.sin(20 * t), "I_valve_1": np.full(n, 1.0),
            "stroke_fl": 0.08 + 0 * t, "p_acc_a": 2e6 + 0 * t}
    cols.update(extra or {})
    path.write_text(",".join(cols) + "\n" + "\n".join(
        ",".join(repr(float(cols[k][i])) for k in cols) for i in range(n)) + "\n")
    return path


SPEC = """
variant = "H2Poster"
measurements = ["m.csv"]
[parameters]
"accumulator.V0" = [4e-4, 1.6e-3]
"ces.area_scale" = { bounds = [0.5, 2.0], scale = "log" }
[outputs]
"stroke_fl" = 5e-4
"p_acc_a" = 1e4
"""


def _spec(tmp_path, body=SPEC):
    p = tmp_path / "s.toml"
    p.write_text(textwrap.dedent(body))
    if not (tmp_path / "m.csv").exists():
        _measurement(tmp_path / "m.csv")
    return p


@pytest.mark.parametrize("change, key, expected", [
    (('"accumulator.V0" = [4e-4, 1.6e-3]', '"accumulator.V0" = [1.6e-3, 4e-4]'),
     "parameters.accumulator.V0", "low < high"),
    (('"accumulator.V0" = [4e-4, 1.6e-3]', '"accumulator.V0" = { bounds = [4e-4, 1.6e-3], '
      'start = 2e-3 }'), "parameters.accumulator.V0.start", "inside the bounds"),
    (('scale = "log"', 'scale = "ln"'), "parameters.ces.area_scale.scale", "'linear', 'log'"),
    (('"p_acc_a" = 1e4', '"p_acc_a" = -1.0'), "outputs.p_acc_a", "noise standard deviation"),
    (('measurements = ["m.csv"]', 'measurements = ["nope.csv"]'), "measurements[0]",
     "an existing file"),
    (('"p_acc_a" = 1e4', '"p_acc_a" = 1e4\n[fit]\nstarts = 0'), "fit.starts",
     "an integer >= 1"),
    (('"p_acc_a" = 1e4', '"p_acc_a" = 1e4\n[fit]\njacobian = "cs"'), "fit.jacobian",
     "'forward', 'central'"),
    (('"p_acc_a" = 1e4', '"p_acc_a" = 1e4\n[solver]\ninputs = "spline"'),
     "solver.inputs", "'linear', 'hold'"),
    (('variant = "H2Poster"', 'variant = "H2Poster"\nseed = 3'), "seed", "no such field"),
])
def test_bad_spec_is_refused_naming_file_key_and_value(tmp_path, change, key, expected):
    from h2plant.identify.spec import load_spec

    body = SPEC.replace(*change)
    assert body != SPEC
    p = _spec(tmp_path, body)
    with pytest.raises(ModelDataError) as err:
        load_spec(p)
    msg = str(err.value)
    assert str(p) in msg and f"'{key}'" in msg and expected in msg, msg


@pytest.mark.parametrize("change, key, expected", [
    (("accumulator.V0", "accumulator.V00"), "parameters.accumulator.V00",
     "a parameter of the FMU H2Poster (similar: accumulator.V0"),
    (("[4e-4, 1.6e-3]", "[4e-4, 0.5]"), "parameters.accumulator.V0",
     "range of accumulator.V0 in H2Poster: [1e-06, 0.1] m3 (0.5 is outside)"),
    (('"stroke_fl" = 5e-4', '"stroke_fll" = 5e-4'), "outputs.stroke_fll",
     "an output of the FMU H2Poster (similar: stroke_fl"),
    (('[outputs]', '[hold]\n"ces.area_scale" = 1.0\n[outputs]'), "hold.ces.area_scale",
     "not fitted"),
    (('[outputs]', '[hold]\n"oil.density" = 100.0\n[outputs]'), "hold.oil.density",
     "range of oil.density"),
    (('"p_acc_a" = 1e4', '"p_acc_a" = 1e4\n[solver]\nrtol = 0.5'), "solver.rtol",
     "range of the FMU parameter rtol"),
])
def test_spec_checked_against_the_fmu(tmp_path, built_fmus, change, key, expected):
    from fmpy import read_model_description

    from h2plant.identify.spec import check_fmu, load_spec

    body = SPEC.replace(*change)
    p = _spec(tmp_path, body)
    md = read_model_description(str(built_fmus["H2Poster"]))
    with pytest.raises(ModelDataError) as err:
        check_fmu(load_spec(p), md)
    msg = str(err.value)
    assert f"'{key}'" in msg and expected in msg, msg


@pytest.mark.parametrize("kind, field, expected", [
    ("unknown", "column 6", "(similar: stroke_fl"),
    ("time", "column time, data row 4", "strictly increasing"),
    ("nan", "column p_acc_a, data row 3", "a finite number"),
    ("step", "column time, data row 4", "whole multiple"),
    ("range", "column I_valve_1, data row 1", "range of input I_valve_1"),
    ("text", "column stroke_fl, data row 2", "a number"),
])
def test_bad_measurement_is_refused_naming_file_column_and_row(tmp_path, built_fmus, kind, field,
                                                               expected):
    from fmpy import read_model_description

    from h2plant.identify.data import communication_grid, load_measurement

    md = read_model_description(str(built_fmus["H2Poster"]))
    p = tmp_path / "m.csv"
    n = 6
    if kind == "unknown":
        _measurement(p, n, extra={"stroke_fll": np.zeros(n)})
    elif kind == "time":
        _measurement(p, n, time=np.array([0, 1, 2, 2, 3, 4]) * 1e-3)
    elif kind == "nan":
        _measurement(p, n, extra={"p_acc_a": np.array([2e6, 2e6, np.nan, 2e6, 2e6, 2e6])})
    elif kind == "step":
        _measurement(p, n, time=np.array([0, 1, 2, 3.5, 4.5, 5.5]) * 1e-3)
    elif kind == "range":
        _measurement(p, n, extra={"I_valve_1": np.full(n, 5.0)})
    else:
        _measurement(p, n)
        lines = p.read_text().splitlines()
        cells = lines[2].split(",")
        cells[3] = "abc"
        lines[2] = ",".join(cells)
        p.write_text("\n".join(lines) + "\n")
    with pytest.raises(ModelDataError) as err:
        m = load_measurement(p, md, {"stroke_fl": 5e-4, "p_acc_a": 1e4})
        communication_grid(m, None)
    msg = str(err.value)
    assert str(p) in msg and f"'{field}'" in msg and expected in msg, msg


def test_cli_reports_a_bad_spec_in_one_line_with_exit_code_2(tmp_path, built_fmus, capsys):
    from h2plant.cli import main

    p = _spec(tmp_path, SPEC.replace("[4e-4, 1.6e-3]", "[4e-4, 0.5]"))
    out = tmp_path / "out"
    code = main(["identify", str(p), "--out", str(out), "--fmu-dir",
                 str(built_fmus["H2Poster"].parent)])
    # (lines before it, if any, are the FMU check's: a stale FMU is rebuilt first)
    err = [ln for ln in capsys.readouterr().err.strip().splitlines() if "error" in ln]
    assert code == 2 and len(err) == 1 and err[0].startswith("h2plant identify: error: ")
    assert "accumulator.V0" in err[0] and "0.5 is outside" in err[0]
    assert not out.exists()  # refused before anything was made


def test_help_states_the_exit_rule_and_that_the_data_must_exist_first(capsys):
    from h2plant.cli import main

    with pytest.raises(SystemExit):
        main(["identify", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "exit status: 0 = the command did its job" in text and "2 = usage error" in text
    assert "The measurement files a spec lists (relative to the spec) must exist first" in text
    assert "python examples/identify_poster.py --out results/identify_poster" in text


def test_a_run_time_failure_is_exit_1_with_a_report_and_a_bug_keeps_its_traceback(
        tmp_path, built_fmus, monkeypatch, capsys):
    from h2plant.cli import RunError, main
    from h2plant.identify import driver

    p = _spec(tmp_path)

    def failing(*a, **k):
        raise RunError("worker processes died 4 times; giving up")

    monkeypatch.setattr(driver, "run_fit", failing)
    out = tmp_path / "out"
    args = ["identify", str(p), "--out", str(out), "--fmu-dir",
            str(built_fmus["H2Poster"].parent)]
    assert main(args) == 1
    assert "run failed: worker processes died" in capsys.readouterr().err
    assert "worker processes died 4 times" in (out / "report.md").read_text()

    def buggy(*a, **k):
        raise RuntimeError("a bug")

    monkeypatch.setattr(driver, "run_fit", buggy)
    with pytest.raises(RuntimeError, match="a bug"):
        main(args[:3] + [str(tmp_path / "out2")] + args[4:])


def test_fitted_toml_round_trips_with_its_header(tmp_path):
    from h2plant.identify.fitted import write_fitted
    from h2plant.paramfile import load_params

    vals = {"accumulator.V0": 8.9245123456789e-4, "front.spring_rate": 47512.25,
            "gravity": 9.81}
    p = write_fitted(tmp_path / "fitted.toml", vals, header=["written by a test"],
                     comments={"gravity": "+- 1 %"}, held={"ces.time_constant": 0.012})
    text = p.read_text()
    assert text.startswith("# written by a test\n") and '"accumulator.V0" = ' in text
    # read as every command's --params FILE reads it: the same floats
    assert load_params(p) == {**vals, "ces.time_constant": 0.012}
    p.write_text('"a.b" = "x"\n')
    with pytest.raises(ModelDataError, match="a number in SI units"):
        load_params(p)


def test_params_file_gives_starts_and_held_values(tmp_path, built_fmus):
    """--params FILE: values of fitted parameters become starts (unless the spec has one),
    the others are held, and the spec's [hold] wins over the file."""
    from fmpy import read_model_description

    from h2plant.identify.fitted import write_fitted
    from h2plant.identify.spec import check_fmu, load_spec
    from h2plant.paramfile import load_params as read_params

    body = SPEC.replace('"accumulator.V0" = [4e-4, 1.6e-3]',
                        '"accumulator.V0" = { bounds = [4e-4, 1.6e-3], start = 5e-4 }')
    body += '[hold]\n"oil.density" = 870.0\n'
    p = _spec(tmp_path, body)
    f = write_fitted(tmp_path / "fitted.toml", {"accumulator.V0": 9e-4, "ces.area_scale": 1.2},
                     held={"oil.density": 850.0, "front.spring_rate": 48000.0})
    md = read_model_description(str(built_fmus["H2Poster"]))
    spec = check_fmu(load_spec(p), md, read_params(f), held_source=str(f))
    starts = {q.name: q.start for q in spec.parameters}
    assert starts == {"accumulator.V0": 5e-4, "ces.area_scale": 1.2}
    assert spec.hold == {"oil.density": 870.0, "front.spring_rate": 48000.0}
    bad = write_fitted(tmp_path / "bad.toml", {"ces.area_scale": 3.0})  # outside the bounds
    with pytest.raises(ModelDataError, match=r"bad\.toml: field 'ces\.area_scale' = 3\.0"):
        check_fmu(load_spec(p), md, read_params(bad), held_source=str(bad))


def test_parquet_and_csv_measurements_read_the_same(tmp_path, built_fmus):
    from fmpy import read_model_description

    from h2plant.identify.data import load_measurement, write_measurement

    md = read_model_description(str(built_fmus["H2Poster"]))
    t = np.arange(50) * 2e-3
    cols = {"z_road_fl": 1e-3 * np.sin(30 * t), "p_acc_a": 2e6 + 1e3 * np.cos(t),
            "roll": 0 * t}
    a = load_measurement(write_measurement(tmp_path / "m.csv", t, cols), md, {"p_acc_a": 1e4})
    b = load_measurement(write_measurement(tmp_path / "m.parquet", t, cols), md,
                         {"p_acc_a": 1e4})
    for m in (a, b):
        assert list(m.inputs) == ["z_road_fl"] and list(m.outputs) == ["p_acc_a"]
        assert m.unused == ("roll",)  # an output column not in [outputs]: not fitted
    np.testing.assert_allclose(a.outputs["p_acc_a"], b.outputs["p_acc_a"], rtol=1e-9)
    np.testing.assert_array_equal(b.time, t)


def test_a_measurement_file_without_data_rows_says_so(tmp_path, built_fmus):
    from fmpy import read_model_description

    from h2plant.identify.data import load_measurement, write_measurement

    md = read_model_description(str(built_fmus["H2Poster"]))
    csv_file = tmp_path / "m.csv"
    csv_file.write_text("time,z_road_fl,p_acc_a\n# a comment, no samples\n")
    pq_file = write_measurement(tmp_path / "m.parquet", np.zeros(0),
                                {"z_road_fl": np.zeros(0), "p_acc_a": np.zeros(0)})
    for f in (csv_file, pq_file):
        with pytest.raises(ValueError) as err:
            load_measurement(f, md, {"p_acc_a": 1e4})
        assert str(err.value).startswith(f"file {f} has no data rows"), str(err.value)


@pytest.mark.parametrize("body, key, expected", [
    ('[hold]\nrtol = 1e-7\n[solver]\nrtol = 1e-6\n', "hold.rtol",
     "the solver setting once: [solver] rtol = 1e-06 sets it too"),
    ('[hold]\nsolver = 5\n[solver]\nmethod = 4\n', "hold.solver", "[solver] method = 4"),
    ('[hold]\nsolver = 4.5\n', "hold.solver", "an integer"),
])
def test_solver_settings_given_twice_or_not_integer_are_refused(tmp_path, built_fmus, body,
                                                                 key, expected):
    from fmpy import read_model_description

    from h2plant.identify.spec import check_fmu, load_spec

    md = read_model_description(str(built_fmus["H2Poster"]))
    p = _spec(tmp_path, SPEC + body)
    with pytest.raises(ModelDataError) as err:
        check_fmu(load_spec(p), md)
    msg = str(err.value)
    assert str(p) in msg and f"'{key}'" in msg and expected in msg, msg


def test_solver_settings_as_held_values_become_the_fits(tmp_path, built_fmus):
    """A [hold] rtol (alone) is the fit's rtol, and the check run's is 100 times tighter; a
    --params file's rtol yields to the spec's (noted), and its `solver` must be an integer."""
    from fmpy import read_model_description

    from h2plant.identify import driver
    from h2plant.identify.spec import check_fmu, load_spec

    md = read_model_description(str(built_fmus["H2Poster"]))
    spec = check_fmu(load_spec(_spec(tmp_path, SPEC + "[hold]\nrtol = 1e-7\nsolver = 4\n")),
                     md)
    assert spec.solver.rtol == 1e-7 and spec.solver.method == 4 and spec.hold == {}
    assert spec.solver.check_rtol == pytest.approx(1e-9)
    assert spec.solver.fmu_values() == {"rtol": 1e-7, "atol": 1e-6, "solver": 4}
    (tmp_path / "s2.toml").write_text(SPEC + "[solver]\nrtol = 1e-5\n")
    f = tmp_path / "p.toml"
    f.write_text('rtol = 1e-7\n"oil.density" = 860.0\n')
    prep = driver.prepare(tmp_path / "s2.toml", built_fmus["H2Poster"], params_file=f)
    assert prep.spec.solver.rtol == 1e-5 and prep.spec.hold == {"oil.density": 860.0}
    assert prep.spec.notes == (f"--params {f}: rtol = 1e-07 is replaced by the spec's rtol = "
                               "1e-05",)
    assert prep.tests[0].start == {"oil.density": 860.0, "rtol": 1e-5, "atol": 1e-6}
    f.write_text("solver = 2.5\n")
    with pytest.raises(ModelDataError, match=r"field 'solver' = 2\.5: expected an integer"):
        driver.prepare(tmp_path / "s2.toml", built_fmus["H2Poster"], params_file=f)


def test_start_values_the_fmu_refuses_are_a_usage_error_before_any_run(tmp_path, built_fmus,
                                                                       capsys):
    """A precharge above the static pressure: the FMU refuses to initialise; a trial
    initialisation finds it before the fit (exit 2, one line naming spec, test and reason)."""
    from h2plant.cli import main

    p = _spec(tmp_path, SPEC + '[hold]\n"accumulator.p0" = 3.0e6\n')
    out = tmp_path / "out"
    code = main(["identify", str(p), "--out", str(out), "--fmu-dir",
                 str(built_fmus["H2Poster"].parent)])
    err = [ln for ln in capsys.readouterr().err.strip().splitlines() if "error" in ln]
    assert code == 2 and len(err) == 1, err
    assert err[0].startswith(f"h2plant identify: error: {p}: test m (m.csv): H2Poster refuses "
                             "to initialise with the fit's start values"), err[0]
    assert "p0" in err[0]  # the FMU's reason
    assert not out.exists()


# -- on the FMU ----------------------------------------------------------------------------


def _write_spec(folder, files, params, *, outputs=NOISE, extra=""):
    lines = ['variant = "H2Poster"', f"measurements = {list(files)!r}".replace("'", '"'),
             "[parameters]"]
    bounds = params if isinstance(params, dict) else {n: BOUNDS[n] for n in params}
    for n, (lo, hi) in bounds.items():
        lines.append(f'"{n}" = [{lo!r}, {hi!r}]')
    lines.append("[outputs]")
    lines += [f'"{k}" = {v!r}' for k, v in outputs.items()]
    p = folder / "spec.toml"
    p.write_text("\n".join(lines) + "\n" + textwrap.dedent(extra))
    return p


@pytest.fixture(scope="module")
def rig_data(tmp_path_factory, built_fmus):
    """A 1 s random 4-poster test (currents 0.3 then 1.6 A) 'measured' on H2Poster at the
    truth TRUTH, rtol 1e-8, with the issue's sensor noise."""
    from h2plant.identify.programme import write_synthetic

    folder = tmp_path_factory.mktemp("rig")
    write_synthetic(folder / "rig.csv", built_fmus["H2Poster"], duration=1.0, noise=NOISE,
                    params=TRUTH, seed=11, currents=(0.3, 1.6), current_period=0.5,
                    ramp=0.1)
    return folder


@pytest.fixture(scope="module")
def fit_run(rig_data, built_fmus):
    """``h2plant identify`` of the four parameters on ``rig_data``: (exit code, stderr, out)."""
    import contextlib
    import io

    from h2plant.cli import main

    spec = _write_spec(rig_data, ["rig.csv"], list(TRUTH),
                       extra="[fit]\nsuggest_tests = false\n")
    out = rig_data / "fit"
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        code = main(["identify", str(spec), "--out", str(out), "--workers", "2", "--fmu-dir",
                     str(built_fmus["H2Poster"].parent)])
    return code, err.getvalue(), out


def test_fit_recovers_four_parameters_within_their_intervals(fit_run):
    """Three hydraulic parameters and one mechanical, each started 3-6 % off the truth (the
    FMU defaults), recovered to within three standard errors, the 95 % interval holding the
    truth; chi2/dof within the noise band; the solver check small; every output written."""
    import csv

    from h2plant.paramfile import load_params

    code, err, out = fit_run
    assert code == 0, err
    assert "evaluations: " in err and " FMU runs" in err  # the progress bar
    with open(out / "estimates.csv") as fh:
        rows = {r["parameter"]: r for r in csv.DictReader(fh)}
    assert list(rows) == list(TRUTH)
    assert list(next(iter(rows.values())))[:5] == ["parameter", "estimate", "std_error",
                                                   "ci_low", "ci_high"]
    defaults = {"accumulator.V0": 8.5e-4, "chamber_line.bore": 0.016, "ces.area_scale": 1.0,
                "front.spring_rate": 5e4}
    for n, truth in TRUTH.items():
        e, se = float(rows[n]["estimate"]), float(rows[n]["std_error"])
        assert abs(e - truth) < 3 * se, (n, e, truth, se)
        assert se < 0.25 * abs(defaults[n] - truth)  # the start lies far outside
        assert float(rows[n]["ci_low"]) <= truth <= float(rows[n]["ci_high"]), n
        assert 1e-4 < se / e < 0.02  # the 0.03-0.12 % is for 16 s; 1 s is ~4x wider
        assert rows[n]["verdict"].startswith("identified")
    fitted = load_params(out / "fitted.toml")
    assert fitted == {n: float(rows[n]["estimate"]) for n in TRUTH}
    report = (out / "report.md").read_text()
    for section in ("## Result", "## Estimates", "## Residuals against the noise",
                    "## Correlation", "## Identifiability", "## Solver settings", "## Cost"):
        assert section in report
    s2 = float(report.split("chi2/dof = ")[1].split("*")[0])
    n_res = 1001 * len(NOISE)
    assert abs(s2 - 1) < 3 * math.sqrt(2 / n_res)
    bias = float(report.split("Largest solver bias: ")[1].split(" ")[0])
    assert bias < 0.5  # rtol 1e-6 against 1e-8: within half a standard error
    for f in ("correlation.png", "fit_rig.png", "residual_spectra.png", "traces/rig.csv",
              "correlation.csv", "identifiability.csv"):
        assert (out / f).is_file(), f


SEEDS = 8


def test_interval_coverage_over_noise_seeds_on_the_fmu(rig_data, built_fmus):
    """Real refits of the same 0.5 s programme with 8 noise seeds (two parameters, both
    intervals per seed): the errors over the standard errors (z) have mean 0 and spread 1
    within their sampling tolerance, and the 95 % intervals hold the truth in at least 13 of
    16 cases (the rate over many seeds and four parameters: benchmarks/RESULTS_identify.md)."""
    from fmpy import read_model_description

    from h2plant.identify.data import Measurement
    from h2plant.identify.programme import poster_programme, synthesize
    from h2plant.identify.runs import Runner, make_test
    from h2plant.sweep.runs import FmuBlob

    fmu = built_fmus["H2Poster"]
    read_model_description(str(fmu))
    names = ["chamber_line.bore", "ces.area_scale"]
    truth = np.array([TRUTH[n] for n in names])
    t, inputs = poster_programme(0.5, 1e-3, seed=5, currents=(0.6,), ramp=0.1)
    outs = {"p_acc_a": 1e4, "p_acc_b": 1e4, "az_corner_fl": 0.1, "stroke_fl": 5e-4}
    clean = synthesize(fmu, t, inputs, outs, {n: TRUTH[n] for n in names}, seed=0)["_truth"]
    params = [FitParameter(n, *BOUNDS[n], start=float(v) * 1.02, scale="log")
              for n, v in zip(names, truth)]
    sc = est.Scaling.of(params)
    base = Measurement(rig_data / "c.csv", "c", t, inputs, dict(clean))
    test = make_test(base, None, list(outs), {"rtol": 1e-6, "atol": 1e-6}, "linear")
    rng = np.random.default_rng(123)
    hits = 0
    z = []
    with Runner(FmuBlob.read("H2Poster", fmu), [test], workers=2) as runner:
        for _ in range(SEEDS):
            noisy = {o: clean[o] + s * rng.standard_normal(t.size) for o, s in outs.items()}
            m = Measurement(base.file, "c", t, inputs, noisy)
            prob = est.FmuProblem(sc, runner, [m], outs)
            (res,) = est.least_squares_fit(prob, [sc.theta(sc.start)], scheme="forward",
                                           h=1e-3, tolerance=0.01, max_evaluations=30)
            assert res.ok, res.message
            jac = est.fd_jacobian(prob, res.theta, 1e-2, "central")
            r = prob.evaluate([res.theta])[0].r
            u = unc_mod.analyse(jac.J, r, res.theta, sc,
                                est.active_bounds(res.theta, *sc.bounds, jac.J, r))
            hits += int(np.sum((u.ci_low <= truth) & (truth <= u.ci_high)))
            z.append((u.estimate - truth) / u.std_error)
    z = np.array(z)
    # the errors in standard errors are N(0, 1): over 2 x 8 draws (the two of a seed
    # correlated, |rho| <= 0.5 here) the mean is 0 +- 0.31 and the std 1 +- 0.19 at one
    # sigma; the tolerances are about 3 sigma. Too small intervals (std of z well above 1) or
    # a bias of the fit (mean off 0) fail.
    assert abs(z.mean()) < 0.9, z
    assert 0.45 < z.std(ddof=1) < 1.6, z
    assert hits >= 13, (hits, z)  # 95 % of 16: 15.2 expected, P(<= 12) < 1 %


def test_accumulator_volume_and_precharge_are_reported_not_identifiable(rig_data, built_fmus):
    """Above its precharge the gas acts only through p0 V0^gamma: --design names the pair,
    gives the product that is determined and keeps the bore identified."""
    import csv

    from h2plant.cli import main

    bounds = {"accumulator.V0": (4e-4, 1.6e-3), "accumulator.p0": (0.6e6, 1.8e6),
              "chamber_line.bore": (0.010, 0.025)}
    spec = _write_spec(rig_data, ["rig.csv"], bounds, extra="[fit]\nsuggest_tests = false\n")
    out = rig_data / "design"
    assert main(["identify", "--design", str(spec), "--out", str(out), "--workers", "2",
                 "--fmu-dir", str(built_fmus["H2Poster"].parent), "--no-figures"]) == 0
    with open(out / "design.csv") as fh:
        rows = {r["parameter"]: r for r in csv.DictReader(fh)}
    for n in ("accumulator.V0", "accumulator.p0"):
        assert rows[n]["verdict"].startswith("not identifiable: trades off against")
    assert "accumulator.p0" in rows["accumulator.V0"]["verdict"]
    assert rows["chamber_line.bore"]["verdict"].startswith("identified")
    import re

    md = (out / "design.md").read_text()
    m = re.search(r"accumulator\.p0 \* accumulator\.V0\^([0-9.]+)", md)
    if m:
        expo = float(m.group(1))
    else:  # written the other way round: V0 p0^(1/gamma)
        m = re.search(r"accumulator\.V0 \* accumulator\.p0\^([0-9.]+)", md)
        expo = 1.0 / float(m.group(1))
    assert expo == pytest.approx(1.4, rel=0.05)  # p0 V0^gamma, gamma = 1.4


def test_design_predicts_the_fit_standard_errors(rig_data, built_fmus, fit_run):
    """The expected standard errors of --design at the truth, for the inputs of the test the
    fit used, agree with the fit's own (which scale by s = sqrt(chi2/dof) ~ 1)."""
    import csv

    from h2plant.cli import main

    spec = _write_spec(rig_data, ["rig.csv"], list(TRUTH),
                       extra="[fit]\nsuggest_tests = false\n")
    text = spec.read_text()
    for n, v in TRUTH.items():  # evaluate the design at the truth
        lo, hi = BOUNDS[n]
        text = text.replace(f'"{n}" = [{lo!r}, {hi!r}]',
                            f'"{n}" = {{ bounds = [{lo!r}, {hi!r}], start = {v!r} }}')
    spec.write_text(text)
    out = rig_data / "design4"
    assert main(["identify", "--design", str(spec), "--out", str(out), "--workers", "2",
                 "--fmu-dir", str(built_fmus["H2Poster"].parent), "--no-figures"]) == 0
    code, err, fit_out = fit_run
    assert code == 0, err
    fit = fit_out / "estimates.csv"
    with open(out / "design.csv") as fh:
        des = {r["parameter"]: float(r["expected_std_error"]) for r in csv.DictReader(fh)}
    with open(fit) as fh:
        got = {r["parameter"]: float(r["std_error"]) for r in csv.DictReader(fh)}
    for n in TRUTH:
        assert des[n] == pytest.approx(got[n], rel=0.1), n


def test_dask_runs_give_the_local_runs_traces(rig_data, built_fmus):
    from distributed import Client, LocalCluster
    from fmpy import read_model_description

    from h2plant.identify.data import load_measurement
    from h2plant.identify.runs import Runner, make_test
    from h2plant.sweep.runs import FmuBlob

    md = read_model_description(str(built_fmus["H2Poster"]))
    m = load_measurement(rig_data / "rig.csv", md, NOISE)
    test = make_test(m, None, list(m.outputs), {}, "linear")
    blob = FmuBlob.read("H2Poster", built_fmus["H2Poster"])
    jobs = [(0, {"ces.area_scale": 1.0}, None, None), (0, {"ces.area_scale": 1.1}, None, None)]
    with Runner(blob, [test], workers=1) as local:
        a = local.run(jobs)
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                      dashboard_address=None, silence_logs=40) as cluster, Client(cluster) as c:
        with Runner(blob, [test], dask=c) as remote:
            b = remote.run(jobs)
    for x, y in zip(a, b):
        assert x["status"] == y["status"] == "ok"
        np.testing.assert_array_equal(x["y"], y["y"])  # bitwise: same FMU, same inputs
    assert not np.array_equal(a[0]["y"], a[1]["y"])


def test_suggested_sensors_are_confirmed_and_predict_the_design_with_them(rig_data, built_fmus):
    """The front spring rate from the accumulator pressure alone at 1 MPa noise (made
    unidentified by a 1e-6 threshold): every named sensor's sensitivity is confirmed at
    check_rtol to 25 %, and the expected standard error the best one promises is what
    --design gives with that sensor added to [outputs] at the noise the suggestion used. For
    the accumulator's V0/p0 pair, which no output separates (the gas acts through p0 V0^gamma
    only), no sensor is named: what the Jacobian's runs suggested was integration noise."""
    import io

    from h2plant.identify import driver

    fmu = built_fmus["H2Poster"]
    extra = "[fit]\nsuggest_tests = false\nmax_rel_error = 1e-6\n"
    spec = _write_spec(rig_data, ["rig.csv"], ["front.spring_rate"],
                       outputs={"p_acc_a": 1e6}, extra=extra)
    log = io.StringIO()
    an = driver.run_design(driver.prepare(spec, fmu, design=True), workers=2,
                           stream=log).analysis
    assert len(an.unc.weak) == 1
    named = an.sensors[0]
    assert named, (an.sensor_checks, log.getvalue())
    assert all(an.sensor_checks[0][n] <= driver.CONFIRM_RTOL for n, *_ in named)
    name, rel, sd_text, assumed = named[0]
    assert rel < 0.5 * an.unc.rel_std_error[0]  # it adds real information
    sd = float(sd_text.split()[0])
    spec2 = _write_spec(rig_data, ["rig.csv"], ["front.spring_rate"],
                        outputs={"p_acc_a": 1e6, name: sd}, extra=extra)
    an2 = driver.run_design(driver.prepare(spec2, fmu, design=True), workers=2,
                            stream=io.StringIO()).analysis
    assert an2.unc.rel_std_error[0] == pytest.approx(rel, rel=0.03)

    bounds = {"accumulator.V0": (4e-4, 1.6e-3), "accumulator.p0": (0.6e6, 1.8e6)}
    spec3 = _write_spec(rig_data, ["rig.csv"], bounds, extra="[fit]\nsuggest_tests = false\n")
    an3 = driver.run_design(driver.prepare(spec3, fmu, design=True), workers=2,
                            stream=io.StringIO()).analysis
    assert len(an3.unc.weak) == 1 and an3.sensors == [[]], (an3.sensors, an3.sensor_checks)
