"""The commands on the real FMUs, as a new user meets them (issue 27, part B): a run that fails
at run time is recorded and the others are kept, one exit-status rule (0 job done, 1 a run
failed or --check and a claim does not hold, 2 usage), ``--params FILE`` checked before
anything runs and applied where the variant has the parameter, FMUs reused when up to date,
the sweep's resume and analysis reports, and the examples from any folder.

Short runs (0.3 s of the bump, 0.1 s of the 20 Hz wrap) on the session's FMUs.
"""

from __future__ import annotations

import os
import runpy
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from h2plant.modeldata import model_dir

H2PLANT = [sys.executable, "-m", "h2plant.cli"]


def h2plant(*args, cwd=None, timeout=300) -> subprocess.CompletedProcess:
    return subprocess.run([*H2PLANT, *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, timeout=timeout)


@pytest.fixture(scope="module")
def fmu_dir(built_fmus) -> Path:
    return Path(built_fmus["H2Road"]).parent


@pytest.fixture
def short_bump(tmp_path) -> Path:
    """The paper's bump, 0.3 s (the front wheels reach it at 0.28 s), cases H2 1.0 A and Ref."""
    text = (model_dir() / "scenarios" / "bump.toml").read_text()
    old_d = 'duration = { value = 3.0, unit = "s"'
    old_c = 'cases = ["H2_0.3A", "H2_0.6A", "H2_1.0A", "H2_1.6A", "Ref_ARB"]'
    assert old_d in text and old_c in text
    path = tmp_path / "short_bump.toml"
    path.write_text(text.replace(old_d, 'duration = { value = 0.3, unit = "s"')
                    .replace(old_c, 'cases = ["H2_1.0A", "Ref_ARB"]'))
    return path


def _errors(stderr: str) -> list[str]:
    return [line for line in stderr.splitlines() if ": error: " in line]


# -- scenario: a failed run is recorded, the others are kept; --params ------------------------


def test_scenario_keeps_the_finished_runs_when_one_fails(fmu_dir, short_bump, tmp_path):
    """accumulator.p0 above the static circuit pressure: the H2 car refuses to initialise (a
    run-time failure), the reference car (which has no accumulator) runs with v0 from the
    same file."""
    params = tmp_path / "fitted.toml"
    params.write_text('"accumulator.p0" = 2.5e6   # Pa, above circuit.p_static\nv0 = 11.0\n')
    out = tmp_path / "out"
    (out / "bump").mkdir(parents=True)
    (out / "bump" / "H2_1.0A.csv").write_text("an earlier run's result\n")
    r = h2plant("scenario", short_bump, "--out", out, "--fmu-dir", fmu_dir, "--params", params,
                "-j", "2")
    assert r.returncode == 1, r.stderr
    assert "Traceback" not in r.stderr and not _errors(r.stderr)
    assert "reusing the up-to-date FMUs H2Road, RefRoad" in r.stderr  # nothing rebuilt
    failed = [line for line in r.stderr.splitlines() if " failed: " in line]
    assert len(failed) == 1 and failed[0].startswith(
        "h2plant scenario: run bump/H2_1.0A failed: ") and "accumulator.p0 < circuit.p_static" \
        in failed[0]
    assert r.stderr.rstrip().endswith("1 of 2 runs failed (the others are written); exit "
                                      "status 1")
    ref = np.loadtxt(out / "bump" / "Ref_ARB.csv", delimiter=",", skiprows=1)
    header = (out / "bump" / "Ref_ARB.csv").read_text().split("\n", 1)[0].split(",")
    assert ref.shape[0] == 301 and ref[0, header.index("vx")] == pytest.approx(11.0, abs=1e-9)
    note = (out / "bump" / "H2_1.0A.failed.txt").read_text()
    assert note.startswith("bump/H2_1.0A failed: ") and "p_static" in note
    assert not (out / "bump" / "H2_1.0A.csv").exists()  # the earlier result is not passed off
    summary = (out / "summary_short_bump.md").read_text()
    assert f"FMU parameters from `{params}`" in summary and "`v0` = 11" in summary
    assert "(`accumulator.p0` only where the variant has it)" in summary
    assert "Runs that failed (1;" in summary and "- bump/H2_1.0A: " in summary
    assert summary in r.stdout


def test_scenario_claims_are_results_unless_check(fmu_dir, short_bump, tmp_path):
    """Ref_ARB over 0.3 s: the body has barely moved, so the paper's peak bands do not hold:
    "no" rows and exit 0; with --check, exit 1."""
    out = tmp_path / "out"
    r = h2plant("scenario", short_bump, "--case", "Ref_ARB", "--out", out, "--fmu-dir", fmu_dir,
                "-j", "1")
    assert r.returncode == 0, r.stderr
    assert "| **no** |" in r.stdout
    listed = [line for line in r.stderr.splitlines() if "claim does not hold: " in line]
    assert len(listed) == 2 and "largest vertical displacement peak" in listed[1]
    r = h2plant("scenario", short_bump, "--case", "Ref_ARB", "--out", out, "--fmu-dir", fmu_dir,
                "-j", "1", "--check")
    assert r.returncode == 1 and not _errors(r.stderr), r.stderr
    assert "--check: a judged claim does not hold; exit status 1" in r.stderr
    assert (out / "bump" / "Ref_ARB.csv").is_file()


@pytest.mark.parametrize("body, case, match", [
    ('"accumulator.V0" = 6e-4', "Ref_ARB", "field 'accumulator.V0' = 0.0006: expected a "
     "parameter of RefRoad"),
    ('"road.bump_height" = 0.7', "Ref_ARB", "field 'road.bump_height' = 0.7: expected a value "
     "in the range of road.bump_height in RefRoad: [-0.5, 0.5] m"),
    ('"accumulator.V00" = 6e-4', "H2_1.0A", "(similar: accumulator.V0"),
    ('solver = 4.5', "H2_1.0A", "expected an integer: solver is an Integer parameter"),
])
def test_bad_params_are_refused_before_anything_runs(fmu_dir, short_bump, tmp_path, body, case,
                                                     match):
    params = tmp_path / "p.toml"
    params.write_text(body + "\n")
    out = tmp_path / "out"
    r = h2plant("scenario", short_bump, "--case", case, "--out", out, "--fmu-dir", fmu_dir,
                "--params", params, timeout=120)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    (err,) = _errors(r.stderr)
    assert f"{params}: " in err and match in err, err
    assert "runs: " not in r.stderr and not out.exists()


def test_scenario_value_out_of_range_is_shown_as_typed(fmu_dir, short_bump, tmp_path):
    path = tmp_path / "high_bump.toml"
    path.write_text(short_bump.read_text().replace(
        '"road.bump_height" = { value = 0.1,', '"road.bump_height" = { value = 0.7,'))
    r = h2plant("scenario", path, "--out", tmp_path / "out", "--fmu-dir", fmu_dir, timeout=120)
    assert r.returncode == 2, r.stderr
    (err,) = _errors(r.stderr)
    assert "experiment bump, case H2_1.0A: road.bump_height = 0.7 m is outside its range: " \
        "expected a value in [-0.5, 0.5] m" in err and "0.69999" not in err


def test_run_scenario_records_a_step_the_fmu_discards(built_fmus, short_bump, tmp_path):
    """The stall guard at 1 us on the H2 car only (a ParamSet for H2Road): its first doStep is
    discarded; the reference car's run is kept. Without ``failures`` the first failure raises,
    as before."""
    from h2plant.paramfile import ParamSet
    from h2plant.scenarios.runner import run_scenario
    from h2plant.scenarios.spec import load_scenario

    sc = load_scenario(short_bump)
    params = ParamSet(Path("stall.toml"), {"max_step_wall_time": 1e-6},
                      {"max_step_wall_time": ("H2Road",)})
    failures: list = []
    rs = run_scenario(sc, tmp_path / "a", built_fmus, jobs=1, params=params, failures=failures)
    assert [r.case for r in rs] == ["Ref_ARB"] and rs[0].t[-1] == pytest.approx(0.3)
    (f,) = failures
    assert (f.experiment, f.case) == ("bump", "H2_1.0A")
    assert f.message.startswith("doStep at t = 0.0000 s returned status") and "stall guard" \
        in f.message
    assert (tmp_path / "a" / "bump" / "H2_1.0A.failed.txt").is_file()
    with pytest.raises(RuntimeError, match="stall guard"):
        run_scenario(sc, tmp_path / "b", built_fmus, jobs=1, params=params)


def test_up_to_date_fmus_are_reused(built_fmus):
    from h2plant.fmu.find import ensure_fmus, up_to_date

    before = {v: p.stat().st_mtime_ns for v, p in built_fmus.items()}
    said: list[str] = []
    paths = ensure_fmus(list(built_fmus), Path(built_fmus["H2Poster"]).parent, log=said.append)
    assert paths == built_fmus and all(up_to_date(v, p) for v, p in paths.items())
    assert {v: p.stat().st_mtime_ns for v, p in paths.items()} == before
    assert said == [f"reusing the up-to-date FMUs {', '.join(built_fmus)} in "
                    f"{Path(built_fmus['H2Poster']).parent}"]


# -- sweep: resume, too few runs, figure names, plain log lines, --params ---------------------


SPEC = """
variant = "H2"
scenario = "wrap/wrap_20Hz"
method = "grid"
samples = {samples}
duration = 0.1
kpis = ["roll_amplitude", "pressure_peak"]
[parameters]
{parameter}
"""


def test_sweep_reports_what_it_did_and_what_it_could_not_estimate(fmu_dir, tmp_path):
    spec = tmp_path / "p0.toml"
    spec.write_text(textwrap.dedent(SPEC.format(
        samples=2, parameter='"accumulator.p0" = { values = [1.0e6, 2.5e6] }')))
    out = tmp_path / "out"
    args = ("sweep", spec, "--out", out, "--fmu-dir", fmu_dir, "-j", "2")
    r = h2plant(*args)
    assert r.returncode == 1 and not _errors(r.stderr), r.stderr
    assert "#" not in r.stderr  # a log gets plain lines, not a bar
    assert "ran 2 runs in " in r.stderr and "1 failed" in r.stderr
    assert "failed: run 1 wrap/wrap_20Hz: initialisation refused" in r.stderr
    text = (out / "sensitivity.md").read_text()
    assert "nan" not in text and "No index could be estimated:" in text
    assert "- wrap/wrap_20Hz, roll_amplitude: too few successful runs: 1; the linear fit of 1 " \
        "parameter(s) needs at least 3." in text
    assert (out / "scatter_wrap_20Hz.png").is_file() and not list(out.glob("tornado_*"))
    # the same command again: nothing to run, and it says why the exit status is still 1
    r = h2plant(*args)
    assert r.returncode == 1, r.stderr
    assert "0 runs" not in r.stderr and "running the other 0" not in r.stderr
    assert f"nothing to run: {out}/results.parquet holds all 2 runs of the spec, 1 of them " \
        "stored as failed by an earlier sweep (--retry-failed runs them again)" in r.stderr
    assert "failed: run 1 wrap/wrap_20Hz (stored by an earlier sweep): " in r.stderr


def test_sweep_with_params_and_figures_named_as_readme_says(fmu_dir, tmp_path):
    spec = tmp_path / "v0.toml"
    spec.write_text(textwrap.dedent(SPEC.format(
        samples=3, parameter='"accumulator.V0" = [5e-4, 1.2e-3]')))
    params = tmp_path / "fitted.toml"
    params.write_text('"accumulator.p0" = 1.2e6\n"accumulator.V0" = 9e-4\n')
    out = tmp_path / "out"
    r = h2plant("sweep", spec, "--out", out, "--fmu-dir", fmu_dir, "-j", "2", "--params", params)
    assert r.returncode == 0, r.stderr
    assert "accumulator.V0 swept by the spec: the design points' values are used" in r.stderr
    assert (out / "tornado_wrap_20Hz.png").is_file() and (out / "scatter_wrap_20Hz.png").is_file()
    text = (out / "sensitivity.md").read_text()
    assert f"FMU parameters from `{params}`" in text and "| wrap/wrap_20Hz |" in text
    from h2plant.sweep.store import read_results

    rows = read_results(out).to_pylist()
    assert len(rows) == 3 and all(r["status"] == "ok" for r in rows)
    assert sorted(r["accumulator.V0"] for r in rows) == pytest.approx([5e-4, 8.5e-4, 1.2e-3])


def test_figure_names():
    from types import SimpleNamespace as NS

    from h2plant.sweep.figures import figure_name

    spec = NS(experiments=[NS(key="wrap/wrap_1Hz"), NS(key="bump/bump"), NS(key="control/bump"),
                           NS(key="control/iso_C_20")])
    assert [figure_name(spec, e.key) for e in spec.experiments] == [
        "wrap_1Hz", "bump_bump", "control_bump", "iso_C_20"]


# -- the examples run from any folder ---------------------------------------------------------


def test_example_finds_the_fmus_as_the_commands_do(built_fmus, tmp_path, monkeypatch, capsys):
    """examples/batch_constant_currents.py from another folder, without a path: it finds the
    FMU through h2plant.fmu.find (here pointed at the session's FMUs, as --fmu-dir would)."""
    from h2plant.fmu import find
    from h2plant.resources import checkout_root

    root = checkout_root()
    if root is None:
        pytest.skip("the examples live in the checkout")
    folder = Path(built_fmus["H2Poster"]).parent
    monkeypatch.setattr(find, "fmu_dir", lambda root=None: Path(root) if root else folder)
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "argv", ["batch_constant_currents.py"])
    runpy.run_path(str(root / "examples" / "batch_constant_currents.py"), run_name="__main__")
    lines = capsys.readouterr().out.splitlines()
    assert [ln.split(":")[0] for ln in lines] == ["0.3 A", "0.6 A", "1.0 A", "1.6 A"]
    wk = [float(ln.split("Wk RMS ")[1].split()[0]) for ln in lines]
    assert all(0.3 < w < 3.0 for w in wk)
    r = subprocess.run([sys.executable, str(root / "examples" / "batch_constant_currents.py"),
                        "no/such.fmu"], capture_output=True, text=True, cwd=tmp_path,
                       timeout=120, env={**os.environ})
    assert r.returncode == 1 and "no/such.fmu: no such file; expected the H2Poster FMU" in \
        r.stderr and "Traceback" not in r.stderr
