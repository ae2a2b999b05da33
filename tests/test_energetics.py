"""Tests for dolfinx_pearl.energetics (sharp-interface Fig. 4c of Campelo & Hernandez-Machado 2007)."""
import json
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from dolfinx_pearl import energetics as en, scenes

TWO_THIRDS = 2.0 / 3.0
INTEGER_VARIANTS = ("paper", "optimised")


# ----------------------------------------------------------------- basic formulas
def test_sphere_energy_values():
    c0 = np.array([0.3, 2.0 / 3.0, 1.0, 2.5])
    np.testing.assert_allclose(en.helfrich_sphere_energy(2.0 / c0, c0), 0.0, atol=1e-13)
    # kappa/2 (2/R - c0)^2 4 pi R^2 computed independently
    R = np.array([0.5, 3.0, 7.0])
    np.testing.assert_allclose(en.helfrich_sphere_energy(R, 1.0), 0.5 * (2 / R - 1.0) ** 2 * 4 * np.pi * R**2)
    assert en.helfrich_sphere_energy(3.0, 1.0) == pytest.approx(2.0 * np.pi)
    np.testing.assert_allclose(en.helfrich_sphere_energy(R, 0.0), 8.0 * np.pi)   # scale invariant
    assert en.helfrich_sphere_energy(R, 1.0).shape == (3,)


def test_cylinder_energy_values():
    c0 = np.array([0.25, 0.5, 2.0])
    np.testing.assert_allclose(en.helfrich_cylinder_energy(1.0 / c0, 10.0, c0), 0.0, atol=1e-13)
    assert en.helfrich_cylinder_energy(2.0, 5.0, 1.0) == pytest.approx(2.5 * np.pi)
    assert en.helfrich_cylinder_energy(2.0, 5.0, 0.0) == pytest.approx(np.pi * 5.0 / 2.0)
    # lambda = r/2 for a cylinder: zero energy at c0*lambda = 1/2
    r = 2.0
    assert en.helfrich_cylinder_energy(r, 1.0, 0.5 / (r / 2)) == pytest.approx(0.0, abs=1e-14)


def test_homogeneous_chain_is_zero_energy_at_two_thirds():
    assert en.homogeneous_energy(TWO_THIRDS, 8) == pytest.approx(0.0, abs=1e-12)
    A, V = en.total_area_volume(8)
    assert V / A == pytest.approx(1.0)                  # lambda = 1
    assert en.homogeneous_energy(1.0, 8) == pytest.approx(8 * 2 * np.pi)


# ----------------------------------------------------------------- inhomogeneous configurations
@pytest.mark.parametrize("N", [2, 3, 8, 64])
def test_family_satisfies_constraints(N):
    n, r, R = en.inhomogeneous_family(N, 20 * N)
    da, dv = en.constraint_residuals(n, r, R, N)
    assert np.max(np.abs(da)) < 1e-10 and np.max(np.abs(dv)) < 1e-10
    assert n[0] == N                        # n >= N is needed for a non-trivial solution
    assert np.all(r < en.R_HOM) and np.all(R > en.R_HOM)
    assert np.all(np.diff(r) < 0)           # r_s(n) decreasing -> 'closest to 2/c0' is well defined


def test_no_inhomogeneous_solution_below_N():
    """With n = N-1 small + 1 large, the volume along the area constraint is >= V, = V only at r = R."""
    N = 8
    n = N - 1
    x = np.linspace(1e-3, np.sqrt(N / n) - 1e-9, 20001)
    f = n * x**3 + (N - n * x**2) ** 1.5 - N
    assert np.all(f >= -1e-12)
    assert abs(x[np.argmin(f)] - 1.0) < 1e-3


@pytest.mark.parametrize("variant", en.VARIANTS)
@pytest.mark.parametrize("dc0", [0.05, 0.3, 0.9])
def test_delta_energy_configuration_consistent(variant, dc0):
    N = 8
    c0 = TWO_THIRDS + dc0
    d = en.delta_energy(c0, N, variant)
    da, dv = en.constraint_residuals(d["n_small"], d["r_s"], d["R_L"], N)
    assert abs(da) < 1e-10 and abs(dv) < 1e-10
    E_inh = d["n_small"] * en.helfrich_sphere_energy(d["r_s"], c0) + en.helfrich_sphere_energy(d["R_L"], c0)
    assert d["E_inh"] == pytest.approx(float(E_inh), rel=1e-12)
    assert d["dE"] == pytest.approx(d["E_hom"] - d["E_inh"], rel=1e-12, abs=1e-12)
    # sum R^2 is fixed by the area, so dE = 8 pi [(N - M) + c0 (sum R_inh - 3N)]
    M = d["n_small"] + 1
    S = d["n_small"] * d["r_s"] + d["R_L"]
    assert d["dE"] == pytest.approx(8 * np.pi * ((N - M) + c0 * (S - 3 * N)), rel=1e-9, abs=1e-9)
    if variant != "optimised":
        assert d["r_s"] == pytest.approx(2.0 / c0, rel=0.1)      # near-Helfrich small spheres
    if variant == "continuum":
        assert d["r_s"] == pytest.approx(2.0 / c0, rel=1e-12)
    else:
        assert isinstance(d["n_small"], int)


def test_paper_variant_picks_closest_radius():
    N = 8
    n, r, _ = en.inhomogeneous_family(N, 500)
    for c0 in np.linspace(0.7, 1.6, 2001):
        d = en.delta_energy(c0, N, "paper")
        assert d["n_small"] == int(n[np.argmin(np.abs(r - 2.0 / c0))])


@pytest.mark.parametrize("N", [8, 50])
def test_paper_crossings_match_scan(N):
    """Exact sign changes of the (sawtooth) paper variant against a dense scan of delta_energy."""
    c_max = TWO_THIRDS + 0.8
    cr = [(c, s) for c, s in en.paper_crossings(N, c_max)]
    cs = np.linspace(TWO_THIRDS + 1e-9, c_max, 40001)
    dE = np.array([en.delta_energy(c, N, "paper")["dE"] for c in cs])
    pos = dE > 0
    k = np.nonzero(pos[1:] != pos[:-1])[0]
    assert len(k) == len(cr) >= 1
    h = cs[1] - cs[0]
    for (c, s), j in zip(cr, k):
        assert s == (1 if pos[j + 1] else -1)
        assert cs[j] - 1e-12 <= c <= cs[j + 1] + 1e-12 and cs[j + 1] - cs[j] <= h * 1.0001


@pytest.mark.parametrize("N", [2, 8, 30])
def test_optimised_is_brute_force_minimum(N):
    n, r, R = en.inhomogeneous_family(N, 3000)
    for c0 in [0.7, 0.95, 1.3, 2.0]:
        E = n * en.helfrich_sphere_energy(r, c0) + en.helfrich_sphere_energy(R, c0)
        d = en.delta_energy(c0, N, "optimised")
        assert d["E_inh"] == pytest.approx(E.min(), rel=1e-12)
        assert d["n_small"] == int(n[np.argmin(E)])


@pytest.mark.parametrize("N", [2, 8, 64])
def test_optimised_not_above_paper(N):
    for c0 in TWO_THIRDS + np.linspace(0.0, 1.0, 41):
        e_opt = en.delta_energy(c0, N, "optimised")["E_inh"]
        e_pap = en.delta_energy(c0, N, "paper")["E_inh"]
        assert e_opt <= e_pap * (1 + 1e-12)


# ----------------------------------------------------------------- physics of Fig. 4c
@pytest.mark.parametrize("variant", en.VARIANTS)
def test_homogeneous_stable_just_above_two_thirds(variant):
    for dc0 in [1e-3, 0.01, 0.05, 0.15]:
        assert en.delta_energy(TWO_THIRDS + dc0, 8, variant)["dE"] < 0.0


def test_delta_energy_at_two_thirds():
    for v in INTEGER_VARIANTS:
        d = en.delta_energy(TWO_THIRDS, 8, v)
        assert d["E_hom"] == pytest.approx(0.0, abs=1e-12) and d["dE"] < -1.0
    d = en.delta_energy(TWO_THIRDS, 8, "continuum")
    assert d["dE"] == pytest.approx(0.0, abs=1e-9) and d["n_small"] == pytest.approx(7.0)


@pytest.mark.parametrize("variant", en.VARIANTS)
def test_critical_c0_exists_and_is_a_sign_change(variant):
    N = 8
    c = en.critical_c0(N, variant)
    assert TWO_THIRDS < c < 1.5
    assert en.delta_energy(c * (1 - 1e-7), N, variant)["dE"] < 0.0
    assert en.delta_energy(c * (1 + 1e-7), N, variant)["dE"] > 0.0
    assert en.delta_energy(TWO_THIRDS + 2.0, N, variant)["dE"] > 0.0


@pytest.mark.parametrize("variant", en.VARIANTS)
def test_critical_c0_matches_brute_force_scan(variant):
    """The exact piece walks / bound-based searches against a plain scan of delta_energy."""
    N = 8
    cs = TWO_THIRDS + np.linspace(1e-6, 1.0, 4001)
    dE = np.array([en.delta_energy(c, N, variant)["dE"] for c in cs])
    first = np.argmax(dE > 0)
    assert dE[first] > 0 and np.all(dE[:first] <= 0)
    assert cs[first - 1] <= en.critical_c0(N, variant) <= cs[first]


@pytest.mark.parametrize("N", [2, 8, 16, 64, 500])
def test_continuum_closed_form(N):
    assert en.critical_c0(N, "continuum") == pytest.approx(TWO_THIRDS * (1 + N ** -0.25), rel=1e-9)
    assert en.critical_c0_continuum_exact(N) == pytest.approx(TWO_THIRDS * (1 + N ** -0.25))


def test_paper_equals_continuum_when_n_is_integer():
    """N = 16: at the continuum critical point n = (N - sqrt N)(1 + N^-1/4)^2 = 27 is an integer."""
    assert en.critical_c0(16, "paper") == pytest.approx(1.0, abs=1e-9)
    assert en.delta_energy(1.0 + 1e-9, 16, "paper")["n_small"] == 27


def test_reference_numbers_N8():
    assert en.critical_c0(8, "optimised") == pytest.approx(0.954772, abs=1e-6)
    assert en.critical_c0(8, "paper") == pytest.approx(1.059839, abs=1e-6)
    assert en.critical_c0(8, "continuum") == pytest.approx(1.063069, abs=1e-6)
    cr = en.paper_crossings(8)
    assert [s for _, s in cr] == [1, -1, 1] and cr[0][0] == pytest.approx(en.critical_c0(8, "paper"))


@pytest.mark.parametrize("variant", ["optimised", "continuum"])
def test_critical_c0_decreasing_in_N(variant):
    c = np.array([en.critical_c0(N, variant) for N in range(2, 65)])
    assert np.all(np.diff(c) < 0)
    assert np.all(c > TWO_THIRDS)


@pytest.mark.parametrize("variant", en.VARIANTS)
def test_critical_c0_approaches_two_thirds(variant):
    d = {N: en.critical_c0(N, variant) - TWO_THIRDS for N in (2, 4, 8, 16, 32, 64, 1024)}
    vals = [d[N] for N in sorted(d)]
    assert all(a > b for a, b in zip(vals, vals[1:]))       # also for 'paper' on this coarse set
    assert d[64] < d[8]
    assert d[1024] < 0.15 and d[1024] < 0.5 * d[8]


# ----------------------------------------------------------------- driver
def test_run_energetics(tmp_path):
    params = scenes.resolve({"scene": {"kind": "energetics"}, "energetics": dict(
        n_spheres=8, dc0_max=0.5, n_points=41, n_range=[2, 12])}).energetics
    summary = en.run_energetics(params, tmp_path)
    for f in ("delta_energy.csv", "critical_c0_vs_N.csv", "delta_energy.png", "critical_c0_vs_N.png"):
        assert (tmp_path / f).stat().st_size > 0
    json.dumps(summary)                                     # serialisable
    for v in en.VARIANTS:
        assert summary["critical_c0"][v] == pytest.approx(en.critical_c0(8, v))
    assert summary["N_series"]["N"] == list(range(2, 13))
    data = np.genfromtxt(tmp_path / "delta_energy.csv", delimiter=",", names=True)
    assert data.shape == (41,)
    assert data["dc0"][-1] == pytest.approx(0.5)
    np.testing.assert_allclose(data["c0"], TWO_THIRDS + data["dc0"], rtol=1e-10)
    i = 25
    assert data["dE_optimised"][i] == pytest.approx(en.delta_energy(data["c0"][i], 8, "optimised")["dE"], rel=1e-9)
    crit = np.genfromtxt(tmp_path / "critical_c0_vs_N.csv", delimiter=",", names=True)
    assert crit["c0c_paper"][crit["N"] == 8][0] == pytest.approx(summary["critical_c0"]["paper"], rel=1e-10)


def test_module_does_not_import_fem_stack():
    path = pathlib.Path(en.__file__)
    code = ("import importlib.util, sys\n"
            f"spec = importlib.util.spec_from_file_location('energetics', {str(path)!r})\n"
            "m = importlib.util.module_from_spec(spec); spec.loader.exec_module(m)\n"
            "m.delta_energy(1.0); m.critical_c0(8, 'optimised')\n"
            "bad = [k for k in ('dolfinx', 'ufl', 'petsc4py', 'gmsh', 'scipy', 'mpi4py') if k in sys.modules]\n"
            "assert not bad, bad\n")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_energetics_scene_runs_from_the_cli_without_a_mesh(tmp_path):
    """The shipped scene goes through the normal CLI and never imports the mesh/FEM stack."""
    import json
    import subprocess
    import sys
    code = ("import sys, runpy; sys.argv = ['dolfinx_pearl', 'run', 'energetics', '--out', sys.argv[1]]\n"
            "try:\n    runpy.run_module('dolfinx_pearl', run_name='__main__')\n"
            "except SystemExit as e:\n    assert not e.code, e.code\n"
            "bad = [k for k in ('dolfinx', 'gmsh', 'dolfinx_pearl.domain', 'dolfinx_pearl.model') if k in sys.modules]\n"
            "assert not bad, bad\n")
    out = tmp_path / "en"
    subprocess.run([sys.executable, "-c", code, str(out)], check=True)
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "completed" and "unknowns" not in s
    assert 0.9 < s["critical_c0"]["optimised"] < s["critical_c0"]["paper"] < 1.1
    assert (out / "delta_energy.png").exists() and (out / "critical_c0_vs_N.csv").exists()
