r"""The height modes of a nearly flat membrane in the plane (``geometry.coordinates =
"cartesian2d"``, a ``tube`` with ``cap = false``: the line y = radius across x in [0, L]), and
what equipartition predicts for them: the measurement behind tests/test_noise.py and
results/noise/.

Modes.  The walls x = 0, L are no-flux, so the heights are u(x) = y0 + sum_n a_n cos(q_n x),
q_n = n pi / L.  The height is the enclosed area per unit length, h(x) = \int (1 - phi)/2 dy
(exact for any translated profile), so for n >= 1

    a_n = (2/L) \int h(x) cos(q_n x) dx = -(1/L) \int\int phi cos(q_n x) dx dy,

a linear functional of phi, integrated with the model's lumped rule (the rule its conserved
volume uses).  Tension-free bending energy (kappa/2) \int u''^2 = (kappa/4) L sum_n q_n^4 a_n^2,
so equipartition gives <a_n^2> = 2 kT / (kappa q_n^4 L) -- kT / (kappa q^4 L) per complex
Fourier amplitude of the periodic line, the same law.
"""
import math

import numpy as np
import ufl
from dolfinx import fem


def flat_scene_overrides(length, height, kT, h=0.5, eps=1.0, t_end=0.0, dt=1.0):
    """--set overrides of a flat membrane at mid-height of an L x height plane box (structured mesh)."""
    return ["geometry.coordinates=cartesian2d", "geometry.cap=false", "boundary.base=closed",
            f"geometry.radius={height / 2}", f"geometry.domain_length={length}",
            f"geometry.domain_radius={height}", f"model.eps={eps}", "model.c0=0.0",
            f"mesh.h={h}", f"mesh.h_far={max(h, 2.0)}", "mesh.structured=true",
            f"time.t_end={t_end}", f"time.dt={dt}", f"time.dt_max={max(dt, 1e6)}",
            "time.adaptive=fixed", f"model.kT={kT}",
            "output.pearls=false"]


class HeightModes:
    """a_n of the model's phi for the given mode numbers n (collective)."""

    def __init__(self, model, length, modes):
        self.model, self.length, self.modes = model, length, list(modes)
        phi = ufl.split(model.u)[0]
        x = ufl.SpatialCoordinate(model.mesh)
        self.q = np.array([n * math.pi / length for n in self.modes])
        self._forms = [fem.form(model._lumped(-phi * ufl.cos(q * x[0]) / length)) for q in self.q]

    def __call__(self):
        return np.array([self.model.assemble(f) for f in self._forms])


def equipartition(kT, kappa, q, length):
    """<a_n^2> of the cosine modes: 2 kT / (kappa q^4 L)."""
    return 2.0 * kT / (kappa * np.asarray(q) ** 4 * length)


def backward_euler_factor(lag1):
    """Backward Euler's stationary variance over the exact one, 2 / (2 + lambda dt), for a mode
    whose step-to-step correlation is r = 1 / (1 + lambda dt)."""
    lam_dt = 1.0 / np.asarray(lag1) - 1.0
    return 2.0 / (2.0 + lam_dt)


def lag1_correlation(series):
    """Step-to-step correlation of each column of a (steps, modes) series."""
    a = np.asarray(series) - np.mean(series, axis=0)
    return np.sum(a[1:] * a[:-1], axis=0) / np.sum(a * a, axis=0)


def prepared_mode_phi(y0, amplitude, q, eps):
    """phi of the membrane y = y0 + amplitude cos(q x) (tanh of the vertical distance: the
    profile relaxation makes it the discrete one)."""
    def phi(x):
        return np.tanh((x[1] - y0 - amplitude * np.cos(q * x[0])) / (math.sqrt(2.0) * eps))
    return phi
