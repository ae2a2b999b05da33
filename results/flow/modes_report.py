"""The table of results/flow/README.md's shape-mode section from the histories modes.py wrote.

    .venv/bin/python results/flow/modes_report.py     # -> modes_table.csv, modes.png, a Markdown table

Each run (l, R, h, dt, box, eta_d, zeta, M, file) is fitted over t <= 0.15 / Gamma_l(sigma_bar = 0)
("half": what every run covers, the h = 0.35 check runs that long), over the window
t <= 0.3 / Gamma_l(0) and, where longer, over the whole run.  The
fit: the least-squares slope k of ln a_l(t), as the backward-Euler rate (exp(k dt) - 1) / dt,
against Milner-Safran at the window's mean tension; ``drift``: the unperturbed sphere's a_l over
the same window (modes_sphere_history.csv, same R, h, box; interpolated in t), subtracted in the
``_less_drift`` columns.  stiffness: the slope of E against a^2 over the bending energy of the
sharp mode, (kappa/2)(l-1)l(l+1)(l+2) 4 pi/(2l+1); ``stiffness_quadratic``: the same from a
quadratic fit E = E* + K (a - a*)^2, as the sphere itself relaxes towards a* != 0 (drift).
Runs with the dissipation budget (modes.py's viscous, regularisation, diffusive columns):
``friction``, the viscous dissipation over (da_l/dt)^2 against the sharp mode's 2 K_eff/Gamma_l
= 4 pi R^3 (2l^2+2l-1)/(l(l+1)) eta (independent of the tension: 1 = the sharp mobility), and the
regularisation's and the diffusion's shares of the whole dissipation, averaged over the window.
"""
import csv
import math
import pathlib

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
WINDOW = 0.3  # x 1 / Gamma_l(0)


def sharp_rate(ell, sigma_bar, R):
    l = ell
    return (l - 1) * l * (l + 1) * (l + 2) * (l * (l + 1) + sigma_bar) / ((2 * l + 1) * (2 * l * l + 2 * l - 1)) / R ** 3


def sharp_stiffness(ell):
    return 0.5 * (ell - 1) * ell * (ell + 1) * (ell + 2) * 4 * math.pi / (2 * ell + 1)


def read(path):
    if not path.exists():
        return []
    with open(path) as f:
        return list(csv.DictReader(f))


# the study (l = 2, 3, 4 at h = 0.5), the checks of one option at a time, the radial-normal check,
# the narrower tension weights
FILES = {"modes_history.csv": "study", "modes_checks_history.csv": "checks", "modes_radial_history.csv": "radial",
         # the tension rows' weight g_p |grad phi| (tension_weight.patch, README)
         **{f"modes_weight_p{p}_history.csv": f"weight p = {p}" for p in (1, 2, 3)}}
OPTIONS = (("eta_d", 1e6), ("zeta", 1e-2), ("mobility", 1e-2))  # the model's, where a file has no column


def runs(files):
    """{(l, R, h, dt, box, eta_d, zeta, M, file): rows}: a file's run per key (the checks repeat
    some of the study's, on another window)."""
    out = {}
    for name in files:
        for r in read(HERE / name):
            key = (int(r["ell"]), float(r["R"]), float(r["h"]), float(r["dt"]), float(r["box"]),
                   *(float(r.get(k) or v) for k, v in OPTIONS), name)
            out.setdefault(key, []).append(r)
    return out


def sharp_friction(ell, R):
    """The sharp mode's viscous dissipation per (da/dt)^2 (eta = kappa = 1): 2 K_eff / Gamma_l,
    independent of the tension, = (4 pi / (2l+1)) R^3 (2l+1)(2l^2+2l-1) / (l(l+1))."""
    return 4 * math.pi * R ** 3 * (2 * ell * ell + 2 * ell - 1) / (ell * (ell + 1))


def friction(t, a, rows, ell, R):
    """The model's viscous dissipation over (da/dt)^2, step by step (backward Euler: the step's
    velocity, at its end, moves a by a_{n+1} - a_n), over the sharp friction; and the shares of
    the regularisation and the diffusion in the whole dissipation.  None: no budget columns."""
    if not rows[0].get("viscous"):
        return None
    budget = {k: np.array([float(r[k]) for r in rows[1:]]) for k in ("viscous", "regularisation", "diffusive")}
    rate = np.diff(a) / np.diff(t)
    total = sum(budget.values())
    return (budget["viscous"] / rate ** 2 / sharp_friction(ell, R), budget["regularisation"] / total,
            budget["diffusive"] / total)


def fit(t, a, dt):
    k = -np.polyfit(t, np.log(a), 1)[0]
    return (math.exp(k * dt) - 1) / dt


def main():
    histories = runs(FILES)
    spheres = {}
    for r in read(HERE / "modes_sphere_history.csv"):
        spheres.setdefault((float(r["R"]), float(r["h"]), float(r["box"])), []).append(r)
    table = []
    for (ell, R, h, dt, box, eta_d, zeta, mobility, name), rows in sorted(histories.items()):
        t = np.array([float(r["t"]) for r in rows])
        a = np.array([float(r[f"a{ell}"]) for r in rows])
        sig = np.array([float(r["sigma_bar"]) for r in rows])
        energy = np.array([float(r["energy"]) for r in rows])
        budget = friction(t, a, rows, ell, R)
        T = WINDOW / sharp_rate(ell, 0.0, R)
        sphere = spheres.get((R, h, box))
        drift = None
        if sphere is not None:
            ts = np.array([float(r["t"]) for r in sphere])
            if ts[-1] >= min(t[-1], T) - 1e-9:
                drift = np.interp(t, ts, [float(r[f"a{ell}"]) for r in sphere])
        if rows[0].get("a_ell_sphere"):  # the run's own control (modes.py --sphere)
            drift = np.array([float(r["a_ell_sphere"]) for r in rows])
        spans = (("half", T / 2), ("window", T), ("run", t[-1]))
        for k, (span, end) in enumerate(spans):
            if k and t[-1] <= spans[k - 1][1] * (1 + 1e-6):
                continue  # the run is no longer than the previous span
            window = t <= end * (1 + 1e-6)
            sharp = sharp_rate(ell, sig[window].mean(), R)
            rate = fit(t[window], a[window], dt)
            row = dict(ell=ell, R=R, eps_over_R=round(1 / R, 4), h=h, dt=dt, box=box, eta_d=f"{eta_d:g}",
                       zeta=f"{zeta:g}", mobility=f"{mobility:g}", file=FILES[name], fit=span,
                       t_end=round(float(t[window][-1]), 4), steps=int(window.sum()) - 1,
                       a0=round(float(a[0]), 6), sigma_bar=round(float(sig[window].mean()), 3),
                       rate=f"{rate:.5g}", sharp=f"{sharp:.5g}", ratio=round(rate / sharp, 4),
                       stiffness=round(float(np.polyfit(a[window] ** 2, energy[window], 1)[0])
                                       / sharp_stiffness(ell), 3))
            if budget is not None:  # the steps ending in the window
                steps = window[1:]
                row.update(friction=round(float(budget[0][steps].mean()), 3),
                           regularisation_share=round(float(budget[1][steps].mean()), 4),
                           diffusive_share=round(float(budget[2][steps].mean()), 4))
            if drift is not None:
                less = fit(t[window], (a - drift)[window], dt)
                # the discrete sphere relaxes towards a shape a* != 0: E = E* + K (a - a*)^2
                k = np.polyfit(a[window], energy[window], 2)[0]
                row.update(drift=f"{drift[window][-1] - drift[0]:.3g}", ratio_less_drift=round(less / sharp, 4),
                           stiffness_quadratic=round(float(k) / sharp_stiffness(ell), 3))
            table.append(row)
    fields = ["ell", "R", "eps_over_R", "h", "dt", "box", "eta_d", "zeta", "mobility", "file", "fit", "t_end", "steps",
              "a0", "sigma_bar", "rate", "sharp", "ratio", "stiffness", "friction", "regularisation_share",
              "diffusive_share", "drift", "ratio_less_drift", "stiffness_quadratic"]
    with open(HERE / "modes_table.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields)
        w.writeheader()
        w.writerows(table)
    print("| " + " | ".join(fields) + " |")
    print("|" + "---|" * len(fields))
    for row in table:
        print("| " + " | ".join(str(row.get(k, "")) for k in fields) + " |")
    plot(histories)


def plot(histories):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    defaults = tuple(v for _, v in OPTIONS)
    for (ell, R, h, dt, box, *options), rows in sorted(histories.items()):
        study = options[-1] == "modes_history.csv"
        h_series = options[-1] == "modes_checks_history.csv" and ell == 4 and h in (1.0, 0.35)
        if tuple(options[:-1]) != defaults or box != 3 or not (study or h_series):
            continue  # the other checks (one option at a time): in the table only
        t = np.array([float(r["t"]) for r in rows])
        a = np.array([float(r[f"a{ell}"]) for r in rows])
        sig = np.array([float(r["sigma_bar"]) for r in rows])
        scale = sharp_rate(ell, 0.0, R)
        label = f"l={ell} eps/R={1 / R:g} h={h:g} dt={dt:g}"
        style = "-" if study else "--"
        ax[0].plot(t * scale, np.log(a / a[0]), style, label=label)
        rates = (a[:-1] / a[1:] - 1) / np.diff(t)
        sharp = sharp_rate(ell, 0.5 * (sig[1:] + sig[:-1]), R)
        ax[1].plot(t[1:] * scale, rates / sharp, style, label=label)
    ax[0].set_xlabel("t Gamma_l(0)")
    ax[0].set_ylabel("ln a_l / a_l(0)")
    ax[1].set_xlabel("t Gamma_l(0)")
    ax[1].set_ylabel("step rate / Milner-Safran at sigma_bar(t)")
    ax[1].axhspan(0.9, 1.1, color="0.9")
    ax[1].legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(HERE / "modes.png", dpi=110)


if __name__ == "__main__":
    main()
