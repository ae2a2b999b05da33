"""Noise with the dynamic polymer density on a real scene (issue 14 section 2 with section 1):
tip-application as shipped but at h = eps, under mpirun -n 2, at kT = 1e-3 and 1e-2
(time.adaptive = newton, the scene's default), against the deterministic run of
results/density/gradflow.py (the same scene at h = eps, serial, to t = 4e4).

    ./run.sh exec python results/noise/density_tip.py [--dry-run]

The runs go into results/runs/noise-density/ and results/runs/density-gradflow/ (not
committed); a folder whose summary says completed, interrupted (stopped by hand at a time stated
in the README) or failed is kept, so a second call only redoes the tables.  Writes
  density_tip_runs.csv    one row per run: status, reason, t, steps, rejected, Newton, dt, the
                          share of N and of the membrane under rho's noise, the polymer drift,
                          the pearls at the end and when each was first seen
  density_tip_common.csv  each run's pearls (z, r) and energy at the stored times up to the
                          shortest run's end (the runs compared at equal t)
"""
import csv
import pathlib
import sys

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
ROOT = HERE.parent.parent
sys.path.insert(0, str(ROOT / "results" / "density"))
import full_scenes  # noqa: E402  (its analyze call)
import gradflow  # noqa: E402  (its deterministic run)

from dolfinx_pearl import study  # noqa: E402

RUNS = ROOT / "results" / "runs" / "noise-density"
KT = (1e-3, 1e-2)
T_END = 1.0e5   # the runs are stopped by hand before (README); the deterministic one ends at 4e4
KEPT = ("completed", "interrupted", "failed")


def runs():
    noisy = [study.Run(f"kT={kT:g}", "tip-application", {"mesh.h": 1.0, "model.kT": kT, "time.t_end": T_END},
                       RUNS / f"tip-application-h1-kT{kT:g}", ranks=2) for kT in KT]
    return [study.Run("kT=0", "tip-application", dict(gradflow.SETS), gradflow.RUNS / "tip-application-h1")] + noisy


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
    with open(run.out / "history.csv") as f:
        last = list(csv.DictReader(f))[-1]   # the noise shares: not in gradflow.history
    return dict(run=run.name, status=summary["status"], reason=summary.get("error", ""), t=summary["t"],
                steps=int(h["step"][-1]), rejected=int(h["rejected_steps"][-1]),
                newton_per_step=h["newton_its"][steps].mean(), newton_max=int(h["newton_its"][steps].max()),
                dt_median=float(np.median(h["dt"][steps])), dt_max=float(h["dt"].max()),
                noise_share_N=last.get("density_noise_share", ""), noise_share_area=last.get("density_noise_area", ""),
                density_drift_max=float(np.abs(h["density_drift"]).max()), energy_end=h["energy_helfrich"][-1],
                pearls_end=" ".join(f"{p['z']:.1f}/{p['r']:.1f}" for p in report["pearls"]),
                necks_end=" ".join(f"{p['z']:.1f}/{p['r']:.1f}" for p in report["necks"]),
                first_seen=" ".join(f"{p['t']:.3g}@{p['distance_from_tip']:.0f}" for p in report["pearl_order"]),
                tip_first=report["tip_first"], z_tip=report["z_tip"])


def common_rows(results, t_common):
    rows = []
    for run, (summary, report, h) in results:
        for st in report["steps"]:
            if st["t"] <= t_common + 1e-9:
                e = h["energy_helfrich"][int(np.argmin(np.abs(h["t"] - st["t"])))]
                rows.append(dict(run=run.name, t=st["t"], energy=e, n_pearls=st.get("n_pearls"),
                                 pearls=" ".join(f"{p[0]:.1f}/{p[1]:.1f}" for p in st.get("pearls") or []),
                                 min_neck=st.get("min_neck_radius")))
    return rows


def main():
    study.arguments()
    results = [(run, outcome(run)) for run in runs()]
    if study.DRY_RUN:
        return
    study.write_csv(HERE / "density_tip_runs.csv", [run_row(run, *res) for run, res in results])
    t_common = min(res[0]["t"] for _, res in results)
    study.write_csv(HERE / "density_tip_common.csv", common_rows(results, t_common))
    print(f"compared up to t = {t_common:g}")


if __name__ == "__main__":
    main()
