"""Thermal noise with a sparse dynamic polymer density (issue 14 section 2, docs/model.md: the
count cut-off of rho's noise).

    .venv/bin/python results/noise/sparse_density.py [--dry-run]      (about 25 min serial + 2 ranks)

1. In process, on the suite's tiny tube (r0 = 5, h = eps) with tip-application's polymer keys
   (rho0 = 0.01, kT_rho = 0.05), kT = 1e-3, fixed dt: the band-only criterion of the first version
   (NOISE_COUNT_VARIANCE = inf) against the count cut-off, source off and on.  For a failed step
   the Newton iterate's lowest psi node: its b / peak, weighted measure m, rho_n there and the
   linearised entropy's relative count variance at rho_n.
2. Through the CLI, the count cut-off: the tiny tube with the tip source at kT = 1e-3 and 1e-2 to
   t = 600, and tip-application at h = eps under mpirun -n 2 at kT = 1e-3 (40 steps).
3. In process, the flat line of tests/test_noise.py (rho0 = 0.5, kT = 2.5e-5): the rho modes'
   variance over the linearised-entropy prediction on the noisy nodes with the cut-off at 0.02
   (the band's outer rows cut) and at 0.1 (none cut), and the share of the conductance
   sum_c K_c on the cut cells.
Writes sparse_density.csv (parts 1, 2) and sparse_flat.csv (part 3).
"""
import math
import pathlib

import numpy as np

from dolfinx_pearl import study

HERE = pathlib.Path(__file__).parent
RUNS = HERE / "runs" / "sparse"
TINY = ["geometry.radius=5.0", "geometry.length=50.0", "geometry.domain_length=60.0",
        "geometry.domain_radius=14.0", "geometry.fine_radius=9.0", "mesh.h=1.0", "mesh.h_far=2.0",
        "time.adaptive=fixed", "output.fields=['phi', 'rho']", "output.every=50"]
IN_PROCESS = [  # (name, bound, source, dt, t_end)
    ("band-only, source off", math.inf, "none", 2.0, 40.0),
    ("count cut-off, source off", None, "none", 2.0, 40.0),
    ("band-only, tip source", math.inf, "tip", 4.0, 40.0),
    ("count cut-off, tip source", None, "tip", 4.0, 40.0)]


def in_process_case(name, bound, source, dt, t_end, kT=1e-3):
    import ufl
    from mpi4py import MPI
    from dolfinx import fem
    from dolfinx_pearl import density as D, scenes, simulation, stepper as S
    saved = D.NOISE_COUNT_VARIANCE
    if bound is not None:
        D.NOISE_COUNT_VARIANCE = bound
    try:
        scene = scenes.load("tip-application", TINY + [f"model.density_source={source}", f"model.kT={kT}",
                                                       f"time.dt={dt}", f"time.t_end={t_end}"])
        sim = simulation.Simulation.from_scene(scene, MPI.COMM_SELF)
        m = sim.model
        sim.compute_initial_state()
        sim.relax(log=lambda s: None)
        V, phi_dofs = m.sub_maps[0]
        psi_dofs = m.sub_maps[m.field_index("psi")][1]
        mass = m._assemble_with_ghosts(fem.form(m._lumped(ufl.TestFunction(V))))
        xz = V.tabulate_dof_coordinates()
        st = sim.start_stepping(m.assemble(m.area_form))
        worst = {}
        solve = st.solver.solve

        def watched():
            out = solve()
            if not out[0]:  # the failed iterate's lowest psi, with the node's state at u_n
                psi = m.u.x.array[psi_dofs]
                i = int(np.argmin(psi))
                phi_n = m.u_n.x.array[phi_dofs][i]
                rho_n = float(D.logistic(m.u_n.x.array[psi_dofs][i]))
                b = (1 - phi_n ** 2) ** 2 + D.FLOOR
                rv = kT / scene.model.density_entropy * (1 - rho_n) / (rho_n * mass[i] * b * float(m.density.peak.value))
                worst.update(psi_min=psi[i], z=xz[i, 0], r=xz[i, 1], b_over_peak=b, m=mass[i],
                             rho_n=rho_n, count_variance_n=rv)
            return out
        st.solver.solve = watched
        status = "completed"
        try:
            st.run(lambda info: None)
        except S.StepFailed as e:
            status = f"failed: {e}"
        share = m.density.noise_coverage()
        return dict(case=name, kT=kT, source=source, dt=dt, status=status.split(" (")[0], t=st.t,
                    steps=st.step, rejected=st.rejected, share_N=share[0], share_b=share[1],
                    **{f"last_failure_{k}": v for k, v in worst.items()})
    finally:
        D.NOISE_COUNT_VARIANCE = saved


def cli_runs():
    runs = [study.Run(f"tiny-tip-kT{kT:g}", "tip-application",
                      TINY + [f"model.kT={kT}", "model.density_source=tip", "time.dt=4.0", "time.t_end=600.0"],
                      RUNS / f"tiny-tip-kT{kT:g}") for kT in (1e-3, 1e-2)]
    runs.append(study.Run("tip-application-h1-2ranks", "tip-application",
                          ["mesh.h=1.0", "model.kT=1e-3", "time.t_end=2000.0", "time.max_steps=40",
                           "output.every=10"], RUNS / "tip-application-h1", ranks=2))
    rows = []
    for run in study.run_all(runs, ok=(0, 1)):
        s = run.summary
        hist = study.read_history(run.run.out)
        rows.append(dict(case=run.run.name, kT=s["parameters"]["model"]["kT"], source="tip", ranks=s["ranks"],
                         dt=s["adaptive"] if s["adaptive"] != "fixed" else 4.0, status=s["status"], t=s["t"], steps=s["steps"],
                         rejected=s["rejected_steps"], share_N=float(hist[-1]["density_noise_share"]),
                         share_b=float(hist[-1]["density_noise_area"]), density_drift=s["density_drift"]))
    return rows


def flat_case(bound, rho0=0.5, kT=2.5e-5, steps=2000):
    """tests/test_noise.py's flat line; the modes summed over the noisy nodes."""
    import ufl
    from mpi4py import MPI
    from dolfinx import fem
    from dolfinx_pearl import compat, density as D, fluctuations as fl, scenes, simulation
    saved, D.NOISE_COUNT_VARIANCE = D.NOISE_COUNT_VARIANCE, bound
    try:
        length = 10.0
        over = fl.flat_scene_overrides(length, 10.0, kT, h=1.0, t_end=float(steps), dt=1.0) + [
            "model.density=dynamic", f"model.density_value={rho0}", "model.density_entropy=0.05",
            "model.density_diffusion=1.0", "model.c0_polymer=0.0", "initial.relax=0.0"]
        sim = simulation.Simulation.from_scene(scenes.load("tip-pearling", over), MPI.COMM_SELF)
        m = sim.model
        m.mobility.value, m.noise.mobility = 0.0, 0.0
        sim.compute_initial_state()
        V = m.sub_maps[0][0]
        noisy = m.density.noise_nodes()
        cells = compat.cell_dofs(V)
        K = np.maximum(m._assemble_with_ghosts(m.noise._conductance)[m.noise._dof], 0.0)
        acting = np.all(noisy[cells[:len(K)]], axis=1)
        indicator = fem.Function(V)
        indicator.x.array[:] = noisy
        x, b, rho = ufl.SpatialCoordinate(m.mesh), m.density.b, m.density.rho
        cosines = [ufl.cos(n * math.pi / length * x[0]) for n in (1, 2, 3, 4)]
        amplitude = [fem.form(m._lumped(indicator * b * (rho - rho0) * c)) for c in cosines]
        lumped = lambda e: m.assemble(fem.form(m._lumped(e)))
        s0 = lumped(indicator * b)
        spread = np.array([lumped(indicator * b * c * c) - lumped(indicator * b * c) ** 2 / s0 for c in cosines])
        series = []
        sim.start_stepping(m.assemble(m.area_form)).run(
            lambda info: series.append([m.assemble(f) for f in amplitude]))
        a = np.array(series)[100:]
        r = fl.lag1_correlation(a)
        ratio = np.mean(a ** 2, axis=0) / (kT / 0.05 * rho0 * (1 - rho0) * spread * fl.backward_euler_factor(r))
        error = np.sqrt(2 * (1 + r ** 2) / (len(a) * (1 - r ** 2)))
        return dict(bound=bound, rho0=rho0, kT=kT, noisy_nodes=int(noisy.sum()),
                    conductance_share_cut=float(K[~acting].sum() / K.sum()),
                    **{f"ratio_n{n}": ratio[n - 1] for n in (1, 2, 3, 4)},
                    **{f"stat_error_n{n}": error[n - 1] for n in (1, 2, 3, 4)}, ratio_mean=float(ratio.mean()))
    finally:
        D.NOISE_COUNT_VARIANCE = saved


def main():
    study.arguments()
    rows = cli_runs()  # first: --dry-run lists them and stops
    rows = [in_process_case(*case) for case in IN_PROCESS] + rows
    columns = list(dict.fromkeys(k for r in rows for k in r))
    study.write_csv(HERE / "sparse_density.csv", [{k: r.get(k, "") for k in columns} for r in rows], columns)
    study.write_csv(HERE / "sparse_flat.csv", [flat_case(bound) for bound in (0.02, 0.1)])


if __name__ == "__main__":
    main()
