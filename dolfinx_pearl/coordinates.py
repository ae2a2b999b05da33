"""The coordinates of a scene: which axis is z, what the radial coordinate and the measure weight
are, the mesh's geometric dimension and which gmsh model builds the domain.  No dolfinx here.

Every function of the coordinates takes ``x`` the way dolfinx and UFL index it: ``x[0], x[1],
...`` are arrays of the first, second, ... coordinate (dolfinx's ``interpolate`` passes a
(3, n) array; pass ``points.T`` for (n, gdim) points), or ``x = ufl.SpatialCoordinate(mesh)``
(its components are UFL expressions), so the same ``weight(x)`` is the numpy weight of the
output readers and the UFL weight of the model's integrals.

``geometry.coordinates`` picks them (``of_scene``): "axisymmetric" (the default) or "3d"
(``Cartesian3D``, the full or quarter body in 3D).  ``Cartesian2D`` has no scene key.  Another
geometry is a new subclass of ``Coordinates`` (its radial coordinate, weight, gdim and gmsh
builder) and a name in ``BY_NAME``; the model, the mesh, the initial shapes, the checkpoints and
the readers ask the object.
"""
import math

import numpy as np

from .scenes import revolved_layers
from .shapes import chain_centres


class Coordinates:
    """The interface (see the module docstring); subclasses fill it in."""

    name = None
    gdim = None

    def axial(self, x):
        """z: the coordinate along the tube axis."""
        return x[0]

    def radial(self, x):
        """r >= 0: the distance from the axis."""
        raise NotImplementedError

    def weight(self, x):
        """The measure weight w(x): the physical integral of f is int f w dx over the mesh."""
        raise NotImplementedError

    def hoop_rate(self, u, x):
        """The strain rate the meridional gradient of a velocity ``u`` misses (axisymmetric: the
        azimuthal u_r / r), or None when there is none: the viscous operator's hook (flow.py)."""
        return None

    def build_gmsh(self, gmsh_model, domains, scene):
        """Add the scene's domain to ``gmsh_model`` with the builders of ``domains``
        (geometry/domains.py, loaded by domain.py) and mesh it."""
        raise NotImplementedError

    def profile_points(self, points):
        """(z, r) of (n, gdim) points: the meridional coordinates analysis.py works in."""
        x = np.asarray(points, dtype=float).T
        return np.column_stack([self.axial(x), self.radial(x)])

    def vertex_weights(self, points, cells):
        """Lumped vertex masses of int (.) w over P1 simplices (triangles, or tetrahedra in 3D):
        the vertex rule with the weight at each cell's centroid (what the model's mass terms use)."""
        p = np.asarray(points, dtype=float)[cells]          # (m, d + 1, gdim)
        d = p.shape[1] - 1
        edges = p[:, 1:, :d] - p[:, :1, :d]                 # (m, d, d)
        size = np.abs(np.linalg.det(edges)) / math.factorial(d)
        w_c = self.weight(p.mean(axis=1).T) * np.ones(len(cells))
        w = np.zeros(len(points))
        np.add.at(w, np.asarray(cells).ravel(), np.repeat(w_c * size / (d + 1), d + 1))
        return w

    def __repr__(self):
        return f"coordinates.{type(self).__name__}()"


class _HalfPlane(Coordinates):
    """A 2D mesh of the half-plane x[1] >= 0 (geometry/domains.py's rectangles), x[1] the
    distance from the axis x[1] = 0, whose boundary condition there the symmetry makes natural."""

    gdim = 2

    def radial(self, x):
        return x[1]

    def build_gmsh(self, gmsh_model, domains, scene):
        g, h = scene.geometry, scene.mesh
        if g.shape == "tube":
            domains.tube(gmsh_model, g.radius, g.length, g.domain_length, g.domain_radius, h.h,
                         h.h_far, fine_radius=g.fine_radius, fine_margin=g.fine_margin,
                         structured=h.structured)
        elif g.shape == "spheres":
            domains.spheres(gmsh_model, chain_centres(g.radii, g.gap, g.neck), g.radii, g.domain_length / 2,
                            g.domain_radius, h.h, h.h_far, fine_margin=g.fine_margin,
                            structured=h.structured, fine_band=g.fine_band)
        else:
            domains.sphere(gmsh_model, g.radius, g.domain_length / 2, g.domain_radius, h.h,
                           h.h_far, fine_margin=g.fine_margin, structured=h.structured)


class Axisymmetric(_HalfPlane):
    """The meridional half-plane of an axisymmetric body: (z, r) = (x[0], x[1]), every integral
    carrying 2 pi r (so it is the whole body's)."""

    name = "axisymmetric"

    def weight(self, x):
        return 2.0 * math.pi * x[1]

    def hoop_rate(self, u, x):
        return u[1] / x[1]  # u_r / r: quadrature points are off the axis, where u_r = 0


class Cartesian2D(_HalfPlane):
    """Plane 2D on the same half-plane meshes, integrals per unit depth over the mesh itself
    (weight 1): a "tube" is a flat membrane at y = radius, a "sphere" a circle
    (``geometry.coordinates = "cartesian2d"``; tests/test_coordinates.py checks it against the
    flat membrane's sharp-interface energy, tests/test_noise.py its fluctuation spectrum)."""

    name = "cartesian2d"

    def weight(self, x):
        return 1.0


class Cartesian3D(Coordinates):
    """The body in 3D, its axis the z axis x[2], r = sqrt(x^2 + y^2).  ``symmetry = "quarter"``
    meshes x >= 0, y >= 0 only (the two mirror planes carry the natural no-flux condition, which
    is a mirror condition) and weighs every integral 4 (so that, as in the other coordinates, the
    integrals are the whole body's); "full" meshes the whole body, weight 1."""

    name = "3d"
    gdim = 3

    def __init__(self, symmetry="full"):
        self.symmetry = symmetry
        self._weight = 4.0 if symmetry == "quarter" else 1.0

    def axial(self, x):
        return x[2]

    def radial(self, x):
        return (x[0] ** 2 + x[1] ** 2) ** 0.5  # numpy and UFL alike

    def azimuth(self, x):
        """The angle about the axis, in (-pi, pi] (quarter: [0, pi/2])."""
        return np.arctan2(x[1], x[0])

    def weight(self, x):
        return self._weight

    def build_gmsh(self, gmsh_model, domains, scene):
        g, h = scene.geometry, scene.mesh
        quarter = self.symmetry == "quarter"
        if h.revolved:  # the axisymmetric run's own (z, r) mesh, swept about the axis
            AXISYMMETRIC.build_gmsh(gmsh_model, domains, scene)
            domains.revolve(gmsh_model, revolved_layers(g, h.h), quarter)
        elif g.shape == "tube":
            domains.tube_3d(gmsh_model, g.domain_length, g.domain_radius, h.h, h.h_far,
                            fine_radius=g.fine_radius,
                            fine_length=min(g.domain_length, g.length + g.fine_margin), quarter=quarter)
        elif g.shape == "sphere":
            domains.sphere_3d(gmsh_model, g.domain_length / 2, g.domain_radius, h.h, h.h_far,
                              fine_radius=g.radius + g.fine_margin, quarter=quarter)
        else:
            raise ValueError(f"geometry.shape={g.shape} has no 3D mesh")  # scenes.py refuses it

    def __repr__(self):
        return f"coordinates.Cartesian3D({self.symmetry!r})"


AXISYMMETRIC = Axisymmetric()
BY_NAME = {c.name: c for c in (AXISYMMETRIC, Cartesian2D(), Cartesian3D())}


def of_mesh(points, cells):
    """The coordinates a stored mesh was written in, for readers without the scene: triangles
    are the axisymmetric half-plane, tetrahedra 3D (the quarter when no vertex has x or y < 0)."""
    if np.shape(cells)[1] != 4:
        return AXISYMMETRIC
    p = np.asarray(points, dtype=float)
    tol = 1e-9 * max(float(np.abs(p).max()), 1.0)
    return Cartesian3D("quarter" if p[:, :2].min() >= -tol else "full")


def of_scene(scene):
    """The coordinates a scene is posed in: ``geometry.coordinates`` (and, in 3D,
    ``geometry.symmetry``)."""
    g = scene.geometry
    if g.coordinates == "3d":
        return Cartesian3D(g.symmetry)
    return BY_NAME[g.coordinates]
