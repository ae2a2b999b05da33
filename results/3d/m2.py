"""A non-axisymmetric (m = 2) perturbation of a tube in 3D (issue 15 section 2), against the
same mode in an independent discretisation and against the axisymmetric (m = 0) modes.

* ``slab``: a straight tube r0 = 5 (no cap, mirror planes at both ends: the field is
  z-invariant), eps = 1, C0 lambda = 0.68, perturbed to r = r0 (1 + a cos 2 theta), a = 0.05,
  in the 3D quarter domain.  A z-invariant field of the 3D model obeys the 2D model in the
  cross-section (the Laplacian loses d2/dz2, F = L_z x the 2D F), so the same run in
  geometry.coordinates = "cartesian2d" (a disk, the half plane with its mirror line) is the
  m = 2, k = 0 mode of the same cylinder, discretised on triangles instead of tetrahedra: the
  3D mode rate must match it.  2D is also run at h = eps/2, eps/4 (convergence).
* ``axisym``: the m = 0 modes of the same open tube, r = r0 (1 + a cos(pi z / L)) with mirror
  ends (half a wavelength in the domain, k = pi / L), axisymmetric, for a few L: the pearling
  growth rate sigma(k) to set the m = 2 rate against.

The amplitude is measured from the field, a = int chi cos(m theta) / int chi with chi = (1 - phi)/2
(for r = R (1 + a cos 2 theta): int chi cos 2 theta dA = pi a R^2 + O(a^3), int chi dA = pi R^2 +
O(a^2)); for m = 0, a = int chi cos(pi z / L) / int chi x (something of order 1, the same at
every t), and the rate is the slope of ln|a| over t.  Writes m2.csv (every step of every run),
m2_rates.csv, m2.png.
Run: ./run.sh py --help >/dev/null && .venv/bin/python results/3d/m2.py [slab|axisym|plot ...]
"""
import csv
import math
import pathlib
import sys
import time

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
R0, EPS, AMPLITUDE = 5.0, 1.0, 0.05
SLAB_LENGTH = 4.0          # z extent of the 3D slab (the field is z-invariant: any length)
BOX = 12.0                 # domain radius (3D) / half box (2D)


def _base(coordinates, h, t_end, dt_max):
    return {
        "scene": {"name": f"m2-{coordinates}"},
        "model": dict(eps=EPS, c0="0.68/lambda", area_constraint="none"),
        "boundary": dict(base="closed"),
        "mesh": dict(h=h, h_far=2.0),
        "time": dict(t_end=t_end, dt=dt_max, dt_max=dt_max, adaptive="fixed"),
        "output": dict(progress=False)}


def slab_scene(coordinates, h, t_end, dt_max, c0=None):
    from dolfinx_pearl import scenes
    d = _base(coordinates, h, t_end, dt_max)
    if coordinates == "3d":
        d["geometry"] = dict(shape="tube", coordinates="3d", symmetry="quarter", cap=False, radius=R0,
                             length=SLAB_LENGTH, domain_length=SLAB_LENGTH, domain_radius=BOX,
                             fine_radius=R0 + 4.0)
    else:  # the cross-section: a disk in the (x0, x1) half plane
        d["geometry"] = dict(shape="sphere", coordinates="cartesian2d", radius=R0,
                             domain_length=2 * BOX, domain_radius=BOX, fine_margin=4.0)
        d["model"]["c0"] = c0  # the 3D tube's C0 in 1/length: the same cylinder
    return scenes.resolve(d)


def axisym_scene(length, h, t_end, dt_max):
    from dolfinx_pearl import scenes
    d = _base("axisymmetric", h, t_end, dt_max)
    d["geometry"] = dict(shape="tube", cap=False, radius=R0, length=length, domain_length=length,
                         domain_radius=BOX, fine_radius=R0 + 4.0)
    return scenes.resolve(d)


def m2_shape(sign):
    """phi0 of r = R0 (1 + sign a cos 2 theta) about the tube's axis (3D: z = x[2]; 2D: the disk's
    centre, theta from the x0 axis)."""
    def phi0(x):
        u, v = (x[0], x[1])
        r = np.sqrt(u ** 2 + v ** 2)
        cos2 = (u ** 2 - v ** 2) / np.maximum(r ** 2, 1e-300)
        return np.tanh((r - R0 * (1.0 + sign * AMPLITUDE * cos2)) / (math.sqrt(2.0) * EPS))
    return phi0


def m0_shape(length, sign):
    def phi0(x):
        z, r = x[0], x[1]
        return np.tanh((r - R0 * (1.0 + sign * AMPLITUDE * np.cos(math.pi * z / length))) / (math.sqrt(2.0) * EPS))
    return phi0


def run(name, scene, shape, weight_of):
    """The scene from shape(+a) and from shape(-a), at the same fixed steps: the mode is the odd
    part (a+ - a-)/2, which cancels what the mesh itself imprints on the measure (a pure
    cylinder on the 3D quarter mesh at h = eps drifts to a = +0.02: the mesh's own cos 2 theta)
    to first order; the even part (a+ + a-)/2 is that imprint ("bias")."""
    plus, minus = (_run(scene, shape(s), weight_of) for s in (1.0, -1.0))
    rows = [dict(run=name, t=p["t"], amplitude=(p["a"] - m["a"]) / 2, bias=(p["a"] + m["a"]) / 2,
                 energy=p["energy"]) for p, m in zip(plus, minus)]
    print(f"{name}: {len(rows) - 1} steps, a {rows[0]['amplitude']:.4g} -> {rows[-1]['amplitude']:.4g} "
          f"(bias {rows[-1]['bias']:.3g}) at t = {rows[-1]['t']:.4g}, unknowns {plus[0]['n']}", flush=True)
    return rows


def _run(scene, phi0, weight_of):
    """Step the scene from phi0; record a(t) = int chi w / int chi (w = weight_of(x), UFL)."""
    import ufl
    from dolfinx import fem
    from mpi4py import MPI

    from dolfinx_pearl.simulation import Simulation
    start = time.time()
    sim = Simulation.from_scene(scene, MPI.COMM_SELF)
    model = sim.model
    model.set_initial(phi0)
    sim.compute_initial_state()
    phi = ufl.split(model.u)[0]
    chi = (1 - phi) / 2
    x = ufl.SpatialCoordinate(model.mesh)
    moment = fem.form(model._integral(chi * weight_of(x)))
    mass = fem.form(model._integral(chi))
    rows = []

    def record(t):
        rows.append(dict(t=t, a=model.assemble(moment) / model.assemble(mass), energy=model.helfrich_energy(),
                         n=len(model.u.x.array)))  # serial: every unknown
    record(0.0)
    stepper = sim.start_stepping(None)
    stepper.run(lambda info: record(stepper.t))
    print(f"  {time.time() - start:.0f} s", flush=True)
    return rows


def cos2_3d(x):
    return (x[0] ** 2 - x[1] ** 2) / (x[0] ** 2 + x[1] ** 2 + 1e-12)


def rate(rows, lo=0.2, hi=0.02):
    """Slope of ln|a| over the steps where |a|/|a0| lies between the bounds (decay) or grows
    from 1.3x to 5x (growth, a <= 0.25): the linear regime, past the profile's first adjustment."""
    t = np.array([r["t"] for r in rows])
    a = np.abs(np.array([r["amplitude"] for r in rows]))
    rel = a / a[0]
    if rel[-1] < 1:
        pick = (rel <= 1 - lo) & (rel >= hi)
    else:
        pick = (rel >= 1.3) & (rel <= 5)
    if pick.sum() < 3:
        return float("nan"), int(pick.sum())
    return float(np.polyfit(t[pick], np.log(a[pick]), 1)[0]), int(pick.sum())


def slab(t_end=300.0, dt=1.0):
    """Fixed dt = 1: dt x rate ~ 0.01, backward Euler's rate error ~ 0.5 % (checked at dt = 2)."""
    s3 = slab_scene("3d", 1.0, t_end, dt)
    c0 = s3.derived.c0
    print(f"3D slab: C0 = {c0:.6g} /length (0.68/lambda of the open tube)")
    out = []
    for h in (1.0, 0.5):
        out += run(f"3d h={h:g}", slab_scene("3d", h, t_end, dt), m2_shape, cos2_3d)
    for h in (1.0, 0.5, 0.25):
        out += run(f"2d h={h:g}", slab_scene("cartesian2d", h, t_end, dt, c0), m2_shape, cos2_3d)
    out += run("2d h=1 dt=2", slab_scene("cartesian2d", 1.0, t_end, 2 * dt, c0), m2_shape, cos2_3d)
    return out


def axisym(t_end=6000.0, dt=4.0):
    out = []
    for length in (8.0, 10.0, 12.0, 15.0, 20.0, 25.0, 30.0, 40.0):
        out += run(f"m0 L={length:g}", axisym_scene(length, 1.0, t_end, dt), lambda s, L=length: m0_shape(L, s),
                   lambda x, L=length: ufl_cos(math.pi * x[0] / L))
    return out


def ufl_cos(arg):
    import ufl
    return ufl.cos(arg)


def write(rows, path):
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=["run", "t", "amplitude", "bias", "energy"])
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.10g}" if isinstance(v, float) else v) for k, v in r.items()})


def read(path):
    with open(path) as f:
        return [dict(r, t=float(r["t"]), amplitude=float(r["amplitude"]), bias=float(r["bias"]),
                     energy=float(r["energy"]))
                for r in csv.DictReader(f)]


def rates(rows):
    out = []
    for name in dict.fromkeys(r["run"] for r in rows):
        sel = [r for r in rows if r["run"] == name]
        s, n = rate(sel)
        k = math.pi / float(name.split("=")[1]) if name.startswith("m0") else 0.0
        out.append(dict(run=name, m=0 if name.startswith("m0") else 2, k=k, k_r0=k * R0, rate=s,
                        points=n, t_end=sel[-1]["t"]))
        print(f"{name}: rate {s:.5g} /time over {n} steps")
    with open(HERE / "m2_rates.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(out[0]))
        w.writeheader()
        for r in out:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})
    return out


def plot(rows):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(10, 4))
    for name in dict.fromkeys(r["run"] for r in rows):
        sel = [r for r in rows if r["run"] == name]
        t = np.array([r["t"] for r in sel])
        a = np.abs(np.array([r["amplitude"] for r in sel]))
        (ax if not name.startswith("m0") else bx).semilogy(t, a / a[0], ".-", label=name, ms=3)
    ax.set(xlabel="t", ylabel="|a| / |a(0)|", title="m = 2, k = 0 (z-invariant): 3D quarter vs 2D cross-section")
    bx.set(xlabel="t", ylabel="|a| / |a(0)|", title="m = 0, k = pi/L (axisymmetric)")
    for x in (ax, bx):
        x.legend(fontsize=7)
        x.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(HERE / "m2.png", dpi=120)


def main(argv):
    what = argv or ["slab", "axisym", "plot"]
    path = HERE / "m2.csv"
    rows = read(path) if path.exists() else []
    for part, fn in (("slab", slab), ("axisym", axisym)):
        if part in what:
            new = fn()
            names = {r["run"] for r in new}
            rows = [r for r in rows if r["run"] not in names] + new
            write(rows, path)
    if rows:
        rates(rows)
        if "plot" in what:
            plot(rows)


if __name__ == "__main__":
    main(sys.argv[1:])
