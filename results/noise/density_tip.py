"""Noise with the dynamic polymer density on a real scene (issue 14 section 2 with section 1):
tip-application as shipped but at h = eps, under mpirun -n 2, at kT = 1e-3 and 1e-2
(time.adaptive = newton, the scene's default), against the deterministic run of
results/density/gradflow.py (the same scene at h = eps, serial, kT = 0; its committed
gradflow_history.csv).

    ./run.sh exec python results/noise/density_tip.py [--dry-run]

The runs go into results/runs/noise-density/ (not committed); a folder whose summary says
completed, interrupted (stopped by hand at a time stated in the README) or failed is kept, so a second call only redoes the tables.  Writes
  density_tip_runs.csv    one row per run: status, reason, t, steps, rejected, Newton, dt, the
                          share of N and of the membrane under rho's noise, the polymer drift,
                          the pearls at the end and when each was first seen
  density_tip_steps.csv   every step of each noisy run: t, dt, Newton, energy beside the
                          deterministic run's at the same t, pearls, the noise shares
"""
import csv
import pathlib

import numpy as np

from dolfinx_pearl import study

HERE = pathlib.Path(__file__).resolve().parent
ROOT = HERE.parent.parent
full_scenes = study.load_script(ROOT / "results" / "density" / "full_scenes.py")  # its analyze call
gradflow = study.load_script(ROOT / "results" / "density" / "gradflow.py")  # its history reader

RUNS = ROOT / "results" / "runs" / "noise-density"
KT = (1e-3, 1e-2)
T_END = 1.0e5   # the runs are stopped by hand before (README); the deterministic one ends at 4e4
KEPT = ("completed", "interrupted", "failed")
DETERMINISTIC = "gradient flow (this code)"   # gradflow_history.csv's fixed run (4e4, continued to 3e6)


def runs():
    return [study.Run(f"kT={kT:g}", "tip-application", {"mesh.h": 1.0, "model.kT": kT, "time.t_end": T_END},
                      RUNS / ("tip-application-h1-kT" + f"{kT:.0e}".replace("e-0", "e-")), ranks=2) for kT in KT]


def deterministic():
    """gradflow.py's run of the same scene at h = eps (serial, kT = 0, to 3e6), as committed."""
    with open(ROOT / "results" / "density" / "gradflow_history.csv") as f:
        rows = [r for r in csv.DictReader(f) if r["run"] == DETERMINISTIC]
    return {c: np.array([float(r[c]) for r in rows]) for c in ("t", "energy_helfrich")}


def outcome(run):
    summary = study.read_summary(run.out)
    if study.DRY_RUN:
        print(("# " if (summary or {}).get("status") in KEPT else "") + " ".join(map(str, run.command())))
        return None
    if (summary or {}).get("status") not in KEPT:
        summary = study.execute(run, ok=None).summary
    return summary, full_scenes.analysed(run.out), gradflow.history(run.out)


def run_row(run, summary, report, h):
    steps = h["step"] > 0
    last = study.read_history(run.out)[-1]   # the noise shares: not in gradflow.history
    return dict(run=run.name, status=summary["status"], reason=summary.get("error", ""), t=h["t"][-1],
                steps=int(h["step"][-1]), rejected=int(h["rejected_steps"][-1]),
                newton_per_step=h["newton_its"][steps].mean(), newton_max=int(h["newton_its"][steps].max()),
                dt_median=float(np.median(h["dt"][steps])), dt_max=float(h["dt"].max()),
                noise_share_N=last.get("density_noise_share", ""), noise_share_area=last.get("density_noise_area", ""),
                density_drift_max=float(np.abs(h["density_drift"]).max()), energy_end=h["energy_helfrich"][-1],
                pearls_end=" ".join(f"{p['z']:.1f}/{p['r']:.1f}" for p in report["pearls"]),
                necks_end=" ".join(f"{p['z']:.1f}/{p['r']:.1f}" for p in report["necks"]),
                first_seen=" ".join(f"{p['t']:.3g}@{p['distance_from_tip']:.0f}" for p in report["pearl_order"]),
                tip_first=report["tip_first"], z_tip=report["z_tip"])


def common_rows(results, det):
    """Every step of each noisy run beside the deterministic energy at the same t (interpolated
    between its steps) and the pearl count and noise shares of the step."""
    rows = []
    for run, (summary, report, h) in results:
        for r in study.read_history(run.out):
            t = float(r["t"])
            rows.append(dict(run=run.name, step=int(r["step"]), t=t, dt=float(r["dt"]),
                             newton_its=int(r["newton_its"]), energy=float(r["energy_helfrich"]),
                             energy_deterministic=float(np.interp(t, det["t"], det["energy_helfrich"])),
                             n_pearls=r["n_pearls"], min_neck=r["min_neck"],
                             noise_share_N=r["density_noise_share"], noise_share_area=r["density_noise_area"]))
    return rows


def main():
    study.arguments()
    results = [(run, outcome(run)) for run in runs()]
    if study.DRY_RUN:
        return
    study.write_csv(HERE / "density_tip_runs.csv", [run_row(run, *res) for run, res in results])
    study.write_csv(HERE / "density_tip_steps.csv", common_rows(results, deterministic()))


if __name__ == "__main__":
    main()
