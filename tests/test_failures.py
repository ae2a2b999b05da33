"""Failures after start and signals before the time loop (issue 11, classes 3 and 4).

Promises: a PETSc option PETSc refuses is bad input (exit 2, one line, nothing written); an
option nothing uses is a one-line warning; any failure once the run folder exists ends with
``status: failed``, the reason in ``error``, one line on stderr and exit 1; SIGINT/SIGTERM in
meshing, form compilation or the initial relaxation ends with ``status: interrupted``, exit 1
and ``restartable`` saying whether ``--restart`` can continue.
"""
import os
import re
import signal
import subprocess
import sys

import pytest

from conftest import ROOT, cli, summary

QUICK = ["--set", "time.t_end=1", "--set", "output.progress=false"]


def one_error_line(stderr, prefix="dolfinx_pearl: error:"):
    """The single dolfinx_pearl line on stderr (mpirun may add its own banner around it)."""
    ours = [ln for ln in stderr.splitlines() if ln.startswith("dolfinx_pearl:")]
    assert len(ours) == 1 and ours[0].startswith(prefix), stderr
    assert "Traceback" not in stderr and "PETSC ERROR" not in stderr and "HDF5-DIAG" not in stderr, stderr
    return ours[0]


@pytest.mark.parametrize("option, fragment", [
    (["-ksp_type", "foo"], "-ksp_type foo: PETSc refused it: Unable to find requested KSP type foo"),
    (["-pc_type", "nonexistent"], "-pc_type nonexistent: PETSc refused it"),
    (["-snes_rtol", "abc"], "-snes_rtol abc: PETSc refused it: Input string abc has no numeric value"),
    (["-snes_linesearch_type", "zz"], "-snes_linesearch_type zz"),
    (["-mat_mumps_icntl_14", "x"], "-mat_mumps_icntl_14 x"),
    (["-pc_factor_mat_solver_type", "nosuchpackage"], "nosuchpackage"),
])
def test_bad_petsc_option_is_bad_input(sphere_scene, tmp_path, option, fragment):
    out = tmp_path / "out"
    p = cli("run", sphere_scene, "--out", out, *QUICK, *option, check=False)
    assert p.returncode == 2
    assert fragment in one_error_line(p.stderr)
    assert not out.exists()


@pytest.mark.parametrize("table, fragment", [
    ('pc_type = "nonexistent"', "-pc_type nonexistent"),
    ('snes_rtol = "abc"', "-snes_rtol abc"),
    ('ksp_type = "foo"', "-ksp_type foo"),
])
def test_bad_option_in_the_scene_petsc_table_is_bad_input(sphere_scene, tmp_path, table, fragment):
    scene = tmp_path / "scene.toml"
    scene.write_text(sphere_scene.read_text() + f"\n[solver.petsc]\n{table}\n")
    out = tmp_path / "out"
    p = cli("run", scene, "--out", out, *QUICK, check=False)
    assert p.returncode == 2 and fragment in one_error_line(p.stderr)
    assert not out.exists()


def test_bad_petsc_option_under_mpirun(sphere_scene, tmp_path):
    out = tmp_path / "out"
    p = cli("run", sphere_scene, "--out", out, *QUICK, "-ksp_type", "foo", ranks=2, check=False)
    assert p.returncode == 2 and "-ksp_type foo" in one_error_line(p.stderr)
    assert not out.exists()


# what Open MPI 4.1 and 5.0 print around a rank's exit code 2 (5.0 even in quiet mode when rank
# 0 exits while another rank is still starting: the race CI met on Debian 13)
MPI_BANNERS = """dolfinx_pearl: error: mesh.h must be > 0, got -1.0
-------------------------------------------------------
Primary job  terminated normally, but 1 process returned
a non-zero exit code. Per user-direction, the job has been aborted.
-------------------------------------------------------
--------------------------------------------------------------------------
prterun detected that one or more processes exited with non-zero status,
thus causing the job to be terminated. The first process to do so was:

   Process name: [prterun-vm-25395@1,0]
   Exit code:    2
--------------------------------------------------------------------------
--------------------------------------------------------------------------
WARNING: some other Open MPI note that must reach the user
--------------------------------------------------------------------------
"""


def test_run_sh_drops_only_the_mpirun_job_end_banners():
    script = ('source <(sed -n "/^mpi_banner_filter() {/,/^}/p" "$0"); mpi_banner_filter')
    p = subprocess.run(["bash", "-c", script, str(ROOT / "run.sh")], input=MPI_BANNERS,
                       capture_output=True, text=True, timeout=30)
    assert p.returncode == 0, p.stderr
    assert p.stdout.splitlines() == ["dolfinx_pearl: error: mesh.h must be > 0, got -1.0"] + [
        "-" * 74, "WARNING: some other Open MPI note that must reach the user", "-" * 74]


def test_bad_input_under_run_sh_mpi_is_one_line_without_the_mpirun_banner(tmp_path):
    """`./run.sh mpi 2 ...` (and `./run.sh`, the same path): Open MPI's "Primary job terminated
    normally, but 1 process returned a non-zero exit code" banner is switched off there.
    env: Python's copy of the environment, as conftest.cli passes: once an earlier test has
    started MPI in this process, the C environment holds the singleton's variables, and an
    mpirun that inherits them fails (exit 1, silently)."""
    out = tmp_path / "out"
    p = subprocess.run([str(ROOT / "run.sh"), "mpi", "2", "run", "tip-pearling", "--out", str(out),
                        "--set", "mesh.h=-1"], capture_output=True, text=True, timeout=300,
                       env=dict(os.environ))
    assert p.returncode == 2
    assert p.stderr.splitlines() == ["dolfinx_pearl: error: mesh.h must be > 0, got -1.0"], p.stderr
    assert not out.exists()


def test_unused_petsc_option_is_a_one_line_warning(sphere_scene, tmp_path):
    """A misspelt option runs (the run is not wrong, only the option is ignored) but says so;
    options that are used (monitors, viewers) are not listed."""
    out = tmp_path / "out"
    p = cli("run", sphere_scene, "--out", out, *QUICK, "-snes_monitr", "-snes_converged_reason",
            "-ksp_view", "-pc_factor_mat_solver_type", "umfpack")
    warnings = [ln for ln in p.stderr.splitlines() if ln.startswith("dolfinx_pearl: warning:")]
    assert len(warnings) == 1 and "-snes_monitr" in warnings[0], p.stderr
    assert "converged_reason" not in warnings[0] and "ksp_view" not in warnings[0]
    assert "mumps" not in warnings[0]  # the shipped MUMPS settings, moot with UMFPACK
    assert summary(out)["status"] == "completed"
    # they acted (PETSc names the solver's options prefix: "Nonlinear pearl1_ solve converged")
    assert re.search(r"Nonlinear (\w+ )?solve converged", p.stdout) and "KSP Object" in p.stdout


def assert_failed(p, out, fragment):
    assert p.returncode == 1
    line = one_error_line(p.stderr, prefix="dolfinx_pearl: failed:")
    s = summary(out)
    assert s["status"] == "failed" and fragment in s["error"] and fragment in line, (s, line)
    assert not list(out.glob("*.tmp"))
    return s


def test_eps_that_would_divide_by_zero_is_refused_or_fails_cleanly(sphere_scene, tmp_path):
    """model.eps = 1e-300 (eps^3 underflows: ZeroDivisionError in the energy's scale) is now
    refused at the door (h cannot resolve it); a failure, if it got past, is a failed summary."""
    out = tmp_path / "out"
    p = cli("run", sphere_scene, "--out", out, *QUICK, "--set", "model.eps=1e-300", check=False)
    if p.returncode == 2:
        one_error_line(p.stderr)
        assert not out.exists()
    else:
        assert_failed(p, out, "ZeroDivisionError")


@pytest.mark.parametrize("ranks", [1, 2])
def test_failure_writing_a_figure_is_a_failed_run(sphere_scene, tmp_path, ranks):
    """Rank 0 alone writes the figures: its failure reaches every rank (no rank exits 0 or waits
    for it), and the summary says failed although every step was computed."""
    out = tmp_path / "out"
    cli("run", sphere_scene, "--out", out, *QUICK, "--set", "time.max_steps=2")
    (out / "shape.png").unlink()
    (out / "shape.png").mkdir()  # savefig cannot write it
    p = cli("run", "--restart", out, "--set", "time.max_steps=0", ranks=ranks, check=False, timeout=300)
    s = assert_failed(p, out, "shape.png")
    assert s["restartable"] is True and s["restarts"] == 1


def start_paused(args, point, ranks=1):
    env = dict(os.environ, DOLFINX_PEARL_TEST_PAUSE=point, OMPI_ALLOW_RUN_AS_ROOT="1",
               OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")
    cmd = [sys.executable, "-m", "dolfinx_pearl", *map(str, args)]
    if ranks > 1:
        cmd = ["mpirun", "-n", str(ranks), "--oversubscribe"] + cmd
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    seen = []
    for line in proc.stdout:
        seen.append(line)
        if line.startswith(f"test hook: paused in {point}"):
            return proc, seen
    raise AssertionError(f"never paused in {point}: {''.join(seen)} {proc.stderr.read()}")


@pytest.mark.parametrize("point, signum, phase", [
    ("gmsh", signal.SIGINT, "meshing"),
    ("gmsh", signal.SIGTERM, "meshing"),
    ("compiling", signal.SIGTERM, "compiling forms"),
    ("relaxing", signal.SIGINT, "relaxing the initial profile"),
])
def test_signal_before_the_time_loop_is_a_clean_interruption(sphere_scene, tmp_path, point, signum, phase):
    """gmsh resets SIGINT (import, initialize, finalize) and C calls delay Python handlers; the
    run still stops at the next phase boundary with a summary, and says it cannot be continued
    (no checkpoint exists before the time loop)."""
    out = tmp_path / "out"
    proc, _ = start_paused(["run", sphere_scene, "--out", out, *QUICK], point)
    proc.send_signal(signum)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 1, stderr
    assert "Traceback" not in stderr and not stderr.strip(), stderr
    s = summary(out)
    name = signal.Signals(signum).name
    assert s["status"] == "interrupted" and s["message"] == f"stopped by {name} while {phase}"
    assert s["interrupted_phase"] == phase
    assert s["restartable"] is False and not (out / "checkpoint.h5").exists()
    assert f"interrupted (stopped by {name} while {phase}); not restartable" in stdout
    p = cli("run", "--restart", out, check=False)  # what the summary says: no continuing
    assert p.returncode == 2 and "no checkpoint" in p.stderr


def test_signal_while_a_restart_meshes_keeps_it_restartable(sphere_scene, tmp_path):
    out = tmp_path / "out"
    cli("run", sphere_scene, "--out", out, *QUICK, "--set", "time.max_steps=2")
    proc, _ = start_paused(["run", "--restart", out, "--set", "time.max_steps=0"], "gmsh")
    proc.send_signal(signal.SIGTERM)
    _, stderr = proc.communicate(timeout=120)
    s = summary(out)
    assert proc.returncode == 1 and s["status"] == "interrupted" and s["restartable"] is True, stderr
    cli("run", "--restart", out, "--set", "time.max_steps=0")
    s = summary(out)
    assert s["status"] == "completed" and s["t"] == 1.0


@pytest.mark.parametrize("point, phase", [("gmsh", "meshing"), ("relaxing", "relaxing the initial profile")])
def test_signal_before_the_time_loop_under_mpirun(sphere_scene, tmp_path, point, phase):
    """Under mpirun -n 2 the ranks get SIGTERM (as the sweep sends it) while rank 0 is in gmsh
    and rank 1 waits for the mesh, or both relax: they agree at the next phase boundary."""
    from dolfinx_pearl.sweep import signal_run
    out = tmp_path / "out"
    proc, _ = start_paused(["run", sphere_scene, "--out", out, *QUICK], point, ranks=2)
    signal_run(proc, signal.SIGTERM, mpi=True)
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 1 and "Traceback" not in stderr, stderr
    s = summary(out)
    assert s["status"] == "interrupted" and s["interrupted_phase"] == phase and s["ranks"] == 2
    assert s["restartable"] is False


INJECTED = '''
"""python this.py RANKS ARGS = python -m dolfinx_pearl ARGS with a ZeroDivisionError injected
in the time loop on RANKS ("all" or one rank number): a numeric failure after start."""
import sys
from mpi4py import MPI
from dolfinx_pearl import cli, observers
real, which, calls = observers.membrane_dissolved, sys.argv[1], []
def failing(model):
    calls.append(1)
    if len(calls) > 3 and which in ("all", str(MPI.COMM_WORLD.rank)):
        1 / 0
    return real(model)
observers.membrane_dissolved = failing
sys.exit(cli.main(sys.argv[2:]))
'''


@pytest.mark.parametrize("ranks, failing", [(1, "all"), (2, "all"), (2, "1")],
                         ids=["serial", "mpirun-2-both-ranks", "mpirun-2-rank-1-only"])
def test_exception_after_start_is_a_failed_run(sphere_scene, tmp_path, ranks, failing):
    """An exception in the time loop: failed, the reason in error, one line, exit 1.  On one
    rank only (the other waits in the next collective) the failed rank writes the summary after
    DOLFINX_PEARL_AGREE_TIMEOUT_S and aborts the job: no deadlock."""
    driver = tmp_path / "inject.py"
    driver.write_text(INJECTED)
    out = tmp_path / "out"
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               DOLFINX_PEARL_AGREE_TIMEOUT_S="2")
    cmd = [sys.executable, str(driver), failing, "run", str(sphere_scene), "--out", str(out), *QUICK,
           "--set", "time.t_end=5"]
    if ranks > 1:
        cmd = ["mpirun", "-n", str(ranks), "--oversubscribe"] + cmd
    p = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120)
    s = assert_failed(p, out, "ZeroDivisionError: division by zero (while stepping)")
    assert s["restartable"] is True  # the checkpoints of the steps before it
