"""CasADi -> C: the generated functions of one FMU variant.

From a :class:`~h2plant.plant_spec.PlantSpec` this module builds the CasADi functions below, with
named inputs and outputs, and writes them, with ``casadi.CodeGenerator``, into one C file (plus its
header) in a build folder. Generated code is build output: never committed, never edited, and
called from ``c_src`` only through CasADi's documented entry points (``f``, ``f_work``,
``f_sparsity_in``/``_out``, ``f_n_in``/``_out``, ``f_checkout``/``_release``,
``f_incref``/``_decref``).

=============  ===========================================  ==================================
C name         signature                                    what
=============  ===========================================  ==================================
``h2g_ode``    ``(x, u, p, pd) -> xdot``                    right-hand side (paper eq. 32),
                                                            with its parameter-only part
                                                            ``pd`` computed apart
``h2g_par``    ``(p) -> pd``                                that part: what the right-hand
                                                            side computes from the parameters
                                                            alone, once per parameter change
``h2g_jac``    ``(x, u, p) -> jac``                         exact d xdot / d x (AD), nx x nx
``h2g_out``    ``(x, u, p, ref) -> y``                      outputs
``h2g_init``   ``(u, p) -> (x0, ref, res)``                 static equilibrium
``h2g_dirder`` ``(x, u, p, ref, dx, du) -> (dxdot, dy)``    forward-mode directional derivative
``h2g_checks`` ``(p) -> g``                                 parameter relations, all ``g > 0``
``h2g_events`` ``(x, u, p) -> z``                           event indicators (``spec.extra``
                                                            ``["events"]``: ``(x, p) -> z``)
``h2g_inv_w``  ``(x, p, ref) -> w``                        what the invariants take from the
                                                            states a projection leaves alone
                                                            (the strokes)
``h2g_inv``    ``(x, w, p, ref) -> (g, G)``                 invariants of the ODE (oil mass per
                                                            sub-circuit, ``spec.extra
                                                            ["invariants"]``), their gradient,
                                                            dense, 0 outside the states a
                                                            projection may correct
``h2g_inv_g``  ``(x, w, p, ref) -> g``                      the invariants alone
=============  ===========================================  ==================================

The functions a simulation calls at every step or communication point (``HOT_KEYS``: the
right-hand side, its parameter part, the outputs, the invariants and the event indicators) are
expanded into SX functions and written into ``<identifier>_casadi_hot.c``, which the build
compiles with more optimisation (``h2plant.fmu.build.HOT_FLAGS``); the others (the Jacobian,
the directional derivatives, the initialisation: large MX graphs called once per Jacobian or
at initialisation) into ``<identifier>_casadi.c``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca

from ..plant_spec import PlantSpec

__all__ = ["PREFIX", "FUNCTION_KEYS", "HOT_KEYS", "plant_functions", "GeneratedCode",
           "generate_c"]

PREFIX = "h2g_"  # prefix of every generated C entry point
#: the functions written into C (``ode_pd`` is the C function ``h2g_ode``)
FUNCTION_KEYS = ("ode_pd", "par", "jac", "out", "init", "dirder", "checks", "events", "inv_w",
                 "inv", "inv_g")
#: those called at every step or communication point: SX, in the ``_hot.c`` file
HOT_KEYS = ("ode_pd", "par", "out", "events", "inv_w", "inv", "inv_g")
# AD mode of the state Jacobian: CasADi's ad_weight (0 forward, 1 reverse) for the Jacobian of
# the MX graph. Measured on the generated C: reverse is 28-34 % faster on the plant variants
# (H2Road 1557 -> 1114 us, RefRoad 1628 -> 1180, H2Poster 520 -> 344), equal on RefPoster, 7 %
# slower on the 50-state test model (8.3 vs 7.7 us); same compile time.
JACOBIAN_AD_WEIGHT = {"forward": 0.0, "reverse": 1.0}


def plant_functions(
    spec: PlantSpec, *, jac_dense: bool = False, jac_mode: str = "reverse", prefix: str = PREFIX
) -> dict[str, ca.Function]:
    """The CasADi functions that the FMU calls (one per ``FUNCTION_KEYS``), built from a plant spec.

    Parameters
    ----------
    spec : PlantSpec
        The variant.
    jac_dense : bool
        Return the state Jacobian as a dense nx x nx matrix (structural zeros written out)
        instead of its nonzeros in compressed-column order.
    jac_mode : {"reverse", "forward", "auto"}
        AD mode of the state Jacobian (``"auto"``: CasADi's own choice).
    prefix : str
        Prefix of the generated C names.

    Returns
    -------
    dict
        ``FUNCTION_KEYS`` -> casadi.Function, and ``"ode"``: the right-hand side
        ``(x, u, p) -> xdot`` in one function (what ``ode_pd(x, u, p, par(p))`` computes);
        inputs are dense column vectors ``x (nx), u (nu), p (np), ref (nref), dx (nx),
        du (nu), pd``.
    """
    spec.check()
    x = ca.MX.sym("x", spec.nx)
    u = ca.MX.sym("u", spec.nu)
    p = ca.MX.sym("p", spec.np)
    ref = ca.MX.sym("ref", spec.nref)
    dx = ca.MX.sym("dx", spec.nx)
    du = ca.MX.sym("du", spec.nu)

    xdot = ca.densify(spec.ode(x, u, p))
    y = ca.densify(spec.out(x, u, p, ref))
    if jac_mode == "auto":
        jac = ca.jacobian(xdot, x)
    elif jac_mode in JACOBIAN_AD_WEIGHT:
        w = JACOBIAN_AD_WEIGHT[jac_mode]
        jac = ca.jacobian(xdot, x, {"helper_options": {"ad_weight": w, "ad_weight_sp": w}})
    else:
        raise ValueError(f"jac_mode = {jac_mode!r}: expected 'reverse', 'forward' or 'auto'")
    if jac_dense:
        jac = ca.densify(jac)
    # Forward mode: one directional sweep gives both d xdot and d y for a seed (dx, du).
    dxdot = ca.jtimes(xdot, x, dx) + (ca.jtimes(xdot, u, du) if spec.nu else 0)
    dy = ca.jtimes(y, x, dx) + (ca.jtimes(y, u, du) if spec.nu else 0)
    x0, ref0, res = spec.init(u, p)
    g = ca.densify(spec.checks(p)) if spec.checks is not None else ca.MX(0, 1)
    ev = spec.extra.get("events") if isinstance(spec.extra, dict) else None
    z = ca.densify(ev(x, p)) if ev is not None else ca.MX(0, 1)
    w_inv, ws_inv, g_inv, G_inv = invariant_expressions(spec, x, p, ref)

    # The right-hand side, the hot path, expanded into one SX function: every model function
    # inlined (one flat graph, common subexpressions shared across the corners and components,
    # no argument copies between functions); the table look-ups, which need CasADi's parametric
    # indices, stay calls. The other functions keep the MX graph with its calls, so that their
    # derivatives (the Jacobian, the directional derivatives) stay compact: they are the same
    # function, so they agree with this one to rounding.
    ode = ca.Function(prefix + "ode", [x, u, p], [xdot], ["x", "u", "p"], ["xdot"]).expand()
    ode_pd, par = parametric_split(ode, prefix)

    def hot(f: ca.Function) -> ca.Function:
        # inlined like the right-hand side: the outputs and the invariants are read at every
        # communication point (measured on H2Poster: the MX outputs cost 2.2 right-hand sides
        # per fmi2GetReal, SX 0.5)
        return f.expand()

    return {
        "ode": ode,
        "ode_pd": ode_pd,
        "par": par,
        "jac": ca.Function(prefix + "jac", [x, u, p], [jac], ["x", "u", "p"], ["jac_xdot_x"]),
        "out": hot(ca.Function(prefix + "out", [x, u, p, ref], [y], ["x", "u", "p", "ref"],
                               ["y"])),
        "init": ca.Function(
            prefix + "init", [u, p], [ca.densify(x0), ca.densify(ref0), ca.densify(res)],
            ["u", "p"], ["x0", "ref", "res"],
        ),
        "dirder": ca.Function(
            prefix + "dirder", [x, u, p, ref, dx, du], [ca.densify(dxdot), ca.densify(dy)],
            ["x", "u", "p", "ref", "dx", "du"], ["dxdot", "dy"],
        ),
        "checks": ca.Function(prefix + "checks", [p], [g], ["p"], ["g"]),
        "events": hot(ca.Function(prefix + "events", [x, u, p], [z], ["x", "u", "p"], ["z"])),
        "inv_w": hot(ca.Function(prefix + "inv_w", [x, p, ref], [w_inv], ["x", "p", "ref"],
                                 ["w"])),
        "inv": hot(ca.Function(prefix + "inv", [x, ws_inv, p, ref], [g_inv, G_inv],
                               ["x", "w", "p", "ref"], ["g", "G"])),
        # the invariants alone, for the trial points of the projection's Newton iteration
        # (H2Poster: 698 SX instructions against 1904 with the gradient)
        "inv_g": hot(ca.Function(prefix + "inv_g", [x, ws_inv, p, ref], [g_inv],
                                 ["x", "w", "p", "ref"], ["g"])),
    }


def parametric_split(ode: ca.Function, prefix: str = PREFIX) -> tuple[ca.Function, ca.Function]:
    """The right-hand side ``ode (x, u, p) -> xdot`` (an SX function) split into its part that
    depends on the parameters alone and the rest (``casadi.extract_parametric``):
    ``par (p) -> pd`` and ``ode_pd (x, u, p, pd) -> xdot`` with
    ``ode_pd(x, u, p, par(p)) == ode(x, u, p)`` (the same operations, so the same numbers).

    The parameter part (H2Road: 2758 of 9566 SX instructions, the road profile's spline
    coefficients, the valve and line constants, the kinematics tables' scalings; H2Poster 852
    of 6289) is then computed once per parameter change instead of in every right-hand side.
    """
    x, u, p = ode.sx_in()
    xdot = ode(x, u, p)
    expr, syms, parts = ca.extract_parametric(xdot, p, {"prefix": "pd_"})
    pd = ca.vertcat(*syms) if syms else ca.SX(0, 1)
    pvals = ca.vertcat(*parts) if parts else ca.SX(0, 1)
    par = ca.Function(prefix + "par", [p], [pvals], ["p"], ["pd"])
    pd_in = ca.SX.sym("pd", pd.numel())
    expr = ca.substitute(expr, pd, pd_in) if pd.numel() else expr
    ode_pd = ca.Function(prefix + "ode", [x, u, p, pd_in], [expr], ["x", "u", "p", "pd"],
                         ["xdot"])
    return ode_pd, par


def invariant_expressions(spec: PlantSpec, x, p, ref):
    """``(w, g, G)`` of the FMU's invariant projection, from ``spec.extra``:

    - ``w = invariant_geometry(x, p, ref)``: what the invariants need from the states that the
      projection leaves alone (the strokes), evaluated once per projection;
    - ``g = invariants(x, w, p, ref)`` and its gradient ``G = dg/dx`` (dense), whose columns
      are 0 outside ``invariant_states`` (the FMU's solver corrects those states only),
      returned as expressions of a separate symbol ``w`` (the third result).

    A spec without invariants gives empty results. Raises ``ValueError`` naming the variant if
    the functions' shapes or the state indices do not fit the spec, or if ``w`` depends on the
    corrected states."""
    extra = spec.extra if isinstance(spec.extra, dict) else {}
    f, fw = extra.get("invariants"), extra.get("invariant_geometry")
    if f is None:
        return ca.MX(0, 1), ca.MX.sym("w", 0), ca.MX(0, 1), ca.MX(0, spec.nx)
    if fw is None or fw.n_in() != 3 or fw.n_out() != 1:
        raise ValueError(f"{spec.identifier}: invariants need invariant_geometry (x, p, ref) -> w")
    nw = fw.sparsity_out(0).numel()
    sizes = [f.sparsity_in(i).numel() for i in range(f.n_in())]
    if sizes != [spec.nx, nw, spec.np, spec.nref] or f.n_out() != 1:
        raise ValueError(f"{spec.identifier}: invariants must map (x, w, p, ref) of sizes "
                         f"({spec.nx}, {nw}, {spec.np}, {spec.nref}) to one vector; got inputs "
                         f"of sizes {sizes} and {f.n_out()} outputs")
    idx = list(extra.get("invariant_states", ()))
    if not idx or idx != list(range(idx[0], idx[0] + len(idx))) or idx[0] < 0 \
            or idx[-1] >= spec.nx:
        raise ValueError(f"{spec.identifier}: invariant_states = {idx}: expected consecutive "
                         f"state indices in 0..{spec.nx - 1}")
    lo, hi = idx[0], idx[-1] + 1
    w = ca.densify(fw(x, p, ref))
    if any(lo <= c < hi for c in ca.jacobian_sparsity(w, x).get_col()):
        raise ValueError(f"{spec.identifier}: invariant_geometry depends on the corrected "
                         "states")
    ws = ca.MX.sym("w", nw)
    # the gradient with respect to the corrected states only: x split around them
    xp = ca.MX.sym("x_corrected", hi - lo)
    g_p = ca.densify(f(ca.vertcat(x[:lo], xp, x[hi:]), ws, p, ref))
    part = ca.Function("inv_part", [x, xp, ws, p, ref], [g_p, ca.densify(ca.jacobian(g_p, xp))])
    g, Gp = part(x, x[lo:hi], ws, p, ref)
    G = ca.horzcat(ca.MX.zeros(g.numel(), lo), Gp, ca.MX.zeros(g.numel(), spec.nx - hi))
    return w, ws, ca.densify(g), ca.densify(G)


@dataclass(frozen=True)
class GeneratedCode:
    """Result of :func:`generate_c`.

    Attributes
    ----------
    c_file, h_file : Path
        The generated source of the functions outside ``HOT_KEYS`` and its header.
    hot_c_file, hot_h_file : Path
        Those of ``HOT_KEYS`` (``<identifier>_casadi_hot.c`` and ``.h``).
    names : dict
        ``FUNCTION_KEYS`` -> C function name.
    jac_nnz : int
        Nonzeros stored by the Jacobian function (nx*nx if dense).
    jac_dense : bool
        Whether the Jacobian was densified.
    lines : int
        Lines of generated C (both files).
    seconds : float
        Time spent building the functions and writing the C [s].
    functions : dict
        The CasADi functions themselves (for tests and benchmarks).
    npd : int
        Size of the parameter part ``pd`` of the right-hand side.
    """

    c_file: Path
    h_file: Path
    names: dict[str, str]
    jac_nnz: int
    jac_dense: bool
    lines: int
    seconds: float
    functions: dict[str, ca.Function] = field(repr=False, default_factory=dict)
    hot_c_file: Path | None = None
    hot_h_file: Path | None = None
    npd: int = 0

    @property
    def c_files(self) -> list[Path]:
        return [f for f in (self.c_file, self.hot_c_file) if f is not None]

    @property
    def h_files(self) -> list[Path]:
        return [f for f in (self.h_file, self.hot_h_file) if f is not None]


def generate_c(
    spec: PlantSpec, out_dir: str | Path, *, jac_dense: bool = False, jac_mode: str = "reverse",
    prefix: str = PREFIX,
) -> GeneratedCode:
    """Write the generated C of one variant into ``out_dir``.

    Parameters
    ----------
    spec : PlantSpec
        The variant.
    out_dir : str or Path
        Build folder; created if missing. The files are ``<identifier>_casadi.c`` and ``.h``
        (the Jacobian, directional derivatives, initialisation, parameter checks) and
        ``<identifier>_casadi_hot.c`` and ``.h`` (``HOT_KEYS``).
    jac_dense, jac_mode : bool, str
        See :func:`plant_functions`.
    prefix : str
        Prefix of the generated C names.

    Returns
    -------
    GeneratedCode
    """
    t0 = time.perf_counter()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    funcs = plant_functions(spec, jac_dense=jac_dense, jac_mode=jac_mode, prefix=prefix)
    files = {}
    for base, keys in ((f"{spec.identifier}_casadi", [k for k in FUNCTION_KEYS
                                                       if k not in HOT_KEYS]),
                       (f"{spec.identifier}_casadi_hot", list(HOT_KEYS))):
        cg = ca.CodeGenerator(base + ".c", {"with_header": True})
        for key in keys:
            cg.add(funcs[key])
        cg.generate(str(out_dir) + "/")
        files[base] = (out_dir / (base + ".c"), out_dir / (base + ".h"))
    (c_file, h_file), (hot_c, hot_h) = files.values()
    return GeneratedCode(
        c_file=c_file,
        h_file=h_file,
        names={k: funcs[k].name() for k in FUNCTION_KEYS},
        jac_nnz=int(funcs["jac"].sparsity_out(0).nnz()),
        jac_dense=jac_dense,
        lines=sum(f.read_text().count("\n") for f in (c_file, hot_c)),
        seconds=time.perf_counter() - t0,
        functions=funcs,
        hot_c_file=hot_c,
        hot_h_file=hot_h,
        npd=int(funcs["par"].sparsity_out(0).numel()),
    )
