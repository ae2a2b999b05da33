#!/usr/bin/env bash
# Regenerates results/fd-stability/ (a few minutes on the 2-core machine).
set -euo pipefail
cd "$(dirname "$0")/../.."
./run.sh py list >/dev/null          # creates the venv on a fresh machine
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1
exec .venv/bin/python results/fd-stability/stability.py "$@"
