"""Benchmark of the main job: `mpirun -n 2 python -m dolfinx_pearl` on its default scene.

Runs the default scene into results/benchmark/run/ (not committed) and writes
results/benchmark/benchmark.json and benchmark.md: wall time, steps, Newton iterations,
rejected steps, peak memory, unknowns; copies the run's figures (shape, energy, strip,
pearls) here.  Usage: ./run.sh bench [--ranks N] [--set K=V ...]
"""
import argparse
import json
import os
import pathlib
import shutil
import time

from dolfinx_pearl import study

HERE = pathlib.Path(__file__).resolve().parent


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--ranks", type=int, default=2)
    ap.add_argument("--set", action="append", default=[])
    a = study.arguments(ap)
    out = HERE / "run"
    run = study.Run("benchmark", "tip-pearling", ["output.progress=false"] + a.set, out, ranks=a.ranks)
    t0 = time.perf_counter()
    s = study.run_all([run], reuse=(), capture=False)[0].summary  # a benchmark always runs
    wall = time.perf_counter() - t0
    cmd = run.command()
    result = {"command": " ".join(["mpirun", "-n", str(a.ranks), "python", "-m", "dolfinx_pearl"] +
                                  [x for x in cmd[cmd.index("tip-pearling"):] if x not in (str(out), "--out")]),
              "wall_s_process": wall, "wall_s_run": s["wall_s"], "status": s["status"],
              "steps": s["steps"], "t": s["t"], "newton_its_total": s["newton_its_total"],
              "newton_its_per_step": s["newton_its_total"] / max(s["steps"], 1),
              "rejected_steps": s["rejected_steps"], "peak_memory_mb_all_ranks": s["peak_memory_mb"],
              "unknowns_total": s["unknowns_total"], "ranks": s["ranks"],
              "energy_helfrich_initial": s["energy_helfrich_initial"],
              "energy_helfrich": s["energy_helfrich"], "machine": f"{os.cpu_count()} cores"}
    (HERE / "benchmark.json").write_text(json.dumps(result, indent=2) + "\n")
    md = ["| quantity | value |", "|---|---|"] + [f"| {k} | {v:.4g} |" if isinstance(v, float)
                                                  else f"| {k} | {v} |" for k, v in result.items()]
    (HERE / "benchmark.md").write_text("\n".join(md) + "\n")
    for fig in ("shape.png", "energy.png", "strip.png", "pearls.png"):   # the run's own figures
        if (out / fig).exists():
            shutil.copy(out / fig, HERE / fig)
    print("\n".join(md))


if __name__ == "__main__":
    main()
