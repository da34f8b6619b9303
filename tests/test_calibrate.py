"""``h2plant calibrate``: the targets' margins agree with the claims tables, the study file is
checked before any run, and the search finds the least change that meets every target (on an
analytic stand-in for the FMU runs)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from h2plant.calibrate import search, spec, targets
from h2plant.modeldata import ModelDataError
from h2plant.scenarios import analysis


def _fig(cases: dict) -> dict:
    return {"figures": {"Fig. 13": {"experiment": "bump", "output": "z_body",
                                    "axis": [-0.1, 0.15], "tick": 0.05, "cases": cases}}}


@pytest.mark.parametrize("vmax, vmin", [(0.12, -0.07), (0.1001, -0.0999), (0.15, -0.1),
                                        (0.09, -0.07), (0.16, -0.07), (0.12, -0.04),
                                        (0.12, -0.11), (0.10004, -0.05002)])
def test_figure_margins_have_the_sign_of_the_claims_table(vmax, vmin):
    m = _fig({"H2_0.3A": [vmin, vmax * 0.8], "H2_0.6A": [vmin * 0.5, vmax * 0.9],
              "H2_1.0A": [vmin * 0.4, vmax * 0.7], "H2_1.6A": [vmin * 0.3, vmax * 0.6],
              "Ref_ARB": [vmin * 0.9, vmax]})
    mg = targets.margins(["Fig. 13"], m, None, 0.05)
    rows = [r for r in analysis._judge_figures(m) if r.claim.startswith("Fig. 13")]
    assert [r.ok for r in rows] == [mg["Fig. 13 max"] >= 0, mg["Fig. 13 min"] >= 0]
    # the size: in tick spacings to the nearer end of the band
    if rows[0].ok:
        assert mg["Fig. 13 max"] == pytest.approx(
            min(vmax - 0.10 - 0.05e-3, 0.15 - vmax) / 0.05, abs=1e-12)


def test_claim_margins_have_the_sign_of_the_claims_table():
    """Wrap, curving and bump claims: the margin is >= 0 exactly where the claims table says
    yes (the same measures; boundaries on both sides)."""
    for h2, ref in ((2e-4, 2e-3), (2.1e-3, 2e-3), (1.999e-3, 2e-3)):
        m = {"wrap": {"1": {"H2_0.3A": h2, "H2_1.6A": 0.5 * h2, "Ref_ARB": ref}}}
        (row,) = [r for r in analysis._judge_wrap(m["wrap"]) if r.claim.startswith("wrap 1 Hz")]
        assert row.ok is (targets.margins(["wrap 1 Hz"], m, None, 0.05)["wrap 1 Hz"] >= 0)
    for res_lo, res_hi, pk_lo, pk_hi in ((2e-3, 1e-3, 5.0, 6.0), (1e-3, 2e-3, 6.0, 5.0)):
        m = {"bump": {"peak_az": {"H2_0.3A": pk_lo, "H2_1.6A": pk_hi},
                      "peak_z": {"H2_0.3A": 0.1, "H2_1.6A": 0.1},
                      "residual": {"H2_0.3A": res_lo, "H2_1.6A": res_hi},
                      "settling": {"H2_0.3A": 2.0, "H2_1.6A": 1.0}}}
        rows = analysis._judge_bump(m)
        mg = targets.margins(["bump oscillation", "bump settling", "bump az ordering"], m,
                             None, 0.05)
        assert [r.ok for r in rows] == [mg["bump oscillation"] >= 0, mg["bump settling"] >= 0,
                                        mg["bump az ordering"] >= 0]


def test_comfort_margin_needs_both_comfort_and_tyre_load():
    tol = 0.05
    ref = (0.88, 0.248)
    cases = {
        "no current comfortable enough": ({"0.3": (0.90, 0.24), "1": (0.95, 0.25)}, False),
        "comfortable at a tyre load 6 % worse": ({"0.3": (0.85, 0.263)}, False),
        "comfortable at a tyre load 4 % worse": ({"0.3": (0.85, 0.2579)}, True),
        "one of two currents does it": ({"0.3": (0.85, 0.30), "0.6": (0.87, 0.255)}, True),
    }
    for what, (rows, ok) in cases.items():
        mg = targets.comfort_margins({"iso_C_25": {"Ref": ref, **rows}}, tol)
        assert (mg["comfort iso_C_25"] >= 0) is ok, what
        best = targets.best_current({"Ref": ref, **rows}, tol)
        assert (best is not None and best[1] <= ref[0]) is ok, what
    assert targets.comfort_margins(None, tol) == {"comfort": -math.inf}


STUDY = Path(__file__).resolve().parents[1] / "model" / "calibration" / "paper.toml"


def test_the_shipped_study_loads_and_keeps_calibration_and_validation_apart():
    st = spec.load_study("paper")
    assert set(st.calibrate).isdisjoint(st.validate)
    assert {"Fig. 10", "Fig. 11", "Fig. 13", "comfort"} <= set(st.calibrate)
    assert {"Fig. 12", "Fig. 14"} <= set(st.validate)
    for p in st.parameters:
        assert p.low < p.high and len(p.why) > 40, p.name
        if p.start is not None:
            assert p.low <= p.start <= p.high and p.start_why, p.name
    assert all(k.endswith((" max", " min")) for k in st.out_of_reach)


@pytest.mark.parametrize("edit, match", [
    (('calibrate = ["Fig. 10"', 'calibrate = ["Fig. 99"'), "Fig. 99.*one of the targets"),
    (('validate = ["Fig. 12"', 'validate = ["Fig. 10"'), "kept apart"),
    (('range = [30e3, 80e3]', 'range = [80e3, 30e3]'), "low < high"),
    (('start = 0.3\n', 'start = 3.0\n'), r"start.*3\.0.*in the range \[0\.3, 2\]"),
    (('currents = [0.3,', 'currents = [0.1,'), "0.1.*CES range"),
    (('name = "car"\n', 'name = "wheels"\n'), "wheels"),
])
def test_a_bad_study_is_refused_naming_the_field(tmp_path, edit, match):
    text = STUDY.read_text()
    assert edit[0] in text
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace(edit[0], edit[1], 1))
    with pytest.raises(ModelDataError, match=match):
        spec.load_study(bad)


class _Analytic:
    """A stand-in for the FMU runs: margins of two parameters with a known feasible set
    (x >= 0.6 and y <= 0.3 in the unit box), plus one margin no point can meet."""

    base: dict = {}

    def __init__(self):
        self.calls = 0

    def evaluate(self, values, keys, cases_filter=None):
        from h2plant.calibrate.evaluate import Evaluation

        self.calls += 1
        x, y = values["a"], values["b"]
        mg = {"x": x - 0.6, "y": 0.3 - y, "never": -1.0}
        return Evaluation(values, mg, {}, {})


def _params():
    return (spec.Parameter("a", "h2", 0.0, 1.0, "why a"),
            spec.Parameter("b", "h2", 0.0, 1.0, "why b"))


def test_search_meets_the_targets_near_the_start_and_ignores_the_out_of_reach():
    ev = _Analytic()
    res = search.search_stage(ev, _params(), ["x"], {"a": 0.2, "b": 0.8}, 60,
                              out_of_reach={"never": "no point meets it"})
    assert res.met and res.evaluation.margins["x"] >= 0 and res.evaluation.margins["y"] >= 0
    assert len(res.history) == ev.calls <= 60
    # the search stops at the first feasible candidate: no earlier one was feasible
    assert all(r["shortfall"] > 0 for r in res.history[:-1])
    # without the declaration the unreachable margin keeps it searching to the budget
    ev2 = _Analytic()
    res2 = search.search_stage(ev2, _params(), ["x"], {"a": 0.2, "b": 0.8}, 25)
    assert not res2.met and len(res2.history) == 25
    assert res2.evaluation.margins["x"] >= 0 and res2.evaluation.margins["y"] >= 0


def test_log_scale_maps_the_range_onto_the_unit_interval():
    p = spec.Parameter("V", "h2", 0.3e-3, 1.5e-3, "why", "log")
    assert p.to_unit(0.3e-3) == pytest.approx(0) and p.to_unit(1.5e-3) == pytest.approx(1)
    assert p.from_unit(0.5) == pytest.approx(math.sqrt(0.3e-3 * 1.5e-3))
    for u in np.linspace(0, 1, 7):
        assert p.to_unit(p.from_unit(u)) == pytest.approx(u)


def test_calibrate_cli_refuses_bad_input_before_any_run(tmp_path, capsys):
    from h2plant import cli

    assert cli.main(["calibrate", str(tmp_path / "missing.toml"), "--out",
                     str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "missing.toml" in err and "calibration study" in err and "Traceback" not in err
    with pytest.raises(SystemExit) as e:
        cli.main(["calibrate", "paper", "--out", str(tmp_path / "o"), "--stage", "wheels"])
    assert e.value.code == 2
    assert "invalid choice: 'wheels'" in capsys.readouterr().err


def test_the_model_defaults_are_the_committed_calibration():
    """model/ holds what `h2plant calibrate paper --out docs/calibration` chose (to its
    3 significant digits), and the named set of the former data differs from it only where the
    calibration moved a datum."""
    from h2plant.fmu.table import variable_table
    from h2plant.paramfile import load_params, resolve
    from h2plant.plant import VARIANTS

    root = Path(__file__).resolve().parents[1]
    chosen = load_params(root / "docs" / "calibration" / "calibrated.toml")
    before = load_params(resolve("assumed_2026_12"))
    study = spec.load_study("paper")
    assert set(chosen) == set(before) == set(study.names)
    starts = {v: {r.name: r.start for r in variable_table(VARIANTS[v]())
                  if r.causality == "parameter"} for v in ("H2Poster", "RefPoster")}
    for p in study.parameters:  # read where the study sets it (the bars: the reference car)
        v = p.variants[0].replace("Road", "Poster") if p.variants else "H2Poster"
        assert starts[v][p.name] == pytest.approx(chosen[p.name], rel=1e-12), p.name
    moved = {k for k in chosen if not np.isclose(chosen[k], before[k], rtol=1e-9)}
    assert {"chamber_line.length", "front.spring_rate", "accumulator.V0"} <= moved
