#!/usr/bin/env bash
# Regenerates results/stability/ (serial runs, one at a time; ~15 min on the 2-core machine).
set -euo pipefail
cd "$(dirname "$0")/../.."
./run.sh py list >/dev/null          # creates the venv on a fresh machine
export PYTHONPATH="$PWD" OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1
exec .venv/bin/python results/stability/stability.py "$@"
