"""Where a step of the full-size density scenes goes (issue 14 §1): the assembly of the
residual and the Jacobian, and the LU factorisation, of tip-application against the
density-free tip-pearling on the same mesh.

    ./run.sh exec python results/density/step_cost.py [SCENE ...] [--set KEY=VALUE ...]

Prints seconds per call (best of 3; the machine is shared, compare within one run only).
"""
import sys
import time

from mpi4py import MPI
from petsc4py import PETSc
from dolfinx.fem import petsc as fem_petsc

from dolfinx_pearl import scenes
from dolfinx_pearl.simulation import Simulation


def best(fn, n=3):
    out = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return min(out)


def cost(name, overrides):
    p = scenes.load(name, overrides)
    sim = Simulation.from_scene(p, MPI.COMM_WORLD)
    model, prob = sim.model, sim.problem
    b, A = prob.b, prob.A

    def residual():
        with b.localForm() as bl:
            bl.set(0.0)
        fem_petsc.assemble_vector(b, model.residual)

    def jacobian():
        A.zeroEntries()
        fem_petsc.assemble_matrix(A, model.jacobian, bcs=model.bcs)
        A.assemble()

    def lu():
        ksp = PETSc.KSP().create(MPI.COMM_WORLD)
        ksp.setOperators(A)
        ksp.setType("preonly")
        pc = ksp.getPC()
        pc.setType("lu")
        pc.setFactorSolverType("mumps")
        opts = PETSc.Options()
        opts["mat_mumps_icntl_14"] = 200
        opts["mat_mumps_icntl_7"] = 5
        ksp.setFromOptions()
        ksp.setUp()
        ksp.destroy()

    jacobian()
    n = A.getSize()[0]
    info = A.getInfo()
    print(f"{name} {overrides}: {n} unknowns, {int(info['nz_used'])} nonzeros; "
          f"residual {best(residual):.3f} s, jacobian {best(jacobian):.3f} s, LU {best(lu, 2):.3f} s",
          flush=True)


def main():
    args = sys.argv[1:]
    overrides = [args[i + 1] for i, a in enumerate(args) if a == "--set"]
    names = [a for i, a in enumerate(args) if a != "--set" and (i == 0 or args[i - 1] != "--set")]
    for name in names or ["tip-pearling", "tip-application"]:
        cost(name, overrides)


if __name__ == "__main__":
    main()
