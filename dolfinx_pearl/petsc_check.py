"""The PETSc options of each solver, and their check before a run writes anything (petsc4py
only, no dolfinx).

Every solver has its own options prefix (``SolverOptions``): the defaults < the scene's
``[solver.petsc]`` < the command line are set under that prefix only, never in the global options
database, so two solvers in one process do not see each other's options.  The command line
(``record_command_line``, right after ``petsc4py.init``) stays in the global database as PETSc
read it and is copied under the prefix of every solver the process sets up: ``-ksp_type gmres``
reaches the run's solvers, ``-blockpc_pc_type gamg`` their block preconditioner.

A wrong type (``-ksp_type foo``), an unparsable value (``-snes_rtol abc``) or a solver package
PETSc does not have fails only when a solver is set up from the options database, which in a
run happens after meshing, with the folder already written.  ``check()`` sets a solver up the
same way first -- SNES (+ line search, KSP, PC, factorisation) from the same layered options
under a prefix of its own, on a tiny linear problem, with one solve so the solve-time options
(monitors, viewers) are read too -- and turns PETSc's error into bad input:
``PetscOptionError`` (exit 2, one line naming the option).

The user's options still unused after that (PETSc's "options left": misspelt, ``-snes_monitr``)
are returned for a one-line warning; those for the prefixes of the inner solvers the check does
not build (``bordered_``, ``blockpc_``) are not listed.
"""
import contextlib
import ctypes
import itertools
import os
import sys

from petsc4py import PETSc

from .guard import loaded_libraries
from .scenes import SceneError

NOT_BUILT_BY_CHECK = ("bordered_", "blockpc_")  # option prefixes of solvers the check has no twin of


class PetscOptionError(SceneError):
    pass


_command_line = {}  # the user's options as PETSc read them at init (record_command_line)
_solver_numbers = itertools.count(1)
CHECK_PREFIX = "pearlcheck_"


def record_command_line():
    """Call once, right after petsc4py.init(argv): the options PETSc read then (command line,
    PETSC_OPTIONS) become the top layer of every solver set up later in this process."""
    global _command_line
    _command_line = dict(PETSc.Options().getAll())


class SolverOptions:
    """The options of one solver under its own prefix: defaults < the scene's [solver.petsc] <
    the command line, written to the options database under ``prefix`` only."""

    def __init__(self, solver_params, defaults, prefix=None):
        self.prefix = prefix or f"pearl{next(_solver_numbers)}_"
        scene = {str(k): v for k, v in solver_params.petsc.items()}
        self.values = {**defaults, **scene, **_command_line}
        self.user = set(scene) | set(_command_line)  # a shipped default is never reported unused
        database = PETSc.Options(self.prefix)
        for key, value in self.values.items():
            database[key] = value

    def unused(self):
        """The user's options (no dash) that neither this solver nor PETSc itself has read:
        unused under this prefix and, for the command line, in the global database too."""
        left = set(unused_options())
        return sorted(key for key in self.user
                      if self.prefix + key in left and (key not in _command_line or key in left))

    def clear(self):
        database = PETSc.Options(self.prefix)
        for key in self.values:
            database.delValue(key)


def check(comm, solver_params, defaults):
    """Set a solver up from the options; raise PetscOptionError if PETSc refuses one.
    Collective.  Returns the user's options (command line, scene table) nothing used, sorted,
    with their dash."""
    options = SolverOptions(solver_params, defaults, prefix=CHECK_PREFIX)
    error = None
    try:
        with _stdout_silenced():
            _solve_tiny_problem(comm, options.prefix)
    except PETSc.Error as e:
        error = str(e)
    unused = options.unused()
    options.clear()
    opts = PETSc.Options()
    if not opts.hasName("options_left"):  # PETSc >= 3.19 lists them again at exit: reported here
        opts["options_left"] = "0"
    error = comm.bcast(error, root=0)
    if error:
        raise PetscOptionError(_describe(error, options.values))
    return [f"-{name}" for name in unused if not name.startswith(NOT_BUILT_BY_CHECK)]


def _solve_tiny_problem(comm, prefix):
    """F(x) = 2x - 1 on two unknowns per rank, by the configured SNES."""
    n = 2
    A = PETSc.Mat().createAIJ(((n, None), (n, None)), nnz=1, comm=comm)
    A.setUp()
    lo, hi = A.getOwnershipRange()
    for i in range(lo, hi):
        A.setValue(i, i, 2.0)
    A.assemble()
    x, r = A.createVecs()
    rhs = x.duplicate()
    rhs.set(1.0)

    def residual(snes, xv, fv):
        A.mult(xv, fv)
        fv.axpy(-1.0, rhs)

    snes = PETSc.SNES().create(comm)
    snes.setOptionsPrefix(prefix)
    snes.setFunction(residual, r)
    snes.setJacobian(lambda *args: None, A, A)
    try:
        snes.setFromOptions()
        x.set(0.0)
        snes.solve(None, x)
    finally:
        snes.destroy()
        for obj in (A, x, r, rhs):
            obj.destroy()


@contextlib.contextmanager
def _stdout_silenced():
    """PETSc monitors and viewers print through C stdout: point fd 1 at /dev/null."""
    sys.stdout.flush()
    libc = ctypes.CDLL(None)
    saved = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        yield
    finally:
        libc.fflush(None)
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)


def _describe(error, values):
    """One line: the option(s) whose value PETSc names, and PETSc's reason."""
    lines = [ln.strip().lstrip("[0123456789] ") for ln in error.splitlines() if ln.strip()]
    reason = lines[-1] if lines else error
    given = {k: str(v) for k, v in values.items()}
    named = [f"-{k} {v}" for k, v in given.items() if v and v in reason.split()]
    culprit = ", ".join(named) if named else "the PETSc options"
    return f"{culprit}: PETSc refused it: {reason}"


def unused_options():
    """Names (no dash) of the options nobody has queried: PetscOptionsLeftGet."""
    lib = next((lib for lib in loaded_libraries("libpetsc") if hasattr(lib, "PetscOptionsLeftGet")), None)
    if lib is None:
        return []
    int_type = ctypes.c_int64 if PETSc.IntType().itemsize == 8 else ctypes.c_int32
    n = int_type(0)
    names = ctypes.POINTER(ctypes.c_char_p)()
    values = ctypes.POINTER(ctypes.c_char_p)()
    lib.PetscOptionsLeftGet.argtypes = [ctypes.c_void_p, ctypes.POINTER(int_type),
                                        ctypes.POINTER(ctypes.POINTER(ctypes.c_char_p)),
                                        ctypes.POINTER(ctypes.POINTER(ctypes.c_char_p))]
    if lib.PetscOptionsLeftGet(None, ctypes.byref(n), ctypes.byref(names), ctypes.byref(values)):
        return []
    out = [names[i].decode() for i in range(n.value)]
    lib.PetscOptionsLeftRestore.argtypes = lib.PetscOptionsLeftGet.argtypes
    lib.PetscOptionsLeftRestore(None, ctypes.byref(n), ctypes.byref(names), ctypes.byref(values))
    return out
