"""dolfinx_pearl.study, the study scripts' runner: the commands it plans, runs it skips (completed
with the same resolved parameters and options), rows it collects, --dry-run, refused runs."""
import contextlib
import csv
import json
import os
import pathlib
import re
import signal
import subprocess
import sys
import time

import pytest

from dolfinx_pearl import study


def test_plan_commands():
    serial = study.Run("a", "onset", {"mesh.h": 0.5, "model.c0": "0.68/lambda", "output.progress": False},
                       out="/x/a", options=["-snes_monitor"])
    assert serial.command() == [sys.executable, "-m", "dolfinx_pearl", "run", "onset", "--out", "/x/a",
                                "--overwrite", "--set", "mesh.h=0.5", "--set", 'model.c0="0.68/lambda"',
                                "--set", "output.progress=false", "-snes_monitor"]
    mpi = study.Run("b", "onset", ["mesh.h=1"], out="/x/b", ranks=2)
    assert mpi.command()[:3] == ["mpirun", "-n", "2"] and mpi.command()[-2:] == ["--set", "mesh.h=1"]
    restart = study.Run("b", "onset", ["time.t_end=10"], out="/x/b", restart=True)
    assert restart.command()[3:] == ["run", "--restart", "/x/b", "--set", "time.t_end=10"]


def tiny(name, tmp_path, scene, c0):
    return study.Run(name, str(scene), {"model.c0": c0, "time.t_end": 0.0, "output.progress": False},
                     tmp_path / "runs" / name)


def test_run_skip_collect(sphere_scene, tmp_path, monkeypatch, capsys):
    runs = [tiny("c0-0.1", tmp_path, sphere_scene, 0.1), tiny("c0-0.2", tmp_path, sphere_scene, 0.2)]
    first = study.run_all(runs)
    assert [d.skipped for d in first] == [False, False]
    assert [d.summary["status"] for d in first] == ["completed", "completed"]
    assert [d.summary["parameters"]["model"]["c0"] for d in first] == [0.1, 0.2]
    stamp = json.loads((runs[0].out / study.STAMP).read_text())
    assert stamp["returncode"] == 0 and stamp["command"] == runs[0].command()

    # the same plan again: nothing runs, the earlier outcomes come back
    def no_run(*a, **k):
        raise AssertionError("a finished run was run again")
    monkeypatch.setattr(study, "execute", no_run)
    again = study.run_all(runs)
    assert [d.skipped for d in again] == [True, True]
    assert [d.summary for d in again] == [d.summary for d in first]

    # other parameters or other PETSc options in the same folder: not finished
    assert study.finished(tiny("c0-0.1", tmp_path, sphere_scene, 0.3)) is None
    runs[0].options = ["-snes_linesearch_type", "basic"]
    assert study.finished(runs[0]) is None

    # --dry-run: the commands, '#' before the finished one, and exit 0 before anything runs
    study.arguments(argv=["--dry-run"])
    try:
        with pytest.raises(SystemExit) as stop:
            study.run_all(runs)
    finally:
        study.arguments(argv=[])
    assert stop.value.code == 0
    lines = capsys.readouterr().out.splitlines()
    assert [ln.startswith("# ") for ln in lines[-2:]] == [False, True]

    rows = [dict(c0=d.summary["parameters"]["model"]["c0"], energy=d.summary["energy_helfrich"])
            for d in again]
    study.write_csv(tmp_path / "rows.csv", rows)
    with open(tmp_path / "rows.csv") as f:
        back = list(csv.DictReader(f))
    assert [list(r) for r in back] == [["c0", "energy"]] * 2 and float(back[1]["c0"]) == 0.2


def test_reuse_empty_runs_again(sphere_scene, tmp_path, monkeypatch):
    run = tiny("once", tmp_path, sphere_scene, 0.1)
    study.run_all([run])
    calls = []
    monkeypatch.setattr(study, "execute", lambda r, *a: calls.append(r.name) or "ran")
    assert study.run_all([run], reuse=()) == ["ran"] and calls == ["once"]


def test_refused_run(sphere_scene, tmp_path):
    bad = study.Run("bad", str(sphere_scene), ["model.eps=-1"], tmp_path / "bad")
    with pytest.raises(study.StudyError, match=r"bad: exit 2: dolfinx_pearl: error: .*eps"):
        study.run_all([bad])
    done = study.run_all([bad], ok=None)[0]
    assert done.returncode == 2 and done.summary is None and not (tmp_path / "bad").exists()


RESULTS = pathlib.Path(__file__).resolve().parent.parent / "results"
HAND_READ = re.compile(r'open\(.*"history\.csv"')   # a run folder's history.csv opened by hand
# not a plain read of a run's history: the tool that compares two runs' headers column by column
HAND_READ_KEPT = {"redesign/compare_history.py"}


def hand_reads(text, name):
    return [f"{name}:{n}" for n, line in enumerate(text.splitlines(), 1) if HAND_READ.search(line)]


def test_study_scripts_read_a_runs_history_through_read_history():
    """study.read_history is the one reader of a run's history.csv for the scripts under
    results/ (their own *_history.csv files are other CSVs)."""
    found = [hit for script in sorted(RESULTS.rglob("*.py"))
             if script.relative_to(RESULTS).as_posix() not in HAND_READ_KEPT
             for hit in hand_reads(script.read_text(), script.relative_to(RESULTS).as_posix())]
    assert found == []
    assert hand_reads('    rows = list(csv.DictReader(open(out / "history.csv")))\n'
                      'rows = study.read_history(out)  # not history.csv by hand\n'
                      'with open(HERE / "modes_history.csv") as f:', "s.py") == ["s.py:1"]


def test_study_imports_no_fem_stack():
    code = ("import sys, dolfinx_pearl.study; "
            "print(sorted(m for m in ('dolfinx', 'ufl', 'petsc4py', 'gmsh') if m in sys.modules))")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert p.returncode == 0 and p.stdout.strip() == "[]", p.stderr


# A stand-in run: it prints more than a pipe holds (so the write returns only once the study
# reads its output, i.e. waits on it), then says it started; a signal makes it take 1 s to write.
CHILD = """
import pathlib, signal, sys, time
def finish(*_):
    time.sleep(1.0)  # a checkpoint and summary being written
    pathlib.Path(sys.argv[1]).write_text("written")
    sys.exit(1)
signal.signal(signal.SIGINT, finish)
sys.stdout.write("x" * 2**20)
sys.stdout.flush()
pathlib.Path(sys.argv[1] + ".started").write_text("")
time.sleep(600)
"""


def study_on_a_stand_in(tmp_path, child, preamble=""):
    """A study (its own session) running the stand-in run ``child``, once that run has started
    and the study waits on it (it has read the run's output); the study says on stderr whether
    the run had written when it ended.  The caller signals it and collects it."""
    mark = tmp_path / "written"
    code = ("import os, signal, sys; from dolfinx_pearl import study\n" + preamble +
            "class Slow(study.Run):\n"
            f"    def command(self): return [sys.executable, '-c', {child!r}, {str(mark)!r}]\n"
            "try:\n"
            f"    study.run_all([Slow('slow', 'onset', out={str(tmp_path / 'run')!r})], reuse=())\n"
            "finally:\n"
            f"    print('written when the study ended:', os.path.exists({str(mark)!r}), file=sys.stderr)")
    proc = subprocess.Popen([sys.executable, "-c", code], start_new_session=True, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    started = pathlib.Path(str(mark) + ".started")
    deadline = time.monotonic() + 300           # generous: a loaded machine only makes it later
    while not started.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    if not started.exists():
        with contextlib.suppress(ProcessLookupError):   # the study may have ended already
            os.killpg(proc.pid, signal.SIGKILL)
        pytest.fail(f"the stand-in run never started: {proc.communicate()[1][-2000:]}")
    return proc, mark


def test_ctrl_c_waits_for_the_run_to_finish_writing(tmp_path):
    """Ctrl-C on a study (SIGINT to its process group) reaches the run, which then stops at a step
    boundary and writes its checkpoint and summary: the study waits for that, it does not kill the
    run mid-write (a stand-in run that takes 1 s to write, so the wait is visible).  The signal
    is sent once the study waits on the run (it has read the run's output), and the study itself
    says whether the run had written when it ended: no sleep or wall time decides the outcome."""
    # as in a terminal's foreground: a shell starts a background job (the suite run with '&')
    # with SIGINT ignored, and Python keeps it ignored
    foreground = "signal.signal(signal.SIGINT, signal.default_int_handler)\n"
    proc, mark = study_on_a_stand_in(tmp_path, CHILD, foreground)
    os.killpg(proc.pid, signal.SIGINT)  # what a terminal's Ctrl-C does
    _, err = proc.communicate(timeout=300)
    assert proc.returncode != 0 and "KeyboardInterrupt" in err, err[-2000:]
    assert "written when the study ended: True" in err, err[-2000:]
    assert mark.read_text() == "written"


def test_stop_after_sends_sigterm_and_waits(tmp_path):
    """execute(stop_after_s=...): the run gets SIGTERM after that much wall time (it then stops
    at a step boundary, status interrupted, exit 1) and the study waits for it to finish
    writing (the stand-in run of the Ctrl-C test, on SIGTERM)."""
    mark = tmp_path / "written"
    child = CHILD.replace("signal.SIGINT", "signal.SIGTERM")

    class Slow(study.Run):
        def command(self):
            return [sys.executable, "-c", child, str(mark)]
    t0 = time.perf_counter()
    done = study.execute(Slow("slow", "onset", out=tmp_path / "run"), ok=(1,), stop_after_s=1.0)
    assert done.returncode == 1 and mark.read_text() == "written"
    assert 1.0 < done.wall_process_s < time.perf_counter() - t0 < 30


def test_sigterm_to_the_study_reaches_the_run_and_waits(tmp_path):
    """``kill PID`` of a study (SIGTERM to the study alone, not its group) is passed to the run,
    which then stops and writes as on Ctrl-C, and the study ends after it with one line, exit 1:
    it does not die at once and leave the run (and under mpirun its ranks) going on unwatched."""
    proc, mark = study_on_a_stand_in(tmp_path, CHILD.replace("signal.SIGINT", "signal.SIGTERM"))
    try:
        proc.send_signal(signal.SIGTERM)  # the study's pid only
        _, err = proc.communicate(timeout=300)
    finally:
        with contextlib.suppress(ProcessLookupError):  # never leave a stand-in sleeping
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 1, err[-2000:]
    assert "written when the study ended: True" in err and "Traceback" not in err, err[-2000:]
    assert "slow: SIGTERM passed to the run" in err.splitlines()[-1], err[-2000:]
    assert mark.read_text() == "written"
