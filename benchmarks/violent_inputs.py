"""Violent inputs: the cavitation grid on the circuit and the violent-input matrix on the FMUs.

Two parts, each printing a Markdown table (pasted into ``benchmarks/RESULTS_violent.md``):

``--circuit``: ``load_circuit("kinetic_h2")`` driven at its cylinders by a pure roll, bounce or
warp of amplitude ``a`` per cylinder at stroke rate ``v`` (a ramp from the design stroke, then
held), integrated by solve_ivp Radau and BDF with the exact Jacobian. Per case: status, lowest
pressure, largest cavity, oil-mass drift per sub-circuit, f/J/LU counts.

``--issue-case``: the case of issue 12 (50 mm of pure roll at 1 m/s, then held to 0.5 s) with
Radau, BDF and LSODA at rtol 1e-6; run it on an older tree (``PYTHONPATH=<tree>/src``) to see
the failure the cavity law removes.

``--fmu DIR``: the matrix of :func:`fmu_cases` on the FMUs in ``DIR`` (H2Poster, H2Road and,
with ``--variants``, the reference car): road/post steps, a bump at 30 m/s (road 0.12 m, posts
0.2 m), valve-current steps between their limits every 10 ms, posts at 2 m/s into the bump
stops, uneven posts at initialisation, a roll/bounce/warp grid at up to 2 m/s, every parameter
at its range limits (low and high, one at a time, the FMU's own modelDescription ranges), and on
the road rig the bump and the dip at the limits of the declared height range, driven over at
5-70 m/s with the steepest, sharpest and longest slopes the ranges allow
(:func:`bump_limit_cases`; ``--only 'bump at'`` runs them alone). Each case ends
``completed`` (every step fmi2OK, every output finite), ``refused`` (fmi2Error at
initialisation, with the FMU's message) or ``discarded`` (fmi2Discard, with its message);
anything else (NaN output, a call failing without a message, a negative pressure) is a
``FAILURE`` and the exit status is 1.

    python benchmarks/violent_inputs.py --circuit
    python benchmarks/violent_inputs.py --fmu build/fmu [--variants H2Poster H2Road] [--brief]

``--paper-diff BEFORE AFTER``: every run of the paper's experiments (``h2plant paper``, the runs
of ``ci/fmu_output_digest.py``) on the FMUs in two folders: per run, whether the raw outputs are
bitwise equal, and the largest difference of each output relative to its largest magnitude.

    python benchmarks/violent_inputs.py --paper-diff /tmp/before/fmu build/fmu
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import dataclass, field

import numpy as np

MODES = {"roll": (-1.0, 1.0, -1.0, 1.0), "bounce": (-1.0, -1.0, -1.0, -1.0),
         "warp": (-1.0, 1.0, 1.0, -1.0)}  # fl fr rl rr, -1 = compress (circuit) / post up (FMU)
CORNERS = ("fl", "fr", "rl", "rr")
PRESSURES = tuple(f"p_{k}_{c}" for k in ("reb", "comp") for c in CORNERS) + ("p_acc_a", "p_acc_b")


# -- the circuit grid -----------------------------------------------------------------------
def circuit_case(c, mode, amplitude, rate, method, t_hold=0.1, rtol=1e-5):
    """One stroke ramp + hold on the circuit; returns a dict of figures."""
    from scipy.integrate import solve_ivp

    num = c.numeric()
    n = len(c.cylinders)
    Z0 = c.u0[:n].copy()
    direction = np.array(MODES[mode])
    base = c.make_u(I=1.0)
    t_ramp = amplitude / rate
    t_end = t_ramp + t_hold

    def u_of(t):
        u = base.copy()
        u[:n] = Z0 + direction * rate * min(t, t_ramp)
        u[n:2 * n] = direction * rate * (t < t_ramp)
        return u

    nominal = np.array([v.nominal for v in c.states])
    x0 = c.rest_state()
    tic = time.perf_counter()
    sol = solve_ivp(lambda t, y: num.rhs(y, u_of(t)), (0.0, t_end), x0, method=method,
                    jac=lambda t, y: num.jac(y, u_of(t)), rtol=rtol, atol=rtol * nominal,
                    t_eval=np.linspace(0.0, t_end, 201))
    seconds = time.perf_counter() - tic
    p = sol.y[:c._nv]
    m = np.array([np.asarray(c.oil_mass(sol.y[:, k], u_of(sol.t[k]), c.p0)).ravel()
                  for k in range(sol.t.size)])
    p_vap = float(c.p0[c.param_index("oil.vapour_pressure")])
    return {
        "mode": mode, "a": amplitude, "v": rate, "method": method, "status": sol.status,
        "message": sol.message, "t": float(sol.t[-1]), "t_end": t_end,
        "p_min": float(p.min()), "p_max": float(p.max()), "p_vap": p_vap,
        "finite": bool(np.all(np.isfinite(sol.y))),
        "drift": float(np.abs(m / m[0] - 1).max()), "nfev": sol.nfev, "njev": sol.njev,
        "nlu": sol.nlu, "seconds": seconds,
    }


def circuit_grid(modes, amplitudes, rates, methods):
    from h2plant.hydraulics import load_circuit

    c = load_circuit("kinetic_h2")
    rows = []
    print("| mode | a [mm] | v [m/s] | method | outcome | lowest p [Pa] | highest p [bar] | "
          "oil-mass drift | f / J / LU |")
    print("|---|---|---|---|---|---|---|---|---|")
    for mode in modes:
        for a in amplitudes:
            for v in rates:
                for method in methods:
                    r = circuit_case(c, mode, a, v, method)
                    ok = (r["status"] == 0 and r["finite"] and r["p_min"] >= 0.0)
                    rows.append((r, ok))
                    outcome = "completed" if ok else f"FAILURE ({r['message']})"
                    print(f"| {mode} | {a * 1e3:.0f} | {v:g} | {method} | {outcome} | "
                          f"{r['p_min']:.0f} | {r['p_max'] / 1e5:.1f} | {r['drift']:.1e} | "
                          f"{r['nfev']} / {r['njev']} / {r['nlu']} |", flush=True)
    return rows


# -- the FMU matrix -------------------------------------------------------------------------
@dataclass
class Case:
    """A violent-input case on one FMU: start values, an input schedule, a horizon."""

    group: str
    name: str
    values: dict = field(default_factory=dict)
    inputs: object = None  # t -> {name: value}, held over each communication step
    t_end: float = 0.3
    h: float = 1e-3


def _ramp_hold(amplitude, rate, direction, t0=0.01):
    """Posts (road heights) ramp at ``rate`` to ``amplitude`` x direction, then hold."""
    t_ramp = amplitude / rate

    def f(t):
        s = min(max(t - t0, 0.0), t_ramp) * rate
        return {f"z_road_{c}": d * s for c, d in zip(CORNERS, direction)}

    return f


def _bump_profile(x, height=0.2, length=3.0, slope=1.0):
    """A raised-cosine ramp bump: ramp ``slope`` up, plateau, ramp down; ``x`` from its start."""
    if x <= 0.0 or x >= length:
        return 0.0
    if x < slope:
        return height * 0.5 * (1 - math.cos(math.pi * x / slope))
    if x > length - slope:
        return height * 0.5 * (1 - math.cos(math.pi * (length - x) / slope))
    return height


#: Bump geometries of :func:`bump_limit_cases`: (label, slope length [m], corner radius [m],
#: length [m]); the paper's (Fig. 13), the steepest and sharpest the ranges allow, long slopes.
BUMP_GEOMETRIES = (("1 m slopes", 1.0, 0.05, 3.0), ("5 mm slopes", 0.005, 0.05, 3.0),
                   ("5 mm slopes, 0.1 mm corners", 0.005, 1e-4, 3.0),
                   ("5 m slopes", 5.0, 0.05, 10.0))
BUMP_SPEEDS = (5.0, 10.0, 15.0, 20.0, 30.0, 50.0, 70.0)  # [m/s]


def bump_limit_cases(h2, h_max, brief=False, heights=None):
    """The road bump at the limits of its declared height range (issue 27: every value inside
    the ranges must complete or be refused before the run), over and out of it: +-max height
    x :data:`BUMP_GEOMETRIES` x :data:`BUMP_SPEEDS` x (H2) 0.3 and 1.6 A. The front wheels
    reach the bump 0.05 s after the start; the run goes on 2 s after the rear wheels leave it,
    through any flight and landing. ``brief``: the four cases nearest to failing when measured
    (10 m/s, 5 mm slopes and 0.1 mm corners; 12.5 and 20 m/s, 1 m slopes). ``h_max``: the
    FMU's declared largest |road.bump_height| [m]; ``heights``: other |heights| [m] instead
    (beyond the range an FMU refuses them: for FMUs of a wider range, to see why it is not)."""
    picks = [(+1, BUMP_GEOMETRIES[2], 10.0, 0.3), (-1, BUMP_GEOMETRIES[2], 10.0, 0.3),
             (+1, BUMP_GEOMETRIES[0], 20.0, 0.3), (-1, BUMP_GEOMETRIES[0], 12.5, 0.3)] \
        if brief else [(sign, g, v, i) for sign in (+1, -1) for g in BUMP_GEOMETRIES
                       for v in BUMP_SPEEDS for i in ((0.3, 1.6) if h2 else (None,))]
    cases = []
    for sign, (label, slope, corner, length), v0, current, size in (
            (*pick, size) for size in (heights or [h_max]) for pick in picks):
        H = sign * size
        values = {"v0": v0, "road.bump_height": H, "road.bump_start": 1.3 + 0.05 * v0,
                  "road.bump_slope_length": slope, "road.bump_corner_radius": corner,
                  "road.bump_length": length}
        name = f"{'bump' if H > 0 else 'dip'} {abs(H):g} m, {label}, {v0:g} m/s"
        if h2 and current is not None:
            values.update({f"I_valve_{k}": current for k in range(1, 9)})
            name += f", {current:g} A"
        cases.append(Case("bump at the declared limits", name, values, None,
                          t_end=0.05 + (length + 2.76) / v0 + 2.0, h=2e-3))
    return cases


def fmu_cases(variant, md_vars, brief=False, bump_heights=None):
    """The violent-input matrix for one FMU (``md_vars``: its fmpy model variables;
    ``bump_heights``: see :func:`bump_limit_cases`)."""
    road = variant.endswith("Road")
    h2 = variant.startswith("H2")
    cases = []
    bump_var = next((v for v in md_vars if v.name == "road.bump_height"), None)
    # road / post steps (held between communication steps: a true step input)
    for size in (0.05, 0.1):
        for pattern, direction in (("fl", (1, 0, 0, 0)), ("all", (1, 1, 1, 1)),
                                   ("roll", (1, -1, 1, -1))):
            def step(t, size=size, direction=direction):
                return {f"z_road_{c}": (size * d if t >= 0.05 else 0.0)
                        for c, d in zip(CORNERS, direction)}
            cases.append(Case("road step", f"{size * 1e3:.0f} mm {pattern}", inputs=step))
    # a bump at 30 m/s: on the road rig the highest the declared range allows (0.12 m since
    # issue 27: 0.2 m is refused), on the poster the posts follow a 0.2 m one
    if road:
        cases.append(Case("bump at 30 m/s", "road.bump 0.12 m",
                          {"v0": 30.0, "road.bump_height": 0.12, "road.bump_start": 5.0},
                          None, t_end=0.6, h=2e-3))
    else:
        wheelbase = 2.76

        def bump(t):
            xf = 30.0 * (t - 0.02)
            hf, hr = _bump_profile(xf), _bump_profile(xf - wheelbase)
            return {"z_road_fl": hf, "z_road_fr": hf, "z_road_rl": hr, "z_road_rr": hr}
        cases.append(Case("bump at 30 m/s", "posts follow the bump", inputs=bump,
                          t_end=0.3, h=1e-3))
    if road:
        h_max = min(abs(float(bump_var.min)), abs(float(bump_var.max)))
        cases += bump_limit_cases(h2, h_max, brief, bump_heights)
    # valve-current steps between the limits every 10 ms, posts shaking
    if h2:
        rng = np.random.default_rng(12)
        pattern = rng.integers(0, 2, size=(200, 8))

        def currents(t, pattern=pattern, alternate=False):
            k = min(int(t / 0.01), 199)
            out = {f"z_road_{c}": 0.03 * math.sin(2 * math.pi * (5 + i) * t)
                   for i, c in enumerate(CORNERS)}  # level at t = 0
            for j in range(8):
                bit = (k % 2) if alternate else pattern[k, j]
                out[f"I_valve_{j + 1}"] = 1.6 if bit else 0.3
            return out
        cases.append(Case("current steps every 10 ms", "all 0.3 <-> 1.6 A",
                          inputs=lambda t: currents(t, alternate=True), t_end=0.5))
        cases.append(Case("current steps every 10 ms", "random per valve",
                          inputs=currents, t_end=0.5))
    # posts at 2 m/s into the bump stops (and the rebound stops), then hold
    for mode, direction in (("bounce up", (1, 1, 1, 1)), ("bounce down", (-1, -1, -1, -1)),
                            ("roll", (1, -1, 1, -1)), ("warp", (1, -1, -1, 1))):
        cases.append(Case("posts at 2 m/s into the stops", f"{mode} 0.15 m",
                          inputs=_ramp_hold(0.15, 2.0, direction), t_end=0.4))
    # uneven posts at initialisation (the equilibrium solve used to diverge)
    for zr in ((0.0, -0.008, -0.0215, 0.0), (-0.04, 0.03, 0.02, -0.06)):
        cases.append(Case("uneven posts at initialisation",
                          "/".join(f"{z * 1e3:g}" for z in zr) + " mm",
                          inputs=lambda t, zr=zr: {f"z_road_{c}": z for c, z in zip(CORNERS, zr)},
                          t_end=0.1))
    # cavitation grid: roll / bounce / warp, amplitude x rate (posts), then hold
    amps = (0.05,) if brief else (0.03, 0.06)
    rates = (2.0,) if brief else (0.5, 1.0, 2.0)
    for mode, direction in MODES.items():
        for a in amps:
            for v in rates:
                cases.append(Case("roll/bounce/warp grid", f"{mode} {a * 1e3:.0f} mm at {v:g} m/s",
                                  inputs=_ramp_hold(a, v, tuple(-d for d in direction)),
                                  t_end=0.05 + a / v + 0.1))
    # every parameter at its range limits, one at a time
    for v in md_vars:
        if v.causality != "parameter":
            continue
        if brief and "table_h[" in v.name and not v.name.endswith("[0]"):
            continue
        for which, lim in (("min", v.min), ("max", v.max)):
            if lim is None:
                continue
            val = float(lim)
            if not math.isfinite(val):
                continue
            cases.append(Case("parameter at its limit", f"{v.name} = {which} {val:g}",
                              {v.name: val}, None, t_end=0.05, h=5e-3))
    return cases


_CIRCUIT = []


def _oil_mass_of(outs):
    """``y -> oil mass per sub-circuit`` [kg] from an H2 FMU's outputs (all hydraulic states and
    the strokes), with the circuit's own ``oil_mass``; None for the reference car."""
    from h2plant.hydraulics import load_circuit

    if not _CIRCUIT:
        _CIRCUIT.append(load_circuit("kinetic_h2"))
    c = _CIRCUIT[0]
    if not all(n in outs for n in c.state_names):
        return None
    hyd = [outs.index(n) for n in c.state_names]
    strokes = [outs.index(f"stroke_{k}") for k in CORNERS]
    u = c.u0.copy()

    def mass(y, params):
        u[:len(CORNERS)] = y[strokes]
        return np.asarray(c.oil_mass(y[hyd], u, params)).ravel()

    return mass


def run_fmu_case(fmu_path, unzip_dir, case, wall_limit=5.0, settings=None, record=None):
    """Run one case; returns (outcome, detail, figures). ``settings``: start values (e.g.
    ``{"rtol": 1e-4}``) under the case's own, which win.

    Figures: ``t`` reached, ``p_min`` (lowest pressure output), ``mass_change`` (largest
    relative change of a sub-circuit's oil mass between start and end, H2 with default
    parameters only)."""
    from fmpy.fmi1 import FMICallException

    from h2plant.fmu.sim import FmuError, FmuInstance

    inst = FmuInstance(fmu_path, unzip_dir=unzip_dir, name=case.name)
    try:
        values = {**(settings or {}), **case.values}
        if wall_limit is not None:
            values.setdefault("max_step_wall_time", wall_limit)
        first = case.inputs(0.0) if case.inputs else {}
        try:
            inst.initialize(values={**values, **first})
        except FmuError:
            msgs = [m for m in inst.log.messages(3) if m]  # fmi2Error and worse
            if msgs:
                return "refused", msgs[-1], {}
            return "FAILURE", "initialisation refused without a message", {}
        if "F_drive" in inst.inputs and "F_drive_eq" in inst.outputs:
            inst.set({"F_drive": float(inst.get(["F_drive_eq"])[0])})
        outs = list(inst.outputs)
        out_vr = inst.vr(outs)
        ip = [outs.index(p) for p in PRESSURES if p in outs]
        mass = _oil_mass_of(outs) if not case.values else None
        if mass is not None:
            m0 = mass(np.array(inst.fmu.getReal(out_vr)), _CIRCUIT[0].p0)
        p_min = math.inf
        n = int(round(case.t_end / case.h))
        t = 0.0
        for k in range(n):
            if case.inputs:
                inst.set(case.inputs(t))
            try:
                st = inst.fmu.doStep(t, case.h)
            except FMICallException as exc:
                st = exc.status
            if st not in (0, None):
                msgs = inst.log.messages(2)
                if st == 2 and msgs:
                    return "discarded", f"t = {t:.3f} s: {msgs[-1]}", {"t": t, "p_min": p_min}
                return "FAILURE", f"doStep status {st} at t = {t:.3f} s without a discard " \
                                  f"message: {msgs}", {}
            t = (k + 1) * case.h
            y = np.array(inst.fmu.getReal(out_vr))
            if not np.all(np.isfinite(y)):
                bad = [outs[i] for i in np.flatnonzero(~np.isfinite(y))[:3]]
                return "FAILURE", f"non-finite outputs {bad} at t = {t:.3f} s", {}
            if ip:
                p_min = min(p_min, float(y[ip].min()))
            if record is not None:  # (names, rows): every output after every step
                if not record:
                    record.append(outs)
                record.append(y)
        if ip and p_min < 0.0:
            return "FAILURE", f"negative pressure {p_min:.3g} Pa", {}
        fig = {"t": t, "p_min": p_min}
        if mass is not None:
            fig["mass_change"] = float(np.abs(mass(y, _CIRCUIT[0].p0) / m0 - 1.0).max())
        return "completed", "", fig
    finally:
        inst.free()


def projection_check(fmu_dir, variants, only, wall_limit=600.0, out=sys.stdout):
    """The cases named by ``only`` at the defaults with ``project_invariants`` 0, 1 and 2,
    against a tight reference of the same FMU (rtol = atol = 1e-8, no projection): the oil-mass
    change, the lowest pressure and the largest deviation from the reference over the run of
    the accumulator pressures p_acc_a/b [Pa] (where oil gained or lost shows, through the gas
    spring) and of z_body [mm] (outputs after every communication step). Chamber pressures are
    left out: where a cylinder reaches its end they spike to hundreds of bar within a step, and
    their largest deviation measures only when the spike falls."""
    from pathlib import Path

    from fmpy import extract, read_model_description

    runs = [("reference: rtol = atol = 1e-8, projection off",
             {"rtol": 1e-8, "atol": 1e-8, "project_invariants": 0}),
            ("rtol = atol = 1e-10, projection off (the reference's own error)",
             {"rtol": 1e-10, "atol": 1e-10, "project_invariants": 0})]
    runs += [(f"defaults, project_invariants = {m}", {"project_invariants": m})
             for m in (0, 1, 2)]
    print("| FMU | case | run | outcome | lowest pressure [Pa] | oil-mass change | "
          "largest p_acc deviation [Pa] | largest z_body deviation [mm] |", file=out)
    print("|---|---|---|---|---|---|---|---|", file=out)
    for variant in variants:
        path = Path(fmu_dir) / f"{variant}.fmu"
        md = read_model_description(str(path))
        unzip = extract(str(path))
        cases = [c for c in fmu_cases(variant, md.modelVariables)
                 if not c.values and any(t in c.name for t in only)]
        if not cases:
            raise ValueError(f"--only {only}: no default-parameter case of {variant} matches")
        for case in cases:
            ref = None
            for label, settings in runs:
                rec = []
                outcome, detail, fig = run_fmu_case(path, unzip, case, wall_limit, settings, rec)
                Y = np.array(rec[1:]) if len(rec) > 1 else None
                if ref is None:
                    ref = (rec[0], Y) if Y is not None else None
                dp = dz = float("nan")
                if ref is not None and Y is not None and len(Y) == len(ref[1]):
                    names = ref[0]
                    ip = [names.index(p) for p in ("p_acc_a", "p_acc_b")]
                    iz = names.index("z_body")
                    dp = float(np.abs(Y[:, ip] - ref[1][:, ip]).max())
                    dz = float(np.abs(Y[:, iz] - ref[1][:, iz]).max()) * 1e3
                mc = fig.get("mass_change", float("nan"))
                print(f"| {variant} | {case.name} | {label} | {outcome} | "
                      f"{fig.get('p_min', float('nan')):.0f} | {mc:.1e} | {dp:.3g} | "
                      f"{dz:.3g} |", file=out, flush=True)


def fmu_matrix(fmu_dir, variants, brief=False, wall_limit=5.0, out=sys.stdout, settings=None,
               only=None, bump_heights=None):
    """Every case of :func:`fmu_cases` on each variant (``only``: cases whose name or group
    contains one of these strings), with ``settings`` under each case's start values."""
    from pathlib import Path

    from fmpy import extract, read_model_description

    results = []
    for variant in variants:
        path = Path(fmu_dir) / f"{variant}.fmu"
        md = read_model_description(str(path))
        known = {v.name for v in md.modelVariables}
        unknown = sorted(set(settings or {}) - known)
        if unknown:
            from h2plant.fmu.table import SOLVER_PARAMS

            raise ValueError(f"{variant}: --set {', '.join(unknown)}: not a variable of the FMU "
                             f"(solver parameters: {', '.join(p.name for p in SOLVER_PARAMS)})")
        cases = [c for c in fmu_cases(variant, md.modelVariables, brief=brief,
                                      bump_heights=bump_heights)
                 if not only or any(o in c.name or o in c.group for o in only)]
        if not cases:
            raise ValueError(f"{variant}: --only {' '.join(map(repr, only))} matches no case "
                             "name or group (e.g. 'warp 0.15 m', 'posts follow the bump', "
                             "'50 mm fl', 'bump at')")
        unzip = extract(str(path))
        for case in cases:
            tic = time.perf_counter()
            outcome, detail, fig = run_fmu_case(path, unzip, case, wall_limit, settings)
            results.append((variant, case, outcome, detail, fig, time.perf_counter() - tic))
    return results


def summarise(results, out=sys.stdout, detail_groups=None):
    """Markdown: per variant x group counts; every non-completed case with its message."""
    from collections import Counter, OrderedDict

    counts = OrderedDict()
    for variant, case, outcome, *_ in results:
        counts.setdefault((variant, case.group), Counter())[outcome] += 1
    print("| FMU | case group | cases | completed | discarded | refused | FAILURE |", file=out)
    print("|---|---|---|---|---|---|---|", file=out)
    for (variant, group), c in counts.items():
        print(f"| {variant} | {group} | {sum(c.values())} | {c['completed']} | "
              f"{c['discarded']} | {c['refused']} | {c['FAILURE']} |", file=out)
    print("\nCases that did not complete, and every case outside the parameter sweep:\n",
          file=out)
    print("| FMU | case | outcome | lowest pressure [Pa] | oil-mass change | message |", file=out)
    print("|---|---|---|---|---|---|", file=out)
    for variant, case, outcome, detail, fig, _ in results:
        if outcome == "completed" and case.group == "parameter at its limit":
            continue
        msg = detail.replace("|", "/")
        if len(msg) > 240:
            msg = msg[:240] + " ..."
        pm = fig.get("p_min", math.nan) if fig else math.nan
        dm = fig.get("mass_change") if fig else None
        print(f"| {variant} | {case.group}: {case.name} | {outcome} | "
              f"{'' if not math.isfinite(pm) else f'{pm:.0f}'} | "
              f"{'' if dm is None else f'{dm:.1e}'} | {msg} |", file=out)


def paper_runs(fmu_dir, jobs=None):
    """``{scenario/experiment/case: (t, names, y)}`` of the paper's runs on ``fmu_dir``."""
    import tempfile
    from pathlib import Path

    from h2plant.scenarios.runner import VARIANTS, run_scenario
    from h2plant.scenarios.spec import load_scenario, scenario_names

    fmus = {v: Path(fmu_dir) / f"{v}.fmu" for v in VARIANTS}
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name in scenario_names():
            for r in run_scenario(load_scenario(name), tmp, fmus, jobs=jobs):
                out[f"{name}/{r.experiment}/{r.case}"] = (np.asarray(r.t), list(r.names),
                                                          np.asarray(r.y, dtype=np.float64))
    return out


def paper_diff(before, after, jobs=None, out=sys.stdout):
    a, b = paper_runs(before, jobs), paper_runs(after, jobs)
    same = 0
    worst = (0.0, "", "")
    print("| run | bitwise equal | largest relative output difference | in output |", file=out)
    print("|---|---|---|---|", file=out)
    for key in sorted(a):
        ta, na, ya = a[key]
        tb, nb, yb = b[key]
        equal = na == nb and ya.shape == yb.shape and np.array_equal(ya, yb) \
            and np.array_equal(ta, tb)
        same += equal
        if na != nb or ya.shape != yb.shape:
            print(f"| {key} | no | shapes differ | |", file=out)
            continue
        scale = np.maximum(np.abs(ya).max(axis=0), 1e-12)
        rel = (np.abs(ya - yb).max(axis=0) / scale)
        k = int(np.argmax(rel))
        worst = max(worst, (float(rel[k]), key, na[k]))
        print(f"| {key} | {'yes' if equal else 'no'} | {rel[k]:.2e} | {na[k]} |", file=out)
    print(f"\n{same} of {len(a)} runs bitwise equal; largest relative difference "
          f"{worst[0]:.2e} ({worst[1]}, {worst[2]})", file=out)
    return same, len(a), worst


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=__doc__.split("\n\n", 1)[1])
    ap.add_argument("--circuit", action="store_true", help="run the circuit grid (solve_ivp)")
    ap.add_argument("--issue-case", action="store_true",
                    help="the roll of issue 12 with Radau, BDF and LSODA")
    ap.add_argument("--fmu", metavar="DIR", help="run the FMU matrix on the FMUs in DIR")
    ap.add_argument("--variants", nargs="+", default=["H2Poster", "H2Road"],
                    help="FMU variants of --fmu (default: H2Poster H2Road)")
    ap.add_argument("--paper-diff", nargs=2, metavar=("BEFORE", "AFTER"),
                    help="compare the paper's runs on the FMUs of two folders")
    ap.add_argument("--jobs", type=int, default=None, help="parallel runs of --paper-diff")
    ap.add_argument("--brief", action="store_true",
                    help="fewer cases: one grid point per mode, one road-table parameter")
    ap.add_argument("--wall-limit", type=float, default=5.0,
                    help="max_step_wall_time set on every FMU case [s] (default 5)")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                    help="a start value for every FMU case, under the case's own (repeatable; "
                         "e.g. --set rtol=1e-4 --set atol=1e-4)")
    ap.add_argument("--only", nargs="+", metavar="TEXT",
                    help="FMU cases whose name or group contains one of these (e.g. "
                         "'warp 0.15 m', 'bump at')")
    ap.add_argument("--bump-height", type=float, nargs="+", metavar="M",
                    help="the cases 'bump at the declared limits' at these |heights| [m] "
                         "instead of the range's limit (FMUs refuse heights beyond it)")
    ap.add_argument("--projection-check", action="store_true",
                    help="with --fmu: the --only cases (default: the poster bump) with "
                         "project_invariants 0, 1, 2 against a tight reference")
    args = ap.parse_args(argv)
    if args.bump_height and not all(0.0 < h < math.inf for h in args.bump_height):
        ap.error(f"--bump-height {' '.join(map(str, args.bump_height))}: expected positive "
                 "heights in m")
    settings = {}
    for item in args.set:
        name, sep, value = item.partition("=")
        try:
            if not sep or not name:
                raise ValueError
            settings[name] = float(value)
        except ValueError:
            ap.error(f"--set {item!r}: expected NAME=NUMBER, e.g. rtol=1e-4")
    if not (args.circuit or args.fmu or args.paper_diff or args.issue_case):
        ap.error("give --circuit, --fmu DIR and/or --paper-diff BEFORE AFTER")
    failed = 0
    if args.paper_diff:
        paper_diff(*args.paper_diff, jobs=args.jobs)
    if args.issue_case:
        from h2plant.hydraulics import load_circuit

        c = load_circuit("kinetic_h2")
        print("| method | solve_ivp status | reached t [s] | lowest p [Pa] | oil-mass drift | "
              "f / J / LU |")
        print("|---|---|---|---|---|---|")
        for method in ("Radau", "BDF", "LSODA"):
            r = circuit_case(c, "roll", 0.05, 1.0, method, t_hold=0.45, rtol=1e-6)
            print(f"| {method} | {r['status']}: {r['message']} | {r['t']:.4f} | "
                  f"{r['p_min']:.4g} | {r['drift']:.1e} | {r['nfev']} / {r['njev']} / "
                  f"{r['nlu']} |", flush=True)
    if args.circuit:
        rows = circuit_grid(("roll", "bounce", "warp"), (0.04, 0.075), (1.0, 2.0),
                            ("Radau", "BDF"))
        failed += sum(not ok for _, ok in rows)
    if args.projection_check:
        if not args.fmu:
            ap.error("--projection-check needs --fmu DIR")
        try:
            projection_check(args.fmu, args.variants, args.only or ["posts follow the bump"])
        except ValueError as exc:
            ap.error(str(exc))
        return 0
    if args.fmu:
        tic = time.perf_counter()
        try:
            res = fmu_matrix(args.fmu, args.variants, brief=args.brief,
                             wall_limit=args.wall_limit, settings=settings, only=args.only,
                             bump_heights=args.bump_height)
        except ValueError as exc:
            ap.error(str(exc))
        if settings:
            print("settings under every case: "
                  + ", ".join(f"{k} = {v:g}" for k, v in settings.items()))
        summarise(res)
        failed += sum(r[2] == "FAILURE" for r in res)
        print(f"\n{len(res)} cases in {time.perf_counter() - tic:.0f} s, {failed} failures")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
