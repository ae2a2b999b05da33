"""Stability limit dt_max(h) of the explicit scheme (dolfinx_pearl/fd_explicit.py), measured.

Bisection between a dt that stays bounded and one that blows up (3000 steps from the scene's
initial state plus 1e-10 noise; blown up = non-finite or |phi| > 2), to 1 % relative, on a
small closed tube (r0 = 6, tip at z = 30, 40 x 16 domain, C0 lambda = 0.68):

* fixed eps = 1, h = 1, 1/2, 1/4, 1/8          (linearised: dt_max ~ h^6 / eps^4)
* eps = h = 2, 1, 1/2, 1/4 (the paper's choice)  (linearised: dt_max ~ h^2)

and compares with the linearised (von Neumann) bound 1/(M lam_max (a + eps^2 lam_max)^2),
evaluated with the lattice's exact lam_max (README).  Then the cost of the full tip-pearling
run with the explicit scheme: per-step wall on the 200 x 40 lattice (eps = h = 1) and on the
400 x 80 lattice (h = 0.5, the FEM benchmark's resolution at the membrane) times the number
of steps to t = 3e6 at the measured dt_max, against the implicit benchmark (extrapolated:
the explicit run itself is not done).

    .venv/bin/python results/fd-stability/stability.py     (or stability.sh; ~3 min)
"""
import csv
import json
import os
import pathlib
import time

import numpy as np

from dolfinx_pearl import scenes
from dolfinx_pearl.fd_explicit import FDExplicit, bisect_dt_max

HERE = pathlib.Path(__file__).resolve().parent
ROOT = HERE.parent.parent

N_STEPS, RTOL = 3000, 0.01
TUBE = ["geometry.radius=6", "geometry.length=30", "geometry.domain_length=40",
        "geometry.domain_radius=16", "boundary.base=closed", 'model.c0="0.68/lambda"']
SERIES = {"fixed-eps": [(h, 1.0) for h in (1.0, 0.5, 0.25, 0.125)],
          "eps=h": [(h, h) for h in (2.0, 1.0, 0.5, 0.25)]}


def log(msg):
    print(msg, flush=True)


def slope(x, y):
    return float(np.polyfit(np.log(x), np.log(y), 1)[0])


def measure_series():
    rows = []
    for series, points in SERIES.items():
        for h, eps in points:
            p = scenes.load("tip-pearling", TUBE + [f"model.eps={eps}"])
            sim = FDExplicit(p, h)
            bound = sim.linear_dt_bound()
            t0 = time.perf_counter()
            lo, hi, ev = bisect_dt_max(p, h, N_STEPS, RTOL)
            rows.append(dict(series=series, h=h, eps=eps, nz=sim.nz, nr=sim.nr,
                             lambda_max=sim.lambda_max(), dt_stable=lo, dt_unstable=hi,
                             dt_linear_bound=bound, ratio_measured_to_bound=lo / bound,
                             dt_bound_inside=sim.linear_dt_bound(phase=-1.0),
                             dt_bound_outside=sim.linear_dt_bound(phase=+1.0),
                             evaluations=len(ev), steps_per_evaluation=N_STEPS,
                             wall_s=time.perf_counter() - t0))
            log(f"{series:9s} h={h:<6g} eps={eps:<5g} lattice {sim.nz}x{sim.nr}: dt_max in "
                f"[{lo:.4g}, {hi:.4g}], linearised {bound:.4g}, ratio {lo / bound:.3f}")
    return rows


def step_cost(h, repeats=3, steps=2000):
    """Median over repeats of the per-step wall of the explicit loop on the tip-pearling
    lattice (200 x 40 domain) at spacing h, eps = 1, and its measured dt_max."""
    p = scenes.load("tip-pearling")
    lo, hi, ev = bisect_dt_max(p, h, N_STEPS, RTOL)
    costs = []
    for _ in range(repeats):
        sim = FDExplicit(p, h)
        res = sim.run(dt=0.9 * lo, n_steps=steps, check_every=100)
        costs.append(res["step_s"])
    return dict(h=h, eps=1.0, nz=sim.nz, nr=sim.nr, dt_max=lo, dt_unstable=hi,
                dt_linear_bound=sim.linear_dt_bound(), step_s=float(np.median(costs)),
                step_s_all=costs, load_average_1min=os.getloadavg()[0])


def main():
    rows = measure_series()
    with open(HERE / "stability.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    fits = {}
    for series in SERIES:
        r = [x for x in rows if x["series"] == series]
        hs = [x["h"] for x in r]
        fits[series] = dict(measured_exponent=slope(hs, [x["dt_stable"] for x in r]),
                            bound_exponent=slope(hs, [x["dt_linear_bound"] for x in r]),
                            asymptotic_exponent=6.0 if series == "fixed-eps" else 2.0,
                            ratio_range=[min(x["ratio_measured_to_bound"] for x in r),
                                         max(x["ratio_measured_to_bound"] for x in r)])
        log(f"{series}: dt_max ~ h^{fits[series]['measured_exponent']:.3f} (linearised bound: "
            f"h^{fits[series]['bound_exponent']:.3f})")

    bench = json.loads((ROOT / "results/benchmark/benchmark.json").read_text())
    t_end = bench["t"]
    cost = {}
    for h in (1.0, 0.5):
        c = step_cost(h)
        steps = t_end / c["dt_max"]
        c.update(steps_to_t_end=steps, extrapolated_wall_s=steps * c["step_s"],
                 ratio_to_implicit=steps * c["step_s"] / bench["wall_s_process"])
        cost[f"h={h:g}"] = c
        log(f"tip-pearling lattice {c['nz']}x{c['nr']} (h={h:g}, eps=1): {c['step_s'] * 1e3:.3f} ms/step, "
            f"dt_max {c['dt_max']:.4g} -> {steps:.3g} steps to t={t_end:g}: "
            f"{c['extrapolated_wall_s']:.3g} s extrapolated = {c['ratio_to_implicit']:.3g} x the "
            f"implicit {bench['wall_s_process']:.0f} s")
    out = dict(fits=fits, tip_pearling_extrapolation=cost,
               implicit_benchmark=dict(wall_s=bench["wall_s_process"], ranks=bench["ranks"],
                                       steps=bench["steps"], t=t_end, command=bench["command"]),
               note="explicit wall times are extrapolated: measured per-step cost x steps needed "
                    "at the measured dt_max; the explicit run itself was not done")
    (HERE / "stability.json").write_text(json.dumps(out, indent=1))
    plot(rows)


def plot(rows):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for ax, series, title in zip(axes, SERIES, ["fixed eps = 1", "eps = h (the paper)"]):
        r = [x for x in rows if x["series"] == series]
        h = np.array([x["h"] for x in r])
        ax.loglog(h, [x["dt_stable"] for x in r], "o", label="measured dt_max (bisection)")
        ax.loglog(h, [x["dt_linear_bound"] for x in r], "-", label="linearised bound (phi = -1, strict)")
        ax.loglog(h, [x["dt_bound_outside"] for x in r], "--", label="linearised bound (phi = +1)")
        k = 6 if series == "fixed-eps" else 2
        ax.loglog(h, r[-1]["dt_stable"] * (h / h[-1]) ** k, ":", color="0.5", label=f"~ h^{k}")
        ax.set_xlabel("h")
        ax.set_ylabel("dt_max")
        ax.set_title(title)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(HERE / "stability.png", dpi=120)


if __name__ == "__main__":
    main()
