"""The sweep driver: one folder per run, sweep.csv, skip / resume / retry, failures recorded."""
import csv
import os
import signal
import subprocess
import sys
import time

import pytest

from conftest import ROOT, history, summary
from dolfinx_pearl import sweep as S

SHORT = ["--", "--set", "time.t_end=2", "--set", "output.progress=false"]


def run_sweep(*args, check=None):
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")
    p = subprocess.run([sys.executable, "-m", "dolfinx_pearl.sweep", *map(str, args)], capture_output=True,
                       text=True, env=env, cwd=ROOT, timeout=600)
    if check is not None:
        assert p.returncode == check, p.stdout + p.stderr
    return p


def table(out):
    with open(out / "sweep.csv", newline="") as f:
        return {r["run_dir"]: r for r in csv.DictReader(f)}


def test_plan():
    assert S.plan("completed", True, True) == "skip"
    assert S.plan("failed", False, True) == "skip" and S.plan("failed", True, True) == "fresh"
    assert S.plan("interrupted", False, True) == "restart" and S.plan("killed", False, False) == "fresh"
    assert S.plan("busy", True, True) == "skip" and S.plan("pending", False, False) == "fresh"
    assert S.folder_name([("model.c0", "0.3/lambda"), ("mesh.h", "1")]) == "model.c0=0.3_lambda,mesh.h=1"


def test_two_value_sweep_with_a_failing_run_then_rerun_skips_and_retries_on_request(sphere_scene, tmp_path):
    """solver.max_it=1 cannot converge (the run fails at dt_min); max_it=12 completes."""
    out = tmp_path / "sw"
    args = [sphere_scene, "solver.max_it", "1", "12", "--out", out]
    runs = [*SHORT, "--set", "time.dt_min=0.2"]
    run_sweep(*args, *runs, check=1)  # one failed: the sweep still completes, exit 1
    rows = table(out)
    assert set(rows) == {"solver.max_it=1", "solver.max_it=12"}
    assert rows["solver.max_it=1"]["status"] == "failed" and rows["solver.max_it=1"]["exit_code"] == "1"
    ok = rows["solver.max_it=12"]
    assert ok["status"] == "completed" and float(ok["t"]) == 2.0 and int(ok["steps"]) > 0
    assert float(ok["energy_helfrich"]) > 0 and abs(float(ok["volume_drift"])) < 1e-10
    assert (out / "sweep.png").stat().st_size > 0
    stamp = (out / "solver.max_it=12" / "summary.json").stat().st_mtime_ns
    p = run_sweep(*args, *runs, check=1)
    assert "solver.max_it=1: failed -> skip" in p.stdout and "solver.max_it=12: completed -> skip" in p.stdout
    assert (out / "solver.max_it=12" / "summary.json").stat().st_mtime_ns == stamp
    assert table(out) == rows
    log = out / "logs" / "solver.max_it=1.log"
    assert log.read_text().count("\n$ ") == 1
    p = run_sweep(*args, "--retry-failed", *runs, check=1)
    assert "failed -> fresh" in p.stdout and "completed -> skip" in p.stdout
    assert log.read_text().count("\n$ ") == 2
    assert (out / "solver.max_it=12" / "summary.json").stat().st_mtime_ns == stamp


def test_sigterm_to_the_sweep_interrupts_then_rerun_resumes(sphere_scene, tmp_path):
    out = tmp_path / "sw"
    args = [sphere_scene, "model.c0", "0.1", "--out", out, "--",
            "--set", "time.t_end=20", "--set", "time.dt_max=0.5"]
    env = dict(os.environ)
    proc = subprocess.Popen([sys.executable, "-m", "dolfinx_pearl.sweep", *map(str, args)], env=env, cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    hist = out / "model.c0=0.1" / "history.csv"
    deadline = time.time() + 120
    while time.time() < deadline and not (hist.exists() and len(hist.read_text().splitlines()) > 6):
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    stdout, _ = proc.communicate(timeout=120)
    assert proc.returncode == 1, stdout
    assert table(out)["model.c0=0.1"]["status"] == "interrupted"
    steps_before = summary(out / "model.c0=0.1")["steps"]
    assert 0 < steps_before < 40
    p = run_sweep(*args, check=0)
    assert "interrupted -> restart" in p.stdout
    s = summary(out / "model.c0=0.1")
    assert s["status"] == "completed" and s["restarts"] == 1 and s["steps"] == 40
    assert [int(r["step"]) for r in history(out / "model.c0=0.1")] == list(range(41))


def test_bad_sweep_arguments_one_line_error(tmp_path):
    p = run_sweep("tip-pearling", "--ranks", "0", "model.c0", "1", check=2)
    assert p.stderr.startswith("dolfinx_pearl: error:") and "Traceback" not in p.stderr


@pytest.mark.parametrize("value,expected", [("0.3/lambda", 0.3), ("1e-2", 0.01), ("abc", None)])
def test_numbers_for_the_plot_axis(value, expected):
    assert S._number(value) == expected
