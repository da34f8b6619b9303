"""``h2plant control --out DIR``: design every controller and run the closed-loop campaign.

It builds (or reuses, when up to date) the four FMUs, designs the skyhook, groundhook, hybrid,
clipped-optimal LQR and model-predictive controllers (the MPC also with road preview; the LQR
and the MPC also with the Wk-weighted comfort in their cost, ``lqr_wk``, ``mpc_wk``), and runs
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
from dataclasses import replace
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from .. import paramfile
    from ..cli import exit_status_epilog, positive_int

    parser.description = (
        "Design the semi-active controllers (skyhook, groundhook, hybrid, clipped-optimal LQR, "
        "model-predictive, the MPC also with road preview, and the LQR and MPC with the "
        "Wk-weighted comfort in their cost) and run them, the constant currents "
        "and the reference car in closed loop on the FMUs: ISO 8608 roads on the 4-poster, the "
        "bump, entry curving and a step steer on the road rig (model/control/campaign.toml). "
        "On class C at 20 m/s also the clairvoyant bound (the best comfort any semi-active "
        "schedule reaches, the road known in advance) and the robustness runs (corner plants, "
        "doubled sensor noise, a 5 ms delay). Writes <out>/kpis.csv, traces/, the figures and "
        "<out>/summary.md with the targets and whether they are met.")
    parser.epilog = exit_status_epilog("target")
    parser.add_argument("--out", type=Path, default=Path("results/control"),
                        help="output folder (default: results/control)")
    parser.add_argument("--fmu-dir", type=Path, default=None,
                        help="folder holding the built FMUs (default: build/fmu of the "
                             "checkout, or of the current folder); missing or stale ones are "
                             "built there (it needs to be writable only then)")
    parser.add_argument("--rebuild", action="store_true",
                        help="build the FMUs even if they are up to date (default: reuse the "
                             "up-to-date ones)")
    parser.add_argument("-j", "--jobs", type=positive_int, default=None,
                        help="parallel runs and compiler processes, at least 1 (default: "
                             "number of CPUs)")
    parser.add_argument("--controller", action="extend", nargs="+", default=None,
                        metavar="NAME",
                        help="run only these controllers (several values, or repeat the "
                             "option): skyhook, groundhook, hybrid, lqr, lqr_wk, mpc, mpc_wk, "
                             "mpc_preview, or constant for the constant currents alone (they "
                             "and the reference car always run)")
    parser.add_argument("--excitation", action="extend", nargs="+", default=None,
                        metavar="NAME",
                        help="run only these roads or manoeuvres (several values, or repeat "
                             "the option), e.g. iso_C_20 bump curving_5deg step_steer")
    paramfile.add_argument(parser)  # --params FILE: also in the model-based designs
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
                        help="exit with status 1 when a judged target does not hold (default: "
                             "such a target is a result, a \"no\" row, and the exit status is "
                             "0)")
    parser.add_argument("--short", type=float, default=1.0, metavar="FRACTION",
                        help="scale every run's duration by this fraction in (0, 1] (smoke "
                             "tests; the targets are stated for 1, and shortened summaries say "
                             "so on every target row)")


VARIANTS = ["H2Poster", "H2Road", "RefPoster", "RefRoad"]


def _check_initialise(params, fmus) -> None:
    """Each variant initialises with the params file's values (once each, milliseconds):
    values the FMU refuses together (``accumulator.p0`` above ``circuit.p_static``) are one
    usage error (``ValueError``, exit 2) before any run instead of as many failed runs."""
    from ..fmu.sim import FmuInstance

    for v, fmu in fmus.items():
        values = params.for_variant(v)
        if not values:
            continue
        inst = FmuInstance(fmu, name=v)
        try:
            inst.initialize(values=values)
        except ValueError as exc:  # FmuError: the FMU's reason
            why = " ".join(str(exc).split()).removeprefix(f"{v}: ")
            raise ValueError(f"{v} refuses to initialise with the values of --params "
                             f"{params.file}: {why}") from None
        finally:
            inst.free()


def _overrides(params, cases) -> tuple[dict, str]:
    """What a run sets itself over the params file's values, which then win: ``(notes,
    corners)``. ``notes`` (``{(name, by): value}``, :meth:`h2plant.paramfile.ParamSet.merged`):
    the file values an excitation sets (its road, its speed), unused there; ``corners``: one
    sentence naming the file values the robustness corners move (used in every other run),
    empty if none."""
    notes: dict = {}
    moved: dict = {}
    if not params:
        return notes, ""
    for c in cases:
        rig = "road" if c.variant.endswith("Road") else "poster"
        params.merged(c.variant, c.excitation.start_values(rig),
                      f"excitation {c.excitation.name}", notes)
        own = params.for_variant(c.variant)
        for k, v in c.start_values.items():
            if k in own and v != own[k]:
                moved.setdefault(k, set()).add(v)
    if not moved:
        return notes, ""
    from ..paramfile import show

    what = ", ".join(f"`{k}` ({' and '.join(show(v) for v in sorted(vs))})"
                     for k, vs in moved.items())
    return notes, (f"The robustness corners set their own {what} over the file's values, "
                   "which every other run uses.")


def _report(failed, missed) -> None:
    """The stderr lines of the exit-status rule: the failed runs and the targets not met."""
    from ..progress import status

    for r in failed:
        status(f"h2plant control: run {r.case} failed: {r.message}")
    for t in missed:
        status(f"h2plant control: target not met: {t}")
    if failed:
        status(f"h2plant control: {len(failed)} run(s) failed (the others' results are "
               "written, the failures are in summary.md); exit status 1")


def run(args) -> int:
    from .. import paramfile
    from ..cli import EXIT_FAILED, EXIT_OK, UserError, check_output_dir, new_output_dir

    check_output_dir(args.out)
    if not (0 < args.short <= 1):
        raise UserError(f"--short {args.short}: expected a fraction in (0, 1]")
    import time

    from ..fmu.find import check_build
    from ..progress import status
    from ..scenarios.runner import ensure_fmus, fmu_dir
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
    run_names = exs or list(campaign["excitations"])
    bound_roads = [] if args.no_bound else [r for r in campaign["clairvoyant"]["roads"]
                                           if r in run_names]
    robust = (not args.no_robustness and campaign["robustness"]["excitation"] in run_names
              and bool(ctrls))
    tic = time.perf_counter()
    folder = fmu_dir(args.fmu_dir)
    # --fmu-dir writable and the C compiler only when FMUs are to be built; before the params
    # file, whose check of stale FMUs builds their CasADi tables
    check_build(VARIANTS, folder, rebuild=args.rebuild)
    params = paramfile.from_args(args, VARIANTS, folder)  # checked before any build or run
    status(f"FMUs in {folder} (built if missing or stale)")
    fmus = ensure_fmus(VARIANTS, folder, rebuild=args.rebuild, jobs=args.jobs)
    _check_initialise(params, fmus)
    by_variant = {v: params.for_variant(v) for v in VARIANTS} if params else None
    cases = build_cases(fmus, campaign, controllers=ctrls, excitations=exs,
                        duration_scale=args.short, params=by_variant, robustness=robust)
    notes, corners = _overrides(params, cases)
    paramfile.note_overrides(params, notes)
    if corners:
        status(f"--params {params.file}: {corners}")
    with new_output_dir(args.out) as out:  # made (or refused) before any run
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
            b, extra_rows = _bound(road, campaign, cases, fmus, limits, by_variant, args.jobs,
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
                                  params_line=" ".join(x for x in (params.header(notes),
                                                                   corners) if x))
    print(out / "summary.md")
    failed = [r for r in rows if r.status != "ok"]
    missed = [t for t, _, ok in judged if ok != "yes"]
    _report(failed, missed)
    if failed or (args.check and missed):
        if not failed:
            status("h2plant control: --check: a judged target does not hold; exit status 1")
        return EXIT_FAILED
    return EXIT_OK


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
