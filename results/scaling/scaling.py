"""Krylov iterations per linear solve of solver.linear = "gmres-fprime" over whole runs, against
the mesh size h and the time step dt, and the time per step against MUMPS LU on the default
scene's mesh (issue 15, section 1).

* grid: the small capped tube of results/iterative (small-tube.toml, reservoir base) at h = eps,
  eps/2, eps/4, one whole run each with the shipped adaptive stepper (dt from 1, x1.5 per easy
  step, up to dt_max = 1e5) to t = T_END, serial.  (Fixed dt >= 1e3 is no test of the linear
  solver on this scene: Newton itself fails there from the initial state, also with LU,
  results/stability/, and the stepper halves dt.)  Every linear solve's iteration count comes
  from PETSc's -ksp_converged_reason lines; each is attributed to the step (or rejected
  attempt) whose progress line follows it, so to its dt; the initial state and the profile
  relaxation are a bin of their own ("relax").
* default: tip-pearling as shipped (h = eps/2) with lu and with gmres-fprime to t = DEFAULT_T,
  serial, one run after the other: wall time per step, Newton and Krylov iterations, the
  energies of the two runs step by step.

Writes scaling.csv (one row per h and dt decade), default_scene.csv and scaling.png next to
this file (run folders under runs/, not committed).
Usage: python scaling.py [--dry-run] [--only grid|default] [--plot] [--linear gmres-amg] [--c C]
(--linear gmres-amg --only grid: the same grid with the AMG-only solver, into scaling-amg.csv;
--c C: the Schur model's shift fixed at C (-blockpc_c) instead of block_pc.fprime_shift's
dt-dependent one, into scaling-cC.csv, default_scene-cC.csv; --c 8 is the model before that)
"""
import argparse
import csv
import math
import pathlib
import re
import statistics

from dolfinx_pearl import study

HERE = pathlib.Path(__file__).resolve().parent
RUNS = HERE / "runs"
SMALL_TUBE = HERE.parent / "iterative" / "small-tube.toml"
HS = [1.0, 0.5, 0.25]
GRID_CSV = {"gmres-fprime": "scaling.csv", "gmres-amg": "scaling-amg.csv"}
T_END = 1e6
DEFAULT_T = 3e5
QUIET = {"output.pearls": False, "checkpoint.every": 0}
SOLVE = re.compile(r"Linear (\S+) solve (converged|did not converge|diverged) due to (\S+) iterations (\d+)")
STEP = re.compile(r"^step +\d+ +(?:t=\S+ +dt=(\S+)|rejected at dt=([^ ]+) )")


def solves_by_dt(stdout):
    """[(dt or None for the relaxation, iterations, converged, rejected)] of every outer linear
    solve in a run's output (the bordered system's exact outer solve is left out)."""
    out, pending = [], []
    for line in stdout.splitlines():
        m = SOLVE.search(line)
        if m and "bordered" not in m[1]:
            pending.append((int(m[4]), m[2] == "converged"))
            continue
        if line.startswith("initial profile relaxed"):
            out += [(None, its, ok, False) for its, ok in pending]
            pending = []
        step = STEP.match(line)
        if step:
            dt = float(step[1] or step[2])
            out += [(dt, its, ok, step[2] is not None) for its, ok in pending]
            pending = []
    return out


def shift(c):
    """(name suffix, PETSc options) of a fixed Schur shift c (None: fprime_shift's)."""
    return ("", ()) if c is None else (f"-c{c:g}", ("-blockpc_c", f"{c:g}"))


def grid_runs(linear="gmres-fprime", hs=HS, c=None):
    tag = "" if linear == "gmres-fprime" else f"{linear}-"  # gmres-fprime's folders as before
    suffix, options = shift(c)
    return [study.Run(f"{tag}h{h:g}{suffix}", str(SMALL_TUBE),
                      {"mesh.h": h, "time.t_end": T_END, "solver.linear": linear, **QUIET},
                      RUNS / f"{tag}h{h:g}{suffix}", options=("-ksp_converged_reason", *options)) for h in hs]


def default_runs(c=None):
    runs = []
    for linear in ("lu", "gmres-fprime"):
        suffix, options = shift(None if linear == "lu" else c)  # LU has no shift
        runs.append(study.Run(f"default-{linear}", "tip-pearling",
                              {"solver.linear": linear, "time.t_end": DEFAULT_T, **QUIET},
                              RUNS / f"default-{linear}{suffix}",
                              options=("-ksp_converged_reason", *options)))
    return runs


def its_stats(solves):
    its = [n for _, n, _, _ in solves]
    return dict(linear_solves=len(its), its_mean=round(statistics.mean(its), 2) if its else "",
                its_median=statistics.median(its) if its else "", its_max=max(its, default=""),
                not_converged=sum(not ok for _, _, ok, _ in solves),
                in_rejected_attempts=sum(rej for _, _, _, rej in solves))


def decade(dt):
    return "relax" if dt is None else f"{10 ** math.floor(math.log10(dt) + 1e-9):g}"


def csv_name(base, c):
    stem, ext = base.rsplit(".", 1)
    return f"{stem}{shift(c)[0]}.{ext}"


def grid(linear="gmres-fprime", hs=HS, c=None):
    rows = []
    for done, h in zip(study.run_all(grid_runs(linear, hs, c), ok=None), hs):
        s, solves = done.summary or {}, solves_by_dt(done.stdout)
        common = dict(h=h, unknowns=s.get("unknowns_total", ""), status=s.get("status", ""),
                      steps=s.get("steps", ""), rejected_steps=s.get("rejected_steps", ""),
                      t=s.get("t", ""), wall_s=s.get("wall_s", ""))
        bins = ["relax"] + [f"{10.0 ** k:g}" for k in range(-3, 6)]
        for b in bins + ["all"]:
            sel = [x for x in solves if b == "all" or decade(x[0]) == b]
            if sel:
                rows.append(dict(common, dt_decade=b, **its_stats(sel)))
                print(rows[-1], flush=True)
    study.write_csv(HERE / csv_name(GRID_CSV[linear], c), rows)


def default(c=None):
    rows = []
    done = study.run_all(default_runs(c), ok=None)
    hist = {d.run.name: study.read_history(d.run.out) for d in done}
    lu = hist["default-lu"]
    for d in done:
        h = hist[d.run.name]
        steps = [r for r in h[1:]]
        same = min(len(h), len(lu))
        energy_diff = max(abs(float(a["energy_helfrich"]) / float(b["energy_helfrich"]) - 1)
                          for a, b in zip(h[:same], lu[:same]))
        sm = d.summary or {}
        row = dict(name=d.run.name, status=sm.get("status", f"exit {d.returncode}"),
                   unknowns=sm.get("unknowns_total", ""), steps=sm.get("steps", ""), t=sm.get("t", ""),
                   rejected_steps=sm.get("rejected_steps", ""), **its_stats(solves_by_dt(d.stdout)),
                   wall_s=sm.get("wall_s", ""),
                   pc_setup_s=sm.get("timing", {}).get("seconds", {}).get("pc_setup", ""),
                   ksp_solve_s=sm.get("timing", {}).get("seconds", {}).get("ksp_solve", ""))
        row.update(newton_its=sum(int(r["newton_its"]) for r in steps),
                   s_per_step=round(row["wall_s"] / max(row["steps"], 1), 3) if row["wall_s"] != "" else "",
                   final_energy=h[-1]["energy_helfrich"], max_rel_energy_diff_vs_lu=energy_diff,
                   same_dt_path=[r["dt"] for r in h[:same]] == [r["dt"] for r in lu[:same]])
        rows.append(row)
        print(row, flush=True)
    study.write_csv(HERE / csv_name("default_scene.csv", c), rows)


def plot():
    """Mean and largest iterations per solve against the dt decade (one line per h) and the
    mean against h (one line per decade)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    with open(HERE / "scaling.csv") as f:
        rows = [r for r in csv.DictReader(f) if r["dt_decade"] not in ("relax", "all")]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for h in HS:
        sel = sorted((r for r in rows if float(r["h"]) == h), key=lambda r: float(r["dt_decade"]))
        if not sel:
            continue
        dt = [float(r["dt_decade"]) for r in sel]
        line, = axes[0].semilogx(dt, [float(r["its_mean"]) for r in sel], "o-",
                                 label=f"h = {h:g} eps ({sel[0]['unknowns']} unknowns): mean")
        axes[0].semilogx(dt, [float(r["its_max"]) for r in sel], "v:", color=line.get_color(),
                         label=f"h = {h:g} eps: largest")
    axes[0].set(xlabel="dt decade of the step (adaptive dt, whole runs to t = 1e6)",
                ylabel="GMRES iterations per linear solve (rtol 1e-8)", yscale="log",
                title="gmres-fprime on the small tube, vs dt")
    decades = sorted({r["dt_decade"] for r in rows}, key=float)
    for d in decades:
        sel = sorted((r for r in rows if r["dt_decade"] == d), key=lambda r: -float(r["h"]))
        axes[1].semilogx([float(r["h"]) for r in sel], [float(r["its_mean"]) for r in sel], "o-",
                         label=f"dt in [{d}, {float(d) * 10:g})")
    axes[1].set_xticks(HS)
    axes[1].set_xticklabels([f"{h:g}" for h in HS])
    axes[1].minorticks_off()
    axes[1].invert_xaxis()
    axes[1].set(xlabel="h / eps", ylabel="mean GMRES iterations per linear solve",
                title="vs mesh size", ylim=(0, 60))
    for ax in axes:
        ax.axhline(30, color="k", lw=0.5)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(HERE / "scaling.png", dpi=130)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--only", choices=["grid", "default"])
    ap.add_argument("--plot", action="store_true", help="only redraw scaling.png from scaling.csv")
    ap.add_argument("--linear", choices=sorted(GRID_CSV), default="gmres-fprime",
                    help="the solver of the grid (gmres-amg: scaling-amg.csv; no plot)")
    ap.add_argument("--h", type=float, nargs="+", default=HS, help="the grid's mesh sizes")
    ap.add_argument("--c", type=float, help="a fixed shift of the Schur model (-blockpc_c)")
    a = study.arguments(ap)
    if not a.plot:
        if a.only in (None, "grid"):
            grid(a.linear, a.h, a.c)
        if a.only in (None, "default") and a.linear == "gmres-fprime":
            default(a.c)
    if a.linear == "gmres-fprime":
        plot()


if __name__ == "__main__":
    main()
