"""One run: the scene's simulation (simulation.py) and its observers (observers.py) in a run
folder, under the guard (guard.py).  ``_run`` is the whole story on one screen; a restart builds
the same simulation and then loads its state (``load_checkpoint``), nothing else differs.

Everything is collective; printing and small files are rank 0's.
"""
import dataclasses
import functools
import os
import pathlib
import resource
import sys
import time

from mpi4py import MPI

# domain imports gmsh, which (4.8) resets SIGINT at import: here, before the guard's handlers
from . import (analysis, checkpoint, compat, domain, energetics_run, fieldio, guard, locks,  # noqa: F401
               output, petsc_check, plots, resume, runio, sentinel, stepper as S)
from .observers import Baseline, FieldSeries, HistoryFile, Pearls, build as build_observers, log
from .simulation import Simulation


def run(p, out_dir, overwrite=False, comm=MPI.COMM_WORLD, restart=False):
    """Run the scene ``p`` into ``out_dir``; returns the summary dict.

    restart=True continues the run in ``out_dir`` from its checkpoint (see checkpoint.py).
    Bad input (PETSc options included) raises before anything is written; any failure or
    signal after the folder is the run's ends in a summary (guard.py)."""
    if p.scene.kind == "energetics":
        return energetics_run.run(p, out_dir, overwrite, comm)
    unused = petsc_check.check(comm, p.solver, S.default_petsc(p.solver))
    if unused:
        log(comm, f"dolfinx_pearl: warning: PETSc option(s) {' '.join(unused)} not used by the "
                  "solver (misspelt?)", file=sys.stderr)
    with guard.RunGuard(comm) as run_guard:
        return _run(p, out_dir, overwrite, comm, restart, run_guard)
    return run_guard.summary  # the guard turned a failure or a signal into this summary


def _run(p, out_dir, overwrite, comm, restart, run_guard):
    wall0 = time.perf_counter()
    out_dir, lock, saved = open_folder(comm, out_dir, overwrite, restart)
    watch = sentinel.start(comm, out_dir)  # writes the status if mpirun or SIGKILL ends us first
    base, summary = starting_baseline(wall0, saved), starting_summary(p, comm, saved)
    run_guard.folder(out_dir, summary, lock, watch)
    announce = functools.partial(write_announcement, p, out_dir, summary, run_guard)
    if not restart:
        announce()
    sim = Simulation.from_scene(p, comm, phase=run_guard.phase, profile=True)
    report_unknowns(sim, summary)
    resumed = load_checkpoint(sim, saved, out_dir, announce) if restart else None
    observers = build_observers(sim, out_dir, base, summary, resumed)
    status, message, crashed = "completed", "", False
    try:
        if resumed is None:
            initial_state(sim, run_guard, observers, base)
        summary.update(energy_helfrich_initial=base.energy0, area_initial=base.area0,
                       volume_initial=base.volume0)
        stepper = sim.start_stepping(area_target=base.area0, state=resumed and resumed.stepper_state)
        run_guard.stop.watch(stepper)
        run_guard.current = "stepping"
        stepper.run(observers.record, on_progress=lambda m: log(comm, m),
                    on_boundary=observers.on_boundary)
        observers.on_end()
        run_guard.current = "writing the final outputs"
        status, message = end_status(stepper, run_guard, p.time)
    except S.StepFailed as e:
        status, message = "failed", str(e)
        summary["error"] = message
    except BaseException:
        crashed = True  # the guard reports it; writing more on the way out could only fail again
        raise
    finally:
        observers.close(crashed)
    final_summary(sim, observers, summary, status, message, base)
    write_figures_and_summary(sim, observers, summary, out_dir)
    if watch is not None:
        watch.close()
    lock.release()
    log(comm, f"{p.scene.name}: {status}{' (' + message + ')' if message else ''}; "
              f"{summary['steps']} steps, t={summary['t']:.6g}, wall {summary['wall_s']:.1f} s -> {out_dir}")
    return summary


def open_folder(comm, out_dir, overwrite, restart):
    """(folder, its lock, the checkpoint's contents on a restart else None).  A refusal leaves
    no lock or folder behind."""
    lock = locks.FolderLock(comm, out_dir).acquire()
    try:
        if restart:
            return pathlib.Path(out_dir), lock, checkpoint.read(comm, out_dir)
        return output.prepare_dir(comm, out_dir, overwrite), lock, None
    except (output.OutputError, checkpoint.CheckpointError):
        lock.abandon()
        raise


def starting_baseline(wall0, saved):
    """A new run's baseline (its area, volume and energy follow with the initial state), or a
    restart's from its checkpoint: the wall time counts on from it."""
    if saved is None:
        return Baseline(wall0)
    was = saved["run"]
    return Baseline(wall0 - was["wall_s"], was["restarts"] + 1, was["area0"], was["volume0"],
                    was["energy_helfrich_initial"], was.get("density_total_initial"))


def starting_summary(p, comm, saved):
    """summary.json as the run starts (a restart's: with its counts)."""
    summary = {"status": "running", "scene": p.scene.name, "ranks": comm.size,
               "parameters": p.to_dict(), "versions": compat.library_versions()}
    if saved is not None:
        summary.update(restarts=saved["run"]["restarts"] + 1, restarted_from_step=saved["stepper"]["step"],
                       checkpoint_ranks=saved["ranks"])
    return summary


def write_announcement(p, out_dir, summary, run_guard):
    """scene.toml and the running summary.json (on a restart too: a changed time.t_end etc.
    holds for later restarts); from here on the folder is the run's own."""
    def write():
        tmp = out_dir / "scene.toml.tmp"
        tmp.write_text(p.to_toml())
        os.replace(tmp, out_dir / "scene.toml")
        runio.write_json_atomic(out_dir / "summary.json", summary)
    guard.on_root(run_guard.comm, "writing summary.json", write)
    run_guard.announced()


def report_unknowns(sim, summary):
    p, model = sim.scene, sim.model
    dofs = model.unknowns_per_field()
    summary["unknowns"] = dofs
    summary["unknowns_total"] = sum(v for k, v in dofs.items() if "data" not in k)
    log(sim.comm, f"{p.scene.name}: {summary['unknowns_total']} unknowns "
                  f"({', '.join(f'{k} {v}' for k, v in dofs.items())}) on {sim.comm.size} rank(s); "
                  f"C0 = {p.derived.c0:.6g} (C0 lambda = {p.derived.c0_lambda:.4g}), "
                  f"area constraint: {model.constraint}")


@dataclasses.dataclass
class Resumed:
    """A run continued from its checkpoint: where it stood, and its files cut back to it."""
    t: float
    step: int
    stepper_state: dict  # for TimeStepper.load_state_dict
    rows: list           # history.csv's rows up to the checkpoint, typed
    mesh_xpath: str      # the XDMF mesh block the continued steps point at


def load_checkpoint(sim, saved, out_dir, announce):
    """The state of a restart, into the simulation just built: the checkpoint's fields (first:
    they refuse another mesh, before anything is written), then history.csv and fields.xdmf
    cut back to the checkpoint -- the continued run writes what came after it again."""
    comm = sim.comm
    checkpoint.load_fields(comm, saved, sim.model)
    announce()
    t, step = saved["stepper"]["t"], saved["stepper"]["step"]

    def cut_back():
        rows = resume.truncate_history(out_dir / "history.csv", step)
        resume.restore_xdmf(out_dir / "fields.xdmf", saved["files"]["fields.xdmf"])
        return rows
    rows = comm.bcast(guard.on_root(comm, "cutting the run back to its checkpoint", cut_back), root=0)
    mesh_xpath = fieldio.continue_series(comm, out_dir, sim.mesh)
    log(comm, f"{sim.scene.scene.name}: continuing from the checkpoint at step {step}, t={t:.6g} "
              f"(written on {saved['ranks']} rank(s))")
    return Resumed(t, step, saved["stepper"], rows, mesh_xpath)


def initial_state(sim, run_guard, observers, base):
    """A new run's state at t = 0: Phi and mu of the initial phi, the relaxed profile, the
    baseline's area and volume, the step-0 row."""
    model = sim.model
    sim.compute_initial_state()
    observers.of(FieldSeries).have_state(0.0)  # a good state from here on, even if relaxing fails
    run_guard.phase("relaxing the initial profile")
    sim.relax(log=lambda m: log(sim.comm, m), stop=run_guard.stop)
    run_guard.phase("starting the time loop")  # stops here if a signal ended the relaxation
    base.area0 = model.assemble(model.area_form)
    base.volume0 = model.assemble(model.volume_form)
    first = observers.record(dict(step=0, t=0.0, dt=0.0, newton_its=0, linear_its=0, snes_fnorm=0.0))
    base.energy0 = first["energy_helfrich"]


def end_status(stepper, run_guard, time_params):
    """(status, message) of a loop that ended without a failure."""
    if stepper.stopped:
        return "interrupted", f"stopped by {run_guard.agreed_signal()} at t={stepper.t:.6g}"
    if stepper.t < time_params.t_end * (1 - 1e-12) and time_params.t_end > 0:
        return "completed", f"stopped at time.max_steps={time_params.max_steps}"
    return "completed", ""


def final_summary(sim, observers, summary, status, message, base):
    """The run's numbers into the summary (collective)."""
    comm, stepper = sim.comm, sim.stepper
    mem = comm.allreduce(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, op=MPI.SUM)
    rows = observers.of(HistoryFile).rows
    last = rows[-1] if rows else {}
    newton_total = sum(r.get("newton_its", 0) for r in rows)
    summary.update(
        status=status, message=message, steps=last.get("step", 0), t=last.get("t", 0.0),
        wall_s=time.perf_counter() - base.wall0, peak_memory_mb=mem,
        energy_helfrich=last.get("energy_helfrich"), area=last.get("area"),
        volume=last.get("volume"), area_drift=last.get("area_drift"),
        volume_drift=last.get("volume_drift"),
        rejected_steps=stepper.rejected if stepper else 0,
        newton_its_total=int(newton_total),
        final_snes_residual=last.get("snes_fnorm"), paper_units=output.paper_units(sim.scene, rows),
        newton_its_per_step=newton_total / max(last.get("step", 0), 1),
        **(stepper.report() if stepper else {}),
        timing=sim.profile.report(last.get("step", 0)),
        energy_monotone=bool(all(b["energy_helfrich"] <= a["energy_helfrich"] * (1 + 1e-9) + 1e-12
                                 for a, b in zip(rows, rows[1:]))),
    )
    if sim.model.density is not None and last:
        summary.update(density_total_initial=base.density0, density_total=last["density_total"],
                       density_added=last["density_added"], density_drift=last["density_drift"])
    pearls = observers.of(Pearls)
    if pearls:
        summary.update(pearls.report(comm, summary["t"]))


def write_figures_and_summary(sim, observers, summary, out_dir):
    """shape.png, energy.png (strip.png and pearls.png with the pearl analysis), summary.json."""
    name, comm = sim.scene.scene.name, sim.comm
    points, phi, cells = fieldio.gather_phi(sim.model)
    rows, pearls = observers.of(HistoryFile).rows, observers.of(Pearls)

    def write():
        title = f"{name}: t = {summary['t']:.4g}" + (
            f", E = {summary['energy_helfrich']:.4g}" if rows else " (no state computed)")
        coords = sim.model.coords  # 3D: the shape is the profile averaged over azimuth
        profile = (analysis.membrane_profile(points, phi, cells=cells, coords=coords)
                   if coords.gdim == 3 else None)
        plots.plot_shape(out_dir / "shape.png", points, phi, title, profile)
        plots.plot_energy(out_dir / "energy.png", rows, name)
        if pearls and rows:  # no rows: the initial state or its relaxation failed
            plots.plot_strip(out_dir / "strip.png", pearls.tracker.snapshots, f"{name}: membrane over time")
            plots.plot_pearls(out_dir / "pearls.png", rows, name)
        summary["restartable"] = checkpoint.exists(out_dir)
        runio.write_json_atomic(out_dir / "summary.json", summary)
    guard.on_root(comm, "writing the figures and summary.json", write)
