"""eps-convergence of the onset ratio and of the tip-pearling pearl radii (issue 13 §4, "Onset").

    ./run.sh exec python results/eps-convergence/eps_convergence.py [--dry-run]

The sharp-interface limit is eps/r0 -> 0.  At fixed eps = 1 and fixed h/eps = 1/2 this halves
eps/r0 by doubling r0: each shipped scene (onset r0 = 15, tip-pearling r0 = 13) is run again at
half its radius, every length of the domain scaled with it and t_end with (1/2)^4, as
results/onset-ratio does.  The full-radius rows are the shipped runs' own numbers
(results/paper/<scene>/summary.json, the paper table's runs at h = eps/2), not run again here.
The half-radius runs turn out to evolve ~2^5 times faster, not 2^4 (t ~ r0^5 at fixed eps and
mobility), so each is also read at the time that matches the shipped run's end under t ~ r0^5,
from its stored fields.  Writes eps_convergence.csv.
"""
import json
import pathlib

import numpy as np

from dolfinx_pearl import postprocess, study

HERE = pathlib.Path(__file__).resolve().parent
RESULTS = HERE.parent
RUNS = RESULTS / "runs" / "eps-convergence"
SHIPPED = {"onset": dict(radius=15.0, length=170.0, domain_length=200.0, domain_radius=40.0),
           "tip-pearling": dict(radius=13.0, length=190.0, domain_length=200.0, domain_radius=40.0)}
H = 0.5
T_SHIPPED = 3e6


def half_radius_run(scene):
    sets = [f"geometry.{k}={v / 2}" for k, v in SHIPPED[scene].items()] + [
        f"mesh.h={H}", f"time.t_end={T_SHIPPED / 2 ** 4}", "output.progress=false"]
    return study.Run(f"{scene}-half", scene, sets, RUNS / f"{scene}-half")


def row(scene, r0, t_scaling, t, pearls, necks, connected, ratio, unknowns):
    """pearls, necks: (z, r) from the tip; radii and times reported in units of r0 and of the
    shipped run's clock (t * 2^k for the half-radius runs)."""
    return dict(scene=scene, r0_over_eps=r0, eps_over_r0=1.0 / r0, h_over_eps=H, read_at=t_scaling,
                t=t, n_pearls=len(pearls), connected=connected,
                pearl_radii_over_r0=" ".join(f"{p[1] / r0:.4f}" for p in pearls),
                neck_radii_over_r0=" ".join(f"{n[1] / r0:.4f}" for n in necks),
                first_pearl_neck_ratio=ratio, unknowns=unknowns)


def half_rows(scene, done):
    r0 = SHIPPED[scene]["radius"] / 2
    _, frames, _, snaps = postprocess.analyse_run(done.run.out)
    times = np.array([f.t for f in frames])
    for label, t in (("t_end (t ~ r0^4)", T_SHIPPED / 2 ** 4), ("t ~ r0^5", T_SHIPPED / 2 ** 5)):
        pa = snaps[int(np.argmin(abs(times - t)))]
        yield row(scene, r0, label, pa.t, pa.pearls, pa.necks, pa.connected,
                  pa.first_pearl_neck_ratio, done.summary["unknowns_total"])


def shipped_row(scene):
    s = json.loads((RESULTS / "paper" / scene / "summary.json").read_text())
    return row(scene, SHIPPED[scene]["radius"], "shipped t_end", s["t"], s["pearls"], s["necks"],
               s["connected"], s["first_pearl_neck_ratio"], s["unknowns_total"])


def main():
    study.arguments()
    scenes = list(SHIPPED)
    rows = []
    for scene, done in zip(scenes, study.run_all(half_radius_run(sc) for sc in scenes)):
        rows += [shipped_row(scene), *half_rows(scene, done)]
    study.write_csv(HERE / "eps_convergence.csv", rows)
    for r in rows:
        print(r)


if __name__ == "__main__":
    main()
