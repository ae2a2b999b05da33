#!/usr/bin/env bash
# The main job's run analysed from its files, and opened in ParaView: regenerates this folder.
#   results/analysis/regenerate.sh            (reuses results/runs/tip-pearling if it completed)
# Writes analysis.{json,csv,png} (python -m dolfinx_pearl analyze), paraview.png and
# paraview.json (render_pearls.py under xvfb-run) and timings.json (wall seconds of each).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/../.." && pwd)"
run="results/runs/tip-pearling"     # relative: the reports name it so
cd "$root"
if ! grep -q '"status": "completed"' "$run/summary.json" 2>/dev/null; then
  ./run.sh main --out "$run" --overwrite
fi
now() { date +%s.%N; }
t0=$(now)
./run.sh py analyze "$run" --out "$here/analysis.json"
t1=$(now)
./run.sh mpi 2 analyze "$run" --out "$here/analysis_mpi.json" >/dev/null
t2=$(now)
viewer=(pvpython)
[ -z "${DISPLAY:-}" ] && viewer=(xvfb-run -a -s "-screen 0 1600x1200x24" pvpython)
"${viewer[@]}" dolfinx_pearl/paraview/render_pearls.py "$run" "$here/paraview.png" \
    --json "$here/paraview.json" >/dev/null
t3=$(now)
# the MPI analysis must equal the serial one (apart from its wall time and file names)
.venv/bin/python - "$here" "$t0" "$t1" "$t2" "$t3" <<'PY'
import json, pathlib, sys
here = pathlib.Path(sys.argv[1])
t0, t1, t2, t3 = map(float, sys.argv[2:])
a = json.loads((here / "analysis.json").read_text())
b = json.loads((here / "analysis_mpi.json").read_text())
inner = {k: v for k, v in a.items() if k not in ("wall_s", "outputs")}
same = inner == {k: v for k, v in b.items() if k not in ("wall_s", "outputs")}
for f in ("analysis_mpi.json", "analysis_mpi.csv", "analysis_mpi.png"):
    (here / f).unlink()
out = {"analyze_serial_s": t1 - t0, "analyze_serial_inner_s": a["wall_s"],
       "analyze_mpi2_s": t2 - t1, "analyze_mpi2_inner_s": b["wall_s"],
       "mpi_report_equals_serial": same, "render_pearls_s": t3 - t2,
       "stored_times": a["stored_times"], "n_vertices": a["n_vertices"]}
(here / "timings.json").write_text(json.dumps(out, indent=2) + "\n")
print(json.dumps(out, indent=2))
PY
