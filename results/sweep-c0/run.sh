#!/usr/bin/env bash
# Regenerates results/sweep-c0/: the tip-pearling scene on a coarse mesh (mesh.h = 1) over
# C0 lambda = 0.3 ... 1.3 (10 values), one rank per run, one run at a time, then the shape diagram.
# Re-running skips finished runs and continues interrupted ones (add --retry-failed to redo
# failed ones).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$here/../.."
values=()
for x in 0.3 0.4 0.5 0.6 0.7 0.8 0.9 1.0 1.15 1.3; do values+=("$x/lambda"); done
"$root/run.sh" sweep tip-pearling model.c0 "${values[@]}" --out "$here/runs" --ranks 1 --jobs 1 "$@" \
  -- --set mesh.h=1.0 --set output.progress=false || true   # failed runs show in sweep.csv
"$root/.venv/bin/python" "$here/shape_diagram.py" "$here/runs"
