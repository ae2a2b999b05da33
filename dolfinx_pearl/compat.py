"""Every call whose spelling differs between dolfinx 0.5 (Debian 12) and 0.9 (Debian 13).

The rest of the package imports dolfinx only through these names or through APIs that are
the same in both releases (fem.Function, fem.Constant, fem.form, fem.petsc assembly,
io.XDMFFile, ufl).
"""
import functools
import sys

import dolfinx
import mpi4py
import numpy as np
import petsc4py
import ufl
from dolfinx import jit
from dolfinx.fem import petsc as fem_petsc
from petsc4py import PETSc

from . import partition

DOLFINX_VERSION = tuple(int(p) for p in dolfinx.__version__.split(".")[:2])
LEGACY = DOLFINX_VERSION < (0, 7)  # 0.5/0.6: ufl elements; 0.7+: basix.ufl elements


def mixed_space(mesh, degree, n_fields, flow=False):
    """Function space of ``n_fields`` scalar Lagrange fields of one degree (a mixed space),
    or a plain scalar space when ``n_fields == 1``.  ``flow``: a Taylor-Hood pair after them,
    the pressure (degree) and the velocity (a gdim-vector of degree + 1)."""
    gdim = mesh.geometry.dim
    if LEGACY:
        cell = mesh.ufl_cell()
        P = ufl.FiniteElement("Lagrange", cell, degree)
        extra = [P, ufl.VectorElement("Lagrange", cell, degree + 1, dim=gdim)] if flow else []
    else:
        import basix.ufl  # only in 0.7+
        cell = mesh.basix_cell()
        P = basix.ufl.element("Lagrange", cell, degree)
        extra = [P, basix.ufl.element("Lagrange", cell, degree + 1, shape=(gdim,))] if flow else []
    elements = [P] * n_fields + extra
    if LEGACY:
        element = elements[0] if len(elements) == 1 else ufl.MixedElement(elements)
        return dolfinx.fem.FunctionSpace(mesh, element)
    element = elements[0] if len(elements) == 1 else basix.ufl.mixed_element(elements)
    return dolfinx.fem.functionspace(mesh, element)


def scalar_space(mesh, degree):
    return mixed_space(mesh, degree, 1)


def vector_space(mesh, degree):
    """gdim-vectors of Lagrange degree ``degree`` (the P1 velocity the XDMF output writes)."""
    gdim = mesh.geometry.dim
    if LEGACY:
        return dolfinx.fem.VectorFunctionSpace(mesh, ("Lagrange", degree), dim=gdim)
    return dolfinx.fem.functionspace(mesh, ("Lagrange", degree, (gdim,)))


def cellwise_constant_space(mesh):
    """DG0: one value per cell."""
    if LEGACY:
        return dolfinx.fem.FunctionSpace(mesh, ("DG", 0))
    return dolfinx.fem.functionspace(mesh, ("DG", 0))


def mesh_from_gmsh(model, comm, gdim):
    """(mesh, cell_tags, facet_tags) from a gmsh model that lives on rank 0, split across the
    ranks by coordinate bisection of the cell centroids (partition.py: the same split every
    run, so parallel runs are reproducible); each version's own ghost mode."""
    from dolfinx.io import gmshio  # imports gmsh: only runs that mesh pay for it (run.run orders it)
    if comm.size == 1:
        out = gmshio.model_to_mesh(model, comm, 0, gdim=gdim)
    elif LEGACY:  # 0.5's model_to_mesh takes no partitioner: hand it to its create_mesh
        create_mesh = gmshio.create_mesh
        gmshio.create_mesh = functools.partial(
            create_mesh, partitioner=dolfinx.mesh.create_cell_partitioner(
                _bisection_partitioner(gmshio, model, comm)))
        try:
            out = gmshio.model_to_mesh(model, comm, 0, gdim=gdim)
        finally:
            gmshio.create_mesh = create_mesh
    else:
        part = dolfinx.mesh.create_cell_partitioner(_bisection_partitioner(gmshio, model, comm),
                                                    dolfinx.mesh.GhostMode.none)
        out = gmshio.model_to_mesh(model, comm, 0, gdim=gdim, partitioner=part)
    if hasattr(out, "mesh"):  # 0.10+: a MeshData named tuple
        return out.mesh, out.cell_tags, out.facet_tags
    return out[0], out[1], out[2]


def _bisection_partitioner(gmshio, model, comm):
    """A dolfinx graph partitioner (comm, nparts, dual graph, ghosting) -> destinations that
    splits rank 0's cells (all of them, in model_to_mesh's order) by their centroids."""
    centroids = None
    if comm.rank == 0:
        x = gmshio.extract_geometry(model)
        topologies = gmshio.extract_topology_and_markers(model)
        tdim = max(model.mesh.getElementProperties(t)[1] for t in topologies)
        cells = next(np.asarray(v["topology"], dtype=np.int64) for t, v in topologies.items()
                     if model.mesh.getElementProperties(t)[1] == tdim)
        centroids = x[cells].mean(axis=1)

    def partitioner(_comm, nparts, graph, ghosting):
        if graph.num_nodes == 0:
            return dolfinx.cpp.graph.AdjacencyList_int32(np.zeros(0, dtype=np.int32))
        assert graph.num_nodes == len(centroids), "model_to_mesh put cells off rank 0"
        owner = partition.coordinate_bisection(centroids, nparts)
        if not ghosting:
            return dolfinx.cpp.graph.AdjacencyList_int32(owner)
        data, offsets = partition.with_ghost_owners(owner, graph.offsets, graph.array)
        return dolfinx.cpp.graph.AdjacencyList_int32(data, offsets)
    return partitioner


def owned_size(V):
    """Number of dofs (blocks) this rank owns in V."""
    return V.dofmap.index_map.size_local * V.dofmap.index_map_bs


def global_size(V):
    return V.dofmap.index_map.size_global * V.dofmap.index_map_bs


def vector(u):
    """The PETSc vector behind a fem.Function."""
    return u.vector if LEGACY else u.x.petsc_vec


def xdmf_file(comm, path, mode):
    return dolfinx.io.XDMFFile(comm, str(path), mode)


def cell_dofs(V):
    """(cells, dofs per cell) array of the dofs of each local cell."""
    dofs = V.dofmap.list
    if LEGACY:  # an AdjacencyList
        return dofs.array.reshape(-1, V.dofmap.dof_layout.num_dofs)
    return dofs


def cell_nodes(mesh):
    """(cells, nodes per cell) array of the geometry nodes of each local cell."""
    nodes = mesh.geometry.dofmap
    if LEGACY:  # an AdjacencyList
        return nodes.array.reshape(-1, nodes.links(0).size)
    return nodes


# The scaling keyword of the boundary-condition helpers: ``scale`` up to 0.7, ``alpha`` since 0.8.
_BC_SCALE = "scale" if DOLFINX_VERSION < (0, 8) else "alpha"


def apply_lifting(b, forms, bcs, x0, scale):
    """b -= scale * A (g - x0), row by row of the Dirichlet conditions."""
    fem_petsc.apply_lifting(b, forms, bcs, x0=x0, **{_BC_SCALE: scale})


def set_bc(b, bcs, x0=None, scale=1.0):
    """b[bc rows] = scale * (g - x0)."""
    fem_petsc.set_bc(b, bcs, x0, **{_BC_SCALE: scale})


def jit_cache_dir():
    """The form compiler's cache folder (``jit.get_parameters`` was renamed ``get_options`` in 0.6)."""
    options = jit.get_parameters() if DOLFINX_VERSION < (0, 6) else jit.get_options()
    return options["cache_dir"]


def library_versions():
    """The versions of everything a run's numbers depend on (summary.json)."""
    import gmsh  # run.run imports it first (gmsh 4.8 resets SIGINT at import)
    v = {"dolfinx": dolfinx.__version__, "ufl": ufl.__version__, "petsc4py": petsc4py.__version__,
         "petsc": ".".join(map(str, PETSc.Sys.getVersion())), "mpi4py": mpi4py.__version__,
         "gmsh": gmsh.__version__, "numpy": np.__version__, "python": sys.version.split()[0]}
    try:
        import basix
        import ffcx
        v.update(basix=basix.__version__, ffcx=ffcx.__version__)
    except ImportError:
        pass
    return v


def evaluate_at_points(function, points):
    """Values of a Function at (n, 3) points on this rank's cells (serial use: a point outside
    the local cells is NaN).  0.5 builds the tree as BoundingBoxTree and collides with
    ``compute_collisions``; 0.7+ has ``bb_tree`` and ``compute_collisions_points``."""
    from dolfinx import geometry
    mesh = function.function_space.mesh
    tdim = mesh.topology.dim
    points = np.ascontiguousarray(points, dtype=np.float64)
    if LEGACY:
        tree = geometry.BoundingBoxTree(mesh, tdim)
        candidates = geometry.compute_collisions(tree, points)
    else:
        tree = geometry.bb_tree(mesh, tdim)
        candidates = geometry.compute_collisions_points(tree, points)
    colliding = geometry.compute_colliding_cells(mesh, candidates, points)
    size = int(np.prod(function.ufl_shape))  # () -> 1
    out = np.full((len(points), size), np.nan)
    found = [(i, colliding.links(i)[0]) for i in range(len(points)) if len(colliding.links(i))]
    if found:
        rows, cells = (np.array(c) for c in zip(*found))
        out[rows] = function.eval(points[rows], cells.astype(np.int32)).reshape(len(rows), size)
    return out
