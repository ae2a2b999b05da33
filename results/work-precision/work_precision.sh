#!/usr/bin/env bash
# Regenerates results/work-precision/ (about 15-20 min on the 2-core machine).
set -euo pipefail
cd "$(dirname "$0")/../.."
./run.sh py list >/dev/null          # creates the venv on a fresh machine
export OMP_NUM_THREADS=1 OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
export XDG_CACHE_HOME="${XDG_CACHE_HOME:-$PWD/.cache}"
exec .venv/bin/python results/work-precision/work_precision.py "$@"
