"""The coordinates object against independent truth: the volume of a cylinder for the
axisymmetric weight (numpy, as compare.py uses it, and UFL, as the model does), and the
sharp-interface energy of a flat membrane for the Cartesian 2D one -- which also shows that a new
coordinates class plugs into the mesh, the model and the initial shapes without edits there."""
import math

import matplotlib.tri as mtri
import numpy as np
import pytest

from dolfinx_pearl import compare, coordinates, scenes
from dolfinx_pearl.shapes import initial_phi

AXI, PLANE = coordinates.AXISYMMETRIC, coordinates.BY_NAME["cartesian2d"]


def rectangle_mesh(length, radius, n_random=300, seed=1):
    """A Delaunay triangulation of [0, length] x [0, radius] with scattered interior points."""
    rng = np.random.default_rng(seed)
    s = np.linspace(0.0, 1.0, 9)
    edge = np.concatenate([np.column_stack([s, 0 * s]), np.column_stack([s, 1 + 0 * s]),
                           np.column_stack([0 * s, s]), np.column_stack([1 + 0 * s, s])])
    points = np.unique(np.concatenate([edge, rng.uniform(0.02, 0.98, (n_random, 2))]), axis=0)
    points *= [length, radius]
    return points, mtri.Triangulation(points[:, 0], points[:, 1]).triangles


def test_lumped_axisymmetric_weights_give_the_cylinder_volume():
    """The centroid rule is exact for the linear weight 2 pi r: sum = pi R^2 L to round-off."""
    L, R = 7.0, 3.0
    points, cells = rectangle_mesh(L, R)
    assert AXI.vertex_weights(points, cells).sum() == pytest.approx(math.pi * R ** 2 * L, rel=1e-12)
    assert compare.l2_norm(points, cells, np.full(len(points), 2.0)) == pytest.approx(
        2.0 * math.sqrt(math.pi * R ** 2 * L), rel=1e-12)
    assert PLANE.vertex_weights(points, cells).sum() == pytest.approx(L * R, rel=1e-12)


def test_profile_points_are_z_and_r():
    pts = np.array([[1.0, 2.0, 0.0], [3.0, 0.5, 0.0]])
    assert np.array_equal(AXI.profile_points(pts), [[1.0, 2.0], [3.0, 0.5]])
    assert AXI.radial(pts.T).tolist() == [2.0, 0.5] and AXI.axial(pts.T).tolist() == [1.0, 3.0]


def flat_scene(c0):
    """An open tube segment: in the plane, the flat membrane y = 6 across x in [0, 10], 6 eps
    from the walls (closer, the tanh's slope at the no-flux walls costs energy like 1/h)."""
    return scenes.load("tip-pearling", [
        "geometry.cap=false", "boundary.base=closed", "geometry.radius=6",
        "geometry.domain_length=10", "geometry.domain_radius=12", "model.eps=1",
        f"model.c0={c0}", "mesh.h=0.25", "mesh.structured=true", "time.t_end=0"])


def initial_model(scene, coords):
    from mpi4py import MPI

    from dolfinx_pearl import domain, stepper
    from dolfinx_pearl.model import MembraneModel
    mesh, facet_tags = domain.build_mesh(MPI.COMM_SELF, scene, coords)
    model = MembraneModel(mesh, facet_tags, scene, coords)
    model.set_initial(initial_phi(scene, coords))
    stepper.compute_initial_state(model, stepper.NewtonSolver(stepper.FEMProblem(model), scene.solver))
    return model


def test_the_ufl_weight_integrates_the_domain_volume():
    """The model's weighted and lumped integrals of 1 (its volume form at phi = -1) are the
    domain's volume: pi R^2 L axisymmetric, the rectangle's area in the plane."""
    scene = flat_scene(0.0)
    for coords, truth in ((AXI, math.pi * 12.0 ** 2 * 10.0), (PLANE, 12.0 * 10.0)):
        model = initial_model(scene, coords)
        model.u.x.array[model.sub_maps[0][1]] = -1.0
        assert model.assemble(model.volume_form) == pytest.approx(truth, rel=1e-12)


@pytest.mark.parametrize("c0", [0.0, 0.3])
def test_flat_membrane_in_the_plane_has_the_sharp_interface_energy(c0):
    """Per unit depth, a flat membrane of length L has length L, encloses 6 L below it and has
    the Canham-Helfrich energy (kappa/2) C0^2 L (2H = 0).  The tanh profile solves the flat
    interface exactly, so what is left is the O(h^2) error of the discretisation (measured at
    h = eps/4: area -0.21 %, energy +0.05 %; at eps/8 -0.05 %, +0.02 %); the axisymmetric weight
    would give 2 pi r times these."""
    model = initial_model(flat_scene(c0), PLANE)
    L = 10.0
    assert model.assemble(model.area_form) == pytest.approx(L, rel=5e-3)
    assert model.assemble(model.volume_form) == pytest.approx(6.0 * L, rel=1e-4)
    assert model.helfrich_energy() == pytest.approx(0.5 * c0 ** 2 * L, rel=2e-3, abs=1e-3)


def test_coordinate_bisection_is_balanced_and_cuts_the_longest_extent():
    from dolfinx_pearl import partition
    points = np.random.default_rng(1).random((3001, 2)) * [200.0, 40.0]
    for nparts in (2, 3, 7):
        parts = partition.coordinate_bisection(points, nparts)
        counts = np.bincount(parts, minlength=nparts)
        assert counts.max() - counts.min() <= 1, counts
    halves = partition.coordinate_bisection(points, 2)
    assert points[halves == 0, 0].max() <= points[halves == 1, 0].min()  # a cut across z
    assert np.array_equal(halves, partition.coordinate_bisection(points.copy(), 2))


def test_ghost_owners_list_the_owner_first_then_the_neighbouring_ranks():
    from dolfinx_pearl import partition
    # a strip of 4 cells, 0-1-2-3, split 0,0 | 1,1
    offsets = np.array([0, 1, 3, 5, 6])
    neighbours = np.array([1, 0, 2, 1, 3, 2])
    data, offs = partition.with_ghost_owners([0, 0, 1, 1], offsets, neighbours)
    lists = [list(data[offs[i]:offs[i + 1]]) for i in range(4)]
    assert lists == [[0], [0, 1], [1, 0], [1]]
