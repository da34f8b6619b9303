"""Compile a CasADi Function to C once and load it back, for fast numerics in Python.

Evaluating a large MX graph through CasADi's virtual machine from Python costs 0.1-0.4 ms per
call, most of it interpretation; the same function compiled costs a few microseconds. Tests,
reference solutions and scripts that integrate the model many thousands of times use
:func:`compiled`, which generates C for the function and its Jacobian (named ``jac_<name>`` so
CasADi's integrators and ``Function.jacobian`` find it), compiles it with the system C compiler
into a cache folder keyed by a hash of the generated code, and returns a ``casadi.external``.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import casadi as ca

from .modeldata import checkout_root

DEFAULT_FLAGS = ("-O1", "-fPIC", "-shared")  # -O1: fast to compile, within 20 % of -O2 here


def cache_dir() -> Path:
    """``$H2PLANT_CACHE`` or ``build/cache`` of this checkout (created on demand)."""
    env = os.environ.get("H2PLANT_CACHE")
    if env:
        path = Path(env)
    else:
        root = checkout_root()
        path = (root / "build" / "cache") if root else Path(tempfile.gettempdir()) / "h2plant-cache"
    path.mkdir(parents=True, exist_ok=True)
    return path


def compiled(f: ca.Function, jacobian: bool = True, flags=DEFAULT_FLAGS,
             hessian: bool = False) -> ca.Function:
    """``f`` compiled to a shared library (cached), with its Jacobian if ``jacobian``.

    Parameters
    ----------
    f : casadi.Function with numeric-only evaluation in mind (no free symbols).
    jacobian : also generate ``jac_<name>`` (full Jacobian of all outputs w.r.t. all inputs).
    flags : C compiler flags.
    hessian : also generate ``jac_jac_<name>`` (the Jacobian of the Jacobian), so that an
        optimiser's second derivatives through ``f`` run compiled too (implies ``jacobian``).

    Returns
    -------
    casadi.Function, an ``external`` with the same inputs and outputs.
    """
    from .fmu.build import compiler

    cc = compiler()  # $CC split as a shell would (CC="gcc -O0"), as the FMU build does
    if shutil.which(cc[0]) is None:
        if os.environ.get("CC", "").strip() or shutil.which("cc") is None:
            raise RuntimeError(f"C compiler {' '.join(cc)!r} not found (set CC); needed to "
                               "compile the model")
        cc = ["cc"]
    name = f.name()
    with tempfile.TemporaryDirectory() as tmp:
        cg = ca.CodeGenerator(f"{name}.c", {"with_header": False})
        cg.add(f)
        if jacobian or hessian:
            jac = f.jacobian()
            cg.add(jac)
            if hessian:
                cg.add(jac.jacobian())
        code = cg.dump()
        key = hashlib.sha1((code + " ".join(flags) + ca.__version__).encode()).hexdigest()[:16]
        so = cache_dir() / f"{name}_{key}.so"
        if not so.exists():
            src = Path(tmp) / f"{name}.c"
            src.write_text(code)
            out = Path(tmp) / so.name
            proc = subprocess.run(
                [*cc, *flags, str(src), "-o", str(out), "-lm"], capture_output=True, text=True
            )
            if proc.returncode != 0:
                raise RuntimeError(f"compiling {name} failed:\n{proc.stderr[-2000:]}")
            shutil.move(str(out), str(so))  # atomic publish into the cache
    return ca.external(name, str(so))
