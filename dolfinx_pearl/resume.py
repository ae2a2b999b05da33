"""Continuing a run folder from its checkpoint: cut history.csv and the XDMF series back to it.

After a crash (SIGKILL, node failure) history rows and XDMF steps may exist past the last
checkpoint; the continued run recomputes them, so they are dropped first and nothing is
duplicated.  Every file is rewritten under a temporary name and renamed.

If the restart runs on a different partition (another number of ranks), dolfinx writes field
values in that partition's node order, so the new steps cannot share the old mesh block: the
new mesh is added to the same fields.xdmf/fields.h5 under another name (``mesh_1``, ...) and
the new steps point at it (XDMF allows a mesh per time step; ParaView reads it as one series).
"""
import csv
import os
import pathlib
import xml.etree.ElementTree as ET

from . import runio, scenes


INT_COLUMNS = {"step", "newton_its", "linear_its", "rejected_steps", "n_pearls"}


def _replace_text(path, text):
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def truncate_history(path, last_step):
    """Keep rows with step <= last_step (rank 0); returns them as typed dicts."""
    path = pathlib.Path(path)
    with open(path, newline="") as f:
        lines = f.read().splitlines(keepends=True)
    header = next(csv.reader(lines[:1]))
    kept, rows = [lines[0]], []
    for line in lines[1:]:
        values = next(csv.reader([line]), [])
        if len(values) != len(header) or not line.endswith("\n"):
            break  # a torn last line (SIGKILL mid-write): never past the checkpoint
        row = dict(zip(header, values))
        if int(row["step"]) > last_step:
            break
        kept.append(line)
        rows.append({k: _typed(k, v) for k, v in row.items()})
    if not rows or rows[-1]["step"] != last_step:
        raise RuntimeError(f"{path} does not reach the checkpoint's step {last_step}")
    _replace_text(path, "".join(kept))
    return rows


def _typed(column, value):
    if value == "":
        return ""
    return int(value) if column in INT_COLUMNS else float(value)


def restore_xdmf(xdmf_path, text):
    """Put back the XDMF index saved with the checkpoint (rank 0) and delete the HDF5
    datasets of later steps, which it does not reference (the continued run rewrites them)."""
    import h5py  # not at import: the cli imports this module before it sets HDF5_USE_FILE_LOCKING
    xdmf_path = pathlib.Path(xdmf_path)
    referenced = {item.text.strip().split(":", 1)[1] for item in ET.fromstring(text).iter("DataItem")}
    with runio.writing(xdmf_path.parent), h5py.File(xdmf_path.with_suffix(".h5"), "a") as f:
        _replace_text(xdmf_path, text)
        for field in list(f.get("Function", {})):
            group = f["Function"][field]
            for key in list(group):
                if f"/Function/{field}/{key}" not in referenced:
                    del group[key]


RESTART_KEYS = {"time.t_end", "time.max_steps", "output.progress", "checkpoint.every", "checkpoint.minutes"}


def restart_params(run_dir, overrides):
    """The run's own scene.toml plus overrides that keep it the same run (no dolfinx)."""
    scene = pathlib.Path(run_dir) / "scene.toml"
    if not scene.is_file():
        raise scenes.SceneError(f"'{run_dir}' is not a run folder (no scene.toml)")
    params = scenes.load(scene, overrides)
    base, given = scenes.load(scene).to_dict(), params.to_dict()
    changed = [f"{s}.{k}" for s, values in given.items() if s != "derived"
               for k, v in values.items() if v != base[s][k]]
    bad = [c for c in changed if c not in RESTART_KEYS]
    if bad:
        raise scenes.SceneError(f"--restart cannot change {', '.join(bad)} (only {', '.join(sorted(RESTART_KEYS))})")
    return params
