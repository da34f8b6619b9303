"""``h2plant sweep SPEC.toml --out DIR``: a parameter study on the FMUs.

The spec (TOML, e.g. ``examples/sweep_roll_vs_wrap.toml``; every key: docs/sweeps.md) names
the variant, the experiments, the FMU parameters with their ranges or values, the design
(grid, Latin hypercube or Sobol') and the KPIs. The FMUs are built if missing or stale; every
key of the spec and every parameter value is checked against the FMUs before the first run.
Runs go to local worker processes (default: one per core), or to dask.distributed with
``--dask local`` (a LocalCluster) or ``--dask tcp://host:8786`` (an existing scheduler).
Results: ``DIR/results.parquet`` and ``DIR/results.csv`` (one row per run, written as runs
finish), ``DIR/sensitivity.md`` / ``.csv`` and the figures. Running the same command again
resumes: runs whose input hash is in ``results.parquet`` are skipped.
Exit status (the rule of every command that runs the FMUs): 0 when every run of the spec
succeeded (whether run now or stored by an earlier call), 1 when some failed (their
``message`` says why; the others are kept), 2 on a bad spec or option (before anything runs).
"""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    import textwrap

    from .. import paramfile
    from ..cli import exit_status_epilog, positive_int

    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.description = __doc__.split("\n", 1)[1].strip().replace("``", "")
    parser.epilog = (
        textwrap.fill(exit_status_epilog(None, check=False), 90)
        + "\n\nexamples:\n"
        "  h2plant sweep examples/sweep_roll_vs_wrap.toml --out results/sweep\n"
        "  h2plant sweep SPEC.toml --out DIR --dask local --workers 4\n"
        "  h2plant sweep SPEC.toml --out DIR --dask tcp://scheduler:8786\n"
        "  h2plant sweep --list-kpis wrap/wrap_1Hz\n"
        "  h2plant sweep --list-parameters H2Poster")
    parser.add_argument("spec", nargs="?", type=Path, help="the sweep spec (TOML)")
    parser.add_argument("--out", "-o", type=Path, default=None,
                        help="results folder (required to run a sweep; re-use it to resume)")
    parser.add_argument("--workers", "-j", type=positive_int, default=None,
                        help="local worker processes, or LocalCluster workers with --dask "
                             "local (default: the cores of this machine)")
    parser.add_argument("--dask", metavar="local|ADDRESS", default=None,
                        help="run on dask.distributed: 'local' starts a LocalCluster, an "
                             "address (tcp://host:8786) uses a running scheduler")
    parser.add_argument("--fmu-dir", type=Path, default=None,
                        help="where the FMUs are reused, or built when missing or stale "
                             "(default: build/fmu; it needs to be writable only then)")
    parser.add_argument("--rebuild", action="store_true",
                        help="build the FMUs even if they are up to date (default: reuse them)")
    paramfile.add_argument(parser)
    parser.add_argument("--solver-preset", choices=("task", "trace"), default="task",
                        help="solver accuracy of the Kinetic H2 runs: task (default; the FMU's "
                             "solver_preset = 1, indicators within 0.27 %% of trace, measured "
                             "by benchmarks/preset_study.py, benchmarks/RESULTS_preset.md) or "
                             "trace (the FMU's defaults); a spec's own solver_preset or solver "
                             "parameters win; the reference cars always run at their defaults")
    parser.add_argument("--retry-failed", action="store_true",
                        help="run again the runs stored as failed (default: skip them too)")
    parser.add_argument("--no-analysis", action="store_true",
                        help="skip the sensitivity table and the figures")
    parser.add_argument("--list-kpis", metavar="SCENARIO", default=None,
                        help="print the KPI names of a scenario entry (wrap, wrap/wrap_1Hz, "
                             "control/iso_C_20, ...), one per line, and exit")
    parser.add_argument("--list-parameters", metavar="VARIANT", default=None,
                        help="print the parameters of an FMU variant (H2Poster, H2Road, "
                             "RefPoster, RefRoad) with unit, default and range, and exit")


def _list_kpis(entry: str) -> int:
    from . import kpis
    from .spec import scenario_experiments

    names: list[str] = []
    if entry.startswith("control/"):  # from the campaign file, without building the roads
        from ..modeldata import load_toml, model_dir
        from .spec import campaign_names

        name = entry[len("control/"):]
        if name not in campaign_names():
            from ..cli import UserError

            raise UserError(f"--list-kpis {entry!r}: expected control/<excitation>, one of "
                            + ", ".join(campaign_names()))
        doc = load_toml(model_dir() / "control" / "campaign.toml").data
        roads = [r["name"] for r in doc.get("road", [])]
        kind = ("random" if name in roads else "transient" if name == doc["bump"]["name"]
                else "steady")
        rigs = ("poster", "road") if name in roads else ("road",)
        pairs = [(kind, r) for r in rigs]
    else:
        pairs = [(x.kind, x.rig) for x in
                 scenario_experiments(entry, file="--list-kpis", field="SCENARIO")]
    for kind, rig in pairs:
        names += [n for n in kpis.kpis_for(kind, rig) if n not in names]
    for n in names:
        print(n)
    return 0


def _list_parameters(variant: str, fmu_dir) -> int:
    from fmpy import read_model_description

    from ..cli import UserError
    from ..scenarios.runner import ensure_fmus
    from ..scenarios.runner import fmu_dir as default_dir
    from .spec import VARIANTS

    if variant not in VARIANTS:
        raise UserError(f"--list-parameters {variant!r}: expected one of {', '.join(VARIANTS)}")
    path = ensure_fmus([variant], default_dir(fmu_dir))[variant]
    md = read_model_description(str(path))
    for v in md.modelVariables:
        if v.causality == "parameter":
            print(f"{v.name}\t{v.type}\t{v.unit or ''}\tstart {v.start}\tmin {v.min}\t"
                  f"max {v.max}\t{v.description or ''}")
    return 0


def _with_params(spec, params):
    """The spec with the params file's values under every experiment's own start values (the
    design point's values are set over both), and the notes of the file values replaced
    (``{(name, by): value}``, :meth:`h2plant.paramfile.ParamSet.merged`), one stderr line
    each."""
    from dataclasses import replace

    from .. import paramfile

    notes: dict = {}
    if not params:
        return spec, notes
    exps = tuple(replace(e, start=params.merged(e.variant, e.start, f"experiment {e.key}",
                                                notes)) for e in spec.experiments)
    for p in spec.parameters:
        if p.name in params.values:
            notes[(p.name, "the design points' values (the spec sweeps it)")] = None
    paramfile.note_overrides(params, notes)
    return replace(spec, experiments=exps), notes


#: What ``--solver-preset task`` sets on the Kinetic H2 variants' runs (the reference cars have
#: no task preset: h2plant.plant.SOLVER_PRESETS).
TASK_PRESET = {"solver_preset": 1}


def _with_preset(spec, preset: str):
    """The spec with ``solver_preset`` = 1 under the start values of every Kinetic H2 experiment
    (``preset`` "task"; an experiment's own value wins), and the line that says so."""
    from dataclasses import replace

    if preset != "task":
        return spec, ("Solver: the FMUs' trace defaults (--solver-preset trace).")
    exps = tuple(replace(e, start={**TASK_PRESET, **e.start}) if e.variant.startswith("H2")
                 else e for e in spec.experiments)
    line = ("Solver: the task preset (`solver_preset` = 1) on the Kinetic H2 runs, whose ride, "
            "handling and control indicators stay within 0.27 % of the trace defaults "
            "(benchmarks/RESULTS_preset.md); --solver-preset trace for the defaults.")
    return replace(spec, experiments=exps), line


def _summary(rep, out: Path) -> list[str]:
    """The lines that say what this call did and what the folder holds for the spec."""
    failed = rep.failed_rows()
    earlier = [r for r, now in failed if not now]
    res = out / "results.parquet"
    if not rep.ran:
        text = f"nothing to run: {res} holds all {rep.total} runs of the spec"
        if earlier:
            text += (f", {len(earlier)} of them stored as failed by an earlier sweep "
                     "(--retry-failed runs them again)")
        return [text]
    text = f"ran {rep.ran} runs in {rep.elapsed:.1f} s, {rep.failed} failed: {res}"
    if rep.skipped:
        text += (f"; {rep.skipped} more were stored by an earlier sweep"
                 + (f" ({len(earlier)} of them failed; --retry-failed runs them again)"
                    if earlier else ""))
    return [text]


def run(args) -> int:
    from .. import paramfile
    from ..cli import EXIT_FAILED, EXIT_OK, UserError, check_output_dir, new_output_dir

    if args.list_kpis is not None:
        return _list_kpis(args.list_kpis)
    if args.list_parameters is not None:
        return _list_parameters(args.list_parameters, args.fmu_dir)
    if args.spec is None:
        raise UserError("expected a sweep spec SPEC.toml (or --list-kpis / --list-parameters)")
    if args.out is None:
        raise UserError("--out DIR: expected the results folder")
    check_output_dir(args.out)
    if args.dask is not None and args.dask != "local" and "://" not in args.dask:
        raise UserError(f"--dask {args.dask!r}: expected 'local' or a scheduler address "
                        "such as tcp://host:8786")
    from ..fmu.find import check_build
    from ..scenarios.runner import ensure_fmus, fmu_dir, status
    from .driver import analyse, run_sweep
    from .execute import default_workers
    from .spec import load_spec

    spec = load_spec(args.spec)  # refused before anything is built or run
    folder = fmu_dir(args.fmu_dir)
    # --fmu-dir writable and the C compiler, only when FMUs are to be built; before the
    # params file, whose check of stale FMUs builds their CasADi tables
    check_build(spec.variants, folder, rebuild=args.rebuild)
    params = paramfile.from_args(args, spec.variants, folder)
    spec, notes = _with_params(spec, params)
    spec, preset_line = _with_preset(spec, args.solver_preset)
    workers = args.workers or default_workers()
    with new_output_dir(args.out) as out:
        fmus = ensure_fmus(spec.variants, folder, rebuild=args.rebuild, jobs=workers)
        where = ("local processes" if args.dask is None else
                 "a dask LocalCluster" if args.dask == "local" else f"dask at {args.dask}")
        status(f"{spec.title}: {spec.method} design of {spec.n_points} points x "
               f"{len(spec.experiments)} experiment(s) on {where}"
               + (f" ({workers} workers)" if args.dask in (None, "local") else ""))
        rep = run_sweep(spec, fmus, out, workers=workers, dask=args.dask,
                        retry_failed=args.retry_failed)
        for line in _summary(rep, out):
            status(line)
        status(preset_line)
        if not args.no_analysis:
            header = "\n\n".join(h for h in (params.header(notes), preset_line) if h)
            for p in analyse(spec, out, rep.hashes, header):
                print(p)
    failed = rep.failed_rows()
    for r, now in failed[:10]:
        status(f"failed: run {r['run']} {r['experiment']}"
               + ("" if now else " (stored by an earlier sweep)") + f": {r['message']}")
    if len(failed) > 10:
        status(f"... and {len(failed) - 10} more failed runs (status column of results.csv)")
    if failed:
        status(f"h2plant sweep: {len(failed)} of {rep.total} runs failed ("
               + ("none has results" if len(failed) == rep.total else
                  "the others' results are stored") + "; each failed run's row holds its "
               "message); exit status 1")
    return EXIT_FAILED if failed else EXIT_OK
