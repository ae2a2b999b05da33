"""The table of results/flow/README.md's shape-mode section from the histories modes.py wrote.

    .venv/bin/python results/flow/modes_report.py     # -> modes_table.csv, modes.png, a Markdown table

Each run (l, R, h, dt, box) is fitted over the window t <= 0.3 / Gamma_l(sigma_bar = 0) (what
every run covers: the shorter checks run that long) and, where longer, over the whole run.  The
fit: the least-squares slope k of ln a_l(t), as the backward-Euler rate (exp(k dt) - 1) / dt,
against Milner-Safran at the window's mean tension; ``drift``: the unperturbed sphere's a_l over
the same window (modes_sphere_history.csv, same R, h, box; interpolated in t), subtracted in the
``_less_drift`` columns.  stiffness: the slope of E against a^2 over the bending energy of the
sharp mode, (kappa/2)(l-1)l(l+1)(l+2) 4 pi/(2l+1); ``stiffness_quadratic``: the same from a
quadratic fit E = E* + K (a - a*)^2, as the sphere itself relaxes towards a* != 0 (drift).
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


def runs(rows):
    out = {}
    for r in rows:
        key = (int(r["ell"]), float(r["R"]), float(r["h"]), float(r["dt"]), float(r["box"]))
        out.setdefault(key, []).append(r)
    return out


def fit(t, a, dt):
    k = -np.polyfit(t, np.log(a), 1)[0]
    return (math.exp(k * dt) - 1) / dt


def main():
    histories = runs(read(HERE / "modes_history.csv") + read(HERE / "modes_checks_history.csv"))
    spheres = {}
    for r in read(HERE / "modes_sphere_history.csv"):
        spheres.setdefault((float(r["R"]), float(r["h"]), float(r["box"])), []).append(r)
    table = []
    for (ell, R, h, dt, box), rows in sorted(histories.items()):
        t = np.array([float(r["t"]) for r in rows])
        a = np.array([float(r[f"a{ell}"]) for r in rows])
        sig = np.array([float(r["sigma_bar"]) for r in rows])
        energy = np.array([float(r["energy"]) for r in rows])
        T = WINDOW / sharp_rate(ell, 0.0, R)
        sphere = spheres.get((R, h, box))
        drift = e_drift = None
        if sphere is not None:
            ts = np.array([float(r["t"]) for r in sphere])
            if ts[-1] >= min(t[-1], T) - 1e-9:
                drift = np.interp(t, ts, [float(r[f"a{ell}"]) for r in sphere])
                e_drift = np.interp(t, ts, [float(r["energy"]) for r in sphere])
        for name, window in (("window", t <= T * (1 + 1e-6)), ("run", t <= t[-1])):
            if name == "run" and t[-1] <= T * (1 + 1e-6):
                continue
            sharp = sharp_rate(ell, sig[window].mean(), R)
            rate = fit(t[window], a[window], dt)
            row = dict(ell=ell, R=R, eps_over_R=round(1 / R, 4), h=h, dt=dt, box=box, fit=name,
                       t_end=round(float(t[window][-1]), 4), steps=int(window.sum()) - 1,
                       a0=round(float(a[0]), 6), sigma_bar=round(float(sig[window].mean()), 3),
                       rate=f"{rate:.5g}", sharp=f"{sharp:.5g}", ratio=round(rate / sharp, 4),
                       stiffness=round(float(np.polyfit(a[window] ** 2, energy[window], 1)[0])
                                       / sharp_stiffness(ell), 3))
            if drift is not None:
                less = fit(t[window], (a - drift)[window], dt)
                # the discrete sphere relaxes towards a shape a* != 0: E = E* + K (a - a*)^2
                k = np.polyfit(a[window], energy[window], 2)[0]
                row.update(drift=f"{drift[window][-1] - drift[0]:.3g}", ratio_less_drift=round(less / sharp, 4),
                           stiffness_quadratic=round(float(k) / sharp_stiffness(ell), 3))
            table.append(row)
    fields = ["ell", "R", "eps_over_R", "h", "dt", "box", "fit", "t_end", "steps", "a0", "sigma_bar", "rate",
              "sharp", "ratio", "stiffness", "drift", "ratio_less_drift", "stiffness_quadratic"]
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
    for (ell, R, h, dt, box), rows in sorted(histories.items()):
        t = np.array([float(r["t"]) for r in rows])
        a = np.array([float(r[f"a{ell}"]) for r in rows])
        sig = np.array([float(r["sigma_bar"]) for r in rows])
        scale = sharp_rate(ell, 0.0, R)
        label = f"l={ell} eps/R={1 / R:g} h={h:g}" + (f" dt={dt:g}" if dt else "") + (f" box={box:g}" if box != 3 else "")
        ax[0].plot(t * scale, np.log(a / a[0]), label=label)
        rates = (a[:-1] / a[1:] - 1) / np.diff(t)
        sharp = sharp_rate(ell, 0.5 * (sig[1:] + sig[:-1]), R)
        ax[1].plot(t[1:] * scale, rates / sharp, label=label)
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
