"""``h2plant control --out DIR``: design every controller and run the closed-loop campaign.

It builds (or reuses, when up to date) the four FMUs, designs the skyhook, groundhook, hybrid,
clipped-optimal LQR and model-predictive controllers (the MPC also with road preview), and runs
them, the constant currents and the reference car on the ISO 8608 roads (class B and C at 15 and
25 m/s, class C at 20 m/s, 20 s each, fixed seeds) on the 4-poster, and on the road rig over the
sleeping policeman, into entry curving at 5 deg and through a step steer
(``model/control/campaign.toml``). On the class C road at 20 m/s it also computes the
clairvoyant bound (the best comfort any semi-active schedule reaches there, the road known in
advance; ``--no-bound`` skips it) and runs the robustness cases (corner plants, doubled sensor
noise, a 5 ms delay; ``--no-robustness`` skips them). It writes ``kpis.csv`` (one row per
run), time traces of the class C road and the manoeuvres (``traces/``, unless
``--no-traces``), the figures and ``summary.md``, which states the targets and whether they
are met.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

EPILOG = """exit status:
  0  the campaign ran: every run completed and every output is written; targets that do not
     hold are results ("no" rows in summary.md, also listed on stderr)
  1  a run failed at run time (the others are kept and the failure is recorded in
     summary.md with its message), or --check was given and a judged target does not hold
  2  usage error (an unknown name, a value out of range, a bad --params file or --out),
     reported in one line before anything runs
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from ..cli import positive_int

    parser.epilog = EPILOG
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.add_argument("--out", type=Path, default=Path("results/control"),
                        help="output folder (default: results/control)")
    parser.add_argument("--fmu-dir", type=Path, default=None,
                        help="where the FMUs are built/reused (default: build/fmu)")
    parser.add_argument("-j", "--jobs", type=positive_int, default=None,
                        help="parallel runs (default: number of CPUs)")
    parser.add_argument("--controller", action="extend", nargs="+", default=None,
                        metavar="NAME",
                        help="run only these controllers (several values, or repeat the "
                             "option): skyhook, groundhook, hybrid, lqr, mpc, mpc_preview, or "
                             "constant for the constant currents alone (they and the reference "
                             "car always run)")
    parser.add_argument("--excitation", action="extend", nargs="+", default=None,
                        metavar="NAME",
                        help="run only these roads or manoeuvres (several values, or repeat "
                             "the option), e.g. iso_C_20 bump curving_5deg step_steer")
    parser.add_argument("--params", type=Path, default=None, metavar="FILE",
                        help="TOML of FMU parameter name = value (SI) set in every run of the "
                             "variants that have the parameter, and in the model-based "
                             "designs (e.g. the fitted.toml of h2plant identify)")
    parser.add_argument("--no-traces", action="store_true",
                        help="skip the time-trace CSV files (about 30 MB for the full campaign)")
    parser.add_argument("--no-bound", action="store_true",
                        help="skip the clairvoyant bound (an IPOPT solve over the whole road: "
                             "minutes)")
    parser.add_argument("--bound-iterations", type=positive_int, default=None, metavar="N",
                        help="IPOPT iteration limit of the bound (default: the campaign's, "
                             "model/control/campaign.toml)")
    parser.add_argument("--no-robustness", action="store_true",
                        help="skip the robustness runs (corner plants, noise, delay)")
    parser.add_argument("--check", action="store_true",
                        help="exit 1 when a judged target does not hold (see exit status)")
    parser.add_argument("--short", type=float, default=1.0, metavar="FRACTION",
                        help="scale every run's duration by this fraction in (0, 1] (smoke "
                             "tests; the targets are stated for 1, and shortened summaries say "
                             "so on every target row)")


def _load_params(path, fmus) -> dict:
    """``{variant: {name: value}}`` from ``--params FILE`` (``h2plant.paramfile``), each name
    applied to the variants that have it; a name no variant has, a non-finite value or one
    outside the parameter's range is a :class:`~h2plant.cli.UserError`."""
    import math

    from fmpy import read_model_description

    from ..cli import UserError

    try:
        from ..paramfile import load_params
    except ImportError:  # the CLI issue's module; until it lands, the documented format
        load_params = _load_params_toml
    values = load_params(path)
    out = {v: {} for v in fmus}
    ranges = {}
    for v, fmu in fmus.items():
        md = read_model_description(str(fmu))
        ranges[v] = {m.name: m for m in md.modelVariables if m.causality == "parameter"}
    for name, value in values.items():
        where = [v for v in fmus if name in ranges[v]]
        if not where:
            raise UserError(f"--params {path}: {name!r} is not a parameter of "
                            f"{', '.join(fmus)}")
        if not math.isfinite(value):
            raise UserError(f"--params {path}: {name} = {value!r}: expected a finite number")
        for v in where:
            m = ranges[v][name]
            lo = float(m.min) if m.min not in (None, "") else -math.inf
            hi = float(m.max) if m.max not in (None, "") else math.inf
            if not lo <= value <= hi:
                raise UserError(f"--params {path}: {name} = {value!r}: expected a value in "
                                f"[{lo:g}, {hi:g}] {m.unit or ''}".rstrip())
            out[v][name] = float(value)
    return out


def _load_params_toml(path) -> dict:
    """``name = value`` pairs of a TOML file (floats, SI), the format of ``--params``."""
    import tomllib

    from ..cli import UserError

    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except OSError as exc:
        raise UserError(f"--params {path}: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise UserError(f"--params {path}: not TOML ({exc})") from None
    out = {}
    for k, v in data.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise UserError(f"--params {path}: {k} = {v!r}: expected a number (SI)")
        out[k] = float(v)
    return out


def run(args) -> int:
    from ..cli import UserError, check_output_dir, new_output_dir

    check_output_dir(args.out)
    if not (0 < args.short <= 1):
        raise UserError(f"--short {args.short}: expected a fraction in (0, 1]")
    import time

    from ..scenarios.runner import ensure_fmus, fmu_dir, status
    from .manoeuvres import load_campaign
    from .report import (
        CONTROLLERS,
        TARGET_ROAD,
        build_cases,
        evaluate,
        figures,
        stop_limits,
        write_kpis,
        write_summary,
        write_traces,
    )

    campaign = load_campaign()
    known = list(CONTROLLERS) + ["constant"]
    for c in args.controller or []:
        if c not in known:
            raise UserError(f"--controller {c!r}: expected one of {', '.join(known)}")
    ctrls = [c for c in (args.controller or CONTROLLERS) if c != "constant"]
    if not campaign["mpc"]["preview"] and args.controller is None:
        ctrls = [c for c in ctrls if c != "mpc_preview"]
    exs = args.excitation
    for e in exs or []:
        if e not in campaign["excitations"]:
            raise UserError(f"--excitation {e!r}: expected one of "
                            f"{', '.join(campaign['excitations'])}")
    if args.params is not None and not args.params.is_file():
        raise UserError(f"--params {args.params}: no such file")
    run_names = exs or list(campaign["excitations"])
    bound_roads = [] if args.no_bound else [r for r in campaign["clairvoyant"]["roads"]
                                           if r in run_names]
    robust = (not args.no_robustness and campaign["robustness"]["excitation"] in run_names
              and bool(ctrls))
    tic = time.perf_counter()
    folder = fmu_dir(args.fmu_dir)
    status(f"FMUs in {folder} (built if missing or stale)")
    fmus = ensure_fmus(["H2Poster", "H2Road", "RefPoster", "RefRoad"], folder, jobs=args.jobs)
    params = _load_params(args.params, fmus) if args.params is not None else None
    with new_output_dir(args.out) as out:  # made (or refused) before any run
        cases = build_cases(fmus, campaign, controllers=ctrls, excitations=exs,
                            duration_scale=args.short, params=params, robustness=robust)
        status(f"designing the controllers ({', '.join(ctrls) or 'constant currents only'}) "
               f"and running {len(cases)} closed-loop cases"
               + (" (robustness included)" if robust else ""))
        from .closed_loop import run_cases

        results = run_cases(cases, jobs=args.jobs)
        limits = {v: stop_limits(p) for v, p in fmus.items()}
        rows = evaluate(results, cases, limits)
        bounds = {}
        for road in bound_roads:
            status(f"clairvoyant bound on {road} (IPOPT over the whole road)")
            b, extra_rows = _bound(road, campaign, cases, fmus, limits, params, args.jobs,
                                   args.bound_iterations)
            if b is not None:
                bounds[road] = b
            rows += extra_rows
        write_kpis(rows, out / "kpis.csv")
        if not args.no_traces:
            write_traces(results, cases, out / "traces",
                         {TARGET_ROAD, "bump", "curving_5deg", "step_steer"})
        nominal = [(r, c, row) for r, c, row in zip(results, cases, rows)
                   if c.condition == "nominal"]
        figs = figures([x[2] for x in nominal], [x[0] for x in nominal],
                       [x[1] for x in nominal], out, bounds=bounds)
        judged, _ = write_summary(rows, out / "summary.md", figs, time.perf_counter() - tic,
                                  bounds=bounds, short=args.short, campaign=campaign,
                                  params_file=args.params)
    print(out / "summary.md")
    failed = [r for r in rows if r.status != "ok"]
    for r in failed:
        print(f"failed: {r.case}: {r.message}", file=sys.stderr)
    missed = [t for t, _, ok in judged if ok != "yes"]
    for t in missed:
        print(f"target not met: {t}", file=sys.stderr)
    return 1 if failed or (args.check and missed) else 0


def _bound(road, campaign, cases, fmus, limits, params, jobs=None, max_iter=None):
    """The clairvoyant bound on ``road`` over the campaign's bound window (``[clairvoyant]
    duration``): the constants and the controllers on the reduced plant (the bound's
    comparison, and their schedules as starts), the IPOPT solve, then the constants, the
    controllers and the schedule on the FMU over the same window. Returns ``(BoundRows or
    None, rows)``; a bound that fails is a failed row."""
    import numpy as np

    from .clairvoyant import clairvoyant_bound
    from .closed_loop import Case, make_controller, run_cases
    from .reduced_plant import reduced_plant
    from .report import BoundRows, Row, _shorten, evaluate, kpi_skip, kpis_of

    nominal = [c for c in cases if c.excitation.name == road and c.condition == "nominal"
               and c.controller != "passive"]
    if not nominal:
        return None, []
    ex0 = nominal[0].excitation
    cv = campaign["clairvoyant"]
    ex = _shorten(ex0, min(1.0, cv["duration"] / ex0.duration), campaign["dt"])
    cond = f"bound window {ex.duration:g} s"
    window = [replace(c, excitation=ex, condition=cond, name=f"{road}/{cond}/"
                      + c.name.split("/", 1)[1]) for c in nominal]
    pp = (params or {}).get("H2Poster", {})
    try:
        plant = reduced_plant("H2Poster", dt=campaign["dt"], params=pp or None)
        skip = kpi_skip(ex)
        reduced, schedules = [], []
        for c in window:
            run = plant.closed_loop(make_controller(c), ex, noise=c.noise, delay=c.delay,
                                    seed=c.seed, case=c.name)
            kind = "constant" if c.controller == "constant" else "controller"
            label = c.label or (f"{c.options['current']:g} A" if kind == "constant"
                                else c.controller)
            reduced.append(Row(c.name + " (reduced plant)", road, kind, label,
                               kpis_of(run, None, ex, skip), "ok", "", run.cpu, ex.duration,
                               "reduced plant"))
            if kind == "controller":  # any schedule is a start for the clairvoyant bound
                schedules.append(run.u[:-1])
        bound = clairvoyant_bound(ex, plant=plant, currents=campaign["currents"], skip=skip,
                                  warm_starts=schedules,
                                  max_iter=max_iter or cv["max_iterations"])
    except Exception as exc:  # noqa: BLE001 - a failed bound is recorded, the campaign goes on
        return None, [Row(f"{road}/clairvoyant", road, "clairvoyant", "clairvoyant bound", {},
                          "failed", f"{type(exc).__name__}: {exc}", 0.0, ex.duration, cond)]
    row = Row(f"{road}/{cond}/clairvoyant (reduced plant)", road, "clairvoyant",
              "clairvoyant bound", bound.kpis, "ok", "", bound.stats.get("cpu", 0.0),
              ex.duration, "reduced plant")
    variant = nominal[0].variant
    replay = Case(f"{road}/{cond}/clairvoyant", str(fmus[variant]), ex, "schedule", variant,
                  {"currents": np.asarray(bound.currents)}, dt=campaign["dt"],
                  speed_control=campaign["speed_control"],
                  start_values=dict((params or {}).get(variant, {})), condition=cond,
                  label="clairvoyant bound (FMU replay)")
    res = run_cases(window + [replay], jobs=jobs, progress=False)
    fmu_rows = evaluate(res, window + [replay], limits)
    return (BoundRows(road, bound, row, reduced, fmu_rows[-1], fmu_rows[:-1]),
            [row] + reduced + fmu_rows)
