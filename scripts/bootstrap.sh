#!/usr/bin/env bash
# One-command set-up, then the main job or the test suite.
#   bash scripts/bootstrap.sh demo   # set up, then run the main job on the built-in data
#   bash scripts/bootstrap.sh test   # set up, then run the whole test suite
#   bash scripts/bootstrap.sh setup  # set up only
# Idempotent: a second run only checks what is there (a few seconds).
set -euo pipefail
cd "$(dirname "$0")/.."
action="${1:-setup}"
shift || true

PYTHON="${PYTHON:-python3.11}"
command -v "$PYTHON" >/dev/null 2>&1 || PYTHON=python3

as_root() { [ "$(id -u)" = 0 ]; }
apt_updated=0
apt_install() {
    if as_root; then
        if [ "$apt_updated" = 0 ]; then apt-get update -qq; apt_updated=1; fi
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "$@" >/dev/null
    else
        echo "bootstrap: missing system packages; run: sudo apt-get install -y $*" >&2
        exit 1
    fi
}

# Python 3.11 with venv support (Debian splits ensurepip into python3.11-venv).
if ! command -v "$PYTHON" >/dev/null 2>&1; then apt_install python3.11 python3.11-venv; PYTHON=python3.11; fi
"$PYTHON" -c 'import sys; assert sys.version_info[:2] == (3, 11), sys.version' \
    || { echo "bootstrap: Python 3.11 is required (found $("$PYTHON" --version 2>&1))" >&2; exit 1; }
if [ ! -x .venv/bin/python ] && ! "$PYTHON" -c 'import ensurepip, venv' >/dev/null 2>&1; then
    apt_install python3.11-venv
fi

# True when any of the glob patterns matches an existing file.
any_file() { local p; for p in "$@"; do compgen -G "$p" >/dev/null && return 0; done; return 1; }

# Dr.Jit's LLVM backend (Mitsuba's CPU variants) needs libLLVM >= 16; Debian 12 ships 14/15.
have_llvm() {
    [ -n "${DRJIT_LIBLLVM_PATH:-}" ] && [ -f "$DRJIT_LIBLLVM_PATH" ] && return 0
    any_file '/usr/lib/*-linux-gnu/libLLVM-1[6-9]*.so*' '/usr/lib/*-linux-gnu/libLLVM-[2-9][0-9]*.so*' \
        '/usr/lib/*-linux-gnu/libLLVM.so.1[6-9]*' '/usr/lib/*-linux-gnu/libLLVM.so.[2-9][0-9]*'
}
have_llvm || apt_install libllvm19
# Mitsuba's wheel links libatomic, which a minimal Debian may lack.
any_file '/usr/lib/*-linux-gnu/libatomic.so.1' '/lib/*-linux-gnu/libatomic.so.1' || apt_install libatomic1
# The real-time half: Mesa's llvmpipe through headless EGL, and the Khronos shader compilers.
{ any_file '/usr/lib/*-linux-gnu/libEGL.so.1' && any_file '/usr/lib/*-linux-gnu/libEGL_mesa.so.0' \
    && any_file '/usr/lib/*-linux-gnu/dri/swrast_dri.so'; } || apt_install libegl1 libegl-mesa0 libgl1-mesa-dri
command -v glslangValidator >/dev/null 2>&1 || apt_install glslang-tools
command -v spirv-cross >/dev/null 2>&1 || apt_install spirv-cross

# Virtual environment with the package installed; reinstalled only when pyproject.toml changes.
[ -x .venv/bin/python ] || "$PYTHON" -m venv .venv
stamp=.venv/.setup-stamp
if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ]; then
    .venv/bin/python -m pip install -q --upgrade pip
    .venv/bin/python -m pip install -q -e '.[test]'
    touch "$stamp"
fi

# The Khronos glTF validator for the glTF export's tests: npm package pinned in package-lock.json.
command -v npm >/dev/null 2>&1 || apt_install nodejs npm
[ -f node_modules/gltf-validator/package.json ] \
    || npm ci --silent --no-audit --no-fund >/dev/null 2>&1 \
    || { echo "bootstrap: npm ci failed (the glTF validator is needed by the tests)" >&2; exit 1; }

case "$action" in
    setup) ;;
    demo) exec .venv/bin/brdf-fit report --out-dir reports/default "$@" ;;
    # One worker process per core (pytest-xdist), a test file per worker; a later -n wins.
    test) exec .venv/bin/python -m pytest -n auto --dist loadfile "$@" ;;
    *) echo "usage: bash scripts/bootstrap.sh [setup|demo|test] [args...]" >&2; exit 2 ;;
esac
