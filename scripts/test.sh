#!/usr/bin/env bash
# The project's one test command: set up (idempotent), lint, then run the whole suite.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
.venv/bin/ruff check pneusus_hil plant_emulator tests benchmarks
.venv/bin/lint-imports --no-cache
# One BLAS / OpenMP thread per test process, as Dask's nanny gives its workers: the tests' numpy
# and scipy calls are on small matrices, and after each one OpenBLAS's idle worker threads spin on
# the other cores, taking them from the other test processes (the fast tier on this 2-core VM:
# 90 -> 54 s wall, 157 -> 96 s of CPU). Set a variable beforehand to override it.
export OPENBLAS_NUM_THREADS="${OPENBLAS_NUM_THREADS:-1}" OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}" \
    MKL_NUM_THREADS="${MKL_NUM_THREADS:-1}"
# One test process per CPU (pytest-xdist); a file's tests stay in one process, so module fixtures
# are built once. PNEUSUS_TEST_WORKERS=0 runs them in this process, one after another.
.venv/bin/python -m pytest -n "${PNEUSUS_TEST_WORKERS:-auto}" --dist loadfile "$@"
