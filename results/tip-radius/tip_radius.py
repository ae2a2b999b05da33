"""How many pearls the tip-pearling set-up makes, against tube radius, length and base.

    ./run.sh py list >/dev/null && .venv/bin/python results/tip-radius/tip_radius.py

The paper gives C0 lambda = 0.68 and the 200 x 40 lattice but no tube radius.  Each case is
`run tip-pearling` with every geometry key set explicitly (so the scene's own defaults do not
matter), serial, into results/runs/tip-radius/<case>/ (not committed; a finished case is kept
and not re-run).  Writes tip_radius.csv and tip_radius.png (pearl count against time).
"""
import pathlib

from dolfinx_pearl import study

HERE = pathlib.Path(__file__).resolve().parent
RUNS = HERE.parent / "runs" / "tip-radius"

# case: (r0, tube length, h, base, extra --set keys, t_end)
CASES = {
    "r15-L170-h1": (15, 170, 1.0, "reservoir", [], 3e6),        # the scene before this study
    "r15-L170-h1-noise": (15, 170, 1.0, "reservoir", ["initial.perturbation=0.01"], 3e6),
    "r15-L170-h1-open": (15, 170, 1.0, "open", [], 3e6),
    "r15-L190-h1": (15, 190, 1.0, "reservoir", [], 3e6),
    "r12-L170-h1": (12, 170, 1.0, "reservoir", [], 3e6),
    "r10-L170-h1": (10, 170, 1.0, "reservoir", [], 3e6),
    "r13-L190-h1": (13, 190, 1.0, "reservoir", [], 6e6),
    "r13-L190-h0.5": (13, 190, 0.5, "reservoir", [], 6e6),       # the shipped scene, run longer
}


def plan(name, r0, length, h, base, extra, t_end):
    return study.Run(name, "tip-pearling", [
        f"geometry.radius={r0}", f"geometry.length={length}", "geometry.domain_length=200",
        "geometry.domain_radius=40", f"mesh.h={h}", f'boundary.base="{base}"', f"time.t_end={t_end}",
        "output.progress=false"] + extra, RUNS / name)


def main():
    study.arguments()
    rows = []
    for (name, case), done in zip(CASES.items(), study.run_all(plan(n, *c) for n, c in CASES.items())):
        s = done.summary
        r0, length, h, base, extra, _ = case
        appeared = s["pearl_order"]["appeared"]
        rows.append(dict(case=name, r0=r0, tube_length=length, h=h, base=base,
                         extra=" ".join(extra), t_end=s["t"], n_pearls=s["n_pearls"],
                         pearls_tip_first=s["pearls_tip_first"], connected=s["connected"],
                         min_neck_radius=s["min_neck_radius"],
                         pearl_radii=" ".join(f"{p[1]:.1f}" for p in s["pearls"]),
                         appeared_t=" ".join(f"{a[0]:.3g}" for a in appeared),
                         appeared_distance_from_tip=" ".join(f"{a[2]:.0f}" for a in appeared),
                         steps=s["steps"], wall_s=round(s["wall_s"], 1)))
        print(rows[-1], flush=True)
    study.write_csv(HERE / "tip_radius.csv", rows)
    plot()


def plot():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7, 4))
    for name in CASES:
        rows = study.read_history(RUNS / name)
        t = [float(r["t"]) for r in rows[1:]]
        n = [int(r["n_pearls"]) for r in rows[1:]]
        ax.step(t, n, where="post", label=name, lw=2 if name.startswith("r13") else 1)
    ax.set_xscale("log")
    ax.set_xlabel("t")
    ax.set_ylabel("pearls")
    ax.set_title("tip-pearling (C0 lambda = 0.68, 200 x 40): pearl count")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(HERE / "tip_radius.png", dpi=120)


if __name__ == "__main__":
    main()
