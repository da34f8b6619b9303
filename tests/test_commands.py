"""The commands on the real FMUs, as a new user meets them (issue 27, part B): a run that fails
at run time is recorded and the others are kept, one exit-status rule (0 job done, 1 a run
failed or --check and a claim does not hold, 2 usage), ``--params FILE`` checked before
anything runs and applied where the variant has the parameter, FMUs reused when up to date,
the sweep's resume and analysis reports, and the examples from any folder.

Short runs (0.3 s of the bump, 0.1 s of the 20 Hz wrap) on the session's FMUs; ``paper`` runs
on a copy of ``model/`` (symlinks: the FMUs' GUIDs are unchanged) whose only scenario is the
short bump.
"""

from __future__ import annotations

import os
import re
import runpy
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from h2plant.modeldata import model_dir

H2PLANT = [sys.executable, "-m", "h2plant.cli"]


def h2plant(*args, cwd=None, timeout=300, env=None) -> subprocess.CompletedProcess:
    return subprocess.run([*H2PLANT, *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, timeout=timeout, env=env)


@pytest.fixture(scope="module")
def fmu_dir(built_fmus) -> Path:
    return Path(built_fmus["H2Road"]).parent


def _short_bump_text() -> str:
    """The paper's bump, 0.3 s (the front wheels reach it at 0.28 s), cases H2 1.0 A and Ref."""
    text = (model_dir() / "scenarios" / "bump.toml").read_text()
    old_d = 'duration = { value = 3.0, unit = "s"'
    old_c = 'cases = ["H2_0.3A", "H2_0.6A", "H2_1.0A", "H2_1.6A", "Ref_ARB"]'
    assert old_d in text and old_c in text
    return (text.replace(old_d, 'duration = { value = 0.3, unit = "s"')
            .replace(old_c, 'cases = ["H2_1.0A", "Ref_ARB"]'))


@pytest.fixture
def short_bump(tmp_path) -> Path:
    path = tmp_path / "short_bump.toml"
    path.write_text(_short_bump_text())
    return path


@pytest.fixture(scope="module")
def paper_model(tmp_path_factory) -> dict:
    """An environment whose ``model/`` is the checkout's (file by file symlinks, so the FMUs'
    GUIDs are the same) with one scenario, the short bump: ``h2plant paper`` in seconds."""
    src = model_dir()
    root = tmp_path_factory.mktemp("paper_model") / "model"
    for folder, _, files in os.walk(src):
        rel = Path(folder).relative_to(src)
        if rel.parts[:1] == ("scenarios",):
            continue
        (root / rel).mkdir(parents=True, exist_ok=True)
        for f in files:
            (root / rel / f).symlink_to(Path(folder) / f)
    (root / "scenarios").mkdir()
    (root / "scenarios" / "bump.toml").write_text(_short_bump_text())
    return {**os.environ, "H2PLANT_MODEL_DIR": str(root)}


def _errors(stderr: str) -> list[str]:
    return [line for line in stderr.splitlines() if ": error: " in line]


def _mtimes(folder: Path) -> dict:
    return {p.name: p.stat().st_mtime_ns for p in sorted(folder.glob("*.fmu"))}


# -- scenario: a failed run is recorded, the others are kept; --params ------------------------


def test_scenario_keeps_the_finished_runs_when_one_fails(fmu_dir, short_bump, tmp_path,
                                                        monkeypatch, capsys):
    """The H2 car's run fails at run time (its doStep refused, as the FMU does when a step
    collapses; here a stand-in for the real failure, which test_run_scenario_records_a_step_
    the_fmu_discards makes the FMU give): the reference car's run is kept, with v0 from the
    params file; the file's bump height is replaced by the experiment's, which the summary says
    beside the value."""
    from h2plant import cli
    from h2plant.scenarios import runner

    real = runner.run_case

    def run_case(fmu, rig, experiment, case, *args):
        if case.name == "H2_1.0A":
            raise RuntimeError(f"{experiment.name}/{case.name}: doStep at t = 0.2950 s returned "
                               "status 2: step size 1.45e-13 s below the minimum")
        return real(fmu, rig, experiment, case, *args)

    used: dict = {}
    real_start = runner.start_values

    def start_values(experiment, case, inst, base=None):
        used[case.name] = real_start(experiment, case, inst, base)
        return used[case.name]

    monkeypatch.setattr(runner, "run_case", run_case)
    monkeypatch.setattr(runner, "start_values", start_values)
    params = tmp_path / "fitted.toml"
    params.write_text('"accumulator.p0" = 1.2e6\nv0 = 11.0\n"road.bump_height" = 0.11\n')
    out = tmp_path / "out"
    (out / "bump").mkdir(parents=True)
    (out / "bump" / "H2_1.0A.csv").write_text("an earlier run's result\n")
    code = cli.main(["scenario", str(short_bump), "--out", str(out), "--fmu-dir", str(fmu_dir),
                     "--params", str(params), "-j", "1"])
    err = capsys.readouterr().err
    assert code == 1 and not _errors(err), err
    assert "reusing the up-to-date FMUs H2Road, RefRoad" in err  # nothing rebuilt
    assert f"--params {params}: road.bump_height = 0.11 is replaced by the value of experiment " \
        "bump (0.1)" in err
    failed = [line for line in err.splitlines() if " failed: " in line]
    assert failed == ["h2plant scenario: run bump/H2_1.0A failed: doStep at t = 0.2950 s "
                      "returned status 2: step size 1.45e-13 s below the minimum"]
    assert err.rstrip().endswith("1 of 2 runs failed (the others' results are written); exit "
                                 "status 1")
    ref = np.loadtxt(out / "bump" / "Ref_ARB.csv", delimiter=",", skiprows=1)
    header = (out / "bump" / "Ref_ARB.csv").read_text().split("\n", 1)[0].split(",")
    assert ref.shape[0] == 301 and ref[0, header.index("vx")] == pytest.approx(11.0, abs=1e-9)
    assert used["Ref_ARB"]["road.bump_height"] == 0.1 and used["Ref_ARB"]["v0"] == 11.0
    assert "accumulator.p0" not in used["Ref_ARB"]
    note = (out / "bump" / "H2_1.0A.failed.txt").read_text()
    assert note.startswith("bump/H2_1.0A failed: doStep at t = 0.2950 s")
    assert not (out / "bump" / "H2_1.0A.csv").exists()  # the earlier result is not passed off
    summary = (out / "summary_short_bump.md").read_text()
    assert f"FMU parameters from `{params}`" in summary and "`v0` = 11," in summary
    assert "`road.bump_height` = 0.11 (not used: replaced by the value of experiment bump (0.1))" \
        in summary
    assert "; `accumulator.p0` is set only in H2Road (the other variants in use lack it)." \
        in summary
    assert "Runs that failed (1;" in summary and "- bump/H2_1.0A: doStep at t = " in summary
    assert "needs 2 more H2 current(s) (the paper: H2_0.3A and H2_1.6A); the run of H2_1.0A " \
        "failed" in summary
    assert "\n\n\n" not in summary


def test_every_run_failed(fmu_dir, short_bump, tmp_path):
    """The stall guard at 1 us (both cars): every first doStep is discarded, in the worker
    processes. Exit 1, said as such; the summary lists the claims as not judged because those
    runs failed, in sections one blank line apart."""
    params = tmp_path / "stall.toml"
    params.write_text("max_step_wall_time = 1e-6\n")
    out = tmp_path / "out"
    r = h2plant("scenario", short_bump, "--out", out, "--fmu-dir", fmu_dir, "--params", params,
                "-j", "2")
    assert r.returncode == 1 and not _errors(r.stderr), r.stderr
    assert r.stderr.rstrip().endswith("all 2 runs failed (no results: their messages are in "
                                      "<experiment>/<case>.failed.txt and the summary); exit "
                                      "status 1")
    assert "the others" not in r.stderr
    summary = (out / "summary_short_bump.md").read_text()
    assert "\n\n\n" not in summary and "| claim" not in summary
    assert "- Fig. 14 (bump, az_body, axis -10 to 10, tick 5): largest value in (5, 10]: needs " \
        "H2_0.3A and H2_0.6A and H2_1.0A and H2_1.6A and Ref_ARB; the runs of H2_1.0A, Ref_ARB " \
        "failed" in summary
    assert "did not run" not in summary
    assert sorted(p.name for p in (out / "bump").iterdir()) == ["H2_1.0A.failed.txt",
                                                               "Ref_ARB.failed.txt"]


def test_values_the_fmu_refuses_to_initialise_with_are_a_usage_error(fmu_dir, short_bump,
                                                                     tmp_path):
    """accumulator.p0 above circuit.p_static: every H2 run would fail at its initialisation.
    Refused in one line, exit 2, before any run (the FMU is initialised once in the check)."""
    params = tmp_path / "fitted.toml"
    params.write_text('"accumulator.p0" = 2.5e6   # Pa, above circuit.p_static\n')
    out = tmp_path / "out"
    r = h2plant("scenario", short_bump, "--out", out, "--fmu-dir", fmu_dir, "--params", params,
                "-j", "2", timeout=120)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    (err,) = _errors(r.stderr)
    assert err == (f"h2plant scenario: error: {short_bump}: experiment bump, case H2_1.0A: "
                   f"H2Road refuses to initialise with the values of --params {params}: "
                   "fmi2ExitInitializationMode: the parameters violate the relation "
                   "'accumulator.p0 < circuit.p_static': change them before initialisation")
    assert "runs: " not in r.stderr and not out.exists()


def test_scenario_claims_are_results_unless_check(fmu_dir, short_bump, tmp_path):
    """Ref_ARB over 0.3 s, the figures plotting Ref_ARB alone: the body has barely moved, so
    the bands of Figs. 13-14 do not hold: "no" rows and exit 0; with --check, exit 1."""
    text = short_bump.read_text()
    for out_name in ("z_body", "az_body"):
        old = f'output = "{out_name}"\ncases = ["H2_1.0A", "Ref_ARB"]'
        assert old in text
        text = text.replace(old, f'output = "{out_name}"\ncases = ["Ref_ARB"]')
    short_bump.write_text(text)
    out = tmp_path / "out"
    r = h2plant("scenario", short_bump, "--case", "Ref_ARB", "--out", out, "--fmu-dir", fmu_dir,
                "-j", "1")
    assert r.returncode == 0, r.stderr
    assert "| **no** |" in r.stdout
    listed = [line for line in r.stderr.splitlines() if "claim does not hold: " in line]
    assert len(listed) == 4 and all("(bump, " in line for line in listed), listed
    assert "Fig. 13 (bump, z_body" in listed[0] and "largest value in (0.1, 0.15]" in listed[0]
    r = h2plant("scenario", short_bump, "--case", "Ref_ARB", "--out", out, "--fmu-dir", fmu_dir,
                "-j", "1", "--check")
    assert r.returncode == 1 and not _errors(r.stderr), r.stderr
    assert "--check: a judged claim does not hold; exit status 1" in r.stderr
    assert (out / "bump" / "Ref_ARB.csv").is_file()


@pytest.mark.parametrize("body, case, match", [
    ('"accumulator.V0" = 6e-4', "Ref_ARB", "field 'accumulator.V0' = 6e-4: expected a "
     "parameter of RefRoad"),
    ('"road.bump_height" = 0.7', "Ref_ARB", "field 'road.bump_height' = 0.7: expected a value "
     "in the range of road.bump_height in RefRoad: [-0.12, 0.12] m"),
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
        "expected a value in [-0.12, 0.12] m" in err and "0.69999" not in err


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


def _not_writable(monkeypatch, folder: Path) -> None:
    """``folder`` refuses writing, as a read-only folder does to a user (the tests run as root,
    who writes anywhere)."""
    real = os.access

    def access(path, mode, *args, **kwargs):
        if Path(path) == folder and mode & os.W_OK:
            return False
        return real(path, mode, *args, **kwargs)

    monkeypatch.setattr(os, "access", access)


def test_a_read_only_fmu_folder_is_fine_while_nothing_is_built(fmu_dir, short_bump, tmp_path,
                                                                monkeypatch, capsys):
    from h2plant import cli

    _not_writable(monkeypatch, fmu_dir)
    before = _mtimes(fmu_dir)
    code = cli.main(["scenario", str(short_bump), "--case", "Ref_ARB", "--out",
                     str(tmp_path / "out"), "--fmu-dir", str(fmu_dir), "-j", "1"])
    err = capsys.readouterr().err
    assert code == 0 and not _errors(err), err
    assert (tmp_path / "out" / "bump" / "Ref_ARB.csv").is_file() and _mtimes(fmu_dir) == before
    # an FMU to build there: refused at once, before any model is built
    empty = tmp_path / "empty"
    empty.mkdir()
    _not_writable(monkeypatch, empty)
    code = cli.main(["scenario", str(short_bump), "--case", "Ref_ARB", "--out",
                     str(tmp_path / "out2"), "--fmu-dir", str(empty)])
    err = capsys.readouterr().err
    assert code == 2 and err == (f"h2plant scenario: error: --fmu-dir {empty}: folder {empty} "
                                 "is not writable\n")
    assert not (tmp_path / "out2").exists()


def test_the_compiler_is_checked_before_the_params_file_of_fmus_to_build(short_bump, tmp_path):
    """No FMU yet: the compiler is the first thing refused, before the params file's check
    builds the variants' tables (seconds of CasADi) and finds its unknown name."""
    params = tmp_path / "p.toml"
    params.write_text('"accumulator.V00" = 6e-4\n')
    tic = time.perf_counter()
    r = subprocess.run([*H2PLANT, "scenario", str(short_bump), "--out", str(tmp_path / "out"),
                        "--fmu-dir", str(tmp_path / "fmu"), "--params", str(params)],
                       capture_output=True, text=True, timeout=120,
                       env={**os.environ, "CC": "h2plant-no-such-cc"})
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    (err,) = _errors(r.stderr)
    assert "C compiler 'h2plant-no-such-cc' (from $CC) not found" in err, err
    assert time.perf_counter() - tic < 30
    assert not (tmp_path / "out").exists() and not (tmp_path / "fmu").exists()


def test_rebuild_builds_up_to_date_fmus_again(built_fmus, tmp_path):
    """--rebuild on an up-to-date FMU: built again (a new file, the same GUID), then used."""
    from h2plant.fmu.find import fmu_guid, up_to_date

    folder = tmp_path / "fmu"
    folder.mkdir()
    fmu = folder / "RefPoster.fmu"
    fmu.write_bytes(built_fmus["RefPoster"].read_bytes())
    guid, stamp = fmu_guid(fmu), fmu.stat().st_mtime_ns
    wrap = tmp_path / "short_wrap.toml"
    text = (model_dir() / "scenarios" / "wrap.toml").read_text()
    wrap.write_text(re.sub(r'duration = \{ value = [0-9.]+, unit = "s"',
                           'duration = { value = 0.05, unit = "s"', text))
    r = h2plant("scenario", wrap, "--case", "Ref_ARB", "--out", tmp_path / "out", "--fmu-dir",
                folder, "--rebuild", "-j", "2", timeout=600)
    assert r.returncode == 0, r.stderr
    assert f"building RefPoster into {folder}" in r.stderr and "reusing" not in r.stderr
    assert fmu.stat().st_mtime_ns != stamp and fmu_guid(fmu) == guid
    assert up_to_date("RefPoster", fmu)
    assert len(list((tmp_path / "out").glob("wrap_*/Ref_ARB.csv"))) == 4


# -- paper: the exit-status rule end to end, FMU reuse, --params ----------------------------


def test_paper_exit_status_and_reuse(fmu_dir, paper_model, tmp_path):
    """``h2plant paper`` on the short bump: the claims that do not hold are results (exit 0),
    errors only with --check (exit 1); the up-to-date FMUs are reused (also with the old
    --reuse-fmus); a params file's values are named in the summary with the variants that
    have them."""
    before = _mtimes(fmu_dir)
    params = tmp_path / "p0.toml"
    params.write_text('"accumulator.p0" = 1.2e6\n')
    out = tmp_path / "paper"
    r = h2plant("paper", "--out", out, "--fmu-dir", fmu_dir, "--reuse-fmus", "--params", params,
                "-j", "2", env=paper_model)
    assert r.returncode == 0 and not _errors(r.stderr), r.stderr
    assert f"reusing the up-to-date FMUs H2Poster, H2Road, RefPoster, RefRoad in {fmu_dir}" \
        in r.stderr and "building" not in r.stderr
    assert _mtimes(fmu_dir) == before
    summary = (out / "summary.md").read_text()
    assert "| **no** |" in summary
    assert "h2plant paper: claim does not hold: Fig. 13 (bump, z_body" in r.stderr
    assert "`accumulator.p0` = 1.2e6; `accumulator.p0` is set only in H2Poster, H2Road (the " \
        "other variants in use lack it)." in summary
    assert sorted(p.name for p in (out / "bump").glob("*.csv")) == ["H2_1.0A.csv", "Ref_ARB.csv"]
    r = h2plant("paper", "--out", tmp_path / "paper2", "--fmu-dir", fmu_dir, "--check", "-j", "2",
                env=paper_model)
    assert r.returncode == 1 and not _errors(r.stderr), r.stderr
    assert r.stderr.rstrip().endswith("h2plant paper: --check: a judged claim does not hold; "
                                      "exit status 1")
    assert (tmp_path / "paper2" / "summary.md").is_file()


def test_paper_run_failures_and_refused_values(fmu_dir, paper_model, tmp_path):
    """A run that fails at run time: exit 1, its failure recorded; values the FMU refuses to
    initialise with: exit 2 before any run, nothing written."""
    stall = tmp_path / "stall.toml"
    stall.write_text("max_step_wall_time = 1e-6\n")
    out = tmp_path / "failed"
    r = h2plant("paper", "--out", out, "--fmu-dir", fmu_dir, "--params", stall, "-j", "2",
                env=paper_model)
    assert r.returncode == 1 and not _errors(r.stderr), r.stderr
    assert "all 2 runs failed" in r.stderr
    summary = (out / "summary.md").read_text()
    assert "Runs that failed (2;" in summary and "the runs of H2_1.0A, Ref_ARB failed" in summary
    assert {p.name for p in (out / "bump").iterdir()} >= {"H2_1.0A.failed.txt",
                                                          "Ref_ARB.failed.txt"}
    high = tmp_path / "high_p0.toml"
    high.write_text('"accumulator.p0" = 2.5e6\n')
    tic = time.perf_counter()
    r = h2plant("paper", "--out", tmp_path / "refused", "--fmu-dir", fmu_dir, "--params", high,
                "-j", "2", env=paper_model)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    (err,) = _errors(r.stderr)
    assert "experiment bump, case H2_1.0A: H2Road refuses to initialise with the values of " \
        f"--params {high}: " in err and "'accumulator.p0 < circuit.p_static'" in err
    assert "runs: " not in r.stderr and not (tmp_path / "refused").exists()
    assert time.perf_counter() - tic < 60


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
    assert f"--params {params}: accumulator.V0 = 9e-4 is replaced by the design points' " \
        "values (the spec sweeps it)" in r.stderr
    assert (out / "tornado_wrap_20Hz.png").is_file() and (out / "scatter_wrap_20Hz.png").is_file()
    text = (out / "sensitivity.md").read_text()
    assert f"FMU parameters from `{params}`" in text and "| wrap/wrap_20Hz |" in text
    assert "otherwise): `accumulator.p0` = 1.2e6, `accumulator.V0` = 9e-4 (not used: replaced " \
        "by the design points' values (the spec sweeps it)).\n" in text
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


def test_example_finds_the_fmus_as_the_commands_do(built_fmus, tmp_path):
    """examples/batch_constant_currents.py from another folder, without a path: it finds
    build/fmu/H2Poster.fmu of the checkout, as the commands do by default, and reuses it. (An
    FMU that is not up to date there is replaced by the session's, which is what the example
    would build there: the same inputs, the same GUID.)"""
    import shutil

    from h2plant.fmu.find import fmu_dir, up_to_date
    from h2plant.resources import checkout_root

    root = checkout_root()
    if root is None:
        pytest.skip("the examples live in the checkout")
    default = fmu_dir()
    assert default == root / "build" / "fmu"
    target = default / "H2Poster.fmu"
    if not up_to_date("H2Poster", target):
        default.mkdir(parents=True, exist_ok=True)
        tmp = target.with_suffix(f".fmu.{os.getpid()}.tmp")
        shutil.copyfile(built_fmus["H2Poster"], tmp)
        tmp.replace(target)
    example = root / "examples" / "batch_constant_currents.py"
    r = subprocess.run([sys.executable, str(example)], capture_output=True, text=True,
                       cwd=tmp_path, timeout=300)
    assert r.returncode == 0, r.stderr
    assert f"reusing the up-to-date FMUs H2Poster in {default}" in r.stderr
    lines = r.stdout.splitlines()
    assert [ln.split(":")[0] for ln in lines] == ["0.3 A", "0.6 A", "1.0 A", "1.6 A"]
    wk = [float(ln.split("Wk RMS ")[1].split()[0]) for ln in lines]
    assert all(0.3 < w < 3.0 for w in wk)
    for arg, said in (("no/such.fmu", "no/such.fmu: no such file; expected the H2Poster FMU"),
                      (str(tmp_path), f"{tmp_path}: is a folder without H2Poster.fmu; "
                                      "expected the H2Poster FMU")):
        r = subprocess.run([sys.executable, str(example), arg], capture_output=True, text=True,
                           cwd=tmp_path, timeout=120)
        assert r.returncode == 1 and said in r.stderr and "Traceback" not in r.stderr, r.stderr


def test_an_fmu_path_may_be_the_folder_holding_it(built_fmus, tmp_path):
    from h2plant.fmu.find import fmu_for

    fmu = built_fmus["H2Poster"]
    assert fmu_for("H2Poster", fmu) == fmu
    assert fmu_for("H2Poster", fmu.parent) == fmu  # build/fmu
    (tmp_path / "unzipped").mkdir()
    (tmp_path / "unzipped" / "modelDescription.xml").write_text("<fmiModelDescription/>")
    assert fmu_for("H2Poster", tmp_path / "unzipped") == tmp_path / "unzipped"
    with pytest.raises(FileNotFoundError, match="is a folder without H2Poster.fmu"):
        fmu_for("H2Poster", tmp_path)


def test_lqr_example_checks_the_fmu_path_before_designing(monkeypatch, tmp_path):
    """A wrong path is said at once: before the design model (seconds of CasADi) is built."""
    import h2plant.control as control_pkg
    from h2plant.resources import checkout_root

    root = checkout_root()
    if root is None:
        pytest.skip("the examples live in the checkout")

    def design_model(*args, **kwargs):
        raise AssertionError("the design model was built before the FMU path was checked")

    monkeypatch.setattr(control_pkg, "design_model", design_model)
    monkeypatch.setattr(sys, "argv", ["design_lqr_closed_loop.py", str(tmp_path / "no.fmu")])
    with pytest.raises(SystemExit) as exc:
        runpy.run_path(str(root / "examples" / "design_lqr_closed_loop.py"), run_name="__main__")
    assert str(exc.value.code) == (f"{tmp_path / 'no.fmu'}: no such file; expected the "
                                   "H2Poster FMU (h2plant build-fmu builds it into build/fmu)")
