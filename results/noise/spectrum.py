"""The equilibrium height spectrum of a flat membrane with thermal noise against equipartition.

    .venv/bin/python results/noise/spectrum.py [--steps 1500] [--q 0.03 ... 0.3]   (about 25 min serial)

For each q (a decade, q eps = 0.03 ... 0.3): a flat line in the plane (coordinates cartesian2d,
fluctuations.flat_scene_overrides) in a box L = pi/q long, 12 eps high (the membrane 6 eps from
either wall), so q is its lowest mode; kT chosen for an rms amplitude of 0.2 eps (linear regime);
dt = 0.4 / lambda with lambda = (M kappa_F / 2) q^5 tanh(6 q) (sharp-interface model B with walls,
kappa_F = 4 sqrt2 eps^3 / 3 the rigidity in the units of F); backward Euler, fixed dt.  Measured:
<a_1^2> over the steps after the first 10 %, the step-to-step correlation r (lambda dt = 1/r - 1)
and backward Euler's stationary factor 2/(2 + lambda dt) from it.  Also, deterministically, the
rigidity kappa(q) = 4 dE / (a^2 q^4 L) of a prepared cosine mode of amplitude 0.5 (E the code's
Helfrich energy, whose units say kappa = 1).  Writes spectrum.csv (one row per q, appended: a
rerun skips the q already there) and spectrum.png.
"""
import argparse
import csv
import math
import pathlib
import time

import numpy as np
from mpi4py import MPI

from dolfinx_pearl import fluctuations as fl
from dolfinx_pearl import scenes, simulation

HERE = pathlib.Path(__file__).parent
HEIGHT, RMS = 12.0, 0.2
COLUMNS = ["q", "L", "kT", "dt", "steps", "var", "equipartition", "be_factor", "ratio", "ratio_kappa_q",
           "stat_error", "lag1", "lambda_dt", "kappa_q", "wall_s"]


def build(length, kT, t_end=0.0, dt=1.0):
    scene = scenes.load("tip-pearling", fl.flat_scene_overrides(length, HEIGHT, kT, t_end=t_end, dt=dt))
    return simulation.Simulation.from_scene(scene, MPI.COMM_WORLD)


def measured_kappa(q, length, amplitude=0.5):
    """4 (E(a) - E(0)) / (a^2 q^4 L) of the relaxed prepared mode (a measured from phi)."""
    sim = build(length, 0.0)
    mode = fl.HeightModes(sim.model, length, [1])
    out = []
    for a in (0.0, amplitude):
        sim.model.set_initial(fl.prepared_mode_phi(HEIGHT / 2, a, q, 1.0))
        sim.compute_initial_state()
        sim.relax(log=lambda m: None)
        out.append((mode()[0], sim.model.helfrich_energy()))
    (_, e0), (a1, e1) = out
    return 4.0 * (e1 - e0) / (a1 ** 2 * q ** 4 * length)


def noisy_spectrum(q, steps):
    length = math.pi / q
    kT = RMS ** 2 * q ** 4 * length / 2.0
    rate = 0.5 * (4.0 * math.sqrt(2.0) / 3.0) * q ** 5 * math.tanh(q * HEIGHT / 2)
    dt = 0.4 / rate
    sim = build(length, kT, t_end=steps * dt, dt=dt)
    sim.compute_initial_state()
    sim.relax(log=lambda m: None)
    mode = fl.HeightModes(sim.model, length, [1])
    stepper = sim.start_stepping(sim.model.assemble(sim.model.area_form))
    series = []
    t0 = time.perf_counter()
    stepper.run(lambda info: series.append(mode()[0]))
    a = np.array(series)[steps // 10:, None]
    r = float(fl.lag1_correlation(a)[0])
    var = float(np.mean(a ** 2))
    exact = float(fl.equipartition(kT, 1.0, q, length))
    factor = float(fl.backward_euler_factor(r))
    return dict(q=q, L=length, kT=kT, dt=dt, steps=steps, var=var, equipartition=exact, be_factor=factor,
                ratio=var / (exact * factor), lag1=r, lambda_dt=1.0 / r - 1.0,
                # the AR(1) estimate of the sample variance's relative error
                stat_error=math.sqrt(2.0 * (1 + r ** 2) / (len(a) * (1 - r ** 2))),
                wall_s=time.perf_counter() - t0)


def plot(rows):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    q = np.array([r["q"] for r in rows])
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(10, 4))
    norm = np.array([r["var"] / (r["be_factor"] * r["kT"]) for r in rows])
    err = norm * np.array([r["stat_error"] for r in rows])
    qq = np.geomspace(q.min() * 0.8, q.max() * 1.2, 50)
    ax.loglog(qq, 2.0 / (qq ** 4 * (math.pi / qq)), "k-", label=r"equipartition $2/(\kappa q^4 L)$, $\kappa=1$")
    ax.errorbar(q, norm, yerr=err, fmt="o", label=r"measured $\langle a_1^2\rangle / (kT\,f_{BE})$")
    ax.set_xlabel(r"$q\,\varepsilon$"); ax.set_ylabel(r"$\langle a^2\rangle / kT$"); ax.legend()
    bx.errorbar(q, [r["ratio"] for r in rows], yerr=[r["ratio"] * r["stat_error"] for r in rows],
                fmt="o", label=r"$\kappa = 1$ (derived)")
    bx.plot(q, [r["ratio_kappa_q"] for r in rows], "s", mfc="none", label=r"$\kappa(q)$ measured")
    bx.axhspan(0.85, 1.15, color="0.9"); bx.axhline(1.0, color="k", lw=0.8)
    bx.set_xscale("log"); bx.set_xlabel(r"$q\,\varepsilon$"); bx.set_ylabel("measured / equipartition")
    bx.legend()
    fig.tight_layout()
    fig.savefig(HERE / "spectrum.png", dpi=120)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=1500)
    ap.add_argument("--q", type=float, nargs="+", default=list(np.round(np.geomspace(0.03, 0.3, 6), 4)))
    args = ap.parse_args()
    out = HERE / "spectrum.csv"
    for q in args.q:
        if out.exists() and q in {float(r["q"]) for r in csv.DictReader(open(out))}:
            continue  # done (by an earlier or a concurrent run of this script)
        row = noisy_spectrum(q, args.steps)
        row["kappa_q"] = measured_kappa(q, row["L"])
        row["ratio_kappa_q"] = row["ratio"] * row["kappa_q"]
        if MPI.COMM_WORLD.rank == 0:
            new = not out.exists()
            with open(out, "a", newline="") as f:
                w = csv.DictWriter(f, fieldnames=COLUMNS)
                if new:
                    w.writeheader()
                w.writerow({k: (f"{row[k]:.6g}" if isinstance(row[k], float) else row[k]) for k in COLUMNS})
            print(" ".join(f"{k}={row[k]:.4g}" for k in COLUMNS), flush=True)
    if MPI.COMM_WORLD.rank == 0:
        plot([{k: float(v) for k, v in r.items()} for r in csv.DictReader(open(out))])


if __name__ == "__main__":
    main()
