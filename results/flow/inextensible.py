"""Local inextensibility (model.inextensible, issue 16 §3): an axisymmetric prolate vesicle
relaxing in a Stokes fluid, with the tension field and without.

    .venv/bin/python results/flow/inextensible.py RUN-SET [--out CSV]

A sphere R = 5 (eps = 1) perturbed to r = R (1 + a P2(cos theta)), a = 0.15 (a prolate
near-ellipsoid, axis ratio ~1.35) in a free-slip box z in [-10, 10], r <= 10, C0 = 0, no area constraint, eta = 1, backward Euler with fixed dt.  The sampled
tanh profile relaxes with the tension on at M = 1 for 5 eps^2/M (at the run's small M the
diffusion would relax the shape itself over 5 eps^2/M), then M is set to the run's; the
comparison without the tension ("released") starts from that same state and sets the tension's
regularisation x 1e30 (sigma -> 0).  Measured from the
start of the clock to t_end:

* total area: the model's A = int a[phi] (``area``) and the level-set area B = int b[phi]
  (the density the constraint weights: under advection d b/dt + div(u b) = b div_s u);
* local stretching: 41 Lagrangian markers on the phi = 0 contour moved with the computed u
  (dolfinx_pearl/markers.py): the largest relative area change of a band between neighbours;
  and |phi| at the markers (how far the contour has left them: the mobility and the
  discretisation of phi's advection).

Run sets (each appends rows to inextensible.csv unless --out is given):
  onoff   inextensible on, and released after the relaxation (M = 1e-2, h = 0.5, dt = 1, t = 10)
  on      the first only (the narrower tension weights: results/flow/README.md)
  mobility  M = 1e-1, 1e-3 (on; 1e-2 is the default's)
  etad    eta_d = 1e4, 1e8 (on; 1e6 is the default's): the regularisation's effect
  extension  the extension's weight zeta = 1e-3, 1e-1 (on; 1e-2 is the default's)
  dt      dt = 2, 0.5 (on; 1 is the default's)
  h       h = 1, 0.35 (on; 0.5 is the default's)
  eps     eps = 1, 0.7, 0.5 at h = eps / 2, R fixed (on; the profile relaxed over the same 5 time
          units at M = eps^2 for every eps, then M = 1e-2)
  eps-fine  eps = 0.7 at h = 0.245 (eps / h = 2.86, as h = 0.35 at eps = 1)
  bands   on and released: each band's stretching at t = 10 (inextensible_bands.csv)
"""
import argparse
import csv
import math
import pathlib
import time

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
R, AMPLITUDE = 5.0, 0.15
OFF = 1e30  # the regularisation's factor that switches the tension off after the relaxation
FIELDS = ["inextensible", "relax", "mobility", "dilational_viscosity", "extension", "markers", "dt", "eps", "h", "t_end",
          "area_change", "levelset_area_change", "max_stretching", "markers_area_change", "max_phi_at_markers",
          "energy_start", "energy_end", "wall_s", "levelset_constraint_change", "levelset_advected_change", "unknowns"]


def scene(inextensible, mobility, eta_d, dt, h, t_end, relax, eps=1.0):
    from dolfinx_pearl import scenes
    return scenes.resolve({
        "scene": {"name": "inextensible-prolate"},
        "geometry": dict(shape="sphere", radius=R, domain_length=20.0, domain_radius=10.0),
        "mesh": dict(h=h, h_far=max(2.0, 2 * h)),
        "model": dict(eps=eps, c0=0.0, flow="stokes", mobility=mobility, inextensible=inextensible,
                      dilational_viscosity=eta_d),
        "initial": dict(relax=relax),
        "time": dict(t_end=t_end, dt=dt, dt_max=dt, scheme="be", adaptive="fixed"),
        "output": dict(progress=False)})


def prolate(amplitude=AMPLITUDE, eps=1.0):
    def phi0(x):
        rho = np.sqrt(x[0] ** 2 + x[1] ** 2)
        c = x[0] / np.maximum(rho, 1e-12)
        return np.tanh((rho - R * (1.0 + amplitude * 0.5 * (3.0 * c ** 2 - 1.0))) / (math.sqrt(2.0) * eps))
    return phi0


def run(inextensible="on", mobility=1e-2, eta_d=1e6, dt=1.0, h=0.5, t_end=10.0, relax=5.0, log=print,
        extension=None, markers=41, eps=1.0):
    """One run's row (FIELDS).  inextensible: "on"; "released" (built and on while the profile
    relaxes, so the start is the "on" run's, then sigma -> 0 by a regularisation x OFF); "off"
    (model.inextensible = false: needs a short relax, or the shape relaxes with it)."""
    import ufl
    from dolfinx import fem
    from mpi4py import MPI

    from dolfinx_pearl.markers import MembraneMarkers
    from dolfinx_pearl.model import TENSION_EXTENSION
    from dolfinx_pearl.simulation import Simulation
    start = time.time()
    # the profile relaxes at M = eps^2: over relax x eps^2 / M = relax time units whatever eps,
    # so every eps starts the clock after the same time of flow
    sim = Simulation.from_scene(scene(inextensible != "off", eps ** 2, eta_d, dt, h, t_end, relax, eps),
                                MPI.COMM_SELF)
    model = sim.model
    model.set_initial(prolate(eps=eps))
    sim.compute_initial_state()
    sim.relax(log=lambda line: None)
    levelset = fem.form(model._integral(model.level_set_area_density(ufl.split(model.u)[0])))
    rates = [fem.form(f * model._w * model._tension_dx(1)) for f in levelset_rates(model)] if model.inextensible else []
    markers = MembraneMarkers(model, markers)
    n_markers = len(markers.X)
    a0, b0, e0 = model.assemble(model.area_form), model.assemble(levelset), model.helfrich_energy()
    model.mobility.value = mobility  # the profile relaxed at M = 1 (relax x eps^2 / 1), the run at M
    if extension is not None:
        model.tension_extension.value *= extension / TENSION_EXTENSION
    if inextensible == "released":
        model.tension_regularisation.value *= OFF
    stepper = sim.start_stepping(None)
    worst, last_t, changes = [0.0], [0.0], np.zeros(len(rates)) if rates else np.full(2, np.nan)

    def on_step(info):
        dt_step = stepper.t - last_t[0]
        markers.advance(dt_step)
        last_t[0] = stepper.t
        worst[0] = max(worst[0], float(np.abs(markers.stretching()).max()))
        if rates:
            changes[:] += [dt_step * model.assemble(f) / b0 for f in rates]
    stepper.run(on_step)
    row = dict(inextensible=inextensible, relax=relax, mobility=mobility, dilational_viscosity=eta_d,
               extension=float(extension or TENSION_EXTENSION), markers=n_markers, dt=dt, h=h,
               t_end=t_end, area_change=model.assemble(model.area_form) / a0 - 1,
               levelset_area_change=model.assemble(levelset) / b0 - 1, max_stretching=worst[0],
               markers_area_change=markers.band_areas().sum() / markers.areas0.sum() - 1,
               max_phi_at_markers=float(np.abs(markers.phi_at()).max()), energy_start=e0,
               energy_end=model.helfrich_energy(), wall_s=round(time.time() - start, 1),
               levelset_constraint_change=changes[0], levelset_advected_change=changes[1], eps=eps,
               unknowns=sum(model.unknowns_per_field().values()))
    row["bands"] = markers.stretching()  # the last state's, band by band (the "bands" set)
    log(" ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in row.items() if k != "bands"))
    return row


def levelset_rates(model):
    """Two rates of the level-set area B = int b w (integrands, P1 phi): what the constraint row
    holds at zero, int b div_s u w (= the regularisation's c(sigma, 1)), and B's rate if phi
    were carried by u exactly within each cell, int b'(phi)[-u.grad phi] w (grad phi is constant
    on a cell).  Against B's actual change they split its drift: the first gap is b's jumps
    across facets (|grad phi| is P0), the rest the discrete transport of phi (the lumped P1
    update of phi's advection) and the diffusion M."""
    import ufl
    fields = ufl.split(model.u)
    phi, u = fields[0], fields[model.field_names.index("velocity")]
    grad_phi = ufl.grad(phi)
    g = ufl.sqrt(ufl.inner(grad_phi, grad_phi) + model._grad_floor())
    carried = -ufl.dot(u, grad_phi)  # d phi / dt under advection
    advected = -1.5 * phi * g * carried + 0.75 * (1 - phi ** 2) * ufl.dot(grad_phi, ufl.grad(carried)) / g
    return [model.level_set_rate, advected]


SETS = {
    "onoff": [dict(inextensible="on"), dict(inextensible="released")],
    "on": [dict(inextensible="on")],  # the weight study (tension_weight.patch, README)
    "extension": [dict(extension=k) for k in (1e-3, 1e-1)],
    "mobility": [dict(mobility=m) for m in (1e-1, 1e-3)],
    "etad": [dict(eta_d=e) for e in (1e4, 1e8)],
    "dt": [dict(dt=d) for d in (2.0, 0.5)],
    "h": [dict(h=hh) for hh in (1.0, 0.35)],
    "eps": [dict(eps=e, h=e / 2) for e in (1.0, 0.7, 0.5)],  # R fixed, eps / h = 2
    "eps-fine": [dict(eps=0.7, h=0.245)],  # eps / h = 2.86, the h set's finest ratio
}


def bands():
    """inextensible_bands.csv: each band's stretching at t = 10, tension on and released, and
    the on-run's projection on the released pattern (the smooth part it keeps)."""
    on, off = (run(inextensible=k)["bands"] for k in ("on", "released"))
    off_c = off - off.mean()
    share = float((on - on.mean()) @ off_c / (off_c @ off_c))
    scatter = float(np.sqrt(np.mean((on - on.mean() - share * off_c) ** 2)))
    print(f"on = {share:.4f} x released's pattern + scatter of rms {scatter:.3g}")
    with open(HERE / "inextensible_bands.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["band", "stretching_on", "stretching_released"])
        for i, (a, b) in enumerate(zip(on, off)):
            w.writerow([i, f"{a:.6g}", f"{b:.6g}"])
        w.writerow(["projection_on_released", f"{share:.6g}", ""])
        w.writerow(["scatter_rms", f"{scatter:.6g}", ""])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("sets", nargs="+", choices=sorted(SETS) + ["bands"])
    ap.add_argument("--out", default=str(HERE / "inextensible.csv"))
    args = ap.parse_args()
    out = pathlib.Path(args.out)
    new = not out.exists()
    with open(out, "a", newline="") as f:
        w = csv.DictWriter(f, fieldnames=FIELDS)
        if new:
            w.writeheader()
        for name in args.sets:
            if name == "bands":
                bands()
                continue
            for kwargs in SETS[name]:
                w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v)
                            for k, v in run(**kwargs).items() if k != "bands"})
                f.flush()


if __name__ == "__main__":
    main()
