"""The tension across the membrane with the tension rows' weight g_p |grad phi| (results/flow/
README.md, "a narrower tension weight"): l = 4 of modes.py (R = 10, h = 1, a = 0.02, its
schedule) after 3 steps, sigma and the stress density g_p(phi) sigma on the ray theta = 0 (the
pole, a_4's largest) through the membrane, for p = 1 and 3.  Needs
results/flow/tension_weight.patch applied (README).

    .venv/bin/python results/flow/modes_weight_profile.py [--h 1] [--steps 3] [--out CSV]
                                                       # -> modes_weight_profile.csv

If the tension space resolves the band, every g > 0 holds the same constraint (div_s u = 0 on
each level set) and sigma absorbs the weight: g_3 sigma_3 = g_1 sigma_1, the same stress on the
fluid; only the regularisation c, which does not scale with g, tells the weights apart.
"""
import argparse
import csv
import os
import pathlib

import numpy as np
from mpi4py import MPI

from dolfinx_pearl.model import TENSION_WEIGHT_POWER, weight_constant

HERE = pathlib.Path(__file__).resolve().parent


def profile(p, R, h, steps):
    """(phi, s sigma) on the pole's ray, r = R - 4 .. R + 4, after ``steps`` steps."""
    import modes
    from dolfinx_pearl import compat
    from dolfinx_pearl.shapes import helfrich_scale
    from dolfinx_pearl.simulation import Simulation
    os.environ[TENSION_WEIGHT_POWER] = str(p)
    dt = 0.3 / modes.sharp_rate(4, 0.0, R) / 10
    sim = Simulation.from_scene(modes.scene(R, h, dt, steps * dt, 3.0), MPI.COMM_SELF)
    model = sim.model
    model.set_initial(modes.perturbed_sphere(R, 4, 0.02))
    sim.compute_initial_state()
    sim.relax(log=lambda *a: None)
    model.mobility.value = 1e-2
    sim.start_stepping(None).run(lambda info: None)
    z = np.linspace(R - 4, R + 4, 161)
    ray = np.column_stack([z, 0 * z, 0 * z])
    values = [compat.evaluate_at_points(model.u.sub(model.field_names.index(k)).collapse(), ray)[:, 0]
              for k in ("phi", "tension")]
    os.environ.pop(TENSION_WEIGHT_POWER)
    return z, values[0], helfrich_scale(model.eps) * values[1]


def g(p, phi):
    return weight_constant(p) * (1 - phi ** 2) ** p


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--h", type=float, default=1.0)
    ap.add_argument("--steps", type=int, default=3)
    ap.add_argument("--out", default=str(HERE / "modes_weight_profile.csv"))
    args = ap.parse_args()
    R = 10.0
    runs = {p: profile(p, R, args.h, args.steps) for p in (1, 3)}
    z = runs[1][0]
    with open(args.out, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["z", "phi_p1", "tension_p1", "stress_p1", "phi_p3", "tension_p3", "stress_p3"])
        for k in range(len(z)):
            w.writerow([f"{z[k]:.4g}"] + [f"{v:.6g}" for p in (1, 3)
                       for v in (runs[p][1][k], runs[p][2][k], g(p, runs[p][1][k]) * runs[p][2][k])])
    print("| phi (p = 1) | sigma_1 | sigma_3 | g_1 sigma_1 | g_3 sigma_3 |")
    print("|---|---|---|---|---|")
    for k in range(0, len(z), 8):
        (_, f1, s1), (_, f3, s3) = ((r[0][k], r[1][k], r[2][k]) for r in (runs[1], runs[3]))
        print(f"| {f1:.3f} | {s1:.4g} | {s3:.4g} | {g(1, f1) * s1:.4g} | {g(3, f3) * s3:.4g} |")


if __name__ == "__main__":
    main()
