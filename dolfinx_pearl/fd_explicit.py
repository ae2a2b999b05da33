r"""The paper's scheme as a reference solver: explicit Euler, second-order finite differences.

Same equation, signs and parameters as the FEM model (model.py), on a uniform axisymmetric
(z, r) lattice of spacing h; numpy only: the initial phi and the energy units are the FEM's own
(shapes.initial_phi, shapes.helfrich_scale), and nothing here loads dolfinx:

    Phi = f(phi) - eps^2 L phi,              f = (phi^2 - 1)(phi - eps C0),  C0 = C0_H / sqrt 2
    mu  = 2 f'(phi) Phi - 2 eps^2 L Phi,     f' = 3 phi^2 - 1 - 2 eps C0 phi
    phi^{n+1} = phi^n + dt M L mu^n          (explicit Euler)

with L the axisymmetric Laplacian (1/r) d_r (r d_r) + d_zz in flux form.  mu is the exact
gradient of the discrete energy F_h = sum_c m_c Phi_c^2 (m_c = 2 pi r_c h^2, the cell's
volume), divided by m_c: the lattice analogue of the FEM's ufl.derivative of the saddle
functional (the FEM's lumped P1 system on a structured mesh is the same 5-point operator on a
vertex-centred lattice).  The Helfrich energy, area and volume are reported exactly as the FEM
reports them: helfrich_scale(eps) * F_h, 3/(2 sqrt 2) eps |grad phi|^2 integrated with 2 pi r,
and sum m (1 - phi)/2.

Node placement: cell-centred, z_i = z0 + (i + 1/2) h, r_j = (j + 1/2) h.  No node lies on the
axis, where the 1/r of the axisymmetric Laplacian is singular: the axis is the face r = 0,
whose area 2 pi r vanishes, so its flux is zero by construction (the mirror ghost
u(-r) = u(r) gives the same), every cell has a positive volume, and no special axis stencil
(the L'Hopital limit 4 (u_1 - u_0) / h^2 a vertex-centred lattice needs) enters.  In flux form
(face fluxes weighted by the face radius, the discrete divergence divided by the cell radius)
sum_c m_c L u_c telescopes to the boundary fluxes, so sum(phi * r) changes only through the
base of a reservoir: on a closed domain it is conserved to round-off.

Boundaries, as in the FEM: no flux on the walls and the axis for phi, Phi and mu (mirror
ghosts).  A reservoir base (z = 0) holds phi at the initial tube profile and mu = 0 on the face
(ghosts 2 g - u_0 and -mu_0); Phi keeps its natural (no-flux) condition there, as the FEM's
Phi row does.  An open base holds mu = 0 only (phi keeps its mirror ghost).

Linearised stability (von Neumann about phi = +-1, where Phi = 0): a Fourier mode with
-L -> lambda grows by g = 1 - 2 dt M lambda (a + eps^2 lambda)^2, a = f'(+-1) = 2 -+ 2 eps C0,
so explicit Euler is stable only for  dt <= 1 / (M lambda_max (a + eps^2 lambda_max)^2)
with lambda_max ~ 8 / h^2:  dt_max ~ h^6 / (512 M eps^4) for h << eps, and
dt_max = h^2 / (8 M (a + 8)^2) for eps = h (about 1.2e-3 at eps = h = 1).  ``linear_dt_bound``
evaluates it with the lattice's exact lambda_max.

Usage::

    sim = FDExplicit(p, h=0.5)                 # p from scenes.load(...)
    result = sim.run(t_end=10.0, dt=0.9 * sim.linear_dt_bound())
    result["status"], result["history"]        # "completed" or "blew_up"

    python -m dolfinx_pearl.fd_explicit SCENE --h 1 --t-end 10 [--dt DT | --dt-factor 0.9]
"""
import argparse
import csv
import json
import math
import pathlib
import sys
import time

import numpy as np

from . import analysis, scenes, shapes
from .coordinates import AXISYMMETRIC
from .shapes import SQRT2


class FDExplicit:
    """Explicit Euler finite differences of the FEM model on a cell-centred (z, r) lattice.

    ``p``: a resolved scene (scenes.load); ``h``: lattice spacing (the domain extents must be
    multiples of it); ``bound``: |phi| beyond which a run counts as blown up; ``noise``:
    amplitude of a seeded random perturbation added to the initial phi.  The stability
    measurements use noise = 1e-10: a mirror-symmetric initial state (a sphere centred in its
    box) stays exactly symmetric in floating point, so round-off never seeds the antisymmetric
    modes, among them the fastest-growing one, and the measured limit would be that of the
    symmetric subspace only.
    """

    def __init__(self, p, h, bound=2.0, noise=0.0, seed=0):
        g, m = p.geometry, p.model
        if g.coordinates != "axisymmetric":
            raise ValueError(f"fd_explicit: geometry.coordinates={g.coordinates} is not implemented "
                             "(an axisymmetric lattice only)")
        if m.area_constraint != "none":
            raise ValueError(f"fd_explicit: model.area_constraint={m.area_constraint} is not "
                             "implemented (only 'none')")
        self.p, self.h, self.bound = p, float(h), float(bound)
        self.eps, self.mobility = m.eps, m.mobility
        if g.shape == "tube":
            z0, z1 = 0.0, g.domain_length
        else:
            z0, z1 = -g.domain_length / 2, g.domain_length / 2
        self.nz, self.nr = _cells(z1 - z0, h, "z"), _cells(g.domain_radius, h, "r")
        self.z = z0 + (np.arange(self.nz) + 0.5) * h
        self.r = (np.arange(self.nr) + 0.5) * h
        self.r_face = np.arange(1, self.nr) * h          # interior r-faces r_{j+1/2}
        self.mass = 2 * math.pi * self.r[None, :] * h * h * np.ones((self.nz, 1))
        self.inv_rh2 = 1.0 / (self.r * h * h)             # divergence -> Laplacian
        # reservoir: phi and mu held on the base face; open: mu = 0 held only
        self.reservoir = p.boundary.base == "reservoir"
        self.mu_held = p.boundary.base in ("reservoir", "open")

        # the FEM's units and initial condition (shapes.initial_phi at the cell centres)
        self.energy_scale = shapes.helfrich_scale(self.eps)      # F -> Canham-Helfrich, kappa = 1
        self.area_density = shapes.AREA_DENSITY               # a[phi] = this * eps |grad phi|^2
        Z, R = np.meshgrid(self.z, self.r, indexing="ij")
        self.points = np.stack([Z.ravel(), R.ravel()], axis=1)
        x = np.stack([Z.ravel(), R.ravel(), np.zeros(Z.size)])
        phi0 = shapes.initial_phi(p, AXISYMMETRIC)
        self.phi = phi0(x).reshape(self.nz, self.nr).astype(float)
        if noise > 0:
            self.phi += noise * np.random.default_rng(seed).standard_normal(self.phi.shape)
        # held base profile on the face z = z0 (reservoir)
        self.phi_base = phi0(np.stack([np.full(self.nr, z0), self.r, np.zeros(self.nr)]))
        # spontaneous curvature: constant, or C0^(0) + C0^(1) rho(x) (model.py)
        if m.density == "uniform":
            c0_H = p.derived.c0 + m.c0_polymer * m.density_value
        else:
            rho = shapes.density_function(p, AXISYMMETRIC)(x).reshape(self.nz, self.nr)
            c0_H = p.derived.c0 + m.c0_polymer * rho
        self.eps_C0 = self.eps * np.asarray(c0_H) / SQRT2   # eps times the paper's C0
        self.t, self.step = 0.0, 0
        self._div = np.empty((self.nz, self.nr))

    # -- the lattice operators -------------------------------------------------------------
    def laplacian(self, u, base=None):
        """Axisymmetric 5-point Laplacian in flux form.  base: None (no flux at z = z0) or
        the face value held there (Dirichlet through the ghost 2 g - u_0)."""
        d = self._div
        d[:] = 0.0
        fz = (u[1:] - u[:-1]) * self.r                    # z-face fluxes, weight r_j
        d[:-1] += fz
        d[1:] -= fz
        fr = (u[:, 1:] - u[:, :-1]) * self.r_face         # r-face fluxes, weight r_{j+1/2}
        d[:, :-1] += fr
        d[:, 1:] -= fr
        if base is not None:                              # face z0 at h/2: flux 2 (g - u_0) r
            d[0] += 2.0 * (base - u[0]) * self.r
        return d * self.inv_rh2

    def fields(self, phi=None):
        """(Phi, mu) of phi (default: the current state)."""
        phi = self.phi if phi is None else phi
        e2 = self.eps ** 2
        ec = self.eps_C0
        f = (phi * phi - 1.0) * (phi - ec)
        Phi = f - e2 * self.laplacian(phi, self.phi_base if self.reservoir else None)
        df = 3.0 * phi * phi - 1.0 - 2.0 * ec * phi
        mu = 2.0 * df * Phi - 2.0 * e2 * self.laplacian(Phi)
        return Phi, mu

    def advance(self, dt):
        _, mu = self.fields()
        self.phi += (dt * self.mobility) * self.laplacian(mu, 0.0 if self.mu_held else None)
        self.t += dt
        self.step += 1

    # -- reported functionals (same definitions and units as the FEM run) -------------------
    def energy_helfrich(self):
        Phi, _ = self.fields()
        return self.energy_scale * float(np.sum(self.mass * Phi * Phi))

    def area(self):
        """3/(2 sqrt 2) eps |grad phi|^2 2 pi r: the face differences' Dirichlet sum."""
        u, two_pi = self.phi, 2 * math.pi
        gz = np.sum((u[1:] - u[:-1]) ** 2 * self.r) * two_pi
        gr = np.sum((u[:, 1:] - u[:, :-1]) ** 2 * self.r_face) * two_pi
        if self.reservoir:
            gz += np.sum(2.0 * (self.phi_base - u[0]) ** 2 * self.r) * two_pi
        return self.area_density * self.eps * float(gz + gr)   # (du/h)^2 * h^2 * 2 pi r

    def volume(self):
        return float(np.sum(self.mass * 0.5 * (1.0 - self.phi)))

    def moment(self):
        """sum(phi * r): what the flux form conserves exactly on a closed domain."""
        return float(np.sum(self.phi * self.r))

    def cells(self):
        """Triangles of the lattice (two per square of four centres), indices into points."""
        idx = np.arange(self.nz * self.nr).reshape(self.nz, self.nr)
        a, b = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel()
        c, d = idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
        return np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])

    def profile(self, z_bins=None):
        """Membrane profile r(z) of the phi = 0 contour (analysis.membrane_profile)."""
        return analysis.membrane_profile(self.points, self.phi.ravel(), z_bins=z_bins,
                                         cells=self.cells())

    # -- stability ---------------------------------------------------------------------------
    def lambda_max(self):
        """Largest eigenvalue of -L (z and r parts separate; each a symmetrised tridiagonal)."""
        def top(diag, off):
            return float(np.linalg.eigvalsh(np.diag(diag) + np.diag(off, 1) + np.diag(off, -1))[-1])
        h2 = self.h ** 2
        dz = np.full(self.nz, 2.0) / h2
        dz[-1] = 1.0 / h2
        dz[0] = 3.0 / h2 if self.mu_held else 1.0 / h2   # the held mu face: the larger one
        lz = top(dz, np.full(self.nz - 1, -1.0 / h2))
        # -(1/r_j)[r_{j+1/2}(u_{j+1}-u_j) - r_{j-1/2}(u_j-u_{j-1})]/h^2, similar to a symmetric
        # matrix by sqrt(r_j): off-diagonal -r_{j+1/2} / (h^2 sqrt(r_j r_{j+1}))
        rf = np.r_[0.0, self.r_face, 0.0]
        dr = (rf[:-1] + rf[1:]) / (self.r * h2)
        off = -self.r_face / (h2 * np.sqrt(self.r[:-1] * self.r[1:]))
        return lz + top(dr, off)

    def linear_dt_bound(self, phase=None):
        """dt_max of the linearisation about phi = +-1: 1 / (M lam (a + eps^2 lam)^2), with
        a = f'(phase) = 2 - 2 eps C0 phase; phase None takes the larger a (the strict bound)."""
        lam = self.lambda_max()
        ec = float(np.max(np.abs(self.eps_C0))) if phase is None else float(np.mean(self.eps_C0))
        a = 2.0 + 2.0 * ec if phase is None else 2.0 - 2.0 * ec * phase
        return 1.0 / (self.mobility * lam * (a + self.eps ** 2 * lam) ** 2)

    # -- time loop ----------------------------------------------------------------------------
    def run(self, t_end=None, dt=None, n_steps=None, record_every=None, check_every=10,
            on_record=None):
        """Explicit Euler to t_end (the last step shortened to hit it) or for n_steps steps.

        Returns {"status": "completed" | "blew_up", "message", "steps", "t", "dt", "wall_s",
        "step_s" (wall per step), "history": [rows]}.  Rows (step, t, energy_helfrich, area,
        volume, moment, max_abs_phi, wall_s) are recorded at the start, every ``record_every``
        steps and at the end.  Every ``check_every`` steps the state is checked; a non-finite
        value or |phi| > bound stops the run with status "blew_up" and the last checked good
        state restored (no NaN is ever reported).
        """
        if dt is None or dt <= 0:
            raise ValueError("dt must be > 0")
        if n_steps is None:
            if t_end is None:
                raise ValueError("give t_end or n_steps")
            n_steps = max(0, int(math.ceil((t_end - self.t) / dt * (1 - 1e-12))))
            last_dt = (t_end - self.t) - (n_steps - 1) * dt
        else:
            t_end, last_dt = None, dt
        history = []
        wall0 = time.perf_counter()

        def record():
            row = dict(step=self.step, t=self.t, energy_helfrich=self.energy_helfrich(),
                       area=self.area(), volume=self.volume(), moment=self.moment(),
                       max_abs_phi=float(np.max(np.abs(self.phi))),
                       wall_s=time.perf_counter() - wall0)
            history.append(row)
            if on_record:
                on_record(row)

        record()
        good, good_t, good_step = self.phi.copy(), self.t, self.step
        status, message = "completed", ""
        stepping, k = 0.0, -1
        for k in range(n_steps):
            t0 = time.perf_counter()
            with np.errstate(over="ignore", invalid="ignore"):  # a blow-up is reported below
                self.advance(last_dt if k == n_steps - 1 else dt)
            stepping += time.perf_counter() - t0
            done = k == n_steps - 1
            if done and t_end is not None:
                self.t = t_end  # not the sum of the steps' rounding
            if done or (k + 1) % check_every == 0:
                peak = float(np.max(np.abs(self.phi)))
                if not peak <= self.bound:                 # also catches NaN
                    status = "blew_up"
                    message = (f"blew up between step {good_step} and {self.step} "
                               f"(max|phi| = {peak:.3g} > {self.bound:g}) at dt = {dt:.4g}")
                    self.phi[:], self.t, self.step = good, good_t, good_step
                    break
                good[:], good_t, good_step = self.phi, self.t, self.step
            if record_every and not done and (k + 1) % record_every == 0:
                record()
        record()
        return dict(status=status, message=message, steps=self.step, t=self.t, dt=dt,
                    wall_s=time.perf_counter() - wall0, step_s=stepping / max(1, k + 1),
                    nz=self.nz, nr=self.nr, h=self.h, eps=self.eps, history=history)


def _cells(length, h, name):
    n = int(round(length / h))
    if n < 2 or abs(n * h - length) > 1e-9 * max(1.0, length):
        raise ValueError(f"fd_explicit: the domain extent in {name} ({length:g}) must be a "
                         f"multiple (>= 2) of h = {h:g}")
    return n


STABILITY_NOISE = 1e-10


def is_stable(p, h, dt, n_steps, bound=2.0, noise=STABILITY_NOISE):
    """True when n_steps explicit steps of size dt from the scene's initial state (plus noise
    seeding every mode) stay finite with |phi| <= bound."""
    sim = FDExplicit(p, h, bound, noise=noise)
    return sim.run(dt=dt, n_steps=n_steps)["status"] == "completed"


def bisect_dt_max(p, h, n_steps=3000, rtol=0.01, bound=2.0, guess=None, log=None,
                  noise=STABILITY_NOISE):
    """The stability limit dt_max(h) by bisection between a stable and a blown-up dt.

    Starts from the linearised bound (or ``guess``) and brackets by factors of 2; stops when
    (unstable - stable) / stable < rtol.  Returns (stable dt, unstable dt, evaluations)."""
    sim = FDExplicit(p, h, bound)
    dt = guess or sim.linear_dt_bound()
    evals = []

    def test(d):
        ok = is_stable(p, h, d, n_steps, bound, noise)
        evals.append((d, ok))
        if log:
            log(f"  h={h:g} dt={d:.5g}: {'stable' if ok else 'blew up'}")
        return ok

    lo = hi = None
    if test(dt):
        lo = dt
        while hi is None:
            d = lo * 2.0
            if test(d):
                lo = d
            else:
                hi = d
    else:
        hi = dt
        while lo is None:
            d = hi / 2.0
            if test(d):
                lo = d
            else:
                hi = d
    while (hi - lo) / lo > rtol:
        mid = math.sqrt(lo * hi)
        if test(mid):
            lo = mid
        else:
            hi = mid
    return lo, hi, evals


# -- command line -----------------------------------------------------------------------------
class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2 (as the main CLI)
        print(f"dolfinx_pearl: error: {message}", file=sys.stderr)
        raise SystemExit(2)


def main(argv=None):
    ap = _Parser(
        prog="python -m dolfinx_pearl.fd_explicit",
        description="Explicit-Euler finite-difference reference solver of the FEM model "
                    "(uniform cell-centred axisymmetric lattice).")
    ap.add_argument("scene", help="scene name or TOML file (as for python -m dolfinx_pearl)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--h", type=float, default=None, help="lattice spacing (default: model.eps)")
    ap.add_argument("--t-end", type=float, default=None, help="end time (default: time.t_end)")
    ap.add_argument("--dt", type=float, default=None, help="time step")
    ap.add_argument("--dt-factor", type=float, default=0.9,
                    help="without --dt: this fraction of the linearised bound (default 0.9)")
    ap.add_argument("--bisect", action="store_true", help="measure dt_max by bisection instead")
    ap.add_argument("--n-steps", type=int, default=3000, help="steps per bisection test")
    ap.add_argument("--record-every", type=int, default=1000)
    ap.add_argument("--out", default=None, help="folder for history.csv and summary.json")
    a = ap.parse_args(argv)
    try:
        p = scenes.load(a.scene, a.set)
        h = a.h or p.model.eps
        sim = FDExplicit(p, h)
    except (scenes.SceneError, ValueError) as e:
        print(f"dolfinx_pearl: error: {e}", file=sys.stderr)
        return 2
    bound = sim.linear_dt_bound()
    print(f"lattice {sim.nz} x {sim.nr} (h = {h:g}, eps = {sim.eps:g}); "
          f"linearised dt bound {bound:.5g}")
    if a.bisect:
        lo, hi, ev = bisect_dt_max(p, h, a.n_steps, log=print)
        print(f"dt_max in [{lo:.5g}, {hi:.5g}] ({len(ev)} runs of {a.n_steps} steps); "
              f"ratio to the linearised bound {lo / bound:.3f}")
        return 0
    dt = a.dt or a.dt_factor * bound
    t_end = p.time.t_end if a.t_end is None else a.t_end
    res = sim.run(t_end=t_end, dt=dt, record_every=a.record_every,
                  on_record=lambda r: print(f"step {r['step']:8d}  t={r['t']:.5g}  "
                                            f"E={r['energy_helfrich']:.6g}  V={r['volume']:.8g}"))
    print(f"{res['status']}{': ' + res['message'] if res['message'] else ''}; {res['steps']} steps, "
          f"t = {res['t']:.6g}, {res['step_s'] * 1e3:.3f} ms/step, wall {res['wall_s']:.1f} s")
    if a.out:
        out = pathlib.Path(a.out)
        out.mkdir(parents=True, exist_ok=True)
        with open(out / "history.csv", "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(res["history"][0]))
            w.writeheader()
            w.writerows(res["history"])
        summ = {k: v for k, v in res.items() if k != "history"}
        summ.update(scene=p.scene.name, linear_dt_bound=bound, parameters=p.to_dict())
        (out / "summary.json").write_text(json.dumps(summ, indent=1, default=str))
    return 0 if res["status"] == "completed" else 1


if __name__ == "__main__":
    sys.exit(main())
