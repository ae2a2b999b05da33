#!/bin/sh
# Regenerates results/iterative/ (serial; ~40 min on the 2-core machine, most of it GMRES
# runs that do not converge in 500 iterations, and the end-to-end run with gmres-block, which
# is stopped after 1500 s).  Run folders go to results/iterative/runs/ (not committed).
set -e
cd "$(dirname "$0")/../.."
PY=.venv/bin/python
R=results/iterative
# 1. default scene, h = 1 and 0.5, initial and pearled state, dt = 1 .. 1e5
#    (the pearled state: a run of the scene at h = 1 to t = 3e6, made on first use)
$PY $R/iterative_solvers.py
# 2. mesh refinement on a small tube, h = 1 .. eps/8
$PY $R/iterative_solvers.py --scene $R/small-tube.toml --h 1 0.5 0.25 0.125 --dt 0.1 1 10 100 \
    --states initial --methods block S-without-D --out $R/refinement.csv
# 3. end to end, LU and gmres-block side by side (each pair started together)
run() { ./run.sh py run tip-pearling --set mesh.h=1 "$@"; }
for lin in lu gmres-block; do
  timeout -s TERM 1500 ./run.sh py run tip-pearling --set mesh.h=1 --set time.t_end=3e5 \
      --set solver.linear=$lin --out $R/runs/e2e-3e5-$lin --overwrite > $R/runs/e2e-3e5-$lin.log 2>&1 &
done; wait
for lin in lu gmres-block; do
  run --set time.t_end=2e3 --set solver.linear=$lin --out $R/runs/e2e-2e3-$lin --overwrite > $R/runs/e2e-2e3-$lin.log 2>&1 &
done; wait
for lin in lu gmres-block; do
  run --set time.t_end=2e3 --set time.adaptive=fixed --set time.dt=100 --set solver.linear=$lin \
      --out $R/runs/e2e-fixed-$lin --overwrite > $R/runs/e2e-fixed-$lin.log 2>&1 &
done; wait
$PY $R/end_to_end.py "t3e5-lu=$R/runs/e2e-3e5-lu" "t3e5-gmres-block=$R/runs/e2e-3e5-gmres-block" \
    "t2e3-lu=$R/runs/e2e-2e3-lu" "t2e3-gmres-block=$R/runs/e2e-2e3-gmres-block" \
    "t2e3-fixed-dt100-lu=$R/runs/e2e-fixed-lu" "t2e3-fixed-dt100-gmres-block=$R/runs/e2e-fixed-gmres-block"
