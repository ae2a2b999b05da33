"""The local area constraint (model.area_constraint = "local"), measured: dt-convergence of phi and
sigma at fixed dt, the local part of sigma as dt -> 0, a prepared patch (reference density raised
at one place, lowered at another) driven back locally, and a reservoir tube that pearls, run
with each constraint.  Writes CSV, PNG beside this file.  In-process, serial:

    ./run.sh exec python results/local-constraint/study.py [convergence|patch|pearling|plot|all]
"""
import csv
import dataclasses
import math
import pathlib
import sys
import time

import numpy as np
import ufl
from dolfinx import fem
from mpi4py import MPI

from dolfinx_pearl import compat, scenes
from dolfinx_pearl.simulation import Simulation

HERE = pathlib.Path(__file__).resolve().parent


def tube_scene(constraint="local", t_end=400.0, dt=10.0, relax=5.0, perturbation=0.1, **model):
    """A closed capped tube r0 = 5, 40 long, C0 lambda = 0.68, h = eps = 1, radius perturbed by
    10 % in three random modes (it moves from t = 0); fixed dt."""
    data = {"geometry": dict(shape="tube", radius=5.0, length=40.0, domain_length=50.0,
                             domain_radius=12.0, fine_radius=8.0),
            "mesh": dict(h=1.0, h_far=2.0),
            "model": dict(dict(eps=1.0, c0="0.68/lambda", area_constraint=constraint), **model),
            "initial": dict(perturbation=perturbation, modes=3, seed=5, relax=relax),
            "time": dict(t_end=t_end, dt=dt, adaptive="fixed", dt_min=1e-6, dt_max=1e6),
            "output": dict(progress=False)}
    return scenes.resolve(data)


class Probe:
    """Functionals of the local constraint on a model: b = level-set area density, a_ref, sigma."""

    def __init__(self, model):
        self.m = model
        fields = ufl.split(model.u)
        phi = fields[0]
        r_cell = fem.Function(compat.cellwise_constant_space(model.mesh))
        r_cell.interpolate(lambda x: x[1])
        self.w = 2 * math.pi * r_cell
        self.b = model.level_set_area_density(phi)
        self.sigma = fields[3] if model.constraint == "local" else None
        self.a_ref = fields[4] if model.constraint == "local" else None
        self.forms = {}

    def integral(self, key, expr):
        """The integral of expr with the vertex rule and cell-centroid 2 pi r of the model's lumped terms
        (the rule of the sigma and a_ref rows)."""
        if key not in self.forms:
            self.forms[key] = fem.form(expr * self.w * ufl.dx(metadata={
                "quadrature_rule": "vertex", "quadrature_degree": 1}))
        return self.m.assemble(self.forms[key])

    def sigma_parts(self):
        """(membrane mean of sigma, RMS of sigma - mean), both weighted by b."""
        B = self.integral("b", self.b)
        mean = self.integral("sb", self.sigma * self.b) / B
        sq = self.integral("ssb", self.sigma ** 2 * self.b) / B
        return mean, math.sqrt(max(sq - mean ** 2, 0.0))

    def region_residual(self, key, z_lo, z_hi):
        """\\int (b - a_ref) over z_lo < z < z_hi: the area minus its reference there."""
        z = ufl.SpatialCoordinate(self.m.mesh)[0]
        inside = ufl.conditional(ufl.And(ufl.gt(z, z_lo), ufl.lt(z, z_hi)), 1.0, 0.0)
        return (self.integral(key + "b", inside * self.b), self.integral(key + "r", inside * self.a_ref))


def start(scene):
    sim = Simulation.from_scene(scene, MPI.COMM_SELF)
    sim.compute_initial_state()
    sim.relax(log=lambda msg: None)
    return sim


def restart_from(sim, state, **time_params):
    """A stepper from the stored relaxed state (every time level), with [time] changed."""
    m = sim.model
    for f in [m.u, m.u_n] + m.u_old:
        f.x.array[:] = state
    return sim.start_stepping(m.assemble(m.area_form), dataclasses.replace(sim.scene.time, **time_params))


def convergence(dts=(5.0, 10.0, 20.0, 40.0), t_end=400.0, relax=5.0, beta=1e-3, penalty=0.0):
    """phi and sigma at t_end for each fixed dt, from one relaxed state; successive-difference
    ratios."""
    sim = start(tube_scene(t_end=t_end, dt=dts[0], relax=relax, local_rate=beta, local_penalty=penalty))
    m = sim.model
    u0 = m.u.x.array.copy()
    probe = Probe(m)
    finals, rows = {}, []
    for dt in dts:
        stepper = restart_from(sim, u0, dt=dt)
        t0 = time.perf_counter()
        stepper.run(lambda info: None)
        assert stepper.rejected == 0 and abs(stepper.t - t_end) < 1e-9
        mean, local = probe.sigma_parts()
        finals[dt] = {name: m.field(name).copy() for name in ("phi", "sigma")}
        rows.append(dict(dt=dt, relax=relax, beta=beta, penalty=penalty, steps=stepper.step,
                         wall_s=time.perf_counter() - t0, sigma_mean=mean, sigma_local_rms=local,
                         sigma_max=float(np.max(np.abs(finals[dt]["sigma"]))),
                         phi_change_max=float(np.max(np.abs(m.u.x.array - u0)[m.sub_maps[0][1]])),
                         energy=m.helfrich_energy()))
        print(rows[-1], flush=True)
    for i in range(len(dts) - 2):
        d1, d2, d3 = dts[i], dts[i + 1], dts[i + 2]
        for name in ("phi", "sigma"):
            fine = np.max(np.abs(finals[d2][name] - finals[d1][name]))
            coarse = np.max(np.abs(finals[d3][name] - finals[d2][name]))
            rows[i + 2][f"{name}_ratio"] = coarse / fine
    return rows


REGIONS = {"compressed": (4.0, 16.0), "stretched": (22.0, 34.0)}


def patch(t_end=3000.0, dt=30.0, amplitude=0.05, beta=1e-3, penalty=0.0):
    """The reference raised by +amplitude around z = 10 (compressed: more lipid than area) and
    lowered around z = 28 (stretched), total unchanged; the residual of each region over time,
    and (``*_prepared``) minus the same in the run without the patch (the tube's own motion)."""
    sim = start(tube_scene(t_end=t_end, dt=dt, relax=100.0, perturbation=0.0, local_rate=beta,
                           local_penalty=penalty))
    m = sim.model
    u0 = m.u.x.array.copy()
    dofs = m.sub_maps[4][1]
    z = m.sub_maps[4][0].tabulate_dof_coordinates()[:, 0]
    bump = lambda zc: np.exp(-((z - zc) / 4.0) ** 2)  # noqa: E731
    ref = u0[dofs]
    up, down = bump(10.0) * ref, bump(28.0) * ref
    scale = up.sum() / down.sum()  # nodal sums: the lumped totals on this near-uniform band
    prepared = u0.copy()
    prepared[dofs] = ref + amplitude * (up - scale * down)
    probe = Probe(m)
    runs = []
    for state in (prepared, u0):
        rows = []

        def record(info):
            row = dict(t=info["t"])
            for name, (lo, hi) in REGIONS.items():
                b, a_ref = probe.region_residual(name, lo, hi)
                row[f"{name}_residual"] = b - a_ref
                row[f"{name}_area"] = b
            mean, local = probe.sigma_parts()
            row.update(sigma_mean=mean, sigma_local_rms=local)
            rows.append(row)

        stepper = restart_from(sim, state)
        record(dict(t=0.0))
        stepper.run(record)
        runs.append(rows)
    for row, base in zip(*runs):
        for name in REGIONS:
            row[f"{name}_prepared"] = row[f"{name}_residual"] - base[f"{name}_residual"]
    return runs[0]


def pearling(out=pathlib.Path("/tmp/local-constraint-runs")):
    """tiny-tube.toml (a reservoir tube that pearls) with each area constraint, through the CLI;
    the run folders (HDF5) stay outside the repository."""
    import json
    import subprocess
    rows = []
    for kind in ("none", "global", "local"):
        run_dir = out / kind
        subprocess.run([sys.executable, "-m", "dolfinx_pearl", "run", str(HERE / "tiny-tube.toml"),
                        "--set", f"model.area_constraint={kind}", "--out", str(run_dir), "--overwrite"],
                       check=True, capture_output=True)
        s = json.loads((run_dir / "summary.json").read_text())
        units = s["paper_units"]
        rows.append(dict(constraint=kind, status=s["status"], steps=s["steps"], t=s["t"],
                         energy_initial=s["energy_helfrich_initial"], energy=s["energy_helfrich"],
                         area_drift=s["area_drift"], n_pearls=len(s.get("pearls") or []),
                         min_neck=s.get("min_neck_radius"),
                         c0_lambda_initial=units["c0_lambda_initial"],
                         c0_lambda_final=units["c0_lambda_final"], wall_s=s["wall_s"]))
        print(rows[-1], flush=True)
    return rows


def write_csv(name, rows):
    keys = list(dict.fromkeys(k for r in rows for k in r))
    with open(HERE / name, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)


def plot():
    """local-constraint.png from the two CSVs: the prepared residual of each place against t, and
    the successive differences of the dt study."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    read = lambda name: list(csv.DictReader(open(HERE / name)))  # noqa: E731
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4))
    rows = read("patch.csv")
    t = [float(r["t"]) for r in rows]
    for k, name in enumerate(("compressed", "stretched")):
        a1.plot(t, [float(r[f"{name}_prepared"]) for r in rows], color=f"C{k}", label=f"{name} place")
    penalised = read("patch_penalty.csv")
    for k, name in enumerate(("compressed", "stretched")):
        a1.plot([float(r["t"]) for r in penalised], [float(r[f"{name}_prepared"]) for r in penalised],
                "--", color=f"C{k}", label=f"{name}, penalty c = 1")
    a1.axhline(0, color="0.6", lw=0.5)
    a1.set_xlabel("t")
    a1.set_ylabel("prepared residual  \\int (b - a_ref)")
    a1.set_title("patch driven back (beta = 1e-3)")
    a1.legend()
    rows = read("dt_convergence.csv")
    sel = [r for r in rows if r.get("phi_ratio")]
    for r in sel:
        filled = float(r["penalty"]) == 0.0
        a2.plot(float(r["beta"]), float(r["phi_ratio"]), "o", color="C0", mfc="C0" if filled else "none")
        a2.plot(float(r["beta"]), float(r["sigma_ratio"]), "s", color="C1", mfc="C1" if filled else "none")
    a2.axhspan(1.7, 2.3, color="0.9")
    a2.set_xscale("log")
    a2.set_xlabel("beta (model.local_rate)")
    a2.set_ylabel("successive-difference ratio, dt = 10, 20, 40")
    a2.legend(["phi", "sigma"], title="open: penalty c = 1")
    a2.set_title("first order needs dt << multiplier period")
    fig.tight_layout()
    fig.savefig(HERE / "local-constraint.png", dpi=110)


if __name__ == "__main__":
    what = sys.argv[1] if len(sys.argv) > 1 else "all"
    if what in ("convergence", "all"):
        # beta = 1e-3, the default: the multiplier's oscillation (period ~600) resolved at dt <= 40;
        # 1e-2 and 1 for contrast (periods ~200 and ~20: not resolved, no first order)
        # and beta = 1e-3 with the augmented-Lagrangian penalty c = 1 (model.local_penalty)
        write_csv("dt_convergence.csv", [row for beta, c in ((1e-3, 0.0), (1e-2, 0.0), (1.0, 0.0), (1e-3, 1.0))
                                         for row in convergence((10.0, 20.0, 40.0), 400.0, 100.0, beta, c)])
    if what in ("patch", "all"):
        # the same tube without the prepared residual: its own motion, subtracted below
        write_csv("patch.csv", patch())
        write_csv("patch_penalty.csv", patch(penalty=1.0))
    if what in ("pearling", "all"):
        write_csv("pearling.csv", pearling())
    if what in ("plot", "all"):
        plot()
