"""The l = 2 shape mode of a perturbed sphere relaxing with Stokes flow and without (issue 16 §2,
a first number for the Milner-Safran comparison).

    .venv/bin/python results/flow/ell2_relaxation.py [--quick] [--mobility M] [--box L] [--eta E ...]

A sphere R = 10 (eps = 1, eps/R = 0.1, h = 0.5 at the membrane, C0 = 0, no area constraint) in a
box 60 x 30 (free-slip walls), its radius perturbed as R (1 + a P2(cos theta)), a = 0.03. The
amplitude is read from the quadrupole moment of the enclosed phase,
Q = int (1 - phi)/2 (2 z^2 - r^2) 2 pi r (linear in a), less that of the unperturbed sphere run
with the same dynamics on the same mesh (the discrete sphere is no exact equilibrium: it drifts
prolate, measured, Q_sphere from 15 to 310 over t = 35 with flow at eta = 0.5); its decay rate
is the slope of ln(Q - Q_sphere)(t), fitted over the run.  Backward Euler, fixed dt = 5.  Runs:
flow none, and stokes at the viscosities asked (default 0.5, 1, 2), each with its sphere.
Writes ell2_relaxation[...].csv (one row per run: the rate, the rate less the diffusive one,
that times eta R^3, the sharp-interface value, the model's stiffness over the sharp one) and
ell2_history[...].csv (Q, Q_sphere, E, E_sphere against t per run).

Sharp-interface reference: a fluid interface with bending rigidity kappa and no tension (area
free, as here without a constraint), equal viscosities inside and out.  Its l-mode restoring
normal stress is kappa (l-1) l (l+1) (l+2) / R^4 x the displacement, the tension gamma's
(l-1)(l+2)/R^2 with gamma_eff = kappa l (l+1) / R^2, and Taylor's drop relaxes its l = 2 mode at
40 (lam + 1) / ((2 lam + 3)(19 lam + 16)) x gamma / (eta R) (lam = 1: 16/35): rate
= (16/35) 6 kappa / (eta R^3) = 2.743 kappa / (eta R^3).  The two dissipation channels act in
parallel on the mode (its normal velocity is the sum of the advected and the diffusive one, each
linear in the force), so the flow's share of the rate is rate(stokes) - rate(none).  This is not
Milner-Safran's inextensible vesicle (that needs issue 16 §3's local constraint).
"""
import argparse
import csv
import math
import pathlib
import time

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
R, AMPLITUDE, DT = 10.0, 0.03, 5.0
RELAX = 5.0  # initial.relax (x eps^2 / M): the model's dynamics run that long before t = 0
SHARP_RATE = 16.0 / 35.0 * 6.0  # x kappa / (eta R^3)
# the bending energy of r = R (1 + a P2): (kappa/2) (l-1)(l+2) l (l+1) |u|^2, |u|^2 = a^2 4 pi / 5
SHARP_STIFFNESS = 0.5 * 24.0 * 4.0 * math.pi / 5.0  # x a^2 kappa


def scene(flow, eta, t_end, quick, mobility=1.0, box=60.0):
    from dolfinx_pearl import scenes
    h = 1.0 if quick else 0.5
    return scenes.resolve({
        "scene": {"name": f"ell2-{flow}-{eta:g}"},
        "geometry": dict(shape="sphere", radius=R, domain_length=box, domain_radius=box / 2),
        "mesh": dict(h=h, h_far=4.0 * h),
        "model": dict(eps=1.0, c0=0.0, flow=flow, viscosity=eta, mobility=mobility),
        "time": dict(t_end=t_end, dt=DT, dt_max=DT, scheme="be", adaptive="fixed"),
        "output": dict(progress=False)})


def perturbed_sphere(amplitude):
    """phi0(x): tanh of the (approximate) distance to r = R (1 + a P2(cos theta))."""
    def phi0(x):
        rho = np.sqrt(x[0] ** 2 + x[1] ** 2)
        c = x[0] / np.maximum(rho, 1e-12)
        return np.tanh((rho - R * (1.0 + amplitude * 0.5 * (3.0 * c ** 2 - 1.0))) / math.sqrt(2.0))
    return phi0


def quadrupole_form(model):
    import ufl
    from dolfinx import fem
    x = ufl.SpatialCoordinate(model.mesh)
    phi = ufl.split(model.u)[0]
    return fem.form(0.5 * (1 - phi) * (2 * x[0] ** 2 - x[1] ** 2) * model.coords.weight(x) * ufl.dx)


def run(flow, eta, t_end, args, amplitude=AMPLITUDE):
    """[(t, Q, Helfrich energy)] of one run (amplitude 0: the unperturbed sphere)."""
    from mpi4py import MPI

    from dolfinx_pearl.simulation import Simulation
    sim = Simulation.from_scene(scene(flow, eta, t_end, args.quick, args.mobility, args.box), MPI.COMM_WORLD)
    sim.model.set_initial(perturbed_sphere(amplitude))
    sim.compute_initial_state()
    sim.relax(log=print)
    q = quadrupole_form(sim.model)
    rows = [(0.0, sim.model.assemble(q), sim.model.helfrich_energy())]
    stepper = sim.start_stepping(None)
    stepper.run(lambda info: rows.append((stepper.t, sim.model.assemble(q), sim.model.helfrich_energy())))
    return rows


def fitted_rate(rows, sphere):
    t = np.array([r[0] for r in rows])
    q = np.array([r[1] - s[1] for r, s in zip(rows, sphere)])
    slope, _ = np.polyfit(t[1:], np.log(q[1:]), 1)  # from the first step on
    return -slope


def stiffness_ratio(rows, rate, sphere, mobility):
    """The model's l = 2 stiffness over the sharp one: (E - E_sphere) / (SHARP_STIFFNESS a^2) at
    t = 0, the amplitude a = AMPLITUDE exp(-rate RELAX / M) after the profile's relaxation."""
    a = AMPLITUDE * math.exp(-rate * RELAX / mobility)
    return (rows[0][2] - sphere[0][2]) / (SHARP_STIFFNESS * a ** 2)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="h = 1, a shorter run (a smoke test)")
    ap.add_argument("--mobility", type=float, default=1.0, help="model.mobility M (default 1)")
    ap.add_argument("--box", type=float, default=60.0, help="box length (its radius is half; default 60)")
    ap.add_argument("--eta", type=float, nargs="+", default=[0.5, 1.0, 2.0], help="viscosities with flow")
    args = ap.parse_args()
    t_end = 50.0 if args.quick else 300.0
    cases = [("none", 1.0)] + [("stokes", eta) for eta in args.eta]
    histories, spheres, rates = {}, {}, {}
    for flow, eta in cases:
        start = time.time()
        sphere = spheres[flow, eta] = run(flow, eta, t_end, args, amplitude=0.0)
        rows = histories[flow, eta] = run(flow, eta, t_end, args)
        rates[flow, eta] = fitted_rate(rows, sphere)
        energies = np.array([r[2] for r in rows])
        print(f"{flow} eta={eta:g}: rate {rates[flow, eta]:.5g}, energy non-increasing: "
              f"{bool(np.all(np.diff(energies) <= 1e-12 * energies[0]))}, {time.time() - start:.0f} s")
    suffix = ("_quick" if args.quick else "") + (f"_M{args.mobility:g}" if args.mobility != 1.0 else "") \
        + (f"_box{args.box:g}" if args.box != 60.0 else "") \
        + ("_eta" + "-".join(f"{e:g}" for e in args.eta) if args.eta != [0.5, 1.0, 2.0] else "")
    with open(HERE / f"ell2_relaxation{suffix}.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["flow", "eta", "rate", "rate_minus_diffusive", "flow_rate_x_eta_R3", "sharp_x_eta_R3",
                    "ratio_to_sharp", "stiffness_ratio"])
        diffusive = rates["none", 1.0]
        for (flow, eta), rate in rates.items():
            stiffness = stiffness_ratio(histories[flow, eta], rate, spheres[flow, eta], args.mobility)
            extra = rate - diffusive if flow == "stokes" else ""
            scaled = extra * eta * R ** 3 if flow == "stokes" else ""
            w.writerow([flow, eta, f"{rate:.6g}", extra if extra == "" else f"{extra:.6g}",
                        scaled if scaled == "" else f"{scaled:.5g}", f"{SHARP_RATE:.5g}",
                        scaled if scaled == "" else f"{scaled / SHARP_RATE:.4f}", f"{stiffness:.4f}"])
    with open(HERE / f"ell2_history{suffix}.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["flow", "eta", "t", "Q", "Q_sphere", "energy_helfrich", "energy_sphere"])
        for (flow, eta), rows in histories.items():
            for (t, q, e), (_, q_s, e_s) in zip(rows, spheres[flow, eta]):
                w.writerow([flow, eta, f"{t:g}", f"{q:.8g}", f"{q_s:.8g}", f"{e:.10g}", f"{e_s:.10g}"])


if __name__ == "__main__":
    main()
