"""One run: build what the scene needs, step, write, report.

Data flow: scene (scenes.Scene) -> domain (gmsh -> dolfinx mesh) -> model (UFL forms) -> stepper
(SNES) -> outputs.  Everything is collective; printing and small files are rank 0's.
"""
import dataclasses
import logging
import os
import pathlib
import resource
import sys
import time

import numpy as np
from mpi4py import MPI

# domain imports gmsh, which (4.8) resets SIGINT at import: here, before the guard's handlers
from . import (checkpoint, compat, domain, energetics_run, fieldio, guard, locks, output,  # noqa: F401
               petsc_check, plots, resume, runio, sentinel, stepper as S)
from .simulation import Simulation
from .pearls import PearlTracker


def log(comm, msg, file=None):
    if comm.rank == 0:
        print(msg, file=file or sys.stdout, flush=True)


def relax_profile(model, solver, p, log, stop=None):
    """Let the sampled tanh profile settle into the mesh's own equilibrium profile.

    A tanh sampled at the nodes is not a discrete equilibrium: its discrete Phi is O((h/eps)^2)
    across the whole membrane, a spurious energy proportional to the area that swamps the
    bending energy as eps/R falls (results/oracles/).  The model's own dynamics removes it on
    the interface time scale eps^2/M, while the shape moves on the far slower scale R^6/(M eps^4),
    so a few eps^2/M of backward Euler (no constraint, volume exactly conserved) give the
    initial state; the run's clock starts after it.
    """
    tau = p.model.eps ** 2 / p.model.mobility
    duration = p.initial.relax * tau
    if duration <= 0:
        return
    # backward Euler with Newton-count steps: only the end state matters, not its time accuracy
    tp = dataclasses.replace(p.time, t_end=duration, dt=0.01 * tau, dt_min=1e-4 * tau, dt_max=tau,
                             output_times=(), max_steps=0, scheme="be", adaptive="newton")
    relaxer = S.TimeStepper(model, solver, tp, area_target=model.assemble(model.area_form))
    if stop is not None:  # a guard.StopFlag: a signal ends the relaxation at a step boundary
        stop.watch(relaxer)
    guard.test_pause("relaxing")
    e0 = model.helfrich_energy()
    try:
        relaxer.run(lambda info: None)
    except S.StepFailed as e:
        raise S.StepFailed(f"relaxing the initial profile failed ({e}); initial.relax = 0 "
                           "starts from the sampled profile") from None
    if relaxer.stopped:
        return
    log(f"initial profile relaxed for {duration:.3g} ({relaxer.step} steps): "
        f"E {e0:.6g} -> {model.helfrich_energy():.6g}")


def stored_frames_before(run_dir, t):
    """The phi frames of fields.xdmf before time t (none if phi is not stored)."""
    try:
        output = runio.RunOutput(run_dir)
        steps = [s for s in output.steps("phi") if s.t < t * (1 - 1e-12)]
    except runio.RunOutputError:
        return []
    return (output.read(s) for s in steps)


def membrane_dissolved(model):
    """True when the inside phase is gone: phi >= 0 everywhere.  With eps C0 close to the mean
    of phi, the uniform mixture phi = mean has less phase-field energy than any membrane, and
    the run relaxes into it (results/stability/, high C0): a state with no membrane left."""
    return model.mesh.comm.allreduce(float(np.min(model.field("phi"))), op=MPI.MIN) >= 0.0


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
    logging.getLogger().setLevel(logging.WARNING)  # ffcx/cffi compile chatter
    wall0 = time.perf_counter()
    folder_lock = locks.FolderLock(comm, out_dir).acquire()
    try:
        if restart:
            out_dir = pathlib.Path(out_dir)
            saved = checkpoint.read(comm, out_dir)
            wall0 -= saved["run"]["wall_s"]  # wall time counts on from the checkpoint
        else:
            out_dir = output.prepare_dir(comm, out_dir, overwrite)
    except (output.OutputError, checkpoint.CheckpointError):
        folder_lock.abandon()  # refused: leave no lock or folder behind
        raise
    watch = sentinel.start(comm, out_dir)  # writes the status if mpirun or SIGKILL ends us first
    name = p.scene.name
    summary = {"status": "running", "scene": name, "ranks": comm.size,
               "parameters": p.to_dict(), "versions": compat.library_versions()}
    if restart:
        summary.update(restarts=saved["run"]["restarts"] + 1, restarted_from_step=saved["stepper"]["step"],
                       checkpoint_ranks=saved["ranks"])

    run_guard.folder(out_dir, summary, folder_lock, watch)

    def announce():
        def write():
            # on a restart too: a changed time.t_end etc. holds for later restarts
            tmp = out_dir / "scene.toml.tmp"
            tmp.write_text(p.to_toml())
            os.replace(tmp, out_dir / "scene.toml")
            runio.write_json_atomic(out_dir / "summary.json", summary)
        guard.on_root(comm, "writing summary.json", write)
        run_guard.announced()

    if not restart:
        announce()

    sim = Simulation.from_scene(p, comm, phase=run_guard.phase, profile=True)
    model = sim.model
    dofs = model.unknowns_per_field()
    summary["unknowns"] = dofs
    summary["unknowns_total"] = sum(v for k, v in dofs.items() if "data" not in k)
    log(comm, f"{name}: {summary['unknowns_total']} unknowns ({', '.join(f'{k} {v}' for k, v in dofs.items())}) "
              f"on {comm.size} rank(s); C0 = {p.derived.c0:.6g} "
              f"(C0 lambda = {p.derived.c0_lambda:.4g}), area constraint: {model.constraint}")

    # tubes: pearls and necks every step (a restart replays the stored frames before its
    # checkpoint, so the order of appearance covers the whole run at the output's resolution)
    track = p.output.pearls and p.geometry.shape == "tube"
    tracker = PearlTracker(model, p.time.t_end) if track else None
    pearl_columns = output.PEARL_COLUMNS if track else ()
    if restart:
        checkpoint.load_fields(comm, saved, model)  # first: it refuses another mesh
        announce()
        # drop what was written after the checkpoint; the continued run writes it again
        t_saved, step_saved = saved["stepper"]["t"], saved["stepper"]["step"]
        def cut_back():
            rows = resume.truncate_history(out_dir / "history.csv", step_saved)
            resume.restore_xdmf(out_dir / "fields.xdmf", saved["files"]["fields.xdmf"])
            return rows
        rows = guard.on_root(comm, "cutting the run back to its checkpoint", cut_back)
        mesh_xpath = fieldio.continue_series(comm, out_dir, sim.mesh)
        writer = fieldio.FieldWriter(comm, out_dir / "fields.xdmf", model, p.output.fields,
                                    new_file=False, mesh_xpath=mesh_xpath)
        history = output.History(comm, out_dir / "history.csv", pearl_columns,
                                 resume_rows=comm.bcast(rows, root=0))
        log(comm, f"{name}: continuing from the checkpoint at step {step_saved}, t={t_saved:.6g} "
                  f"(written on {saved['ranks']} rank(s))")
        if tracker:  # the record so far from the stored frames, then the restored state
            if comm.rank == 0:
                tracker.replay(stored_frames_before(out_dir, t_saved))
            tracker(t_saved)
    else:
        writer = fieldio.FieldWriter(comm, out_dir / "fields.xdmf", model, p.output.fields)
        history = output.History(comm, out_dir / "history.csv", pearl_columns)
    policy = checkpoint.Policy(comm, p.checkpoint)
    status, message = "completed", ""
    stepper, have_state, crashed = None, False, False
    try:
        if restart:
            area0, volume0 = saved["run"]["area0"], saved["run"]["volume0"]
            have_state = True
        else:
            sim.compute_initial_state()
            have_state = True  # from here on the state is a good one, even if relaxing fails
            run_guard.phase("relaxing the initial profile")
            sim.relax(log=lambda m: log(comm, m), stop=run_guard.stop)
            run_guard.phase("starting the time loop")  # stops here if a signal ended the relaxation
            area0 = model.assemble(model.area_form)
            volume0 = model.assemble(model.volume_form)
        stepper = sim.start_stepping(area_target=area0)
        if restart:
            stepper.load_state_dict(saved["stepper"])
            policy.written(stepper.step)

        def record(info):
            e = model.helfrich_energy()
            a = model.assemble(model.area_form)
            v = model.assemble(model.volume_form)
            row = dict(info, energy_helfrich=e, area=a, volume=v,
                       area_drift=(a - area0) / area0, volume_drift=(v - volume0) / volume0,
                       c0_lambda=output.c0_lambda(p.derived.c0, v, a),
                       sigma=float(model.sigma.value) if model.sigma is not None else "",
                       wall_s=time.perf_counter() - wall0,
                       rejected_steps=info.get("rejected", 0))
            if tracker:
                row.update(tracker(info["t"]))
            history.append(row)
            if info["step"] % p.output.every == 0 or info.get("final"):
                writer.write(info["t"])
            if info["step"] > 0 and membrane_dissolved(model):
                raise S.StepFailed(f"the membrane dissolved at t={info['t']:.6g}: no phi < 0 is "
                                   f"left (E = {e:.4g}, area {row['area_drift']:+.1%}); eps C0 is "
                                   "too large for the interface (results/stability/)")
            if p.output.progress and info["step"] > 0:
                log(comm, f"step {info['step']:5d}  t={info['t']:.5g}  dt={info['dt']:.3g}  "
                          f"newton={info['newton_its']}  E={e:.6g}  dA/A={row['area_drift']:+.2e}  "
                          f"dV/V={row['volume_drift']:+.2e}"
                          + (f"  pearls={row['n_pearls']}" if "n_pearls" in row else ""))
            return row

        cost = {"checkpoints": 0, "checkpoint_s": 0.0}

        def write_checkpoint():
            t0 = time.perf_counter()
            checkpoint.save(comm, out_dir, model, stepper, dict(
                area0=area0, volume0=volume0, wall_s=time.perf_counter() - wall0,
                energy_helfrich_initial=summary["energy_helfrich_initial"],
                restarts=summary.get("restarts", 0)), files=["fields.xdmf"])
            policy.written(stepper.step)
            # A restart cannot restore an LU factor: the continued run starts with a fresh
            # Jacobian, so the uninterrupted one does too after every checkpoint, and both take
            # the same Newton path (exact restarts; with checkpoint.every = 1 the factor is
            # reused within a step only -- see README "Long runs").
            stepper.solver.reuse.invalidate()
            cost["checkpoints"] += 1
            cost["checkpoint_s"] += time.perf_counter() - t0
            summary.update(cost)  # this run's checkpoints (not those before a restart)

        if restart:
            summary.update(energy_helfrich_initial=saved["run"]["energy_helfrich_initial"],
                           area_initial=area0, volume_initial=volume0)
        else:
            first = record(dict(step=0, t=0.0, dt=0.0, newton_its=0, linear_its=0, snes_fnorm=0.0))
            summary.update(energy_helfrich_initial=first["energy_helfrich"], area_initial=area0,
                           volume_initial=volume0)
        run_guard.stop.watch(stepper)
        run_guard.current = "stepping"
        stepper.run(record, on_progress=lambda m: log(comm, m),
                    on_boundary=lambda: policy.due(stepper.step) and write_checkpoint())
        if policy.last_step != stepper.step:
            write_checkpoint()  # the state a run ends with can always be continued
        run_guard.current = "writing the final outputs"
        if stepper.stopped:
            status, message = "interrupted", f"stopped by {run_guard.agreed_signal()} at t={stepper.t:.6g}"
        elif stepper.t < p.time.t_end * (1 - 1e-12) and p.time.t_end > 0:
            status, message = "completed", f"stopped at time.max_steps={p.time.max_steps}"
    except S.StepFailed as e:
        status, message = "failed", str(e)
        summary["error"] = message
    except BaseException:
        crashed = True  # the guard reports it; writing more on the way out could only fail again
        raise
    finally:
        last = history.rows[-1] if history.rows else None
        if crashed:
            pass
        elif last is not None and last["step"] % p.output.every != 0:
            writer.write(last["t"])  # the last good state is always in the series
        elif last is None and have_state:
            writer.write(0.0)  # failed while relaxing the profile: its last accepted state
        history.close()

    mem = comm.allreduce(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, op=MPI.SUM)
    rows = history.rows
    last = rows[-1] if rows else {}
    summary.update(
        status=status, message=message, steps=last.get("step", 0), t=last.get("t", 0.0),
        wall_s=time.perf_counter() - wall0, peak_memory_mb=mem,
        energy_helfrich=last.get("energy_helfrich"), area=last.get("area"),
        volume=last.get("volume"), area_drift=last.get("area_drift"),
        volume_drift=last.get("volume_drift"),
        rejected_steps=stepper.rejected if stepper else 0,
        newton_its_total=int(sum(r.get("newton_its", 0) for r in rows)),
        final_snes_residual=last.get("snes_fnorm"), paper_units=output.paper_units(p, rows),
        newton_its_per_step=sum(r.get("newton_its", 0) for r in rows) / max(last.get("step", 0), 1),
        **(stepper.report() if stepper else {}),
        timing=sim.profile.report(last.get("step", 0)),
        energy_monotone=bool(all(b["energy_helfrich"] <= a["energy_helfrich"] * (1 + 1e-9) + 1e-12
                                 for a, b in zip(rows, rows[1:]))),
    )
    if tracker:
        summary.update(comm.bcast(tracker.finish(summary["t"]) if comm.rank == 0 else None))
    points, phi, _ = fieldio.gather_phi(model)

    def figures_and_summary():
        title = f"{name}: t = {summary['t']:.4g}" + (
            f", E = {summary['energy_helfrich']:.4g}" if rows else " (no state computed)")
        plots.plot_shape(out_dir / "shape.png", points, phi, title)
        plots.plot_energy(out_dir / "energy.png", rows, name)
        if tracker and rows:  # no rows: the initial state or its relaxation failed
            plots.plot_strip(out_dir / "strip.png", tracker.snapshots, f"{name}: membrane over time")
            plots.plot_pearls(out_dir / "pearls.png", rows, name)
        summary["restartable"] = checkpoint.exists(out_dir)
        runio.write_json_atomic(out_dir / "summary.json", summary)
    guard.on_root(comm, "writing the figures and summary.json", figures_and_summary)
    if watch is not None:
        watch.close()
    folder_lock.release()
    log(comm, f"{name}: {status}{' (' + message + ')' if message else ''}; {summary['steps']} steps, "
              f"t={summary['t']:.6g}, wall {summary['wall_s']:.1f} s -> {out_dir}")
    return summary
