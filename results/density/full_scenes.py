"""The shipped polymer scenes at full size (issue 14 §1): tip-application and
global-application (the tip-pearling tube r0 = 13, 190 long, on the 200 x 40 domain) run to
their t_end under mpirun -n 2, then their pearls and the polymer along the membrane.

    ./run.sh exec python results/density/full_scenes.py [--dry-run]

The runs (into results/runs/density-full/, not committed; a folder with a completed or
interrupted run is kept, so a second call only redoes the analysis) use h = eps = 1, the paper's
resolution: at the shipped h = eps/2 a Newton iteration of the 5-field system costs ~6x
(LU of 4.3e6 against 1.2e6 nonzeros, step_cost.py) and the pair does not fit the shared
machine (README).  Writes
  full_runs.csv      one row per run: status, t, steps, Newton its, wall, pearls, order, radii,
                     the polymer total and its drift (summary.json + analyze's analysis.json)
  full_pearls.csv    each pearl at the last stored time and when/where it first appeared
  full_timeline.csv  per stored time: pearl count, smallest neck, rho at the tip, at the
                     first neck, the smallest rho on the membrane and rho at the base
  full_profiles.csv  rho along the membrane (arc length from the tip, z, r) at each stored time
  full_rho_arclength.png  rho(arc length, t) for both scenes (colour map, log t) and profiles
"""
import json
import math
import pathlib
import subprocess
import sys

import numpy as np

from dolfinx_pearl import study

HERE = pathlib.Path(__file__).resolve().parent
ROOT = HERE.parent.parent
RUNS = ROOT / "results" / "runs" / "density-full"
# the paper's h = eps (README: why not the scenes' h = eps/2); t_end 2e5, not 3e6: Newton's
# convergence holds dt below ~5e3 on these scenes (README), and 2e5 is ~5 diffusion times
# L^2/D of the polymer along the 190-long tube
SETS = {"mesh.h": 1.0, "time.t_end": 2.0e5}
SCENES = ["tip-application", "global-application"]
KEPT = ("completed", "interrupted")   # interrupted: stopped by hand at a stated time (README)
# the experiment's micropipette keeps feeding the tip: the source on for the whole run
# (serial, the machine allows one 2-rank job at a time)
CONTINUOUS = {"mesh.h": 1.0, "model.density_source_duration": 5.0e4, "time.t_end": 5.0e4}


def _tiny_study():
    """results/density/study.py, the tiny tube's study (its rho(arc length) extraction)."""
    return study.load_script(HERE / "study.py")


def runs():
    return ([study.Run(name, name, dict(SETS), RUNS / f"{name}-h1", ranks=2) for name in SCENES]
            + [study.Run("tip-application-continuous", "tip-application", dict(CONTINUOUS),
                         RUNS / "tip-application-continuous-h1")])


def analysed(run_dir):
    """analyze's analysis.json of the run (made if missing or older than the fields)."""
    out = run_dir / "analysis.json"
    if not out.is_file() or out.stat().st_mtime < (run_dir / "fields.h5").stat().st_mtime:
        subprocess.run([sys.executable, "-m", "dolfinx_pearl", "analyze", str(run_dir)], check=True,
                       capture_output=True)
    return json.loads(out.read_text())


def rho_near(s, z, r, rho, z0, r0):
    """rho at the contour point nearest (z0, r0)."""
    k = int(np.argmin(np.hypot(z - z0, r - r0)))
    return float(rho[k]), float(s[k])


def timeline_and_profiles(name, run_dir, report):
    from dolfinx_pearl import runio
    out = runio.RunOutput(run_dir)
    tiny = _tiny_study()
    steps = {round(st["t"], 9): st for st in report["steps"]}
    timeline, profiles = [], []
    for fphi, frho in zip(out.frames("phi"), out.frames("rho")):
        s, z, r, rho = tiny.membrane_path(fphi, frho)
        pa = steps.get(round(fphi.t, 9), {})
        necks = pa.get("necks") or []
        first_neck = max(necks, key=lambda n: n[0]) if necks else None   # nearest the tip
        neck_rho, neck_s = rho_near(s, z, r, rho, *first_neck) if first_neck else (math.nan, math.nan)
        timeline.append(dict(run=name, t=fphi.t, n_pearls=pa.get("n_pearls"), min_neck=pa.get("min_neck_radius"),
                             rho_tip=float(rho[0]), s_first_neck=neck_s, rho_first_neck=neck_rho,
                             rho_min=float(np.nanmin(rho)), rho_max=float(np.nanmax(rho)),
                             rho_base=float(rho[-1]), arc_length=float(s[-1])))
        keep = slice(None, None, 8)  # a point every ~3.5 of arc length: the CSV stays < 1 MB
        profiles += [dict(run=name, t=fphi.t, s=round(float(a), 3), z=round(float(b), 3), r=round(float(c), 3),
                          rho=round(float(d), 5))
                     for a, b, c, d in zip(s[keep], z[keep], r[keep], rho[keep])]
    return timeline, profiles


def plot(path, by_run):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(2, len(by_run), figsize=(5.5 * len(by_run), 8), squeeze=False)
    for col, (name, rows) in enumerate(by_run.items()):
        times = sorted({r["t"] for r in rows if r["t"] > 0})
        s_max = max(r["s"] for r in rows)
        grid = np.linspace(0.0, s_max, 400)
        image = np.full((len(times), grid.size), np.nan)
        for k, t in enumerate(times):
            sel = [r for r in rows if r["t"] == t]
            s = np.array([r["s"] for r in sel])
            image[k] = np.interp(grid, s, [r["rho"] for r in sel], right=np.nan)
        ax = axes[0, col]
        mesh = ax.pcolormesh(grid, times, image, shading="nearest", cmap="viridis")
        ax.set_yscale("log")
        ax.set_title(f"{name}: rho on the membrane")
        ax.set_xlabel("arc length from the tip")
        ax.set_ylabel("t")
        fig.colorbar(mesh, ax=ax, label="rho")
        ax = axes[1, col]
        cmap = plt.get_cmap("viridis")
        shown = times[:: max(1, len(times) // 12)] + ([times[-1]] if len(times) > 1 else [])
        for k, t in enumerate(shown):
            sel = [r for r in rows if r["t"] == t]
            ax.plot([r["s"] for r in sel], [r["rho"] for r in sel], color=cmap(k / max(len(shown) - 1, 1)),
                    lw=0.9, label=f"t = {t:.3g}")
        ax.set_xlabel("arc length from the tip")
        ax.set_ylabel("rho")
        ax.legend(fontsize=6, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def outcomes(planned):
    """Each run's Done: a folder whose summary says completed or interrupted is taken as it is
    (a restarted run records its folder as the scene's source, which study.run_all's reuse
    check would not match; delete the folder to rerun), the rest are run now."""
    if study.DRY_RUN:
        for run in planned:
            kept = (study.read_summary(run.out) or {}).get("status") in KEPT
            print(("# " if kept else "") + " ".join(map(str, run.command())))
        raise SystemExit(0)
    done = []
    for run in planned:
        summary = study.read_summary(run.out)
        if summary is not None and summary.get("status") in KEPT:
            done.append(study.Done(run, summary, None, None, skipped=True))
        else:
            done.append(study.execute(run, ok=None))
    return done


def main():
    study.arguments()
    done = outcomes(runs())
    rows, pearls, timeline, by_run = [], [], [], {}
    for d in done:
        s, name = d.summary, d.run.name
        report = analysed(d.run.out)
        rows.append(dict(run=name, status=s["status"], t=s["t"], steps=s["steps"],
                         newton_its_per_step=s.get("newton_its_per_step"), wall_s=s.get("wall_s"),
                         ranks=s.get("ranks"), n_pearls=report["n_pearls"], max_pearls=report["max_pearls"],
                         tip_first=report["tip_first"], t_first_pearl=report["t_first_pearl"],
                         largest_pearl_radius=report["largest_pearl_radius"],
                         smallest_pearl_radius=report["smallest_pearl_radius"], min_neck=report["min_neck"],
                         density_total_initial=s["density_total_initial"], density_total=s["density_total"],
                         density_added=s["density_added"], density_drift=s["density_drift"],
                         error=s.get("error", "")))
        z_tip = report["z_tip"]
        for k, p in enumerate(report["pearls"]):
            pearls.append(dict(run=name, kind="pearl", index=k, t=report["t"], z=p["z"], r=p["r"],
                               from_tip=z_tip - p["z"]))
        for k, p in enumerate(report["necks"]):
            pearls.append(dict(run=name, kind="neck", index=k, t=report["t"], z=p["z"], r=p["r"],
                               from_tip=z_tip - p["z"]))
        for k, p in enumerate(report["pearl_order"]):
            pearls.append(dict(run=name, kind="appeared", index=k, t=p["t"], z=p["z"], r="",
                               from_tip=p["distance_from_tip"]))
        tl, prof = timeline_and_profiles(name, d.run.out, report)
        timeline += tl
        by_run[name] = prof
    study.write_csv(HERE / "full_runs.csv", rows)
    study.write_csv(HERE / "full_pearls.csv", pearls)
    study.write_csv(HERE / "full_timeline.csv", timeline)
    study.write_csv(HERE / "full_profiles.csv", [r for v in by_run.values() for r in v])
    plot(HERE / "full_rho_arclength.png", by_run)


if __name__ == "__main__":
    main()
