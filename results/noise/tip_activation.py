"""A shortened tip-pearling (results/noise/tiny-tube.toml: r0 = 5 eps, 50 long, C0 lambda = 0.68)
with thermal noise: a few seeds at each kT against the deterministic run.

    .venv/bin/python results/noise/tip_activation.py [--dry-run]      (about 10 min serial)

Per run: the first two pearls' times and places (z; the tip is at z = 50), whether the pearls
appeared tip first (the pearl analysis' pearl_order), and the energy before the first and the
second pearl: its rise over the 10 steps (100 time units) before each, max E - E(t_p - 100),
against the median of the same rise over every 10-step window of the run (what the noise does
anywhere).  Writes tip_activation.csv and tip_activation.png (the energy against
t - t_first_pearl).
"""
import pathlib

import numpy as np

from dolfinx_pearl import study

HERE = pathlib.Path(__file__).parent
RUNS = HERE / "runs"
SCENE = str(HERE / "tiny-tube.toml")
KTS, SEEDS = (0.01, 0.03, 0.1), (1, 2, 3, 4)
CASES = [(0.0, 1)] + [(kT, s) for kT in KTS for s in SEEDS]


def plan(kT, seed):
    name = f"kT{kT:g}-s{seed}"
    return study.Run(name, SCENE, [f"model.kT={kT}", f"initial.seed={seed}"], RUNS / name)


def history(out):
    return [{k: float(v) if v not in ("", "True", "False") else v for k, v in r.items()}
            for r in study.read_history(out)]


def first_pearl(rows):
    """(t, row index) of the first row with a pearl, or (None, None)."""
    for i, r in enumerate(rows):
        if r["n_pearls"] and r["n_pearls"] >= 1:
            return r["t"], i
    return None, None


def rise(energies, end, window=10):
    """max E - E(start) over the ``window`` steps up to row ``end`` (None without a pearl)."""
    if end is None:
        return None
    e = energies[max(end - window, 0):end + 1]
    return max(e) - e[0]


def row_of(hist, t):
    return next((i for i, r in enumerate(hist) if t is not None and r["t"] >= t - 1e-9), None)


def main():
    study.arguments()
    rows, curves = [], []
    for (kT, seed), done in zip(CASES, study.run_all(plan(*c) for c in CASES)):
        s, hist = done.summary, history(done.run.out)
        t_p, i = first_pearl(hist)
        appeared = s["pearl_order"]["appeared"] if s.get("pearl_order") else []
        energies = [r["energy_helfrich"] for r in hist]
        t_2 = appeared[1][0] if len(appeared) > 1 else None
        rows.append(dict(kT=kT, seed=seed, n_pearls=s["n_pearls"], first_pearl_t=t_p,
                         first_pearl_z=appeared[0][1] if appeared else None,
                         second_pearl_t=appeared[1][0] if len(appeared) > 1 else None,
                         second_pearl_z=appeared[1][1] if len(appeared) > 1 else None,
                         tip_first=s.get("pearls_tip_first"),
                         energy_rise_before=rise(energies, i),
                         energy_rise_before_second=rise(energies, row_of(hist, t_2)),
                         # the same rise over every 10-step window of the run: what noise alone does
                         energy_rise_typical=float(np.median([rise(energies, j) for j in range(10, len(energies))])),
                         energy_at_pearl=hist[i]["energy_helfrich"] if i else None,
                         energy_end=hist[-1]["energy_helfrich"], status=s["status"]))
        curves.append((kT, [(r["t"] - t_p, r["energy_helfrich"]) for r in hist] if t_p is not None else []))
        print(rows[-1], flush=True)
    study.write_csv(HERE / "tip_activation.csv", rows)
    plot(curves)


def plot(curves):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6, 4))
    colours = {0.0: "k", 0.01: "tab:blue", 0.03: "tab:orange", 0.1: "tab:red"}
    for kT, c in curves:
        if c:
            ax.plot(*zip(*c), color=colours[kT], lw=2 if kT == 0 else 0.8, alpha=1 if kT == 0 else 0.7,
                    label=f"kT = {kT:g}" if kT not in [k for k, _ in curves[:curves.index((kT, c))]] else None)
    ax.axvline(0, color="0.5", lw=0.8)
    ax.set_xlim(-300, 500)
    ax.set_xlabel("t - t(first pearl)")
    ax.set_ylabel("Helfrich energy (kappa = 1)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(HERE / "tip_activation.png", dpi=120)


if __name__ == "__main__":
    main()
