"""PETSc SNES set-up, the Newton callbacks, and adaptive backward-Euler time stepping.

Two problem types share one SNES driver:

* ``FEMProblem``      -- the mixed field system; residual and Jacobian assembled from the
  forms of model.MembraneModel.
* ``BorderedProblem`` -- the same plus one global multiplier sigma and the scalar equation
  A[phi] = A_0.  The Newton matrix is [[J, b], [c^T, 0]] with b = dR/dsigma = -dA/du and
  c = dA/du / A_0; it is applied as a shell matrix and solved exactly by a shell
  preconditioner that factorises J once and uses two solves (block elimination), so the
  user's -ksp/-pc options keep acting on J itself.
"""
import time

import numpy as np
from dolfinx.fem import petsc as fem_petsc
from mpi4py import MPI
from petsc4py import PETSc

from . import compat

DEFAULT_PETSC = {
    "snes_type": "newtonls",
    "snes_linesearch_type": "bt",
    "ksp_type": "preonly",
    "pc_type": "lu",
    "pc_factor_mat_solver_type": "mumps",
    # MUMPS' workspace estimate is too small for these indefinite saddle systems (INFOG(1)=-9)
    "mat_mumps_icntl_14": 200,
}


class FEMProblem:
    """Residual and Jacobian callbacks for SNES on the mixed field vector."""

    def __init__(self, model):
        self.model = model
        self.b = fem_petsc.create_vector(model.residual)
        self.A = fem_petsc.create_matrix(model.jacobian)
        self.x = compat.vector(model.u)

    def F(self, snes, x, b):
        x.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
        if x.handle != self.x.handle:
            x.copy(self.x)
            self.x.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
        with b.localForm() as bl:
            bl.set(0.0)
        fem_petsc.assemble_vector(b, self.model.residual)
        fem_petsc.apply_lifting(b, [self.model.jacobian], [self.model.bcs], x0=[x], scale=-1.0)
        b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        fem_petsc.set_bc(b, self.model.bcs, x, -1.0)

    def J(self, snes, x, A, P):
        A.zeroEntries()
        fem_petsc.assemble_matrix(A, self.model.jacobian, bcs=self.model.bcs)
        A.assemble()

    # SNES plumbing
    def attach(self, snes):
        snes.setFunction(self.F, self.b)
        snes.setJacobian(self.J, self.A, self.A)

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
        fem_petsc.set_bc(self.border_b, self.model.bcs, scale=0.0)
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
        # the user's -ksp_*/-pc_* options configure the inner solve with J
        self.inner_ksp = PETSc.KSP().create(self.comm)
        self.inner_ksp.setOptionsPrefix(snes.getOptionsPrefix())
        self.inner_ksp.setFromOptions()
        ksp = snes.getKSP()
        ksp.setOptionsPrefix("bordered_")
        ksp.setType("preonly")
        ksp.getPC().setType("python")
        ksp.getPC().setPythonContext(self)

    def solution_vector(self):
        return self.X

    def after_solve(self, X):
        self.read_state(X)


class NewtonSolver:
    """A PETSc SNES configured from defaults < the scene's [solver.petsc] < the command line.

    Command-line PETSc options are already in the options database when this runs; scene and
    default values are only added where the database has no value of its own.
    """

    def __init__(self, problem, solver_params):
        self.problem = problem
        opts = PETSc.Options()
        merged = dict(DEFAULT_PETSC)
        merged.update({str(k): v for k, v in solver_params.get("petsc", {}).items()})
        for key, value in merged.items():
            if not opts.hasName(key):
                opts[key] = value
        self.snes = PETSc.SNES().create(problem.model.mesh.comm)
        self.snes.setTolerances(rtol=solver_params["rtol"], atol=solver_params["atol"],
                                stol=0.0, max_it=solver_params["max_it"])
        problem.attach(self.snes)
        self.snes.setFromOptions()

    def solve(self):
        """Returns (converged, newton iterations, linear iterations, final residual norm)."""
        x = self.problem.solution_vector()
        if isinstance(self.problem, BorderedProblem):
            self.problem.write_state()
        self.snes.solve(None, x)
        self.problem.after_solve(x)
        reason = self.snes.getConvergedReason()
        return (reason > 0, self.snes.getIterationNumber(), self.snes.getLinearSolveIterations(),
                self.snes.getFunctionNorm())


class StepFailed(RuntimeError):
    pass


def compute_initial_state(model, initial_solver):
    """Phi and mu of the initial phi: one solve with dt = 0 (then phi = phi_n exactly)."""
    model.dt.value = 0.0
    ok, _, _, _ = initial_solver.solve()
    if not ok:
        raise StepFailed("the initial state could not be computed (SNES diverged at dt = 0)")
    model.u_n.x.array[:] = model.u.x.array


class TimeStepper:
    """Adaptive backward Euler: grow dt on easy convergence, reject and retry on failure.

    A step counts only if SNES converged and the new state is finite; otherwise the state is
    restored and dt is cut, down to dt_min, below which the run stops with StepFailed.
    """

    def __init__(self, model, solver, time_params, area_target):
        self.model, self.solver = model, solver
        self.tp, self.area_target = time_params, area_target
        self.t, self.step, self.dt = 0.0, 0, time_params["dt"]
        self.rejected = 0
        self.stop_requested = False
        self._sigma_n = None

    def targets(self):
        out = sorted(t for t in self.tp["output_times"] if 0 < t < self.tp["t_end"])
        return out + [self.tp["t_end"]]

    def state_dict(self):
        """Everything besides the model's Functions needed to continue exactly (checkpoints)."""
        sigma = self.model.sigma
        return {"t": self.t, "step": self.step, "dt": self.dt, "rejected": self.rejected,
                "sigma": float(sigma.value) if sigma is not None else None}

    def load_state_dict(self, d):
        self.t, self.step, self.dt, self.rejected = float(d["t"]), int(d["step"]), float(d["dt"]), int(d["rejected"])
        if self.model.sigma is not None:
            self.model.sigma.value = d["sigma"]

    def stop_agreed(self):
        """A signal may reach the ranks at different times: stop when any rank has one."""
        return self.model.mesh.comm.allreduce(self.stop_requested, op=MPI.LOR)

    def run(self, on_step, on_progress=None, on_boundary=None):
        """Step to t_end; on_step(info) is called after every accepted step, on_boundary() at
        every step boundary before the next step is tried (checkpoints)."""
        tp, model = self.tp, self.model
        targets = self.targets()
        arrays = model.u.x.array
        while self.t < tp["t_end"] * (1 - 1e-14) and not self.stop_agreed():
            if on_boundary:
                on_boundary()
            if tp["max_steps"] and self.step >= tp["max_steps"]:
                break
            next_target = next(t for t in targets if t > self.t * (1 + 1e-14))
            dt = min(self.dt, next_target - self.t)
            # do not leave a sliver: stretch to the target if within 1% of dt
            if next_target - (self.t + dt) < 0.01 * dt:
                dt = next_target - self.t
            model.dt.value = dt
            self.before_step()
            t0 = time.perf_counter()
            converged, its, lin_its, fnorm = self.solver.solve()
            wall = time.perf_counter() - t0
            finite = model.mesh.comm.allreduce(bool(np.all(np.isfinite(arrays))), op=MPI.LAND)
            if not (converged and finite):
                self.rejected += 1
                arrays[:] = model.u_n.x.array
                self.restore_multiplier()
                self.dt = dt * tp["shrink"]
                if on_progress:
                    on_progress(f"step {self.step + 1} rejected at dt={dt:.3g} "
                                f"({'not finite' if not finite else 'SNES diverged'}); retry "
                                f"with dt={self.dt:.3g}")
                if self.dt < tp["dt_min"]:
                    raise StepFailed(f"SNES failed at dt={dt:.3g} <= dt_min={tp['dt_min']:.3g} "
                                     f"(t={self.t:.6g}, step {self.step + 1})")
                continue
            self.t = next_target if abs(self.t + dt - next_target) < 1e-12 * next_target else self.t + dt
            self.step += 1
            model.u_n.x.array[:] = arrays
            on_step(dict(step=self.step, t=self.t, dt=dt, newton_its=its, linear_its=lin_its,
                         snes_fnorm=fnorm, solve_s=wall, rejected=self.rejected))
            # dt proposal for the next step (from the unclipped proposal of this one)
            if its <= tp["grow_below_its"]:
                self.dt = min(self.dt * tp["grow"], tp["dt_max"])
            elif its >= tp["shrink_above_its"]:
                self.dt = max(self.dt * tp["shrink"], tp["dt_min"])

    # multiplier bookkeeping (global: sigma is part of the solve; local: the ratio A_0/A_n)
    def before_step(self):
        m = self.model
        self._sigma_n = float(m.sigma.value) if m.sigma is not None else None
        if m.constraint == "local":
            m.area_ratio.value = self.area_target / m.assemble(m.area_form)

    def restore_multiplier(self):
        if self._sigma_n is not None:
            self.model.sigma.value = self._sigma_n
