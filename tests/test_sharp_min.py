"""The sharp-interface constrained minimiser of results/constraints/sharp_min.py (the closed tube at
C0 lambda = 0.60 against its sharp minimum) on the case with a known answer: at the area and volume
of a hemisphere the only surface is the hemisphere, energy 4 pi (1 - C0 R/2)^2 (half the sphere's
8 pi (...)^2), reached from a prolate start; at R = 2/C0 that is zero.  The discrete energy of the
exact hemisphere converges at second order in the node spacing."""
import importlib.util
import math
import pathlib

import pytest

# the study's own functions, loaded from its file (results/ is no package)
_SPEC = importlib.util.spec_from_file_location(
    "sharp_min", pathlib.Path(__file__).resolve().parent.parent / "results" / "constraints" / "sharp_min.py")
sharp_min = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(sharp_min)
C0 = 0.0943412


@pytest.mark.parametrize("radius", [15.0, 2.0 / C0])
def test_minimum_at_a_spheres_area_and_volume_is_the_sphere(radius):
    row = sharp_min.sphere_check(C0, radius, 50, m=10)
    start = sharp_min.Curve(sharp_min.half_spheroid(1.3 * radius, 0.85 * radius, 50), 50).energy(C0)[0]
    assert start > row["energy_exact"] + 0.3                 # the prolate start is far from it
    assert row["max_dev_from_sphere"] < 1e-3, row
    assert row["energy_min"] == pytest.approx(row["energy_exact"], abs=2e-3 * (1.0 + row["energy_exact"])), row


def test_exact_hemisphere_energy_converges_second_order():
    err = [abs(sharp_min.Curve(sharp_min.hemisphere(15.0, n), n).energy(C0)[0] - 4 * math.pi * (1 - 7.5 * C0) ** 2)
           for n in (25, 50, 100)]
    assert err[0] / err[1] == pytest.approx(4.0, rel=0.15) and err[1] / err[2] == pytest.approx(4.0, rel=0.15), err
