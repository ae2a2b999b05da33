"""Why the closed tube at C0 lambda = 0.60 levels off at E/E(0) = 0.059, not < 0.05 (issue 13, section 3):
the run's energy split into the tip cap, the unduloid periods and the base, each measured twice --

* sharp: the Helfrich energy (1/2) int (2H - C0)^2 dA (kappa = 1) of the final phi = 0 contour (the
  P1 contour, resampled by arc length and smoothed by a Gaussian of width SIGMA, its curvatures
  2H = kappa_meridian + (dz/ds)/r), between the necks of r(z);
* phase field: the run's own energy density, helfrich_scale * Phi^2 at the vertices with the
  model's lumped weights (their sum is the run's energy: checked), over the same z-ranges.

Their difference per region is the diffuse-interface (and h = eps mesh) excess; the sharp energy
of the regions says how much is the cap (no unduloid can close a tube without it) and how much the
body not yet being the zero-energy unduloid (2H = C0 everywhere).  Checks of the contour energy:
the t = 0 frame (the capped cylinder, sharp energy known in closed form) and the smoothing width.

The run: phase-0.6 of constraints.py (its calibrated C0 from phase.csv, h = eps), to
t = T_END (the continued run levels off from 4.3e6: phase-0.6-long).

    ./run.sh py list >/dev/null && .venv/bin/python results/constraints/cap.py [--h 0.5] [--report] [--dry-run]

Writes cap.csv (per region), cap_check.csv (the contour energy's checks), cap.png.  Runs go to
results/runs/constraints/ (not committed).
"""
import csv
import math
import pathlib

import h5py
import numpy as np
from scipy.ndimage import gaussian_filter1d

from dolfinx_pearl import analysis, runio, study
from dolfinx_pearl.shapes import helfrich_scale

HERE = pathlib.Path(__file__).resolve().parent
RUNS = HERE.parents[1] / "results" / "runs" / "constraints"
T_END = 4.5e6
SIGMA = 1.5                  # smoothing of the contour (arc length, eps = 1): below ~1 the P1
SIGMAS = (1.0, 1.5, 2.0, 3.0)  # contour's cell-by-cell kinks add energy, above ~2 it rounds the necks
SIGMA_RANGE = (1.5, 2.0, 3.0)  # the spread over these is the contour energy's uncertainty
DS = 0.1                     # resampling step along the contour


def plan(h=1.0):
    """The run: at h = eps phase-0.6's calibrated C0 from phase.csv; at another h the closed tube
    calibrated afresh by constraints.py (its V/A at that h), to T_END."""
    if h != 1.0:
        constraints = study.load_script(HERE / "constraints.py")
        run = constraints.variant_run(f"phase-0.6-h{h:g}", "tip-pearling", "closed", 0.60, 1, True,
                                      {"mesh.h": h, "time.t_end": T_END})
        return run, run.sets["model.c0"]
    with open(HERE / "phase.csv") as f:
        c0 = {r["run"]: float(r["c0"]) for r in csv.DictReader(f)}["phase-0.6"]
    sets = {"boundary.base": "closed", "model.area_constraint": "global", "mesh.h": 1.0,
            "time.t_end": T_END, "output.progress": False, "model.c0": c0}
    name = "phase-0.6-4.5e6"   # T_END
    return study.Run(name, "tip-pearling", sets, RUNS / name), c0


def chain(segments):
    """The contour's segments joined into one polyline from the mirror plane (z = 0) to the tip
    (r = 0): returns (z, r) ordered along it.  Ends are matched to 1e-7."""
    keys = np.round(segments.reshape(-1, 2) / 1e-7).astype(np.int64)
    ids = {}
    node = np.array([ids.setdefault(tuple(k), len(ids)) for k in keys]).reshape(-1, 2)
    xy = np.zeros((len(ids), 2))
    xy[node.ravel()] = segments.reshape(-1, 2)
    nbrs = [[] for _ in ids]
    for a, b in node:
        if a != b:
            nbrs[a].append(b)
            nbrs[b].append(a)
    ends = [i for i, n in enumerate(nbrs) if len(n) == 1]
    start = min(ends, key=lambda i: xy[i, 0])          # the end on the mirror plane
    path, prev = [start], -1
    while True:
        nxt = [j for j in nbrs[path[-1]] if j != prev]
        if not nxt:
            break
        prev = path[-1]
        path.append(nxt[0])
    return xy[path, 0], xy[path, 1], len(path) / len(ids)


def curvature_energy(z, r, c0, sigma=SIGMA):
    """(s, z, r, 2H, energy per unit arc length) of the smoothed contour: 2H = (r' z'' - z' r'')
    + z'/r for the meridian run from the base to the tip (a sphere of radius R: 2/R), and the
    energy density (1/2)(2H - c0)^2 2 pi r."""
    s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(z), np.diff(r)))])
    si = np.arange(0.0, s[-1], DS)
    zi, ri = np.interp(si, s, z), np.interp(si, s, r)
    n = int(round(sigma / DS))
    # mirror across z = 0 (the closed base is a symmetry plane) and across the axis at the tip
    zm = np.concatenate([-zi[n * 4:0:-1], zi, zi[-2:-n * 4 - 2:-1]])
    rm = np.concatenate([ri[n * 4:0:-1], ri, -ri[-2:-n * 4 - 2:-1]])
    zs, rs = (gaussian_filter1d(a, sigma / DS, mode="nearest")[n * 4:n * 4 + len(zi)] for a in (zm, rm))
    d1z, d1r = np.gradient(zs, DS), np.gradient(rs, DS)
    speed = np.hypot(d1z, d1r)
    d2z, d2r = np.gradient(d1z, DS), np.gradient(d1r, DS)
    k_mer = (d1r * d2z - d1z * d2r) / speed ** 3
    k_azi = d1z / speed / np.maximum(rs, 1e-9)
    two_h = k_mer + k_azi
    dens = 0.5 * (two_h - c0) ** 2 * 2 * math.pi * rs * speed
    keep = rs > 0.5                  # near the axis z'/r is 0/0; the weight 2 pi r is small there
    return si, zs, rs, two_h, np.where(keep, dens, 0.0)


def pde_energy_density(run_dir, frame):
    """Per vertex of the final frame's mesh: helfrich_scale * m_i Phi_i^2 with the lumped weight
    m_i = sum over its cells of |T|/3 * 2 pi r(centroid) (model.py's vertex rule), Phi from the
    checkpoint (the final state) matched to the frame's vertices by coordinates."""
    with h5py.File(run_dir / "checkpoint.h5", "r") as f:
        xy = f["vertex/xy"][...]
        Phi = f["functions/u/1"][...]
    key = {tuple(np.round(p, 9)): i for i, p in enumerate(xy)}
    pts = frame.points[:, :2]
    order = np.array([key[tuple(np.round(p, 9))] for p in pts])
    Phi = Phi[order]
    c = np.asarray(frame.cells)
    p0, p1, p2 = pts[c[:, 0]], pts[c[:, 1]], pts[c[:, 2]]
    area = 0.5 * np.abs((p1[:, 0] - p0[:, 0]) * (p2[:, 1] - p0[:, 1]) - (p2[:, 0] - p0[:, 0]) * (p1[:, 1] - p0[:, 1]))
    w = area / 3.0 * 2 * math.pi * (p0[:, 1] + p1[:, 1] + p2[:, 1]) / 3.0
    m = np.zeros(len(pts))
    for k in range(3):
        np.add.at(m, c[:, k], w)
    return pts[:, 0], helfrich_scale(1.0) * m * Phi ** 2


def necks_of(zs, rs):
    """z of the interior necks: minima of r(z) over +-10 eps along the body."""
    w = int(10 / DS)
    z = [float(zs[i]) for i in range(1, len(rs) - 1)
         if rs[i] > 1.0 and rs[i] == rs[max(0, i - w):i + w].min()]
    return [x for k, x in enumerate(z) if k == 0 or x - z[k - 1] > 5.0]


def regions(zs, rs, z_tip):
    """[(name, z0, z1)]: the mirror plane to the first neck ("base": a neck on the plane makes it
    a whole period of the capsule, a bulge on it half of one), neck to neck ("period k"), and the
    last neck to the tip ("cap")."""
    necks = necks_of(zs, rs)
    cuts = [0.0] + necks + [z_tip + 1.0]
    names = ["base (neck on the mirror plane)" if rs[0] < rs[int(5 / DS)] else "base (half bulge)"]
    names += [f"period {k + 1}" for k in range(len(necks) - 1)] + ["cap"]
    return list(zip(names, cuts[:-1], cuts[1:])), necks


def capsule_sharp_energy(r0, length, c0):
    """The t = 0 shape: a cylinder of radius r0 from z = 0 to length - r0 and a hemispherical cap."""
    cyl = 0.5 * (1 / r0 - c0) ** 2 * 2 * math.pi * r0 * (length - r0)
    return cyl + 0.5 * (2 / r0 - c0) ** 2 * 2 * math.pi * r0 ** 2


def exact_capsule(r0, length, step):
    zc = np.arange(0.0, length - r0, step)
    th = np.linspace(math.pi / 2, 0.0, int(r0 * math.pi / 2 / step) + 1)
    return np.r_[zc, length - r0 + r0 * np.cos(th)], np.r_[np.full_like(zc, r0), r0 * np.sin(th)]


def main():
    import argparse
    ap = argparse.ArgumentParser()
    ap.add_argument("--h", type=float, default=1.0, help="mesh.h (1: phase-0.6's mesh; else cap-h<H>.*)")
    ap.add_argument("--report", action="store_true", help="analyse the run's folder as it is, run nothing")
    a = study.arguments(ap)
    run, c0 = plan(a.h)
    tag = "" if a.h == 1.0 else f"-h{a.h:g}"
    s = study.read_summary(run.out) if a.report else study.run_all([run], ok=None)[0].summary
    frames = list(runio.RunOutput(run.out).frames("phi"))
    first, last = frames[0], frames[-1]
    hist = study.read_history(run.out)
    e0, e_end = float(hist[0]["energy_helfrich"]), float(hist[-1]["energy_helfrich"])
    checks, rows = [], []
    # check 1: the t = 0 contour against the capped cylinder's closed form
    g = s["parameters"]["geometry"]
    exact0 = capsule_sharp_energy(g["radius"], g["length"], c0)
    for frame, label in ((first, "t = 0 (capped cylinder)"), (last, f"t = {last.t:.3g}")):
        prof = analysis.membrane_profile(frame.points, frame.values, cells=frame.cells)
        z, r, frac = chain(prof.segments)
        for sig in SIGMAS:
            _, _, _, _, dens = curvature_energy(z, r, c0, sig)
            checks.append(dict(frame=label, sigma=sig, contour_fraction=frac, energy_contour=float(dens.sum() * DS),
                               energy_pde=e0 if frame is first else e_end,
                               energy_exact=exact0 if frame is first else None))
            print(checks[-1], flush=True)
    # check 2: the same method on the exact capsule polyline (spacing 0.05 and h = 1): its bias
    # is the smoothed curvature jump at the cap's junction, which the relaxed PDE shapes do not have
    for step in (0.05, 1.0):
        zx, rx = exact_capsule(g["radius"], g["length"], step)
        for sig in SIGMAS:
            checks.append(dict(frame=f"exact capsule polyline, spacing {step:g}", sigma=sig, contour_fraction=1.0,
                               energy_contour=float(curvature_energy(zx, rx, c0, sig)[4].sum() * DS),
                               energy_pde=None, energy_exact=exact0))
    # the final state by region
    prof = analysis.membrane_profile(last.points, last.values, cells=last.cells)
    z, r, _ = chain(prof.segments)
    si, zs, rs, two_h, dens = curvature_energy(z, r, c0)
    zv, ev = pde_energy_density(run.out, last)
    z_tip = float(z.max())
    regs, necks = regions(zs, rs, z_tip)
    total_pde = float(ev.sum())
    for name, a, b in regs:
        m = (zs >= a) & (zs < b)
        mv = (zv >= a) & (zv < b)
        es = {sig: float(curvature_energy(z, r, c0, sig)[4][m].sum() * DS) for sig in SIGMA_RANGE}
        bulge = float(rs[m].max())
        rows.append(dict(region=name, z0=a, z1=min(b, z_tip), length=min(b, z_tip) - a, bulge_radius=bulge,
                         neck_radius_low=float(np.interp(a, zs, rs)) if a > 0 else float(rs[0]),
                         mean_2H=float(np.average(two_h[m], weights=rs[m])), c0=c0,
                         energy_sharp=es[SIGMA], energy_sharp_min=min(es.values()), energy_sharp_max=max(es.values()),
                         energy_pde=float(ev[mv].sum()), excess=float(ev[mv].sum()) - es[SIGMA],
                         area_sharp=float((2 * math.pi * rs[m] * np.hypot(*np.gradient(np.c_[zs, rs][m], DS, axis=0).T)).sum() * DS)))
    rows.append(dict(region="total", z0=0.0, z1=z_tip, length=z_tip, c0=c0,
                     energy_sharp=sum(x["energy_sharp"] for x in rows),
                     energy_sharp_min=sum(x["energy_sharp_min"] for x in rows),
                     energy_sharp_max=sum(x["energy_sharp_max"] for x in rows),
                     energy_pde=total_pde, excess=total_pde - sum(x["energy_sharp"] for x in rows),
                     energy_run=e_end, energy_initial=e0, t=last.t))
    h1 = RUNS / "phase-0.6-4.5e6"     # the h = eps run at the same t, beside another h
    if (h1 / "history.csv").exists():
        th = [(float(x["t"]), float(x["energy_helfrich"])) for x in study.read_history(h1)]
        rows[-1]["E_over_E0_h1_same_t"] = float(np.interp(last.t, *zip(*th))) / th[0][1]
    for x in rows:
        x["fraction_of_E0"] = x["energy_pde"] / e0
        x["sharp_fraction_of_E0"] = x["energy_sharp"] / e0
        print(x, flush=True)
    study.write_csv(HERE / f"cap{tag}.csv", rows, columns=list(rows[-1]) + [k for k in rows[0] if k not in rows[-1]])
    study.write_csv(HERE / f"cap_check{tag}.csv", checks)
    plot(si, zs, rs, two_h, dens, zv, ev, regs, c0, last.t, HERE / f"cap{tag}.png", run.name)


def plot(si, zs, rs, two_h, dens, zv, ev, regs, c0, t, path, name):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, (a1, a2, a3) = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    a1.plot(zs, rs, "k-")
    a1.set_aspect("equal")
    a1.set_ylabel("r")
    a1.set_title(f"{name} at t = {t:.3g}: phi = 0 contour (smoothed, sigma = {SIGMA} eps)", fontsize=9)
    a2.plot(zs, two_h, "k-", lw=0.8, label="2H of the contour")
    a2.axhline(c0, color="r", ls=":", label="C0 (zero-energy unduloid: 2H = C0)")
    a2.set_ylim(-0.3, 0.4)
    a2.set_ylabel("2H")
    a2.legend(fontsize=7)
    bins = np.arange(0, zs.max() + 2, 2.0)
    sharp = np.histogram(zs, bins, weights=dens * DS)[0]
    pde = np.histogram(zv, bins, weights=ev)[0]
    a3.step(bins[:-1], np.cumsum(sharp), where="post", label="sharp (contour), cumulative")
    a3.step(bins[:-1], np.cumsum(pde), where="post", label="phase field (run), cumulative")
    for name, a, b in regs:
        for ax in (a1, a2, a3):
            ax.axvline(a, color="0.6", lw=0.6)
        a3.text(0.5 * (a + min(b, zs.max())), 0.02, name, ha="center", fontsize=7)
    a3.set_xlabel("z")
    a3.set_ylabel("E up to z")
    a3.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


if __name__ == "__main__":
    main()
