"""Cost of one linear solve with the Newton matrix of the default scene, per solver.

Builds the tip-pearling model (serial; the scene's mesh unless --set says otherwise), computes
the initial state, assembles J and F there at dt = DT (a typical mid-run step), and for each
solver configuration times the set-up (symbolic + numeric factorisation, or preconditioner
set-up) and one solve, with the relative residual ||J x - F|| / ||F|| it reached.
Writes linear_solvers.csv next to this file.  Usage: python linear_solvers.py [--set K=V ...]
"""
import argparse
import csv
import pathlib
import sys
import time

HERE = pathlib.Path(__file__).resolve().parent

import petsc4py  # noqa: E402

petsc4py.init([sys.argv[0]])
from mpi4py import MPI  # noqa: E402
from petsc4py import PETSc  # noqa: E402

DT = 1.0e4
MUMPS = {"ksp_type": "preonly", "pc_type": "lu", "pc_factor_mat_solver_type": "mumps",
         "mat_mumps_icntl_14": 200}
CONFIGS = [
    ("mumps ordering auto (icntl_7=7, default)", dict(MUMPS)),
    ("mumps AMD (icntl_7=0)", dict(MUMPS, mat_mumps_icntl_7=0)),
    ("mumps AMF (icntl_7=2)", dict(MUMPS, mat_mumps_icntl_7=2)),
    ("mumps SCOTCH (icntl_7=3)", dict(MUMPS, mat_mumps_icntl_7=3)),
    ("mumps PORD (icntl_7=4)", dict(MUMPS, mat_mumps_icntl_7=4)),
    ("mumps METIS (icntl_7=5)", dict(MUMPS, mat_mumps_icntl_7=5)),
    ("mumps QAMD (icntl_7=6)", dict(MUMPS, mat_mumps_icntl_7=6)),
    ("umfpack", {"ksp_type": "preonly", "pc_type": "lu", "pc_factor_mat_solver_type": "umfpack"}),
    ("superlu", {"ksp_type": "preonly", "pc_type": "lu", "pc_factor_mat_solver_type": "superlu"}),
    ("petsc LU, nested dissection", {"ksp_type": "preonly", "pc_type": "lu",
                                     "pc_factor_mat_solver_type": "petsc",
                                     "pc_factor_mat_ordering_type": "nd"}),
    ("gmres + ilu(0)", {"ksp_type": "gmres", "pc_type": "ilu", "ksp_rtol": 1e-8, "ksp_max_it": 500,
                        "ksp_gmres_restart": 100}),
    ("gmres + ilu(2)", {"ksp_type": "gmres", "pc_type": "ilu", "pc_factor_levels": 2,
                        "ksp_rtol": 1e-8, "ksp_max_it": 500, "ksp_gmres_restart": 100}),
    ("gmres + ilu(1), nonzero pivot shift", {"ksp_type": "gmres", "pc_type": "ilu",
                                             "pc_factor_levels": 1,
                                             "pc_factor_shift_type": "nonzero", "ksp_rtol": 1e-8,
                                             "ksp_max_it": 500, "ksp_gmres_restart": 100}),
    ("gmres + hypre boomeramg", {"ksp_type": "gmres", "pc_type": "hypre", "pc_hypre_type": "boomeramg",
                                 "ksp_rtol": 1e-8, "ksp_max_it": 500, "ksp_gmres_restart": 100}),
    ("gmres + fieldsplit (additive; lu per field)", {"ksp_type": "gmres", "pc_type": "fieldsplit",
                                                     "pc_fieldsplit_type": "additive",
                                                     "fieldsplit_ksp_type": "preonly",
                                                     "fieldsplit_pc_type": "lu",
                                                     "ksp_rtol": 1e-8, "ksp_max_it": 500,
                                                     "ksp_gmres_restart": 100}),
    ("gmres + fieldsplit (multiplicative; hypre per field)", {
        "ksp_type": "gmres", "pc_type": "fieldsplit", "pc_fieldsplit_type": "multiplicative",
        "fieldsplit_ksp_type": "preonly", "fieldsplit_pc_type": "hypre",
        "ksp_rtol": 1e-8, "ksp_max_it": 500, "ksp_gmres_restart": 100}),
]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--set", action="append", default=[])
    ap.add_argument("--out", default=str(HERE / "linear_solvers.csv"))
    a = ap.parse_args()
    from dolfinx_pearl import scenes
    from dolfinx_pearl.simulation import Simulation
    p = scenes.load("tip-pearling", a.set)
    comm = MPI.COMM_WORLD
    sim = Simulation.from_scene(p, comm)
    model, problem = sim.model, sim.problem
    sim.compute_initial_state()
    model.set_time_step(DT)
    problem.reuse = None
    problem.F(None, problem.x, problem.b)
    problem.J(None, problem.x, problem.A, problem.A)
    A, b = problem.A, problem.b
    n = A.getSize()[0]
    rows = []
    for name, opts in CONFIGS:
        prefix = f"c{len(rows)}_"
        db = PETSc.Options()
        for k, v in opts.items():
            db[prefix + k] = v
        ksp = PETSc.KSP().create(comm)
        ksp.setOptionsPrefix(prefix)
        ksp.setOperators(A)
        if opts.get("pc_type") == "fieldsplit":
            pc = ksp.getPC()
            pc.setType("fieldsplit")
            for i, fname in enumerate(model.field_names):
                dofs = model.sub_maps[i][1]
                pc.setFieldSplitIS((fname, PETSc.IS().createGeneral(dofs, comm=comm)))
        ksp.setFromOptions()
        x = b.duplicate()
        row = {"solver": name, "unknowns": n}
        try:
            if "mumps" in name:  # warm-up factorisation: the timed one is the 2nd
                warm = PETSc.KSP().create(comm)
                warm.setOptionsPrefix(prefix)
                warm.setOperators(A)
                warm.setFromOptions()
                warm.setUp()
                warm.destroy()
            t0 = time.perf_counter()
            ksp.setUp()
            t1 = time.perf_counter()
            ksp.solve(b, x)
            t2 = time.perf_counter()
            ksp.solve(b, x)  # second solve with the existing factor / preconditioner
            t3 = time.perf_counter()
            r = b.duplicate()
            A.mult(x, r)
            r.axpy(-1.0, b)
            row.update(setup_s=t1 - t0, first_solve_s=t2 - t1, solve_s=t3 - t2,
                       iterations=ksp.getIterationNumber(), reason=ksp.getConvergedReason(),
                       relative_residual=r.norm() / b.norm())
        except PETSc.Error as e:
            row.update(error=f"PETSc error {e.ierr}")
        rows.append(row)
        print(row, flush=True)
        ksp.destroy()
    keys = ["solver", "unknowns", "setup_s", "first_solve_s", "solve_s", "iterations", "reason",
            "relative_residual", "error"]
    with open(a.out, "w", newline="") as f:
        w = csv.DictWriter(f, keys)
        w.writeheader()
        for row in rows:
            w.writerow({k: row.get(k, "") for k in keys})


if __name__ == "__main__":
    main()
