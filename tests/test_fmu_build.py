"""Packaging: modelDescription.xml, FMU contents, exported symbols, rebuild from sources, CLI."""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import types
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import fmpy
import fmu_models as M
import numpy as np
import pytest
from fmpy.validation import validate_fmu
from required_tools import require_tool

from h2plant.fmu.build import build_fmus
from h2plant.fmu.sim import simulate_cs
from h2plant.fmu.table import LOG_CATEGORIES, SOLVER_PARAMS


@pytest.fixture(scope="module")
def fmus():
    return M.built_fmus()


@pytest.mark.parametrize("key", list(M.ALL_SPECS))
def test_fmpy_validate_reports_no_problem(fmus, key):
    assert validate_fmu(str(fmus[key].fmu)) == []


@pytest.mark.parametrize("key", list(M.ALL_SPECS))
def test_fmpy_simulates_cs_and_me(fmus, key):
    path = str(fmus[key].fmu)
    for kind in ("CoSimulation", "ModelExchange"):
        res = fmpy.simulate_fmu(path, fmi_type=kind, stop_time=0.05, output_interval=0.01)
        assert len(res) >= 6
        for name in res.dtype.names:
            assert np.all(np.isfinite(res[name])), (kind, name)


def test_model_description_content(fmus):
    r = fmus["quarter_car"]
    with zipfile.ZipFile(r.fmu) as zf:
        names = set(zf.namelist())
        root = ET.fromstring(zf.read("modelDescription.xml"))
    ident = "TestQuarterCar"
    assert f"binaries/linux64/{ident}.so" in names
    assert f"sources/{ident}_casadi.c" in names and f"sources/{ident}_model.c" in names
    for f in ("fmi2_functions.c", "rosenbrock.c", "fmi2Functions.h", "fmi2FunctionTypes.h",
              "fmi2TypesPlatform.h", "CMakeLists.txt", "BUILD.txt", "exports.map"):
        assert f"sources/{f}" in names
    assert root.get("guid") == r.guid and root.get("numberOfEventIndicators") == "0"
    cs, me = root.find("CoSimulation"), root.find("ModelExchange")
    for iface in (cs, me):
        assert iface.get("providesDirectionalDerivative") == "true"
        assert iface.get("canGetAndSetFMUstate") == "true"
        assert iface.get("canSerializeFMUstate") == "true"
        files = [f.get("name") for f in iface.find("SourceFiles")]
        assert all(f"sources/{f}" in names for f in files)
    assert cs.get("canHandleVariableCommunicationStepSize") == "true"
    assert [c.get("name") for c in root.find("LogCategories")] == [c[0] for c in LOG_CATEGORIES]
    units = {u.get("name"): u.find("BaseUnit") for u in root.find("UnitDefinitions")}
    assert units["m/s2"].attrib == {"m": "1", "s": "-2"}
    assert units["N/m3"].attrib == {"kg": "1", "m": "-2", "s": "-2"}
    svs = root.find("ModelVariables").findall("ScalarVariable")
    by_name = {sv.get("name"): (i + 1, sv) for i, sv in enumerate(svs)}
    i_valve = by_name["I_valve"][1].find("Real")
    assert (i_valve.get("min"), i_valve.get("max")) == ("0.3", "1.6")
    for sp in SOLVER_PARAMS:
        assert by_name[sp.name][1].get("causality") == "parameter"
    assert by_name["state.z_s"][1].get("initial") == "calculated"
    # ModelStructure: Fz_tyre depends on z_u and z_road only
    outs = {u.get("index"): u.get("dependencies") for u in root.find("ModelStructure/Outputs")}
    idx = by_name["Fz_tyre"][0]
    expected = sorted([by_name["state.z_u"][0], by_name["z_road"][0]])
    assert outs[str(idx)] == " ".join(map(str, expected))


def test_only_fmi2_symbols_are_exported(fmus):
    so = fmus["oscillator"].work_dir / "fmu" / "binaries" / "linux64" / "TestOscillator.so"
    out = subprocess.run(["nm", "-D", "--defined-only", str(so)], capture_output=True,
                         text=True, check=True).stdout
    syms = [line.split()[-1] for line in out.splitlines() if line.strip()]
    assert syms and all(s.startswith("fmi2") for s in syms), syms
    # every FMI 2.0 function is exported, whatever its capability flag
    for f in ("fmi2SetRealInputDerivatives", "fmi2GetRealOutputDerivatives", "fmi2CancelStep",
              "fmi2GetStringStatus", "fmi2DeSerializeFMUstate", "fmi2GetDirectionalDerivative",
              "fmi2NewDiscreteStates", "fmi2GetNominalsOfContinuousStates"):
        assert f in syms
    assert len(syms) == 44


def test_guid_is_deterministic_and_content_dependent(fmus, tmp_path):
    again = build_fmus([M.oscillator_spec()], tmp_path / "a")[0]
    assert again.guid == fmus["oscillator"].guid
    from dataclasses import replace

    other = replace(M.oscillator_spec(), description="a different description")
    assert build_fmus([other], tmp_path / "b")[0].guid != again.guid


def _rebuild_and_compare(fmu: Path, unzip: Path, build_cmd, tmp_path: Path):
    with zipfile.ZipFile(fmu) as zf:
        zf.extractall(unzip)
    shutil.rmtree(unzip / "binaries")
    build_cmd(unzip)
    assert (unzip / "binaries" / "linux64" / "TestQuarterCar.so").is_file()
    t = np.linspace(0.0, 0.2, 21)
    u = np.column_stack([np.where(t[:-1] >= 0.05, 0.01, 0.0), np.ones(20)])
    a = simulate_cs(fmu, t, u).y
    b = simulate_cs(unzip, t, u, unzip_dir=unzip).y
    np.testing.assert_allclose(b, a, rtol=1e-9, atol=1e-12)


def test_rebuild_from_fmu_sources_with_cmake(fmus, tmp_path):
    require_tool("cmake")

    def build(unzip: Path):
        subprocess.run(["cmake", "-S", str(unzip / "sources"), "-B", str(tmp_path / "b"),
                        "-DCMAKE_BUILD_TYPE=Release"], check=True, capture_output=True)
        subprocess.run(["cmake", "--build", str(tmp_path / "b")], check=True,
                       capture_output=True)
        subprocess.run(["cmake", "--install", str(tmp_path / "b"), "--prefix", str(unzip)],
                       check=True, capture_output=True)

    _rebuild_and_compare(fmus["quarter_car"].fmu, tmp_path / "u", build, tmp_path)


def test_rebuild_from_fmu_sources_with_fmpy(fmus, tmp_path):
    require_tool("cmake")
    from fmpy.build import build_platform_binary

    def build(unzip: Path):
        build_platform_binary(str(unzip), build_dir=str(tmp_path / "fb"))

    (tmp_path / "fb").mkdir()
    _rebuild_and_compare(fmus["quarter_car"].fmu, tmp_path / "u", build, tmp_path)


def test_cli_builds_the_variants_of_h2plant_plant(monkeypatch, tmp_path, capsys):
    from h2plant.fmu import cli

    fake = types.ModuleType("h2plant.plant")
    fake.VARIANTS = {"Osc": M.oscillator_spec, "Rob": M.robertson_spec}
    monkeypatch.setitem(sys.modules, "h2plant.plant", fake)
    parser = argparse.ArgumentParser()
    cli.add_arguments(parser)
    args = parser.parse_args(["--variant", "Osc", "-o", str(tmp_path)])
    assert cli.run(args) == 0
    assert (tmp_path / "TestOscillator.fmu").is_file()
    assert "TestOscillator" in capsys.readouterr().out
    with pytest.raises(ValueError, match="unknown variant"):
        cli.run(parser.parse_args(["--variant", "Nope", "-o", str(tmp_path)]))


def test_cli_explains_a_missing_plant_module(monkeypatch):
    from h2plant.fmu import cli

    monkeypatch.setitem(sys.modules, "h2plant.plant", None)  # import raises ImportError
    parser = argparse.ArgumentParser()
    cli.add_arguments(parser)
    with pytest.raises(ValueError, match="VARIANTS"):
        cli.run(parser.parse_args([]))


def test_cli_command_is_registered():
    from h2plant.cli import COMMANDS

    assert COMMANDS["build-fmu"][0] == "h2plant.fmu.cli"


def test_generic_c_sources_compile_without_a_warning(tmp_path):
    """c_src under gcc -std=c99 -Wall -Wextra -Werror, file by file (the FMU build compiles it
    with the same warnings but does not stop at one: cosim.c once called snprintf without
    <stdio.h>, an implicit declaration that only a warning reported)."""
    gcc = require_tool("gcc")
    c_src = Path(__file__).resolve().parents[1] / "c_src"
    fmi_headers = Path(fmpy.__file__).parent / "c-code"
    sources = sorted(c_src.glob("*.c"))
    assert len(sources) >= 6
    for src in sources:
        r = subprocess.run([gcc, "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-c",
                            "-I", str(c_src), "-I", str(fmi_headers), str(src),
                            "-o", str(tmp_path / (src.stem + ".o"))],
                           capture_output=True, text=True)
        assert r.returncode == 0, f"{src.name}:\n{r.stderr[-3000:]}"


def test_cc_may_hold_flags(monkeypatch, tmp_path):
    """CC="gcc -O0" (a compiler and its flags, as make and CMake take it) builds a working FMU;
    it used to fail with "gcc -O0: No such file or directory"."""
    require_tool("gcc")
    from h2plant.fmu import build

    monkeypatch.setenv("CC", "gcc -O0")
    assert build.check_compiler() == ["gcc", "-O0"]
    r = build_fmus([M.oscillator_spec()], tmp_path)[0]
    res = fmpy.simulate_fmu(str(r.fmu), stop_time=0.05, output_interval=0.01)
    assert len(res) >= 6 and all(np.isfinite(res[n]).all() for n in res.dtype.names)
