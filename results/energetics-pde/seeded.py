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
    with open(run.out / "history.csv") as f:
        hist = {float(x["t"]): x for x in csv.DictReader(f)}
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


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--h", type=float, nargs="+", default=[1.0])
    a = study.arguments(ap)
    rows, sharp = [], []
    for h in a.h:
        runs = plan(h)
        study.run_all(runs, ok=None)
        for run in runs:
            if (run.out / "history.csv").exists():
                rows += analyse(run)
                print(rows[-1], flush=True)
    c0 = C0
    for name, (radii, neck) in chains().items():
        A, V, energy = necked(radii, neck)
        sharp.append(dict(chain=name, radii=" ".join(f"{R:.4f}" for R in radii), neck=neck, area=A, volume=V,
                          c0=c0, energy_sharp_necked=energy(c0), c0_lambda_sharp=c0 * V / A,
                          energy_sharp_spheres=sum(energetics.helfrich_sphere_energy(R, c0) for R in radii)))
    study.write_csv(HERE / "seeded_sharp.csv", sharp)
    if rows:
        study.write_csv(HERE / "seeded.csv", rows)
        plot(rows)


def plot(rows):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
    for name in dict.fromkeys(r["run"] for r in rows):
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
    fig.tight_layout()
    fig.savefig(HERE / "seeded.png", dpi=110)


if __name__ == "__main__":
    main()
