#!/usr/bin/env bash
# Create .venv and install h2plant (editable, so edits to model/, c_src/ and src/ take effect) with
# its test extra. First make sure the external tools the tests need are there: a C compiler (gcc,
# or $CC), cmake (FMU rebuild-from-sources tests) and valgrind (memcheck test). Missing ones are
# installed with apt-get when running as root on a Debian/Ubuntu machine; otherwise this script
# stops and says what to install, so that no test quietly loses its tool (under CI=true the tests
# fail, not skip, without them).
set -euo pipefail
cd "$(dirname "$0")/.."

CC_CMD="${CC:-gcc}"
missing=()
command -v "$CC_CMD" >/dev/null 2>&1 || missing+=("$CC_CMD")
command -v cmake >/dev/null 2>&1 || missing+=(cmake)
command -v valgrind >/dev/null 2>&1 || missing+=(valgrind)
if ((${#missing[@]})); then
    pkgs=()
    for tool in "${missing[@]}"; do
        case "$tool" in
            cmake) pkgs+=(cmake) ;;
            valgrind) pkgs+=(valgrind) ;;
            *) pkgs+=(gcc libc6-dev) ;;
        esac
    done
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
        echo "ci/install.sh: installing ${pkgs[*]} (missing: ${missing[*]})" >&2
        DEBIAN_FRONTEND=noninteractive apt-get update -qq
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${pkgs[@]}"
    else
        echo "ci/install.sh: missing ${missing[*]}; the tests need them. Install them (Debian/" \
             "Ubuntu: sudo apt-get install ${pkgs[*]}) and run this again." >&2
        exit 1
    fi
    for tool in "${missing[@]}"; do
        command -v "$tool" >/dev/null 2>&1 || {
            echo "ci/install.sh: $tool still missing after apt-get install ${pkgs[*]}" >&2
            exit 1
        }
    done
fi

python3 -m venv .venv
. .venv/bin/activate
python -m pip install --quiet --upgrade pip
python -m pip install --quiet -e ".[test]"
python -c "import casadi, fmpy, numpy, scipy, control, matplotlib; print('casadi', casadi.__version__, 'fmpy', fmpy.__version__)"
echo "tools: $("$CC_CMD" --version | head -1); $(cmake --version | head -1); $(valgrind --version)"
