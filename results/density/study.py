"""Polymer applied at the tip against applied globally (issue 14 §1), on a small capped tube
below the onset: the pearls each makes, in what order, and the polymer along the membrane.

    .venv/bin/python results/density/study.py [--dry-run]

Two serial runs of the shipped scenes tip-application and global-application, shrunk to the
tests' tiny tube (r0 = 5, 50 long, h = eps; ~minutes each), into results/runs/density/ (not
committed); then runs.csv (one row per run: pearls, order, radii, the polymer total and its
drift), rho_profiles.csv (rho along the membrane's arc length from the tip at the stored
steps) and rho_arclength.png (those profiles, coloured by t).
"""
import pathlib

import numpy as np

from dolfinx_pearl import study

HERE = pathlib.Path(__file__).resolve().parent
ROOT = HERE.parent.parent

RUNS = ROOT / "results" / "runs" / "density"
SMALL_TUBE = {"geometry.radius": 5.0, "geometry.length": 50.0, "geometry.domain_length": 60.0,
              "geometry.domain_radius": 14.0, "geometry.fine_radius": 9.0, "mesh.h": 1.0,
              "mesh.h_far": 2.0, "time.t_end": 2.0e4, "time.dt_max": 2.0e3, "output.every": 2,
              # C0 lambda = 0.3 bare; rho = 0.5 adds C0^(1) rho lambda = 0.4 (lambda = r0/2)
              "model.c0_polymer": 0.32, "model.density_source_rate": 2.0e-3,
              "model.density_source_duration": 500.0, "model.density_source_length": 8.0}
# the global source at the shipped 2e-3 fills the whole membrane to rho ~ 0.65 (C0 lambda ~ 0.8)
# and the run failed at t ~ 700 (README); at 5e-4 rho reaches ~ 0.2 everywhere
SCENES = {"tip-application": {}, "global-application": {"model.density_source_rate": 5.0e-4}}


def membrane_profile(frame_phi, frame_rho):
    """(arc length from the tip, rho) along the phi = 0 contour of one stored step."""
    s, _, _, rho = membrane_path(frame_phi, frame_rho)
    return s, rho


def membrane_path(frame_phi, frame_rho):
    """(arc length from the tip, z, r, rho) along the phi = 0 contour of one stored step."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.tri as mtri
    tri = mtri.Triangulation(frame_phi.points[:, 0], frame_phi.points[:, 1], frame_phi.cells)
    fig, ax = plt.subplots()
    paths = ax.tricontour(tri, frame_phi.values, levels=[0.0]).allsegs[0]
    plt.close(fig)
    path = max(paths, key=len)                      # the membrane (drops specks)
    if path[0, 0] < path[-1, 0]:
        path = path[::-1]                           # start at the tip (largest z)
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(path, axis=0).T))])
    rho = mtri.LinearTriInterpolator(tri, frame_rho.values)(path[:, 0], path[:, 1])
    return s, path[:, 0], path[:, 1], np.asarray(rho)


def profiles(run_dir):
    from dolfinx_pearl import runio
    out = runio.RunOutput(run_dir)
    rows = []
    for fphi, frho in zip(out.frames("phi"), out.frames("rho")):
        s, rho = membrane_profile(fphi, frho)
        rows += [dict(t=fphi.t, s=float(a), rho=float(b)) for a, b in zip(s[::4], rho[::4])]
    return rows


def plot(path, by_run):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, len(by_run), figsize=(11, 4), sharey=True)
    for ax, (name, rows) in zip(axes, by_run.items()):
        times = sorted({r["t"] for r in rows})
        cmap = plt.get_cmap("viridis")
        for k, t in enumerate(times):
            sel = [r for r in rows if r["t"] == t]
            ax.plot([r["s"] for r in sel], [r["rho"] for r in sel], color=cmap(k / max(len(times) - 1, 1)),
                    lw=0.8)
        ax.set_title(f"{name} (t = 0 ... {times[-1]:.3g}, dark to light)")
        ax.set_xlabel("arc length from the tip")
    axes[0].set_ylabel("rho on the membrane")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main():
    study.arguments()
    runs = [study.Run(name, name, dict(SMALL_TUBE, **extra, **{"output.fields": ["phi", "rho"]}), RUNS / name)
            for name, extra in SCENES.items()]
    done = study.run_all(runs)
    rows, by_run = [], {}
    for d in done:
        s = d.summary
        rows.append(dict(run=d.run.name, status=s["status"], t=s["t"], steps=s["steps"],
                         n_pearls=s.get("n_pearls"), pearls_tip_first=s.get("pearls_tip_first"),
                         pearl_order=s.get("pearl_order"), largest_pearl_radius=s.get("largest_pearl_radius"),
                         smallest_pearl_radius=s.get("smallest_pearl_radius"),
                         density_total_initial=s["density_total_initial"], density_total=s["density_total"],
                         density_added=s["density_added"], density_drift=s["density_drift"]))
        by_run[d.run.name] = profiles(d.run.out)
    study.write_csv(HERE / "runs.csv", rows)
    study.write_csv(HERE / "rho_profiles.csv", [dict(run=k, **r) for k, v in by_run.items() for r in v])
    plot(HERE / "rho_arclength.png", by_run)


if __name__ == "__main__":
    main()
