r"""The phase-field membrane model of Campelo & Hernandez-Machado in UFL.

Conventions (tested against sharp-interface energies in tests/test_oracles.py, which also
checks the sign of C0, and tests/test_coordinates.py):

* phi = -1 inside the membrane (tube lumen), +1 outside; the membrane is phi = 0 and the
  initial profile is phi = tanh(d / (sqrt(2) eps)) with d the signed distance, positive outside.
* ``model.c0`` in a scene is the Helfrich spontaneous curvature C0_H (1/length). The paper's
  C0 in Phi is C0_H / sqrt(2) (the paper: sqrt(2) C0 = C0_H). With phi = -1 inside, positive
  C0_H favours tubes and spheres.
* Every integral carries the measure weight of the scene's coordinates (coordinates.py;
  axisymmetric: (z, r) = (x[0], x[1]) and the weight 2*pi*r).

The energy.  F[phi] = \int Phi^2 with Phi = (phi^2-1)(phi - eps C0) - eps^2 lap(phi).
Lap(phi) is not defined for H^1 functions, so Phi is an unknown of its own and F is written
as the saddle functional

    E(phi, Phi) = \int 2 Phi f(phi) + 2 eps^2 grad(Phi).grad(phi) - Phi^2,   f = (phi^2-1)(phi-eps C0),

whose maximum over Phi is attained at Phi = f - eps^2 lap(phi) (weakly, with d_n phi = 0) and
equals F.  By the envelope theorem dF/dphi = dE/dphi at that Phi, so *both* the equation for
Phi and the chemical potential mu = dF_eff/dphi are ufl.derivative's of one functional:

    dE_eff/dPhi [w] = 0                (Phi equation)
    (mu, v) = dE_eff/dphi [v]          (chemical potential; no hand-derived mu)
    (phi - phi_n, q) + dt M (grad mu, grad q) = 0      (conserved dynamics, backward Euler)

(time.scheme = "bdf2": phi - phi_n becomes a0 phi + a1 phi_n + a2 phi_{n-1}, variable-step BDF2
with the coefficients as fem.Constants; see timeint.py)

with E_eff = E + \int sigma a[phi], a[phi] = 3/(2 sqrt 2) eps |grad phi|^2 (sigma the global
multiplier, or the prescribed model.tension Sigma / helfrich_scale, then part of the energy).
The Jacobian is ufl.derivative of the residual.  (The paper prints +2 eps C0 phi in the derivative of f; the
derivative of (phi^2-1)(phi-eps C0) is 3 phi^2 - 1 - 2 eps C0 phi: ufl.derivative is the truth.)

Helfrich units.  Across a tanh interface Phi ~ (eps/sqrt 2)(1-phi^2)(C0_H - 2H), and
\int (1-phi^2)^2 dn = (4/3) sqrt(2) eps, so F = (2 sqrt 2 / 3) eps^3 \int (2H - C0_H)^2 dS and
the Canham-Helfrich energy (kappa = 1) is  H_CH = (kappa/2) \int (2H-C0_H)^2 dS
= 3 / (4 sqrt 2 eps^3) * F.  The same profile gives \int a[phi] dn = 1, so \int a = area.

Area multiplier (``model.area_constraint``):

* ``none``   -- no multiplier unknown; conserves \int phi (enclosed volume) only.
* ``global`` -- one scalar sigma and the equation A[phi] = A_0, solved together with the
  fields in every Newton step (a bordered system; see stepper.BorderedProblem).  Holds the
  total area to the Newton tolerance.
* ``local``  -- a field sigma(x) and a reference density a_ref(x) carried with the membrane
  (see _local_constraint): d sigma/dt = beta (b[phi] - a_ref), b = (3/4)(1-phi^2)|grad phi| the
  level-set area density, a_ref conserved and moved by the level sets' normal velocity.  Holds
  each membrane patch's area to its reference as the membrane moves; a diffusive model has no
  tangential velocity, so no lipid flows along the membrane (docs/model.md says what that means).
"""
import contextlib

import ufl
from dolfinx import fem
from dolfinx.fem import petsc as fem_petsc
from mpi4py import MPI
from petsc4py import PETSc

from . import compat, density, flow, timeint
from .domain import domains
from .shapes import AREA_DENSITY, SQRT2, helfrich_scale


LOCAL_FIELDS = ["sigma", "a_ref"]  # the local multiplier and the reference density it holds
# the Taylor-Hood pair of model.flow = "stokes", last in the mixed space (the velocity is P_k+1)
FLOW_FIELDS = ["pressure", "velocity"]
TENSION_FIELDS = ["tension"]  # model.inextensible: the membrane tension sigma(x), P1
# the weight (x s / eta) of sigma's extension phi^2 eps^2 |grad sigma|^2 off the membrane (docs/model.md)
TENSION_EXTENSION = 0.01
# the tension rows' exact quadrature degree for P1 phi (_tension_dx)
TENSION_QUADRATURE_DEGREE = 5


class MembraneModel:
    """Unknowns, energy, residual and Jacobian of one scene, built once per run.

    Only what the scene asks for exists: the multiplier field only for ``local``, the scalar
    multiplier only for ``global``, the density field only when C0 varies in space, the
    pressure and velocity only for ``flow = "stokes"`` (flow.py, _flow_rows), the tension only
    for ``inextensible`` (_tension_rows).
    """

    def __init__(self, mesh, facet_tags, p, coords):
        """``coords``: the scene's coordinates.Coordinates (the measure weight of every integral)."""
        m = p.model
        self.mesh, self.p, self.coords = mesh, p, coords
        self.eps = m.eps
        self.constraint = m.area_constraint
        self.scheme = p.time.scheme
        self.flow = m.flow == "stokes"
        self.inextensible = self.flow and m.inextensible
        self.field_names = (["phi", "Phi", "mu"] + (LOCAL_FIELDS if self.constraint == "local" else [])
                            + (density.FIELDS if m.density == "dynamic" else [])
                            + (TENSION_FIELDS if self.inextensible else [])
                            + (FLOW_FIELDS if self.flow else []))
        self._make_states(m.degree, p.time)
        fields = ufl.split(self.u)
        phi, Phi = fields[0], fields[1]
        # Constants a sweep or the stepper may change without recompiling.
        self._constant = lambda v: fem.Constant(mesh, PETSc.ScalarType(v))
        self.dt = self._constant(0.0)
        # BDF coefficients of the dynamics row (timeint.bdf_coefficients); BE: phi - phi_n.
        self.bdf = [self._constant(v) for v in (1.0, -1.0, 0.0)] if self.scheme == "bdf2" else None
        self.mobility = self._constant(m.mobility)
        self._eps = self._constant(self.eps)
        self._weighted_measures(m.degree)
        self.noise = self._thermal_noise(m, p.initial.seed)
        C0 = self._spontaneous_curvature(m, fields) / SQRT2  # the paper's C0
        E_eff, area = self._energy(fields, C0)
        self.density = density.MembraneDensity(self, fields, m) if m.density == "dynamic" else None
        if self.density is not None:
            E_eff += self.density.free_energy
        tests = ufl.TestFunctions(self.W)
        residual = self._residual(E_eff, fields, tests, m)
        if self.density is not None:
            residual += self.density.residual(E_eff, fields, tests,
                                              self._phi_increment(phi, ufl.split(self.u_n)[0]),
                                              self._increment)
            # mu at fixed polymer n = b rho, and the carried flux's adjoint: a gradient flow
            residual += self.density.potential_rows(fields, tests[0])
            self.density.compile()
        self._compile(residual, Phi, phi, area)
        self.bcs = self._boundary_conditions(facet_tags, p.boundary)
        self.sub_maps = [self.W.sub(i).collapse() for i in range(len(self.field_names))]

    def _make_states(self, degree, tp):
        """The mixed space and the states on it: u (t_{n+1}), u_n and the older ones the scheme
        needs (BDF2: phi_{n-1}; the error estimate extrapolates from order + 1 past states)."""
        n_scalar = len(self.field_names) - (len(FLOW_FIELDS) if self.flow else 0)
        self.W = compat.mixed_space(self.mesh, degree, n_scalar, flow=self.flow)
        # what a checkpoint stores: the P1 fields (the velocity, P2, is only Newton's guess)
        self.checkpointed_fields = len(self.field_names) - (1 if self.flow else 0)
        self.u = fem.Function(self.W)      # current iterate / state at t_{n+1}
        self.u_n = fem.Function(self.W)    # state at t_n
        n_old = max(1 if self.scheme == "bdf2" else 0,
                    timeint.history_needed(self.scheme) if tp.adaptive == "error" else 0)
        self.u_old = [fem.Function(self.W) for _ in range(n_old)]  # [u_{n-1}, u_{n-2}]

    def _weighted_measures(self, degree):
        """The weight and measure of terms with derivatives (w dx: ``_integral``) and without
        (w_L dx_L: ``_lumped``).

        Terms without derivatives are integrated with the vertex rule (mass lumping) for P1:
        then Phi_i = f(phi_i) + eps^2 (K phi)_i / m_i, the finite-difference Laplacian on a
        structured mesh.  With a consistent mass matrix Phi = M^-1 K phi oscillates from node
        to node and its energy does not converge under refinement.  The vertex rule would put
        zero weight on axis nodes (axisymmetric: w = 0 at r = 0), so the lumped terms take the
        weight at each cell's centroid (DG0 coordinates): every lumped mass > 0."""
        self._w = self.coords.weight(ufl.SpatialCoordinate(self.mesh))
        if degree == 1:
            self._wL = self.coords.weight(_CellCentroidCoordinates(self.mesh))
            self._dxL = ufl.dx(metadata={"quadrature_rule": "vertex", "quadrature_degree": 1})
        else:
            self._wL, self._dxL = self._w, ufl.dx

    def _thermal_noise(self, m, seed):
        """The random flux of model.kT > 0 (noise.py), or None: nothing is built at kT = 0."""
        if m.kT == 0:
            return None
        from .noise import ThermalNoise
        return ThermalNoise(self.mesh, self._w, self._assemble_with_ghosts, m.kT, m.eps, m.mobility, seed)

    def _integral(self, integrand):
        return integrand * self._w * ufl.dx

    def _lumped(self, integrand):
        return integrand * self._wL * self._dxL

    def _spontaneous_curvature(self, m, fields):
        """The Helfrich C0_H: a constant, or C0^(0) + C0^(1) rho(x) with a density field (frozen
        data for ``tip``, the unknown rho for ``dynamic``; ``self.rho`` is the data field only)."""
        self.rho = None
        if m.density == "uniform":
            self.c0 = self._constant(self.p.derived.c0 + m.c0_polymer * m.density_value)
            return self.c0
        if m.density == "dynamic":
            rho = density.fraction(fields[self.field_names.index(density.FIELDS[0])])
        else:
            rho = self.rho = fem.Function(compat.scalar_space(self.mesh, m.degree), name="rho")
        self.c0 = self._constant(self.p.derived.c0)
        self.c0_polymer = self._constant(m.c0_polymer)
        return self.c0 + self.c0_polymer * rho

    def _area_density(self, psi):
        return AREA_DENSITY * self._eps * ufl.inner(ufl.grad(psi), ufl.grad(psi))

    def _energy(self, fields, C0):
        """(E_eff, area): the saddle functional with the multiplier term, and the area A[phi]."""
        phi, Phi = fields[0], fields[1]
        eps = self._eps
        f = (phi ** 2 - 1) * (phi - eps * C0)
        E = (self._lumped(2 * Phi * f - Phi ** 2)
             + self._integral(2 * eps ** 2 * ufl.inner(ufl.grad(Phi), ufl.grad(phi))))
        area = self._integral(self._area_density(phi))
        self.sigma = None            # global: the scalar, held by the stepper through this Constant
        self.prescribed_tension = None  # model.tension: the same term with sigma = Sigma / s fixed
        if self.p.model.tension:
            self.prescribed_tension = self._constant(self.p.model.tension / helfrich_scale(self.eps))
            return E + self.prescribed_tension * area, area
        if self.constraint == "global":
            self.sigma = self._constant(0.0)
            return E + self.sigma * area, area
        if self.constraint == "local":
            # augmented Lagrangian: sigma b + (c/2)(b - a_ref)^2 (a_ref is data to the phi variation)
            self.local_penalty = self._constant(self.p.model.local_penalty)
            b_res = self.level_set_area_density(phi) - fields[4]
            return E + self._integral(fields[3] * b_res + 0.5 * self.local_penalty * b_res ** 2), area
        return E, area

    def _residual(self, E_eff, fields, tests, m):
        """Phi equation, mu = dE_eff/dphi, the conserved dynamics [, the local multiplier's update]."""
        phi, Phi, mu = fields[0], fields[1], fields[2]
        phi_n = ufl.split(self.u_n)[0]
        q_phi, q_Phi, q_mu = tests[0], tests[1], tests[2]
        residual = (ufl.derivative(E_eff, Phi, q_Phi)
                    + self._lumped(mu * q_phi) - ufl.derivative(E_eff, phi, q_phi)
                    # dynamics, multiplied through by dt: dt = 0 gives phi = phi_n, which is how
                    # the initial Phi and mu are computed from an initial phi.
                    + self._lumped(self._phi_increment(phi, phi_n) * q_mu)
                    + self._integral(self.dt * self.mobility * ufl.inner(ufl.grad(mu), ufl.grad(q_mu))))
        if self.flow:
            residual += self._flow_rows(fields, tests, m)
        if self.noise is not None:  # conserved noise, -div(dt xi) (noise.py: its covariance)
            residual += self._integral(ufl.inner(self.noise.flux(), ufl.grad(q_mu)))
        if self.constraint == "local":
            self.local_rate = self._constant(m.local_rate)
            b_phi = self.level_set_area_density(phi)
            residual += self._local_constraint(fields, ufl.split(self.u_n), tests, b_phi)
            # the reference density's start: the lumped projection of b[phi] (reset_local_reference)
            self._reference_forms = (fem.form(self._lumped(b_phi * tests[4])),
                                     fem.form(self._lumped(tests[4])))
        return residual

    def _flow_rows(self, fields, tests, m):
        """Model H, backward Euler (docs/model.md): the advection dt u.grad(phi) in the dynamics
        row, and Stokes driven by the membrane force mu grad(phi), all in F's units (eta over
        helfrich_scale: the time unit is eta r0^3 / kappa).  Tested with q_mu = mu and v = u
        the two coupling terms cancel: F's decrease is dt (viscous + diffusive dissipation)."""
        i = self.field_names.index("pressure")
        phi, mu, p, u = fields[0], fields[2], fields[i], fields[i + 1]
        q_mu, q, v = tests[2], tests[i], tests[i + 1]
        self.viscosity = self._constant(m.viscosity / helfrich_scale(m.eps))
        x = ufl.SpatialCoordinate(self.mesh)
        stokes = flow.stokes_integrand(self.coords, x, self.viscosity, u, p, v, q)
        rows = self._integral(stokes - mu * ufl.inner(ufl.grad(phi), v)
                              + self.dt * ufl.inner(u, ufl.grad(phi)) * q_mu)
        if self.inextensible:
            rows += self._tension_rows(fields, tests, x, u, v, m)
        return rows

    def _tension_rows(self, fields, tests, x, u, v, m):
        """Local inextensibility (docs/model.md): the tension sigma's stress sigma b P on the
        diffuse membrane in the momentum row, and the constraint b div_s u = 0 from the same
        bilinear form, so the saddle system is symmetric and, with v = u and q = sigma, the
        tension's power is the regularisation's dissipation c(sigma, sigma) >= 0.
        b = level_set_area_density(phi): under advection d b/dt + div(u b) = b div_s u exactly,
        so div_s u = 0 weighted by b is what keeps each patch's level-set area.  The
        regularisation c = (s / (eta_d eps)) int (sigma q + eps^2 grad sigma . grad q)
        + zeta (s / eta) int phi^2 eps^2 grad sigma . grad q: a dilational viscosity eta_d on the
        membrane (which also fixes sigma's constant), and sigma's harmonic extension where
        phi^2 -> 1 (zeta = TENSION_EXTENSION; as Aland et al. 2014), which frees the tails'
        level sets of the constraint."""
        i = self.field_names.index("tension")
        phi, sigma, q_sigma = fields[0], fields[i], tests[i]
        grad_phi = ufl.grad(phi)
        normal = grad_phi / ufl.sqrt(ufl.inner(grad_phi, grad_phi) + self._grad_floor())
        b = self.level_set_area_density(phi)
        self.tension_regularisation = self._constant(helfrich_scale(m.eps) / (m.dilational_viscosity * m.eps))
        strain = flow.surface_divergence(self.coords, x, u, normal)
        self.level_set_rate = b * strain  # its integral: what the constraint holds at zero
        self.tension_power = sigma * self.level_set_rate  # its integral: the tension's power (F units)
        # sigma's harmonic extension off the core, of fixed strength: with only the eta_d term
        # (-> 0) the constraint held every level set of the tanh's tails and locked (measured:
        # max |sigma| 4.7, 40, 115 at eta_d = 1e6, 1e8, 1e10; with it 0.56 at all three)
        self.tension_extension = self._constant(TENSION_EXTENSION * helfrich_scale(m.eps) / m.viscosity)
        grad_grad = self.eps ** 2 * ufl.inner(ufl.grad(sigma), ufl.grad(q_sigma))
        regularisation = (self.tension_regularisation * (sigma * q_sigma + grad_grad)
                          + self.tension_extension * phi ** 2 * grad_grad)
        return ((b * sigma * flow.surface_divergence(self.coords, x, v, normal)
                 + b * q_sigma * strain - regularisation) * self._w * self._tension_dx(m.degree))

    def _tension_dx(self, degree):
        """The tension rows' measure.  For P1 phi, grad phi is constant on a cell, so |grad phi|,
        n and b / (1 - phi^2) are too, and every tension term -- its phi-derivatives included,
        and with the weight, which cancels the hoop rate's 1/r -- is a polynomial of degree <= 5
        (b 2, sigma 1, grad u 1, w 1; w u_r/r = 2 pi u_r: 2): degree 5 integrates the rows and
        their Jacobian exactly.  UFL's estimate (through the sqrt and 1/r) is 22 and 32, and one
        dx integral takes the largest degree of its terms: 289 points per cell for all of the
        Jacobian's.  Higher degrees keep the estimate (no cell-constant gradient there)."""
        return ufl.dx(metadata={"quadrature_degree": TENSION_QUADRATURE_DEGREE}) if degree == 1 else ufl.dx

    def _compile(self, residual, Phi, phi, area):
        """The forms: residual, its Jacobian, the functionals reported every step."""
        self.residual = fem.form(residual)
        self.jacobian = fem.form(ufl.derivative(residual, self.u, ufl.TrialFunction(self.W)))
        energy = self._lumped(Phi ** 2)  # = E at the solution (same rule)
        if self.prescribed_tension is not None:  # the free energy the dynamics lower: H + Sigma A
            energy += self.prescribed_tension * area
        if self.density is not None:
            energy += self.density.free_energy
        self.energy_form = fem.form(energy)
        self.area_form = fem.form(area)
        # enclosed (phi < 0) volume, with the rule of the dynamics' mass term: exactly conserved
        self.volume_form = fem.form(self._lumped(0.5 * (1 - phi)))
        # The global constraint needs dA/du as a vector (the border of the Newton matrix).
        self.area_gradient_form = (fem.form(ufl.derivative(area, self.u, ufl.TestFunction(self.W)))
                                   if self.constraint == "global" else None)

    def _grad_floor(self):
        """|grad phi|^2 below this (1 % of its value at a tanh interface's centre) is regularised:
        only the tails of the interface, where the local constraint's densities are ~0."""
        return 0.01 / (2.0 * self.eps ** 2)

    def level_set_area_density(self, phi):
        """b[phi] = (3/4)(1 - phi^2)|grad phi|: by the coarea formula the integral of b over a region is the
        area of the level sets in it, averaged over phi with the weight (3/4)(1 - phi^2) (total 1),
        so b measures area however wide the profile is.  At the tanh profile b = a[phi]."""
        return 0.75 * (1 - phi ** 2) * ufl.sqrt(ufl.inner(ufl.grad(phi), ufl.grad(phi)) + self._grad_floor())

    def _local_constraint(self, fields, fields_n, tests, b_phi):
        """Residual of the local multiplier sigma and the reference density a_ref it holds b[phi] to.

        sigma: first-order Lagrangian (multiplier ascent) on the local residual,
        d sigma/dt = beta (b[phi] - a_ref), backward Euler.  a_ref: the membrane's lipid, carried
        with the membrane by the only motion a diffusive model has, the normal velocity of the
        level sets u = -(d phi/dt) grad phi / |grad phi|^2, and conserved:
        d a_ref/dt + div(a_ref u) = 0.  dt u = -(phi - phi_n) grad phi / |grad phi|^2 needs no dt
        (it is where the level sets went over the step, whatever the scheme); the regularisation
        (1 % of |grad phi|^2 at the interface centre) acts only in the tails, where a_ref ~ 0.
        With q = 1 the transport row is d/dt (integral of a_ref) = 0: the total stays A_0."""
        (phi, sigma, a_ref), (phi_n, sigma_n, a_ref_n) = ((f[0], f[3], f[4]) for f in (fields, fields_n))
        floor = self._grad_floor()
        step_u = -(phi - phi_n) * ufl.grad(phi) / (ufl.inner(ufl.grad(phi), ufl.grad(phi)) + floor)
        sigma_row = self._lumped(((sigma - sigma_n) - self.dt * self.local_rate * (b_phi - a_ref)) * tests[3])
        transport_row = (self._lumped((a_ref - a_ref_n) * tests[4])
                         - self._integral(a_ref * ufl.inner(step_u, ufl.grad(tests[4]))))
        return sigma_row + transport_row

    def reset_local_reference(self):
        """Start the local constraint from the present state: a_ref = b[phi] (lumped projection,
        so the sigma row's residual is zero and the integral of a_ref is the area), sigma = 0, in
        every stored state."""
        if self.constraint != "local":
            return
        dofs = self.sub_maps[4][1]
        numerator, mass = (self._assemble_with_ghosts(f)[dofs] for f in self._reference_forms)
        self.u.x.array[dofs] = numerator / mass
        self.u.x.array[self.sub_maps[3][1]] = 0.0
        self.u.x.scatter_forward()
        for f in [self.u_n] + self.u_old:
            f.x.array[:] = self.u.x.array

    @contextlib.contextmanager
    def local_constraint_off(self):
        """beta = 0 inside (sigma stays 0; a_ref is carried along and reset afterwards)."""
        if self.constraint != "local":
            yield
            return
        beta, self.local_rate.value = float(self.local_rate.value), 0.0
        try:
            yield
        finally:
            self.local_rate.value = beta

    def _assemble_with_ghosts(self, form):
        """A linear form on W as an array over the local dofs, ghosts included (summed)."""
        vec = fem_petsc.create_vector(form)
        with vec.localForm() as loc:
            loc.set(0.0)
        fem_petsc.assemble_vector(vec, form)
        vec.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        vec.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
        with vec.localForm() as loc:
            out = loc.array.copy()
        vec.destroy()
        return out

    def _increment(self, expr_of):
        """dt * d/dt of expr_of(fields) in the scheme: expr_of(u) - expr_of(u_n) (BE) or the BDF2
        combination with u_{n-1}; the coefficients sum to 0, so integrals stay conserved."""
        now, before = expr_of(ufl.split(self.u)), expr_of(ufl.split(self.u_n))
        if self.bdf is None:
            return now - before
        a0, a1, a2 = self.bdf
        return a0 * now + a1 * before + a2 * expr_of(ufl.split(self.u_old[0]))

    def begin_step(self, t, dt):
        """The step [t, t + dt] is about to be solved (the density source's window)."""
        if self.density is not None:
            self.density.begin_step(t, dt)

    @contextlib.contextmanager
    def density_held(self):
        """rho = rho_n inside, no polymer added (the initial profile's relaxation)."""
        if self.density is None:
            yield
            return
        self.density.active.value = 0.0
        try:
            yield
        finally:
            self.density.active.value = 1.0

    def _phi_increment(self, phi, phi_n):
        """dt * (d phi/dt) of the scheme: phi - phi_n (BE) or a0 phi + a1 phi_n + a2 phi_{n-1}."""
        if self.bdf is None:
            return phi - phi_n
        a0, a1, a2 = self.bdf
        return a0 * phi + a1 * phi_n + a2 * ufl.split(self.u_old[0])[0]

    def set_time_step(self, dt, dt_prev=None):
        """dt of the next solve and, for BDF2, its coefficients (BE when dt_prev is None)."""
        self.dt.value = dt
        if self.bdf is not None:
            for const, a in zip(self.bdf, timeint.bdf_coefficients(self.scheme, dt, dt_prev)):
                const.value = a

    def jacobian_key(self):
        """What a reused Jacobian must have been built with: dt.  (The BDF2 coefficient a0 also
        enters J, but only as a0 x the mass matrix, and it changes only in the step after a dt
        change; a reused factor whose a0 is off shows as slow contraction, which rebuilds it.)"""
        return float(self.dt.value)

    def accept_step(self):
        """Shift the history after an accepted step: u_{n-2} <- u_{n-1} <- u_n <- u."""
        if self.density is not None:
            self.density.after_step()
        for newer, older in reversed(list(zip([self.u_n] + self.u_old[:-1], self.u_old))):
            older.x.array[:] = newer.x.array
        self.u_n.x.array[:] = self.u.x.array

    def state_functions(self):
        """The Functions that define the state (for checkpoints): the current state u (phi, Phi,
        mu[, sigma]), u_n and the older states the scheme / error estimate keep.  The global
        multiplier is a Constant: it is in TimeStepper.state_dict()."""
        out = {"u": self.u, "u_n": self.u_n}
        out.update({f"u_nm{k + 1}": f for k, f in enumerate(self.u_old)})
        return out

    # -- boundary conditions -------------------------------------------------------------
    def _boundary_conditions(self, facet_tags, b):
        """No flux everywhere is natural.  A reservoir end holds the tube profile and mu = 0; an
        open end holds mu = 0 only (phi and Phi keep their natural no-flux conditions there)."""
        self.reservoir_profile = None
        bcs = []
        if self.flow:
            i = self.field_names.index("pressure")
            bcs += flow.velocity_conditions(self.W.sub(i + 1), facet_tags, b.walls)
            bcs.append(flow.pressure_pin(self.W.sub(i)))
        if b.base == "closed":
            return bcs
        fdim = self.mesh.topology.dim - 1
        facets = facet_tags.indices[facet_tags.values == domains.BASE]
        held = ((0, "phi"), (2, "mu")) if b.base == "reservoir" else ((2, "mu"),)
        for i, name in held:
            Vi, _ = self.W.sub(i).collapse()
            g = fem.Function(Vi)
            dofs = fem.locate_dofs_topological((self.W.sub(i), Vi), fdim, facets)
            bcs.append(fem.dirichletbc(g, dofs, self.W.sub(i)))
            if name == "phi":
                self.reservoir_profile = g  # filled by set_initial with the initial profile
        return bcs

    # -- states ---------------------------------------------------------------------------
    def set_initial(self, phi0, rho=None):
        """phi0, rho: callables x -> values (x has shape (3, n)).

        Phi and mu are left at zero: they follow from phi by one solve with dt = 0."""
        V0, dofs0 = self.sub_maps[0]
        tmp = fem.Function(V0)
        tmp.interpolate(phi0)
        self.u.x.array[:] = 0.0
        self.u.x.array[dofs0] = tmp.x.array
        if self.reservoir_profile is not None:
            self.reservoir_profile.interpolate(phi0)
        if self.rho is not None:
            self.rho.interpolate(rho)
        if self.density is not None:
            V, dofs = self.sub_maps[self.density.index]
            tmp = fem.Function(V)
            tmp.interpolate(lambda x: density.logit(rho(x)))  # the unknown is psi = logit(rho)
            self.u.x.array[dofs] = tmp.x.array
        self.u.x.scatter_forward()
        self.u_n.x.array[:] = self.u.x.array
        for f in self.u_old:
            f.x.array[:] = self.u.x.array

    def field(self, name):
        """View of one field's dof values in the mixed vector (local, with ghosts); "rho" of a
        dynamic density: its nodal values logistic(psi), a copy."""
        if name == "rho" and self.density is not None:
            return density.logistic(self.field(density.FIELDS[0]))
        return self.u.x.array[self.sub_maps[self.field_index(name)][1]]

    def field_index(self, name):
        """The sub-space holding a field (a dynamic density's rho: psi's)."""
        if name == "rho" and self.density is not None:
            name = density.FIELDS[0]
        return self.field_names.index(name)

    def unknowns_per_field(self):
        n = {name: compat.global_size(self.sub_maps[i][0]) for i, name in enumerate(self.field_names)}
        if self.constraint == "global":
            n["sigma"] = 1
        if self.rho is not None:
            n["rho (data, not an unknown)"] = compat.global_size(self.rho.function_space)
        return n

    def helfrich_energy(self):
        return helfrich_scale(self.eps) * self.assemble(self.energy_form)

    def assemble(self, form):
        return self.mesh.comm.allreduce(fem.assemble_scalar(form), op=MPI.SUM)



class _CellCentroidCoordinates:
    """x[i] as a DG0 field (its value at each cell's centroid), made only for the i asked for:
    what coordinates.weight(x) reads for the lumped terms."""

    def __init__(self, mesh):
        self.mesh, self._fields = mesh, {}

    def __getitem__(self, i):
        if i not in self._fields:
            f = fem.Function(compat.cellwise_constant_space(self.mesh))
            f.interpolate(lambda x: x[i])
            self._fields[i] = f
        return self._fields[i]
