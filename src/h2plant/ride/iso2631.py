"""ISO 2631-1 frequency weightings (Wk, Wd, We) and the weighted RMS, VDV and PSD.

Each weighting is the analogue transfer function of ISO 2631-1:1997, Annex A: band limiting
(two-pole Butterworth high pass at f1 and low pass at f2), acceleration-velocity transition
``Ht`` and upward step ``Hs``, with the parameters of ``model/ride/iso2631.toml`` (Table A.1).
The upward step is normalised to gain 1 at high frequency,
``Hs = (s^2 + s w5/Q5 + w5^2) / (s^2 + s w6/Q6 + w6^2)``, which is the standard's
``(1 + s/(Q5 w5) + s^2/w5^2) / (1 + s/(Q6 w6) + s^2/w6^2) * (w5/w6)^2``.

Method (:func:`weighted`): the exact analogue response ``H(j 2 pi f)`` multiplies the FFT of the
record. A sampled record holds only frequencies up to Nyquist, and there this is exact: no
bilinear frequency warping (at fs = 500 Hz a bilinear transform puts the 100 Hz corner 16 % off
unless pre-warped, and then only that one frequency is right), no FIR truncation. Before the
FFT the record is extended at both ends by holding its first and last value for
``PAD_SECONDS`` (longer than the slowest filter decay, 1/(2 pi 0.4 Hz / sqrt 2) = 0.56 s, by a
factor 18), so the circular FFT acts like the causal analogue filter that has rested at the
initial value: the output over the record is that of a real (analogue) weighting filter.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from numbers import Integral, Real

import numpy as np
from scipy import fft as _fft
from scipy import signal as _signal

from ..modeldata import load_toml, model_dir

__all__ = [
    "WEIGHTINGS",
    "PAD_SECONDS",
    "weighting",
    "weighting_gain",
    "weighting_response",
    "weighting_ss",
    "weighted",
    "weighted_rms",
    "vdv",
    "weighted_psd",
]

WEIGHTINGS = ("Wk", "Wd", "We")
PAD_SECONDS = 10.0  # hold extension at each end of a record [s], see the module docstring


@dataclass(frozen=True)
class _Params:
    """Parameters of one weighting [Hz, -]; None where the stage is absent."""

    q_band: float
    f1: float
    f2: float
    f3: float | None
    f4: float | None
    Q4: float | None
    f5: float | None
    Q5: float | None
    f6: float | None
    Q6: float | None


@lru_cache(maxsize=1)
def _params() -> dict[str, _Params]:
    doc = load_toml(model_dir() / "ride" / "iso2631.toml")
    band = doc.section("band_limiting")
    q_band = band.quantity("Q", "dimensionless", positive=True)
    out = {}
    for name in WEIGHTINGS:
        sec = doc.section(name)

        def opt(key, dim, sec=sec):
            return sec.quantity(key, dim, positive=True) if sec.has(key) else None

        p = _Params(
            q_band,
            sec.quantity("f1", "frequency", positive=True),
            sec.quantity("f2", "frequency", positive=True),
            opt("f3", "frequency"),
            opt("f4", "frequency"),
            opt("Q4", "dimensionless"),
            opt("f5", "frequency"),
            opt("Q5", "dimensionless"),
            opt("f6", "frequency"),
            opt("Q6", "dimensionless"),
        )
        for group in (("f3", "f4", "Q4"), ("f5", "Q5", "f6", "Q6")):
            given = [getattr(p, k) is not None for k in group]
            if any(given) and not all(given):
                missing = [k for k, g in zip(group, given) if not g][0]
                raise sec.error(missing, None, "all of " + ", ".join(group) + " or none")
        sec.finish()
        out[name] = p
    for s in (band, doc):
        s.finish()
    return out


# -- argument checks --------------------------------------------------------------------------
def _bad(name: str, value, expected: str) -> ValueError:
    shown = repr(value)
    if len(shown) > 120:
        shown = shown[:117] + "..."
    return ValueError(f"{name} = {shown}: expected {expected}")


def _name(name) -> str:
    if isinstance(name, str):
        for w in WEIGHTINGS:
            if name.strip().lower() == w.lower():
                return w
    raise _bad("name", name, "one of the ISO 2631-1 weightings " + ", ".join(WEIGHTINGS))


def _fs(fs) -> float:
    if isinstance(fs, bool) or not isinstance(fs, Real) or not math.isfinite(fs) or fs <= 0:
        raise _bad("fs", fs, "a positive finite sampling rate [Hz]")
    return float(fs)


def _signal_array(x) -> np.ndarray:
    try:
        arr = np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        raise _bad("signal", x, "a 1-D array of numbers") from None
    if arr.ndim != 1 or arr.size < 2:
        raise _bad("signal", x, "a 1-D array of at least 2 samples")
    if not np.all(np.isfinite(arr)):
        raise _bad("signal", x, "finite samples (no NaN or inf)")
    return arr


def _derivative(d) -> int:
    if isinstance(d, bool) or not isinstance(d, Integral) or d < 0:
        raise _bad("derivative", d, "a non-negative integer (order of time derivative)")
    return int(d)


def _skip_index(skip, n: int, fs: float) -> int:
    if isinstance(skip, bool) or not isinstance(skip, Real) or not math.isfinite(skip):
        raise _bad("skip", skip, "a finite time [s] >= 0")
    i = int(math.ceil(skip * fs - 1e-9))
    if skip < 0 or i > n - 2:
        raise _bad("skip", skip, f"a time [s] in [0, {(n - 2) / fs:g}) (shorter than the record)")
    return i


# -- transfer functions -----------------------------------------------------------------------
def _stages(p: _Params):
    """[(num, den)] polynomial coefficients in s (highest power first) of each stage."""
    w1, w2 = 2 * np.pi * p.f1, 2 * np.pi * p.f2
    q = p.q_band
    st = [
        (np.array([1.0, 0.0, 0.0]), np.array([1.0, w1 / q, w1**2])),  # Hh
        (np.array([w2**2]), np.array([1.0, w2 / q, w2**2])),  # Hl
    ]
    if p.f3 is not None:  # Ht = (1 + s/w3) / (1 + s/(Q4 w4) + s^2/w4^2)
        w3, w4 = 2 * np.pi * p.f3, 2 * np.pi * p.f4
        st.append((np.array([1.0 / w3, 1.0]), np.array([1.0 / w4**2, 1.0 / (p.Q4 * w4), 1.0])))
    if p.f5 is not None:  # Hs, gain 1 at high frequency
        w5, w6 = 2 * np.pi * p.f5, 2 * np.pi * p.f6
        st.append((np.array([1.0, w5 / p.Q5, w5**2]), np.array([1.0, w6 / p.Q6, w6**2])))
    return st


def weighting(name: str) -> tuple[np.ndarray, np.ndarray]:
    """(num, den): coefficients in s (highest power first, as :func:`numpy.polyval`) of the
    ISO 2631-1 weighting ``name`` ("Wk", "Wd", "We"), H(s) = num(s)/den(s), s in rad/s."""
    num, den = np.array([1.0]), np.array([1.0])
    for b, a in _stages(_params()[_name(name)]):
        num, den = np.polymul(num, b), np.polymul(den, a)
    return num / den[0], den / den[0]  # monic denominator


def weighting_ss(name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """State-space realisation ``(A, B, C, D)`` of weighting ``name`` (continuous time, s in
    rad/s): ``dx/dt = A x + B u``, ``y = C x + D u`` with ``u`` the unweighted and ``y`` the
    weighted signal. Built stage by stage (each a controllable canonical form of at most second
    order, in series), which keeps it well conditioned where the product polynomial of
    :func:`weighting` is not (its coefficients span 1e0-1e15 for Wk). For filters inside an
    optimisation (the weighted signal through its filter states, e.g. the clairvoyant bound of
    :mod:`h2plant.control.clairvoyant`)."""
    A = np.zeros((0, 0))
    B = np.zeros((0, 1))
    C = np.zeros((1, 0))
    D = np.ones((1, 1))
    for b, a in _stages(_params()[_name(name)]):
        As, Bs, Cs, Ds = _signal.tf2ss(b, a)
        n, m = A.shape[0], As.shape[0]
        A = np.block([[A, np.zeros((n, m))], [Bs @ C, As]])
        B = np.vstack([B, Bs @ D])
        C = np.hstack([Ds @ C, Cs])
        D = Ds @ D
    return A, B, C, D


def weighting_response(name: str, f):
    """Complex frequency response H(j 2 pi f) of weighting ``name`` at f [Hz] (>= 0)."""
    fa = np.asarray(f, dtype=float)
    if not np.all(np.isfinite(fa)) or np.any(fa < 0):
        raise _bad("f", f, "finite frequencies [Hz] >= 0")
    s = 2j * np.pi * fa
    h = np.ones_like(s)
    for b, a in _stages(_params()[_name(name)]):  # stage by stage: well conditioned
        h = h * np.polyval(b, s) / np.polyval(a, s)
    return complex(h) if h.ndim == 0 else h


def weighting_gain(name: str, f):
    """|H(j 2 pi f)| [-] of weighting ``name`` at f [Hz]."""
    g = np.abs(weighting_response(name, f))
    return float(g) if np.ndim(g) == 0 else g


# -- weighted signals -------------------------------------------------------------------------
def weighted(signal, fs: float, name: str, derivative: int = 0) -> np.ndarray:
    """The weighted time signal (same length and unit as ``signal``, sampled at ``fs`` [Hz]).

    ``derivative`` = k also applies (j 2 pi f)^k: the weighted k-th time derivative (e.g. the
    We-weighted angular acceleration [rad/s^2] from an angular rate [rad/s]), exact up to
    Nyquist; a record that ends on a slope gets a small band-limiting tail in its last samples
    (2e-4 of the amplitude at the last one for a 2 Hz sine at 500 Hz, decaying as 1/samples).
    Method: see the module docstring.
    """
    x = _signal_array(signal)
    fs = _fs(fs)
    d = _derivative(derivative)
    name = _name(name)
    n = x.size
    pad = int(math.ceil(PAD_SECONDS * fs))
    total = _fft.next_fast_len(n + 2 * pad, real=True)
    xe = np.concatenate([np.full(pad, x[0]), x, np.full(total - n - pad, x[-1])])
    f = _fft.rfftfreq(total, 1.0 / fs)
    h = weighting_response(name, f) * (2j * np.pi * f) ** d
    y = _fft.irfft(_fft.rfft(xe) * h, total)
    return y[pad : pad + n]


def weighted_rms(signal, fs: float, name: str, skip: float = 0.0, derivative: int = 0) -> float:
    """RMS of the weighted signal [signal unit, e.g. m/s^2], after dropping the first ``skip``
    seconds (filter start-up or a transient). ``derivative`` as :func:`weighted`."""
    y = weighted(signal, fs, name, derivative)
    i = _skip_index(skip, y.size, float(fs))
    return float(np.sqrt(np.mean(y[i:] ** 2)))


def vdv(signal, fs: float, name: str, skip: float = 0.0, derivative: int = 0) -> float:
    """Vibration dose value (integral of a_w^4 dt)^(1/4) [m/s^1.75 for m/s^2] of the weighted
    signal from ``skip`` [s] to the end (ISO 2631-1:1997, 6.3.2); rectangle rule, dt = 1/fs."""
    y = weighted(signal, fs, name, derivative)
    i = _skip_index(skip, y.size, float(fs))
    return float((np.sum(y[i:] ** 4) / float(fs)) ** 0.25)


def weighted_psd(
    signal,
    fs: float,
    name: str,
    nperseg: int | None = None,
    skip: float = 0.0,
    derivative: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """One-sided PSD of the weighted signal: (f [Hz], P [unit^2/Hz]).

    Welch estimate (Hann window, half overlap, mean removed) of the raw record from ``skip`` [s],
    times |H(j 2 pi f)|^2 (|2 pi f|^(2k) for ``derivative`` = k): the weighting enters exactly
    and without filter start-up. ``nperseg``: samples per segment (None: about 10 s, at most
    the record).
    """
    x = _signal_array(signal)
    fs = _fs(fs)
    d = _derivative(derivative)
    name = _name(name)
    x = x[_skip_index(skip, x.size, fs) :]
    if nperseg is None:
        nperseg = min(x.size, 2 ** int(round(math.log2(max(8.0, 10.0 * fs)))))
    elif isinstance(nperseg, bool) or not isinstance(nperseg, Integral) or nperseg < 8:
        raise _bad("nperseg", nperseg, "an integer >= 8 (samples per Welch segment)")
    nperseg = min(int(nperseg), x.size)
    f, p = _signal.welch(x, fs=fs, nperseg=nperseg, detrend="constant")
    p = p * np.abs(weighting_response(name, f)) ** 2 * (2 * np.pi * f) ** (2 * d)
    return f, p
