"""Sharp-interface Canham-Helfrich oracles for the reported energy of the initial state.

Sphere of radius R: 8 pi (1 - C0 R / 2)^2; cylinder of radius r, length L: pi L (1 - C0 r)^2 / r
(kappa = 1).  The phase-field energy approaches them as eps -> 0 with the interface resolved.
The structured mesh is used because its P1 Laplacian is consistent (see model.py).
"""
import math

import pytest

from conftest import cli, summary


def sphere_energy(tmp_path, eps, R=10.0, c0=0.1, h_ratio=0.25, structured=True):
    out = tmp_path / f"s{eps}-{h_ratio}"
    half = R + 5 * eps
    cli("run", "tip-pearling", "--out", out, "--set", "geometry.shape=sphere",
        "--set", "boundary.base=closed", "--set", f"geometry.radius={R}",
        "--set", f"geometry.domain_length={2 * half}", "--set", f"geometry.domain_radius={half}",
        "--set", f"model.eps={eps}", "--set", f"model.c0={c0}", "--set", f"mesh.h={h_ratio * eps}",
        "--set", f"mesh.structured={'true' if structured else 'false'}", "--set", "time.t_end=0")
    return summary(out)["energy_helfrich"], 8 * math.pi * (1 - c0 * R / 2) ** 2


def tube_energy(tmp_path, eps, r=10.0, L=10.0, c0=0.0, h_ratio=0.25):
    out = tmp_path / f"t{eps}-{h_ratio}"
    cli("run", "tip-pearling", "--out", out, "--set", "geometry.cap=false",
        "--set", "boundary.base=closed", "--set", f"geometry.radius={r}",
        "--set", f"geometry.domain_length={L}", "--set", f"geometry.domain_radius={r + 5 * eps}",
        "--set", f"model.eps={eps}", "--set", f"model.c0={c0}", "--set", f"mesh.h={h_ratio * eps}",
        "--set", "mesh.structured=true", "--set", "time.t_end=0")
    return summary(out)["energy_helfrich"], math.pi * L * (1 - c0 * r) ** 2 / r


def test_sphere_within_2_percent_and_converges_in_eps(tmp_path):
    energy = sphere_energy
    errors = {}
    for eps in (2.0, 1.0, 0.5):  # eps/R = 0.2, 0.1, 0.05
        e, oracle = energy(tmp_path, eps)
        errors[eps] = abs(e / oracle - 1)
    print("sphere", errors)
    assert errors[1.0] < 0.02 and errors[0.5] < 0.02
    # At fixed h/eps the error is the O((eps/R)^2) profile error plus a discretisation error
    # that depends on h/eps only (about -0.6% for the sphere at h = eps/4, of opposite sign), so
    # the decrease is asserted from the coarsest eps, not step by step.
    assert errors[0.5] < errors[2.0] and errors[1.0] < errors[2.0]


@pytest.mark.parametrize("c0", [0.0, 0.02])
def test_tube_within_2_percent(tmp_path, c0):
    # eps / r = 0.1, h = eps / 4.  (At fixed h/eps the sampled tanh profile carries a spurious
    # flat-interface energy that grows like 1/eps^2 relative to the bending energy, so for the
    # tube the error does not fall as eps falls at fixed h/eps: see results/oracles/.)
    e, oracle = tube_energy(tmp_path, 1.0, c0=c0)
    print("tube", c0, e, oracle)
    assert abs(e / oracle - 1) < 0.02


def test_positive_c0_favours_tubes_and_spheres(tmp_path):
    """phi = -1 inside and C0_H = sqrt(2) C0: a sphere of radius R has zero energy at C0_H = 2/R."""
    e_match, _ = sphere_energy(tmp_path / "a", 1.0, c0=0.2)   # C0 R / 2 = 1
    e_wrong, oracle = sphere_energy(tmp_path / "b", 1.0, c0=-0.2)
    assert e_match < 0.02 * e_wrong
    assert abs(e_wrong / oracle - 1) < 0.02  # 8 pi (1 + 1)^2
