"""The coordinates of a scene: which axis is z, what the radial coordinate and the measure weight
are, the mesh's geometric dimension and which gmsh model builds the domain.  No dolfinx here.

Every function of the coordinates takes ``x`` the way dolfinx and UFL index it: ``x[0], x[1],
...`` are arrays of the first, second, ... coordinate (dolfinx's ``interpolate`` passes a
(3, n) array; pass ``points.T`` for (n, gdim) points), or ``x = ufl.SpatialCoordinate(mesh)``
(its components are UFL expressions), so the same ``weight(x)`` is the numpy weight of the
output readers and the UFL weight of the model's integrals.

The scenes are axisymmetric (``of_scene``).  ``Cartesian2D`` shows the plug: another geometry
is a new subclass of ``Coordinates`` (its radial coordinate, weight, gdim and gmsh builder) and
a name in ``BY_NAME``; the model, the mesh, the initial shapes, the checkpoints and the readers
ask the object.  3D needs a gmsh builder in geometry/ and the profile by azimuthal averaging in
analysis.py besides (``profile_points`` gives (z, r) of 3D points already).
"""
import math

import numpy as np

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

    def build_gmsh(self, gmsh_model, domains, scene):
        """Add the scene's domain to ``gmsh_model`` with the builders of ``domains``
        (geometry/domains.py, loaded by domain.py) and mesh it."""
        raise NotImplementedError

    def profile_points(self, points):
        """(z, r) of (n, gdim) points: the meridional coordinates analysis.py works in."""
        x = np.asarray(points, dtype=float).T
        return np.column_stack([self.axial(x), self.radial(x)])

    def vertex_weights(self, points, cells):
        """Lumped vertex masses of int (.) w over a P1 triangulation: the vertex rule with the
        weight at each cell's centroid (what the model's mass terms use)."""
        p = np.asarray(points, dtype=float)[cells]          # (m, 3, gdim)
        area = 0.5 * np.abs((p[:, 1, 0] - p[:, 0, 0]) * (p[:, 2, 1] - p[:, 0, 1])
                            - (p[:, 2, 0] - p[:, 0, 0]) * (p[:, 1, 1] - p[:, 0, 1]))
        w_c = self.weight(p.mean(axis=1).T) * np.ones(len(cells))
        w = np.zeros(len(points))
        np.add.at(w, np.asarray(cells).ravel(), np.repeat(w_c * area / 3.0, 3))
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
            domains.spheres(gmsh_model, chain_centres(g.radii, g.gap), g.radii, g.domain_length / 2,
                            g.domain_radius, h.h, h.h_far, fine_margin=g.fine_margin,
                            structured=h.structured)
        else:
            domains.sphere(gmsh_model, g.radius, g.domain_length / 2, g.domain_radius, h.h,
                           h.h_far, fine_margin=g.fine_margin, structured=h.structured)


class Axisymmetric(_HalfPlane):
    """The meridional half-plane of an axisymmetric body: (z, r) = (x[0], x[1]), every integral
    carrying 2 pi r (so it is the whole body's)."""

    name = "axisymmetric"

    def weight(self, x):
        return 2.0 * math.pi * x[1]


class Cartesian2D(_HalfPlane):
    """Plane 2D on the same half-plane meshes, integrals per unit depth over the mesh itself
    (weight 1): a "tube" is a flat membrane at y = radius, a "sphere" a circle
    (``geometry.coordinates = "cartesian2d"``; tests/test_coordinates.py checks it against the
    flat membrane's sharp-interface energy, tests/test_noise.py its fluctuation spectrum)."""

    name = "cartesian2d"

    def weight(self, x):
        return 1.0


AXISYMMETRIC = Axisymmetric()
BY_NAME = {c.name: c for c in (AXISYMMETRIC, Cartesian2D())}


def of_scene(scene):
    """The coordinates a scene is posed in (``geometry.coordinates``; every shipped scene is
    axisymmetric)."""
    return BY_NAME[scene.geometry.coordinates]
