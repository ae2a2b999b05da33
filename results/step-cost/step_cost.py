"""Cost of a step: solver configurations side by side on the shortened default scene.

    .venv/bin/python results/step-cost/step_cost.py            # everything (about 25 minutes)
    .venv/bin/python results/step-cost/step_cost.py --only A,N  # some configurations again
    .venv/bin/python results/step-cost/step_cost.py --report     # tables and plot from runs/ only

1. linear_solvers.py: one Newton matrix of the default scene, every direct / iterative solver
   (-> linear_solvers.csv).
2. Full runs (serial, `tip-pearling --set time.t_end=3e5`, the scene's mesh: 75 768 unknowns), one
   per configuration below, into runs/<name>/ (not committed).  Each run's summary.json has the
   time split (dolfinx_pearl/profiling.py): residual and Jacobian assembly (Python callbacks),
   LU factorisations and triangular solves (PETSc events), the rest of SNES.
3. Accuracy: every run's final phi against the reference run (BDF2, tol 1e-4, the same mesh, so
   the same dofs), max |phi - phi_ref|, and the final Helfrich energy.
-> step_cost.csv, step_cost.png, step_cost.json.  README.md quotes the numbers.
"""
import argparse
import json
import pathlib
import subprocess
import sys

from dolfinx_pearl import study

HERE = pathlib.Path(__file__).resolve().parent
RUNS = HERE / "runs"
BASE = ["--set", "time.t_end=3e5", "--set", "output.every=100000", "--set", "output.progress=false"]
COARSE = ["--set", "mesh.h=1.0"]  # 22 059 unknowns: for the configurations too slow at h = 0.5


def cfg(**kv):
    return [a for k, v in kv.items() for a in ("--set", f"{k.replace('__', '.')}={v}")]


def ordering(icntl_7):
    return ["-mat_mumps_icntl_7", str(icntl_7)]


# the old default (the baseline): BE, dt from Newton counts, a fresh LU every Newton iteration
OLD = cfg(time__scheme="be", time__adaptive="newton", time__predictor="false",
          solver__jacobian_reuse="never") + ordering(7)
# the new default: BDF2, dt from the local error estimate, predictor, LU reused while dt is fixed
NEW = cfg(time__scheme="bdf2", time__adaptive="error", time__tol=3e-2, time__predictor="true",
          solver__jacobian_reuse="dt") + ordering(5)


def new(**kv):
    extra = cfg(**kv)
    keys = {extra[i + 1].split("=")[0] for i in range(0, len(extra), 2)}
    base = [a for i in range(0, len(NEW) - 2, 2) for a in NEW[i:i + 2]
            if NEW[i + 1].split("=")[0] not in keys]
    return base + extra + NEW[-2:]


# name -> (description, extra CLI arguments, reference run of the same mesh)
CONFIGS = {
    "A": ("baseline (old default): BE, dt by Newton counts, fresh LU every iteration, MUMPS auto ordering", OLD, "REF"),
    "N": ("new default: BDF2, dt by error (tol 3e-2), predictor, LU reused while dt is unchanged, METIS", NEW, "REF"),
    "N-tol1e-2": ("as N with tol 1e-2", new(time__tol=1e-2), "REF"),
    "N-tol1e-1": ("as N with tol 1e-1", new(time__tol=1e-1), "REF"),
    "N-auto": ("as N with MUMPS auto ordering (icntl_7=7)", NEW[:-2] + ordering(7), "REF"),
    "N-pord": ("as N with MUMPS PORD ordering (icntl_7=4)", NEW[:-2] + ordering(4), "REF"),
    "N-step": ("as N, LU reused only within a step", new(solver__jacobian_reuse="step"), "REF"),
    "N-fresh": ("as N with a fresh LU every iteration", new(solver__jacobian_reuse="never"), "REF"),
    "REF": ("reference: as N with tol 1e-4", new(time__tol=1e-4), "REF"),
    # coarse mesh (h = 1): the configurations whose steps multiply
    "cA": ("h=1: baseline as A", OLD + COARSE, "cREF"),
    "cB": ("h=1: as A, LU reused within a step", OLD[:-2] + cfg(solver__jacobian_reuse="step") + ordering(7) + COARSE, "cREF"),
    "cC": ("h=1: as A, LU reused while dt is unchanged", OLD[:-2] + cfg(solver__jacobian_reuse="dt") + ordering(7) + COARSE, "cREF"),
    "cD": ("h=1: BE, dt by error (tol 1e-2), predictor, LU reused while dt is unchanged",
           new(time__scheme="be", time__tol=1e-2) + COARSE, "cREF"),
    "cN": ("h=1: new default as N", NEW + COARSE, "cREF"),
    "cN-nopred": ("h=1: as N without the predictor", new(time__predictor="false") + COARSE, "cREF"),
    "cN-ratio4": ("h=1: as N, a J serves dt within a factor 4 (reuse_dt_ratio=4)",
                  new(solver__reuse_dt_ratio=4.0) + COARSE, "cREF"),
    "cREF": ("h=1: reference, as N with tol 1e-4", new(time__tol=1e-4) + COARSE, "cREF"),
}

TIMING_KEYS = ["residual_assembly", "jacobian_assembly", "lu_numeric", "lu_symbolic",
               "triangular_solves", "snes_other"]


def plan(name, extra):
    """extra: --set pairs and PETSc options, as the CLI takes them."""
    args = BASE + extra
    sets = [args[i + 1] for i in range(len(args) - 1) if args[i] == "--set"]
    options = [a for i, a in enumerate(args) if a != "--set" and (i == 0 or args[i - 1] != "--set")]
    return study.Run(name, "tip-pearling", sets, RUNS / name, options=options)


def final_phi(name):
    """The last stored phi (serial runs of one mesh: the same vertex order in every run)."""
    from dolfinx_pearl import compare
    return compare.read_run_phi(RUNS / name)[2]


def collect(names):
    import numpy as np
    rows = []
    for name in names:
        desc, _, ref_name = CONFIGS[name]
        s = json.loads((RUNS / name / "summary.json").read_text())
        ref = json.loads((RUNS / ref_name / "summary.json").read_text())
        base = json.loads((RUNS / ("cA" if name.startswith("c") else "A") / "summary.json").read_text())
        sec = s["timing"]["seconds"]
        row = {"config": name, "description": desc, "status": s["status"],
               "unknowns": s["unknowns_total"], "steps": s["steps"], "rejected_steps": s["rejected_steps"],
               "newton_its": s["newton_its_total"], "newton_its_per_step": s["newton_its_per_step"],
               "jacobian_assemblies": s["jacobian_assemblies"],
               "lu_factorisations": s["timing"]["calls"]["lu_numeric"],
               "solve_wall_s": sec["snes_solve"], "run_wall_s": s["wall_s"],
               "speedup_vs_baseline": base["timing"]["seconds"]["snes_solve"] / sec["snes_solve"],
               "energy_final": s["energy_helfrich"],
               "energy_rel_diff_vs_ref": (s["energy_helfrich"] - ref["energy_helfrich"]) / ref["energy_helfrich"],
               "phi_maxdiff_vs_ref": float(np.max(np.abs(final_phi(name) - final_phi(ref_name)))),
               "energy_monotone": s["energy_monotone"],
               "error_estimate_total": s.get("error_estimate_total", ""),
               "final_snes_residual": s["final_snes_residual"]}
        row.update({f"{k}_s": sec[k] for k in TIMING_KEYS})
        rows.append(row)
    return rows


def plot(rows):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(13, 4.8))
    labels = [r["config"] for r in rows]
    bottom = np.zeros(len(rows))
    for k in TIMING_KEYS:
        v = np.array([r[f"{k}_s"] for r in rows])
        ax.bar(labels, v, bottom=bottom, label=k.replace("_", " "))
        bottom += v
    ax.set_ylabel("seconds in SNES (serial, t_end = 3e5)")
    ax.tick_params(axis="x", rotation=60)
    ax.set_title("where the solve time goes")
    ax.legend(fontsize=8)
    for r in rows:
        if r["config"].endswith("REF"):
            continue
        bx.scatter(r["solve_wall_s"], max(r["phi_maxdiff_vs_ref"], 1e-8), s=30,
                   marker="s" if r["config"].startswith("c") else "o")
        bx.annotate(r["config"], (r["solve_wall_s"], max(r["phi_maxdiff_vs_ref"], 1e-8)),
                    textcoords="offset points", xytext=(4, 4))
    bx.set_xscale("log")
    bx.set_yscale("log")
    bx.set_xlabel("seconds in SNES")
    bx.set_ylabel("max |phi - phi_ref| at t = 3e5")
    bx.set_title("cost vs accuracy (reference: BDF2, tol 1e-4, same mesh)")
    bx.grid(alpha=0.3, which="both")
    fig.tight_layout()
    fig.savefig(HERE / "step_cost.png", dpi=120)
    plt.close(fig)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--only", default="", help="comma-separated configurations to (re)run")
    ap.add_argument("--report", action="store_true", help="only collect existing runs")
    ap.add_argument("--skip-linear", action="store_true")
    a = study.arguments(ap)
    names = list(CONFIGS)
    todo = a.only.split(",") if a.only else names
    if not a.report:
        if not a.skip_linear and not a.only and not a.dry_run:
            subprocess.run([sys.executable, str(HERE / "linear_solvers.py")], check=True)
        # the configurations are timed side by side: each is run afresh
        study.run_all([plan(name, CONFIGS[name][1]) for name in todo], reuse=())
    done = [n for n in names if (RUNS / n / "summary.json").exists()]
    rows = collect(done)
    study.write_csv(HERE / "step_cost.csv", rows)
    (HERE / "step_cost.json").write_text(json.dumps({"scene": "tip-pearling " + " ".join(BASE),
                                                     "configs": {k: [v[0], v[1]] for k, v in CONFIGS.items()},
                                                     "rows": rows}, indent=2) + "\n")
    plot(rows)
    for r in rows:
        print(f"{r['config']:10s} solve {r['solve_wall_s']:7.1f} s  x{r['speedup_vs_baseline']:5.2f}  steps {r['steps']:3d}"
              f"  its/step {r['newton_its_per_step']:.2f}  LU {r['lu_factorisations']:3d}  "
              f"dphi {r['phi_maxdiff_vs_ref']:.2e}  dE {r['energy_rel_diff_vs_ref']:+.2e}")


if __name__ == "__main__":
    main()
