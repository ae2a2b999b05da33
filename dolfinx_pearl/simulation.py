"""One scene's simulation objects, built in the one place: mesh -> model (initial phi set) ->
problem -> solver -> initial state -> stepper.

``Simulation.from_scene`` builds up to the initial solver; the caller then computes the
initial state (or loads a checkpoint into ``sim.model``), optionally relaxes it, and starts
stepping.  run.py, the time-scheme tests and the results scripts all build through it.
"""
import dataclasses

from . import coordinates, domain, guard, jitcache, profiling, stepper as S
from .model import MembraneModel


def _no_phase(name):
    pass


def _set_initial_phi(scene, model):
    from .shapes import density_function, initial_phi
    frozen, dynamic = model.rho is not None, model.density is not None
    rho = density_function(scene, model.coords, dynamic) if frozen or dynamic else None
    model.set_initial(initial_phi(scene, model.coords), rho)


class Simulation:
    """The objects of one scene's simulation on one communicator (see the module docstring)."""

    def __init__(self, scene, comm, mesh, facet_tags, model, problem, initial_solver, profile=None):
        self.scene, self.comm = scene, comm
        self.mesh, self.facet_tags, self.model = mesh, facet_tags, model
        self.problem = problem                # the FEMProblem (residual and Jacobian)
        self.initial_solver = initial_solver  # SNES on the problem without the area constraint
        self.solver = initial_solver          # the time loop's (bordered with area_constraint=global)
        self.stepper = None
        self.profile = profile  # a profiling.Profile of the problem's callbacks, or None

    @classmethod
    def from_scene(cls, scene, comm, phase=_no_phase, profile=False):
        """Mesh, model with the scene's initial phi, problem and initial solver.  ``phase(name)``
        is called as each stage starts (a run's guard reports it); ``profile``: time the
        problem's callbacks (``sim.profile``, a profiling.Profile)."""
        phase("meshing")
        coords = coordinates.of_scene(scene)
        mesh, facet_tags = domain.build_mesh(comm, scene, coords)
        phase("compiling forms")
        with jitcache.compile_lock(comm):  # concurrent or killed compiles cannot jam the cache
            guard.test_pause("compiling")
            model = MembraneModel(mesh, facet_tags, scene, coords)
        phase("computing the initial state")
        _set_initial_phi(scene, model)
        problem = S.FEMProblem(model)
        timed = profiling.Profile(problem) if profile else None  # before a solver attaches them
        return cls(scene, comm, mesh, facet_tags, model, problem,
                   S.NewtonSolver(problem, scene.solver), timed)

    def reset_initial_phi(self):
        """phi back to the scene's initial phi (Phi, mu: compute_initial_state)."""
        _set_initial_phi(self.scene, self.model)

    def compute_initial_state(self):
        """Phi and mu of the initial phi (one solve at dt = 0)."""
        S.compute_initial_state(self.model, self.initial_solver)
        self.model.reset_local_reference()

    def relax(self, log, stop=None):
        """Let the sampled tanh profile settle (initial.relax; relax_profile)."""
        # the profile settles freely (volume held), the polymer stays where it is
        with self.model.local_constraint_off(), self.model.density_held():
            relax_profile(self.model, self.initial_solver, self.scene, log=log, stop=stop)
        self.model.reset_local_reference()  # the clock starts: the reference is the relaxed membrane

    def start_stepping(self, area_target, time_params=None, state=None):
        """The time loop's solver and stepper (``time_params``: the scene's [time] unless given,
        e.g. a dataclasses.replace of it; ``state``: a checkpoint's stepper state_dict, loaded
        after the model's fields)."""
        if self.model.constraint == "global":
            self.solver = S.NewtonSolver(S.BorderedProblem(self.problem, area_target), self.scene.solver)
        self.stepper = S.TimeStepper(self.model, self.solver, time_params or self.scene.time,
                                     area_target=area_target, noise=self.model.noise)
        if state is not None:
            self.stepper.load_state_dict(state)
            if self.model.flow:
                # checkpoints hold the P1 fields only; the P2 velocity is theirs (the flow rows
                # have no dt), so one solve at dt = 0 gives it and the first step's Newton starts
                # where the uninterrupted run's did (from u = 0 dolfinx 0.9 took another
                # iteration: tests/test_inextensible.py)
                S.compute_velocity(self.model, self.initial_solver)
        return self.stepper


def relax_profile(model, solver, p, log, stop=None):
    """Let the sampled tanh profile settle into the mesh's own equilibrium profile.

    A tanh sampled at the nodes is not a discrete equilibrium: its discrete Phi is O((h/eps)^2)
    across the whole membrane, a spurious energy proportional to the area that swamps the
    bending energy as eps/R falls (results/oracles/).  The model's own dynamics removes it on
    the interface time scale eps^2/M, while the shape moves on the far slower scale R^6/(M eps^4),
    so a few eps^2/M of backward Euler (no constraint, volume exactly conserved) give the
    initial state; the run's clock starts after it.  With flow the shape moves on eta r0^3/kappa
    whatever M is, so a flow scene's small M would let it move during its long eps^2/M:
    initial.relax_mobility relaxes at a larger M (the run's M is back for the clock).
    """
    mobility = p.initial.relax_mobility or p.model.mobility
    tau = p.model.eps ** 2 / mobility
    duration = p.initial.relax * tau
    if duration <= 0:
        return
    model.mobility.value = mobility
    try:
        _relax(model, solver, p, log, stop, tau, duration)
    finally:
        model.mobility.value = p.model.mobility
        solver.reuse.invalidate()  # a kept Jacobian (jacobian_reuse) has the relaxation's M


def _relax(model, solver, p, log, stop, tau, duration):
    # backward Euler with Newton-count steps: only the end state matters, not its time accuracy.
    # A run on dt levels relaxes on levels too: Newton counts of a reused J measure its age
    levels = p.time.adaptive == "error" and p.time.dt_levels
    tp = dataclasses.replace(p.time, t_end=duration, dt=0.01 * tau, dt_min=1e-4 * tau, dt_max=tau,
                             output_times=(), max_steps=0, scheme="be",
                             adaptive="error" if levels else "newton")
    relaxer = S.TimeStepper(model, solver, tp, area_target=model.assemble(model.area_form))
    if stop is not None:  # a guard.StopFlag: a signal ends the relaxation at a step boundary
        stop.watch(relaxer)
    guard.test_pause("relaxing")
    e0 = model.helfrich_energy()
    try:
        relaxer.run(lambda info: None)
    except S.StepFailed as e:
        raise S.StepFailed(f"relaxing the initial profile failed ({e}); initial.relax = 0 "
                           "starts from the sampled profile") from None
    if relaxer.stopped:
        return
    log(f"initial profile relaxed for {duration:.3g} ({relaxer.step} steps): "
        f"E {e0:.6g} -> {model.helfrich_energy():.6g}")
