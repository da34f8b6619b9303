"""A non-editable install works: build the wheel, install it into a fresh virtual environment,
and run the commands from a folder that is not the checkout.

No network: the wheel is built without build isolation (setuptools and wheel from the test
extra) and installed with ``--no-deps``; the new environment sees the dependencies already
installed for this interpreter through a ``.pth`` line, but not this checkout's sources (the
editable finder of the running environment is not processed there), so every import, model file,
C source and build template must come from the wheel.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import venv
import zipfile
from pathlib import Path

import pytest

from h2plant.resources import DATA_FOLDERS, checkout_root

ROOT = checkout_root()
pytestmark = pytest.mark.skipif(ROOT is None, reason="needs the source checkout to build from")


def _clean_env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items()
           if k not in ("PYTHONPATH", "H2PLANT_MODEL_DIR", "PYTHONHOME")}
    env["MPLBACKEND"] = "Agg"
    return env


#: What the wheel is built from (copied, so that the build leaves nothing in the checkout and no
#: stale build/lib file of an earlier build can slip into the wheel).
SDIST_FILES = ("pyproject.toml", "setup.py", "README.md", "LICENSE", "src", *DATA_FOLDERS)


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    src = tmp_path_factory.mktemp("tree")
    skip = shutil.ignore_patterns("__pycache__", "*.egg-info", "*.pyc")
    for name in SDIST_FILES:
        path = ROOT / name
        if path.is_dir():
            shutil.copytree(path, src / name, ignore=skip)
        else:
            shutil.copy2(path, src / name)
    out = tmp_path_factory.mktemp("wheel")
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", str(src), "--no-deps",
                        "--no-build-isolation", "-q", "-w", str(out)],
                       capture_output=True, text=True, env=_clean_env())
    assert r.returncode == 0, r.stdout + r.stderr
    (whl,) = out.glob("h2plant-*.whl")
    return whl


def test_wheel_ships_the_data_folders_and_py_typed(wheel):
    with zipfile.ZipFile(wheel) as zf:
        names = set(zf.namelist())
    assert "h2plant/py.typed" in names and "h2plant/resources.py" in names
    tracked = subprocess.run(["git", "ls-files", *DATA_FOLDERS], cwd=ROOT, capture_output=True,
                             text=True, check=True).stdout.split()
    if not tracked:  # not a git checkout: every file of the folders
        tracked = [p.relative_to(ROOT).as_posix() for d in DATA_FOLDERS
                   for p in (ROOT / d).rglob("*") if p.is_file() and "__pycache__" not in p.parts]
    missing = [f for f in tracked if f"h2plant/_data/{f}" not in names]
    assert not missing, f"not in the wheel: {missing}"


def test_installed_wheel_builds_an_fmu_and_runs_from_any_folder(wheel, tmp_path):
    env_dir = tmp_path / "venv"
    venv.EnvBuilder(with_pip=False).create(env_dir)
    py = env_dir / "bin" / "python"
    site = Path(subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_path("
                                "'purelib'))"], capture_output=True, text=True,
                               check=True).stdout.strip())
    # the dependencies already installed here (casadi, fmpy, ...), not h2plant's sources
    (site / "_h2plant_deps.pth").write_text(sysconfig.get_path("purelib") + "\n")
    r = subprocess.run([sys.executable, "-m", "pip", "--python", str(py), "install", "-q",
                        "--no-deps", "--no-index", str(wheel)], capture_output=True, text=True,
                       env=_clean_env())
    assert r.returncode == 0, r.stdout + r.stderr
    work = tmp_path / "elsewhere"
    work.mkdir()
    env = _clean_env()

    def run(*args, timeout=600):
        r = subprocess.run([str(env_dir / "bin" / "h2plant"), *args], cwd=work, env=env,
                           capture_output=True, text=True, timeout=timeout)
        assert r.returncode == 0, f"h2plant {' '.join(args)}:\n{r.stdout}\n{r.stderr}"
        return r.stdout

    where = subprocess.run([str(py), "-c", "import h2plant.resources as r, h2plant; "
                            "print(h2plant.__file__); print(r.checkout_root()); "
                            "print(r.data_dir('model'))"],
                           cwd=work, env=env, capture_output=True, text=True, check=True)
    pkg_file, root, model = where.stdout.split()
    assert Path(pkg_file).is_relative_to(env_dir), "h2plant must come from the wheel"
    assert root == "None" and Path(model).is_relative_to(env_dir)

    run("build-fmu", "--variant", "H2Poster", "-o", "fmu", "-j", "2")
    fmu = work / "fmu" / "H2Poster.fmu"
    assert fmu.is_file()
    # the same sources give the same GUID as in the checkout
    from h2plant.fmu.build import expected_guid
    from h2plant.fmu.sim import FmuInstance

    with zipfile.ZipFile(fmu) as zf:
        assert f'guid="{expected_guid("H2Poster")}"' in zf.read("modelDescription.xml").decode()
    inst = FmuInstance(fmu)
    inst.initialize()
    inst.fmu.doStep(0.0, 0.01)
    inst.free()

    run("kinematics", "-o", "kin", "--points", "9")
    assert (work / "kin" / "kinematics.png").is_file()
    run("plot-valves", "-o", "valves", "--points", "5", "--dpi", "20")
    assert (work / "valves" / "force_velocity.png").is_file()
    run("scenario", "wrap_20Hz", "--case", "H2_1.0A", "--fmu-dir", "fmu", "-o", "res", "-j", "1")
    assert (work / "res" / "wrap_20Hz" / "H2_1.0A.csv").is_file()
    assert "--update-docs" in run("paper", "--help")  # the whole paper run is CI's, not here
