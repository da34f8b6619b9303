"""The closed-loop campaign: every controller, the constant currents and the reference car on
the ISO roads and the road manoeuvres; the robustness runs; the clairvoyant bound; indicators,
figures and ``summary.md``.

Used by ``h2plant control --out DIR`` (:mod:`h2plant.control.cli`).

Comfort gain (:func:`comfort_gain`, the targets' metric): a run's least relative Wk-weighted
RMS acceleration gain over the constant currents of the same plant and road whose tyre-load
RMS is at most 5 % above the run's own (``1 - Wk / Wk_constant``); a run that holds the road
better than every constant (none within 5 %) is judged against all of them, its gain over the
most comfortable one (as ``benchmarks/tune_controllers.py`` scores it), never a target met
because nothing was compared. A controller's share of the clairvoyant bound is its gain over
the bound's, both on the reduced plant.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..vehicle import CORNERS
from .controllers import MODEL_BASED, NAMES

#: The campaign's controllers: every design, and the MPC with road preview (not causal).
CONTROLLERS = tuple(n for n in NAMES if n != "constant") + ("mpc_preview",)
#: Designs and options of the campaign's controller names that are not design names.
RECIPES = {"mpc_preview": ("mpc", {"preview": True})}
PREVIEW = ("mpc_preview",)  # not causal: the targets judge the others
TARGET_ROAD = "iso_C_20"
TARGET_STEER = "step_steer"
TRACE_SIGNALS = ["az_body", "roll", "pitch", "z_body"] + [f"stroke_{c}" for c in CORNERS] + [
    f"Fz_tyre_{c}" for c in CORNERS]


@dataclass
class Row:
    case: str
    excitation: str
    kind: str  # "constant", "controller", "reference" or "clairvoyant"
    label: str
    kpis: dict
    status: str
    message: str
    cpu: float
    sim_time: float
    condition: str = "nominal"


def _md(text) -> str:
    """A Markdown table cell: pipes escaped (``peak |roll|``)."""
    return str(text).replace("|", "\\|")


def md_row(cells) -> str:
    return "| " + " | ".join(_md(c) for c in cells) + " |"


def md_cells(line: str) -> int:
    """Cells of a Markdown table row (escaped pipes do not split)."""
    body = line.strip()
    if not (body.startswith("|") and body.endswith("|")):
        return 0
    n, i = 0, 1
    while i < len(body):
        if body[i] == "\\":
            i += 2
            continue
        if body[i] == "|":
            n += 1
        i += 1
    return n


def stop_limits(fmu) -> dict:
    """Cylinder strokes [m] at which the bump and rebound stops touch, per corner."""
    from fmpy import read_model_description

    md = read_model_description(str(fmu))
    start = {v.name: float(v.start) for v in md.modelVariables
             if v.causality == "parameter" and v.start is not None}
    out = {}
    for c in CORNERS:
        axle = "front" if c[0] == "f" else "rear"
        Zd = start[f"{axle}.stroke_design"]
        out[c] = (Zd - start[f"{axle}.bump_clearance"], Zd + start[f"{axle}.rebound_clearance"])
    return out


def _campaign_noise(campaign, factor=1.0):
    return {**{f"az_corner_{c}": factor * campaign["noise"]["accel"] for c in CORNERS},
            **{f"stroke_vel_{c}": factor * campaign["noise"]["vel"] for c in CORNERS}}


def _shorten(ex, duration_scale, dt):
    from dataclasses import replace

    from .manoeuvres import IsoRoad, SteerRamp

    if duration_scale == 1.0:
        return ex
    d = max(dt, round(ex.duration * duration_scale / dt) * dt)
    kw = {"duration": d}
    if isinstance(ex, IsoRoad):
        kw["taper"] = min(ex.taper, 0.25 * d)
    if isinstance(ex, SteerRamp):
        kw["start"] = min(ex.start, 0.2 * d)
    return replace(ex, **kw)


def controller_case(name, label, fmu, ex, variant, campaign, *, seed, noise=None, delay=None,
                    start_values=None, condition="nominal", plant_params=None):
    """The :class:`~h2plant.control.closed_loop.Case` of a campaign controller name."""
    from .closed_loop import Case
    from .manoeuvres import design_delay

    design_name, opts = RECIPES.get(label, (label, {}))
    opts = dict(opts)
    if design_name in MODEL_BASED and hasattr(ex, "road_class"):
        opts.update(road_class=ex.road_class, speed=ex.speed)
    elif design_name in MODEL_BASED and ex.speed is not None:
        # the manoeuvres' speed too: the Kalman filter's road noise and the MPC's wheelbase
        # preview (the rear wheels reach the bump the wheelbase over the speed later)
        opts["speed"] = ex.speed
    if design_name in MODEL_BASED:
        # the estimator compensates the campaign's nominal sensor delay (whole control steps);
        # a robustness case's longer delay is not told to the design, which stays nominal
        opts.setdefault("sensor_delay", design_delay(campaign))
    if plant_params:
        opts["plant_params"] = dict(plant_params)
    return Case(name, str(fmu), ex, design_name, variant, opts,
                noise=_campaign_noise(campaign) if noise is None else noise,
                delay=campaign["delay"] if delay is None else delay, dt=campaign["dt"],
                seed=seed, speed_control=campaign["speed_control"],
                start_values=dict(start_values or {}), condition=condition, label=label)


def build_cases(fmus: dict, campaign: dict, *, controllers=CONTROLLERS, currents=None,
                excitations=None, duration_scale: float = 1.0, params=None,
                robustness: bool = False):
    """The campaign's cases (see the module docstring); ``duration_scale`` < 1 shortens runs.

    ``params``: ``{variant: {FMU parameter: value}}`` set in every run of that variant (and in
    the model-based designs); ``robustness``: add the runs of :func:`robustness_cases`.
    """
    from .closed_loop import Case

    currents = list(campaign["currents"] if currents is None else currents)
    dt = campaign["dt"]
    sc = campaign["speed_control"]
    params = params or {}
    cases = []
    for k, (name, ex) in enumerate(campaign["excitations"].items()):
        if excitations is not None and name not in excitations:
            continue
        ex = _shorten(ex, duration_scale, dt)
        road = ex.rig == "road"
        h2, ref = ("H2Road", "RefRoad") if road else ("H2Poster", "RefPoster")
        ph2, pref = _file_values(params, h2, ex), _file_values(params, ref, ex)
        seed = 100 + k  # sensor-noise seed: fixed per excitation, the same for every controller
        for I in currents:
            cases.append(Case(f"{name}/H2_{I:g}A", str(fmus[h2]), ex, "constant", h2,
                              {"current": I}, dt=dt, speed_control=sc, start_values=ph2))
        for ctrl in controllers:
            cases.append(controller_case(f"{name}/{ctrl}", ctrl, fmus[h2], ex, h2, campaign,
                                         seed=seed, start_values=ph2,
                                         plant_params=params.get("H2Poster")))
        cases.append(Case(f"{name}/Ref_ARB", str(fmus[ref]), ex, "passive", ref, dt=dt,
                          speed_control=sc, start_values=pref))
    if robustness:
        cases += robustness_cases(fmus, campaign, controllers=controllers, currents=currents,
                                  duration_scale=duration_scale, params=params)
    return cases


def _file_values(params: dict, variant: str, ex) -> dict:
    """The ``--params`` values of ``variant`` (``params``: ``{variant: {name: value}}``) that
    the excitation does not set itself: what a run sets (its road, its speed) wins over the
    file, as in the other commands."""
    rig = "road" if variant.endswith("Road") else "poster"
    own = ex.start_values(rig)
    return {k: v for k, v in params.get(variant, {}).items() if k not in own}


def robustness_cases(fmus, campaign, *, controllers=CONTROLLERS, currents=None,
                     duration_scale=1.0, params=None):
    """Issue 28 item 4 on the campaign's robustness road (``[robustness]``): the causal
    controllers, designed on the nominal plant, on each corner plant (with the constant
    currents there, their reference), with the sensor noise times ``noise_factor``, and with
    the sensor delay ``delay``."""
    from .closed_loop import Case

    rob = campaign["robustness"]
    name = rob["excitation"]
    names = list(campaign["excitations"])
    ex = _shorten(campaign["excitations"][name], duration_scale, campaign["dt"])
    seed = 100 + names.index(name)
    variant = "H2Road" if ex.rig == "road" else "H2Poster"
    fmu = fmus[variant]
    base = _file_values(params or {}, variant, ex)
    causal = [c for c in controllers if c not in PREVIEW]
    currents = list(campaign["currents"] if currents is None else currents)
    cases = []
    for corner, values in rob["corners"].items():
        cond = f"plant {corner}"
        sv = {**base, **values}
        for I in currents:
            cases.append(Case(f"{name}/{cond}/H2_{I:g}A", str(fmu), ex, "constant", variant,
                              {"current": I}, dt=campaign["dt"],
                              speed_control=campaign["speed_control"], start_values=sv,
                              condition=cond))
        for ctrl in causal:
            cases.append(controller_case(f"{name}/{cond}/{ctrl}", ctrl, fmu, ex, variant,
                                         campaign, seed=seed, start_values=sv, condition=cond,
                                         plant_params=(params or {}).get("H2Poster")))
    f = rob["noise_factor"]
    for ctrl in causal:
        cases.append(controller_case(f"{name}/noise x{f:g}/{ctrl}", ctrl, fmu, ex, variant,
                                     campaign, seed=seed, noise=_campaign_noise(campaign, f),
                                     start_values=base, condition=f"noise x{f:g}",
                                     plant_params=(params or {}).get("H2Poster")))
    d = rob["delay"]
    for ctrl in causal:
        cases.append(controller_case(f"{name}/delay {1e3 * d:g} ms/{ctrl}", ctrl, fmu, ex,
                                     variant, campaign, seed=seed, delay=d, start_values=base,
                                     condition=f"delay {1e3 * d:g} ms",
                                     plant_params=(params or {}).get("H2Poster")))
    return cases


def kpi_skip(excitation) -> float:
    """Seconds dropped before the ride indicators of an ISO road (filter start-up and the
    road's fade-in): 2 s, or a quarter of a shorter run; 0 for the manoeuvres."""
    if not hasattr(excitation, "road_class"):
        return 0.0
    return min(2.0, 0.25 * excitation.duration)


def kpis_of(result, limits, excitation, skip: float) -> dict:
    from ..ride.kpi import manoeuvre_kpis, ride_kpis

    y = result.as_dict()
    if result.variant.startswith("Ref"):
        y = {k: v for k, v in y.items() if not k.startswith("I_valve")}
    static = {c: float(y[f"Fz_tyre_{c}"][0]) for c in CORNERS}
    k = ride_kpis(result.t, y, static, stroke_limits=limits, skip=skip)
    if excitation.rig == "road" and hasattr(excitation, "angle"):
        d = excitation.duration
        k.update(manoeuvre_kpis(result.t, y, (0.7 * d, d)))
    if excitation.rig == "road":
        k["roll_peak_abs"] = float(np.max(np.abs(y["roll"])))
        k["az_peak"] = float(np.max(np.abs(y["az_body"])))
        k["z_peak"] = float(np.max(np.abs(y["z_body"])))
    return k


def evaluate(results, cases, limits_by_variant) -> list[Row]:
    rows = []
    for r, c in zip(results, cases):
        kind = {"constant": "constant", "passive": "reference",
                "schedule": "clairvoyant"}.get(c.controller, "controller")
        label = c.label or (f"{c.options['current']:g} A" if kind == "constant"
                            else ("reference car" if kind == "reference" else c.controller))
        if r.status != "ok":
            rows.append(Row(c.name, c.excitation.name, kind, label, {}, r.status, r.message,
                            0.0, c.excitation.duration, c.condition))
            continue
        skip = kpi_skip(c.excitation)
        k = kpis_of(r, limits_by_variant[c.variant], c.excitation, skip)
        rows.append(Row(c.name, c.excitation.name, kind, label, k, "ok", "", r.cpu,
                        c.excitation.duration, c.condition))
    return rows


KPI_COLUMNS = ["wk_rms_az", "wk_rms_az_corner", "vdv_az", "we_rms_roll_acc", "we_rms_pitch_acc",
               "tyre_load_rms_rel", "travel_rms", "travel_peak", "stop_contacts",
               "current_mean", "current_rate_rms", "roll_peak", "roll_steady", "roll_overshoot",
               "roll_rate_peak", "yaw_rate_peak", "roll_peak_abs", "az_peak", "z_peak"]


def write_kpis(rows, path: Path) -> None:
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["excitation", "condition", "case", "kind", "status", "message", "cpu_s",
                    "sim_s"] + KPI_COLUMNS)
        for r in rows:
            w.writerow([r.excitation, r.condition, r.case, r.kind, r.status, r.message,
                        f"{r.cpu:.3f}", f"{r.sim_time:g}"]
                       + [f"{r.kpis[k]:.6g}" if k in r.kpis else "" for k in KPI_COLUMNS])


def write_traces(results, cases, folder: Path, excitations) -> None:
    for r, c in zip(results, cases):
        if r.status != "ok" or c.excitation.name not in excitations or c.condition != "nominal":
            continue
        d = folder / c.excitation.name
        d.mkdir(parents=True, exist_ok=True)
        y = r.as_dict()
        cols = [s for s in TRACE_SIGNALS + ["ay_body", "yaw_rate"] if s in y]
        cols += [f"I_valve_{k}" for k in range(1, 9) if f"I_valve_{k}" in y and
                 not c.variant.startswith("Ref")]
        with open(d / (c.name.split("/", 1)[1] + ".csv"), "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["time"] + cols)
            for i in range(r.t.size):
                w.writerow([f"{r.t[i]:.6g}"] + [f"{y[k][i]:.7g}" for k in cols])


def comfort_gain(row, constants):
    """``(gain, peer)``: the least ``1 - Wk / Wk_c`` over the constant-current rows ``c`` with
    ``tyre_load_rms_rel <= 1.05`` times the row's own (the targets' metric), and the constant
    it is least against; ``(nan, None)`` when no constant holds the road as well."""
    peers = [c for c in constants
             if c.kpis["tyre_load_rms_rel"] <= 1.05 * row.kpis["tyre_load_rms_rel"]]
    if not peers:
        return float("nan"), None
    g, c = min(((1 - row.kpis["wk_rms_az"] / c.kpis["wk_rms_az"], c) for c in peers),
               key=lambda gc: gc[0])
    return g, c


def bound_gain(row, constants):
    """``(gain, best)``: ``1 - Wk / Wk_best`` against the constant current with the least Wk
    RMS (the clairvoyant bound's road-holding reference), and that constant."""
    best = min(constants, key=lambda c: c.kpis["wk_rms_az"])
    return 1 - row.kpis["wk_rms_az"] / best.kpis["wk_rms_az"], best


@dataclass
class BoundRows:
    """The clairvoyant bound of one road for the summary: its row and the rows of the
    constants and controllers on the same (reduced) plant, and the schedule's FMU replay."""

    road: str
    bound: object  # BoundResult
    row: Row  # the bound's trace on the reduced plant
    reduced: list  # Rows of the constants and the controllers on the reduced plant
    fmu: Row | None = None  # the schedule replayed open loop on the FMU
    fmu_rows: list = None  # the constants and the controllers on the FMU, same road


def targets(rows, bounds=None, *, gain_target=0.15, share_target=0.6, short=1.0):
    """The issue's targets: ``(judged, not_judged)``, ``judged`` a list of ``(target,
    measured, "yes"/"no")``, ``not_judged`` of ``(target, why)``. Only causal controllers
    (not :data:`PREVIEW`) are judged. ``short`` < 1 marks every row as judged on shortened
    runs."""
    bounds = bounds or {}
    mark = f"[shortened runs, x{short:g}] " if short != 1.0 else ""
    judged, not_judged = [], []
    t_gain = (f"class C at 20 m/s: best causal controller's Wk RMS >= {100 * gain_target:g} % "
              "below every constant current with tyre-load RMS <= 1.05x its own, no more stop "
              "contacts")
    t_share = (f"class C at 20 m/s: best causal controller's comfort gain >= "
               f"{100 * share_target:g} % of the clairvoyant bound's (both on the reduced plant)")
    t_plant = (f"class C at 20 m/s: the clairvoyant bound reaches {100 * gain_target:g} % "
               "(else the plant, not the controllers, caps the comfort gain)")
    t_steer = "step steer: peak roll of the best causal controller no more than at 1.6 A"
    road = [r for r in rows if r.excitation == TARGET_ROAD and r.status == "ok"
            and r.condition == "nominal"]
    ctrl = [r for r in road if r.kind == "controller" and r.label not in PREVIEW]
    const = [r for r in road if r.kind == "constant"]
    best = min(ctrl, key=lambda r: r.kpis["wk_rms_az"]) if ctrl else None
    if best is None or not const:
        need = "a causal controller" if best is None else "the constant currents"
        not_judged.append((t_gain, f"needs {TARGET_ROAD} with the constant currents and a "
                                   f"causal controller; this run has no {need} there"))
    else:
        g, r = comfort_gain(best, const)
        peers = [c for c in const
                 if c.kpis["tyre_load_rms_rel"] <= 1.05 * best.kpis["tyre_load_rms_rel"]]
        above_all = r is None  # holds the road better than every constant: beat them all
        if above_all:
            g, r = bound_gain(best, const)
            peers = const
        contacts_ok = all(best.kpis["stop_contacts"] <= c.kpis["stop_contacts"] for c in peers)
        if above_all:
            meas = (f"best causal controller {best.label}: Wk {best.kpis['wk_rms_az']:.3f} m/s² "
                    f"(tyre load {best.kpis['tyre_load_rms_rel']:.3f}) holds the road better "
                    f"than every constant current (none within 5 %), so it is judged against "
                    f"all of them: gain {100 * g:.1f} % against the most comfortable, {r.label} "
                    f"(Wk {r.kpis['wk_rms_az']:.3f}, tyre load "
                    f"{r.kpis['tyre_load_rms_rel']:.3f}); stop contacts "
                    f"{best.kpis['stop_contacts']:g} vs "
                    f"{min(p.kpis['stop_contacts'] for p in peers):g}")
            ok = "yes" if (g >= gain_target and contacts_ok) else "no"
        else:
            meas = (f"best causal controller {best.label}: Wk {best.kpis['wk_rms_az']:.3f} m/s² "
                    f"(tyre load {best.kpis['tyre_load_rms_rel']:.3f}); least gain "
                    f"{100 * g:.1f} % against {r.label} (Wk {r.kpis['wk_rms_az']:.3f}, tyre load "
                    f"{r.kpis['tyre_load_rms_rel']:.3f}); stop contacts "
                    f"{best.kpis['stop_contacts']:g} vs "
                    f"{min(p.kpis['stop_contacts'] for p in peers):g}")
            ok = "yes" if (g >= gain_target and contacts_ok) else "no"
        judged.append((mark + t_gain, meas, ok))
    b = bounds.get(TARGET_ROAD)
    if b is None:
        why = (f"needs the clairvoyant bound on {TARGET_ROAD} (not computed: --no-bound, "
               "the road not run, or the bound failed: see Failed runs)")
        not_judged += [(t_share, why), (t_plant, why)]
    else:
        red_const = [r for r in b.reduced if r.kind == "constant"]
        red_ctrl = [r for r in b.reduced if r.kind == "controller" and r.label not in PREVIEW]
        gb, pb = bound_gain(b.row, red_const)
        if red_ctrl and gb > 0:
            shares = {r.label: bound_gain(r, red_const)[0] / gb for r in red_ctrl}
            top = max(shares, key=shares.get)
            judged.append((mark + t_share,
                           f"bound {100 * gb:.1f} % below {pb.label}; best {top}: "
                           f"{100 * shares[top]:.0f} % of it ("
                           + ", ".join(f"{k} {100 * v:.0f} %" for k, v in shares.items())
                           + f"; {b.row.sim_time:g} s of the road)",
                           "yes" if shares[top] >= share_target else "no"))
        else:
            not_judged.append((t_share, "needs causal controllers on the reduced plant and a "
                                        "positive bound gain"))
        fconst = [r for r in (b.fmu_rows or []) if r.kind == "constant" and r.status == "ok"]
        replay = (f", {100 * bound_gain(b.fmu, fconst)[0]:.1f} % replayed on the FMU"
                  if b.fmu is not None and b.fmu.status == "ok" and fconst else "")
        judged.append((mark + t_plant,
                       f"bound {100 * gb:.1f} % below {pb.label} on the reduced plant "
                       f"({b.row.sim_time:g} s of the road){replay}",
                       "yes" if gb >= gain_target else "no"))
    steer = [r for r in rows if r.excitation == TARGET_STEER and r.status == "ok"
             and r.condition == "nominal"]
    hard = [r for r in steer if r.kind == "constant" and r.label == "1.6 A"]
    mine = [r for r in steer if best is not None and r.label == best.label]
    if hard and mine:
        a, c = mine[0].kpis["roll_peak_abs"], hard[0].kpis["roll_peak_abs"]
        judged.append((mark + t_steer.replace("the best causal controller", best.label),
                       f"{1e3 * a:.2f} vs {1e3 * c:.2f} mrad", "yes" if a <= c * 1.0005 else "no"))
    else:
        why = []
        if best is None:
            why.append(f"the best causal controller on {TARGET_ROAD}")
        if not hard:
            why.append(f"{TARGET_STEER} at 1.6 A")
        elif best is not None and not mine:
            why.append(f"{TARGET_STEER} with {best.label}")
        not_judged.append((t_steer, "needs " + " and ".join(why) + ", not in this run"))
    return judged, not_judged


def _table(cols, rows_):
    """Markdown table lines: header ``cols``, rows of cells."""
    out = [md_row(cols), "|" + "---|" * len(cols)]
    out += [md_row(r) for r in rows_]
    return out


def _fmt(v, scale=1.0):
    return "" if v is None or not math.isfinite(v) else f"{v * scale:.4g}"


def bound_section(b: BoundRows, fmu_rows) -> list[str]:
    """The clairvoyant bound's table: every controller beside it, on the reduced plant (the
    bound's own plant) and on the FMU, over the same stretch of road."""
    bd = b.bound
    red_const = [r for r in b.reduced if r.kind == "constant"]
    fmu_const = [r for r in fmu_rows if r.kind == "constant"]
    gb, best = bound_gain(b.row, red_const)
    st = bd.stats
    lines = [f"## Clairvoyant bound: {b.road}, its first {b.row.sim_time:g} s", "",
             f"The best comfort any semi-active schedule reaches on this road known in advance "
             f"(`h2plant.control.clairvoyant`): the eight currents in [0.3, 1.6] A through the "
             f"valve lag, minimising the Wk RMS with every corner's tyre-load RMS at most the "
             f"best constant current's ({bd.best_constant:g} A: {bd.tyre_limit:.4f}) and the "
             f"strokes off the stops, on the reduced plant (`h2plant.control.reduced_plant`). "
             f"IPOPT: {st.get('status')}, {st.get('iterations')} iterations, "
             f"{st.get('cpu', float('nan')):.0f} s CPU, {st.get('intervals')} intervals, "
             f"{st.get('variables')} variables; from "
             + ", ".join(f"{d['start']} (Wk {d['start_wk_rms_az']:.4f} to {d['wk_rms_az']:.4f})"
                         for d in st.get("starts", []))
             + "; IPOPT runs from the best constant current and from the most comfortable "
             "of the warm starts (the controllers' schedules) whose road holding is within "
             "the limit, and the better result is the bound (each start's own Wk RMS: "
             + ", ".join(f"{d['start']} {d['wk_rms_az']:.4f}"
                         + ("" if d["feasible"] else " (tyre load above the limit)")
                         for d in st.get("candidates", [])) + ")"
             + ". Gain: `1 - Wk / Wk` of the best constant current on the same plant and road "
             "(the bound's road-holding reference); share: a controller's gain over the "
             "bound's, both on the reduced plant; road holding: whether the tyre-load RMS is at "
             "most the best constant's, as the bound's.", ""]
    body = []
    fmu_by = {r.label: r for r in fmu_rows}
    for r in [b.row] + [r for r in b.reduced if r.kind == "controller"] + [best]:
        g = bound_gain(r, red_const)[0]
        f = b.fmu if r is b.row else fmu_by.get(r.label)
        ok_f = f is not None and f.status == "ok"
        gf = bound_gain(f, fmu_const)[0] if ok_f and fmu_const else float("nan")
        label = ("clairvoyant bound" if r is b.row else
                 f"best constant ({r.label})" if r is best else
                 r.label + (" (preview)" if r.label in PREVIEW else ""))
        holds = "yes" if r.kpis["tyre_load_rms_rel"] <= bd.tyre_limit * (1 + 1e-3) else "no"
        body.append([label, _fmt(r.kpis["wk_rms_az"]), _fmt(r.kpis["tyre_load_rms_rel"]),
                     holds, _fmt(g, 100), _fmt(g / gb, 100) if gb > 0 else "",
                     _fmt(f.kpis["wk_rms_az"]) if ok_f else "",
                     _fmt(f.kpis["tyre_load_rms_rel"]) if ok_f else "", _fmt(gf, 100)])
    lines += _table(["case", "Wk RMS [m/s²] (reduced plant)", "tyre load RMS / static (reduced)",
                     "road holding as the bound's", "gain [%] (reduced)",
                     "share of the bound [%]", "Wk RMS [m/s²] (FMU)",
                     "tyre load RMS / static (FMU)", "gain [%] (FMU)"], body)
    return lines + [""]


def _robustness_condition(condition: str) -> bool:
    return condition not in ("nominal", "reduced plant") and not condition.startswith(
        "bound window")


def robustness_section(rows, excitation) -> list[str]:
    """Issue 28 item 4: every causal controller's comfort gain and indicators under each
    condition (the constants of the same plant as reference)."""
    rs = [r for r in rows if r.excitation == excitation and r.status == "ok"
          and (r.condition == "nominal" or _robustness_condition(r.condition))]
    conds = list(dict.fromkeys(r.condition for r in rs))
    if conds == ["nominal"]:
        return []
    ctrls = list(dict.fromkeys(r.label for r in rs if r.kind == "controller"
                               and r.label not in PREVIEW and r.condition != "nominal"))
    lines = [f"## Robustness: {excitation}", "",
             "The controllers designed and tuned on the nominal plant, run on plants at corners "
             "of the uncertain data's box (`model/control/campaign.toml`, `[robustness]`), with "
             "the sensor noise scaled and with a longer sensor delay. Each cell: comfort gain "
             "[%] over the constant currents of no better road holding on that plant (the "
             "nominal constants for noise and delay), Wk RMS [m/s²] / tyre-load RMS; * where "
             "the controller holds the road better than every constant (none within 5 %): the "
             "gain against the most comfortable constant, as in the targets.", ""]
    body = []
    for c in ctrls:
        cells = [c]
        for cond in conds:
            row = [r for r in rs if r.label == c and r.condition == cond and
                   r.kind == "controller"]
            const = [r for r in rs if r.kind == "constant" and r.condition == cond] or \
                [r for r in rs if r.kind == "constant" and r.condition == "nominal"]
            if not row or not const:
                cells.append("")
                continue
            g, peer = comfort_gain(row[0], const)
            star = ""
            if peer is None:  # better road holding than every constant: against them all
                g, star = bound_gain(row[0], const)[0], "*"
            cells.append(f"{_fmt(g, 100)}{star} ({row[0].kpis['wk_rms_az']:.3f} / "
                         f"{row[0].kpis['tyre_load_rms_rel']:.3f})")
        body.append(cells)
    best = []
    for cond in conds:
        const = [r for r in rs if r.kind == "constant" and r.condition == cond]
        if const:
            b = min(const, key=lambda r: r.kpis["wk_rms_az"])
            best.append(f"{b.label}: {b.kpis['wk_rms_az']:.3f} / {b.kpis['tyre_load_rms_rel']:.3f}")
        else:
            best.append("(nominal)")
    body.append(["best constant"] + best)
    lines += _table(["controller"] + conds, body)
    return lines + [""]


def write_summary(rows, path: Path, figures: list[str], wall: float, *, bounds=None,
                  short: float = 1.0, params_line: str = "", campaign=None
                  ) -> tuple[list, list]:
    """``summary.md``; returns the targets ``(judged, not_judged)``.

    ``params_line``: the line on the ``--params`` file's values
    (:meth:`h2plant.paramfile.ParamSet.header`), empty without one."""
    gain_t = campaign["clairvoyant"]["gain_target"] if campaign else 0.15
    share_t = campaign["clairvoyant"]["share_target"] if campaign else 0.6
    judged, not_judged = targets(rows, bounds, gain_target=gain_t, share_target=share_t,
                                 short=short)
    title = "# Semi-active control on the Kinetic H2 plant: closed-loop results"
    if short != 1.0:
        title += f" (shortened runs: x{short:g} of the stated durations)"
    lines = [title, "",
             "Generated by `h2plant control`; every number below comes from the runs in this "
             "folder (`kpis.csv`)."]
    if short != 1.0:
        lines.append(f"Every run is shortened to {short:g} of its stated duration "
                     "(`--short`): the targets are stated for the full runs, so the rows below "
                     "say nothing about them.")
    if params_line:
        lines += ["", params_line + " They are also used by the model-based designs (LQR, "
                  "MPC, the clairvoyant bound's reduced plant)."]
    lines += ["", "## Targets", ""]
    lines += _table(["target", "measured", "met"], [list(j) for j in judged])
    if not_judged:
        lines += ["", "Not judged:", ""] + [f"- {t}: {why}" for t, why in not_judged]
    lines.append("")
    failed = [r for r in rows if r.status != "ok"]
    if failed:
        lines += ["## Failed runs", ""] + [f"- {r.case}: {r.message}" for r in failed] + [""]
    for b in (bounds or {}).values():
        lines += bound_section(b, [r for r in (b.fmu_rows or []) if r.status == "ok"])
    rob = sorted({r.excitation for r in rows if _robustness_condition(r.condition)})
    for ex in rob:
        lines += robustness_section(rows, ex)
    by_ex: dict[str, list[Row]] = {}
    for r in rows:
        if r.condition == "nominal":
            by_ex.setdefault(r.excitation, []).append(r)
    for ex, rs in by_ex.items():
        ok = [r for r in rs if r.status == "ok"]
        if not ok:
            continue
        road = "roll_peak_abs" not in ok[0].kpis  # an ISO road (the manoeuvres have peaks)
        lines += [f"## {ex}", ""]
        if road:
            cols = [("wk_rms_az", "Wk RMS az [m/s²]", 1), ("vdv_az", "VDV [m/s^1.75]", 1),
                    ("we_rms_roll_acc", "We roll acc [rad/s²]", 1),
                    ("we_rms_pitch_acc", "We pitch acc [rad/s²]", 1),
                    ("tyre_load_rms_rel", "tyre load RMS / static", 1),
                    ("travel_rms", "travel RMS [mm]", 1e3),
                    ("travel_peak", "travel peak [mm]", 1e3),
                    ("stop_contacts", "stop contacts", 1), ("current_mean", "mean current [A]", 1)]
        else:
            cols = [("roll_peak_abs", "peak |roll| [mrad]", 1e3),
                    ("roll_steady", "steady roll [mrad]", 1e3),
                    ("roll_rate_peak", "peak roll rate [rad/s]", 1),
                    ("az_peak", "peak |az| [m/s²]", 1), ("z_peak", "peak |z| [mm]", 1e3),
                    ("tyre_load_rms_rel", "tyre load RMS / static", 1),
                    ("stop_contacts", "stop contacts", 1), ("current_mean", "mean current [A]", 1)]
        cols = [c for c in cols if any(c[0] in r.kpis for r in ok)]
        body = []
        for r in ok:
            vals = [_fmt(r.kpis.get(k, float("nan")), sc) for k, _, sc in cols]
            label = r.label + (" (preview)" if r.label in PREVIEW else "")
            body.append([label] + vals + [f"{r.cpu / r.sim_time:.3f}"])
        lines += _table(["case"] + [c[1] for c in cols] + ["CPU/sim time"], body) + [""]
    lines += ["## Figures", ""] + [f"![{f}]({f})" for f in figures] + [""]
    cpu = [r.cpu / r.sim_time for r in rows if r.status == "ok" and r.kind != "reference"
           and r.excitation == TARGET_ROAD and r.condition == "nominal"]
    if cpu:
        lines += [f"Closed-loop cost on {TARGET_ROAD} (H2Poster, 2 ms steps, controller in "
                  f"Python): {min(cpu):.3f}-{max(cpu):.3f} s of CPU per simulated second "
                  f"(target 0.1). Campaign wall time {wall:.0f} s.", ""]
    path.write_text("\n".join(lines))
    return judged, not_judged


def figures(rows, results, cases, folder: Path, bounds=None) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..ride.iso2631 import weighted_psd

    names = []
    roads = sorted({r.excitation for r in rows if r.excitation.startswith("iso_")})
    if roads:
        n = len(roads)
        cols = min(n, 3)
        nrow = (n + cols - 1) // cols
        fig, axes = plt.subplots(nrow, cols, figsize=(5 * cols, 4.2 * nrow), squeeze=False)
        for ax, ex in zip(axes.ravel(), roads):
            rs = [r for r in rows if r.excitation == ex and r.status == "ok"]
            const = sorted([r for r in rs if r.kind == "constant"],
                           key=lambda r: float(r.label.split()[0]))
            ax.plot([r.kpis["tyre_load_rms_rel"] for r in const],
                    [r.kpis["wk_rms_az"] for r in const], "o-", color="0.4",
                    label="constant current")
            for r in const:
                ax.annotate(r.label, (r.kpis["tyre_load_rms_rel"], r.kpis["wk_rms_az"]),
                            fontsize=7, xytext=(3, 3), textcoords="offset points")
            for r, m in zip([r for r in rs if r.kind not in ("constant", "clairvoyant")],
                            "s^vDpXhd<>"):
                ax.plot(r.kpis["tyre_load_rms_rel"], r.kpis["wk_rms_az"], m, ms=8, label=r.label)

            ax.set_xlabel("dynamic tyre load RMS / static load")
            ax.set_ylabel("Wk-weighted RMS body acceleration [m/s²]")
            ax.set_title(ex.replace("iso_", "ISO 8608 class ").replace("_", " at ") + " m/s")
            ax.grid(alpha=0.3)
        axes.ravel()[0].legend(fontsize=8)
        for ax in axes.ravel()[len(roads):]:
            ax.set_visible(False)
        fig.suptitle("Comfort against road holding (lower left is better)")
        fig.tight_layout()
        fig.savefig(folder / "comfort_vs_road_holding.png", dpi=120)
        plt.close(fig)
        names.append("comfort_vs_road_holding.png")
    for b in (bounds or {}).values():
        names.append(_bound_figure(plt, b, folder))
    target = [(r, c) for r, c in zip(results, cases)
              if c.excitation.name == TARGET_ROAD and r.status == "ok"]
    if target:
        fig, ax = plt.subplots(figsize=(7.5, 4.8))
        for r, c in target:
            lab = c.name.split("/", 1)[1]
            if c.controller == "constant" and c.options["current"] not in (0.3, 1.0, 1.6):
                continue
            fs = 1.0 / (r.t[1] - r.t[0])
            skip = min(2.0, 0.25 * r.t[-1])
            f, P = weighted_psd(r["az_body"], fs, "Wk", nperseg=int(min(4.0, 0.5 * r.t[-1]) * fs),
                                skip=skip)
            style = "--" if c.controller == "constant" else "-"
            ax.loglog(f[1:], P[1:], style, label=lab, lw=1.2)
        ax.set_xlim(0.3, 50)
        ax.set_xlabel("frequency [Hz]")
        ax.set_ylabel("Wk-weighted PSD of az_body [(m/s²)²/Hz]")
        ax.set_title(f"Wk-weighted body acceleration PSD, {TARGET_ROAD}")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8, ncol=2)
        fig.tight_layout()
        fig.savefig(folder / "wk_psd.png", dpi=120)
        plt.close(fig)
        names.append("wk_psd.png")
    for ex, sig, label, scale in (("step_steer", "roll", "roll [mrad]", 1e3),
                                  ("bump", "z_body", "z_body [mm]", 1e3),
                                  ("curving_5deg", "roll", "roll [mrad]", 1e3),
                                  (TARGET_ROAD, "az_body", "az_body [m/s²]", 1.0)):
        sel = [(r, c) for r, c in zip(results, cases) if c.excitation.name == ex
               and r.status == "ok" and (c.controller != "constant"
                                         or c.options["current"] in (0.3, 1.6))]
        if not sel:
            continue
        fig, ax = plt.subplots(figsize=(8, 4.5))
        for (r, c), ls in zip(sel, ["--", ":", "-", "-", "-", "-", "-.", "-"]):
            tmax = min(r.t[-1], 5.0) if ex == TARGET_ROAD else r.t[-1]
            m = r.t <= tmax
            ax.plot(r.t[m], r[sig][m] * scale, ls, label=c.name.split("/", 1)[1], lw=1.2)
        ax.set_xlabel("time [s]")
        ax.set_ylabel(label)
        ax.set_title(f"{ex}: {sig}")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, ncol=2)
        fig.tight_layout()
        fname = f"trace_{ex}_{sig}.png"
        fig.savefig(folder / fname, dpi=120)
        plt.close(fig)
        names.append(fname)
    return names


def _bound_figure(plt, b: BoundRows, folder: Path) -> str:
    """Comfort against road holding over the bound's stretch of road: the constant currents,
    the controllers and the clairvoyant bound on the reduced plant, and on the FMU."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.4), sharey=True)
    sets = (("reduced plant", b.reduced, b.row), ("FMU", b.fmu_rows or [], b.fmu))
    for ax, (title, rows, brow) in zip(axes, sets):
        ok = [r for r in rows if r.status == "ok"]
        const = sorted([r for r in ok if r.kind == "constant"],
                       key=lambda r: float(r.label.split()[0]))
        ax.plot([r.kpis["tyre_load_rms_rel"] for r in const],
                [r.kpis["wk_rms_az"] for r in const], "o-", color="0.4", label="constant current")
        for r in const:
            ax.annotate(r.label, (r.kpis["tyre_load_rms_rel"], r.kpis["wk_rms_az"]), fontsize=7,
                        xytext=(3, 3), textcoords="offset points")
        for r, m in zip([r for r in ok if r.kind == "controller"], "s^vDpXhd<>"):
            ax.plot(r.kpis["tyre_load_rms_rel"], r.kpis["wk_rms_az"], m, ms=8, label=r.label)
        if brow is not None and brow.status == "ok":
            ax.plot(brow.kpis["tyre_load_rms_rel"], brow.kpis["wk_rms_az"], "*", ms=15,
                    color="k", label="clairvoyant" + (" schedule" if title == "FMU" else
                                                      " bound"))
        ax.axvline(b.bound.tyre_limit, color="k", lw=0.6, ls=":")
        ax.set_xlabel("dynamic tyre load RMS / static load")
        ax.set_title(f"{title}: {b.road}, first {b.row.sim_time:g} s")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    axes[0].set_ylabel("Wk-weighted RMS body acceleration [m/s²]")
    fig.suptitle("Clairvoyant bound: how far a semi-active schedule can go (lower left is "
                 "better; dotted: its road-holding limit)")
    fig.tight_layout()
    name = f"clairvoyant_{b.road}.png"
    fig.savefig(folder / name, dpi=120)
    plt.close(fig)
    return name
