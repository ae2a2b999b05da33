"""Shape-mode relaxation of a quasi-spherical vesicle with Stokes flow and local inextensibility
against Milner & Safran (1987) (issue 16 §2).

    .venv/bin/python results/flow/modes.py --ell 2 3 4 [--R 10] [--h 0.5] [--dt-scale 1] [--box 3]
                                           [--eta-d 1e6] [--zeta 1e-2] [--mobility 1e-2]
                                           [--sphere] [--out CSV] [--history CSV]

A sphere R (eps = 1, so eps/R = 1/R), C0 = 0, one fluid eta = 1 inside and out,
model.flow = "stokes" with model.inextensible (the membrane locally inextensible, as in
Milner-Safran), area_constraint none, the volume closed (the flow is divergence-free and the
box's walls free-slip), its radius perturbed as r = R (1 + a P_l(cos theta)).  The mesh is fine
(h) only in a band of 5 eps about the sphere (geometry.shape = spheres, fine_band), h_far = 4 h
(capped at 2.5) elsewhere, in a box |z| <= box R, r <= box R.  The sampled profile relaxes for
5 eps^2 at M = 1 (flow and tension on), then M = 1e-2 (the diffusive channel: ~0.3 % of the
l = 2 rate) and the clock starts.

Measured each step: the amplitude a_l(t) = (2l+1)/2 int_{-1}^{1} (r(x)/R - 1) P_l(x) dx of the
phi = 0 contour r(theta) (found on 48 Gauss-Legendre rays in x = cos theta: markers.ContourModes), and the mean
membrane tension sigma_bar = s int w b sigma / int w b x R^2 / kappa (b the level-set area
density, s = helfrich_scale: the tension in kappa / length^2).  ``--sphere``: the unperturbed
sphere on the same mesh as a control (its a_l(t) is the discretisation's drift).  The
dissipation budget each step: viscous, the tension's regularisation c(sigma, sigma) and the
diffusive (their sum is the energy's decrease per time); ``--eta-d``, ``--zeta``, ``--mobility``:
the dilational viscosity, the tension's extension weight and M once the clock starts.

Rates: backward Euler decays a linear mode by 1 / (1 + Gamma dt) per step, so the rate is
(a_n / a_{n+1} - 1) / dt step by step (``rate_be``); the fit is the least-squares slope of
ln a_l over the steps, turned into Gamma the same way.

Sharp reference (Milner & Safran 1987, PRA 36, 4371, eq. for equal viscosities inside and
out; Seifert, Adv. Phys. 46, 13 (1997), eq. 5.13-5.16):

    Gamma_l = kappa / (eta R^3) (l-1) l (l+1) (l+2) [l (l+1) + sigma_bar] / ((2l+1)(2l^2+2l-1))

with sigma_bar = sigma R^2 / kappa the (mean) tension, compared at the measured sigma_bar.
"""
import argparse
import csv
import math
import pathlib
import time

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
FIELDS = ["ell", "R", "eps_over_R", "h", "dt", "box", "amplitude", "t_end", "mobility", "steps",
          "a0", "a_end", "rate_fit", "sigma_bar_mean", "sharp_at_sigma", "ratio_fit",
          "sharp_sigma0", "stiffness_ratio", "ratio_to_stiffness", "wall_s"]


def sharp_rate(ell, sigma_bar=0.0, R=1.0, eta=1.0, kappa=1.0):
    """Milner-Safran, equal viscosities: the relaxation rate of the l-mode."""
    l = ell
    return (kappa / (eta * R ** 3) * (l - 1) * l * (l + 1) * (l + 2) * (l * (l + 1) + sigma_bar)
            / ((2 * l + 1) * (2 * l * l + 2 * l - 1)))


def scene(R, h, dt, t_end, box, mobility=1.0, eta=1.0, eta_d=1e6):
    from dolfinx_pearl import scenes
    return scenes.resolve({
        "scene": {"name": "modes"},
        "geometry": dict(shape="spheres", radii=[R], domain_length=2 * box * R, domain_radius=box * R,
                         fine_band=5.0),
        "mesh": dict(h=h, h_far=min(2.5, 4 * h)),
        "model": dict(eps=1.0, c0=0.0, flow="stokes", viscosity=eta, mobility=mobility, inextensible=True,
                   dilational_viscosity=eta_d),
        "initial": dict(relax=5.0),
        "time": dict(t_end=t_end, dt=dt, dt_max=dt, scheme="be", adaptive="fixed"),
        "output": dict(progress=False)})


def perturbed_sphere(R, ell, amplitude):
    from dolfinx_pearl.markers import legendre

    def phi0(x):
        rho = np.sqrt(x[0] ** 2 + x[1] ** 2)
        c = x[0] / np.maximum(rho, 1e-12)
        return np.tanh((rho - R * (1.0 + amplitude * legendre(ell, c))) / math.sqrt(2.0))
    return phi0


def run(ell, R, h, dt, t_end, box, amplitude, mobility=1e-2, eta_d=1e6, zeta=None, log=print):
    """[(t, {l: a_l}, sigma_bar, E, budget)] of one run (amplitude 0: the sphere control);
    budget: the dissipation rates at the step's end state (viscous, regularisation c(sigma, sigma),
    diffusive), in kappa / time.  zeta: the tension's extension weight (None: the model's)."""
    from mpi4py import MPI

    from dolfinx_pearl.markers import ContourModes
    from dolfinx_pearl.model import TENSION_EXTENSION
    from dolfinx_pearl.simulation import Simulation
    sim = Simulation.from_scene(scene(R, h, dt, t_end, box, eta_d=eta_d), MPI.COMM_SELF)
    model = sim.model
    if zeta is not None:
        model.tension_extension.value *= zeta / TENSION_EXTENSION
    model.set_initial(perturbed_sphere(R, ell, amplitude))
    sim.compute_initial_state()
    sim.relax(log=log)
    model.mobility.value = mobility
    tension_forms, budget_forms = diagnostics(model)
    contour = ContourModes(model, R)
    ells = (2, 3, 4)

    def sample(t):
        num, den = (model.assemble(f) for f in tension_forms)
        budget = {k: model.assemble(f) for k, f in budget_forms.items()}
        return (t, contour.amplitudes(ells), num / den * R ** 2, model.helfrich_energy(), budget)
    rows = [sample(0.0)]
    stepper = sim.start_stepping(None)
    stepper.run(lambda info: rows.append(sample(stepper.t)))
    n_dofs = sum(model.unknowns_per_field().values())
    log(f"l={ell} R={R:g} h={h:g} dt={dt:g}: {len(rows) - 1} steps, {n_dofs} unknowns")
    return rows


def diagnostics(model):
    """The forms of the mean tension (int w b s sigma, int w b: kappa / length^2) and of the
    dissipation rates whose sum is the energy's decrease per time (tests/test_inextensible.py:
    the discrete power is -dt x their sum): viscous int w eta 2 D:D, the tension's
    regularisation c(sigma, sigma) (= the tension's power), diffusive int w s M |grad mu|^2."""
    import ufl
    from dolfinx import fem

    from dolfinx_pearl import flow
    from dolfinx_pearl.shapes import helfrich_scale
    fields = ufl.split(model.u)
    phi, mu = fields[0], fields[2]
    u = fields[model.field_names.index("velocity")]
    sigma = fields[model.field_names.index("tension")]
    b = model.level_set_area_density(phi)
    x = ufl.SpatialCoordinate(model.mesh)
    s, eps = helfrich_scale(model.eps), model.eps
    grad_sigma2 = eps ** 2 * ufl.inner(ufl.grad(sigma), ufl.grad(sigma))
    tension = [fem.form(model._integral(s * b * sigma)), fem.form(model._integral(b))]
    budget = dict(
        viscous=model._integral(model.p.model.viscosity * flow.dissipation(model.coords, x, u, u)),
        regularisation=model._integral(s * (model.tension_regularisation * (sigma ** 2 + grad_sigma2)
                                            + model.tension_extension * phi ** 2 * grad_sigma2)),
        diffusive=model._integral(s * model.mobility * ufl.inner(ufl.grad(mu), ufl.grad(mu))))
    return tension, {k: fem.form(f) for k, f in budget.items()}


def use_radial_normal():
    """Diagnostic: the tension rows with the unperturbed sphere's normal x/|x| in place of the
    P1 field's grad phi/|grad phi| (whose direction errs by O(h/eps) off the profile's
    inflection).  To linear order in the amplitude the constraint is the same (u is O(a)); the
    mean tension's normal force on the mode (O(sigma_bar a)) is not."""
    import ufl

    from dolfinx_pearl import flow
    exact = flow.surface_divergence

    def radial(coords, x, u, n):
        return exact(coords, x, u, x / ufl.sqrt(ufl.inner(x, x)))
    flow.surface_divergence = radial


def be_rates(t, a):
    """Step-by-step backward-Euler rates (a_n / a_{n+1} - 1) / dt."""
    return (a[:-1] / a[1:] - 1.0) / np.diff(t)


def sharp_stiffness(ell, R=1.0, kappa=1.0):
    """E = E_sphere + K a^2 for r = R (1 + a P_l): K = (kappa/2)(l-1) l (l+1)(l+2) 4 pi / (2l+1)
    (the bending energy of the mode, Helfrich with C0 = 0; |u_l0|^2 = a^2 4 pi / (2l+1))."""
    return 0.5 * kappa * (ell - 1) * ell * (ell + 1) * (ell + 2) * 4 * math.pi / (2 * ell + 1)


def fit_rate(t, a):
    """Least-squares slope of ln a over the steps, as a BE rate (exp(k dt) - 1) / dt."""
    dt = float(np.mean(np.diff(t)))
    k = -np.polyfit(t, np.log(a), 1)[0]
    return (math.exp(k * dt) - 1.0) / dt


def write_sphere(path, ell, args, dt, rows):
    """The unperturbed sphere's history (ell = 0 rows: the schedule's l in the dt column only)."""
    new = not path.exists()
    with open(path, "a", newline="") as f:
        w = csv.writer(f)
        if new:
            w.writerow(["R", "h", "dt", "box", "t", "a2", "a3", "a4", "sigma_bar", "energy"])
        for t, a, sig, e, _ in rows:
            w.writerow([args.R, args.h, f"{dt:.5g}", args.box, f"{t:.6g}"] + [f"{a[l]:.8g}" for l in (2, 3, 4)]
                       + [f"{sig:.6g}", f"{e:.10g}"])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--ell", type=int, nargs="+", default=[2, 3, 4])
    ap.add_argument("--R", type=float, default=10.0)
    ap.add_argument("--h", type=float, default=0.5)
    ap.add_argument("--box", type=float, default=3.0, help="half box length and radius / R")
    ap.add_argument("--amplitude", type=float, default=0.02)
    ap.add_argument("--decay", type=float, default=0.6, help="t_end x the sharp rate")
    ap.add_argument("--dt-scale", type=float, default=1.0, help="dt = dt-scale x 0.03 / sharp rate")
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--sphere", action="store_true", help="also the unperturbed control (l = max)")
    ap.add_argument("--sphere-only", action="store_true",
                    help="only the unperturbed control, on the first --ell's schedule (its history)")
    ap.add_argument("--eta-d", type=float, default=1e6, help="model.dilational_viscosity")
    ap.add_argument("--zeta", type=float, default=None, help="the tension's extension weight (model: 1e-2)")
    ap.add_argument("--mobility", type=float, default=1e-2, help="M once the clock starts")
    ap.add_argument("--radial-normal", action="store_true",
                    help="diagnostic: the tension rows' n = x/|x| (the sphere's) instead of grad phi/|grad phi|")
    ap.add_argument("--out", default=str(HERE / "modes.csv"))
    ap.add_argument("--history", default=str(HERE / "modes_history.csv"))
    args = ap.parse_args()
    out, hist = pathlib.Path(args.out), pathlib.Path(args.history)
    if args.radial_normal:
        use_radial_normal()
    for ell in args.ell:
        start = time.time()
        rate0 = sharp_rate(ell, 0.0, args.R)
        dt = args.dt_scale * args.decay / rate0 / args.steps
        t_end = args.decay / rate0
        if args.sphere_only:
            write_sphere(hist, ell, args, dt, run(ell, args.R, args.h, dt, t_end, args.box, 0.0))
            return
        options = dict(mobility=args.mobility, eta_d=args.eta_d, zeta=args.zeta)
        rows = run(ell, args.R, args.h, dt, t_end, args.box, args.amplitude, **options)
        sphere = run(ell, args.R, args.h, dt, t_end, args.box, 0.0, **options) if args.sphere else None
        t = np.array([r[0] for r in rows])
        a = np.array([r[1][ell] for r in rows])
        if sphere is not None:
            a = a - np.array([r[1][ell] for r in sphere])
        sig = np.array([r[2] for r in rows])
        rate = fit_rate(t, a)
        sharp = sharp_rate(ell, float(sig.mean()), args.R)
        # the model's own stiffness: the slope of E against a^2 over the run (the area is held,
        # so no area-proportional energy enters), over the sharp bending stiffness
        energy = np.array([r[3] for r in rows])
        stiffness = np.polyfit(a ** 2, energy, 1)[0] / sharp_stiffness(ell)
        # the sharp rate with the model's bending stiffness (the tension's part unscaled)
        sharp_f = sharp_rate(ell, float(sig.mean()) / stiffness, args.R) * stiffness
        row = dict(ell=ell, R=args.R, eps_over_R=1 / args.R, h=args.h, dt=f"{dt:.5g}", box=args.box,
                   amplitude=args.amplitude, t_end=f"{t_end:.5g}", mobility=args.mobility, steps=len(t) - 1,
                   a0=f"{a[0]:.6g}", a_end=f"{a[-1]:.6g}", rate_fit=f"{rate:.6g}",
                   sigma_bar_mean=f"{sig.mean():.4g}", sharp_at_sigma=f"{sharp:.6g}",
                   ratio_fit=f"{rate / sharp:.4f}", sharp_sigma0=f"{rate0:.6g}",
                   stiffness_ratio=f"{stiffness:.4f}", ratio_to_stiffness=f"{rate / sharp_f:.4f}", wall_s=round(time.time() - start))
        print(row, flush=True)
        new = not out.exists()
        with open(out, "a", newline="") as f:
            w = csv.DictWriter(f, fieldnames=FIELDS)
            if new:
                w.writeheader()
            w.writerow(row)
        write_history(hist, ell, args, dt, rows, sphere, be_rates(t, a))


HISTORY = ["ell", "R", "h", "dt", "box", "t", "a2", "a3", "a4", "sigma_bar", "energy", "a_ell_sphere",
           "rate_be", "sharp_at_sigma", "eta_d", "zeta", "mobility", "viscous", "regularisation", "diffusive"]


def write_history(path, ell, args, dt, rows, sphere, rates):
    """One row per step: the amplitudes, mean tension, energy, the step's BE rate and the
    dissipation budget (the options' columns: the runs of one file are told apart by them)."""
    new = not path.exists()
    if not new and open(path).readline().strip().split(",") != HISTORY:
        raise SystemExit(f"{path}: another column layout; give --history a new file")
    rates = np.concatenate([[np.nan], rates])
    with open(path, "a", newline="") as f:
        w = csv.writer(f)
        if new:
            w.writerow(HISTORY)
        for step, (t, a, sig, e, budget) in enumerate(rows):
            w.writerow([ell, args.R, args.h, f"{dt:.5g}", args.box, f"{t:.6g}"]
                       + [f"{a[l]:.8g}" for l in (2, 3, 4)] + [f"{sig:.6g}", f"{e:.10g}",
                       f"{sphere[step][1][ell]:.6g}" if sphere else "", f"{rates[step]:.6g}",
                       f"{sharp_rate(ell, sig, args.R):.6g}", f"{args.eta_d:g}",
                       f"{args.zeta if args.zeta is not None else 0.01:g}", f"{args.mobility:g}"]
                      + [f"{budget[key]:.6g}" for key in ("viscous", "regularisation", "diffusive")])


if __name__ == "__main__":
    main()
