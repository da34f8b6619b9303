"""What ``h2plant calibrate`` writes: the calibrated data set, the report, the history."""

from __future__ import annotations

import datetime
import json
from pathlib import Path

import numpy as np

from .targets import best_current


def _fmt(v) -> str:
    from ..paramfile import show

    return show(float(v))


def write_params(path: Path, values: dict, study, note: str) -> Path:
    """``calibrated.toml``: top-level ``"name" = value`` (SI; the ``--params FILE`` format of
    every command), with a header saying what wrote it."""
    lines = [f"# {note}", f"# study: {study.file.name} ({study.title})",
             f"# written {datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC", ""]
    for k, v in values.items():
        lines.append(f'"{k}" = {float(v)!r}')
    path.write_text("\n".join(lines) + "\n")
    return path


def _margin_cell(margins: dict, key: str) -> tuple[str, bool]:
    sub = {k: v for k, v in margins.items() if k == key or k.startswith(key + " ")}
    if not sub:
        return "not run", False
    ok = all(np.isfinite(v) and v >= 0 for v in sub.values())
    text = "; ".join(f"{k[len(key):].strip() or key}: "
                     f"{'failed' if not np.isfinite(v) else f'{v:+.3f}'}"
                     for k, v in sub.items())
    return text, ok


def report_markdown(study, assumed: dict, chosen: dict, stages: list, final, checks,
                    seconds: float, command: str) -> str:
    """The report: the study as defined before the runs, the data moved, every target's
    margin and verdict (calibration and validation apart), the comfort roads, what was not
    met and what it would take."""
    p_by = {p.name: p for p in study.parameters}
    from ..resources import logical_name

    out = [f"# {study.title}", "",
           f"Written by `{command}` in {seconds / 60:.1f} min; the study is "
           f"`{logical_name(study.file)}`, read before any run. Margins are signed distances "
           "to each target's boundary (>= 0: it holds; a figure's bands in tick spacings, "
           "a claim relative to what it compares, comfort relative to the reference car's "
           "Wk RMS and tyre load).", ""]
    out += ["## The data moved, each inside its plausible range", "",
            "| parameter | assumed | range | search began at | calibrated | change | why the "
            "range |", "|---|---|---|---|---|---|---|"]
    for name, p in p_by.items():
        a, c = assumed[name], chosen.get(name, assumed[name])
        at = ""
        if np.isclose(c, p.low, rtol=1e-6) or np.isclose(c, p.high, rtol=1e-6):
            at = " (at the bound)"
        change = f"{100 * (c - a) / a:+.0f} %" if a else ("0" if c == a else f"from 0 to {_fmt(c)}")
        began = "assumed" if p.start is None else f"{_fmt(p.start)} ({p.start_why})"
        out.append(f"| `{name}` | {_fmt(a)} | {_fmt(p.low)} - {_fmt(p.high)} | {began} | "
                   f"{_fmt(c)}{at} | {change} | {p.why} |")
    out += ["", "## Stages", "", "| stage | targets | candidates | met | wall time |",
            "|---|---|---|---|---|"]
    for st, res in stages:
        wall = sum(r["seconds"] for r in res.history)
        out.append(f"| {st.name} | {', '.join(st.targets)} | {len(res.history)} of "
                   f"{st.budget} | {'yes' if res.met else '**no**'} | {wall / 60:.1f} min |")
    for title, keys in (("Calibration targets (searched on)", study.calibrate),
                        ("Validation targets (never searched on)", study.validate)):
        out += ["", f"## {title}", "", "| target | margin(s) | holds |", "|---|---|---|"]
        for k in keys:
            text, ok = _margin_cell(final.margins, k)
            out.append(f"| {k} | {text} | {'yes' if ok else '**no**'} |")
    if study.relations:
        out += ["", "## Relations between the data", "", "| relation | range | at the chosen set "
                "| holds | why |", "|---|---|---|---|---|"]
        for r in study.relations:
            v = chosen[r.numerator] / chosen[r.denominator]
            out.append(f"| `{r.key}` | {r.low:g} - {r.high:g} | {v:.3f} | "
                       f"{'yes' if r.low <= v <= r.high else '**no**'} | {r.why} |")
    cf = final.comfort
    if cf:
        tol = study.comfort.tyre_load_tolerance
        out += ["", "## Comfort: the H2 car at its best constant current against the reference "
                "car with bars (4-poster, ISO 8608 roads of model/control/campaign.toml)", "",
                "| road | reference Wk RMS [m/s²] | reference tyre load | best H2 current | "
                "its Wk RMS | its tyre load | H2 no less comfortable at tyre load within "
                f"{100 * tol:.0f} % |", "|---|---|---|---|---|---|---|"]
        for road, rows in cf.items():
            if "Ref" not in rows:
                out.append(f"| {road} | failed | | | | | |")
                continue
            wr, tr = rows["Ref"]
            b = best_current(rows, tol)
            if b is None:
                out.append(f"| {road} | {wr:.3f} | {tr:.3f} | none within the tyre load | | | "
                           "**no** |")
            else:
                k, wk, ty = b
                out.append(f"| {road} | {wr:.3f} | {tr:.3f} | {k} A | {wk:.3f} | {ty:.3f} | "
                           f"{'yes' if wk <= wr else '**no**'} |")
    missed = [k for k in study.calibrate if not _margin_cell(final.margins, k)[1]]
    declared = [k for k, v in final.margins.items() if k in study.out_of_reach and not v >= 0]
    searched = [k for k, v in final.margins.items() if k not in study.out_of_reach
                and not v >= 0 and any(k == t or k.startswith(t + " ") for t in study.calibrate)]
    out += ["", "## Not met, and what it would take", ""]
    if not missed:
        out.append("Every calibration target holds.")
    else:
        out.append("Calibration targets missed at the chosen set: " + ", ".join(missed) + "; "
                   + (f"of their margins, {', '.join(searched)} missed although searched on, "
                      if searched else "every margin the search chased holds, ")
                   + (f"{', '.join(declared)} out of reach (below)." if declared else
                      "none declared out of reach."))
        bound = [n for n, p in p_by.items() if n in chosen and (
            np.isclose(chosen[n], p.low, rtol=1e-6) or np.isclose(chosen[n], p.high, rtol=1e-6))]
        if bound:
            out.append("Data at the ends of their ranges (they would have to leave them to go "
                       "further): " + ", ".join(f"`{n}`" for n in bound) + ".")
    if study.out_of_reach:
        out += ["", "Out of reach (declared in the study's `[out_of_reach]` from an earlier run, "
                "not searched on, still judged above and in the claims):", ""]
        out += [f"- {k}: {v}" for k, v in study.out_of_reach.items()]
    if final.failures:
        out += ["", "## Runs that failed at the chosen set", ""]
        out += [f"- {w}: {msg}" for w, msg in final.failures]
    out += ["", "## The claims of `h2plant paper` at the chosen set", ""]
    from ..scenarios.analysis import summary_markdown

    out.append(summary_markdown(checks))
    return "\n".join(out) + "\n"


def history_figure(history: list, path: Path) -> Path:
    """Shortfall of every candidate, by stage (log scale)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.6, 3.6), constrained_layout=True)
    k0 = 0
    for stage in dict.fromkeys(r["stage"] for r in history):
        rs = [r for r in history if r["stage"] == stage]
        y = [max(r["shortfall"], 1e-6) for r in rs]
        ax.semilogy(range(k0, k0 + len(rs)), y, "o-", ms=3, label=f"stage {stage}")
        k0 += len(rs)
    ax.set_xlabel("candidate")
    ax.set_ylabel("shortfall sum max(0, -m)^2")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def read_history(path: Path) -> list:
    if not path.is_file():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
