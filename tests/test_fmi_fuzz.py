"""FMI 2.0 call-sequence fuzzing under AddressSanitizer + UndefinedBehaviorSanitizer and
valgrind, and the regressions of what the fuzzer found.

The fuzzer (``tests/fuzz/fmi_fuzz.c``) checks every return status against a model of the FMI
2.0 state machine; see its header. gcc with its sanitizer runtimes and valgrind are required:
a missing tool fails these tests, it does not skip them.
"""

from __future__ import annotations

import ctypes
import math
import subprocess
import sys
from pathlib import Path

import fmu_models as M
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent / "fuzz"))
import harness as H  # noqa: E402

from h2plant.fmu.sim import FmuInstance, parse_solver_stats  # noqa: E402

# three fixtures with different shapes: inputs with ranges and a Newton initialisation
# (quarter car), no inputs and no reference values (Robertson), discarded steps (blow-up)
FUZZED = {"quarter_car": 1200, "robertson": 600, "blowup": 600}  # sequences per FMU
SEED = 20261216


@pytest.fixture(scope="module")
def fmus():
    return M.built_fmus()


@pytest.fixture(scope="module")
def sanitized(fmus, tmp_path_factory):
    out = tmp_path_factory.mktemp("fuzz")
    exes = H.build_sanitized([fmus[k] for k in FUZZED], out)
    return {k: exes[fmus[k].identifier] for k in FUZZED}


def test_sanitizers_are_active(tmp_path):
    """The toolchain really instruments: a heap overflow, a leak and an overflowing
    float-to-integer cast are each caught (otherwise 'zero findings' would mean nothing)."""
    H.require(H.CC)
    src = tmp_path / "canary.c"
    src.write_text(
        "#include <stdlib.h>\n#include <string.h>\n"
        "int main(int argc, char **argv) {\n"
        "  char *p = malloc(8); volatile double big = 1e300;\n"
        "  if (argv[1][0] == 'o') { p[strlen(argv[1])] = 1; }  /* 'overflow': p[8] */\n"
        "  if (argv[1][0] == 'l') { p = malloc(16); p[0] = 1; return p[0] - 1; }\n"
        "  if (argv[1][0] == 'c') { return (int)(long)big == 0; }\n"
        "  free(p); return 0; }\n")
    exe = tmp_path / "canary"
    subprocess.run([H.CC, *H.BASE, *H.SANITIZE, str(src), "-o", str(exe)], check=True,
                   capture_output=True)
    env = dict(__import__("os").environ, **H.SAN_ENV)
    codes = {a: subprocess.run([str(exe), a], env=env, capture_output=True).returncode
             for a in ("ok", "overflow", "leak", "cast")}
    assert codes["ok"] == 0
    assert codes["overflow"] != 0 and codes["leak"] != 0 and codes["cast"] != 0, codes


def test_fuzzed_call_sequences_under_asan_ubsan(fmus, sanitized):
    total = {"sequences": 0, "calls": 0, "findings": 0}
    for key, n in FUZZED.items():
        nz = H.event_indicators(fmus[key].fmu)
        r = H.run(sanitized[key], seed=SEED, sequences=n, nz=nz)
        print(f"{r.get('fmu', key)}: {r.get('sequences')} sequences, {r.get('calls')} calls, "
              f"{r.get('ok')} ok, {r.get('error')} refused, {r.get('discard')} discard, "
              f"{r.get('do_step_discard')} discarded steps, {r.get('null_component_calls')} "
              f"NULL-instance calls, {r.get('state_bitflips')} state bit flips "
              f"({r.get('state_bitflips_accepted')} accepted), {r.get('findings')} findings")
        assert r["returncode"] == 0 and r["findings"] == 0, r["stderr"][-6000:]
        assert r["state_bitflips"] > 1000 and r["state_bitflips_accepted"] == 0
        # the sequences reach every function and every interesting outcome
        assert all(v > 0 for k, v in r["per_function"].items()), r["per_function"]
        assert r["ok"] > 0.2 * r["calls"] and r["error"] > 0.1 * r["calls"]
        assert r["do_step_ok"] > 100 and r["instances"] > n
        for k in total:
            total[k] += r[k]
    assert total["sequences"] >= 2000 and total["calls"] >= 200_000, total


def test_blowup_sequences_reach_discarded_steps(fmus, sanitized):
    r = H.run(sanitized["blowup"], seed=SEED + 1, sequences=600,
              nz=H.event_indicators(fmus["blowup"].fmu))
    assert r["returncode"] == 0 and r["findings"] == 0, r["stderr"][-6000:]
    assert r["do_step_discard"] > 0 and r["extension_calls"] > 0  # retried after a discard


def test_fuzzed_call_sequences_under_valgrind(fmus, tmp_path):
    H.require("valgrind")
    exe = H.build_plain(fmus["quarter_car"], tmp_path)
    r = H.run(exe, seed=SEED + 2, sequences=60, valgrind=True,
              nz=H.event_indicators(fmus["quarter_car"].fmu), timeout=600)
    print(f"valgrind: {r.get('sequences')} sequences, {r.get('calls')} calls, "
          f"{r.get('findings')} findings, exit {r['returncode']}")
    assert r["returncode"] == 0 and r["findings"] == 0, r["stderr"][-6000:]
    assert r["calls"] > 5000


# ---- regressions of the fuzzer's findings -----------------------------------------------------

def test_instantiate_escapes_percent_of_a_bad_guid_in_its_message(fmus):
    """fmi2Instantiate quoted the caller's fmuGUID into the logger's format string."""
    from fmpy.fmi2 import fmi2CallbackFunctions, fmi2CallbackLoggerTYPE

    r = fmus["quarter_car"]
    so = r.work_dir / "fmu" / "binaries" / "linux64" / f"{r.identifier}.so"
    dll = ctypes.CDLL(str(so))
    got = []

    def log(env, name, status, category, message):
        got.append(message.decode())

    cb = fmi2CallbackFunctions()
    cb.logger = fmi2CallbackLoggerTYPE(log)
    dll.fmi2Instantiate.restype = ctypes.c_void_p
    dll.fmi2Instantiate.argtypes = [ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p,
                                    ctypes.c_char_p, ctypes.c_void_p, ctypes.c_int, ctypes.c_int]
    c = dll.fmi2Instantiate(b"x", 1, b"%s%n{bad}", b"", ctypes.addressof(cb), 0, 0)
    assert c is None
    assert len(got) == 1 and "fmuGUID = %%s%%n{bad}" in got[0], got


@pytest.mark.parametrize("fixed_step, ok", [
    (1e-3, True),     # 10 substeps
    (1e-5, True),     # 1000 substeps
    (1e-9, False),    # 1e7 substeps: refused before it starts (it ran for minutes)
    (5e-324, False),  # the substep count overflowed a long (undefined behaviour)
])
def test_dostep_refuses_more_fixed_substeps_than_the_limit(fmus, fixed_step, ok):
    inst = FmuInstance(fmus["oscillator"].fmu)
    inst.initialize(values={"fixed_step": fixed_step})
    if ok:
        inst.fmu.doStep(0.0, 0.01)
    else:
        msg = M.refused(inst, inst.fmu.doStep, 0.0, 0.01)
        assert "substeps of fixed_step" in msg and "expected at most 1000000" in msg
    assert math.isfinite(inst.get(["q_out"])[0])  # refused or not, the instance is usable
    inst.free()


def test_dostep_refuses_a_step_past_the_largest_time(fmus):
    inst = FmuInstance(fmus["oscillator"].fmu)
    inst.initialize(start_time=1e308)
    msg = M.refused(inst, inst.fmu.doStep, 1e308, 1e308)
    assert "ends past the largest time" in msg
    inst.free()


def test_a_state_with_its_guid_padding_corrupted_is_refused(fmus):
    inst = FmuInstance(fmus["oscillator"].fmu)
    inst.initialize()
    st = inst.fmu.getFMUstate()
    data = bytearray(inst.fmu.serializeFMUstate(st))
    inst.fmu.freeFMUstate(inst.fmu.deSerializeFMUstate(bytes(data)))  # intact: accepted
    data[8 + 4 + 4 + 60] ^= 1  # a byte of the GUID field after the GUID's terminator
    msg = M.refused(inst, inst.fmu.deSerializeFMUstate, bytes(data))
    assert "GUID field padding" in msg
    data[8 + 4 + 4 + 60] ^= 1
    data[8 + 4 + 4 + 64 + 20] ^= 4  # the reserved header word
    msg = M.refused(inst, inst.fmu.deSerializeFMUstate, bytes(data))
    assert "reserved=4" in msg
    inst.fmu.freeFMUstate(st)
    inst.free()


def test_a_tiny_communication_step_does_not_leave_the_solver_stuck(fmus):
    """Found by the fuzzer: the step-size memory kept the size of a step cut short to end on
    the communication point, so after a 1e-300 s step every later step was discarded ("step
    size 6e-300 s below the minimum"). Now the next steps are those of a run without it."""
    def run(tiny):
        inst = FmuInstance(fmus["oscillator"].fmu)
        inst.fmu.setDebugLogging(True, ["logSolver"])
        inst.initialize()
        t = 0.0
        if tiny:
            inst.fmu.doStep(0.0, 1e-300)
            t = 1e-300
        for k in range(20):
            inst.fmu.doStep(t, 1e-3)
            t = (k + 1) * 1e-3
        y = inst.get(inst.states)
        inst.fmu.terminate()
        stats = parse_solver_stats(inst.log)
        inst.free()
        return y, stats

    (y0, s0), (y1, s1) = run(False), run(True)
    for a, b in zip(y1, y0):
        assert a == pytest.approx(b, rel=1e-6, abs=1e-9)
    assert s1["steps"] <= s0["steps"] + 2, (s0, s1)


def test_a_failed_initialisation_leaves_no_state_that_cannot_be_restored(built_fmus):
    """Found by fuzzing H2Poster: a 1 m post drop with -20 kN on the opposite corner gave a
    non-finite equilibrium; the failed initialisation left -inf in the states, so the FMU
    state saved next could not be loaded back by any instance."""
    inst = FmuInstance(built_fmus["H2Poster"])
    inst.fmu.setupExperiment(startTime=0.0)
    inst.set({"z_road_fr": -1.0, "F_act_rr": -20000.0})
    inst.fmu.enterInitializationMode()
    msg = M.refused(inst, inst.fmu.getReal, inst.vr(inst.states[:1]))
    assert "initialisation gave" in msg or "equilibrium" in msg
    st = inst.fmu.getFMUstate()
    inst.fmu.setFMUstate(st)  # refused before: "holds a non-finite value"
    inst.fmu.freeFMUstate(st)
    inst.set({"z_road_fr": 0.0, "F_act_rr": 0.0})  # and the instance still initialises
    inst.fmu.exitInitializationMode()
    assert all(math.isfinite(v) for v in inst.get(inst.states))
    inst.free()
