"""Diagnostic for an AMG-only f'-Schur model (block_pc.AMGSchurPC, issue 15 section 1): on the
Newton matrix of a scene's relaxed initial state, outer FGMRES to 1e-8 with the model's
second-order factors solved by the PETSc options given per configuration.  Also the spectrum
of M^-1 L (its smallest eigenvalues: the membrane's soft modes) when --eig is given (dense,
small meshes only).  One line per (h, dt, configuration).

Usage: python amg_models.py SCENE.toml H1,H2 DT1,DT2 NAME=OPT:VAL+OPT:VAL;NAME2=... [--eig]
  OPT without the leading dash, e.g. "lu=blockpc_l_pc_type:lu+blockpc_pc_type:lu;amg="
  special keys: c:VALUE (the shift constant of FPrimeSchurPC), floor:VALUE (sigma floor),
  pc:gmres-fprime (the shipped model instead of AMGSchurPC)
"""
import sys, time
import numpy as np
import petsc4py; petsc4py.init([sys.argv[0]])
from petsc4py import PETSc
from mpi4py import MPI
from dolfinx_pearl import block_pc, scenes
from dolfinx_pearl.simulation import Simulation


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
    floor = float(opts.pop("floor", 0.0))
    kind = opts.pop("pc", "amg")
    x_mode = opts.pop("x", "absD")
    inner = float(opts.pop("inner", 0.0))
    db = PETSc.Options()
    for k, v in opts.items():
        db[k] = v
    ksp = PETSc.KSP().create(comm); ksp.setOperators(A)
    ksp.setType("fgmres"); ksp.setPCSide(PETSc.PC.Side.RIGHT)
    ksp.setTolerances(rtol=1e-8, atol=0.0, max_it=300); ksp.setGMRESRestart(300)
    ctx = {"amg": block_pc.AMGSchurPC, "fprime": block_pc.FPrimeSchurPC, "nod": FPrimeNoD}[kind](model, c=c)
    ctx.sigma_floor, ctx.x_mode, ctx.inner_rtol = floor, x_mode, inner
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
            its, reason, rel, tset, tsol, sigma = solve(comm, problem.A, problem.b, model, opts)
            print(f"h={h} N={problem.A.getSize()[0]} dt={dt:g} {name}: its={its} reason={reason} "
                  f"relres={rel:.1e} g_its={sigma} setup={tset:.2f} solve={tsol:.2f}", flush=True)
