"""What a run writes: an XDMF time series, history.csv, summary.json and two PNGs.

Files are written collectively (XDMF) or by rank 0 (CSV, JSON, PNG).  summary.json is written
at the start with status "running" and replaced atomically (temporary name, then rename) at the
end, so a folder never looks like a completed run when it is not.
"""
import csv
import json
import os
import pathlib
import shutil

import numpy as np

from . import compat

HISTORY_COLUMNS = ["step", "t", "dt", "newton_its", "linear_its", "wall_s", "energy_helfrich",
                   "area", "volume", "area_drift", "volume_drift", "sigma", "snes_fnorm",
                   "rejected_steps", "error_estimate", "jacobian_builds"]


class OutputError(RuntimeError):
    pass


def prepare_dir(comm, out_dir, overwrite):
    """Create the output folder; refuse a non-empty one unless ``overwrite``.  Collective."""
    out_dir = pathlib.Path(out_dir)
    error = None
    if comm.rank == 0:
        try:
            if out_dir.exists() and any(out_dir.iterdir()):
                if not overwrite:
                    error = (f"output folder '{out_dir}' is not empty (pass --overwrite to replace "
                             f"its run)")
                else:
                    for child in out_dir.iterdir():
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

    def __init__(self, comm, path):
        self.comm, self.rows = comm, []
        self.file = open(path, "w", newline="") if comm.rank == 0 else None
        if self.file:
            self.writer = csv.writer(self.file)
            self.writer.writerow(HISTORY_COLUMNS)
            self.file.flush()

    def append(self, row):
        self.rows.append(row)
        if self.file:
            self.writer.writerow([_fmt(row.get(c, "")) for c in HISTORY_COLUMNS])
            self.file.flush()

    def close(self):
        if self.file:
            self.file.close()


def _fmt(v):
    if isinstance(v, float):
        return repr(v)
    return v


class FieldWriter:
    """XDMF series of the fields the scene asks for, each a P1 function with a stable name.

    The file is closed after every step and reopened in append mode for the next one: the
    HDF5 data and the XML index on disk are then complete after each step, so h5py and ParaView
    can read a run that is still going (dolfinx 0.5's XDMFFile has no flush).
    """

    def __init__(self, comm, path, model, names):
        from dolfinx import fem
        self.comm, self.path, self.model = comm, path, model
        self.functions = {}
        for name in names:
            if name == "rho":
                self.functions[name] = model.rho
                continue
            V, _ = model.sub_maps[model.field_names.index(name)]
            self.functions[name] = fem.Function(V, name=name)
        with compat.xdmf_file(comm, path, "w") as f:
            f.write_mesh(model.mesh)

    def write(self, t):
        with compat.xdmf_file(self.comm, self.path, "a") as f:
            for name, fn in self.functions.items():
                if name != "rho":
                    fn.x.array[:] = self.model.field(name)
                f.write_function(fn, t)


def gather_phi(model):
    """(points (n,2), phi (n,)) of the owned P1 dofs of phi on rank 0 (None elsewhere)."""
    V, dofs = model.sub_maps[0]
    n = compat.owned_size(V)
    xy = V.tabulate_dof_coordinates()[:n, :2]
    vals = model.u.x.array[dofs[:n]]
    comm = model.mesh.comm
    xs, vs = comm.gather(xy, root=0), comm.gather(vals, root=0)
    if comm.rank != 0:
        return None, None
    return np.concatenate(xs), np.concatenate(vs)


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
