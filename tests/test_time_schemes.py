"""Time schemes on a tiny problem (in-process, seconds): observed order of backward Euler and
BDF2 against a fine-dt reference, energy decay at large dt, the local error estimate, and
the stepper's state_dict round trip."""
import dataclasses

import numpy as np
import pytest
from mpi4py import MPI

from dolfinx_pearl import scenes, timeint
from dolfinx_pearl.simulation import Simulation

T_END = 50.0  # the perturbed tube relaxes: phi changes by ~0.4 over [0, T_END]


def tiny_tube(scheme, adaptive="fixed", solver=None, **time):
    """An open tube segment with a two-mode radius perturbation on a structured mesh (~900 dofs)."""
    data = {"geometry": dict(shape="tube", radius=3.0, length=12.0, cap=False, domain_length=12.0,
                             domain_radius=7.0),
            "mesh": dict(h=1.0, h_far=1.0, structured=True), "model": dict(eps=1.0, c0=0.0),
            "initial": dict(perturbation=0.15, modes=2, seed=3),
            "time": dict(dict(t_end=T_END, dt=1.0, dt_min=1e-9, dt_max=1e6), scheme=scheme,
                         adaptive=adaptive, **time),
            "solver": solver or {}, "output": dict(progress=False)}
    sim = Simulation.from_scene(scenes.resolve(data), MPI.COMM_SELF)
    sim.compute_initial_state()
    return sim


def run_to_end(sim, u0, **time):
    model = sim.model
    for f in [model.u, model.u_n] + model.u_old:
        f.x.array[:] = u0
    stepper = sim.start_stepping(None, dataclasses.replace(sim.scene.time, **time))
    energies = [model.helfrich_energy()]
    stepper.run(lambda info: energies.append(model.helfrich_energy()))
    return stepper, np.array(energies)


@pytest.fixture(scope="module")
def final_phi():
    """phi(T_END) for each scheme at dt = T/8, T/16, T/32, and a BDF2 reference at T/512."""
    out = {}
    for scheme in ("be", "bdf2"):
        sim = tiny_tube(scheme)
        model = sim.model
        u0 = model.u.x.array.copy()
        dofs = model.sub_maps[0][1]
        for n in (8, 16, 32) + ((512,) if scheme == "bdf2" else ()):
            stepper, _ = run_to_end(sim, u0, dt=T_END / n)
            assert stepper.step == n and stepper.rejected == 0
            out[scheme, n] = model.u.x.array[dofs].copy()
    return out


@pytest.mark.parametrize("scheme, order", [("be", 1), ("bdf2", 2)])
def test_observed_order(final_phi, scheme, order):
    ref = final_phi["bdf2", 512]
    ns = np.array([8, 16, 32])
    errors = np.array([np.max(np.abs(final_phi[scheme, n] - ref)) for n in ns])
    slope = np.polyfit(np.log(T_END / ns), np.log(errors), 1)[0]  # error ~ dt^slope
    assert abs(slope - order) < 0.2, (scheme, errors, slope)


@pytest.mark.parametrize("scheme", ["be", "bdf2"])
def test_energy_never_increases_at_large_dt(scheme):
    # dt = 100: ten steps cover the whole relaxation (E falls by 37 %); the largest dt whose
    # Newton solve still converges from the initial state in one go on this problem
    sim = tiny_tube(scheme, t_end=1000.0, energy_guard=False)  # the scheme's own
    stepper, e = run_to_end(sim, sim.model.u.x.array.copy(), dt=100.0)
    assert stepper.step == 10 and stepper.rejected == 0
    assert np.all(np.diff(e) <= 1e-10 * e[0]), np.diff(e) / e[0]
    assert e[-1] < 0.7 * e[0]


@pytest.mark.parametrize("scheme", ["be", "bdf2"])
def test_error_control_meets_tolerance_and_saves_steps(scheme):
    sim = tiny_tube(scheme, adaptive="error", tol=1e-3, energy_guard=False)
    model = sim.model
    u0 = model.u.x.array.copy()
    stepper, e = run_to_end(sim, u0)
    assert stepper.t == pytest.approx(T_END) and stepper.error_total > 0
    assert np.all(np.diff(e) <= 1e-10 * e[0])  # dt grows with ratios up to 2: still monotone
    # the estimate is honest: the final error vs a fine reference is of the order of the
    # accumulated estimate (not orders of magnitude above it)
    dofs = model.sub_maps[0][1]
    phi = model.u.x.array[dofs].copy()
    run_to_end(sim, u0, adaptive="fixed", dt=T_END / 512)
    err = np.max(np.abs(phi - model.u.x.array[dofs]))
    assert err < 3 * stepper.error_total, (err, stepper.error_total)
    assert stepper.step < 50  # fewer steps than fixed dt = 1 would need


def test_dt_levels_keep_few_distinct_steps_and_reuse_the_factor():
    # time.dt_levels = 2: every dt after the first is dt_max / 2^k (the last one may be clipped
    # to t_end), so with jacobian_reuse = dt one factor serves the steps of a level
    sim = tiny_tube("be", adaptive="error", tol=1e-3, dt=0.25, dt_max=64.0, dt_levels=2.0,
                    energy_guard=False, solver=dict(jacobian_reuse="dt"))
    steps = []
    stepper = sim.start_stepping(None)
    stepper.run(steps.append)
    dts = [s["dt"] for s in steps[1:-1]]
    levels = np.log2(np.array(dts) / 64.0)
    assert np.allclose(levels, np.round(levels), atol=1e-9), dts
    assert max(dts) >= 4.0 and stepper.t == pytest.approx(T_END)
    assert len(steps) < 60  # as few as the continuous controller's 47, within a level's slack
    assert max(s["error_estimate"] for s in steps if s["error_estimate"] != "") <= 1e-3
    assert stepper.solver.reuse.assemblies < len(steps) / 2  # factors kept across steps


def test_factor_reuse_is_exact_newton_with_fewer_factorisations():
    # jacobian_reuse = factor: J assembled at every iteration, solved by GMRES with an older
    # J's LU.  Newton itself is unchanged, so the steps, Newton counts and energies are those of
    # full Newton (to the Krylov tolerance), with fewer factorisations than Newton iterations
    runs = {}
    for mode in ("never", "factor"):
        sim = tiny_tube("be", adaptive="newton", dt=0.5, dt_max=64.0, solver=dict(jacobian_reuse=mode))
        steps = []
        stepper = sim.start_stepping(None)
        stepper.run(lambda info: steps.append((info["newton_its"], sim.model.helfrich_energy())))
        runs[mode] = stepper, np.array(steps)
    (full, s_full), (lag, s_lag) = runs["never"], runs["factor"]
    assert len(s_lag) == len(s_full) > 5 and np.array_equal(s_lag[:, 0], s_full[:, 0])
    assert np.max(np.abs(s_lag[:, 1] - s_full[:, 1]) / np.abs(s_full[:, 1])) < 1e-8
    newton_its = s_full[:, 0].sum()
    assert full.solver.reuse.assemblies >= newton_its  # full Newton: one LU per iteration
    assert lag.solver.reuse.assemblies < newton_its / 2
    assert lag.solver.snes.getKSP().getType() == "gmres"


def test_bdf2_coefficients_and_milne_constants():
    # constant steps: the textbook values
    assert timeint.bdf_coefficients("bdf2", 1.0, 1.0) == pytest.approx((1.5, -2.0, 0.5))
    assert timeint.bdf_coefficients("bdf2", 1.0, None) == (1.0, -1.0, 0.0)  # first step: BE
    assert timeint.milne_constant("be", (1.0, 1.0)) == pytest.approx(1 / 3)
    assert timeint.milne_constant("bdf2", (1.0, 1.0, 1.0)) == pytest.approx(2 / 11)
    # the predictor extrapolates polynomials of its degree exactly, on uneven steps
    dts = (0.7, 1.3, 0.4)
    nodes = -np.cumsum(dts)
    w = timeint.predictor_weights(dts)
    assert sum(wk * (3 - 2 * t + 5 * t * t) for wk, t in zip(w, nodes)) == pytest.approx(3.0)
    # and BDF2 differentiates quadratics exactly: sum a_k y(t_k) = dt y'(t_{n+1})
    a = timeint.bdf_coefficients("bdf2", 0.7, 1.3)
    t = np.array([0.0, -0.7, -2.0])
    assert sum(ak * (1 + t_ + t_ ** 2) for ak, t_ in zip(a, t)) == pytest.approx(0.7 * 1.0)


def test_state_dict_round_trip():
    sim = tiny_tube("bdf2", adaptive="error", t_end=5.0)
    stepper, _ = run_to_end(sim, sim.model.u.x.array.copy())
    state = stepper.state_dict()
    assert set(sim.model.state_functions()) == {"u", "u_n", "u_nm1", "u_nm2"}
    again = sim.start_stepping(None)
    again.load_state_dict(state)
    assert again.state_dict() == state and again.t == pytest.approx(5.0)
    assert set(tiny_tube("be", t_end=0.0).model.state_functions()) == {"u", "u_n"}  # BE keeps no older state


def test_every_run_reports_its_error_indicators(sphere_scene, tmp_path):
    from conftest import cli, history, summary
    out = tmp_path / "o"
    cli("run", sphere_scene, "--out", out, "--set", "time.scheme=bdf2", "--set", "time.adaptive=error",
        "--set", "solver.jacobian_reuse=dt")
    s, rows = summary(out), history(out)
    for key in ("area_drift", "volume_drift", "final_snes_residual", "newton_its_per_step",
                "jacobian_assemblies", "error_estimate_total", "rejected_error_steps", "timing"):
        assert key in s, key
    estimates = [float(r["error_estimate"]) for r in rows if r["error_estimate"] != ""]
    assert estimates and max(estimates) <= s["tol"]
    assert s["error_estimate_total"] == pytest.approx(sum(estimates), rel=1e-6)
    assert s["final_snes_residual"] == pytest.approx(float(rows[-1]["snes_fnorm"]))
    assert sum(int(r["jacobian_builds"]) for r in rows[1:]) <= s["jacobian_assemblies"]
    assert s["timing"]["calls"]["lu_numeric"] == s["jacobian_assemblies"]  # one LU per build
    # BE with dt from Newton counts has no estimate to report
    cli("run", sphere_scene, "--out", tmp_path / "be", "--set", "time.scheme=be",
        "--set", "time.adaptive=newton")
    assert "error_estimate_total" not in summary(tmp_path / "be")
    assert all(r["error_estimate"] == "" for r in history(tmp_path / "be"))


def test_profile_relaxation_takes_be_steps_whatever_the_scheme():
    # simulation.relax_profile runs a BE stepper on the scene's model; on a BDF2 model it took BDF2
    # steps after the first (the model's scheme set the coefficients), so a BDF2 run started
    # from another state than a BE run (here 8e-3 apart in max|u|; E 10.999 against 11.012)
    relaxed = {}
    for scheme in ("be", "bdf2"):
        sim = tiny_tube(scheme)
        sim.relax(log=lambda message: None)
        relaxed[scheme] = sim.model.u.x.array.copy()
    # equal up to Newton's tolerance (the BDF2 model keeps u_{n-1}, so BE gets a predictor)
    assert np.max(np.abs(relaxed["bdf2"] - relaxed["be"])) < 1e-8
