"""The paper's claims: judged as strongly as the paper states them, and docs/paper.md's table is
what the code computes.

docs/paper.md's claims block and docs/figures/measures.json are written by
``h2plant paper --out results --update-docs``. Here the table is recomputed from the committed
numbers and compared with docs/paper.md (so a hand edit, or a change to a check, shows up), and
a few committed numbers are re-measured on the FMUs (so numbers from an older model show up).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from h2plant.resources import checkout_root
from h2plant.scenarios import analysis
from h2plant.scenarios.cli import exit_status

ROOT = checkout_root()
needs_checkout = pytest.mark.skipif(ROOT is None, reason="docs/ lives in the checkout")


def _measures() -> dict:
    return json.loads((ROOT / "docs" / "figures" / analysis.MEASURES_FILE).read_text())


@needs_checkout
def test_readme_claims_table_is_what_the_code_computes_from_the_committed_numbers():
    """docs/paper.md's block (the README links to it; the test keeps its name, `-k readme`)."""
    readme = (ROOT / analysis.CLAIMS_PAGE).read_text()
    assert analysis.readme_claims(readme) == analysis.readme_block(_measures()), (
        "docs/paper.md's claims block differs from the table judged from "
        "docs/figures/measures.json: "
        "run `h2plant paper --out results --update-docs`"
    )
    for name in analysis.PAPER_FIGURES:
        assert f"](figures/{name})" in readme  # docs/paper.md's images, relative to docs/
        assert (ROOT / "docs" / "figures" / name).stat().st_size > 10_000


@needs_checkout
def test_committed_numbers_are_those_of_the_current_fmus(built_fmus, tmp_path):
    """Re-run the cheapest experiment whose claim fails (wrap 10 Hz, H2 at 0.3 A and the ARB
    car) and compare with the committed amplitudes."""
    from h2plant.scenarios.runner import run_scenario
    from h2plant.scenarios.spec import load_scenario, parse_case

    sc = load_scenario("wrap")
    cases = [parse_case("H2_0.3A"), parse_case("Ref_ARB")]
    rs = run_scenario(sc, tmp_path, built_fmus, cases=cases, experiments=["wrap_10Hz"], jobs=2)
    fresh = analysis.measures(rs)["wrap"]["10"]
    committed = _measures()["wrap"]["10"]
    for case in ("H2_0.3A", "Ref_ARB"):
        assert fresh[case] == pytest.approx(committed[case], rel=1e-3), case


class _Run:
    def __init__(self, experiment, case, t, **signals):
        self.experiment, self.case, self.t = experiment, case, t
        self.names = list(signals)
        self._s = signals

    def __getitem__(self, name):
        return self._s[name]


def test_wrap_is_judged_at_every_frequency_and_a_miss_says_why():
    t = np.linspace(0.0, 2.0, 8001)
    rs = []
    for f, h2, ref in ((1, 2e-4, 2e-3), (5, 3e-4, 5e-4), (10, 2.2e-4, 1.8e-4), (20, 1e-4, 2e-4)):
        rs += [_Run(f"wrap_{f}Hz", "H2_0.3A", t, roll=h2 * np.sin(2 * np.pi * f * t)),
               _Run(f"wrap_{f}Hz", "H2_1.6A", t, roll=0.5 * h2 * np.sin(2 * np.pi * f * t)),
               _Run(f"wrap_{f}Hz", "Ref_ARB", t, roll=ref * np.sin(2 * np.pi * f * t))]
    rows = analysis.check_wrap(rs)
    assert [r.claim.split(":")[0] for r in rows] == ["wrap 1 Hz", "wrap 5 Hz", "wrap 10 Hz",
                                                     "wrap 20 Hz"]
    assert [r.ok for r in rows] == [True, True, False, True]
    assert "H2 rolls more at 0.3A" in rows[2].measured and "1.6A" not in rows[2].measured[-10:]
    assert rows[2].why and not rows[0].why
    text = analysis.summary_markdown(rows)
    assert "| **no** |" in text and "Claims the model misses, and why:" in text
    # a claim that does not hold is a result (exit 0, listed), an error only with --check
    code, lines = exit_status([], rows, check=False)
    assert code == 0 and len(lines) == 1 and "wrap 10 Hz" in lines[0]
    assert exit_status([], rows, check=True)[0] == 1
    assert exit_status([], [rows[0]], check=True) == (0, [])


def _curving(case, steady_roll, bump=0.0):
    t = np.linspace(0.0, 6.0, 601)
    ramp = np.clip(t - 1.0, 0.0, 1.0)
    transient = bump * np.exp(-((t - 2.0) / 0.3) ** 2)
    phi = 10.0 * t / 32.7
    return _Run("curving_5deg", case, t, roll=steady_roll * ramp + transient,
                vx=np.full_like(t, 10.0), ay_body=np.full_like(t, 100.0 / 32.7),
                x_body=32.7 * np.sin(phi), y_body=32.7 * (1 - np.cos(phi)))


@pytest.mark.parametrize("bump, ok", [(0.049 * 0.0126, False), (0.051 * 0.0126, True)])
def test_transient_difference_must_reach_5_percent_of_the_steady_roll(bump, ok):
    rs = [_curving("H2_0.3A", 0.0126, bump), _curving("H2_1.6A", 0.0126)]
    (row,) = [c for c in analysis.check_curving(rs) if "transient" in c.claim]
    assert row.ok is ok and "at least 5 %" in row.claim
    assert bool(row.why) is (not ok)


@pytest.mark.parametrize("z_max, z_min, ok_max, ok_min", [
    (0.12, -0.07, True, True),
    (0.09, -0.07, False, True),  # the body must rise above 0.10 m (the axis runs to 0.15)
    (0.16, -0.07, False, True),  # beyond the axis
    (0.12, -0.04, True, False),  # the smallest must lie in [-0.10, -0.05)
    (0.12, -0.05 + 1e-6, True, False),  # on the band's end to within its resolution
])
def test_figure_bands_are_read_off_the_paper_axes(z_max, z_min, ok_max, ok_min):
    """Fig. 13 (axis -0.1..0.15 m, tick 0.05): the largest plotted value in (0.10, 0.15], the
    smallest in [-0.10, -0.05), over every plotted curve and the figure's 0-3 s."""
    t = np.linspace(0.0, 4.0, 4001)
    up = np.exp(-((t - 0.5) / 0.1) ** 2)
    down = np.exp(-((t - 1.5) / 0.1) ** 2)
    late = np.exp(-((t - 3.5) / 0.05) ** 2)  # after the figure's time axis: not plotted
    rs = [_Run("bump", c, t, z_body=k * (z_max * up + z_min * down) + 1.0 * late,
               az_body=8.0 * k * up)
          for c, k in (("H2_0.3A", 0.9), ("H2_0.6A", 0.92), ("H2_1.0A", 0.95),
                       ("H2_1.6A", 0.97), ("Ref_ARB", 1.0))]
    m = {"figures": analysis._figure_measures(rs)}
    rows = [r for r in analysis._judge_figures(m, {"Fig. 13 min": "a reason"})
            if r.claim.startswith("Fig. 13")]
    assert [r.ok for r in rows] == [ok_max, ok_min]
    assert "largest value in (0.1, 0.15]" in rows[0].claim
    assert "smallest value in [-0.1, -0.05)" in rows[1].claim
    assert rows[1].why == ("" if ok_min else "a reason")
    assert rows[0].why == ("" if ok_max else analysis.WHY_BAND_DEFAULT)


def test_readme_block_round_trip():
    m = {"wrap": {"1": {"H2_0.3A": 2e-4, "Ref_ARB": 2e-3}}}
    block = analysis.readme_block(m)
    text = f"intro\n{analysis.README_BEGIN}\nold table\n{analysis.README_END}\noutro\n"
    new = analysis.replace_readme_block(text, block)
    assert new.startswith("intro\n") and new.endswith(f"{analysis.README_END}\noutro\n")
    assert analysis.readme_claims(new) == block and "old table" not in new
    with pytest.raises(ValueError, match="markers"):
        analysis.replace_readme_block("no markers", block)
