"""The full main job side by side: the shipped defaults against BDF2 + error control + reuse.

    ./run.sh py list >/dev/null && .venv/bin/python results/step-cost/main_job.py

Runs `mpirun -n 2 python -m dolfinx_pearl run tip-pearling` (the default scene, t_end = 3e6)
once per configuration, one after the other, into results/step-cost/runs/main-<name>/ (not
committed), and writes main_job.csv: wall time, steps, rejected steps, Newton iterations, LU
factorisations (Jacobian assemblies, the initial relaxation and rejected attempts included),
final energy and pearls.
"""
import pathlib

from dolfinx_pearl import study

HERE = pathlib.Path(__file__).resolve().parent

CONFIGS = {
    "defaults": [],   # backward Euler, dt from Newton counts, fresh LU every iteration
    "bdf2-error-reuse": ['time.scheme="bdf2"', 'time.adaptive="error"', 'solver.jacobian_reuse="dt"'],
}


def main():
    study.arguments()
    runs = [study.Run(name, "tip-pearling", ["output.progress=false"] + sets, HERE / "runs" / f"main-{name}",
                      ranks=2) for name, sets in CONFIGS.items()]
    rows = []
    for (name, sets), d in zip(CONFIGS.items(), study.run_all(runs, reuse=(), capture=False)):
        s = d.summary  # timed side by side: every configuration is run afresh
        rows.append(dict(config=name, keys=" ".join(sets), status=s["status"], wall_s=round(s["wall_s"], 1),
                         steps=s["steps"], rejected_steps=s["rejected_steps"],
                         newton_its=s["newton_its_total"], lu_factorisations=s["jacobian_assemblies"],
                         energy_final=s["energy_helfrich"], n_pearls=s["n_pearls"],
                         min_neck=s["min_neck_radius"]))
        print(rows[-1], flush=True)
    study.write_csv(HERE / "main_job.csv", rows)


if __name__ == "__main__":
    main()
