"""Phase-field energy of the initial state against the sharp-interface Canham-Helfrich oracles.

Sphere R = 10, C0 = 0.1 (oracle 8 pi (1 - C0 R/2)^2 = 2 pi) and an open tube segment r = 10,
L = 10, C0 = 0 (oracle pi L / r), for eps in {2, 1, 0.5} and h/eps in {1, 1/2, 1/4}, on the
structured and on the graded unstructured mesh, starting from the sampled tanh profile
(initial.relax = 0) and from the relaxed one (the default, 5 eps^2/M).
Writes oracles.csv and oracles.png here.
Run: ./run.sh py --help >/dev/null && .venv/bin/python results/oracles/oracles.py
"""
import csv
import json
import math
import os
import pathlib
import subprocess
import sys
import tempfile

HERE = pathlib.Path(__file__).resolve().parent
ROOT = HERE.parent.parent


def energy(shape, eps, h_ratio, structured, relax):
    with tempfile.TemporaryDirectory() as tmp:
        if shape == "sphere":
            R, half = 10.0, 10.0 + 5 * eps
            sets = ["geometry.shape=sphere", f"geometry.radius={R}", f"geometry.domain_length={2 * half}",
                    f"geometry.domain_radius={half}", "model.c0=0.1"]
            oracle = 8 * math.pi * (1 - 0.1 * R / 2) ** 2
        else:
            sets = ["geometry.cap=false", "geometry.radius=10", "geometry.domain_length=10",
                    f"geometry.domain_radius={10 + 5 * eps}", "model.c0=0.0"]
            oracle = math.pi * 10 / 10
        sets += ["boundary.base=closed", f"model.eps={eps}", f"mesh.h={h_ratio * eps}",
                 f"mesh.h_far={max(1.0, h_ratio * eps)}", f"mesh.structured={str(structured).lower()}",
                 f"initial.relax={relax}", "time.t_end=0"]
        cmd = [sys.executable, "-m", "dolfinx_pearl", "run", "tip-pearling", "--out", tmp, "--overwrite"]
        for s in sets:
            cmd += ["--set", s]
        subprocess.run(cmd, check=True, cwd=ROOT, capture_output=True,
                       env=dict(os.environ, PYTHONPATH=str(ROOT)))
        s = json.loads((pathlib.Path(tmp) / "summary.json").read_text())
        return s["energy_helfrich"], oracle, s["unknowns_total"]


def main():
    rows = []
    for shape in ("sphere", "tube"):
        for structured in (True, False):
            for relax in (0.0, 5.0):
                for h_ratio in (1.0, 0.5, 0.25):
                    for eps in (2.0, 1.0, 0.5):
                        e, oracle, n = energy(shape, eps, h_ratio, structured, relax)
                        rows.append(dict(shape=shape, mesh="structured" if structured else "graded",
                                         initial="relaxed" if relax else "sampled",
                                         h_over_eps=h_ratio, eps_over_R=eps / 10, energy=e,
                                         oracle=oracle, rel_error=e / oracle - 1, unknowns=n))
                        print(rows[-1], flush=True)
    with open(HERE / "oracles.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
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
