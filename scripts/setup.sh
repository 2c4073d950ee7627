#!/usr/bin/env bash
# Create/refresh the repo-local dev venv (.venv) from requirements.txt.
# Idempotent: if .venv exists and requirements.txt is unchanged since the last
# successful install, this returns in well under a second.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="$ROOT/.venv"
REQ="$ROOT/requirements.txt"
STAMP="$VENV/.radiosity-requirements.sha256"
PY="${PYTHON:-python3.11}"

log() { printf '[setup] %s\n' "$*" >&2; }

want="$(sha256sum "$REQ" | cut -d' ' -f1)"
if [[ -x "$VENV/bin/python" && -f "$STAMP" && "$(cat "$STAMP")" == "$want" ]] \
    && "$VENV/bin/python" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))'; then
    log "up to date: $VENV"
    exit 0
fi

if ! command -v "$PY" >/dev/null; then
    log "$PY not found (bpy 5.0.1 needs Python 3.11)"; exit 1
fi
if ! "$PY" -c 'import venv, ensurepip' 2>/dev/null; then
    log "installing python3.11-venv"
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq python3.11-venv >/dev/null
fi

if [[ ! -x "$VENV/bin/python" ]]; then
    log "creating $VENV"
    "$PY" -m venv "$VENV"
fi
log "installing requirements"
"$VENV/bin/python" -m pip install -q --disable-pip-version-check -r "$REQ"
"$VENV/bin/python" -c 'import bpy, embreex, numpy, pytest, hypothesis; print("bpy", bpy.app.version_string, "numpy", numpy.__version__)' >&2
echo "$want" >"$STAMP"
log "done: $VENV"
