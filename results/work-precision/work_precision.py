"""Work-precision study: FEM backward Euler (fixed dt, adaptive) vs the paper's explicit scheme.

Reference problem (scene.toml here): a short closed tube, r0 = 5, tip at z = 20, in a 30 x 12
domain, eps = 1, C0 lambda = 0.68, to t = T = 100: the tip swells into the first pearl (the
energy falls by ~15 %, the profile moves by a few tenths of eps).  The reference solution is a
FEM run on a finer structured mesh with a small fixed dt; its own error is estimated from the
runs next to it (README).  Errors at t = T: L2 of phi on the reference mesh (the other
solution interpolated there), relative Helfrich energy error, max |r(z) - r_ref(z)| of the
phi = 0 profile (analysis.membrane_profile) over the stations z = 0.5 .. 29.5.

Methods are data (METHODS below).  A method whose scene keys do not exist in this checkout
(time.scheme = "bdf2", time.adaptive, time.tol from another branch) is skipped with a note, so
those points appear once the keys are merged.  Every run of one invocation is measured side by
side on the same machine; wall times are the time-stepping wall (FEM: history.csv wall of the
last row minus that of row 0, i.e. without mesh generation and form compilation; FD: the
explicit loop), the process wall is recorded too.

    .venv/bin/python results/work-precision/work_precision.py [--reuse] [--only NAME ...]

--reuse keeps finished FEM runs in runs/ (same scene and settings) instead of recomputing.
"""
import argparse
import csv
import json
import os
import pathlib
import time

import numpy as np

from dolfinx_pearl import analysis, compare, scenes, study
from dolfinx_pearl.fd_explicit import FDExplicit, bisect_dt_max

HERE = pathlib.Path(__file__).resolve().parent

SCENE = HERE / "scene.toml"
T_END = 100.0
RUNS = HERE / "runs"          # FEM run folders (HDF5: not committed)
STATIONS = np.arange(0.5, 29.5 + 1e-9, 0.25)

REFERENCE = dict(name="reference", h=0.125, dt=1.0)

# name, kind, grid of (h, dt) or h only, extra scene keys, keys that must exist in the schema
METHODS = [
    # backward Euler as it was measured: fresh LU every Newton iteration (the old default)
    dict(name="fem-be-fixed", kind="fem", h=[1.0, 0.5, 0.25], dt=[50.0, 20.0, 10.0, 5.0, 2.0, 1.0],
         sets={"time.scheme": "be", "time.adaptive": "fixed", "solver.jacobian_reuse": "never"}),
    dict(name="fem-be-adaptive", kind="fem", h=[1.0, 0.5, 0.25], dt=[None],
         sets={"time.scheme": "be", "time.adaptive": "newton", "solver.jacobian_reuse": "never",
               "time.dt": 0.1, "time.dt_min": 1e-6, "time.dt_max": 100.0}),
    # second-order: variable-step BDF2, fixed dt and with the error-controlled dt (the default)
    dict(name="fem-bdf2-fixed", kind="fem", h=[1.0, 0.5, 0.25], dt=[50.0, 20.0, 10.0, 5.0, 2.0, 1.0],
         sets={"time.scheme": "bdf2", "time.adaptive": "fixed"}, requires=["time.scheme"]),
    dict(name="fem-bdf2-adaptive", kind="fem", h=[1.0, 0.5, 0.25], dt=[None],
         sets={"time.scheme": "bdf2", "time.adaptive": "error", "time.tol": 1e-3, "time.dt": 0.1,
               "time.dt_max": 100.0},
         requires=["time.scheme", "time.adaptive", "time.tol"]),
    # the paper's scheme, at 0.95 x its stability limit measured by bisection on this problem
    dict(name="fd-explicit", kind="fd", h=[1.0, 0.5], dt_fraction=0.95),
]


def has_key(dotted):
    section, key = dotted.split(".")
    return key in scenes.PDE_SCHEMA.get(section, {})


def fem_tag(method, h, dt):
    return f"{method['name']}-h{h:g}" + (f"-dt{dt:g}" if dt else "")


def fem_plan(tag, h, dt, sets):
    """One FEM run through the CLI (fixed dt when dt is given)."""
    keys = {"mesh.h": h, "mesh.h_far": h, "time.t_end": T_END, "output.every": 10 ** 6,
            "output.progress": False}
    if dt is not None:
        keys.update({"time.dt": dt, "time.dt_min": dt, "time.dt_max": dt})
    keys.update(sets)
    return study.Run(tag, str(SCENE), keys, RUNS / tag)


def fem_record(out, wall_process):
    s = json.loads((out / "summary.json").read_text())
    rows = study.read_history(out)
    pts, cells, phi, t = compare.read_run_phi(out)
    return dict(status=s["status"], t=t, steps=s["steps"], newton_its=s["newton_its_total"],
                linear_its=int(sum(int(r["linear_its"]) for r in rows)),
                rejected=s["rejected_steps"], energy=s["energy_helfrich"],
                wall_steps_s=float(rows[-1]["wall_s"]) - float(rows[0]["wall_s"]),
                wall_process_s=wall_process, points=pts, cells=cells, phi=phi)


def fd_record(p, h, dt_fraction, log, reuse):
    """The explicit scheme at dt_fraction x its limit measured by bisection on this problem
    (cached in runs/fd-explicit-h<h>/ for --reuse)."""
    cache = RUNS / f"fd-explicit-h{h:g}"
    key = dict(h=h, t_end=T_END, dt_fraction=dt_fraction)
    if reuse and (cache / "record.json").exists():
        rec = json.loads((cache / "record.json").read_text())
        if rec.pop("key") == key:
            rec.update(np.load(cache / "state.npz"))
            return rec
    lo, hi, evals = bisect_dt_max(p, h, n_steps=3000, rtol=0.02)
    dt = dt_fraction * lo
    for attempt in range(3):
        sim = FDExplicit(p, h)
        t0 = time.perf_counter()
        res = sim.run(t_end=T_END, dt=dt, record_every=None, check_every=100)
        wall = time.perf_counter() - t0
        if res["status"] == "completed":
            break
        log(f"  fd h={h:g}: {res['message']}; retry at 0.8 x dt")
        dt *= 0.8
    rec = dict(status=res["status"], t=res["t"], steps=res["steps"], newton_its=0, linear_its=0,
               rejected=attempt, energy=res["history"][-1]["energy_helfrich"],
               wall_steps_s=wall, wall_process_s=wall, dt=dt, dt_max_measured=lo,
               dt_linear_bound=sim.linear_dt_bound(), step_s=res["step_s"])
    cache.mkdir(parents=True, exist_ok=True)
    (cache / "record.json").write_text(json.dumps(dict(rec, key=key)))
    arrays = dict(points=sim.points, cells=sim.cells(), phi=sim.phi.ravel().copy())
    np.savez(cache / "state.npz", **arrays)
    rec.update(arrays)
    return rec


def as_reference(rec):
    ref = dict(rec)
    ref["profile"] = analysis.membrane_profile(rec["points"], rec["phi"], z_bins=STATIONS,
                                               cells=rec["cells"])
    return ref


def errors(rec, ref):
    phi_on_ref = compare.interpolate(rec["points"], rec["cells"], rec["phi"], ref["points"])
    l2 = compare.l2_norm(ref["points"], ref["cells"], phi_on_ref - ref["phi"])
    prof = analysis.membrane_profile(rec["points"], rec["phi"], z_bins=STATIONS, cells=rec["cells"])
    return dict(err_l2=l2, err_energy=abs(rec["energy"] / ref["energy"] - 1.0),
                err_profile=float(np.max(np.abs(prof.r - ref["profile"].r))))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--reuse", action="store_true", help="keep finished FEM runs in runs/")
    ap.add_argument("--only", nargs="*", default=None, help="method names to run")
    a = study.arguments(ap)

    def log(msg):
        print(msg, flush=True)

    p = scenes.load(str(SCENE))
    methods = []
    for m in METHODS:
        if a.only is not None and m["name"] not in a.only:
            continue
        missing = [k for k in m.get("requires", []) if not has_key(k)]
        if missing:
            log(f"{m['name']}: skipped (scene keys {', '.join(missing)} not in this checkout)")
            continue
        methods.append(m)
    log(f"reference: FEM h={REFERENCE['h']} dt={REFERENCE['dt']} to T={T_END}")
    fem = study.run_all([fem_plan("reference", REFERENCE["h"], REFERENCE["dt"], METHODS[0]["sets"])] +
                        [fem_plan(fem_tag(m, h, dt), h, dt, m["sets"]) for m in methods if m["kind"] == "fem"
                         for h in m["h"] for dt in m["dt"]],
                        reuse=("completed",) if a.reuse else (), ok=(0, 1))
    fem = {d.run.name: d for d in fem}
    ref = as_reference(fem_record(fem["reference"].run.out, fem["reference"].wall_process_s))
    rows, records = [], {}
    for m in methods:
        for h in m["h"]:
            for dt in m.get("dt", [None]):
                if m["kind"] == "fem":
                    tag = fem_tag(m, h, dt)
                    rec = fem_record(fem[tag].run.out, fem[tag].wall_process_s)
                else:
                    tag = f"{m['name']}-h{h:g}"
                    rec = fd_record(p, h, m["dt_fraction"], log, a.reuse)
                    dt = rec["dt"]
                row = dict(method=m["name"], h=h, dt=dt if dt is not None else "",
                           status=rec["status"], t=rec["t"], steps=rec["steps"],
                           newton_its=rec["newton_its"], linear_its=rec["linear_its"],
                           rejected=rec["rejected"], energy=rec["energy"],
                           wall_steps_s=rec["wall_steps_s"], wall_process_s=rec["wall_process_s"],
                           dt_max_measured=rec.get("dt_max_measured", ""),
                           dt_linear_bound=rec.get("dt_linear_bound", ""),
                           step_s=rec.get("step_s", ""))
                row.update(errors(rec, ref) if abs(rec["t"] - T_END) < 1e-9 * T_END
                           else dict(err_l2="", err_energy="", err_profile=""))
                rows.append(row)
                records[(m["name"], h, dt)] = rec
                log(f"{tag}: {row['status']} steps={row['steps']} wall={row['wall_steps_s']:.2f}s "
                    f"E={row['energy']:.6g} errE={row['err_energy']} L2={row['err_l2']} "
                    f"dr={row['err_profile']}")
    # time error alone (self-convergence): each fixed-dt run against the smallest dt at its h
    for row in rows:
        row.update(terr_l2="", terr_energy="", terr_profile="")
        same = [k for k in records if k[0] == row["method"] and k[1] == row["h"]]
        if "fixed" not in row["method"] or len(same) < 2 or row["err_l2"] == "":
            continue
        finest = min(same, key=lambda k: k[2])
        if finest[2] != row["dt"] and records[finest]["t"] == records[(row["method"], row["h"], row["dt"])]["t"]:
            e = errors(records[(row["method"], row["h"], row["dt"])], as_reference(records[finest]))
            row.update({"t" + k: v for k, v in e.items()})
    # the reference itself, for the record
    rows.append(dict(method="reference", h=REFERENCE["h"], dt=REFERENCE["dt"], status=ref["status"],
                     t=ref["t"], steps=ref["steps"], newton_its=ref["newton_its"],
                     linear_its=ref["linear_its"], rejected=ref["rejected"], energy=ref["energy"],
                     wall_steps_s=ref["wall_steps_s"], wall_process_s=ref["wall_process_s"],
                     dt_max_measured="", dt_linear_bound="", step_s="",
                     err_l2=0.0, err_energy=0.0, err_profile=0.0,
                     terr_l2="", terr_energy="", terr_profile=""))
    path = HERE / "work_precision.csv"
    if a.only is not None and path.exists():      # add/replace the rows of the methods run now
        with open(path) as f:
            old = [r for r in csv.DictReader(f) if r["method"] not in a.only + ["reference"]]
        rows = old + rows
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[-1]))
        w.writeheader()
        w.writerows(rows)
    (HERE / "machine.json").write_text(json.dumps({"load_average_at_end": os.getloadavg(),
                                                   "cpus": os.cpu_count()}))
    log(f"wrote {path}")
    import report
    report.main()


if __name__ == "__main__":
    main()
