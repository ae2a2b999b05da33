#!/usr/bin/env bash
# A flow run's membrane and streamlines rendered by ParaView: regenerates tube_flow_paraview.png
# and tube_flow_paraview.json (README section "ParaView figure").
#   results/flow/paraview_figure.sh [--time T]     (reuses results/runs/tube-flow if it completed)
# The run: results/flow/tube_flow.toml (CLI, serial); the picture: render_flow.py under xvfb-run.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
cd "$here/../.."
run="results/runs/tube-flow"     # relative: the report names it so
if ! grep -q '"status": "completed"' "$run/summary.json" 2>/dev/null; then
  ./run.sh py run results/flow/tube_flow.toml --out "$run" --overwrite
fi
render=(pvpython dolfinx_pearl/paraview/render_flow.py "$run" results/flow/tube_flow_paraview.png
        --json results/flow/tube_flow_paraview.json "$@")
if [ -n "${DISPLAY:-}" ]; then exec "${render[@]}"; fi
# a fresh Xvfb now and then refuses ParaView (tests/test_paraview.py): the script itself exits
# 0, 1 or 2, any other code is the X server's, so try again on another display
for attempt in 1 2 3; do
  code=0
  xvfb-run -a -n $((200 + $$ % 700 + 1000 * attempt)) -s "-screen 0 1600x1200x24" "${render[@]}" \
      >/dev/null || code=$?
  case $code in 0|1|2) exit $code ;; esac
  echo "paraview_figure.sh: pvpython exited $code (X server?), retrying" >&2
done
exit "$code"
