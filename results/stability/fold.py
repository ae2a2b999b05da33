"""Why fixed dt >= ~1e3 fails on the base tube: follow the backward-Euler solution of the first
step from phi_n by continuation in dt (phi_n held fixed, each solve starting from the previous
one), and track the Jacobian's eigenvalue of smallest modulus and the sign of det J.

A fold (turning point) of the branch phi(dt) through phi_n shows as an eigenvalue -> 0 (and a
sign change of det J); past it the branch has no solution near the last one, and Newton from
phi_n, or from any point of the branch, fails.  Writes fold.csv beside this file.

    .venv/bin/python results/stability/fold.py [--set KEY=VALUE ...]
"""
import argparse
import csv
import pathlib

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from mpi4py import MPI

from dolfinx_pearl import scenes
from dolfinx_pearl.simulation import Simulation

HERE = pathlib.Path(__file__).resolve().parent


def jacobian_info(problem):
    """(smallest |eigenvalue|, its value, sign of det J) of the Jacobian at the current state."""
    problem.J(None, problem.x, problem.A, problem.A)
    ai, aj, av = problem.A.getValuesCSR()
    J = sp.csr_matrix((av, aj, ai), shape=problem.A.getSize()).tocsc()
    lu = spla.splu(J)
    sign = np.prod(np.sign(lu.U.diagonal())) * np.prod(np.sign(lu.L.diagonal()))
    # permutation parities
    for perm in (lu.perm_r, lu.perm_c):
        sign *= 1 - 2 * (_inversions(perm) % 2)
    lam = spla.eigs(J, k=1, sigma=0.0, which="LM", return_eigenvectors=False)[0]
    return abs(lam), lam, int(sign)


def _inversions(perm):
    """Parity of a permutation by cycle decomposition."""
    seen, parity = np.zeros(len(perm), bool), 0
    for i in range(len(perm)):
        if not seen[i]:
            j, length = i, 0
            while not seen[j]:
                seen[j], j, length = True, perm[j], length + 1
            parity += length - 1
    return parity


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--set", action="append", default=[])
    ap.add_argument("--out", default=str(HERE / "fold.csv"))
    ap.add_argument("--dt-max", type=float, default=1e5)
    ap.add_argument("--factor", type=float, default=2 ** 0.25, help="dt ratio between solves")
    ap.add_argument("--fine-from", type=float, default=1e3,
                    help="above this dt the ratio is --fine-factor")
    ap.add_argument("--fine-factor", type=float, default=1.02)
    a = ap.parse_args()
    p = scenes.load(str(HERE / "scene.toml"), a.set)
    comm = MPI.COMM_WORLD
    sim = Simulation.from_scene(p, comm)
    model, problem, solver = sim.model, sim.problem, sim.initial_solver
    problem.reuse = None   # a fresh Jacobian at every Newton iteration and for the eigenvalue
    sim.compute_initial_state()
    sim.relax(log=print)
    e0 = model.helfrich_energy()
    rows, dt = [], 10.0
    while dt <= a.dt_max * (1 + 1e-12):
        model.dt.value = dt
        ok, its, _, fnorm = solver.solve()
        if not ok:
            rows.append(dict(dt=dt, converged=False, newton_its=its, energy="", min_abs_eig="",
                             eig_real="", det_sign=""))
            print(f"dt={dt:.4g}: SNES failed ({solver.snes.getConvergedReason()}) after {its} its")
            break
        mag, lam, sign = jacobian_info(problem)
        rows.append(dict(dt=dt, converged=True, newton_its=its, energy=model.helfrich_energy(),
                         min_abs_eig=mag, eig_real=lam.real, det_sign=sign))
        print(f"dt={dt:.4g}: its={its} E={rows[-1]['energy']:.6g} (E_n={e0:.6g}) "
              f"min|eig J|={mag:.3e} ({lam:.3e}) sign det J={sign:+d}", flush=True)
        dt *= a.fine_factor if dt >= a.fine_from else a.factor
    with open(a.out, "w", newline="") as f:
        w = csv.DictWriter(f, list(rows[0]))
        w.writeheader()
        w.writerows(rows)


if __name__ == "__main__":
    main()
