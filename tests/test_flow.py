"""Stokes flow (flow.py) against independent truth: manufactured solutions of the axisymmetric
and the plane Stokes equations, whose errors must fall at the Taylor-Hood P2/P1 rates (u in H1
and p in L2, both second order in h)."""
import math

import numpy as np
import pytest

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
