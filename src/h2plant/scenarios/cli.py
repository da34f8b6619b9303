"""``h2plant scenario`` and ``h2plant paper``: the paper's experiments through fmpy.

Everything the user gave (names, currents, cases, folders, the scenario files) is checked
before any FMU is built or run.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ..cli import UserError, positive_int


def _current(text: str) -> float:
    """``--current`` value: a valve current [A] in the CES range, in steps of 1 mA."""
    from .spec import CaseError, check_current

    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a current in A, e.g. 0.8") from None
    try:
        return check_current(value, "")
    except CaseError as exc:
        raise argparse.ArgumentTypeError(f"{text}: expected {exc.expected}") from None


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
        "--jobs", "-j", type=positive_int, default=None,
        help="parallel runs and compiler processes, at least 1 (default: number of CPUs)",
    )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``h2plant scenario``."""
    parser.add_argument(
        "name",
        help="scenario (wrap, curving, bump: all its experiments), one experiment (wrap_1Hz "
        "wrap_5Hz wrap_10Hz wrap_20Hz curving_5deg curving_15deg bump) or a scenario file "
        "(path/to/file.toml)",
    )
    parser.add_argument(
        "--current",
        type=_current,
        nargs="+",
        metavar="A",
        help="H2 valve currents to run instead of the scenario's (0.3-1.6 A, steps of "
        "0.001 A; the reference cars are kept unless --case is given)",
    )
    parser.add_argument(
        "--case",
        nargs="+",
        metavar="CASE",
        help="run only these cases (H2_<I>A, Ref_ARB, Ref_noARB); with --current, the "
        "currents are run too",
    )
    parser.add_argument(
        "--rebuild", action="store_true", help="rebuild the FMUs even if they are up to date"
    )
    parser.add_argument(
        "--overwrite", action="store_true",
        help="allow writing other cases than the scenario's into a folder holding the "
        "results of `h2plant paper` (its summary.md)",
    )
    _common(parser, "results")


def add_paper_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``h2plant paper``."""
    parser.add_argument(
        "--reuse-fmus",
        action="store_true",
        help="use the FMUs in --fmu-dir if they are up to date instead of rebuilding them",
    )
    parser.add_argument(
        "--update-docs",
        action="store_true",
        help="also write the claims table into README.md (between its markers), the paper's "
        "figures into docs/figures/ and the measured numbers into docs/figures/measures.json "
        "(needs the source checkout)",
    )
    _common(parser, "results")
    parser.epilog = (
        "Exit status: 0 when every claim holds, 1 when a claim fails or could not be judged "
        "(everything is still written; the failed claims are listed on stderr), 2 on bad "
        "arguments."
    )


def _select(name: str):
    from .spec import load_scenario, scenario_names

    if name.endswith(".toml") or "/" in name:
        return load_scenario(name), None
    names = scenario_names()
    if name in names:
        return load_scenario(name), None
    for n in names:
        sc = load_scenario(n)
        if name in [e.name for e in sc.experiments]:
            return sc, [name]
    exps = [e.name for n in names for e in load_scenario(n).experiments]
    raise UserError(
        f"scenario {name!r}: expected one of {', '.join(names)}, an experiment "
        f"({', '.join(exps)}) or a scenario file (.toml)"
    )


def _cases(sc, currents, only):
    """The cases to run: the scenario's; ``currents`` replace its H2 cases; ``only`` (case
    names) selects exactly those cases, plus the ``currents`` if both are given."""
    from .spec import CaseError, h2_case, parse_case

    extra = [h2_case(a) for a in currents or []]
    names = [c.name for c in extra]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise UserError(f"--current: {', '.join(d[3:-1] for d in dup)} A given twice")
    if only:
        wanted = []
        for text in only:
            try:
                case = parse_case(text)
            except CaseError as exc:
                raise UserError(f"--case {text}: expected {exc.expected}") from None
            if case in wanted:
                raise UserError(f"--case {text}: given twice")
            wanted.append(case)
        both = [c.name for c in extra if c in wanted]
        if both:
            raise UserError(f"--case {' '.join(both)} repeats --current: give it once")
        return extra + wanted
    cases = list(sc.cases)
    if extra:
        cases = extra + [c for c in cases if c.suspension == "ref"]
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


def _check_out(out: Path, sc, exps, cases, overwrite: bool) -> None:
    """Refuse a results folder that cannot be written, and one holding the paper's results
    (summary.md) that this run would make disagree with its summary."""
    from ..cli import check_output_dir

    check_output_dir(out)
    for e in sc.experiments if exps is None else [sc.experiment(x) for x in exps]:
        sub = out / e.name
        if sub.exists() and not sub.is_dir():
            raise UserError(f"--out {out}: {sub} is an existing file; expected a folder")
    summary = out / "summary.md"
    if summary.is_file() and not overwrite and set(cases) != set(sc.cases):
        raise UserError(
            f"--out {out} holds the results of `h2plant paper` ({summary}); the cases "
            f"{', '.join(c.name for c in cases)} would replace its figures for "
            f"{sc.name} and disagree with its summary: choose another --out (e.g. "
            f"--out {out / 'scenarios'}) or pass --overwrite"
        )


def _print_checks(checks, amps=None) -> None:
    from .analysis import summary_markdown

    judged = [c for c in checks if c.ok is not None]
    skipped = [c for c in checks if c.ok is None]
    if judged or amps:
        print(summary_markdown(judged, amps), end="")
    if skipped:
        print("\nClaims not judged (their cases were not run):")
        for c in skipped:
            print(f"- {c.claim}: {c.measured.removeprefix('not judged: ')}")


def run(args) -> int:
    from ..cli import check_output_dir, new_output_dir
    from ..fmu.build import expected_guid as guid
    from .analysis import all_checks, wrap_amplitudes
    from .runner import check_plots, ensure_fmus, fmu_dir, fmu_guid, run_scenario, status

    sc, exps = _select(args.name)
    cases = _cases(sc, args.current, args.case)
    out = Path(args.out)
    _check_out(out, sc, exps, cases, args.overwrite)
    folder = fmu_dir(args.fmu_dir)
    check_output_dir(folder, "--fmu-dir")
    status(f"{sc.name}: cases {', '.join(c.name for c in cases)}")
    variants = sorted({c.variant(sc.rig) for c in cases})
    # before any build, on the up-to-date FMUs already there (again on the ones the run uses)
    ready = {v: folder / f"{v}.fmu" for v in variants}
    check_plots(sc, {v: p for v, p in ready.items() if p.is_file() and fmu_guid(p) == guid(v)})
    with new_output_dir(out):
        fmus = ensure_fmus(variants, folder, rebuild=args.rebuild, jobs=args.jobs)
        results = run_scenario(sc, out, fmus, cases=cases, experiments=exps, jobs=args.jobs)
    status("drawing the figures ...")
    figs = _figures(sc, results, out)
    _print_checks(all_checks(results), wrap_amplitudes(results))
    print(f"wrote {len(results)} CSV files and {len(figs)} figures under {out}")
    return 0


def paper_status(checks) -> tuple[int, list[str]]:
    """Exit status of ``h2plant paper`` and the lines naming the claims that fail (``no``) or
    could not be judged."""
    bad = [c for c in checks if c.ok is not True]
    lines = [f"{'FAILED' if c.ok is False else 'NOT JUDGED'}: {c.claim} ({c.measured})"
             for c in bad]
    return (1 if bad else 0), lines


def update_docs(root: Path, out: Path, m: dict) -> list[Path]:
    """Write README.md's claims block, docs/figures/<paper figures> and measures.json from a
    ``h2plant paper`` results folder ``out`` with measures ``m``; return the files written."""
    import json
    import shutil

    from .analysis import MEASURES_FILE, PAPER_FIGURES, readme_block, replace_readme_block

    docs = root / "docs" / "figures"
    docs.mkdir(parents=True, exist_ok=True)
    written = []
    for name, rel in PAPER_FIGURES.items():
        src = out / rel
        if not src.is_file():
            raise UserError(f"--update-docs: {src} was not drawn; expected the paper's figure")
        shutil.copyfile(src, docs / name)
        written.append(docs / name)
    text = json.dumps(m, indent=1, sort_keys=True) + "\n"
    (docs / MEASURES_FILE).write_text(text)
    readme = root / "README.md"
    # judged from the numbers as written (keys sorted), as tests/test_paper_claims.py reads them,
    # so that the rows come in the same order whatever order the runs finished in
    readme.write_text(replace_readme_block(readme.read_text(), readme_block(json.loads(text))))
    return [*written, docs / MEASURES_FILE, readme]


def run_paper(args) -> int:
    import json
    import sys
    import time

    from ..cli import check_output_dir, new_output_dir
    from ..resources import checkout_root
    from .analysis import MEASURES_FILE, judge, measures, summary_markdown, wrap_table
    from .runner import VARIANTS, ensure_fmus, fmu_dir, run_scenario, status
    from .spec import load_scenario, scenario_names

    t0 = time.perf_counter()
    out = Path(args.out)
    root = checkout_root()
    if getattr(args, "update_docs", False):
        if root is None:
            raise UserError("--update-docs: writes README.md and docs/figures/ of the source "
                            "checkout, but h2plant runs from an installed package")
        from .analysis import readme_claims

        readme_claims((root / "README.md").read_text())  # markers present, before the runs
    scenarios = [load_scenario(name) for name in scenario_names()]
    for sc in scenarios:
        _check_out(out, sc, None, list(sc.cases), True)
    check_output_dir(out)
    if (out / "summary.md").is_dir():
        raise UserError(f"--out {out}: {out / 'summary.md'} is a folder; expected a file")
    folder = fmu_dir(args.fmu_dir)
    check_output_dir(folder, "--fmu-dir")
    results, figs = [], []
    with new_output_dir(out):
        fmus = ensure_fmus(VARIANTS, folder, rebuild=not args.reuse_fmus, jobs=args.jobs)
        for sc in scenarios:
            rs = run_scenario(sc, out, fmus, jobs=args.jobs)
            status(f"{sc.name}: drawing the figures ...")
            figs += _figures(sc, rs, out)
            results += rs
    m = measures(results)
    checks = judge(m)
    text = (
        f"# h2plant: the paper's experiments\n\nGenerated by `h2plant paper` in "
        f"{time.perf_counter() - t0:.0f} s.\n\n"
        + summary_markdown(checks, wrap_table(m))
    )
    (out / "summary.md").write_text(text)
    (out / MEASURES_FILE).write_text(json.dumps(m, indent=1, sort_keys=True) + "\n")
    print(text)
    print(f"wrote {len(results)} CSV files, {len(figs)} figures, summary.md and "
          f"{MEASURES_FILE} under {out}")
    if getattr(args, "update_docs", False):
        written = update_docs(root, out, m)
        print(f"updated {len(written)} files: README.md claims, docs/figures/")
    code, lines = paper_status(checks)
    if lines:
        print(f"\n{len(lines)} of {len(checks)} claims do not hold:", file=sys.stderr)
        for line in lines:
            print(f"  {line}", file=sys.stderr)
    return code
