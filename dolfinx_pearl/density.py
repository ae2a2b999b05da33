r"""The dynamic polymer density (model.density = "dynamic"): rho, a site fraction in (0, 1) on
the diffuse membrane, and its chemical potential nu.  The unknowns of the model's Newton system
are psi = ln(rho / (1 - rho)) and nu: rho = logistic(psi) lies in (0, 1) at every node and in
every Newton iterate, so the entropy's logarithms and the mobility need no clipping.  (With rho
itself the unknown, Newton steps left (0, 1) where b is small -- rho = 3.6 at a base node in the
first step of global-application --, the clipped entropy then exerted no force and the clipped
mobility no flux: such values stayed and grew until Newton failed.)

Surface formulation (docs/model.md has the equations with their units and why each choice).
The membrane's surface delta is b[phi] = 3/(4 sqrt2 eps) (1 - phi^2)^2 + b_floor (= a[phi] at a
tanh profile, so \int b = area; b_floor = FLOOR x its peak keeps the rows of nodes away from
the membrane regular).  The polymer per unit volume is b rho; the conserved total N = \int b rho.

    F_eff += \int kT_rho b g(rho),  g = rho ln(rho/rho0) + (1 - rho) ln((1 - rho)/(1 - rho0))
    (b nu, q)  = dF_eff/drho [q] = dF_eff/dpsi [q / rho'(psi)]   (by ufl.derivative; rho' = rho (1 - rho))
    d(b rho)/dt + div(rho (b - b_floor) u) = div(M(rho) b grad nu) + s chi(x) b (1 - rho)
    M(rho) = D rho (1 - rho) / kT_rho   (coupling off: the flux is D b grad rho, Fick's law)

u = -(d phi/dt) grad phi / (|grad phi|^2 + floor) is the level sets' normal velocity (as for the
local constraint's reference density, model._local_constraint): it carries the polymer with
the moving membrane.  With the test function q = 1 every flux term drops, so the discrete N
changes only by the source: conserved to the Newton tolerance, with either time scheme.

phi's chemical potential is F_eff's variation at fixed polymer n = b rho (what the transport row
conserves and carries), plus the carried flux's adjoint (potential_rows): the coupled system is
then the gradient flow of F(phi, n), dF/dt = -\int M |grad mu|^2 - \int M(rho) b |grad nu|^2.
"""
import numpy as np
import ufl
from dolfinx import fem

from . import compat
from .shapes import helfrich_scale

FIELDS = ["psi", "nu"]  # psi = logit(rho), the unknown that carries rho
FLOOR = 1e-4  # b_floor as a fraction of b's peak 3 / (4 sqrt2 eps)
NOISE_BAND = 0.01  # rho's noise acts on cells with b >= this x its peak at every vertex (99.6 % of \int b)
# rho's noise acts only where a node holds many polymers and many vacancies: the linearised
# entropy's relative variance of the scarcer count there, var(rho_i) / min(rho_i, 1 - rho_i)^2
# = (kT / kT_rho) max(rho, 1 - rho) / (min(rho, 1 - rho) m_i b_i), at most this (>= 5-10 of the
# scarcer kind; a step's load then exceeds what the node holds plus what diffusion refills in the
# step only beyond ~sqrt(2 / bound) = 4.5 standard deviations: docs/model.md)
NOISE_COUNT_VARIANCE = 0.1
TINY = 1e-300  # an initial rho is kept in [TINY, 1 - 1e-16] before its logit (psi finite)


def _softplus(x):
    """ln(1 + e^x): finite for x < 709, i.e. rho > 1e-308 (no conditional: FFCx cannot factor
    the test and trial functions out of one in the Jacobian)."""
    return ufl.ln(1 + ufl.exp(x))


def log_fraction(psi):
    """ln rho = -softplus(-psi) (and ln(1 - rho) = log_fraction(-psi))."""
    return -_softplus(-psi)


def fraction(psi):
    """rho = logistic(psi), in (0, 1) for every finite psi."""
    return ufl.exp(log_fraction(psi))


def logit(rho):
    """psi of nodal rho values (numpy): ln(rho / (1 - rho))."""
    r = np.clip(np.asarray(rho, dtype=float), TINY, 1.0 - 1e-16)
    return np.log(r) - np.log1p(-r)


def logistic(psi):
    """rho of nodal psi values (numpy), without overflow."""
    return np.exp(-np.logaddexp(0.0, -np.asarray(psi, dtype=float)))


def mixing(psi, reference):
    """The mixing entropy g(rho(psi)) relative to the reference fraction (>= 0, zero at rho =
    reference), its logarithms exact for any psi."""
    rho = fraction(psi)
    return (rho * (log_fraction(psi) - np.log(reference))
            + (1 - rho) * (log_fraction(-psi) - np.log(1 - reference)))


def _divided(form, slope, metadata):
    """dF/drho [q] from dF/dpsi [q] = \\int (dF/drho) rho' q: each integrand over rho'.  Exact at
    the nodes, and rho enters F_eff in lumped (vertex-rule) terms only (C0(rho) and the entropy).
    The other integrals are structurally zero (UFL keeps d(grad Phi . grad phi)/dpsi as
    I[3, 1]-style terms) and get ``metadata``: over rho' their degree estimate would be 13."""
    from ufl.algorithms import expand_derivatives

    def divided(i):
        extra = {} if i.metadata().get("quadrature_rule") == "vertex" else {"metadata": metadata}
        return i.reconstruct(integrand=i.integrand() / slope, **extra)
    return ufl.Form([divided(i) for i in expand_derivatives(form).integrals()])


class MembraneDensity:
    """The density's energy, residual rows, source and totals, built by model.MembraneModel."""

    def __init__(self, model, fields, m):
        self.model, self.index = model, model.field_names.index(FIELDS[0])
        self.psi, self.nu = fields[self.index], fields[self.index + 1]
        self.rho = fraction(self.psi)
        const = model._constant
        # the model's F is the Helfrich energy / helfrich_scale: kT in the same units
        self.kT = const(m.density_entropy / helfrich_scale(m.eps))
        self.diffusion = const(m.density_diffusion)
        self.peak = const(3.0 / (4.0 * 2.0 ** 0.5 * m.eps))  # of the area density at a tanh profile
        self.floor = const(FLOOR * 3.0 / (4.0 * 2.0 ** 0.5 * m.eps))
        # rho = logistic(psi) makes UFL's degree estimate 13 (residual) and 29 (Jacobian) for
        # P1; the estimate of these terms with rho a P1 field was 7 (measured: 1.7x the step time)
        self._dx = ufl.dx(metadata={"quadrature_degree": 8 * m.degree - 1})
        self.b = self.surface_delta(fields[0])
        self.free_energy = model._lumped(self.kT * self.b * mixing(self.psi, m.density_value))
        self.window = (m.density_source_start, m.density_source_start + m.density_source_duration)
        self.rate = m.density_source_rate if m.density_source != "none" else 0.0
        self.source_rate = const(0.0)  # the rate times the share of this step inside the window
        # 0: rho is held (rho = rho_n; the initial profile's relaxation, whose change of b without
        # transport would move rho where b is small), 1: the dynamics
        self.active = const(1.0)
        self.chi = self._source_region(m, model.p.geometry)
        self.added = 0.0               # polymer the source has added (accepted steps)
        self._membrane_area = None     # the nodes' lumped \int w b v_i (rho's noise cut-off)

    def surface_delta(self, phi):
        """b[phi] = 3 / (4 sqrt2 eps) (1 - phi^2)^2 + b_floor (= a[phi] at the tanh profile)."""
        return self.peak * (1 - phi ** 2) ** 2 + self.floor

    def _source_region(self, m, g):
        if m.density_source != "tip":
            return 1.0
        chi = fem.Function(compat.scalar_space(self.model.mesh, m.degree))
        axial = self.model.coords.axial
        chi.interpolate(lambda x: np.exp(-np.abs(g.length - axial(x)) / m.density_source_length))
        return chi

    def residual(self, E_eff, fields, tests, phi_step, increment):
        """The nu row (nu = dF_eff/drho per unit area) and the transport row of b rho.
        ``phi_step``: dt d phi/dt of the scheme; ``increment(expr_of)``: dt d/dt of expr_of(fields)."""
        model, rho, nu, b = self.model, self.rho, self.nu, self.b
        q_rho, q_nu = tests[self.index], tests[self.index + 1]
        concentration = lambda f: self.surface_delta(f[0]) * fraction(f[self.index])
        slope = ufl.exp(log_fraction(self.psi) + log_fraction(-self.psi))  # d rho/d psi = rho (1 - rho)
        mobility = self.diffusion * slope / self.kT
        nu_row = model._lumped(b * nu * q_nu) - _divided(ufl.derivative(E_eff, self.psi, q_nu), slope,
                                                            self._dx.metadata())
        transport = (model._lumped(increment(concentration) * q_rho)
                     - self._integral(rho * ufl.inner(self._carried(fields[0], phi_step), ufl.grad(q_rho)))
                     + self._integral(model.dt * mobility * b * ufl.inner(ufl.grad(nu), ufl.grad(q_rho)))
                     - model._lumped(self._source(b, rho) * q_rho))
        if model.noise is not None:  # conserved noise, -div(dt xi_rho), cov 2 T dt K_rho (noise.py)
            model.noise.add_density(self._conductance(ufl.split(model.u_n)), self._dx, self.noise_band)
            transport += self._integral(ufl.inner(model.noise.density_flux(), ufl.grad(q_rho)))
        held = model._lumped((self.psi - ufl.split(model.u_n)[self.index]) * q_rho)
        return nu_row + self.active * transport + (1 - self.active) * held

    def potential_rows(self, fields, q_phi):
        """What phi's chemical potential row gains: mu* = dF/dphi at fixed polymer n = b rho
        (not at fixed rho) plus the adjoint of the carried flux, so that the phi-rho system is a
        gradient flow (docs/model.md, "Energy law").  The residual (mu*, q)_L - dE_eff/dphi [q]
        gets

            + d/dphi (nu, b[phi] rho)_L [q]  -  (rho carried(q), grad nu)

        The first is the envelope theorem again: L = F(phi, rho) - (nu, b rho - n)_L is
        stationary in rho exactly where the nu row holds, so dF(phi, n)/dphi = dL/dphi =
        dF/dphi|_rho - (nu rho b'(phi), q)_L (by ufl.derivative; with nu's entropy part kT g'
        the tension kT b' g becomes the 2D osmotic pressure kT b' (g - rho g')).  The second
        is the transport row's carried term with phi_step -> q and q_rho -> nu, the same
        integrand on the same quadrature: tested with q = d phi/dt and q_rho = nu the two
        cancel, and dF/dt = -\\int M |grad mu*|^2 - \\int M(rho) b |grad nu|^2 (exact for the
        semi-discrete forms; backward Euler adds only its own Taylor remainder).  Off
        (``active`` = 0) while rho is held: then F's gradient at fixed rho is the flow's."""
        phi, nu = fields[0], self.nu
        work = ufl.derivative(self.model._lumped(nu * self.surface_delta(phi) * self.rho), phi, q_phi)
        adjoint = self._integral(self.rho * ufl.inner(self._carried(phi, q_phi), ufl.grad(nu)))
        return self.active * (work - adjoint)

    def _integral(self, integrand):
        return integrand * self.model._w * self._dx

    def _conductance(self, state):
        """w M(rho) b of the transport row's stiffness (its dt M b grad nu . grad q term) at ``state``."""
        psi, b = state[self.index], self.surface_delta(state[0])
        slope = ufl.exp(log_fraction(psi) + log_fraction(-psi))
        return self.model._w * self.diffusion * slope / self.kT * b

    def noise_band(self, n_cells):
        """Which of the first n_cells local cells (ghosts included) have every vertex in the
        noise's reach (noise_nodes) at the step's start: where rho's noise acts."""
        V = self.model.sub_maps[0][0]
        return np.all(self.noise_nodes()[compat.cell_dofs(V)[:n_cells]], axis=1)

    def noise_nodes(self):
        """The nodes (V's local dofs, ghosts included) where rho's noise may act, at u_n: on the
        membrane (b[phi_n] >= NOISE_BAND x its peak; in the tails a node's Gaussian spread of rho
        exceeds (0, 1)) and holding a large count (count_variance <= NOISE_COUNT_VARIANCE: linear,
        Gaussian fluctuations hold only for many occupants and vacancies; a node the noise has
        nearly emptied gets none until diffusion refills it)."""
        model = self.model
        phi = model.u_n.x.array[model.sub_maps[0][1]]
        on_membrane = (1 - phi ** 2) ** 2 + FLOOR >= NOISE_BAND  # b over its peak
        return on_membrane & (self.count_variance() <= NOISE_COUNT_VARIANCE)

    def count_variance(self):
        """Per node at u_n, the linearised entropy's relative variance of the scarcer count
        (occupied or empty sites): (kT / kT_rho) max(rho, 1 - rho) / (min(rho, 1 - rho) m_i b_i),
        m_i b_i the node's lumped \\int w b v_i (its membrane area)."""
        model = self.model
        if self._membrane_area is None:
            V = model.sub_maps[0][0]
            self._membrane_area = fem.form(model._lumped(self.surface_delta(ufl.split(model.u_n)[0])
                                                          * ufl.TestFunction(V)))
        area = model._assemble_with_ghosts(self._membrane_area)
        rho = logistic(model.u_n.x.array[model.sub_maps[self.index][1]])
        scarce = np.minimum(rho, 1.0 - rho)
        ratio = model.noise.temperature / float(self.kT.value)  # kT / kT_rho: a site's area
        with np.errstate(divide="ignore", over="ignore"):
            return ratio * (1.0 - scarce) / (scarce * area)

    def noise_coverage(self):
        """(share of N, share of \\int b) on the nodes where rho's noise may act (owned nodes
        summed over the ranks): what the count cut-off leaves noisy."""
        model = self.model
        V = model.sub_maps[0][0]
        owned = compat.owned_size(V)
        noisy = self.noise_nodes()[:owned]
        area = model._assemble_with_ghosts(self._membrane_area)[:owned]
        rho = logistic(model.u_n.x.array[model.sub_maps[self.index][1]])[:owned]
        sums = model.mesh.comm.allreduce(np.array([np.sum(area * rho * noisy), np.sum(area * rho),
                                                   np.sum(area * noisy), np.sum(area)]))
        return float(sums[0] / sums[1]), float(sums[2] / sums[3])  # plain floats for the CSV

    def _carried(self, phi, phi_step):
        """dt b u (the floor not carried), u = -(d phi/dt) grad phi / |grad phi|^2 the level sets'
        normal velocity, regularised as the local constraint's (model._grad_floor, 1 % of |grad
        phi|^2 at the interface centre, acts in the tails only): the polymer never moves faster
        than the level sets.  (a[phi] u = -AREA_DENSITY eps (d phi/dt) grad phi would need no
        regularisation, but where a > b -- squeezed profiles at a neck -- it carries rho faster
        than the level sets: measured, rho ~ 10^3 grew at a node on the axis inside a neck.)"""
        grad2 = ufl.inner(ufl.grad(phi), ufl.grad(phi))
        return -(self.surface_delta(phi) - self.floor) * phi_step * ufl.grad(phi) / (grad2 + self.model._grad_floor())

    def _source(self, b, rho):
        """dt x the polymer added per unit volume over the step (zero outside the window)."""
        return self.model.dt * self.source_rate * self.chi * b * (1 - rho)

    def compile(self):
        model = self.model
        self.total_form = fem.form(model._lumped(self.b * self.rho))
        self.added_form = fem.form(model._lumped(self._source(self.b, self.rho)))

    def begin_step(self, t, dt):
        """The source's rate for the step [t, t + dt]: its share inside the window."""
        lo, hi = self.window
        inside = max(0.0, min(t + dt, hi) - max(t, lo))
        on = float(self.active.value) == 1.0 and self.rate > 0 and dt > 0
        self.source_rate.value = self.rate * inside / dt if on else 0.0

    def after_step(self):
        """An accepted step: count what the source added (the transport row with q = 1)."""
        if float(self.source_rate.value) != 0.0:
            self.added += self.model.assemble(self.added_form)

    def total(self):
        return self.model.assemble(self.total_form)

