#!/usr/bin/env bash
# The project's one test command: set up (idempotent), lint, then run the whole suite.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
.venv/bin/ruff check pneusus_hil plant_emulator tests benchmarks
.venv/bin/lint-imports --no-cache
# One test process per CPU (pytest-xdist); a file's tests stay in one process, so module fixtures
# are built once. PNEUSUS_TEST_WORKERS=0 runs them in this process, one after another.
.venv/bin/python -m pytest -n "${PNEUSUS_TEST_WORKERS:-auto}" --dist loadfile "$@"
