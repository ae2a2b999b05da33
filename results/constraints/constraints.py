"""The paper's scenes at fixed lambda (issue 13, section 3): constrained variants of onset (C0 lambda
0.48), tip-pearling (0.68) and inhomogeneous (1.1), and the phase diagram of the closed,
constrained tube.

Variants (``--set`` items on the shipped scenes, ``VARIANTS``):
  closed  boundary.base = closed (no flux: the volume is exact) + model.area_constraint = global
          (the area exact), C0 chosen so that C0 V/A of the initial shape is the target (below)
  local   the scene's own reservoir/open base + model.area_constraint = local (section 2)
closed onset and tip-pearling at the scenes' h = eps/2; local and closed inhomogeneous at h = eps
(mesh.h = 1; beside results/paper/<scene>@h1): ``VARIANT_SETS``.
A closed tube's lambda = V/A is its own (caps, diffuse profile, mesh), not the cylinder's r0/2 that
``"x/lambda"`` uses: "tuned" runs first measure V/A of the initial state (the same scene with
time.t_end = 0) and set model.c0 = target / (V/A); "untuned" keeps "x/lambda" (C0 r0/2 = x).
The phase diagram: one closed tube (tip-pearling's r0 = 13, 190 long) at C0 lambda = 0.48, 0.60,
0.68, 1.1 (and 0.8 for section 4: ``dynamic``), tuned, at h = eps (mesh.h = 1), and untuned beside
it at 0.68.

    ./run.sh py list >/dev/null && .venv/bin/python results/constraints/constraints.py \
        [variants|local|phase|dynamic|hconv|long|report ...] [--ranks N] [--dry-run]

Runs go to results/runs/constraints/ (not committed); finished runs are reused.  ``report``
(always done last) writes constraints.csv, phase.csv and the figures here from every finished run.
"""
import argparse
import csv
import json
import math
import pathlib

from dolfinx_pearl import energetics, study

HERE = pathlib.Path(__file__).resolve().parent
RUNS = HERE.parents[1] / "results" / "runs" / "constraints"
PAPER = HERE.parent / "paper"
TARGETS = {"onset": 0.48, "tip-pearling": 0.68, "inhomogeneous": 1.1}
VARIANTS = {"closed": {"boundary.base": "closed", "model.area_constraint": "global"},
            "local": {"model.area_constraint": "local"}}
# the closed tube runs long enough for its slowest shape change; the scene's own t_end otherwise
T_END = {"closed": 3.0e6}
PHASE_SCENE, PHASE_C0L, PHASE_H = "tip-pearling", (0.48, 0.60, 0.68, 1.1), 1.0
QUIET = {"output.progress": False}
RUN = True   # False: plan from finished calibrations only (the report runs nothing)
# the local runs and the closed inhomogeneous tube at h = eps (beside results/paper/<scene>@h1):
# the machine was shared 3-4 ways (load 8-11 on 2 cores)
VARIANT_SETS = {"local": {"mesh.h": 1.0}, ("closed", "inhomogeneous"): {"mesh.h": 1.0}}
DYNAMIC_C0L = (0.8,)   # section 4's equal-pearl case, same tube
# section 3's 0.60 continued: phase-0.6 was still relaxing at 3e6 (E/E(0) = 0.112); the same run
# (same calibration, same tube) to LONG_T_END, restarted with a later t_end if still falling
LONG_C0L, LONG_T_END = 0.60, 1.0e7
# section 4's pearl_size_ratio across h: the closed inhomogeneous tube (r0 = 10) at h = eps, eps/2
# and the same tube at half size (every length halved) at h = eps, eps/2, eps/4, each run to the
# time the r0 = 10, h = eps run was stopped at (its tip neck pinched at 1.1e5), scaled as r0^5
# (the clock of these tubes: results/eps-convergence)
HCONV, HCONV_T = ((10.0, 1.0), (10.0, 0.5), (5.0, 1.0), (5.0, 0.5), (5.0, 0.25)), 1.7e5
ENERGETICS_PDE = HERE.parent / "energetics-pde"


def calibrated_c0(name, scene, sets, target, ranks):
    """model.c0 such that C0 V/A of the initial state is ``target``: V/A from the same scene at
    t_end = 0 (the relaxed profile of history row 0)."""
    probe = study.Run(name + "-lambda", scene, {**sets, "time.t_end": 0.0, **QUIET},
                      RUNS / (name + "-lambda"), ranks=ranks)
    done = study.run_all([probe])[0] if RUN else study.finished(probe)
    return None if done is None else target / done.summary["paper_units"]["lambda"]


def variant_run(name, scene, variant, target, ranks, tuned=True, extra=None):
    sets = {**VARIANTS[variant], **(extra or {}), **QUIET}
    if variant in T_END and "time.t_end" not in sets:
        sets["time.t_end"] = T_END[variant]
    if tuned and variant == "closed":
        sets["model.c0"] = calibrated_c0(name, scene, sets, target, ranks)
        if sets["model.c0"] is None:
            return None
    else:
        sets["model.c0"] = f"{target:g}/lambda"
    return study.Run(name, scene, sets, RUNS / name, ranks=ranks)


def plan_variants(variant, ranks):
    return [variant_run(f"{scene}-{variant}", scene, variant, target, ranks,
                        extra={**VARIANT_SETS.get(variant, {}), **VARIANT_SETS.get((variant, scene), {})})
            for scene, target in TARGETS.items()]


def plan_phase(ranks, c0ls=PHASE_C0L):
    runs = []
    for c0l in c0ls:
        for tuned in (True, False) if c0l == 0.68 else (True,):
            name = f"phase-{c0l:g}" + ("" if tuned else "-untuned")
            runs.append(variant_run(name, PHASE_SCENE, "closed", c0l, ranks, tuned,
                                    {"mesh.h": PHASE_H}))
    return runs


def plan_long(ranks):
    return [variant_run(f"phase-{LONG_C0L:g}-long", PHASE_SCENE, "closed", LONG_C0L, ranks, True,
                        {"mesh.h": PHASE_H, "time.t_end": LONG_T_END})]


def plan_h_convergence(ranks):
    runs = []
    for r0, h in HCONV:
        s = r0 / 10.0
        geometry = {} if s == 1 else {"geometry.radius": r0, "geometry.length": 170 * s,
                                      "geometry.domain_length": 200 * s, "geometry.domain_radius": 40 * s}
        runs.append(variant_run(f"inhomogeneous-closed-r{r0:g}-h{h:g}", "inhomogeneous", "closed", 1.1, ranks,
                                extra={**geometry, "mesh.h": h, "time.t_end": HCONV_T * s ** 5}))
    return runs


def report_h_convergence(ranks):
    rows = [done_row(run, "closed", 1.1) for run in plan_h_convergence(ranks) if run]
    rows = [dict(r, energy_homogeneous_chain=homogeneous_chain_energy(RUNS / r["run"], r["c0"]))
            for r in rows if r]
    if rows:
        study.write_csv(ENERGETICS_PDE / "h_convergence.csv", rows)
        (ENERGETICS_PDE / "h_convergence.md").write_text(
            markdown(rows, [("E sharp homogeneous chain", "energy_homogeneous_chain", "{:.3f}")]))
    return rows


def scene_c0(parameters):
    """C0 in 1/length as the scene resolved it ("x/lambda": lambda = r0/2 for a tube)."""
    c0 = parameters["model"]["c0"]
    if isinstance(c0, str):
        return float(c0.split("/")[0]) / (parameters["geometry"]["radius"] / 2.0)
    return c0


def row(label, variant, target, summary, rows):
    """One table row: pearls, necks, radii, order, and how well C0 V/A and the area were held."""
    s = summary
    c0 = scene_c0(s["parameters"])
    c0l = [float(r["volume"]) / float(r["area"]) * c0 for r in rows]
    order = (s.get("pearl_order") or {}).get("appeared") or []
    e0, e1 = s.get("energy_helfrich_initial"), s.get("energy_helfrich")
    return dict(
        run=label, variant=variant, c0_lambda_target=target, c0=c0,
        c0_lambda_initial=c0l[0] if c0l else None, c0_lambda_final=c0l[-1] if c0l else None,
        c0_lambda_max_dev=max(abs(x - target) for x in c0l) if c0l else None,
        area_drift_max=max(abs(float(r["area_drift"])) for r in rows),
        volume_drift_max=max(abs(float(r["volume_drift"])) for r in rows),
        status=s["status"], t=s["t"], steps=s["steps"], energy_initial=e0, energy_final=e1,
        energy_ratio=e1 / e0 if e0 else None, n_pearls=s.get("n_pearls"),
        pearl_radii=" ".join(f"{r:.1f}" for _, r in s.get("pearls") or []),
        neck_radii=" ".join(f"{r:.2f}" for _, r in s.get("necks") or []),
        min_neck=s.get("min_neck_radius"), connected=s.get("connected"),
        pearl_size_ratio=s.get("pearl_size_ratio"), first_pearl_neck_ratio=s.get("first_pearl_neck_ratio"),
        tip_first=s.get("pearls_tip_first"),
        appeared=" ".join(f"{t:.3g}@{d:.0f}" for t, _, d in order),  # time @ distance from the tip
        tube_radius=s.get("tube_radius"), mesh_h=(s.get("parameters") or {}).get("mesh", {}).get("h", s.get("mesh_h")),
        ranks=s.get("ranks"), wall_s=s.get("wall_s"))


def present_row(scene, tag):
    """The shipped (unconstrained, reservoir/open) run from results/paper/<tag>/ (its summary
    subset has no parameters: C0 from the scene's nominal lambda = r0/2)."""
    s = json.loads((PAPER / tag / "summary.json").read_text())
    rows = study.read_history(PAPER / tag)
    r0 = {"onset": 15.0, "tip-pearling": 13.0, "inhomogeneous": 10.0}[scene]
    s = dict(s, parameters={"model": {"c0": f"{TARGETS[scene]}/lambda"}, "geometry": {"radius": r0},
                            "mesh": {"h": s.get("mesh_h")}})
    return row(f"{tag}-present", "present", TARGETS[scene], s, rows)


def done_row(run, variant, target):
    s = study.read_summary(run.out) if run else None
    if s is None or s["status"] == "running" or not (run.out / "history.csv").exists():
        return None
    return row(run.name, variant, target, s, study.read_history(run.out))


COLUMNS = [("run", "run", "{}"), ("h", "mesh_h", "{}"), ("status", "status", "{}"), ("t", "t", "{:.3g}"),
           ("𝖢₀V/A initial", "c0_lambda_initial", "{:.4f}"), ("final", "c0_lambda_final", "{:.4f}"),
           ("max abs(𝖢₀V/A − target)", "c0_lambda_max_dev", "{:.1e}"), ("max abs area drift", "area_drift_max", "{:.1e}"),
           ("E/E(0)", "energy_ratio", "{:.3f}"), ("pearls", "n_pearls", "{}"),
           ("pearl radii (tip first)", "pearl_radii", "{}"), ("neck radii", "neck_radii", "{}"),
           ("large/small", "pearl_size_ratio", "{:.2f}"), ("first pearl/neck", "first_pearl_neck_ratio", "{:.2f}"),
           ("appeared (t@distance from tip)", "appeared", "{}"), ("tip first", "tip_first", "{}"),
           ("wall s (ranks)", "wall_s", "{:.0f}")]


def markdown(rows, extra=()):
    """The rows as a markdown table (the README's numbers come from here)."""
    cols = COLUMNS + list(extra)
    out = ["| " + " | ".join(c[0] for c in cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        cells = []
        for _, key, spec in cols:
            v = r.get(key)
            cells.append("–" if v in (None, "") else spec.format(v) + (f" ({r['ranks']})" if key == "wall_s" else ""))
        out.append("| " + " | ".join(cells) + " |")
    return "\n".join(out) + "\n"


def homogeneous_chain_energy(out, c0):
    """Sharp Helfrich energy of equal spheres R = 3 lambda with the run's area and volume (a
    continuous count A / 4 pi R^2; the half tube z > 0, as the run's own energy): section 4's
    reference."""
    s = study.read_summary(out)
    R = 3.0 * s["volume_initial"] / s["area_initial"]
    return s["area_initial"] / (4 * math.pi * R ** 2) * energetics.helfrich_sphere_energy(R, c0)


def report(ranks):
    global RUN
    RUN, table = False, []
    for scene, target in TARGETS.items():
        table += [present_row(scene, scene), present_row(scene, scene + "@h1")]
        for variant in VARIANTS:
            run = dict(zip(TARGETS, plan_variants(variant, ranks)))[scene]
            table.append(done_row(run, variant, target))
    table = [r for r in table if r]
    study.write_csv(HERE / "constraints.csv", table)
    phase = [done_row(run, "closed" + ("" if "untuned" not in run.name else "-untuned"),
                      float(run.name.split("-")[1])) for run in plan_phase(ranks, PHASE_C0L + DYNAMIC_C0L) if run]
    phase = [dict(r, energy_homogeneous_chain=homogeneous_chain_energy(RUNS / r["run"], r["c0"]))
             for r in phase if r]
    md = "## The paper's scenes and their constrained variants\n\n" + markdown(table)
    if phase:
        study.write_csv(HERE / "phase.csv", phase)
        md += ("\n## The closed, constrained tube (r0 = 13, 190 long, h = eps)\n\n"
               + markdown(phase, [("E sharp homogeneous chain", "energy_homogeneous_chain", "{:.3f}")]))
    (HERE / "table.md").write_text(md)
    for r in table + phase:
        print({k: r[k] for k in ("run", "status", "c0_lambda_initial", "c0_lambda_max_dev", "area_drift_max",
                                 "n_pearls", "pearl_radii", "neck_radii", "energy_ratio", "appeared")})
    dirs = {r["run"]: (RUNS / r["run"]) if r["variant"] != "present"
            else HERE.parent / "runs" / "paper" / r["run"].removesuffix("-present") for r in table + phase}
    report_h_convergence(ranks)
    report_long(ranks)   # phase.csv keeps the continued 0.60 run's row
    figures("constraints.png", table, dirs)
    figures("phase.png", phase, dirs)


def report_long(ranks):
    """phase.csv's row of the continued 0.60 run (added or replaced; the other rows kept), read
    from its folder (whatever scene keys were added since it ran)."""
    name = f"phase-{LONG_C0L:g}-long"
    run = study.Run(name, PHASE_SCENE, {}, RUNS / name)
    r = done_row(run, "closed", LONG_C0L)
    if r is None or not (HERE / "phase.csv").exists():
        return None
    r["energy_homogeneous_chain"] = homogeneous_chain_energy(run.out, r["c0"])
    with open(HERE / "phase.csv") as f:
        rows = [x for x in csv.DictReader(f) if x["run"] != r["run"]]
    study.write_csv(HERE / "phase.csv", rows + [r], columns=list(rows[0]) if rows else None)
    figure_long(run.out, r)
    return r


def unduloid_period(neck, bulge):
    """Period of the Delaunay unduloid with these neck and bulge radii: the perimeter of the
    rolling ellipse with semi-axes (a + b)/2 and sqrt(a b) (its focus traces the meridian)."""
    from scipy.special import ellipe
    A, B = 0.5 * (neck + bulge), math.sqrt(neck * bulge)
    return 4.0 * A * ellipe(1.0 - (B / A) ** 2)


def figure_long(run_dir, r):
    """The continued 0.60 run: its final membrane, and E/E(0) against t."""
    import shutil
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection
    h = study.read_history(run_dir)
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 5.5))
    ax1.add_collection(LineCollection(final_segments(run_dir), colors="k", linewidths=0.8))
    ax1.set_aspect("equal")
    ax1.set_xlim(0, 200)
    ax1.set_ylim(-26, 26)
    ax1.set_xlabel("z")
    ax1.set_title(f"{r['run']}: t = {r['t']:.3g}, C0 V/A {r['c0_lambda_final']:.3f}, E/E0 {r['energy_ratio']:.3f}; "
                  f"bulges {r['pearl_radii']}, necks {r['neck_radii']}", fontsize=8, loc="left")
    e0 = float(h[0]["energy_helfrich"])
    ax2.loglog([float(x["t"]) for x in h[1:]], [float(x["energy_helfrich"]) / e0 for x in h[1:]], "k-")
    ax2.axhline(0.05, color="r", ls=":", lw=0.8, label="5 % of E(0)")
    ax2.axvline(3e6, color="0.5", ls="--", lw=0.8, label="t = 3e6 (phase-0.6)")
    ax2.set_xlabel("t")
    ax2.set_ylabel("E / E(0)")
    ax2.legend(fontsize=8)
    ax2.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(HERE / f"{r['run']}.png", dpi=110)
    plt.close(fig)
    if (run_dir / "strip.png").exists():
        shutil.copy(run_dir / "strip.png", HERE / f"{r['run']}-strip.png")


def final_segments(run_dir):
    """The phi = 0 contour (mirrored) of the last stored step of a run."""
    from dolfinx_pearl import analysis, runio
    frame = list(runio.RunOutput(run_dir).frames("phi"))[-1]
    return analysis.membrane_profile(frame.points, frame.values, cells=frame.cells).mirrored_segments()


def figures(name, rows, dirs):
    """The final membrane of each run, one panel per run (``dirs``: run -> folder with fields.h5;
    the present runs' XDMF is in results/runs/paper/); and each run's strip.png copied."""
    import shutil
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection
    rows = [r for r in rows if (dirs[r["run"]] / "fields.h5").exists()]
    if not rows:
        return
    fig, axes = plt.subplots(len(rows), 1, figsize=(8, 2.1 * len(rows)), sharex=True, squeeze=False)
    for ax, r in zip(axes[:, 0], rows):
        ax.add_collection(LineCollection(final_segments(dirs[r["run"]]), colors="k", linewidths=0.8))
        ax.set_aspect("equal")
        ax.set_ylim(-26, 26)
        ax.set_xlim(0, 200)
        ax.set_yticks([])
        ax.set_title(f"{r['run']}: t = {r['t']:.3g}, C0 V/A {r['c0_lambda_final']:.3f}, "
                     f"E/E0 {r['energy_ratio']:.3f}, {r['n_pearls']} pearls", fontsize=7, loc="left")
        if (dirs[r["run"]] / "strip.png").exists() and dirs[r["run"]].parent == RUNS:
            shutil.copy(dirs[r["run"]] / "strip.png", HERE / f"{r['run']}-strip.png")
    axes[-1, 0].set_xlabel("z")
    fig.tight_layout()
    fig.savefig(HERE / name, dpi=110)
    plt.close(fig)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("parts", nargs="*", metavar="PART",
                    help="variants, local, phase, dynamic, hconv, long, report (default: the first three)")
    ap.add_argument("--ranks", type=int, default=1)
    ap.add_argument("--only", nargs="+", default=None, metavar="RUN",
                    help="run only these (e.g. inhomogeneous-closed phase-1.1); the report covers all")
    a = study.arguments(ap)
    a.parts = a.parts or ["variants", "local", "phase"]
    if set(a.parts) - {"variants", "local", "phase", "dynamic", "hconv", "long", "report"}:
        ap.error(f"unknown part in {a.parts}")
    plans = {"variants": lambda: plan_variants("closed", a.ranks),
             "local": lambda: plan_variants("local", a.ranks), "phase": lambda: plan_phase(a.ranks),
             "dynamic": lambda: plan_phase(a.ranks, DYNAMIC_C0L), "hconv": lambda: plan_h_convergence(a.ranks),
             "long": lambda: plan_long(a.ranks)}
    if a.dry_run:  # tuned runs are planned from finished calibrations only (no run starts)
        global RUN
        RUN = False
        study.run_all([r for part in a.parts if part in plans for r in plans[part]() if r])
    for part in a.parts:
        if part in plans:
            # one run at a time, each planned after the last (a calibration runs before its run)
            for run in plans[part]():
                if a.only is None or run.name in a.only:
                    study.run_all([run], ok=None)
    if a.parts == ["hconv"]:   # its own table only (the full report reads every other run too)
        report_h_convergence(a.ranks)
    elif a.parts == ["long"]:
        report_long(a.ranks)
    else:
        report(a.ranks)


if __name__ == "__main__":
    main()
