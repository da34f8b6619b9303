"""Linearisation of any FMU through its Model Exchange interface
(``fmi2GetDirectionalDerivative``), as :func:`h2plant.control.linear.linearize` gives it from
the CasADi model."""

from __future__ import annotations

import math
import shutil
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from .assemble import _assemble
from .plant_functions import _inputs_and_params


@dataclass
class _FmuVar:
    name: str
    nominal: float
    min: float
    max: float
    unit: str = ""
    start: float = 0.0


def linearize_fmu(path, inputs=None, outputs=None, *, currents=None, inputs_at=None, params=None,
                  remove_invariants=True, return_invariants=False, modal=False):
    """:func:`linearize` at the FMU's initial equilibrium, from its Model Exchange interface.

    The FMU is instantiated, parameters and inputs set by name, initialised, and ``A, B, C, D``
    built column by column with ``fmi2GetDirectionalDerivative`` (knowns: one state or input;
    unknowns: the state derivatives and outputs of ``<ModelStructure>``). The instance is freed
    and the extracted folder deleted. States are named without the ``state.`` prefix.
    """
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Model

    md = read_model_description(str(path))
    if md.modelExchange is None:
        raise ValueError(f"path = {str(path)!r}: the FMU has no Model Exchange interface")
    if not md.modelExchange.providesDirectionalDerivative:
        raise ValueError(f"path = {str(path)!r}: the FMU does not provide directional "
                         "derivatives (providesDirectionalDerivative)")

    def fvar(v):
        def num(a, d):
            return float(a) if a not in (None, "") else d
        return _FmuVar(v.name.removeprefix("state."), num(v.nominal, 1.0), num(v.min, -math.inf),
                       num(v.max, math.inf), v.unit or "", num(v.start, 0.0))

    in_v = [v for v in md.modelVariables if v.causality == "input"]
    par_v = [v for v in md.modelVariables if v.causality == "parameter" and v.type == "Real"]
    out_v = [u.variable for u in md.outputs]
    der_v = [u.variable for u in md.derivatives]
    st_v = [d.derivative for d in der_v]

    _S = SimpleNamespace(identifier=md.modelName, inputs=[fvar(v) for v in in_v],
                         params=[fvar(v) for v in par_v])  # enough of a spec for the checks

    u, p = _inputs_and_params(_S, currents, inputs_at, params, None, None)
    set_vr, set_val = [], []
    for vars_, vals, start in ((par_v, p, _S.params), (in_v, u, _S.inputs)):
        for v, val, s in zip(vars_, vals, start):
            if val != s.start:
                set_vr.append(v.valueReference)
                set_val.append(float(val))
    unzipdir = extract(str(path))
    fmu = None
    try:
        fmu = FMU2Model(guid=md.guid, unzipDirectory=unzipdir,
                        modelIdentifier=md.modelExchange.modelIdentifier,
                        instanceName="linearize")
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0)
        if set_vr:
            fmu.setReal(set_vr, set_val)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        fmu.enterContinuousTimeMode()
        unk = [v.valueReference for v in der_v] + [v.valueReference for v in out_v]
        nx, ny = len(der_v), len(out_v)

        def cols(knowns):
            M = np.zeros((nx + ny, len(knowns)))
            for j, v in enumerate(knowns):
                M[:, j] = fmu.getDirectionalDerivative(unk, [v.valueReference], [1.0])
            return M

        AC, BD = cols(st_v), cols(in_v)
        fmu.terminate()
    finally:
        if fmu is not None:
            fmu.freeInstance()
        shutil.rmtree(unzipdir, ignore_errors=True)
    ABCD = {"A": AC[:nx], "C": AC[nx:], "B": BD[:nx], "D": BD[nx:]}
    return _assemble(ABCD, [fvar(v) for v in st_v], _S.inputs, [v.name for v in out_v], inputs,
                     outputs, modal, remove_invariants, return_invariants, md.modelName)
