"""Shape diagram of the C0 sweep: classify each run's final shape and draw it.

    python shape_diagram.py RUNS_DIR        (run.sh beside this file calls it)

For each run of RUNS_DIR/sweep.csv: the last phi on the mesh it was stored on (runio), the membrane
profile r(z) (exact P1 contour) and its pearls and necks (dolfinx_pearl.analysis), then

* cylinder -- no neck narrower than NECK_CYLINDER x r0 (a tip bulge may be there: the capped
              end swells at every C0 of the sweep),
* pearls   -- a neck narrower than NECK_PEARL x r0 (or pinched off),
* unduloid -- in between: the tube is modulated with open necks.
The two thresholds are presentation choices; the CSV has the raw radii to reclassify.

Writes shape_diagram.csv, shape_diagram.png and shape_diagram.json next to this file.
"""
import csv
import json
import pathlib
import sys

import numpy as np

from dolfinx_pearl import analysis, compare

HERE = pathlib.Path(__file__).resolve().parent

NECK_PEARL = 0.5     # neck radius / initial tube radius below which a neck makes pearls
NECK_CYLINDER = 0.85  # ... at or above which the tube counts as still cylindrical
COLOURS = {"cylinder": "#4daf4a", "unduloid": "#377eb8", "pearls": "#e41a1c", "n/a": "0.6"}


def classify(pa, r0):
    if not pa.necks or (pa.connected and pa.min_neck_radius >= NECK_CYLINDER * r0):
        return "cylinder"
    if not pa.connected or (pa.min_neck_radius is not None and pa.min_neck_radius < NECK_PEARL * r0):
        return "pearls"
    return "unduloid"


def main(runs_dir):
    runs_dir = pathlib.Path(runs_dir)
    with open(runs_dir / "sweep.csv", newline="") as f:
        sweep = list(csv.DictReader(f))
    rows, shapes = [], []
    for s in sweep:
        run = runs_dir / s["run_dir"]
        c0l = float(s["model.c0"].split("/")[0])
        row = {"c0_lambda": c0l, "status": s["status"], "t": s["t"], "steps": s["steps"],
               "wall_s": s["wall_s"], "energy_helfrich": s["energy_helfrich"],
               "area_drift": s["area_drift"], "volume_drift": s["volume_drift"]}
        if s["status"] == "completed":
            summary = json.loads((run / "summary.json").read_text())
            r0 = summary["parameters"]["geometry"]["radius"]
            pts, cells, phi, t = compare.read_run_phi(run)  # last step, on its own mesh
            prof, pa = analysis.analyse(pts, phi, cells=cells, t=t)
            shape = classify(pa, r0)
            row.update(shape=shape, n_pearls=pa.n_pearls,
                       min_neck_over_r0=(pa.min_neck_radius / r0) if pa.min_neck_radius is not None else "",
                       max_radius_over_r0=float(np.max(prof.r[prof.r < pts[:, 1].max()])) / r0,
                       z_tip=pa.z_tip, connected=pa.connected,
                       checkpoints=summary.get("checkpoints", ""), checkpoint_s=summary.get("checkpoint_s", ""))
            shapes.append((c0l, shape, pts, phi, pa))
        else:
            row.update(shape="n/a")
        rows.append(row)
    keys = list(dict.fromkeys(k for r in rows for k in r))
    with open(HERE / "shape_diagram.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
    (HERE / "shape_diagram.json").write_text(json.dumps({"neck_pearl_threshold": NECK_PEARL,
                                                         "neck_cylinder_threshold": NECK_CYLINDER, "runs": rows},
                                                        indent=1, default=str) + "\n")
    plot(rows, shapes)
    for r in rows:
        print(f"C0 lambda = {r['c0_lambda']:.2f}: {r['shape']:9s} pearls={r.get('n_pearls', '')} "
              f"min neck/r0={r.get('min_neck_over_r0', '')}")


def plot(rows, shapes):
    """Final shapes in two columns (coloured by class), then neck and bulge radii against C0."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.tri as mtri
    n = len(shapes)
    nrow = (n + 1) // 2
    fig = plt.figure(figsize=(13, 1.9 * nrow + 3.6))
    grid = fig.add_gridspec(nrow + 1, 2, height_ratios=[1.0] * nrow + [1.9], hspace=0.35, wspace=0.05, top=0.95)
    for k, (c0l, shape, pts, phi, pa) in enumerate(shapes):
        ax = fig.add_subplot(grid[k % nrow, k // nrow])
        z, r = pts[:, 0], pts[:, 1]
        tri = mtri.Triangulation(np.r_[z, z], np.r_[r, -r])
        ax.tricontourf(tri, np.r_[phi, phi], levels=[-1e9, 0.0], colors=[COLOURS[shape]], alpha=0.55)
        ax.tricontour(tri, np.r_[phi, phi], levels=[0.0], colors="k", linewidths=0.6)
        for zp, rp in pa.necks:
            ax.plot([zp, zp], [-rp, rp], color="k", lw=0.5, ls=":")
        ax.set_aspect("equal")
        ax.set_xlim(0, z.max())
        ax.set_ylim(-30, 30)
        ax.set_yticks([])
        ax.tick_params(labelsize=7)
        ax.set_title(f"C0 lambda = {c0l:g}: {shape}", fontsize=9, loc="left", color=COLOURS[shape])
    ax = fig.add_subplot(grid[nrow, :])
    done = [r for r in rows if r["shape"] != "n/a"]
    x = [r["c0_lambda"] for r in done]
    ax.plot(x, [r["min_neck_over_r0"] if r["min_neck_over_r0"] != "" else np.nan for r in done], "-", color="0.5", lw=1)
    ax.plot(x, [r["max_radius_over_r0"] for r in done], "--", color="0.5", lw=1)
    for r in rows:
        if r["shape"] == "n/a":
            ax.axvline(r["c0_lambda"], color=COLOURS["n/a"], ls=":")
            continue
        if r["min_neck_over_r0"] != "":
            ax.plot(r["c0_lambda"], r["min_neck_over_r0"], "o", color=COLOURS[r["shape"]], ms=8)
        ax.plot(r["c0_lambda"], r["max_radius_over_r0"], "s", color=COLOURS[r["shape"]], ms=6)
    ax.axhline(NECK_PEARL, color="k", lw=0.5, ls=":")
    ax.axhline(NECK_CYLINDER, color="k", lw=0.5, ls=":")
    ax.axhline(1.0, color="k", lw=0.5)
    for name, colour in COLOURS.items():
        if name != "n/a":
            ax.plot([], [], "o", color=colour, label=name)
    ax.legend(fontsize=8, loc="center right")
    ax.set_xlabel("C0 lambda")
    ax.set_ylabel("radius / r0")
    ax.set_title(f"o smallest neck, s largest radius (dotted: thresholds {NECK_PEARL} and {NECK_CYLINDER} r0)", fontsize=9)
    fig.suptitle("tip-pearling, mesh.h = 1, t = 3e6: final shape against C0 lambda", y=0.995)
    fig.savefig(HERE / "shape_diagram.png", dpi=100, bbox_inches="tight")
    plt.close(fig)


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else HERE / "runs")
