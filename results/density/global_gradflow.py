"""global-application with the gradient-flow fix (issue 14 section 1, docs/model.md "Energy
law"): the shipped scene at h = eps under mpirun -n 2 towards its t_end 3e6 (stopped by hand
at t = 5724 as its first neck closed; README), then its steps, dt,
Newton iterations, pearls, the polymer along the membrane over time and the energy after the
source, with the tools of full_scenes.py (rho along the arc length) and gradflow.py (the
energy's course).

    ./run.sh exec python results/density/global_gradflow.py [--dry-run]

The run goes into results/runs/density-full/global-application-h1/ (not committed); a folder
whose summary says completed, interrupted (stopped by hand, README) or failed (the reason is in
the summary and in global_runs.csv) is kept, so a second call only redoes the analysis.
Writes
  global_runs.csv       the run: status, reason, t, steps, Newton, dt, pearls, the energy after
                        the source (gradflow.outcome), the polymer total and its drift
  global_pearls.csv     each pearl and neck at the last stored time, when/where each appeared
  global_timeline.csv   per stored time: pearls, smallest neck, rho at the tip, first neck, base
  global_profiles.csv   rho along the membrane (arc length from the tip, z, r) per stored time
  global_rho_arclength.png  rho(arc length, t) and profiles (full_scenes.plot)
"""
import pathlib

import numpy as np

from dolfinx_pearl import study

HERE = pathlib.Path(__file__).resolve().parent
full_scenes = study.load_script(HERE / "full_scenes.py")  # this folder's scripts: their analysis
gradflow = study.load_script(HERE / "gradflow.py")

RUN = study.Run("global-application", "global-application", {"mesh.h": 1.0},
                full_scenes.RUNS / "global-application-h1", ranks=2)
KEPT = ("completed", "interrupted", "failed")


def h_first_total(run_dir):
    return float(study.read_history(run_dir)[0]["density_total"])


def main():
    study.arguments()
    summary = study.read_summary(RUN.out)
    if study.DRY_RUN:
        print(("# " if (summary or {}).get("status") in KEPT else "") + " ".join(map(str, RUN.command())))
        return
    if (summary or {}).get("status") not in KEPT:
        summary = study.execute(RUN, ok=None).summary
    report = full_scenes.analysed(RUN.out)
    h = gradflow.history(RUN.out)
    steps = h["step"] > 0
    last = study.read_history(RUN.out)[-1]  # a run the launcher ended mid-step has no totals in its summary
    row = dict(run=RUN.name, status=summary["status"], reason=summary.get("error", summary.get("message", "")),
               t=h["t"][-1], ranks=summary.get("ranks"), wall_s=float(last["wall_s"]),
               dt_median_last_10=float(np.median(h["dt"][steps][-10:])), min_neck_history=float(last["min_neck"]),
               n_pearls=report["n_pearls"], max_pearls=report["max_pearls"], tip_first=report["tip_first"],
               t_first_pearl=report["t_first_pearl"], largest_pearl_radius=report["largest_pearl_radius"],
               min_neck=report["min_neck"], z_tip=report["z_tip"], density_total_initial=h_first_total(RUN.out),
               density_total=float(last["density_total"]), density_added=float(last["density_added"]),
               density_drift=float(last["density_drift"]))
    row.update({k: v for k, v in gradflow.outcome(RUN.name, h).items() if k != "run"})
    pearls = []
    for kind, items in (("pearl", report["pearls"]), ("neck", report["necks"])):
        pearls += [dict(kind=kind, index=k, t=report["t"], z=p["z"], r=p["r"], from_tip=report["z_tip"] - p["z"])
                   for k, p in enumerate(items)]
    pearls += [dict(kind="appeared", index=k, t=p["t"], z=p["z"], r="", from_tip=p["distance_from_tip"])
               for k, p in enumerate(report["pearl_order"])]
    timeline, profiles = full_scenes.timeline_and_profiles(RUN.name, RUN.out, report)
    study.write_csv(HERE / "global_runs.csv", [row])
    study.write_csv(HERE / "global_pearls.csv", pearls)
    study.write_csv(HERE / "global_timeline.csv", timeline)
    study.write_csv(HERE / "global_profiles.csv", profiles)
    full_scenes.plot(HERE / "global_rho_arclength.png", {RUN.name: profiles})
    print(row)


if __name__ == "__main__":
    main()
