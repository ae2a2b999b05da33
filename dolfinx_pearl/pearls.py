"""Pearl analysis of a running simulation: every accepted step, on rank 0.

The numerics live in analysis.py (numpy, serial); this module feeds it the membrane: each rank
reduces its own cells to their piece of the phi = 0 contour (analysis.MembranePart) and its axis
vertices, and only those -- O(membrane), not O(N) -- go to rank 0, which takes the profile of
the whole field from them exactly as from the whole field (membrane_profile).  It keeps what the
run reports (per-step pearl count and smallest neck for history.csv, the pearl
list and the order of appearance for summary.json) and a few snapshots of the membrane contour
for the strip figure.  A restart replays the stored frames up to its checkpoint first.
"""
import numpy as np
from mpi4py import MPI

from . import analysis, fieldio, output


def membrane_spread(profile):
    """The non-axisymmetry of a 3D profile: the largest spread of r over azimuth at the
    stations where the membrane is off the axis (0 for an axisymmetric membrane)."""
    on = profile.r > 0
    return float(profile.spread[on].max()) if on.any() else 0.0


def membrane_profile(model, level=0.0):
    """The profile (analysis.Profile) of the model's phi on rank 0 (None elsewhere), from each
    rank's own cells: what rank 0 receives is the membrane and the axis, never the field.
    Collective."""
    comm, coords = model.mesh.comm, model.coords
    points, phi, cells, owned = fieldio.local_phi(model)
    n_cells = comm.allreduce(len(cells), op=MPI.SUM)
    part = analysis.membrane_part(points, phi, cells, level, coords, stride=max(1, n_cells // 10000))
    parts = comm.gather(part, root=0)
    whole = analysis.merge_parts(parts) if comm.rank == 0 else None
    h, r_min = comm.bcast((whole.h, whole.r_range[0]) if whole else None, root=0)
    zr = coords.profile_points(points[:owned])  # each vertex once: its owner's
    axes = comm.gather(analysis.axis_vertices(zr, phi[:owned], r_min, h), root=0)
    if comm.rank != 0:
        return None
    axis = tuple(np.concatenate([a[i] for a in axes]) for i in (0, 1))
    return analysis.profile_of_parts(whole, axis, level=level, coords=coords)


class PearlTracker:
    def __init__(self, model, t_end, snapshots=8):
        self.model = model
        self.history = []                      # PearlAnalysis per accepted step (rank 0)
        self.snapshot_times = list(np.linspace(0.0, t_end, snapshots + 1)) if t_end > 0 else [0.0]
        self.snapshots = []                    # (t, contour segments)
        self.last_profile = None

    def __call__(self, t):
        """Analyse the current state; the history columns (blank on ranks > 0).  Collective."""
        profile = membrane_profile(self.model)
        if profile is None:
            return {}
        return self._add(profile, analysis.find_pearls(profile, t=t), t)

    def replay(self, frames):
        """Record stored states (runio Frames, increasing t) as if analysed while running: a
        restart's pearl order and strip figure then cover the run before the checkpoint too.
        Rank 0 only (like the record itself)."""
        for frame in frames:
            self._record(frame.points, frame.values, frame.cells, frame.t)

    def _record(self, points, phi, cells, t):
        profile, pa = analysis.analyse(points, phi, cells=cells, t=t, coords=self.model.coords)
        return self._add(profile, pa, t)

    def _add(self, profile, pa, t):
        self.history.append(pa)
        self.last_profile = profile
        due = False
        while self.snapshot_times and t >= self.snapshot_times[0] * (1 - 1e-12):
            self.snapshot_times.pop(0)  # several snapshot times may fall in one long step
            due = True
        if due:
            self.snapshots.append((t, profile.segments))
        row = dict(n_pearls=pa.n_pearls,
                   min_neck=pa.min_neck_radius if pa.min_neck_radius is not None else "",
                   connected=int(pa.connected))
        if profile.spread is not None:
            row[output.SPREAD_COLUMN] = membrane_spread(profile)
        return row

    def finish(self, t):
        """Summary entries; makes sure the final state is among the snapshots."""
        if not self.history:
            return {}
        if not self.snapshots or self.snapshots[-1][0] < t:
            self.snapshots.append((t, self.last_profile.segments))
        pa = self.history[-1]
        order = analysis.pearl_order(self.history)
        return {
            "n_pearls": pa.n_pearls,
            "pearls": analysis.to_dict(pa.pearls),
            "necks": analysis.to_dict(pa.necks),
            "min_neck_radius": analysis.to_dict(pa.min_neck_radius),
            "connected": pa.connected,
            "first_pearl_neck_ratio": analysis.to_dict(pa.first_pearl_neck_ratio),
            "largest_pearl_radius": pa.largest_pearl_radius,
            "smallest_pearl_radius": pa.smallest_pearl_radius,
            "pearl_size_ratio": (pa.largest_pearl_radius / pa.smallest_pearl_radius
                                 if pa.n_pearls else None),
            "tube_radius": pa.tube_radius,
            **({"azimuthal_spread": membrane_spread(self.last_profile)}
               if self.last_profile.spread is not None else {}),
            "pearl_order": analysis.to_dict(order),
            "pearls_tip_first": order.tip_first,
        }
