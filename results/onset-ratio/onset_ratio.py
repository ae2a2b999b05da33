"""First pearl / neck radius ratio of the onset scene against tube radius r0/eps and mesh h.

    ./run.sh py list >/dev/null && .venv/bin/python results/onset-ratio/onset_ratio.py

The onset scene (C0 lambda = 0.48, reservoir base) on tubes of radius r0 in {6, 10, 15} eps at
h = eps and h = eps/2 (and h = eps/4 for r0 = 6), domain 200 x 40 scaled with r0/15, run to t_end = 3e6 (r0/15)^4 (the
shape-relaxation time grows like r0^4 at fixed eps).  Writes onset_ratio.csv, onset_ratio.png.
"""
import pathlib

from dolfinx_pearl import study

HERE = pathlib.Path(__file__).resolve().parent
RUNS = HERE.parent / "runs" / "onset-ratio"
CASES = [(6.0, 1.0), (6.0, 0.5), (6.0, 0.25), (10.0, 1.0), (10.0, 0.5), (15.0, 1.0), (15.0, 0.5)]


def plan(r0, h):
    s = r0 / 15.0
    return study.Run(f"r{r0:g}-h{h:g}", "onset", [
        f"geometry.radius={r0}", f"geometry.length={170 * s}", f"geometry.domain_length={200 * s}",
        f"geometry.domain_radius={max(40 * s, r0 + 10)}", f"mesh.h={h}", f"time.t_end={3e6 * s ** 4}",
        "output.progress=false"], RUNS / f"r{r0:g}-h{h:g}")


def main():
    study.arguments()
    rows = []
    for (r0, h), done in zip(CASES, study.run_all(plan(*case) for case in CASES)):
        s = done.summary  # an interrupted study picks up where it stopped: finished runs are kept
        rows.append(dict(r0_over_eps=r0, h_over_eps=h, t_end=s["t"], n_pearls=s["n_pearls"],
                         first_pearl_radius=s["pearls"][0][1] if s["pearls"] else None,
                         first_neck_radius=s["necks"][0][1] if s["necks"] else None,
                         ratio=s["first_pearl_neck_ratio"], connected=s["connected"],
                         unknowns=s["unknowns_total"], wall_s=s["wall_s"]))
        print(rows[-1], flush=True)
    study.write_csv(HERE / "onset_ratio.csv", rows)
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(5, 4))
    for h, m in ((1.0, "o-"), (0.5, "s--"), (0.25, "^:")):
        sel = [r for r in rows if r["h_over_eps"] == h and r["ratio"]]
        ax.plot([r["r0_over_eps"] for r in sel], [r["ratio"] for r in sel], m, label=f"h = {h:g} eps")
    ax.axhspan(2.5, 3.5, color="0.9", label="paper / experiment: about 3")
    ax.set_xlabel("tube radius r0 / eps")
    ax.set_ylabel("first pearl radius / neck radius")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(HERE / "onset_ratio.png", dpi=120)


if __name__ == "__main__":
    main()
