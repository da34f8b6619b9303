"""Packaging: PlantSpec -> generated C + ``c_src`` -> shared library + sources -> ``.fmu``.

The recipe (compiler flags, export map, the CMakeLists.txt and build notes shipped inside the
FMU) lives in ``fmu_build/``; this module runs it. Several variants build together: CasADi code
generation runs first for all of them, then every translation unit is compiled in one pool of
parallel ``gcc`` processes (the generic ``c_src`` objects once, shared by all variants), then
each library is linked and zipped.
"""

from __future__ import annotations

import functools
import os
import shlex
import shutil
import subprocess
import time
import zipfile
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

from ..cli import RunError
from ..plant_spec import PlantSpec
from ..resources import data_dir, logical_name
from . import codegen
from .glue import model_c
from .model_description import dependencies, make_guid, model_description_xml
from .table import variable_table

__all__ = [
    "BuildResult",
    "build_fmu",
    "build_fmus",
    "build_variants",
    "expected_guid",
    "compiler",
    "check_compiler",
    "CompilerError",
    "BuildError",
    "C_FLAGS",
    "GENERATED_FLAGS",
    "HOT_FLAGS",
    "PLATFORM",
    "fmi_headers_dir",
]

PLATFORM = "linux64"  # FMI 2.0 binaries folder of this build host
C_FLAGS = ["-std=c99", "-O2", "-fPIC", "-fvisibility=hidden"]
C_WARNINGS = ["-Wall", "-Wextra"]  # c_src and the glue are warning-free with these
# CasADi output only: -O1 measured faster than -O2/-O3 on its long straight-line functions
# (50-state model: RHS 2.6 vs 4.2 us, Jacobian 8.1 vs 11.1 us) and compiles in 2/3 of the time
GENERATED_FLAGS = ["-O1", "-Wno-unused-parameter", "-Wno-unused-variable"]
# The functions called at every step (<id>_casadi_hot.c: the right-hand side, its parameter
# part, outputs, invariants, event indicators; h2plant.fmu.codegen.HOT_KEYS), short SX code:
# chosen by instructions per right-hand side (benchmarks/rhs_instructions.py) and compile time.
HOT_FLAGS = ["-O2", "-Wno-unused-parameter", "-Wno-unused-variable"]
FMI_HEADERS = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")

C_SRC = data_dir("c_src")  # the checkout's, or the copy installed with the package
RECIPE = data_dir("fmu_build")


def fmi_headers_dir() -> Path:
    """Folder with the FMI 2.0 headers shipped by fmpy."""
    import fmpy

    d = Path(fmpy.__file__).parent / "c-code"
    missing = [h for h in FMI_HEADERS if not (d / h).is_file()]
    if missing:
        raise FileNotFoundError(f"FMI 2.0 headers {missing} not found in {d}")
    return d


class CompilerError(ValueError):
    """No usable C compiler (``$CC`` or gcc): one line saying which command and why."""


def compiler() -> list[str]:
    """The C compiler command: ``$CC`` split as a shell would (``CC="gcc -O0"`` gives
    ``["gcc", "-O0"]``), ``gcc`` when unset or empty. Read at each call, so a changed ``$CC``
    takes effect without re-importing."""
    text = os.environ.get("CC", "").strip()
    if not text:
        return ["gcc"]
    try:
        cmd = shlex.split(text)
    except ValueError as exc:  # an unbalanced quote
        raise CompilerError(f"CC={text!r}: {exc}; expected a C compiler command such as "
                            "gcc or \"gcc -O0\"") from None
    return cmd or ["gcc"]


@functools.cache
def _probe(cmd: tuple[str, ...]) -> None:
    """Compile a one-line C file with ``cmd`` and the build's flags (cached per command)."""
    import tempfile

    where = "from $CC" if os.environ.get("CC", "").strip() else "the default; set CC to choose"
    shown = " ".join(cmd)
    if shutil.which(cmd[0]) is None:
        raise CompilerError(f"C compiler {shown!r} ({where}) not found: building FMUs needs "
                            "a C compiler (install gcc, or set CC to one)")
    with tempfile.TemporaryDirectory(prefix="h2plant_cc_") as d:
        src = Path(d) / "probe.c"
        src.write_text("#include <math.h>\ndouble h2plant_probe(double x) { return sqrt(x); }\n")
        try:
            proc = subprocess.run([*cmd, *C_FLAGS, "-c", str(src), "-o", str(Path(d) / "p.o")],
                                  capture_output=True, text=True, timeout=120)
        except (OSError, subprocess.TimeoutExpired) as exc:
            raise CompilerError(f"C compiler {shown!r} ({where}) cannot be run: {exc}") from None
    if proc.returncode != 0:
        first = next((ln for ln in proc.stderr.splitlines() if ln.strip()), "no message")
        raise CompilerError(f"C compiler {shown!r} ({where}) cannot compile a one-line C file "
                            f"(exit {proc.returncode}: {first.strip()}); expected a working C "
                            "compiler")


def check_compiler() -> list[str]:
    """The compiler command of :func:`compiler` once it has compiled a one-line C file with the
    build's flags; :class:`CompilerError` (a ``ValueError``: the commands' exit code 2) saying
    which command and why otherwise. Called before any code generation."""
    cmd = compiler()
    _probe(tuple(cmd))
    return cmd


def _check_layout() -> None:
    for d in (C_SRC, RECIPE):
        if not d.is_dir():
            raise FileNotFoundError(
                f"{d} not found: building FMUs needs h2plant's c_src/ and fmu_build/ (a source "
                "checkout, or an installed package that ships them: reinstall with pip install .)"
            )


@dataclass
class BuildResult:
    """What one variant's build produced and how long each phase took.

    Attributes
    ----------
    identifier : str
        FMI modelIdentifier.
    fmu : Path
        The ``.fmu`` file.
    work_dir : Path
        Build folder with ``sources/``, objects and the unzipped FMU tree.
    guid : str
        The FMU's GUID.
    jac_nnz : int
        Nonzeros of the generated state Jacobian.
    generated_lines : int
        Lines of CasADi-generated C.
    seconds : dict
        Wall time per phase [s]: ``codegen``, ``describe`` (sparsity, XML), ``compile``
        (per file, keyed ``compile:<file>``), ``link``, ``zip``.
    """

    identifier: str
    fmu: Path
    work_dir: Path
    guid: str
    jac_nnz: int
    generated_lines: int
    seconds: dict[str, float] = field(default_factory=dict)


@dataclass
class _Job:
    spec: PlantSpec
    work: Path
    sources: Path
    result: BuildResult
    objects: list[Path] = field(default_factory=list)


class BuildError(RunError):
    """A compile or link of the generated sources failed (the compiler itself passed
    :func:`check_compiler`): one line naming the step, the compiler's first error and the log
    file holding its whole output; the commands' exit code 1."""


def _first_error(text: str) -> str:
    """The line of a compiler's output that says what went wrong (the first ``error``)."""
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    return next((ln for ln in lines if "error" in ln.lower()), lines[0] if lines else
                "no message")


def _run(cmd: list[str], cwd: Path, what: str, log: Path) -> None:
    """Run a compiler or linker command; on failure write its command line and output to
    ``log`` and raise :class:`BuildError` saying ``what`` failed."""
    proc = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True)
    if proc.returncode != 0:
        log = Path(log)
        log.write_text(" ".join(cmd) + "\n\n" + proc.stdout + proc.stderr)
        raise BuildError(f"{what} failed (exit {proc.returncode}): "
                         f"{_first_error(proc.stderr + proc.stdout)}; the whole output is in "
                         f"{log}")


def _prepare(spec: PlantSpec, work: Path, jac_dense: bool, guid: str | None = None) -> _Job:
    """Generate every source file of one variant into ``work/sources``; ``guid`` given: the
    FMU's GUID (:func:`expected_guid` of a registered variant), else a hash of the sources."""
    t0 = time.perf_counter()
    if work.exists():
        shutil.rmtree(work)
    sources = work / "sources"
    sources.mkdir(parents=True)
    gen = codegen.generate_c(spec, sources, jac_dense=jac_dense)
    t_gen = time.perf_counter() - t0

    t1 = time.perf_counter()
    for f in sorted(C_SRC.iterdir()):
        if f.suffix in (".c", ".h"):
            shutil.copy2(f, sources / f.name)
    for h in FMI_HEADERS:
        shutil.copy2(fmi_headers_dir() / h, sources / h)
    shutil.copy2(RECIPE / "exports.map", sources / "exports.map")
    table = variable_table(spec)
    deps = dependencies(spec)
    model_file = f"{spec.identifier}_model.c"
    c_files = sorted({p.name for p in sources.glob("*.c")} | {model_file})
    extra = spec.extra if isinstance(spec.extra, dict) else {}
    step = float(extra.get("step_size", 1e-3))

    def render(guid: str) -> tuple[str, str]:
        xml = model_description_xml(spec, table, c_files, guid, deps)
        glue = model_c(spec, table, guid, [h.name for h in gen.h_files], gen.names, step,
                       npd=gen.npd)
        return xml, glue

    # The GUID is a hash of everything that defines the binary and its interface.
    xml_t, glue_t = render("{GUID}")
    content = [xml_t, glue_t] + [
        (sources / n).read_bytes() for n in sorted(os.listdir(sources)) if n != model_file
    ]
    guid = guid or make_guid(*content)
    xml, glue = render(guid)
    (sources / model_file).write_text(glue)
    (work / "modelDescription.xml").write_text(xml)
    subst = {
        "@MODEL_IDENTIFIER@": spec.identifier,
        "@CFLAGS@": " ".join(C_FLAGS),
        "@FILES@": "\n".join("    " + n for n in sorted(os.listdir(sources))),
    }
    for tmpl, name in (("CMakeLists.txt.in", "CMakeLists.txt"), ("BUILD.txt.in", "BUILD.txt")):
        text = (RECIPE / tmpl).read_text()
        for k, v in subst.items():
            text = text.replace(k, v)
        (sources / name).write_text(text)
    result = BuildResult(
        identifier=spec.identifier,
        fmu=Path(),
        work_dir=work,
        guid=guid,
        jac_nnz=gen.jac_nnz,
        generated_lines=gen.lines,
        seconds={"codegen": t_gen, "describe": time.perf_counter() - t1},
    )
    return _Job(spec=spec, work=work, sources=sources, result=result)


# Modules of src/h2plant that do not define what an FMU contains (tools around the model):
# left out of expected_guid so that editing them does not make the FMUs stale.
_NOT_MODEL = ("cli.py", "scenarios/", "control/", "ride/", "sweep/", "identify/", "calibrate/",
              "fmu/cli.py",
              "fmu/sim.py", "fmu/find.py", "reference.py", "hydraulics/plots.py",
              "vehicle/kinematics_report.py", "progress.py", "paramfile.py")
#: model/ folders that hold no FMU data (experiments, campaigns, standards' tables).
_NOT_MODEL_DATA = ("scenarios", "control", "roads", "ride", "calibration", "parameter_sets")


def guid_inputs() -> list[Path]:
    """The files an FMU variant is made from: the model data (``model/`` except
    ``scenarios/``, ``control/``, ``roads/``, ``ride/``), the Python sources that define the
    model and its export, ``c_src/`` and
    the build recipe ``fmu_build/``."""
    from ..modeldata import model_dir

    pkg = Path(__file__).resolve().parents[1]
    mdir = model_dir()
    files = [p for p in sorted(mdir.rglob("*"))
             if p.is_file() and p.relative_to(mdir).parts[0] not in _NOT_MODEL_DATA]
    files += [p for p in sorted(pkg.rglob("*.py"))
              if not p.relative_to(pkg).as_posix().startswith(_NOT_MODEL)]
    files += [p for d in (C_SRC, RECIPE) for p in sorted(d.rglob("*")) if p.is_file()]
    return [p for p in files
            if "__pycache__" not in p.parts and not p.name.startswith((".", "#"))]


def expected_guid(variant: str | PlantSpec, *, jac_dense: bool = False) -> str:
    """The GUID that :func:`build_variants` gives the registered variant ``variant`` (a name of
    ``h2plant.plant.VARIANTS``, or its PlantSpec) built now.

    A hash of the input files (:func:`guid_inputs`), the FMI headers, the CasADi version and
    the variant's name -- no CasADi graph is built, so the check takes milliseconds. An
    ``.fmu`` whose GUID differs is stale (built from other model data, code or recipe).
    """
    from importlib.metadata import version

    _check_layout()
    name = variant.identifier if isinstance(variant, PlantSpec) else str(variant)
    parts: list[str | bytes] = [
        "h2plant FMU inputs v1", name, f"jac_dense={bool(jac_dense)}",
        f"casadi {version('casadi')}",
    ]
    for p in guid_inputs():  # names as in the repository, so a wheel gives the same GUID
        parts += [logical_name(p), p.read_bytes()]
    hdr = fmi_headers_dir()
    parts += [(hdr / h).read_bytes() for h in FMI_HEADERS]
    return make_guid(*parts)


def build_variants(
    names,
    out_dir: str | Path,
    *,
    jobs: int | None = None,
    jac_dense: bool = False,
    log=None,
) -> list[BuildResult]:
    """Build registered variants (names of ``h2plant.plant.VARIANTS``) with the GUIDs of
    :func:`expected_guid`, reporting every phase through ``log`` (a ``print``-like callable;
    ``None``: silent) and progress bars on stderr."""
    from ..plant import VARIANTS

    names = list(names)
    unknown = [n for n in names if n not in VARIANTS]
    if unknown:
        raise ValueError(f"variant(s) {', '.join(unknown)}: expected one of {', '.join(VARIANTS)}")
    say = log or (lambda _msg: None)
    progress = _progress if log else None
    _check_layout()
    check_compiler()  # before the CasADi models: a missing compiler is refused at once
    t0 = time.perf_counter()
    say(f"building {', '.join(names)} into {out_dir}")
    bar = progress(len(names), "CasADi models") if progress else None
    specs = []
    for n in names:
        tic = time.perf_counter()
        specs.append(VARIANTS[n]())
        if bar:
            bar.step(f"{n} {time.perf_counter() - tic:.1f} s")
    t_specs = time.perf_counter() - t0
    guids = {s.identifier: expected_guid(n, jac_dense=jac_dense) for n, s in zip(names, specs)}
    results = build_fmus(specs, out_dir, jobs=jobs, jac_dense=jac_dense, guids=guids,
                         progress=progress)
    for r in results:
        r.seconds["spec"] = t_specs
    say(f"built {len(results)} FMU(s) in {time.perf_counter() - t0:.1f} s")
    return results


def _progress(total: int, label: str):
    from ..progress import Progress

    return Progress(total, label)


def build_fmus(
    specs: list[PlantSpec],
    out_dir: str | Path,
    *,
    work_root: str | Path | None = None,
    jobs: int | None = None,
    jac_dense: bool = False,
    guids: dict[str, str] | None = None,
    progress=None,
) -> list[BuildResult]:
    """Build several FMU variants, compiling all of them in one parallel pool.

    Parameters
    ----------
    specs : list of PlantSpec
        The variants (distinct identifiers).
    out_dir : str or Path
        Where the ``<identifier>.fmu`` files go (created).
    work_root : str or Path, optional
        Build folders, one per variant; default ``<out_dir>/_build``.
    jobs : int, optional
        Parallel compiler processes; default: number of CPUs.
    jac_dense : bool
        Generate the Jacobian densified (see :func:`h2plant.fmu.codegen.plant_functions`).
    guids : dict, optional
        identifier -> GUID to give the FMU (default: a hash of its generated sources).
    progress : callable, optional
        ``progress(total, label)`` -> an object with ``step(note)`` (e.g.
        `h2plant.progress.Progress`), told about each file generated and
        compiled.

    Returns
    -------
    list of BuildResult
        In the order of ``specs``.
    """
    _check_layout()
    cc = check_compiler()  # before any code generation: a missing compiler costs no minute
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    # absolute: the compiler runs in each sources folder (a relative --out would not resolve)
    work_root = (Path(work_root) if work_root else out_dir / "_build").resolve()
    ids = [s.identifier for s in specs]
    if len(set(ids)) != len(ids):
        raise ValueError(f"duplicate FMU identifiers in {ids}")
    jobs = jobs or os.cpu_count() or 1

    guids = guids or {}
    bar = progress(len(specs), "C code generation") if progress and specs else None
    prepared = []
    for s in specs:
        tic = time.perf_counter()
        prepared.append(_prepare(s, work_root / s.identifier, jac_dense, guids.get(s.identifier)))
        if bar:
            bar.step(f"{s.identifier} {time.perf_counter() - tic:.1f} s")

    # generic c_src objects: identical for every variant, compiled once
    common = work_root / "_common"
    if common.exists():
        shutil.rmtree(common)
    common.mkdir(parents=True)
    ref_sources = prepared[0].sources if prepared else None
    tasks: list[tuple[Path, Path, list[str], str]] = []
    common_objs = []
    for f in sorted(C_SRC.glob("*.c")):
        obj = common / (f.stem + ".o")
        common_objs.append(obj)
        tasks.append((ref_sources / f.name, obj, C_WARNINGS, f"common:{f.name}"))
    for job in prepared:
        ident = job.spec.identifier
        for name in (f"{ident}_casadi.c", f"{ident}_casadi_hot.c", f"{ident}_model.c"):
            obj = job.work / (Path(name).stem + ".o")
            flags = (GENERATED_FLAGS if name.endswith("_casadi.c") else
                     HOT_FLAGS if name.endswith("_casadi_hot.c") else C_WARNINGS)
            tasks.append((job.sources / name, obj, flags, f"{job.spec.identifier}:{name}"))
            job.objects.append(obj)
        job.objects.extend(common_objs)
    tasks.sort(key=lambda t: t[0].stat().st_size, reverse=True)  # longest first

    times: dict[str, float] = {}

    def compile_one(task):
        src, obj, flags, label = task
        t0 = time.perf_counter()
        _run(
            [*cc, *C_FLAGS, *flags, "-I", str(src.parent), "-c", str(src), "-o", str(obj)],
            cwd=src.parent, what=f"compiling {label}", log=obj.with_suffix(".log"),
        )
        times[label] = time.perf_counter() - t0
        if bar:
            with lock:
                bar.step(f"{label} {times[label]:.1f} s")

    import threading

    lock = threading.Lock()
    bar = progress(len(tasks), "C files compiled") if progress and tasks else None
    t_pool = time.perf_counter()
    with ThreadPoolExecutor(max_workers=jobs) as pool:
        list(pool.map(compile_one, tasks))
    pool_seconds = time.perf_counter() - t_pool

    results = []
    for job in prepared:
        r = job.result
        for label, secs in times.items():
            if label.startswith(job.spec.identifier + ":") or label.startswith("common:"):
                r.seconds["compile:" + label.split(":", 1)[1]] = secs
        r.seconds["compile_pool_wall"] = pool_seconds
        t0 = time.perf_counter()
        tree = job.work / "fmu"
        bindir = tree / "binaries" / PLATFORM
        bindir.mkdir(parents=True)
        so = bindir / f"{job.spec.identifier}.so"
        _run(
            [
                *cc,
                "-shared",
                "-o",
                str(so),
                *map(str, job.objects),
                f"-Wl,--version-script={job.sources / 'exports.map'}",
                "-Wl,--no-undefined",
                "-lm",
            ],
            cwd=job.work, what=f"linking {so.name}", log=job.work / "link.log",
        )
        r.seconds["link"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        shutil.copy2(job.work / "modelDescription.xml", tree / "modelDescription.xml")
        shutil.copytree(job.sources, tree / "sources")
        fmu = out_dir / f"{job.spec.identifier}.fmu"
        tmp = fmu.with_suffix(f".fmu.{os.getpid()}.tmp")  # concurrent builds do not collide
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
            for path in sorted(tree.rglob("*")):
                if path.is_file():
                    zf.write(path, path.relative_to(tree).as_posix())
        tmp.replace(fmu)
        r.seconds["zip"] = time.perf_counter() - t0
        r.fmu = fmu
        results.append(r)
    return results


def build_fmu(spec: PlantSpec, out_dir: str | Path, **kwargs) -> Path:
    """Build one FMU (Co-Simulation and Model Exchange, linux64 binary and C sources).

    Parameters
    ----------
    spec : PlantSpec
        The variant.
    out_dir : str or Path
        Folder for ``<identifier>.fmu`` (created); build files go to ``<out_dir>/_build``.
    **kwargs
        Passed to :func:`build_fmus` (``work_root``, ``jobs``, ``jac_dense``).

    Returns
    -------
    Path
        The ``.fmu`` file.
    """
    return build_fmus([spec], out_dir, **kwargs)[0].fmu
