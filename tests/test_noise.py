"""Thermal noise (model.kT, noise.py): the discrete fluctuation-dissipation covariance, the same
noise on 1 and 2 ranks and after --restart, no energy guard, and the equilibrium height spectrum
of a flat membrane against equipartition."""
import math

import numpy as np
import pytest

from conftest import SPHERE, cli, history, summary
from dolfinx_pearl import fluctuations as fl
from dolfinx_pearl import scenes


def build(scene):
    from mpi4py import MPI
    from dolfinx_pearl import simulation
    return simulation.Simulation.from_scene(scene, MPI.COMM_SELF)


def small_sphere(tmp_path, *overrides):
    f = tmp_path / "sphere.toml"
    f.write_text(SPHERE)
    return scenes.load(f, list(overrides))


def test_noise_covariance_is_2T_dt_times_the_weighted_stiffness_matrix(tmp_path):
    """The random load b_j = int w (dt xi).grad v_j of the dynamics row, sampled over 3000 steps'
    draws on an axisymmetric mesh (weight 2 pi r), has the covariance 2 T dt K with
    K = M int w grad v_i.grad v_j (assembled by UFL) and T = kT / helfrich_scale(eps): the
    condition for the Boltzmann distribution of the discrete energy.  Each diagonal entry is
    estimated to sqrt(2/3000) = 2.6 %."""
    import ufl
    from dolfinx import fem
    from dolfinx.fem import petsc as fem_petsc
    from dolfinx_pearl.shapes import helfrich_scale
    kT, dt, M = 0.01, 0.7, 1.3
    sim = build(small_sphere(tmp_path, f"model.kT={kT}", f"model.mobility={M}", "time.adaptive=fixed"))
    model, noise = sim.model, sim.model.noise
    V = model.sub_maps[0][0]
    v, u = ufl.TestFunction(V), ufl.TrialFunction(V)
    load = fem.form(model._integral(ufl.inner(noise.flux(), ufl.grad(v))))
    K = fem_petsc.assemble_matrix(fem.form(model._integral(M * ufl.inner(ufl.grad(u), ufl.grad(v)))))
    K.assemble()
    expected = 2.0 * kT / helfrich_scale(1.0) * dt * K.convert("dense").getDenseArray()
    samples = []
    for step in range(1, 3001):
        noise.draw(step, dt)
        samples.append(fem.assemble_vector(load).array.copy())
    C = np.cov(np.array(samples).T, bias=True)
    ratio = np.diag(C) / np.diag(expected)
    assert abs(ratio.mean() - 1) < 0.01 and np.max(np.abs(ratio - 1)) < 0.15, (ratio.mean(), ratio.min(), ratio.max())
    pattern = (expected != 0) & ~np.eye(len(C), dtype=bool)
    assert C[pattern].sum() / expected[pattern].sum() == pytest.approx(1.0, abs=0.03)
    # outside K's pattern (vertices sharing no cell) the loads are uncorrelated: each sample
    # correlation ~ N(0, 1/3000), the largest of ~10^6 below 5.5 sigma = 0.10
    d = np.sqrt(np.diag(expected))
    assert np.abs(C / np.outer(d, d))[expected == 0].max() < 0.12
    # the normals of one step do not depend on the order of the draws (counter-based)
    noise.draw(17, dt)
    again = fem.assemble_vector(load).array.copy()
    assert np.array_equal(again, samples[16])


def test_nothing_is_built_at_kT_zero(tmp_path):
    sim = build(small_sphere(tmp_path))
    assert sim.model.noise is None
    assert sim.start_stepping(1.0).noise is None


@pytest.mark.parametrize("bad", ["time.scheme=bdf2", "time.adaptive=error", "model.degree=2"])
def test_noise_refuses_schemes_it_is_not_balanced_for(sphere_scene, tmp_path, bad):
    p = cli("run", sphere_scene, "--out", tmp_path / "out", "--set", "model.kT=0.1", "--set", bad,
            check=False)
    assert p.returncode == 2 and p.stderr.strip().startswith("dolfinx_pearl: error: model.kT > 0 needs")
    assert not (tmp_path / "out").exists()


FLAT = [a for s in fl.flat_scene_overrides(10.47, 12.0, 1e-3, t_end=200, dt=20) for a in ("--set", s)]


def test_same_seed_same_noise_on_two_ranks_and_after_restart(tmp_path):
    """A noisy flat membrane: serial and mpirun -n 2 agree to solver tolerance, a run stopped
    after 4 steps and restarted continues bit for bit, and the energy goes up without a single
    rejected step (no energy guard).  Another seed gives another run."""
    cli("run", "tip-pearling", *FLAT, "--out", tmp_path / "n1")
    cli("run", "tip-pearling", *FLAT, "--out", tmp_path / "n2", ranks=2)
    cli("run", "tip-pearling", *FLAT, "--set", "time.max_steps=4", "--out", tmp_path / "r")
    cli("run", "--restart", tmp_path / "r", "--set", "time.max_steps=0")
    cli("run", "tip-pearling", *FLAT, "--set", "initial.seed=2", "--out", tmp_path / "s2")
    energy = {k: np.array([float(r["energy_helfrich"]) for r in history(tmp_path / k)])
              for k in ("n1", "n2", "r", "s2")}
    assert len(energy["n1"]) == 11 and summary(tmp_path / "n2")["ranks"] == 2
    assert np.allclose(energy["n2"], energy["n1"], rtol=1e-8, atol=0)
    assert np.array_equal(energy["r"], energy["n1"])
    assert np.any(np.diff(energy["n1"]) > 0) and summary(tmp_path / "n1")["rejected_energy_steps"] == 0
    assert np.max(np.abs(energy["s2"][1:] / energy["n1"][1:] - 1)) > 0.05


def test_flat_membrane_modes_match_equipartition(tmp_path):
    """The q = 0.3/eps height mode of a flat line (L = pi/q, tension-free, kappa = 1: the
    Helfrich units of the code, measured 1.025 at this q in results/noise/) at kT = 1e-3:
    <a^2> = 2 kT / (kappa q^4 L) within 15 %, backward Euler's stationary factor 2/(2 + lambda dt)
    taken from the measured step-to-step correlation r = 1/(1 + lambda dt).  1000 steps of
    dt = 0.3/lambda (lambda ~ M kappa_F q^5 / 2, the sharp-interface model-B rate)."""
    q, kT = 0.3, 1e-3
    length = math.pi / q
    rate = 0.5 * (4.0 * math.sqrt(2.0) / 3.0) * q ** 5
    dt = 0.3 / rate
    sim = build(scenes.load("tip-pearling", fl.flat_scene_overrides(length, 12.0, kT, t_end=1000 * dt, dt=dt)))
    sim.compute_initial_state()
    sim.relax(log=lambda m: None)
    mode = fl.HeightModes(sim.model, length, [1])
    stepper = sim.start_stepping(sim.model.assemble(sim.model.area_form))
    series = []
    stepper.run(lambda info: series.append(mode()))
    a = np.array(series)[100:]
    r = fl.lag1_correlation(a)
    predicted = fl.equipartition(kT, 1.0, mode.q, length) * fl.backward_euler_factor(r)
    assert 0.5 < r[0] < 0.9  # the mode relaxes and is resolved in time (lambda dt ~ 0.1..1)
    assert np.mean(a ** 2, axis=0)[0] / predicted[0] == pytest.approx(1.0, abs=0.15)


def density_overrides(kT, length, height, dt, t_end, h=1.0, rho0=0.5):
    """A flat line at rest (phi held by the test) carrying the dynamic polymer density, coupling off."""
    return fl.flat_scene_overrides(length, height, kT, h=h, t_end=t_end, dt=dt) + [
        "model.density=dynamic", f"model.density_value={rho0}", "model.density_entropy=0.05",
        "model.density_diffusion=1.0", "model.c0_polymer=0.0", "initial.relax=0.0"]


@pytest.mark.parametrize("rho0, kT", [(0.5, 2.5e-5), (0.05, 1e-6)])
def test_rho_fluctuations_match_the_linearised_entropy(tmp_path, rho0, kT):
    """Noise in rho's equation (cov 2 T dt K_rho, noise.py) on a held flat membrane: the cosine
    modes a_n = \\int b (rho - rho0) cos(q_n x) fluctuate with the variance of the Gaussian
    (linearised-entropy) law exp(-F_rho / T) restricted to a fixed total:
    <a_n^2> = (kT / kT_rho) rho0 (1 - rho0) [\\int b cos^2 - (\\int b cos)^2 / \\int b] (lumped
    sums over the mesh's nodes), times backward Euler's factor 2 / (2 + lambda dt) from the measured
    step-to-step correlation (lambda = D q_n^2 for the mode uniform across the membrane).  At
    rho0 = 0.05 (the sparse start of the polymer scenes, where the count cut-off matters) kT is
    low enough that every node of the membrane band holds a large count (relative variance of
    the scarcer count <= 0.032 at the start, the cut-off 0.1): the noise acts on every cell that
    carries the conductance, so the whole prediction applies."""
    import ufl
    from dolfinx import fem
    from dolfinx_pearl import density
    length, dt, steps = 10.0, 1.0, 2000
    sim = build(scenes.load("tip-pearling", density_overrides(kT, length, 10.0, dt, steps * dt, rho0=rho0)))
    m = sim.model
    m.mobility.value, m.noise.mobility = 0.0, 0.0  # phi held: only rho moves
    sim.compute_initial_state()
    phi = m.u_n.x.array[m.sub_maps[0][1]]
    band = (1 - phi ** 2) ** 2 + density.FLOOR >= density.NOISE_BAND
    assert np.array_equal(m.density.noise_nodes(), band)  # the count cut-off leaves the band whole
    x, b, rho = ufl.SpatialCoordinate(m.mesh), m.density.b, m.density.rho
    cosines = [ufl.cos(n * math.pi / length * x[0]) for n in (1, 2, 3, 4)]
    amplitude = [fem.form(m._lumped(b * (rho - rho0) * c)) for c in cosines]
    lumped = lambda e: m.assemble(fem.form(m._lumped(e)))
    s0 = lumped(b)
    spread = np.array([lumped(b * c * c) - lumped(b * c) ** 2 / s0 for c in cosines])
    stepper = sim.start_stepping(m.assemble(m.area_form))
    series = []
    stepper.run(lambda info: series.append([m.assemble(f) for f in amplitude]))
    a = np.array(series)[100:]
    r = fl.lag1_correlation(a)
    predicted = kT / 0.05 * rho0 * (1 - rho0) * spread * fl.backward_euler_factor(r)
    ratio = np.mean(a ** 2, axis=0) / predicted
    error = np.sqrt(2 * (1 + r ** 2) / (len(a) * (1 - r ** 2)))
    print("ratio", ratio, "stat error", error, "lag1", r)
    assert np.all(r > 0.2) and np.all(r < 0.95)  # each mode relaxes and is resolved in time
    assert np.mean(ratio) == pytest.approx(1.0, abs=0.15)
    assert np.all(np.abs(ratio - 1) < 3 * error + 0.05), (ratio, error)


DENSITY_FLAT = [a for s in density_overrides(2.5e-5, 10.0, 10.0, 1.0, 10.0) + ["output.fields=['phi', 'rho']"]
                for a in ("--set", s)]


def test_rho_noise_same_on_two_ranks_and_after_restart(tmp_path):
    """The polymer's noise (its own stream, keyed like phi's by seed, step and cell input keys):
    serial and mpirun -n 2 agree to solver tolerance, a restart continues bit for bit, and rho,
    uniform at the start with the coupling off, has the thermal spread on the membrane."""
    from conftest import stored_frames
    cli("run", "tip-pearling", *DENSITY_FLAT, "--out", tmp_path / "n1")
    cli("run", "tip-pearling", *DENSITY_FLAT, "--out", tmp_path / "n2", ranks=2)
    cli("run", "tip-pearling", *DENSITY_FLAT, "--set", "time.max_steps=4", "--out", tmp_path / "r")
    cli("run", "--restart", tmp_path / "r", "--set", "time.max_steps=0")
    columns = ("energy_helfrich", "density_total")
    rows = {k: history(tmp_path / k) for k in ("n1", "n2", "r")}
    got = {k: np.array([[float(r[c]) for c in columns] for r in v]) for k, v in rows.items()}
    assert len(got["n1"]) == 11 and summary(tmp_path / "n2")["ranks"] == 2
    assert np.allclose(got["n2"], got["n1"], rtol=1e-8, atol=0)
    assert np.array_equal(got["r"], got["n1"])
    rho, phi = (stored_frames(tmp_path / "n1", f)[-1].values for f in ("rho", "phi"))
    # per node sqrt((kT / kT_rho) rho0 (1 - rho0) / (m b)) ~ 0.015 on the membrane (h = 1)
    assert 0.003 < np.std(rho[np.abs(phi) < 0.5]) < 0.05


# The suite's tiny tube (r0 = 5, h = eps) with tip-application's polymer: rho0 = 0.01,
# kT_rho = 0.05, the tip source on; kT = 1e-3, fixed dt = 4 to t = 40.
SPARSE_TUBE = ["geometry.radius=5.0", "geometry.length=50.0", "geometry.domain_length=60.0",
               "geometry.domain_radius=14.0", "geometry.fine_radius=9.0", "mesh.h=1.0", "mesh.h_far=2.0",
               "model.kT=1e-3", "time.dt=4.0", "time.adaptive=fixed", "time.t_end=40.0",
               "output.fields=['phi', 'rho']", "output.every=5"]


def test_sparse_polymer_and_noise_run_together_on_a_tube(tmp_path):
    """Without the count cut-off (rho's noise on the whole band b >= 0.01 x peak) this run failed
    at step 2 at every dt down to dt_min: at rho0 = 0.01 a node at the band's edge holds a few
    polymers (relative variance 7-1000 at kT = 1e-3), a cell's conductance -- set by its richer
    vertices -- kicked out more than it held, and no rho in (0, 1) solved the step.  With it the
    run completes without a rejection; at the start no node holds a large count (share 0), and
    where the source has raised rho the noise acts (the share of N grows)."""
    from conftest import stored_frames
    out = tmp_path / "sparse"
    cli("run", "tip-application", *[a for k in SPARSE_TUBE for a in ("--set", k)], "--out", out)
    s, rows = summary(out), history(out)
    assert s["status"] == "completed" and s["t"] == pytest.approx(40.0) and s["rejected_steps"] == 0
    assert abs(s["density_drift"]) < 1e-8
    share = np.array([float(r["density_noise_share"]) for r in rows])
    area = np.array([float(r["density_noise_area"]) for r in rows])
    assert share[0] == 0.0 and area[0] == 0.0
    assert share[-1] > 0.3 and 0.0 < area[-1] <= share[-1]  # the noisy nodes are the rich ones
    values = np.concatenate([f.values for f in stored_frames(out, "rho")])
    assert np.all(np.isfinite(values)) and 0.0 < values.min() and values.max() < 1.0


@pytest.mark.mpi
def test_each_rank_draws_its_own_cells_with_the_serial_numbers():
    """Under mpirun -n 2 each rank draws only its cells (ghosts included), no communication, and
    every cell gets the numbers the serial mesh gives the cell with the same input key."""
    from mpi4py import MPI
    from dolfinx_pearl import simulation
    comm = MPI.COMM_WORLD
    scene = scenes.load("tip-pearling", density_overrides(1e-3, 10.0, 10.0, 1.0, 1.0))

    def drawn(c):
        noise = simulation.Simulation.from_scene(scene, c).model.noise
        noise.draw(7, 0.5)
        values = [f.x.array[noise._dof] for f in noise.components + noise.density_components]
        return {tuple(k): v for k, v in zip(noise._keys.tolist(), np.array(values).T)}, len(noise._keys)

    split, local = drawn(comm)
    whole, total = drawn(MPI.COMM_SELF)
    assert comm.size == 1 or local < total  # a share of the cells, not all of them
    for key, v in split.items():
        np.testing.assert_allclose(v, whole[key], rtol=1e-13, atol=0)
