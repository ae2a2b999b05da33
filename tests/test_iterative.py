"""solver.linear = "gmres-block": GMRES + the block preconditioner of block_pc.py gives the LU
run's solution; the Schur model's factorisation is the cubic it claims to be."""
import numpy as np
import pytest

from conftest import cli, history, short_tube, summary

from dolfinx_pearl.block_pc import schur_factors

# a short stretch of the tiny tube (reservoir base: Dirichlet dofs split off), dt <= 50 where
# GMRES converges to 1e-8 well within its iteration limit
TUBE = short_tube("tube-gmres", """
t_end = 200.0
dt = 1.0
dt_max = 50.0
""")


@pytest.mark.parametrize("tau, eps, c, a0", [(2.0, 1.0, 2.0, 1.0), (2e5, 1.0, 2.0, 1.0),
                                             (0.1, 1.0, 2.0, 1.0), (50.0, 0.7, 1.8, 1.5)])
def test_schur_factors_reproduce_the_cubic(tau, eps, c, a0):
    r, scale = schur_factors(tau, eps, c, a0)
    x = np.logspace(-6, 3, 50)
    p = a0 + tau * x * (eps ** 2 * x + c) ** 2
    q = scale * np.prod([x + ri for ri in r], axis=0)
    assert all(ri > 0 for ri in r)
    if tau >= 27 * eps ** 2 / (4 * c ** 3):   # three real roots: exact
        assert np.allclose(q, p, rtol=1e-10)
    else:                                      # complex pair -> (x + |z|)^2: within 4x, above
        assert np.all(q >= p * (1 - 1e-12)) and np.all(q <= 4 * p)


def _compare(tmp_path, scene_text, name, *extra, bordered=False):
    scene = tmp_path / f"{name}.toml"
    scene.write_text(scene_text)
    runs = {}
    for linear in ("lu", "gmres-block"):
        out = tmp_path / f"{name}-{linear}"
        cli("run", scene, "--set", f"solver.linear={linear}", *extra, "--out", out)
        runs[linear] = (history(out), summary(out))
    (h_lu, _), (h_it, s_it) = runs["lu"], runs["gmres-block"]
    per_newton = (sum(int(r["linear_its"]) for r in h_it) / sum(int(r["newton_its"]) for r in h_it))
    assert s_it["status"] == "completed" and s_it["parameters"]["solver"]["linear"] == "gmres-block"
    # the same steps (same Newton counts decide dt), GMRES really iterated (bordered: the
    # GMRES solves are inside the block elimination; the outer solve counts one per Newton step)
    assert [r["dt"] for r in h_it] == [r["dt"] for r in h_lu]
    if not bordered:
        assert sum(int(r["linear_its"]) for r in h_it) > 5 * sum(int(r["newton_its"]) for r in h_it)
    for a, b in zip(h_lu, h_it):
        for key in ("energy_helfrich", "area", "volume"):
            assert float(b[key]) == pytest.approx(float(a[key]), rel=1e-7, abs=1e-12), key
    return per_newton


def test_gmres_block_matches_lu_on_the_sphere(tmp_path, sphere_scene):
    # dt <= 6 here: the preconditioner keeps GMRES short (measured 43 per Newton iteration;
    # a Schur model that misses the sixth-order term or the elimination takes 400+ or fails)
    assert _compare(tmp_path, sphere_scene.read_text(), "sphere") < 80


def test_gmres_block_matches_lu_with_the_global_multiplier(tmp_path, sphere_scene):
    _compare(tmp_path, sphere_scene.read_text(), "sphere-global", "--set",
             "model.area_constraint=global", bordered=True)


def test_gmres_block_matches_lu_on_a_tube_with_reservoir(tmp_path):
    _compare(tmp_path, TUBE, "tube")


def test_gmres_block_with_local_multiplier_is_a_clean_error(tmp_path, sphere_scene):
    p = cli("run", sphere_scene, "--set", "solver.linear=gmres-block",
            "--set", "model.area_constraint=local", "--out", tmp_path / "x", check=False)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("dolfinx_pearl: error: solver.linear=gmres-block")


def test_gmres_block_on_two_ranks_matches_serial_lu(tmp_path):
    """Global index sets and parallel AMG: mpirun -n 2 gives the serial LU run."""
    scene = tmp_path / "tube.toml"
    scene.write_text(TUBE)
    cli("run", scene, "--out", tmp_path / "lu")
    cli("run", scene, "--set", "solver.linear=gmres-block", "--out", tmp_path / "it2", ranks=2)
    h_lu, h_it = history(tmp_path / "lu"), history(tmp_path / "it2")
    assert summary(tmp_path / "it2")["ranks"] == 2
    assert [r["dt"] for r in h_it] == [r["dt"] for r in h_lu]
    for a, b in zip(h_lu, h_it):
        assert float(b["energy_helfrich"]) == pytest.approx(float(a["energy_helfrich"]), rel=1e-7)
