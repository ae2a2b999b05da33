"""The base boundary conditions against sharp-interface truth.

An uncapped tube spanning the domain (no cap, no pearls) with spontaneous curvature C0_H:
its Canham-Helfrich energy per length, pi (1 - C0_H r)^2 / r, vanishes at r = 1 / C0_H.

* ``open`` base (mu = 0 only): lumen volume flows out until the tube sits at that zero-energy,
  zero-pressure radius -- whatever r0 it started from.
* ``closed`` base: no flux anywhere, so the volume, and with it the radius, cannot change.
"""
import math

import pytest

from conftest import cli, history, summary

OPEN_TUBE = """
[scene]
name = "open-tube"
[geometry]
shape = "tube"
radius = 6.0
cap = false
domain_length = 10.0
domain_radius = 12.0
[mesh]
h = 0.5
h_far = 1.0
structured = true
[model]
eps = 1.0
c0 = 0.2
[boundary]
base = "{base}"
[time]
t_end = 4.0e4
dt = 1.0
dt_max = 4.0e3
[output]
progress = false
pearls = false
"""
LENGTH, C0_H = 10.0, 0.2


def run_tube(tmp_path, base):
    f = tmp_path / f"{base}.toml"
    f.write_text(OPEN_TUBE.format(base=base))
    out = tmp_path / base
    cli("run", f, "--out", out)
    assert summary(out)["status"] == "completed"
    return history(out)


def volume_radius(row):
    """Radius of the cylinder with the enclosed (phi < 0) volume of this step."""
    return math.sqrt(float(row["volume"]) / (math.pi * LENGTH))


def test_open_base_relaxes_tube_to_zero_energy_radius(tmp_path):
    rows = run_tube(tmp_path, "open")
    e0, e1 = float(rows[0]["energy_helfrich"]), float(rows[-1]["energy_helfrich"])
    # the sampled start is the r0 = 6 cylinder: pi L (1 - 1.2)^2 / 6 = 0.209 (diffuse: within 10 %)
    assert e0 == pytest.approx(math.pi * LENGTH * (1 - C0_H * 6.0) ** 2 / 6.0, rel=0.1)
    assert e1 < 1e-3 * e0
    # r -> 1/C0_H = 5, up to the O(eps) offset of the volume-equivalent radius of a diffuse wall
    assert volume_radius(rows[-1]) == pytest.approx(1.0 / C0_H, rel=0.05)
    assert volume_radius(rows[0]) == pytest.approx(6.0, rel=0.05)


def test_closed_base_keeps_the_volume(tmp_path):
    rows = run_tube(tmp_path, "closed")
    v = [float(r["volume"]) for r in rows]
    assert max(abs(x - v[0]) for x in v) < 1e-10 * v[0]
    # no flux: the tube cannot reach its zero-energy radius, the energy stays well above zero
    assert float(rows[-1]["energy_helfrich"]) > 0.5 * float(rows[0]["energy_helfrich"])


def test_open_base_needs_a_tube(tmp_path):
    p = cli("run", "tip-pearling", "--set", "geometry.shape=\"sphere\"", "--set", "geometry.radius=10",
            "--set", "boundary.base=\"open\"", "--out", tmp_path / "x", check=False)
    assert p.returncode == 2 and "boundary.base=open needs geometry.shape=tube" in p.stderr
    assert "Traceback" not in p.stderr
