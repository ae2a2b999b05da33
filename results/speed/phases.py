"""Where the main job's LU factorisations go, phase by phase (issue 15 §4): the shipped run and
the best candidate of compare.py (`levels-tol6e-2`), each the full default scene under
`mpirun -n 2`, binned by time: steps, rejected attempts, Newton iterations and Jacobian builds
(= factorisations; history.csv `jacobian_builds`, the shipped run's = its Newton iterations)
per bin, and the builds per step.  The counts do not depend on the machine's load.

    ./run.sh exec python results/speed/phases.py      # ~10 min idle, 2 runs one after the other

Writes phases.csv (run folders in runs/phases-<config>/, not committed).
"""
import pathlib

from dolfinx_pearl import study

HERE = pathlib.Path(__file__).resolve().parent
compare = study.load_script(HERE / "compare.py")
NAMES = ("shipped", "levels-tol6e-2")
EDGES = (0.0, 1e3, 1e4, 1e5, 3e5, 1e6, 2e6, 3e6 * (1 + 1e-9))


def bins(rows):
    """[(t0, t1, rows with t0 < t <= t1)] of a run's history rows after the initial one."""
    return [(a, b, [r for r in rows if a < float(r["t"]) <= b]) for a, b in zip(EDGES, EDGES[1:])]


def table(name, rows):
    out, prev_rej = [], 0
    for a, b, sel in bins(rows):
        if not sel:
            continue
        builds = sum(int(r["jacobian_builds"] or r["newton_its"]) for r in sel)
        rej = int(sel[-1]["rejected_steps"])
        out.append(dict(config=name, t_from=a, t_to=min(b, 3e6), steps=len(sel),
                        rejected=rej - prev_rej, newton_its=sum(int(r["newton_its"]) for r in sel),
                        builds=builds, builds_per_step=round(builds / len(sel), 2),
                        dt_last=float(sel[-1]["dt"])))
        prev_rej = rej
    return out


def main():
    study.arguments()
    runs = [study.Run(f"phases-{n}", "tip-pearling", ["output.progress=false"] + list(compare.CONFIGS[n][0]),
                      HERE / "runs" / f"phases-{n}", ranks=2, options=tuple(compare.CONFIGS[n][1]))
            for n in NAMES]
    rows = []
    for done in study.run_all(runs, ok=None):
        rows += table(done.run.name.removeprefix("phases-"), study.read_history(done.run.out)[1:])
    for r in rows:
        print(r)
    study.write_csv(HERE / "phases.csv", rows)


if __name__ == "__main__":
    main()
