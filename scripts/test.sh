#!/usr/bin/env bash
# The project's one test command: set up (idempotent), lint, then run the whole suite.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
.venv/bin/ruff check pneusus_hil plant_emulator tests benchmarks
.venv/bin/lint-imports --no-cache
.venv/bin/python -m pytest "$@"
