"""The 3D capped tube (quarter domain) against the axisymmetric run of the same scene.

Two cases (``--case``):

* ``r5`` (the default): a small tip-pearling tube (r0 = 5, tip at z = 50, eps = 1, h = eps,
  C0 lambda = 0.68, lipid reservoir at the base) to t = 3000, before its first neck pinches
  (t ~ 3300 axisymmetric), run axisymmetric, in 3D on free tetrahedra and in 3D on the
  axisymmetric mesh revolved (``mesh.revolved``), serial, MUMPS LU.
* ``r5-fine``: the same tube at h = eps/2, to t = 60 (just past the first pearl, the tip bulge
  at t ~ 50), axisymmetric and 3D revolved (2 ranks, gmres-amg).
* ``r8``: the issue's case, r0 = 8, h = eps/2 at the membrane, the tip at z = 40 (5 r0: the
  first pearl forms at the tip), to t = 1400 (the axisymmetric first pearl is seen at
  t ~ 870), axisymmetric and 3D revolved (2 ranks, gmres-amg).

Compared: the energy at each of the axisymmetric run's times (the 3D one log-interpolated in
t: the adaptive steps differ), the pearl count over time, the pearls and necks at the end, and
the 3D run's non-axisymmetry (azimuthal_spread).  Writes crosscheck[_r8].csv, .json and .png.
Run: ./run.sh py --help >/dev/null && .venv/bin/python results/3d/crosscheck.py [--case r8] [--dry-run]
"""
import argparse
import json
import pathlib

import numpy as np

from dolfinx_pearl import study

HERE = pathlib.Path(__file__).resolve().parent
RUNS = HERE / "runs"  # not committed (fields.h5): results/3d/.gitignore
COMMON = {"mesh.h_far": 2.0, "model.eps": 1.0, "model.c0": "0.68/lambda",
          "boundary.base": "reservoir", "time.dt": 1.0, "time.dt_max": 2000.0,
          "output.progress": False}
QUARTER = {"geometry.coordinates": "3d", "geometry.symmetry": "quarter"}
REVOLVED = dict(QUARTER, **{"mesh.revolved": True})
R5 = dict(COMMON, **{"geometry.radius": 5.0, "geometry.length": 50.0, "geometry.domain_length": 60.0,
                     "geometry.domain_radius": 12.0, "geometry.fine_radius": 9.0})
R8 = dict(COMMON, **{"geometry.radius": 8.0, "geometry.length": 40.0, "geometry.domain_length": 50.0,
                     "geometry.domain_radius": 19.2, "geometry.fine_radius": 14.4})
# h = eps/2: the revolved run on 2 ranks with the AMG solver (LU does not fit)
FINE_RUNS = {"axisymmetric": {}, "3d-revolved": dict(REVOLVED, **{"solver.linear": "gmres-amg"})}
CASES = {
    "r5": dict(suffix="", ranks=1, scene=dict(R5, **{"mesh.h": 1.0, "time.t_end": 3000.0}),
               runs={"axisymmetric": {}, "3d-quarter": QUARTER, "3d-revolved": REVOLVED}),
    "r5-fine": dict(suffix="_r5_fine", ranks=2, scene=dict(R5, **{"mesh.h": 0.5, "time.t_end": 60.0}),
                    runs=FINE_RUNS),
    "r8": dict(suffix="_r8", ranks=2, scene=dict(R8, **{"mesh.h": 0.5, "time.t_end": 1400.0}),
               runs=FINE_RUNS),
}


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
    parser = argparse.ArgumentParser()
    parser.add_argument("--case", choices=sorted(CASES), default="r5")
    case = CASES[study.arguments(parser).case]
    runs = [study.Run(name, "tip-pearling", dict(case["scene"], **extra), RUNS / (name + case["suffix"]),
                      ranks=case["ranks"] if name != "axisymmetric" else 1)
            for name, extra in case["runs"].items()]
    done = {run.name: d.summary for run, d in zip(runs, study.run_all(runs))}
    histories = {run.name: study.read_history(run.out) for run in runs}
    axi = histories.pop("axisymmetric")
    t_first = first_pearl_t(axi)
    report, rows = {}, {}
    for name, three in histories.items():
        rows[name] = compare(axi, three)
        upto = [r for r in rows[name] if t_first is not None and r["t"] <= t_first]
        report[name] = {
            "max_rel_energy_diff_to_first_pearl": max((abs(r["rel_diff"]) for r in upto), default=None),
            "max_rel_energy_diff_to_t_end": max(abs(r["rel_diff"]) for r in rows[name]),
            "first_pearl_t": first_pearl_t(three),
            "max_azimuthal_spread_3d": float(np.nanmax(column(three, "azimuthal_spread")))}
    for key in ("unknowns_total", "wall_s", "steps", "energy_helfrich_initial", "n_pearls",
                "pearls", "necks"):
        report[key] = {name: s[key] for name, s in done.items()}
    report["axisymmetric_first_pearl_t"] = t_first
    study.write_csv(HERE / f"crosscheck{case['suffix']}.csv",
                    [dict(mesh=name, **r) for name, rr in rows.items() for r in rr])
    (HERE / f"crosscheck{case['suffix']}.json").write_text(json.dumps(report, indent=1) + "\n")
    print(json.dumps(report, indent=1))
    plot(axi, histories, rows, case)


def plot(axi, histories, rows, case):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, (a1, a2, a3) = plt.subplots(3, 1, sharex=True, figsize=(7, 8))
    styles = {"axisymmetric": ("-o", "C0"), "3d-quarter": ("--s", "C1"), "3d-revolved": (":^", "C2")}
    for name, h in dict(axisymmetric=axi, **histories).items():
        t = column(h, "t")
        style, colour = styles[name]
        a1.semilogx(t[1:], column(h, "energy_helfrich")[1:], style, color=colour, ms=3, label=name)
        a3.semilogx(t[1:], column(h, "n_pearls")[1:], style, color=colour, ms=3, label=name)
    for name, rr in rows.items():
        style, colour = styles[name]
        a2.semilogx([r["t"] for r in rr], [100 * r["rel_diff"] for r in rr], style, color=colour,
                    ms=3, label=name)
    a2.axhspan(-1, 1, color="0.9", label="1 %")
    a1.set_ylabel("Helfrich energy")
    a1.legend()
    a2.set_ylabel("3D / axisymmetric - 1 (%)")
    a2.legend()
    a3.set_ylabel("pearls")
    a3.set_xlabel("t")
    for a in (a1, a2, a3):
        a.grid(alpha=0.3)
    g = case["scene"]
    fig.suptitle(f"tube r0 = {g['geometry.radius']:g}, eps = 1, h = {g['mesh.h']:g}, "
                 "C0 lambda = 0.68: 3D quarter vs axisymmetric")
    fig.tight_layout()
    fig.savefig(HERE / f"crosscheck{case['suffix']}.png", dpi=120)


if __name__ == "__main__":
    main()
