"""Form compilation that concurrent and killed runs cannot jam.

ffcx's JIT cache uses ``<module>.c`` as a lock (created exclusively) and ``<module>.c.cached``
as the "ready" mark.  A compile killed in between leaves the lock without the mark, and every
later process waits ffcx's timeout (10 s) and then fails with TimeoutError; a second run
compiling the same forms at the same time also waits only 10 s for a compile that can take
longer.

So rank 0 of every run holds an exclusive ``flock`` on ``<cache>/dolfinx-pearl.lock`` while its
forms are built.  The kernel drops the lock when its holder dies, even by SIGKILL.  Holding it,
no other dolfinx_pearl run is compiling in this cache, so any lock without a ready mark is a
dead compile's and is removed (renamed ``.c.stale``), and ffcx compiles the module afresh.
Other ranks need no lock: dolfinx compiles on rank 0 first and they load the result.
(Assumes the cache is used by dolfinx_pearl runs only; run.sh gives the tree its own.)
"""
import contextlib
import fcntl
import os
import pathlib

from . import compat


def cache_dir():
    return pathlib.Path(compat.jit_cache_dir())


def stale_locks(directory):
    """ffcx locks (``*.c``) with no ready mark (``*.c.cached``)."""
    directory = pathlib.Path(directory)
    if not directory.is_dir():
        return []
    return [c for c in directory.glob("*.c") if not c.with_suffix(".c.cached").exists()]


@contextlib.contextmanager
def compile_lock(comm):
    """Collective: rank 0 holds the cache lock (and clears dead compiles) for the block."""
    if comm.rank != 0:
        yield []
        return
    directory = cache_dir()
    directory.mkdir(parents=True, exist_ok=True)
    with open(directory / "dolfinx-pearl.lock", "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            removed = stale_locks(directory)
            for c in removed:
                os.replace(c, c.with_suffix(".c.stale"))
            yield removed
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)
