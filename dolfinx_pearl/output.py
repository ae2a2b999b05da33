"""What a run writes besides its fields (fieldio.py) and pictures (plots.py): the output folder,
history.csv and summary.json (runio.write_json_atomic).  No dolfinx.

Files are written collectively (XDMF) or by rank 0 (CSV, JSON, PNG).  summary.json is written
at the start with status "running" and replaced atomically (temporary name, then rename) at the
end, so a folder never looks like a completed run when it is not.
"""
import csv
import os
import pathlib
import shutil

from . import guard, runio


HISTORY_COLUMNS = ["step", "t", "dt", "newton_its", "linear_its", "wall_s", "energy_helfrich",
                   "area", "volume", "area_drift", "volume_drift", "c0_lambda", "sigma", "snes_fnorm",
                   "rejected_steps", "error_estimate", "jacobian_builds"]
PEARL_COLUMNS = ["n_pearls", "min_neck", "connected"]  # when the scene tracks pearls
# model.density = dynamic: the total N = int b rho, what the source added, (N - N0 - added) / N0
DENSITY_COLUMNS = ["density_total", "density_added", "density_drift"]
# and with model.kT > 0: the shares of N and of \int b on the nodes where rho's noise acts
DENSITY_NOISE_COLUMNS = ["density_noise_share", "density_noise_area"]
SPREAD_COLUMN = "azimuthal_spread"  # 3D, besides: the membrane's largest spread of r over azimuth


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


def c0_lambda(c0, volume, area):
    """C0 V/A: the spontaneous curvature in the paper's unit 1/lambda with lambda = V/A of the
    shape as it is now (the diffuse volume and area), not of the initial shape.  ``c0``: the
    scene's C0^(0) (Helfrich convention, scene.derived.c0), as the figure captions quote it."""
    return c0 * volume / area


def paper_units(scene, rows):
    """The run's numbers in the paper's normalised units (kappa = 1, lambda = 1), lambda = V/A
    of the initial state (history row 0).  Lengths scale by lambda, area by lambda^2, volume by
    lambda^3; the Canham-Helfrich energy is in units of kappa and scale-free (unchanged).  Time:
    x = lambda x', eps = lambda eps' leave Phi and mu unchanged and turn d phi/dt = M lap(mu)
    into d phi/dt' = lap'(mu) with t' = t M / lambda^2, so the time unit is lambda^2 / M.
    None without a recorded state."""
    if not rows:
        return None
    first, last = ({k: float(r[k]) for k in ("t", "energy_helfrich", "area", "volume")}
                   for r in (rows[0], rows[-1]))
    lam = first["volume"] / first["area"]
    time_unit = lam ** 2 / scene.model.mobility
    c0 = scene.derived.c0
    return {"lambda": lam, **dict(
        kappa=1.0, length_unit=lam, time_unit=time_unit,
        eps=scene.model.eps / lam, c0_lambda_nominal=scene.derived.c0_lambda,
        c0_lambda_initial=c0_lambda(c0, first["volume"], first["area"]),
        c0_lambda_final=c0_lambda(c0, last["volume"], last["area"]),
        t_final=last["t"] / time_unit, energy_helfrich_final=last["energy_helfrich"],
        area_final=last["area"] / lam ** 2, volume_final=last["volume"] / lam ** 3,
        lambda_final=last["volume"] / last["area"] / lam)}


def _fmt(v):
    if isinstance(v, float):
        return repr(v)
    return v
