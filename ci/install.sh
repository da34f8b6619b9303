#!/usr/bin/env bash
# Create .venv and install h2plant (editable, so model/ and c_src/ are found) with its test extra.
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m venv .venv
. .venv/bin/activate
python -m pip install --quiet --upgrade pip
python -m pip install --quiet -e ".[test]"
python -c "import casadi, fmpy, numpy, scipy, control, matplotlib; print('casadi', casadi.__version__, 'fmpy', fmpy.__version__)"
