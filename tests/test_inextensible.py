"""Local inextensibility (model.inextensible, issue 16 §3) against independent truth: the
tension's power is the regularisation's dissipation only (energy law), and a prolate vesicle
relaxing in a Stokes fluid keeps its total area and, measured by Lagrangian markers moved with
the computed velocity (markers.py), the area of every band of membrane -- while the same start
without the tension loses both (so the measurements can fail)."""
import math

import numpy as np
import pytest

from conftest import cli, history, summary
from test_flow import tiny_tube

R, AMPLITUDE = 5.0, 0.15


def test_a_scene_without_inextensible_builds_no_tension():
    plain, inext = tiny_tube("stokes"), tiny_tube("stokes", inextensible=True)
    assert "tension" not in plain.model.field_names and not plain.model.inextensible
    assert not hasattr(plain.model, "tension_regularisation")
    assert inext.model.field_names == ["phi", "Phi", "mu", "tension", "pressure", "velocity"]
    n_plain, n_inext = plain.model.unknowns_per_field(), inext.model.unknowns_per_field()
    assert n_inext == dict(n_plain, tension=n_plain["phi"])


def test_energy_law_with_tension():  # ~25 s
    """Backward Euler with the tension: with v = u and q = sigma the tension's power is the
    regularisation's dissipation c(sigma, sigma) >= 0, so the discrete power int mu (phi - phi_n)
    is -dt x (viscous + diffusive + c) to the solver's tolerance.  c's share is small but not
    negligible on this coarse tube (h = eps): 3.4 % at eta_d = 1e6, 2.5 % at 1e8, most of it the
    extension's (fixed strength, zeta = 1e-2, docs/model.md); it falls with eta_d."""
    shares = [one_step_with_tension(eta_d) for eta_d in (1e6, 1e8)]
    print(shares)
    assert 0 < shares[1] < shares[0] < 0.05


def one_step_with_tension(eta_d):
    """One step's energy balance asserted; returns c's share of the dissipation."""
    import dataclasses

    import ufl
    from dolfinx import fem

    from dolfinx_pearl import flow
    from dolfinx_pearl.shapes import helfrich_scale
    sim = tiny_tube("stokes", inextensible=True, mobility=0.1, dilational_viscosity=eta_d)
    model, m = sim.model, sim.scene.model
    fields = ufl.split(model.u)
    phi, mu = fields[0], fields[2]
    u, sigma = fields[model.field_names.index("velocity")], fields[model.field_names.index("tension")]
    phi_before = fem.Function(model.sub_maps[0][0])
    phi_before.x.array[:] = model.u.x.array[model.sub_maps[0][1]]
    x = ufl.SpatialCoordinate(model.mesh)
    w, s = model.coords.weight(x), helfrich_scale(m.eps)
    grad_sigma2 = m.eps ** 2 * ufl.inner(ufl.grad(sigma), ufl.grad(sigma))
    forms = dict(
        viscous=m.viscosity * flow.dissipation(model.coords, x, u, u) * w * ufl.dx,
        diffusive=s * m.mobility * ufl.inner(ufl.grad(mu), ufl.grad(mu)) * w * ufl.dx,
        # c(sigma, sigma) in physical units (s x the model's, whose sigma is the tension / s)
        regularisation=s * (model.tension_regularisation * (sigma ** 2 + grad_sigma2)
                            + model.tension_extension * phi ** 2 * grad_sigma2) * w * ufl.dx,
        tension=s * model.tension_power * w * ufl.dx,
        power=s * model._lumped((phi - phi_before) * mu))
    dt = 0.2
    stepper = sim.start_stepping(None, dataclasses.replace(sim.scene.time, t_end=dt, dt=dt))
    stepper.run(lambda info: None)
    v = {k: model.assemble(fem.form(f)) for k, f in forms.items()}
    print(v)
    dissipated = dt * (v["viscous"] + v["diffusive"] + v["regularisation"])
    assert v["power"] == pytest.approx(-dissipated, rel=1e-7)
    assert v["tension"] == pytest.approx(v["regularisation"], rel=1e-6)
    assert v["viscous"] > 0.1 * v["diffusive"]
    return v["regularisation"] / (v["viscous"] + v["diffusive"])


def prolate_run(released, t_end=4.0):
    """The prolate vesicle of results/flow/inextensible.py, coarser (h = 1, eps = 1, R = 5,
    M = 1e-2, dt = 1), its profile relaxed with the tension on at M = 1 for 5 eps^2/M (at
    M = 1e-2 the diffusion would relax the shape too); ``released``: then sigma -> 0
    (the regularisation x 1e30).  (level-set area change, model area change, the markers'
    largest band stretching over the run, their total area change)."""
    import ufl
    from dolfinx import fem
    from mpi4py import MPI

    from dolfinx_pearl import scenes
    from dolfinx_pearl.markers import MembraneMarkers
    from dolfinx_pearl.simulation import Simulation
    p = scenes.resolve({
        "geometry": dict(shape="sphere", radius=R, domain_length=16.0, domain_radius=8.0),
        "mesh": dict(h=1.0, h_far=2.0),
        "model": dict(eps=1.0, c0=0.0, flow="stokes", mobility=1.0, inextensible=True),
        "time": dict(t_end=t_end, dt=1.0, dt_max=1.0, scheme="be", adaptive="fixed"),
        "output": dict(progress=False)})
    sim = Simulation.from_scene(p, MPI.COMM_SELF)
    model = sim.model

    def phi0(x):
        rho = np.sqrt(x[0] ** 2 + x[1] ** 2)
        c = x[0] / np.maximum(rho, 1e-12)
        return np.tanh((rho - R * (1.0 + AMPLITUDE * 0.5 * (3.0 * c ** 2 - 1.0))) / math.sqrt(2.0))
    model.set_initial(phi0)
    sim.compute_initial_state()
    sim.relax(log=lambda line: None)
    levelset = fem.form(model._integral(model.level_set_area_density(ufl.split(model.u)[0])))
    markers = MembraneMarkers(model, 31)
    b0, a0 = model.assemble(levelset), model.assemble(model.area_form)
    model.mobility.value = 1e-2  # the profile relaxed at M = 1 (5 time units), the run at 1e-2
    if released:
        model.tension_regularisation.value *= 1e30
    stepper = sim.start_stepping(None)
    worst = [0.0]

    def on_step(info):
        markers.advance(1.0)
        worst[0] = max(worst[0], float(np.abs(markers.stretching()).max()))
    stepper.run(on_step)
    assert stepper.step == int(t_end)
    return (model.assemble(levelset) / b0 - 1, model.assemble(model.area_form) / a0 - 1, worst[0],
            markers.band_areas().sum() / markers.areas0.sum() - 1)


def test_prolate_vesicle_keeps_its_local_and_total_area():
    """Over t = 4 (0.09 of the l = 2 mode's flow relaxation time eta R^3 / (2.74 kappa)): the
    issue's targets, band stretching <= 1e-3 and total (level-set) area <= 1e-4; the same start
    without the tension stretches its bands several times more and loses more area.  (Longer
    runs miss the targets: results/flow/README.md, t = 10 at h = 0.5.)"""
    held, free = prolate_run(False), prolate_run(True)
    print("held", held, "free", free)
    levelset, area, stretching, markers_total = held
    assert abs(levelset) < 1e-4 and abs(markers_total) < 1e-4
    assert stretching < 1e-3
    assert free[2] > 5 * stretching  # the bands: poles shrink, the equator grows
    assert free[0] < levelset < 0 and free[3] < markers_total < 0


def test_serial_and_two_ranks_agree_with_tension(sphere_scene, tmp_path):
    """The small sphere (c0 = 0.1, relaxing; coarsened to h = 1) with flow and the tension, on 1
    and 2 ranks: every history column to 1e-8."""
    outs = {}
    for ranks in (1, 2):
        outs[ranks] = tmp_path / f"n{ranks}"
        cli("run", sphere_scene, "--out", outs[ranks], "--set", "model.flow=stokes",
            "--set", "model.inextensible=true", "--set", "mesh.h=1", "--set", "mesh.h_far=2",
            "--set", "time.t_end=2", ranks=ranks)
    s1, s2 = summary(outs[1]), summary(outs[2])
    assert s2["ranks"] == 2 and s1["status"] == s2["status"] == "completed"
    assert set(s1["unknowns"]) == {"phi", "Phi", "mu", "tension", "pressure", "velocity"}
    h1, h2 = history(outs[1]), history(outs[2])
    assert len(h1) == len(h2) >= 3  # t = 0 and at least two steps
    for col in ["t", "dt", "newton_its", "energy_helfrich", "area", "volume"]:
        a, b = (np.array([float(r[col]) for r in h]) for h in (h1, h2))
        assert np.max(np.abs(a - b) / np.abs(a).clip(1e-300)) < 1e-8, col


TENSION_RUN = ["--set", "model.flow=stokes", "--set", "model.inextensible=true", "--set", "mesh.h=1",
               "--set", "mesh.h_far=2", "--set", "time.adaptive=fixed", "--set", "time.dt=1"]


def largest_differences(a, b):
    """Per history column (but the wall clock), the largest relative difference of two runs."""
    ra, rb = history(a), history(b)
    assert [r["step"] for r in ra] == [r["step"] for r in rb]
    out = {}
    for col in ra[0]:
        if col != "wall_s" and ra[0][col] != "":
            x, y = (np.array([float(r[col]) for r in rows]) for rows in (ra, rb))
            out[col] = float(np.max(np.abs(x - y) / np.maximum(np.abs(x), 1e-300)))
    return out


def test_restart_with_tension_continues_the_run(sphere_scene, tmp_path):  # ~34 s on the loaded machine
    """A run with the tension stopped at t = 2 and continued from its checkpoint, serially and
    on 2 ranks, against the run to t = 4 uninterrupted.  The checkpoint holds the P1 fields
    (phi, Phi, mu, sigma, p); the restart recomputes the P2 velocity from them at dt = 0
    (stepper.compute_velocity: from u = 0 dolfinx 0.9 took an extra Newton iteration in a
    step), so the history matches to the Newton tolerance, not by design bit for bit (measured:
    energy, area, volume to 5e-16 serially, 3e-15 on 2 ranks on both releases; the same Newton
    counts)."""
    import shutil
    whole, cut = tmp_path / "whole", tmp_path / "cut"
    cli("run", sphere_scene, "--out", whole, *TENSION_RUN, "--set", "time.t_end=4")
    cli("run", sphere_scene, "--out", cut, *TENSION_RUN, "--set", "time.t_end=2")
    on_two = tmp_path / "cut-on-two-ranks"
    shutil.copytree(cut, on_two)
    cli("run", "--restart", cut, "--set", "time.t_end=4")
    cli("run", "--restart", on_two, "--set", "time.t_end=4", ranks=2)
    assert summary(cut)["status"] == summary(on_two)["status"] == "completed"
    assert summary(on_two)["ranks"] == 2 and summary(on_two)["checkpoint_ranks"] == 1
    serial, two = largest_differences(whole, cut), largest_differences(whole, on_two)
    print("serial restart", serial, "\n2-rank restart", two)
    assert len(history(whole)) == 5
    for col in ("t", "dt", "newton_its", "energy_helfrich", "area", "volume"):
        assert serial[col] < 1e-10 and two[col] < 1e-8, col


def test_tension_quadrature_is_exact():
    """The tension rows (model._tension_rows) at TENSION_QUADRATURE_DEGREE (model._tension_dx:
    for P1 phi every term is a polynomial of degree <= 5) against the same rows at UFL's own
    estimate (22 for the residual, 32 -- 289 points per cell -- for the Jacobian): residual and
    Jacobian at a random state agree to round-off; degree 2 (too low) does not."""
    import ufl
    from dolfinx import fem
    from dolfinx.fem import petsc as fem_petsc

    model = tiny_tube("stokes", inextensible=True).model
    model.u.x.array[:] = np.random.default_rng(7).uniform(-1, 1, model.u.x.array.size)
    fields, tests = ufl.split(model.u), ufl.TestFunctions(model.W)
    i = model.field_names.index("velocity")
    x = ufl.SpatialCoordinate(model.mesh)

    def assembled(measure):
        model._tension_dx = lambda degree: measure  # this instance only
        rows = model._tension_rows(fields, tests, x, fields[i], tests[i], model.p.model)
        vec = fem_petsc.assemble_vector(fem.form(rows))
        mat = fem_petsc.assemble_matrix(fem.form(ufl.derivative(rows, model.u, ufl.TrialFunction(model.W))))
        mat.assemble()
        return vec.array.copy(), mat
    exact_vec, exact_mat = assembled(type(model)._tension_dx(model, 1))  # the model's: degree 5
    estimate_vec, estimate_mat = assembled(ufl.dx)                       # UFL's estimate
    low_vec, _ = assembled(ufl.dx(metadata={"quadrature_degree": 2}))
    scale = np.abs(estimate_vec).max()
    assert np.abs(exact_vec - estimate_vec).max() < 1e-12 * scale
    assert np.abs(low_vec - estimate_vec).max() > 1e-6 * scale
    estimate_mat.axpy(-1.0, exact_mat)
    assert estimate_mat.norm() < 1e-12 * exact_mat.norm()
