"""Stokes flow (flow.py) against independent truth: manufactured solutions of the axisymmetric
and the plane Stokes equations, whose errors must fall at the Taylor-Hood P2/P1 rates (u in H1
and p in L2, both second order in h).  The coupled model (model.flow = "stokes") on tiny cases:
nothing of it without flow, its discrete energy law, serial against two ranks."""
import math

import numpy as np
import pytest

from conftest import cli, history, summary

from dolfinx_pearl import coordinates

AXI, PLANE = coordinates.AXISYMMETRIC, coordinates.BY_NAME["cartesian2d"]
LENGTH, RADIUS = 2.0, 1.0


def rectangle(n):
    """[0, LENGTH] x [0, RADIUS], n x n/2 squares halved, sides tagged as geometry/domains.py's."""
    from dolfinx import mesh as dmesh
    from mpi4py import MPI

    from dolfinx_pearl.domain import domains
    mesh = dmesh.create_rectangle(MPI.COMM_WORLD, [[0.0, 0.0], [LENGTH, RADIUS]], [n, n // 2],
                                  dmesh.CellType.triangle)
    fdim = mesh.topology.dim - 1
    sides = {domains.AXIS: (1, 0.0), domains.WALL: (1, RADIUS),
             domains.BASE: (0, 0.0), domains.END: (0, LENGTH)}
    found = {tag: dmesh.locate_entities_boundary(mesh, fdim, lambda y, i=i, at=at: np.isclose(y[i], at))
             for tag, (i, at) in sides.items()}
    indices = np.concatenate(list(found.values()))
    values = np.concatenate([np.full(len(f), tag, dtype=np.int32) for tag, f in found.items()])
    order = np.argsort(indices)
    return mesh, dmesh.meshtags(mesh, fdim, indices[order].astype(np.int32), values[order])


def exact_velocity(coords, x, sin, cos, vector):
    """u divergence-free in the coordinates, regular at the axis (axisymmetric) or with zero
    shear on the mirror line (plane); x, sin, cos, vector: numpy's or UFL's."""
    z, r = x[0], x[1]
    if coords is AXI:  # stream function psi = r^2 sin z cos r: u = (psi_r / r, -psi_z / r)
        return vector([sin(z) * (2 * cos(r) - r * sin(r)), -r * cos(z) * cos(r)])
    return vector([3 * r ** 2 * sin(z), -r ** 3 * cos(z)])  # psi = y^3 sin x: u = (psi_y, -psi_x)


def manufactured(coords, x):
    """(u, p, f) in UFL: f = -div(w sigma)/w + the hoop stress / r, sigma = 2 D(u) - p I."""
    import ufl

    from dolfinx_pearl import flow
    u = exact_velocity(coords, x, ufl.sin, ufl.cos, ufl.as_vector)
    p = ufl.cos(x[0]) * ufl.cos(x[1])
    w = coords.weight(x)
    f = -ufl.div(w * (2 * flow.strain_rate(u) - p * ufl.Identity(2))) / w
    hoop = coords.hoop_rate(u, x)
    if hoop is not None:
        f += ufl.as_vector([0, (2 * hoop - p) / x[1]])
    return u, p, f


def stokes_errors(coords, n):
    """(h, |u - u_h|_H1, |p - p_h|_L2 up to a constant), weighted, eta = 1, exact u on the walls."""
    import ufl
    from dolfinx import fem
    from dolfinx.fem.petsc import LinearProblem
    from mpi4py import MPI

    from dolfinx_pearl import compat, flow
    mesh, tags = rectangle(n)
    W = compat.mixed_space(mesh, 1, 0, flow=True)
    x = ufl.SpatialCoordinate(mesh)
    u_ex, p_ex, f = manufactured(coords, x)
    (p, u), (q, v) = ufl.TrialFunctions(W), ufl.TestFunctions(W)
    w = coords.weight(x)
    dx = ufl.dx(domain=mesh, metadata={"quadrature_degree": 8})
    a = flow.stokes_integrand(coords, x, 1.0, u, p, v, q) * w * dx
    L = ufl.inner(f, v) * w * dx
    bcs = flow.velocity_conditions(W.sub(1), tags, "no-slip",
                                   value=lambda y: exact_velocity(coords, y, np.sin, np.cos, np.array))
    bcs.append(flow.pressure_pin(W.sub(0)))
    solution = LinearProblem(a, L, bcs=bcs, petsc_options={
        "ksp_type": "preonly", "pc_type": "lu", "pc_factor_mat_solver_type": "mumps"}).solve()
    p_h, u_h = ufl.split(solution)

    def total(expr):
        return mesh.comm.allreduce(fem.assemble_scalar(fem.form(expr * w * dx)), op=MPI.SUM)
    e_u = u_h - u_ex
    hoop = coords.hoop_rate(e_u, x)
    err_u = total(ufl.inner(ufl.grad(e_u), ufl.grad(e_u)) + ufl.inner(e_u, e_u)
                  + (hoop ** 2 if hoop is not None else 0))
    shift = total(p_h - p_ex) / total(1.0)
    err_p = total((p_h - p_ex - shift) ** 2)
    return LENGTH / n, math.sqrt(err_u), math.sqrt(err_p)


@pytest.mark.parametrize("coords", [AXI, PLANE], ids=["axisymmetric", "cartesian2d"])
def test_stokes_converges_at_second_order(coords):
    """Taylor-Hood P2/P1: u in H1 and p in L2 both O(h^2) at h = 1/4, 1/8, 1/16 (of a 2 x 1 box)."""
    rows = [stokes_errors(coords, n) for n in (8, 16, 32)]
    print(coords.name, rows)
    for (h0, u0, p0), (h1, u1, p1) in zip(rows, rows[1:]):
        assert math.log(u0 / u1) / math.log(h0 / h1) == pytest.approx(2.0, abs=0.2)
        assert math.log(p0 / p1) / math.log(h0 / h1) > 1.8


# -- the coupled model (model.flow = "stokes") on a tiny case ---------------------------------
def tiny_tube(flow, initial=(), **model):
    """The open perturbed tube segment of tests/test_time_schemes.py (structured, ~100 nodes),
    its profile relaxed, with or without flow (``model``: more model keys; ``initial``: more
    initial keys)."""
    from mpi4py import MPI

    from dolfinx_pearl import scenes
    from dolfinx_pearl.simulation import Simulation
    data = {"geometry": dict(shape="tube", radius=3.0, length=12.0, cap=False, domain_length=12.0,
                             domain_radius=7.0),
            "mesh": dict(h=1.0, h_far=1.0, structured=True),
            "model": dict(eps=1.0, c0=0.0, flow=flow, **model),
            "initial": dict(perturbation=0.15, modes=2, seed=3, **dict(initial)),
            "time": dict(t_end=1.0, dt=1.0, dt_min=1e-9, dt_max=1e6, scheme="be", adaptive="fixed"),
            "output": dict(progress=False)}
    sim = Simulation.from_scene(scenes.resolve(data), MPI.COMM_SELF)
    sim.compute_initial_state()
    sim.relax(log=lambda line: None)
    return sim


def test_a_scene_without_flow_builds_no_velocity_or_pressure():
    plain, stokes = tiny_tube("none"), tiny_tube("stokes")
    assert plain.model.field_names == ["phi", "Phi", "mu"] and plain.model.W.num_sub_spaces == 3
    n_plain, n_flow = plain.model.unknowns_per_field(), stokes.model.unknowns_per_field()
    assert set(n_plain) == {"phi", "Phi", "mu"}
    nodes = n_plain["phi"]  # 13 x 8 vertices; the P2 velocity has 25 x 15 nodes, 2 components
    assert n_flow == dict(n_plain, pressure=nodes, velocity=2 * 25 * 15)


def test_relax_mobility_relaxes_at_its_own_mobility_and_restores_the_runs():
    """initial.relax_mobility = 1 with M = 1e-2: the relaxation is the M = 1 one (the same steps:
    the same phi to round-off), and the run's M is back after it; relaxing at M = 1e-2 itself
    takes 5 eps^2/M = 500 time units, in which the flow moves the perturbed tube."""
    def phi(sim):
        return sim.model.u.x.array[sim.model.sub_maps[0][1]].copy()
    ref = tiny_tube("stokes", mobility=1.0)
    held = tiny_tube("stokes", {"relax_mobility": 1.0}, mobility=1e-2)
    slow = tiny_tube("stokes", mobility=1e-2)
    assert held.model.mobility.value == pytest.approx(1e-2)
    moved = np.abs(phi(slow) - phi(ref)).max()
    print("max |phi - phi(M = 1 relaxation)|:", np.abs(phi(held) - phi(ref)).max(), "relaxed at 1e-2:", moved)
    assert np.abs(phi(held) - phi(ref)).max() < 1e-10
    assert moved > 1e-2


def one_step_balance(sim, u0, dt):
    """From the state u0, one backward-Euler step of dt: (H drop, dt x dissipation, dt x the
    power mu dphi/dt, viscous share), H the Helfrich energy, the dissipation
    2 eta int |D(u)|^2 (+ hoop) + s M int |grad mu|^2 at the new state (s = helfrich_scale)."""
    import dataclasses

    import ufl
    from dolfinx import fem

    from dolfinx_pearl import flow
    from dolfinx_pearl.shapes import helfrich_scale
    model, m = sim.model, sim.scene.model
    for f in [model.u, model.u_n]:
        f.x.array[:] = u0
    fields = ufl.split(model.u)
    phi, mu, u = fields[0], fields[2], fields[model.field_names.index("velocity")]
    phi_before = fem.Function(model.sub_maps[0][0])
    phi_before.x.array[:] = u0[model.sub_maps[0][1]]
    x = ufl.SpatialCoordinate(model.mesh)
    w, s = model.coords.weight(x), helfrich_scale(m.eps)
    viscous = fem.form(m.viscosity * flow.dissipation(model.coords, x, u, u) * w * ufl.dx)
    diffusive = fem.form(s * m.mobility * ufl.inner(ufl.grad(mu), ufl.grad(mu)) * w * ufl.dx)
    power = fem.form(s * model._lumped((phi - phi_before) * mu))  # the dynamics row's mass rule
    h0 = model.helfrich_energy()
    stepper = sim.start_stepping(None, dataclasses.replace(sim.scene.time, t_end=dt, dt=dt))
    stepper.run(lambda info: None)
    assert stepper.step == 1
    d_visc, d_diff = model.assemble(viscous), model.assemble(diffusive)
    return (h0 - model.helfrich_energy(), dt * (d_visc + d_diff), model.assemble(power),
            d_visc / (d_visc + d_diff))


def test_energy_law_with_flow():
    """Backward Euler with flow: the coupling terms cancel exactly (the discrete power
    int mu (phi - phi_n) is -dt x (viscous + diffusive dissipation) to the solver's tolerance),
    the energy falls, and its drop is dt x the dissipation to first order in dt."""
    sim = tiny_tube("stokes")
    u0 = sim.model.u.x.array.copy()
    rows = {dt: one_step_balance(sim, u0, dt) for dt in (0.4, 0.2, 0.1)}
    print(rows)
    for dt, (drop, dissipated, power, viscous_share) in rows.items():
        assert drop > 0
        assert power == pytest.approx(-dissipated, rel=1e-7)
        assert viscous_share > 0.1  # the flow takes a real part of the dissipation
    mismatch = [abs(drop / dissipated - 1) for drop, dissipated, _, _ in rows.values()]
    assert mismatch[-1] < 0.05
    for coarse, fine in zip(mismatch, mismatch[1:]):
        assert coarse / fine == pytest.approx(2.0, rel=0.25)  # first order in dt


def test_serial_and_two_ranks_agree_with_flow(sphere_scene, tmp_path):
    """The small sphere (c0 = 0.1, relaxing) with Stokes flow under no-slip walls, on 1 and 2
    ranks: every history column to 1e-8, the volume held to round-off."""
    outs = {}
    for ranks in (1, 2):
        outs[ranks] = tmp_path / f"n{ranks}"
        cli("run", sphere_scene, "--out", outs[ranks], "--set", "model.flow=stokes",
            "--set", "boundary.walls=no-slip", "--set", "time.t_end=4", ranks=ranks)
    s1, s2 = summary(outs[1]), summary(outs[2])
    assert s2["ranks"] == 2 and s1["status"] == s2["status"] == "completed"
    assert set(s1["unknowns"]) == {"phi", "Phi", "mu", "pressure", "velocity"}
    h1, h2 = history(outs[1]), history(outs[2])
    assert len(h1) == len(h2) >= 4
    for col in ["t", "dt", "newton_its", "energy_helfrich", "area", "volume"]:
        a, b = (np.array([float(r[col]) for r in h]) for h in (h1, h2))
        assert np.max(np.abs(a - b) / np.abs(a).clip(1e-300)) < 1e-8, col
    volume = np.array([float(r["volume"]) for r in h1])
    assert np.max(np.abs(volume / volume[0] - 1)) < 1e-12


def test_restart_with_flow_continues_the_run(sphere_scene, tmp_path):
    """Checkpoints keep the P1 fields only (a restart recomputes the P2 velocity from them at
    dt = 0): a restart continues the run to the Newton tolerance (measured: 6e-16 in the
    energy), not by design bit for bit."""
    flow_args = ["--set", "model.flow=stokes", "--set", "time.adaptive=fixed", "--set", "time.dt=1"]
    whole, cut = tmp_path / "whole", tmp_path / "cut"
    cli("run", sphere_scene, "--out", whole, *flow_args, "--set", "time.t_end=4")
    cli("run", sphere_scene, "--out", cut, *flow_args, "--set", "time.t_end=2")
    cli("run", "--restart", cut, "--set", "time.t_end=4")
    a, b = history(whole), history(cut)
    assert summary(cut)["status"] == "completed" and len(a) == len(b) == 5
    for col in ["t", "energy_helfrich", "area", "volume"]:
        x, y = (np.array([float(r[col]) for r in h]) for h in (a, b))
        assert np.max(np.abs(x - y) / np.abs(x).clip(1e-300)) < 1e-9, col


def test_velocity_is_written_as_a_p1_vector(tmp_path):
    """output.fields "velocity" (flow scenes only; refused otherwise, tests/test_bad_input.py):
    the P2 velocity interpolated to P1 in fields.h5, each stored node's value the computed
    velocity evaluated there."""
    import dataclasses

    import h5py

    from dolfinx_pearl import compat
    from dolfinx_pearl.fieldio import FieldWriter
    sim = tiny_tube("stokes")
    stepper = sim.start_stepping(None, dataclasses.replace(sim.scene.time, t_end=0.2, dt=0.2))
    stepper.run(lambda info: None)
    model = sim.model
    FieldWriter(model.mesh.comm, tmp_path / "fields.xdmf", model, ["phi", "velocity"]).write(0.2)
    with h5py.File(tmp_path / "fields.h5", "r") as f:
        nodes = f["Mesh/mesh/geometry"][()]
        (stored,) = [f["Function/velocity"][k][()] for k in f["Function/velocity"]]
    computed = compat.evaluate_at_points(model.u.sub(model.field_index("velocity")).collapse(),
                                         np.column_stack([nodes[:, :2], np.zeros(len(nodes))]))
    assert stored.shape[0] == len(nodes) and np.abs(computed).max() > 1e-6
    assert np.abs(stored[:, :2] - computed[:, :2]).max() < 1e-12 * np.abs(computed).max()
