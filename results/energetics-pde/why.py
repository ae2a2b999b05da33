"""Why the closed tube at C0 lambda = 1.1 does not reach the sharp-interface ratio 2.3-2.8
(issue 13, section 4, dynamic check): the r0 = 10 closed tube of h_convergence.csv, rerun with
its recorded calibrated C0 (same scene, same sets, so the same run), every stored step analysed:

* necks.csv: per step, the radius of each final neck (r(z) at the final necks' z, the minimum
  within 3 eps of it) and the volume of each segment between them (the z-slab's diffuse volume
  int (1 - phi)/2 of its cells, the conserved one; the base segment ends at the
  mirror plane z = 0, the tip one holds the far field's tiny share): how much volume crosses
  a neck while its radius is above / below 2 eps.
* why.csv: per run, the end state's energy against (a) the sharp equal-sphere chain of the run's
  area and volume, (b) the sharp energy of spheres holding the end state's segment volumes (the
  "prepared chain of the same radii"), the energy's rate of descent at the end, and the sharp
  optimum's count of spheres.

    ./run.sh py list >/dev/null && .venv/bin/python results/energetics-pde/why.py [--dry-run]

Runs go to results/runs/energetics-pde/ (not committed).
"""
import csv
import math
import pathlib

import numpy as np

from dolfinx_pearl import analysis, energetics, runio, study

HERE = pathlib.Path(__file__).resolve().parent
RUNS = HERE.parents[1] / "results" / "runs" / "energetics-pde"
T_END = 1.7e5          # the time h_convergence.csv's runs stopped at
C0_LAMBDA = 1.1
# h = eps only: the h = eps/2 run (1487 s when h_convergence.csv was made) crawled at ~70 s per
# step on the loaded machine and was stopped at t = 4.8e4; add 0.5 here to analyse it too
H = (1.0,)
TRAPZ = getattr(np, "trapezoid", None) or np.trapz
SETS = {"boundary.base": "closed", "model.area_constraint": "global", "time.t_end": T_END,
        "output.progress": False}


def plan():
    with open(HERE / "h_convergence.csv") as f:
        c0 = {r["run"]: float(r["c0"]) for r in csv.DictReader(f)}
    runs = []
    for h in H:
        name = f"inhomogeneous-closed-r10-h{h:g}"
        runs.append(study.Run(name, "inhomogeneous", {**SETS, "mesh.h": h, "model.c0": c0[name]},
                              RUNS / name))
    return runs


def profiles(run_dir):
    """(t, z, r of the profile, the diffuse volume density per cell and the cells' z) per step."""
    out = runio.RunOutput(run_dir)
    for frame in out.frames("phi"):
        prof = analysis.membrane_profile(frame.points, frame.values, cells=frame.cells)
        yield frame.t, np.asarray(prof.z), np.asarray(prof.r), *cell_volumes(frame)


def cell_volumes(frame):
    """The diffuse volume int (1 - phi)/2 2 pi r dA of each P1 triangle (midpoint rule in r) and
    its centroid's z: summed over z-slabs it is each segment's share of the conserved volume."""
    x, c, phi = frame.points, np.asarray(frame.cells), frame.values
    p0, p1, p2 = x[c[:, 0], :2], x[c[:, 1], :2], x[c[:, 2], :2]
    area = 0.5 * np.abs((p1[:, 0] - p0[:, 0]) * (p2[:, 1] - p0[:, 1]) - (p2[:, 0] - p0[:, 0]) * (p1[:, 1] - p0[:, 1]))
    r = (p0[:, 1] + p1[:, 1] + p2[:, 1]) / 3.0
    inside = (1.0 - phi[c].mean(axis=1)) / 2.0
    return area * inside * 2.0 * math.pi * r, (p0[:, 0] + p1[:, 0] + p2[:, 0]) / 3.0


def segment_volumes(dv, zc, cuts):
    """The diffuse volume between consecutive cuts (z ascending, 0 first)."""
    return [float(dv[(zc >= a) & (zc < b)].sum()) for a, b in zip(cuts[:-1], cuts[1:])]


def neck_history(run):
    """Rows (t, neck radii at the final necks, segment volumes) for every stored step."""
    frames = list(profiles(run.out))
    t_end, z_end, r_end = frames[-1][:3]
    pa = analysis.find_pearls(analysis.Profile(z_end, r_end, np.zeros((0, 2, 2))))
    # the final necks, base first; a pinched neck is a gap: its middle
    necks = sorted([zn for zn, _ in pa.necks] + [0.5 * (a + b) for a, b in pa.gaps])
    necks = [zn for i, zn in enumerate(necks) if i == 0 or zn - necks[i - 1] > 3.0]  # a pinched neck is both
    z_tip = float(z_end[r_end > 0].max())
    cuts = [0.0] + necks + [z_tip + 5.0]
    rows = []
    cuts[-1] = math.inf
    for t, z, r, dv, zc in frames:
        radii = []
        for zn in necks:
            m = np.abs(z - zn) <= 3.0
            radii.append(float(r[m].min()) if m.any() else float("nan"))
        rows.append(dict(t=t, necks=radii, volumes=segment_volumes(dv, zc, cuts)))
    return necks, rows, pa


def exchanged(rows, k, below):
    """Volume through neck k (cumulative |change| of the volume on its tip side), split by
    whether the neck radius was above ``below``: (above, below)."""
    up = dn = 0.0
    for r0, r1 in zip(rows[:-1], rows[1:]):
        dv = abs(sum(r1["volumes"][k + 1:]) - sum(r0["volumes"][k + 1:]))
        if min(r0["necks"][k], r1["necks"][k]) > below:
            up += dv
        else:
            dn += dv
    return up, dn


def sharp_sphere_energy(volumes, c0, base_half=True):
    """Sharp Helfrich energy of spheres holding these volumes (the base segment is half a sphere
    across the mirror plane: a sphere of twice its volume, half its energy)."""
    e = 0.0
    for i, v in enumerate(volumes):
        full = 2 * v if (i == 0 and base_half) else v
        R = (3 * full / (4 * math.pi)) ** (1 / 3)
        e += (0.5 if (i == 0 and base_half) else 1.0) * energetics.helfrich_sphere_energy(R, c0)
    return e


def sharp_optimum(large, n_spheres=8, c0=C0_LAMBDA):
    """The sharp chain of least energy with the area and volume of ``n_spheres`` spheres of 3
    lambda (lambda = 1), made of ``large`` equal large spheres and n equal small ones (n free,
    integer): large = 1 is energetics.py's optimised chain; large = 2 the mirror-symmetric one
    that the closed capsule (a tip at each end) can reach."""
    from scipy.optimize import brentq
    a, v = n_spheres * 9.0, n_spheres * 27.0          # sum R^2, sum R^3
    best = None
    for n in range(1, 100):
        def residual(R):
            return n * ((a - large * R * R) / n) ** 1.5 + large * R ** 3 - v
        lo, hi = math.sqrt(a / (n + large)) * (1 + 1e-12), math.sqrt(a / large) * (1 - 1e-12)
        if residual(lo) * residual(hi) > 0:
            continue
        R = brentq(residual, lo, hi)
        r = math.sqrt((a - large * R * R) / n)
        e = n * energetics.helfrich_sphere_energy(r, c0) + large * energetics.helfrich_sphere_energy(R, c0)
        if best is None or e < best["energy"]:
            best = dict(large=large, small=n, spheres=n + large, r_small=r, R_large=R, ratio=R / r, energy=e,
                        energy_hom=n_spheres * energetics.helfrich_sphere_energy(3.0, c0),
                        large_volume_fraction=large * R ** 3 / v)
    best["dE_over_E_hom"] = 1 - best["energy"] / best["energy_hom"]
    return best


def main():
    study.arguments()
    runs = plan()
    done = study.run_all(runs)
    why, necks_csv = [], []
    for run, d in zip(runs, done):
        s = d.summary
        c0 = s["parameters"]["model"]["c0"]
        necks, rows, pa = neck_history(run)
        for row in rows:
            necks_csv.append(dict(run=run.name, t=row["t"],
                                  **{f"neck{k}_z{z:.0f}": v for k, (z, v) in enumerate(zip(necks, row["necks"]))},
                                  **{f"volume{k}": v for k, v in enumerate(row["volumes"])}))
        h = study.read_history(run.out)
        e = [float(x["energy_helfrich"]) for x in h]
        t = [float(x["t"]) for x in h]
        i_half = min(range(len(t)), key=lambda i: abs(t[i] - 0.5 * t[-1]))
        lam = s["volume_initial"] / s["area_initial"]
        R = 3 * lam
        e_hom = s["area_initial"] / (4 * math.pi * R ** 2) * energetics.helfrich_sphere_energy(R, c0)
        vol = rows[-1]["volumes"]
        v0 = rows[0]["volumes"]
        ex = [exchanged(rows, k, 2.0) for k in range(len(necks))]
        pinch_t = []
        for k in range(len(necks)):
            below = [row["t"] for row in rows if row["necks"][k] <= 2.0]
            pinch_t.append(below[0] if below else None)
        # radii of spheres with the segment volumes (the base one mirrored), tip first
        radii = [(3 * (2 * v if i == 0 else v) / (4 * math.pi)) ** (1 / 3) for i, v in enumerate(vol)][::-1]
        why.append(dict(
            run=run.name, h=s["parameters"]["mesh"]["h"], c0=c0, t=s["t"], n_pearls=s["n_pearls"],
            pearl_radii=" ".join(f"{r:.1f}" for _, r in s["pearls"]),
            neck_z=" ".join(f"{z:.1f}" for z in necks),
            neck_t_below_2eps=" ".join("-" if x is None else f"{x:.3g}" for x in pinch_t),
            segment_volume_initial=" ".join(f"{v:.0f}" for v in v0[::-1]),
            segment_volume_final=" ".join(f"{v:.0f}" for v in vol[::-1]),
            volume_through_necks_above_2eps=" ".join(f"{a:.0f}" for a, _ in ex[::-1]),
            volume_through_necks_below_2eps=" ".join(f"{b:.0f}" for _, b in ex[::-1]),
            equal_volume_sphere_radii=" ".join(f"{r:.2f}" for r in radii),
            equal_volume_ratio=max(radii) / min(radii),
            energy_final=e[-1], energy_initial=e[0],
            energy_drop_last_half=(e[i_half] - e[-1]) / e[-1],
            energy_hom_sharp=e_hom, energy_segments_sharp=sharp_sphere_energy(vol, c0),
            spheres_hom=s["area_initial"] / (4 * math.pi * R ** 2)))
        print(why[-1], flush=True)
    study.write_csv(HERE / "why.csv", why)
    cols = sorted({k for r in necks_csv for k in r}, key=lambda k: (k != "run", k != "t", k))
    study.write_csv(HERE / "necks.csv", necks_csv, columns=cols)
    study.write_csv(HERE / "why_sharp.csv", [sharp_optimum(m) for m in (1, 2)])
    plot(necks_csv, why)


def plot(necks_csv, why):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, len(why), figsize=(6 * len(why), 4), squeeze=False)
    for ax, w in zip(axes[0], why):
        rows = [r for r in necks_csv if r["run"] == w["run"]]
        t = [r["t"] for r in rows]
        neck_keys = sorted(k for k in rows[0] if k.startswith("neck"))
        vol_keys = sorted(k for k in rows[0] if k.startswith("volume"))
        for k in neck_keys:
            ax.plot(t, [r[k] for r in rows], label=f"neck r at z = {k.split('_z')[1]}")
        ax.axhline(2.0, color="0.5", ls=":", lw=0.8)
        ax.set_xscale("log")
        ax.set_xlabel("t")
        ax.set_ylabel("neck radius (eps)")
        ax2 = ax.twinx()
        for k in vol_keys:
            v = [r[k] for r in rows]
            ax2.plot(t, [x / v[0] if v[0] else 0 for x in v], "--", lw=0.8)
        ax2.set_ylabel("segment volume / initial (dashed)")
        ax.set_title(f"{w['run']}", fontsize=9)
        ax.legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    fig.savefig(HERE / "why.png", dpi=110)


if __name__ == "__main__":
    main()
