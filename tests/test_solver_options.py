"""Each solver under its own PETSc options prefix (issue 12).

Promises: two solvers in one process, built from different [solver.petsc] tables, each use their
own KSP and PC (not the other's) and each still solves the step; the inner solvers (the bordered
problem's KSP on J, the block preconditioner's AMG) read their options under the owning solver's
prefix; nothing is written to the global options database; command-line options still reach
every solver of a run, the bordered problem's inner solve included.
"""
import dataclasses
import re

import numpy as np
import pytest
from mpi4py import MPI
from petsc4py import PETSc

from conftest import cli, summary
from dolfinx_pearl import coordinates, domain, scenes, stepper as S
from dolfinx_pearl.model import MembraneModel
from dolfinx_pearl.shapes import initial_phi

DT = 0.5  # small enough for Jacobi-preconditioned GMRES on the mixed system


def tiny_model(**extra):
    """An open tube segment with a radius perturbation on a structured mesh (~300 dofs)."""
    data = {"geometry": dict(shape="tube", radius=3.0, length=8.0, cap=False, domain_length=8.0,
                             domain_radius=6.0),
            "mesh": dict(h=1.0, h_far=1.0, structured=True), "model": dict(eps=1.0, c0=0.0),
            "initial": dict(perturbation=0.15, modes=1, seed=3), "output": dict(progress=False)}
    for key, value in extra.items():
        data.setdefault(key, {}).update(value)
    p = scenes.resolve(data)
    coords = coordinates.of_scene(p)
    mesh, facet_tags = domain.build_mesh(MPI.COMM_SELF, p, coords)
    model = MembraneModel(mesh, facet_tags, p, coords)
    model.set_initial(initial_phi(p, coords))
    return p, model


def with_petsc(solver_params, **petsc):
    """The [solver] section with another [solver.petsc] table."""
    return dataclasses.replace(solver_params, petsc=scenes.Table(petsc))


def solve_one_step(model, solver, u0):
    """From u0, one step of size DT; returns the new state."""
    model.u.x.array[:] = u0
    model.u_n.x.array[:] = u0
    model.set_time_step(DT)
    converged, its, lin_its, _ = solver.solve()
    assert converged
    return model.u.x.array.copy(), lin_its


def assert_nothing_global(*keys):
    database = PETSc.Options()
    assert not any(database.hasName(key) for key in keys), database.getAll()


def test_two_solvers_do_not_see_each_others_options():
    p, model = tiny_model()
    iterative = with_petsc(p.solver, ksp_type="gmres", pc_type="jacobi", ksp_rtol=1e-12,
                           ksp_atol=1e-14, ksp_max_it=5000, ksp_gmres_restart=300)
    # the iterative one first: before prefixes, the second solver inherited its ksp/pc types
    solver_a = S.NewtonSolver(S.FEMProblem(model), iterative)
    solver_b = S.NewtonSolver(S.FEMProblem(model), p.solver)
    assert solver_a.options.prefix != solver_b.options.prefix
    S.compute_initial_state(model, solver_b)
    u0 = model.u.x.array.copy()
    u_b, lin_b = solve_one_step(model, solver_b, u0)
    u_a, lin_a = solve_one_step(model, solver_a, u0)
    ksp_a, ksp_b = solver_a.snes.getKSP(), solver_b.snes.getKSP()
    assert (ksp_a.getType(), ksp_a.getPC().getType()) == ("gmres", "jacobi")
    assert (ksp_b.getType(), ksp_b.getPC().getType()) == ("preonly", "lu")
    assert ksp_b.getPC().getFactorSolverType() == "mumps"
    assert ksp_a.getTolerances()[0] == 1e-12 and ksp_b.getTolerances()[0] != 1e-12
    assert lin_a > 10 * lin_b  # Krylov iterations against one LU solve per Newton step
    assert np.max(np.abs(u_a - u_b)) < 1e-7 * np.max(np.abs(u_b))  # the same step
    assert_nothing_global("ksp_type", "pc_type", "ksp_rtol", "pc_factor_mat_solver_type")


def test_inner_solvers_live_under_the_owning_solvers_prefix():
    """Bordered problem (global area constraint) with the block PC: the inner KSP on J and the
    AMG sub-KSPs take the scene's options under the solver's prefix; a second such solver with
    other options keeps its own."""
    p, model = tiny_model(model=dict(area_constraint="global"), solver=dict(linear="gmres-block"))
    fem = S.FEMProblem(model)
    S.compute_initial_state(model, S.NewtonSolver(fem, p.solver))
    area = model.assemble(model.area_form)
    u0 = model.u.x.array.copy()
    jacobi_amg = with_petsc(p.solver, blockpc_pc_type="jacobi", ksp_rtol=1e-10)
    solvers = [S.NewtonSolver(S.BorderedProblem(fem, area), params)
               for params in (jacobi_amg, p.solver)]
    steps = []
    for solver in solvers:
        steps.append(solve_one_step(model, solver, u0)[0])
        prefix = solver.options.prefix
        assert solver.problem.inner_ksp.getOptionsPrefix() == prefix
        assert solver.snes.getKSP().getOptionsPrefix() == prefix + "bordered_"
        assert solver.problem.inner_ksp.getType() == "gmres"
        assert solver.block_pc.factors and all(ksp.getOptionsPrefix() == prefix + "blockpc_"
                                               for _, ksp in solver.block_pc.factors)
    amg_pc_types = [{ksp.getPC().getType() for _, ksp in s.block_pc.factors} for s in solvers]
    assert amg_pc_types == [{"jacobi"}, {"hypre"}]
    assert [s.problem.inner_ksp.getTolerances()[0] for s in solvers] == [1e-10, 1e-8]
    assert np.max(np.abs(steps[0] - steps[1])) < 1e-5 * np.max(np.abs(steps[1]))
    assert_nothing_global("blockpc_pc_type", "ksp_rtol", "ksp_type")


def test_command_line_options_reach_every_solver_of_the_run(sphere_scene, tmp_path):
    """-ksp_type gmres acts on the initial solver and on the bordered problem's inner solve
    (-ksp_view shows each KSP with its solver's prefix); nothing is reported unused."""
    out = tmp_path / "out"
    p = cli("run", sphere_scene, "--out", out, "--set", "time.t_end=1", "--set",
            "output.progress=false", "--set", "model.area_constraint=global",
            "-ksp_type", "gmres", "-ksp_view")
    assert summary(out)["status"] == "completed"
    assert "dolfinx_pearl: warning" not in p.stderr, p.stderr
    viewed = re.findall(r"KSP Object: \((pearl\d+_)\)[^\n]*\n\s*type: (\w+)", p.stdout)
    prefixes = {prefix for prefix, _ in viewed}
    assert len(prefixes) == 2, viewed  # the initial solver and the bordered one
    assert {ksp_type for _, ksp_type in viewed} == {"gmres"}, viewed
    assert "KSP Object: (pearlcheck_)" not in p.stdout  # the check's solve stays silent


def test_check_reports_a_misspelt_scene_option_and_leaves_no_options_behind():
    """The check (petsc_check.check) sets up its tiny solver under a prefix of its own: a
    misspelt [solver.petsc] key is reported, a used one is not, and none stays in the database."""
    from dolfinx_pearl import petsc_check
    params = with_petsc(scenes.resolve({}).solver, snes_monitr="", ksp_type="gmres", ksp_max_it=50)
    unused = petsc_check.check(MPI.COMM_SELF, params, S.DEFAULT_PETSC)
    assert unused == ["-snes_monitr"]
    left = PETSc.Options(petsc_check.CHECK_PREFIX).getAll()
    assert left == {}, left
    assert_nothing_global("ksp_type", "snes_monitr", "ksp_max_it")
    with pytest.raises(petsc_check.PetscOptionError, match="-ksp_type foo: PETSc refused it"):
        petsc_check.check(MPI.COMM_SELF, with_petsc(params, ksp_type="foo"), S.DEFAULT_PETSC)
