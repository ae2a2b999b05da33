"""Parameter sweeps: one scene over the values of one key (or a grid of two), one folder per run.

    python -m dolfinx_pearl.sweep SCENE KEY V1 V2 ... [--grid KEY2 W1 W2 ...] [--ranks N]
                                  [--jobs J] [--out DIR] [--retry-failed] [-- RUN OPTIONS]
    ./run.sh sweep ...                      (the same, in the project's environment)

Each run is ``[mpirun -n N] python -m dolfinx_pearl run SCENE --set KEY=V ... --out
DIR/KEY=V`` (values take --set's TOML syntax; RUN OPTIONS after ``--`` go to every run:
more --set's, PETSc options), its output in ``DIR/logs/<run>.log``.  The sweep's state is
the run folders themselves, so re-running the same command

* skips runs whose summary.json says completed,
* continues interrupted or killed runs from their checkpoint (``--restart``),
* leaves failed runs alone unless ``--retry-failed`` (then runs them afresh),
* skips runs another process is running (their folder lock is held).

Every planned run is checked first, as ``run`` checks it: a bad key, value or option is one
line and exit 2, before any run starts or anything is written.  A failed run never stops
the sweep.  ``DIR/sweep.csv`` (a row per run) is rewritten
atomically whenever a run ends, and ``DIR/sweep.png`` plots the outcomes against the key.
SIGINT/SIGTERM: passed on to the running runs, to their MPI ranks directly (they stop at a
step boundary with a checkpoint), then the table is written and the sweep exits 1.
This file is meant as a model for your own sweep scripts: the logic is ``plan``, ``command``
and ``row``.
"""
import argparse
import csv
import fcntl
import itertools
import json
import os
import pathlib
import re
import signal
import subprocess
import sys
import time

from . import cli, scenes
from .resume import RESTART_KEYS

ROOT = pathlib.Path(__file__).resolve().parent.parent
COLUMNS = ["status", "steps", "t", "wall_s", "energy_helfrich", "n_pearls", "min_neck",
           "area_drift", "volume_drift", "exit_code", "run_dir"]


class SweepError(Exception):
    pass


def folder_name(assignments):
    """'model.c0=0.3_lambda' (',' between grid keys): readable and safe as a file name."""
    return ",".join(f"{k}={re.sub(r'[^A-Za-z0-9.+-]', '_', v)}" for k, v in assignments)


def run_state(run_dir):
    """pending | completed | failed | interrupted | killed | busy, from the folder alone."""
    run_dir = pathlib.Path(run_dir)
    summary = _summary(run_dir)
    if summary is None:
        return "pending"
    lock = run_dir / ".run.lock"
    if lock.exists():
        with open(lock) as f:
            try:
                fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
                fcntl.flock(f, fcntl.LOCK_UN)
            except BlockingIOError:
                return "busy"
    status = summary.get("status")
    if status == "running":
        return "killed"  # nobody holds the folder, yet it never finished
    return status if status in ("completed", "failed", "interrupted") else "pending"


def _summary(run_dir):
    try:
        return json.loads((pathlib.Path(run_dir) / "summary.json").read_text())
    except (OSError, ValueError):
        return None


def plan(state, retry_failed, has_checkpoint):
    """What to do with a run folder: 'skip', 'fresh' or 'restart'."""
    if state in ("completed", "busy"):
        return "skip"
    if state == "failed":
        return "fresh" if retry_failed else "skip"
    if state in ("interrupted", "killed"):
        return "restart" if has_checkpoint else "fresh"
    return "fresh"


def command(scene, assignments, run_dir, action, ranks, run_options):
    py = [sys.executable, "-m", "dolfinx_pearl", "run"]
    if action == "restart":
        # the run's own scene.toml holds the swept values and options; pass on only what a
        # restart may change (time.t_end, ...) and PETSc options
        kept, i = [], 0
        while i < len(run_options):
            if run_options[i] == "--set" and i + 1 < len(run_options):
                if run_options[i + 1].split("=", 1)[0].strip() in RESTART_KEYS:
                    kept += run_options[i:i + 2]
                i += 2
                continue
            kept.append(run_options[i])
            i += 1
        args = py + ["--restart", str(run_dir)] + kept
    else:
        sets = [x for k, v in assignments for x in ("--set", f"{k}={v}")]
        args = py + [scene] + sets + list(run_options) + ["--out", str(run_dir), "--overwrite"]
    if ranks > 1:
        args = ["mpirun", "-n", str(ranks)] + args
    return args


def row(assignments, run_dir, exit_code=None):
    """One sweep.csv row from a run folder (blank where the run wrote nothing)."""
    s = _summary(run_dir) or {}
    out = {k: v for k, v in assignments}
    state = run_state(run_dir)
    out["status"] = {"killed": "interrupted", "busy": "running"}.get(state, state)
    for key in ("steps", "t", "wall_s", "energy_helfrich", "area_drift", "volume_drift"):
        out[key] = s.get(key, "")
    n_pearls, neck = _pearls(s, run_dir)
    out.update(n_pearls=n_pearls, min_neck=neck, exit_code="" if exit_code is None else exit_code,
               run_dir=pathlib.Path(run_dir).name)
    return out


def _pearls(summary, run_dir):
    """Number of pearls and smallest neck, if the run reports them (summary, else history)."""
    p = summary.get("pearls")
    if isinstance(p, dict):
        return p.get("n_pearls", ""), p.get("min_neck", p.get("min_neck_radius", ""))
    try:
        with open(pathlib.Path(run_dir) / "history.csv", newline="") as f:
            rows = list(csv.DictReader(f))
    except OSError:
        return "", ""
    last = rows[-1] if rows else {}
    return last.get("n_pearls", ""), last.get("min_neck", "")


def signal_run(proc, signum, mpi):
    """Pass a signal to a run.  Under mpirun, straight to its ranks: mpirun itself passes a
    SIGTERM/SIGINT on only after odls_base_sigkill_timeout seconds, then SIGKILLs as many
    seconds later (Open MPI 4: SIGCONT, wait, SIGTERM, wait, SIGKILL)."""
    ranks = _rank_pids(proc.pid) if mpi else []
    for pid in ranks:
        try:
            os.kill(pid, signum)
        except ProcessLookupError:
            pass
    if not ranks:
        proc.send_signal(signum)


def _rank_pids(pid):
    """The dolfinx_pearl processes mpirun (pid) has started on this machine (Linux /proc)."""
    out = []
    for children in pathlib.Path(f"/proc/{pid}/task").glob("*/children"):
        for child in children.read_text().split():
            try:
                cmdline = pathlib.Path(f"/proc/{child}/cmdline").read_bytes()
            except OSError:
                continue
            if b"dolfinx_pearl" in cmdline:
                out.append(int(child))
    return out


def write_table(out_dir, keys, rows):
    path = pathlib.Path(out_dir) / "sweep.csv"
    tmp = path.with_name("sweep.csv.tmp")
    with open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(keys) + COLUMNS)
        w.writeheader()
        for r in rows:
            w.writerow({k: ("" if v is None else v) for k, v in r.items()})
    os.replace(tmp, path)


def _previous_exit_codes(out_dir, dirs):
    try:
        with open(pathlib.Path(out_dir) / "sweep.csv", newline="") as f:
            old = {r["run_dir"]: r.get("exit_code", "") for r in csv.DictReader(f)}
    except OSError:
        return {}
    return {d: old[d.name] for d in dirs if old.get(d.name, "") != ""}


def _number(v):
    m = re.match(r"\s*[-+]?[0-9.]+(e[-+]?[0-9]+)?", str(v), re.I)
    return float(m.group(0)) if m else None


def plot(out_dir, keys, rows):
    """sweep.png: energy, pearls, smallest neck, drifts and wall time against the first key."""
    import matplotlib  # only when drawing: pyplot costs ~0.7 s of start-up
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    key, second = keys[0], (keys[1] if len(keys) > 1 else None)
    panels = [("energy_helfrich", "final Helfrich energy"), ("n_pearls", "pearls"),
              ("min_neck", "smallest neck radius"), ("area_drift", "area drift"),
              ("volume_drift", "volume drift"), ("wall_s", "wall time (s)")]
    fig, axes = plt.subplots(2, 3, figsize=(13, 7), sharex=True)
    groups = sorted({r[second] for r in rows}) if second else [None]
    for g in groups:
        sel = [r for r in rows if g is None or r[second] == g]
        x = [_number(r[key]) for r in sel]
        for ax, (col, label) in zip(axes.flat, panels):
            pts = [(xi, float(r[col]), r["status"]) for xi, r in zip(x, sel)
                   if xi is not None and r.get(col) not in ("", None)]
            ax.set_ylabel(label)
            if not pts:
                ax.text(0.5, 0.5, "not reported by these runs", ha="center", va="center",
                        transform=ax.transAxes, color="0.5")
                continue
            pts.sort()
            ax.plot([p[0] for p in pts], [p[1] for p in pts], "-", lw=1,
                    label=f"{second}={g}" if second else None)
            for xi, yi, st in pts:
                ax.plot(xi, yi, "o" if st == "completed" else "x", color="k" if st == "completed" else "r")
            ax.grid(alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel(key)
    if second:
        axes[0, 0].legend(fontsize=8)
    fig.suptitle(f"sweep over {key}" + (f" x {second}" if second else "") + "  (x: not completed)")
    fig.tight_layout()
    fig.savefig(pathlib.Path(out_dir) / "sweep.png", dpi=110)
    plt.close(fig)


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2
        raise SweepError(message)


def _parse(argv):
    if "--" in argv:
        i = argv.index("--")
        argv, run_options = argv[:i], argv[i + 1:]
    else:
        run_options = []
    p = _Parser(prog="python -m dolfinx_pearl.sweep", description=__doc__.split("\n")[0])
    p.add_argument("scene")
    p.add_argument("key")
    p.add_argument("values", nargs="+")
    p.add_argument("--grid", nargs="+", metavar=("KEY2", "W"), help="a second key and its values")
    p.add_argument("--ranks", type=int, default=1, help="MPI ranks per run")
    p.add_argument("--jobs", type=int, default=1, help="runs at once")
    p.add_argument("--out", default=None, help="sweep folder (default results/sweeps/<scene>-<key>)")
    p.add_argument("--retry-failed", action="store_true", help="run failed runs again, afresh")
    a = p.parse_args(argv)
    if a.grid is not None and len(a.grid) < 2:
        p.error("--grid needs a key and at least one value")
    if a.ranks < 1 or a.jobs < 1:
        p.error("--ranks and --jobs must be >= 1")
    return a, run_options


def validate(planned):
    """Check every planned run's command line exactly as ``run`` would (scene, keys, values,
    options) before anything is launched or written; SweepError names the first bad run.
    ``planned``: (run folder, command) pairs."""
    for run_dir, cmd in planned:
        try:
            cli.check_run_args(cmd[cmd.index("run"):])
        except (cli.ArgumentError, scenes.SceneError) as e:
            raise SweepError(f"run {pathlib.Path(run_dir).name}: {e}") from None


def main(argv=None):
    args, run_options = _parse(list(sys.argv[1:] if argv is None else argv))
    forbidden = sorted({"--out", "--overwrite", "--restart"} & {o.split("=")[0] for o in run_options})
    if forbidden:
        raise SweepError(f"run options after -- cannot contain {', '.join(forbidden)}: the sweep "
                         "chooses each run's folder (--out DIR before --)")
    keys = [args.key] + ([args.grid[0]] if args.grid else [])
    axes = [args.values] + ([args.grid[1:]] if args.grid else [])
    out_dir = pathlib.Path(args.out or ROOT / "results" / "sweeps" /
                           f"{pathlib.Path(args.scene).stem}-{args.key}")
    points = [list(zip(keys, combo)) for combo in itertools.product(*axes)]
    dirs = [out_dir / folder_name(a) for a in points]
    states = [run_state(d) for d in dirs]
    actions = [plan(st, args.retry_failed, (d / "checkpoint.h5").is_file()) for st, d in zip(states, dirs)]
    validate([(d, command(args.scene, a, d, action, args.ranks, run_options))
              for a, d, action in zip(points, dirs, actions)])
    (out_dir / "logs").mkdir(parents=True, exist_ok=True)
    exit_codes = _previous_exit_codes(out_dir, dirs)  # skipped runs keep theirs
    running = {}  # Popen -> (run folder, log file, start time)
    env = dict(os.environ)
    env.setdefault("OMPI_MCA_odls_base_sigkill_timeout", "10")

    def table():
        active = {v[0] for v in running.values()}
        rows = [row(a, d, exit_codes.get(d)) for a, d in zip(points, dirs)]
        for r, d in zip(rows, dirs):
            if d in active:
                r["status"] = "running"
        write_table(out_dir, keys, rows)
        return rows

    stop = {"signal": None}

    def on_signal(signum, frame):
        stop["signal"] = signum
        for proc in running:
            signal_run(proc, signum, mpi=args.ranks > 1)

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    todo = []
    for a, d, state, action in zip(points, dirs, states, actions):
        print(f"sweep: {d.name}: {state} -> {action}", flush=True)
        if action != "skip":
            todo.append((a, d, action))
    table()
    try:
        while (todo or running) and not (stop["signal"] and not running):
            while todo and len(running) < args.jobs and not stop["signal"]:
                a, d, action = todo.pop(0)
                cmd = command(args.scene, a, d, action, args.ranks, run_options)
                log = open(out_dir / "logs" / f"{d.name}.log", "a")
                log.write(f"\n$ {' '.join(cmd)}\n")
                log.flush()
                proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env, cwd=ROOT,
                                        start_new_session=True)  # signals reach it through us only
                running[proc] = (d, log, time.perf_counter())
                table()
            time.sleep(0.2)
            for proc in [p for p in running if p.poll() is not None]:
                d, log, t0 = running.pop(proc)
                log.close()
                exit_codes[d] = proc.returncode
                st = run_state(d)
                print(f"sweep: {d.name}: {st} (exit {proc.returncode}, {time.perf_counter() - t0:.0f} s)",
                      flush=True)
                table()
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    rows = table()
    plot(out_dir, keys, rows)
    done = sum(r["status"] == "completed" for r in rows)
    print(f"sweep: {done}/{len(rows)} completed -> {out_dir / 'sweep.csv'}", flush=True)
    if stop["signal"]:
        return 1
    return 0 if done == len(rows) else 1


if __name__ == "__main__":
    try:
        sys.exit(main())
    except SweepError as e:
        print(f"dolfinx_pearl: error: {e}", file=sys.stderr)
        sys.exit(2)
