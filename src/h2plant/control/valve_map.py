"""Damping force of one Kinetic H2 cylinder against stroke rate and CES current, and its inverse.

A semi-active controller demands a force; the valves can only make a dissipative one, whose size
the current sets. :class:`ValveForceMap` tabulates, for one cylinder, the steady-flow damping
force (static rod force removed) of its two valve groups and chamber lines carrying the flows
its stroke rate displaces, the other cylinders at rest::

    F(v, I) = -A_comp dp_path(A_comp v, I) + A_reb dp_path(-A_reb v, I)

(``dp_path`` = accumulator line + valve group + chamber line, in the flow direction
accumulator -> chamber; both valves of a corner at the same current). When two cylinders of a
sub-circuit move together their accumulator line carries both flows; the map keeps the
single-corner drop (the line's share is a few per cent of the force). Against the circuit's own
steady state (``Circuit.steady_state``, a tree solve with the fluid's density iteration) the map
agrees within 1 % (``tests/test_control.py``).

:meth:`ValveForceMap.current_for_force` inverts the map in the current at the measured stroke
rate: a demanded force that opposes the motion is realised exactly where the valve can make
it, and clipped to the softest or hardest setting where it cannot; a force that would push with
the motion (active power) gives the softest setting. The currents therefore always lie in the
valve's range and the valves are never asked for active force.
"""

from __future__ import annotations

from bisect import bisect_right

import numpy as np

from ..vehicle import CORNERS

I_MIN, I_MAX = 0.3, 1.6  # [A] the CES valve's current range (the FMU inputs' bounds)


def valve_layout(circuit) -> dict[str, tuple[str, str]]:
    """``corner -> (rebound valve input, compression valve input)`` from the netlist."""
    by_chamber = {}
    for b in circuit.netlist.branches:
        for e in b.elements:
            cur = getattr(e, "current", None)
            if cur:
                by_chamber[b.c] = cur
    layout = {}
    for c in CORNERS:
        try:
            layout[c] = (by_chamber[f"reb_{c}"], by_chamber[f"comp_{c}"])
        except KeyError as exc:
            raise ValueError(
                f"{circuit.name}: no current-driven valve at chamber {exc.args[0]!r}: "
                "expected one valve group per chamber (reb_<corner>, comp_<corner>)"
            ) from None
    return layout


class ValveForceMap:
    """``F(v, I)`` [N] of one cylinder on a grid of stroke rates [m/s] and currents [A].

    Parameters
    ----------
    circuit : h2plant.hydraulics.Circuit, default ``load_circuit("kinetic_h2")``.
    params : dict of circuit parameter name -> value (SI), overriding the model defaults.
    v_max : largest stroke rate tabulated [m/s]; beyond it the force is extrapolated linearly.
    n_v : stroke-rate points (odd; spaced densely near 0, where the valves' laws bend).
    n_I : current points over [0.3, 1.6] A.
    """

    def __init__(self, circuit=None, params: dict | None = None, *, v_max: float = 2.0,
                 n_v: int = 241, n_I: int = 27):
        from ..hydraulics import load_circuit

        if not (np.isfinite(v_max) and v_max > 0):
            raise ValueError(f"v_max = {v_max!r}: expected a positive stroke rate in m/s")
        if n_v < 5 or n_I < 2:
            raise ValueError(f"n_v = {n_v}, n_I = {n_I}: expected n_v >= 5 and n_I >= 2")
        circuit = circuit or load_circuit("kinetic_h2")
        self.layout = valve_layout(circuit)
        p = np.array(circuit.p0, float)
        names = [v.name for v in circuit.params]
        for k, val in (params or {}).items():
            if k not in names:
                raise ValueError(f"parameter {k!r}: not a parameter of circuit {circuit.name}")
            p[names.index(k)] = float(val)
        P = dict(zip(names, p))
        self.A_comp = np.pi * P["cylinder.bore"] ** 2 / 4
        self.A_reb = self.A_comp - np.pi * P["cylinder.rod_diameter"] ** 2 / 4
        s = np.linspace(-1.0, 1.0, n_v | 1)
        a = 6.0  # sinh spacing: the smallest step is about v_max a / sinh(a) / (n_v / 2)
        self.v = v_max * np.sinh(a * s) / np.sinh(a)
        self.I = np.linspace(I_MIN, I_MAX, n_I)
        table = np.empty((self.v.size, self.I.size))
        self.table_comp = np.empty_like(table)  # the compression chamber's share [N]
        self.table_reb = np.empty_like(table)  # the rebound chamber's share [N]
        for j, current in enumerate(self.I):
            self.table_comp[:, j], self.table_reb[:, j] = self._force_parts(circuit, p, self.v,
                                                                             current)
            table[:, j] = self.table_comp[:, j] + self.table_reb[:, j]
        self.table = table
        self._dtable = np.diff(table, axis=0)
        self._inv_dv = 1.0 / np.diff(self.v)
        self._dI = float(self.I[1] - self.I[0])
        self._abs = np.abs(table)
        self._dabs = np.diff(self._abs, axis=0)
        # plain-float copies for the per-sample path (4 corners: numpy's per-call overhead would
        # dominate a controller step)
        self._v_list = self.v.tolist()
        self._inv_dv_list = self._inv_dv.tolist()
        self._abs_list = self._abs.tolist()
        self._I_list = self.I.tolist()
        # the inverse needs |F| increasing with the current at every stroke rate
        mag = np.abs(table[self.v != 0])
        if np.any(np.diff(mag, axis=1) < -1e-9 * (1 + mag[:, 1:])):
            raise ValueError(f"{circuit.name}: damping force not monotonic in the current")

    def _force_parts(self, circuit, p, v, current):
        """The compression and rebound chambers' shares of the force [N] at stroke rates ``v``
        with that chamber's valve at ``current``: each chamber's valve sets its own share, so
        the eight valves of the car make ``F = F_comp(v, I_comp) + F_reb(v, I_reb)`` per
        cylinder (:meth:`force_split`)."""
        def drop(Q):  # accumulator -> junction -> valve group -> chamber line, flow Q
            return (circuit.component_drop("valve_group", Q, I=current, params=p)
                    + circuit.component_drop("chamber_line", Q, params=p)
                    + circuit.component_drop("accumulator_line", Q, params=p))

        return -self.A_comp * drop(self.A_comp * v), self.A_reb * drop(-self.A_reb * v)

    def _rows(self, v):
        """Rows ``F(v_k, I_grid)`` (n, n_I) by linear interpolation in v (extrapolated)."""
        i = np.searchsorted(self.v, v) - 1
        i = np.minimum(np.maximum(i, 0), self.v.size - 2)
        w = (v - self.v[i]) * self._inv_dv[i]
        return self.table[i] + w[:, None] * self._dtable[i]

    def force(self, v, I) -> np.ndarray:
        """Damping force [N] at stroke rates ``v`` [m/s] and currents ``I`` [A] (broadcast;
        currents outside the valve's range are held at its ends)."""
        v, I = np.broadcast_arrays(np.asarray(v, float), np.asarray(I, float))
        shape = v.shape
        rows = self._rows(v.ravel())
        x = (np.minimum(np.maximum(I.ravel(), I_MIN), I_MAX) - I_MIN) / self._dI
        j = np.minimum(x.astype(int), self.I.size - 2)
        f = x - j
        k = np.arange(rows.shape[0])
        return ((1 - f) * rows[k, j] + f * rows[k, j + 1]).reshape(shape)

    def force_split(self, v, I_reb, I_comp) -> np.ndarray:
        """Damping force [N] with the rebound and compression valves of the cylinder at their
        own currents [A] (broadcast; held at the range's ends), by linear interpolation of
        :attr:`table_reb` and :attr:`table_comp`. With ``I_reb == I_comp`` it is :meth:`force`
        up to rounding."""
        v, I_reb, I_comp = np.broadcast_arrays(*(np.asarray(a, float) for a in (v, I_reb, I_comp)))
        vf = v.ravel()
        i = np.minimum(np.maximum(np.searchsorted(self.v, vf) - 1, 0), self.v.size - 2)
        w = (vf - self.v[i]) * self._inv_dv[i]
        out = np.zeros(vf.size)
        k = np.arange(vf.size)
        for tab, cur in ((self.table_reb, I_reb), (self.table_comp, I_comp)):
            rows = tab[i] + w[:, None] * (tab[i + 1] - tab[i])
            x = (np.minimum(np.maximum(cur.ravel(), I_MIN), I_MAX) - I_MIN) / self._dI
            j = np.minimum(x.astype(int), self.I.size - 2)
            f = x - j
            out += (1 - f) * rows[k, j] + f * rows[k, j + 1]
        return out.reshape(v.shape)

    def _current_one(self, v: float, F: float) -> float:
        """:meth:`current_for_force` for one stroke rate, in plain floats (same result)."""
        if not F * v < 0:
            return I_MIN
        target = abs(F)
        vg = self._v_list
        i = min(max(bisect_right(vg, v) - 1, 0), len(vg) - 2)
        w = (v - vg[i]) * self._inv_dv_list[i]
        ra, rb = self._abs_list[i], self._abs_list[i + 1]

        def row(j):
            return ra[j] + w * (rb[j] - ra[j])

        lo, hi = 0, len(ra) - 1
        if row(lo) >= target:
            return I_MIN
        r_hi = row(hi)
        if r_hi <= target:
            return I_MAX
        while hi - lo > 1:
            mid = (lo + hi) // 2
            if row(mid) < target:
                lo = mid
            else:
                hi = mid
        r_lo, r_hi = row(lo), row(hi)
        f = (target - r_lo) / (r_hi - r_lo) if r_hi > r_lo else 0.0
        return self._I_list[lo] + min(max(f, 0.0), 1.0) * self._dI

    def forces(self, v, I) -> list[float]:
        """:meth:`force` of a few stroke rates and currents (sequences of floats), as a list."""
        out = []
        vg, nI = self._v_list, len(self._I_list)
        for a, b in zip(v, I):
            a, b = float(a), float(b)
            i = min(max(bisect_right(vg, a) - 1, 0), len(vg) - 2)
            w = (a - vg[i]) * self._inv_dv_list[i]
            x = (min(max(b, I_MIN), I_MAX) - I_MIN) / self._dI
            j = min(int(x), nI - 2)
            f = x - j
            ra, rb = self.table[i], self.table[i + 1]
            lo = ra[j] + w * (rb[j] - ra[j])
            hi = ra[j + 1] + w * (rb[j + 1] - ra[j + 1])
            out.append(float((1 - f) * lo + f * hi))
        return out

    def currents_for_forces(self, v, F) -> list[float]:
        """:meth:`current_for_force` of a few stroke rates and forces (sequences of floats),
        as a list: the controllers' per-sample path."""
        return [self._current_one(float(a), float(b)) for a, b in zip(v, F)]

    def current_for_force(self, v, F) -> np.ndarray:
        """Currents [A] in [0.3, 1.6] whose damping force at ``v`` is closest to ``F`` [N]."""
        v = np.asarray(v, float)
        F = np.asarray(F, float)
        if v.shape != F.shape:
            v, F = np.broadcast_arrays(v, F)
        shape = v.shape
        v, F = v.ravel(), F.ravel()
        i = np.searchsorted(self.v, v) - 1
        np.clip(i, 0, self.v.size - 2, out=i)
        w = (v - self.v[i]) * self._inv_dv[i]
        # |F(v, I_grid)|: the sign of F is constant between grid rates (v = 0 is a grid point)
        rows = self._abs[i] + w[:, None] * self._dabs[i]
        target = np.abs(F) * (F * v < 0)  # only a force opposing the stroke can be made
        j = (rows < target[:, None]).sum(axis=1)
        np.clip(j, 1, self.I.size - 1, out=j)
        k = np.arange(v.size)
        lo, hi = rows[k, j - 1], rows[k, j]
        span = hi - lo
        f = (target - lo) / np.where(span > 0, span, 1.0)
        np.clip(f, 0.0, 1.0, out=f)
        return (self.I[j - 1] + f * self._dI).reshape(shape)
