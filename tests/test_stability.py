"""Fixed-dt stability at the largest dt of the matrix, 1e5 (results/stability/ has the rest).

* h = eps: backward Euler takes 1e5 steps on the pearling tube; no step may raise the energy and
  nothing written may be NaN.  (BDF2 takes its first step, a BE one, but not its first BDF2
  step: it must stop cleanly, without an energy rise.)
* h = eps/2 (the matrix's base case): BE cannot take the first 1e5 step (the solution branch
  through phi_n folds near dt ~ 1e3, results/stability/README); the run must stop cleanly
  (exit 1, status failed, the initial state kept) and write no NaN.
The second-order scheme (time.scheme = "bdf2", another branch) is checked the same way once the
key exists in this checkout.
"""
import math

import numpy as np
import pytest

from dolfinx_pearl import scenes

from conftest import cli, history, stored_frames, summary

# the stability base case at h = eps (a second per run)
TUBE = """
[scene]
name = "stability-tube"
[geometry]
shape = "tube"
radius = 5.0
length = 20.0
domain_length = 30.0
domain_radius = 12.0
[mesh]
h = {h}
h_far = {h}
structured = true
[model]
eps = 1.0
c0 = "0.68/lambda"
[output]
progress = false
"""

SCHEMES = ["be"] + (["bdf2"] if "scheme" in scenes.PDE_SCHEMA["time"] else [])
LARGEST_DT = 1e5


def fixed_dt_run(tmp_path, scheme, dt, steps, h):
    scene = tmp_path / "tube.toml"
    scene.write_text(TUBE.replace("{h}", str(h)))
    keys = [f"time.dt={dt}", f"time.dt_min={dt}", f"time.dt_max={dt}", f"time.t_end={steps * dt}"]
    if "scheme" in scenes.PDE_SCHEMA["time"]:
        keys.append(f'time.scheme="{scheme}"')
    if "adaptive" in scenes.PDE_SCHEMA["time"]:
        keys.append('time.adaptive="fixed"')
    if "energy_guard" in scenes.PDE_SCHEMA["time"]:
        keys.append("time.energy_guard=false")   # the scheme's own energy behaviour
    out = tmp_path / "run"
    args = ["run", scene, "--out", out]
    for k in keys:
        args += ["--set", k]
    return cli(*args, check=False), out


def assert_no_nan_written(out):
    for row in history(out):
        for key, value in row.items():
            try:
                x = float(value)
            except ValueError:
                continue
            assert math.isfinite(x), f"history.csv {key} = {value}"
    text = (out / "summary.json").read_text()
    assert "NaN" not in text and "Infinity" not in text
    stored = stored_frames(out)
    assert stored, "no phi stored"
    assert all(np.all(np.isfinite(f.values)) for f in stored)


def assert_energy_non_increasing(out):
    e = [float(r["energy_helfrich"]) for r in history(out)]
    rises = [(b - a) / abs(a) for a, b in zip(e, e[1:])]
    assert max(rises, default=0.0) <= 1e-9, rises


@pytest.mark.parametrize("scheme", SCHEMES)
def test_no_energy_increase_at_the_largest_dt(tmp_path, scheme):
    proc, out = fixed_dt_run(tmp_path, scheme, LARGEST_DT, steps=3, h=1.0)
    s = summary(out)
    if scheme == "be" or s["status"] == "completed":
        # BE takes these steps (measured); a scheme that takes them must not gain energy
        assert proc.returncode == 0, proc.stdout[-2000:]
        assert s["status"] == "completed" and s["steps"] == 3 and s["rejected_steps"] == 0
        assert s["energy_helfrich"] < s["energy_helfrich_initial"]
    else:
        # bdf2 takes the BE first step, not the BDF2 second one (results/stability/): a clean stop
        assert proc.returncode == 1 and s["status"] == "failed" and "dt_min" in s["message"]
    assert_energy_non_increasing(out)
    assert_no_nan_written(out)


@pytest.mark.parametrize("scheme", SCHEMES)
def test_unreachable_step_at_the_largest_dt_stops_cleanly_without_nan(tmp_path, scheme):
    proc, out = fixed_dt_run(tmp_path, scheme, LARGEST_DT, steps=3, h=0.5)
    s = summary(out)
    if s["status"] == "completed":   # a scheme that does take these steps must not gain energy
        assert proc.returncode == 0 and s["steps"] == 3
    else:
        assert proc.returncode == 1 and s["status"] == "failed", proc.stderr[-2000:]
        assert "dt_min" in s["message"] and "Traceback" not in proc.stderr
        assert [int(r["step"]) for r in history(out)] == [0]   # the initial state is kept
    assert_energy_non_increasing(out)
    assert_no_nan_written(out)



DISSOLVING = ['model.c0="4/lambda"', "time.t_end=3000", "time.dt_max=300"]


def test_dissolving_membrane_stops_with_status_failed(tmp_path):
    # eps C0 = 1.6 on this tube: the uniform mixture phi = mean(phi) has less energy than the
    # membrane, and the inside phase disappears (results/stability/, case c0-4)
    scene = tmp_path / "tube.toml"
    scene.write_text(TUBE.replace("{h}", "1.0"))
    args = ["run", scene, "--out", tmp_path / "run"]
    for k in DISSOLVING:
        args += ["--set", k]
    proc = cli(*args, check=False)
    s = summary(tmp_path / "run")
    assert proc.returncode == 1 and s["status"] == "failed", proc.stdout[-2000:]
    assert "dissolved" in s["message"] and s["t"] < 3000
    assert_no_nan_written(tmp_path / "run")


def test_failed_profile_relaxation_stops_cleanly_on_a_tube(tmp_path):
    # one Newton iteration per step cannot converge, so relaxing the initial profile fails
    # before any state is recorded; a tube run then has no pearl snapshots to plot (this
    # crashed with a traceback and left summary.json "running"; so did a failed initial solve)
    scene = tmp_path / "tube.toml"
    scene.write_text(TUBE.replace("{h}", "1.0"))
    out = tmp_path / "run"
    proc = cli("run", scene, "--out", out, "--set", "solver.max_it=1", check=False)
    assert "Traceback" not in proc.stderr, proc.stderr[-2000:]
    s = summary(out)
    assert proc.returncode == 1 and s["status"] == "failed"
    assert "relaxing the initial profile failed" in s["message"] and s["steps"] == 0
    stored = stored_frames(out)   # the last good state is kept
    assert len(stored) == 1 and np.all(np.isfinite(stored[0].values))
    assert "NaN" not in (out / "summary.json").read_text()
