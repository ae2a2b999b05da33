"""Checkpoints: enough of a run's state to continue it exactly, written by every rank in parallel.

What is saved is generic: every Function in ``model.state_functions()`` (name -> Function,
scalar or mixed P1), the stepper's ``state_dict()`` (scalars and small arrays: t, dt, step
counters, multiplier, whatever a time scheme adds) and the run's own bookkeeping (initial
area/volume/energy, wall time so far).  There is no generator state to save: the initial
perturbation is regenerated from ``initial.seed`` in scene.toml, and the thermal noise
(model.kT, noise.py) is counter-based, its normals a function of (seed, step index, cell), so
the stepper's step counter is its whole state (and the seed is saved with it, to be checked).

Partition independence.  Field values are stored per mesh vertex under the vertex's *input*
index (gmsh's node order on rank 0, which is deterministic for a scene), with the vertex
coordinates beside them.  A restart on any number of ranks looks its own dofs up by that key,
so the state it continues from is bit-for-bit the saved one (the continuation then differs
from a run on the original rank count only by parallel round-off).

Parallel files (format 2).  Debian's h5py is serial (``h5py.get_config().mpi`` is False on
Debian 12 and 13), so every rank writes its own owned vertices, sorted by key, to
``checkpoint.parts/<generation>/rank-<r>.h5``; then rank 0 writes ``checkpoint.h5``: the
stepper, the run's bookkeeping, the XDMF index, the parts' names and sizes, and virtual
datasets (HDF5 VDS) ``vertex/key``, ``vertex/xy``, ``functions/<name>/<i>`` over the parts,
so h5py and h5dump read the whole state from checkpoint.h5 as before (in the writers' rank
order, not sorted).  A restart reads the parts directly: rank q reads parts q, q + Q, ...,
sends each record to the rank that serves its key (key mod Q) and asks those ranks for the
keys of its own vertices -- no rank holds more than its share.  Format 1 (one file, rank 0's,
sorted by key) is still read (by rank 0, through the same exchange).

The XDMF index (fields.xdmf) is saved with it as text, so a restart puts back the index as it
was at the checkpoint whatever state a kill left the file in.

Atomicity.  Each file is built in memory and written with plain file I/O; checkpoint.h5 goes
to ``checkpoint.h5.tmp`` and is renamed, after every part is on disk: the file under the real
name always names a complete generation of parts (a full disk mid-write leaves the last one:
the failure removes the .tmp and the new generation; what a SIGKILL leaves, the next checkpoint
removes).  The older generations are removed once the new checkpoint.h5 is in place.
"""
import io
import os
import pathlib
import shutil
import time

import h5py
import numpy as np
from mpi4py import MPI

from . import guard

FILENAME = "checkpoint.h5"
PARTS = "checkpoint.parts"  # the ranks' files, one folder per generation
FORMAT_VERSION = 2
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
    """Write the checkpoint (collective; every rank writes its part, then rank 0 the index).

    ``files``: small text files of the run folder to snapshot with it (fields.xdmf: the XDMF
    index as it is at this step, which a SIGKILL in a later step may leave half-written)."""
    run_dir = pathlib.Path(run_dir)
    generation = comm.bcast(f"step-{stepper.step:08d}-{time.time_ns()}" if comm.rank == 0 else None)
    folder = run_dir / PARTS / generation
    tmp = run_dir / (FILENAME + ".tmp")

    def gone():
        tmp.unlink(missing_ok=True)
        shutil.rmtree(folder, ignore_errors=True)
    try:
        guard.on_root(comm, f"writing {FILENAME}", folder.mkdir, 0o777, True)
        datasets = guard.on_all(comm, f"writing {FILENAME}", _write_part, comm, folder, model)
        counts = comm.gather(datasets, root=0)
        guard.on_root(comm, f"writing {FILENAME}", _write_index, comm, run_dir, folder, counts,
                      stepper.state_dict(), run_state, files, cleanup=gone)
    except guard.RunError:
        if comm.rank == 0:
            gone()
        raise
    if comm.rank == 0:  # the new checkpoint.h5 names this generation only: the others can go
        for old in (run_dir / PARTS).iterdir():
            if old.name != generation:
                shutil.rmtree(old, ignore_errors=True)


def _part_name(rank):
    return f"rank-{rank:05d}.h5"


def _write_part(comm, folder, model):
    """This rank's owned vertices, sorted by key: {dataset path: (shape, dtype)} of what it wrote."""
    functions = model.state_functions()
    arrays = {}
    for name, i, V_sub, dofs, keys, xy in _layout(model):
        own = _owned(V_sub, dofs)
        order = np.argsort(keys[own], kind="stable")
        arrays[f"functions/{name}/{i}"] = functions[name].x.array[dofs[own]][order]
        if "vertex/key" not in arrays:
            arrays["vertex/key"], arrays["vertex/xy"] = keys[own][order], xy[own][order]
    image = io.BytesIO()
    with h5py.File(image, "w") as f:
        f.attrs["rank"] = comm.rank
        for path, values in arrays.items():
            f[path] = values
    _write_bytes(folder / _part_name(comm.rank), image)
    return {path: (v.shape, v.dtype.str) for path, v in arrays.items()}


def _write_index(comm, run_dir, folder, parts, stepper_state, run_state, files):
    """checkpoint.h5 (rank 0): the run's state and the virtual datasets over the parts."""
    image = io.BytesIO()
    with h5py.File(image, "w") as f:
        f.attrs["format_version"] = FORMAT_VERSION
        f.attrs["ranks"] = comm.size
        f.attrs["written_unix"] = time.time()
        f.attrs["parts"] = str(folder.relative_to(run_dir))
        f["parts/vertices"] = np.array([p["vertex/key"][0][0] for p in parts], dtype=np.int64)
        for path, (shape, dtype) in parts[0].items():
            total = sum(p[path][0][0] for p in parts)
            layout = h5py.VirtualLayout(shape=(total,) + tuple(shape[1:]), dtype=dtype)
            at = 0
            for rank, p in enumerate(parts):
                n = p[path][0][0]
                if n == 0:
                    continue
                source = h5py.VirtualSource(f"{folder.relative_to(run_dir)}/{_part_name(rank)}", path,
                                            shape=p[path][0])
                layout[at:at + n] = source
                at += n
            f.create_virtual_dataset(path, layout)
        _write_dict(f.create_group("stepper"), stepper_state)
        _write_dict(f.create_group("run"), run_state)
        for name in files:
            f[f"files/{name}"] = (run_dir / name).read_text()
    tmp = run_dir / (FILENAME + ".tmp")
    _write_bytes(tmp, image)
    os.replace(tmp, run_dir / FILENAME)


def _write_bytes(path, image):
    # built in memory, written with plain file I/O: HDF5 (1.10) crashes with SIGSEGV when
    # the disk fills under it, a Python write raises ENOSPC and leaves only a partial file
    with open(path, "wb") as out:
        out.write(image.getbuffer())
        out.flush()
        if FSYNC:
            os.fsync(out.fileno())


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
    """The checkpoint's contents on every rank (rank 0 reads checkpoint.h5, which is small, and
    broadcasts it), with ``records``: this rank's share of the stored vertices (load_fields)."""
    check_exists(comm, run_dir)
    data, whole, error = None, None, None
    if comm.rank == 0:
        try:
            data = _read_index(pathlib.Path(run_dir))
            whole = data.pop("whole", None)  # format 1: rank 0 keeps it, the exchange shares it
        except (OSError, KeyError) as e:
            error = f"cannot read the checkpoint in '{run_dir}': {e}"
    error = comm.bcast(error, root=0)
    if error:
        raise CheckpointError(error)
    data = comm.bcast(data, root=0)
    if data["format_version"] == 1:
        data["records"] = whole
        return data
    try:
        data["records"], error = _read_parts(pathlib.Path(run_dir), data, comm.rank, comm.size), None
    except (OSError, KeyError) as e:
        error = f"cannot read the checkpoint in '{run_dir}': {e}"
    error = next((e for e in comm.allgather(error) if e), None)
    if error:
        raise CheckpointError(error)
    return data


def _read_index(run_dir):
    with h5py.File(run_dir / FILENAME, "r") as f:
        version = int(f.attrs.get("format_version", 1))
        if version not in (1, 2):
            raise OSError(f"checkpoint format {version} is not one this version reads (1, 2)")
        data = {"format_version": version, "ranks": int(f.attrs["ranks"]),
                "stepper": _read_dict(f["stepper"]), "run": _read_dict(f["run"]),
                "files": {n: f["files"][n][()].decode() for n in f.get("files", {})},
                "paths": sorted(f"functions/{n}/{i}" for n in f["functions"] for i in f[f"functions/{n}"])}
        if version == 1:
            data["whole"] = {path: f[path][()] for path in ["vertex/key", "vertex/xy"] + data["paths"]}
        else:
            data["parts"] = (f.attrs["parts"], len(f["parts/vertices"]))
    return data


def _read_parts(run_dir, data, rank, size):
    """The records of the parts this rank reads: parts rank, rank + size, ..."""
    folder, n_parts = data["parts"]
    chunks = []
    for j in range(rank, n_parts, size):
        with h5py.File(run_dir / folder / _part_name(j), "r") as f:
            chunks.append({path: f[path][()] for path in ["vertex/key", "vertex/xy"] + data["paths"]})
    if not chunks:
        return None  # nothing read here: load_fields sends empty arrays
    return {path: np.concatenate([c[path] for c in chunks]) for path in chunks[0]}


def _exchange(comm, dest, arrays):
    """Send row k of every array to rank dest[k] (alltoall): per source rank, its rows for us,
    and the order the rows were sent in."""
    order = np.argsort(dest, kind="stable")
    cut = np.searchsorted(dest[order], np.arange(comm.size + 1))
    return comm.alltoall([[a[order[cut[r]:cut[r + 1]]] for a in arrays] for r in range(comm.size)]), order


def _served(comm, data, model):
    """The records of the keys this rank serves (key mod size), sorted by key."""
    paths = ["vertex/key", "vertex/xy"] + data["paths"]
    records = data["records"]
    if records is None:  # empty, shaped like the layout's fields (key, xy (n, gdim), values)
        records = {"vertex/key": np.zeros(0, np.int64), "vertex/xy": np.zeros((0, model.coords.gdim))}
        records.update({p: np.zeros(0) for p in data["paths"]})
    got, _ = _exchange(comm, records["vertex/key"] % comm.size, [records[p] for p in paths])
    served = [np.concatenate([g[k] for g in got]) for k in range(len(paths))]
    order = np.argsort(served[0], kind="stable")
    return [a[order] for a in served]


def load_fields(comm, data, model):
    """Put a checkpoint's fields into the model (raises CheckpointError on another mesh).
    The stepper's counters go in with ``stepper.load_state_dict(data["stepper"])``.  Collective:
    each rank gets the values of its vertices from the ranks that serve their keys."""
    functions = model.state_functions()
    missing = {p.split("/")[1] for p in data["paths"]} ^ set(functions)
    if missing:
        raise CheckpointError(f"the checkpoint's fields do not match this run's ({', '.join(sorted(missing))})")
    served = _served(comm, data, model)
    layout = _layout(model)
    want = np.unique(np.concatenate([entry[4] for entry in layout]))
    asked, order = _exchange(comm, want % comm.size, [want])
    replies = comm.alltoall([_lookup(served, a[0]) for a in asked])
    answer = [np.concatenate([r[k] for r in replies]) for k in range(len(served) + 1)]
    for k, a in enumerate(answer):  # back to the order of want
        answer[k] = np.empty_like(a)
        answer[k][order] = a
    found, xy, values = answer[0], answer[2], dict(zip(data["paths"], answer[3:]))
    for name, i, V_sub, dofs, keys, xy_mine in layout:
        pos = np.searchsorted(want, keys)
        ok = comm.allreduce(bool(found[pos].all()), op=MPI.LAND)
        if not ok or comm.allreduce(float(np.max(np.abs(xy[pos] - xy_mine), initial=0.0)),
                                    op=MPI.MAX) > 1e-9:
            raise CheckpointError("the checkpoint was written on a different mesh")
        functions[name].x.array[dofs] = values[f"functions/{name}/{i}"][pos]
    for fn in functions.values():
        fn.x.scatter_forward()


def _lookup(served, keys):
    """[found, key, xy, values...] of the served records at ``keys`` (zeros where not found)."""
    pos = np.minimum(np.searchsorted(served[0], keys), max(len(served[0]) - 1, 0))
    if not len(served[0]):
        return [np.zeros(len(keys), bool)] + [np.zeros((len(keys),) + a.shape[1:], a.dtype) for a in served]
    found = served[0][pos] == keys
    return [found] + [a[pos] for a in served]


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
