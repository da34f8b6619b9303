"""``h2plant scenario`` and ``h2plant paper``: the paper's experiments through fmpy."""

from __future__ import annotations

import argparse
from pathlib import Path


def _common(parser: argparse.ArgumentParser, default_out: str) -> None:
    parser.add_argument(
        "--out",
        "-o",
        type=Path,
        default=Path(default_out),
        help=f"results folder: <out>/<experiment>/<case>.csv and PNG figures "
        f"(default: {default_out})",
    )
    parser.add_argument(
        "--fmu-dir",
        type=Path,
        default=None,
        help="folder holding the built FMUs (default: build/fmu of the checkout)",
    )
    parser.add_argument(
        "--jobs", "-j", type=int, default=None, help="parallel runs (default: number of CPUs)"
    )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``h2plant scenario``."""
    parser.add_argument(
        "name",
        help="scenario (wrap, curving, bump: all its experiments) or one "
        "experiment (wrap_1Hz wrap_5Hz wrap_10Hz wrap_20Hz "
        "curving_5deg curving_15deg bump)",
    )
    parser.add_argument(
        "--current",
        type=float,
        nargs="+",
        metavar="A",
        help="H2 valve currents to run instead of the scenario's "
        "(0.3-1.6 A; the reference cars are kept)",
    )
    parser.add_argument(
        "--case",
        nargs="+",
        metavar="CASE",
        help="run only these cases (H2_<I>A, Ref_ARB, Ref_noARB)",
    )
    parser.add_argument(
        "--rebuild", action="store_true", help="rebuild the FMUs even if they exist"
    )
    _common(parser, "results")


def add_paper_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``h2plant paper``."""
    parser.add_argument(
        "--reuse-fmus",
        action="store_true",
        help="use FMUs already in --fmu-dir instead of rebuilding them first",
    )
    _common(parser, "results")


def _select(name: str):
    from .spec import load_scenario, scenario_names

    names = scenario_names()
    if name in names:
        return load_scenario(name), None
    for n in names:
        sc = load_scenario(n)
        if name in [e.name for e in sc.experiments]:
            return sc, [name]
    exps = [e.name for n in names for e in load_scenario(n).experiments]
    raise ValueError(
        f"scenario {name!r}: expected one of {', '.join(names)} or an experiment: {', '.join(exps)}"
    )


def _cases(sc, currents, only):
    from .spec import h2_case, parse_case

    cases = list(sc.cases)
    if currents:
        cases = [h2_case(a) for a in currents] + [c for c in cases if c.suspension == "ref"]
    if only:
        wanted = [parse_case(c) for c in only]
        cases = [c for c in cases if c in wanted] + [c for c in wanted if c not in cases]
    return cases


def _figures(sc, results, out: Path) -> list[Path]:
    from .analysis import wrap_amplitudes
    from .figures import experiment_figure, wrap_amplitude_figure
    from .spec import parse_case

    labels = {r.case: parse_case(r.case).label for r in results}
    paths = []
    for e in sc.experiments:
        rs = [r for r in results if r.experiment == e.name]
        if not rs:
            continue
        for p in sc.plots:
            paths.append(
                experiment_figure(
                    rs, e, p.output, p.label, labels, out / e.name / f"{p.output}.png"
                )
            )
    amps = wrap_amplitudes(results)
    if len(amps) > 1:
        paths.append(wrap_amplitude_figure(amps, labels, out / "wrap_amplitude.png"))
    return paths


def run(args) -> int:
    from .analysis import all_checks, summary_markdown, wrap_amplitudes
    from .runner import ensure_fmus, fmu_dir, run_scenario

    if args.jobs is not None and args.jobs < 1:
        raise ValueError(f"--jobs = {args.jobs}: expected at least 1")
    sc, exps = _select(args.name)
    cases = _cases(sc, args.current, args.case)
    variants = sorted({c.variant(sc.rig) for c in cases})
    fmus = ensure_fmus(variants, fmu_dir(args.fmu_dir), rebuild=args.rebuild)
    results = run_scenario(sc, args.out, fmus, cases=cases, experiments=exps, jobs=args.jobs)
    figs = _figures(sc, results, args.out)
    checks = all_checks(results)
    if checks:
        print(summary_markdown(checks, wrap_amplitudes(results)))
    print(f"wrote {len(results)} CSV files and {len(figs)} figures under {args.out}")
    return 0


def run_paper(args) -> int:
    import time

    from .analysis import all_checks, summary_markdown, wrap_amplitudes
    from .runner import VARIANTS, ensure_fmus, fmu_dir, run_scenario
    from .spec import load_scenario, scenario_names

    t0 = time.perf_counter()
    fmus = ensure_fmus(VARIANTS, fmu_dir(args.fmu_dir), rebuild=not args.reuse_fmus)
    out = Path(args.out)
    results, figs = [], []
    for name in scenario_names():
        sc = load_scenario(name)
        rs = run_scenario(sc, out, fmus, jobs=args.jobs)
        figs += _figures(sc, rs, out)
        results += rs
    checks = all_checks(results)
    text = (
        f"# h2plant: the paper's experiments\n\nGenerated by `h2plant paper` in "
        f"{time.perf_counter() - t0:.0f} s.\n\n"
        + summary_markdown(checks, wrap_amplitudes(results))
    )
    (out / "summary.md").write_text(text)
    print(text)
    print(f"wrote {len(results)} CSV files, {len(figs)} figures and summary.md under {out}")
    return 0
