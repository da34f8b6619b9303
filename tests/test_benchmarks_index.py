"""benchmarks/README.md, the index: it names every script and RESULTS file, and its commands parse.

A command is checked by the script's own argparse, not run: the script is executed up to its
``parse_args`` call, which is replaced by one that parses and exits 0 (an unknown option or a
refused choice exits 2, as it would for a user).
"""

from __future__ import annotations

import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BENCH = ROOT / "benchmarks"
INDEX = BENCH / "README.md"

#: run a benchmark script up to its argument parsing; "PARSED" once parsed
PARSE_ONLY = """
import argparse, runpy, sys
def parse_args(self, args=None, namespace=None):
    _orig(self, args, namespace)
    print("PARSED")
    raise SystemExit(0)
_orig = argparse.ArgumentParser.parse_args
argparse.ArgumentParser.parse_args = parse_args
script = sys.argv[1]
sys.argv = sys.argv[1:]
sys.path.insert(0, str(__import__("pathlib").Path(script).resolve().parent))
runpy.run_path(script, run_name="__main__")
"""


def index_commands() -> list[str]:
    """Every ``python benchmarks/...`` command of the index (code spans and code blocks)."""
    text = INDEX.read_text()
    spans = re.findall(r"`(python benchmarks/[^`]+)`", text)
    blocks = re.findall(r"^ {4}(python benchmarks/\S.*)$", text, flags=re.M)
    return sorted(set(spans + blocks))


def test_index_names_every_script_and_results_file():
    text = INDEX.read_text()
    files = sorted(p.name for p in BENCH.iterdir()
                   if p.suffix in (".py", ".c") or p.name.startswith("RESULTS"))
    missing = [name for name in files if f"`{name}`" not in text and f"`{name}:" not in text]
    assert not missing, f"benchmarks/README.md does not name {missing}"


def test_index_names_no_missing_file():
    text = INDEX.read_text()
    named = set(re.findall(r"`([A-Za-z_]+\.(?:py|c)|RESULTS[A-Za-z_]*\.md)", text))
    absent = sorted(n for n in named if not (BENCH / n).exists() and not (ROOT / n).exists())
    assert not absent, f"benchmarks/README.md names files that do not exist: {absent}"


@pytest.mark.parametrize("command", index_commands())
def test_index_command_parses(command):
    argv = shlex.split(command)
    assert argv[0] == "python" and (ROOT / argv[1]).is_file(), command
    r = subprocess.run([sys.executable, "-c", PARSE_ONLY, *argv[1:]], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "PARSED" in r.stdout, (command, r.stderr[-2000:])
