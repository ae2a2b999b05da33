"""Stability matrix (issue 4): run each case of CASES and tabulate how the solver holds up.

Every case is the base scene (scene.toml here: r0 = 5 closed tube, tip at z = 20, 30 x 12
domain, eps = 1, h = 0.5, C0 lambda = 0.68) plus a few scene keys, run serially through the
CLI, one case at a time.  Per case (stability.csv, one row each):

* status           completed / failed (SNES failure at dt_min: the stepper's clean stop)
* energy_monotone  every accepted step has E_{k+1} <= E_k (1e-9 relative slack);
                   max_energy_rise is the largest relative rise (E_{k+1} - E_k) / |E_k|
* phi_overshoot    max over every stored step of max|phi| - 1 (fields.h5; < 0: no overshoot)
* max |volume_drift|, max |area_drift| over the history
* failures         rejected steps (SNES diverged or non-finite state); recoveries: those
                   followed by an accepted step; the rest ended the run
* dt_min_reached   smallest accepted dt; dt_min_tried: smallest dt attempted (rejections too)
* wall_s           the run's own wall time (summary.json); wall_process_s with start-up
* nan_written      any non-finite number in history.csv, summary.json or fields.h5
* tubes: n_pearls, min_neck_radius and connected at the end (analysis.py)

Fixed-dt cases set time.dt = dt_min = dt_max (a rejection then halves dt below dt_min and the
run stops with status failed).  The time scheme is a column: a case whose keys do not exist
in this checkout (time.scheme from the steppers branch) is listed as skipped.

    .venv/bin/python results/stability/stability.py [--reuse] [--only NAME ...] [--group G ...]
"""
import argparse
import csv
import json
import math
import pathlib
import re

import numpy as np

from dolfinx_pearl import scenes, study

HERE = pathlib.Path(__file__).resolve().parent

SCENE = HERE / "scene.toml"
RUNS = HERE / "runs"   # run folders (HDF5: not committed)


def has_key(dotted):
    section, key = dotted.split(".")
    return key in scenes.PDE_SCHEMA.get(section, {})


# -- the cases (data) -----------------------------------------------------------------------
SCHEMES = ["be", "bdf2"]
FIXED_DTS = [1e-3, 1e-2, 1e-1, 1.0, 1e1, 1e2, 3e2, 5e2, 1e3, 1e4, 1e5]   # eight decades (+ 3e2, 5e2: the BE limit)
FIXED_STEPS = 10                                                 # t_end = 10 dt
THIN = {"geometry.radius": 3.0, "geometry.domain_radius": 8.0}   # r0 = 3 eps


def _cases():
    cases = []
    for scheme in SCHEMES:
        for dt in FIXED_DTS:
            cases.append(dict(name=f"dt-{dt:.0e}-{scheme}", group="fixed dt", scheme=scheme,
                              fixed_dt=dt, sets={"time.t_end": FIXED_STEPS * dt}))
    # the same fixed dts at h = eps (there BE takes dt = 1e5)
    for scheme in SCHEMES:
        for dt in [1e3, 1e4, 1e5]:
            cases.append(dict(name=f"dt-{dt:.0e}-{scheme}-h1", group="fixed dt, h = eps",
                              scheme=scheme, fixed_dt=dt,
                              sets={"time.t_end": FIXED_STEPS * dt, "mesh.h": 1.0,
                                    "mesh.h_far": 1.0}))
    for c0l in [-0.5, 0.0, 0.48, 0.68, 1.1, 2.0, 2.5, 4.0]:
        cases.append(dict(name=f"c0-{c0l:g}", group="C0 lambda",
                          sets={"model.c0": f"{c0l:g}/lambda"}))
    # C0 lambda = 4 is eps C0 = 1.6 on r0 = 5 (it dissolves the membrane); on r0 = 10 it is 0.8
    cases.append(dict(name="c0-4-r0-10", group="C0 lambda",
                      sets={"model.c0": "4/lambda", "geometry.radius": 10.0,
                            "geometry.domain_radius": 16.0}))
    for ratio, h in [(0.5, 2.0), (1, 1.0), (2, 0.5)]:
        cases.append(dict(name=f"eps-h-{ratio:g}", group="eps/h",
                          sets={"mesh.h": h, "mesh.h_far": h}))
    cases += [
        dict(name="thin-r0-3eps", group="geometry", sets=dict(THIN)),
        dict(name="long-L-42r0", group="geometry",
             sets=dict(THIN, **{"geometry.length": 126.0, "geometry.domain_length": 136.0})),
        dict(name="area-none", group="area constraint", sets={"model.area_constraint": "none"}),
        dict(name="area-global", group="area constraint",
             sets={"model.area_constraint": "global"}),
        dict(name="area-local", group="area constraint", sets={"model.area_constraint": "local"}),
        dict(name="noise-0.3x16", group="strong noise",
             sets={"initial.perturbation": 0.3, "initial.modes": 16, "initial.seed": 3}),
        dict(name="noise-0.5x32", group="strong noise",
             sets={"initial.perturbation": 0.5, "initial.modes": 32, "initial.seed": 4}),
        # a tube seeded right at pinch-off: a neck of 0.24 r0 = 1.2 eps at z = 10.8
        dict(name="pinch-seeded-0.8", group="pinch-off",
             sets={"initial.perturbation": 0.8, "initial.modes": 4, "initial.seed": 4}),
        # a neck of 0.33 r0 = 1.7 eps
        dict(name="pinch-seeded-0.7", group="pinch-off",
             sets={"initial.perturbation": 0.7, "initial.modes": 4, "initial.seed": 4}),
        # a high-C0 tube with a reservoir that pinches near the base
        dict(name="pinch-reservoir-c0-1.1", group="pinch-off",
             sets={"geometry.radius": 10.0, "geometry.length": 100.0,
                   "geometry.domain_length": 120.0, "geometry.domain_radius": 25.0,
                   "mesh.h": 1.0, "mesh.h_far": 1.0, "model.c0": "1.1/lambda",
                   "boundary.base": "reservoir", "time.t_end": 6e4}),
    ]
    return cases


CASES = _cases()


def scheme_keys(case):
    """Scene keys for the case's time scheme and dt control, or None if this checkout lacks them."""
    keys = {}
    scheme = case.get("scheme", "be")
    if has_key("time.scheme"):
        keys["time.scheme"] = scheme
    elif scheme != "be":
        return None
    dt = case.get("fixed_dt")
    if dt is not None:
        keys.update({"time.dt": dt, "time.dt_min": dt, "time.dt_max": dt})
        if has_key("time.adaptive"):
            keys["time.adaptive"] = "fixed"
    elif has_key("time.adaptive"):
        keys["time.adaptive"] = "newton"   # the dt control main has had all along
    if has_key("time.energy_guard"):
        keys["time.energy_guard"] = False  # measure the scheme, not the guard that rejects rises
    return keys


# -- one run ---------------------------------------------------------------------------------
def plan(case):
    keys = {"output.every": 1, "output.progress": True}
    keys.update(case["sets"])
    keys.update(scheme_keys(case))
    return study.Run(case["name"], str(SCENE), keys, RUNS / case["name"])


def process(done):
    """How the case's process ended (record's input), rejected dts from its progress lines."""
    return dict(returncode=done.returncode, wall_process_s=done.wall_process_s,
                stdout_tail=done.stdout[-4000:], stderr_tail=done.stderr[-4000:],
                dt_rejected=[float(m) for m in re.findall(r"rejected at dt=([0-9.eE+-]+)", done.stdout)])


def _finite_history(out):
    """The run's history.csv rows and the number of non-finite numbers in them."""
    rows = study.read_history(out)
    bad = 0
    for r in rows:
        for v in r.values():
            try:
                bad += not math.isfinite(float(v))
            except (TypeError, ValueError):
                pass  # empty / text columns
    return rows, bad


def fields_stats(out):
    """(max over stored steps of max|phi| - 1, number of non-finite values stored), through
    runio (every field, every step, each on its own mesh)."""
    from dolfinx_pearl import runio
    if not (out / runio.H5_NAME).exists():
        return None, 0
    overshoot, bad, meshes = -math.inf, 0, set()
    output = runio.RunOutput(out)
    for name in output.fields:
        for frame in output.frames(name):
            if frame.step.geometry not in meshes:
                meshes.add(frame.step.geometry)
                bad += int(np.count_nonzero(~np.isfinite(frame.points)))
            bad += int(np.count_nonzero(~np.isfinite(frame.values)))
            if name == "phi":
                overshoot = max(overshoot, float(np.max(np.abs(frame.values))) - 1.0)
    return overshoot, bad


def record(case, out, proc):
    row = dict(name=case["name"], group=case["group"], scheme=case.get("scheme", "be"),
               dt_fixed=case.get("fixed_dt", ""), keys=" ".join(
                   f"{k}={v}" for k, v in case["sets"].items()))
    if proc["returncode"] == 2:
        # bad input: the CLI's one-line refusal, nothing run
        err = (proc["stderr_tail"].strip().splitlines() or ["?"])[-1]
        return dict(row, status="refused", message=err.replace("dolfinx_pearl: error: ", ""),
                    nan_written=False)
    if proc["returncode"] not in (0, 1):
        # not a clean stop: an exception, bad input or a crash (this is a bug to diagnose)
        err = (proc["stderr_tail"].strip().splitlines() or ["?"])[-1]
        return dict(row, status=f"crashed (exit {proc['returncode']}): {err}", nan_written="")
    s = json.loads((out / "summary.json").read_text())
    rows, bad_history = _finite_history(out)
    overshoot, bad_fields = fields_stats(out)
    bad_summary = sum(tok in (out / "summary.json").read_text()
                      for tok in ("NaN", "Infinity"))
    energies = [float(r["energy_helfrich"]) for r in rows]
    rises = [(b - a) / max(abs(a), 1e-300) for a, b in zip(energies, energies[1:])]
    dts = [float(r["dt"]) for r in rows[1:]]
    failures = int(s.get("rejected_steps", 0))
    recoveries = int(rows[-1]["rejected_steps"]) if len(rows) > 1 else 0
    t_end = s["parameters"]["time"]["t_end"]
    row.update(
        status=s["status"], t_reached=s["t"], t_end=t_end, steps=s["steps"],
        energy_initial=energies[0] if energies else "", energy_final=energies[-1] if energies else "",
        energy_monotone=bool(all(r <= 1e-9 for r in rises)),
        max_energy_rise=max([0.0] + rises),
        phi_overshoot=overshoot if overshoot is not None else "",
        max_volume_drift=max([abs(float(r["volume_drift"])) for r in rows] or [0.0]),
        max_area_drift=max([abs(float(r["area_drift"])) for r in rows] or [0.0]),
        failures=failures, recoveries=recoveries,
        dt_min_reached=min(dts) if dts else "",
        dt_min_tried=min(dts + proc["dt_rejected"]) if dts or proc["dt_rejected"] else "",
        newton_its=s.get("newton_its_total", ""),
        wall_s=s["wall_s"], wall_process_s=proc["wall_process_s"],
        nan_written=bool(bad_history or bad_fields or bad_summary),
        n_pearls=rows[-1].get("n_pearls", "") if rows else "",
        min_neck_radius=s.get("min_neck_radius", ""), connected=s.get("connected", ""),
        message=s.get("message", ""),
    )
    return row


COLUMNS = ["name", "group", "scheme", "dt_fixed", "status", "t_reached", "t_end", "steps",
           "energy_monotone", "max_energy_rise", "energy_initial", "energy_final",
           "phi_overshoot", "max_volume_drift", "max_area_drift", "failures", "recoveries",
           "dt_min_reached", "dt_min_tried", "newton_its", "wall_s", "wall_process_s",
           "nan_written", "n_pearls", "min_neck_radius", "connected", "message", "keys"]


def fmt(v):
    if isinstance(v, float):
        return f"{v:.4g}"
    return "" if v is None else str(v)


def write_outputs(rows, tag=""):
    with open(HERE / f"stability{tag}.csv", "w", newline="") as f:
        w = csv.DictWriter(f, COLUMNS, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: fmt(r.get(k, "")) for k in COLUMNS})
    (HERE / f"stability{tag}.json").write_text(json.dumps(rows, indent=1, default=str))
    md = ["| case | scheme | status | t reached | E monotone (max rise) | max\\|phi\\|-1 | "
          "max\\|dV/V\\| | max\\|dA/A\\| | failures/recovered | smallest dt (tried) | wall s | NaN |",
          "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if r["status"].startswith(("skipped", "crashed", "refused")):
            md.append(f"| {r['name']} | {r['scheme']} | {r['status']} | {r.get('message', '')} |"
                      + " |" * 8)
            continue
        md.append(f"| {r['name']} | {r['scheme']} | {r['status']} | {fmt(r['t_reached'])} | "
                  f"{'yes' if r['energy_monotone'] else 'no'} ({fmt(r['max_energy_rise'])}) | "
                  f"{fmt(r['phi_overshoot'])} | {fmt(r['max_volume_drift'])} | "
                  f"{fmt(r['max_area_drift'])} | {r['failures']}/{r['recoveries']} | "
                  f"{fmt(r['dt_min_reached'])} ({fmt(r['dt_min_tried'])}) | {fmt(r['wall_s'])} | "
                  f"{'YES' if r['nan_written'] else 'no'} |")
    (HERE / f"stability{tag}.md").write_text("\n".join(md) + "\n")
    plot(rows, tag)


def plot(rows, tag=""):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    ran = [r for r in rows if not r["status"].startswith(("skipped", "crashed", "refused"))]
    # 1) the matrix: one row per case, a cell per check: green fine, amber expected or
    #    recovered (reservoir volume exchange, local-multiplier energy, rejected-and-retried
    #    steps), red not
    def grade(ok, amber=False):
        return 1.0 if ok else (0.5 if amber else 0.0)
    reservoir = lambda r: "reservoir" in r["keys"]  # noqa: E731
    checks = [("completed", lambda r: grade(r["status"] == "completed")),
              ("E monotone", lambda r: grade(r["energy_monotone"], "local" in r["keys"])),
              ("|phi| <= 1.05", lambda r: grade(r["phi_overshoot"] == ""
                                                 or r["phi_overshoot"] <= 0.05)),
              ("|dV/V| < 1e-8", lambda r: grade(r["max_volume_drift"] < 1e-8, reservoir(r))),
              ("|dA/A| < 5%", lambda r: grade(r["max_area_drift"] < 0.05,
                                             "global" not in r["keys"])),
              ("no rejection", lambda r: grade(r["failures"] == 0,
                                               r["failures"] == r["recoveries"])),
              ("no NaN", lambda r: grade(not r["nan_written"]))]
    grid = np.array([[ok(r) for _, ok in checks] for r in ran])
    fig, ax = plt.subplots(figsize=(8, 0.28 * len(ran) + 1.5))
    ax.imshow(grid, cmap="RdYlGn", vmin=-0.3, vmax=1.3, aspect="auto")
    ax.set_xticks(range(len(checks)), [c for c, _ in checks], rotation=20, ha="right")
    ax.set_yticks(range(len(ran)), [f"{r['name']} ({r['group']})" for r in ran], fontsize=7)
    for i, r in enumerate(ran):
        for j, txt in enumerate([r["status"], fmt(r["max_energy_rise"]), fmt(r["phi_overshoot"]),
                                 fmt(r["max_volume_drift"]), fmt(r["max_area_drift"]),
                                 f"{r['failures']}/{r['recoveries']}",
                                 "NaN" if r["nan_written"] else ""]):
            ax.text(j, i, txt, ha="center", va="center", fontsize=6)
    ax.set_title("stability matrix (cell text: status, max energy rise, max|phi|-1, "
                 "max|dV/V|, max|dA/A|, rejected/recovered)", fontsize=7)
    fig.tight_layout()
    fig.savefig(HERE / f"stability{tag}.png", dpi=130)
    plt.close(fig)
    # 2) fixed dt: energy after each of the 10 steps, per dt and scheme
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for r in ran:
        if not r["group"].startswith("fixed dt"):
            continue
        h = study.read_history(RUNS / r["name"])
        t = [float(x["t"]) for x in h]
        e = [float(x["energy_helfrich"]) for x in h]
        t[0] = r["dt_fixed"] * 0.3  # row 0 (t = 0) shown left of the first step
        ax.semilogx(t, e, "o-" if r["scheme"] == "be" else "s--", ms=3,
                    label=f"dt={r['dt_fixed']:.0e} {r['scheme']}{' h=1' if 'h1' in r['name'] else ''}"
                          + ("" if r["status"] == "completed" else f" ({r['status']})"))
    # the adaptive runs of the same tube (h = eps/2: c0-0.68, h = eps: eps-h-1) for reference
    for name, style in [("c0-0.68", "k-"), ("eps-h-1", "k:")]:
        if (RUNS / name / "history.csv").exists() and any(r["name"] == name for r in ran):
            h = study.read_history(RUNS / name)[1:]
            ax.semilogx([float(x["t"]) for x in h], [float(x["energy_helfrich"]) for x in h],
                        style, lw=1.5, label=f"adaptive ({name})")
    ax.set_xlabel("t (first point: t = 0)")
    ax.set_ylabel("Helfrich energy")
    ax.set_title(f"fixed dt, {FIXED_STEPS} steps each, dt = 1e-3 ... 1e5")
    ax.legend(fontsize=6, ncol=2)
    fig.tight_layout()
    fig.savefig(HERE / f"fixed_dt_energy{tag}.png", dpi=130)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--reuse", action="store_true", help="keep finished runs with the same keys")
    ap.add_argument("--only", nargs="*", help="case names to (re)run; others are reused")
    ap.add_argument("--list", action="store_true", help="print the case names and exit")
    ap.add_argument("--groups", nargs="*", help="only the cases whose group starts with one of these")
    ap.add_argument("--tag", default="", help="suffix of the output files (stability<tag>.csv ...)")
    a = study.arguments(ap, argv)
    if a.list:
        for c in CASES:
            print(c["name"], c["group"], c["sets"])
        return
    cases = [c for c in CASES if not a.groups or any(c["group"].startswith(g) for g in a.groups)]
    runnable = [plan(c) for c in cases if scheme_keys(c) is not None]

    def reuse(run):  # failed runs are results too; refused ones (nothing written) run again
        return ("completed", "failed") if a.reuse or (a.only is not None and run.name not in a.only) else ()
    done = {d.run.name: d for d in study.run_all(runnable, reuse=reuse, ok=None)}
    rows = []
    for case in cases:
        if scheme_keys(case) is None:
            rows.append(dict(name=case["name"], group=case["group"], scheme=case["scheme"],
                             dt_fixed=case.get("fixed_dt", ""),
                             status="skipped: time.scheme not in this checkout"))
            continue
        row = record(case, RUNS / case["name"], process(done[case["name"]]))
        rows.append(row)
        print(f"{row['name']:26s} {row['status']:10s} t={fmt(row.get('t_reached'))} "
              f"Emono={row.get('energy_monotone')} over={fmt(row.get('phi_overshoot'))} "
              f"fail={row.get('failures')}/{row.get('recoveries')} "
              f"dtmin={fmt(row.get('dt_min_tried'))} wall={fmt(row.get('wall_s'))} "
              f"nan={row.get('nan_written')}", flush=True)
    write_outputs(rows, a.tag)


if __name__ == "__main__":
    main()
