"""End-to-end runs of the default scene with LU and with gmres-block: steps, rejections,
Newton and linear iterations, wall time, final energy.  Reads finished (or interrupted) run
folders and writes end_to_end.csv next to this file; run.sh makes the folders.
Usage: python end_to_end.py LABEL=RUN_DIR ...
"""
import pathlib
import sys

from dolfinx_pearl import study

HERE = pathlib.Path(__file__).resolve().parent
KEYS = ["label", "linear", "status", "t", "steps", "rejected_steps", "newton_its", "linear_its",
        "linear_its_per_newton", "wall_s", "pc_setup_s", "ksp_solve_s", "jacobian_assembly_s",
        "energy_final", "unknowns"]


def row(label, run_dir):
    s = study.read_summary(run_dir)
    hist = study.read_history(run_dir)[1:]  # row 0: the initial state; accepted steps only
    newton = sum(int(r["newton_its"]) for r in hist)
    linear = sum(int(r["linear_its"]) for r in hist)
    return dict(label=label, linear=s["parameters"]["solver"]["linear"], status=s["status"],
                t=s["t"], steps=s["steps"], rejected_steps=s["rejected_steps"], newton_its=newton,
                linear_its=linear, linear_its_per_newton=linear / max(newton, 1), wall_s=s["wall_s"],
                pc_setup_s=s["timing"]["seconds"]["pc_setup"],
                ksp_solve_s=s["timing"]["seconds"]["ksp_solve"],
                jacobian_assembly_s=s["timing"]["seconds"]["jacobian_assembly"],
                energy_final=float(hist[-1]["energy_helfrich"]) if hist else "",
                unknowns=s["unknowns_total"])


def main():
    rows = [row(*(lambda k, v: (k, pathlib.Path(v)))(*a.split("=", 1))) for a in sys.argv[1:]]
    study.write_csv(HERE / "end_to_end.csv", rows, KEYS)
    for r in rows:
        print(r)


if __name__ == "__main__":
    main()
