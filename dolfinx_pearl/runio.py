"""Reading a run's field output (fields.xdmf + fields.h5): the one reader every tool uses.

h5py, numpy and xml only (no dolfinx).  fields.xdmf is the index: one temporal collection per
field, each step a Grid with its Time, an Attribute whose DataItem names the values
(``fields.h5:/Function/phi/0``) and the mesh it lives on, either inline or through an XInclude
(``xpointer(/Xdmf/Domain/Grid[@Name='mesh_1']/*[self::Topology or self::Geometry])``).  Each
step is read with *its own* geometry and topology: after a restart on another number of ranks
later steps live on another mesh block (``mesh_1``, other vertex order), and reading them
against ``/Mesh/mesh`` gives silently wrong shapes.

Readers of a live run.  The writer (fieldio.published_xdmf) publishes a step by writing and
closing the HDF5, then renaming a complete new fields.xdmf over the old one, while it holds an
exclusive flock on ``.fields.lock``; the reader here parses whatever fields.xdmf is there
(always complete) and reads HDF5 data under the shared lock, so it never sees a half-written
HDF5.  A step it cannot read (gone, or not written by a writer that does not publish this way)
raises StepNotReadable; any other unreadable output raises RunOutputError.  One line each.
"""
from __future__ import annotations

import contextlib
import fcntl
import json
import os
import pathlib
import re
import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np

XDMF_NAME, H5_NAME = "fields.xdmf", "fields.h5"
LOCK_NAME = ".fields.lock"       # held shared by readers of fields.h5, exclusive by its writer
# dolfinx <= 0.8 declares the XInclude namespace with http://, 0.9 with https://
XINCLUDE_TAGS = tuple(f"{{{scheme}://www.w3.org/2001/XInclude}}include" for scheme in ("http", "https"))
LOCK_TIMEOUT_S = 30.0


class RunOutputError(RuntimeError):
    """The run's field output cannot be read (missing, damaged, inconsistent): one line."""


class StepNotReadable(RunOutputError):
    """A step the index lists whose data cannot be opened (yet): a run still being written."""


@dataclass(frozen=True)
class DataRef:
    """One DataItem: the HDF5 file (absolute) and the dataset inside it."""
    file: pathlib.Path
    dataset: str

    def __str__(self):
        return f"{self.file.name}:{self.dataset}"


@dataclass(frozen=True)
class Step:
    """One stored time of one field, with the mesh it was written on."""
    field: str
    t: float
    values: DataRef
    geometry: DataRef
    topology: DataRef


@dataclass(frozen=True)
class Frame:
    """A step's data: vertex coordinates (n, 2) (z, r) and triangles (m, 3), or from a 3D run
    (n, 3) (x, y, z) and tetrahedra (m, 4); values (n,)."""
    step: Step
    points: np.ndarray
    cells: np.ndarray
    values: np.ndarray

    @property
    def t(self):
        return self.step.t


# --------------------------------------------------------------------------- locks
def _flock(file, mode, timeout):
    deadline = time.monotonic() + timeout
    while True:
        try:
            fcntl.flock(file, mode | fcntl.LOCK_NB)
            return True
        except BlockingIOError:
            if time.monotonic() > deadline:
                return False
            time.sleep(0.002)


@contextlib.contextmanager
def reading(run_dir, timeout=LOCK_TIMEOUT_S):
    """Shared lock for reading fields.h5 (no lock file: no publishing writer, nothing to wait for)."""
    try:
        f = open(pathlib.Path(run_dir) / LOCK_NAME, "rb")
    except OSError:
        yield
        return
    with f:
        if not _flock(f, fcntl.LOCK_SH, timeout):
            raise StepNotReadable(f"{pathlib.Path(run_dir) / H5_NAME} is being written for more than "
                                  f"{timeout:g} s; try again")
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


@contextlib.contextmanager
def writing(run_dir, timeout=LOCK_TIMEOUT_S):
    """Exclusive lock for changing fields.h5/fields.xdmf (the writer's rank 0).  Readers hold
    the lock for one read each; if one holds it longer than ``timeout`` the writer goes on
    (a stuck reader must not stop a run)."""
    with open(pathlib.Path(run_dir) / LOCK_NAME, "ab") as f:
        locked = _flock(f, fcntl.LOCK_EX, timeout)
        try:
            yield
        finally:
            if locked:
                fcntl.flock(f, fcntl.LOCK_UN)


# --------------------------------------------------------------------------- the index
_XPOINTER = re.compile(r"^\s*xpointer\((?P<path>/.+?)/\*\[self::Topology or self::Geometry\]\)\s*$")
_PATH_STEP = re.compile(r"^(?P<tag>[A-Za-z_][\w.-]*)(?P<preds>(?:\[[^\]]*\])*)$")
_PREDICATE = re.compile(r"\[([^\]]*)\]")
_ATTR_TEST = re.compile(r"""^@([\w.-]+)\s*=\s*(['"])(.*)\2$""")


def _select(root, path):
    """Elements at an absolute XPath of child steps with [@attr='v'] and [k] predicates
    (what dolfinx writes), with XPath's meaning: predicates filter the step's node set in turn."""
    nodes = [ET.Element("#document")]
    nodes[0].append(root)
    for part in path.strip().lstrip("/").split("/"):
        m = _PATH_STEP.match(part)
        if not m:
            return []
        chosen_all = []
        for node in nodes:
            chosen = [c for c in node if c.tag == m["tag"]]
            for pred in _PREDICATE.findall(m["preds"]):
                pred = pred.strip()
                if pred.isdigit():
                    chosen = chosen[int(pred) - 1:int(pred)]
                elif _ATTR_TEST.match(pred):
                    name, _, value = _ATTR_TEST.match(pred).groups()
                    chosen = [c for c in chosen if c.get(name) == value]
                else:
                    return []
            chosen_all += chosen
        nodes = chosen_all
    return nodes


class RunOutput:
    """The field series of a run folder as its fields.xdmf lists it (parsed once, at creation:
    make a new one to see steps written since)."""

    def __init__(self, run_dir):
        self.run_dir = pathlib.Path(run_dir)
        self.xdmf_path = self.run_dir / XDMF_NAME
        if not self.xdmf_path.is_file():
            raise RunOutputError(f"'{self.run_dir}' has no {XDMF_NAME}")
        try:
            self.root = ET.parse(self.xdmf_path).getroot()
        except ET.ParseError as e:
            raise RunOutputError(f"cannot read {self.xdmf_path}: {e}") from None
        except OSError as e:
            raise RunOutputError(f"cannot read {self.xdmf_path}: {e.strerror}") from None
        if self.root.tag != "Xdmf" or self.root.find("Domain") is None:
            raise RunOutputError(f"{self.xdmf_path} is not an XDMF file (no /Xdmf/Domain)")
        self._series = {}
        for grid in self.root.find("Domain").findall("Grid"):
            if grid.get("GridType") == "Collection" and grid.get("Name"):
                self._series.setdefault(grid.get("Name"), []).append(grid)
        self._steps = {}
        self._meshes = {}

    @property
    def fields(self):
        return sorted(self._series)

    def steps(self, field="phi"):
        """The stored steps of ``field``, in increasing time."""
        if field not in self._steps:
            if field not in self._series:
                have = ", ".join(self.fields) or "none"
                raise RunOutputError(f"{self.run_dir} has no {field} field (fields stored: {have})")
            steps = [self._step(field, g) for c in self._series[field] for g in c.findall("Grid")]
            if not steps:
                raise RunOutputError(f"{self.xdmf_path} lists no {field} time step")
            self._steps[field] = sorted(steps, key=lambda s: s.t)
        return self._steps[field]

    def times(self, field="phi"):
        return [s.t for s in self.steps(field)]

    def nearest(self, t, field="phi"):
        """The stored step of ``field`` closest to time t (the last one for t=None)."""
        steps = self.steps(field)
        return steps[-1] if t is None else min(steps, key=lambda s: abs(s.t - t))

    def _step(self, field, grid):
        t_el, item = grid.find("Time"), grid.find(f"Attribute[@Name='{field}']/DataItem")
        if t_el is None or item is None:
            raise RunOutputError(f"{self.xdmf_path}: a {field} time step without Time or data")
        try:
            t = float(t_el.get("Value"))
        except (TypeError, ValueError):
            raise RunOutputError(f"{self.xdmf_path}: bad time value {t_el.get('Value')!r}") from None
        mesh = grid
        if grid.find("Geometry") is None:
            include = next((c for c in grid if c.tag in XINCLUDE_TAGS), None)
            pointer = _XPOINTER.match(include.get("xpointer", "")) if include is not None else None
            found = _select(self.root, pointer["path"]) if pointer else []
            if len(found) != 1:
                where = include.get("xpointer") if include is not None else "no mesh reference"
                raise RunOutputError(f"{self.xdmf_path}: the {field} step at t={t:g} refers to a mesh "
                                     f"that is not there ({where})")
            mesh = found[0]
        return Step(field, t, self._ref(item),
                    self._ref(mesh.find("Geometry/DataItem"), f"{field} t={t:g} geometry"),
                    self._ref(mesh.find("Topology/DataItem"), f"{field} t={t:g} topology"))

    def _ref(self, item, what="data"):
        text = (item.text or "").strip() if item is not None else ""
        if item is None or item.get("Format") != "HDF" or ":" not in text:
            raise RunOutputError(f"{self.xdmf_path}: {what} is not an HDF5 DataItem ('{text}')")
        file, dataset = text.split(":", 1)
        return DataRef(self.run_dir / file, dataset)

    # ----------------------------------------------------------------------- data
    def read(self, step):
        """The Frame of one step (its own mesh; meshes are read once per RunOutput)."""
        key = (step.geometry, step.topology)
        with reading(self.run_dir):
            with _H5Files() as files:
                if key not in self._meshes:
                    self._meshes[key] = self._mesh(files, step)
                values = np.asarray(self._dataset(files, step.values, missing_is_late=True),
                                    dtype=float)
        points, cells = self._meshes[key]
        if values.ndim not in (1, 2) or values.shape[0] != len(points) or values.size != len(points):
            raise RunOutputError(f"{step.values} has {values.shape} values for {len(points)} mesh "
                                 f"vertices ({step.geometry})")
        return Frame(step, points, cells, values.ravel())

    def frames(self, field="phi"):
        for step in self.steps(field):
            yield self.read(step)

    def _mesh(self, files, step):
        points = np.asarray(self._dataset(files, step.geometry))
        cells = np.asarray(self._dataset(files, step.topology))
        if points.ndim != 2 or points.shape[1] not in (2, 3) or len(points) == 0:
            raise RunOutputError(f"{step.geometry} has shape {points.shape}, expected (n, 2) or (n, 3)")
        if cells.ndim != 2 or cells.shape[1] not in (3, 4) or (cells.shape[1] == 4 and points.shape[1] < 3):
            raise RunOutputError(f"{step.topology} has shape {cells.shape}, expected (m, 3) triangles "
                                 "or (m, 4) tetrahedra in 3D")
        if cells.size and (cells.min() < 0 or cells.max() >= len(points)):
            raise RunOutputError(f"{step.topology} refers to missing vertices")
        return points[:, :cells.shape[1] - 1].astype(float), cells.astype(np.intp)

    def _dataset(self, files, ref, missing_is_late=False):
        h5 = files.open(ref.file)
        if h5.get(ref.dataset, getlink=True) is None:
            raise RunOutputError(f"{self.xdmf_path} refers to {ref.dataset}, which {ref.file.name} "
                                 f"does not have")
        try:
            return h5[ref.dataset][...]
        except (KeyError, OSError):  # listed and linked, but not (yet) a readable dataset
            raise StepNotReadable(f"{ref.file}: cannot open {ref.dataset} (is the run still being "
                                  f"written? read it once it has finished)") from None


class _H5Files:
    """The HDF5 files one read needs, opened once each, closed at the end."""

    def __enter__(self):
        self._open = {}
        return self

    def open(self, path):
        if path not in self._open:
            import h5py  # not at import: the cli sets HDF5_USE_FILE_LOCKING first
            if not path.is_file():
                raise RunOutputError(f"{path} does not exist")
            try:
                self._open[path] = h5py.File(path, "r")
            except OSError as e:
                raise RunOutputError(f"cannot read {path}: {first_line(e)}") from None
        return self._open[path]

    def __exit__(self, *exc):
        for f in self._open.values():
            f.close()


def first_line(e):
    return str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__


def write_json_atomic(path, data):
    """Write JSON (summary.json, analysis.json) whole: readers see the old file or the new one."""
    path = pathlib.Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, default=jsonable) + "\n")
    os.replace(tmp, path)


def jsonable(v):
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    return str(v)
