"""The 3D main job (issue 15 section 2): the shipped scene tip-pearling-3d (quarter domain,
h = eps, gmres-amg) under mpirun -n 2 for a wall budget, against the axisymmetric run of the
same geometry, and the projection of the 3D run's wall time to t = 3e6.

* 3d: ``mpirun -n 2 ... run tip-pearling-3d``, stopped after ``--minutes`` by SIGTERM to its
  ranks (status interrupted at a step boundary, with a checkpoint: ``run --restart`` continues).
* axi: the same scene with geometry.coordinates = "axisymmetric" and MUMPS LU (serial), to
  t = 3e6: its dt path and Newton counts carry the projection.
* axi-at: the same to the 3D run's last t: the pearls at the same time.

Writes tip3d.csv (one row per 3D step: dt, Newton and Krylov iterations, wall, pearls, and the
axisymmetric run's energy and pearls at the same t), tip3d.json (unknowns, timing split, pearls
of both, the projection), tip3d.png.  Run folders under runs/ (not committed).
Usage: python tip3d.py [--minutes 35] [--dry-run]
"""
import json
import pathlib

import numpy as np

from dolfinx_pearl import study

HERE = pathlib.Path(__file__).resolve().parent
RUNS = HERE / "runs"
SCENE = "tip-pearling-3d"
T_TARGET, WALL_TARGET_S = 3.0e6, 3600.0
AXI = {"geometry.coordinates": "axisymmetric", "solver.linear": "lu"}
TAIL = 5  # the cost per step / per Newton iteration of the projection: the 3D run's last steps


def history(out):
    return [{k: float(v) if v not in ("", None) else np.nan for k, v in r.items()}
            for r in study.read_history(out)]


def at_time(rows, t, key):
    """rows' key at time t: linear in t between the rows around it."""
    ts = np.array([r["t"] for r in rows])
    return float(np.interp(t, ts, [r[key] for r in rows]))


def pearls_at(rows, t):
    """The pearl count of the last row at or before t."""
    return int(max((r for r in rows if r["t"] <= t * (1 + 1e-12)), key=lambda r: r["t"])["n_pearls"])


def step_rows(rows3, rows_axi):
    out = []
    for prev, r in zip(rows3, rows3[1:]):
        wall = r["wall_s"] - prev["wall_s"]
        out.append(dict(step=int(r["step"]), t=r["t"], dt=r["dt"], newton_its=int(r["newton_its"]),
                        krylov_its=int(r["linear_its"]),
                        krylov_per_newton=round(r["linear_its"] / max(r["newton_its"], 1), 2),
                        wall_s=round(wall, 2), s_per_newton=round(wall / max(r["newton_its"], 1), 2),
                        rejected_so_far=int(r["rejected_steps"]), energy_3d=r["energy_helfrich"],
                        energy_axi=at_time(rows_axi, r["t"], "energy_helfrich"),
                        n_pearls_3d=int(r["n_pearls"]), n_pearls_axi=pearls_at(rows_axi, r["t"]),
                        min_neck_3d=r["min_neck"], min_neck_axi=at_time(rows_axi, r["t"], "min_neck"),
                        azimuthal_spread=r["azimuthal_spread"]))
    return out


def tail_cost_and_rest(steps, t3, rows_axi):
    """(wall per step, wall per Newton iteration) of the 3D run's last TAIL steps, and the
    axisymmetric run's steps after t3 with their Newton iterations."""
    tail = steps[-TAIL:]
    per_step = float(np.mean([r["wall_s"] for r in tail]))
    per_newton = sum(r["wall_s"] for r in tail) / sum(r["newton_its"] for r in tail)
    rest = [r for r in rows_axi[1:] if r["t"] > t3 * (1 + 1e-12)]
    return per_step, per_newton, rest, int(sum(r["newton_its"] for r in rest))


def projection(steps, s3, rows_axi):
    """Wall time to T_TARGET: what the 3D run took, plus the axisymmetric run's remaining
    steps (Newton iterations) at the 3D run's cost of its last TAIL steps.  Both are lower
    bounds where the cost per step grows with dt (the Krylov counts do)."""
    tail = steps[-TAIL:]
    t3 = s3["t"]
    per_step, per_newton, rest, rest_its = tail_cost_and_rest(steps, t3, rows_axi)
    wall = s3["wall_s"]
    by_steps, by_its = wall + len(rest) * per_step, wall + rest_its * per_newton
    return dict(t_reached=t3, wall_s=round(wall, 1), steps=s3["steps"],
                tail_s_per_step=round(per_step, 2), tail_s_per_newton=round(per_newton, 2),
                tail_dt=[r["dt"] for r in tail], axi_steps_after=len(rest), axi_newton_its_after=rest_its,
                axi_steps_total=len(rows_axi) - 1,
                projected_wall_s_by_steps=round(by_steps), projected_wall_s_by_newton=round(by_its),
                target_wall_s=WALL_TARGET_S, over_target_by=round(max(by_steps, by_its) / WALL_TARGET_S, 2))


def plot(steps, rows_axi, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4))
    dt = [r["dt"] for r in steps]
    a.loglog(dt, [r["wall_s"] for r in steps], "o-", label="wall s per step")
    a.loglog(dt, [r["krylov_per_newton"] for r in steps], "s-", label="Krylov its per Newton it")
    a.loglog(dt, [r["newton_its"] for r in steps], "^-", label="Newton its per step")
    a.set_xlabel("dt")
    a.set_title("3D quarter, gmres-amg, mpirun -n 2")
    a.legend()
    t = [r["t"] for r in steps]
    b.semilogx(t, [r["min_neck_3d"] for r in steps], "o-", label="3D: smallest neck radius")
    b.semilogx([r["t"] for r in rows_axi[1:]], [r["min_neck"] for r in rows_axi[1:]], "-",
               label="axisymmetric (LU)")
    b.set_xlabel("t")
    b.set_ylabel("min neck r")
    b.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main():
    import argparse
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=35.0, help="wall budget of the 3D run")
    args = study.arguments(parser)
    run3 = study.Run("3d", SCENE, {}, RUNS / "tip3d-3d", ranks=2)
    axi = study.Run("axi", SCENE, AXI, RUNS / "tip3d-axi")
    if study.DRY_RUN:
        study.run_all([run3, axi])
    done3 = (study.finished(run3, ("completed", "interrupted"))
             or study.execute(run3, ok=(0, 1), stop_after_s=60.0 * args.minutes))
    s3 = done3.summary
    if s3 is None or s3["status"] not in ("completed", "interrupted") or s3.get("steps", 0) < TAIL + 1:
        raise SystemExit(f"tip3d: the 3D run ended {s3 and s3.get('status')}: {s3 and s3.get('message')}")
    at = study.Run("axi-at", SCENE, {**AXI, "time.t_end": s3["t"]}, RUNS / "tip3d-axi-at")
    d_axi, d_at = study.run_all([axi, at])
    rows3, rows_axi = history(run3.out), history(axi.out)
    steps = step_rows(rows3, rows_axi)
    study.write_csv(HERE / "tip3d.csv", steps)
    s_at = d_at.summary
    report = dict(
        unknowns_3d=s3["unknowns_total"], unknowns_axi=d_axi.summary["unknowns_total"],
        status_3d=s3["status"], message_3d=s3.get("message"), wall_process_3d_s=done3.wall_process_s,
        peak_memory_mb_3d=s3["peak_memory_mb"], timing_3d=s3["timing"]["seconds"],
        newton_its_3d=int(sum(r["newton_its"] for r in steps)),
        krylov_its_3d=int(sum(r["krylov_its"] for r in steps)), rejected_3d=s3["rejected_steps"],
        pearls_3d=s3.get("pearls"), necks_3d=s3.get("necks"), appeared_3d=s3.get("pearl_order"),
        pearls_axi_same_t=s_at.get("pearls"), necks_axi_same_t=s_at.get("necks"),
        appeared_axi_same_t=s_at.get("pearl_order"),
        axi_final=dict(t=d_axi.summary["t"], steps=d_axi.summary["steps"], pearls=d_axi.summary.get("pearls"),
                       necks=d_axi.summary.get("necks"), appeared=d_axi.summary.get("pearl_order"),
                       wall_s=d_axi.summary["wall_s"]),
        projection=projection(steps, s3, rows_axi))
    (HERE / "tip3d.json").write_text(json.dumps(report, indent=1) + "\n")
    plot(steps, rows_axi, HERE / "tip3d.png")
    print(json.dumps(report["projection"], indent=1))


if __name__ == "__main__":
    main()
