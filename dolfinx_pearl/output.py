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


def write_json_atomic(path, data):
    path = pathlib.Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, default=_jsonable) + "\n")
    os.replace(tmp, path)


def _jsonable(v):
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    return str(v)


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


def plot_shape(path, points, phi, title):
    """The phi = 0 contour in the (z, r) plane, mirrored about the axis."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.tri as mtri
    z, r = points[:, 0], points[:, 1]
    tri = mtri.Triangulation(np.concatenate([z, z]), np.concatenate([r, -r]))
    fig, ax = plt.subplots(figsize=(10, 10 * (np.ptp(r) * 2) / max(np.ptp(z), 1e-12) + 1.0))
    ax.tricontourf(tri, np.concatenate([phi, phi]), levels=[-1e9, 0.0], colors=["#9ecae1"])
    ax.tricontour(tri, np.concatenate([phi, phi]), levels=[0.0], colors="k", linewidths=1.0)
    ax.axhline(0.0, color="0.6", lw=0.5, ls="--")
    ax.set_aspect("equal")
    ax.set_xlabel("z")
    ax.set_ylabel("r (mirrored)")
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_energy(path, rows, title):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    t = np.array([r["t"] for r in rows])
    e = np.array([r["energy_helfrich"] for r in rows])
    fig, ax = plt.subplots(figsize=(6, 4))
    if len(t) > 2 and t[1] > 0:
        ax.semilogx(t[1:], e[1:], "-o", ms=2)
        ax.set_xlabel("t (log)")
    else:
        ax.plot(t, e, "-o", ms=2)
        ax.set_xlabel("t")
    ax.set_ylabel("Helfrich energy (kappa = 1)")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_strip(path, snapshots, title, r_max=None):
    """Snapshots of the membrane contour over time, mirrored about the axis, one row each
    (the paper's Figs. 2b, 3b, 4b); with no snapshot, one empty row that says so."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection
    if not snapshots:
        fig, ax = plt.subplots(figsize=(10, 1.5))
        ax.text(0.5, 0.5, "no membrane state recorded", ha="center", va="center", transform=ax.transAxes)
        ax.set_axis_off()
        ax.set_title(title)
        fig.savefig(path, dpi=120)
        plt.close(fig)
        return
    segs = [np.asarray(s, dtype=float).reshape(-1, 2, 2) for _, s in snapshots]
    allpts = np.concatenate([s.reshape(-1, 2) for s in segs if s.size] or [np.zeros((1, 2))])
    z0, z1 = allpts[:, 0].min(), allpts[:, 0].max()
    rm = r_max or max(allpts[:, 1].max(), 1e-12)
    aspect = 2 * rm / max(z1 - z0, 1e-12)
    fig, axes = plt.subplots(len(snapshots), 1, squeeze=False,
                             figsize=(10, max(1.5, len(snapshots) * (10 * aspect + 0.35))))
    for ax, (t, _), s in zip(axes[:, 0], snapshots, segs):
        mirrored = s.copy()
        mirrored[:, :, 1] *= -1
        ax.add_collection(LineCollection(np.concatenate([s, mirrored]), colors="k", linewidths=0.8))
        ax.set_xlim(z0 - 1, z1 + 1)
        ax.set_ylim(-rm * 1.05, rm * 1.05)
        ax.set_aspect("equal")
        ax.set_yticks([])
        ax.text(0.005, 0.5, f"t = {t:.3g}", transform=ax.transAxes, fontsize=8, va="center")
    axes[-1, 0].set_xlabel("z")
    axes[0, 0].set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_pearls(path, rows, title):
    """Number of pearls and the smallest neck radius against time."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    t = np.array([float(r["t"]) for r in rows])
    n = np.array([float(r.get("n_pearls", 0) or 0) for r in rows])
    neck = np.array([float(r["min_neck"]) if r.get("min_neck", "") != "" else np.nan for r in rows])
    fig, (a1, a2) = plt.subplots(2, 1, sharex=True, figsize=(6, 5))
    a1.step(t, n, where="post")
    a1.set_ylabel("pearls")
    a2.plot(t, neck, "-o", ms=2)
    a2.set_ylabel("smallest neck radius")
    a2.set_xlabel("t")
    a1.set_title(title)
    for a in (a1, a2):
        a.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
