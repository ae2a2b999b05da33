"""The tension weights' normalisation on the relaxed sphere (results/flow/README.md, "a narrower
tension weight"): int w g_p(phi)|grad phi| dx against 4 pi R^2 for g_p = c_p (1 - phi^2)^p,
p = 1 (the model's b), 2, 3, at the tension rows' degree 3 + 2p and 4 above it.

    .venv/bin/python results/flow/modes_weight_norm.py [--h 1 0.5] [--R 10]

For P1 phi the coarea formula is exact (|grad phi| cell-constant): int g(phi)|grad phi| dx =
int_{-1}^{1} g(s) A(s) ds with A(s) the area of the level set phi = s, so each p measures a
g_p-weighted mean of the level sets' areas; the floor in |grad phi| adds the tails' part.
"""
import argparse
import math
import os

from mpi4py import MPI


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--h", type=float, nargs="+", default=[1.0, 0.5])
    ap.add_argument("--R", type=float, default=10.0)
    args = ap.parse_args()
    import ufl
    from dolfinx import fem

    import modes
    from dolfinx_pearl.model import TENSION_QUADRATURE_DEGREE, TENSION_WEIGHT_POWER
    from dolfinx_pearl.simulation import Simulation
    area = 4 * math.pi * args.R ** 2
    print("| h | p | c_p | int w g_p abs(grad phi) / 4 pi R^2 (degree 3 + 2p) | (degree 7 + 2p) |")
    print("|---|---|---|---|---|")
    for h in args.h:
        sim = Simulation.from_scene(modes.scene(args.R, h, 1.0, 1.0, 3.0), MPI.COMM_SELF)
        model = sim.model
        model.set_initial(modes.perturbed_sphere(args.R, 2, 0.0))
        sim.compute_initial_state()
        sim.relax(log=lambda *a: None)
        phi = ufl.split(model.u)[0]
        for p in (1, 2, 3):
            os.environ[TENSION_WEIGHT_POWER] = str(p)
            g = model.level_set_area_density(phi) if p == 1 else model._narrow_weight(phi)
            degree = TENSION_QUADRATURE_DEGREE + 2 * (p - 1)
            values = [model.assemble(fem.form(g * model._w * ufl.dx(metadata={"quadrature_degree": d})))
                      for d in (degree, degree + 4)]
            c_p = math.factorial(2 * p + 1) / (2 ** (2 * p + 1) * math.factorial(p) ** 2)
            print(f"| {h:g} | {p} | {c_p:.6g} | {values[0] / area:.6f} | {values[1] / area:.6f} |", flush=True)
        os.environ.pop(TENSION_WEIGHT_POWER)


if __name__ == "__main__":
    main()
