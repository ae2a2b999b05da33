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
        self.created = []  # folders and the lock file this lock made, outermost first

    def acquire(self):
        """Collective; raises OutputError if another run holds the folder."""
        busy = False
        if self.comm.rank == 0:
            try:
                missing = [d for d in [self.folder, *self.folder.parents] if not d.exists()]
                self.folder.mkdir(parents=True, exist_ok=True)
                self.created = missing[::-1]
                lock_path = self.folder / LOCK_NAME
                new_lock = not lock_path.exists()
                self.file = open(lock_path, "a")
                if new_lock:
                    self.created.append(lock_path)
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
            self.abandon()
            raise OutputError(f"output folder '{self.folder}' is in use by another run")
        return self

    def release(self):
        if self.file is not None:
            fcntl.flock(self.file, fcntl.LOCK_UN)
            self.file.close()
            self.file = None

    def abandon(self):
        """A refused run: release, and remove what acquire() created (the lock file, new
        folders), so the file system is left as it was."""
        self.release()
        if self.comm.rank == 0:
            for path in reversed(self.created):
                try:
                    path.unlink() if path.name == LOCK_NAME else path.rmdir()
                except OSError:
                    break  # no longer ours alone (something was written into it): keep it
        self.created = []
