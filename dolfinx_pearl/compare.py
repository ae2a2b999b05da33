"""Comparing solutions across discretisations (numpy + h5py + matplotlib.tri, no dolfinx).

* ``read_run_phi(run_dir)``: the last (or a given) phi of a FEM run, with the mesh (vertex
  coordinates and triangles) that step was written on (through runio).
* ``interpolate(src, points)``: a P1 field (points, cells, values) evaluated at other points
  (piecewise linear on the source triangles, so exact for P1; points outside the source's
  hull, e.g. the half-cell strip a cell-centred lattice leaves at the boundary, are clipped
  into its bounding box, which is the constant extension the no-flux boundary implies).
* ``l2_norm(points, cells, u, coords)``: the L2 norm sqrt(int u^2 w) in the run's coordinates
  (axisymmetric: w = 2 pi r) with the lumped vertex rule the FEM's mass terms use (the weight
  at each cell's centroid; coordinates.Coordinates.vertex_weights).
"""
import matplotlib.tri as mtri
import numpy as np

from . import runio
from .coordinates import AXISYMMETRIC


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


def l2_norm(points, cells, u, coords=AXISYMMETRIC):
    return float(np.sqrt(np.sum(coords.vertex_weights(points, cells) * u * u)))
