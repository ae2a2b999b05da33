r"""Thermal noise in the phi equation, consistent with fluctuation-dissipation (``model.kT``).

The continuum: d phi/dt = M lap(mu) + div(eta), <eta_a(x,t) eta_b(x',t')> = 2 M kT d_ab d(x-x') d(t-t').

The discrete scheme.  With P1 fields the dynamics row of model.py is, per step,

    M_L (phi - phi_n) = -dt K mu - b,   K_ij = M \int w grad v_i . grad v_j,   b_j = dt \int w xi . grad v_j,

M_L the lumped (weighted) mass and M_L mu = dF/dphi (model.py: mu = dE_eff/dphi, the envelope
theorem).  So phi follows d phi/dt = -A dF/dphi + noise with A = M_L^-1 K M_L^-1, and the
stationary law is the Boltzmann distribution exp(-F / T) of the *discrete* energy when the noise
has the covariance 2 T A dt per step, i.e. when cov(b) = 2 T dt K.  Take xi constant on each
cell c with independent components: since grad v_i is constant on a P1 cell,
cov(b)_ij = dt^2 sum_c var(xi_c) W_c^2 grad v_i . grad v_j with W_c = \int_c w dx (the cell's
weighted measure; exact for the linear axisymmetric weight 2 pi r), and K_ij = M sum_c W_c
grad v_i . grad v_j.  Hence

    dt xi_c = sqrt(2 T M dt / W_c) N_c,   N_c ~ N(0, 1) per component, independent,

the variance of the noise per cell falling as its weighted measure grows (axisymmetric: cells
near the axis, small 2 pi r, get the largest xi; the flux \int_c w xi through the cell has
variance 2 T M dt W_c, growing with it).  T is kT in the units of F: the Canham-Helfrich energy
is helfrich_scale(eps) F (kappa = 1), so T = kT / helfrich_scale(eps), kT in units of kappa.
This holds for backward Euler in the limit dt -> 0 (weak order 1); a mode with decay rate
lambda has the stationary variance of the Boltzmann law times 2 / (2 + lambda dt).

The random numbers are counter-based (counter_normals.py): the normals of a cell at step n are
a hash of (initial.seed, n, STREAM, the cell's *input* key -- the sorted input indices of its
vertices, as checkpoint.py keys vertices), so they do not depend on the partition, each rank
computes its own cells' only (no gather, O(local cells) per step), and the generator's whole
state is the step counter (a restart continues the same sequence; a rejected step retries with
the same normals, rescaled).  (Until issue 14's second session: one numpy Philox stream per step,
drawn in full on every rank in the global order of the keys: the same law, other numbers.)
"""
import numpy as np
import ufl
from dolfinx import fem

from . import compat
from .counter_normals import cell_normals
from .shapes import helfrich_scale

STREAM = 14  # the third word of the key: keeps these numbers apart from any other use of the seed
DENSITY_STREAM = 15  # the polymer density's normals (model.density = "dynamic"): their own stream


def cell_input_keys(mesh):
    """(local cells, vertices per cell) int64: each local cell's input vertex indices, sorted
    (gmsh's node numbers: the same for a scene however the mesh is partitioned)."""
    nodes = compat.cell_nodes(mesh)
    keys = np.asarray(mesh.geometry.input_global_indices, dtype=np.int64)[nodes]
    return np.sort(keys, axis=1)


class ThermalNoise:
    """The per-cell random flux dt*xi (gdim DG0 fields) and its term in the dynamics row."""

    def __init__(self, mesh, weight, assemble_with_ghosts, kT, eps, mobility, seed):
        """``weight``: the model's UFL measure weight w(x); ``assemble_with_ghosts``: a linear
        form -> its local array, ghosts included (MembraneModel._assemble_with_ghosts)."""
        self.mesh, self.seed = mesh, int(seed)
        self.temperature = kT / helfrich_scale(eps)  # T: kT in the units of F
        self.mobility = mobility
        V = compat.cellwise_constant_space(mesh)
        self.components = [fem.Function(V, name=f"noise_{i}") for i in range(mesh.geometry.dim)]
        tdim = mesh.topology.dim
        cells = mesh.topology.index_map(tdim)
        n_local = cells.size_local + cells.num_ghosts
        # DG0: one dof per cell; the dof of local cell c (ghost cells included)
        self._dof = compat.cell_dofs(V)[:n_local, 0]
        self._keys = cell_input_keys(mesh)[:n_local]  # the draws' counters: partition-independent
        # W_c = int_c w dx (w linear on a cell: the default quadrature is exact)
        self._assemble = assemble_with_ghosts
        self._measure = assemble_with_ghosts(fem.form(weight * ufl.TestFunction(V) * ufl.dx))[self._dof]
        self.density_components, self._conductance = None, None

    def flux(self):
        return ufl.as_vector(self.components)

    def add_density(self, conductance, measure, band):
        """Noise in the polymer density's transport row too.  ``conductance``: the UFL integrand
        w M(rho) b of its stiffness matrix K_rho = \\int w M(rho) b grad v_i . grad v_j, at the
        state of the step's start (u_n): the per-cell K_c = \\int_c w M(rho_n) b[phi_n], integrated
        with ``measure`` (the density's quadrature); ``band(n)``: which of the n local cells it acts on."""
        V = self.components[0].function_space
        self.density_components = [fem.Function(V, name=f"density_noise_{i}")
                                   for i in range(len(self.components))]
        self._conductance = fem.form(conductance * ufl.TestFunction(V) * measure)
        self._band = band

    def density_flux(self):
        return ufl.as_vector(self.density_components)

    def draw(self, step, dt):
        """Fill dt*xi (and the density's) with step ``step``'s normals for a step of length dt."""
        scale = np.sqrt(2.0 * self.temperature * self.mobility * dt / self._measure)
        self._fill(self.components, STREAM, step, scale)
        if self.density_components is not None:
            # cov(load) = 2 T dt K_rho: per cell, var(dt xi_c) W_c^2 = 2 T dt K_c
            conductance = np.maximum(self._assemble(self._conductance)[self._dof], 0.0)
            conductance *= self._band(len(self._keys))
            self._fill(self.density_components, DENSITY_STREAM, step,
                       np.sqrt(2.0 * self.temperature * dt * conductance) / self._measure)

    def _fill(self, components, stream, step, scale):
        """This rank's cells (ghosts included) only: O(local cells) per step, no communication."""
        normals = cell_normals(self._keys, (self.seed, step, stream), len(components))
        for i, f in enumerate(components):
            f.x.array[self._dof] = scale * normals[:, i]
