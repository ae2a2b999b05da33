"""PETSc SNES set-up, the Newton callbacks, and adaptive BE / BDF2 time stepping.

Two problem types share one SNES driver:

* ``FEMProblem``      -- the mixed field system; residual and Jacobian assembled from the
  forms of model.MembraneModel.
* ``BorderedProblem`` -- the same plus one global multiplier sigma and the scalar equation
  A[phi] = A_0.  The Newton matrix is [[J, b], [c^T, 0]] with b = dR/dsigma = -dA/du and
  c = dA/du / A_0; it is applied as a shell matrix and solved exactly by a shell
  preconditioner that factorises J once and uses two solves (block elimination), so the
  user's -ksp/-pc options keep acting on J itself.

Each NewtonSolver has its own PETSc options prefix (petsc_check.SolverOptions); its inner
solvers (the bordered problem's KSP on J, the block preconditioner's AMG) live under it too.
"""
import math
import time

import numpy as np
from dolfinx.fem import petsc as fem_petsc
from mpi4py import MPI
from petsc4py import PETSc

from . import block_pc, compat, petsc_check, reuse, timeint

DEFAULT_PETSC = {
    "snes_type": "newtonls",
    "snes_linesearch_type": "bt",
    "ksp_type": "preonly",
    "pc_type": "lu",
    "pc_factor_mat_solver_type": "mumps",
    # MUMPS' workspace estimate is too small for these indefinite saddle systems (INFOG(1)=-9)
    "mat_mumps_icntl_14": 200,
    # No ordering option: Debian's MUMPS (12 and 13) has neither METIS nor SCOTCH, so
    # icntl_7 = 5 fell back to the automatic choice, PORD (results/step-cost/README.md)
}


# jacobian_reuse = "factor": GMRES on the fresh J, preconditioned by an earlier J's LU factor
FACTOR_REUSE_PETSC = {"ksp_type": "gmres", "ksp_rtol": 1e-8, "ksp_atol": 1e-14,
                      "ksp_max_it": 60, "ksp_gmres_restart": 60}


# gmres-*: the Krylov solve stops once ||J x - F|| < KRYLOV_ATOL_SHARE solver.atol, a residual
# Newton's own test (||F|| < atol) cannot tell from zero.  Without it a late Newton iteration
# (||F|| ~ 1e-6) asked for 1e-14: the default scene to 3e5, serial, mean 39.2 -> 35.1 per solve,
# the same steps and Newton counts, the energies as LU's to 4e-14 (results/scaling/README.md)
KRYLOV_ATOL_SHARE = 0.1


def default_petsc(solver_params):
    """The shipped PETSc options of the scene's linear solver."""
    if solver_params.linear != "lu":
        return {**block_pc.PETSC_DEFAULTS[solver_params.linear],
                "ksp_atol": KRYLOV_ATOL_SHARE * solver_params.atol}
    if solver_params.jacobian_reuse == "factor":
        return {**DEFAULT_PETSC, **FACTOR_REUSE_PETSC}
    return DEFAULT_PETSC


class FEMProblem:
    """Residual and Jacobian callbacks for SNES on the mixed field vector."""

    def __init__(self, model):
        self.model = model
        self.b = fem_petsc.create_vector(model.residual)
        self.A = fem_petsc.create_matrix(model.jacobian)
        self.P = self.A  # the matrix the preconditioner factorises (its own with reuse "factor")
        self.x = compat.vector(model.u)
        self.reuse = None  # a reuse.JacobianReuse, set by NewtonSolver

    def F(self, snes, x, b):
        x.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
        if x.handle != self.x.handle:
            x.copy(self.x)
            self.x.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
        with b.localForm() as bl:
            bl.set(0.0)
        fem_petsc.assemble_vector(b, self.model.residual)
        compat.apply_lifting(b, [self.model.jacobian], [self.model.bcs], x0=[x], scale=-1.0)
        b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        compat.set_bc(b, self.model.bcs, x, -1.0)

    def J(self, snes, x, A, P):
        if self.P is not self.A:  # reuse "factor": J always fresh, P (the factor's matrix) now and then
            self._assemble(A)
            if self.reuse.needs_factor(snes):  # a new P: PCSetUp refactorises
                if P.assembled:
                    A.copy(P, structure=PETSc.Mat.Structure.SAME_NONZERO_PATTERN)
                else:
                    self._assemble(P)
            return
        if self.reuse is not None and not self.reuse.needs_assembly(snes):
            return  # matrix untouched: PCSetUp keeps its factor (see reuse.py)
        self._assemble(A)

    def _assemble(self, A):
        A.zeroEntries()
        fem_petsc.assemble_matrix(A, self.model.jacobian, bcs=self.model.bcs)
        A.assemble()

    # SNES plumbing
    def attach(self, snes):
        snes.setFunction(self.F, self.b)
        if self.reuse is not None and self.reuse.mode == "factor":
            self.P = fem_petsc.create_matrix(self.model.jacobian)
        snes.setJacobian(self.J, self.A, self.P)

    def solution_vector(self):
        return self.x

    def after_solve(self, x):
        self.x.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)


class BorderedProblem:
    """Fields plus one global multiplier sigma with the constraint (A[phi] - A_0)/A_0 = 0.

    The augmented vector holds the owned field dofs of each rank and, on rank 0 only, sigma.
    """

    def __init__(self, fem_problem, area_target):
        self.model, self.fem = fem_problem.model, fem_problem
        model = self.model
        self.comm = model.mesh.comm
        self.A0 = area_target
        self.n_own = self.fem.x.getLocalSize()
        extra = 1 if self.comm.rank == 0 else 0
        n_global = self.fem.x.getSize() + 1
        self.X = PETSc.Vec().createMPI((self.n_own + extra, n_global), comm=self.comm)
        self.R = self.X.duplicate()
        self.dA = fem_petsc.create_vector(model.area_gradient_form)
        self.border_b = self.dA.duplicate()  # dR/dsigma = -dA/du (zero on Dirichlet rows)
        self.border_c = self.dA.duplicate()  # d(constraint)/du = dA/du / A_0
        self.fem_rhs, self.fem_tmp = self.dA.duplicate(), self.dA.duplicate()
        self.z1, self.z2 = self.dA.duplicate(), self.dA.duplicate()
        self.write_state()

    # scatter between the augmented vector and the fields + sigma
    def read_state(self, X):
        self.fem.x.array[:] = X.array_r[:self.n_own]
        self.fem.x.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
        s = X.array_r[self.n_own] if self.comm.rank == 0 else None
        self.model.sigma.value = self.comm.bcast(s, root=0)

    def write_state(self):
        self.X.array[:self.n_own] = self.fem.x.array_r
        if self.comm.rank == 0:
            self.X.array[self.n_own] = float(self.model.sigma.value)

    def F(self, snes, X, R):
        self.read_state(X)
        self.fem.F(snes, self.fem.x, self.fem_rhs)
        g = (self.model.assemble(self.model.area_form) - self.A0) / self.A0
        R.array[:self.n_own] = self.fem_rhs.array_r
        if self.comm.rank == 0:
            R.array[self.n_own] = g

    def J(self, snes, X, A, P):
        self.read_state(X)
        self.fem.J(snes, self.fem.x, self.fem.A, self.fem.A)
        with self.dA.localForm() as loc:
            loc.set(0.0)
        fem_petsc.assemble_vector(self.dA, self.model.area_gradient_form)
        self.dA.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        self.dA.copy(self.border_c)
        self.border_c.scale(1.0 / self.A0)
        self.dA.copy(self.border_b)
        self.border_b.scale(-1.0)
        compat.set_bc(self.border_b, self.model.bcs, scale=0.0)
        self.inner_ksp.setOperators(self.fem.A)

    # shell matrix: y = [[J, b], [c^T, 0]] x
    def mult(self, mat, x, y):
        xs = self._split(x, self.fem_tmp)
        self.fem.A.mult(self.fem_tmp, self.z1)
        self.z1.axpy(xs, self.border_b)
        cx = self.border_c.dot(self.fem_tmp)
        y.array[:self.n_own] = self.z1.array_r
        if self.comm.rank == 0:
            y.array[self.n_own] = cx

    # shell preconditioner: the exact inverse by block elimination
    def apply(self, pc, x, y):
        xs = self._split(x, self.fem_tmp)
        self.inner_ksp.solve(self.fem_tmp, self.z1)
        self.inner_ksp.solve(self.border_b, self.z2)
        ys = (self.border_c.dot(self.z1) - xs) / self.border_c.dot(self.z2)
        self.z1.axpy(-ys, self.z2)
        y.array[:self.n_own] = self.z1.array_r
        if self.comm.rank == 0:
            y.array[self.n_own] = ys

    def _split(self, x, fem_vec):
        fem_vec.array[:] = x.array_r[:self.n_own]
        s = x.array_r[self.n_own] if self.comm.rank == 0 else None
        return self.comm.bcast(s, root=0)

    def attach(self, snes):
        n_loc = self.X.getLocalSize()
        N = self.X.getSize()
        self.shell = PETSc.Mat().createPython(((n_loc, N), (n_loc, N)), self, comm=self.comm)
        self.shell.setUp()
        snes.setFunction(self.F, self.R)
        snes.setJacobian(self.J, self.shell, self.shell)
        # the solver's -ksp_*/-pc_* options configure the inner solve with J
        self.inner_ksp = PETSc.KSP().create(self.comm)
        self.inner_ksp.setOptionsPrefix(snes.getOptionsPrefix())
        self.inner_ksp.setFromOptions()
        ksp = snes.getKSP()
        ksp.appendOptionsPrefix("bordered_")
        ksp.setType("preonly")
        ksp.getPC().setType("python")
        ksp.getPC().setPythonContext(self)

    def solution_vector(self):
        return self.X

    def after_solve(self, X):
        self.read_state(X)


class NewtonSolver:
    """A PETSc SNES configured from defaults < the scene's [solver.petsc] < the command line,
    under an options prefix of its own (``self.options.prefix``): another solver in the same
    process does not see these options, nor this one its.
    """

    def __init__(self, problem, solver_params):
        self.problem = problem
        linear = solver_params.linear
        self.options = petsc_check.SolverOptions(solver_params, default_petsc(solver_params))
        fem = problem.fem if isinstance(problem, BorderedProblem) else problem
        if fem.reuse is None:
            fem.reuse = reuse.JacobianReuse(problem.model, solver_params.jacobian_reuse,
                                            solver_params.reuse_contraction,
                                            solver_params.reuse_dt_ratio,
                                            solver_params.reuse_max_krylov)
        self.reuse = fem.reuse
        self.snes = PETSc.SNES().create(problem.model.mesh.comm)
        self.snes.setOptionsPrefix(self.options.prefix)  # before attach: inner solvers inherit it
        self.snes.setTolerances(rtol=solver_params.rtol, atol=solver_params.atol,
                                stol=0.0, max_it=solver_params.max_it)
        problem.attach(self.snes)
        self.snes.setFromOptions()
        self.block_pc = None  # gmres-*: the preconditioner acts on J (the inner solve if bordered)
        if linear != "lu":
            ksp = problem.inner_ksp if isinstance(problem, BorderedProblem) else self.snes.getKSP()
            self.block_pc = block_pc.attach(ksp, problem.model, linear)

    def solve(self):
        """Returns (converged, newton iterations, linear iterations, final residual norm)."""
        x = self.problem.solution_vector()
        if isinstance(self.problem, BorderedProblem):
            self.problem.write_state()
        x0 = x.copy()
        reused_before = self.reuse.reused
        self.snes.solve(None, x)
        its, lin_its = self.snes.getIterationNumber(), self.snes.getLinearSolveIterations()
        if self.snes.getConvergedReason() <= 0 and self.reuse.reused > reused_before:
            # a stale Jacobian can give a direction the line search rejects: retry once from
            # the same initial guess with full Newton before the stepper rejects the step
            x0.copy(x)
            self.reuse.full_newton = True
            try:
                self.snes.solve(None, x)
            finally:
                self.reuse.full_newton = False
            its += self.snes.getIterationNumber()
            lin_its += self.snes.getLinearSolveIterations()
        x0.destroy()
        self.problem.after_solve(x)
        reason = self.snes.getConvergedReason()
        return reason > 0, its, lin_its, self.snes.getFunctionNorm()


ENERGY_SLACK = 1e-9  # relative energy rise accepted as round-off / Newton tolerance


class StepFailed(RuntimeError):
    pass


def _solve_at_rest(model, solver, what):
    """One solve with dt = 0: phi = phi_n exactly, every row without dt (Phi, mu, the flow's)
    solved for the current phi."""
    model.set_time_step(0.0)
    ok, _, _, _ = solver.solve()
    if not ok:
        raise StepFailed(f"{what} could not be computed (SNES diverged at dt = 0)")


def compute_initial_state(model, initial_solver):
    """Phi and mu of the initial phi: one solve with dt = 0 (then phi = phi_n exactly)."""
    _solve_at_rest(model, initial_solver, "the initial state")
    for f in [model.u_n] + model.u_old:
        f.x.array[:] = model.u.x.array


def compute_velocity(model, solver):
    """The flow's instantaneous state of the current phi (a restart's), which then is u_n too,
    as after an accepted step (the older states, which hold no velocity, stay as loaded)."""
    _solve_at_rest(model, solver, "the velocity at the checkpoint")
    model.u_n.x.array[:] = model.u.x.array


class TimeStepper:
    """Adaptive time stepping with backward Euler or variable-step BDF2 (``time.scheme``).

    ``time.adaptive`` chooses the next dt:

    * ``newton`` -- x grow when Newton needed <= grow_below_its iterations, x shrink at
      >= shrink_above_its (cheap, but blind to the time error);
    * ``error``  -- from the local error estimate of timeint.py against ``time.tol``; a step whose
      estimate exceeds the tolerance is rejected and retried with a smaller dt;
    * ``fixed``  -- dt stays (rejections on SNES failure still halve it).

    In every mode a step counts only if SNES converged, the new state is finite and (with
    ``time.energy_guard``; never with thermal noise) the energy did not rise; otherwise the
    state is restored and dt is cut, down to dt_min, below which the run stops with StepFailed.
    BDF2 starts with one BE step and keeps dt_n / dt_{n-1} <= timeint.OMEGA_MAX.

    Checkpoints: state_dict() / load_state_dict() carry the stepper's scalars; the Functions are
    model.state_functions().  Restore those first: load_state_dict() re-evaluates the energy.
    """

    def __init__(self, model, solver, time_params, area_target, noise=None):
        """``noise``: the model's noise.ThermalNoise, drawn before every step (None: the steps
        are deterministic even when the model has noise, as in the profile relaxation)."""
        self.model, self.solver, self.noise = model, solver, noise
        self.tp, self.area_target = time_params, area_target
        self.scheme, self.adaptive = time_params.scheme, time_params.adaptive
        self.order = timeint.ORDER[self.scheme]
        self.t, self.step, self.dt = 0.0, 0, time_params.dt
        self.dt_history = []      # dt of the last accepted steps, newest first (<= len(u_old))
        self.rejected = 0         # all rejected steps (SNES failure, error above tol, energy rise)
        self.rejected_error = 0   # of which: local error estimate above time.tol
        self.error_total = 0.0    # sum of the accepted steps' local error estimates
        # a gradient flow never gains energy: reject a step that does (BDF2 can overshoot near
        # equilibrium).  Not with the local multiplier, whose dynamics are no gradient flow of E.
        # Nor with a polymer source, which adds energy, nor with thermal noise, which raises the
        # energy by design (kT per mode at equilibrium).
        self.energy_guard = (time_params.energy_guard and model.constraint != "local"
                             and not (model.density is not None and model.density.rate > 0)
                             and model.noise is None)
        self.energy_n = model.helfrich_energy() if self.energy_guard else None
        self.rejected_energy = 0
        self.stop_requested = False
        self.stopped = False  # run() ended on a stop request (agreed by all ranks)
        self._sigma_n = None

    # -- checkpoint support: everything besides model.state_functions() ------------------
    def state_dict(self):
        m = self.model
        return dict(t=self.t, step=self.step, dt=self.dt, dt_history=list(self.dt_history),
                    rejected=self.rejected, rejected_error=self.rejected_error,
                    rejected_energy=self.rejected_energy, energy_n=self.energy_n,
                    error_total=self.error_total, scheme=self.scheme,
                    sigma=float(m.sigma.value) if m.sigma is not None else None,
                    density_added=m.density.added if m.density is not None else None,
                    noise_seed=self.noise.seed if self.noise is not None else None)

    def load_state_dict(self, d):
        if d["scheme"] != self.scheme:
            raise ValueError(f"state of a {d['scheme']} run cannot continue with scheme {self.scheme}")
        if self.noise is not None and d.get("noise_seed") not in (None, self.noise.seed):
            raise ValueError(f"the run's noise was seeded with {d['noise_seed']}, not {self.noise.seed}: "
                             "a restart keeps initial.seed")
        self.t, self.step, self.dt = float(d["t"]), int(d["step"]), float(d["dt"])
        self.dt_history = [float(v) for v in d["dt_history"]][:len(self.model.u_old)]
        self.rejected, self.rejected_error = int(d["rejected"]), int(d["rejected_error"])
        self.error_total = float(d["error_total"])
        self.rejected_energy = int(d.get("rejected_energy", 0))
        if self.energy_guard:
            self.energy_n = self.model.helfrich_energy()  # of the restored state
        if self.model.sigma is not None and d.get("sigma") is not None:
            self.model.sigma.value = d["sigma"]
        if self.model.density is not None and d.get("density_added") is not None:
            self.model.density.added = float(d["density_added"])

    def targets(self):
        out = sorted(t for t in self.tp.output_times if 0 < t < self.tp.t_end)
        return out + [self.tp.t_end]

    def stop_agreed(self):
        """A signal may reach the ranks at different times: stop when any rank has one."""
        self.stopped = self.model.mesh.comm.allreduce(self.stop_requested, op=MPI.LOR)
        return self.stopped

    def run(self, on_step, on_progress=None, on_boundary=None):
        """Step to t_end; on_step(info) is called after every accepted step, on_boundary() at
        every step boundary before the next step is tried (checkpoints)."""
        tp, model = self.tp, self.model
        targets = self.targets()
        arrays = model.u.x.array
        builds_before = self.solver.reuse.assemblies  # Jacobian builds per accepted step (+ its rejections)
        while self.t < tp.t_end * (1 - 1e-14) and not self.stop_agreed():
            if on_boundary:
                on_boundary()
            if tp.max_steps and self.step >= tp.max_steps:
                break
            next_target = next(t for t in targets if t > self.t * (1 + 1e-14))
            dt = min(self.dt, next_target - self.t)
            if self.scheme == "bdf2" and self.dt_history:
                dt = min(dt, timeint.OMEGA_MAX * self.dt_history[0])
            # do not leave a sliver: stretch to the target if within 1% of dt
            if next_target - (self.t + dt) < 0.01 * dt:
                dt = next_target - self.t
            clipped = dt < self.dt * (1 - 1e-12)
            # the stepper's scheme, not the model's: a BE stepper on a BDF2 model (the profile
            # relaxation, simulation.relax_profile) takes BE steps (dt_prev None: BE coefficients)
            model.set_time_step(dt, self.dt_history[0]
                                if self.dt_history and self.scheme == "bdf2" else None)
            model.begin_step(self.t, dt)
            self.before_step()
            if self.noise is not None:  # the step's normals: keyed by its index (noise.py)
                self.noise.draw(self.step + 1, dt)
            if tp.predictor:
                self.predict(dt)
            t0 = time.perf_counter()
            converged, its, lin_its, fnorm = self.solver.solve()
            wall = time.perf_counter() - t0
            finite = model.mesh.comm.allreduce(bool(np.all(np.isfinite(arrays))), op=MPI.LAND)
            if not (converged and finite):
                self._reject(dt, tp.shrink, on_progress,
                             "not finite" if not finite else "SNES diverged")
                continue
            error = self.local_error(dt)
            if error is not None and error > tp.tol:
                self.rejected_error += 1
                self._reject(dt, timeint.step_factor(error, tp.tol, self.order), on_progress,
                             f"error estimate {error:.2e} > tol {tp.tol:.2e}")
                continue
            if self.energy_guard:
                energy = model.helfrich_energy()
                if energy > self.energy_n + ENERGY_SLACK * abs(self.energy_n):
                    self.rejected_energy += 1
                    self._reject(dt, tp.shrink, on_progress,
                                 f"energy rose by {(energy - self.energy_n) / abs(self.energy_n):.1e}")
                    continue
                self.energy_n = energy
            self.t = next_target if abs(self.t + dt - next_target) < 1e-12 * next_target else self.t + dt
            self.step += 1
            model.accept_step()
            self.dt_history = ([dt] + self.dt_history)[:len(model.u_old)]
            if error is not None:
                self.error_total += error
            on_step(dict(step=self.step, t=self.t, dt=dt, newton_its=its, linear_its=lin_its,
                         snes_fnorm=fnorm, solve_s=wall, rejected=self.rejected,
                         error_estimate=error if error is not None else "",
                         jacobian_builds=self.solver.reuse.assemblies - builds_before))
            builds_before = self.solver.reuse.assemblies
            self.dt = self.propose(dt, clipped, its, error)

    def propose(self, dt, clipped, its, error):
        """The next dt (before clipping to output times)."""
        tp = self.tp
        if self.adaptive == "fixed":
            return self.dt
        if self.adaptive == "newton":  # from the unclipped proposal of this step
            if its <= tp.grow_below_its:
                return min(self.dt * tp.grow, tp.dt_max)
            if its >= tp.shrink_above_its:
                return max(self.dt * tp.shrink, tp.dt_min)
            return self.dt
        if error is None:  # not enough history for an estimate yet: keep dt
            return self.dt
        # (Newton iteration counts do not enter: with a reused Jacobian they measure its age,
        # not the difficulty of the step; a failing Newton shows as a rejection.)
        if tp.dt_levels:
            return self.next_level(dt, clipped, error)
        factor = timeint.step_factor(error, tp.tol, self.order)
        # Hysteresis: an accepted step is within tol, so dt stays unless it may grow by at least
        # time.grow.  dt (and with it the Jacobian, see reuse.py) then stays fixed for stretches.
        if factor < tp.grow:
            return self.dt
        new = factor * dt if not clipped else min(self.dt, factor * dt)
        return min(max(new, tp.dt_min), tp.dt_max)

    def next_level(self, dt, clipped, error):
        """One level up when the error allows a whole level; one down when it is above what the
        controller aims at (the next step would likely be rejected, and a rejection costs a
        solve and several factorisations, a level change one); else stay."""
        tp = self.tp
        if clipped:
            return self.dt
        if timeint.level_up(error, tp.tol, self.order, tp.dt_levels):
            return self.level_below(dt * tp.dt_levels)
        if timeint.step_factor(error, tp.tol, self.order) < 1.0:
            return max(self.level_below(dt / tp.dt_levels), self.level_below(tp.dt_min * tp.dt_levels))
        return self.dt

    def level_below(self, dt):
        """The largest level dt_max / dt_levels^k <= dt: with few distinct dt, a Jacobian kept
        while dt is unchanged (solver.jacobian_reuse = "dt") serves many steps.  dt_max is a
        level: a run's late steps, where the shape settles, go at dt_max."""
        tp = self.tp
        k = math.ceil(math.log(tp.dt_max / min(dt, tp.dt_max)) / math.log(tp.dt_levels) - 1e-9)
        return tp.dt_max / tp.dt_levels ** k

    def predict(self, dt):
        """Newton's initial guess: the state extrapolated from the accepted past states (linear for
        BE, quadratic for BDF2, as far as the history goes) instead of u_n."""
        m = self.model
        k = min(self.order, len(self.dt_history), len(m.u_old))
        if k == 0:
            return
        weights = timeint.predictor_weights([dt] + self.dt_history[:k])
        m.u.x.array[:] = sum(w * f.x.array for w, f in zip(weights, [m.u_n] + m.u_old))

    def local_error(self, dt):
        """Max-norm local error estimate of phi for the step just solved (None: too little
        history, or not adaptive by error)."""
        if self.adaptive != "error" or len(self.dt_history) < self.order:
            return None
        m = self.model
        dts = [dt] + self.dt_history[:self.order]
        weights = timeint.predictor_weights(dts)
        dofs = m.sub_maps[0][1][:compat.owned_size(m.sub_maps[0][0])]
        states = [m.u_n] + m.u_old
        predicted = sum(w * f.x.array[dofs] for w, f in zip(weights, states))
        local = float(np.max(np.abs(m.u.x.array[dofs] - predicted))) if len(dofs) else 0.0
        return timeint.milne_constant(self.scheme, dts) * m.mesh.comm.allreduce(local, op=MPI.MAX)

    def _reject(self, dt, factor, on_progress, why):
        self.rejected += 1
        self.model.u.x.array[:] = self.model.u_n.x.array
        self.restore_multiplier()
        self.solver.reuse.invalidate()
        self.dt = self.level_below(dt * factor) if self.tp.dt_levels else dt * factor
        if on_progress:
            on_progress(f"step {self.step + 1} rejected at dt={dt:.3g} ({why}); retry with "
                        f"dt={self.dt:.3g}")
        if self.dt < self.tp.dt_min:
            raise StepFailed(f"step rejected at dt={dt:.3g} ({why}) and dt={self.dt:.3g} < "
                             f"dt_min={self.tp.dt_min:.3g} (t={self.t:.6g}, step {self.step + 1})")

    # multiplier bookkeeping (global: sigma is part of the solve; local: a field of the state)
    def before_step(self):
        m = self.model
        self._sigma_n = float(m.sigma.value) if m.sigma is not None else None

    def restore_multiplier(self):
        if self._sigma_n is not None:
            self.model.sigma.value = self._sigma_n

    def report(self):
        """Error indicators and stepping counters for summary.json."""
        out = dict(scheme=self.scheme, adaptive=self.adaptive, rejected_error_steps=self.rejected_error,
                   rejected_energy_steps=self.rejected_energy,
                   jacobian_assemblies=self.solver.reuse.assemblies,
                   jacobian_reused_iterations=self.solver.reuse.reused)
        if self.adaptive == "error":
            out.update(error_estimate_total=self.error_total, tol=self.tp.tol)
        return out
