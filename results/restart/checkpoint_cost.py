"""Checkpoint cost and restart exactness on the main scene's geometry (tip-pearling, mesh.h = 1).

    ../../run.sh py ... is not needed: run with the venv python from the repo root:
    .venv/bin/python results/restart/checkpoint_cost.py

Three serial runs to t = 3e5, side by side:
  every   -- checkpoint after every accepted step (the default)
  end     -- checkpoint.every = 0: only the final one
  resumed -- the 'every' run stopped by time.max_steps = 15, then --restart to t_end
Writes checkpoint_cost.json and checkpoint_cost.md here.
"""
import json
import pathlib
import shutil

from dolfinx_pearl import study

HERE = pathlib.Path(__file__).resolve().parent
SETS = ["mesh.h=1.0", "time.t_end=3e5", "output.progress=false"]


def main():
    args = study.arguments()
    work = HERE / "runs"
    if not args.dry_run:
        shutil.rmtree(work, ignore_errors=True)
    done = study.run_all([
        study.Run("every", "tip-pearling", SETS, work / "every"),
        study.Run("end", "tip-pearling", SETS + ["checkpoint.every=0"], work / "end"),
        study.Run("resumed", "tip-pearling", SETS + ["time.max_steps=15"], work / "resumed"),
        study.Run("resumed", "tip-pearling", ["time.max_steps=0"], work / "resumed", restart=True)],
        reuse=())  # a fresh set, timed side by side
    s = {d.run.name: d.summary for d in done}  # "resumed": the summary after the restart
    a, b = study.read_history(work / "every"), study.read_history(work / "resumed")
    worst = {}
    for col in a[0]:
        if col == "wall_s" or a[0][col] == "":
            continue
        d = [abs(float(x[col]) - float(y[col])) / max(abs(float(x[col])), 1e-300) for x, y in zip(a, b)]
        worst[col] = max(d)
    every = s["every"]
    result = {
        "unknowns": every["unknowns_total"], "steps": every["steps"],
        "wall_s": {k: v["wall_s"] for k, v in s.items()},
        "checkpoints": every["checkpoints"], "checkpoint_s_total": every["checkpoint_s"],
        "checkpoint_ms_each": 1e3 * every["checkpoint_s"] / every["checkpoints"],
        "checkpoint_fraction_of_wall": every["checkpoint_s"] / every["wall_s"],
        "checkpoint_bytes": (work / "every" / "checkpoint.h5").stat().st_size,
        "resumed_same_steps": len(a) == len(b),
        "resumed_max_relative_difference": worst,
    }
    (HERE / "checkpoint_cost.json").write_text(json.dumps(result, indent=1) + "\n")
    md = [f"# Checkpoint cost (tip-pearling, mesh.h = 1, {result['unknowns']} unknowns, serial, t_end = 3e5)", "",
          f"* {result['steps']} steps; {result['checkpoints']} checkpoints (every step) took "
          f"{result['checkpoint_s_total']:.3f} s in total, {result['checkpoint_ms_each']:.1f} ms each, "
          f"{100 * result['checkpoint_fraction_of_wall']:.2f} % of the run's {every['wall_s']:.1f} s wall time; "
          f"file {result['checkpoint_bytes'] / 1e6:.2f} MB.",
          f"* Side by side: wall {s['every']['wall_s']:.1f} s with a checkpoint every step, "
          f"{s['end']['wall_s']:.1f} s with only the final one (shared machine: a noisy difference).",
          f"* Stopped at step 15 and continued with --restart: same number of rows: {result['resumed_same_steps']}; "
          "largest relative difference to the uninterrupted run per history column:", ""]
    md += [f"  * {k}: {v:.3g}" for k, v in worst.items()]
    (HERE / "checkpoint_cost.md").write_text("\n".join(md) + "\n")
    print("\n".join(md))
    shutil.rmtree(work)


if __name__ == "__main__":
    main()
