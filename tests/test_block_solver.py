"""solver.linear = "gmres-fprime" and "gmres-amg": GMRES with the block preconditioner whose phi
Schur model keeps f'(phi) (block_pc.FPrimeSchurPC; AMGSchurPC, its AMG-only variant).
Promises: the LU run's energies at fixed dt (with and without the global multiplier), and a
bounded number of Krylov iterations per linear solve at two mesh sizes and dt from 1 to 1e5,
where the frozen-f' model (gmres-block) does not converge."""
import dataclasses

import pytest
from mpi4py import MPI

from conftest import cli, history, short_tube, summary
from dolfinx_pearl import scenes
from dolfinx_pearl.simulation import Simulation

# the tests' small capped tube with a reservoir base (Dirichlet dofs split off)
TUBE = short_tube("tube-fprime", """
t_end = 2000.0
dt = 1000.0
adaptive = "fixed"
""")
MAX_ITS = 30


@pytest.mark.parametrize("linear", ["gmres-fprime", "gmres-amg"])
@pytest.mark.parametrize("constraint", ["none", "global"])
def test_fprime_run_matches_lu_at_fixed_dt(tmp_path, constraint, linear):
    scene = tmp_path / "tube.toml"
    scene.write_text(TUBE)
    runs = {}
    for linear in ("lu", linear):
        out = tmp_path / linear
        cli("run", scene, "--set", f"solver.linear={linear}", "--set",
            f"model.area_constraint={constraint}", "--out", out)
        runs[linear] = history(out)
        assert summary(out)["status"] == "completed"
    lu, it = runs["lu"], runs[linear]
    assert [r["dt"] for r in it] == [r["dt"] for r in lu]
    assert [r["newton_its"] for r in it] == [r["newton_its"] for r in lu]
    assert float(lu[-1]["energy_helfrich"]) < 0.9 * float(lu[0]["energy_helfrich"])  # it moved
    for a, b in zip(lu, it):
        assert float(b["energy_helfrich"]) == pytest.approx(float(a["energy_helfrich"]), rel=1e-8)
        assert float(b["area"]) == pytest.approx(float(a["area"]), rel=1e-8)
    if constraint == "none":  # bordered: linear_its counts the outer (exact) solves only
        newton = sum(int(r["newton_its"]) for r in it)
        assert newton < sum(int(r["linear_its"]) for r in it) <= MAX_ITS * newton


def krylov_iterations(scene_file, h, linear, dts):
    """GMRES iterations and relative residual of the Newton system at the initial state, per dt."""
    p = scenes.load(str(scene_file), [f"mesh.h={h}", f"solver.linear={linear}"])
    p = dataclasses.replace(p, solver=dataclasses.replace(p.solver, petsc=scenes.Table({"ksp_max_it": 150})))
    sim = Simulation.from_scene(p, MPI.COMM_WORLD)
    sim.compute_initial_state()
    problem, ksp = sim.problem, sim.initial_solver.snes.getKSP()
    problem.reuse = None  # J assembled by hand below: always afresh
    out = {}
    for dt in dts:
        sim.model.set_time_step(dt)
        problem.F(None, problem.x, problem.b)
        problem.J(None, problem.x, problem.A, problem.A)
        ksp.setOperators(problem.A)
        x, r = problem.b.duplicate(), problem.b.duplicate()
        ksp.solve(problem.b, x)
        problem.A.mult(x, r)
        r.axpy(-1.0, problem.b)
        out[dt] = (ksp.getIterationNumber(), r.norm() / problem.b.norm())
    pc, prefix = sim.initial_solver.block_pc, sim.initial_solver.options.prefix
    # the inner solvers read their options under the solver's own prefix
    assert all(k.getOptionsPrefix() == prefix + "blockpc_" for _, k in pc.factors)
    if linear == "gmres-fprime":
        assert pc.g_ksp.getOptionsPrefix() == prefix + "blockpc_g_"
        assert pc.g_ksp.getPC().getFactorSolverType() == "mumps"
    if linear == "gmres-amg":  # no factorisation anywhere: inner GMRES over AMG V-cycles
        assert pc.g_ksp.getOptionsPrefix() == prefix + "blockpc_g_"
        assert (pc.g_ksp.getType(), pc.g_ksp.getPC().getType()) == ("gmres", "python")
        assert pc.l_ksp.getOptionsPrefix() == prefix + "blockpc_l_"
        assert pc.l_ksp.getPC().getType() == "hypre"
    return out


@pytest.mark.parametrize("linear,h", [("gmres-fprime", 1.0), ("gmres-fprime", 0.5),
                                     ("gmres-amg", 1.0), ("gmres-amg", 0.5)])
def test_fprime_iterations_bounded_in_dt(tmp_path, linear, h):
    scene = tmp_path / "tube.toml"
    scene.write_text(TUBE)
    for dt, (its, rel) in krylov_iterations(scene, h, linear, [1.0, 1e2, 1e4, 1e5]).items():
        assert its <= MAX_ITS and rel <= 1e-8, (h, dt, its, rel)


def test_frozen_model_does_not_converge_where_fprime_does(tmp_path):
    """The bound above is not loose: the frozen-f' model takes 91 here (fprime: 16)."""
    scene = tmp_path / "tube.toml"
    scene.write_text(TUBE)
    (its, _), = krylov_iterations(scene, 1.0, "gmres-block", [1e5]).values()
    assert its > 2 * MAX_ITS
