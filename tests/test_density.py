"""The dynamic polymer density (model.density = "dynamic", dolfinx_pearl/density.py): surface
diffusion on a static sphere against the Laplace-Beltrami spectrum, conservation of the total
on a moving membrane, the curvature coupling's drive on a prepared unduloid against its linear
response, serial against two ranks, and the coupled system's energy law."""
import math

import numpy as np
import pytest
from numpy.polynomial import legendre

from conftest import cli, history, stored_frames, summary

_trapezoid = getattr(np, "trapezoid", None) or np.trapz  # numpy 2 renamed it (Debian 13)

SPHERE = """
[scene]
name = "density-sphere"
[geometry]
shape = "sphere"
radius = {radius}
domain_length = {box}
domain_radius = {half}
[mesh]
h = 0.5
h_far = 1.0
[model]
eps = 1.0
c0 = 0.1
density = "dynamic"
density_value = 0.5
density_diffusion = {D}
c0_polymer = {c0p}
[initial]
relax = 0.0
"""


def _in_process(text, tmp_path, comm=None):
    from mpi4py import MPI
    from dolfinx_pearl import scenes, simulation
    comm = comm or MPI.COMM_SELF
    f = tmp_path / "scene.toml"
    if comm.rank == 0:
        f.write_text(text)
    comm.barrier()
    return simulation.Simulation.from_scene(scenes.load(f), comm)


def _set_rho(model, values_of_x):
    """rho in every stored state (the held phi's states too) from a function of the dof
    coordinates (the unknown is psi = logit(rho))."""
    from dolfinx_pearl.density import logit
    V, dofs = model.sub_maps[model.density.index]
    x = V.tabulate_dof_coordinates().T
    for f in [model.u, model.u_n] + model.u_old:
        f.x.array[dofs] = logit(values_of_x(x))


def _weighted(model, integrand_of_rho):
    """\\int b g(rho, x) with the model's lumped rule: the membrane integral of g."""
    import ufl
    from dolfinx import fem
    rho = model.density.rho  # logistic(psi) of the current state
    return lambda extra: model.assemble(fem.form(model._lumped(model.density.b * integrand_of_rho(rho, extra))))


def _step(sim, dt):
    m = sim.model
    m.set_time_step(dt)
    m.begin_step(0.0, dt)
    ok, *_ = sim.initial_solver.solve()
    assert ok
    m.accept_step()


def _held_phi(sim):
    """phi frozen (M = 0: phi = phi_n exactly, so the level sets' velocity is zero); nu of the set rho."""
    sim.model.mobility.value = 0.0
    sim.compute_initial_state()


@pytest.mark.parametrize("ell", [1, 2, 3])
def test_legendre_modes_decay_at_the_laplace_beltrami_rate(tmp_path, ell):
    """rho = 1/2 + 0.01 P_l(cos theta) on a held sphere R = 10 (coupling off) decays at
    l(l+1) D / R^2.  Backward Euler damps an eigenmode by 1/(1 + lambda dt) per step exactly,
    so lambda is read from the amplitude ratio of the last steps, once the radial transients
    across the interface (time eps^2/D) have gone."""
    _legendre_decay(tmp_path, ell)


@pytest.mark.mpi
def test_legendre_decay_on_two_ranks_in_process(tmp_path_factory):
    """The same under mpirun -n 2, the mesh partitioned: the forms and totals are collective."""
    from mpi4py import MPI
    comm = MPI.COMM_WORLD
    import pathlib
    base = pathlib.Path(comm.bcast(str(tmp_path_factory.mktemp("legendre")) if comm.rank == 0 else None))
    rate = _legendre_decay(base, 2, comm)
    assert comm.allgather(rate) == [rate] * comm.size


def _legendre_decay(tmp_path, ell, comm=None):
    from dolfinx import fem
    R, D, dt = 10.0, 1.0, 0.5
    sim = _in_process(SPHERE.format(radius=R, box=26.0, half=13.0, D=D, c0p=0.0), tmp_path, comm)
    p_ell = legendre.Legendre.basis(ell)
    cos_theta = lambda x: x[0] / np.maximum(np.hypot(x[0], x[1]), 1e-12)  # axial x[0], radial x[1]
    _set_rho(sim.model, lambda x: 0.5 + 0.01 * p_ell(cos_theta(x)))
    _held_phi(sim)
    mode = fem.Function(sim.model.sub_maps[sim.model.density.index][0])
    mode.interpolate(lambda x: p_ell(cos_theta(x)))
    amplitude = _weighted(sim.model, lambda rho, f: (rho - 0.5) * f)
    a = [amplitude(mode)]
    for _ in range(12):
        _step(sim, dt)
        a.append(amplitude(mode))
    rates = [(a[k] / a[k + 1] - 1) / dt for k in range(len(a) - 1)]
    expected = ell * (ell + 1) * D / R ** 2
    assert rates[-1] == pytest.approx(expected, rel=0.02), (rates, expected)
    assert abs(rates[-1] - rates[-2]) < 1e-3 * expected  # a single mode by then
    return rates[-1]


UNDULOID = """
[scene]
name = "density-unduloid"
[geometry]
shape = "tube"
cap = false
radius = 8.0
length = 40.0
domain_length = 40.0
domain_radius = 16.0
[mesh]
h = 0.5
h_far = 1.0
[model]
eps = 1.0
c0 = 0.1
density = "dynamic"
density_value = 0.3
density_diffusion = 1.0
density_entropy = 0.05
c0_polymer = 0.5
[initial]
relax = 0.0
"""


def _unduloid_radius(r0, amp, wavelength):
    k = 2 * math.pi / wavelength
    return (lambda z: r0 * (1 + amp * np.cos(k * z)),
            lambda z: -r0 * amp * k * np.sin(k * z),
            lambda z: -r0 * amp * k * k * np.cos(k * z))


def _mean_curvature(r, dr, ddr):
    """2H(z) of the surface of revolution r(z), positive for a cylinder (the model's sign)."""
    return lambda z: 1 / (r(z) * np.sqrt(1 + dr(z) ** 2)) - ddr(z) / (1 + dr(z) ** 2) ** 1.5


def test_coupling_drives_rho_toward_matching_curvature(tmp_path):
    """On a held unduloid r = r0 (1 + a cos kz), uniform rho, C0 = C0^(0) + C0^(1) rho: the
    polymer's chemical potential per area is -kappa C0^(1) (2H - C0), so rho flows up the
    curvature: C(t) = \\int (rho - rho0)(2H - <2H>) dA grows at the linear-response rate
    dC/dt = D rho0 (1 - rho0) C0^(1) / kT \\int |grad_s 2H|^2 dA (kappa = 1)."""
    from dolfinx import fem
    from dolfinx_pearl.shapes import tanh_profile
    r0, amp, wavelength, rho0 = 8.0, 0.1, 80.0, 0.3
    sim = _in_process(UNDULOID, tmp_path)
    m = sim.model
    r, dr, ddr = _unduloid_radius(r0, amp, wavelength)
    two_h = _mean_curvature(r, dr, ddr)
    phi0 = tanh_profile(lambda x: x[1] - r(x[0]), 1.0)
    m.set_initial(phi0, lambda x: np.full(x.shape[1], rho0))
    _held_phi(sim)
    z = np.linspace(0, 40, 4001)
    arc = np.sqrt(1 + dr(z) ** 2)
    weight = 2 * math.pi * r(z) * arc  # dA / dz
    mean_2h = _trapezoid(two_h(z) * weight, z) / _trapezoid(weight, z)
    curvature = fem.Function(m.sub_maps[m.density.index][0])
    curvature.interpolate(lambda x: two_h(x[0]) - mean_2h)
    correlation = _weighted(m, lambda rho, f: (rho - rho0) * f)
    dt = 0.25
    c = [correlation(curvature)]
    for _ in range(12):
        _step(sim, dt)
        c.append(correlation(curvature))
    grad_s = np.gradient(two_h(z), z) / arc
    p = sim.scene.model
    predicted = p.density_diffusion * rho0 * (1 - rho0) * p.c0_polymer / p.density_entropy * _trapezoid(
        grad_s ** 2 * weight, z)
    rates = np.diff(c) / dt
    assert np.all(rates > 0), rates  # toward matching curvature, step after step
    # the rate rises over the first ~2 eps^2/D (nu's profile across the interface settles),
    # peaks, then falls slowly as rho nears its equilibrium: the peak is the linear response
    assert 0 < np.argmax(rates) < len(rates) - 1, rates
    assert np.max(rates) == pytest.approx(predicted, rel=0.08), (rates, predicted)


MOVING = ["--set", "geometry.length=6", "--set", "model.density_initial=tip",
          "--set", "model.density_value=0.4", "--set", "model.density_length=4",
          "--set", "model.density_entropy=0.2", "--set", "model.c0_polymer=0.3",
          "--set", "time.t_end=40", "--set", "time.dt=0.5", "--set", "time.energy_guard=false"]


def _sphere_file(tmp_path):
    f = tmp_path / "sphere.toml"
    f.write_text(SPHERE.format(radius=6.0, box=20.0, half=10.0, D=1.0, c0p=0.0).replace(
        "relax = 0.0", "relax = 5.0"))
    return f


@pytest.fixture(scope="module")
def moving_runs(tmp_path_factory):
    """A sphere with polymer near its top, coupled (C0^(1) = 1): the membrane and rho move."""
    base = tmp_path_factory.mktemp("density-moving")
    scene = _sphere_file(base)
    outs = {}
    for ranks in (1, 2):
        outs[ranks] = base / f"n{ranks}"
        cli("run", scene, "--out", outs[ranks], *MOVING, ranks=ranks)
    return outs


def test_total_conserved_and_energy_non_increasing_on_a_moving_membrane(moving_runs):
    s, rows = summary(moving_runs[1]), history(moving_runs[1])
    assert s["status"] == "completed" and s["steps"] >= 10
    assert "psi" in s["unknowns"] and "nu" in s["unknowns"]  # psi = logit(rho)
    drift = np.array([float(r["density_drift"]) for r in rows])
    assert np.max(np.abs(drift)) < 1e-8 and abs(s["density_drift"]) < 1e-8
    # the membrane did move: its area changed far beyond round-off
    assert abs(float(rows[-1]["area_drift"])) > 1e-4
    energy = np.array([float(r["energy_helfrich"]) for r in rows])
    assert energy[-1] < energy[0] - 1e-3 * abs(energy[0])   # it ran downhill, not sat still
    assert np.all(np.diff(energy) <= 1e-9 * np.abs(energy[1:])), np.diff(energy)  # guard off


# A closed capsule (capped tube r = 4, its mirror image beyond the closed base: 20 long) whose
# polymer is uniform at rho = 0.3, thirty times the entropy's reference 0.01: the mixing
# entropy's force on the membrane is the 2D osmotic pressure kT (g - rho g') = kT ln(0.7/0.99)
# < 0 at fixed polymer, while at fixed rho it would be the tension kT g > 0.
CAPSULE = """
[scene]
name = "density-capsule"
[geometry]
shape = "tube"
radius = 4.0
length = 10.0
domain_length = 18.0
domain_radius = 11.0
[mesh]
h = 1.0
h_far = 1.0
[model]
eps = 1.0
c0 = 0.1
density = "dynamic"
density_value = 0.01
density_diffusion = 1.0
density_entropy = 0.1
c0_polymer = 0.3
[boundary]
base = "closed"
[initial]
relax = 5.0
"""


def _capsule_energy_law(sim, dt, steps):
    """F + F_rho, the area and the total after each of ``steps`` backward Euler steps from the
    prepared state, and dt x the dissipation at the step's end: dt (\\int M |grad mu|^2 +
    \\int M(rho) b |grad nu|^2), in Helfrich units like the energy."""
    import ufl
    from dolfinx import fem
    from dolfinx_pearl.shapes import helfrich_scale
    m = sim.model
    state = ufl.split(m.u)
    mu, nu = state[2], state[m.density.index + 1]
    dissipation = fem.form(m.dt * (m.mobility * ufl.inner(ufl.grad(mu), ufl.grad(mu)) * m._w * ufl.dx
                                   + m.density._conductance(state) * ufl.inner(ufl.grad(nu), ufl.grad(nu))
                                   * m.density._dx))
    energy, area, total, dissipated = [m.helfrich_energy()], [m.assemble(m.area_form)], [m.density.total()], []
    for _ in range(steps):
        _step(sim, dt)
        energy.append(m.helfrich_energy())
        area.append(m.assemble(m.area_form))
        total.append(m.density.total())
        dissipated.append(helfrich_scale(m.eps) * m.assemble(dissipation))
    return np.array(energy), np.array(area), np.array(total), np.array(dissipated)


def test_energy_non_increasing_when_the_area_changes_at_fixed_polymer(tmp_path):
    """The gradient flow of F(phi, n), n = b rho (docs/model.md, "Energy law"): on the closed
    capsule, no source, no noise, no guard, the diffuse area changes by percents and F + F_rho
    falls at every step, by dt x the dissipation up to backward Euler's remainder, which is
    first order in dt.  On the code before the fix (mu at fixed rho) the same steps raised
    F + F_rho from 23.709 to 24.473 (+0.320 in the first step; the energy change over dt x the
    dissipation was -1.3 ... -2.2 in the first steps, +0.15 at the tenth)."""
    from dolfinx_pearl.density import logit
    sim = _in_process(CAPSULE, tmp_path)
    m = sim.model
    sim.compute_initial_state()
    sim.relax(lambda line: None)  # the sampled tanh settles, rho held
    prepared = None
    runs = {}
    for dt, steps in ((0.5, 10), (0.25, 20)):
        if prepared is None:
            _set_rho(m, lambda x: np.full(x.shape[1], 0.3))
            sim.compute_initial_state()
            prepared = m.u.x.array.copy()
        else:  # the same start again
            for f in [m.u, m.u_n] + m.u_old:
                f.x.array[:] = prepared
        runs[dt] = _capsule_energy_law(sim, dt, steps)
    energy, area, total, dissipated = runs[0.5]
    assert abs(area[-1] / area[0] - 1) > 0.02, area  # the membrane's area changed (-2.8 %)
    assert np.max(np.abs(total / total[0] - 1)) < 1e-10   # the polymer is conserved
    drop = -np.diff(energy)
    assert np.all(drop > 1e-9 * np.abs(energy[1:])), np.diff(energy)  # falls at every step
    # the drop is dt x the dissipation up to BE's remainder: ratio -> 1 as the step's change
    # slows, and the excess halves with dt (first order)
    ratio = drop / dissipated
    assert np.all(ratio > 1.0) and ratio[-1] < 1.05, ratio
    half = -np.diff(runs[0.25][0])[1::2] / runs[0.25][3][1::2]  # the same times, t = 0.5 k
    assert 0.35 < (half[-1] - 1) / (ratio[-1] - 1) < 0.65, (ratio, half)


def test_serial_and_two_ranks_agree_with_a_dynamic_density(moving_runs):
    h1, h2 = history(moving_runs[1]), history(moving_runs[2])
    assert summary(moving_runs[2])["ranks"] == 2 and len(h1) == len(h2)
    for col in ["t", "energy_helfrich", "area", "density_total", "density_drift"]:
        a = np.array([float(r[col]) for r in h1])
        b = np.array([float(r[col]) for r in h2])
        if col == "density_drift":  # round-off either way: compare against the total
            assert np.max(np.abs(a - b)) < 1e-8, col
        else:
            assert np.max(np.abs(a - b) / np.maximum(np.abs(a), 1e-300)) < 1e-8, col


def test_no_density_no_unknowns_or_columns(sphere_scene, tmp_path):
    """Scenes that do not ask for rho get none of it: no unknown, no column, no summary key."""
    out = tmp_path / "plain"
    cli("run", sphere_scene, "--out", out, "--set", "time.t_end=1")
    s, rows = summary(out), history(out)
    assert set(s["unknowns"]) == {"phi", "Phi", "mu"}
    assert "density_total" not in rows[0] and "density_total" not in s


def test_source_adds_polymer_only_inside_its_window_and_the_balance_holds(tmp_path):
    """A global source over t in [2, 12]: the total grows by what the source added (to 1e-8),
    nothing before or after the window, and the history's added amount is positive in it."""
    out = tmp_path / "source"
    source = ["--set", "model.density_source=global", "--set", "model.density_source_rate=0.01",
              "--set", "model.density_source_start=2", "--set", "model.density_source_duration=10",
              "--set", "model.c0_polymer=0.3", "--set", "model.density_value=0.2", "--set", "time.dt=1",
              "--set", "time.adaptive=fixed", "--set", "output.fields=['phi', 'rho']"]
    cli("run", _sphere_file(tmp_path), "--out", out, *source, "--set", "time.t_end=20")
    s, rows = summary(out), history(out)
    t = np.array([float(r["t"]) for r in rows])
    added = np.array([float(r["density_added"]) for r in rows])
    total = np.array([float(r["density_total"]) for r in rows])
    assert np.all(added[t <= 2] == 0) and np.all(added[t >= 12] == added[-1])
    assert np.all(np.diff(added[(t >= 2) & (t <= 12)]) > 0)
    # d N/dt = rate \int b (1 - rho) ~ 0.01 x 0.8 x N0 / 0.2 at the start: a real increase
    assert added[-1] > 0.2 * total[0]
    assert abs(s["density_drift"]) < 1e-8 and np.max(np.abs([float(r["density_drift"]) for r in rows])) < 1e-8
    assert s["density_total"] == pytest.approx(s["density_total_initial"] + s["density_added"], rel=1e-8)
    frames = stored_frames(out, "rho")  # rho in the XDMF series, every step
    assert len(frames) == len(rows) and frames[-1].values.mean() > frames[0].values.mean()
    # stopped inside the window and restarted: the same history (rho, nu, the added amount and N0
    # come back from the checkpoint)
    part = tmp_path / "part"
    cli("run", _sphere_file(tmp_path), "--out", part, *source, "--set", "time.t_end=7")
    cli("run", "--restart", part, "--set", "time.t_end=20")
    for col in ["energy_helfrich", "density_total", "density_added"]:
        a = np.array([float(r[col]) for r in rows])
        b = np.array([float(r[col]) for r in history(part)])
        assert len(a) == len(b) and np.allclose(a, b, rtol=1e-10, atol=0), col


# results/density/study.py's small tube with the global source at the tip run's rate: rho -> ~0.97
# on the membrane.  With rho itself the unknown (entropy and mobility clipped to (0, 1)) a base
# node reached rho = 3.6 in the first step and 5.3 inside the tip pearl, and the run failed at
# t ~ 684 (dt below dt_min); with psi = logit(rho) it ran to t ~ 6.9e3 (results/density/README.md).
STRONG_GLOBAL = ["geometry.radius=5.0", "geometry.length=50.0", "geometry.domain_length=60.0",
                 "geometry.domain_radius=14.0", "geometry.fine_radius=9.0", "mesh.h=1.0", "mesh.h_far=2.0",
                 "time.t_end=1000", "time.dt_max=2.0e3", "output.every=4", "model.c0_polymer=0.32",
                 "model.density_source_rate=2.0e-3", "model.density_source_duration=500.0",
                 "output.fields=['phi', 'rho']"]


def test_rho_stays_in_the_unit_interval_under_a_strong_global_source(tmp_path):
    out = tmp_path / "strong"
    cli("run", "global-application", "--out", out, *[a for k in STRONG_GLOBAL for a in ("--set", k)])
    s = summary(out)
    assert s["status"] == "completed" and s["t"] == pytest.approx(1000.0)
    assert abs(s["density_drift"]) < 1e-8
    frames = stored_frames(out, "rho")
    values = np.concatenate([f.values for f in frames])
    assert np.all(np.isfinite(values)) and 0.0 < values.min() and values.max() < 1.0
    # the source did fill the membrane far above the start (0.01) and brought nodes close to the
    # bound (where the old failure was: tails and the tip pearl).  Measured at t = 1000: largest
    # rho on the membrane 0.737 with the gradient flow (0.889 with mu at fixed rho, which this
    # test asked > 0.8; the shapes differ: three pearls against two, not analysed further),
    # largest rho anywhere 0.9999 (0.9953)
    phi = stored_frames(out, "phi")[-1].values
    assert frames[-1].values[np.abs(phi) < 0.5].max() > 0.7 and values.max() > 0.99
