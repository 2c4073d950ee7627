#!/usr/bin/env bash
# The project's test command: lint, then the test suite. Extra args go to pytest.
#   scripts/test.sh [PYTEST_ARGS...]
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
[[ -x .venv/bin/python ]] || scripts/setup.sh
.venv/bin/ruff check .
exec .venv/bin/python -m pytest -q tests "$@"
