#!/usr/bin/env bash
# Set up a fresh machine: a project virtual environment with every runtime and test dependency,
# and Rerun's usage analytics switched off so nothing tries to leave the machine.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON="${PYTHON:-python3}"
if [ ! -x .venv/bin/python ]; then
    "$PYTHON" -m venv .venv
fi
stamp=.venv/.installed-$(sha1sum pyproject.toml | cut -c1-12)
if [ ! -f "$stamp" ]; then
    .venv/bin/python -m pip install --quiet --upgrade pip
    .venv/bin/python -m pip install --quiet -e '.[dev]'
    rm -f .venv/.installed-*
    touch "$stamp"
fi
.venv/bin/rerun analytics disable >/dev/null 2>&1 || true
