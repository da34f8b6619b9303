"""Build and run the FMI call-sequence fuzzer (``fmi_fuzz.c``) against one built FMU.

Used by ``tests/test_fmi_fuzz.py`` and ``benchmarks/reliability_fuzz.py``. The fuzzer is linked
directly with the FMU's C sources (``<work_dir>/sources/*.c``: the generated code and
``c_src/``), compiled with AddressSanitizer + UndefinedBehaviorSanitizer, or, for valgrind,
with the FMU's own object files as its build made them.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

HERE = Path(__file__).resolve().parent
FUZZ_C = HERE / "fmi_fuzz.c"
CC = os.environ.get("CC", "gcc")
SANITIZE = ["-fsanitize=address,undefined,float-cast-overflow", "-fno-sanitize-recover=all",
            "-fno-omit-frame-pointer"]
BASE = ["-std=c99", "-g", "-O1"]
# a sanitizer report ends the run with this status, a finding of the oracle with 1
SAN_ENV = {
    "ASAN_OPTIONS": "detect_leaks=1:halt_on_error=1:exitcode=23:abort_on_error=0",
    "UBSAN_OPTIONS": "print_stacktrace=1:halt_on_error=1:exitcode=24",
}
VALGRIND = ["valgrind", "--tool=memcheck", "--leak-check=full",
            "--errors-for-leak-kinds=definite,indirect,possible", "--error-exitcode=9", "-q"]


def require(tool: str) -> str:
    """Path of ``tool``; a missing tool is an error (the reliability tests never skip)."""
    path = shutil.which(tool)
    if path is None:
        raise RuntimeError(f"{tool} not found on PATH: the FMI fuzz / memory tests need it "
                           f"(install it, e.g. apt-get install {tool})")
    return path


def _run(cmd, cwd=None):
    proc = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"command failed ({proc.returncode}): {' '.join(map(str, cmd))}\n"
                           f"{proc.stderr[-4000:]}")
    return proc


def build_sanitized(results, out_dir: Path, jobs: int = 2) -> dict:
    """``fmi_fuzz`` linked with each FMU of ``results`` (BuildResults), ASan + UBSan.

    The generic ``c_src`` files are the same in every FMU: compiled once, from the first
    FMU's sources. Returns ``{identifier: executable}``."""
    require(CC)
    out_dir = Path(out_dir)
    srcs = {r.identifier: Path(r.work_dir) / "sources" for r in results}
    first = srcs[results[0].identifier]
    common = out_dir / "obj_common"
    common.mkdir(parents=True, exist_ok=True)
    tasks, objs = [], {}
    for c in sorted(first.glob("*.c")):
        if c.stem.startswith(results[0].identifier + "_"):
            continue
        tasks.append([CC, *BASE, *SANITIZE, "-w", "-I", str(first), "-c", str(c), "-o",
                      str(common / (c.stem + ".o"))])
    tasks.append([CC, *BASE, *SANITIZE, "-Wall", "-Wextra", "-Werror", "-I", str(first), "-c",
                  str(FUZZ_C), "-o", str(common / "fmi_fuzz.o")])
    for ident, src in srcs.items():
        own = out_dir / f"obj_{ident}"
        own.mkdir(parents=True, exist_ok=True)
        objs[ident] = []
        for name in (f"{ident}_casadi.c", f"{ident}_casadi_hot.c", f"{ident}_model.c"):
            o = own / (Path(name).stem + ".o")
            tasks.append([CC, *BASE, *SANITIZE, "-w", "-I", str(src), "-c", str(src / name),
                          "-o", str(o)])
            objs[ident].append(o)
    tasks.sort(key=lambda t: -Path(t[-3]).stat().st_size)  # the long generated files first
    with ThreadPoolExecutor(max_workers=jobs) as pool:
        list(pool.map(_run, tasks))
    exes = {}
    for ident in srcs:
        exe = out_dir / f"fmi_fuzz_{ident}_asan"
        _run([CC, *SANITIZE, *map(str, objs[ident]), *sorted(map(str, common.glob("*.o"))),
              "-lm", "-o", str(exe)])
        exes[ident] = exe
    return exes


def build_plain(result, out_dir: Path) -> Path:
    """``fmi_fuzz`` linked with the FMU's own object files (as built, -O2), for valgrind."""
    require(CC)
    work = Path(result.work_dir)
    src = work / "sources"
    objs = [work / f"{result.identifier}_casadi.o", work / f"{result.identifier}_casadi_hot.o",
            work / f"{result.identifier}_model.o"]
    objs += sorted((work.parent / "_common").glob("*.o"))
    missing = [o for o in objs if not o.exists()]
    if missing:
        raise RuntimeError(f"object files of the FMU build not found: {missing}")
    exe = Path(out_dir) / f"fmi_fuzz_{result.identifier}_plain"
    _run([CC, *BASE, "-Wall", "-Wextra", "-Werror", "-I", str(src), str(FUZZ_C),
          *map(str, objs), "-lm", "-o", str(exe)])
    return exe


SUMMARY = re.compile(r"^fmu=(\S+) (.*)$", re.M)


def parse(stdout: str) -> dict:
    """The summary line of one run: ``{"fmu": id, "calls": n, ...}``."""
    m = SUMMARY.search(stdout)
    if not m:
        raise RuntimeError(f"no summary line in the fuzzer's output:\n{stdout[-2000:]}")
    out: dict = {"fmu": m.group(1)}
    for kv in m.group(2).split():
        k, v = kv.split("=", 1)
        out[k] = int(v)
    per = re.search(r"^calls per function: (.*)$", stdout, re.M)
    if per:
        out["per_function"] = {k: int(v) for k, v in
                               (kv.split("=") for kv in per.group(1).split())}
    return out


def run(exe: Path, *, seed: int, sequences: int, nz: int = 0, max_calls: int = 200,
        valgrind: bool = False, timeout: float = 600.0) -> dict:
    """Run the fuzzer; returns the parsed summary plus ``returncode`` and ``stderr``."""
    cmd = [str(exe), "--seed", str(seed), "--sequences", str(sequences), "--nz", str(nz),
           "--max-calls", str(max_calls)]
    env = dict(os.environ)
    if valgrind:
        cmd = [require("valgrind"), *VALGRIND[1:], *cmd]
    else:
        env.update(SAN_ENV)
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)
    res = {"returncode": proc.returncode, "stderr": proc.stderr, "stdout": proc.stdout}
    try:
        res.update(parse(proc.stdout))
    except RuntimeError:
        res["findings"] = -1  # no summary: crashed or stopped by a sanitizer
    return res


def event_indicators(fmu_path) -> int:
    """numberOfEventIndicators of the FMU's modelDescription.xml."""
    from fmpy import read_model_description

    return int(read_model_description(str(fmu_path)).numberOfEventIndicators or 0)
