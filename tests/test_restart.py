"""Checkpoints and --restart: SIGTERM, SIGKILL, another number of ranks, refusals, JIT cache,
SIGKILL at random moments (chaos), a full disk."""
import hashlib
import json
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

from conftest import cli, history, stored_frames, summary

# a 40-step sphere run (dt_max pins dt; about 5 s serial)
LONG = ["--set", "time.t_end=20", "--set", "time.dt_max=0.5", "--set", "output.fields=['phi', 'mu']"]
WALL = "wall_s"


def start(scene, out, *extra):
    env = dict(os.environ)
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
    a, b = stored_frames(out)[-1], stored_frames(ref)[-1]
    assert a.t == b.t and np.array_equal(a.points, b.points) and np.array_equal(a.values, b.values)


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
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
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


def as_format_1(run):
    """Rewrite a run's checkpoint in format 1 (one file, sorted by key, no parts folder): what
    runs before issue 15 wrote."""
    path = run / "checkpoint.h5"
    with h5py.File(path, "r") as f:
        order = np.argsort(f["vertex/key"][()])
        arrays = {"vertex/key": f["vertex/key"][()][order], "vertex/xy": f["vertex/xy"][()][order]}
        arrays.update({f"functions/{n}/{i}": f[f"functions/{n}/{i}"][()][order]
                       for n in f["functions"] for i in f[f"functions/{n}"]})
        groups = {g: (dict(f[g].attrs), {k: f[g][k][()] for k in f[g]}) for g in ("stepper", "run", "files")}
        ranks = int(f.attrs["ranks"])
    shutil.rmtree(run / "checkpoint.parts")
    with h5py.File(path, "w") as f:
        f.attrs["format_version"], f.attrs["ranks"] = 1, ranks
        for name, values in arrays.items():
            f[name] = values
        for g, (attrs, datasets) in groups.items():
            group = f.create_group(g)
            group.attrs.update(attrs)
            for k, v in datasets.items():
                group[k] = v


def test_restart_from_a_format_1_checkpoint_and_refusal_of_a_newer_one(reference, tmp_path):
    """A checkpoint of the one-file format (before the ranks wrote their own parts) continues
    exactly as today's; a format this version does not know is refused in one line."""
    scene, ref = reference
    out = tmp_path / "old"
    cli("run", scene, "--out", out, *LONG, "--set", "time.max_steps=15")
    newer = shutil.copytree(out, tmp_path / "newer")
    as_format_1(out)
    cli("run", "--restart", out, "--set", "time.max_steps=0")
    assert summary(out)["status"] == "completed"
    assert_same_history(out, ref)
    with h5py.File(newer / "checkpoint.h5", "r+") as f:
        f.attrs["format_version"] = 99
    p = cli("run", "--restart", newer, check=False)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert "checkpoint format 99" in p.stderr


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


# ------------------------------------------------------------------ tubes: restarts and readers
TUBE_T1, TUBE_T2 = "1000", "3000"  # serial to t = 1000 (16 steps), then 2 ranks to 3000
FIGURES = ("shape.png", "energy.png", "strip.png", "pearls.png")


@pytest.fixture(scope="module")
def tube_runs(tmp_path_factory):
    """A serial tiny-tube run to TUBE_T1 (finished), and a copy continued to TUBE_T2 under
    mpirun -n 2: its later frames live on a second mesh block with another vertex order."""
    from conftest import TINY_TUBE
    base = tmp_path_factory.mktemp("tube_restart")
    scene = base / "tiny-tube.toml"
    scene.write_text(TINY_TUBE)
    serial, continued = base / "serial", base / "continued"
    cli("run", scene, "--out", serial, "--set", f"time.t_end={TUBE_T1}")
    shutil.copytree(serial, continued)
    cli("run", "--restart", continued, "--set", f"time.t_end={TUBE_T2}", ranks=2)
    return scene, serial, continued


def test_analyze_after_a_restart_on_another_rank_count_reads_each_frame_on_its_mesh(tube_runs, tmp_path):
    """Issue 11.1: analyze gives, for every stored frame, the pearls the run itself reported at
    that step, and a frame read through runio is the run's own phi (here: the final state,
    written on 2 ranks, against checkpoint.h5, matched by vertex coordinates)."""
    from dolfinx_pearl import runio
    _, _, run = tube_runs
    with h5py.File(run / "fields.h5", "r") as f:
        assert set(f["Mesh"]) == {"mesh", "mesh_1"}  # the premise: two vertex orders
        assert not np.array_equal(f["Mesh/mesh/geometry"][()], f["Mesh/mesh_1/geometry"][()])
    p = cli("analyze", run, "--out", tmp_path / "a.json")
    assert "analyzed" in p.stdout
    rows = __import__("csv").DictReader(open(tmp_path / "a.csv"))
    by_step = {r["step"]: r for r in history(run)}
    checked = 0
    for row in rows:
        h = by_step[row["step"]]
        assert int(row["n_pearls"]) == int(h["n_pearls"]), (row["step"], row["n_pearls"], h["n_pearls"])
        if h["min_neck"]:
            assert float(row["min_neck"]) == pytest.approx(float(h["min_neck"]), rel=1e-9)
        checked += 1
    assert checked == len(runio.RunOutput(run).steps("phi")) >= 8
    assert summary(run)["n_pearls"] == json.loads((tmp_path / "a.json").read_text())["n_pearls"]
    frame = runio.RunOutput(run).read(runio.RunOutput(run).nearest(None))
    with h5py.File(run / "checkpoint.h5", "r") as f:
        xy, phi = f["vertex/xy"][()], f["functions/u/0"][()]
        assert f["stepper"].attrs["t"] == frame.t == float(TUBE_T2)
        # written by both ranks, each its own vertices; the earlier generations removed
        parts = f["parts/vertices"][()]
        assert f.attrs["ranks"] == len(parts) == 2 and parts.min() > 0 and parts.sum() == len(xy)
        assert len(np.unique(f["vertex/key"][()])) == len(xy)
        generation = pathlib.PurePath(f.attrs["parts"]).name
    assert [g.name for g in (run / "checkpoint.parts").iterdir()] == [generation]
    ours = {tuple(p): v for p, v in zip(np.round(frame.points, 9), frame.values)}
    np.testing.assert_allclose([ours[tuple(p)] for p in np.round(xy, 9)], phi, rtol=0, atol=1e-12)


def assert_finished_cleanly(run, proc):
    assert proc.returncode == 0 and "Traceback" not in proc.stderr, proc.stderr[-2000:]
    s = summary(run)
    assert s["status"] == "completed" and s["t"] == float(TUBE_T1), s.get("message")
    for name in FIGURES:
        assert (run / name).stat().st_size > 1000, name
    assert not list(run.glob("*.tmp"))
    return s


def test_restart_of_a_finished_run_finishes_cleanly(tube_runs, tmp_path):
    """Issue 11.2: --restart of a run whose checkpoint is at t_end: exit 0, completed, the
    figures written, history and stored frames unchanged, the pearl record still the run's."""
    _, serial, _ = tube_runs
    run = shutil.copytree(serial, tmp_path / "again")
    for name in FIGURES:
        (run / name).unlink()
    s = assert_finished_cleanly(run, cli("run", "--restart", run, check=False))
    before = summary(serial)
    assert s["restarts"] == 1 and s["steps"] == before["steps"]
    assert s["n_pearls"] == before["n_pearls"]
    np.testing.assert_allclose(s["pearls"], before["pearls"], rtol=1e-12)
    assert len(s["pearl_order"]["appeared"]) == len(before["pearl_order"]["appeared"])
    assert (run / "history.csv").read_text() == (serial / "history.csv").read_text()
    assert (run / "fields.xdmf").read_text() == (serial / "fields.xdmf").read_text()


def test_restart_of_a_run_killed_after_its_last_checkpoint(tube_runs, tmp_path):
    """Issue 11.2: SIGKILL once the checkpoint is at t_end (figures missing, the summary not
    final), then --restart: exit 0, completed, figures, the uninterrupted history."""
    scene, serial, _ = tube_runs
    out = tmp_path / "killed"
    env = dict(os.environ)
    proc = subprocess.Popen([sys.executable, "-m", "dolfinx_pearl", "run", str(scene), "--out", str(out),
                             "--set", f"time.t_end={TUBE_T1}"], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while proc.poll() is None and time.time() < deadline:
        try:
            with h5py.File(out / "checkpoint.h5", "r") as f:
                if f["stepper"].attrs["t"] >= float(TUBE_T1):
                    break
        except (OSError, KeyError):
            pass
        time.sleep(0.005)
    proc.kill()
    proc.wait()
    assert proc.returncode == -signal.SIGKILL  # killed before it finished, not after
    s = wait_final(out)  # the run's watcher: interrupted, restartable
    assert s["status"] == "interrupted" and s["restartable"] and not (out / "strip.png").exists()
    s = assert_finished_cleanly(out, cli("run", "--restart", out, check=False))
    assert s["steps"] == summary(serial)["steps"]
    assert_same_history(out, serial)


# ------------------------------------------------------------------ readers of a live run
LIVE_READER = r"""
import hashlib, json, pathlib, sys, time
import xml.etree.ElementTree as ET
from dolfinx_pearl import runio
run, log = pathlib.Path(sys.argv[1]), pathlib.Path(sys.argv[2])
reads, errors = [], []
while not (run / "summary.json").exists() or '"running"' in (run / "summary.json").read_text():
    time.sleep(0.01)
    if not (run / "fields.xdmf").exists():
        continue
    try:
        ET.parse(run / "fields.xdmf")            # what any XDMF reader (ParaView) parses
        output = runio.RunOutput(run)
        if not output.fields:                    # the mesh only: no step published yet
            continue
        steps = {f: output.steps(f) for f in ("phi", "mu")}
        frame = output.read(steps["phi"][-1])
        reads.append([len(steps["phi"]), len(steps["mu"]), frame.t,
                      hashlib.sha1(frame.values.tobytes()).hexdigest()])
    except Exception as e:
        errors.append(f"{type(e).__name__}: {e}")
log.write_text(json.dumps({"reads": reads, "errors": errors}))
"""


def test_a_reader_polling_a_live_run_sees_only_complete_steps(reference, tmp_path):
    """Issue 11.11: a reader polling every 10 ms sees, every time, a parseable index whose
    last step reads whole and is the value the finished run has at that time (never an empty
    XDMF or an HDF5 caught mid-write), and the series only grows; the run's history is the
    one without readers."""
    from dolfinx_pearl import runio
    scene, ref = reference
    out = tmp_path / "live"
    proc = start(scene, out)
    env = dict(os.environ)
    reader = subprocess.run([sys.executable, "-c", LIVE_READER, str(out), str(tmp_path / "reads.json")],
                            env=env, capture_output=True, text=True, timeout=300)
    assert proc.wait(timeout=300) == 0 and reader.returncode == 0, reader.stderr[-2000:]
    log = json.loads((tmp_path / "reads.json").read_text())
    assert log["errors"] == [] and len(log["reads"]) >= 100, (log["errors"][:3], len(log["reads"]))
    final = runio.RunOutput(out)
    at = {s.t: hashlib.sha1(final.read(s).values.tobytes()).hexdigest() for s in final.steps("phi")}
    counts = [r[0] for r in log["reads"]]
    assert counts == sorted(counts) and counts[-1] > counts[0] + 10  # saw the series grow
    for n_phi, n_mu, t, digest in log["reads"]:
        assert n_mu == n_phi and at[t] == digest
    assert not list(out.glob("*-pending"))
    assert_same_history(out, ref)
    assert_series_matches_history(out)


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
        env = dict(os.environ)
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
