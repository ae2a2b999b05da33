"""GMRES with the block preconditioner of dolfinx_pearl/block_pc.py against MUMPS LU on real
Newton matrices of the default scene (tip-pearling), per mesh size h, state and dt.

States: ``initial`` (the run's t = 0 state: the relaxed initial profile) and ``pearled`` (phi of
a finished run of the scene at h = 1 to t = 3e6, two pearls, interpolated onto the mesh; Phi
and mu from the dt = 0 solve, as for an initial state).  For each dt the Newton matrix J and
residual F are assembled there and solved by

* ``lu``             MUMPS LU (PORD ordering: Debian's MUMPS has no METIS; the default solver); set-up = factorisation
* ``block``          GMRES (right preconditioned, restart = max_it) + block_pc.BlockSchurPC:
                     exact elimination of Phi, mu; Schur complement of phi ~ S_P, three
                     BoomerAMG V-cycles (solver.linear = gmres-block)
* ``ideal-S``        diagnostic: the same elimination with the exact Schur complement S
                     (formed explicitly, LU); should take 1 iteration
* ``S-without-D``    diagnostic: exact L = eps^2 K + M f'(phi) but D = M Phi f'' dropped (LU)

to ||J x - F|| / ||F|| <= 1e-8.  Writes iterative_solvers.csv (+ .png via --plot).
Usage: python iterative_solvers.py [--scene S] [--set K=V] [--h 1 0.5] [--dt 1 1e2 1e4 1e5]
       [--states initial pearled] [--methods ...] [--pearled RUN_DIR] [--out CSV] [--plot]
(``pearled`` is the default scene's state: with another --scene use --states initial.)
"""
import argparse
import csv
import pathlib
import sys
import time

HERE = pathlib.Path(__file__).resolve().parent

import petsc4py  # noqa: E402

petsc4py.init([sys.argv[0]])
import numpy as np  # noqa: E402
from mpi4py import MPI  # noqa: E402
from petsc4py import PETSc  # noqa: E402

from dolfinx_pearl import study  # noqa: E402

RTOL, MAX_IT = 1e-8, 500
PEARLED_SETS = ["mesh.h=1", "time.t_end=3e6", "checkpoint.every=0", "output.every=1000"]
KEYS = ["h", "unknowns", "state", "dt", "method", "setup_s", "solve_s", "iterations", "reason",
        "relative_residual", "error_vs_lu"]


def lu_ksp(comm, A):
    ksp = PETSc.KSP().create(comm)
    ksp.setOperators(A)
    ksp.setType("preonly")
    pc = ksp.getPC()
    pc.setType("lu")
    pc.setFactorSolverType("mumps")
    pc.setFactorSetUpSolverType()
    F = pc.getFactorMatrix()
    F.setMumpsIcntl(14, 200)
    F.setMumpsIcntl(7, 5)
    return ksp


class ExplicitSchur:
    """Diagnostic S^-1: S = A20 - A22 A02^-1 (A00 - A01 A11^-1 A10) formed and factorised
    (without_d: A00 -> 0, i.e. D = M Phi f'' dropped; A00 has no other entries without BCs on
    the free rows)."""

    def __init__(self, ctx, without_d):
        B = ctx.blocks
        inv11, inv02 = ctx.d11.copy(), ctx.m02.copy()
        inv11.reciprocal()
        inv02.reciprocal()
        T = B["A10"].copy()
        T.diagonalScale(L=inv11)
        G = B["A01"].matMult(T)
        G.scale(-1.0)
        if not without_d:
            G.axpy(1.0, B["A00"], structure=PETSc.Mat.Structure.DIFFERENT_NONZERO_PATTERN)
        G.diagonalScale(L=inv02)
        S = B["A22"].matMult(G)
        S.scale(-1.0)
        S.axpy(1.0, B["A20"], structure=PETSc.Mat.Structure.DIFFERENT_NONZERO_PATTERN)
        self.ksp = lu_ksp(S.getComm(), S)
        self.ksp.setUp()
        self.y = S.createVecLeft()

    def __call__(self, rhs):
        self.ksp.solve(rhs, self.y)
        return self.y


def solve_lu(comm, A, b):
    warm = lu_ksp(comm, A)  # warm-up: the timed factorisation is the second
    warm.setUp()
    warm.destroy()
    ksp = lu_ksp(comm, A)
    t0 = time.perf_counter()
    ksp.setUp()
    t1 = time.perf_counter()
    x = b.duplicate()
    ksp.solve(b, x)
    t2 = time.perf_counter()
    ksp.destroy()
    return x, dict(setup_s=t1 - t0, solve_s=t2 - t1, iterations=1, reason=4)


def solve_block(comm, A, b, model, method):
    from dolfinx_pearl import block_pc
    ksp = PETSc.KSP().create(comm)
    ksp.setOperators(A)
    ksp.setType("gmres")
    ksp.setPCSide(PETSc.PC.Side.RIGHT)
    ksp.setTolerances(rtol=RTOL, atol=0.0, max_it=MAX_IT)
    ksp.setGMRESRestart(MAX_IT)
    ctx = block_pc.attach(ksp, model)
    t0 = time.perf_counter()
    ksp.setUp()
    if method in ("ideal-S", "S-without-D"):
        ctx.schur_solve = ExplicitSchur(ctx, without_d=method == "S-without-D")
    t1 = time.perf_counter()
    x = b.duplicate()
    ksp.solve(b, x)
    t2 = time.perf_counter()
    out = dict(setup_s=t1 - t0, solve_s=t2 - t1, iterations=ksp.getIterationNumber(),
               reason=ksp.getConvergedReason())
    ksp.destroy()
    return x, out


def pearled_run(path):
    """The pearled state: the default scene at h = 1 run to t = 3e6, made on first use."""
    return study.run_all([study.Run("pearled", "tip-pearling", PEARLED_SETS, path)], capture=False)[0].run.out


def set_state(sim, state, pearled_dir):
    from dolfinx import fem
    from dolfinx_pearl import compare
    model = sim.model
    sim.reset_initial_phi()
    if state == "pearled":
        pts, cells, phi, _ = compare.read_run_phi(pearled_dir)
        V0, dofs0 = model.sub_maps[0]
        tmp = fem.Function(V0)
        tmp.x.array[:] = compare.interpolate(pts, cells, phi, V0.tabulate_dof_coordinates()[:, :2])
        model.u.x.array[:] = 0.0
        model.u.x.array[dofs0] = tmp.x.array
        model.u.x.scatter_forward()
        model.u_n.x.array[:] = model.u.x.array
    sim.compute_initial_state()
    if state == "initial":
        sim.relax(log=print)


def measure(a):
    from dolfinx_pearl import scenes
    from dolfinx_pearl.simulation import Simulation
    comm = MPI.COMM_WORLD
    rows = []
    pearled_dir = pearled_run(pathlib.Path(a.pearled)) if "pearled" in a.states else None
    for h in a.h:
        p = scenes.load(a.scene, [f"mesh.h={h}"] + a.set)
        sim = Simulation.from_scene(p, comm)
        model, problem = sim.model, sim.problem
        for state in a.states:
            set_state(sim, state, pearled_dir)
            problem.reuse = None
            for dt in a.dt:
                model.set_time_step(dt)
                problem.F(None, problem.x, problem.b)
                problem.J(None, problem.x, problem.A, problem.A)
                A, b = problem.A, problem.b
                x_lu, info = solve_lu(comm, A, b)
                results = [("lu", x_lu, info)]
                for method in a.methods:
                    x, info = solve_block(comm, A, b, model, method)
                    results.append((method, x, info))
                for method, x, info in results:
                    r = b.duplicate()
                    A.mult(x, r)
                    r.axpy(-1.0, b)
                    d = x.copy()
                    d.axpy(-1.0, x_lu)
                    row = dict(h=h, unknowns=A.getSize()[0], state=state, dt=dt, method=method,
                               relative_residual=r.norm() / b.norm(),
                               error_vs_lu=d.norm() / x_lu.norm(), **info)
                    rows.append(row)
                    print({k: (f"{v:.3g}" if isinstance(v, float) else v) for k, v in row.items()},
                          flush=True)
                    write(a.out, rows)


def write(path, rows):
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, KEYS)
        w.writeheader()
        for row in rows:
            w.writerow({k: row.get(k, "") for k in KEYS})


def plot(path):
    """Iterations vs dt for the shipped preconditioner and the exact-L diagnostic (one line per
    state and h; x = no convergence in MAX_IT), and the shipped one's time against LU."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    with open(path) as f:
        rows = list(csv.DictReader(f))
    panels = [m for m in ("block", "S-without-D") if any(r["method"] == m for r in rows)]
    fig, axes = plt.subplots(1, len(panels) + 1, figsize=(5 * (len(panels) + 1), 4.2))
    titles = {"block": "GMRES + block PC (gmres-block)",
              "S-without-D": "diagnostic: exact L, D dropped (S by LU)"}
    hs = sorted({r["h"] for r in rows}, key=float, reverse=True)
    states = list(dict.fromkeys(r["state"] for r in rows))
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, m in zip(axes, panels):
        for si, state in enumerate(states):
            for hi, h in enumerate(hs):
                sel = [r for r in rows if r["method"] == m and r["state"] == state and r["h"] == h]
                if not sel:
                    continue
                color = colors[(hi + len(hs) * si) % len(colors)]
                dt = [float(r["dt"]) for r in sel]
                ok = [int(r["reason"]) > 0 for r in sel]
                its = [int(r["iterations"]) if o else np.nan for r, o in zip(sel, ok)]
                ax.loglog(dt, its, marker="os"[si % 2], color=color, ls="-" if si == 0 else "--",
                          label=f"{state}, h={float(h):g} ({sel[0]['unknowns']} unknowns)")
                ax.loglog([d for d, o in zip(dt, ok) if not o], [MAX_IT * 1.25] * ok.count(False),
                          marker="x", ls="none", color=color, ms=9)
        ax.axhline(MAX_IT, color="k", lw=0.5)
        ax.set(xlabel="dt", ylabel=f"GMRES iterations to {RTOL:g}", title=titles[m], ylim=(1, MAX_IT * 2))
        ax.legend(fontsize=7, title=f"x: not converged in {MAX_IT}", title_fontsize=7)
    ax = axes[-1]
    for si, state in enumerate(states):
        for hi, h in enumerate(hs):
            sel = [r for r in rows if r["method"] == "block" and r["state"] == state and r["h"] == h]
            lu = {r["dt"]: r for r in rows if r["method"] == "lu" and r["state"] == state and r["h"] == h}
            if not sel:
                continue
            ratio = [(float(r["setup_s"]) + float(r["solve_s"]))
                     / (float(lu[r["dt"]]["setup_s"]) + float(lu[r["dt"]]["solve_s"])) for r in sel]
            ax.loglog([float(r["dt"]) for r in sel], ratio, marker="os"[si % 2],
                      ls="-" if si == 0 else "--", color=colors[(hi + len(hs) * si) % len(colors)],
                      label=f"{state}, h={float(h):g}")
    ax.axhline(1.0, color="k", lw=0.5)
    ax.set(xlabel="dt", ylabel="(set-up + solve) / MUMPS LU (factorisation + solve)",
           title="gmres-block time vs LU, serial")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(pathlib.Path(path).with_suffix(".png"), dpi=130)
    if len(hs) >= 3:
        plot_refinement(path, rows)


def plot_refinement(path, rows):
    """Iterations against h, one line per dt and method (the mesh-independence question)."""
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6, 4.5))
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    dts = sorted({float(r["dt"]) for r in rows})
    for mi, (m, ls) in enumerate((("block", "-"), ("S-without-D", "--"))):
        for di, dt in enumerate(dts):
            sel = sorted((r for r in rows if r["method"] == m and float(r["dt"]) == dt),
                         key=lambda r: float(r["h"]))
            if not sel:
                continue
            h = [float(r["h"]) for r in sel]
            its = [int(r["iterations"]) if int(r["reason"]) > 0 else np.nan for r in sel]
            ax.loglog(h, its, ls=ls, marker="o", color=colors[di], label=f"{m}, dt={dt:g}")
            bad = [hh for hh, r in zip(h, sel) if int(r["reason"]) <= 0]
            ax.loglog(bad, [MAX_IT * (1.1 + 0.1 * di)] * len(bad), "x", color=colors[di], ms=9)
    ax.axhline(MAX_IT, color="k", lw=0.5)
    hs = sorted({float(r["h"]) for r in rows})
    ax.set_xticks(hs)
    ax.set_xticklabels([f"{v:g}" for v in hs])
    ax.minorticks_off()
    ax.invert_xaxis()
    ax.set(xlabel="h (eps = 1)", ylabel=f"GMRES iterations to {RTOL:g} (x: none in {MAX_IT})",
           title="mesh refinement (solid: gmres-block; dashed: exact-L diagnostic)")
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(pathlib.Path(path).with_name(pathlib.Path(path).stem + "_vs_h.png"), dpi=130)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--scene", default="tip-pearling", help="scene name or TOML file")
    ap.add_argument("--set", action="append", default=[], help="scene overrides KEY=VALUE")
    ap.add_argument("--h", nargs="+", type=float, default=[1.0, 0.5])
    ap.add_argument("--dt", nargs="+", type=float, default=[1.0, 1e2, 1e4, 1e5])
    ap.add_argument("--states", nargs="+", default=["initial", "pearled"])
    ap.add_argument("--methods", nargs="+", default=["block", "ideal-S", "S-without-D"])
    ap.add_argument("--pearled", default=str(HERE / "runs" / "pearled-h1"))
    ap.add_argument("--out", default=str(HERE / "iterative_solvers.csv"))
    ap.add_argument("--plot", action="store_true", help="only redraw the PNG from the CSV")
    a = study.arguments(ap)
    if not a.plot:
        measure(a)
    plot(a.out)


if __name__ == "__main__":
    main()
