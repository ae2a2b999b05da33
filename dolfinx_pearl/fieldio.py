"""The dolfinx side of a run's field files: the XDMF series (written collectively, each step
published whole for runio's readers), the mesh block a continued run writes on, and the phi field
gathered for the pearl analysis and the pictures.  The dolfinx-free side is runio (reading) and
output (folders, history.csv)."""
import contextlib
import os
import pathlib
import shutil

import h5py
import numpy as np
from dolfinx import fem

from . import compat, guard, runio


@contextlib.contextmanager
def published_xdmf(comm, path, mode):
    """dolfinx's XDMFFile for ``path`` (mode "w" or "a", collective) whose result readers only
    ever see whole: dolfinx rewrites the XML in place after every write, before its HDF5 is
    closed, so a reader could find it empty or naming data not yet on disk.  Here it writes a
    copy, ``fields.xdmf-pending`` (the same stem, so its data still goes to fields.h5 and the
    DataItems say so), the HDF5 is closed, and only then is the copy renamed over the index --
    all under runio's exclusive lock, so runio readers never read the HDF5 mid-write."""
    path = pathlib.Path(path)
    pending = path.with_name(path.name + "-pending")
    with runio.writing(path.parent) if comm.rank == 0 else contextlib.nullcontext():
        if mode == "a":  # every rank's XDMFFile loads the copy; a failure to make it stops all
            guard.on_root(comm, f"copying {path.name}", shutil.copyfile, path, pending)
        with compat.xdmf_file(comm, pending, mode) as f:
            yield f
        if comm.rank == 0:  # the HDF5 is closed (collectively): publish the index
            os.replace(pending, path)


class FieldWriter:
    """XDMF series of the fields the scene asks for, each a P1 function with a stable name
    (the velocity, P2 in the Taylor-Hood pair, interpolated to a P1 vector: XDMF stores a
    function at the mesh's nodes).

    The file is closed after every step and reopened in append mode for the next one, and each
    step is published whole (published_xdmf): h5py (through runio) and ParaView can read a run
    that is still going (dolfinx 0.5's XDMFFile has no flush).
    """

    def __init__(self, comm, path, model, names, new_file=True,
                 mesh_xpath="/Xdmf/Domain/Grid[@GridType='Uniform'][1]"):
        """new_file=False continues an existing series (a restart), on the mesh block at
        ``mesh_xpath``."""
        self.comm, self.path, self.model, self.mesh_xpath = comm, path, model, mesh_xpath
        self.functions = {}
        for name in names:
            if name == "rho" and model.rho is not None:  # frozen data, not an unknown
                self.functions[name] = model.rho
                continue
            if name == "velocity":
                self.functions[name] = fem.Function(compat.vector_space(model.mesh, 1), name=name)
                continue
            V, _ = model.sub_maps[model.field_index(name)]
            self.functions[name] = fem.Function(V, name=name)
        if new_file:
            with published_xdmf(comm, path, "w") as f:
                f.write_mesh(model.mesh)

    def write(self, t):
        guard.on_all(self.comm, f"writing {self.path.name}", self._write, t)

    def _write(self, t):
        with published_xdmf(self.comm, self.path, "a") as f:
            for name, fn in self.functions.items():
                if name == "velocity":  # P2 -> P1: its values at the vertices
                    fn.interpolate(self.model.u.sub(self.model.field_index(name)).collapse())
                elif fn is not self.model.rho:
                    fn.x.array[:] = self.model.field(name)
                f.write_function(fn, t, self.mesh_xpath)


def local_phi(model):
    """This rank's part of the P1 phi, no communication: (points (n, gdim) of its dofs, owned
    then ghosts; phi there; its owned cells in that local numbering; how many dofs it owns)."""
    V, dofs = model.sub_maps[0]
    ncells = model.mesh.topology.index_map(model.mesh.topology.dim).size_local
    return (dof_coordinates(model), model.u.x.array[dofs], compat.cell_dofs(V)[:ncells],
            V.dofmap.index_map.size_local)


def dof_coordinates(model):
    """(n, gdim) coordinates of phi's local dofs, a ghost's exactly its owner's (dolfinx
    tabulates a ghost from another cell, off by round-off): computed once per model."""
    if getattr(model, "_dof_coordinates", None) is None:
        V, _ = model.sub_maps[0]
        x = V.tabulate_dof_coordinates()[:, :model.coords.gdim].copy()
        owned = V.dofmap.index_map.size_local
        column = fem.Function(V)
        for k in range(x.shape[1]):  # the owner's value over the ghosts' (a forward scatter)
            column.x.array[:owned] = x[:owned, k]
            column.x.scatter_forward()
            x[owned:, k] = column.x.array[owned:]
        model._dof_coordinates = x
    return model._dof_coordinates


def gather_phi(model):
    """(points (n, gdim), phi (n,), cells) of the whole P1 phi on rank 0, in global dof
    numbering (None elsewhere): what the end-of-run figure needs (O(N) on rank 0: the time
    loop's pearl analysis gathers only the membrane, pearls.membrane_profile)."""
    gdim = model.coords.gdim
    V, dofs = model.sub_maps[0]
    im = V.dofmap.index_map
    n = im.size_local
    l2g = im.local_to_global(np.arange(n + im.num_ghosts, dtype=np.int32))
    ncells = model.mesh.topology.index_map(model.mesh.topology.dim).size_local
    parts = (l2g[:n], V.tabulate_dof_coordinates()[:n, :gdim], model.u.x.array[dofs[:n]],
             l2g[compat.cell_dofs(V)[:ncells]])
    gathered = model.mesh.comm.gather(parts, root=0)
    if gathered is None:
        return None, None, None
    idx = np.concatenate([g[0] for g in gathered])
    points = np.empty((im.size_global, gdim))
    phi = np.empty(im.size_global)
    points[idx] = np.concatenate([g[1] for g in gathered])
    phi[idx] = np.concatenate([g[2] for g in gathered])
    return points, phi, np.concatenate([g[3] for g in gathered])


def mesh_block(comm, run_dir, mesh):
    """Name of the mesh block in fields.h5 whose node order is this partition's, or None.

    The partition's order is what dolfinx would write: write it to a probe file and compare."""
    run_dir = pathlib.Path(run_dir)
    probe = run_dir / ".mesh-probe.xdmf"
    with compat.xdmf_file(comm, probe, "w") as f:
        f.write_mesh(mesh)
    name = None
    if comm.rank == 0:
        with h5py.File(probe.with_suffix(".h5"), "r") as p, h5py.File(run_dir / "fields.h5", "r") as f:
            ours = {k: p["Mesh/mesh"][k][()] for k in ("geometry", "topology")}
            for candidate in f["Mesh"]:
                theirs = f["Mesh"][candidate]
                if all(theirs[k].shape == v.shape and np.array_equal(theirs[k][()], v) for k, v in ours.items()):
                    name = candidate
                    break
        probe.unlink()
        probe.with_suffix(".h5").unlink()
    return comm.bcast(name, root=0)


def continue_series(comm, run_dir, mesh):
    """The mesh_xpath the continued run's steps must point at (adds a mesh block if needed)."""
    name = mesh_block(comm, run_dir, mesh)
    if name == "mesh":
        return "/Xdmf/Domain/Grid[@GridType='Uniform'][1]"  # dolfinx's default: the first mesh
    if name is None:  # another partition: add its mesh under a new name
        if comm.rank == 0:
            with h5py.File(pathlib.Path(run_dir) / "fields.h5", "r") as f:
                name = f"mesh_{len(f['Mesh'])}"
        name = comm.bcast(name, root=0)
        old = mesh.name
        mesh.name = name
        with published_xdmf(comm, pathlib.Path(run_dir) / "fields.xdmf", "a") as f:
            f.write_mesh(mesh)
        mesh.name = old
    return f"/Xdmf/Domain/Grid[@Name='{name}']"
