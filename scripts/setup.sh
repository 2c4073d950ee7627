#!/usr/bin/env bash
# Create/refresh a repo-local venv with bpy from PyPI, numpy, embreex and the test tools.
#
#   scripts/setup.sh                  .venv with the newest bpy this machine can run:
#                                     5.3.1 where Python 3.13 is found, else 5.0.1 on 3.11
#   scripts/setup.sh --bpy VERSION    .venvs/bpy-VERSION (a version with a file
#                                     requirements/bpy-VERSION.txt: the CI matrix)
#   scripts/setup.sh --print-venv [--bpy VERSION]   only print the venv's path
#
# Idempotent: returns at once when the venv exists and its requirements are unchanged.
# Python 3.13 is looked for as python3.13 and in pyenv's versions; PYTHON overrides.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
NEWEST_313=5.3.1
NEWEST_311=5.0.1
BPY=""
PRINT=0
while [[ $# -gt 0 ]]; do
    case $1 in
        --bpy) BPY="${2:?--bpy needs a version}"; shift 2 ;;
        --print-venv) PRINT=1; shift ;;
        *) printf '[setup] unknown argument %s\n' "$1" >&2; exit 2 ;;
    esac
done

log() { printf '[setup] %s\n' "$*" >&2; }

# A Python that really runs (a pyenv shim exists for versions that are not selected).
runs() { "$1" -c 'import sys' >/dev/null 2>&1; }
find_python() {  # find_python 3.13 -> path or nothing
    local want=$1 c
    for c in "python$want" "${PYENV_ROOT:-$HOME/.pyenv}"/versions/"$want".*/bin/"python$want"; do
        if command -v "$c" >/dev/null 2>&1 && runs "$c"; then command -v "$c"; return; fi
    done
}

if [[ -n $BPY ]]; then
    VENV="$ROOT/.venvs/bpy-$BPY"
else
    VENV="$ROOT/.venv"
    if [[ -x "$VENV/bin/python" && -f "$VENV/.radiosity-bpy" ]]; then
        BPY="$(cat "$VENV/.radiosity-bpy")"         # keep what this venv was made with
    elif [[ -n "${PYTHON:-}" ]]; then
        case "$("$PYTHON" -c 'import sys; print("%d.%d" % sys.version_info[:2])')" in
            3.13) BPY=$NEWEST_313 ;; *) BPY=$NEWEST_311 ;;
        esac
    elif [[ -n "$(find_python 3.13)" ]]; then
        BPY=$NEWEST_313
    else
        BPY=$NEWEST_311
    fi
fi
if [[ $PRINT == 1 ]]; then echo "$VENV"; exit 0; fi

REQ="$ROOT/requirements/bpy-$BPY.txt"
[[ -f $REQ ]] || { log "no requirements/bpy-$BPY.txt (known: $(cd "$ROOT/requirements" && ls bpy-*.txt | sed 's/bpy-//; s/\.txt//' | tr '\n' ' '))"; exit 2; }
case $BPY in 5.[1-9]*) PYVER=3.13 ;; *) PYVER=3.11 ;; esac
STAMP="$VENV/.radiosity-requirements.sha256"
want="$(cat "$REQ" "$ROOT/requirements/tools.txt" | sha256sum | cut -d' ' -f1)"
if [[ -x "$VENV/bin/python" && -f "$STAMP" && "$(cat "$STAMP")" == "$want" ]]; then
    log "up to date: $VENV (bpy $BPY)"
    exit 0
fi

PY="${PYTHON:-$(find_python "$PYVER")}"
if [[ -z $PY ]]; then
    log "Python $PYVER not found (bpy $BPY needs it)"; exit 1
fi
if ! "$PY" -c 'import venv, ensurepip' 2>/dev/null; then
    log "installing python$PYVER-venv"
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "python$PYVER-venv" >/dev/null
fi

if [[ -x "$VENV/bin/python" ]] && ! "$VENV/bin/python" -c \
        "import sys; sys.exit(sys.version_info[:2] != tuple(map(int, '$PYVER'.split('.'))))"; then
    log "removing $VENV (made with another Python)"
    rm -rf "$VENV"
fi
if [[ ! -x "$VENV/bin/python" ]]; then
    log "creating $VENV with $PY (bpy $BPY)"
    mkdir -p "$(dirname "$VENV")"
    "$PY" -m venv "$VENV"
fi
log "installing requirements/bpy-$BPY.txt"
"$VENV/bin/python" -m pip install -q --disable-pip-version-check -r "$REQ"
"$VENV/bin/python" -c 'import bpy, embreex, numpy, pytest, hypothesis; print("bpy", bpy.app.version_string, "numpy", numpy.__version__)' >&2
echo "$BPY" >"$VENV/.radiosity-bpy"
echo "$want" >"$STAMP"
log "done: $VENV (bpy $BPY)"
