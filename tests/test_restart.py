"""Checkpoints and --restart: SIGTERM, SIGKILL, another number of ranks, refusals, JIT cache,
SIGKILL at random moments (chaos), a full disk."""
import os
import pathlib
import shutil
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

from conftest import ROOT, cli, history, summary

# a 40-step sphere run (dt_max pins dt; about 5 s serial)
LONG = ["--set", "time.t_end=20", "--set", "time.dt_max=0.5", "--set", "output.fields=['phi', 'mu']"]
WALL = "wall_s"


def start(scene, out, *extra):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.Popen([sys.executable, "-m", "dolfinx_pearl", "run", str(scene), "--out", str(out),
                             *LONG, *extra], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def wait_rows(out, n, proc, timeout=120):
    deadline = time.time() + timeout
    while time.time() < deadline and proc.poll() is None:
        f = out / "history.csv"
        if f.exists() and len(f.read_text().splitlines()) > n:
            return
        time.sleep(0.05)
    raise AssertionError(f"run ended or stalled before {n} rows")


def wait_final(out, timeout=20):
    """The status once the run is gone: its watcher may write it a moment after the process ends."""
    deadline = time.time() + timeout
    while summary(out)["status"] == "running" and time.time() < deadline:
        time.sleep(0.05)
    return summary(out)


def assert_same_history(a, b, rtol=1e-10):
    ra, rb = history(a), history(b)
    assert [r["step"] for r in ra] == [r["step"] for r in rb]
    for col in ra[0]:
        if col == WALL:
            continue
        for x, y in zip(ra, rb):
            if x[col] == y[col]:
                continue
            fx, fy = float(x[col]), float(y[col])
            assert abs(fx - fy) <= rtol * max(abs(fx), abs(fy), 1e-300) or abs(fx - fy) < 1e-14, (col, x["step"], fx, fy)


def assert_series_matches_history(out):
    """Every history row has exactly one XDMF step, in order, and the XML lists exactly those."""
    rows = history(out)
    times = [float(r["t"]) for r in rows]
    with h5py.File(out / "fields.h5", "r") as f:
        for field in ("phi", "mu"):
            assert len(f["Function"][field]) == len(rows), field
    xml = (out / "fields.xdmf").read_text()
    listed = [float(v) for v in __import__("re").findall(r'<Time Value="([^"]+)"', xml)]
    assert listed == times + times  # the phi collection, then the mu collection


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    from conftest import SPHERE
    base = tmp_path_factory.mktemp("restart")
    scene = base / "sphere.toml"
    scene.write_text(SPHERE)
    ref = base / "ref"
    cli("run", scene, "--out", ref, *LONG)
    return scene, ref


def test_sigterm_then_restart_matches_uninterrupted_run(reference, tmp_path):
    scene, ref = reference
    out = tmp_path / "term"
    proc = start(scene, out)
    wait_rows(out, 8, proc)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 1, err
    s = summary(out)
    assert s["status"] == "interrupted"
    assert not list(out.glob("*.tmp"))
    with h5py.File(out / "checkpoint.h5", "r") as f:
        assert f["stepper"].attrs["step"] == s["steps"] < 40  # the checkpoint is the last state
    cli("run", "--restart", out)
    s = summary(out)
    assert s["status"] == "completed" and s["restarts"] == 1 and s["steps"] == 40
    assert_same_history(out, ref)
    assert_series_matches_history(out)
    with h5py.File(out / "fields.h5", "r") as a, h5py.File(ref / "fields.h5", "r") as b:
        last = sorted(a["Function/phi"], key=lambda k: float(k.replace("_", ".")))[-1]
        assert np.array_equal(a["Function/phi"][last][()], b["Function/phi"][last][()])


def test_sigkill_then_restart_from_last_checkpoint(reference, tmp_path):
    """Checkpoint every 3 steps: a kill leaves rows and XDMF steps past it, which are dropped,
    and possibly torn files, which are put back from the checkpoint.  Compared with an
    uninterrupted run on the same checkpoint schedule (a checkpoint ends Jacobian reuse)."""
    scene, _ = reference
    ref = tmp_path / "ref3"
    cli("run", scene, "--out", ref, *LONG, "--set", "checkpoint.every=3")
    out = tmp_path / "kill"
    proc = start(scene, out, "--set", "checkpoint.every=3")
    wait_rows(out, 12, proc)
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=60)
    s = wait_final(out)  # the run's watcher writes what rank 0 could not (dolfinx_pearl/sentinel.py)
    assert s["status"] == "interrupted" and "ended without finishing" in s["message"] and s["restartable"]
    with h5py.File(out / "checkpoint.h5", "r") as f:
        saved = int(f["stepper"].attrs["step"])
    assert saved % 3 == 0 and saved >= 9
    # what a kill in mid-write leaves: a torn XDMF index and a torn last history line
    xml = (out / "fields.xdmf").read_text()
    (out / "fields.xdmf").write_text(xml[:len(xml) // 2])
    with open(out / "history.csv", "a") as f:
        f.write("99,1.5,0.")
    p = cli("run", "--restart", out)
    assert f"from the checkpoint at step {saved}" in p.stdout
    assert summary(out)["status"] == "completed"
    assert_same_history(out, ref)
    assert_series_matches_history(out)


def test_restart_on_other_rank_counts_and_sigterm_under_mpirun(reference, tmp_path):
    """Serial to step 15, continued on 2 ranks under mpirun and stopped by SIGTERM to the ranks
    (as the sweep does it), then finished serially again.  The state is keyed by input vertex index, so every
    restart starts from the saved state exactly; the result agrees with the serial run to
    parallel round-off (the serial-vs-MPI tolerance of test_parallel)."""
    scene, ref = reference
    out = tmp_path / "ranks"
    cli("run", scene, "--out", out, *LONG, "--set", "time.max_steps=15")
    env = dict(os.environ, PYTHONPATH=str(ROOT), OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               OMPI_MCA_odls_base_sigkill_timeout="30")
    proc = subprocess.Popen(["mpirun", "-n", "2", "--oversubscribe", sys.executable, "-m", "dolfinx_pearl", "run",
                             "--restart", str(out), "--set", "time.max_steps=0"],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    wait_rows(out, 16 + 4, proc)
    from dolfinx_pearl.sweep import signal_run
    signal_run(proc, signal.SIGTERM, mpi=True)
    _, err = proc.communicate(timeout=120)
    s = summary(out)
    assert proc.returncode != 0 and s["status"] == "interrupted", err
    assert s["ranks"] == 2 and s["checkpoint_ranks"] == 1 and 15 < s["steps"] < 40
    on_two_ranks = s["steps"] - 15
    cli("run", "--restart", out)
    s = summary(out)
    assert s["status"] == "completed" and s["ranks"] == 1 and s["checkpoint_ranks"] == 2 and s["restarts"] == 2
    rows, ref_rows = history(out), history(ref)
    assert len(rows) == len(ref_rows) == 41
    for col in ("t", "dt", "energy_helfrich", "area", "volume"):
        a = np.array([float(r[col]) for r in rows])
        b = np.array([float(r[col]) for r in ref_rows])
        assert np.allclose(a, b, rtol=1e-8, atol=0), col
    assert_series_matches_history(out)
    with h5py.File(out / "fields.h5", "r") as f:
        assert set(f["Mesh"]) == {"mesh", "mesh_1"}  # the 2-rank steps have their own mesh block
    # steps 16 ... on 2 ranks (phi and mu each) point at it, the rest at the serial mesh
    assert (out / "fields.xdmf").read_text().count("Grid[@Name='mesh_1']") == 2 * on_two_ranks


def test_folder_in_use_is_refused(reference, tmp_path):
    scene, _ = reference
    out = tmp_path / "busy"
    proc = start(scene, out, "--set", "time.t_end=1e9")
    try:
        wait_rows(out, 2, proc)
        p = cli("run", scene, "--out", out, "--overwrite", "--set", "time.t_end=0", check=False)
        assert p.returncode == 2 and "in use by another run" in p.stderr
        assert proc.poll() is None  # the running run was not disturbed
    finally:
        proc.kill()
        proc.communicate()


def test_restart_refusals(reference, tmp_path):
    scene, ref = reference
    p = cli("run", "--restart", tmp_path / "nothing", check=False)
    assert p.returncode == 2 and "dolfinx_pearl: error:" in p.stderr and "Traceback" not in p.stderr
    p = cli("run", "--restart", ref, "--set", "model.c0=0.3", check=False)
    assert p.returncode == 2 and "cannot change model.c0" in p.stderr
    p = cli("run", scene, "--restart", ref, check=False)
    assert p.returncode == 2 and "no SCENE" in p.stderr
    empty = tmp_path / "nockpt"
    empty.mkdir()
    (empty / "scene.toml").write_text((ref / "scene.toml").read_text())
    p = cli("run", "--restart", empty, check=False)
    assert p.returncode == 2 and "no checkpoint" in p.stderr


def test_dead_compile_lock_does_not_jam_the_cache(sphere_scene, tmp_path, monkeypatch):
    """A compile killed between ffcx's lock (<module>.c) and its ready mark (.c.cached) makes
    every later process wait 10 s and fail with TimeoutError; runs here clear such locks."""
    env_cache = tmp_path / "cache"
    shared = pathlib.Path(os.environ.get("XDG_CACHE_HOME", pathlib.Path.home() / ".cache")) / "fenics"
    if shared.is_dir():  # a warm copy saves the compile; the test works from a cold one too
        shutil.copytree(shared, env_cache / "fenics", ignore=shutil.ignore_patterns("*.lock"))
    monkeypatch.setenv("XDG_CACHE_HOME", str(env_cache))
    cli("run", sphere_scene, "--out", tmp_path / "a", "--set", "time.t_end=0")
    marks = list((env_cache / "fenics").glob("*.c.cached"))
    assert marks
    for m in marks:  # every module now looks like a compile that was killed
        m.unlink()
    cli("run", sphere_scene, "--out", tmp_path / "b", "--set", "time.t_end=0")
    assert summary(tmp_path / "b")["status"] == "completed"
    ready = list((env_cache / "fenics").glob("*.c.cached"))  # the modules this run needs ...
    assert ready and all(m.with_name(m.name.replace(".c.cached", ".c.stale")).exists()
                         for m in ready)  # ... were all dead locks, cleared and compiled again


def rows_now(out):
    f = out / "history.csv"
    return len(f.read_text().splitlines()) if f.exists() else 0


def test_chaos_sigkill_at_random_moments_then_finish(reference, tmp_path):
    """SIGKILL at six seeded random moments in a row, each time continued with --restart, then
    let it finish: the history is the uninterrupted run's in every column but wall time.  Two
    moments are a random time after launch (start-up: import, meshing, compiling, cutting the
    folder back), four a random number of new history rows plus a random delay (inside a step:
    solving, writing the XDMF step, the history row, the checkpoint)."""
    scene, ref = reference
    out = tmp_path / "chaos"
    rng = np.random.default_rng(11)
    proc = start(scene, out)
    wait_rows(out, 1, proc)  # the first run's checkpoint of step 0 exists from here on
    kinds = ["rows", "launch", "rows", "rows", "launch", "rows"]
    for i, kind in enumerate(kinds):
        if kind == "launch":
            delay = float(rng.uniform(0.2, 2.0))
            time.sleep(delay)
            moment = f"{delay:.2f} s after launch"
        else:
            extra, delay = int(rng.integers(1, 5)), float(rng.uniform(0.0, 0.15))
            wait_rows(out, rows_now(out) + extra - 1, proc)
            time.sleep(delay)
            moment = f"{extra} new row(s) + {delay:.3f} s"
        assert proc.poll() is None, f"kill {i + 1}: the run had already ended"
        proc.send_signal(signal.SIGKILL)
        proc.communicate(timeout=60)
        with h5py.File(out / "checkpoint.h5", "r") as f:
            saved = int(f["stepper"].attrs["step"])
        print(f"chaos kill {i + 1}: {moment}; history rows {rows_now(out)}, checkpoint at step {saved}")
        s = wait_final(out)
        assert s["status"] == "interrupted" and s["restartable"] is True, (i + 1, s)
        env = dict(os.environ, PYTHONPATH=str(ROOT))
        proc = subprocess.Popen([sys.executable, "-m", "dolfinx_pearl", "run", "--restart", str(out)],
                                env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    s = summary(out)
    # (restarts counts the continuations that wrote a checkpoint: a kill in start-up adds none)
    assert s["status"] == "completed" and 1 <= s["restarts"] <= len(kinds) and s["steps"] == 40
    assert_same_history(out, ref)
    assert_series_matches_history(out)


def _tmpfs(path, size):
    """Mount a tmpfs of ``size`` at path, or skip (not root, no mount permission)."""
    path.mkdir()
    p = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)],
                       capture_output=True, text=True)
    if p.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs for the disk-full test: {p.stderr.strip() or p.returncode}")


@pytest.mark.parametrize("how", ["small-disk", "filled-while-running"])
def test_disk_full_fails_cleanly_and_restart_reaches_the_result(reference, tmp_path, how):
    """small-disk: a 600 kB tmpfs, filled by the run itself (the checkpoint, the largest single
    write, is what fails).  filled-while-running: after 12 rows another writer takes all the
    space (then the XDMF step or the history row fails).  Either way: status failed with the
    reason, one line on stderr, exit 1, the last complete checkpoint intact; after space is
    freed --restart reaches the uninterrupted result."""
    scene, ref = reference
    disk = tmp_path / "disk"
    _tmpfs(disk, "600k" if how == "small-disk" else "4m")
    proc = None
    try:
        out = disk / "run"
        proc = start(scene, out)
        if how == "filled-while-running":
            wait_rows(out, 12, proc)
            fd = os.open(disk / "ballast", os.O_WRONLY | os.O_CREAT)
            try:
                while os.write(fd, b"\0" * 4096):
                    pass
            except OSError:  # ENOSPC: the disk is full
                pass
            finally:
                os.close(fd)
        _, err = proc.communicate(timeout=120)
        assert proc.returncode == 1, err
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("dolfinx_pearl: failed: writing "), err
        s = summary(out)
        assert s["status"] == "failed" and s["restartable"] is True, s
        assert s["error"] in lines[0] and ("No space left" in s["error"] or "HDF5" in s["error"])
        assert not list(out.glob("*.tmp"))
        with h5py.File(out / "checkpoint.h5", "r") as f:  # complete: every group readable
            saved = int(f["stepper"].attrs["step"])
            assert f["functions/u/0"].shape == f["vertex/key"].shape
        assert 0 < saved < 40
        # free the space, continue
        if how == "small-disk":
            subprocess.run(["mount", "-o", "remount,size=8m", str(disk)], check=True)
        else:
            (disk / "ballast").unlink()
        p = cli("run", "--restart", out)
        assert f"from the checkpoint at step {saved}" in p.stdout
        assert summary(out)["status"] == "completed"
        assert_same_history(out, ref)
        assert_series_matches_history(out)
    finally:
        if proc is not None and proc.poll() is None:
            proc.kill()
            proc.communicate()
        subprocess.run(["umount", str(disk)], capture_output=True)
