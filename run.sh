#!/usr/bin/env bash
# shbench set-up and entry points. Usage:
#   bash run.sh main   - set up, then run the default sweep (report in reports/latest/)
#   bash run.sh test   - set up, then run the test suite
#   bash run.sh setup  - set up only (.venv with shbench installed, libLLVM >= 17)
#   bash run.sh docs   - set up, install the docs extra, build the documentation (docs/_build/html)
# Works on a fresh Debian machine with only Python >= 3.11: installs libllvm19
# through apt-get when run as root, otherwise says what to install.
set -euo pipefail
cd "$(dirname "$0")"
VENV=${SHBENCH_VENV:-.venv}
PYTHON=${PYTHON:-python3}

have_llvm() {
    # drjit 1.5 needs libLLVM >= 17 (14-16 abort the process at the first kernel).
    local lib
    for lib in /usr/lib/*/libLLVM-{17,18,19,20,21}*.so* /usr/lib/llvm-{17,18,19,20,21}/lib/libLLVM*.so*; do
        [ -e "$lib" ] && return 0
    done
    [ -n "${DRJIT_LIBLLVM_PATH:-}" ] && [ -e "$DRJIT_LIBLLVM_PATH" ]
}

setup_llvm() {
    have_llvm && return 0
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
        echo "run.sh: installing libllvm19 (drjit's LLVM back-end needs libLLVM >= 17)" >&2
        apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libllvm19 >/dev/null
    fi
    have_llvm || {
        echo "run.sh: error: libLLVM >= 17 not found; install it (Debian: sudo apt-get install libllvm19) or set DRJIT_LIBLLVM_PATH" >&2
        exit 1
    }
}

setup_python() {
    "$PYTHON" -c 'import sys; sys.exit(sys.version_info < (3, 11))' || {
        echo "run.sh: error: Python >= 3.11 is required ($PYTHON is $("$PYTHON" --version 2>&1))" >&2; exit 1; }
    if [ ! -x "$VENV/bin/python" ]; then
        "$PYTHON" -m venv "$VENV" || {
            echo "run.sh: error: cannot create a virtual environment; on Debian: apt-get install python3-venv" >&2; exit 1; }
    fi
    local stamp="$VENV/.shbench-installed"
    if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ]; then
        echo "run.sh: installing shbench and its dependencies into $VENV (log: $VENV/pip.log)" >&2
        { "$VENV/bin/python" -m pip install -q --upgrade pip &&
          "$VENV/bin/python" -m pip install -q -e ".[test,bench]"; } > "$VENV/pip.log" 2>&1 || {
            tail -n 30 "$VENV/pip.log" >&2
            echo "run.sh: error: pip install failed (full log: $VENV/pip.log)" >&2; exit 1; }
        touch "$stamp"
    fi
}

setup_node() {
    # The engines' own SH code (three.js, Babylon.js; pinned in package-lock.json) runs under
    # Node in tests/test_node_engines.py. Without node those tests skip, except under CI=true.
    [ -f package.json ] || return 0
    if ! command -v node >/dev/null || ! command -v npm >/dev/null; then
        if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
            echo "run.sh: installing nodejs and npm (for the three.js / Babylon.js tests)" >&2
            apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq nodejs npm >/dev/null
        else
            echo "run.sh: warning: node/npm not found; the three.js / Babylon.js tests will skip (Debian: sudo apt-get install nodejs npm)" >&2
            return 0
        fi
    fi
    if [ ! -d node_modules ] || [ package-lock.json -nt node_modules ]; then
        echo "run.sh: npm ci (three, @babylonjs/core; log: $VENV/npm.log)" >&2
        npm ci --no-audit --no-fund > "$VENV/npm.log" 2>&1 || {
            tail -n 20 "$VENV/npm.log" >&2; echo "run.sh: error: npm ci failed (full log: $VENV/npm.log)" >&2; exit 1; }
        touch node_modules
    fi
}

setup_chromium() {
    # tests/test_report_browser.py loads the report in headless Chromium (Debian's chromium).
    # Without it that test skips, except under CI=true.
    command -v chromium >/dev/null && return 0
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
        echo "run.sh: installing chromium (for the report's browser test)" >&2
        apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null
    else
        echo "run.sh: warning: chromium not found; the report's browser test will skip (Debian: sudo apt-get install chromium)" >&2
    fi
}

setup_skylibs() {
    # skylibs (the Laval HDR datasets' envmap library) needs scipy<1.17, so tests/test_skylibs.py runs it
    # from a venv of its own. Offline, it warns and those tests skip; under CI=true a failure stops here.
    local venv=.cache/skylibs-venv
    "$venv/bin/python" -c "import tools3d.spharm" 2>/dev/null && return 0
    echo "run.sh: installing skylibs, pyshtools and scipy<1.17 into $venv (log: $VENV/skylibs.log)" >&2
    if { rm -rf "$venv" && "$PYTHON" -m venv "$venv" &&
         "$venv/bin/python" -m pip install -q skylibs pyshtools "scipy<1.17"; } > "$VENV/skylibs.log" 2>&1; then
        return 0
    fi
    if [ "${CI:-}" = true ]; then
        tail -n 20 "$VENV/skylibs.log" >&2; echo "run.sh: error: skylibs venv failed (full log: $VENV/skylibs.log)" >&2; exit 1
    fi
    echo "run.sh: warning: no skylibs venv (offline?); tests/test_skylibs.py will skip" >&2
}

setup() { setup_llvm; setup_python; setup_node; }

build_docs() {
    # Sphinx (furo, numpydoc, MyST, sphinx-gallery: the docs extra) into docs/_build/html, offline,
    # warnings as errors; the gallery's examples run during the build.
    local stamp="$VENV/.shbench-docs-installed"
    if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ]; then
        echo "run.sh: installing the docs extra into $VENV (log: $VENV/pip-docs.log)" >&2
        "$VENV/bin/python" -m pip install -q -e ".[docs]" > "$VENV/pip-docs.log" 2>&1 || {
            tail -n 30 "$VENV/pip-docs.log" >&2
            echo "run.sh: error: pip install of the docs extra failed (full log: $VENV/pip-docs.log)" >&2; exit 1; }
        touch "$stamp"
    fi
    rm -rf docs/_build docs/auto_examples docs/sg_execution_times.rst
    MPLBACKEND=Agg "$VENV/bin/python" -m sphinx -W --keep-going -b html docs docs/_build/html "$@"
}

case "${1:-}" in
    setup) setup ;;
    main)  setup; shift; exec "$VENV/bin/shbench" sweep -o reports/latest "$@" ;;
    test)  setup; setup_chromium; setup_skylibs; shift; exec "$VENV/bin/python" -m pytest "$@" ;;
    docs)  setup; shift; build_docs "$@" ;;
    *) echo "usage: bash run.sh {main|test|docs|setup} [extra arguments]" >&2; exit 2 ;;
esac
