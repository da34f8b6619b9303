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


def _common(parser: argparse.ArgumentParser, default_out: str, judged: str = "claim") -> None:
    from .. import paramfile
    from ..cli import exit_status_epilog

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
        help="folder holding the built FMUs (default: build/fmu of the checkout, or of the "
        "current folder); missing or stale ones are built there (it needs to be writable "
        "only then)",
    )
    parser.add_argument(
        "--rebuild", action="store_true",
        help="build the FMUs even if they are up to date (default: reuse the up-to-date ones; "
        "an FMU is up to date when its GUID, a hash of the model data, code and build "
        "recipe, is that of the current files)",
    )
    parser.add_argument(
        "--jobs", "-j", type=positive_int, default=None,
        help="parallel runs and compiler processes, at least 1 (default: number of CPUs)",
    )
    parser.add_argument(
        "--check", action="store_true",
        help=f"exit with status 1 when a judged {judged} does not hold (default: such a "
        f"{judged} is a result, a \"no\" row, and the exit status is 0)",
    )
    paramfile.add_argument(parser)
    parser.epilog = exit_status_epilog(judged)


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
        "--overwrite", action="store_true",
        help="allow writing other cases than the scenario's into a folder holding the "
        "results of `h2plant paper` (its summary.md)",
    )
    _common(parser, "results")
    parser.description = (
        "Run one of the paper's experiments (or a scenario file) through the FMUs: "
        "<out>/<experiment>/<case>.csv, the figures, and <out>/summary_<scenario>.md with the "
        "claims its cases allow. A run that fails (a step the FMU discards, say) leaves "
        "<out>/<experiment>/<case>.failed.txt with the FMU's message; the other runs go on."
    )


def add_paper_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``h2plant paper``."""
    parser.add_argument(
        "--reuse-fmus",
        action="store_true",
        help="accepted for older scripts and does nothing: up-to-date FMUs are reused by "
        "default (--rebuild builds them anyway)",
    )
    parser.add_argument(
        "--update-docs",
        action="store_true",
        help="also write the claims table into docs/paper.md (between its markers), the paper's "
        "figures into docs/figures/ and the measured numbers into docs/figures/measures.json "
        "(needs the source checkout; only files whose content changes are written)",
    )
    _common(parser, "results")
    parser.description = (
        "Build the FMUs if missing or stale, run every experiment of the paper "
        "(model/scenarios/) and write <out>/<experiment>/<case>.csv, the figures laid out like "
        "the paper's, <out>/summary.md (the table of the paper's claims) and measures.json."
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
    from .figures import experiment_figure, paper_axes_figure, wrap_amplitude_figure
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
        for f in e.paper_figures:
            name = f.figure.lower().replace(". ", "").replace(" ", "_")  # "Fig. 10" -> fig10
            paths.append(paper_axes_figure(rs, e, f, labels, out / "paper_axes" / f"{name}.png"))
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


def _not_judged(checks) -> list[str]:
    skipped = [c for c in checks if c.ok is None]
    if not skipped:
        return []
    return ["Claims not judged (their cases were not run or did not complete):", ""] + [
        f"- {c.claim}: {c.measured.removeprefix('not judged: ')}" for c in skipped]


def _failed_runs(failures) -> list[str]:
    if not failures:
        return []
    from .runner import FAILED_SUFFIX

    return [f"Runs that failed ({len(failures)}; no CSV, the message is in "
            f"`<experiment>/<case>{FAILED_SUFFIX}`; the claims that need them are not judged):",
            ""] + [f"- {f.name}: {f.message}" for f in failures]


def _header(title: str, params, seconds: float, command: str, notes=None) -> list[str]:
    """The summary's title and its first lines (``notes``: the params file's values that runs
    replace, :meth:`h2plant.paramfile.ParamSet.merged`)."""
    lines = [f"# {title}", "", f"Generated by `{command}` in {seconds:.0f} s."]
    if params:
        lines += ["", params.header(notes)]
    return lines


def _document(*sections: list[str]) -> str:
    """Markdown of the non-empty ``sections`` (lists of lines), one blank line between."""
    parts = ["\n".join(x).strip("\n") for x in sections if x]
    return "\n\n".join(p for p in parts if p) + "\n"


def _overrides(params, sc, exps, cases) -> dict:
    """``{(name, by): value}``: the params file's values that a case or an experiment sets
    itself (theirs are used)."""
    notes: dict = {}
    if not params:
        return notes
    for e in exps:
        for c in cases:
            v = c.variant(sc.rig)
            params.merged(v, c.start_values(), f"case {c.name}", notes)
            params.merged(v, e.parameters, f"experiment {e.name}", notes)
    return notes


def exit_status(failures, checks, check: bool) -> tuple[int, list[str]]:
    """The exit status of ``paper`` and ``scenario`` (docs/commands.md: 0 the job was done,
    1 a run failed or ``check`` and a judged claim does not hold) and the stderr lines naming
    the failed runs and the claims that do not hold (``no``)."""
    from ..cli import EXIT_FAILED, EXIT_OK

    lines = [f"run {f.name} failed: {_short(f.message)}" for f in failures]
    bad = [c for c in checks if c.ok is False]
    lines += [f"claim does not hold: {c.claim} ({c.measured})" for c in bad]
    code = EXIT_FAILED if failures or (check and bad) else EXIT_OK
    return code, lines


def _short(text: str, limit: int = 300) -> str:
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _report(command: str, code: int, lines: list[str], n_runs: int, n_failed: int) -> None:
    import sys

    from ..progress import status
    from .runner import FAILED_SUFFIX

    for line in lines:
        status(f"h2plant {command}: {line}")
    if n_failed and n_failed == n_runs:
        status(f"h2plant {command}: all {n_runs} runs failed (no results: their messages are "
               f"in <experiment>/<case>{FAILED_SUFFIX} and the summary); exit status 1")
    elif n_failed:
        status(f"h2plant {command}: {n_failed} of {n_runs} runs failed (the others' results "
               "are written); exit status 1")
    elif code:
        status(f"h2plant {command}: --check: a judged claim does not hold; exit status 1")
    sys.stderr.flush()


def run(args) -> int:
    import time

    from .. import paramfile
    from ..cli import UserError, new_output_dir
    from ..fmu.find import check_build, up_to_date
    from .analysis import all_checks, summary_markdown, wrap_amplitudes
    from .runner import check_plots, ensure_fmus, fmu_dir, run_scenario, status

    t0 = time.perf_counter()
    sc, exps = _select(args.name)
    cases = _cases(sc, args.current, args.case)
    out = Path(args.out)
    _check_out(out, sc, exps, cases, args.overwrite)
    summary = out / f"summary_{sc.name}.md"
    if summary.is_dir():
        raise UserError(f"--out {out}: {summary} is a folder; expected a file")
    folder = fmu_dir(args.fmu_dir)
    variants = sorted({c.variant(sc.rig) for c in cases})
    # --fmu-dir writable and the C compiler, only when FMUs are to be built; before the
    # params file, whose check of stale FMUs builds their CasADi tables
    check_build(variants, folder, rebuild=args.rebuild)
    params = paramfile.from_args(args, variants, folder)  # checked before any build or run
    status(f"{sc.name}: cases {', '.join(c.name for c in cases)}")
    # before any build, on the up-to-date FMUs already there (again on the ones the run uses)
    ready = {v: folder / f"{v}.fmu" for v in variants}
    check_plots(sc, {v: p for v, p in ready.items() if up_to_date(v, p)})
    run_exps = list(sc.experiments) if exps is None else [sc.experiment(x) for x in exps]
    notes = _overrides(params, sc, run_exps, cases)
    paramfile.note_overrides(params, notes)
    failures: list = []
    with new_output_dir(out):
        fmus = ensure_fmus(variants, folder, rebuild=args.rebuild, jobs=args.jobs)
        results = run_scenario(sc, out, fmus, cases=cases, experiments=exps, jobs=args.jobs,
                               params=params, failures=failures)
    status("drawing the figures ...")
    figs = _figures(sc, results, out)
    checks = all_checks(results, failures, sc)
    judged = [c for c in checks if c.ok is not None]
    amps = wrap_amplitudes(results)
    body = summary_markdown(judged, amps).rstrip("\n").split("\n") if judged or amps else []
    title = f"h2plant scenario {sc.name}: {sc.title}"
    text = _document(
        _header(title, params, time.perf_counter() - t0, "h2plant scenario", notes),
        [f"Cases {', '.join(c.name for c in cases)}; experiments "
         f"{', '.join(e.name for e in run_exps)}."],
        body, _not_judged(checks), _failed_runs(failures))
    summary.write_text(text)
    print(text, end="")
    print(f"\nwrote {len(results)} CSV files, {len(figs)} figures and {summary.name} under "
          f"{out}" + (f"; {len(failures)} run(s) failed" if failures else ""))
    code, lines = exit_status(failures, checks, args.check)
    _report("scenario", code, lines, len(results) + len(failures), len(failures))
    return code


def _write_if_changed(path: Path, data: bytes) -> bool:
    """Write ``data`` to ``path`` unless it already holds exactly that; True if written."""
    if path.is_file() and path.read_bytes() == data:
        return False
    path.write_bytes(data)
    return True


def update_docs(root: Path, out: Path, m: dict) -> tuple[list[Path], list[Path]]:
    """Write docs/paper.md's claims block, docs/figures/<paper figures> and measures.json from a
    ``h2plant paper`` results folder ``out`` with measures ``m``; a file whose content would
    not change is left alone. Returns (the files written, the files already up to date)."""
    import json

    from .analysis import (
        CLAIMS_PAGE,
        MEASURES_FILE,
        PAPER_FIGURES,
        readme_block,
        replace_readme_block,
    )

    docs = root / "docs" / "figures"
    for rel in PAPER_FIGURES.values():
        if not (out / rel).is_file():
            raise UserError(f"--update-docs: {out / rel} was not drawn; expected the paper's "
                            "figure")
    docs.mkdir(parents=True, exist_ok=True)
    changed, same = [], []
    for name, rel in PAPER_FIGURES.items():
        (changed if _write_if_changed(docs / name, (out / rel).read_bytes()) else same).append(
            docs / name)
    text = json.dumps(m, indent=1, sort_keys=True) + "\n"
    p = docs / MEASURES_FILE
    (changed if _write_if_changed(p, text.encode()) else same).append(p)
    readme = root / CLAIMS_PAGE
    # judged from the numbers as written (keys sorted), as tests/test_paper_claims.py reads them,
    # so that the rows come in the same order whatever order the runs finished in
    new = replace_readme_block(readme.read_text(), readme_block(json.loads(text)))
    (changed if _write_if_changed(readme, new.encode()) else same).append(readme)
    return changed, same


def run_paper(args) -> int:
    import json
    import time

    from .. import paramfile
    from ..cli import check_output_dir, new_output_dir
    from ..fmu.find import check_build
    from ..resources import checkout_root
    from .analysis import MEASURES_FILE, judge, measures, summary_markdown, wrap_table
    from .runner import VARIANTS, check_scenarios, ensure_fmus, fmu_dir, run_scenario, status
    from .spec import load_scenario, scenario_names

    t0 = time.perf_counter()
    out = Path(args.out)
    root = checkout_root()
    if args.update_docs:
        if root is None:
            raise UserError("--update-docs: writes docs/paper.md and docs/figures/ of the source "
                            "checkout, but h2plant runs from an installed package")
        if args.params is not None:
            raise UserError(f"--update-docs with --params {args.params}: docs/paper.md and "
                            "docs/figures/ show the model with its own parameters; run one "
                            "or the other")
        from .analysis import CLAIMS_PAGE, readme_claims

        readme_claims((root / CLAIMS_PAGE).read_text())  # markers present, before the runs
    scenarios = [load_scenario(name) for name in scenario_names()]
    for sc in scenarios:
        _check_out(out, sc, None, list(sc.cases), True)
    check_output_dir(out)
    if (out / "summary.md").is_dir():
        raise UserError(f"--out {out}: {out / 'summary.md'} is a folder; expected a file")
    folder = fmu_dir(args.fmu_dir)
    # --fmu-dir writable and the C compiler, only when FMUs are to be built; before the
    # params file, whose check of stale FMUs builds their CasADi tables
    check_build(VARIANTS, folder, rebuild=args.rebuild)
    params = paramfile.from_args(args, VARIANTS, folder)  # checked before any build or run
    notes: dict = {}
    for sc in scenarios:
        notes.update(_overrides(params, sc, sc.experiments, sc.cases))
    paramfile.note_overrides(params, notes)
    results, figs, failures = [], [], []
    with new_output_dir(out):
        fmus = ensure_fmus(VARIANTS, folder, rebuild=args.rebuild, jobs=args.jobs)
        # every scenario's values, and the FMUs' initialisation with them, before the first run
        check_scenarios([(sc, list(sc.cases), list(sc.experiments)) for sc in scenarios],
                        fmus, params)
        for sc in scenarios:
            rs = run_scenario(sc, out, fmus, jobs=args.jobs, params=params, failures=failures,
                              check=False)
            status(f"{sc.name}: drawing the figures ...")
            figs += _figures(sc, rs, out)
            results += rs
    m = measures(results, failures)
    if params:
        m["params"] = {"file": str(params.file), "values": params.values}
    checks = judge(m)
    text = _document(
        _header("h2plant: the paper's experiments", params, time.perf_counter() - t0,
                "h2plant paper", notes),
        summary_markdown(checks, wrap_table(m)).rstrip("\n").split("\n"),
        _failed_runs(failures))
    (out / "summary.md").write_text(text)
    (out / MEASURES_FILE).write_text(json.dumps(m, indent=1, sort_keys=True) + "\n")
    print(text)
    print(f"wrote {len(results)} CSV files, {len(figs)} figures, summary.md and "
          f"{MEASURES_FILE} under {out}" + (f"; {len(failures)} run(s) failed" if failures
                                            else ""))
    if args.update_docs:
        if failures:
            status("h2plant paper: --update-docs: docs/paper.md and docs/figures/ left as they "
                   f"were, {len(failures)} run(s) failed")
        else:
            changed, same = update_docs(root, out, m)
            if changed:
                print(f"updated {len(changed)} of {len(changed) + len(same)} files (docs/paper.md "
                      "claims, docs/figures/): "
                      + ", ".join(str(p.relative_to(root)) for p in changed))
            else:
                print(f"docs/paper.md claims and docs/figures/ are up to date ({len(same)} files "
                      "unchanged)")
    code, lines = exit_status(failures, checks, args.check)
    _report("paper", code, lines, len(results) + len(failures), len(failures))
    return code
