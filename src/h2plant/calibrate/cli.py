"""``h2plant calibrate STUDY --out DIR``: calibrate the assumed data to a paper.

Writes ``DIR/calibrated.toml`` (the chosen data, the ``--params FILE`` format every command
reads), ``DIR/report.md`` (the data moved, every target's margin and verdict, calibration and
validation apart, the comfort roads, what was not met), ``DIR/history.jsonl`` (every
candidate), ``DIR/history.png``, ``DIR/runs/`` (the chosen set's runs, CSV; not with
``--no-runs``) and
``DIR/paper_axes/`` (the paper's figures redrawn on its axes at the chosen set).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

EPILOG = """\
The study (model/calibration/<STUDY>.toml) names the assumed data the search may move, each
with its plausible range and why, and the targets, split into calibration targets (searched
on) and validation targets (only reported), and the margins an earlier run found out of reach
([out_of_reach], with the reason: not searched on, still judged). The search runs stage by
stage (the car, then the Kinetic H2 circuit), each from the study's start values (the assumed
ones where it gives none), and stops at the first candidate that meets every target of its
stage within reach; a stage that cannot meet them ends with its least shortfall, and the
report says which targets miss and which data sit at the ends of their ranges.

Example:
  h2plant calibrate paper --out results/calibration --workers 2
"""


def add_arguments(p) -> None:
    from ..cli import check_output_dir, positive_int

    p.add_argument("study", nargs="?", default="paper",
                   help="study name in model/calibration/ or a .toml path (default: paper)")
    p.add_argument("--out", type=check_output_dir, required=True, help="output folder")
    p.add_argument("--workers", type=positive_int, default=None,
                   help="local worker processes (default: one per core)")
    p.add_argument("--dask", default=None, metavar="local|ADDRESS",
                   help="run the comfort roads on a dask.distributed cluster")
    p.add_argument("--stage", choices=("car", "h2"), action="append", default=None,
                   help="search only these stages (the others at their assumed values or "
                        "--start's); repeatable")
    p.add_argument("--budget", type=positive_int, default=None,
                   help="largest number of candidates per stage (default: the study's)")
    p.add_argument("--start", type=Path, default=None, metavar="FILE",
                   help="start from these values (a params file, e.g. an earlier "
                        "calibrated.toml) instead of the assumed ones")
    p.add_argument("--no-runs", action="store_true",
                   help="do not keep the chosen set's runs (DIR/runs, CSV, about 100 MB); the "
                        "figures are drawn from them first")
    p.add_argument("--check", action="store_true",
                   help="exit 1 when a calibration target is not met at the chosen set")
    p.add_argument("--fmu-dir", type=Path, default=None,
                   help="folder of the FMUs (default: build/fmu; built when missing or stale)")
    import argparse

    from ..cli import exit_status_epilog

    p.formatter_class = argparse.RawDescriptionHelpFormatter
    p.epilog = EPILOG + "\n" + exit_status_epilog("target")


def _assumed(study, fmus: dict, where: dict) -> dict:
    """The study's parameters before the calibration: the study's ``assumed_set`` where it
    has them, else the FMUs' start values (each read from the first variant it is set in)."""
    from fmpy import read_model_description

    starts = {}
    for v, path in fmus.items():
        md = read_model_description(str(path))
        starts[v] = {x.name: float(x.start) for x in md.modelVariables
                     if x.causality == "parameter" and x.start is not None}
    out = {p.name: starts[where[p.name][0]][p.name] for p in study.parameters}
    if study.assumed_set:  # the data before the calibration (the defaults are its result)
        from ..paramfile import load_params, resolve

        given = load_params(resolve(study.assumed_set))
        out.update({k: v for k, v in given.items() if k in out})
    return out


#: Significant digits of the calibrated values (what the model files and calibrated.toml hold:
#: the search's result rounded, and the chosen set evaluated as rounded).
DIGITS = 3


def _rounded(values: dict) -> dict:
    return {k: float(f"{v:.{DIGITS}g}") for k, v in values.items()}


def run(args) -> int:
    from ..cli import UserError
    from ..fmu.find import ensure_fmus, fmu_dir
    from ..modeldata import ModelDataError
    from ..paramfile import load_params
    from ..plant import VARIANTS
    from ..sweep.execute import default_workers, open_client
    from .spec import check_against_fmus, load_study

    tic = time.perf_counter()
    try:
        study = load_study(args.study)
    except ModelDataError as exc:
        raise UserError(str(exc)) from None
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    folder = fmu_dir(args.fmu_dir)
    fmus = ensure_fmus(list(VARIANTS), folder)
    try:
        where = check_against_fmus(study, fmus)
    except ModelDataError as exc:
        raise UserError(str(exc)) from None
    assumed = _assumed(study, fmus, where)
    start = {**assumed, **{p.name: p.start for p in study.parameters if p.start is not None}}
    if args.start is not None:
        try:
            given = load_params(args.start)
        except (OSError, ValueError) as exc:
            raise UserError(f"--start {args.start}: {exc}") from None
        unknown = [k for k in given if k not in where]
        if unknown:
            raise UserError(f"--start {args.start}: {unknown[0]!r} is not a parameter of the "
                            f"study (expected some of {', '.join(where)})")
        start.update(given)
    workers = args.workers or default_workers()
    client = cluster = None
    if args.dask:
        try:
            client, cluster = open_client(args.dask, workers)
        except ValueError as exc:
            raise UserError(str(exc)) from None
    try:
        return _calibrate(args, study, out, fmus, where, assumed, start, workers, client, tic)
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()


def _calibrate(args, study, out, fmus, where, assumed, start, workers, client, tic) -> int:
    from ..progress import Progress
    from ..scenarios.analysis import judge
    from .evaluate import Evaluator
    from .report import history_figure, read_history, report_markdown, write_params
    from .search import search_stage, write_history

    hist_path = out / "history.jsonl"
    hist_path.unlink(missing_ok=True)
    chosen = dict(start)
    stages = []
    stage_names = set()
    ev = Evaluator(study, fmus, where, workers=workers, client=client)
    for st in study.stages:
        if args.stage and st.name not in args.stage:
            continue
        params = study.stage(st.name)
        budget = args.budget or st.budget
        ev.base = {k: v for k, v in chosen.items() if k not in {p.name for p in params}}
        prog = Progress(budget, f"calibration stage {st.name}: candidates")
        res = search_stage(ev, params, st.targets, {p.name: chosen[p.name] for p in params},
                           budget, ref_only=st.ref_only, relations=study.relations_of(st.name),
                           out_of_reach=study.out_of_reach,
                           log=write_history(hist_path, st.name),
                           progress=prog)
        chosen.update(res.values)
        stage_names.update(res.values)
        stages.append((st, res))
        print(f"stage {st.name}: {'met' if res.met else 'NOT met'} after "
              f"{len(res.history)} candidates", file=sys.stderr)
    # the chosen set on every target, calibration and validation, with all cases
    final_ev = Evaluator(study, fmus, where, workers=workers, client=client,
                         keep=out / "runs")
    chosen = {**chosen, **_rounded({k: v for k, v in chosen.items() if k in stage_names})}
    final_ev._road_cache = ev._road_cache  # the comfort runs of the chosen set are in it
    final = final_ev.evaluate(chosen, tuple(study.calibrate) + tuple(study.validate))
    for r in study.relations:
        final.margins[f"relation {r.key}"] = r.margin(chosen)
    checks = judge(final.measures)
    write_params(out / "calibrated.toml", chosen, study,
                 f"written by `h2plant calibrate {args.study} --out {args.out}`")
    _figures(out)
    if args.no_runs:
        import shutil

        shutil.rmtree(out / "runs", ignore_errors=True)
    history_figure(read_history(hist_path), out / "history.png")
    cmd = "h2plant calibrate " + " ".join(sys.argv[2:]) if sys.argv[1:2] == ["calibrate"] \
        else f"h2plant calibrate {args.study} --out {args.out}"
    (out / "report.md").write_text(report_markdown(study, assumed, chosen, stages, final,
                                                   checks, time.perf_counter() - tic, cmd))
    met = all(v >= 0 for k, v in final.margins.items()
              if any(k == t or k.startswith(t + " ") for t in study.calibrate)
              and k not in study.out_of_reach)
    off = [k for k in study.out_of_reach if k in final.margins and not final.margins[k] >= 0]
    print(f"calibration {'meets' if met else 'does NOT meet'} every calibration target"
          + (f" within reach ({', '.join(off)} out of reach: report)" if off else "")
          + f"; report: {out / 'report.md'}", file=sys.stderr)
    return 1 if final.failures or (args.check and not met) else 0


def _figures(out: Path) -> None:
    """The paper's figures on its axes from the chosen set's runs."""
    from ..scenarios.figures import paper_axes_figure
    from ..scenarios.runner import read_csv
    from ..scenarios.spec import load_scenario, parse_case

    runs = out / "runs"
    for sc_dir in sorted(p for p in runs.glob("*") if p.is_dir()):
        sc = load_scenario(sc_dir.name)
        for e in sc.experiments:
            files = sorted((sc_dir / e.name).glob("*.csv")) if (sc_dir / e.name).is_dir() else []
            if not files or not e.paper_figures:
                continue
            rs = [read_csv(f, e.name) for f in files]
            labels = {r.case: parse_case(r.case).label for r in rs}
            for f in e.paper_figures:
                name = f.figure.lower().replace(". ", "").replace(" ", "_")
                paper_axes_figure(rs, e, f, labels, out / "paper_axes" / f"{name}.png")
