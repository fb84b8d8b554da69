#!/usr/bin/env bash
# Set up a fresh machine: a project virtual environment with every runtime and test dependency,
# and Rerun's usage analytics switched off so nothing tries to leave the machine.
# Says what it is doing on stderr (the install takes a minute or two: Rerun's wheel is large).
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON="${PYTHON:-python3}"
say() { printf 'setup: %s\n' "$*" >&2; }
if [ ! -x .venv/bin/python ]; then
    say "creating the virtual environment .venv/ with $("$PYTHON" --version 2>&1)"
    "$PYTHON" -m venv .venv
fi
stamp=.venv/.installed-$(sha1sum pyproject.toml | cut -c1-12)
if [ ! -f "$stamp" ]; then
    started=$(date +%s)
    say "upgrading pip"
    .venv/bin/python -m pip install --quiet --upgrade pip
    say "installing pneusus-hil (editable) with numpy, scipy, python-can, cantools, rerun-sdk" \
        "(about 0.5 GB with its viewer), dask, casadi and the test tools; this takes a minute" \
        "or two"
    .venv/bin/python -m pip install --quiet -e '.[dev]'
    rm -f .venv/.installed-*
    touch "$stamp"
    say "installed in $(( $(date +%s) - started )) s"
else
    say "the environment .venv/ is up to date with pyproject.toml (nothing to install)"
fi
# The offline loop's hot modules compiled with mypyc (pneusus_hil/native.py): rebuilt only when a
# source changed (about a minute), skipped with a note where there is no C compiler, and never
# needed: PNEUSUS_HIL_PURE_PYTHON=1 runs everything from source.
if [ "${PNEUSUS_HIL_PURE_PYTHON:-0}" = "0" ] || [ -z "${PNEUSUS_HIL_PURE_PYTHON:-}" ]; then
    .venv/bin/python scripts/build_native.py
fi
say "switching Rerun's usage analytics off"
.venv/bin/rerun analytics disable >/dev/null 2>&1 || true
say "ready: .venv/bin/pneusus-hil demo, bash scripts/test.sh"
