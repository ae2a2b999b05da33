"""When to rebuild the Newton matrix (and so its LU factor), ``solver.jacobian_reuse``:

* ``never``   -- assemble J and factorise it at every Newton iteration (full Newton; the
  dolfinx Cahn-Hilliard demo's way).
* ``step``    -- assemble and factorise once at the start of every solve, then reuse the factor
  within the solve (a chord / modified Newton iteration).
* ``dt``      -- keep the factor across solves as long as the scalars the Jacobian depends on
  (dt and the BDF coefficient, ``model.jacobian_key()``) are unchanged.
* ``factor``  -- assemble J at every Newton iteration (exact Newton, so the iteration counts the
  dt controller reads keep their meaning) but solve it by GMRES preconditioned with the LU
  factor of an earlier J; the factor is renewed only when GMRES needed more than
  ``max_krylov`` iterations (or failed) in the last solve.  It pays only where a triangular
  solve is cheap against a factorisation (serial, ~1/18: 1.38x on the coarse main job); on 2
  ranks (~1/9) GMRES's 7.6 iterations per solve cost more than the factorisations saved
  (0.86x, results/speed/).

In every reusing mode the matrix is rebuilt as soon as the residual stops falling fast
(||F_k|| > ``contraction`` ||F_{k-1}||), after a rejected step, and whenever the key changes;
a solve that fails with a reused matrix is retried once with full Newton (stepper.NewtonSolver).
The residual is always exact, so reuse changes the cost of a solve, never its solution (to
the Newton tolerance).  Skipping the assembly leaves the matrix' PETSc state unchanged, and
PCSetUp then keeps the existing factor: that is how PETSc is told to reuse it.  The bordered
(global multiplier) system reuses the factor of J the same way; its border vectors are cheap
and are rebuilt at every iteration.
"""


class JacobianReuse:
    def __init__(self, model, mode, contraction=0.25, dt_ratio=1.0, max_krylov=10):
        self.model, self.mode, self.contraction = model, mode, contraction
        self.max_krylov = max_krylov  # "factor": renew the factor past this many GMRES its
        self.dt_ratio = dt_ratio  # "dt": a J built at dt_J serves dt within [dt_J/r, dt_J r]
        self.key = None          # jacobian_key() of the current matrix; None: no valid matrix
        self.last_norm = None
        self.full_newton = False  # set by the solver for a retry: rebuild at every iteration
        self.assemblies = 0      # matrices handed to the preconditioner (= LU factorisations)
        self.fresh = 0           # "factor": the Jacobians assembled for the Krylov solver only
        self.reused = 0          # Newton iterations that reused the matrix (its factor)

    def invalidate(self):
        """Force a rebuild at the next Newton iteration (after a rejected step)."""
        self.key = None

    def _close(self, key):
        if self.key is None:
            return False
        if self.dt_ratio == 1.0 or self.key == 0.0:
            return key == self.key
        return 1.0 / self.dt_ratio <= key / self.key <= self.dt_ratio * (1 + 1e-12)

    def needs_assembly(self, snes):
        """Called from the Jacobian callback: True if J must be assembled now."""
        k, fnorm = snes.getIterationNumber(), snes.getFunctionNorm()
        key = self.model.jacobian_key()
        rebuild = (self.mode == "never" or self.full_newton or not self._close(key)
                   or (k == 0 and self.mode == "step")
                   or (k > 0 and self.last_norm is not None
                       and fnorm > self.contraction * self.last_norm))
        self.last_norm = fnorm
        return self._count(rebuild, key)

    def needs_factor(self, snes):
        """Mode ``factor``, from the Jacobian callback (J itself is always assembled): True if
        the preconditioner's matrix must be replaced by the new J (and so refactorised)."""
        self.fresh += 1
        ksp = snes.getKSP()
        stale = (self.key is None or self.full_newton
                 or ksp.getIterationNumber() > self.max_krylov or ksp.getConvergedReason() < 0)
        return self._count(stale, self.model.jacobian_key())

    def _count(self, rebuild, key):
        if rebuild:
            self.key = key
            self.assemblies += 1
        else:
            self.reused += 1
        return rebuild
