#!/usr/bin/env bash
# Regenerates results/stability/ with the code as it is now: the matrix (stability.py: serial
# runs, one at a time; --reuse keeps finished runs) and the fold of the first BE step (fold.py,
# h = eps/2 and h = eps).  Extra arguments go to the first stability.py call, e.g.
#   results/stability/stability.sh --reuse          (keep finished runs with the same keys)
set -euo pipefail
cd "$(dirname "$0")/../.."
./run.sh py list >/dev/null          # creates the venv on a fresh machine
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1
export XDG_CACHE_HOME="${XDG_CACHE_HOME:-$PWD/.cache}"   # the tree's own form cache, as run.sh
.venv/bin/python results/stability/stability.py "$@"
# the fixed-dt rows on their own (stability_steppers.*, fixed_dt_energy_steppers.png): the same
# runs, reused, not re-run
.venv/bin/python results/stability/stability.py --reuse --groups "fixed dt" --tag _steppers
.venv/bin/python results/stability/fold.py --out results/stability/fold.csv
.venv/bin/python results/stability/fold.py --set mesh.h=1.0 --set mesh.h_far=1.0 \
    --out results/stability/fold_h1.csv
