#!/usr/bin/env bash
# The project's test command: lint, then the test suite. Extra args go to pytest.
#   scripts/test.sh [--bpy VERSION] [PYTEST_ARGS...]
# Without --bpy: the .venv of scripts/setup.sh (the newest bpy this machine runs) and the
# real Blender 4.3.2 for tests marked blender_binary (RADIOSITY_REAL_BLENDER=sid: 5.2.2).
# With --bpy VERSION: the venv .venvs/bpy-VERSION (made if missing), as the matrix does.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
setup=()
if [[ "${1:-}" == "--bpy" ]]; then
    setup=(--bpy "${2:?--bpy needs a version}"); shift 2
fi
venv="$(scripts/setup.sh --print-venv "${setup[@]}")"
scripts/setup.sh "${setup[@]}"  # a no-op when the venv matches its requirements
"$venv/bin/ruff" check .
exec "$venv/bin/python" -m pytest -q tests "$@"
