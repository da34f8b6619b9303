"""The command line as a new user meets it: bad input is refused in one line with exit code 2
before any work, output folders stay untouched, the help is fast, progress is readable in a
log file, and the scenario summary copes with any set of cases.

Fast: no FMU is built except one small test model (range checks of the solver parameters).
"""

from __future__ import annotations

import io
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from h2plant.modeldata import model_dir

H2PLANT = [sys.executable, "-m", "h2plant.cli"]


def h2plant(*args, cwd=None, timeout=120) -> subprocess.CompletedProcess:
    return subprocess.run([*H2PLANT, *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, timeout=timeout)


def refused(*args, match: str, cwd=None) -> str:
    """Run h2plant; it must exit 2 with a one-line error containing ``match``."""
    r = h2plant(*args, cwd=cwd)
    assert r.returncode == 2, (args, r.returncode, r.stdout, r.stderr)
    assert "Traceback" not in r.stderr, r.stderr
    errors = [line for line in r.stderr.splitlines() if ": error: " in line]
    assert len(errors) == 1, r.stderr
    assert match in errors[0], (match, errors[0])
    return errors[0]


def snapshot(folder: Path) -> dict:
    return {p.relative_to(folder).as_posix(): (p.stat().st_mtime_ns, p.read_bytes())
            for p in sorted(folder.rglob("*")) if p.is_file()}


# -- help and registration -----------------------------------------------------------------


def test_help_is_fast_and_imports_no_command_module():
    code = (
        "import sys, time; t = time.perf_counter()\n"
        "from h2plant.cli import main\n"
        "try:\n    main(['--help'])\nexcept SystemExit:\n    pass\n"
        "print('casadi' in sys.modules, 'numpy' in sys.modules, time.perf_counter() - t)\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    casadi, numpy, seconds = r.stdout.split()[-3:]
    assert (casadi, numpy) == ("False", "False")
    assert float(seconds) < 0.5
    for name in ("build-fmu", "paper", "scenario", "plot-valves", "kinematics"):
        assert name in r.stdout


def test_every_command_has_its_help():
    for name in ("build-fmu", "paper", "scenario", "plot-valves", "kinematics"):
        r = h2plant(name, "--help")
        assert r.returncode == 0 and f"usage: h2plant {name}" in r.stdout, r.stderr


def test_python_dash_m_h2plant_is_the_same_command_line():
    ok = subprocess.run([sys.executable, "-m", "h2plant", "paper", "--help"],
                        capture_output=True, text=True, timeout=60)
    assert ok.returncode == 0 and "usage: h2plant paper" in ok.stdout, ok.stderr
    bad = subprocess.run([sys.executable, "-m", "h2plant", "paper", "--no-such-flag"],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "--no-such-flag" in bad.stderr, bad.stderr
    assert "Traceback" not in bad.stderr


def test_a_command_is_one_registry_entry(monkeypatch):
    import types

    from h2plant import cli

    mod = types.ModuleType("h2plant_fake_cmd")
    mod.add_arguments = lambda p: p.add_argument("--n", type=cli.positive_int, default=1)
    mod.run = lambda args: args.n + 40
    monkeypatch.setitem(sys.modules, "h2plant_fake_cmd", mod)
    monkeypatch.setitem(cli.COMMANDS, "fake", cli.Command("h2plant_fake_cmd", "a test"))
    assert cli.main(["fake", "--n", "2"]) == 42
    with pytest.raises(SystemExit) as exc:
        cli.main(["fake", "--n", "0"])
    assert exc.value.code == 2


# -- refused before any work, output untouched ----------------------------------------------


@pytest.mark.parametrize("args, match", [
    (["scenario", "curving", "--current", "1.65"], "1.65: expected a current in the CES valve "
     "range [0.3, 1.6] A"),
    (["scenario", "curving", "--current", "0.29"], "0.29: expected a current in the CES"),
    (["scenario", "curving", "--current", "-1"], "-1: expected a current in the CES"),
    (["scenario", "curving", "--current", "nan"], "nan: expected a current"),
    (["scenario", "curving", "--current", "inf"], "inf: expected a current"),
    (["scenario", "curving", "--current", "abc"], "'abc': expected a current in A"),
    (["scenario", "curving", "--current", "0.3333"], "in steps of 0.001 A"),
    (["scenario", "curving", "--current", "1.0", "1"], "--current: 1.0 A given twice"),
    (["scenario", "curving", "--current", "0.8", "--case", "H2_0.8A"], "repeats --current"),
    (["scenario", "curving", "--case", "H2_1.0"], "--case H2_1.0: expected 'H2_<current>A'"),
    (["scenario", "curving", "--case", "H2_3A"], "(3 A is outside)"),
    (["scenario", "curving", "--case", "Ref_ARB", "Ref_ARB"], "--case Ref_ARB: given twice"),
    (["scenario", "curvin"], "scenario 'curvin': expected one of bump, curving, wrap"),
    (["scenario", "bump", "--jobs", "0"], "'0': expected an integer >= 1"),
    (["paper", "--jobs", "-1"], "'-1': expected an integer >= 1"),
    (["build-fmu", "-j", "0"], "'0': expected an integer >= 1"),
    (["build-fmu", "--variant", "H2Poster", "Foo"],
     "--variant Foo: unknown variant; expected one of H2Poster"),
    (["kinematics", "--travel", "nan"], "'nan': expected a finite number"),
    (["kinematics", "--travel", "0.2"], "expected a value in (0, 0.14] m"),
    (["kinematics", "--points", "1"], "'1': expected an integer in [5, 2001]"),
    (["kinematics", "--points", "1e3"], "'1e3': expected an integer"),
    (["plot-valves", "--points", "0"], "'0': expected an integer in [5, 5001]"),
    (["plot-valves", "--points", "1"], "'1': expected an integer in [5, 5001]"),
    (["plot-valves", "--points", "1000000"], "expected an integer in [5, 5001]"),
    (["plot-valves", "--dpi", "0"], "'0': expected an integer in [20, 1000]"),
])
def test_bad_arguments_are_refused_in_one_line(args, match, tmp_path):
    out = tmp_path / "out"
    refused(*args, "--out", out, match=match)
    assert not out.exists()


def test_plot_valves_needs_an_h2_circuit(tmp_path):
    out = tmp_path / "valves"
    refused("plot-valves", "--circuit", "reference_dampers", "--out", out,
            match="--circuit reference_dampers: expected a Kinetic H2 netlist with a "
            "'valve_group' component")
    assert not out.exists()  # made for the work, removed again


@pytest.mark.parametrize("command", [
    ["scenario", "bump"], ["paper"], ["build-fmu"], ["plot-valves"], ["kinematics"],
])
def test_out_is_an_existing_file(command, tmp_path):
    f = tmp_path / "results.txt"
    f.write_text("keep me")
    refused(*command, "--out", f, match=f"--out {f}: is an existing file; expected a folder")
    refused(*command, "--out", f / "sub", match=f"{f} is an existing file")
    assert f.read_text() == "keep me"


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
@pytest.mark.parametrize("command", [
    ["scenario", "bump"], ["paper"], ["build-fmu"], ["plot-valves"], ["kinematics"],
])
def test_out_in_a_read_only_folder(command, tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        refused(*command, "--out", ro / "x", match="is not writable")
    finally:
        ro.chmod(0o755)
    assert list(ro.iterdir()) == []


@pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="needs Linux /proc")
@pytest.mark.parametrize("command", [["scenario", "bump"], ["build-fmu"], ["kinematics"]])
def test_out_where_nothing_can_be_written(command):
    # /proc refuses new folders even to root: refused before any build, run or sweep
    tic = time.perf_counter()
    refused(*command, "--out", "/proc/h2plant_test_out", match="cannot write there")
    assert time.perf_counter() - tic < 30


def test_scenario_does_not_overwrite_the_papers_results(tmp_path):
    out = tmp_path / "results"
    (out / "bump").mkdir(parents=True)
    (out / "summary.md").write_text("# the paper's results\n")
    (out / "bump" / "z_body.png").write_bytes(b"paper figure")
    before = snapshot(out)
    msg = refused("scenario", "bump", "--current", "0.8", "--out", out,
                  match="holds the results of `h2plant paper`")
    assert "--overwrite" in msg and "H2_0.8A" in msg
    assert snapshot(out) == before


# -- scenario files --------------------------------------------------------------------------


def _scenario(tmp_path, name, old, new, base="bump") -> Path:
    text = (model_dir() / "scenarios" / f"{base}.toml").read_text()
    assert old in text
    path = tmp_path / f"{name}.toml"
    path.write_text(text.replace(old, new, 1))
    return path


BUMP_DT = 'output_interval = { value = 1.0, unit = "ms"'
BUMP_CASES = 'cases = ["H2_0.3A", "H2_0.6A", "H2_1.0A", "H2_1.6A", "Ref_ARB"]'


@pytest.mark.parametrize("name, old, new, match", [
    ("tiny_dt", BUMP_DT, 'output_interval = { value = 1e-9, unit = "s"',
     "field 'experiment[0].output_interval' = 1e-09: expected at least 3e-06 s"),
    ("odd_dt", BUMP_DT, 'output_interval = { value = 0.7, unit = "s"',
     "field 'experiment[0].output_interval' = 0.7: expected a divisor of the duration 3 s"),
    ("no_cases", BUMP_CASES, "cases = []", "field 'scenario.cases' = []: expected at least one"),
    ("twice", BUMP_CASES, 'cases = ["Ref_ARB", "Ref_ARB"]', "expected each case once"),
    ("typo", BUMP_CASES, 'cases = ["Ref_ARBB"]',
     "field 'scenario.cases' = 'Ref_ARBB': expected 'H2_<current>A'"),
    ("plot", 'output = "z_body"', 'output = "z_bodyy"',
     "field 'scenario.plots[0].output' = 'z_bodyy': expected an output of"),
])
def test_bad_scenario_files(tmp_path, name, old, new, match):
    path = _scenario(tmp_path, name, old, new)
    out = tmp_path / "out"
    fmu_dir = tmp_path / "fmus"
    if name == "plot":  # checked on the FMUs' outputs: a stand-in FMU with two outputs
        pytest.importorskip("fmpy")
        fmu_dir.mkdir()
        for v in ("H2Road", "RefRoad"):
            _fake_fmu(fmu_dir / f"{v}.fmu", ["z_body", "az_body"])
    msg = refused("scenario", path, "--out", out, "--fmu-dir", fmu_dir, match=match)
    assert str(path) in msg
    assert "expected expected" not in msg
    assert not out.exists()


def _fake_fmu(path: Path, outputs: list[str]) -> None:
    """A zip with just a modelDescription.xml declaring ``outputs`` and the GUID of an
    up-to-date build (enough for the checks made before any build)."""
    import zipfile

    from h2plant.fmu.build import expected_guid

    vars_ = "".join(
        f'<ScalarVariable name="{n}" valueReference="{i}" causality="output" '
        f'variability="continuous"><Real/></ScalarVariable>' for i, n in enumerate(outputs)
    )
    deps = "".join(f'<Unknown index="{i + 1}"/>' for i in range(len(outputs)))
    xml = (
        '<?xml version="1.0" encoding="UTF-8"?><fmiModelDescription fmiVersion="2.0" '
        f'modelName="{path.stem}" guid="{expected_guid(path.stem)}" '
        f'numberOfEventIndicators="0"><CoSimulation modelIdentifier="{path.stem}"/>'
        f"<ModelVariables>{vars_}</ModelVariables><ModelStructure><Outputs>{deps}</Outputs>"
        "</ModelStructure></fmiModelDescription>"
    )
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("modelDescription.xml", xml)


def test_nan_gain_is_refused(tmp_path):
    path = _scenario(tmp_path, "gain", "gain = -1.0", "gain = nan", base="wrap")
    refused("scenario", path, "--out", tmp_path / "out",
            match="field 'experiment[0].inputs[1].gain' = nan: expected a finite number")


# -- cases and currents ----------------------------------------------------------------------


def test_currents_are_run_as_typed():
    from h2plant.scenarios.spec import h2_case, parse_case

    assert h2_case(0.35).name == "H2_0.35A" and h2_case(0.35).current == 0.35
    assert h2_case(0.35).label == "0.35 A"
    assert h2_case(1).name == "H2_1.0A" and h2_case(1.0).label == "1.0 A"
    assert h2_case(1.04).name == "H2_1.04A" != h2_case(1.0).name
    assert h2_case(0.25 + 0.05).name == "H2_0.3A"  # 0.30000000000000004
    assert parse_case("H2_0.35A").current == 0.35
    assert parse_case("H2_1A") == h2_case(1.0)
    for bad in (0.25, 1.65, -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="CES valve range"):
            h2_case(bad)


def test_current_and_case_together_run_both():
    from h2plant.scenarios.cli import _cases
    from h2plant.scenarios.spec import load_scenario

    sc = load_scenario("curving")
    names = lambda cs: [c.name for c in cs]  # noqa: E731
    assert names(_cases(sc, [0.8], ["H2_1.0A"])) == ["H2_0.8A", "H2_1.0A"]
    assert names(_cases(sc, [0.5, 1.5], None)) == ["H2_0.5A", "H2_1.5A", "Ref_ARB", "Ref_noARB"]
    assert names(_cases(sc, None, ["Ref_ARB"])) == ["Ref_ARB"]
    assert names(_cases(sc, None, None)) == [c.name for c in sc.cases]


# -- the summary judges the cases that ran ---------------------------------------------------


def _result(experiment, case, t, **signals):
    from h2plant.scenarios.runner import RunResult

    names = list(signals)
    return RunResult(experiment, case, t, names, np.c_[tuple(signals.values())], 0.0)


def _curving(case, roll):
    t = np.linspace(0.0, 6.0, 601)
    ramp = np.clip(t - 1.0, 0.0, 1.0)
    phi = 10.0 * t / 32.7  # on a circle of 32.7 m at 10 m/s
    a = {f"alpha_{c}": (0.03 if c[0] == "f" else 0.02) * ramp for c in ("fl", "fr", "rl", "rr")}
    return _result("curving_5deg", case, t, roll=roll * ramp, vx=np.full_like(t, 10.0),
                   ay_body=np.full_like(t, 100.0 / 32.7), x_body=32.7 * np.sin(phi),
                   y_body=32.7 * (1 - np.cos(phi)), **a)


def test_summary_with_the_reference_cars_only():
    from h2plant.scenarios import analysis

    rs = [_curving("Ref_ARB", 0.024), _curving("Ref_noARB", 0.033)]
    checks = analysis.check_curving(rs)
    judged = {c.claim: c for c in checks if c.ok is not None}
    skipped = {c.claim: c.measured for c in checks if c.ok is None}
    assert judged["curving 5 deg: steady roll of the car without ARB in 0.015-0.035 rad"].ok
    assert skipped["curving 5 deg: steady roll ordered car without ARB > car with ARB > H2"] \
        == "not judged: needs an H2 case, which did not run"
    assert "2 more H2 current(s)" in skipped[
        "curving 5 deg: H2 currents differ in the transient (by at least 5 % of the steady roll)"]


def test_summary_with_other_currents():
    from h2plant.scenarios import analysis

    rs = [_curving("H2_0.5A", 0.0126), _curving("H2_1.5A", 0.0126)]
    checks = analysis.check_curving(rs)
    spread = [c for c in checks if "reach the same steady roll" in c.claim]
    assert spread[0].claim.startswith("curving 5 deg: the 2 H2 currents") and spread[0].ok
    order = [c for c in checks if "ordered" in c.claim][0]
    assert order.ok is None and "Ref_noARB and Ref_ARB" in order.measured
    # one H2 case and the reference: the bump claims that compare currents are not judged
    t = np.linspace(0, 3, 301)
    bump = [_result("bump", c, t, z_body=np.exp(-t) * np.sin(8 * t), az_body=np.sin(8 * t))
            for c in ("Ref_ARB", "H2_0.8A")]
    rows = analysis.check_bump(bump)
    assert [r.ok for r in rows] == [None, None, None]  # the peaks: Figs. 13-14's bands
    assert "1 more H2 current(s)" in rows[0].measured
    text = analysis.summary_markdown(rows)
    assert text.count("not judged") == 3 + 3  # measured and verdict columns


def test_wrap_summary_without_the_papers_currents():
    from h2plant.scenarios import analysis

    t = np.linspace(0, 2, 2001)
    rs = [_result("wrap_1Hz", c, t, roll=a * np.sin(2 * np.pi * t))
          for c, a in (("Ref_ARB", 2e-3), ("H2_0.8A", 2e-4))]
    (check,) = analysis.check_wrap(rs)
    assert check.ok and "0.8A 0.20" in check.measured
    (check,) = analysis.check_wrap(rs[:1])
    assert check.ok is None and "an H2 case" in check.measured


def test_claims_that_needed_a_failed_run_say_it_failed():
    from h2plant.scenarios import analysis
    from h2plant.scenarios.runner import RunFailure

    t = np.linspace(0, 3, 301)
    ref = _result("bump", "Ref_ARB", t, z_body=0.12 * np.exp(-t) * np.sin(8 * t),
                  az_body=7 * np.sin(8 * t))
    lost = [RunFailure("bump", "H2_1.6A", "doStep at t = 1.7270 s returned status 2")]
    rows = analysis.all_checks([ref], lost)
    assert [r.measured for r in rows if r.ok is None and r.claim.startswith("bump")] == [
        "not judged: needs 2 more H2 current(s) (the paper: H2_0.3A and H2_1.6A); the run of "
        "H2_1.6A failed"] * 3
    figs = [r for r in rows if r.claim.startswith(("Fig. 13", "Fig. 14"))]
    assert len(figs) == 4 and all(r.ok is None and "H2_1.6A" in r.measured for r in figs)
    assert analysis.all_checks([ref])[0].measured.endswith(", which did not run")
    # an experiment whose every run failed: its claims are still listed, naming the runs
    wrap = [RunFailure("wrap_1Hz", c, "refused") for c in ("Ref_ARB", "H2_1.0A")]
    m = analysis.measures([], wrap)
    assert m["failed"] == {"wrap_1Hz": ["H2_1.0A", "Ref_ARB"]} and analysis.wrap_table(m) == {}
    row, *figs = analysis.judge(m)  # the wrap claim, then Fig. 10's bands (the other
    # figures' experiments were not run at all: no rows)
    assert (row.ok, row.measured) == (None, "not judged: needs Ref_ARB and an H2 case; the runs "
                                            "of H2_1.0A, Ref_ARB failed")
    assert [r.claim[:7] for r in figs] == ["Fig. 10"] * 2 and all(r.ok is None for r in figs)
    assert all("the runs of H2_1.0A, Ref_ARB failed" in r.measured for r in figs)
    rows = analysis.all_checks([], [RunFailure("bump", "H2_1.0A", "x"),
                                    RunFailure("curving_5deg", "Ref_noARB", "x")])
    assert all(r.ok is None and r.measured.startswith("not judged: needs ") for r in rows)
    assert all("the run of H2_1.0A failed" in r.measured for r in rows
               if r.claim.startswith(("Fig. 13", "Fig. 14")))
    assert [r.measured for r in rows if "without ARB in" in r.claim] == [
        "not judged: needs Ref_noARB; the run of Ref_noARB failed"]


def test_summary_sections_are_one_blank_line_apart():
    from h2plant.scenarios.analysis import Check
    from h2plant.scenarios.cli import _document, _failed_runs, _not_judged
    from h2plant.scenarios.runner import RunFailure

    text = _document(["# title", "", "Generated by `h2plant scenario` in 3 s."], ["Cases x."],
                     [], _not_judged([Check("c", "not judged: needs y; the run of y failed",
                                            None)]),
                     _failed_runs([RunFailure("bump", "y", "refused")]))
    assert "\n\n\n" not in text and text.endswith("- bump/y: refused\n")
    assert "Cases x.\n\nClaims not judged" in text


def test_ranges_that_agree_print_one_value():
    from h2plant.scenarios import analysis

    rs = [_curving(c, r) for c, r in (("Ref_ARB", 0.024), ("Ref_noARB", 0.033),
                                      ("H2_0.3A", 0.0126), ("H2_1.6A", 0.01260001))]
    order = [c for c in analysis.check_curving(rs) if "ordered" in c.claim][0]
    assert order.measured.endswith("H2 0.0126 rad") and order.ok
    assert analysis._span([0.0126, 0.0130], ".4f", "rad") == "0.0126-0.0130 rad"


# -- progress (h2plant.progress, below everything that reports progress) --------------------


def test_progress_in_a_log_file_is_plain_lines():
    from h2plant.progress import Progress

    buf = io.StringIO()  # not a terminal
    p = Progress(3, "runs", stream=buf)
    for k in range(3):
        p.step(f"case {k}", ok=k != 1)
    text = buf.getvalue()
    assert "\r" not in text and "  \n" not in text and "#" not in text  # no bar in a log
    lines = text.splitlines()
    assert lines[0] == "runs: 3 to do" and lines[-1].startswith("[3/3] runs, 1 failed ")
    assert lines[-1].endswith("case 2") and len(lines) == 4
    assert "ETA" in lines[1] and "ETA" not in lines[-1]


def test_progress_in_a_log_is_rate_limited_but_ends():
    from h2plant.progress import Progress

    buf = io.StringIO()
    p = Progress(1000, "runs", stream=buf, every=3600.0)
    for _ in range(1000):
        p.step()
    lines = buf.getvalue().splitlines()
    assert lines == ["runs: 1000 to do", lines[-1]] and lines[-1].startswith("[1000/1000] runs")


def test_progress_on_a_terminal_redraws_one_line():
    from h2plant.progress import Progress

    class Tty(io.StringIO):
        def isatty(self):
            return True

    buf = Tty()
    p = Progress(2, "runs", stream=buf)
    p.step("a rather long note for the first step")
    p.step("b")
    text = buf.getvalue()
    assert text.count("\r") == 3 and text.endswith("\n") and text.count("\n") == 1
    assert max(len(s) for s in text.split("\r")) < 200  # no fixed 120-column padding
    assert "[###############               ] 1/2 runs" in text


def test_the_progress_helper_sits_below_the_build_and_the_runner():
    """fmu/build.py and the scenario runner share h2plant.progress; the build no longer
    imports the scenario runner (the circle of issue 27, item 19)."""
    from h2plant import progress
    from h2plant.scenarios import runner
    from h2plant.sweep import driver

    assert runner.Progress is progress.Progress is driver.Progress
    src = Path(progress.__file__).parent
    assert "from ..scenarios" not in (src / "fmu" / "build.py").read_text()
    imports = [line.strip() for line in (src / "progress.py").read_text().splitlines()
               if line.strip().startswith(("import ", "from "))]
    assert imports and not [i for i in imports if i.startswith("from .") or "h2plant" in i]


# -- exit status: one rule --------------------------------------------------------------------


def test_exit_status_rule():
    from h2plant.scenarios.analysis import Check
    from h2plant.scenarios.cli import exit_status
    from h2plant.scenarios.runner import RunFailure

    yes, no, skip = Check("a", "1", True), Check("b", "2", False), Check("c", "", None)
    fail = RunFailure("bump", "H2_1.0A", "doStep at t = 1.7560 s returned status 2")
    assert exit_status([], [yes, skip], check=True) == (0, [])
    code, lines = exit_status([], [yes, no, skip], check=False)
    assert code == 0 and lines == ["claim does not hold: b (2)"]  # a result, listed
    assert exit_status([], [yes, no], check=True)[0] == 1
    code, lines = exit_status([fail], [yes], check=False)
    assert code == 1 and lines == ["run bump/H2_1.0A failed: doStep at t = 1.7560 s returned "
                                   "status 2"]


@pytest.mark.parametrize("command, check", [("paper", True), ("scenario", True),
                                            ("sweep", False)])
def test_every_command_states_the_exit_status_rule(command, check):
    r = h2plant(command, "--help")
    text = " ".join(r.stdout.split())
    assert r.returncode == 0
    assert "exit status: 0 = the command did its job" in text
    assert "1 = a run failed at run time" in text and "2 = usage error" in text
    assert ("--check was given" in text) is check
    if check:
        assert "--check " in text and "--params FILE" in text and "--rebuild" in text


def test_paper_reuses_fmus_and_keeps_the_old_option():
    from h2plant.cli import build_parser

    args = build_parser("paper").parse_args(["paper", "--reuse-fmus"])
    assert args.reuse_fmus and not args.rebuild and not args.check
    args = build_parser("paper").parse_args(["paper", "--rebuild", "--check"])
    assert args.rebuild and args.check
    assert "does nothing" in " ".join(h2plant("paper", "--help").stdout.split())


def test_update_docs_writes_only_what_changes(tmp_path):
    from h2plant.scenarios import analysis
    from h2plant.scenarios.cli import update_docs

    root, out = tmp_path / "root", tmp_path / "results"
    (root / "docs").mkdir(parents=True)
    (root / analysis.CLAIMS_PAGE).write_text(f"intro\n{analysis.README_BEGIN}\nold\n"
                                    f"{analysis.README_END}\n")
    for k, rel in enumerate(analysis.PAPER_FIGURES.values()):
        (out / rel).parent.mkdir(parents=True, exist_ok=True)
        (out / rel).write_bytes(b"png %d" % k)
    m = {"wrap": {"1": {"H2_0.3A": 2e-4, "Ref_ARB": 2e-3}}}
    changed, same = update_docs(root, out, m)
    assert len(changed) == len(analysis.PAPER_FIGURES) + 2 and same == []  # + paper.md, json
    stamp = {p: p.stat().st_mtime_ns for p in changed}
    time.sleep(0.01)
    changed, same = update_docs(root, out, m)
    assert changed == [] and len(same) == len(analysis.PAPER_FIGURES) + 2
    assert all(p.stat().st_mtime_ns == t for p, t in stamp.items())
    (out / "bump" / "z_body.png").write_bytes(b"another figure")
    changed, _ = update_docs(root, out, m)
    assert [p.name for p in changed] == ["bump_z_body.png"]


@pytest.mark.parametrize("args, match", [
    (["paper", "--update-docs", "--params", "p.toml"], "--update-docs with --params p.toml"),
    (["paper", "--params", "nope.toml"], "--params nope.toml: no such file"),
    (["scenario", "bump", "--params", "nope.toml"], "--params nope.toml: no such file"),
    (["sweep", "s.toml", "--out", "o", "--params", "nope.toml"],
     "--params nope.toml: no such file"),
])
def test_params_file_refused_before_any_work(args, match, tmp_path):
    (tmp_path / "s.toml").write_text('variant = "H2"\nscenario = "wrap/wrap_20Hz"\n'
                                     'method = "grid"\nsamples = 2\nkpis = ["roll_peak"]\n'
                                     '[parameters]\n"accumulator.V0" = [5e-4, 1e-3]\n')
    refused(*args, cwd=tmp_path, match=match)
    assert not (tmp_path / "o").exists() and not (tmp_path / "results").exists()


# -- the C compiler, checked first -------------------------------------------------------------


def test_cc_is_split_like_a_shell(monkeypatch):
    from h2plant.fmu import build

    monkeypatch.setenv("CC", "gcc -O0")
    assert build.compiler() == ["gcc", "-O0"]
    monkeypatch.setenv("CC", "'/opt/my cc/bin/gcc' -m64")
    assert build.compiler() == ["/opt/my cc/bin/gcc", "-m64"]
    monkeypatch.setenv("CC", "")
    assert build.compiler() == ["gcc"]
    monkeypatch.setenv("CC", "gcc '-O0")
    with pytest.raises(build.CompilerError, match="CC=\"gcc '-O0\""):
        build.compiler()


@pytest.mark.parametrize("cc, match", [
    ("h2plant-no-such-cc", "C compiler 'h2plant-no-such-cc' (from $CC) not found"),
    ("false", "C compiler 'false' (from $CC) cannot compile a one-line C file (exit 1"),
])
def test_a_missing_compiler_is_one_line_before_any_code_generation(cc, match, tmp_path):
    out = tmp_path / "fmu"
    tic = time.perf_counter()
    r = subprocess.run([*H2PLANT, "build-fmu", "-o", str(out)], capture_output=True,
                       text=True, env={**os.environ, "CC": cc}, timeout=120)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    errors = [line for line in r.stderr.splitlines() if ": error: " in line]
    assert len(errors) == 1 and match in errors[0], r.stderr
    assert "CasADi models" not in r.stderr  # refused before the first model is built
    assert time.perf_counter() - tic < 30
    assert not out.exists()


# -- text ---------------------------------------------------------------------------------------


def test_claim_rows_come_in_one_order_whatever_order_the_runs_finished_in():
    import json

    from h2plant.scenarios import analysis

    t = np.linspace(0, 3, 301)
    bump = [_result("bump", c, t, z_body=k * 0.01 * np.exp(-t) * np.sin(8 * t),
                    az_body=k * np.sin(8 * t)) for c, k in
            (("Ref_ARB", 6.0), ("H2_1.6A", 8.0), ("H2_0.3A", 6.5), ("H2_0.35A", 6.4))]
    curv = [_curving(c, r) for c, r in (("Ref_noARB", 0.033), ("Ref_ARB", 0.024),
                                        ("H2_1.0A", 0.0126))]
    fresh = analysis.judge(analysis.measures(curv + bump))
    stored = json.loads(json.dumps(analysis.measures(curv[::-1] + bump[::-1]), sort_keys=True))
    assert [(c.claim, c.measured) for c in analysis.judge(stored)] == \
        [(c.claim, c.measured) for c in fresh]
    ay = [c.claim for c in fresh if "v^2/R" in c.claim]
    assert ay == ["curving 5 deg (H2_1.0A): steady lateral acceleration = v^2/R",
                  "curving 5 deg (Ref_ARB): steady lateral acceleration = v^2/R"]
    peaks = [c.measured for c in fresh if "bump: peak vertical acceleration" in c.claim][0]
    assert peaks == "0.3 A 6.50, 1.6 A 8.00 m/s²"


def test_claims_not_judged_read_as_english():
    from h2plant.scenarios import analysis

    t = np.linspace(0, 3, 301)
    rows = analysis.check_bump([_result("bump", "Ref_ARB", t, z_body=0.1 * np.sin(t),
                                        az_body=np.sin(t))])
    claims = [r.claim for r in rows if r.ok is None]
    assert claims == [
        "bump: at a low current the displacement oscillates more than at a high current",
        "bump: at a low current the displacement settles later than at a high current",
        "bump: peak vertical acceleration higher at a high current than at a low current"]


def test_a_value_outside_its_range_is_shown_as_typed():
    from h2plant.paramfile import outside_range, show
    from h2plant.scenarios.runner import check_ranges

    class Var:
        def __init__(self, lo, hi, unit):
            self.min, self.max, self.unit = lo, hi, unit

    class Inst:
        vars = {"road.bump_height": Var("-0.5", "0.5", "m"), "solver": Var("0", "6", None),
                "max_step": Var("1e-09", None, "s")}

    with pytest.raises(ValueError) as exc:
        check_ranges({"road.bump_height": 0.7}, Inst())
    assert str(exc.value) == ("road.bump_height = 0.7 m is outside its range: expected a "
                              "value in [-0.5, 0.5] m")
    check_ranges({"road.bump_height": 0.5 * (1 + 1e-13), "max_step": 1e3}, Inst())  # as the FMU
    with pytest.raises(ValueError, match=r"^solver = 7 is outside its range: expected a value "
                                         r"in \[0, 6\]$"):
        check_ranges({"solver": 7}, Inst())
    assert show(0.7) == "0.7" and show(5.0) == "5" and show(1e-6) == "1e-6"
    assert [show(x) for x in (1e12, 2.5e6, 12000.0, 6.1e-4, 0.1 + 0.2, -0.0, 123.456)] == [
        "1e12", "2.5e6", "12000", "6.1e-4", "0.30000000000000004", "-0", "123.456"]
    assert "0.69999999999999996" not in outside_range("x", 0.7, 0, 0.5, "m")


def test_plot_valves_reference_must_be_a_damper(tmp_path):
    out = tmp_path / "valves"
    refused("plot-valves", "--reference", "kinetic_h2", "--out", out,
            match="--reference kinetic_h2: expected a passive damper netlist without CES "
            "'valve_group' components")
    assert not out.exists()


# -- GUIDs from the inputs -------------------------------------------------------------------


def test_guid_is_a_cheap_hash_of_the_inputs():
    from h2plant.fmu import build
    from h2plant.resources import logical_name

    files = {logical_name(p) for p in build.guid_inputs()}
    for f in ("model/vehicle/audi_a6.toml", "model/hydraulics/kinetic_h2.toml",
              "c_src/fmi2_functions.c", "fmu_build/exports.map", "src/h2plant/plant.py",
              "src/h2plant/fmu/build.py", "src/h2plant/fmu/codegen.py"):
        assert f in files
    for f in ("model/scenarios/bump.toml", "src/h2plant/scenarios/cli.py", "src/h2plant/cli.py"):
        assert f not in files
    tic = time.perf_counter()
    guids = {v: build.expected_guid(v) for v in ("H2Poster", "H2Road", "RefPoster", "RefRoad")}
    assert time.perf_counter() - tic < 2.0  # no CasADi graph is built
    assert len(set(guids.values())) == 4
    assert build.expected_guid("H2Poster") == guids["H2Poster"]


# -- solver parameter ranges in the FMU -------------------------------------------------------


@pytest.fixture(scope="module")
def oscillator(tmp_path_factory):
    sys.path.insert(0, str(Path(__file__).parent))
    import fmu_models as M

    from h2plant.fmu.build import build_fmus

    return build_fmus([M.oscillator_spec()], tmp_path_factory.mktemp("osc"))[0].fmu


@pytest.mark.parametrize("name, bad, least", [("rtol", 0.0, 1e-12), ("atol", 0.0, 1e-14)])
def test_zero_tolerances_are_refused(oscillator, name, bad, least):
    from h2plant.fmu.sim import FmuError, FmuInstance

    inst = FmuInstance(oscillator)
    try:
        with pytest.raises(FmuError, match=rf"{name} = 0 .*outside its range"):
            inst.set({name: bad})
        inst.set({name: least})  # the declared minimum itself is accepted
        inst.set({name: least * (1 - 1e-13)})  # and what rounding puts just below it
        with pytest.raises(FmuError, match="outside its range"):
            inst.set({name: least * 0.5})
    finally:
        inst.free()


def test_variant_takes_several_values_and_repeats():
    from h2plant.cli import build_parser

    args = build_parser("build-fmu").parse_args(
        ["build-fmu", "--variant", "H2Poster", "RefPoster", "--variant", "H2Road"]
    )
    assert args.variant == ["H2Poster", "RefPoster", "H2Road"]


def test_a_registered_command_whose_module_is_missing(monkeypatch, capsys):
    from h2plant import cli

    monkeypatch.setitem(cli.COMMANDS, "ghost", cli.Command("h2plant_no_such_module", "gone"))
    with pytest.raises(SystemExit) as exc:
        cli.main(["ghost"])
    assert exc.value.code == 2
    assert "h2plant ghost: error: the command is not available" in capsys.readouterr().err


# -- --params FILE: the file format and its checks (tables as the modelDescription gives them) --


def _tables():
    from h2plant.paramfile import ParamInfo

    inf = float("inf")
    common = {"front.arb_rate": ParamInfo("front.arb_rate", "Real", "N m/rad", 0.0, 1e6),
              "solver": ParamInfo("solver", "Integer", "1", 0.0, 6.0),
              "rtol": ParamInfo("rtol", "Real", "1", 1e-12, 0.1),
              "max_step": ParamInfo("max_step", "Real", "s", 1e-9, inf)}
    h2 = {**common, "accumulator.V0": ParamInfo("accumulator.V0", "Real", "m3", 1e-6, 0.1),
          "accumulator.p0": ParamInfo("accumulator.p0", "Real", "Pa", 1e4, 1e8)}
    return {"H2Poster": h2, "RefPoster": common}


def test_params_file_format(tmp_path):
    from h2plant.paramfile import load_params

    p = tmp_path / "fitted.toml"
    p.write_text('# fitted\n"accumulator.V0" = 6.1e-4   # m3\nfront.arb_rate = 12000\n'
                 'solver = 5\n[accumulator]\np0 = 1.2e6\n')
    assert load_params(p) == {"accumulator.V0": 6.1e-4, "front.arb_rate": 12000.0,
                              "solver": 5.0, "accumulator.p0": 1.2e6}


@pytest.mark.parametrize("text, match", [
    ('"accumulator.V0" = "6e-4"', "field 'accumulator.V0' = '6e-4': expected a number in SI"),
    ('rtol = true', "field 'rtol' = True: expected a number"),
    ('rtol = nan', "field 'rtol' = nan: expected a finite number"),
    ('rtol = -inf', "field 'rtol' = -inf: expected a finite number"),
    ('rtol = [1e-6]', "field 'rtol' = [1e-06]: expected a number"),
    ('rtol = 1e-6\nrtol = 1e-5', "expected valid TOML"),
    ('# nothing', "field '<file>' = {}: expected at least one line"),
    # a table's key and a quoted dotted key are two TOML keys, one FMU parameter: refused
    ('accumulator.V0 = 6e-4\n"accumulator.V0" = 7e-4', "field 'accumulator.V0' = 7e-4: "
     "expected each parameter once: accumulator.V0 is given twice, as a quoted key"),
    ('"accumulator.V0" = 1e-3\n[accumulator]\nV0 = 6e-4', "field 'accumulator.V0' = 6e-4: "
     "expected each parameter once"),
])
def test_params_file_errors_name_file_key_and_value(tmp_path, text, match):
    from h2plant.paramfile import load_params

    p = tmp_path / "p.toml"
    p.write_text(text + "\n")
    with pytest.raises(ValueError) as exc:
        load_params(p)
    assert str(exc.value).startswith(f"{p}: ") and match in str(exc.value), str(exc.value)
    assert "\n" not in str(exc.value)


def test_params_file_not_utf8_names_the_file(tmp_path):
    from h2plant.paramfile import load_params

    p = tmp_path / "latin1.toml"
    p.write_bytes('# r\xe9glage\nrtol = 1e-5\n'.encode("latin-1"))
    with pytest.raises(ValueError) as exc:
        load_params(p)
    assert str(exc.value) == (f"{p}: field '<file>' = 'byte 0xe9 at offset 3': expected a "
                              "UTF-8 text file (TOML)")
    with pytest.raises(FileNotFoundError, match=f"--params {tmp_path}: is a folder; expected"):
        load_params(tmp_path)


@pytest.mark.parametrize("values, match", [
    ({"accumulator.V00": 1e-3}, "field 'accumulator.V00' = 1e-3: expected a parameter of "
     "H2Poster, RefPoster (similar: accumulator.V0, accumulator.p0)"),
    ({"accumulator.V0": 0.7}, "field 'accumulator.V0' = 0.7: expected a value in the range of "
     "accumulator.V0 in H2Poster: [1e-06, 0.1] m3"),
    ({"solver": 4.5}, "field 'solver' = 4.5: expected an integer: solver is an Integer "
     "parameter of H2Poster"),
    ({"rtol": 0.0}, "field 'rtol' = 0: expected a value in the range of rtol in H2Poster: "
     "[1e-12, 0.1]"),
    ({"accumulator.V0": 1e12}, "field 'accumulator.V0' = 1e12: expected a value in the range"),
])
def test_params_checked_against_the_variants_in_use(values, match):
    from h2plant.paramfile import check_params

    with pytest.raises(ValueError) as exc:
        check_params("fitted.toml", values, _tables())
    assert str(exc.value) == f"fitted.toml: {match}" or match in str(exc.value), str(exc.value)


def test_params_apply_where_the_variant_has_them():
    from h2plant.paramfile import check_params

    tables = _tables()
    ps = check_params("fitted.toml", {"accumulator.V0": 6e-4, "front.arb_rate": 12000.0,
                                      "max_step": 1e-3}, tables)
    assert ps.for_variant("H2Poster") == {"accumulator.V0": 6e-4, "front.arb_rate": 12000.0,
                                          "max_step": 1e-3}
    assert ps.for_variant("RefPoster") == {"front.arb_rate": 12000.0, "max_step": 1e-3}
    head = ps.header()
    assert head.startswith("FMU parameters from `fitted.toml` (start values set before "
                           "initialisation")
    assert "`accumulator.V0` = 6e-4" in head and "`front.arb_rate` = 12000" in head
    assert head.endswith("`max_step` = 1e-3; `accumulator.V0` is set only in H2Poster (the "
                         "other variants in use lack it).")
    # what a run sets itself wins, and is noted once
    notes: dict = {}
    start = ps.merged("RefPoster", {"front.arb_rate": 0.0, "rear.arb_rate": 0.0},
                      "case Ref_noARB", notes)
    assert start == {"front.arb_rate": 0.0, "rear.arb_rate": 0.0, "max_step": 1e-3}
    assert notes == {("front.arb_rate", "case Ref_noARB"): 0.0}
    # ... and the summary's header says so beside the value, instead of passing it off as used
    head = ps.header(notes)
    assert "`front.arb_rate` = 12000 (not used: replaced by the value of case Ref_noARB (0))" \
        in head and "`max_step` = 1e-3;" in head
    assert ps.header({("accumulator.V0", "the design points' values (the spec sweeps it)"):
                      None}).startswith("FMU parameters from `fitted.toml` (start values set "
                                        "before initialisation; the model's defaults "
                                        "otherwise): `accumulator.V0` = 6e-4 (not used: "
                                        "replaced by the design points' values (the spec "
                                        "sweeps it)), ")
    # a name only one variant has is refused for a run that uses only the other
    with pytest.raises(ValueError, match="expected a parameter of RefPoster"):
        check_params("fitted.toml", {"accumulator.V0": 6e-4}, {"RefPoster": tables["RefPoster"]})
    empty = check_params("f.toml", {}, tables)
    assert not empty and empty.header() == ""


def test_params_note_names_the_variants_in_use_that_lack_a_value():
    """A file holding only H2 circuit parameters, checked against an H2 and a reference
    variant: the reference car does not get them, and the header says so (compared with the
    variants in use, not with the variants that have some name of the file)."""
    from h2plant.paramfile import check_params

    ps = check_params("p0.toml", {"accumulator.p0": 1.2e6}, _tables())
    assert ps.variants == ("H2Poster", "RefPoster") and ps.for_variant("RefPoster") == {}
    assert ps.header().endswith("`accumulator.p0` = 1.2e6; `accumulator.p0` is set only in "
                                "H2Poster (the other variants in use lack it).")
    both = check_params("p.toml", {"accumulator.p0": 1.2e6, "accumulator.V0": 6e-4},
                        _tables())
    assert both.header().endswith("; `accumulator.p0`, `accumulator.V0` are set only in "
                                  "H2Poster (the other variants in use lack them).")
    assert "set only in" not in check_params("r.toml", {"rtol": 1e-5}, _tables()).header()


# -- run-time failures: RunError (one line, exit 1); any other exception is a bug ------------


def test_only_run_errors_become_one_line_exit_1(monkeypatch, capsys, tmp_path):
    import types

    from h2plant import cli

    mod = types.ModuleType("h2plant_test_failing_command")
    mod.add_arguments = lambda parser: parser.add_argument("--what", default="run")

    def run(args):
        if args.what == "run":
            raise cli.RunError("worker processes died 4 times")
        raise RuntimeError("a bug")

    mod.run = run
    monkeypatch.setitem(sys.modules, mod.__name__, mod)
    monkeypatch.setitem(cli.COMMANDS, "failing", cli.Command(mod.__name__, "fails"))
    assert cli.main(["failing"]) == 1
    assert capsys.readouterr().err == "h2plant failing: error: worker processes died 4 times\n"
    with pytest.raises(RuntimeError, match="a bug"):  # a traceback, not hidden in one line
        cli.main(["failing", "--what", "bug"])


def test_a_failed_compile_is_one_line_naming_its_log(tmp_path):
    from h2plant.cli import RunError
    from h2plant.fmu import build

    src = tmp_path / "broken.c"
    src.write_text("int f(void) { return 1 }\n" + "/* padding */\n" * 50)
    log = tmp_path / "broken.log"
    cmd = [*build.check_compiler(), "-c", str(src), "-o", str(tmp_path / "broken.o")]
    with pytest.raises(build.BuildError) as exc:
        build._run(cmd, tmp_path, "compiling broken.c", log)
    text = str(exc.value)
    assert isinstance(exc.value, RunError) and "\n" not in text
    assert text.startswith("compiling broken.c failed (exit 1): ") and "error" in text
    assert text.endswith(f"; the whole output is in {log}")
    assert log.read_text().startswith(" ".join(cmd)) and "broken.c:1" in log.read_text()
