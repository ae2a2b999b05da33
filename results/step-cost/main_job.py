"""The full main job side by side: the shipped defaults against BDF2 + error control + reuse.

    ./run.sh py list >/dev/null && .venv/bin/python results/step-cost/main_job.py

Runs `mpirun -n 2 python -m dolfinx_pearl run tip-pearling` (the default scene, t_end = 3e6)
once per configuration, one after the other, into results/step-cost/runs/main-<name>/ (not
committed), and writes main_job.csv: wall time, steps, rejected steps, Newton iterations, LU
factorisations (Jacobian assemblies, the initial relaxation and rejected attempts included),
final energy and pearls.
"""
import csv
import json
import os
import pathlib
import subprocess
import sys

HERE = pathlib.Path(__file__).resolve().parent
ROOT = HERE.parent.parent

CONFIGS = {
    "defaults": [],   # backward Euler, dt from Newton counts, fresh LU every iteration
    "bdf2-error-reuse": ['time.scheme="bdf2"', 'time.adaptive="error"', 'solver.jacobian_reuse="dt"'],
}


def main():
    rows = []
    env = dict(os.environ, PYTHONPATH=str(ROOT), OMPI_ALLOW_RUN_AS_ROOT="1",
               OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1", OMPI_MCA_rmaps_base_oversubscribe="1")
    for name, sets in CONFIGS.items():
        out = HERE / "runs" / f"main-{name}"
        cmd = ["mpirun", "-n", "2", sys.executable, "-m", "dolfinx_pearl", "run", "tip-pearling",
               "--out", str(out), "--overwrite", "--set", "output.progress=false"]
        for s in sets:
            cmd += ["--set", s]
        print(" ".join(cmd), flush=True)
        subprocess.run(cmd, check=True, cwd=ROOT, env=env)
        s = json.loads((out / "summary.json").read_text())
        rows.append(dict(config=name, keys=" ".join(sets), status=s["status"], wall_s=round(s["wall_s"], 1),
                         steps=s["steps"], rejected_steps=s["rejected_steps"],
                         newton_its=s["newton_its_total"], lu_factorisations=s["jacobian_assemblies"],
                         energy_final=s["energy_helfrich"], n_pearls=s["n_pearls"],
                         min_neck=s["min_neck_radius"]))
        print(rows[-1], flush=True)
    with open(HERE / "main_job.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


if __name__ == "__main__":
    main()
