"""SIGTERM to `mpirun -n 2` itself (not to its ranks) ends a run with `status: interrupted` and a
checkpoint that `--restart` continues, on Open MPI 4 (Debian 12) and 5 (Debian 13) alike.

Open MPI 4 gives the ranks `odls_base_sigkill_timeout` seconds (run.sh sets 10: they finish the
step and write their own status); with 0, and always on Open MPI 5 (PRRTE: SIGKILL 0.5 s after the
signal), the ranks die mid-step and the run's watcher (dolfinx_pearl/sentinel.py) writes it."""
import os
import signal
import subprocess
import sys

import pytest

from conftest import cli, history, summary
from test_restart import wait_final, wait_rows


def open_mpi_version():
    out = subprocess.run(["mpirun", "--version"], capture_output=True, text=True).stdout
    return out.splitlines()[0] if out else "unknown"


@pytest.mark.parametrize("grace", ["10", "0"], ids=["grace-10s", "grace-0s"])
def test_sigterm_to_mpirun_interrupts_with_a_checkpoint(sphere_scene, tmp_path, grace):
    out = tmp_path / "run"
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               OMPI_MCA_odls_base_sigkill_timeout=grace)
    proc = subprocess.Popen(["mpirun", "-n", "2", sys.executable, "-m", "dolfinx_pearl", "run", str(sphere_scene),
                             "--out", str(out), "--set", "time.t_end=1e6", "--set", "time.dt_max=0.5"],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    wait_rows(out, 5, proc)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    s = wait_final(out)
    where = f"{open_mpi_version()}, grace {grace} s: {s.get('message')}\n{err[-2000:]}"
    assert proc.returncode != 0, where
    assert s["status"] == "interrupted", where
    if grace != "0":  # with no grace at all SIGKILL can overtake SIGTERM: "ended without finishing"
        assert "SIGTERM" in s["message"], where
    assert (out / "checkpoint.h5").is_file(), where
    t_end = float(history(out)[-1]["t"]) + 2.0  # past whatever the killed step wrote
    cli("run", "--restart", out, "--set", f"time.t_end={t_end}")
    s = summary(out)
    assert s["status"] == "completed" and abs(s["t"] - t_end) < 1e-9, where
