"""Phase-field energy of the initial state against the sharp-interface Canham-Helfrich oracles.

Sphere R = 10, C0 = 0.1 (oracle 8 pi (1 - C0 R/2)^2 = 2 pi) and an open tube segment r = 10,
L = 10, C0 = 0 (oracle pi L / r), for eps in {2, 1, 0.5} and h/eps in {1, 1/2, 1/4}, on the
structured and on the graded unstructured mesh, starting from the sampled tanh profile
(initial.relax = 0) and from the relaxed one (the default, 5 eps^2/M).
Writes oracles.csv and oracles.png here.
Run: ./run.sh py --help >/dev/null && .venv/bin/python results/oracles/oracles.py
"""
import itertools
import math
import pathlib
import tempfile

from dolfinx_pearl import study

HERE = pathlib.Path(__file__).resolve().parent
# shape, structured mesh, initial.relax, h / eps, eps: the CSV's row order
GRID = list(itertools.product(("sphere", "tube"), (True, False), (0.0, 5.0), (1.0, 0.5, 0.25),
                              (2.0, 1.0, 0.5)))


def oracle(shape):
    return 8 * math.pi * (1 - 0.1 * 10.0 / 2) ** 2 if shape == "sphere" else math.pi * 10 / 10


def plan(shape, structured, relax, h_ratio, eps, out):
    if shape == "sphere":
        R, half = 10.0, 10.0 + 5 * eps
        sets = ["geometry.shape=sphere", f"geometry.radius={R}", f"geometry.domain_length={2 * half}",
                f"geometry.domain_radius={half}", "model.c0=0.1"]
    else:
        sets = ["geometry.cap=false", "geometry.radius=10", "geometry.domain_length=10",
                f"geometry.domain_radius={10 + 5 * eps}", "model.c0=0.0"]
    sets += ["boundary.base=closed", f"model.eps={eps}", f"mesh.h={h_ratio * eps}",
             f"mesh.h_far={max(1.0, h_ratio * eps)}", f"mesh.structured={str(structured).lower()}",
             f"initial.relax={relax}", "time.t_end=0"]
    return study.Run(out.name, "tip-pearling", sets, out)


def main():
    study.arguments()
    with tempfile.TemporaryDirectory() as tmp:  # the runs' folders are not kept
        done = study.run_all(plan(*case, pathlib.Path(tmp) / str(i)) for i, case in enumerate(GRID))
    rows = []
    for (shape, structured, relax, h_ratio, eps), d in zip(GRID, done):
        e = d.summary["energy_helfrich"]
        rows.append(dict(shape=shape, mesh="structured" if structured else "graded",
                         initial="relaxed" if relax else "sampled", h_over_eps=h_ratio, eps_over_R=eps / 10,
                         energy=e, oracle=oracle(shape), rel_error=e / oracle(shape) - 1,
                         unknowns=d.summary["unknowns_total"]))
        print(rows[-1], flush=True)
    study.write_csv(HERE / "oracles.csv", rows)
    lines = ["| shape | mesh | initial | h/eps | eps/R = 0.2 | 0.1 | 0.05 |", "|---|---|---|---|---|---|---|"]
    for i in range(0, len(rows), 3):
        r = rows[i]
        lines.append(f"| {r['shape']} | {r['mesh']} | {r['initial']} | {r['h_over_eps']:g} | "
                     + " | ".join(f"{100 * x['rel_error']:+.2f}%" for x in rows[i:i + 3]) + " |")
    (HERE / "oracles.md").write_text("\n".join(lines) + "\n")
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(2, 2, figsize=(10, 8), sharey=True)
    for row, mesh in zip(axes, ("graded", "structured")):
        for ax, shape in zip(row, ("sphere", "tube")):
            for initial, ls in (("relaxed", "-"), ("sampled", "--")):
                for h_ratio, c in ((1.0, "C0"), (0.5, "C1"), (0.25, "C2")):
                    sel = [r for r in rows if r["shape"] == shape and r["mesh"] == mesh
                           and r["h_over_eps"] == h_ratio and r["initial"] == initial]
                    ax.loglog([r["eps_over_R"] for r in sel], [abs(r["rel_error"]) for r in sel], ls,
                              color=c, marker="o", label=f"{initial}, h = eps/{1 / h_ratio:g}")
            ax.set_title(f"{shape}, {mesh} mesh")
            ax.axhline(0.02, color="k", lw=0.8, ls=":")
            ax.set_xlabel("eps / R")
            ax.grid(alpha=0.3, which="both")
        row[0].set_ylabel("|E / E_oracle - 1|")
    axes[0, 1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(HERE / "oracles.png", dpi=120)


if __name__ == "__main__":
    main()
