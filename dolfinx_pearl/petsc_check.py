"""PETSc options checked before a run writes anything (petsc4py only, no dolfinx).

A wrong type (``-ksp_type foo``), an unparsable value (``-snes_rtol abc``) or a solver package
PETSc does not have fails only when a solver is set up from the options database, which in a
run happens after meshing, with the folder already written.  ``check()`` sets a solver up the
same way first -- SNES (+ line search, KSP, PC, factorisation) from the same merged options
(the defaults < the scene's ``[solver.petsc]`` < the command line), on a tiny linear problem,
with one solve so the solve-time options (monitors, viewers) are read too -- and turns PETSc's
error into bad input: ``PetscOptionError`` (exit 2, one line naming the option).

Options still unused after that (PETSc's "options left": misspelt, ``-snes_monitr``) are
returned for a one-line warning; those for the prefixes of the inner solvers the check does not
build (``bordered_``, ``blockpc_``) are not listed.
"""
import contextlib
import ctypes
import os
import sys

from petsc4py import PETSc

from .guard import loaded_libraries
from .scenes import SceneError

NOT_BUILT_BY_CHECK = ("bordered_", "blockpc_")  # option prefixes of solvers the check has no twin of


class PetscOptionError(SceneError):
    pass


def merged_options(solver_params, defaults):
    """defaults < the scene's [solver.petsc] (the command line is already in the database)."""
    merged = dict(defaults)
    merged.update({str(k): v for k, v in solver_params.petsc.items()})
    return merged


def insert_missing(opts, merged):
    """Put the merged values the database has no value of its own for; returns their names."""
    added = [key for key in merged if not opts.hasName(key)]
    for key in added:
        opts[key] = merged[key]
    return added


def check(comm, solver_params, defaults):
    """Set a solver up from the options; raise PetscOptionError if PETSc refuses one.
    Collective.  Returns the user's options (command line, scene table) nothing used, sorted,
    with their dash (a shipped default a user's choice makes moot is not listed)."""
    opts = PETSc.Options()
    merged = merged_options(solver_params, defaults)
    ours = set(defaults) - {str(k) for k in solver_params.petsc}
    added = insert_missing(opts, merged)
    error = None
    try:
        with _stdout_silenced():
            _solve_tiny_problem(comm)
    except PETSc.Error as e:
        error = str(e)
    left = unused_options()
    if not opts.hasName("options_left"):  # PETSc >= 3.19 lists them again at exit: reported here
        opts["options_left"] = "0"
    for key in added:
        opts.delValue(key)
    error = comm.bcast(error, root=0)
    if error:
        raise PetscOptionError(_describe(error, opts, merged))
    return sorted(f"-{name}" for name in left
                  if not name.startswith(NOT_BUILT_BY_CHECK) and name not in ours)


def _solve_tiny_problem(comm):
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


def _describe(error, opts, merged):
    """One line: the option(s) whose value PETSc names, and PETSc's reason."""
    lines = [ln.strip().lstrip("[0123456789] ") for ln in error.splitlines() if ln.strip()]
    reason = lines[-1] if lines else error
    given = {k: str(v) for k, v in merged.items()}
    given.update({k: str(v) for k, v in opts.getAll().items()})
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
