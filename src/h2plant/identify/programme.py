"""4-poster test programmes (inputs only) and synthetic measurements made from the FMU.

A programme is what a rig engineer plans: post displacements and valve currents against time.
:func:`poster_programme` makes the random programme of SPEC section 9 (each post a multisine
with random phases, flat displacement spectrum over a band, scaled to an RMS; the valve
currents stepped through a list every few seconds) and its variants that drive one body mode
(heave, pitch, roll, warp). :func:`synthesize` runs the FMU on a programme with chosen "true"
parameters at a tight tolerance and adds white Gaussian noise: the test data of
``tests/test_identify.py``, the example and the benchmark, whose truth is known.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

CORNERS = ("fl", "fr", "rl", "rr")
#: How each mode moves the posts fl, fr, rl, rr (+1 / -1: in phase / in anti-phase).
MODES = {
    "heave": (1, 1, 1, 1),
    "pitch": (1, 1, -1, -1),
    "roll": (1, -1, 1, -1),
    "warp": (1, -1, -1, 1),
}
PROGRAMME_KINDS = ("independent", *MODES)


def multisine(t, band, rms, rng) -> np.ndarray:
    """A multisine on the grid ``t`` [s]: every frequency ``k / T`` in ``band`` [Hz] with equal
    amplitude and a random phase (``T`` the duration), scaled to ``rms``; a flat spectrum,
    periodic over ``T``, crest factor about 3-4."""
    t = np.asarray(t, float)
    T = t[-1] - t[0] + (t[1] - t[0])
    k = np.arange(max(1, int(np.ceil(band[0] * T))), int(np.floor(band[1] * T)) + 1)
    f = k / T
    ph = rng.uniform(0.0, 2 * np.pi, f.size)
    z = np.zeros_like(t)
    for fi, pi in zip(f, ph):  # one frequency at a time: no (nf x nt) temporary
        z += np.sin(2 * np.pi * fi * (t - t[0]) + pi)
    return z * (rms / np.sqrt(np.mean(z ** 2)))


def poster_programme(duration: float = 16.0, dt: float = 1e-3, *, kind: str = "independent",
                     band=(0.5, 18.0), rms: float = 0.004, currents=(0.3, 0.6, 1.0, 1.6),
                     current_period: float = 4.0, seed: int = 0, ramp: float = 0.25
                     ) -> tuple[np.ndarray, dict]:
    """Inputs of a 4-poster test.

    Parameters
    ----------
    duration, dt : float
        Length and sample step [s].
    kind : {"independent", "heave", "pitch", "roll", "warp"}
        Four independent random posts, or one random signal on the posts of a body mode.
    band : (float, float)
        Frequency band of the posts [Hz].
    rms : float
        RMS displacement of each post [m] (SPEC section 9: about 4 mm).
    currents : sequence of float
        CES currents [A] on all 8 valves, stepped through in turn every ``current_period``.
    current_period : float
        [s]
    seed : int
    ramp : float
        The posts fade in over this time [s] (cosine taper), so the rig starts at rest, as
        the FMU's static equilibrium does.

    Returns
    -------
    t : ndarray, shape (n,)
    inputs : dict
        ``z_road_fl ... z_road_rr`` [m] and ``I_valve_1 ... I_valve_8`` [A].
    """
    if kind not in PROGRAMME_KINDS:
        raise ValueError(f"kind = {kind!r}: expected one of {', '.join(PROGRAMME_KINDS)}")
    n = int(round(duration / dt))
    t = np.arange(n + 1) * dt
    rng = np.random.default_rng(seed)
    if kind == "independent":
        posts = [multisine(t, band, rms, rng) for _ in CORNERS]
    else:
        z = multisine(t, band, rms, rng)
        posts = [s * z for s in MODES[kind]]
    taper = np.ones_like(t)
    if ramp > 0:
        k = t < ramp
        taper[k] = 0.5 - 0.5 * np.cos(np.pi * t[k] / ramp)
    inputs = {f"z_road_{c}": p * taper for c, p in zip(CORNERS, posts)}
    cur = np.asarray(currents, float)
    step = np.minimum((t // current_period).astype(int), 10**9) % cur.size
    for j in range(1, 9):
        inputs[f"I_valve_{j}"] = cur[step]
    return t, inputs


def synthesize(fmu, t, inputs: dict, noise: dict, params: dict | None = None, *,
               seed: int = 0, rtol: float = 1e-8, interpolate: bool = True,
               extra: dict | None = None) -> dict:
    """Measured outputs made from the FMU: a run at ``params`` (FMU defaults otherwise) at
    ``rtol`` (tight: the truth), plus white Gaussian noise of ``noise[output]`` [SI].

    Returns
    -------
    dict
        ``output -> noisy samples`` (and ``"_truth"``: output -> noise-free samples).
    """
    from ..fmu.sim import FmuInstance, simulate_cs

    inst = FmuInstance(fmu)
    names = list(inst.inputs)
    defaults = {n: float(inst.vars[n].start or 0.0) for n in names}
    inst.free()
    u = np.column_stack([np.asarray(inputs[n], float) if n in inputs else
                         np.full(len(t), defaults[n]) for n in names])
    values = {**(params or {}), **(extra or {}), "rtol": rtol, "atol": rtol}
    res = simulate_cs(fmu, t, u, values=values, outputs=list(noise), solver_stats=False,
                      interpolate=interpolate)
    rng = np.random.default_rng(seed)
    out, truth = {}, {}
    for i, o in enumerate(noise):
        truth[o] = res.y[:, i].copy()
        out[o] = truth[o] + noise[o] * rng.standard_normal(len(t))
    out["_truth"] = truth
    return out


def write_synthetic(path, fmu, *, duration=16.0, dt=1e-3, kind="independent", noise: dict,
                    params: dict | None = None, seed: int = 0, programme_seed: int | None = None,
                    rtol: float = 1e-8, **programme) -> Path:
    """A synthetic measurement file: :func:`poster_programme` + :func:`synthesize`."""
    from .data import write_measurement

    t, inputs = poster_programme(duration, dt, kind=kind,
                                 seed=seed if programme_seed is None else programme_seed,
                                 **programme)
    meas = synthesize(fmu, t, inputs, noise, params, seed=seed, rtol=rtol)
    meas.pop("_truth")
    return write_measurement(path, t, {**inputs, **meas})
