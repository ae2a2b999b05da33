"""The energy law of tip-application after its source (issue 14 section 1, the gradient-flow
fix of docs/model.md "Energy law"): the shipped scene at h = eps to t = 4e4, serial, and the
energy, area, Newton iterations and dt step by step against the same run of the code before
the fix (mu at fixed rho), whose E rose after the source.

    ./run.sh exec python results/density/gradflow.py [--baseline RUN_DIR] [--shipped-end] [--dry-run]

The run goes into results/runs/density-gradflow/ (not committed; a completed run there is
reused).  --baseline: the run folder of the same command made with the code before the fix,
e.g. commit 678521e exported with
    git archive 678521e | tar -x -C /tmp/pearl-main
    cd /tmp/pearl-main && ./run.sh py run tip-application --set mesh.h=1.0 --set time.t_end=4.0e4 --out DIR
The fixed run is then continued to t = 2e5 (a copy restarted: the previous session's full run
went there with dt <= 7e3) and, with --shipped-end, on to the scene's t_end = 3e6.  Writes
gradflow_runs.csv (one row per run), gradflow_history.csv (every step of the baseline and of
the longest fixed run), gradflow_energy.png (E after the source and the area against t) and
gradflow_shape.png (the longest run's own figure of its last state).
"""
import argparse
import pathlib
import shutil

import numpy as np

from dolfinx_pearl import study

HERE = pathlib.Path(__file__).resolve().parent
ROOT = HERE.parent.parent
RUNS = ROOT / "results" / "runs" / "density-gradflow"
SETS = {"mesh.h": 1.0, "time.t_end": 4.0e4}
LONG = 2.0e5  # the 4e4 run continued (--restart of a copy) to the previous session's full-run t_end
SHIPPED_END = 3.0e6  # the scene's own t_end (--shipped-end)
SOURCE_END = 2000.0  # tip-application's density_source_duration (start 0)


def history(run_dir):
    rows = study.read_history(run_dir)
    cols = ["step", "t", "dt", "newton_its", "energy_helfrich", "area", "density_drift", "rejected_steps"]
    return {c: np.array([float(r[c]) for r in rows]) for c in cols}


def outcome(name, h):
    """What the run shows after the source: the energy's course, the area's, Newton and dt."""
    after = h["t"] >= SOURCE_END
    e, t = h["energy_helfrich"][after], h["t"][after]
    rise = np.diff(e)
    steps = h["step"] > 0
    return dict(run=name, t_end=h["t"][-1], steps=int(h["step"][-1]),
                rejected=int(h["rejected_steps"][-1]),
                t_after_source=t[0], energy_after_source=e[0], energy_min=e.min(), energy_end=e[-1],
                largest_step_rise=rise.max(), rising_steps=int(np.sum(rise > 1e-9 * np.abs(e[1:]))),
                steps_after_source=len(rise),
                area_change_after_source=h["area"][after][-1] / h["area"][after][0] - 1,
                newton_per_step=h["newton_its"][steps].mean(), newton_max=int(h["newton_its"][steps].max()),
                newton_per_step_after_source=h["newton_its"][after & steps].mean(),
                dt_max=h["dt"].max(), max_abs_density_drift=np.abs(h["density_drift"]).max())


def plot(path, by_run):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, (ax_e, ax_a) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    for name, h in by_run.items():
        after = h["t"] >= SOURCE_END
        ax_e.plot(h["t"][after], h["energy_helfrich"][after], ".-", label=name)
        on = h["t"] > 0
        ax_a.plot(h["t"][on], h["area"][on] / h["area"][0] - 1, ".-", label=name)
    for ax in (ax_e, ax_a):
        ax.axvline(SOURCE_END, color="grey", lw=0.8, ls=":")
        ax.set_xscale("log")
    ax_e.set_ylabel("F + F_rho (Helfrich units)")
    ax_e.set_title("after the source (t > 2000)", fontsize=9)
    ax_a.set_ylabel("area / area(0) - 1")
    ax_a.set_xlabel("t (the source feeds the tip for t < 2000, dotted)")
    ax_e.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def continued(source, t_end):
    """A copy of the run folder ``source`` continued (--restart) to t_end; kept once completed."""
    out = RUNS / f"tip-application-h1-{t_end:.0e}".replace("+0", "")
    summary = study.read_summary(out) or {}
    if not (summary.get("status") == "completed" and summary.get("t", 0) >= t_end):
        shutil.rmtree(out, ignore_errors=True)
        shutil.copytree(source, out)
        study.execute(study.Run(out.name, "tip-application", {"time.t_end": t_end}, out, restart=True))
    return out


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", type=pathlib.Path, help="run folder of the code before the fix")
    parser.add_argument("--shipped-end", action="store_true",
                        help="continue further, to the scene's t_end 3e6 (~25 min more)")
    args = study.arguments(parser)
    run = study.Run("fixed", "tip-application", dict(SETS), RUNS / "tip-application-h1")
    done, = study.run_all([run])
    by_run = {}
    if args.baseline:
        by_run["before the fix (678521e)"] = history(args.baseline)
    by_run["gradient flow (this code)"] = history(done.run.out)
    rows = [outcome(name, h) for name, h in by_run.items()]
    source = run.out
    for t_end in (LONG,) + ((SHIPPED_END,) if args.shipped_end else ()):
        source = continued(source, t_end)
        rows.append(outcome(f"gradient flow, continued to {t_end:.0e}", history(source)))
    by_run["gradient flow (this code)"] = history(source)  # the plot: the longest run (4e4 its start)
    shutil.copyfile(source / "shape.png", HERE / "gradflow_shape.png")  # the last run's end shape
    study.write_csv(HERE / "gradflow_runs.csv", rows)
    study.write_csv(HERE / "gradflow_history.csv",
                    [dict(run=name, **{c: v[i] for c, v in h.items()})
                     for name, h in by_run.items() for i in range(len(h["t"]))])
    plot(HERE / "gradflow_energy.png", by_run)
    for r in rows:
        print(r)


if __name__ == "__main__":
    main()
