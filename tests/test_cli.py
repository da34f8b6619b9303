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
    # the peak bands (Figs. 13-14) are two-sided: 1 m/s² and 0.8 m are outside them
    assert [r.ok for r in rows] == [None, None, None, False, False]
    assert all(r.why for r in rows[3:])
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


def test_ranges_that_agree_print_one_value():
    from h2plant.scenarios import analysis

    rs = [_curving(c, r) for c, r in (("Ref_ARB", 0.024), ("Ref_noARB", 0.033),
                                      ("H2_0.3A", 0.0126), ("H2_1.6A", 0.01260001))]
    order = [c for c in analysis.check_curving(rs) if "ordered" in c.claim][0]
    assert order.measured.endswith("H2 0.0126 rad") and order.ok
    assert analysis._span([0.0126, 0.0130], ".4f", "rad") == "0.0126-0.0130 rad"


# -- progress ------------------------------------------------------------------------------


def test_progress_in_a_log_file_is_plain_lines():
    from h2plant.scenarios.runner import Progress

    buf = io.StringIO()  # not a terminal
    p = Progress(3, "runs", stream=buf)
    for k in range(3):
        p.step(f"case {k}")
    text = buf.getvalue()
    assert "\r" not in text and "  \n" not in text
    lines = text.splitlines()
    assert lines[0] == "runs: 3 to do" and lines[-1].startswith("[3/3] runs ")
    assert lines[-1].endswith("case 2") and len(lines) == 4


def test_progress_on_a_terminal_redraws_one_line():
    from h2plant.scenarios.runner import Progress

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
