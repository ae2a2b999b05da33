"""Diagnostic behind block_pc.FPrimeSchurPC's choices (results/scaling/README.md): the
two-factor Schur model S_F = tau (K + M/(c eps^2)) M^-1 (B + (c a0 eps^2/tau) M) with its two
factors solved by LU (the model's quality: c = 0.5 ... 8) or by AMG (hypre / GAMG, GAMG with
the near-null space {1, 1 - phi^2}), on the Newton matrix at the relaxed initial state of a
scene, outer FGMRES to 1e-8.  Prints one line per (h, dt, configuration); schur_models.txt has
the lines of the runs quoted in the README.

Usage: python schur_models.py SCENE.toml H1,H2 DT1,DT2 C:KFACTOR:GFACTOR:0[,...]
  KFACTOR, GFACTOR: lu | hypre | gamg | gmN / cgN (GMRES / CG to 1e-N with BoomerAMG) |
  gmgaN (GMRES with GAMG) | gmgannN (+ near-null space {1, 1 - phi^2}) | gmgann1N ({1 - phi^2})
  e.g. python schur_models.py ../iterative/small-tube.toml 1,0.5 1,100,1e4,1e5 8:lu:lu:0,8:hypre:gm2:0
(the last field, an inner-GMRES tolerance on the exact S preconditioned by the model, 0 = off).
"""
import sys, time
import petsc4py; petsc4py.init([sys.argv[0]])
from petsc4py import PETSc
from mpi4py import MPI
from dolfinx_pearl import block_pc, scenes
from dolfinx_pearl.simulation import Simulation
SNZ = PETSc.Mat.Structure.DIFFERENT_NONZERO_PATTERN

PHI = None
def inner_ksp(A, kind, prefix):
    if "nn" in kind:
        ph = PHI
        v1 = ph.duplicate(); v1.set(1.0)
        v2 = ph.duplicate(); v2.pointwiseMult(ph, ph); v2.scale(-1.0); v2.shift(1.0)
        vecs = [v2] if "nn1" in kind else [v1, v2]
        for v in vecs: v.normalize()
        if len(vecs) == 2:
            v2.axpy(-v2.dot(v1), v1); v2.normalize()
        A.setNearNullSpace(PETSc.NullSpace().create(vectors=vecs, comm=A.getComm()))
        kind = kind.replace("nn1", "").replace("nn", "")
    ksp = PETSc.KSP().create(A.getComm()); ksp.setOperators(A)
    ksp.setType("preonly"); pc = ksp.getPC()
    if kind == "lu":
        pc.setType("lu"); pc.setFactorSolverType("mumps")
    elif kind == "hypre":
        pc.setType("hypre"); pc.setHYPREType("boomeramg")
    elif kind == "gamg":
        pc.setType("gamg")
    else:  # gm2 / cg3: Krylov to 1e-N with BoomerAMG
        ksp.setType("gmres" if kind[:2] == "gm" else "cg"); ksp.setTolerances(rtol=10.0 ** -int(kind[-1]), max_it=100)
        if "ga" in kind: pc.setType("gamg"); kind = kind.replace("ga", "")
        else: pc.setType("hypre"); pc.setHYPREType("boomeramg")
    ksp.setOptionsPrefix(prefix); ksp.setFromOptions(); ksp.setUp(); return ksp

class TwoFactor:
    """S ~ tau (K + r M) M^-1 (B + s2 M), s2 = cs a0 eps^2/tau, r = 1/(cs eps^2)"""
    def __init__(self, ctx, cs, kK, kG, inner):
        m = ctx.model; Bk = ctx.blocks
        a0 = float(m.bdf[0].value) if m.bdf is not None else 1.0
        dtmob = float(m.dt.value) * float(m.mobility.value); tau = 2 * dtmob; eps = m.eps
        inv11, inv02 = ctx.d11.copy(), ctx.m02.copy(); inv11.reciprocal(); inv02.reciprocal()
        T = Bk["A10"].copy(); T.diagonalScale(L=inv11)
        G = Bk["A01"].matMult(T); G.scale(-1.0)
        G.axpy(1.0, Bk["A00"], structure=SNZ); G.scale(-0.5)   # B = L M^-1 L + D
        s2 = cs * a0 * eps**2 / tau
        G.setDiagonal(ctx.m02 * s2, addv=PETSc.InsertMode.ADD_VALUES)
        Kr = Bk["A22"].copy(); Kr.scale(1.0 / dtmob)
        Kr.setDiagonal(ctx.m02 * (1.0 / (cs * eps**2)), addv=PETSc.InsertMode.ADD_VALUES)
        self.kK, self.kG = inner_ksp(Kr, kK, "k_"), inner_ksp(G, kG, "g_")
        if inner:  # inner GMRES on exact S, preconditioned by the model
            Gs = G.copy(); Gs.setDiagonal(ctx.m02 * (-s2), addv=PETSc.InsertMode.ADD_VALUES); Gs.scale(2.0)
            Gs.diagonalScale(L=inv02); S = Bk["A22"].matMult(Gs); S.axpy(1.0, Bk["A20"], structure=SNZ)
            self.S = S
        self.inner = inner
        self.tau, self.m02 = tau, ctx.m02
        self.y, self.v, self.w = ctx.m02.duplicate(), ctx.m02.duplicate(), ctx.m02.duplicate()
        self.inner_its = 0
    def model_inv(self, pc, x, y):
        self.kK.solve(x, self.v); self.v.pointwiseMult(self.v, self.m02)
        self.kG.solve(self.v, y); y.scale(1.0 / self.tau); self.g_its = getattr(self, "g_its", 0) + self.kG.getIterationNumber()
    def __call__(self, rhs):
        if not self.inner:
            self.model_inv(None, rhs, self.y); self.inner_its += 1; return self.y
        if not hasattr(self, "ksp"):
            ksp = PETSc.KSP().create(self.S.getComm()); ksp.setOperators(self.S)
            ksp.setType("gmres"); ksp.setTolerances(rtol=self.inner, max_it=30)
            ksp.setPCSide(PETSc.PC.Side.RIGHT)
            pc = ksp.getPC(); pc.setType("python"); pc.setPythonContext(self); self.ksp = ksp
        self.ksp.solve(rhs, self.y); self.inner_its += self.ksp.getIterationNumber(); return self.y
    def apply(self, pc, x, y):
        self.model_inv(pc, x, y)

def solve(comm, A, b, model, cfg):
    cs, kK, kG, inner = cfg
    ksp = PETSc.KSP().create(comm); ksp.setOperators(A)
    ksp.setType("fgmres"); ksp.setPCSide(PETSc.PC.Side.RIGHT)
    ksp.setTolerances(rtol=1e-8, atol=0.0, max_it=300); ksp.setGMRESRestart(300)
    ctx = block_pc.attach(ksp, model)
    t0 = time.perf_counter(); ksp.setUp()
    ctx.schur_solve = TwoFactor(ctx, cs, kK, kG, inner); t1 = time.perf_counter()
    x = b.duplicate(); ksp.solve(b, x); t2 = time.perf_counter()
    r = b.duplicate(); A.mult(x, r); r.axpy(-1, b)
    return ksp.getIterationNumber(), ksp.getConvergedReason(), r.norm()/b.norm(), t1-t0, t2-t1, ctx.schur_solve.inner_its, getattr(ctx.schur_solve, 'g_its', 0)

scene = sys.argv[1]; hs = [float(v) for v in sys.argv[2].split(",")]
dts = [float(v) for v in sys.argv[3].split(",")]
cfgs = []
for m in sys.argv[4].split(","):
    cs, kK, kG, inner = m.split(":"); cfgs.append((float(cs), kK, kG, float(inner)))
comm = MPI.COMM_WORLD
for h in hs:
    p = scenes.load(scene, [f"mesh.h={h}"])
    sim = Simulation.from_scene(p, comm); model, problem = sim.model, sim.problem
    sim.compute_initial_state(); sim.relax(log=lambda *a: None); problem.reuse = None
    for dt in dts:
        model.set_time_step(dt)
        problem.F(None, problem.x, problem.b); problem.J(None, problem.x, problem.A, problem.A)
        PHI = problem.x.getSubVector(block_pc.field_index_sets(model)[0]).copy()
        for cfg in cfgs:
            res = solve(comm, problem.A, problem.b, model, cfg)
            print(f"h={h} N={problem.A.getSize()[0]} dt={dt:g} {cfg}: its={res[0]} reason={res[1]} relres={res[2]:.1e} setup={res[3]:.2f} solve={res[4]:.2f} inner={res[5]} g_its={res[6]}", flush=True)
