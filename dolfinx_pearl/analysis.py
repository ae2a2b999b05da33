"""Shape analysis of a pearling tube from nodal phase-field data (numpy only).

Coordinates are those of the meridional half-plane: ``z`` along the axis (base/reservoir at
small z, tip at large z), ``r >= 0`` from the axis, taken from the points by a
coordinates.Coordinates (``coords``, axisymmetric by default).  phi < level is inside the tube, the
membrane is the ``phi == level`` contour.

Pipeline, cheap enough to run every step (~10 ms for 1e5 vertices)::

    prof = membrane_profile(points, phi, cells=cells)   # r(z) + exact P1 contour
    pa = find_pearls(prof, t=t)                          # pearls, necks, pinch-off
    order = pearl_order(history_of_pa)                   # did pearls appear tip first?

With dolfinx pass *matching* orderings: ``points = V.tabulate_dof_coordinates()``,
``cells = V.dofmap.list`` and ``phi = u.x.array`` for a P1 space ``V`` (the geometry dofmap
is ordered differently from the function's dofs).  The analysis is serial; in parallel each rank
reduces its own cells to a ``MembranePart`` (and its owned ``axis_vertices``), and one rank
takes the profile of them all (``merge_parts``, ``profile_of_parts``): pearls.membrane_profile.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, is_dataclass
from typing import List, Optional, Sequence, Tuple

import numpy as np

from .coordinates import AXISYMMETRIC

__all__ = ["Profile", "PearlAnalysis", "PearlOrder", "membrane_profile", "find_pearls",
           "pearl_order", "analyse", "to_dict", "pearl_analysis_from_dict"]


# --------------------------------------------------------------------------- data classes
@dataclass
class Profile:
    """Membrane profile ``r(z)`` at stations ``z`` and the contour it was taken from.

    ``r[i]`` is the outermost radius of the contour at ``z[i]``; 0 where the whole column is
    outside (beyond the tip, pinched neck); the largest r of the mesh where the whole column
    is inside.  ``segments`` is ``(s, 2, 2)``: ``segments[k] = [[z0, r0], [z1, r1]]``.
    From a 3D field (``membrane_profile_3d``) ``r`` is the average over azimuth, ``segments``
    its polyline and ``spread`` the non-axisymmetry: max - min of r over azimuth at each z.
    """
    z: np.ndarray
    r: np.ndarray
    segments: np.ndarray
    spread: Optional[np.ndarray] = None  # 3D: max - min of r over azimuth at each station

    @property
    def z_tip(self) -> Optional[float]:
        """Largest z of the membrane (tip of the cap); None without a membrane."""
        if len(self.segments):
            return float(self.segments[:, :, 0].max())
        inside = np.flatnonzero(self.r > 0)
        return float(self.z[inside[-1]]) if inside.size else None

    def mirrored_segments(self) -> np.ndarray:
        """Contour plus its mirror image r -> -r, for plotting the full meridional shape."""
        return np.concatenate([self.segments, self.segments * np.array([1.0, -1.0])])

    def to_dict(self, include_segments: bool = True) -> dict:
        return to_dict(self, include_segments=include_segments)


@dataclass
class PearlAnalysis:
    """Pearls and necks of one snapshot; lists are ``(z, r)`` ordered from the tip.

    ``necks`` are the minima between consecutive pearls, plus the neck between the base-most
    pearl and the tube behind it when r dips there below the tube by the threshold.
    ``first_pearl_neck_ratio`` = radius of the tip-most pearl / smallest radius between it and
    the next pearl (or the base when it is alone): ``inf`` when that neck has pinched off.
    ``gaps`` are the z-intervals ``(z_start, z_end)`` of stations between base and tip where
    the tube has pinched (r == 0), also ordered from the tip.
    """
    pearls: List[Tuple[float, float]] = field(default_factory=list)
    necks: List[Tuple[float, float]] = field(default_factory=list)
    n_pearls: int = 0
    min_neck_radius: Optional[float] = None
    connected: bool = False
    first_pearl_neck_ratio: Optional[float] = None
    largest_pearl_radius: Optional[float] = None
    smallest_pearl_radius: Optional[float] = None
    z_tip: Optional[float] = None
    tube_radius: float = 0.0
    threshold: float = 0.0
    gaps: List[Tuple[float, float]] = field(default_factory=list)
    t: Optional[float] = None

    def to_dict(self) -> dict:
        return to_dict(self)


@dataclass
class PearlOrder:
    """Order of appearance: ``appeared[k] = (t, z, distance_from_tip)`` at first sight.

    ``tip_first``: at least one pearl appeared, and each pearl appeared further from the tip
    than every earlier one (pearls first seen in the same snapshot are taken tip first).
    """
    appeared: List[Tuple[float, float, float]] = field(default_factory=list)
    tip_first: bool = False

    def to_dict(self) -> dict:
        return to_dict(self)


# --------------------------------------------------------------------------- profile
@dataclass
class MembranePart:
    """What the profile needs from the cells of one part of a mesh (a rank's own cells, or all
    of them): the membrane's (z, r) segments (2D: the P1 contour; 3D: the chords of the crossed
    tetrahedra, with each chord's azimuth in ``theta``), the edge lengths of the crossed cells
    (their median is the station spacing h), the edge lengths of a sample of every cell (h
    when no cell is crossed) and the part's z and r ranges.  O(membrane), not O(mesh): the
    parts of all ranks, concatenated by ``merge_parts``, give the profile of the whole field
    (with ``axis_vertices`` of each part), exactly as the whole field would."""
    segments: np.ndarray
    edges: np.ndarray
    sample: np.ndarray
    z_range: Tuple[float, float]
    r_range: Tuple[float, float]
    theta: Optional[np.ndarray] = None

    @property
    def h(self) -> float:
        lengths = self.edges if len(self.edges) else self.sample
        return float(np.median(lengths)) if len(lengths) else 0.0


def membrane_part(points, phi, cells, level: float = 0.0, coords=AXISYMMETRIC,
                  stride: Optional[int] = None) -> MembranePart:
    """The MembranePart of P1 values ``phi`` on the simplices ``cells`` (triangles, or
    tetrahedra in 3D) over ``points`` (n, gdim).  ``stride``: every stride-th cell goes into
    the sample (default: about 10 000 cells)."""
    pts = np.asarray(points, dtype=float)
    phi = np.asarray(phi, dtype=float).ravel()
    cells = np.asarray(cells, dtype=np.intp).reshape(-1, coords.gdim + 1)
    zr = coords.profile_points(pts) if len(pts) else np.zeros((0, 2))
    if coords.gdim == 3:
        segments, theta, crossed = _chords_3d(pts, phi, cells, level, coords)
        lengths, at = _edges_3d, pts
    else:
        segments, crossed = _contour(zr, phi, cells, level)
        theta, lengths, at = None, _edges_2d, zr
    # the sample only where nothing is crossed (h of a field without a membrane): a part with
    # the membrane sends none, so a rank sends O(membrane)
    sample = cells[::stride or max(1, len(cells) // 10000)] if not len(crossed) else cells[:0]
    edges, sample_edges = lengths(at, crossed), lengths(at, sample)
    ranges = [(float(c.min()), float(c.max())) if len(c) else (math.inf, -math.inf) for c in zr.T]
    return MembranePart(segments, edges, sample_edges, ranges[0], ranges[1], theta)


def merge_parts(parts: Sequence[MembranePart]) -> MembranePart:
    """One MembranePart of several (the ranks' parts of one field)."""
    def cat(name):
        return np.concatenate([getattr(p, name) for p in parts])
    theta = cat("theta") if parts[0].theta is not None else None
    return MembranePart(cat("segments"), cat("edges"), cat("sample"),
                        (min(p.z_range[0] for p in parts), max(p.z_range[1] for p in parts)),
                        (min(p.r_range[0] for p in parts), max(p.r_range[1] for p in parts)), theta)


def axis_vertices(zr, phi, r_min: float, h: float):
    """(z, phi) of the vertices on the axis: within h/2 of the smallest r of the whole mesh
    (``r_min``).  ``zr``: (z, r) of the vertices (each vertex once over all parts)."""
    on_axis = zr[:, 1] <= r_min + 0.5 * h
    return zr[on_axis, 0], np.asarray(phi, dtype=float).ravel()[on_axis]


def membrane_profile(points, phi, z_bins=None, cells=None, level: float = 0.0,
                     coords=AXISYMMETRIC) -> Profile:
    """Membrane profile r(z) from P1 nodal values.

    points: (n, 2) or (n, 3) vertex coordinates of a meridional section, (z, r) =
    (coords.axial, coords.radial) of them; phi: (n,) nodal values;
    cells: optional (m, 3) triangles.  With cells the contour is the exact ``phi == level``
    line of the P1 interpolant (marching triangles), so unstructured meshes need no
    resampling.  Without cells, a tensor-product point set is used as is, and scattered points
    are binned onto a regular grid of about their mean spacing first (nearest-vertex
    averaging: accurate to about one spacing; pass cells when you have them).
    z_bins: None (stations spaced by the median edge length of the triangles the contour
    crosses, i.e. the resolution at the membrane, over the z-range of the data), an int
    (number of stations over that range), or an array of station positions.
    From a 3D field (tetrahedra): ``membrane_profile_3d``.
    """
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] < 2:
        raise ValueError("points must be (n, 2) or (n, 3)")
    if coords.gdim == 3:
        return membrane_profile_3d(pts, phi, cells, z_bins=z_bins, level=level, coords=coords)
    phi = np.asarray(phi, dtype=float).ravel()
    if phi.shape[0] != pts.shape[0]:
        raise ValueError(f"{phi.shape[0]} phi values for {pts.shape[0]} points")
    if cells is None:
        grid, phi, cells = _to_grid(coords.profile_points(pts), phi)
        pts, coords = grid, AXISYMMETRIC  # the grid is in (z, r) already
    return _whole_field_profile(pts, phi, cells, z_bins, level, coords)


def membrane_profile_3d(points, phi, cells, z_bins=None, level: float = 0.0, coords=None,
                        sectors=None) -> Profile:
    """The profile of a 3D P1 field on tetrahedra ``cells`` (points (n, 3), coordinates a
    coordinates.Cartesian3D): r(z) averaged over azimuth, and its spread over azimuth.

    phi is linear in a tetrahedron, so the membrane there is a plane polygon through the
    crossings of its edges; every chord between two crossings lies on it.  The chords are taken
    to (z, r) and grouped by azimuth into ``sectors`` (default 8 over the quarter, 32 over the
    full body); in each the outermost r at each station is the 2D rule's (``_outermost``;
    a sector without a crossing takes the other sectors' mean, a station without any the axis
    rule), so r(z, sector) is that sector's meridional profile.  z_bins as for membrane_profile."""
    if cells is None:
        raise ValueError("a 3D profile needs the tetrahedra (cells)")
    return _whole_field_profile(points, phi, cells, z_bins, level, coords, sectors)


def _whole_field_profile(points, phi, cells, z_bins, level, coords, sectors=None):
    part = membrane_part(points, phi, cells, level, coords)
    zr = coords.profile_points(points)
    axis = axis_vertices(zr, phi, part.r_range[0], part.h)
    return profile_of_parts(part, axis, z_bins=z_bins, level=level, coords=coords, sectors=sectors)


def profile_of_parts(part: MembranePart, axis, z_bins=None, level: float = 0.0,
                     coords=AXISYMMETRIC, sectors=None) -> Profile:
    """The profile of a whole field from its MembranePart (all parts merged) and its axis
    vertices ``axis = (z, phi)`` (axis_vertices of each part, concatenated)."""
    h = part.h
    za, pa = (np.asarray(a, dtype=float) for a in axis)
    order = np.lexsort((pa, za))  # by z (ties by phi): the same whatever order the parts came in
    za, pa = za[order], pa[order]
    zs = _stations(z_bins, part.z_range[0], part.z_range[1], h)
    if z_bins is None:  # a pinch narrower than the station spacing must still be seen
        zs = np.union1d(zs, _axis_pinch_stations(za, pa, level))
    if coords.gdim == 3:
        return _profile_3d(part, za, pa, zs, level, coords, sectors)
    r = _outermost(part.segments, zs)
    missing = r < 0
    if missing.any():  # no contour in the column: all inside or all outside, ask the axis
        inside = np.interp(zs[missing], za, pa) < level
        r[missing] = np.where(inside, part.r_range[1], 0.0)
    return Profile(z=zs, r=r, segments=part.segments)


def _profile_3d(part, za, pa, zs, level, coords, sectors):
    """r(z, sector) from the chords (membrane_profile_3d), averaged over the sectors."""
    quarter = getattr(coords, "symmetry", "full") == "quarter"
    sectors = sectors or (8 if quarter else 32)
    lo, width = (0.0, 0.5 * math.pi) if quarter else (-math.pi, 2.0 * math.pi)
    sector = np.clip(((part.theta - lo) / width * sectors).astype(np.intp), 0, sectors - 1)
    r = np.empty((sectors, len(zs)))
    for k in range(sectors):
        r[k] = _outermost(part.segments[sector == k], zs)
    missing = r < 0
    found = (~missing).sum(axis=0)
    if missing.any():  # a sector the chords miss (a station on the domain's end): the others' mean
        others = np.where(missing, 0.0, r).sum(axis=0) / np.maximum(found, 1)
        inside = np.interp(zs, za, pa) < level  # no crossing in any sector: ask the axis
        column = np.where(found > 0, others, np.where(inside, part.r_range[1], 0.0))
        r = np.where(missing, column, r)
    mean = r.mean(axis=0)
    return Profile(z=zs, r=mean, segments=_polyline(zs, mean), spread=r.max(axis=0) - r.min(axis=0))


def _chords_3d(points, phi, cells, level, coords):
    """The (z, r) chords between the level crossings of each crossed tetrahedron's edges, each
    chord's azimuth (at its midpoint) and the crossed cells."""
    pc = phi[cells]
    n_in = (pc < level).sum(axis=1)
    c = cells[(n_in > 0) & (n_in < 4)]
    if not len(c):
        return np.zeros((0, 2, 2)), np.zeros(0), c
    edges = [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)]
    xs, ok = [], []
    for a, b in edges:
        pa, pb = phi[c[:, a]], phi[c[:, b]]
        crossed = (pa < level) != (pb < level)
        t = (level - pa) / np.where(crossed, pb - pa, 1.0)
        xs.append(points[c[:, a]] + t[:, None] * (points[c[:, b]] - points[c[:, a]]))
        ok.append(crossed)
    xs, ok = np.stack(xs, axis=1), np.stack(ok, axis=1)       # (k, 6, 3), (k, 6)
    pairs = [(i, j) for i in range(6) for j in range(i + 1, 6)]
    ends = []
    for i, j in pairs:
        both = ok[:, i] & ok[:, j]
        ends.append(np.stack([xs[both, i], xs[both, j]], axis=1))
    ends = np.concatenate(ends)                               # (s, 2, 3)
    mid = ends.mean(axis=1).T
    flat = ends.reshape(-1, 3).T
    chords = np.column_stack([coords.axial(flat), coords.radial(flat)]).reshape(-1, 2, 2)
    return chords, coords.azimuth(mid), c


def _edges_3d(points, cells):
    """Lengths of the edges (0-1, 1-2, 2-3, 3-0) of each tetrahedron."""
    e = points[cells] - points[np.roll(cells, -1, axis=1)]
    return np.linalg.norm(e, axis=-1).ravel()


def _edges_2d(pts, cells):
    """Lengths of the three edges of each triangle."""
    e = pts[cells] - pts[np.roll(cells, -1, axis=1)]
    return np.hypot(e[..., 0], e[..., 1]).ravel()


def _polyline(z, r):
    """(z, r) segments between consecutive stations, where the profile is off the axis."""
    keep = (r[:-1] > 0) | (r[1:] > 0)
    a = np.column_stack([z[:-1], r[:-1]])[keep]
    b = np.column_stack([z[1:], r[1:]])[keep]
    return np.stack([a, b], axis=1) if len(a) else np.zeros((0, 2, 2))


def _contour(pts, phi, cells, level):
    """Marching triangles: (s, 2, 2) segments and the crossed cells."""
    pc = phi[cells]
    inside = pc < level
    n_in = inside.sum(axis=1)
    mixed = (n_in == 1) | (n_in == 2)
    c, p, ins = cells[mixed], pc[mixed], inside[mixed]
    nxt = [1, 2, 0]
    cross = ins != ins[:, nxt]                       # exactly two crossed edges per cell
    pb = p[:, nxt]
    t = (level - p) / np.where(cross, pb - p, 1.0)   # signs differ on crossed edges: no 0/0
    xa, xb = pts[c], pts[c[:, nxt]]                  # (k, 3, 2) edge ends
    x = xa + t[..., None] * (xb - xa)
    rows, cols = np.nonzero(cross)
    return x[rows, cols].reshape(-1, 2, 2), c


def _stations(z_bins, zmin, zmax, h):
    """Station positions: given array, given count, or spacing ~h over [zmin, zmax]."""
    if z_bins is not None and np.ndim(z_bins) > 0:
        return np.sort(np.asarray(z_bins, dtype=float))
    if z_bins is None:
        n = int(math.ceil((zmax - zmin) / h)) + 1 if h > 0 else 2
    else:
        n = int(z_bins)
    return np.linspace(zmin, zmax, max(n, 2))


def _outermost(segments, zs):
    """Largest contour radius at each station (-1 where no segment spans the station)."""
    out = np.full(zs.shape, -1.0)
    if not len(segments):
        return out
    (z0, r0), (z1, r1) = segments[:, 0].T, segments[:, 1].T
    i0 = np.searchsorted(zs, np.minimum(z0, z1), side="left")
    i1 = np.searchsorted(zs, np.maximum(z0, z1), side="right")
    cnt = np.maximum(i1 - i0, 0)
    seg = np.repeat(np.arange(len(segments)), cnt)
    st = np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt) + np.repeat(i0, cnt)
    dz = (z1 - z0)[seg]
    flat = dz == 0
    s = (zs[st] - z0[seg]) / np.where(flat, 1.0, dz)
    val = np.where(flat, np.maximum(r0, r1)[seg], r0[seg] + s * (r1 - r0)[seg])
    order = np.lexsort((val, st))                    # by station, then radius: last = max
    st, val = st[order], val[order]
    last = np.r_[st[1:] != st[:-1], True]
    out[st[last]] = val[last]
    return out


def _axis_pinch_stations(za, pa, level):
    """Middle of every interval where phi on the axis is outside between two inside parts
    (a pinched neck), from the linear crossings of the axis vertices (za sorted)."""
    pa = pa - level
    out = np.flatnonzero((pa[:-1] < 0) & (pa[1:] >= 0))       # inside -> outside, going +z
    back = np.flatnonzero((pa[:-1] >= 0) & (pa[1:] < 0))      # outside -> inside
    mids = []
    for i in out:
        j = back[back > i]
        if j.size:
            j = j[0]
            z_out = za[i] + pa[i] / (pa[i] - pa[i + 1]) * (za[i + 1] - za[i])
            z_in = za[j] + pa[j] / (pa[j] - pa[j + 1]) * (za[j + 1] - za[j])
            mids.append(0.5 * (z_out + z_in))
    return np.array(mids)


def _to_grid(pts, phi):
    """(points, phi, cells) of a tensor grid: the data's own grid if it is one, else binned."""
    z, r = pts[:, 0], pts[:, 1]
    n = len(z)
    zu, zi = _unique_coords(z)
    ru, ri = _unique_coords(r)
    if len(zu) * len(ru) == n and len(zu) > 1 and len(ru) > 1:
        flat = ri * len(zu) + zi
        if np.bincount(flat, minlength=n).max() == 1:   # every grid node exactly once
            grid = np.empty(n)
            grid[flat] = phi
            return _grid_points(zu, ru), grid, _grid_cells(len(zu), len(ru))
    # Scattered: bin onto a grid with about one vertex per node, fill empty nodes.
    lz, lr = np.ptp(z), np.ptp(r)
    h = math.sqrt(lz * lr / n) if lz > 0 and lr > 0 else max(lz, lr) / max(n - 1, 1)
    nz, nr = max(2, int(round(lz / h)) + 1), max(2, int(round(lr / h)) + 1)
    zg, rg = np.linspace(z.min(), z.max(), nz), np.linspace(r.min(), r.max(), nr)
    iz = np.rint((z - zg[0]) / (zg[1] - zg[0])).astype(np.intp)
    ir = np.rint((r - rg[0]) / (rg[1] - rg[0])).astype(np.intp)
    flat = ir * nz + iz
    count = np.bincount(flat, minlength=nz * nr)
    total = np.bincount(flat, weights=phi, minlength=nz * nr)
    with np.errstate(invalid="ignore", divide="ignore"):
        grid = (total / count).reshape(nr, nz)
    _fill_nan(grid)
    return _grid_points(zg, rg), grid.ravel(), _grid_cells(nz, nr)


def _unique_coords(x):
    """Unique values of x up to round-off, and the index of each entry among them."""
    scale = max(np.ptp(x), 1e-300)
    key = np.rint((x - x.min()) / (1e-9 * scale)).astype(np.int64)
    keys, inv = np.unique(key, return_inverse=True)
    return np.bincount(inv, weights=x) / np.bincount(inv), inv


def _grid_points(zg, rg):
    zz, rr = np.meshgrid(zg, rg)            # node (ir, iz) -> index ir * nz + iz
    return np.column_stack([zz.ravel(), rr.ravel()])


def _grid_cells(nz, nr):
    """Two triangles per grid square (same diagonal everywhere)."""
    v00 = (np.arange(nr - 1)[:, None] * nz + np.arange(nz - 1)[None, :]).ravel()
    v01, v10 = v00 + 1, v00 + nz
    v11 = v10 + 1
    return np.concatenate([np.column_stack([v00, v01, v11]), np.column_stack([v00, v11, v10])])


def _fill_nan(grid):
    """Fill empty bins by repeated averaging of their filled 4-neighbours (in place)."""
    for _ in range(sum(grid.shape)):
        bad = np.isnan(grid)
        if not bad.any():
            return
        pad = np.pad(grid, 1, constant_values=np.nan)
        nb = np.stack([pad[:-2, 1:-1], pad[2:, 1:-1], pad[1:-1, :-2], pad[1:-1, 2:]])
        cnt = (~np.isnan(nb)).sum(axis=0)
        fill = bad & (cnt > 0)
        grid[fill] = np.nansum(nb, axis=0)[fill] / cnt[fill]


# --------------------------------------------------------------------------- pearls
def find_pearls(profile: Profile, min_prominence: float = 0.05, *, relative: bool = True,
                tube_radius: Optional[float] = None, pinch_radius: float = 0.0,
                t: Optional[float] = None) -> PearlAnalysis:
    """Pearls (maxima of r(z)) and necks (minima between them) with a prominence threshold.

    A maximum is a pearl only if r rises to it by more than the threshold coming from the base
    side (from a neck, or from the tube behind) and falls by more than it on the tip side (a
    neck or the cap).  So the cap of a straight tube is no pearl; a tip bulge wider than the
    tube behind it is one, and so is the tip segment once a neck deeper than the threshold
    cuts it off from the tube; mesh noise below the threshold makes none.
    Threshold: ``min_prominence * tube_radius`` if ``relative`` else ``min_prominence`` (a
    length); ``tube_radius`` defaults to the median r over the stations inside the tube.
    Stations with ``r <= pinch_radius`` count as pinched (gaps, ``connected = False``).
    The scan starts at the first station with r > pinch_radius (the tube's base end).
    """
    z = np.asarray(profile.z, dtype=float)
    r = np.asarray(profile.r, dtype=float)
    body = np.flatnonzero(r > pinch_radius)
    if body.size == 0:
        return PearlAnalysis(tube_radius=float(tube_radius or 0.0), t=t)
    if tube_radius is None:
        tube_radius = float(np.median(r[body]))
    thr = float(min_prominence) * tube_radius if relative else float(min_prominence)
    lo, hi = int(body[0]), int(body[-1])

    gaps = [(float(z[lo + a]), float(z[lo + b - 1]))
            for a, b in _runs(r[lo:hi + 1] <= pinch_radius)][::-1]
    mins, maxs = _zigzag(r[lo:], thr)
    mins, maxs = [i + lo for i in mins], [i + lo for i in maxs]

    band = 0.25 * thr             # pearl/neck position: centre of the top/bottom band
    last = len(r) - 1
    pearls = []
    for k, i in enumerate(maxs):
        a = mins[k]
        b = mins[k + 1] if k + 1 < len(mins) else last
        pearls.append((_band_centre(z, r, i, a, b, r[i] - band, above=True), float(r[i])))
    necks = []
    for k, i in enumerate(mins[:len(maxs)]):
        a = maxs[k - 1] if k > 0 else lo
        if k == 0 and not r[lo:i + 1].max() - r[i] > thr:
            continue              # base end of the scan, not a dip below the tube behind
        necks.append((_band_centre(z, r, i, a, maxs[k], r[i] + band, above=False), float(r[i])))
    pearls.reverse()
    necks.reverse()

    ratio = None
    if maxs:
        join = float(r[mins[len(maxs) - 1]])            # lowest r on the tip pearl's base side
        ratio = pearls[0][1] / join if join > 0 else math.inf
    radii = [p[1] for p in pearls]
    return PearlAnalysis(
        pearls=pearls, necks=necks, n_pearls=len(pearls),
        min_neck_radius=min(nk[1] for nk in necks) if necks else None,
        connected=not gaps, first_pearl_neck_ratio=ratio,
        largest_pearl_radius=max(radii) if radii else None,
        smallest_pearl_radius=min(radii) if radii else None,
        z_tip=profile.z_tip, tube_radius=float(tube_radius), threshold=thr, gaps=gaps, t=t)


def _runs(mask):
    """(start, stop) index pairs of the runs of True in a boolean array."""
    d = np.diff(np.r_[0, mask.astype(np.int8), 0])
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist()))


def _zigzag(v, thr):
    """Confirmed minima and maxima of v, alternating, each swing larger than thr.

    Hysteresis scan from the base (index 0): a minimum is confirmed by a later rise > thr,
    a maximum by a later fall > thr.  The scan starts looking for a minimum, so the base end
    can only act as the foot of a pearl, never be one.  Only the turning points of v are
    visited (vectorised pre-pass), so the Python loop is short.
    """
    d = np.diff(v)
    steps = np.flatnonzero(d)
    if steps.size < 2:
        return [], []
    sign = np.sign(d[steps])
    turns = steps[np.flatnonzero(sign[1:] != sign[:-1]) + 1]
    cand = np.r_[0, turns, len(v) - 1]
    mins, maxs = [], []
    looking_min, mn, mn_i, mx, mx_i = True, v[0], 0, -math.inf, 0
    for i, x in zip(cand.tolist(), v[cand].tolist()):
        if looking_min:
            if x < mn:
                mn, mn_i = x, i
            elif x - mn > thr:
                mins.append(mn_i)
                looking_min, mx, mx_i = False, x, i
        else:
            if x > mx:
                mx, mx_i = x, i
            elif mx - x > thr:
                maxs.append(mx_i)
                looking_min, mn, mn_i = True, x, i
    return mins, maxs


def _band_centre(z, r, i, a, b, level, above):
    """Centre (linearly interpolated ends) of the run around station i, within [a, b], where
    r >= level (above) or r <= level: robust to noise on flat pearl tops and neck bottoms."""
    seg = r[a:b + 1]
    bad = np.flatnonzero(seg < level if above else seg > level) + a
    left, right = bad[bad < i], bad[bad > i]

    def cross(j0, j1):
        return z[j0] + (level - r[j0]) / (r[j1] - r[j0]) * (z[j1] - z[j0])

    zl = cross(left[-1], left[-1] + 1) if left.size else z[a]
    zr = cross(right[0] - 1, right[0]) if right.size else z[b]
    return float(0.5 * (zl + zr))


def analyse(points, phi, cells=None, z_bins=None, level: float = 0.0, t=None, coords=AXISYMMETRIC,
            **kwargs):
    """membrane_profile then find_pearls (kwargs go to find_pearls): (Profile, PearlAnalysis)."""
    prof = membrane_profile(points, phi, z_bins=z_bins, cells=cells, level=level, coords=coords)
    return prof, find_pearls(prof, t=t, **kwargs)


# --------------------------------------------------------------------------- order
def pearl_order(history: Sequence[PearlAnalysis], times: Optional[Sequence[float]] = None,
                match_tol: Optional[float] = None) -> PearlOrder:
    """Order in which pearls appeared over time-ordered snapshots, and whether tip first.

    Pearls are tracked by z: each pearl of a snapshot is matched (greedily, nearest first) to
    a known pearl within ``match_tol`` (default: that snapshot's tube radius, well under the
    pearl spacing) and unmatched ones are new.  Times: ``times``, else each snapshot's ``t``,
    else its index.  Distances from the tip are taken at the time of appearance, so a
    retracting tip is accounted for.
    """
    tracks: List[float] = []
    appeared: List[Tuple[float, float, float]] = []
    for k, pa in enumerate(history):
        t = float(times[k]) if times is not None else float(pa.t if pa.t is not None else k)
        zs = [p[0] for p in pa.pearls]
        tol = match_tol if match_tol is not None else (pa.tube_radius or math.inf)
        new = set(range(len(zs)))
        if zs and tracks:
            dist = np.abs(np.subtract.outer(zs, tracks))
            used = set()
            for flat in np.argsort(dist, axis=None).tolist():
                i, j = divmod(flat, len(tracks))
                if dist[i, j] > tol:
                    break
                if i in new and j not in used:
                    new.discard(i)
                    used.add(j)
                    tracks[j] = zs[i]
        z_tip = pa.z_tip if pa.z_tip is not None else max(zs, default=0.0)
        for i in sorted(new, key=lambda i: -zs[i]):
            tracks.append(zs[i])
            appeared.append((t, zs[i], z_tip - zs[i]))
    d = [a[2] for a in appeared]
    return PearlOrder(appeared=appeared,
                      tip_first=bool(d) and all(d1 > d0 for d0, d1 in zip(d, d[1:])))


# --------------------------------------------------------------------------- serialisation
def to_dict(obj, include_segments: bool = True):
    """JSON-friendly copy: dataclasses -> dicts, arrays/tuples -> lists, inf/nan -> None.

    ``include_segments=False`` drops a Profile's contour (the bulky part)."""
    if is_dataclass(obj) and not isinstance(obj, type):
        out = {f.name: to_dict(getattr(obj, f.name), include_segments) for f in fields(obj)
               if include_segments or f.name != "segments"}
        if isinstance(obj, Profile):
            out["z_tip"] = to_dict(obj.z_tip)
        return out
    if isinstance(obj, dict):
        return {str(k): to_dict(v, include_segments) for k, v in obj.items()}
    if isinstance(obj, np.ndarray):
        return to_dict(obj.tolist())
    if isinstance(obj, (list, tuple)):
        return [to_dict(v, include_segments) for v in obj]
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def pearl_analysis_from_dict(d: dict) -> PearlAnalysis:
    """Inverse of ``to_dict`` for PearlAnalysis, e.g. to rerun pearl_order on saved JSON.

    A ratio saved as None stays None (to_dict cannot tell inf from undefined)."""
    names = {f.name for f in fields(PearlAnalysis)}
    kw = {k: v for k, v in d.items() if k in names}
    for key in ("pearls", "necks", "gaps"):
        kw[key] = [tuple(x) for x in kw.get(key, [])]
    return PearlAnalysis(**kw)
