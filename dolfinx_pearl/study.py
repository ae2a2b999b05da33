"""One study runner for the scripts under ``results/``: plan runs, skip finished ones, run the
rest through the CLI, collect their summaries into rows and a CSV.

    from dolfinx_pearl import study
    args = study.arguments()                 # adds --dry-run to the script's command line
    runs = [study.Run(f"r{r0:g}", "onset", {"geometry.radius": r0}, RUNS / f"r{r0:g}")
            for r0 in (6.0, 10.0)]
    rows = [dict(r0=d.summary["tube_radius"], n_pearls=d.summary["n_pearls"])
            for d in study.run_all(runs)]
    study.write_csv(HERE / "pearls.csv", rows)

A run is ``[mpirun -n N] python -m dolfinx_pearl run SCENE --out DIR --overwrite --set K=V ...
OPTIONS``.  It is skipped (``reuse``) when its folder holds a summary whose status is one of
``reuse`` (completed by default), a ``scene.toml`` equal to what ``show SCENE --set ...`` resolves
now, and the same extra options (PETSc's) in ``study.json``, which this module writes beside
the run's own files: the command, exit code, process wall time and its output.
``--dry-run`` prints each planned command (``#`` before the ones that would be skipped) and
exits before anything runs.  No dolfinx, ufl, petsc4py or gmsh is imported here.
"""
import argparse
import csv
import dataclasses
import importlib.util
import json
import os
import pathlib
import shlex
import signal
import subprocess
import sys
import threading
import time

from . import scenes

# Open MPI refuses root unless told (4.1 and 5.0 alike) and more ranks than cores by default;
# one thread per rank: the runs are timed.  The caller's environment wins.
RUN_ENV = {"OMPI_ALLOW_RUN_AS_ROOT": "1", "OMPI_ALLOW_RUN_AS_ROOT_CONFIRM": "1",
           "OMPI_MCA_rmaps_base_oversubscribe": "1",
           "PRTE_MCA_rmaps_default_mapping_policy": ":oversubscribe",
           "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
STAMP = "study.json"
DRY_RUN = False


class StudyError(RuntimeError):
    pass


def set_items(sets):
    """--set items 'key=value' from a list of such strings or a {key: Python value} dict."""
    if isinstance(sets, dict):
        return [f"{k}={scenes.toml_value(v)}" for k, v in sets.items()]
    return [str(s) for s in sets]


@dataclasses.dataclass
class Run:
    """One planned CLI run: ``name`` labels it, ``out`` is its folder."""
    name: str
    scene: str
    sets: object = ()
    out: pathlib.Path = None
    ranks: int = 1
    options: tuple = ()          # further CLI arguments after the --set's (PETSc options)
    restart: bool = False        # ``run --restart OUT`` (the folder's scene; sets: the time keys)

    def command(self):
        py = [sys.executable, "-m", "dolfinx_pearl", "run"]
        sets = [a for s in set_items(self.sets) for a in ("--set", s)]
        if self.restart:
            cmd = py + ["--restart", str(self.out)] + sets + list(self.options)
        else:
            cmd = py + [str(self.scene), "--out", str(self.out), "--overwrite"] + sets + list(self.options)
        return (["mpirun", "-n", str(self.ranks)] if self.ranks > 1 else []) + cmd


@dataclasses.dataclass
class Done:
    """A run's outcome: its summary (None if it wrote none) and how the process ended."""
    run: Run
    summary: dict
    returncode: int
    wall_process_s: float
    stdout: str = ""
    stderr: str = ""
    skipped: bool = False


def read_summary(out):
    try:
        return json.loads((pathlib.Path(out) / "summary.json").read_text())
    except (OSError, ValueError):
        return None


def read_history(out):
    """The run's history.csv as a list of {column: text} rows (the initial state first)."""
    with open(pathlib.Path(out) / "history.csv", newline="") as f:
        return list(csv.DictReader(f))


def _stamp(out):
    try:
        return json.loads((pathlib.Path(out) / STAMP).read_text())
    except (OSError, ValueError):
        return None


def resolved_toml(run):
    """The scene TOML that ``show`` resolves for this run now (what the run records)."""
    cmd = [sys.executable, "-m", "dolfinx_pearl", "show", str(run.scene)] + \
        [a for s in set_items(run.sets) for a in ("--set", s)]
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode != 0:
        raise StudyError(f"{run.name}: {(p.stderr.strip().splitlines() or ['show failed'])[-1]}")
    return p.stdout


def finished(run, reuse=("completed",)):
    """The run's earlier outcome if its folder holds one with the same parameters, else None."""
    summary = read_summary(run.out)
    if run.restart or summary is None or summary.get("status") not in reuse:
        return None
    # a folder from before this module (no stamp) had no extra options
    stamp = _stamp(run.out) or {"options": [], "wall_process_s": None,
                                "returncode": {"completed": 0, "failed": 1}.get(summary["status"])}
    try:
        recorded = (pathlib.Path(run.out) / "scene.toml").read_text()
    except OSError:
        return None
    if stamp.get("options") != [str(o) for o in run.options] or recorded != resolved_toml(run):
        return None
    return Done(run, summary, stamp["returncode"], stamp["wall_process_s"], stamp.get("stdout", ""),
                stamp.get("stderr", ""), skipped=True)


def execute(run, capture=True, ok=(0,), stop_after_s=None):
    """Run it now; a returncode outside ``ok`` (None: any) raises StudyError with the last error
    line.  ``stop_after_s``: SIGTERM to the run (to its ranks under mpirun) after that much wall
    time -- it stops at the next step boundary, ``status: interrupted`` with its checkpoint
    (exit 1, so ``ok`` must admit 1)."""
    cmd = run.command()
    print(shlex.join(cmd), flush=True)
    t0 = time.perf_counter()
    pipe = subprocess.PIPE if capture else None
    from .sweep import signal_run  # mpirun passes a SIGTERM on late: to the ranks directly
    terminated = threading.Event()
    with subprocess.Popen(cmd, env={**RUN_ENV, **os.environ}, text=True, stdout=pipe, stderr=pipe) as p:
        def stop_run():
            signal_run(p, signal.SIGTERM, run.ranks > 1)

        def stop_study():
            terminated.set()
            stop_run()
        timer, sigterm = None, _pass_sigterm(stop_study)
        try:  # from the moment the run exists: a Ctrl-C here too waits for it
            if stop_after_s is not None:
                timer = threading.Timer(stop_after_s, stop_run)
                timer.start()
            stdout, stderr = p.communicate()
        except KeyboardInterrupt:
            # Ctrl-C reached the run too (one process group): it stops at a step boundary and
            # writes its checkpoint and summary; wait for that instead of killing it mid-write
            p.communicate()
            raise
        finally:
            if timer is not None:
                timer.cancel()
            sigterm()
    if terminated.is_set():  # the study was told to stop; the run has stopped and written by now
        raise SystemExit(f"{run.name}: SIGTERM passed to the run, which stopped "
                         f"(exit {p.returncode}, its folder: {run.out})")
    wall = time.perf_counter() - t0
    stdout, stderr = stdout or "", stderr or ""
    if ok is not None and p.returncode not in ok:
        last = (stderr.strip().splitlines() or [f"exit {p.returncode}"])[-1]
        raise StudyError(f"{run.name}: exit {p.returncode}: {last}")
    summary = read_summary(run.out)
    if summary is not None:  # the CLI made the folder: note what made it, for the next reuse
        (pathlib.Path(run.out) / STAMP).write_text(json.dumps(
            {"command": cmd, "options": [str(o) for o in run.options], "returncode": p.returncode,
             "wall_process_s": wall, "stdout": stdout, "stderr": stderr}, indent=1) + "\n")
    return Done(run, summary, p.returncode, wall, stdout, stderr)


def _pass_sigterm(to_run):
    """While a run is going, a SIGTERM to the study (kill PID, a batch system's stop) is passed
    to the run, which then stops at a step boundary with its checkpoint, as on Ctrl-C: dying at
    once would leave the run (and mpirun's ranks) going on unwatched.  Returns what restores the
    previous handler.  Only the main thread can install one (elsewhere: nothing changes)."""
    if threading.current_thread() is not threading.main_thread():
        return lambda: None
    previous = signal.signal(signal.SIGTERM, lambda signum, frame: to_run())
    return lambda: signal.signal(signal.SIGTERM, previous)


def run_all(runs, reuse=("completed",), capture=True, ok=(0,)):
    """Each run's Done, in order: earlier outcomes reused (``reuse``: the statuses that count as
    finished, () to run everything afresh, or a function of the Run giving them), the rest run
    one after the other."""
    runs = list(runs)
    statuses = reuse if callable(reuse) else (lambda run: reuse)
    earlier = [finished(run, statuses(run)) if statuses(run) else None for run in runs]
    if DRY_RUN:
        for run, done in zip(runs, earlier):
            print(("# " if done else "") + shlex.join(run.command()))
        raise SystemExit(0)
    return [done or execute(run, capture, ok) for run, done in zip(runs, earlier)]


def arguments(parser=None, argv=None):
    """Parse the study script's command line with ``--dry-run`` added (sets DRY_RUN)."""
    global DRY_RUN
    parser = parser or argparse.ArgumentParser()
    parser.add_argument("--dry-run", action="store_true",
                        help="print the planned commands ('#': finished, would be skipped) and exit")
    args = parser.parse_args(argv)
    DRY_RUN = args.dry_run
    return args


def write_csv(path, rows, columns=None):
    """rows (dicts) as CSV; columns default to the first row's keys."""
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(columns or rows[0]))
        w.writeheader()
        w.writerows(rows)


def load_script(path):
    """Another study script (results/.../NAME.py) as a module, for its functions: loaded from
    its file, so no folder goes on sys.path (the package is installed; scripts import it)."""
    path = pathlib.Path(path)
    spec = importlib.util.spec_from_file_location(f"dolfinx_pearl_study_{path.stem}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
