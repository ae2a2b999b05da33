"""Tension-driven pearling of a straight tube with Stokes flow against Nelson, Powers & Seifert
(PRL 74, 3384, 1995) (issue 16 section 2): growth rates omega(k) and the fastest-growing k.

    ./run.sh exec python results/flow/nps.py theory          # the sharp theory and its checks
    ./run.sh exec python results/flow/nps.py run [--eps 1] --h 1 --sets 0 1,4 2,3 5,6 [--flow none] [--dt 100]
    ./run.sh exec python results/flow/nps.py fit             # nps.csv, nps_sizes.csv, nps.png from the histories

Set-up: a tube R = 5, eps = 1 (eps/R = 0.2; --eps changes only the diffuse width and the fine
band), C0 = 0, no cap, between two mirror planes z = 0 and z = L (free-slip walls; closed, no
flux), L = pi R / 0.2, so the modes cos(n pi z / L) have
x = kR = 0.2 n; a free-slip wall at r = 5R (in the theory too: tube_modes.mobility_matched);
one fluid eta = 1; model.tension = s kappa / R^2 with s = 6 (4 x the threshold 3/2),
area_constraint none; h (--h) at the membrane (r <= R + 4 eps), 2.5 far.  The profile relaxes
for 5 eps^2 at M = 1 (flow and tension on), then M = MOBILITY (1e-2) and the clock starts;
backward Euler, dt = 100, t = 700.  A run seeds the modes of a set at u0 = 0.05 (1 % of R) each;
the sets (1 4, 2 3, 5 6) hold no n_i +- n_j = n_k or 2 n_i = n_k, so the modes' quadratic
couplings feed none of the others.  Set "0" is the unperturbed tube on the same mesh, the
control subtracted from every mode and energy: the graded mesh's own spurious flow (the tension's
pressure jump, which the P1 pressure cannot hold exactly across the profile) moves the contour
at ~1.5e-4 per time unit, as fast as the modes move.
Measured every step: u_n, the cosine amplitudes of the phi = 0 contour r(z) on 64 lines
(markers.TubeContourModes), the free energy H + Sigma A, and for comparison the integral moment
int chi cos(kz) w / (pi R L) of chi = (1 - phi)/2 (columns moment<n>).

Rates: backward Euler multiplies a linear mode by 1 / (1 - omega dt) a step, so omega = (1 -
u_n / u_{n+1}) / dt step by step; the fit is the least-squares slope of ln|u| over the fit
window, turned into omega the same way.  Stiffness: the slope of the free energy against u^2
over the window, over the sharp pi kappa L G(x) / (2 R^3) (dolfinx_pearl/tube_modes.py).
"""
import argparse
import csv
import math
import pathlib
import sys
import time

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
R, EPS, S_TENSION, WALL, X_STEP, MOBILITY = 5.0, 1.0, 6.0, 5.0, 0.2, 1e-2
LENGTH = math.pi * R / X_STEP
AMPLITUDE = 0.05  # u0 = 1 % of R
MODES = range(1, 7)


def scene(h, dt, t_end, flow="stokes", eps=EPS):
    """The resolved scene; eps changes only the diffuse width and the mesh's fine band (R,
    Sigma and the walls, hence the sharp theory, stay)."""
    from dolfinx_pearl import scenes
    return scenes.resolve({
        "scene": {"name": "nps"},
        "geometry": dict(shape="tube", cap=False, radius=R, length=LENGTH, domain_length=LENGTH,
                         domain_radius=WALL * R, fine_radius=R + 4 * eps),
        "mesh": dict(h=h, h_far=2.5),
        "model": dict(eps=eps, c0=0.0, tension=S_TENSION / R ** 2, flow=flow, viscosity=1.0, mobility=1.0),
        "boundary": dict(base="closed", walls="free-slip"),
        "initial": dict(relax=5.0),
        "time": dict(t_end=t_end, dt=dt, dt_max=dt, scheme="be", adaptive="fixed"),
        "output": dict(progress=False, pearls=False)})


def mode_shape(seeded, amplitude, eps=EPS):
    def phi0(x):
        wave = sum(np.cos(n * math.pi * x[0] / LENGTH) for n in seeded)
        return np.tanh((x[1] - R - amplitude * wave) / (math.sqrt(2.0) * eps))
    return phi0


def run(seeded, h, dt, t_end, flow="stokes", mobility=MOBILITY, log=print, on_row=lambda row: None, eps=EPS):
    """[(t, {m: u_m}, free energy, {m: chi moment})] of the tube seeded with the modes ``seeded`` (none: the
    unperturbed control)."""
    import ufl
    from dolfinx import fem
    from mpi4py import MPI

    from dolfinx_pearl.markers import TubeContourModes
    from dolfinx_pearl.simulation import Simulation
    sim = Simulation.from_scene(scene(h, dt, t_end, flow, eps), MPI.COMM_SELF)
    model = sim.model
    model.set_initial(mode_shape(seeded, AMPLITUDE, eps))
    sim.compute_initial_state()
    sim.relax(log=log)
    model.mobility.value = mobility
    contour = TubeContourModes(model, R, LENGTH)
    # the integral moment of chi, for comparison (docstring): int chi cos(kz) w / (pi R L)
    chi = (1 - ufl.split(model.u)[0]) / 2
    z = ufl.SpatialCoordinate(model.mesh)[0]
    moments = {m: fem.form(model._integral(chi * ufl.cos(m * math.pi * z / LENGTH))) for m in MODES}

    def sample(t):
        return (t, contour.amplitudes(MODES), model.helfrich_energy(),
                {m: model.assemble(f) / (math.pi * R * LENGTH) for m, f in moments.items()})
    rows = [sample(0.0)]
    on_row(rows[-1])
    stepper = sim.start_stepping(None)

    def record(info):
        rows.append(sample(stepper.t))
        on_row(rows[-1])
    stepper.run(record)
    log(f"modes {seeded} eps={eps:g} h={h:g} dt={dt:g} {flow} M={mobility:g}: {len(rows) - 1} steps, "
        f"{sum(model.unknowns_per_field().values())} unknowns")
    return rows


HEADER = (["modes", "eps", "h", "dt", "flow", "mobility", "t"] + [f"u{m}" for m in MODES] + ["free_energy", "wall_s"]
          + [f"moment{m}" for m in MODES])


def tag(value):
    """0.25 -> "025", 1 -> "1": a size in a file name."""
    return f"{value:g}".replace(".", "")


def history_path(args, label):
    """--history, or nps_history_e<eps>_h<h>_<set>[_<flow>].csv (the first runs' files, without
    eps in the name or the rows, are eps = 1)."""
    if args.history:
        return HERE / args.history
    flow = "" if args.flow == "stokes" else f"_{args.flow}"
    return HERE / f"nps_history_e{tag(args.eps)}_h{tag(args.h)}_{label.replace(',', '_')}{flow}.csv"


def cmd_run(args):
    for label in args.sets:
        history = history_path(args, label)
        if history.exists():
            with open(history) as f:
                if next(csv.reader(f), None) != HEADER:
                    print(f"nps.py: {history.name} has another column layout (an eps = 1 file of the first "
                          "runs): give --history a new file", file=sys.stderr)
                    sys.exit(2)
    for label in args.sets:
        history = history_path(args, label)
        new = not history.exists()
        with open(history, "a", newline="") as f:
            w = csv.writer(f)
            if new:
                w.writerow(HEADER)
            seeded = [int(n) for n in label.split(",") if int(n)]
            start = time.time()

            def write(row):  # each step as it comes: a run cut short still has its steps
                t, u, e, moment = row
                w.writerow([label, args.eps, args.h, args.dt, args.flow, args.mobility, f"{t:.6g}"]
                           + [f"{u[m]:.10g}" for m in MODES] + [f"{e:.12g}", round(time.time() - start)]
                           + [f"{moment[m]:.10g}" for m in MODES])
                f.flush()
            run(seeded, args.h, args.dt, args.t_end, args.flow, args.mobility, on_row=write, eps=args.eps)


def cmd_theory(args):
    from scipy import integrate, special

    from dolfinx_pearl import tube_modes as T
    print("mobility Lambda(x): closed form | Tomotika matching | Fourier-Hankel quadrature | wall 10R")
    for x in (0.1, 0.3, 0.5, 0.8, 1.2):
        hankel = x * x * integrate.quad(lambda t: special.j1(t) ** 2 * t / (x * x + t * t) ** 2, 0, np.inf, limit=4000)[0]
        print(f"  x={x:.2f}: {T.mobility(x):.10f} {T.mobility_matched(x):.10f} {hankel:.10f} "
              f"{T.mobility_matched(x, WALL):.10f}")
    print("kappa -> 0 (Sigma fixed): omega eta R / Sigma = Lambda (1 - x^2), Rayleigh-Tomotika at eta_in = eta_out:")
    xs = np.linspace(0.01, 0.99, 981)
    best = xs[np.argmax((1 - xs ** 2) * T.mobility(xs))]
    print(f"  fastest x = {best:.3f}, omega = {(1 - best ** 2) * T.mobility(best):.5f} Sigma/(eta R)")
    print("matching with eta_in / eta_out = 1e9 (a viscous thread in an inviscid fluid) against Rayleigh (1892),")
    print("  omega eta_in R / Sigma = (1 - x^2) / (2 (x^2 I0^2 / I1^2 - 1 - x^2)):")
    for x in (0.1, 0.3, 0.6, 0.9):
        thread = 1e9 * (1 - x * x) * T.mobility_matched(x, viscosity_ratio=1e9)
        rayleigh = 0.5 * (1 - x * x) / (x * x * special.i0(x) ** 2 / special.i1(x) ** 2 - 1 - x * x)
        print(f"  x={x:.1f}: {thread:.8f} {rayleigh:.8f}")
    small = 1e-6  # kappa -> 0: omega / (Sigma/(eta R)) = omega(s) / s at s = Sigma R^2/kappa -> inf
    print(f"  from growth_rate at s = 1/{small:g}: {T.growth_rate(0.5, 1 / small) * small:.8f} "
          f"vs Lambda(0.5)(1 - 0.25) = {T.mobility(0.5) * 0.75:.8f}")
    for wall in (None, WALL):
        xm, om = T.fastest(S_TENSION, wall)
        print(f"s = {S_TENSION:g}, wall {wall}: fastest x = {xm:.4f} (k = {xm / R:.4f}), omega = {om:.5f} kappa/(eta R^3)"
              f" = {om / R ** 3:.4e}; marginal x = {T.marginal(S_TENSION):.4f}; threshold s = {T.THRESHOLD}")


def fit_window(t, u, grow_max=0.1 * R):
    """The steps after the start-up transient (t >= 2 dt) while |u| < 10 % of R."""
    keep = (t >= 2 * (t[1] - t[0])) & (np.abs(u) < grow_max)
    return keep


def be_rate(slope, dt):
    """ln-slope k per unit time -> backward-Euler rate: u_{n+1} = u_n / (1 - omega dt)."""
    return (1.0 - math.exp(-slope * dt)) / dt


def load_history():
    """{(set, eps, h, dt, flow, M): rows}; the first runs' files have no eps column (eps = 1)."""
    runs, source = {}, {}
    for path in sorted(HERE.glob("nps_history*.csv")):
        with open(path) as f:
            rows = list(csv.DictReader(f))
        for row in rows:
            key = (row["modes"], float(row.get("eps") or EPS), float(row["h"]), float(row["dt"]), row["flow"],
                   float(row["mobility"]))
            if source.setdefault(key, path) != path:
                sys.exit(f"nps.py: the run {key} is in {source[key].name} and {path.name}: keep one")
            runs.setdefault(key, []).append(row)
    return runs


def cmd_fit(args):
    runs = load_history()
    out = []
    for (label, eps, h, dt, flow, mob), rows in sorted(runs.items()):
        if label != "0":
            out += fit_run(label, rows, runs.get(("0", eps, h, dt, flow, mob)), eps, h, dt, flow, mob)
    write_table("nps.csv", out)
    write_table("nps_sizes.csv", size_table(out, runs))
    plot(out)


def write_table(name, rows):
    """Print the rows and write them to results/flow/<name>."""
    for row in rows:
        print(row)
    with open(HERE / name, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


def peak(points):
    """(x, omega) at the top of the parabola through three (x, omega) points."""
    a, b, c = np.polyfit([p[0] for p in points], [p[1] for p in points], 2)
    x = -b / (2 * a)
    return x, c - b * b / (4 * a)


def size_table(out, runs, t_control=400.0):
    """One row per (eps, h) of the Stokes runs at M = MOBILITY: rate / NPS at each x, the fastest
    mode by the parabolas through x = 0.4, 0.6, 0.8 and 0.2, 0.4, 0.6, and the control's largest
    |u_n(t) - u_n(0)| at t_control (its spurious motion)."""
    table = []
    for eps, h in sorted({(r["eps"], r["h"]) for r in out if r["flow"] == "stokes" and r["mobility"] == MOBILITY},
                         reverse=True):
        pts = {r["x"]: r for r in out if (r["eps"], r["h"], r["flow"], r["mobility"]) == (eps, h, "stokes", MOBILITY)}
        row = dict(eps=eps, h=h, eps_over_R=eps / R)
        row.update({f"ratio_x{x}": pts[x]["ratio"] if x in pts else "" for x in ("0.20", "0.40", "0.60", "0.80", "1.00", "1.20")})
        for name, xs in (("peak_468", ("0.40", "0.60", "0.80")), ("peak_246", ("0.20", "0.40", "0.60"))):
            if all(x in pts for x in xs):
                xm, om = peak([(float(x), float(pts[x]["rate"])) for x in xs])
                row.update({f"{name}_x": f"{xm:.3f}", f"{name}_rate": f"{om:.4f}"})
            else:
                row.update({f"{name}_x": "", f"{name}_rate": ""})
        control = runs.get(("0", eps, h, 100.0, "stokes", MOBILITY), [])
        at = [r for r in control if abs(float(r["t"]) - t_control) < 1e-6]
        if at:
            drift = {m: abs(float(at[0][f"u{m}"]) - float(control[0][f"u{m}"])) for m in MODES}
            worst = max(drift, key=drift.get)
            row.update(control_mode=worst, control_drift=f"{drift[worst]:.3g}")
        else:
            row.update(control_mode="", control_drift="")
        table.append(row)
    return table


def fit_run(label, rows, control, eps, h, dt, flow, mob):
    """Rate, stiffness and mobility ratios of each seeded mode of one run, less the control's
    u_n and free energy.  The seeded modes' energies add (orthogonal cosines): the stiffnesses
    are one least-squares fit of the free energy against every seeded u_n^2 (and a constant)."""
    from dolfinx_pearl import tube_modes as T
    seeded = [int(m) for m in label.split(",")]
    if control is not None:  # a run still going: the steps both have
        rows, control = rows[:len(control)], control[:len(rows)]
    t = np.array([float(r["t"]) for r in rows])
    u = {n: np.array([float(r[f"u{n}"]) for r in rows]) for n in seeded}
    e = np.array([float(r["free_energy"]) for r in rows])
    if control is not None:
        u = {n: u[n] - np.array([float(r[f"u{n}"]) for r in control]) for n in seeded}
        e = e - np.array([float(r["free_energy"]) for r in control])
    keep = fit_window(t, np.max([np.abs(u[n]) for n in seeded], axis=0))
    sharp_energy = {n: math.pi * LENGTH * T.energy_factor(n * X_STEP, S_TENSION) / (2 * R ** 3) for n in seeded}
    columns = np.array([u[n][keep] ** 2 for n in seeded] + [np.ones(int(keep.sum()))]).T
    slopes = np.linalg.lstsq(columns, e[keep], rcond=None)[0]
    out = []
    for n, slope_e in zip(seeded, slopes):
        slope = np.polyfit(t[keep], np.log(np.abs(u[n][keep])), 1)[0]
        rate = be_rate(slope, dt) * R ** 3  # kappa / (eta R^3), kappa = eta = 1
        late = be_rate(np.polyfit(t[-5:], np.log(np.abs(u[n][-5:])), 1)[0], dt) * R ** 3  # last 4 steps
        x = n * X_STEP
        stiffness = slope_e / sharp_energy[n]
        sharp = float(T.growth_rate(x, S_TENSION, WALL))
        out.append(dict(n=n, seeded=label.replace(",", " "), x=f"{x:.2f}", eps=eps, h=h, dt=dt, flow=flow, mobility=mob,
                        control=control is not None, steps_fitted=int(keep.sum()), u0=f"{u[n][0]:.4g}",
                        u_end=f"{u[n][keep][-1]:.4g}", rate=f"{rate:.5f}", rate_late=f"{late:.5f}", sharp_walled=f"{sharp:.5f}",
                        sharp_unbounded=f"{float(T.growth_rate(x, S_TENSION)):.5f}", ratio=f"{rate / sharp:.4f}",
                        ratio_late=f"{late / sharp:.4f}", stiffness_ratio=f"{stiffness:.4f}", mobility_ratio=f"{rate / sharp / stiffness:.4f}"))
    return out


def plot(out):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from dolfinx_pearl import tube_modes as T
    xs = np.linspace(0.02, 1.25, 200)
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    ax.plot(xs, T.growth_rate(xs, S_TENSION), "k-", label="NPS, unbounded fluid")
    ax.plot(xs, T.growth_rate(xs, S_TENSION, WALL), "k--", label=f"NPS, free-slip wall at {WALL:g} R")
    styles = iter(["o", "s", "^", "v", "D", "x", "+"])
    for eps, h, mob in sorted({(r["eps"], r["h"], r["mobility"]) for r in out if r["flow"] == "stokes"}, reverse=True):
        pts = sorted((r for r in out if (r["eps"], r["h"], r["mobility"]) == (eps, h, mob) and r["flow"] == "stokes"),
                     key=lambda r: float(r["x"]))
        ax.plot([float(r["x"]) for r in pts], [float(r["rate"]) for r in pts], next(styles) + ":", mfc="none", lw=0.7,
                label=f"phase field, eps/R = {eps / R:g}, h = {h:g}" + (f", M = {mob:g}" if mob != MOBILITY else ""))
    ax.axhline(0, color="0.7", lw=0.8)
    ax.set_xlabel("k R")
    ax.set_ylabel(r"growth rate $\omega\ \eta R^3/\kappa$")
    ax.set_title(rf"tension-driven pearling, $\Sigma R^2/\kappa$ = {S_TENSION:g}")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(HERE / "nps.png", dpi=120)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    sub.add_parser("theory")
    sub.add_parser("fit")
    r = sub.add_parser("run")
    r.add_argument("--sets", nargs="+", default=["0", "1,4", "2,3", "5,6"],
                   help="runs, each seeding the modes of a comma-separated set (0: the control)")
    r.add_argument("--eps", type=float, default=EPS, help="the diffuse width (R, Sigma, the walls stay)")
    r.add_argument("--h", type=float, default=0.5)
    r.add_argument("--dt", type=float, default=100.0)
    r.add_argument("--t-end", type=float, default=700.0)
    r.add_argument("--flow", default="stokes")
    r.add_argument("--mobility", type=float, default=MOBILITY)
    r.add_argument("--history", help="under results/flow/ (default nps_history_e<eps>_h<h>_<set>.csv; "
                   "fit reads nps_history*.csv)")
    args = ap.parse_args()
    {"theory": cmd_theory, "run": cmd_run, "fit": cmd_fit}[args.cmd](args)


if __name__ == "__main__":
    sys.exit(main())
