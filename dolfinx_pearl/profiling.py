"""Where the time of a run goes: the residual and Jacobian callbacks (timed here, in Python) and
PETSc's own events (LU factorisations, triangular solves, Krylov iterations).

``summary.json["timing"]`` carries the result of every run; results/step-cost/ compares
solver configurations with it.  Times are this rank's (rank 0's in the summary).
"""
import time

from petsc4py import PETSc

# PETSc events worth reporting: (name in the summary, PETSc event name)
EVENTS = [("lu_symbolic", "MatLUFactorSym"), ("lu_numeric", "MatLUFactorNum"),
          ("triangular_solves", "MatSolve"), ("ksp_solve", "KSPSolve"), ("pc_setup", "PCSetUp"),
          ("snes_solve", "SNESSolve")]


class Profile:
    """Wraps the residual and Jacobian callbacks of a FEMProblem with timers (before the
    solvers attach them) and starts PETSc's event log."""

    def __init__(self, fem_problem):
        PETSc.Log.begin()
        self.seconds = {"residual_assembly": 0.0, "jacobian_assembly": 0.0}
        self.calls = {"residual_assembly": 0, "jacobian_assembly": 0}
        self.fem = fem_problem
        fem_problem.F = self._timed("residual_assembly", fem_problem.F)
        fem_problem.J = self._timed("jacobian_assembly", fem_problem.J, count_if_assembled=True)
        self.base = self._events()

    def _timed(self, name, fn, count_if_assembled=False):
        def wrapper(*args):
            reuse = self.fem.reuse if count_if_assembled else None
            before = (reuse.assemblies + reuse.fresh) if reuse else None
            t0 = time.perf_counter()
            fn(*args)
            self.seconds[name] += time.perf_counter() - t0
            if before is None or reuse.assemblies + reuse.fresh > before:
                self.calls[name] += 1
        return wrapper

    @staticmethod
    def _events():
        out = {}
        for key, event in EVENTS:
            info = PETSc.Log.Event(event).getPerfInfo()
            out[key] = (info.get("time", 0.0), info.get("count", 0))
        return out

    def report(self, steps):
        """{"seconds": ..., "calls": ..., "per_step_s": ...} since construction."""
        now = self._events()
        seconds, calls = dict(self.seconds), dict(self.calls)
        for key, _ in EVENTS:
            seconds[key] = now[key][0] - self.base[key][0]
            calls[key] = now[key][1] - self.base[key][1]
        # PCSetUp (the factorisation) is logged outside KSPSolve.  What SNES spent outside
        # assembly, factorisation and the linear solves: line search vector work,
        # convergence tests, Python glue of the callbacks
        seconds["snes_other"] = (seconds["snes_solve"] - seconds["ksp_solve"] - seconds["pc_setup"]
                                 - seconds["residual_assembly"] - seconds["jacobian_assembly"])
        per_step = {k: v / max(steps, 1) for k, v in seconds.items()}
        return {"seconds": seconds, "calls": calls, "per_step_s": per_step}
