"""``h2plant identify SPEC.toml --out DIR``: fit FMU parameters to measured rig data.

Weighted nonlinear least squares with bounds on one or more measurement files (CSV or
Parquet: time, FMU inputs, measured FMU outputs, SI), the residual Jacobian by finite
differences on the FMU in parallel, a multi-start over the bounds if asked, and honest
uncertainty at the optimum: standard errors and 95 % intervals checked against the residuals,
the correlation matrix, an identifiability verdict per parameter with what would identify
the rest, and a check that the FMU solver settings do not bias the estimate. The spec's keys:
docs/identify.md (or the docstring of h2plant.identify.spec).

Writes DIR/estimates.csv, correlation.csv, identifiability.csv, fitted.toml (name = value,
for --params FILE of scenario, control, sweep, paper), report.md, traces/<test>.csv and the
figures (fit_<test>.png, residual_spectra.png, correlation.png).

--design SPEC.toml: the spec's measurement files are planned tests (inputs only); reports the
expected standard errors of the parameters at their starts and the stated noise, before the
rig is booked (DIR/design.md, design.csv).

Exit code 0 when the fit converged and everything was written, 1 when a run failed at run time
or the fit did not converge (what was written is kept, the reason is on stderr and in
report.md), 2 on a bad spec, file or option, or start values the FMU refuses to initialise
with (before any run).
"""

from __future__ import annotations

import argparse
import sys
import textwrap
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from ..cli import exit_status_epilog, positive_int

    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.description = __doc__.split("\n", 1)[1].strip()
    parser.epilog = (
        textwrap.fill(exit_status_epilog(None, check=False) + " A fit that does not converge "
                      "is 1 as well (what it found is written, the reason is in report.md); "
                      "start values the FMU refuses to initialise with are 2 (one trial "
                      "initialisation per test before the fit).", 90)
        + "\n\n"
        "The measurement files a spec lists (relative to the spec) must exist first: to try\n"
        "the command without rig data, make synthetic data and a spec beside them with\n"
        "  python examples/identify_poster.py --out results/identify_poster\n"
        "(it runs the fit too, a few minutes on 2 cores), then fit them again with\n"
        "  h2plant identify results/identify_poster/identify_poster.toml --out "
        "results/identify_poster/fit2\n"
        "\n"
        "examples:\n"
        "  h2plant identify SPEC.toml --out DIR --workers 2\n"
        "  h2plant identify SPEC.toml --out DIR --dask tcp://scheduler:8786\n"
        "  h2plant identify --design PLAN.toml --out DIR\n"
        "  h2plant identify SPEC.toml --out DIR --params previous/fitted.toml")
    parser.add_argument("spec", type=Path, help="the identification spec (TOML)")
    parser.add_argument("--out", "-o", type=Path, required=True, help="results folder")
    parser.add_argument("--design", action="store_true",
                        help="experiment design: the measurement files are planned tests "
                             "(inputs only); report the expected standard errors")
    parser.add_argument("--workers", "-j", type=positive_int, default=None,
                        help="local worker processes, or LocalCluster workers with --dask "
                             "local (default: the cores of this machine)")
    parser.add_argument("--dask", metavar="local|ADDRESS", default=None,
                        help="run the FMU runs on dask.distributed: 'local' starts a "
                             "LocalCluster, an address (tcp://host:8786) uses a running "
                             "scheduler")
    parser.add_argument("--fmu-dir", type=Path, default=None,
                        help="where the FMU is built/reused (default: build/fmu)")
    parser.add_argument("--params", type=Path, default=None, metavar="FILE",
                        help="a fitted.toml: its values of fitted parameters become their "
                             "starts (unless the spec gives one), the others are held")
    parser.add_argument("--no-figures", action="store_true", help="skip the PNG figures")


def _write_failure(out: Path, outcome) -> Path:
    lines = [f"# Identification: {outcome.prep.spec.title}", "",
             f"**The fit failed at run time**: {outcome.message}", "", "Starts:", ""]
    for s in outcome.starts:
        lines.append(f"- start {s.index + 1}: {s.message}")
    p = out / "report.md"
    p.write_text("\n".join(lines) + "\n")
    return p


def run(args) -> int:
    from ..cli import RunError, UserError, check_output_dir, new_output_dir
    from ..scenarios.runner import status

    check_output_dir(args.out)
    if args.dask is not None and args.dask != "local" and "://" not in args.dask:
        raise UserError(f"--dask {args.dask!r}: expected 'local' or a scheduler address "
                        "such as tcp://host:8786")
    from ..sweep.execute import default_workers
    from . import driver, figures, report

    workers = args.workers or default_workers()
    # everything checked (spec, FMU names and ranges, every file) before any run
    prep = driver.prepare(args.spec, fmu_dir=args.fmu_dir, params_file=args.params,
                          design=args.design)
    for note in prep.spec.notes:
        status(note)
    with new_output_dir(args.out) as out:
        try:
            if args.design:
                outcome = driver.run_design(prep, workers=workers, dask=args.dask)
            else:
                outcome = driver.run_fit(prep, workers=workers, dask=args.dask)
        except RunError as exc:  # a run the FMU refused where no retry helps, dead workers
            status(f"h2plant identify: run failed: {exc}")
            (out / "report.md").write_text(f"# Identification: {prep.spec.title}\n\n"
                                           f"**A run failed at run time**: {exc}\n")
            return 1
        if outcome.analysis is None:
            _write_failure(out, outcome)
            status(f"h2plant identify: {outcome.message}")
            return 1
        an = outcome.analysis
        from .estimator import FmuProblem

        problem = FmuProblem(prep.scaling, None, prep.measurements, prep.spec.outputs)
        written = [report.write_estimates(out, an.unc, prep.scaling, design=args.design),
                   report.write_correlation(out, an.unc),
                   report.write_identifiability(out, an.unc)]
        figs = []
        if not args.no_figures:
            figs.append(figures.correlation(out, an.unc))
            if not args.design:
                figs += figures.fit_traces(out, prep, an)
                figs.append(figures.residual_spectra(out, problem, an.r))
        if args.design:
            written.append(report.write_design(out, outcome, problem, figures=figs))
        else:
            written.append(report.write_fitted_toml(out, outcome))
            written += report.write_traces(out, prep, an)
            written.append(report.write_report(out, outcome, problem, figures=figs))
        for p in written + figs:
            print(p)
        unc = an.unc
        for i, n in enumerate(unc.names):
            status(f"  {n}: {unc.estimate[i]:.6g} +- {unc.std_error[i]:.3g} "
                   f"({unc.verdict[i]})")
        if not args.design:
            status(f"chi2/dof = {unc.s2:.5f}; {outcome.message}")
            if not outcome.converged:
                status("h2plant identify: the fit did not converge (raise [fit] "
                       "max_evaluations, or see report.md)")
                return 1
    sys.stdout.flush()
    return 0
