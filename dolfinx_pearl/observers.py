"""What the time loop calls after each accepted step and at each step boundary: the history
row, the XDMF series, the pearl analysis, checkpoints, the progress line and the check that a
membrane is left.  ``build`` makes the ones the scene asks for; run.py drives them.

Each observer has the same four hooks (all optional, see ``Observer``).  After every accepted
step ``Observers.record`` measures the state into the step's history row and hands it to each
observer in turn: the pearl analysis adds its columns before history.csv gets the row, the
membrane check raises only after the row and the fields are written (a failed run's last state
is in both).
"""
import dataclasses
import sys
import time

import numpy as np
from mpi4py import MPI

from . import checkpoint, fieldio, output, runio, stepper as S
from .pearls import PearlTracker


def log(comm, msg, file=None):
    """One line on rank 0."""
    if comm.rank == 0:
        print(msg, file=file or sys.stdout, flush=True)


@dataclasses.dataclass
class Baseline:
    """What a run measures against and a checkpoint carries on: the initial area, volume and
    Helfrich energy, the wall clock's zero (moved back by the wall time before a restart) and
    the restarts so far.  area0/volume0 are set once the initial state exists, energy0 with
    the step-0 row (or from the checkpoint)."""
    wall0: float
    restarts: int = 0
    area0: float | None = None
    volume0: float | None = None
    energy0: float | None = None
    density0: float | None = None  # the polymer total N0 (model.density = dynamic)

    def run_state(self):
        """The run's bookkeeping saved with a checkpoint (checkpoint.save's run_state)."""
        return dict(area0=self.area0, volume0=self.volume0, wall_s=time.perf_counter() - self.wall0,
                    energy_helfrich_initial=self.energy0, restarts=self.restarts,
                    density_total_initial=self.density0)


class Observer:
    """The hooks the time loop calls; each does nothing unless an observer overrides it."""

    def on_step(self, row):
        """After every accepted step (step 0: the initial state), with its history row."""

    def on_boundary(self):
        """At every step boundary, before the next step is tried."""

    def on_end(self):
        """The loop has ended without a failure (done, max_steps, or stopped by a signal)."""

    def close(self, crashed):
        """Always, last; ``crashed``: an unexpected exception is on its way to the guard, so
        write nothing that could fail again."""


def membrane_dissolved(model):
    """True when the inside phase is gone: phi >= 0 everywhere.  With eps C0 close to the mean
    of phi, the uniform mixture phi = mean has less phase-field energy than any membrane, and
    the run relaxes into it (results/stability/, high C0): a state with no membrane left."""
    return model.mesh.comm.allreduce(float(np.min(model.field("phi"))), op=MPI.MIN) >= 0.0


class MembraneCheck(Observer):
    """Ends the run (StepFailed) when no membrane is left."""

    def __init__(self, model):
        self.model = model

    def on_step(self, row):
        if row["step"] > 0 and membrane_dissolved(self.model):
            raise S.StepFailed(f"the membrane dissolved at t={row['t']:.6g}: no phi < 0 is left "
                               f"(E = {row['energy_helfrich']:.4g}, area {row['area_drift']:+.1%}); "
                               "eps C0 is too large for the interface (results/stability/)")


class HistoryFile(Observer):
    """history.csv (output.History): one row per accepted step."""

    def __init__(self, history):
        self.history = history

    @property
    def rows(self):
        return self.history.rows

    def on_step(self, row):
        self.history.append(row)

    def close(self, crashed):
        self.history.close()


class FieldSeries(Observer):
    """fields.xdmf (fieldio.FieldWriter): every output.every-th step, and the last good state
    whatever its step, so a run's series always ends with the state it ended in."""

    def __init__(self, writer, every, unwritten_t=None):
        """``unwritten_t``: the time of a good state not in the series yet (None: none)."""
        self.writer, self.every, self.unwritten_t = writer, every, unwritten_t

    def have_state(self, t):
        """The model holds a good state at time t that is no step yet (the initial state)."""
        self.unwritten_t = t

    def on_step(self, row):
        if row["step"] % self.every == 0:
            self.writer.write(row["t"])
            self.unwritten_t = None
        else:
            self.unwritten_t = row["t"]

    def close(self, crashed):
        if not crashed and self.unwritten_t is not None:
            self.writer.write(self.unwritten_t)


class Progress(Observer):
    """One line on rank 0 per accepted step (output.progress)."""

    def __init__(self, comm):
        self.comm = comm

    def on_step(self, row):
        if row["step"] > 0:
            log(self.comm, f"step {row['step']:5d}  t={row['t']:.5g}  dt={row['dt']:.3g}  "
                           f"newton={row['newton_its']}  E={row['energy_helfrich']:.6g}  "
                           f"dA/A={row['area_drift']:+.2e}  dV/V={row['volume_drift']:+.2e}"
                           + (f"  pearls={row['n_pearls']}" if "n_pearls" in row else ""))


class Pearls(Observer):
    """Pearls and necks every step (pearls.PearlTracker); a restart first replays the stored
    frames before its checkpoint, so the order of appearance covers the whole run at the
    output's resolution."""

    def __init__(self, model, t_end, run_dir=None, resumed_t=None):
        self.tracker = PearlTracker(model, t_end)
        if resumed_t is not None:  # the record so far from the stored frames, then the restored state
            if model.mesh.comm.rank == 0:
                self.tracker.replay(stored_frames_before(run_dir, resumed_t))
            self.tracker(resumed_t)

    def on_step(self, row):
        row.update(self.tracker(row["t"]))

    def report(self, comm, t):
        """The pearl entries of summary.json, on every rank."""
        return comm.bcast(self.tracker.finish(t) if comm.rank == 0 else None)


def stored_frames_before(run_dir, t):
    """The phi frames of fields.xdmf before time t (none if phi is not stored)."""
    try:
        stored = runio.RunOutput(run_dir)
        steps = [s for s in stored.steps("phi") if s.t < t * (1 - 1e-12)]
    except runio.RunOutputError:
        return []
    return (stored.read(s) for s in steps)


class Checkpoints(Observer):
    """checkpoint.h5 when checkpoint.Policy says so, and at the end (the state a run ends with
    can always be continued); this run's count and cost go into the summary."""

    def __init__(self, sim, run_dir, baseline, summary, written_at=None):
        self.sim, self.run_dir, self.baseline, self.summary = sim, run_dir, baseline, summary
        self.policy = checkpoint.Policy(sim.comm, sim.scene.checkpoint)
        if written_at is not None:  # a restart: its checkpoint is this step's
            self.policy.written(written_at)
        self.cost = {"checkpoints": 0, "checkpoint_s": 0.0}

    def on_boundary(self):
        if self.policy.due(self.sim.stepper.step):
            self.write()

    def on_end(self):
        if self.policy.last_step != self.sim.stepper.step:
            self.write()

    def write(self):
        t0 = time.perf_counter()
        stepper = self.sim.stepper
        checkpoint.save(self.sim.comm, self.run_dir, self.sim.model, stepper,
                        self.baseline.run_state(), files=["fields.xdmf"])
        self.policy.written(stepper.step)
        # A restart cannot restore an LU factor: the continued run starts with a fresh
        # Jacobian, so the uninterrupted one does too after every checkpoint, and both take
        # the same Newton path (exact restarts; with checkpoint.every = 1 the factor is
        # reused within a step only -- see docs/robustness.md).
        stepper.solver.reuse.invalidate()
        self.cost["checkpoints"] += 1
        self.cost["checkpoint_s"] += time.perf_counter() - t0
        self.summary.update(self.cost)  # this run's checkpoints (not those before a restart)


class Observers(Observer):
    """The scene's observers, called in order; ``record(info)`` turns the stepper's step info
    into the history row they all see."""

    def __init__(self, model, baseline, observers):
        self.model, self.baseline, self.observers = model, baseline, observers

    def of(self, kind):
        """The observer of this class, or None (the scene did not ask for it)."""
        return next((o for o in self.observers if isinstance(o, kind)), None)

    def record(self, info):
        row = measure(self.model, info, self.baseline)
        self.on_step(row)
        return row

    def on_step(self, row):
        for o in self.observers:
            o.on_step(row)

    def on_boundary(self):
        for o in self.observers:
            o.on_boundary()

    def on_end(self):
        for o in self.observers:
            o.on_end()

    def close(self, crashed):
        for o in self.observers:
            o.close(crashed)


def measure(model, info, base):
    """The history row of the current state: the stepper's ``info`` plus energy, area, volume,
    their drifts from the baseline, the multiplier and the wall time."""
    e = model.helfrich_energy()
    a = model.assemble(model.area_form)
    v = model.assemble(model.volume_form)
    if model.density is not None:
        info = dict(info, **density_columns(model.density, base))
    return dict(info, energy_helfrich=e, area=a, volume=v,
                area_drift=(a - base.area0) / base.area0, volume_drift=(v - base.volume0) / base.volume0,
                c0_lambda=output.c0_lambda(model.p.derived.c0, v, a),
                sigma=float(model.sigma.value) if model.sigma is not None else "",
                wall_s=time.perf_counter() - base.wall0, rejected_steps=info.get("rejected", 0))


def density_columns(density, base):
    """The polymer total, what the source added and the drift of the balance."""
    total = density.total()
    if base.density0 is None:  # the first row: the baseline is the state it measures
        base.density0 = total
    columns = dict(density_total=total, density_added=density.added,
                   density_drift=(total - base.density0 - density.added) / base.density0)
    if density.model.noise is not None:  # the count cut-off of rho's noise (density.noise_nodes)
        columns.update(zip(output.DENSITY_NOISE_COLUMNS, density.noise_coverage()))
    return columns


def build(sim, run_dir, baseline, summary, resumed=None):
    """The observers the scene asks for, on new files or (``resumed``: run.Resumed, a restart)
    continuing the cut-back ones.  Pearls only for a tube with output.pearls, the progress line
    only with output.progress."""
    p, comm, model = sim.scene, sim.comm, sim.model
    xdmf = run_dir / "fields.xdmf"
    track = p.output.pearls and p.geometry.shape == "tube"
    pearls = Pearls(model, p.time.t_end, run_dir, resumed and resumed.t) if track else None
    extra_columns = ((output.PEARL_COLUMNS + [output.SPREAD_COLUMN] * (model.coords.gdim == 3)
                      if track else [])
                     + (output.DENSITY_COLUMNS if model.density is not None else [])
                     + (output.DENSITY_NOISE_COLUMNS if model.density is not None and model.noise is not None
                        else []))
    if resumed:
        writer = fieldio.FieldWriter(comm, xdmf, model, p.output.fields, new_file=False,
                                     mesh_xpath=resumed.mesh_xpath)
        history = output.History(comm, run_dir / "history.csv", extra_columns, resume_rows=resumed.rows)
        last = resumed.rows[-1]
        unwritten = last["t"] if last["step"] % p.output.every != 0 else None
    else:
        writer = fieldio.FieldWriter(comm, xdmf, model, p.output.fields)
        history = output.History(comm, run_dir / "history.csv", extra_columns)
        unwritten = None
    chosen = [pearls, HistoryFile(history), FieldSeries(writer, p.output.every, unwritten),
              MembraneCheck(model), Progress(comm) if p.output.progress else None,
              Checkpoints(sim, run_dir, baseline, summary, resumed and resumed.step)]
    return Observers(model, baseline, [o for o in chosen if o is not None])
