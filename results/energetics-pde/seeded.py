"""Barrier or kinetics at C0 lambda = 1.1 (issue 13, section 4): the mirror-symmetric sharp optimum
seeded as a prepared chain connected by necks, beside the homogeneous chain of the same sharp area
and volume, both evolved by the PDE (closed box, area_constraint = global, h = eps).

* inhomogeneous: the symmetric optimum of why_sharp.csv (large = 2) as a whole capsule, a large
  3.965 lambda sphere at each end and 8 small 2.251 lambda ones between (ratio 1.761), lambda = 5;
* homogeneous: 8 equal spheres; with the necks (geometry.neck) the caps cut off at each neck
  change the area much more than the volume, so its radius R and neck b are solved so that the
  sharp area and volume of the necked union equal the inhomogeneous chain's;
* model.c0 = 1.1 / lambda with lambda = 5, the spheres' own V/A (the sharp optimum's C0, so that its
  radii are exact in units of 1/C0), the same for both chains; the necks raise the sharp V/A to
  5.11 (C0 V/A 1.125) and the diffuse profile more (seeded.csv's c0_lambda).

Written here: seeded.csv (per run and stored step: energy, area, volume, the spheres' radii and the
necks from the phi = 0 contour), seeded_sharp.csv (the sharp energies of the seeded shapes),
seeded.png.

    ./run.sh py list >/dev/null && .venv/bin/python results/energetics-pde/seeded.py [--h 1 0.5] [--dry-run]

Runs go to results/runs/energetics-pde/ (not committed); finished runs are reused.
"""
import argparse
import csv
import math
import pathlib

import numpy as np

from dolfinx_pearl import analysis, energetics, runio, study

HERE = pathlib.Path(__file__).resolve().parent
RUNS = HERE.parents[1] / "results" / "runs" / "energetics-pde"
C0_LAMBDA, LAM, NECK = 1.1, 5.0, 3.0       # target, lambda of the sharp spheres (eps = 1), neck radius
C0 = C0_LAMBDA / LAM                       # the optimum's own C0: its radii are exact in units of 1/C0
ROOM = 8.0                                 # chain end to the box's wall, sphere top to r = R_max
T_END = 1.0e6
QUIET = {"output.progress": False, "output.pearls": False}


def sharp_optimum_radii():
    with open(HERE / "why_sharp.csv") as f:
        sym = [r for r in csv.DictReader(f) if r["large"] == "2"][0]
    return float(sym["R_large"]) * LAM, float(sym["r_small"]) * LAM, int(sym["small"])


def cap(R, a):
    """(area, volume) of the cap of a sphere of radius R beyond the plane of a neck of radius a."""
    h = R - math.sqrt(R * R - a * a)
    return 2 * math.pi * R * h, math.pi * h * h * (3 * R - h) / 3


def necked(radii, a):
    """Sharp area, volume and Helfrich energy (kappa = 1, per unit C0: a function) of the union of
    spheres on the axis whose neighbours meet in circles of radius a (the truncated spheres; the
    crease at each neck carries no energy in this count)."""
    areas = [4 * math.pi * R * R for R in radii]
    vols = [4 / 3 * math.pi * R ** 3 for R in radii]
    for i in range(len(radii) - 1):
        for j in (i, i + 1):
            ca, cv = cap(radii[j], a)
            areas[j] -= ca
            vols[j] -= cv
    energy = lambda c0: sum(0.5 * (2 / R - c0) ** 2 * A for R, A in zip(radii, areas))  # noqa: E731
    return sum(areas), sum(vols), energy


def chains():
    """{name: (radii, neck)}: the seeded symmetric optimum and the homogeneous chain of its area
    and volume."""
    from scipy.optimize import fsolve
    R_large, r_small, n_small = sharp_optimum_radii()
    inh = [R_large] + [r_small] * n_small + [R_large]
    A, V, _ = necked(inh, NECK)

    def residual(x):
        a, v, _ = necked([x[0]] * 8, x[1])
        return [a / A - 1, v / V - 1]
    R, b = fsolve(residual, [3 * LAM, NECK], xtol=1e-13)
    return {"inhomogeneous": (inh, NECK), "homogeneous": ([float(R)] * 8, float(b))}


def geometry_sets(radii, neck, h):
    from dolfinx_pearl.shapes import chain_length
    return {"geometry.radii": radii, "geometry.neck": neck,
            "geometry.domain_length": math.ceil(chain_length(radii, 0.0, neck) + 2 * ROOM),
            "geometry.domain_radius": math.ceil(max(radii) + ROOM), "mesh.h": h, "mesh.h_far": 2.0,
            "model.area_constraint": "global", **QUIET}


def plan(h):
    return [study.Run(f"seeded-{name}-h{h:g}", "chain-static",
                      {**geometry_sets(radii, neck, h), "model.c0": C0, "time.t_end": T_END,
                       "time.dt_max": 1.0e5}, RUNS / f"seeded-{name}-h{h:g}")
            for name, (radii, neck) in chains().items()]


def binned_profile(z, r):
    """r(z) of the contour on stations 1 eps apart over the chain's extent: the outermost r in
    each bin, 0 where a bin has no membrane (a pinched neck)."""
    inside = r > 0.0
    z, r = z[inside], r[inside]
    edges = np.arange(z.min(), z.max() + 1.0, 1.0)
    idx = np.clip(np.digitize(z, edges) - 1, 0, len(edges) - 1)
    rb = np.zeros(len(edges))
    np.maximum.at(rb, idx, r)
    return edges + 0.5, rb


def bulges_and_necks(zb, rb, window=4):
    """Bulges: local maxima of r(z) over +-window eps (r > 3 eps); necks: the least r between two
    consecutive bulges (0: pinched).  Returns ([(z, r)] bulges, [(z, r)] necks)."""
    bul = [(zb[i], rb[i]) for i in range(len(rb))
           if rb[i] > 3.0 and rb[i] == rb[max(0, i - window):i + window + 1].max()]
    bul = [b for k, b in enumerate(bul) if k == 0 or b[0] - bul[k - 1][0] > window]
    nec = []
    for (z0, _), (z1, _) in zip(bul[:-1], bul[1:]):
        m = (zb > z0) & (zb < z1)
        i = np.flatnonzero(m)[np.argmin(rb[m])]
        nec.append((zb[i], rb[i]))
    return bul, nec


def analyse(run):
    rows = []
    hist = {float(x["t"]): x for x in study.read_history(run.out)}
    for frame in runio.RunOutput(run.out).frames("phi"):
        prof = analysis.membrane_profile(frame.points, frame.values, cells=frame.cells)
        zb, rb = binned_profile(np.asarray(prof.z), np.asarray(prof.r))
        bul, nec = bulges_and_necks(zb, rb)
        whole = all(n > 0.5 for _, n in nec)
        x = hist.get(frame.t) or min(hist.values(), key=lambda x: abs(float(x["t"]) - frame.t))
        rows.append(dict(run=run.name, t=frame.t, energy=float(x["energy_helfrich"]), area=float(x["area"]),
                         volume=float(x["volume"]), c0_lambda=float(x["c0_lambda"]), connected=whole,
                         n_bulges=len(bul), bulges=" ".join(f"{b:.2f}" for _, b in bul),
                         necks=" ".join(f"{n:.2f}" for _, n in nec),
                         ratio=max(b for _, b in bul) / min(b for _, b in bul) if bul else None))
    return rows


def summarise(rows, t_common):
    """Per run: the end state, when the first neck pinched, and E at the time both runs reached."""
    out = []
    for name in dict.fromkeys(r["run"] for r in rows):
        rr = [r for r in rows if r["run"] == name]
        h = [(float(x["t"]), float(x["energy_helfrich"])) for x in study.read_history(RUNS / name)]
        pinched = [r["t"] for r in rr if not r["connected"]]
        end = rr[-1]
        out.append(dict(run=name, t_final=end["t"], energy_initial=h[0][1], energy_final=end["energy"],
                        t_common=t_common, energy_at_t_common=float(np.interp(t_common, *zip(*h))),
                        first_pinch_t=pinched[0] if pinched else None, n_bulges_initial=rr[0]["n_bulges"],
                        bulges_initial=rr[0]["bulges"], n_bulges_final=end["n_bulges"], bulges_final=end["bulges"],
                        necks_final=end["necks"], ratio_initial=rr[0]["ratio"], ratio_final=end["ratio"],
                        c0_lambda=end["c0_lambda"], area_drift=abs(end["area"] / rr[0]["area"] - 1),
                        volume_drift=abs(end["volume"] / rr[0]["volume"] - 1)))
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--h", type=float, nargs="+", default=[1.0])
    ap.add_argument("--report", action="store_true",
                    help="analyse the runs' folders as they are (finished or stopped), run nothing")
    a = study.arguments(ap)
    rows, sharp = [], []
    for h in a.h:
        runs = plan(h)
        if not a.report:
            study.run_all(runs, ok=None)
        for run in runs:
            if (run.out / "history.csv").exists():
                rows += analyse(run)
                print(rows[-1], flush=True)
    for name, (radii, neck) in chains().items():
        A, V, energy = necked(radii, neck)
        sharp.append(dict(chain=name, radii=" ".join(f"{R:.4f}" for R in radii), neck=neck, area=A, volume=V,
                          c0=C0, energy_sharp_necked=energy(C0), c0_lambda_sharp=C0 * V / A,
                          energy_sharp_spheres=sum(energetics.helfrich_sphere_energy(R, C0) for R in radii)))
    study.write_csv(HERE / "seeded_sharp.csv", sharp)
    if rows:
        study.write_csv(HERE / "seeded.csv", rows)
        t_common = min(max(r["t"] for r in rows if r["run"] == n) for n in {r["run"] for r in rows})
        summary = summarise(rows, t_common)
        study.write_csv(HERE / "seeded_summary.csv", summary)
        for x in summary:
            print(x)
        plot(rows)


def plot(rows):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection
    names = list(dict.fromkeys(r["run"] for r in rows))
    fig = plt.figure(figsize=(11, 3.2 + 1.6 * len(names)))
    gs = fig.add_gridspec(1 + len(names), 2, height_ratios=[2.2] + [1.0] * len(names))
    ax1, ax2 = fig.add_subplot(gs[0, 0]), fig.add_subplot(gs[0, 1])
    for name in names:
        rr = [r for r in rows if r["run"] == name and r["t"] > 0]
        t = [r["t"] for r in rr]
        ax1.loglog(t, [r["energy"] for r in rr], label=name)
        ax2.semilogx(t, [r["ratio"] for r in rr], label=name)
    ax1.set_xlabel("t")
    ax1.set_ylabel("E (Helfrich, kappa = 1)")
    ax2.set_xlabel("t")
    ax2.set_ylabel("largest / smallest bulge radius")
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    for k, name in enumerate(names):
        ax = fig.add_subplot(gs[1 + k, :])
        frames = list(runio.RunOutput(RUNS / name).frames("phi"))
        for frame, colour in ((frames[0], "0.6"), (frames[-1], "k")):
            prof = analysis.membrane_profile(frame.points, frame.values, cells=frame.cells)
            ax.add_collection(LineCollection(prof.mirrored_segments(), colors=colour, linewidths=0.7))
        end = [r for r in rows if r["run"] == name][-1]
        ax.set_xlim(-140, 140)
        ax.set_ylim(-24, 24)
        ax.set_aspect("equal")
        ax.set_yticks([])
        ax.set_title(f"{name}: t = 0 (grey) and t = {end['t']:.3g} (black), bulges {end['bulges']}, "
                     f"necks {end['necks']}", fontsize=7, loc="left")
    fig.tight_layout()
    fig.savefig(HERE / "seeded.png", dpi=110)


if __name__ == "__main__":
    main()
