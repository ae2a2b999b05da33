"""Fig. 4's energetic argument in the phase field: prepared chains at t = 0 (issue 13, section 4).

The homogeneous chain (N = 8 spheres of radius 3 lambda) against the inhomogeneous chain of the
same area and volume that the sharp-interface calculation (dolfinx_pearl/energetics.py) finds
optimal at its critical C0c = 0.9548/lambda (one large sphere and n = 8 small ones, integer n,
both constraints exact), lambda = 4, at (eps, h) = (1, 1/2), (1, 1/4) and (1/2, 1/4) and three C0
around C0c.
For a fixed configuration the sharp Delta E = E_hom - E_inh is linear in C0 (energetics.py); the
phase field's Delta E is fitted by a line and its zero compared with the sharp crossing.
Writes chains.csv, crossing.csv, chains.png here; the runs go to results/runs/fig4-static/.
Run: ./run.sh py list >/dev/null && .venv/bin/python results/fig4-static/chains.py [--dry-run]
"""
import math
import pathlib

import numpy as np

from dolfinx_pearl import energetics, study

HERE = pathlib.Path(__file__).resolve().parent
RUNS = HERE.parents[1] / "results" / "runs" / "fig4-static"
LAMBDA = 4.0           # V/A: at eps = 1 the smallest radius, 2.60 lambda, is 10.4 eps
N = 8
C0_LAMBDA = (0.90, 0.95, 1.00)
RESOLUTIONS = ((1.0, 0.5), (1.0, 0.25), (0.5, 0.25))   # (eps, h)


def inhomogeneous_radii():
    """The configuration optimal at the sharp C0c (radii in units of lambda) and that C0c."""
    c0c = energetics.critical_c0(N, "optimised")
    i, (n, r_s, R_L) = energetics._optimal_n_index(c0c + 1e-9, N)
    return [r_s[i]] * int(n[i]) + [R_L[i]], c0c


def sharp_energy(radii, c0):
    return float(sum(energetics.helfrich_sphere_energy(R, c0) for R in radii))


def plan():
    small_large, _ = inhomogeneous_radii()
    chains = {"homogeneous": [energetics.R_HOM * LAMBDA] * N,
              "inhomogeneous": [R * LAMBDA for R in small_large]}
    runs = []
    for eps, h in RESOLUTIONS:
        for c0_lambda in C0_LAMBDA:
            for chain, radii in chains.items():
                sets = {"geometry.radii": radii, "model.c0": c0_lambda / LAMBDA, "mesh.h": h,
                        "model.eps": eps}
                name = f"{chain}-h{h:g}-c{c0_lambda:g}" + ("" if eps == 1 else f"-eps{eps:g}")
                runs.append((chain, radii, eps, h, c0_lambda,
                             study.Run(name, "chain-static", sets, RUNS / name)))
    return runs


def main():
    study.arguments()
    planned = plan()
    done = study.run_all(run for *_, run in planned)
    rows = []
    for (chain, radii, eps, h, c0_lambda, _), d in zip(planned, done):
        s = d.summary
        c0 = c0_lambda / LAMBDA
        e_sharp = sharp_energy(radii, c0)
        area_sharp = sum(4 * math.pi * R ** 2 for R in radii)
        volume_sharp = sum(4 / 3 * math.pi * R ** 3 for R in radii)
        rows.append(dict(chain=chain, spheres=len(radii), eps=eps, h_over_eps=h / eps, c0_lambda=c0_lambda,
                         energy=s["energy_helfrich"], energy_sharp=e_sharp,
                         rel_error=s["energy_helfrich"] / e_sharp - 1,
                         area_rel=s["area"] / area_sharp - 1, volume_rel=s["volume"] / volume_sharp - 1,
                         unknowns=s["unknowns_total"], wall_s=s["wall_s"]))
        print(rows[-1], flush=True)
    study.write_csv(HERE / "chains.csv", rows)
    _, c0c = inhomogeneous_radii()
    crossings = []
    for eps, h in RESOLUTIONS:
        e = {(r["chain"], r["c0_lambda"]): r for r in rows if r["eps"] == eps and r["h_over_eps"] == h / eps}
        x = np.array(C0_LAMBDA)
        de = np.array([e["homogeneous", c]["energy"] - e["inhomogeneous", c]["energy"] for c in C0_LAMBDA])
        de_sharp = np.array([e["homogeneous", c]["energy_sharp"] - e["inhomogeneous", c]["energy_sharp"]
                             for c in C0_LAMBDA])
        slope, intercept = np.polyfit(x, de, 1)
        curvature = np.polyfit(x, de, 2)[0]  # sharp: exactly linear; this says how far from it
        crossings.append(dict(eps=eps, h_over_eps=h / eps, c0c_phase_field=-intercept / slope, c0c_sharp=c0c,
                              difference=-intercept / slope - c0c, slope=slope,
                              slope_sharp=np.polyfit(x, de_sharp, 1)[0], quadratic_coefficient=curvature,
                              **{f"dE_{c:g}": v for c, v in zip(C0_LAMBDA, de)},
                              **{f"dE_sharp_{c:g}": v for c, v in zip(C0_LAMBDA, de_sharp)}))
        print(crossings[-1], flush=True)
    study.write_csv(HERE / "crossing.csv", crossings)
    plot(rows, crossings)


def plot(rows, crossings):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4))
    c = np.linspace(0.85, 1.05, 50)
    small_large, c0c = inhomogeneous_radii()
    sharp = [sharp_energy([energetics.R_HOM] * N, x) - sharp_energy(small_large, x) for x in c]
    ax1.plot(c, sharp, "k-", label="sharp interface")
    for (eps, h), mark in zip(RESOLUTIONS, "os^"):
        label = f"eps = {eps:g}, h = eps/{eps / h:g}"
        mine = [r for r in rows if r["eps"] == eps and r["h_over_eps"] == h / eps]
        e = {(r["chain"], r["c0_lambda"]): r["energy"] for r in mine}
        ax1.plot(C0_LAMBDA, [e["homogeneous", x] - e["inhomogeneous", x] for x in C0_LAMBDA], mark,
                 label=f"phase field, {label}")
        for chain, ls in (("homogeneous", "-"), ("inhomogeneous", "--")):
            sel = [r for r in mine if r["chain"] == chain]
            ax2.plot([r["c0_lambda"] for r in sel], [100 * r["rel_error"] for r in sel], ls,
                     marker=mark, label=f"{chain[:5]}., {label}")
    ax1.axhline(0, color="0.5", lw=0.8)
    ax1.axvline(c0c, color="0.5", lw=0.8, ls=":")
    ax1.set_xlabel("C0 lambda")
    ax1.set_ylabel("E_hom - E_inh (kappa = 1)")
    ax1.set_title(f"N = {N}: sign flip (sharp C0c = {c0c:.4f})")
    ax1.legend(fontsize=8)
    ax2.set_xlabel("C0 lambda")
    ax2.set_ylabel("E / E_sharp - 1 (%)")
    ax2.set_title("phase-field energy of each chain")
    ax2.legend(fontsize=7)
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(HERE / "chains.png", dpi=120)


if __name__ == "__main__":
    main()
