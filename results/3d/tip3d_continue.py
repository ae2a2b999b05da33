"""The 3D main job continued from its checkpoint with the session-14 solver (the Schur shift that
grows with dt, and the Krylov floor at Newton's tolerance): the steps after the checkpoint, their
Krylov counts and cost, the pearls against the axisymmetric run at the same t, and the projection
of the remaining way to t = 3e6 along the axisymmetric run's path at the last steps' cost.

    ./run.sh mpi 2 run --restart RUN3D            # stopped by SIGTERM to its ranks when time is up
    ./run.sh exec python results/3d/tip3d_continue.py RUN3D AXI --from-step 18

RUN3D: a copy of tip3d.py's 3D run folder (runs/tip3d-3d); AXI: its axisymmetric run (runs/tip3d-axi).
Writes tip3d_continue.csv (one row per step after --from-step, as tip3d.csv) and tip3d_continue.json.
"""
import argparse
import json
import pathlib

import numpy as np

import tip3d

HERE = pathlib.Path(__file__).resolve().parent


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run3d", type=pathlib.Path)
    ap.add_argument("axi", type=pathlib.Path)
    ap.add_argument("--from-step", type=int, required=True, help="the checkpoint's step")
    a = ap.parse_args()
    rows3, rows_axi = tip3d.history(a.run3d), tip3d.history(a.axi)
    start = next(i for i, r in enumerate(rows3) if int(r["step"]) == a.from_step)
    steps = tip3d.step_rows(rows3[start:], rows_axi)
    tip3d.study.write_csv(HERE / "tip3d_continue.csv", steps)
    last, tail = rows3[-1], steps[-tip3d.TAIL:]
    _, per_newton, rest, rest_its = tip3d.tail_cost_and_rest(steps, last["t"], rows_axi)
    seg_wall = sum(r["wall_s"] for r in steps)
    seg_its = sum(r["newton_its"] for r in steps)
    out = dict(from_step=a.from_step, t_from=rows3[start]["t"], t_reached=last["t"], steps=len(steps),
               rejected_in_segment=int(last["rejected_steps"] - rows3[start]["rejected_steps"]),
               segment_wall_s=round(seg_wall, 1), segment_newton_its=seg_its,
               segment_krylov_per_newton=round(sum(r["krylov_its"] for r in steps) / seg_its, 2),
               segment_s_per_newton=round(seg_wall / seg_its, 2),
               tail_s_per_newton=round(per_newton, 2), tail_dt=[r["dt"] for r in tail],
               axi_steps_after=len(rest), axi_newton_its_after=rest_its,
               remaining_wall_s_at_tail_cost=round(rest_its * per_newton),
               pearls_3d=int(last["n_pearls"]), pearls_axi_at_t=tip3d.pearls_at(rows_axi, last["t"]),
               energy_3d=last["energy_helfrich"], energy_axi_at_t=tip3d.at_time(rows_axi, last["t"], "energy_helfrich"),
               azimuthal_spread_max=float(np.nanmax([r["azimuthal_spread"] for r in steps])))
    (HERE / "tip3d_continue.json").write_text(json.dumps(out, indent=1) + "\n")
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
