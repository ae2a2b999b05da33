r"""Stokes flow in the scene's coordinates (model.flow = "stokes"): the viscous operator, the
weighted divergence and the wall conditions of a Taylor-Hood velocity u and pressure p.

In the meridional half-plane (z, r) = (x[0], x[1]) with the weight w = 2 pi r the axisymmetric
Stokes equations -div(2 eta D(u)) + grad p = f, div u = 0 have the weak form

    int w [eta (2 D(u):D(v) + 2 (u_r/r)(v_r/r)) - p (div v + v_r/r) - q (div u + u_r/r)] = int w f.v

(the hoop strain rate u_r/r is the coordinates' ``hoop_rate``; Cartesian 2D has none and w = 1).
The axis carries u_r = 0 (mirror line in the plane); u_z is free there (the weight makes its
condition natural).  Walls (every other side) are no-slip (u = 0) or free-slip (u.n = 0, no
tangential stress).  Either way u.n = 0 on the whole boundary, so p is fixed only up to a
constant: one pressure dof (the far corner, z and r largest) is pinned to 0, which drops one of
the continuity rows -- the one the others' sum already implies.  tests/test_flow.py checks the
operator against manufactured solutions (second order in h for u in H1 and p in L2).
"""
import numpy as np
import ufl
from dolfinx import fem
from mpi4py import MPI

from .domain import domains

# which velocity component is normal to each side of the half-plane rectangles
NORMAL_COMPONENT = {domains.AXIS: 1, domains.WALL: 1, domains.BASE: 0, domains.END: 0}


def strain_rate(u):
    return ufl.sym(ufl.grad(u))


def dissipation(coords, x, u, v):
    """2 D(u):D(v) with the hoop term: int w eta dissipation(u, u) is the viscous dissipation."""
    d = 2 * ufl.inner(strain_rate(u), strain_rate(v))
    hoop_u = coords.hoop_rate(u, x)
    if hoop_u is not None:
        d += 2 * hoop_u * coords.hoop_rate(v, x)
    return d


def divergence(coords, x, u):
    """div u in the coordinates (axisymmetric: du_z/dz + (1/r) d(r u_r)/dr)."""
    hoop = coords.hoop_rate(u, x)
    return ufl.div(u) if hoop is None else ufl.div(u) + hoop


def surface_divergence(coords, x, u, n):
    """div_s u = P:grad u (+ the hoop rate u_r/r, which is tangential: e_theta lies in every
    axisymmetric surface), P = I - n n: the membrane's area strain rate."""
    return divergence(coords, x, u) - ufl.inner(ufl.dot(ufl.grad(u), n), n)


def stokes_integrand(coords, x, eta, u, p, v, q):
    """The symmetric saddle form's integrand (times the weight w dx, which the caller adds)."""
    return (eta * dissipation(coords, x, u, v)
            - p * divergence(coords, x, v) - q * divergence(coords, x, u))


def _facets(facet_tags, tag):
    return facet_tags.indices[facet_tags.values == tag]


def velocity_conditions(W_u, facet_tags, walls, value=None):
    """Dirichlet conditions on the velocity sub-space ``W_u``: u_r = 0 on the axis, and on the
    other sides u.n = 0 (free-slip) or u = 0 (no-slip).  ``value(x)`` -> (gdim, n): the prescribed
    velocity instead of 0 (the manufactured solutions of the tests)."""
    mesh = W_u.mesh
    fdim = mesh.topology.dim - 1
    held = {}  # component -> facets
    for tag, normal in NORMAL_COMPONENT.items():
        components = [normal] if (tag == domains.AXIS or walls == "free-slip") else range(mesh.geometry.dim)
        for c in components:
            held.setdefault(c, []).append(_facets(facet_tags, tag))
    bcs = []
    for c, parts in sorted(held.items()):
        W_c = W_u.sub(c)
        V_c, _ = W_c.collapse()
        g = fem.Function(V_c)
        if value is not None:
            g.interpolate(lambda x, c=c: value(x)[c])
        dofs = fem.locate_dofs_topological((W_c, V_c), fdim, np.unique(np.concatenate(parts)))
        bcs.append(fem.dirichletbc(g, dofs, W_c))
    return bcs


def pressure_pin(W_p):
    """p = 0 at the far corner (largest z, then r), which every closed rectangle has."""
    mesh = W_p.mesh
    x = mesh.geometry.x
    corner = [mesh.comm.allreduce(float(x[:, i].max(initial=-np.inf)), op=MPI.MAX) for i in (0, 1)]
    tol = 1e-8 * max(1.0, *map(abs, corner))
    V_p, _ = W_p.collapse()
    dofs = fem.locate_dofs_geometrical(
        (W_p, V_p), lambda y: (np.abs(y[0] - corner[0]) < tol) & (np.abs(y[1] - corner[1]) < tol))
    return fem.dirichletbc(fem.Function(V_p), dofs, W_p)
