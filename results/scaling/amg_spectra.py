"""Dense spectra behind block_pc.AMGSchurPC (results/scaling/README.md): on the small tube's
relaxed initial state at one h, for each dt: the inertia of B = L M^-1 L + D and of S, and the
eigenvalues of P^-1 S for three Schur models P = tau (K + rM) M^-1 G_P: G_P = B + s^2 M (exact,
gmres-fprime), (L + X) M^-1 (L + X) with X = M sqrt(|Phi f''| + s^2) ("absD") and with X = s M.
Dense (scipy): h = 1 only (886 free vertices).
Usage: python amg_spectra.py H DT1,DT2,...   e.g. python amg_spectra.py 1 1,1e2,1e4,1e5
"""
import sys
import numpy as np, scipy.linalg as sl
import petsc4py; petsc4py.init([sys.argv[0]])
from petsc4py import PETSc
from mpi4py import MPI
from dolfinx_pearl import block_pc, scenes
from dolfinx_pearl.simulation import Simulation
h = float(sys.argv[1])
p = scenes.load("results/iterative/small-tube.toml", [f"mesh.h={h}"])
sim = Simulation.from_scene(p, MPI.COMM_WORLD); model, problem = sim.model, sim.problem
sim.compute_initial_state(); sim.relax(log=lambda *a: None); problem.reuse = None
sets = block_pc.field_index_sets(model); rows = block_pc.phi_rows_at_free_vertices(model)
for dt in [float(v) for v in sys.argv[2].split(",")]:
    model.set_time_step(dt)
    problem.F(None, problem.x, problem.b); problem.J(None, problem.x, problem.A, problem.A)
    A = problem.A
    dense = lambda r, c: A.createSubMatrix(r, c).convert("dense").getDenseArray().copy()
    i0, i1, i2, _ = sets
    A00, A01, A02, A10, A11, A20, A22 = (dense(*rc) for rc in ((i0,i0),(i0,i1),(i0,i2),(i1,i0),(i1,i1),(i2,i0),(i2,i2)))
    m = np.diag(A02).copy(); Bx = -0.5 * (A00 - A01 @ np.diag(1/np.diag(A11)) @ A10)
    S = A20 - A22 @ np.diag(1/m) @ (-2 * Bx)
    tau = 2 * dt * float(model.mobility.value); a0 = float(model.bdf[0].value) if model.bdf is not None else 1.0
    eps = model.eps; c = 8.0; s2 = c * a0 * eps**2 / tau
    K = A22 / (dt * float(model.mobility.value))
    KR = K + np.diag(m) / (c * eps**2)
    wS = np.sort(sl.eigvals(S, np.diag(m)).real)
    wB = sl.eigh(Bx, np.diag(m), eigvals_only=True)
    print(f"dt={dt:g}: B negative eigs {int((wB<0).sum())} (min {wB.min():.3f}); S negative eigs {int((wS<0).sum())}, smallest |eig(M^-1 S)| {np.abs(wS).min():.2e}")
    L = 0.5 * dense(rows, i0); d = -0.5 * np.diag(A00) / m
    def report(name, G):
        P = tau * KR @ np.diag(1/m) @ G
        w = sl.eigvals(S, P)
        wr = w.real
        print(f"   {name}: eig(P^-1 S): negative real part {int((wr<0).sum())}, |.| < 0.1: {int((np.abs(w)<0.1).sum())}, outside [0.2,5]: {int(((np.abs(w)<0.2)|(np.abs(w)>5)).sum())}, min |.| {np.abs(w).min():.2e}, max |.| {np.abs(w).max():.2e}", flush=True)
    report("fprime (G exact)", Bx + s2 * np.diag(m))
    X = np.sqrt(np.abs(d) + s2) * m
    report("absD", (L + np.diag(X)) @ np.diag(1/m) @ (L + np.diag(X)))
    X = np.sqrt(s2) * m
    report("X = sM", (L + np.diag(X)) @ np.diag(1/m) @ (L + np.diag(X)))
