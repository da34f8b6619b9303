"""Benchmark of ``h2plant identify``: speed, accuracy and honesty of a 4-parameter fit.

    python benchmarks/identify_benchmark.py [--fmu-dir build/fmu] [--workers 2]
        [--coverage-seeds 16] [--coverage-duration 4] [--skip-casadi] [--skip-dask]
        [--out benchmarks/RESULTS_identify.md] [--no-docs]

What it measures, on synthetic 4-poster data whose truth is known (SPEC section 9: a 16 s random
run of H2Poster at 1 ms, posts 0.5-18 Hz at 4 mm RMS, currents 0.3/0.6/1.0/1.6 A stepped every
4 s; az at the top mounts, strokes, both accumulator pressures; noise 0.1 m/s2, 0.5 mm, 10 kPa;
made at rtol 1e-8; the accumulator gas volume +5 %, the chamber-line bore -3 %, the CES section
scale +6 % and the front spring rate -5 % off their defaults):

1. the fit: ``h2plant identify`` from the FMU defaults on ``--workers`` local processes: wall
   time, FMU runs and evaluations, their share of the time; standard errors against the
   issue's 0.03-0.12 %, the largest correlation against 0.36, the recovery in standard errors,
   chi2/dof, the chi2 rise of a 5 % error in each parameter (issue: 2400-47000);
2. the residual Jacobian at the optimum, by finite differences on the FMU (central and forward,
   at the fit's rtol 1e-6) and by CasADi forward sensitivities of the plant ODE (the FMU's own
   right-hand side, equilibrium and output functions, fixed-step RK4 with 8, 16 and 32 substeps
   per millisecond, compiled), each against a tight reference (central differences at rtol
   1e-9): cost and column errors, and what each does to the standard errors;
3. the solver settings: the linearised bias of the fit's rtol 1e-6 against 1e-8 (what every
   report gives) and of looser settings (rtol 1e-5, 1e-4), checked directly: chi2 along the
   best-determined parameter at 13 points at rtol 1e-6 and 1e-8, the minima of parabolas
   through them (a refit cannot resolve a tenth of a standard error against the cost's
   integration jitter);
4. interval coverage over noise seeds: ``--coverage-seeds`` real fits (from the defaults) of a
   ``--coverage-duration`` s programme, each with its own noise;
5. dask: the same 4 s fit on a LocalCluster of ``--workers`` workers against local processes.

Writes ``--out`` (machine, load, date, commit, command) and, unless ``--no-docs``, the
generated block of docs/identify.md. Times on a shared machine vary: counts are given beside.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

CORNERS = ("fl", "fr", "rl", "rr")
NOISE = {**{f"az_corner_{c}": 0.1 for c in CORNERS}, **{f"stroke_{c}": 5e-4 for c in CORNERS},
         "p_acc_a": 1e4, "p_acc_b": 1e4}
# the truth: each fitted parameter off the FMU's default (its start value, read from the FMU in
# main() so that the benchmark follows the model data) by these factors
OFFSETS = {"accumulator.V0": 1.05, "chamber_line.bore": 0.97, "ces.area_scale": 1.06,
           "front.spring_rate": 0.95}
# bounds of the fit, as factors of the default (log scale where the parameter is a size)
BOUNDS = {"accumulator.V0": (0.5, 2.0, "log"), "chamber_line.bore": (0.6, 1.6, "log"),
          "ces.area_scale": (0.5, 2.0, "log"), "front.spring_rate": (0.6, 1.6, None)}
DEFAULTS: dict[str, float] = {}  # filled by fmu_defaults() from the FMU
TRUTH: dict[str, float] = {}
SPEC = """title = "benchmark: 4 parameters from a 16 s random 4-poster run"
variant = "H2Poster"
measurements = {files}
[parameters]
{parameters}
[outputs]
{outputs}
[fit]
starts = 1
jacobian = "forward"
suggest_tests = false
[solver]
rtol = 1e-6
atol = 1e-6
"""
DOC_BEGIN = "<!-- identify-benchmark: begin (written by python benchmarks/identify_benchmark.py; do not edit) -->"
DOC_END = "<!-- identify-benchmark: end -->"


def _cpu() -> str:
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def _load() -> str:
    a, b, c = os.getloadavg()
    return f"{a:.2f} / {b:.2f} / {c:.2f}"


def _commit() -> str:
    try:
        return subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
                              capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def _say(msg):
    print(f"[{time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def fmu_defaults(fmu: Path) -> None:
    """DEFAULTS from the FMU's start values and TRUTH = DEFAULTS x OFFSETS."""
    from fmpy import read_model_description

    start = {v.name: v.start for v in read_model_description(str(fmu)).modelVariables}
    missing = [n for n in OFFSETS if n not in start]
    if missing:
        raise SystemExit(f"identify_benchmark: {fmu} has no parameter {missing}")
    DEFAULTS.update({n: float(start[n]) for n in OFFSETS})
    TRUTH.update({n: DEFAULTS[n] * f for n, f in OFFSETS.items()})


def _write_spec(folder: Path, files, name="spec.toml", extra="") -> Path:
    outs = "\n".join(f'"{k}" = {v!r}' for k, v in NOISE.items())
    pars = []
    for n, (lo, hi, scale) in BOUNDS.items():
        b = f"[{DEFAULTS[n] * lo:.6g}, {DEFAULTS[n] * hi:.6g}]"
        pars.append(f'"{n}" = ' + (f'{{ bounds = {b}, scale = "{scale}" }}' if scale else b))
    p = folder / name
    p.write_text(SPEC.format(files=json.dumps(list(files)), outputs=outs,
                             parameters="\n".join(pars)) + extra)
    return p


def _estimates(folder: Path) -> dict:
    import csv

    with open(folder / "estimates.csv") as fh:
        return {r["parameter"]: r for r in csv.DictReader(fh)}


def _problem(prep, runner):
    from h2plant.identify.estimator import FmuProblem

    return FmuProblem(prep.scaling, runner, prep.measurements, prep.spec.outputs)


# -- 2: CasADi forward sensitivities ----------------------------------------------------------


def casadi_jacobian(prep, theta, substeps: int):
    """d r / d theta of the one test in ``prep`` by forward sensitivities of the plant ODE:
    fixed-step RK4 (``substeps`` per communication step) on ``[x; dx/dtheta]``, the inputs
    linear over each step as the FMU sees them, from the equilibrium ``init`` and its
    derivative; outputs by the plant's ``out`` function. Returns (J, seconds)."""
    import casadi as ca

    from h2plant.jit import compiled
    from h2plant.plant import variant
    from h2plant.reference import parameter_vector

    spec = variant(prep.spec.variant).spec
    sc = prep.scaling
    p_fit = sc.params(theta)
    pn = [v.name for v in spec.params]
    values = {**prep.spec.hold, **dict(zip(sc.names, p_fit))}
    pv = parameter_vector(spec, values)
    sel = [pn.index(n) for n in sc.names]
    k = len(sel)
    dpdth = sc.dp_dtheta(theta)
    E = np.zeros((spec.np, k))
    for j, i in enumerate(sel):
        E[i, j] = dpdth[j]  # d p / d theta
    x = ca.MX.sym("x", spec.nx)
    S = ca.MX.sym("S", spec.nx, k)
    u = ca.MX.sym("u", spec.nu)
    p = ca.MX.sym("p", spec.np)
    f = spec.ode(x, u, p)
    aug = compiled(ca.Function("ident_sens_aug", [x, S, u, p],
                               [f, ca.jtimes(f, ca.vertcat(x, p), ca.vertcat(S, ca.DM(E)))],
                               ["x", "S", "u", "p"], ["f", "dS"]), jacobian=False)
    test = prep.tests[0]
    dt = float(test.t[1] - test.t[0])
    in_names = [v.name for v in spec.inputs]
    defaults = np.array([v.start for v in spec.inputs], float)
    U = np.tile(defaults[:, None], (1, test.t.size))
    for j, n in enumerate(test.input_names):
        U[in_names.index(n)] = test.u[:, j]
    X = ca.MX.sym("X", spec.nx)
    SS = ca.MX.sym("SS", spec.nx, k)
    U0 = ca.MX.sym("U0", spec.nu)
    U1 = ca.MX.sym("U1", spec.nu)
    P = ca.MX.sym("P", spec.np)
    h = dt / substeps
    xx, ss = X, SS
    for m in range(substeps):
        def uu(tau):
            return U0 + (U1 - U0) * (tau / dt)

        t0 = m * h
        k1x, k1s = aug(xx, ss, uu(t0), P)
        k2x, k2s = aug(xx + h / 2 * k1x, ss + h / 2 * k1s, uu(t0 + h / 2), P)
        k3x, k3s = aug(xx + h / 2 * k2x, ss + h / 2 * k2s, uu(t0 + h / 2), P)
        k4x, k4s = aug(xx + h * k3x, ss + h * k3s, uu(t0 + h), P)
        xx = xx + h / 6 * (k1x + 2 * k2x + 2 * k3x + k4x)
        ss = ss + h / 6 * (k1s + 2 * k2s + 2 * k3s + k4s)
    step = ca.Function("step", [ca.vertcat(X, ca.vec(SS)), U0, U1, P],
                       [ca.vertcat(xx, ca.vec(ss))])
    N = test.t.size - 1
    F = step.mapaccum("F", N)
    uu_ = ca.MX.sym("uu", spec.nu)
    pp = ca.MX.sym("pp", spec.np)
    x0, ref, _ = spec.init(uu_, pp)
    initf = ca.Function("initf", [uu_, pp], [x0, ref, ca.jacobian(x0, pp) @ ca.DM(E),
                                            ca.jacobian(ref, pp) @ ca.DM(E)])
    on = [v.name for v in spec.outputs]
    names = [b.output for b in _problem(prep, None).blocks]
    oi = [on.index(o) for o in dict.fromkeys(names)]
    R = ca.MX.sym("R", spec.nref)
    dR = ca.MX.sym("dR", spec.nref, k)
    y = spec.out(x, u, p, R)
    dy = ca.jtimes(y, ca.vertcat(x, p, R), ca.vertcat(S, ca.DM(E), dR))
    outf = ca.Function("outf", [ca.vertcat(x, ca.vec(S)), u, p, R, dR], [dy[oi, :]])
    tic = time.perf_counter()
    x0v, refv, dx0, dref = initf(U[:, 0], pv)
    z0 = np.concatenate([np.asarray(x0v).ravel(), np.asarray(dx0).ravel(order="F")])
    Z = np.asarray(F(z0, U[:, :-1], U[:, 1:], np.tile(pv[:, None], (1, N))))
    Z = np.column_stack([z0, Z])
    DY = outf.map(N + 1)(Z, U, np.tile(pv[:, None], (1, N + 1)),
                        np.tile(np.asarray(refv), (1, N + 1)),
                        ca.repmat(dref, 1, N + 1))
    DY = np.asarray(DY).reshape(len(oi), k, N + 1, order="F")
    seconds = time.perf_counter() - tic
    uniq = list(dict.fromkeys(names))
    blocks = []
    for b in _problem(prep, None).blocks:
        blocks.append(DY[uniq.index(b.output)][:, test.index].T / b.sigma)
    return np.vstack(blocks), seconds


# -- the benchmark -----------------------------------------------------------------------------


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--fmu-dir", type=Path, default=None)
    ap.add_argument("--work", type=Path, default=ROOT / "build" / "identify_benchmark",
                    help="scratch folder for data and fits")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--duration", type=float, default=16.0, help="the main test [s]")
    ap.add_argument("--coverage-seeds", type=int, default=16)
    ap.add_argument("--coverage-duration", type=float, default=4.0)
    ap.add_argument("--skip-casadi", action="store_true")
    ap.add_argument("--casadi-substeps", type=int, nargs="+", default=[8, 16, 32],
                    help="RK4 substeps per 1 ms sample for the CasADi sensitivities (default "
                    "8 16 32: on the calibrated plant 4 per ms diverges, a fast real mode near "
                    "-23000 1/s puts RK4's stability limit at 0.12 ms, benchmarks/"
                    "RESULTS_spectrum.md)")
    ap.add_argument("--skip-dask", action="store_true")
    ap.add_argument("--skip-refit", action="store_true", help="skip the chi2 line scans")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "RESULTS_identify.md")
    ap.add_argument("--no-docs", action="store_true")
    args = ap.parse_args(argv)

    from h2plant.cli import main as h2plant
    from h2plant.identify import driver
    from h2plant.identify import estimator as est
    from h2plant.identify import uncertainty as unc_mod
    from h2plant.identify.programme import write_synthetic
    from h2plant.identify.runs import Runner
    from h2plant.scenarios.runner import ensure_fmus, fmu_dir
    from h2plant.sweep.runs import FmuBlob

    t_start = time.perf_counter()
    load0 = _load()
    started = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    folder = fmu_dir(args.fmu_dir)
    fmu = ensure_fmus(["H2Poster"], folder)["H2Poster"]
    fmu_defaults(fmu)
    work = args.work
    work.mkdir(parents=True, exist_ok=True)
    R: dict = {"command": "python benchmarks/identify_benchmark.py " + " ".join(
        sys.argv[1:] if argv is None else argv), "started": started, "load_start": load0,
        "commit": _commit(), "machine": f"{_cpu()}, {os.cpu_count()} logical CPUs, "
        f"{platform.system()} {platform.release()}, Python {platform.python_version()}",
        "workers": args.workers, "duration": args.duration}

    # -- 1. the main fit ---------------------------------------------------------------------
    data = work / "data"
    main_csv = data / "poster_16s.csv"
    _say(f"synthetic {args.duration:g} s test at the truth (rtol 1e-8)")
    write_synthetic(main_csv, fmu, duration=args.duration, noise=NOISE, params=TRUTH, seed=2005)
    spec = _write_spec(work, [str(main_csv)])
    fit = work / "fit"
    _say("fit: h2plant identify " + str(spec))
    tic = time.perf_counter()
    code = h2plant(["identify", str(spec), "--out", str(fit), "--workers", str(args.workers),
                    "--fmu-dir", str(folder), "--no-figures"])
    R["fit_wall"] = time.perf_counter() - tic
    R["fit_exit"] = code
    est_rows = _estimates(fit)
    report = (fit / "report.md").read_text()
    R["fit_report_cost"] = report.split("## Cost\n\n")[1].split("\n\n")[0]
    R["fit_result"] = report.split("## Result\n\n")[1].split("\n\n")[0]
    names = list(TRUTH)
    R["estimates"] = {n: {"truth": TRUTH[n], "start": DEFAULTS[n],
                          "estimate": float(est_rows[n]["estimate"]),
                          "std_error": float(est_rows[n]["std_error"]),
                          "ci": [float(est_rows[n]["ci_low"]), float(est_rows[n]["ci_high"])]}
                      for n in names}
    for n in names:
        e = R["estimates"][n]
        e["rel_se"] = e["std_error"] / e["estimate"]
        e["z"] = (e["estimate"] - e["truth"]) / e["std_error"]
        e["covers"] = e["ci"][0] <= e["truth"] <= e["ci"][1]
    import csv

    with open(fit / "correlation.csv") as fh:
        rows = list(csv.reader(fh))[1:]
    C = np.array([[float(x) for x in r[1:]] for r in rows])
    off = np.abs(C - np.eye(len(C)))
    i, j = np.unravel_index(np.argmax(off), off.shape)
    R["max_corr"] = [float(C[i, j]), names[i], names[j]]
    R["corr"] = C.tolist()

    # the analysis objects at the optimum, again (the fit's own are not kept on disk)
    prep = driver.prepare(spec, fmu)
    theta = prep.scaling.theta([R["estimates"][n]["estimate"] for n in names])
    blob = FmuBlob.read("H2Poster", fmu)
    with Runner(blob, prep.tests, workers=args.workers) as runner:
        prob = _problem(prep, runner)
        # chi2 rise of a 5 % error in each parameter
        base = prob.evaluate([theta])[0]
        chi0 = float(base.r @ base.r)
        pts = []
        for k in range(len(names)):
            p = prep.scaling.params(theta)
            p[k] *= 1.05
            pts.append(prep.scaling.theta(p))
        rise = [float(e.r @ e.r) - chi0 for e in prob.evaluate(pts)]
        R["chi2_rise_5pct"] = dict(zip(names, rise))
        R["chi2_opt"] = chi0
        # -- 2. Jacobians ------------------------------------------------------------------
        _say("Jacobians: FD central/forward at rtol 1e-6, reference central at 1e-9")
        jac = {}
        n0, s0 = runner.runs, runner.run_seconds
        tic = time.perf_counter()
        jc = est.fd_jacobian(prob, theta, 1e-2, "central")
        jac["FD central, h = 1e-2, rtol 1e-6"] = (jc.J, time.perf_counter() - tic,
                                                  runner.runs - n0, runner.run_seconds - s0)
        # the analysis's own: central at 1e-2, steps cut where nonlinear (needs the noise)
        n0, s0 = runner.runs, runner.run_seconds
        tic = time.perf_counter()
        e8 = prob.evaluate([theta], overrides={"rtol": 1e-8, "atol": 1e-8})[0]
        nd = float(np.linalg.norm(e8.r - base.r))
        ja = est.fd_jacobian(prob, theta, 1e-2, "central")
        est.refine_central(prob, ja, theta, base.r, nd)
        jac["FD central, adaptive steps (" + ", ".join(f"{h:g}" for h in ja.steps)
            + "), rtol 1e-6: the analysis at the optimum"] = (
            ja.J, time.perf_counter() - tic, runner.runs - n0, runner.run_seconds - s0)
        n0, s0 = runner.runs, runner.run_seconds
        tic = time.perf_counter()
        jf = est.fd_jacobian(prob, theta, 1e-3, "forward", base.r)
        jac["FD forward, h = 1e-3, rtol 1e-6 (the fit's iterations)"] = (
            jf.J, time.perf_counter() - tic, runner.runs - n0, runner.run_seconds - s0)
        tight = {"rtol": 1e-9, "atol": 1e-9}
        n0, s0 = runner.runs, runner.run_seconds
        tic = time.perf_counter()
        pts = []
        for k in range(len(names)):
            for sgn in (1, -1):
                e = theta.copy()
                e[k] += sgn * 1e-3
                pts.append(e)
        evs = prob.evaluate(pts, overrides=tight)
        Jref = np.column_stack([(evs[2 * k].r - evs[2 * k + 1].r) / 2e-3
                                for k in range(len(names))])
        ref_cost = (time.perf_counter() - tic, runner.runs - n0, runner.run_seconds - s0)
        # -- 3. solver settings: linearised bias of several settings -----------------------
        _say("solver settings: runs at rtol 1e-8, 1e-5, 1e-4")
        settings = {"rtol 1e-8": {"rtol": 1e-8, "atol": 1e-8},
                    "rtol 1e-5": {"rtol": 1e-5, "atol": 1e-5},
                    "rtol 1e-4": {"rtol": 1e-4, "atol": 1e-4}}
        n0 = runner.runs
        tic = time.perf_counter()
        chk = prob.evaluate([theta] * len(settings), overrides=list(settings.values()))
        set_wall = time.perf_counter() - tic
        lb, ub = prep.scaling.bounds
        act = est.active_bounds(theta, lb, ub, jc.J, base.r)
        u_fit = unc_mod.analyse(jc.J, base.r, theta, prep.scaling, act)
        R["bias_linear"] = {k: unc_mod.solver_bias(jc.J, base.r, e.r, u_fit, act).tolist()
                            for k, e in zip(settings, chk)}
        R["settings_runs"] = runner.runs - n0
        R["settings_wall"] = set_wall
        # the same 16 s run's wall time at each setting (one run each, this machine)
        R["run_wall"] = {}
        for k, ov in {"rtol 1e-6 (fit)": None, **settings}.items():
            tic = time.perf_counter()
            prob.evaluate([theta], overrides=ov)
            R["run_wall"][k] = time.perf_counter() - tic
    se_ref = np.sqrt(np.diag(unc_mod.analyse(Jref, base.r, theta, prep.scaling).cov_theta))
    R["jacobians"] = {}

    def judge(label, J, wall, nruns, cpu):
        # an explicit integration that went unstable: non-finite or grown far past the reference
        if not np.all(np.isfinite(J)) or np.abs(J).max() > 1e6 * np.abs(Jref).max():
            R["jacobians"][label] = {"wall": wall, "runs": nruns, "cpu": cpu,
                                     "diverged": True}
            return
        u = unc_mod.analyse(J, base.r, theta, prep.scaling)
        col = [float(np.linalg.norm(J[:, k] - Jref[:, k]) / np.linalg.norm(Jref[:, k]))
               for k in range(len(names))]
        se = np.sqrt(np.diag(u.cov_theta))
        R["jacobians"][label] = {"wall": wall, "runs": nruns, "cpu": cpu, "col_err": col,
                                 "se_ratio": (se / se_ref).tolist()}

    for label, (J, wall, nruns, cpu) in jac.items():
        judge(label, J, wall, nruns, cpu)
    R["jacobian_reference"] = {"wall": ref_cost[0], "runs": ref_cost[1], "cpu": ref_cost[2]}
    if not args.skip_casadi:
        from h2plant.plant import variant
        from h2plant.reference import simulate_reference

        _say("CVODES (CasADi, compiled ODE), states only, restarting every 1 ms")
        spec_v = variant("H2Poster").spec
        in_names = [v.name for v in spec_v.inputs]
        test = prep.tests[0]
        u_all = np.tile(np.array([v.start for v in spec_v.inputs], float), (test.t.size, 1))
        for j, n in enumerate(test.input_names):
            u_all[:, in_names.index(n)] = test.u[:, j]
        vals = {**prep.spec.hold, **prep.scaling.as_dict(theta)}
        n1 = int(round(1.0 / (test.t[1] - test.t[0])))
        simulate_reference(spec_v, test.t[:21], u_all[:21], vals, method="cvodes", rtol=1e-6,
                           atol=1e-6, restart="every")  # compiles (cached) before timing
        tic = time.perf_counter()
        simulate_reference(spec_v, test.t[:n1 + 1], u_all[:n1 + 1], vals, method="cvodes",
                           rtol=1e-6, atol=1e-6, restart="every")
        R["cvodes_states_per_s"] = time.perf_counter() - tic
        for m in args.casadi_substeps:
            _say(f"CasADi forward sensitivities, RK4 with {m} substeps per step")
            J, secs = casadi_jacobian(prep, theta, m)
            judge(f"CasADi sensitivities, RK4 {m} substeps per ms (1 core)", J, secs, 0, secs)

    # -- 3b. chi2 along the best-determined parameter at rtol 1e-6 and 1e-8 ----------------
    # (a refit cannot resolve a shift of a tenth of a standard error: the cost's own
    # integration jitter is of that size; a parabola through 13 points averages it out)
    if not args.skip_refit:
        k = int(np.argmin(np.array([R["estimates"][n]["rel_se"] for n in names])))
        se_th = np.sqrt(np.diag(u_fit.cov_theta))
        al = np.linspace(-3.0, 3.0, 13)
        unit = np.zeros(len(names))
        unit[k] = se_th[k]
        scan = {}
        with Runner(blob, prep.tests, workers=args.workers) as runner:
            prob = _problem(prep, runner)
            for label, ov in (("rtol 1e-6", None), ("rtol 1e-8", {"rtol": 1e-8,
                                                                 "atol": 1e-8})):
                _say(f"chi2 along {names[k]} at {label}")
                evs = prob.evaluate([theta + a * unit for a in al], overrides=ov)
                c = np.array([float(e.r @ e.r) for e in evs])
                q = np.polyfit(al, c, 2)
                scan[label] = {"min": float(-q[1] / (2 * q[0])), "curv": float(q[0]),
                               "jitter": float(np.std(c - np.polyval(q, al), ddof=3))}
            R["scan_runs"] = runner.runs
        R["scan"] = {"parameter": names[k], **scan}

    # -- 4. coverage over noise seeds --------------------------------------------------------
    cov = {"seeds": args.coverage_seeds, "duration": args.coverage_duration, "hits": 0,
           "n": 0, "z": [], "s2": [], "runs": 0, "wall": 0.0, "failed": 0}
    if args.coverage_seeds > 0:
        from h2plant.identify.data import write_measurement
        from h2plant.identify.programme import poster_programme, synthesize

        t, inputs = poster_programme(args.coverage_duration, 1e-3, seed=77,
                                     current_period=args.coverage_duration / 4)
        clean = synthesize(fmu, t, inputs, NOISE, TRUTH, seed=0)["_truth"]
        rng = np.random.default_rng(2024)
        truth_v = np.array([TRUTH[n] for n in names])
        for s in range(args.coverage_seeds):
            _say(f"coverage: seed {s + 1} of {args.coverage_seeds}")
            noisy = {o: clean[o] + NOISE[o] * rng.standard_normal(t.size) for o in NOISE}
            f = write_measurement(data / f"cov_{s}.csv", t, {**inputs, **noisy})
            sp = _write_spec(work, [str(f)], f"cov_{s}.toml")
            prep_s = driver.prepare(sp, fmu)
            tic = time.perf_counter()
            out = driver.run_fit(prep_s, workers=args.workers, stream=open(os.devnull, "w"))
            cov["wall"] += time.perf_counter() - tic
            cov["runs"] += sum(out.runs.values())
            if out.analysis is None or not out.converged:
                cov["failed"] += 1
                continue
            u = out.analysis.unc
            cov["hits"] += int(np.sum((u.ci_low <= truth_v) & (truth_v <= u.ci_high)))
            cov["n"] += len(names)
            cov["z"].append(((u.estimate - truth_v) / u.std_error).tolist())
            cov["s2"].append(u.s2)
    R["coverage"] = cov

    # -- 5. dask against local processes -----------------------------------------------------
    if not args.skip_dask:
        short = data / "poster_4s.csv"
        write_synthetic(short, fmu, duration=4.0, noise=NOISE, params=TRUTH, seed=99,
                        current_period=1.0)
        sp = _write_spec(work, [str(short)], "dask.toml")
        for label, dask in (("local processes", None), ("dask LocalCluster", "local")):
            _say(f"4 s fit on {label}")
            prep_d = driver.prepare(sp, fmu)
            tic = time.perf_counter()
            out = driver.run_fit(prep_d, workers=args.workers, dask=dask,
                                 stream=open(os.devnull, "w"))
            R.setdefault("dask", {})[label] = {
                "wall": time.perf_counter() - tic, "runs": sum(out.runs.values()),
                "estimate": out.analysis.unc.estimate.tolist()}
    R["total_wall"] = time.perf_counter() - t_start
    R["load_end"] = _load()
    (work / "results.json").write_text(json.dumps(R, indent=1, default=float))
    text = render(R)
    args.out.write_text(text)
    _say(f"wrote {args.out}")
    if not args.no_docs:
        update_docs(R)
    return 0


def _pct(x):
    return f"{100 * x:.3g} %"


def tables(R) -> list[str]:
    """The numbers docs/identify.md quotes (the same as in the RESULTS file)."""
    names = list(R["estimates"])
    L = []
    e = R["estimates"]
    L += ["| parameter | truth | start | estimate | std error | relative | (est. - truth) "
          "/ std error | 95 % interval holds the truth |", "|---|---|---|---|---|---|---|---|"]
    for n in names:
        x = e[n]
        L.append(f"| `{n}` | {x['truth']:.6g} | {x['start']:.6g} | {x['estimate']:.6g} | "
                 f"{x['std_error']:.3g} | {_pct(x['rel_se'])} | {x['z']:+.2f} | "
                 f"{'yes' if x['covers'] else 'no'} |")
    rels = [e[n]["rel_se"] for n in names]
    mc = R["max_corr"]
    rise = R["chi2_rise_5pct"]
    L += ["", f"- Standard errors {_pct(min(rels))}-{_pct(max(rels))} (issue: 0.03-0.12 %); "
          f"largest |correlation| {abs(mc[0]):.2f} (`{mc[1]}`, `{mc[2]}`; issue: 0.36); a 5 % "
          "error in one parameter raises chi2 by "
          + ", ".join(f"{rise[n]:.0f} (`{n}`)" for n in names) + " (issue: 2400-47000)."]
    L.append(f"- {R['fit_result'].splitlines()[0][2:]}")
    L.append(f"- Cost: {R['fit_report_cost']}")
    L += ["", "Residual Jacobian at the optimum, against central differences at rtol 1e-9 "
          f"(h = 1e-3; {R['jacobian_reference']['runs']} runs, "
          f"{R['jacobian_reference']['cpu']:.0f} s of worker time):", "",
          "| method | wall [s] | FMU runs | CPU [s] | column error (V0, bore, CES, spring) | "
          "std errors / reference |", "|---|---|---|---|---|---|"]
    for label, x in R["jacobians"].items():
        if x.get("diverged"):
            L.append(f"| {label} | {x['wall']:.1f} | {x['runs']} | {x['cpu']:.1f} | "
                     "diverged (non-finite sensitivities) | - |")
            continue
        L.append(f"| {label} | {x['wall']:.1f} | {x['runs']} | {x['cpu']:.1f} | "
                 + ", ".join(_pct(c) for c in x["col_err"]) + " | "
                 + ", ".join(f"{s:.3f}" for s in x["se_ratio"]) + " |")
    if "cvodes_states_per_s" in R:
        L += ["", "CasADi's CVODES on the same ODE (compiled, rtol 1e-6, restarting at every "
              "1 ms input sample), the states alone without sensitivities: "
              f"{R['cvodes_states_per_s']:.1f} s per simulated second (1 core)."]
    L += ["", "Solver settings: the optimum's shift, in standard errors, if the fit ran at "
          "another setting (linearised, from one run per setting):", "",
          "| setting | V0 | bore | CES | spring | one 16 s run [s] |", "|---|---|---|---|---|---|"]
    for k, b in R["bias_linear"].items():
        L.append(f"| {k} | " + " | ".join(f"{v:+.3f}" for v in b)
                 + f" | {R['run_wall'].get(k, float('nan')):.1f} |")
    L.append(f"| rtol 1e-6 (the fit) | 0 | 0 | 0 | 0 | {R['run_wall']['rtol 1e-6 (fit)']:.1f} |")
    if "scan" in R:
        sc = R["scan"]
        a, b = sc["rtol 1e-6"], sc["rtol 1e-8"]
        L += ["", f"Checked directly on the best-determined parameter, `{sc['parameter']}`: "
              "chi2 at 13 points over +-3 standard errors from the optimum, a parabola through "
              f"them ({sc.get('runs', R.get('scan_runs', 0))} runs). Its minimum lies at "
              f"{a['min']:+.3f} standard errors at rtol 1e-6 and {b['min']:+.3f} at 1e-8: the "
              f"fit's tolerance moves the estimate by {b['min'] - a['min']:+.3f} standard "
              "errors (the linearised estimate above: "
              f"{R['bias_linear']['rtol 1e-8'][names.index(sc['parameter'])]:+.3f}). "
              "The cost's integration jitter about the parabola (RMS, chi2 units): "
              f"{a['jitter']:.3f} at 1e-6, {b['jitter']:.3f} at 1e-8 (curvature "
              f"{a['curv']:.3f} and {b['curv']:.3f} per squared standard error)."]
    c = R["coverage"]
    if c["n"]:
        z = np.array(c["z"])
        L += ["", f"Coverage over noise seeds: {c['seeds']} fits from the defaults of one "
              f"{c['duration']:g} s programme, each with its own noise "
              f"({c['failed']} did not converge): the 95 % intervals held the truth in "
              f"{c['hits']} of {c['n']} cases, **{100 * c['hits'] / c['n']:.1f} %** "
              f"(binomial 95 % range for a true 95 %: "
              f"{_binom_range(c['n'])}); (estimate - truth) / std error over all: mean "
              f"{z.mean():+.2f}, standard deviation {z.std(ddof=1):.2f} (1 if the standard "
              f"errors are right); chi2/dof {np.mean(c['s2']):.4f} on average; "
              f"{c['runs']} FMU runs, {c['wall']:.0f} s."]
    if "dask" in R:
        d = R["dask"]
        L += ["", "The same 4 s fit on local processes and on a dask LocalCluster "
              f"({R['workers']} workers each): "
              + "; ".join(f"{k} {v['wall']:.0f} s, {v['runs']} runs" for k, v in d.items())
              + "; estimates equal to "
              + f"{max(abs(a / b - 1) for a, b in zip(*[v['estimate'] for v in d.values()])):.1e}"
              + " relative."]
    return L


def _binom_range(n):
    from scipy.stats import binom

    lo, hi = binom.ppf(0.025, n, 0.95), binom.ppf(0.975, n, 0.95)
    return f"{100 * lo / n:.1f}-{100 * hi / n:.1f} %"


def render(R) -> str:
    L = ["# `h2plant identify` benchmark", "",
         f"- Command: `{R['command']}`",
         f"- Date: {R['started']}; commit {R['commit']}",
         f"- Machine: {R['machine']}; load average at start {R['load_start']}, at the end "
         f"{R['load_end']} (1 / 5 / 15 min); {R['workers']} workers. The machine was shared "
         "with other work when the load is well above 0: times then run long, counts do not.",
         f"- Total {R['total_wall']:.0f} s.", "",
         f"Synthetic {R['duration']:g} s random 4-poster run of H2Poster at 1 ms (posts "
         "0.5-18 Hz, 4 mm RMS; currents 0.3/0.6/1.0/1.6 A stepped every 4 s), az at the top "
         "mounts, strokes and both accumulator pressures at 0.1 m/s2, 0.5 mm, 10 kPa noise, "
         "made at rtol 1e-8; fit at the FMU default rtol 1e-6 from the FMU defaults.", ""]
    L += tables(R)
    return "\n".join(L) + "\n"


def update_docs(R) -> None:
    doc = ROOT / "docs" / "identify.md"
    text = doc.read_text()
    if DOC_BEGIN not in text or DOC_END not in text:
        return
    head, rest = text.split(DOC_BEGIN, 1)
    _, tail = rest.split(DOC_END, 1)
    block = [DOC_BEGIN, "", f"Measured by `{R['command']}` on {R['started']} (commit "
             f"{R['commit']}, load average {R['load_start']} at the start: "
             "benchmarks/RESULTS_identify.md):", ""] + tables(R) + ["", DOC_END]
    doc.write_text(head + "\n".join(block) + tail)


if __name__ == "__main__":
    sys.exit(main())
