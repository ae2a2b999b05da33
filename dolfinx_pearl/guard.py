"""The run's last line of defence: whatever goes wrong once the run folder exists ends in a
summary, never in a traceback with ``status: running`` left behind (no dolfinx here).

* ``RunGuard`` wraps a run.  An exception after the folder is registered (``guard.folder``)
  becomes ``status: failed`` with the reason in ``error``, one line on stderr and exit 1; a
  SIGINT/SIGTERM becomes ``status: interrupted``.  Either way the summary says whether
  ``--restart`` can continue (``restartable``: a checkpoint exists) or the run must start over.
* Signals.  SIGINT/SIGTERM only set a flag, for the whole run (meshing, form compilation and
  the initial relaxation included: C calls delay Python handlers anyway).  The flag is looked
  at in collective places only -- ``guard.phase()`` between the set-up phases and the
  stepper's step boundary -- through an allreduce, so the ranks stop together.  gmsh replaces
  the SIGINT handler (at import in 4.8, in initialize() from 4.11 on) and puts the old one back
  in finalize(): ``reassert_handlers()`` after those calls undoes it.
* Agreement under MPI.  Work done by rank 0 alone (summary, history, checkpoint file, figures)
  goes through ``on_root()``, work every rank does that may fail on one of them (the XDMF
  write) through ``on_all()``: a failure there is raised on every rank, so no rank is left
  waiting in a collective for one that has gone to the failure path.  For a failure on one
  rank anywhere else the guard waits for the others on a private communicator for
  ``AGREE_TIMEOUT_S`` (30 s; env ``DOLFINX_PEARL_AGREE_TIMEOUT_S``) and then, after writing
  the summary from the failed rank, aborts the job (exit 1, with mpirun's abort notice).
* Test hook: ``DOLFINX_PEARL_TEST_PAUSE=<point>`` (``gmsh``: inside meshing, with gmsh
  initialised; ``compiling``: holding the form-compiler lock; ``relaxing``: at the start of the
  initial relaxation) makes rank 0 wait there until it gets a signal (at most 60 s), after
  printing ``test hook: paused in <point>`` -- so tests can signal a run in a phase that is
  otherwise too short to hit.
"""
import ctypes
import json
import os
import pathlib
import signal
import sys
import time

from mpi4py import MPI

from . import runio

AGREE_TIMEOUT_S = float(os.environ.get("DOLFINX_PEARL_AGREE_TIMEOUT_S", 30.0))  # tests set it shorter
PAUSE_ENV = "DOLFINX_PEARL_TEST_PAUSE"
SIGNALS = (signal.SIGINT, signal.SIGTERM)
_active = None  # the StopFlag of the run in this process (reassert_handlers)


class RunError(RuntimeError):
    """A failure raised on every rank with the same one-line reason."""


class Interrupted(Exception):
    def __init__(self, signal_name, phase, agreed=False):
        super().__init__(f"stopped by {signal_name} while {phase}")
        self.signal_name, self.phase, self.agreed = signal_name, phase, agreed


def one_line(exc):
    """'<what>: <reason>' of an exception, on one line (PETSc's error text: its last line)."""
    text = str(exc).strip()
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    if len(lines) > 1 and lines[0].startswith("error code"):  # petsc4py: the message is last
        lines = [lines[0], lines[-1].lstrip("[0123456789] ")]
    text = "; ".join(lines) or type(exc).__name__
    if isinstance(exc, RunError):
        return text
    return f"{type(exc).__name__}: {text}"


def _gather_error(comm, error):
    """The first rank's error message (or any value), on every rank (None if no rank has one)."""
    errors = comm.allgather(error)
    return next((e for e in errors if e is not None), None)


def on_root(comm, what, fn, *args, cleanup=None):
    """fn(*args) on rank 0; a failure there is raised as RunError('<what>: <reason>') on every
    rank.  ``cleanup()`` runs on rank 0 after a failure (remove a half-written file)."""
    result, error = None, None
    if comm.rank == 0:
        try:
            result = fn(*args)
        except Exception as e:  # noqa: BLE001 -- every failure is reported, on every rank
            error = f"{what}: {one_line(e)}"
            if cleanup:
                _quietly(cleanup)
    error = comm.bcast(error, root=0)
    if error:
        raise RunError(error)
    return result


def on_all(comm, what, fn, *args):
    """fn(*args) on every rank; a failure on any rank is raised as RunError on all of them."""
    result, error = None, None
    try:
        result = fn(*args)
    except Exception as e:  # noqa: BLE001
        error = f"{what}: {one_line(e)}"
    error = _gather_error(comm, error)
    if error:
        raise RunError(error)
    return result


def _quietly(fn):
    try:
        fn()
    except Exception:  # noqa: BLE001 -- best effort on the way out
        pass


def loaded_libraries(fragment):
    """ctypes handles of the shared libraries in this process whose file name contains
    ``fragment`` (from /proc/self/maps: the copies already loaded, not a fresh search)."""
    paths = []
    with open("/proc/self/maps") as f:
        for line in f:
            path = line.split()[-1]
            if fragment in os.path.basename(path) and ".so" in path and path not in paths:
                paths.append(path)
    return [ctypes.CDLL(p) for p in paths]


def quiet_hdf5_errors():
    """HDF5 prints its whole error stack to stderr on a failed write (a full disk) before
    dolfinx raises; the RuntimeError's one line is the report.  H5Eset_auto2(H5E_DEFAULT, 0, 0)."""
    for lib in loaded_libraries("libhdf5"):
        if hasattr(lib, "H5Eset_auto2"):
            lib.H5Eset_auto2.argtypes = [ctypes.c_int64, ctypes.c_void_p, ctypes.c_void_p]
            lib.H5Eset_auto2(0, None, None)


def reassert_handlers():
    """Put the run's SIGINT/SIGTERM handlers back (after a library replaced them)."""
    if _active is not None:
        _active.install()


class StopFlag:
    """SIGINT/SIGTERM set ``signal`` (and ``stop_requested`` of the watched steppers)."""

    def __init__(self):
        self.signal, self.steppers, self.old = None, [], {}

    def install(self):
        for s in SIGNALS:
            previous = signal.signal(s, self.handle)
            if previous is not self.handle:
                self.old.setdefault(s, previous)

    def restore(self):
        for s, h in self.old.items():
            signal.signal(s, h)

    def handle(self, signum, frame):
        self.signal = signal.Signals(signum).name
        for stepper in self.steppers:
            stepper.stop_requested = True

    def watch(self, stepper):
        """The stepper stops at its next step boundary on a signal (even one already had)."""
        self.steppers.append(stepper)
        stepper.stop_requested = self.signal is not None
        return self


def test_pause(point):
    """The documented test hook (module docstring); rank-local, no collective calls."""
    if os.environ.get(PAUSE_ENV) != point or MPI.COMM_WORLD.rank != 0 or _active is None:
        return
    print(f"test hook: paused in {point}", flush=True)
    deadline = time.monotonic() + 60.0
    while _active.signal is None and time.monotonic() < deadline:
        time.sleep(0.02)


class RunGuard:
    """Context manager around one run: see the module docstring.

    ``folder(out_dir, summary, lock)`` registers the folder once it is the run's (exceptions
    before that propagate: they are refusals, exit 2, with nothing written);
    ``announced()`` records that the run has written its own summary; ``phase(name)`` is a
    collective check for a signal between set-up phases.  After a handled exception the with
    block is left normally and ``summary`` holds the final summary.
    """

    def __init__(self, comm):
        self.comm = comm
        self.stop = StopFlag()
        self.out_dir = self.summary = self.lock = self.watch = None
        self.written = False
        self.current = "starting"

    def __enter__(self):
        global _active
        self.agree_comm = self.comm.Dup()  # the failure path's own collectives never mismatch the run's
        self.stop.install()
        _active = self.stop
        quiet_hdf5_errors()
        return self

    def folder(self, out_dir, summary, lock, watch=None):
        """``watch``: the run's sentinel (closed once the guard has written the summary)."""
        self.out_dir, self.summary, self.lock, self.watch = pathlib.Path(out_dir), summary, lock, watch

    def announced(self):
        self.written = True

    def phase(self, name):
        """Entering set-up phase ``name``: stop here if any rank has had a signal."""
        reassert_handlers()
        self.check_stop()
        self.current = name

    def agreed_signal(self):
        """The signal any rank has had (None: none).  Collective."""
        return _gather_error(self.comm, self.stop.signal)

    def check_stop(self):
        name = self.agreed_signal()
        if name is not None:
            raise Interrupted(name, self.current, agreed=True)

    def __exit__(self, exc_type, exc, tb):
        global _active
        _active = None
        self.stop.restore()
        if exc is None or self.summary is None:
            self.agree_comm.Free()
            return False
        if isinstance(exc, KeyboardInterrupt):  # SIGINT between gmsh.finalize and reassert_handlers
            exc = Interrupted("SIGINT", self.current)
        elif not isinstance(exc, (Exception, Interrupted)):
            return False  # SystemExit and the like
        if not self.written and not isinstance(exc, (Interrupted, RunError)) and _is_refusal(exc):
            self.agree_comm.Free()
            return False  # bad input found before the run wrote anything: exit 2
        agreed = isinstance(exc, RunError) or getattr(exc, "agreed", False)
        if not agreed and not self._all_ranks_here():
            self._finish(exc, abort=True)
        self._finish(exc)
        self.agree_comm.Free()
        return True

    def _all_ranks_here(self):
        """Non-blocking barrier on the private communicator, given up after AGREE_TIMEOUT_S."""
        if self.agree_comm.size == 1:
            return True
        request = self.agree_comm.Ibarrier()
        deadline = time.monotonic() + AGREE_TIMEOUT_S
        while not request.Test():
            if time.monotonic() > deadline:
                return False
            time.sleep(0.01)
        return True

    def _finish(self, exc, abort=False):
        interrupted = isinstance(exc, Interrupted)
        reason = str(exc) if interrupted else f"{one_line(exc)} (while {self.current})"
        writer = 0 if not abort else self.comm.rank  # alone: the rank that failed writes
        s = self.summary
        if self.comm.rank == writer:
            restartable = (self.out_dir / "checkpoint.h5").is_file()
            s.update(status="interrupted" if interrupted else "failed", message=reason,
                     restartable=restartable,
                     restart_note=("--restart continues from the last checkpoint" if restartable else
                                   "no checkpoint yet: --restart cannot continue; run again from the "
                                   "start (--overwrite)"))
            if not interrupted:
                s["error"] = reason
            if interrupted:
                s["interrupted_phase"] = exc.phase
            written = write_summary_last_resort(self.out_dir, s)
            where = f"{self.out_dir / 'summary.json'}" if written else "summary.json NOT written"
            if interrupted:
                print(f"{s.get('scene', 'run')}: interrupted ({reason}); "
                      f"{'restartable' if restartable else 'not restartable: run it again'} -> {where}",
                      flush=True)
            else:
                print(f"dolfinx_pearl: failed: {reason} -> {where}", file=sys.stderr, flush=True)
        if self.watch is not None:
            self.watch.close()
        if abort:
            self.comm.Abort(1)
        if self.lock is not None:
            self.lock.release()


def _is_refusal(exc):
    """The exceptions the command line reports as bad input (exit 2)."""
    from . import checkpoint, output, scenes  # checkpoint and output import guard
    return isinstance(exc, (scenes.SceneError, output.OutputError, checkpoint.CheckpointError))


def write_summary_last_resort(out_dir, summary):
    """Write summary.json on a disk that may be full: first remove the run's half-written
    temporary files, then the atomic write, then (no room for a second copy) in place.
    True if the file now holds ``summary``."""
    out_dir = pathlib.Path(out_dir)
    for tmp in out_dir.glob("*.tmp"):
        _quietly(tmp.unlink)
    try:
        runio.write_json_atomic(out_dir / "summary.json", summary)
        return True
    except OSError:
        pass
    _quietly((out_dir / "summary.json.tmp").unlink)
    try:
        text = json.dumps(summary, indent=None, default=runio.jsonable) + "\n"
        with open(out_dir / "summary.json", "r+") as f:  # reuses the file's own blocks
            f.truncate(0)
            f.write(text)
        return True
    except OSError:
        return False
