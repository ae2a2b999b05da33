"""Comparing solutions across discretisations (numpy + h5py + matplotlib.tri, no dolfinx).

* ``read_run_phi(run_dir)``: the last (or a given) phi of a FEM run, with the mesh (vertex
  coordinates and triangles) that step was written on (through runio).
* ``interpolate(src, points)``: a P1 field (points, cells, values) evaluated at other points
  (piecewise linear on the source triangles, so exact for P1; points outside the source's
  hull, e.g. the half-cell strip a cell-centred lattice leaves at the boundary, are clipped
  into its bounding box, which is the constant extension the no-flux boundary implies).
* ``l2_axisym(points, cells, u)``: the axisymmetric L2 norm sqrt(int u^2 2 pi r) with the
  lumped vertex rule the FEM's mass terms use (cell-centroid 2 pi r).
"""
import math

import matplotlib.tri as mtri
import numpy as np

from . import runio


def read_run_phi(run_dir, t=None):
    """(points (n, 2), cells (m, 3), phi (n,), t) of a FEM run: the last stored time, or the
    stored time closest to ``t``, on the mesh that step was written on (runio)."""
    output = runio.RunOutput(run_dir)
    frame = output.read(output.nearest(t))
    return frame.points, frame.cells, frame.values, frame.t


def interpolate(src_points, src_cells, src_values, points):
    """The P1 interpolant of (src_points, src_cells, src_values) at ``points`` (n, 2)."""
    tri = mtri.Triangulation(src_points[:, 0], src_points[:, 1], src_cells)
    lo, hi = src_points.min(axis=0), src_points.max(axis=0)
    q = np.clip(points[:, :2], lo, hi)
    out = np.asarray(mtri.LinearTriInterpolator(tri, src_values)(q[:, 0], q[:, 1]).filled(np.nan))
    if np.isnan(out).any():  # on a hull edge in floating point: nudge inwards
        bad = np.isnan(out)
        c = src_points.mean(axis=0)
        qq = q[bad] + 1e-9 * (c - q[bad])
        out[bad] = mtri.LinearTriInterpolator(tri, src_values)(qq[:, 0], qq[:, 1]).filled(np.nan)
    return out


def lumped_weights(points, cells):
    """Vertex masses of int (.) 2 pi r with the vertex rule and the cell-centroid radius."""
    p = points[cells]                                   # (m, 3, 2)
    area = 0.5 * np.abs((p[:, 1, 0] - p[:, 0, 0]) * (p[:, 2, 1] - p[:, 0, 1])
                        - (p[:, 2, 0] - p[:, 0, 0]) * (p[:, 1, 1] - p[:, 0, 1]))
    r_c = p[:, :, 1].mean(axis=1)
    w = np.zeros(len(points))
    np.add.at(w, cells.ravel(), np.repeat(2 * math.pi * r_c * area / 3.0, 3))
    return w


def l2_axisym(points, cells, u):
    return float(np.sqrt(np.sum(lumped_weights(points, cells) * u * u)))
