"""Semi-active control: the valve map and its inverse against the circuit, the design model
against the full plant, the controllers' contracts, the closed loop against the open-loop FMU
driver, and refusals of bad input."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from h2plant.control.closed_loop import Case, closed_loop, run_cases
from h2plant.control.controllers import NAMES, design
from h2plant.control.design_model import circuit_stiffness, design_model
from h2plant.control.manoeuvres import Excitation, IsoRoad, SteerRamp, load_campaign
from h2plant.control.valve_map import I_MAX, I_MIN, ValveForceMap
from h2plant.vehicle import CORNERS


@pytest.fixture(scope="module")
def vmap(h2):
    return ValveForceMap(h2)


@pytest.mark.parametrize("v", [-0.3, -0.05, 0.02, 0.1, 0.5])
@pytest.mark.parametrize("current", [0.3, 1.0, 1.6])
def test_valve_map_matches_the_circuit_steady_state(h2, vmap, v, current):
    """The map leaves out the shared accumulator lines; Circuit.steady_state solves the whole
    circuit with them (a second formulation)."""
    F0 = h2.static_force()[0]
    F_circuit = h2.steady_state({"fl": v}, I=current)[1][0] - F0
    assert float(vmap.force(v, current)) == pytest.approx(F_circuit, rel=0.01)


def test_valve_map_inverse_round_trip_and_clipping(vmap):
    v = np.array([0.01, -0.03, 0.08, -0.4, 1.2])
    for current in (0.3, 0.55, 1.0, 1.37, 1.6):
        F = vmap.force(v, current)
        assert np.all(F * v < 0)  # dissipative
        np.testing.assert_allclose(vmap.current_for_force(v, F), current, atol=2e-3)
    # a force with the motion (active) gives the softest setting; too much, the hardest
    np.testing.assert_array_equal(vmap.current_for_force(v, -vmap.force(v, 1.0)), I_MIN)
    np.testing.assert_array_equal(vmap.current_for_force(v, 5 * vmap.force(v, 1.6)), I_MAX)
    np.testing.assert_array_equal(vmap.current_for_force(v, 0.5 * vmap.force(v, 0.3)), I_MIN)


def test_valve_map_monotonic_in_current_and_velocity(vmap):
    F = np.abs(vmap.table)
    assert np.all(np.diff(F, axis=1)[vmap.v != 0] >= -1e-9)
    assert np.all(np.diff(vmap.table, axis=0) <= 1e-9)  # force falls as the stroke rate rises


def test_valve_authority_where_the_body_moves(vmap):
    for v in (0.02, 0.05, 0.1):
        assert float(vmap.force(v, 1.6) / vmap.force(v, 0.3)) >= 2.0


def test_circuit_stiffness_modes(h2):
    """Roll stiff, bounce soft, wrap free (paper section 2), with the closed forms
    k_roll = 2 kappa (A_comp + A_reb)^2 and k_bounce = 2 kappa A_rod^2 per cylinder."""
    K = circuit_stiffness(h2)
    P = dict(zip([v.name for v in h2.params], h2.p0))
    Ac = np.pi * P["cylinder.bore"] ** 2 / 4
    Ar = Ac - np.pi * P["cylinder.rod_diameter"] ** 2 / 4
    ps, g = P["circuit.p_static"], P["accumulator.gamma"]
    kappa = g * ps / (P["accumulator.V0"] * (P["accumulator.p0"] / ps) ** (1 / g))
    roll = np.array([1.0, -1.0, 1.0, -1.0])  # left extends, right compresses
    bounce = np.ones(4)
    wrap = np.array([1.0, -1.0, -1.0, 1.0])
    assert K @ roll == pytest.approx(2 * kappa * (Ac + Ar) ** 2 * roll, rel=1e-12)
    assert K @ bounce == pytest.approx(2 * kappa * (Ac - Ar) ** 2 * bounce, rel=1e-12)
    assert np.abs(K @ wrap).max() < 1e-9 * np.abs(K).max()
    # by hand from the component files' figures: kappa = gamma p_static / V_gas = 2.29e9 Pa/m3
    # (h2_accumulator.toml: V0 1.5 L, p0 15 bar, calibrated in issue 25), bore 50 mm, rod
    # 25 mm: 2 kappa (A_comp + A_reb)^2 = 5.41e4 N/m (measured 54135; 1.19e5 on the former
    # 0.85 L at 11 bar, the figure kinetic_h2.toml's header still quotes)
    A_sum = np.pi * (2 * 0.050**2 - 0.025**2) / 4
    assert (K @ roll)[0] == pytest.approx(2 * 2.29e9 * A_sum**2, rel=0.02)


def test_design_model_static_roll_matches_the_full_plant():
    """A steady roll moment from F_act: the design model's static gain against the coupled
    plant ODE (22 hydraulic states, the multibody car) integrated to rest."""
    from h2plant.plant import variant

    dm = design_model("H2Poster")
    F = 300.0 * np.array([1.0, -1.0, 1.0, -1.0])
    x_ss = -np.linalg.solve(dm.A, dm.B @ F)
    roll_dm = (dm.C @ x_ss + dm.D @ F)[dm.outputs.index("roll")]
    spec = variant("H2Poster").spec
    names_u = [v.name for v in spec.inputs]
    u = np.array([v.start for v in spec.inputs])
    p = np.array([v.start for v in spec.params])
    x0, ref, _ = spec.init(u, p)
    for c, f in zip(CORNERS, F):
        u[names_u.index(f"F_act_{c}")] = f
    x = ca.MX.sym("x", spec.nx)
    integ = ca.integrator("I", "cvodes", {"x": x, "ode": spec.ode(x, u, p)}, 0.0, 6.0,
                          {"abstol": 1e-9, "reltol": 1e-8, "max_num_steps": 200000})
    xT = np.array(integ(x0=x0)["xf"]).ravel()
    y = dict(zip([v.name for v in spec.outputs], np.array(spec.out(xT, u, p, ref)).ravel()))
    assert abs(roll_dm) > 1e-4
    assert y["roll"] == pytest.approx(roll_dm, rel=0.05)


def test_design_model_modes_are_the_cars():
    dm = design_model("H2Poster")
    ev = np.linalg.eigvals(dm.A)
    body = sorted(abs(e) / 2 / np.pi for e in ev if e.imag > 0 and abs(e) / 2 / np.pi < 5)
    assert len(body) == 3 and 1.0 < body[0] < 2.0  # bounce/pitch near 1.4-1.7 Hz
    # wheel hop, lowered by the oil columns moving with the pistons: on the calibrated lines
    # (0.3 m chamber + 0.2 m accumulator line, 25 mm bore) the column is
    # rho (l_ch + l_acc) (A_comp^2 + A_reb^2) / A_line = 5.28 kg in the stroke, and the
    # wheel hop 11.16-12.05 Hz against 11.83-12.93 Hz without the lines (1 um long)
    wheel = _wheel_hop(dm)
    assert len(wheel) == 4 and all(10 < f < 13 for f in wheel)
    bare = _wheel_hop(design_model("H2Poster", params={"chamber_line.length": 1e-6,
                                                       "accumulator_line.length": 1e-6}))
    assert all(f < f0 for f, f0 in zip(wheel, bare)) and bare[0] > 11.5
    A_c, A_r = np.pi * 0.05**2 / 4, np.pi * (0.05**2 - 0.025**2) / 4
    m_col = 860.0 * (0.3 + 0.2) * (A_c**2 + A_r**2) / (np.pi * 0.025**2 / 4)
    assert dm.m_line == pytest.approx(np.full(4, m_col), rel=0.01)
    assert np.all(ev.real < 0)
    # the former data's long thin lines (1.5 m + 1.0 m at 16 mm, model/parameter_sets/
    # assumed_2026_12.toml) made a 64.4 kg column that pulled the wheel hop down to 7.4-9.2 Hz:
    # the regime this test was written for, kept on that set
    from h2plant.paramfile import load_params, resolve

    former = design_model("H2Poster", params=load_params(resolve("assumed_2026_12")))
    wheel = _wheel_hop(former)
    assert len(wheel) == 4 and all(7 < f < 10 for f in wheel)
    m_col = 860.0 * (1.5 + 1.0) * (A_c**2 + A_r**2) / (np.pi * 0.016**2 / 4)
    assert former.m_line == pytest.approx(np.full(4, m_col), rel=0.01)
    assert m_col == pytest.approx(64.4, rel=1e-3)


def _wheel_hop(dm):
    """The design model's wheel-hop frequencies [Hz], ascending (its modes above 5 Hz)."""
    ev = np.linalg.eigvals(dm.A)
    return sorted(abs(e) / 2 / np.pi for e in ev if e.imag > 0 and abs(e) / 2 / np.pi >= 5)


@pytest.mark.parametrize("name", NAMES)
def test_controllers_keep_currents_in_range(name):
    c = design(name, "H2Poster", 0.002)
    assert c.dt == 0.002 and c.outputs == [f"I_valve_{k}" for k in range(1, 9)]
    rng = np.random.default_rng(1)
    for scale in (0.0, 0.1, 10.0, 1e6):
        c.reset()
        for k in range(50):
            I = c.step(0.002 * k, scale * rng.standard_normal(len(c.inputs)))
            assert I.shape == (8,) and np.all((I >= I_MIN) & (I <= I_MAX))
    assert set(c.inputs) <= {f"az_corner_{x}" for x in CORNERS} | {
        f"stroke_vel_{x}" for x in CORNERS}


def test_controller_at_rest_is_soft_and_reset_forgets():
    c = design("skyhook")
    for _ in range(10):
        assert np.all(c.step(0.0, np.zeros(8)) == I_MIN)
    y = np.r_[np.full(4, 2.0), np.full(4, 0.05)]  # body rising, cylinders extending: damp it
    for _ in range(20):
        I1 = c.step(0.0, y)
    c.reset()
    assert np.all(c.step(0.0, np.zeros(8)) == I_MIN)
    assert np.any(I1 > I_MIN)


def test_lqr_gain_stabilises_the_design_model():
    c = design("lqr")
    Acl = c.Ad - c.Bd @ c.K
    assert np.max(np.abs(np.linalg.eigvals(Acl))) < 1.0
    assert np.max(np.abs(np.linalg.eigvals(c.Ad - c.Ad @ c.L @ c.Cm))) < 1.0


def test_road_controllers_read_handling_sensors():
    c = design("hybrid", "H2Road")
    assert {"ay_body", "yaw_rate"} <= set(c.inputs)
    y = np.zeros(len(c.inputs))
    y[c.inputs.index("ay_body")] = 5.0
    assert np.all(c.step(0.0, y) == I_MAX)


@pytest.mark.parametrize(
    "call, text",
    [
        (lambda: design("skyhoook"), "controller 'skyhoook': expected one of"),
        (lambda: design("lqr", dt=0.0), "dt = 0.0: expected"),
        (lambda: design("lqr", dt=-1), "dt = -1"),
        (lambda: design("constant", current=1.7), "current = 1.7: expected a valve current"),
        (lambda: design("constant", current=float("nan")), "current = nan"),
        (lambda: design("skyhook", c_heave=-1.0), "c_heave = -1.0"),
        (lambda: design("skyhook", gain=3.0), "unknown option 'gain'"),
        (lambda: design("skyhook", "RefPoster"), "variant = 'RefPoster'"),
        (lambda: design("lqr", road_class="K"), "road_class = 'K'"),
        (lambda: IsoRoad(name="r", rig="any", duration=2.0, speed=20.0, road_class="J"),
         "road_class = 'J'"),
        (lambda: IsoRoad(name="r", rig="any", duration=-2.0, speed=20.0), "duration = -2.0"),
    ],
)
def test_bad_input_is_refused_by_name(call, text):
    with pytest.raises(ValueError, match=None) as exc:
        call()
    assert text in str(exc.value)


def test_iso_road_rear_follows_front_and_fades_in():
    ex = IsoRoad(name="r", rig="any", duration=4.0, speed=20.0, road_class="C", seed=3,
                 taper=1.0)
    t = np.arange(0, 4.0, 0.002)
    z = ex.inputs(t)
    assert z["z_road_fl"][0] == 0 and np.std(z["z_road_fl"][t > 1]) > 3e-3
    lag = int(round(ex.wheelbase / ex.speed / 0.002))
    np.testing.assert_allclose(z["z_road_rl"][t > 1.5][lag:], z["z_road_fl"][t > 1.5][:-lag],
                               atol=1e-12)
    again = IsoRoad(name="r", rig="any", duration=4.0, speed=20.0, road_class="C", seed=3)
    np.testing.assert_array_equal(again.inputs(t)["z_road_fr"], z["z_road_fr"])


def test_steer_ramp():
    ex = SteerRamp(name="s", rig="road", duration=3.0, speed=20.0, angle=0.05, start=1.0,
                   rise_time=0.2)
    s = ex.inputs(np.array([0.0, 1.0, 1.1, 1.2, 2.0]))["steer"]
    np.testing.assert_allclose(s, [0, 0, 0.025, 0.05, 0.05])


def test_campaign_file_loads():
    c = load_campaign()
    assert c["dt"] == pytest.approx(0.002)
    assert {"iso_B_15", "iso_B_25", "iso_C_15", "iso_C_25", "iso_C_20", "bump", "curving_5deg",
            "step_steer"} <= set(c["excitations"])


@pytest.fixture(scope="module")
def poster_fmu(built_fmus):
    return built_fmus["H2Poster"]


def test_closed_loop_constant_equals_the_open_loop_driver(poster_fmu):
    """The closed-loop plumbing (raw ctypes buffers, road ramps, held currents) against
    fmu.sim.simulate_cs."""
    from h2plant.fmu.sim import simulate_cs

    ex = IsoRoad(name="r", rig="any", duration=0.5, speed=20.0, road_class="C", seed=2,
                 taper=0.2)
    ctrl = design("constant", current=0.8)
    r = closed_loop(poster_fmu, ctrl, ex)
    t = r.t
    z = ex.inputs(t)
    from h2plant.fmu.sim import FmuInstance

    inputs = FmuInstance(poster_fmu).inputs
    u = np.array([[z[n][k] if n in z else (0.8 if n.startswith("I_valve") else 0.0)
                   for n in inputs] for k in range(t.size)])
    # the loop hands the sampled road over as ramps (FMI 2.0 input interpolation), as here
    ref = simulate_cs(poster_fmu, t, u, outputs=r.names, solver_stats=False, interpolate=True)
    np.testing.assert_array_equal(r.y, ref.y)
    assert np.all(r.u == 0.8)


def test_closed_loop_noise_delay_and_refusals(poster_fmu):
    ex = IsoRoad(name="r", rig="any", duration=0.2, speed=20.0, road_class="C", seed=2,
                 taper=0.1)
    noise = {f"az_corner_{c}": 0.05 for c in CORNERS}
    a = closed_loop(poster_fmu, design("skyhook"), ex, noise=noise, seed=4, delay=0.004)
    b = closed_loop(poster_fmu, design("skyhook"), ex, noise=noise, seed=4, delay=0.004)
    np.testing.assert_array_equal(a.u, b.u)
    assert np.all((a.u >= I_MIN) & (a.u <= I_MAX))
    with pytest.raises(ValueError, match="noise: 'az_wheel_fl' is not a sensor"):
        closed_loop(poster_fmu, design("skyhook"), ex, noise={"az_wheel_fl": 0.1})
    with pytest.raises(ValueError, match="delay = -0.001: expected a delay >= 0 s"):
        closed_loop(poster_fmu, design("skyhook"), ex, delay=-0.001)
    with pytest.raises(ValueError, match="runs on the road rig"):
        closed_loop(poster_fmu, design("skyhook"),
                       Excitation(name="b", rig="road", duration=0.2, speed=10.0))


def test_fractional_delay_interpolates_the_samples():
    """A delay between two samples: the controller sees the linear interpolation of the two
    samples around it (a 5 ms delay at 2 ms steps: half of 4 ms and half of 6 ms ago)."""
    from h2plant.control.closed_loop import _delay_steps, _delayed

    assert _delay_steps(0.005, 0.002) == (2, pytest.approx(0.5))
    assert _delay_steps(0.004, 0.002) == (2, 0.0)
    n, f = _delay_steps(0.005, 0.002)
    hist = [np.zeros(1)] * (n + 2)
    seen = []
    for k in range(1, 10):
        hist.append(np.array([float(k)]))
        seen.append(float(_delayed(hist, n, f)[0]))
    # sample k is taken at step k; at step k the controller sees k - 2.5 (0 before the start)
    assert seen[3:] == pytest.approx([k - 2.5 for k in range(4, 10)])
    hist = [np.zeros(1)] * 2  # an integer delay: the sample n steps old
    out = []
    for k in range(1, 5):
        hist.append(np.array([float(k)]))
        out.append(float(_delayed(hist, 1, 0.0)[0]))
    assert out == [0.0, 1.0, 2.0, 3.0]


@pytest.mark.parametrize("delay, steps", [(0.0, 0.0), (0.002, 1.0), (0.004, 2.0),
                                          (0.005, 2.5)])
def test_closed_loop_delay_is_the_one_asked_for(poster_fmu, delay, steps):
    """Through the FMU loop: with a delay of ``steps`` controller steps the controller sees,
    at step k, the recorded (noise-free) sample of step k - steps (interpolated between two
    samples for a fraction; the start value before the run)."""
    from h2plant.control.controllers import Controller

    class Probe(Controller):
        def reset(self):
            super().reset()
            self.seen = []

        def step(self, t, y):
            self.seen.append(float(y[0]))
            return np.full(8, 1.0)

    ex = IsoRoad(name="r", rig="any", duration=0.1, speed=20.0, road_class="C", seed=2,
                 taper=0.02)
    probe = Probe(0.002, ["stroke_vel_fl"])
    r = closed_loop(poster_fmu, probe, ex, delay=delay)
    y = r["stroke_vel_fl"]
    k = np.arange(4, y.size - 1)
    lo, f = int(steps), steps - int(steps)
    want = (1 - f) * y[k - lo] + f * y[k - lo - 1]
    np.testing.assert_allclose(np.array(probe.seen)[k], want, rtol=0, atol=1e-15)
    assert np.ptp(y[k]) > 1e-3  # the sensor moves: a wrong delay would show


def test_run_cases_records_failures_and_keeps_order(poster_fmu):
    ex = IsoRoad(name="r", rig="any", duration=0.1, speed=20.0, road_class="B", seed=1,
                 taper=0.05)
    cases = [Case("ok", str(poster_fmu), ex, "constant", "H2Poster", {"current": 1.0}),
             Case("bad", str(poster_fmu), ex, "constant", "H2Poster", {"current": 9.0}),
             Case("ok2", str(poster_fmu), ex, "groundhook", "H2Poster")]
    res = run_cases(cases, jobs=2, progress=False)
    assert [r.case for r in res] == ["ok", "bad", "ok2"]
    assert res[0].status == "ok" and res[2].status == "ok"
    assert res[1].status == "failed" and "current = 9.0" in res[1].message


def _h2plant(*args, cwd=None):
    import subprocess
    import sys

    return subprocess.run([sys.executable, "-m", "h2plant.cli", *map(str, args)], cwd=cwd,
                          capture_output=True, text=True, timeout=900)


def _md_tables(text):
    """Every Markdown table of ``text`` as a list of its rows."""
    tables, cur = [], []
    for line in text.splitlines():
        if line.startswith("|"):
            cur.append(line)
        elif cur:
            tables.append(cur)
            cur = []
    return tables + ([cur] if cur else [])


def assert_tables_well_formed(text):
    """Item 7: every row of every table has as many cells as its header (pipes in cells are
    escaped)."""
    from h2plant.control.report import md_cells

    tables = _md_tables(text)
    assert tables
    for t in tables:
        n = md_cells(t[0])
        assert n >= 2 and all(md_cells(r) == n for r in t), t[0]


def test_control_command_short_campaign(built_fmus, tmp_path):
    """`h2plant control` end to end on shortened runs: every case runs, the indicators, traces,
    figures and the summary with its targets table are written; the shortened summary says so
    in its title and on every target row (issue 27 item 6); tables are well formed (item 7)."""
    out = tmp_path / "ctrl"
    fmu_dir = built_fmus["H2Poster"].parent
    r = _h2plant("control", "--out", out, "--fmu-dir", fmu_dir, "--short", "0.05",
                 "--excitation", "iso_C_20", "--excitation", "step_steer", "--controller", "lqr",
                 "--controller", "groundhook", "--no-bound", "--no-robustness", "-j", "2")
    assert r.returncode == 0, r.stderr[-2000:]
    rows = (out / "kpis.csv").read_text().splitlines()
    assert len(rows) == 1 + 2 * (7 + 2 + 1)
    assert all(",ok," in row for row in rows[1:])
    summary = (out / "summary.md").read_text()
    assert summary.splitlines()[0].endswith("(shortened runs: x0.05 of the stated durations)")
    targets = summary.split("## Targets", 1)[1].split("##", 1)[0]
    judged = [line for line in targets.splitlines() if line.startswith("| [")]
    assert len(judged) >= 2 and all(line.startswith("| [shortened runs, x0.05]")
                                    for line in judged)
    assert "class C at 20 m/s" in summary and "step steer: peak roll" in summary
    assert "Not judged:" in summary and "clairvoyant bound" in summary  # --no-bound
    assert_tables_well_formed(summary)
    assert "peak \\|roll\\|" in summary
    for f in ("comfort_vs_road_holding.png", "wk_psd.png", "trace_step_steer_roll.png"):
        assert (out / f).stat().st_size > 10_000
    assert (out / "traces" / "iso_C_20" / "lqr.csv").is_file()
    # missed targets are listed on stderr; --check turns them into exit status 1 (item 10)
    missed = [line for line in r.stderr.splitlines()
              if line.startswith("h2plant control: target not met:")]
    judged_no = [line for line in judged if line.rstrip().endswith("| no |")]
    assert len(missed) == len(judged_no)


def test_control_command_not_judged_and_constant_only(built_fmus, tmp_path):
    """Item 8: no target road, so the targets are listed as not judged with what they need;
    item 9: `--controller constant` runs the constant currents (and the reference car) alone;
    item 10: with nothing judged, --check exits 0."""
    out = tmp_path / "c"
    r = _h2plant("control", "--out", out, "--fmu-dir", built_fmus["H2Poster"].parent,
                 "--short", "0.05", "--excitation", "step_steer", "--controller", "constant",
                 "--check", "-j", "2")
    assert r.returncode == 0, r.stderr[-2000:]
    rows = (out / "kpis.csv").read_text().splitlines()
    assert len(rows) == 1 + 7 + 1
    summary = (out / "summary.md").read_text()
    targets = summary.split("## Targets", 1)[1].split("\n## ", 1)[0]
    assert "Not judged:" in targets
    nj = [line for line in targets.splitlines() if line.startswith("- ")]
    assert len(nj) == 4 and all("needs" in line for line in nj)
    assert_tables_well_formed(summary)


def test_control_command_params_file(built_fmus, tmp_path):
    """`--params FILE`: names applied to the variants that have them, said in the summary; an
    unknown name or a value out of range is refused in one line (exit 2) before any run."""
    good = tmp_path / "p.toml"
    good.write_text('"ces.area_scale" = 1.2\n"front.spring_rate" = 30000.0\n')
    base = ["control", "--fmu-dir", built_fmus["H2Poster"].parent, "--short", "0.05",
            "--excitation", "step_steer", "--controller", "constant", "--no-traces", "-j", "2"]
    r = _h2plant(*base, "--out", tmp_path / "a", "--params", good)
    assert r.returncode == 0, r.stderr[-2000:]
    text = (tmp_path / "a" / "summary.md").read_text()
    assert f"FMU parameters from `{good}`" in text and "`ces.area_scale` = 1.2" in text
    plain = _h2plant(*base, "--out", tmp_path / "b")
    assert plain.returncode == 0
    ka = (tmp_path / "a" / "kpis.csv").read_text().splitlines()
    kb = (tmp_path / "b" / "kpis.csv").read_text().splitlines()
    assert ka[1].split(",")[8:] != kb[1].split(",")[8:]  # the plant changed
    for text, msg in (('"no.such" = 1.0\n', "field 'no.such' = 1: expected a parameter of"),
                      ('"ces.area_scale" = -5.0\n',
                       "field 'ces.area_scale' = -5: expected a value in the range of")):
        bad = tmp_path / "bad.toml"
        bad.write_text(text)
        r = _h2plant(*base, "--out", tmp_path / "never", "--params", bad)
        assert r.returncode == 2 and msg in r.stderr, r.stderr
        assert not (tmp_path / "never").exists()
    # values the FMU refuses together: one usage error before any run, not failed runs
    bad.write_text('"accumulator.p0" = 2.5e6   # Pa, above circuit.p_static\n')
    r = _h2plant(*base, "--out", tmp_path / "never", "--params", bad)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert (f"H2Poster refuses to initialise with the values of --params {bad}: "
            "fmi2ExitInitializationMode: the parameters violate the relation "
            "'accumulator.p0 < circuit.p_static'") in r.stderr
    assert "closed-loop runs" not in r.stderr and not (tmp_path / "never").exists()


def test_control_command_check_exits_1_on_a_missed_target(built_fmus, tmp_path):
    """Item 10: a missed target is a result (exit 0, listed on stderr) unless --check asks
    for exit status 1."""
    out = tmp_path / "k"
    args = ["control", "--fmu-dir", built_fmus["H2Poster"].parent, "--short", "0.03",
            "--excitation", "iso_C_20", "--controller", "groundhook", "--no-bound",
            "--no-robustness", "--no-traces", "-j", "2"]
    r = _h2plant(*args, "--out", out)
    missed = [line for line in r.stderr.splitlines()
              if line.startswith("h2plant control: target not met:")]
    assert r.returncode == 0 and missed, r.stderr[-2000:]
    r = _h2plant(*args, "--out", tmp_path / "k2", "--check")
    assert r.returncode == 1 and "target not met:" in r.stderr
    assert "--check: a judged target does not hold; exit status 1" in r.stderr


@pytest.mark.parametrize("args, text", [
    (["--controller", "skyhok"], "--controller 'skyhok': expected one of"),
    (["--excitation", "iso_Z_20"], "--excitation 'iso_Z_20': expected one of"),
    (["--short", "0"], "--short 0.0: expected a fraction"),
    (["--jobs", "0"], "expected an integer >= 1"),
    (["--params", "no_such_file.toml"], "--params no_such_file.toml: no such file"),
])
def test_control_command_refuses_bad_flags(tmp_path, args, text):
    out = tmp_path / "never"
    r = _h2plant("control", "--out", out, *args)
    assert r.returncode == 2 and text in r.stderr
    assert not out.exists()


def test_control_help_states_the_exit_status_rule():
    """The rule of every command that runs the FMUs (h2plant.cli.exit_status_epilog), with
    --check, --params FILE and --rebuild as for paper and scenario."""
    r = _h2plant("control", "--help")
    text = " ".join(r.stdout.split())
    assert r.returncode == 0
    assert "exit status: 0 = the command did its job" in text and "targets that do not hold" in text
    assert "1 = a run failed at run time" in text and "2 = usage error" in text
    assert "--check was given and a judged target does not hold" in text
    assert "--check " in text and "--params FILE" in text and "--rebuild" in text


def test_control_command_refuses_a_file_as_out(tmp_path):
    f = tmp_path / "file.txt"
    f.write_text("x")
    r = _h2plant("control", "--out", f)
    assert r.returncode == 2 and "is an existing file" in r.stderr


def test_per_sample_inverse_equals_the_vectorised_one(vmap):
    rng = np.random.default_rng(5)
    v = rng.normal(scale=0.3, size=400)
    F = rng.normal(scale=800.0, size=400)
    v[:5] = [0.0, 1e-6, -3.0, 3.0, 0.1]
    np.testing.assert_allclose(vmap.currents_for_forces(v, F), vmap.current_for_force(v, F),
                               rtol=0, atol=1e-12)
    I = rng.uniform(0.2, 1.7, size=400)
    np.testing.assert_allclose(vmap.forces(v, I), vmap.force(v, I), rtol=1e-12, atol=1e-9)


def test_committed_summary_tables_are_well_formed():
    from h2plant.modeldata import checkout_root

    assert_tables_well_formed((checkout_root() / "docs" / "control" / "summary.md").read_text())


def test_readme_quotes_the_committed_control_results():
    """docs/control.md's control targets (the guide README links to) are the rows of
    docs/control/summary.md (written by `h2plant control --out docs/control --no-traces`), so
    they cannot drift apart."""
    from h2plant.modeldata import checkout_root

    root = checkout_root()
    summary = (root / "docs" / "control" / "summary.md").read_text()
    readme = (root / "docs" / "control.md").read_text()
    rows = [line for line in summary.split("## Targets", 1)[1].split("##", 1)[0].splitlines()
            if line.startswith("| ") and not line.startswith("| target")]
    assert len(rows) >= 2
    for row in rows:
        assert row in readme, row
    for fig in ("comfort_vs_road_holding.png", "wk_psd.png"):
        assert f"](control/{fig})" in readme and (root / "docs" / "control" / fig).is_file()


def test_lqr_example_runs(built_fmus):
    """examples/design_lqr_closed_loop.py, as a user runs it."""
    import subprocess
    import sys

    from h2plant.modeldata import checkout_root

    script = checkout_root() / "examples" / "design_lqr_closed_loop.py"
    r = subprocess.run([sys.executable, str(script), str(built_fmus["H2Poster"])],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    wk = float(r.stdout.split("Wk RMS ")[1].split()[0])
    assert 0.3 < wk < 3.0


def test_tuning_example_runs(built_fmus, tmp_path):
    """examples/tune_skyhook_iso2631.py (issue 28 item 5): under 60 lines, from any folder,
    ending in the ISO 2631 indicators of the tuned controller and of a constant current."""
    import subprocess
    import sys

    from h2plant.modeldata import checkout_root

    script = checkout_root() / "examples" / "tune_skyhook_iso2631.py"
    assert len(script.read_text().splitlines()) < 60
    r = subprocess.run([sys.executable, str(script), str(built_fmus["H2Poster"])], cwd=tmp_path,
                       capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-2000:]
    last = r.stdout.strip().splitlines()[-2:]
    assert last[0].startswith("skyhook") and last[1].startswith("constant 1.0 A")
    for line in last:
        wk = float(line.split("Wk RMS ")[1].split()[0])
        assert 0.3 < wk < 3.0 and "VDV" in line and "We roll" in line


def _row(kind, label, wk, tyre, contacts=0.0):
    from h2plant.control.report import TARGET_ROAD, Row

    return Row(f"{TARGET_ROAD}/{label}", TARGET_ROAD, kind, label,
               {"wk_rms_az": wk, "tyre_load_rms_rel": tyre, "stop_contacts": contacts}, "ok", "",
               0.0, 20.0)


@pytest.mark.parametrize("wk, tyre, met, against", [
    (0.80, 0.300, "yes", "1 A"),   # 0.80 vs 1 A's 1.00 (tyre 0.30 within 5 %): 20 %
    (0.90, 0.300, "no", "1 A"),    # 10 %
    (0.85, 0.250, "no", "0.3 A"),  # better road holding than every constant: against all,
    (0.78, 0.250, "yes", "0.3 A"), # the most comfortable (0.3 A, Wk 0.95): 10.5 % / 17.9 %
])
def test_comfort_target_compares_with_the_constants(wk, tyre, met, against):
    """The 15 % target against the constants of no worse road holding (tyre load within 5 %),
    and against every constant when the controller holds the road better than all of them:
    never met because nothing was compared."""
    from h2plant.control.report import targets

    const = [_row("constant", "0.3 A", 0.95, 0.40), _row("constant", "1 A", 1.00, 0.30),
             _row("constant", "1.6 A", 1.20, 0.29)]
    judged, _ = targets(const + [_row("controller", "lqr", wk, tyre)])
    (row,) = [j for j in judged if j[0].startswith("class C at 20 m/s: best causal")]
    assert row[2] == met, row
    assert (f"against {against} (" in row[1]) is (tyre == 0.300), row
    assert (f"against the most comfortable, {against} (" in row[1]) is (tyre == 0.250), row
    g = 1 - wk / {"1 A": 1.00, "0.3 A": 0.95}[against]
    assert f"{100 * g:.1f} %" in row[1]


def test_what_a_run_sets_wins_over_the_params_file():
    """`--params`: an excitation's own values (the road rig's speed v0) replace the file's in
    its runs and are named in the summary's header; the robustness corners' plant data replace
    it in those runs only (one sentence); every other run takes the file's values."""
    from pathlib import Path

    from h2plant.control.cli import VARIANTS, _overrides
    from h2plant.control.report import build_cases
    from h2plant.paramfile import ParamSet

    ps = ParamSet(Path("p.toml"), {"v0": 15.0, "ces.area_scale": 1.1},
                  {"v0": ("H2Road", "RefRoad"), "ces.area_scale": ("H2Poster", "H2Road")},
                  tuple(VARIANTS))
    cases = build_cases({v: f"{v}.fmu" for v in VARIANTS}, load_campaign(), controllers=["lqr"],
                        excitations=["bump", "iso_C_20"],
                        params={v: ps.for_variant(v) for v in VARIANTS}, robustness=True)
    by = {c.name: c for c in cases}
    assert "v0" not in by["bump/H2_1A"].start_values  # the bump's 10 m/s, not the file's 15
    assert by["bump/H2_1A"].start_values["ces.area_scale"] == 1.1
    assert by["iso_C_20/lqr"].start_values == {"ces.area_scale": 1.1}
    assert by["iso_C_20/plant llll/lqr"].start_values["ces.area_scale"] == 0.8
    assert by["iso_C_20/Ref_ARB"].start_values == {}
    notes, corners = _overrides(ps, cases)
    assert notes == {("v0", "excitation bump"): 10.0}
    assert corners == ("The robustness corners set their own `ces.area_scale` (0.8 and 1.2) "
                       "over the file's values, which every other run uses.")
    head = ps.header(notes)
    assert "`v0` = 15 (not used: replaced by the value of excitation bump (10))" in head
    assert "`ces.area_scale` = 1.1;" in head
