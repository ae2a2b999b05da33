"""Strong scaling on this machine (issue 15, section 3): the same 3D case, strong-3d.toml (a
quarter tube, r0 = 8, h = eps/2 at the membrane, 310 k unknowns, solver.linear = "gmres-amg"),
four fixed steps of dt = 10 from the sampled profile, on 1 and on 2 ranks, one after the other
in one invocation; a t_end = 0 run first fills the form cache, so neither pays the JIT.

Per run: wall time of the process and of the run, the time split of rank 0 (summary.json
"timing": residual and Jacobian assembly, preconditioner set-up, Krylov), Newton and Krylov
iterations, peak memory per rank; and the speed-up 1 -> 2 ranks of each.  Writes strong.csv
(runs under runs/, not committed).  Usage: python strong.py [--dry-run]
"""
import pathlib

from dolfinx_pearl import study

HERE = pathlib.Path(__file__).resolve().parent
RUNS = HERE / "runs"
SCENE = HERE / "strong-3d.toml"
RANKS = (1, 2)
PARTS = ("residual_assembly", "jacobian_assembly", "pc_setup", "ksp_solve", "snes_solve")


def row(done):
    s = done.summary or {}
    sec = s.get("timing", {}).get("seconds", {})
    hist = study.read_history(done.run.out) if s else []
    return dict(ranks=done.run.ranks, status=s.get("status", f"exit {done.returncode}"),
                unknowns=s.get("unknowns_total", ""), steps=s.get("steps", ""),
                newton_its=sum(int(r["newton_its"]) for r in hist[1:]),
                krylov_its=sum(int(r["linear_its"]) for r in hist[1:]),
                process_wall_s=round(done.wall_process_s, 1), run_wall_s=round(s.get("wall_s", 0), 1),
                **{f"{p}_s": round(sec.get(p, 0.0), 2) for p in PARTS},
                peak_memory_mb_per_rank=round(s.get("peak_memory_mb", 0) / done.run.ranks))


def main():
    study.arguments()
    warm = study.Run("warm", str(SCENE), {"time.t_end": 0}, RUNS / "strong-warm")
    runs = [study.Run(f"n{n}", str(SCENE), {}, RUNS / f"strong-n{n}", ranks=n) for n in RANKS]
    done = study.run_all([warm] + runs, reuse=())
    rows = [row(d) for d in done[1:]]
    one = rows[0]
    for r in rows:
        for k in ("process_wall_s", "run_wall_s") + tuple(f"{p}_s" for p in PARTS):
            r[f"speedup_{k[:-2]}"] = round(one[k] / r[k], 3) if r[k] else ""
        print(r, flush=True)
    study.write_csv(HERE / "strong.csv", rows)


if __name__ == "__main__":
    main()
