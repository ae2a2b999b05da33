"""Build the scene's domain with the gmsh scripts in the top-level ``geometry/`` folder.

``geometry/`` sits beside the package (the user's layout; an editable install keeps it there) or,
in an installed wheel, inside it as ``dolfinx_pearl/geometry/`` (pyproject.toml).  It is loaded by
path so that a run works from any current directory, while each script there still runs on its own.
"""
import importlib.util
import pathlib

import gmsh

from . import compat, guard
from .shapes import chain_centres

_HERE = pathlib.Path(__file__).resolve().parent
GEOMETRY_DIR = next(d for d in (_HERE / "geometry", _HERE.parent / "geometry") if d.is_dir())


def _load(name):
    spec = importlib.util.spec_from_file_location(f"dolfinx_pearl_geometry_{name}",
                                                  GEOMETRY_DIR / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


domains = _load("domains")


def build_mesh(comm, p):
    """gmsh on rank 0, distributed by dolfinx: (mesh, facet_tags)."""
    g, h = p.geometry, p.mesh
    if comm.rank == 0:
        gmsh.initialize()
        guard.reassert_handlers()  # gmsh >= 4.11 sets SIGINT to its default here
        guard.test_pause("gmsh")
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add("domain")
        if g.shape == "tube":
            domains.tube(gmsh.model, g.radius, g.length, g.domain_length,
                         g.domain_radius, h.h, h.h_far,
                         fine_radius=g.fine_radius, fine_margin=g.fine_margin,
                         structured=h.structured)
        elif g.shape == "spheres":
            domains.spheres(gmsh.model, chain_centres(g.radii, g.gap), g.radii, g.domain_length / 2,
                            g.domain_radius, h.h, h.h_far, fine_margin=g.fine_margin,
                            structured=h.structured)
        else:
            domains.sphere(gmsh.model, g.radius, g.domain_length / 2, g.domain_radius,
                           h.h, h.h_far, fine_margin=g.fine_margin, structured=h.structured)
    mesh, _, facet_tags = compat.mesh_from_gmsh(gmsh.model, comm, gdim=2)
    if comm.rank == 0:
        gmsh.finalize()
        guard.reassert_handlers()  # finalize() puts back the handler gmsh found
    return mesh, facet_tags
