"""gmsh models of the computational domains: the axisymmetric meridional half-plane, and the
body in 3D (``tube_3d``, ``sphere_3d``: a cylinder about the z axis, whole or its quarter
x >= 0, y >= 0, meshed with tetrahedra; or ``revolve``: a half-plane mesh swept about the axis).

Coordinates: x = z (along the tube axis), y = r >= 0 (distance from the axis).
Every domain is a rectangle [z0, z1] x [0, r_max] meshed with triangles that are
fine (size ``h_fine``) in a box covering the places the membrane is and will go,
and coarse (``h_far``) elsewhere, with a smooth ramp in between.

Physical groups (the solver looks boundaries up by these names and tags):

    surface 1 "domain"
    curve   1 "axis"   r = 0        (symmetry axis; the 2*pi*r weight makes it natural)
    curve   2 "wall"   r = r_max    (outer lateral wall, no flux)
    curve   3 "base"   z = z0       (tube: the end that may be a lipid reservoir)
    curve   4 "end"    z = z1       (beyond the tip)

In 3D (axis z = x[2]): volume 1 "domain"; surfaces 2 "wall" (r = r_max), 3 "base" (z = z0),
4 "end" (z = z1) and, in the quarter, 5 "mirror_x" (x = 0) and 6 "mirror_y" (y = 0).

Runnable on its own, e.g.::

    python geometry/domains.py tube --radius 15 --length 170 -o tube.msh
    python geometry/domains.py sphere --radius 10 -o sphere.msh
    python geometry/domains.py tube --3d quarter --radius 8 --length 60 --domain-length 80 \
        --domain-radius 20 --h-fine 1 -o tube3d.msh

(A chain of spheres, ``spheres``, is built from a scene: its centres come from
dolfinx_pearl/shapes.py.)
"""
import argparse
import math

import gmsh
import numpy as np

AXIS, WALL, BASE, END, MIRROR_X, MIRROR_Y = 1, 2, 3, 4, 5, 6
BOUNDARY_NAMES = {AXIS: "axis", WALL: "wall", BASE: "base", END: "end",
                  MIRROR_X: "mirror_x", MIRROR_Y: "mirror_y"}


def _rectangle(model, z0, z1, r_max, h_fine, h_far, fine_box, ramp, structured=False):
    """Rectangle with named sides and a Box size field ``fine_box = (zmin, zmax, rmax)`` (or a
    list of such boxes: fine in their union; or a function size(z, r)).

    ``structured``: a uniform right-triangle mesh of size ``h_fine`` everywhere instead (its
    P1 Laplacian is the 5-point stencil, consistent to O(h^2), which the graded unstructured
    mesh's is not pointwise)."""
    occ = model.occ
    surface = occ.addRectangle(z0, 0.0, 0.0, z1 - z0, r_max)
    occ.synchronize()
    # Identify the four sides by their centre of mass.
    sides = {}
    for dim, tag in model.getBoundary([(2, surface)], oriented=False):
        zc, rc, _ = occ.getCenterOfMass(dim, tag)
        if abs(rc) < 1e-9 * max(1.0, r_max):
            sides[AXIS] = tag
        elif abs(rc - r_max) < 1e-9 * max(1.0, r_max):
            sides[WALL] = tag
        elif abs(zc - z0) < 1e-9 * max(1.0, abs(z1 - z0)):
            sides[BASE] = tag
        else:
            sides[END] = tag
    model.addPhysicalGroup(2, [surface], 1)
    model.setPhysicalName(2, 1, "domain")
    for tag, curve in sides.items():
        model.addPhysicalGroup(1, [curve], tag)
        model.setPhysicalName(1, tag, BOUNDARY_NAMES[tag])

    if callable(fine_box):  # the mesh size as a function of the point (a membrane-following band)
        model.mesh.setSizeCallback(lambda dim, tag, x, y, z, *lc: fine_box(x, y))
        _generate_2d(model)
        return
    if structured:
        for tag, curve in sides.items():
            length = (z1 - z0) if tag in (AXIS, WALL) else r_max
            model.mesh.setTransfiniteCurve(curve, max(2, int(round(length / h_fine)) + 1))
        model.mesh.setTransfiniteSurface(surface, "Left")
        model.mesh.generate(2)
        return
    boxes = [_box_field(model, box, h_fine, h_far, ramp)
             for box in (fine_box if isinstance(fine_box, list) else [fine_box])]
    if len(boxes) == 1:
        model.mesh.field.setAsBackgroundMesh(boxes[0])
    else:
        union = model.mesh.field.add("Min")
        model.mesh.field.setNumbers(union, "FieldsList", boxes)
        model.mesh.field.setAsBackgroundMesh(union)
    _generate_2d(model)


def _generate_2d(model):
    gmsh.option.setNumber("Mesh.MeshSizeExtendFromBoundary", 0)
    gmsh.option.setNumber("Mesh.MeshSizeFromPoints", 0)
    gmsh.option.setNumber("Mesh.MeshSizeFromCurvature", 0)
    gmsh.option.setNumber("Mesh.Algorithm", 6)  # Frontal-Delaunay: well-shaped triangles
    model.mesh.generate(2)


def _box_field(model, fine_box, h_fine, h_far, ramp):
    zmin, zmax, rmax = fine_box
    field = model.mesh.field
    box = field.add("Box")
    field.setNumber(box, "VIn", h_fine)
    field.setNumber(box, "VOut", h_far)
    field.setNumber(box, "XMin", zmin)
    field.setNumber(box, "XMax", zmax)
    field.setNumber(box, "YMin", -1.0)
    field.setNumber(box, "YMax", rmax)
    field.setNumber(box, "ZMin", -1.0)
    field.setNumber(box, "ZMax", 1.0)
    field.setNumber(box, "Thickness", ramp)
    return box


def tube(model, radius, length, domain_length, domain_radius, h_fine, h_far,
         fine_radius, fine_margin, structured=False):
    """Tube of radius ``radius`` from z=0 to its tip at z=``length`` (cap included).

    The fine box spans 0 <= r <= ``fine_radius`` (pearls swell beyond the tube radius,
    necks close in on the axis) and 0 <= z <= length + ``fine_margin``.
    """
    zmax = min(domain_length, length + fine_margin)
    _rectangle(model, 0.0, domain_length, domain_radius, h_fine, h_far,
               (-1.0, zmax, min(fine_radius, domain_radius)), ramp=4.0 * h_far,
               structured=structured)


def sphere(model, radius, domain_half_length, domain_radius, h_fine, h_far, fine_margin,
           structured=False):
    """Closed sphere of radius ``radius`` centred on the axis at z=0 in a box."""
    w = radius + fine_margin
    _rectangle(model, -domain_half_length, domain_half_length, domain_radius, h_fine, h_far,
               (-w, w, w), ramp=4.0 * h_far, structured=structured)


def spheres(model, centres, radii, domain_half_length, domain_radius, h_fine, h_far, fine_margin,
            structured=False, fine_band=0.0):
    """A prepared chain: closed spheres of ``radii`` centred on the axis at z = ``centres``, in
    a box; the mesh is fine in a box around each sphere (not over the whole chain: a small
    sphere beside a large one does not pay for the large one's height), or, with ``fine_band``
    > 0, only within ``fine_band`` of the spheres' surfaces (the membrane and its tanh profile:
    the cells scale as 1/h, not 1/h^2), ramping linearly to ``h_far`` over 4 h_far either side."""
    if fine_band > 0.0 and not structured:
        ramp = 4.0 * h_far

        def size(z, r):
            d = min(abs(math.hypot(z - zc, r) - R) for zc, R in zip(centres, radii))
            return h_fine + (h_far - h_fine) * min(1.0, max(0.0, d - fine_band) / ramp)
        fine = size
    else:
        fine = [(z - R - fine_margin, z + R + fine_margin, R + fine_margin)
                for z, R in zip(centres, radii)]
    _rectangle(model, -domain_half_length, domain_half_length, domain_radius, h_fine, h_far,
               fine, ramp=4.0 * h_far, structured=structured)


def _cylinder_3d(model, z0, z1, r_max, h_fine, h_far, outside, quarter):
    """The cylinder r <= r_max, z0 <= z <= z1 (``quarter``: its part x, y >= 0) with named
    surfaces, meshed with tetrahedra of size ``h_fine`` where ``outside(x, y, z)`` (the distance
    outside the fine region) is 0, ramping linearly to ``h_far`` over 4 h_far, as in 2D."""
    occ = model.occ
    volume = occ.addCylinder(0.0, 0.0, z0, 0.0, 0.0, z1 - z0, r_max,
                             angle=0.5 * math.pi if quarter else 2.0 * math.pi)
    occ.synchronize()
    tol = 1e-5 * max(r_max, z1 - z0)  # OCC pads bounding boxes by ~1e-7
    groups = {}
    for dim, tag in model.getBoundary([(3, volume)], oriented=False):
        zc = occ.getCenterOfMass(dim, tag)[2]
        bbox = model.getBoundingBox(dim, tag)
        if bbox[5] - bbox[2] < tol:  # flat in z: an end
            side = BASE if abs(zc - z0) < tol else END
        elif bbox[3] - bbox[0] < tol:
            side = MIRROR_X
        elif bbox[4] - bbox[1] < tol:
            side = MIRROR_Y
        else:
            side = WALL
        groups.setdefault(side, []).append(tag)
    model.addPhysicalGroup(3, [volume], 1)
    model.setPhysicalName(3, 1, "domain")
    for side, tags in sorted(groups.items()):
        model.addPhysicalGroup(2, tags, side)
        model.setPhysicalName(2, side, BOUNDARY_NAMES[side])
    ramp = 4.0 * h_far

    def size(dim, tag, x, y, z, *lc):  # gmsh 4.8 passes 5 arguments, 4.13 also lc
        return h_fine + (h_far - h_fine) * min(1.0, outside(x, y, z) / ramp)
    model.mesh.setSizeCallback(size)
    gmsh.option.setNumber("Mesh.MeshSizeExtendFromBoundary", 0)
    gmsh.option.setNumber("Mesh.MeshSizeFromPoints", 0)
    gmsh.option.setNumber("Mesh.MeshSizeFromCurvature", 0)
    gmsh.option.setNumber("Mesh.Algorithm", 6)  # the surfaces Frontal-Delaunay, as in 2D
    model.mesh.generate(3)


def tube_3d(model, domain_length, domain_radius, h_fine, h_far, fine_radius, fine_length,
            quarter=True):
    """The 3D tube's domain, 0 <= z <= domain_length, r <= domain_radius, fine where the 2D
    tube is: r <= ``fine_radius``, z <= ``fine_length``."""
    def outside(x, y, z):
        return max(math.hypot(x, y) - fine_radius, z - fine_length, 0.0)
    _cylinder_3d(model, 0.0, domain_length, domain_radius, h_fine, h_far, outside, quarter)


def sphere_3d(model, domain_half_length, domain_radius, h_fine, h_far, fine_radius, quarter=True):
    """The 3D sphere's domain, |z| <= domain_half_length, r <= domain_radius, fine within
    ``fine_radius`` of the centre (the sphere and its margin)."""
    def outside(x, y, z):
        return max(math.sqrt(x * x + y * y + z * z) - fine_radius, 0.0)
    _cylinder_3d(model, -domain_half_length, domain_half_length, domain_radius, h_fine, h_far,
                 outside, quarter)


# Dompierre et al. (1999): a prism (bottom 0 1 2, top 3 4 5 above them) is cut into three
# tetrahedra by splitting each quadrilateral face along the diagonal through its smallest
# vertex number; neighbours then agree on every shared face.  _PRISM_TURN[j] relabels the prism
# so that its smallest vertex, at position j, comes first.
_PRISM_TURN = np.array([(0, 1, 2, 3, 4, 5), (1, 2, 0, 4, 5, 3), (2, 0, 1, 5, 3, 4),
                        (3, 5, 4, 0, 2, 1), (4, 3, 5, 1, 0, 2), (5, 4, 3, 2, 1, 0)])


def _prisms_to_tets(prisms):
    """(m, 6) vertex numbers -> (k, 4) tetrahedra; vertices repeated (on the axis, where a
    prism collapses into a pyramid or a tetrahedron) drop the cells they flatten."""
    w = np.take_along_axis(prisms, _PRISM_TURN[prisms.argmin(axis=1)], axis=1)
    first = (np.minimum(w[:, 1], w[:, 5]) < np.minimum(w[:, 2], w[:, 4]))[:, None]
    tets = np.concatenate([np.where(first, w[:, [0, 1, 2, 5]], w[:, [0, 1, 2, 4]]),
                           np.where(first, w[:, [0, 1, 5, 4]], w[:, [0, 4, 2, 5]]),
                           w[:, [0, 4, 5, 3]]])
    return _non_degenerate(tets)


def _quads_to_triangles(quads):
    """(m, 4) quadrilaterals (cyclic) -> triangles, along the diagonal through the smallest
    vertex number: the same diagonal _prisms_to_tets cuts the face with."""
    j = quads.argmin(axis=1)[:, None]
    q = np.take_along_axis(quads, (j + np.arange(4)) % 4, axis=1)
    return _non_degenerate(np.concatenate([q[:, [0, 1, 2]], q[:, [0, 2, 3]]]))


def _non_degenerate(cells):
    s = np.sort(cells, axis=1)
    return cells[(s[:, 1:] != s[:, :-1]).all(axis=1)]


def revolve(model, layers, quarter=True):
    """Replace the model's 2D half-plane mesh (x = z, y = r, the rectangles above) by the body
    it sweeps about the axis: ``layers`` equal steps in the angle over the quarter x, y >= 0
    (or the whole turn), each triangle's prism cut into tetrahedra.  The (z, r) mesh is then
    the axisymmetric run's own, so the 3D run differs from it only by the angular steps; free
    tetrahedra cut the interface differently (results/3d/README.md).  Named as tube_3d's:
    volume 1, surfaces wall, base, end and, in the quarter, mirror_y (angle 0), mirror_x
    (angle pi/2)."""
    tags, xyz, _ = model.mesh.getNodes()
    z_r = np.zeros((int(tags.max()) + 1, 2))
    z_r[tags] = xyz.reshape(-1, 3)[:, :2]
    triangles = _elements(model, 2, 1)
    edges = {side: _elements(model, 1, side) for side in (WALL, BASE, END)}
    model.remove()
    model.add("domain")
    # numbering: the axis nodes first (one each: the sweep does not move them), then the others
    # layer by layer, so that a prism's smallest vertex is on the axis when it touches it
    used = np.unique(triangles)
    on_axis = used[z_r[used, 1] < 1e-12 * max(1.0, z_r[:, 1].max())]
    off_axis = np.setdiff1d(used, on_axis)
    planes = layers + 1 if quarter else layers
    number = np.full((planes, len(z_r)), -1)
    number[:, on_axis] = np.arange(len(on_axis))
    number[:, off_axis] = len(on_axis) + np.arange(planes * len(off_axis)).reshape(planes, -1)
    angle = np.arange(planes) * (0.5 if quarter else 2.0) * math.pi / layers
    cos, sin = np.cos(angle), np.sin(angle)
    if quarter:
        cos[-1], sin[-1] = 0.0, 1.0  # the mirror plane x = 0 exactly
    points = np.zeros((len(on_axis) + planes * len(off_axis), 3))
    points[:len(on_axis), 2] = z_r[on_axis, 0]
    rest = points[len(on_axis):].reshape(planes, -1, 3)
    rest[:, :, 0] = cos[:, None] * z_r[off_axis, 1]
    rest[:, :, 1] = sin[:, None] * z_r[off_axis, 1]
    rest[:, :, 2] = z_r[off_axis, 0]
    step = [(k, (k + 1) % planes) for k in range(layers)]
    cells = _prisms_to_tets(np.concatenate(
        [np.hstack([number[a][triangles], number[b][triangles]]) for a, b in step]))
    faces = {side: _quads_to_triangles(np.concatenate(
        [np.stack([number[a][e[:, 0]], number[a][e[:, 1]], number[b][e[:, 1]],
                   number[b][e[:, 0]]], axis=1) for a, b in step]))
        for side, e in edges.items()}
    if quarter:
        faces[MIRROR_Y], faces[MIRROR_X] = number[0][triangles], number[-1][triangles]
    volume = model.addDiscreteEntity(3)
    model.mesh.addNodes(3, volume, np.arange(1, len(points) + 1), points.ravel())
    model.mesh.addElementsByType(volume, 4, [], cells.ravel() + 1)
    model.addPhysicalGroup(3, [volume], 1)
    model.setPhysicalName(3, 1, "domain")
    for side, tris in sorted(faces.items()):
        surface = model.addDiscreteEntity(2)
        model.mesh.addElementsByType(surface, 2, [], tris.ravel() + 1)
        model.addPhysicalGroup(2, [surface], side)
        model.setPhysicalName(2, side, BOUNDARY_NAMES[side])


def _elements(model, dim, group):
    """The node tags of the (linear) elements of physical group ``group`` of dimension ``dim``,
    (m, dim + 1)."""
    return np.concatenate([np.asarray(nodes, dtype=np.int64).reshape(-1, dim + 1)
                           for entity in model.getEntitiesForPhysicalGroup(dim, group)
                           for nodes in model.mesh.getElements(dim, entity)[2]])


def main(argv=None):
    p = argparse.ArgumentParser(description="Write a domain mesh (.msh) with gmsh.")
    p.add_argument("shape", choices=["tube", "sphere"])
    p.add_argument("--radius", type=float, default=15.0)
    p.add_argument("--length", type=float, default=170.0, help="tube tip position")
    p.add_argument("--domain-length", type=float, default=200.0)
    p.add_argument("--domain-radius", type=float, default=40.0)
    p.add_argument("--h-fine", type=float, default=0.5)
    p.add_argument("--h-far", type=float, default=2.0)
    p.add_argument("--3d", dest="three_d", choices=["quarter", "full"], default=None,
                   help="the body in 3D (tetrahedra), its quarter x, y >= 0 or the whole")
    p.add_argument("-o", "--output", default=None)
    a = p.parse_args(argv)
    gmsh.initialize()
    gmsh.option.setNumber("General.Terminal", 0)
    gmsh.model.add(a.shape)
    quarter = a.three_d == "quarter"
    if a.three_d and a.shape == "tube":
        tube_3d(gmsh.model, a.domain_length, a.domain_radius, a.h_fine, a.h_far,
                fine_radius=1.8 * a.radius, fine_length=a.length + 0.5 * a.radius, quarter=quarter)
    elif a.three_d:
        sphere_3d(gmsh.model, a.domain_length / 2, a.domain_radius, a.h_fine, a.h_far,
                  fine_radius=1.3 * a.radius, quarter=quarter)
    elif a.shape == "tube":
        tube(gmsh.model, a.radius, a.length, a.domain_length, a.domain_radius, a.h_fine,
             a.h_far, fine_radius=1.8 * a.radius, fine_margin=0.5 * a.radius)
    else:
        sphere(gmsh.model, a.radius, a.domain_length / 2, a.domain_radius, a.h_fine, a.h_far,
               fine_margin=0.3 * a.radius)
    out = a.output or f"{a.shape}.msh"
    gmsh.write(out)
    n = len(gmsh.model.mesh.getNodes()[0])
    gmsh.finalize()
    print(f"wrote {out}: {n} nodes")


if __name__ == "__main__":
    main()
