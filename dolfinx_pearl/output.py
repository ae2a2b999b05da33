"""What a run writes: an XDMF time series, history.csv, summary.json and two PNGs.

Files are written collectively (XDMF) or by rank 0 (CSV, JSON, PNG).  summary.json is written
at the start with status "running" and replaced atomically (temporary name, then rename) at the
end, so a folder never looks like a completed run when it is not.
"""
import contextlib
import csv
import json
import os
import pathlib
import shutil

import numpy as np

from . import guard, runio


HISTORY_COLUMNS = ["step", "t", "dt", "newton_its", "linear_its", "wall_s", "energy_helfrich",
                   "area", "volume", "area_drift", "volume_drift", "sigma", "snes_fnorm",
                   "rejected_steps", "error_estimate", "jacobian_builds"]
PEARL_COLUMNS = ["n_pearls", "min_neck", "connected"]  # when the scene tracks pearls


LOCK_NAME = ".run.lock"  # held by the run using the folder (see locks.py); not run output


class OutputError(RuntimeError):
    pass


def _folder_problem(out_dir, overwrite):
    """Why ``out_dir`` cannot take a run, or None; looks only, writes nothing."""
    out_dir = pathlib.Path(out_dir)
    if out_dir.exists():
        if not out_dir.is_dir():
            return f"cannot use output folder '{out_dir}': it is not a folder"
        if not os.access(out_dir, os.W_OK | os.X_OK):
            return f"no permission to write to output folder '{out_dir}'"
        if any(c.name != LOCK_NAME for c in out_dir.iterdir()) and not overwrite:
            return f"output folder '{out_dir}' is not empty (pass --overwrite to replace its run)"
        return None
    parent = next(a for a in out_dir.absolute().parents if a.exists())
    if not parent.is_dir():
        return f"cannot use output folder '{out_dir}': '{parent}' is not a folder"
    if not os.access(parent, os.W_OK | os.X_OK):
        return f"no permission to write to output folder '{out_dir}' (in '{parent}')"
    return None


def check_dir(comm, out_dir, overwrite):
    """Collective: OutputError if the run could not use ``out_dir``; nothing is written, so a
    refused run leaves the file system as it was."""
    error = None
    if comm.rank == 0:
        try:
            error = _folder_problem(out_dir, overwrite)
        except OSError as e:
            error = f"cannot use output folder '{out_dir}': {e.strerror}"
    error = comm.bcast(error, root=0)
    if error:
        raise OutputError(error)


def prepare_dir(comm, out_dir, overwrite):
    """Create the output folder; refuse a non-empty one unless ``overwrite``.  Collective."""
    check_dir(comm, out_dir, overwrite)  # again: the folder may have changed since the CLI looked
    out_dir = pathlib.Path(out_dir)
    error = None
    if comm.rank == 0:
        try:
            if overwrite and out_dir.exists():
                for child in out_dir.iterdir():
                    if child.name == LOCK_NAME:
                        continue
                    if child.is_dir():
                        shutil.rmtree(child)
                    else:
                        child.unlink()
            out_dir.mkdir(parents=True, exist_ok=True)
            probe = out_dir / ".write-test"
            probe.write_text("")
            probe.unlink()
        except PermissionError:
            error = f"no permission to write to output folder '{out_dir}'"
        except OSError as e:
            error = f"cannot use output folder '{out_dir}': {e.strerror}"
    error = comm.bcast(error, root=0)
    if error:
        raise OutputError(error)
    return out_dir


class History:
    """history.csv, one row per accepted step (step 0 = the initial state), flushed per row."""

    def __init__(self, comm, path, extra_columns=(), resume_rows=None):
        """resume_rows: continue a file that already holds these rows (a restart)."""
        self.comm, self.rows = comm, list(resume_rows or [])
        self.columns = HISTORY_COLUMNS + list(extra_columns)
        self.file = open(path, "a" if resume_rows else "w", newline="") if comm.rank == 0 else None
        if self.file:
            self.writer = csv.writer(self.file)
            if not resume_rows:
                self.writer.writerow(self.columns)
                self.file.flush()

    def append(self, row):
        self.rows.append(row)
        guard.on_root(self.comm, "writing history.csv", self._write, row)

    def _write(self, row):
        self.writer.writerow([_fmt(row.get(c, "")) for c in self.columns])
        self.file.flush()

    def close(self):
        if self.file:
            self.file.close()


def _fmt(v):
    if isinstance(v, float):
        return repr(v)
    return v


@contextlib.contextmanager
def published_xdmf(comm, path, mode):
    """dolfinx's XDMFFile for ``path`` (mode "w" or "a", collective) whose result readers only
    ever see whole: dolfinx rewrites the XML in place after every write, before its HDF5 is
    closed, so a reader could find it empty or naming data not yet on disk.  Here it writes a
    copy, ``fields.xdmf-pending`` (the same stem, so its data still goes to fields.h5 and the
    DataItems say so), the HDF5 is closed, and only then is the copy renamed over the index --
    all under runio's exclusive lock, so runio readers never read the HDF5 mid-write."""
    from . import compat  # dolfinx: only runs that have a mesh import it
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
    """XDMF series of the fields the scene asks for, each a P1 function with a stable name.

    The file is closed after every step and reopened in append mode for the next one, and each
    step is published whole (published_xdmf): h5py (through runio) and ParaView can read a run
    that is still going (dolfinx 0.5's XDMFFile has no flush).
    """

    def __init__(self, comm, path, model, names, new_file=True,
                 mesh_xpath="/Xdmf/Domain/Grid[@GridType='Uniform'][1]"):
        """new_file=False continues an existing series (a restart), on the mesh block at
        ``mesh_xpath``."""
        from dolfinx import fem
        self.comm, self.path, self.model, self.mesh_xpath = comm, path, model, mesh_xpath
        self.functions = {}
        for name in names:
            if name == "rho":
                self.functions[name] = model.rho
                continue
            V, _ = model.sub_maps[model.field_names.index(name)]
            self.functions[name] = fem.Function(V, name=name)
        if new_file:
            with published_xdmf(comm, path, "w") as f:
                f.write_mesh(model.mesh)

    def write(self, t):
        guard.on_all(self.comm, f"writing {self.path.name}", self._write, t)

    def _write(self, t):
        with published_xdmf(self.comm, self.path, "a") as f:
            for name, fn in self.functions.items():
                if name != "rho":
                    fn.x.array[:] = self.model.field(name)
                f.write_function(fn, t, self.mesh_xpath)


def gather_phi(model):
    """(points (n,2), phi (n,), triangles (m,3)) of the whole P1 phi on rank 0, in global dof
    numbering (None elsewhere): what the shape analysis and the plots need."""
    from . import compat
    V, dofs = model.sub_maps[0]
    im = V.dofmap.index_map
    n = im.size_local
    l2g = im.local_to_global(np.arange(n + im.num_ghosts, dtype=np.int32))
    ncells = model.mesh.topology.index_map(model.mesh.topology.dim).size_local
    parts = (l2g[:n], V.tabulate_dof_coordinates()[:n, :2], model.u.x.array[dofs[:n]],
             l2g[compat.cell_dofs(V)[:ncells]])
    gathered = model.mesh.comm.gather(parts, root=0)
    if gathered is None:
        return None, None, None
    idx = np.concatenate([g[0] for g in gathered])
    points = np.empty((im.size_global, 2))
    phi = np.empty(im.size_global)
    points[idx] = np.concatenate([g[1] for g in gathered])
    phi[idx] = np.concatenate([g[2] for g in gathered])
    return points, phi, np.concatenate([g[3] for g in gathered])
