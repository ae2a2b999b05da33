"""Diagnostic for an AMG-only f'-Schur model (block_pc.AMGSchurPC, issue 15 section 1): on the
Newton matrix of a scene's relaxed initial state, outer FGMRES to 1e-8 with the model's
second-order factors solved by the PETSc options given per configuration.  Also the spectrum
of M^-1 L (its smallest eigenvalues: the membrane's soft modes) when --eig is given (dense,
small meshes only).  One line per (h, dt, configuration).

Usage: python amg_models.py SCENE.toml H1,H2 DT1,DT2 NAME=OPT:VAL+OPT:VAL;NAME2=... [--eig]
  OPT without the leading dash, e.g. "amg=;in1=blockpc_g_ksp_rtol:0.1;split=pc:split"
  special keys: c:VALUE (the shift constant), pc:amg (default, block_pc.AMGSchurPC, the shipped
  gmres-amg) | fprime (FPrimeSchurPC, MUMPS on G) | nod (fprime with D left out of G) |
  split (G_A, two V-cycles, in place of G: no inner GMRES; with blockpc_l_pc_type:lu exact)
  (the runs with the shift X = M sqrt(|Phi f''| + s^2) or max(s, floor) M quoted in the README
  are of this script at commit e674ef3)
"""
import sys, time
import numpy as np
import petsc4py; petsc4py.init([sys.argv[0]])
from petsc4py import PETSc
from mpi4py import MPI
from dolfinx_pearl import block_pc, scenes
from dolfinx_pearl.simulation import Simulation


class SplitOnly(block_pc.AMGSchurPC):
    """G_A = (L + sM) M^-1 (L + sM) (two V-cycles) in place of G, without the inner GMRES"""
    def schur_solve(self, rhs):
        if self.r is None:
            return super().schur_solve(rhs)
        if self.y0 is None:
            self.y0, self.v0, self.split = rhs.duplicate(), rhs.duplicate(), block_pc._SplitG(self)
        self.factors[0][1].solve(rhs, self.v0)
        self.v0.pointwiseMult(self.v0, self.m02)
        self.split.apply(None, self.v0, self.y0)
        self.y0.scale(1.0 / self.scale)
        return self.y0


class FPrimeNoD(block_pc.FPrimeSchurPC):
    """the shipped model with D = M Phi f''(phi) left out of its fourth-order factor"""
    def _build_g(self, s2, prefix):
        a00 = self.blocks["A00"]
        z = a00.copy(); z.zeroEntries(); self.blocks["A00"] = z
        super()._build_g(s2, prefix)
        self.blocks["A00"] = a00


def parse(spec):
    cfgs = []
    for item in spec.split(";"):
        name, _, rest = item.partition("=")
        opts = dict(kv.split(":", 1) for kv in rest.split("+") if kv)
        cfgs.append((name, opts))
    return cfgs


def solve(comm, A, b, model, opts):
    opts = dict(opts)
    c = float(opts.pop("c", block_pc.FPRIME_SHIFT))
    kind = opts.pop("pc", "amg")
    db = PETSc.Options()
    for k, v in opts.items():
        db[k] = v
    ksp = PETSc.KSP().create(comm); ksp.setOperators(A)
    ksp.setType("fgmres"); ksp.setPCSide(PETSc.PC.Side.RIGHT)
    ksp.setTolerances(rtol=1e-8, atol=0.0, max_it=300); ksp.setGMRESRestart(300)
    ctx = {"amg": block_pc.AMGSchurPC, "fprime": block_pc.FPrimeSchurPC, "nod": FPrimeNoD,
           "split": SplitOnly}[kind](model, c=c)
    pc = ksp.getPC(); pc.setType("python"); pc.setPythonContext(ctx)
    t0 = time.perf_counter(); ksp.setUp(); t1 = time.perf_counter()
    x = b.duplicate(); ksp.solve(b, x); t2 = time.perf_counter()
    r = b.duplicate(); A.mult(x, r); r.axpy(-1, b)
    for k in opts:
        del db[k]
    return ksp.getIterationNumber(), ksp.getConvergedReason(), r.norm() / b.norm(), t1 - t0, t2 - t1, \
        getattr(ctx, "g_its", 0)


def soft_spectrum(model, A):
    """The smallest eigenvalues of M^-1 L on the free vertices (dense)."""
    import scipy.linalg
    sets = block_pc.field_index_sets(model)
    L = A.createSubMatrix(block_pc.phi_rows_at_free_vertices(model), sets[0])
    m = A.createSubMatrix(sets[0], sets[2]).getDiagonal().getArray()
    Ld = 0.5 * L.convert("dense").getDenseArray()
    asym = np.abs(Ld - Ld.T).max() / np.abs(Ld).max()
    w = scipy.linalg.eigh(0.5 * (Ld + Ld.T), np.diag(m), eigvals_only=True)
    return asym, w[:8], int((w < 0).sum()), w.size


scene = sys.argv[1]; hs = [float(v) for v in sys.argv[2].split(",")]
dts = [float(v) for v in sys.argv[3].split(",")]
cfgs = parse(sys.argv[4])
comm = MPI.COMM_WORLD
for h in hs:
    p = scenes.load(scene, [f"mesh.h={h}"])
    sim = Simulation.from_scene(p, comm); model, problem = sim.model, sim.problem
    sim.compute_initial_state(); sim.relax(log=lambda *a: None); problem.reuse = None
    for dt in dts:
        model.set_time_step(dt)
        problem.F(None, problem.x, problem.b); problem.J(None, problem.x, problem.A, problem.A)
        if "--eig" in sys.argv and dt == dts[0]:
            asym, w, neg, n = soft_spectrum(model, problem.A)
            print(f"h={h} L asym={asym:.1e} n={n} negative={neg} smallest eig(M^-1 L)={np.array2string(w, precision=4)}", flush=True)
        for name, opts in cfgs:
            its, reason, rel, tset, tsol, g_its = solve(comm, problem.A, problem.b, model, opts)
            print(f"h={h} N={problem.A.getSize()[0]} dt={dt:g} {name}: its={its} reason={reason} "
                  f"relres={rel:.1e} g_its={g_its} setup={tset:.2f} solve={tsol:.2f}", flush=True)
