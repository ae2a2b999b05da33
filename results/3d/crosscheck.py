"""The 3D capped tube (quarter domain) against the axisymmetric run of the same scene.

A small tip-pearling tube (r0 = 5, tip at z = 50, eps = 1, h = eps, C0 lambda = 0.68, lipid
reservoir at the base) to t = 3000, before its first neck pinches (t ~ 3300 axisymmetric), run
with geometry.coordinates = axisymmetric and = 3d (symmetry quarter).  Compared: the energy at
each of the axisymmetric run's times (the 3D one log-interpolated in t: the adaptive steps
differ), the pearl count over time, the pearls and necks at the end, and the 3D run's
non-axisymmetry (azimuthal_spread).  Writes crosscheck.csv, crosscheck.json and crosscheck.png.
Run: ./run.sh py --help >/dev/null && .venv/bin/python results/3d/crosscheck.py [--dry-run]
"""
import json
import pathlib

import numpy as np

from dolfinx_pearl import study

HERE = pathlib.Path(__file__).resolve().parent
RUNS = HERE / "runs"  # not committed (fields.h5): results/3d/.gitignore
SCENE = {"geometry.radius": 5.0, "geometry.length": 50.0, "geometry.domain_length": 60.0,
         "geometry.domain_radius": 12.0, "geometry.fine_radius": 9.0, "mesh.h": 1.0,
         "mesh.h_far": 2.0, "model.eps": 1.0, "model.c0": "0.68/lambda",
         "boundary.base": "reservoir", "time.t_end": 3000.0, "time.dt": 1.0,
         "time.dt_max": 2000.0, "output.progress": False}


def column(rows, name):
    return np.array([float(r[name]) if r[name] != "" else np.nan for r in rows])


def first_pearl_t(rows):
    t = [float(r["t"]) for r in rows if int(r["n_pearls"]) > 0]
    return t[0] if t else None


def compare(axi, three):
    """Rows at the axisymmetric run's times t > 0 and the summary numbers."""
    t2, e2, n2 = column(axi, "t"), column(axi, "energy_helfrich"), column(axi, "n_pearls")
    t3, e3, n3 = column(three, "t"), column(three, "energy_helfrich"), column(three, "n_pearls")
    rows = []
    for t, e, n in zip(t2[1:], e2[1:], n2[1:]):
        e_3d = float(np.interp(np.log(t), np.log(t3[1:]), e3[1:]))
        n_3d = int(n3[np.searchsorted(t3, t, side="right") - 1])  # the count the 3D run last saw
        rows.append(dict(t=t, energy_axisymmetric=e, energy_3d=e_3d, rel_diff=e_3d / e - 1,
                         n_pearls_axisymmetric=int(n), n_pearls_3d=n_3d))
    return rows


def main():
    study.arguments()
    runs = [study.Run(name, "tip-pearling", dict(SCENE, **extra), RUNS / name)
            for name, extra in (("axisymmetric", {}),
                                ("3d-quarter", {"geometry.coordinates": "3d",
                                                "geometry.symmetry": "quarter"}))]
    done = study.run_all(runs)
    (s2, s3) = (d.summary for d in done)
    axi, three = study.read_history(RUNS / "axisymmetric"), study.read_history(RUNS / "3d-quarter")
    rows = compare(axi, three)
    study.write_csv(HERE / "crosscheck.csv", rows)
    t_first = first_pearl_t(axi)
    upto = [r for r in rows if t_first is not None and r["t"] <= t_first]
    report = {
        "unknowns": {"axisymmetric": s2["unknowns_total"], "3d-quarter": s3["unknowns_total"]},
        "wall_s": {"axisymmetric": s2["wall_s"], "3d-quarter": s3["wall_s"]},
        "steps": {"axisymmetric": s2["steps"], "3d-quarter": s3["steps"]},
        "initial_energy": {"axisymmetric": s2["energy_helfrich_initial"], "3d-quarter": s3["energy_helfrich_initial"]},
        "first_pearl_t": {"axisymmetric": t_first, "3d-quarter": first_pearl_t(three)},
        "max_rel_energy_diff_to_first_pearl": max((abs(r["rel_diff"]) for r in upto), default=None),
        "max_rel_energy_diff_to_t_end": max(abs(r["rel_diff"]) for r in rows),
        "final_n_pearls": {"axisymmetric": s2["n_pearls"], "3d-quarter": s3["n_pearls"]},
        "final_pearls": {"axisymmetric": s2["pearls"], "3d-quarter": s3["pearls"]},
        "final_necks": {"axisymmetric": s2["necks"], "3d-quarter": s3["necks"]},
        "max_azimuthal_spread_3d": float(np.nanmax(column(three, "azimuthal_spread"))),
    }
    (HERE / "crosscheck.json").write_text(json.dumps(report, indent=1) + "\n")
    print(json.dumps(report, indent=1))
    plot(axi, three, rows)


def plot(axi, three, rows):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, (a1, a2) = plt.subplots(2, 1, sharex=True, figsize=(7, 6))
    for h, label, style in ((axi, "axisymmetric", "-o"), (three, "3d quarter", "--s")):
        t = column(h, "t")
        a1.semilogx(t[1:], column(h, "energy_helfrich")[1:], style, ms=3, label=label)
        a2.semilogx(t[1:], column(h, "n_pearls")[1:], style, ms=3, label=label)
    a1.set_ylabel("Helfrich energy")
    a1.legend()
    ax = a1.twinx()
    ax.semilogx([r["t"] for r in rows], [100 * r["rel_diff"] for r in rows], ":", color="k")
    ax.set_ylabel("3d / axisymmetric - 1 (%)")
    a2.set_ylabel("pearls")
    a2.set_xlabel("t")
    for a in (a1, a2):
        a.grid(alpha=0.3)
    fig.suptitle("tube r0 = 5, eps = h = 1, C0 lambda = 0.68: 3D quarter vs axisymmetric")
    fig.tight_layout()
    fig.savefig(HERE / "crosscheck.png", dpi=120)


if __name__ == "__main__":
    main()
