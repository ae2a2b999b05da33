"""The initial membrane shapes and the model's unit constants, as plain numpy functions of the
coordinates x (dolfinx's (3, n) layout), read through a coordinates.Coordinates (which axis is z,
what r is): used by the FEM (model.py, simulation.py) and the finite-difference reference
(fd_explicit.py) alike, so neither needs the other's libraries.  No dolfinx here."""
import math

import numpy as np

SQRT2 = math.sqrt(2.0)
AREA_DENSITY = 3.0 / (2.0 * SQRT2)  # a[phi] = AREA_DENSITY eps |grad phi|^2


def helfrich_scale(eps):
    """Factor turning F = \\int Phi^2 into the Canham-Helfrich energy with kappa = 1."""
    return 3.0 / (4.0 * SQRT2 * eps ** 3)


def initial_phi(p, coords):
    """phi_0 = tanh(d / (sqrt2 eps)) of the scene's shape, with an optional seeded radius
    perturbation.  It is a function of the coordinates only, so it is the same on any number of
    ranks."""
    g, ini, eps = p.geometry, p.initial, p.model.eps
    if g.shape == "sphere":
        return tanh_profile(sphere_distance(g.radius, coords), eps)
    if g.shape == "spheres":
        return tanh_profile(chain_distance(chain_centres(g.radii, g.gap, g.neck), g.radii, coords), eps)
    radius_of_z = _perturbed_radius(g, ini) if ini.perturbation > 0.0 else None
    distance = capsule_distance(g.radius, g.length, coords, g.cap, radius_of_z)
    return tanh_profile(distance, eps)


def _perturbed_radius(g, ini):
    """r0 (1 + a sum_k c_k cos(pi k z / L + theta_k)), c_k and theta_k drawn from the seed."""
    rng = np.random.default_rng(ini.seed)
    k = np.arange(1, ini.modes + 1)
    coeff = rng.standard_normal(ini.modes) / math.sqrt(ini.modes)
    phase = rng.uniform(0, 2 * math.pi, ini.modes)

    def radius_of_z(z):
        wave = np.cos(np.pi * np.outer(z, k) / g.length + phase) @ coeff
        return g.radius * (1.0 + ini.perturbation * wave)
    return radius_of_z


def density_function(p, coords, dynamic=False):
    """The polymer density rho(x), decaying from the tube's tip (model.density = "tip"); with
    ``dynamic``, the initial rho (model.density_initial: uniform or the same tip profile)."""
    m, g = p.model, p.geometry
    if dynamic and m.density_initial == "uniform":
        return lambda x: np.full(x.shape[1], m.density_value)
    return lambda x: m.density_value * np.exp(-np.abs(g.length - coords.axial(x)) / m.density_length)


def capsule_distance(radius, tip, coords, cap=True, radius_of_z=None):
    """Signed distance (positive outside) to a tube of ``radius`` along the axis ending at z=tip
    with a hemispherical cap (or, with ``cap=False``, an open tube along the whole axis).

    ``radius_of_z`` (optional) modulates the tube radius along z; the cap keeps the radius the
    tube has where it starts (a distance only approximately, which is all a perturbation needs).
    """
    R = radius_of_z or (lambda z: radius)
    zc = tip - radius

    def d(x):
        z, r = coords.axial(x), coords.radial(x)
        if not cap:
            return r - R(z)
        return np.where(z <= zc, r - R(z), np.sqrt((z - zc) ** 2 + r ** 2) - R(np.minimum(z, zc)))
    return d


def sphere_distance(radius, coords):
    return lambda x: np.sqrt(coords.axial(x) ** 2 + coords.radial(x) ** 2) - radius


def neck_offset(R, neck):
    """Distance from a sphere's centre to the plane in which a neck of radius ``neck`` cuts it."""
    return math.sqrt(R * R - neck * neck)


def chain_length(radii, gap, neck=0.0):
    """Axial extent of spheres of ``radii`` lined up on the axis: ``gap`` between neighbouring
    surfaces, or, with ``neck`` > 0, neighbours overlapping so that they meet in a circle (a neck)
    of that radius (gap ignored)."""
    return chain_centres(radii, gap, neck)[-1] - chain_centres(radii, gap, neck)[0] + radii[0] + radii[-1]


def chain_centres(radii, gap, neck=0.0):
    """z of the centres of such a chain centred on z = 0."""
    z, centres = 0.0, [0.0]
    for R0, R1 in zip(radii[:-1], radii[1:]):
        z += neck_offset(R0, neck) + neck_offset(R1, neck) if neck > 0 else R0 + R1 + gap
        centres.append(z)
    shift = 0.5 * (centres[-1] + radii[-1] - radii[0])   # the extent's middle at z = 0
    return [c - shift for c in centres]


def chain_distance(centres, radii, coords):
    """Signed distance to the union of the spheres (exact outside them and inside each)."""
    def d(x):
        z, r = coords.axial(x), coords.radial(x)
        return np.min([np.sqrt((z - zc) ** 2 + r ** 2) - R for zc, R in zip(centres, radii)], axis=0)
    return d


def tanh_profile(distance, eps):
    return lambda x: np.tanh(distance(x) / (SQRT2 * eps))
