"""The tension weights' normalisation on the relaxed sphere (results/flow/README.md, "a narrower
tension weight"): int w g_p(phi)|grad phi| dx against 4 pi R^2 for g_p = c_p (1 - phi^2)^p,
p = 1 (the model's b), 2, 3, at the tension rows' degree 3 + 2p and 4 above it.  Needs
results/flow/tension_weight.patch applied (README).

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
    import numpy as np
    import ufl
    from dolfinx import fem
    from scipy.integrate import quad

    import modes
    from dolfinx_pearl.markers import ContourModes
    from dolfinx_pearl.model import TENSION_QUADRATURE_DEGREE, TENSION_WEIGHT_POWER, weight_constant
    from dolfinx_pearl.simulation import Simulation
    area = 4 * math.pi * args.R ** 2
    print("| h | p | c_p | int w g_p abs(grad phi) / 4 pi R^2 (degree 3 + 2p) | (degree 7 + 2p) "
          "| without the floor, / A_0 | the tanh's 1 + <d^2>_p / r_0^2 |")
    print("|---|---|---|---|---|---|---|")
    for h in args.h:
        sim = Simulation.from_scene(modes.scene(args.R, h, 1.0, 1.0, 3.0), MPI.COMM_SELF)
        model = sim.model
        model.set_initial(modes.perturbed_sphere(args.R, 2, 0.0))
        sim.compute_initial_state()
        sim.relax(log=lambda *a: None)
        phi = ufl.split(model.u)[0]
        # the phi = 0 contour's area A_0 = 2 pi int r^2 d(cos theta) (a sphere's, to O(r'^2))
        contour = ContourModes(model, args.R)
        radii = contour.radii()
        area0 = 2 * math.pi * float(np.sum(contour.weights * radii ** 2))
        r0 = math.sqrt(area0 / (4 * math.pi))
        bare = ufl.sqrt(ufl.inner(ufl.grad(phi), ufl.grad(phi))) / ufl.sqrt(
            ufl.inner(ufl.grad(phi), ufl.grad(phi)) + model._grad_floor())
        for p in (1, 2, 3):
            os.environ[TENSION_WEIGHT_POWER] = str(p)
            g = model.level_set_area_density(phi) if p == 1 else model._narrow_weight(phi)
            degree = TENSION_QUADRATURE_DEGREE + 2 * (p - 1)
            values = [model.assemble(fem.form(g * model._w * ufl.dx(metadata={"quadrature_degree": d})))
                      for d in (degree, degree + 4)]
            no_floor = model.assemble(fem.form(g * bare * model._w * ufl.dx(metadata={"quadrature_degree": degree})))
            c_p = weight_constant(p)
            # the level sets of tanh(d / sqrt 2) at d = sqrt 2 atanh(s), weighted by g_p(s)
            d2 = quad(lambda s: c_p * (1 - s * s) ** p * 2 * math.atanh(s) ** 2, -1, 1)[0]
            print(f"| {h:g} | {p} | {c_p:.6g} | {values[0] / area:.6f} | {values[1] / area:.6f} "
                  f"| {no_floor / area0:.6f} | {1 + d2 / r0 ** 2:.6f} |", flush=True)
        print(f"h = {h:g}: r_0 = {r0:.5f} (the phi = 0 contour's mean, by its area)")
        os.environ.pop(TENSION_WEIGHT_POWER)


if __name__ == "__main__":
    main()
