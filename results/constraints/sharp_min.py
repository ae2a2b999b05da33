"""Is the closed tube at C0 lambda = 0.60 (E/E(0) = 0.0595 at t = 4.5e6, -1.1 % more by 1e7) at the
constrained minimum, or kinetically stuck?  An independent sharp-interface answer: the Helfrich
energy (1/2) int (2H - C0)^2 dA (kappa = 1, the model's normalisation: a sphere 8 pi (1 - C0 R/2)^2)
minimised over axisymmetric surfaces of the run's topology -- a generating curve from the mirror
plane z = 0 (met at a right angle) to the tip on the axis -- at the run's area A and volume V.

The curve: tangent angle psi(s) at N + 1 nodes equally spaced in arc length (total length L free),
psi = 0 on the mirror plane and -pi/2 at the tip; r(s), z(s) by the midpoint rule from r(0) = r_b
(free), the tip r(L) = 0 an equality constraint; per segment 2H = -psi' + cos(psi)/r at its
midpoint.  E, A, V and r(L) with exact gradients (reverse accumulation through the cumulative
sums), SLSQP with A, V, r(L) as equalities and r >= R_MIN at the segment midpoints.

Starts: (a) the PDE's final phi = 0 contour (cap.py's run, the same state cap.csv splits);
(b) a zero-energy body: the Delaunay unduloid of 2H = C0 (neck on the mirror plane) through its
third bulge, closed by a quarter circle of the bulge radius.  Checks: a hemisphere (E = half of
8 pi (1 - C0 R/2)^2) at N = 50 ... 400, its A, V reached from a prolate start; the capped
cylinder's energy in closed form.

    ./run.sh exec python results/constraints/sharp_min.py [--n 100 200 400]

Reads the PDE contour from the run folder of cap.py if it is there (results/runs/, not committed),
else from sharp_min_contour.csv (written from it).  Writes sharp_min.csv, sharp_min_check.csv,
sharp_min_contour.csv, sharp_min.png.
"""
import csv
import math
import pathlib

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq, minimize

HERE = pathlib.Path(__file__).resolve().parent
RUN = HERE.parents[1] / "results" / "runs" / "constraints" / "phase-0.6-4.5e6"
R_MIN = 0.5        # the narrowest neck allowed (eps/2: thinner than the membrane is no membrane)
TWO_PI = 2.0 * math.pi


class Curve:
    """The discrete generating curve of x = [psi_1 .. psi_{N-1}, L, r_b] (psi_0 = 0, psi_N = -pi/2)."""

    def __init__(self, x, n):
        self.n = n
        self.psi = np.concatenate(([0.0], x[:n - 1], [-0.5 * math.pi]))
        self.ds = x[n - 1] / n
        self.rb = x[n]
        self.pm = 0.5 * (self.psi[1:] + self.psi[:-1])
        self.k1 = -np.diff(self.psi) / self.ds                # meridian curvature
        self.sin, self.cos = np.sin(self.pm), np.cos(self.pm)
        self.cum = np.concatenate(([0.0], np.cumsum(self.sin)))   # (r_i - r_b) / ds at the nodes
        self.r = self.rb + self.ds * self.cum
        self.z = self.ds * np.concatenate(([0.0], np.cumsum(self.cos)))
        self.rm = 0.5 * (self.r[1:] + self.r[:-1])
        self.two_h = self.k1 + self.cos / self.rm

    def grad(self, f_pm, f_k1, f_rm, f_ds):
        """d/dx of a sum over segments f(pm_i, k1_i, rm_i, ds) from its partials (f_ds: explicit)."""
        ds, n = self.ds, self.n
        later = np.concatenate((np.cumsum(f_rm[::-1])[::-1][1:], [0.0]))   # sum over i > k of f_rm_i
        g_pm = f_pm + ds * self.cos * (0.5 * f_rm + later)
        g_ds = f_ds + np.dot(f_rm, 0.5 * (self.cum[1:] + self.cum[:-1])) - np.dot(f_k1, self.k1) / ds
        g_psi = 0.5 * (g_pm[:-1] + g_pm[1:]) + (f_k1[1:] - f_k1[:-1]) / ds
        return np.concatenate((g_psi, [g_ds / n, f_rm.sum()]))

    def energy(self, c0):
        w = self.two_h - c0
        ds, rm = self.ds, self.rm
        e = 0.5 * w ** 2 * TWO_PI * rm * ds
        return e.sum(), self.grad(-w * self.sin * TWO_PI * ds, w * TWO_PI * rm * ds,
                                  TWO_PI * ds * (0.5 * w ** 2 - w * self.cos / rm), (0.5 * w ** 2 * TWO_PI * rm).sum())

    def area(self):
        ds, rm = self.ds, self.rm
        return TWO_PI * rm.sum() * ds, self.grad(0 * rm, 0 * rm, TWO_PI * ds + 0 * rm, TWO_PI * rm.sum())

    def volume(self):
        ds, rm, c, s = self.ds, self.rm, self.cos, self.sin
        return (math.pi * rm ** 2 * c).sum() * ds, self.grad(-math.pi * rm ** 2 * s * ds, 0 * rm,
                                                            TWO_PI * rm * c * ds, (math.pi * rm ** 2 * c).sum())

    def tip(self):
        """r(L) and its gradient."""
        g = np.zeros(self.n + 1)   # r_N = r_b + ds sum sin pm
        g_pm = self.ds * self.cos
        g[:self.n - 1] = 0.5 * (g_pm[:-1] + g_pm[1:])
        g[self.n - 1] = self.cum[-1] / self.n
        g[self.n] = 1.0
        return self.r[-1], g

    def rm_jacobian(self):
        """d rm_i / dx (N x (N + 1)), for the inequality rm >= R_MIN."""
        ds, n = self.ds, self.n
        d_pm = np.tril(np.ones((n, n)), -1) * (ds * self.cos) + np.diag(0.5 * ds * self.cos)
        jac = np.zeros((n, n + 1))
        jac[:, :n - 1] = 0.5 * (d_pm[:, :-1] + d_pm[:, 1:])
        jac[:, n - 1] = 0.5 * (self.cum[1:] + self.cum[:-1]) / n
        jac[:, n] = 1.0
        return jac


def pack(psi, length, rb):
    return np.r_[psi[1:-1], length, rb]


def from_polyline(z, r, n):
    """x of the curve through (z, r) (mirror plane to tip): psi at N + 1 equal-arc nodes."""
    s = np.r_[0.0, np.cumsum(np.hypot(np.diff(z), np.diff(r)))]
    si = np.linspace(0.0, s[-1], n + 1)
    zi, ri = np.interp(si, s, z), np.interp(si, s, r)
    psi = np.unwrap(np.arctan2(np.gradient(ri), np.gradient(zi)))
    psi[0], psi[-1] = 0.0, -0.5 * math.pi
    return pack(psi, s[-1], r[0])


class Modes:
    """psi(s) = -(pi/2) s/L + sum_k b_k/k sin(k pi s/L), k = 1 .. M, on the N + 1 nodes: a smooth
    curve with the ends' angles built in; b_k/k makes the bending Hessian ~ uniform in b."""

    def __init__(self, m, n):
        self.m, self.n = m, n
        k = np.arange(1, m + 1)
        si = np.arange(n + 1) / n
        self.basis = np.sin(np.pi * np.outer(si, k)) / k          # (N + 1) x M
        self.base = -0.5 * math.pi * si
        # x = T y + x_base: the interior psi from the modes, L and r_b copied
        self.T = np.zeros((n + 1, m + 2))
        self.T[:n - 1, :m] = self.basis[1:-1]
        self.T[n - 1, m] = self.T[n, m + 1] = 1.0
        self.x_base = np.r_[self.base[1:-1], 0.0, 0.0]

    def x(self, y):
        return self.T @ y + self.x_base

    def fit(self, x):
        """y of the modes nearest (least squares in psi) to the node curve x."""
        b = np.linalg.lstsq(self.basis[1:-1], x[:self.n - 1] - self.base[1:-1], rcond=None)[0]
        return np.r_[b, x[self.n - 1], x[self.n]]


def minimise(x0, n, c0, area, volume, m=None, r_min=R_MIN, maxiter=2000, ftol=1e-14):
    """SLSQP over the M modes of Modes (all N - 1 node angles if m is None) at fixed A, V,
    r(L) = 0 and rm >= r_min.  Lengths scaled by 2/c0 inside (c0 -> 2): the energy is scale-free,
    so the problem is well scaled whatever the tube's size."""
    ell = 2.0 / c0
    xs = x0.copy()
    xs[n - 1:] /= ell
    if m is None:
        T, x_base, y0 = np.eye(n + 1), np.zeros(n + 1), xs
    else:
        modes = Modes(m, n)
        T, x_base, y0 = modes.T, modes.x_base, modes.fit(xs)
    a_s, v_s, rmin_s = area / ell ** 2, volume / ell ** 3, r_min / ell
    # the neck bound on the segments more than 2 r_min (in arc length) from the tip, where r ~ L - s
    body = slice(0, max(1, n - int(math.ceil(2.0 * r_min / (x0[n - 1] / n)))))

    last = {}

    def curve(y):   # SLSQP asks for each constraint and gradient at the same y: build it once
        key = y.tobytes()
        if key not in last:
            last.clear()
            last[key] = Curve(T @ y + x_base, n)
        return last[key]

    def scaled(name, ref):
        return lambda y: (lambda v: (v[0] / ref - (1.0 if ref != 1.0 else 0.0), T.T @ v[1] / ref))(getattr(curve(y), name)())

    cons = [dict(type="eq", fun=lambda y, f=scaled(q, ref): f(y)[0], jac=lambda y, f=scaled(q, ref): f(y)[1])
            for q, ref in (("area", a_s), ("volume", v_s), ("tip", 1.0))]
    cons.append(dict(type="ineq", fun=lambda y: curve(y).rm[body] - rmin_s,
                     jac=lambda y: curve(y).rm_jacobian()[body] @ T))

    def energy(y):
        e, g = curve(y).energy(2.0)
        return e, T.T @ g
    # L and r_b kept within a factor 2 of the start's: a step that flips them is no curve
    bounds = [(None, None)] * (len(y0) - 2) + [(0.5 * y0[-2], 2.0 * y0[-2]), (rmin_s, 2.0 * y0[-1] + 1.0)]
    # first the nearest curve that meets the constraints (a start far from them sends the
    # energy's step astray), then the energy from there
    y1 = minimize(lambda y: (0.5 * np.dot(y - y0, y - y0), y - y0), y0, jac=True, method="SLSQP",
                  constraints=cons, bounds=bounds, options=dict(maxiter=maxiter, ftol=ftol)).x
    res = minimize(energy, y1, jac=True, method="SLSQP", constraints=cons, bounds=bounds,
                   options=dict(maxiter=maxiter, ftol=ftol))
    x = T @ res.x + x_base
    x[n - 1:] *= ell
    return x, res


def hemisphere(radius, n):
    """x of the exact hemisphere (the closed sphere's half above the mirror plane)."""
    return pack(np.linspace(0.0, -0.5 * math.pi, n + 1), 0.5 * math.pi * radius, radius)


def half_spheroid(a_z, b_r, n):
    """x of a half spheroid (semi-axes a_z along the axis, b_r across): a start for the sphere check."""
    t = np.linspace(0.0, 0.5 * math.pi, 4001)
    return from_polyline(a_z * np.sin(t), b_r * np.cos(t), n)


def sphere_check(c0, radius, n, m=None, start=(1.3, 0.85)):
    """The minimum at the hemisphere's A and V from a prolate start, against 4 pi (1 - c0 R/2)^2
    (half of the sphere's 8 pi (...)^2).  A and V fix the sphere: the feasible set is one point,
    degenerate for SLSQP, which creeps on below 1e-6 for ~1000 iterations: 150 are enough."""
    exact = 4.0 * math.pi * (1.0 - 0.5 * c0 * radius) ** 2
    ref = Curve(hemisphere(radius, n), n)
    area, volume = TWO_PI * radius ** 2, TWO_PI / 3.0 * radius ** 3
    x, res = minimise(half_spheroid(start[0] * radius, start[1] * radius, n), n, c0, area, volume, m, maxiter=150)
    c = Curve(x, n)
    return dict(case=f"hemisphere R = {radius:g}, C0 R = {c0 * radius:g}", n=n, modes=m, energy_exact=exact,
                energy_discrete_exact_shape=ref.energy(c0)[0], energy_min=c.energy(c0)[0],
                rel_err_min=c.energy(c0)[0] / exact - 1.0 if exact > 0 else c.energy(c0)[0],
                max_dev_from_sphere=float(np.abs(np.hypot(c.z, c.r) - radius).max() / radius),
                success=bool(res.success), iterations=res.nit)


def capsule_check(c0, r0, length, n):
    """The capped cylinder (cylinder r0 from the mirror plane, hemispherical cap; the t = 0 shape):
    the discrete energy against the closed form (cap.py's capsule_sharp_energy)."""
    cyl, cap = length - r0, 0.5 * math.pi * r0
    ds_total = cyl + cap
    s = np.linspace(0.0, ds_total, n + 1)
    psi = np.where(s <= cyl, 0.0, -(s - cyl) / r0)
    exact = 0.5 * (1 / r0 - c0) ** 2 * TWO_PI * r0 * cyl + 0.5 * (2 / r0 - c0) ** 2 * TWO_PI * r0 ** 2
    e = Curve(pack(psi, ds_total, r0), n).energy(c0)[0]
    return dict(case=f"capped cylinder r0 = {r0:g}, length {length:g}", n=n, energy_exact=exact,
                energy_discrete_exact_shape=e, rel_err_min=e / exact - 1.0)


def unduloid_guess(c0, area, volume, n, bulges=3, plane="neck"):
    """The zero-energy body: the Delaunay unduloid of 2H = c0 (psi' = cos(psi)/r - c0) from a neck
    (plane = "neck") or a bulge ("bulge", its radius 2/c0 - neck) on the mirror plane through its
    `bulges`-th bulge above the plane, closed there by a quarter circle of the bulge radius; the
    neck radius chosen so that V/A is the run's."""
    def shape(neck):
        rhs = lambda s, y: [math.cos(y[0]) / y[1] - c0, math.sin(y[0]), math.cos(y[0])]
        r_plane = neck if plane == "neck" else 2.0 / c0 - neck
        flat = lambda s, y: y[0]                      # psi = 0: a bulge or a neck
        flat.direction = -1.0                         # psi falling through 0: a bulge
        sol = solve_ivp(rhs, (0.0, 2.0 * math.pi * (bulges + 0.5) / c0), [0.0, r_plane, 0.0], events=flat,  # a period: < pi (neck + bulge)
                        max_step=0.05 / c0,
                        dense_output=True, rtol=1e-10, atol=1e-12)
        s_end = sol.t_events[0][bulges - 1] if len(sol.t_events[0]) >= bulges else sol.t[-1]
        s = np.linspace(0.0, s_end, 4000)
        psi, r, z = sol.sol(s)
        b = r[-1]
        t = np.linspace(0.0, 0.5 * math.pi, 400)[1:]
        return np.r_[z, z[-1] + b * np.sin(t)], np.r_[r, b * np.cos(t)]

    def v_over_a(neck):
        z, r = shape(neck)
        c = Curve(from_polyline(z, r, n), n)
        return c.volume()[0] / c.area()[0]
    target = volume / area
    neck = brentq(lambda a: v_over_a(a) - target, 0.05 / c0, 0.95 / c0, xtol=1e-6)
    z, r = shape(neck)
    return from_polyline(z, r, n), neck


def load_cap():
    from dolfinx_pearl import study
    return study.load_script(HERE / "cap.py")


def pde_state():
    """The run's final contour (smoothed as cap.py measures it) and its numbers, from the run folder
    if it is there (then also written to sharp_min_contour.csv / sharp_min_run.csv), else from those."""
    contour, numbers = HERE / "sharp_min_contour.csv", HERE / "sharp_min_run.csv"
    if RUN.exists():
        from dolfinx_pearl import analysis, runio, study
        cap = load_cap()
        hist = study.read_history(RUN)
        with open(HERE / "phase.csv") as f:
            c0 = {r["run"]: float(r["c0"]) for r in csv.DictReader(f)}["phase-0.6"]
        last = list(runio.RunOutput(RUN).frames("phi"))[-1]
        prof = analysis.membrane_profile(last.points, last.values, cells=last.cells)
        z, r, _ = cap.chain(prof.segments)
        _, zs, rs, _, _ = cap.curvature_energy(z, r, c0)
        keep = slice(0, None, 5)                      # every 0.5 in arc length
        study.write_csv(contour, [dict(z=a, r=b) for a, b in zip(zs[keep], rs[keep])])
        study.write_csv(numbers, [dict(t=last.t, c0=c0, area=float(hist[-1]["area"]), volume=float(hist[-1]["volume"]),
                                       energy_initial=float(hist[0]["energy_helfrich"]),
                                       energy_final=float(hist[-1]["energy_helfrich"]))])
    with open(contour) as f:
        rows = list(csv.DictReader(f))
    with open(numbers) as f:
        run = {k: float(v) for k, v in next(csv.DictReader(f)).items()}
    z, r = (np.array([float(x[k]) for x in rows]) for k in ("z", "r"))
    r[-1] = 0.0                                       # the smoothed contour ends on the axis
    return np.r_[0.0, z[1:]], r, run


def features(c, c0):
    """Necks and bulges (interior minima / maxima of r(s)), the tip's z, and the energy split at the
    last neck into body (mirror plane to it) and cap, with the body's area-mean 2H."""
    r = c.rm
    inner = np.arange(1, len(r) - 1)
    necks = [i for i in inner if r[i] < r[i - 1] and r[i] <= r[i + 1] and c.pm[i] > -1.0]
    bulges = [i for i in inner if r[i] > r[i - 1] and r[i] >= r[i + 1]]
    if c.pm[0] > -1.0 and r[0] < r[1]:
        necks = [0] + necks                           # a neck on the mirror plane
    zm = 0.5 * (c.z[1:] + c.z[:-1])
    dens = 0.5 * (c.two_h - c0) ** 2 * TWO_PI * c.rm * c.ds
    cut = necks[-1] if necks else 0
    w = c.rm[:cut]
    return dict(necks=" ".join(f"{r[i]:.2f}@{zm[i]:.1f}" for i in necks),
                bulges=" ".join(f"{r[i]:.2f}@{zm[i]:.1f}" for i in bulges), z_tip=float(c.z[-1]),
                energy_body=float(dens[:cut].sum()), energy_cap=float(dens[cut:].sum()),
                mean_2H_body=float(np.average(c.two_h[:cut], weights=w)) if cut else float("nan"))


def solve(label, x0, n, m, c0, area, volume, run):
    x, res = minimise(x0, n, c0, area, volume, m)
    c = Curve(x, n)
    e = c.energy(c0)[0]
    row = dict(start=label, n=n, modes=m, energy=e, E_over_E0=e / run["energy_initial"],
               pde_energy=run["energy_final"], pde_E_over_E0=run["energy_final"] / run["energy_initial"],
               area_err=c.area()[0] / area - 1.0, volume_err=c.volume()[0] / volume - 1.0, tip_r=c.r[-1],
               length=x[n - 1], iterations=res.nit, message=res.message)
    met = max(abs(row["area_err"]), abs(row["volume_err"])) < 1e-8 and abs(row["tip_r"]) < 1e-6
    row.update(features(c, c0) if met else dict(message="FAILED, constraints not met: " + res.message))
    print({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items()}, flush=True)
    return row, c


def main():
    import argparse
    from dolfinx_pearl import study
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", nargs="+", default=["200:40", "400:40", "400:80", "400:120", "800:120", "800:160"],
                    help="N:M (nodes : modes) of the minimisations from the PDE contour at the run's A, V")
    ap.add_argument("--contour-av", nargs="+", default=["400:120", "800:120"],
                    help="N:M of those at the contour's own A, V")
    ap.add_argument("--starts-at", default="400:120", help="N:M of the minimisations from the unduloid starts")
    a = ap.parse_args()
    z, r, run = pde_state()
    c0, area, volume = run["c0"], run["area"], run["volume"]
    checks = [sphere_check(c0, radius, n, 10) for radius in (15.0, 2.0 / c0) for n in (50, 100)]
    checks += [capsule_check(c0, 13.0, 190.0, n) for n in (100, 200, 400)]
    for x in checks:
        print(x, flush=True)
    study.write_csv(HERE / "sharp_min_check.csv", checks)
    rows, curves = [], {}
    for nm in a.runs:
        n, m = (int(v) for v in nm.split(":"))
        x0 = from_polyline(z, r, n)
        c = Curve(x0, n)                              # the PDE contour itself, as this curve measures it
        rows.append(dict(start="PDE contour (not minimised)", n=n, energy=c.energy(c0)[0],
                         E_over_E0=c.energy(c0)[0] / run["energy_initial"],
                         area_err=c.area()[0] / area - 1.0, volume_err=c.volume()[0] / volume - 1.0,
                         **features(c, c0)))
        row, curves["PDE contour"] = solve("PDE contour, run's diffuse A and V", x0, n, m, c0, area, volume, run)
        rows.append(row)
    for nm in a.contour_av:
        n, m = (int(v) for v in nm.split(":"))
        x0 = from_polyline(z, r, n)
        ca = Curve(x0, n)  # the contour's own A and V (1 % below the diffuse ones): the target's uncertainty
        row, _ = solve("PDE contour, the contour's A and V", x0, n, m, c0, ca.area()[0], ca.volume()[0], run)
        rows.append(dict(row, area_err=ca.area()[0] / area - 1.0, volume_err=ca.volume()[0] / volume - 1.0))
    n, m = (int(v) for v in a.starts_at.split(":"))
    # the zero-energy body: the run's count (neck on the plane, 3 bulges above it), then other
    # counts and a bulge on the plane -- the same topology, other local minima?
    for plane, bulges in (("neck", 3), ("neck", 2), ("neck", 4), ("bulge", 2), ("bulge", 3)):
        xu, neck = unduloid_guess(c0, area, volume, n, bulges, plane)
        label = f"zero-energy unduloid ({plane} on the plane, {bulges} bulges above, neck {neck:.2f}) + quarter circle"
        row, c = solve(label, xu, n, m, c0, area, volume, run)
        rows.append(row)
        if (plane, bulges) == ("neck", 3):
            curves["unduloid"], curves["unduloid start"] = c, Curve(xu, n)
    study.write_csv(HERE / "sharp_min.csv", rows, columns=list(rows[1]))
    plot(z, r, curves, c0, run, HERE / "sharp_min.png")


def plot(z, r, curves, c0, run, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True)
    a1.plot(z, r, "k-", lw=2, label=f"PDE phi = 0 contour, t = {run['t']:.3g} (E = {run['energy_final']:.4f})")
    styles = {"PDE contour": "r--", "unduloid": "b:", "unduloid start": "c-"}
    for name, c in curves.items():
        e = c.energy(c0)[0]
        lab = f"sharp minimum from the {name} (E = {e:.4f})" if name != "unduloid start" else \
            f"the unduloid start (E = {e:.3f})"
        a1.plot(c.z, c.r, styles[name], lw=1 if name == "unduloid start" else 1.5, label=lab)
        if name != "unduloid start":
            a2.plot(0.5 * (c.z[1:] + c.z[:-1]), c.two_h, styles[name], lw=1, label=f"2H, sharp minimum ({name})")
    cpde = Curve(from_polyline(z, r, 400), 400)
    a2.plot(0.5 * (cpde.z[1:] + cpde.z[:-1]), cpde.two_h, "k-", lw=0.8, label="2H, PDE contour")
    a2.axhline(c0, color="0.5", ls=":", label="C0")
    a2.set_ylim(0.06, 0.13)
    a1.set_ylim(0.0, 27.0)
    a1.set_ylabel("r (not to the scale of z)")
    a2.set_ylabel("2H")
    a2.set_xlabel("z")
    a1.legend(fontsize=7, loc="upper left")
    a2.legend(fontsize=7, loc="upper left")
    a1.set_title(f"closed tube, C0 lambda = 0.60: PDE against the sharp constrained minimum (A, V, C0 = {c0:.6g})",
                 fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


if __name__ == "__main__":
    main()
