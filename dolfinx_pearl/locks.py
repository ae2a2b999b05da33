"""One run per output folder: rank 0 holds an flock on ``<folder>/.run.lock`` for the run.

The kernel releases it when the process ends, however it ends (SIGKILL included), so a lock
is never stale; a second run (fresh, --overwrite or --restart) into a folder in use is refused.
"""
import fcntl
import pathlib

from .output import LOCK_NAME, OutputError


class FolderLock:
    def __init__(self, comm, folder):
        self.comm, self.folder, self.file = comm, pathlib.Path(folder), None

    def acquire(self):
        """Collective; raises OutputError if another run holds the folder."""
        busy = False
        if self.comm.rank == 0:
            try:
                self.folder.mkdir(parents=True, exist_ok=True)
                self.file = open(self.folder / LOCK_NAME, "a")
            except OSError:
                self.file = None  # unusable folder: prepare_dir reports it in its own words
            if self.file is not None:
                try:
                    fcntl.flock(self.file, fcntl.LOCK_EX | fcntl.LOCK_NB)
                except BlockingIOError:
                    busy = True
                    self.file.close()
                    self.file = None
        if self.comm.bcast(busy, root=0):
            raise OutputError(f"output folder '{self.folder}' is in use by another run")
        return self

    def release(self):
        if self.file is not None:
            fcntl.flock(self.file, fcntl.LOCK_UN)
            self.file.close()
            self.file = None
