"""The paper's experiments on the built FMUs through fmpy: the claims of section 6 hold.

Runs are shortened where the claim allows (wrap: a few periods; curving: the steady state is
reached by 6 s); the full-length runs are what ``h2plant paper`` does.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from h2plant.scenarios import analysis
from h2plant.scenarios.runner import read_csv, run_scenario, write_csv
from h2plant.scenarios.spec import load_scenario, parse_case

pytestmark = pytest.mark.slow


def _shorten(sc, durations: dict, cases=None):
    exps = tuple(
        dataclasses.replace(e, duration=durations[e.name])
        for e in sc.experiments
        if e.name in durations
    )
    return dataclasses.replace(
        sc, experiments=exps, cases=tuple(parse_case(c) for c in cases) if cases else sc.cases
    )


@pytest.fixture(scope="module")
def wrap_results(built_fmus, tmp_path_factory):
    sc = _shorten(load_scenario("wrap"), {"wrap_1Hz": 2.0, "wrap_5Hz": 0.8})
    return run_scenario(sc, tmp_path_factory.mktemp("wrap"), built_fmus, jobs=2)


def test_wrap_h2_rolls_less_than_the_arb_car(wrap_results):
    checks = analysis.check_wrap(wrap_results)
    assert len(checks) == 2
    for c in checks:
        assert c.ok, (c.claim, c.measured)
    amps = analysis.wrap_amplitudes(wrap_results)
    # wrap is soft for H2: at 1 Hz its roll is a small fraction of the ARB car's
    for case, a in amps[1.0].items():
        if case.startswith("H2"):
            assert a < 0.3 * amps[1.0]["Ref_ARB"]


def test_results_are_csv_with_a_header(wrap_results, tmp_path):
    r = wrap_results[0]
    path = write_csv(r, tmp_path)
    assert path == tmp_path / r.experiment / f"{r.case}.csv"
    header = path.read_text().splitlines()[0].split(",")
    assert header[0] == "time" and {"roll", "z_body", "az_body"} <= set(header)
    back = read_csv(path)
    assert np.allclose(back.t, r.t) and np.allclose(back["roll"], r["roll"], rtol=1e-9, atol=1e-15)


@pytest.fixture(scope="module")
def curving_results(built_fmus, tmp_path_factory):
    sc = _shorten(load_scenario("curving"), {"curving_5deg": 6.0, "curving_15deg": 6.0})
    return run_scenario(sc, tmp_path_factory.mktemp("curving"), built_fmus, jobs=2)


# Claims the model misses today, each with its reason in the claim row (docs/paper.md's claims
# table):
# asserted as misses, so that a model change that makes one hold shows up here.
KNOWN_MISSES = ()  # none of the claims of check_wrap(1 Hz), check_curving, check_bump since
# the calibration (docs/calibration/report.md); the figure bands are judged in test_paper_claims


def _assert_judged(checks):
    for c in checks:
        missed = any(k in c.claim for k in KNOWN_MISSES)
        if missed:
            assert c.ok is False and c.why, (c.claim, c.measured)
        else:
            assert c.ok, (c.claim, c.measured)


def test_entry_curving_claims(curving_results):
    checks = {c.claim: c for c in analysis.check_curving(curving_results)}
    assert len(checks) >= 7
    _assert_judged(checks.values())


@pytest.fixture(scope="module")
def bump_results(built_fmus, tmp_path_factory):
    sc = _shorten(load_scenario("bump"), {"bump": 3.0}, cases=["H2_0.3A", "H2_1.6A", "Ref_ARB"])
    return run_scenario(sc, tmp_path_factory.mktemp("bump"), built_fmus, jobs=2)


def test_sleeping_policeman_claims(bump_results):
    checks = analysis.check_bump(bump_results)
    assert len(checks) == 3  # oscillation, settling, peak acceleration (the peaks: Figs. 13-14)
    _assert_judged(checks)


def test_speed_controller_holds_10_m_per_s(bump_results):
    for r in bump_results:
        assert np.abs(r["vx"] - 10.0).max() < 0.15, r.case


def test_bad_scenario_file_is_refused(tmp_path):
    from h2plant.modeldata import ModelDataError, model_dir

    text = (model_dir() / "scenarios" / "wrap.toml").read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace('"H2_0.3A"', '"H2_3.0A"', 1))
    with pytest.raises(ModelDataError, match=r"scenario.cases.*H2_3.0A.*outside"):
        load_scenario(bad)
    bad.write_text(text.replace('name = "z_road_fl"', 'name = "z_road_xx"', 1))
    with pytest.raises(ModelDataError, match=r"name.*z_road_xx.*one of"):
        load_scenario(bad)
    bad.write_text(text.replace('unit = "Hz"', 'unit = "m"', 1))
    with pytest.raises(ModelDataError, match=r"frequency.*'m'.*frequency"):
        load_scenario(bad)


def test_claims_are_judged_on_the_cases_that_ran(wrap_results, bump_results):
    # the paper's claims need cases that did not run: no crash, "not judged", the rest judged
    only_ref = [r for r in wrap_results if r.case == "Ref_ARB" and r.experiment == "wrap_1Hz"]
    (row,) = analysis.check_wrap(only_ref)
    assert row.ok is None and "an H2 case" in row.measured
    rows = analysis.check_bump([r for r in bump_results if r.case != "H2_1.6A"])
    assert [r.ok for r in rows] == [None, None, None]
    assert "1 more H2 current(s)" in rows[0].measured


def test_values_the_fmu_refuses_are_reported_before_any_run(built_fmus, tmp_path, monkeypatch):
    import tempfile

    scratch = tmp_path / "tmp"
    scratch.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))
    sc = load_scenario("bump")
    e = sc.experiments[0]
    for key, value, match in (("v0", -10.0, r"v0 = -10 m/s is outside its range"),
                              ("road.bump_height", 5.0, r"road.bump_height = 5 m is outside")):
        bad = dataclasses.replace(
            sc, experiments=(dataclasses.replace(e, parameters={**e.parameters, key: value}),)
        )
        where = "bump.toml: experiment bump, case Ref_ARB: "
        with pytest.raises(ValueError, match=rf"{where}.*{match}"):
            run_scenario(bad, tmp_path / "out", built_fmus, cases=[parse_case("Ref_ARB")], jobs=1)
    assert not (tmp_path / "out").exists()  # nothing ran, nothing written
    assert list(scratch.iterdir()) == []  # the extracted FMU folder is removed
