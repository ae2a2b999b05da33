"""Krylov iterations per linear solve of solver.linear = "gmres-fprime" over whole short runs,
against the mesh size h and the time step dt, and the time per step against MUMPS LU on the
default scene's mesh (issue 15, section 1).

* grid: the small capped tube of results/iterative (small-tube.toml, reservoir base), h = eps,
  eps/2, eps/4, fixed dt = 1 ... 1e5, STEPS steps each (after the scene's own profile
  relaxation, whose solves count too), serial.  Every linear solve's iteration count is read
  from PETSc's -ksp_converged_reason lines of the run (the outer GMRES; the initial dt = 0
  solve included).
* default: tip-pearling as shipped (h = eps/2) with lu and with gmres-fprime, the first
  DEFAULT_STEPS steps, serial, one run after the other: wall time per step, Newton and
  Krylov iterations, the energies of the two runs step by step.

Writes scaling.csv, default_scene.csv and scaling.png next to this file (run folders under
runs/, not committed).  Usage: python scaling.py [--dry-run] [--only grid|default] [--plot]
"""
import argparse
import csv
import pathlib
import re
import statistics

from dolfinx_pearl import study

HERE = pathlib.Path(__file__).resolve().parent
RUNS = HERE / "runs"
SMALL_TUBE = HERE.parent / "iterative" / "small-tube.toml"
HS = [1.0, 0.5, 0.25]
DTS = [1.0, 10.0, 1e2, 1e3, 1e4, 1e5]
STEPS = 4
DEFAULT_STEPS = 20
QUIET = {"output.pearls": False, "checkpoint.every": 0, "output.progress": False}
SOLVE = re.compile(r"Linear (\S+) solve (converged|did not converge|diverged) due to (\S+) iterations (\d+)")


def krylov_counts(stdout):
    """(iterations, converged) of every outer linear solve in a run's output (the bordered
    system's exact outer solve, prefix ..._bordered_, is not a Krylov solve and is left out)."""
    return [(int(m[4]), m[2] == "converged") for m in SOLVE.finditer(stdout)
            if "bordered" not in m[1]]


def grid_runs():
    return [study.Run(f"h{h:g}-dt{dt:g}", str(SMALL_TUBE),
                      {"mesh.h": h, "time.dt": dt, "time.dt_max": dt, "time.t_end": STEPS * dt,
                       "time.adaptive": "fixed", "solver.linear": "gmres-fprime", **QUIET},
                      RUNS / f"h{h:g}-dt{dt:g}", options=("-ksp_converged_reason",))
            for h in HS for dt in DTS]


def default_runs():
    return [study.Run(f"default-{linear}", "tip-pearling",
                      {"solver.linear": linear, "time.max_steps": DEFAULT_STEPS, **QUIET},
                      RUNS / f"default-{linear}", options=("-ksp_converged_reason",))
            for linear in ("lu", "gmres-fprime")]


def run_row(done):
    s, counts = done.summary or {}, krylov_counts(done.stdout)
    its = [n for n, _ in counts]
    return dict(name=done.run.name, status=s.get("status", f"exit {done.returncode}"),
                unknowns=s.get("unknowns_total", ""), steps=s.get("steps", ""), t=s.get("t", ""),
                rejected_steps=s.get("rejected_steps", ""), linear_solves=len(its),
                its_mean=round(statistics.mean(its), 2) if its else "",
                its_median=statistics.median(its) if its else "", its_max=max(its, default=""),
                not_converged=sum(not ok for _, ok in counts), wall_s=s.get("wall_s", ""),
                pc_setup_s=s.get("timing", {}).get("seconds", {}).get("pc_setup", ""),
                ksp_solve_s=s.get("timing", {}).get("seconds", {}).get("ksp_solve", ""))


def grid():
    rows = []
    for done, (h, dt) in zip(study.run_all(grid_runs(), ok=None), [(h, dt) for h in HS for dt in DTS]):
        rows.append(dict(h=h, dt=dt, **run_row(done)))
        print(rows[-1], flush=True)
    study.write_csv(HERE / "scaling.csv", rows)


def history(run_dir):
    with open(run_dir / "history.csv") as f:
        return list(csv.DictReader(f))


def default():
    rows = []
    done = study.run_all(default_runs(), ok=None)
    hist = {d.run.name: history(d.run.out) for d in done}
    lu = hist["default-lu"]
    for d in done:
        h = hist[d.run.name]
        steps = [r for r in h[1:]]
        same = min(len(h), len(lu))
        energy_diff = max(abs(float(a["energy_helfrich"]) / float(b["energy_helfrich"]) - 1)
                          for a, b in zip(h[:same], lu[:same]))
        row = run_row(d)
        row.update(newton_its=sum(int(r["newton_its"]) for r in steps),
                   s_per_step=round(row["wall_s"] / max(row["steps"], 1), 3) if row["wall_s"] != "" else "",
                   final_energy=h[-1]["energy_helfrich"], max_rel_energy_diff_vs_lu=energy_diff,
                   same_dt_path=[r["dt"] for r in h[:same]] == [r["dt"] for r in lu[:same]])
        rows.append(row)
        print(row, flush=True)
    study.write_csv(HERE / "default_scene.csv", rows)


def plot():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    with open(HERE / "scaling.csv") as f:
        rows = list(csv.DictReader(f))
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for h in HS:
        sel = [r for r in rows if float(r["h"]) == h and r["its_mean"]]
        dt = [float(r["dt"]) for r in sel]
        axes[0].semilogx(dt, [float(r["its_mean"]) for r in sel], "o-",
                         label=f"h = {h:g} eps ({sel[0]['unknowns'] if sel else '?'} unknowns), mean")
        axes[0].semilogx(dt, [float(r["its_max"]) for r in sel], "v:", color=axes[0].lines[-1].get_color(),
                         label=f"h = {h:g} eps, max")
    axes[0].set(xlabel="dt (fixed)", ylabel="GMRES iterations per linear solve (rtol 1e-8)",
                title="gmres-fprime over whole runs vs dt", ylim=(0, None))
    for dt in DTS:
        sel = [r for r in rows if float(r["dt"]) == dt and r["its_mean"]]
        axes[1].semilogx([float(r["h"]) for r in sel], [float(r["its_mean"]) for r in sel], "o-",
                         label=f"dt = {dt:g}")
    axes[1].set_xticks(HS)
    axes[1].set_xticklabels([f"{h:g}" for h in HS])
    axes[1].minorticks_off()
    axes[1].invert_xaxis()
    axes[1].set(xlabel="h / eps", ylabel="mean GMRES iterations per linear solve",
                title="vs mesh size", ylim=(0, None))
    for ax in axes:
        ax.axhline(30, color="k", lw=0.5)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(HERE / "scaling.png", dpi=130)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--only", choices=["grid", "default"])
    ap.add_argument("--plot", action="store_true", help="only redraw scaling.png from scaling.csv")
    a = study.arguments(ap)
    if not a.plot:
        if a.only in (None, "grid"):
            grid()
        if a.only in (None, "default"):
            default()
    plot()


if __name__ == "__main__":
    main()
