"""End-to-end runs through the CLI: conservation, constraints, unknowns, failure, outputs."""

import numpy as np
import pytest

from conftest import cli, history, stored_frames, summary
from dolfinx_pearl import runio


def column(rows, name):
    return np.array([float(r[name]) for r in rows])


@pytest.fixture(scope="module")
def runs(tmp_path_factory, ):
    """One short closed-sphere run per area constraint (shared by the tests below)."""
    base = tmp_path_factory.mktemp("runs")
    scene = base / "sphere.toml"
    from conftest import SPHERE
    scene.write_text(SPHERE)
    out = {}
    for kind in ("none", "global", "local"):
        out[kind] = base / kind
        cli("run", scene, "--out", out[kind], "--set", f"model.area_constraint={kind}",
            "--set", "output.fields=['phi', 'mu']" if kind != "local" else "output.fields=['phi', 'sigma']")
    return out


def test_volume_conserved_to_1e10(runs):
    for kind, out in runs.items():
        rows = history(out)
        assert len(rows) > 5
        assert np.max(np.abs(column(rows, "volume_drift"))) < 1e-10, kind
        assert summary(out)["status"] == "completed"


def test_energy_non_increasing_without_constraint(runs):
    e = column(history(runs["none"]), "energy_helfrich")
    assert np.all(np.diff(e) <= 1e-9 * e[0]), np.diff(e)
    assert e[-1] < e[0]
    assert summary(runs["none"])["energy_monotone"]


def test_global_constraint_holds_area(runs):
    none, glob = history(runs["none"]), history(runs["global"])
    drift_global = np.max(np.abs(column(glob, "area_drift")))
    drift_none = np.max(np.abs(column(none, "area_drift")))
    assert drift_global < 1e-4
    assert drift_none > 10 * drift_global  # the constraint does something measurable
    assert np.any(column(glob, "sigma") != 0.0)


def test_c0_lambda_column_and_paper_units(runs):
    """c0_lambda = C0 V/A every step; held to 1e-6 with exact global area in a closed box (volume
    exact), drifting without; the paper's units from lambda = V/A of the initial state."""
    c0 = 0.1  # SPHERE's model.c0
    for kind in ("global", "none"):
        rows = history(runs[kind])
        lam = column(rows, "volume") / column(rows, "area")
        assert np.allclose(column(rows, "c0_lambda"), c0 * lam, rtol=1e-12)
        units = summary(runs[kind])["paper_units"]
        assert units["lambda"] == pytest.approx(lam[0], rel=1e-12)
        # sphere R = 6: sharp V/A = R/3; the diffuse V and A at R/eps = 6 give 2.27
        assert units["lambda"] == pytest.approx(6.0 / 3.0, rel=0.15)
        assert units["time_unit"] == pytest.approx(lam[0] ** 2, rel=1e-12)  # M = 1
        assert units["t_final"] == pytest.approx(20.0 / lam[0] ** 2, rel=1e-12)
    held = column(history(runs["global"]), "c0_lambda")
    free = column(history(runs["none"]), "c0_lambda")
    assert np.max(np.abs(held / held[0] - 1)) < 1e-6
    assert np.max(np.abs(free / free[0] - 1)) > 1e-5


def test_local_constraint_reduces_area_drift(runs):
    local = np.abs(column(history(runs["local"]), "area_drift"))
    none = np.abs(column(history(runs["none"]), "area_drift"))
    assert local[-1] < none[-1]


def test_unknowns_are_only_what_the_scene_needs(runs, tmp_path):
    n_none = summary(runs["none"])["unknowns"]
    n_global = summary(runs["global"])["unknowns"]
    n_local = summary(runs["local"])["unknowns"]
    assert set(n_none) == {"phi", "Phi", "mu"}
    assert set(n_global) == {"phi", "Phi", "mu", "sigma"} and n_global["sigma"] == 1
    assert set(n_local) == {"phi", "Phi", "mu", "sigma", "a_ref"} and n_local["sigma"] == n_local["phi"]
    # a density field exists only when C0 varies in space
    out = tmp_path / "rho"
    cli("run", runs["none"].parent / "sphere.toml", "--out", out, "--set", "model.density=tip",
        "--set", "model.density_value=1.0", "--set", "model.c0_polymer=0.05", "--set", "time.t_end=0")
    assert any(k.startswith("rho") for k in summary(out)["unknowns"])
    assert summary(out)["unknowns_total"] == 3 * n_none["phi"]


def test_xdmf_every_step_with_stable_names(runs):
    rows = history(runs["none"])
    assert runio.RunOutput(runs["none"]).fields == ["mu", "phi"]
    frames = stored_frames(runs["none"])
    assert len(frames) == len(rows)  # step 0 + every accepted step
    assert [f.t for f in frames] == [float(r["t"]) for r in rows]
    assert all(np.all(np.isfinite(f.values)) for f in frames)
    assert runio.RunOutput(runs["local"]).fields == ["phi", "sigma"]
    for name in ("shape.png", "energy.png", "scene.toml"):
        assert (runs["none"] / name).stat().st_size > 0


def test_summary_keys(runs):
    s = summary(runs["global"])
    for key in ("status", "steps", "t", "wall_s", "ranks", "energy_helfrich_initial",
                "energy_helfrich", "area_initial", "area", "volume_initial", "volume",
                "peak_memory_mb", "unknowns", "parameters", "versions"):
        assert key in s, key
    assert s["t"] == pytest.approx(20.0) and s["ranks"] == 1


def test_t_end_zero_reports_initial_state(sphere_scene, tmp_path):
    cli("run", sphere_scene, "--out", tmp_path / "o", "--set", "time.t_end=0")
    s = summary(tmp_path / "o")
    assert s["steps"] == 0 and s["energy_helfrich"] == s["energy_helfrich_initial"]
    assert len(history(tmp_path / "o")) == 1


def test_snes_failure_at_dt_min_ends_failed_with_last_good_state(sphere_scene, tmp_path):
    out = tmp_path / "fail"
    p = cli("run", sphere_scene, "--out", out, "--set", "solver.max_it=1", "--set", "initial.relax=0",
            "--set", "time.dt=0.5", "--set", "time.dt_min=0.2", check=False)
    assert p.returncode == 1
    s = summary(out)
    assert s["status"] == "failed" and "dt_min" in s["message"]
    assert "Traceback" not in p.stderr
    assert len(stored_frames(out)) == 1  # the initial (last good) state


def test_failure_while_relaxing_the_profile_is_reported(sphere_scene, tmp_path):
    out = tmp_path / "fail"
    p = cli("run", sphere_scene, "--out", out, "--set", "solver.max_it=1", check=False)
    assert p.returncode == 1
    s = summary(out)
    assert s["status"] == "failed" and "relaxing the initial profile" in s["message"]
    assert len(stored_frames(out)) == 1


def test_reservoir_tube_runs_and_pearling_scene_defaults(tmp_path):
    out = tmp_path / "tube"
    cli("run", "tip-pearling", "--out", out, "--set", "geometry.radius=6", "--set", "geometry.length=30",
        "--set", "geometry.domain_length=40", "--set", "geometry.domain_radius=14",
        "--set", "mesh.h=1.0", "--set", "time.t_end=50")
    rows = history(out)
    assert summary(out)["status"] == "completed" and float(rows[-1]["t"]) == pytest.approx(50.0)
    e = column(rows, "energy_helfrich")
    assert e[-1] < e[0]


def test_refuses_non_empty_output(sphere_scene, tmp_path):
    out = tmp_path / "o"
    cli("run", sphere_scene, "--out", out, "--set", "time.t_end=0")
    p = cli("run", sphere_scene, "--out", out, "--set", "time.t_end=0", check=False)
    assert p.returncode == 2 and "not empty" in p.stderr and "--overwrite" in p.stderr
    cli("run", sphere_scene, "--out", out, "--set", "time.t_end=0", "--overwrite")


def test_sigterm_stops_at_a_step_boundary(sphere_scene, tmp_path):
    import signal
    import subprocess
    import sys
    import time
    out = tmp_path / "term"
    proc = subprocess.Popen([sys.executable, "-m", "dolfinx_pearl", "run", str(sphere_scene), "--out",
                             str(out), "--set", "time.t_end=1e9", "--set", "time.dt_max=0.5"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while time.time() < deadline:
        if (out / "history.csv").exists() and len((out / "history.csv").read_text().splitlines()) > 4:
            break
        time.sleep(0.2)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 1, err
    s = summary(out)
    assert s["status"] == "interrupted" and "SIGTERM" in s["message"]
    rows = history(out)
    assert len(stored_frames(out)) == len(rows)  # the last state is in the series
    assert "Traceback" not in err
