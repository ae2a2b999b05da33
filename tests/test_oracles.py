"""Sharp-interface Canham-Helfrich oracles for the reported energy of the initial state.

Sphere of radius R: 8 pi (1 - C0 R / 2)^2; cylinder of radius r, length L: pi L (1 - C0 r)^2 / r
(kappa = 1).  The phase-field energy approaches them as eps -> 0 with the interface resolved.
The initial state is the sampled tanh relaxed for initial.relax = 5 eps^2/M (the default):
without it the sampled profile's spurious discrete Phi gives an energy error growing like
(R/eps)^2 (h/eps)^4 (results/oracles/).  What is left are two terms of opposite sign: the
phase-field profile error O((eps/R)^2) (positive) and the discretisation error of the interface
energy, which depends on h/eps only (about -0.3% for the tube and -0.7% for the sphere at
h = eps/4).  So the error is asserted to fall from the coarsest eps, not step by step.
"""
import math

import pytest

from conftest import cli, summary


def sphere_energy(tmp_path, eps, R=10.0, c0=0.1, h_ratio=0.25, structured=False):
    out = tmp_path / f"s{eps}-{h_ratio}"
    half = R + 5 * eps
    cli("run", "tip-pearling", "--out", out, "--set", "geometry.shape=sphere",
        "--set", "boundary.base=closed", "--set", f"geometry.radius={R}",
        "--set", f"geometry.domain_length={2 * half}", "--set", f"geometry.domain_radius={half}",
        "--set", f"model.eps={eps}", "--set", f"model.c0={c0}", "--set", f"mesh.h={h_ratio * eps}",
        "--set", f"mesh.structured={'true' if structured else 'false'}", "--set", "time.t_end=0")
    return summary(out)["energy_helfrich"], 8 * math.pi * (1 - c0 * R / 2) ** 2


def tube_energy(tmp_path, eps, r=10.0, L=10.0, c0=0.0, h_ratio=0.25, relax=5.0):
    out = tmp_path / f"t{eps}-{h_ratio}"
    cli("run", "tip-pearling", "--out", out, "--set", "geometry.cap=false",
        "--set", "boundary.base=closed", "--set", f"geometry.radius={r}",
        "--set", f"geometry.domain_length={L}", "--set", f"geometry.domain_radius={r + 5 * eps}",
        "--set", f"model.eps={eps}", "--set", f"model.c0={c0}", "--set", f"mesh.h={h_ratio * eps}",
        "--set", f"initial.relax={relax}", "--set", "time.t_end=0")
    return summary(out)["energy_helfrich"], math.pi * L * (1 - c0 * r) ** 2 / r


def _assert_converges(errors):
    assert errors[1.0] < 0.02 and errors[0.5] < 0.02
    assert errors[0.5] < errors[2.0] and errors[1.0] < errors[2.0]


def test_sphere_within_2_percent_and_converges_in_eps(tmp_path):
    errors = {}
    for eps in (2.0, 1.0, 0.5):  # eps/R = 0.2, 0.1, 0.05
        e, oracle = sphere_energy(tmp_path, eps)
        errors[eps] = abs(e / oracle - 1)
    print("sphere", errors)
    _assert_converges(errors)


@pytest.mark.parametrize("c0", [0.0, 0.02])
def test_tube_within_2_percent_and_converges_in_eps(tmp_path, c0):
    errors = {}
    for eps in (2.0, 1.0, 0.5):
        e, oracle = tube_energy(tmp_path / str(c0), eps, c0=c0)
        errors[eps] = abs(e / oracle - 1)
    print("tube", c0, errors)
    _assert_converges(errors)


def test_relaxation_removes_the_spurious_profile_energy(tmp_path):
    """The sampled tanh's error grows as eps/R falls at fixed h/eps; the relaxed one does not."""
    sampled = {eps: tube_energy(tmp_path / f"s{eps}", eps, h_ratio=0.5, relax=0.0) for eps in (1.0, 0.5)}
    relaxed = {eps: tube_energy(tmp_path / f"r{eps}", eps, h_ratio=0.5) for eps in (1.0, 0.5)}
    err = {k: {eps: abs(e / o - 1) for eps, (e, o) in d.items()} for k, d in
           (("sampled", sampled), ("relaxed", relaxed))}
    print(err)
    assert err["sampled"][0.5] > 1.5 * err["sampled"][1.0]  # grows as eps/R falls
    assert err["relaxed"][0.5] < 0.02 and err["relaxed"][1.0] < 0.02
    assert err["relaxed"][0.5] < err["sampled"][0.5] / 4


def test_positive_c0_favours_tubes_and_spheres(tmp_path):
    """phi = -1 inside and C0_H = sqrt(2) C0: a sphere of radius R has zero energy at C0_H = 2/R."""
    e_match, _ = sphere_energy(tmp_path / "a", 1.0, c0=0.2)   # C0 R / 2 = 1
    e_wrong, oracle = sphere_energy(tmp_path / "b", 1.0, c0=-0.2)
    assert e_match < 0.02 * e_wrong
    assert abs(e_wrong / oracle - 1) < 0.02  # 8 pi (1 + 1)^2
