"""The run's last word when its own processes cannot say it.

A run writes ``status: running`` when it starts and its final status when it ends.  Some ends
leave it no time: Open MPI 5's ``mpirun`` answers SIGTERM/SIGINT with SIGCONT, SIGTERM 0.25 s
later and SIGKILL 0.25 s after that (hard-wired in PRRTE; Open MPI 4 waits
``odls_base_sigkill_timeout`` seconds), too soon to finish a step; SIGKILL, the OOM killer or a
crash leave none at all.  So rank 0 starts a small watcher process in a session of its own
(mpirun's kill does not reach it) and gives it two things through one pipe:

* the signal numbers rank 0 receives: Python's C-level signal handler writes each one to the
  wakeup fd (``signal.set_wakeup_fd``) the moment it arrives, even while the interpreter is
  inside a long PETSc call;
* its life: the pipe's write end closes when rank 0 ends, however it ends.

At end of file the watcher reads ``summary.json``; if it still says ``running``, rank 0 died
without its final word, and the watcher writes ``status: interrupted`` with the reason and
whether ``--restart`` can continue (a checkpoint is written atomically, so one that exists is
whole).  A run that ends normally writes its status first, so the watcher then does nothing.

Pure Python: no dolfinx, no MPI (its environment is stripped of the MPI launcher's variables so
that nothing in it can try to join the job).
"""
import json
import os
import pathlib
import signal
import subprocess
import sys

STOP_SIGNALS = (signal.SIGTERM, signal.SIGINT)


class Sentinel:
    """Rank 0's handle on its watcher.  ``close()`` after the final summary is written."""

    def __init__(self, run_dir):
        read_end, self._write_end = os.pipe()
        os.set_blocking(self._write_end, False)  # the wakeup fd must never block a handler
        env = {k: v for k, v in os.environ.items() if not k.startswith(("OMPI_", "PMIX_", "PRTE_"))}
        self._proc = subprocess.Popen(
            [sys.executable, "-m", "dolfinx_pearl.sentinel", str(run_dir)], stdin=read_end,
            env=env, start_new_session=True, stdout=subprocess.DEVNULL)
        os.close(read_end)
        # only signals with a Python handler reach the wakeup fd: the run installs those
        signal.set_wakeup_fd(self._write_end, warn_on_full_buffer=False)

    def close(self):
        signal.set_wakeup_fd(-1)
        os.close(self._write_end)
        self._proc.wait()


def start(comm, run_dir):
    """Collective; the watcher on rank 0 (the rank that writes the summary), None elsewhere."""
    return Sentinel(run_dir) if comm.rank == 0 else None


def last_word(run_dir, signals):
    """The summary of a run whose rank 0 ended while it still said ``running`` (or None)."""
    run_dir = pathlib.Path(run_dir)
    try:
        summary = json.loads((run_dir / "summary.json").read_text())
    except (OSError, ValueError):
        return None
    if summary.get("status") != "running":
        return None
    stops = [signal.Signals(s).name for s in signals if s in STOP_SIGNALS]
    restartable = (run_dir / "checkpoint.h5").is_file()
    how = (f"stopped by {stops[0]} before the step could finish (the MPI launcher ended the ranks)"
           if stops else "the run's processes ended without finishing (SIGKILL, out of memory or a crash)")
    then = ("; --restart continues from the last checkpoint" if restartable
            else "; no checkpoint was written yet: run it again from the start")
    summary.update(status="interrupted", message=how + then, restartable=restartable)
    return summary


def main(run_dir):
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # a terminal's Ctrl-C is for the run, not for us
    signals = bytearray()
    while True:
        chunk = os.read(0, 256)
        if not chunk:
            break
        signals.extend(chunk)
    summary = last_word(run_dir, signals)
    if summary is not None:
        tmp = pathlib.Path(run_dir) / "summary.json.sentinel.tmp"
        tmp.write_text(json.dumps(summary, indent=2, default=str))
        os.replace(tmp, pathlib.Path(run_dir) / "summary.json")


if __name__ == "__main__":
    main(sys.argv[1])
