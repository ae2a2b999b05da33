"""Outer iterations of the f'-Schur preconditioners against the shift c and dt, on the Newton
matrix of a run's checkpointed state (a pearling tube, not the relaxed initial state that
schur_models.py uses): which c keeps the count flat where the default scene's runs grew to ~150.

    ./run.sh exec python results/scaling/schur_c_state.py RUN_DIR 1e2,1e4,1e5 8,32,128,law [fprime|amg] [NEWTON]

``law``: block_pc.fprime_shift's c (the default).  One line per (dt, c, Newton iteration): outer FGMRES iterations to ||Jx - F|| / ||F|| <= 1e-8
(at most 400), the true relative residual, the inner G iterations (amg).  NEWTON (default 1):
the Newton iterations of one step of that dt from the checkpoint, each counted on its own J
(the update is the last c's solution), as a run's later iterations see them.  Serial; the
checkpoint may come from any rank count.
"""
import sys
import time

import petsc4py
petsc4py.init([sys.argv[0]])
from mpi4py import MPI
from petsc4py import PETSc

from dolfinx_pearl import block_pc, checkpoint, scenes
from dolfinx_pearl.simulation import Simulation

KINDS = {"fprime": block_pc.FPrimeSchurPC, "amg": block_pc.AMGSchurPC}


def count(problem, model, kind, c):
    ksp = PETSc.KSP().create(MPI.COMM_WORLD)
    ksp.setOperators(problem.A)
    ksp.setType("fgmres")
    ksp.setPCSide(PETSc.PC.Side.RIGHT)
    ksp.setTolerances(rtol=1e-8, atol=0.0, max_it=400)
    ksp.setGMRESRestart(400)
    ctx = KINDS[kind](model, c=c)
    ksp.getPC().setType("python")
    ksp.getPC().setPythonContext(ctx)
    x = problem.b.duplicate()
    x.set(0.0)
    t0 = time.perf_counter()
    ksp.solve(problem.b, x)
    r = problem.b.duplicate()
    problem.A.mult(x, r)
    r.axpy(-1.0, problem.b)
    return (ksp.getIterationNumber(), ksp.getConvergedReason(), r.norm() / problem.b.norm(),
            getattr(ctx, "g_its", 0), time.perf_counter() - t0, x, ctx.c)


def main(run_dir, dts, cs, kind="fprime", newton=1):
    comm = MPI.COMM_WORLD
    sim = Simulation.from_scene(scenes.load(f"{run_dir}/scene.toml"), comm)
    saved = checkpoint.read(comm, run_dir)
    checkpoint.load_fields(comm, saved, sim.model)
    model, problem = sim.model, sim.problem
    problem.reuse = None
    start = problem.x.copy()
    print(f"{run_dir}: t = {saved['stepper']['t']:.6g}, N = {problem.A.getSize()[0]}, {kind}", flush=True)
    for dt in dts:
        model.set_time_step(dt)
        start.copy(problem.x)  # problem.F updates x's ghosts itself
        for k in range(newton):
            problem.F(None, problem.x, problem.b)
            problem.J(None, problem.x, problem.A, problem.A)
            norm = problem.b.norm()
            for c in cs:
                its, reason, rel, g_its, wall, dx, used = count(problem, model, kind, c)
                c = f"{used:.3g}" + (" (law)" if c is None else "")
                print(f"dt={dt:g} newton={k} |F|={norm:.2e} c={c}: its={its} reason={reason} "
                      f"relres={rel:.1e} inner={g_its} wall={wall:.1f}s", flush=True)
            problem.x.axpy(-1.0, dx)  # F is the residual: x <- x - J^-1 F


if __name__ == "__main__":
    main(sys.argv[1], [float(v) for v in sys.argv[2].split(",")],
         [None if v == "law" else float(v) for v in sys.argv[3].split(",")], *sys.argv[4:5],
         *map(int, sys.argv[5:6]))
