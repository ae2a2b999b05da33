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


# Finer resolutions by the spheres one at a time: with gap = 8 (>= 32 eps at eps = 1/4) the
# spheres of a chain do not interact, so a chain's energy is the sum of its spheres' (checked at
# (1, 1/4) against the chains above); each sphere alone in
# the chain's own surroundings (4 of the gap either side, the same domain radius), meshed with a
# fine band of FINE_BAND_EPS eps about the membrane (geometry.fine_band)
SINGLE_RESOLUTIONS = ((1.0, 0.25), (0.5, 0.125), (0.25, 0.0625))
FINE_BAND_EPS = 4.0


def chains():
    small_large, _ = inhomogeneous_radii()
    return {"homogeneous": [energetics.R_HOM * LAMBDA] * N,
            "inhomogeneous": [R * LAMBDA for R in small_large]}


def band_sets(eps, h, c0_lambda):
    return {"model.c0": c0_lambda / LAMBDA, "mesh.h": h, "model.eps": eps,
            "geometry.fine_band": FINE_BAND_EPS * eps}


def plan_single():
    """One run per distinct radius, resolution and C0: (radius, eps, h, c0_lambda, Run)."""
    radii = sorted({round(R, 12) for rs in chains().values() for R in rs})
    runs = []
    for eps, h in SINGLE_RESOLUTIONS:
        for c0_lambda in C0_LAMBDA:
            for R in radii:
                sets = {**band_sets(eps, h, c0_lambda), "geometry.radii": [R],
                        "geometry.domain_length": 2 * R + 8.0}
                name = f"sphere-R{R:.3f}-h{h:g}-c{c0_lambda:g}-eps{eps:g}"
                runs.append((R, eps, h, c0_lambda, study.Run(name, "chain-static", sets, RUNS / name)))
    return runs


def main_single(report_only=False):
    """Run the spheres (``report_only``: only read the finished ones) and write the tables from
    every complete (chain, resolution, C0)."""
    planned = plan_single()
    if report_only:
        done = [study.finished(run) for *_, run in planned]
    else:
        done = study.run_all(run for *_, run in planned)
    energy = {}
    for (R, eps, h, c0_lambda, _), d in zip(planned, done):
        if d is not None:
            energy[R, eps, h, c0_lambda] = d.summary
    rows = []
    for eps, h in SINGLE_RESOLUTIONS:
        for c0_lambda in C0_LAMBDA:
            c0 = c0_lambda / LAMBDA
            for chain, radii in chains().items():
                if any((round(R, 12), eps, h, c0_lambda) not in energy for R in radii):
                    continue
                parts = [energy[round(R, 12), eps, h, c0_lambda] for R in radii]
                e = sum(p["energy_helfrich"] for p in parts)
                e_sharp = sharp_energy(radii, c0)
                rows.append(dict(chain=chain, spheres=len(radii), eps=eps, h_over_eps=h / eps,
                                 c0_lambda=c0_lambda, eps_over_r_min=eps / min(radii),
                                 energy=e, energy_sharp=e_sharp, rel_error=e / e_sharp - 1,
                                 area_rel=sum(p["area"] for p in parts) / sum(4 * math.pi * R ** 2 for R in radii) - 1,
                                 unknowns_per_sphere=max(p["unknowns_total"] for p in parts),
                                 wall_s=sum(p["wall_s"] for p in parts)))
                print(rows[-1], flush=True)
    # a line needs two C0 with both chains
    resolutions = [(eps, h) for eps, h in SINGLE_RESOLUTIONS
                   if len({r["c0_lambda"] for r in rows if r["eps"] == eps and r["h_over_eps"] == h / eps}) >= 2]
    crossings, fit = crossings_of(rows, resolutions), eps2_fit(rows)
    study.write_csv(HERE / "sums.csv", rows)
    study.write_csv(HERE / "crossing_sums.csv", crossings)
    study.write_csv(HERE / "eps2_fit.csv", fit)
    (HERE / "sums.md").write_text(sums_markdown(rows, crossings, fit))
    return rows


def sums_markdown(rows, crossings, fit):
    """The README's tables from sums.csv, crossing_sums.csv and eps2_fit.csv."""
    out = ["| eps, h | eps/R_min | " + " | ".join(f"{c:g} hom / inh" for c in C0_LAMBDA) + " |",
           "|---|---|" + "---|" * len(C0_LAMBDA)]
    for eps, h in SINGLE_RESOLUTIONS:
        e = {(r["chain"], r["c0_lambda"]): r for r in rows if r["eps"] == eps and r["h_over_eps"] == h / eps}
        if not e:
            continue
        cells = [f"{100 * e['homogeneous', c]['rel_error']:+.2f} % / {100 * e['inhomogeneous', c]['rel_error']:+.2f} %"
                 if ("homogeneous", c) in e and ("inhomogeneous", c) in e else "–" for c in C0_LAMBDA]
        out.append(f"| {eps:g}, eps/{eps / h:g} | {next(iter(e.values()))['eps_over_r_min']:.3f} | "
                   + " | ".join(cells) + " |")
    out += ["", "| eps, h | C0c phase field | difference from sharp | slope |", "|---|---|---|---|"]
    out += [f"| {c['eps']:g}, eps/{1 / c['h_over_eps']:g} | {c['c0c_phase_field']:.4f} | {c['difference']:+.4f} | "
            f"{c['slope']:.2f} |" for c in crossings]
    out += ["", "| chain | C0 lambda | c (fit, eps = 1, 1/2, 1/4) | c (finest eps alone) | max residual | "
            "eps/R_min for 1 % | c_bare (eps = 1, 1/2, 1/4) |", "|---|---|---|---|---|---|---|"]
    out += [f"| {f['chain']} | {f['c0_lambda']:g} | {f['c']:.2f} | {f['c_finest']:.2f} | {100 * f['max_fit_residual']:.2f} % | "
            f"{f['eps_over_r_for_1pc']:.3f} | {f['c_bare']} |" for f in fit]
    return "\n".join(out) + "\n"


def crossings_of(rows, resolutions):
    _, c0c = inhomogeneous_radii()
    out = []
    for eps, h in resolutions:
        e = {(r["chain"], r["c0_lambda"]): r for r in rows if r["eps"] == eps and r["h_over_eps"] == h / eps}
        cs = [c for c in C0_LAMBDA if ("homogeneous", c) in e and ("inhomogeneous", c) in e]
        de = np.array([e["homogeneous", c]["energy"] - e["inhomogeneous", c]["energy"] for c in cs])
        slope, intercept = np.polyfit(np.array(cs), de, 1)
        out.append(dict(eps=eps, h_over_eps=h / eps, c0c_phase_field=-intercept / slope, c0c_sharp=c0c,
                        difference=-intercept / slope - c0c, slope=slope, c0_lambda_points=len(cs)))
    return out


def eps2_fit(rows):
    """E/E_sharp - 1 = c (eps/R)^2 per chain and C0 at h = eps/4 (R: the chain's smallest radius;
    least squares through the origin over eps = 1, 1/2, 1/4) and the eps/R that 1 % needs."""
    out = []
    for chain in chains():
        for c0_lambda in C0_LAMBDA:
            sel = [r for r in rows if r["chain"] == chain and r["c0_lambda"] == c0_lambda and r["h_over_eps"] == 0.25]
            if not sel:
                continue
            x = np.array([r["eps_over_r_min"] ** 2 for r in sel])
            y = np.array([r["rel_error"] for r in sel])
            c = float(x @ y / (x @ x))
            c_fine = float(y[np.argmin(x)] / x.min())    # from the finest eps alone
            # the same excess per sphere in units of the bare bending energy 8 pi:
            # E - E_sharp = 8 pi c_bare sum_i (eps/R_i)^2  (c = c_bare / (1 - C0 R/2)^2 for equal R)
            radii = chains()[chain]
            bare = [(r["energy"] - r["energy_sharp"]) / (8 * math.pi * sum((r["eps"] / R) ** 2 for R in radii))
                    for r in sel]
            out.append(dict(chain=chain, c0_lambda=c0_lambda, c=c, c_finest=c_fine,
                            max_fit_residual=float(np.max(np.abs(y - c * x))),
                            eps_over_r_for_1pc=math.sqrt(0.01 / c_fine) if c_fine > 0 else math.inf,
                            c_bare=" ".join(f"{b:.3f}" for b in bare)))
    return out


def main():
    import sys
    if sys.argv[1:2] == ["sums"]:
        report_only = "report" in sys.argv[2:]
        study.arguments(argv=[a for a in sys.argv[2:] if a != "report"])
        return main_single(report_only)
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
