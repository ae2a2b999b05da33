"""Checkpoints: enough of a run's state to continue it exactly, in one HDF5 file per run.

What is saved is generic: every Function in ``model.state_functions()`` (name -> Function,
scalar or mixed P1), the stepper's ``state_dict()`` (scalars and small arrays: t, dt, step
counters, multiplier, whatever a time scheme adds) and the run's own bookkeeping (initial
area/volume/energy, wall time so far).  There is no generator state to save: the initial
perturbation is regenerated from ``initial.seed`` in scene.toml, and the thermal noise
(model.kT, noise.py) is counter-based, its normals a function of (seed, step index, cell), so
the stepper's step counter is its whole state (and the seed is saved with it, to be checked).

Partition independence.  Field values are stored per mesh vertex under the vertex's *input*
index (gmsh's node order on rank 0, which is deterministic for a scene), sorted by it, with the
vertex coordinates beside them.  A restart on any number of ranks looks its own dofs up by that
key, so the state it continues from is bit-for-bit the saved one (the continuation then differs
from a run on the original rank count only by parallel round-off).

The XDMF index (fields.xdmf) is saved with it as text, so a restart puts back the index as it
was at the checkpoint whatever state a kill left the file in.

Atomicity.  Rank 0 builds the file in memory, writes it to ``checkpoint.h5.tmp`` and renames
it to ``checkpoint.h5``: the file under the real name is always a complete checkpoint (a
SIGKILL or a full disk mid-write leaves only the .tmp, which a full disk's failure removes).
"""
import io
import os
import pathlib
import time

import h5py
import numpy as np
from mpi4py import MPI

from . import guard

FILENAME = "checkpoint.h5"
FORMAT_VERSION = 1
FSYNC = os.environ.get("DOLFINX_PEARL_CHECKPOINT_FSYNC", "1") != "0"  # durable against power loss, not only SIGKILL


class CheckpointError(RuntimeError):
    pass


def _vertex_keys(V_sub, mesh, gdim):
    """(dof indices into the parent Function's array, input vertex index) of a P1 (sub)space."""
    from . import compat  # dolfinx: not at module level (cli reads checkpoints without a mesh)
    dofs = compat.cell_dofs(V_sub).ravel()
    nodes = compat.cell_nodes(mesh).ravel()
    if dofs.size != nodes.size:
        raise CheckpointError("checkpoints need P1 fields on a linear mesh")
    # P1 on a P1 geometry: the j-th dof of a cell sits on the cell's j-th geometry node
    dof_of, where = np.unique(dofs, return_index=True)
    node = nodes[where]
    keys = np.asarray(mesh.geometry.input_global_indices, dtype=np.int64)[node]
    return dof_of, keys, mesh.geometry.x[node, :gdim]


def _layout(model):
    """[(function name, sub index, dofs, keys, xy)] -- computed once per model."""
    if getattr(model, "_checkpoint_layout", None) is None:
        model._checkpoint_layout = [
            (name, i, V_sub) + _vertex_keys(V_sub, model.mesh, model.coords.gdim)
            for name, fn in model.state_functions().items()
            for i, V_sub in enumerate(_subspaces(fn)[:model.checkpointed_fields])]
    return model._checkpoint_layout


def _subspaces(fn):
    V = fn.function_space
    n = V.num_sub_spaces
    return [V] if n == 0 else [V.sub(i) for i in range(n)]


def _owned(V_sub, dofs):
    return dofs < V_sub.dofmap.index_map.size_local * V_sub.dofmap.index_map_bs


def save(comm, run_dir, model, stepper, run_state, files=()):
    """Write the checkpoint (collective; rank 0 writes).

    ``files``: small text files of the run folder to snapshot with it (fields.xdmf: the XDMF
    index as it is at this step, which a SIGKILL in a later step may leave half-written)."""
    functions = model.state_functions()
    gathered = {}
    coords = None
    for name, i, V_sub, dofs, keys, xy in _layout(model):
        own = _owned(V_sub, dofs)
        parts = comm.gather((keys[own], functions[name].x.array[dofs[own]], xy[own]), root=0)
        if comm.rank == 0:
            k = np.concatenate([p[0] for p in parts])
            order = np.argsort(k, kind="stable")
            gathered[f"{name}/{i}"] = np.concatenate([p[1] for p in parts])[order]
            if coords is None:
                keys_sorted = k[order]
                coords = np.concatenate([p[2] for p in parts])[order]
    run_dir = pathlib.Path(run_dir)
    tmp = run_dir / (FILENAME + ".tmp")

    def write():
        # built in memory, written with plain file I/O: HDF5 (1.10) crashes with SIGSEGV when
        # the disk fills under it, a Python write raises ENOSPC and leaves only a partial .tmp
        image = io.BytesIO()
        with h5py.File(image, "w") as f:
            f.attrs["format_version"] = FORMAT_VERSION
            f.attrs["ranks"] = comm.size
            f.attrs["written_unix"] = time.time()
            f["vertex/key"] = keys_sorted
            f["vertex/xy"] = coords
            for path, values in gathered.items():
                f[f"functions/{path}"] = values
            _write_dict(f.create_group("stepper"), stepper.state_dict())
            _write_dict(f.create_group("run"), run_state)
            for name in files:
                f[f"files/{name}"] = (run_dir / name).read_text()
        with open(tmp, "wb") as out:
            out.write(image.getbuffer())
            out.flush()
            if FSYNC:
                os.fsync(out.fileno())
        os.replace(tmp, run_dir / FILENAME)
    # a failure (a full disk) is raised on every rank; the last complete checkpoint stays
    guard.on_root(comm, f"writing {FILENAME}", write, cleanup=lambda: tmp.unlink(missing_ok=True))


def _write_dict(group, d):
    for k, v in d.items():
        if v is None:
            group.attrs[k] = "__none__"
        elif np.ndim(v) == 0:
            group.attrs[k] = v
        else:
            group[k] = np.asarray(v)


def _read_dict(group):
    d = {k: (None if isinstance(v, str) and v == "__none__" else _plain(v)) for k, v in group.attrs.items()}
    d.update({k: group[k][()] for k in group})
    return d


def _plain(v):
    if isinstance(v, np.generic):
        return v.item()
    return v


def exists(run_dir):
    return (pathlib.Path(run_dir) / FILENAME).is_file()


def check_exists(comm, run_dir):
    """Collective: CheckpointError unless ``run_dir`` has a checkpoint (rank 0 looks)."""
    missing = comm.bcast(not exists(run_dir) if comm.rank == 0 else None, root=0)
    if missing:
        raise CheckpointError(f"no checkpoint in '{run_dir}' (nothing to continue from)")


def read(comm, run_dir):
    """The checkpoint's contents on every rank (rank 0 reads, then broadcasts: it is small)."""
    check_exists(comm, run_dir)
    data, error = None, None
    if comm.rank == 0:
        try:
            with h5py.File(pathlib.Path(run_dir) / FILENAME, "r") as f:
                data = {"ranks": int(f.attrs["ranks"]), "key": f["vertex/key"][()], "xy": f["vertex/xy"][()],
                        "functions": {f"{n}/{i}": f[f"functions/{n}/{i}"][()]
                                      for n in f["functions"] for i in f[f"functions/{n}"]},
                        "stepper": _read_dict(f["stepper"]), "run": _read_dict(f["run"]),
                        "files": {n: f["files"][n][()].decode() for n in f.get("files", {})}}
        except (OSError, KeyError) as e:
            error = f"cannot read the checkpoint in '{run_dir}': {e}"
    error = comm.bcast(error, root=0)
    if error:
        raise CheckpointError(error)
    return comm.bcast(data, root=0)


def load_fields(comm, data, model):
    """Put a checkpoint's fields into the model (raises CheckpointError on another mesh).
    The stepper's counters go in with ``stepper.load_state_dict(data["stepper"])``."""
    functions = model.state_functions()
    missing = {n.split("/")[0] for n in data["functions"]} ^ set(functions)
    if missing:
        raise CheckpointError(f"the checkpoint's fields do not match this run's ({', '.join(sorted(missing))})")
    for name, i, V_sub, dofs, keys, xy in _layout(model):
        pos = np.searchsorted(data["key"], keys)
        ok = (pos < len(data["key"])) & (data["key"][np.minimum(pos, len(data["key"]) - 1)] == keys)
        ok = comm.allreduce(bool(ok.all()), op=MPI.LAND)
        if not ok or comm.allreduce(float(np.max(np.abs(data["xy"][pos] - xy), initial=0.0)),
                                    op=MPI.MAX) > 1e-9:
            raise CheckpointError("the checkpoint was written on a different mesh")
        functions[name].x.array[dofs] = data["functions"][f"{name}/{i}"][pos]
    for fn in functions.values():
        fn.x.scatter_forward()


class Policy:
    """When to write: every N accepted steps and/or every M minutes of wall time, and at the end.

    The decision is rank 0's clock broadcast, so every rank takes the same branch."""

    def __init__(self, comm, params):
        self.comm = comm
        self.every, self.seconds = params.every, params.minutes * 60.0
        self.last_step, self.last_time = None, time.monotonic()

    def due(self, step):
        if step == self.last_step:
            return False
        by_step = self.every > 0 and step % self.every == 0
        by_time = self.seconds > 0 and time.monotonic() - self.last_time >= self.seconds
        return bool(self.comm.bcast(by_step or by_time, root=0))

    def written(self, step):
        self.last_step, self.last_time = step, time.monotonic()
