r"""Sharp-interface theory of tension-driven pearling (Nelson, Powers & Seifert, PRL 74, 3384,
1995): the axisymmetric modes r = R + u cos(kz) of a cylindrical membrane, radius R, bending
rigidity kappa, tension Sigma, C0 = 0, in one Stokes fluid of viscosity eta inside and out.
numpy and scipy.special only (no dolfinx).  Derived in docs/model.md ("Tension-driven pearling");
x = kR, s = Sigma R^2 / kappa throughout.

* Energy at fixed volume, per unit length, to second order in u (the radius shifts by
  -u^2/(4R) to hold the volume):  dE/L = (pi kappa u^2 / (2 R^3)) G(x),
  G = s (x^2 - 1) + x^4 - x^2/2 + 3/2: unstable (G < 0 near x = 0) for s > 3/2.
* Mobility: a normal force density f cos(kz) on the cylinder moves it at
  u_r = (R / eta) Lambda(x) f cos(kz); in an unbounded fluid (the Stokeslet's Fourier-Hankel
  integral) Lambda = -(x/2) d(I1 K1)/dx = I1 K1 + (x/2)(I1 K0 - I0 K1).
  ``mobility_matched`` solves the same problem by Tomotika's method instead (Bessel solutions
  of Stokes inside and outside, velocity and shear stress continuous, the normal stress jumping
  by f), optionally inside a free-slip cylinder wall at r = wall R (the study's domain).
* Rate: f = -(kappa/R^4) G u, so omega = -(kappa / (eta R^3)) Lambda(x) G(x).  kappa -> 0 at
  fixed Sigma: omega = (Sigma / (eta R)) Lambda(x) (1 - x^2), Rayleigh-Tomotika for equal
  viscosities.
"""
import numpy as np
from scipy import optimize, special

THRESHOLD = 1.5  # Sigma R^2 / kappa above which the long modes grow


def energy_factor(x, s):
    """G(x): the mode's energy at fixed volume, dE/L = pi kappa u^2 G / (2 R^3)."""
    x = np.asarray(x, dtype=float)
    return s * (x ** 2 - 1) + x ** 4 - x ** 2 / 2 + 1.5


def mobility(x):
    """Lambda(x) of an unbounded fluid: u_r = (R / eta) Lambda f for a normal force density f."""
    x = np.asarray(x, dtype=float)
    i0, i1, k0, k1 = special.i0(x), special.i1(x), special.k0(x), special.k1(x)
    return i1 * k1 + 0.5 * x * (i1 * k0 - i0 * k1)


def _basis(x, r):
    """Stokes solutions with stream function F(r) sin(kz) (R = eta = 1, k = x): F = r I1, r^2 I0,
    r K1, r^2 K0; rows U, W, sigma_rr, sigma_rz of u_r = U cos, u_z = W sin, the stresses."""
    kr = x * r
    i0, i1, k0, k1 = special.iv(0, kr), special.iv(1, kr), special.kv(0, kr), special.kv(1, kr)
    return np.array([
        [-x * i1, -x * r * i0, -x * k1, -x * r * k0],
        [x * i0, x * r * i1 + 2 * i0, -x * k0, -x * r * k1 + 2 * k0],
        [-2 * x * (kr * i0 - i1) / r, -2 * x * x * r * i1, 2 * x * (kr * k0 + k1) / r, 2 * x * x * r * k1],
        [2 * x * x * i1, 2 * x * (kr * i0 + i1), 2 * x * x * k1, 2 * x * (kr * k0 - k1)]])


def mobility_matched(x, wall=None, viscosity_ratio=1.0):
    """Lambda(x) by matching (Tomotika): inside r I1, r^2 I0 (regular on the axis, viscosity
    ratio lambda = eta_in / eta_out), outside all four; at r = 1 u continuous, shear stress
    continuous, sigma_rr jumps by -f (f = 1); outside, either decay (wall None: no I terms) or
    a free-slip wall at r = wall (u_r = 0, sigma_rz = 0).  Returns u_r(1)."""
    inner = _basis(x, 1.0)[:, :2] * np.array([[1.0], [1.0], [viscosity_ratio], [viscosity_ratio]])
    outer = _basis(x, 1.0) if wall is not None else _basis(x, 1.0)[:, 2:]
    # rows u_r, u_z, sigma_rz, sigma_rr: (in - out) = 0, 0, 0 and f = 1
    rows = np.hstack([inner, -outer])[[0, 1, 3, 2]]
    rhs = np.array([0.0, 0.0, 0.0, 1.0])
    if wall is not None:
        at_wall = _basis(x, wall)[[0, 3]]
        rows = np.vstack([rows, np.hstack([np.zeros((2, 2)), at_wall])])
        rhs = np.concatenate([rhs, [0.0, 0.0]])
    coeff = np.linalg.solve(rows, rhs)
    return float(inner[0] @ coeff[:2])


def growth_rate(x, s, wall=None):
    """omega(x) in units of kappa / (eta R^3); wall: the free-slip wall's radius / R (None:
    unbounded, the closed form)."""
    lam = mobility(x) if wall is None else np.vectorize(lambda y: mobility_matched(y, wall))(x)
    return -lam * energy_factor(x, s)


def fastest(s, wall=None):
    """(x_max, omega_max) of the fastest-growing mode (s > 3/2)."""
    res = optimize.minimize_scalar(lambda y: -growth_rate(y, s, wall), bounds=(1e-3, marginal(s)),
                                   method="bounded", options={"xatol": 1e-8})
    return float(res.x), float(-res.fun)


def marginal(s):
    """x at which G = 0: modes with kR above it decay."""
    return float(np.sqrt(-(s - 0.5) / 2 + np.sqrt(((s - 0.5) / 2) ** 2 + (s - 1.5))))
