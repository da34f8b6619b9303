"""The plant contract: what a variant (``h2plant.plant``) gives the FMU export, the scenarios,
the controllers and the reference solver.

A :class:`PlantSpec` is everything the exporter needs: the named variables, three CasADi
functions (``ode``, ``out``, ``init``) and the parameter relations (``checks``). The exporter
derives the rest (value references, ModelStructure dependencies from the functions' sparsity,
the exact Jacobian and directional derivatives by CasADi AD).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca

from .variables import Var


@dataclass(frozen=True)
class PlantSpec:
    """One FMU variant.

    Attributes
    ----------
    identifier : str
        FMI modelIdentifier, also the shared-library name (``"H2Poster"``).
    description : str
        One line shown by FMI tools.
    states : list of Var, length nx
        Continuous states, in the order of ``x``.
    inputs : list of Var, length nu
        Real inputs ``u``; ``min``/``max`` bound what ``fmi2SetReal`` accepts.
    params : list of Var, length np
        Real parameters ``p`` (fixed: settable before initialisation only); ranges enforced.
    outputs : list of Var, length ny
        Real outputs ``y``.
    ref_names : list of str, length nref
        Names of the reference values computed at initialisation (equilibrium pose, holding
        drive force, ...) that the output function uses.
    ode : casadi.Function
        ``(x, u, p) -> xdot``, autonomous.
    out : casadi.Function
        ``(x, u, p, ref) -> y``.
    init : casadi.Function
        ``(u, p) -> (x0, ref, res)``: a consistent initial state (static equilibrium) for the
        given inputs and parameters; ``res`` is a scalar, the scaled residual of that solve, that
        must be below ``init_tol`` for initialisation to succeed.
    init_tol : float
        Largest acceptable ``res``.
    rtol, atol, max_step : float
        Defaults of the internal Co-Simulation solver (atol is relative to each state's nominal).
    checks : casadi.Function or None
        ``(p) -> g``: relations between parameters that ranges cannot express (rod thinner
        than the bore, precharge below the static pressure, ...); initialisation refuses the
        parameters unless every ``g_i > 0``.
    check_texts : tuple of str
        One line per ``g_i`` saying what must hold, e.g. ``"cylinder.rod_diameter <
        cylinder.bore"``; quoted in the error message.
    """

    identifier: str
    description: str
    states: list[Var]
    inputs: list[Var]
    params: list[Var]
    outputs: list[Var]
    ref_names: list[str]
    ode: ca.Function
    out: ca.Function
    init: ca.Function
    init_tol: float = 1e-8
    rtol: float = 1e-4
    atol: float = 1e-4
    max_step: float = 0.01
    checks: ca.Function | None = None
    check_texts: tuple = ()
    extra: dict = field(default_factory=dict)

    @property
    def nx(self) -> int:
        return len(self.states)

    @property
    def nu(self) -> int:
        return len(self.inputs)

    @property
    def np(self) -> int:
        return len(self.params)

    @property
    def ny(self) -> int:
        return len(self.outputs)

    @property
    def nref(self) -> int:
        return len(self.ref_names)

    def check(self) -> None:
        """Raise ``ValueError`` if the functions' shapes disagree with the variable lists."""

        def shape(f, i, out=False):
            sp = f.sparsity_out(i) if out else f.sparsity_in(i)
            return sp.numel()

        for f, ins, outs in (
            (self.ode, [self.nx, self.nu, self.np], [self.nx]),
            (self.out, [self.nx, self.nu, self.np, self.nref], [self.ny]),
            (self.init, [self.nu, self.np], [self.nx, self.nref, 1]),
        ):
            if f.n_in() != len(ins) or f.n_out() != len(outs):
                raise ValueError(
                    f"{self.identifier}: function {f.name()} has {f.n_in()} inputs/{f.n_out()} "
                    f"outputs, expected {len(ins)}/{len(outs)}"
                )
            for i, n in enumerate(ins):
                if shape(f, i) != n:
                    raise ValueError(
                        f"{self.identifier}: {f.name()} input {f.name_in(i)} has {shape(f, i)} "
                        f"elements, expected {n}"
                    )
            for i, n in enumerate(outs):
                if shape(f, i, True) != n:
                    raise ValueError(
                        f"{self.identifier}: {f.name()} output {f.name_out(i)} has "
                        f"{shape(f, i, True)} elements, expected {n}"
                    )
        if self.checks is not None:
            n = self.checks.sparsity_out(0).numel()
            if self.checks.n_in() != 1 or self.checks.sparsity_in(0).numel() != self.np:
                raise ValueError(f"{self.identifier}: checks must take the parameter vector only")
            if n != len(self.check_texts):
                raise ValueError(f"{self.identifier}: {n} checks but {len(self.check_texts)} "
                                 "check texts")
        for group in (self.states, self.inputs, self.params, self.outputs):
            seen = set()
            for v in group:
                if v.name in seen:
                    raise ValueError(f"{self.identifier}: duplicate variable name {v.name!r}")
                seen.add(v.name)
