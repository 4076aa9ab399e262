#!/usr/bin/env bash
# Idempotent set-up: Debian packages (installed when run as root, otherwise the exact
# command is printed), a Python >= 3.12 virtual environment in .venv/ with the project
# installed (editable) and its test extras.  Re-running does only what is missing.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$(pwd)

# ---- Debian packages ---------------------------------------------------------------
# One list, tools/apt-packages.txt ("package  command-that-proves-it-is-there").
missing=()
while read -r pkg probe; do
    [[ -z "$pkg" || "$pkg" == \#* ]] && continue
    if ! dpkg -s "$pkg" >/dev/null 2>&1 && ! command -v "$probe" >/dev/null 2>&1; then
        missing+=("$pkg")
    fi
done < tools/apt-packages.txt
if ((${#missing[@]})); then
    if [[ $(id -u) -eq 0 ]]; then
        echo "setup: installing Debian packages: ${missing[*]}"
        apt-get update -qq
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}"
    else
        echo "setup: missing Debian packages; run:" >&2
        echo "  sudo apt-get update && sudo apt-get install -y ${missing[*]}" >&2
        exit 1
    fi
fi

# ---- Python >= 3.12 -----------------------------------------------------------------
py_ok() { "$1" -c 'import sys; sys.exit(0 if sys.version_info >= (3, 12) else 1)' 2>/dev/null; }
find_python() {
    local c
    for c in "${EXO_PYTHON:-}" python3.14 python3.13 python3.12 python3; do
        [[ -n "$c" ]] && command -v "$c" >/dev/null 2>&1 && py_ok "$c" && { command -v "$c"; return; }
    done
    # pyenv installs that are not on PATH (the image's python3 is 3.11)
    for c in "${PYENV_ROOT:-$HOME/.pyenv}"/versions/3.1[2-9]*/bin/python3 \
             /root/.pyenv/versions/3.1[2-9]*/bin/python3 /usr/local/bin/python3.1[2-9]; do
        [[ -x "$c" ]] && py_ok "$c" && { echo "$c"; return; }
    done
    return 1
}

VENV="$ROOT/.venv"
if [[ ! -x "$VENV/bin/python" ]] || ! py_ok "$VENV/bin/python"; then
    PY=$(find_python) || {
        echo "setup: no Python >= 3.12 found; install one or set EXO_PYTHON=/path/to/python3.12" >&2
        exit 1
    }
    echo "setup: creating .venv with $PY ($("$PY" --version))"
    rm -rf "$VENV"
    "$PY" -m venv "$VENV"
fi

# Reinstall only when the dependency declaration changed.
STAMP="$VENV/.exo-installed"
WANT=$(sha256sum pyproject.toml | cut -d' ' -f1)
if [[ ! -f "$STAMP" || "$(cat "$STAMP")" != "$WANT" ]] || ! "$VENV/bin/python" -c 'import orchestrator' 2>/dev/null; then
    echo "setup: installing Python dependencies into .venv"
    "$VENV/bin/python" -m pip install -q --upgrade pip
    "$VENV/bin/python" -m pip install -q -e ".[test]"
    echo "$WANT" > "$STAMP"
fi
# ---- SUNDIALS CVODE (static, for the co-simulation master's native loop) -----------------
bash tools/fetch_sundials.sh

echo "setup: ok ($("$VENV/bin/python" --version), exo at $VENV/bin/exo)"
