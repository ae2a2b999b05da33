"""Lagrangian markers on the membrane, moved with the computed velocity (issue 16 §3): the
local stretching of a flowing membrane measured along it, independently of the tension that
is meant to prevent it.

The markers start on the phi = 0 contour of a body star-shaped about a point of the axis (a
sphere, an ellipsoid: one marker per ray, theta from 0 to pi) and move as material points,
X <- X + dt u(X) with the step's velocity (explicit Euler on the backward-Euler velocity; first
order in dt).  Between neighbours the membrane is a band of a cone, area
pi (r_i + r_i+1) |X_i+1 - X_i|: its change is the local area strain the inextensibility holds
at zero.  The markers follow u only; the diffusive mobility moves the phi = 0 contour across
them, which ``phi_at`` shows.  Serial only (the tests' and the study's small runs)."""
import math

import numpy as np

from . import compat


class MembraneMarkers:
    def __init__(self, model, n, centre_z=0.0, r_max=None):
        if model.mesh.comm.size > 1:
            raise NotImplementedError("membrane markers are serial")
        self.model = model
        x = model.mesh.geometry.x
        # a body cut by the base z = 0 (a mirror plane) is a half: theta up to pi/2
        theta = np.linspace(0.0, math.pi / 2 if centre_z <= x[:, 0].min() + 1e-12 else math.pi, n)
        r_max = r_max or 0.95 * min(x[:, 1].max(), x[:, 0].max() - centre_z)
        rho = np.linspace(1e-6, r_max, 2000)
        phi = self._field("phi")
        self.X = np.zeros((n, 2))
        for k, t in enumerate(theta):
            ray = np.column_stack([centre_z + rho * math.cos(t), rho * math.sin(t), 0 * rho])
            v = compat.evaluate_at_points(phi, ray)[:, 0]
            j = int(np.argmax(v > 0))  # the first crossing outwards
            s = rho[j - 1] + (rho[j] - rho[j - 1]) * (-v[j - 1]) / (v[j] - v[j - 1])
            self.X[k] = centre_z + s * math.cos(t), s * math.sin(t)
        self.X[0, 1] = 0.0  # the pole lies on the axis
        if theta[-1] == math.pi:
            self.X[-1, 1] = 0.0
        self.areas0 = self.band_areas()

    def _field(self, name):
        return self.model.u.sub(self.model.field_names.index(name)).collapse()

    def _points(self):
        return np.column_stack([self.X, np.zeros(len(self.X))])

    def advance(self, dt):
        """Move the markers over a step of dt with the velocity of the model's current state."""
        u = compat.evaluate_at_points(self._field("velocity"), self._points())
        self.X += dt * u[:, :2]
        self.X[:, 1] = np.maximum(self.X[:, 1], 0.0)

    def band_areas(self):
        z, r = self.X[:, 0], self.X[:, 1]
        return math.pi * (r[1:] + r[:-1]) * np.hypot(np.diff(z), np.diff(r))

    def stretching(self):
        """Each band's relative area change since the start."""
        return self.band_areas() / self.areas0 - 1.0

    def phi_at(self):
        return compat.evaluate_at_points(self._field("phi"), self._points())[:, 0]


class ContourModes:
    """The phi = 0 contour of a near-sphere centred on the axis at z = 0, r(x) on the rays of an
    n-point Gauss-Legendre rule in x = cos(theta), and its Legendre amplitudes
    a_l = (2l+1)/2 int_{-1}^{1} (r(x)/R - 1) P_l(x) dx (r = R (1 + sum a_l P_l)).  The crossing
    is found on each ray between 0.8 R and 1.2 R at R/2000 and interpolated linearly (phi is P1,
    so linear along a ray within a cell).  Serial, as the markers."""

    def __init__(self, model, R, n=48, samples=801):
        if model.mesh.comm.size > 1:
            raise NotImplementedError("contour modes are serial")
        self.model, self.R = model, R
        self.x, self.weights = np.polynomial.legendre.leggauss(n)
        self.rho = np.linspace(0.8 * R, 1.2 * R, samples)
        sin = np.sqrt(1 - self.x ** 2)
        self.points = np.concatenate([np.column_stack([self.rho * c, self.rho * s, 0 * self.rho])
                                      for c, s in zip(self.x, sin)])

    def radii(self):
        return first_crossings(self.model, self.points, len(self.x), self.rho)

    def amplitudes(self, ells):
        d = self.radii() / self.R - 1.0
        return {l: (2 * l + 1) / 2 * float(np.sum(self.weights * d * legendre(l, self.x))) for l in ells}


class TubeContourModes:
    """The phi = 0 contour r(z) of a near-cylinder r = R + sum u_n cos(n pi z / L) on [0, L]
    (mirror ends), on n vertical lines at the midpoints z_j = (j + 1/2) L / n, and its cosine
    amplitudes u_n = (2/n) sum_j (r(z_j) - R) cos(n pi z_j / L) (exact for the modes below n).
    The crossing is searched between 0.8 R and 1.2 R, as ContourModes'.  Serial."""

    def __init__(self, model, R, length, n=64, samples=801):
        if model.mesh.comm.size > 1:
            raise NotImplementedError("contour modes are serial")
        self.model, self.R, self.length = model, R, length
        self.z = (np.arange(n) + 0.5) * length / n
        self.rho = np.linspace(0.8 * R, 1.2 * R, samples)
        self.points = np.concatenate([np.column_stack([np.full_like(self.rho, z), self.rho, 0 * self.rho])
                                      for z in self.z])

    def amplitudes(self, modes):
        d = first_crossings(self.model, self.points, len(self.z), self.rho) - self.R
        return {m: 2.0 / len(self.z) * float(np.sum(d * np.cos(m * math.pi * self.z / self.length))) for m in modes}


def first_crossings(model, points, n_lines, rho):
    """Where phi first turns positive outwards along each of n_lines lines of points at the
    distances rho (phi is P1: linear along a line within a cell, so interpolated linearly)."""
    phi = model.u.sub(0).collapse()
    v = compat.evaluate_at_points(phi, points)[:, 0].reshape(n_lines, len(rho))
    j = np.argmax(v > 0, axis=1)
    k = np.arange(n_lines)
    lo, hi = v[k, j - 1], v[k, j]
    return rho[j - 1] + (rho[j] - rho[j - 1]) * (-lo) / (hi - lo)


def legendre(ell, x):
    """P_l(x)."""
    return np.polynomial.legendre.legval(x, [0] * ell + [1])
